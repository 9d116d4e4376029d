"""Polydata as plain arrays, to send to a worker process and back.

A ``vtkPolyData`` pickled through pyvista goes through a VTK writer (about
a second for a lofted surface of a million points); its arrays pickle as
fast as memory copies. :func:`polydata_arrays` takes the points, the four
cell arrays, and the point, cell and field data (each array with its type,
name and active attribute, string arrays as lists of ``str``), and
:func:`polydata_from_arrays` rebuilds the same polydata from them. Other
data is not copied: the arrays view the polydata's memory (and keep it
alive), the rebuilt polydata uses the arrays' memory (and keeps them alive).
Integer arrays travel in the narrowest type that holds their values
(:class:`Narrowed`: a lofted surface's triangles in 32 bits, its structure
ids in 8, evenly spaced cell offsets as their step), half the bytes
to pickle, and come back in their own type.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import vtkPoints, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

__all__ = ["Narrowed", "polydata_arrays", "polydata_from_arrays"]

#: The cell arrays of a polydata, by the name of their getter and setter.
CELL_KINDS = ("Verts", "Lines", "Polys", "Strips")


def polydata_arrays(poly: vtkPolyData) -> dict:
    """The arrays of ``poly``: ``points``, ``Verts`` ... ``Strips`` as ``(offsets, connectivity)``,
    ``point_data``, ``cell_data`` and ``field_data`` as ``(name, values, attribute)`` triples.

    ``values`` is a numpy view of the VTK array (a :class:`Narrowed` copy for integers), or a
    list of ``str`` for a ``vtkStringArray``; the cell arrays are :class:`Narrowed` too;
    ``attribute`` is the ``vtkDataSetAttributes`` type the array is active
    as (normals, scalars...), -1 for none.

    Examples
    --------
    >>> import pyvista as pv
    >>> ball = pv.Sphere()
    >>> ball.field_data["Name"] = ["ball"]
    >>> again = pv.wrap(polydata_from_arrays(polydata_arrays(ball)))
    >>> bool((again.points == ball.points).all()), again.n_cells == ball.n_cells
    (True, True)
    >>> str(again.field_data["Name"][0]), again.point_data.active_normals_name
    ('ball', 'Normals')
    """
    points = poly.GetPoints()
    return {
        "points": None if points is None else numpy_support.vtk_to_numpy(points.GetData()),
        **{kind: _cells(getattr(poly, f"Get{kind}")()) for kind in CELL_KINDS},
        "point_data": _data(poly.GetPointData(), attributes=True),
        "cell_data": _data(poly.GetCellData(), attributes=True),
        "field_data": _data(poly.GetFieldData(), attributes=False),
    }


class Narrowed:
    """An integer array held in a narrower type (or, evenly spaced, as its start and step).

    ``Narrowed(values).array()`` is ``values`` again, type included.

    Examples
    --------
    >>> n = Narrowed(np.arange(0, 30, 3, dtype=np.int64))
    >>> n.values is None, n.array().dtype, n.array().tolist() == list(range(0, 30, 3))
    (True, dtype('int64'), True)
    >>> Narrowed(np.array([5, 70000, 2], dtype=np.int64)).values.dtype
    dtype('uint32')
    """

    def __init__(self, values: np.ndarray):
        self.dtype, self.shape = values.dtype, values.shape
        self.start = self.step = None
        self.values = values
        if values.ndim != 1 or len(values) < 2:
            return
        step = values[1] - values[0]
        if np.array_equal(values, values[0] + step * np.arange(len(values), dtype=values.dtype)):
            self.start, self.step, self.values = values[0], step, None
            return
        low, high = values.min(), values.max()
        for narrow in (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32):
            limits = np.iinfo(narrow)
            if narrow().itemsize < values.dtype.itemsize and limits.min <= low and high <= limits.max:
                self.values = values.astype(narrow)
                return

    def array(self) -> np.ndarray:
        """The array in its own type."""
        if self.values is None:
            return self.start + self.step * np.arange(self.shape[0], dtype=self.dtype)
        return self.values.astype(self.dtype, copy=False)


def _narrowed(values):
    if isinstance(values, np.ndarray) and values.dtype.kind in "iu":
        return Narrowed(values)
    return values


def _widened(values):
    return values.array() if isinstance(values, Narrowed) else values


def polydata_from_arrays(arrays: dict) -> vtkPolyData:
    """The polydata whose :func:`polydata_arrays` are ``arrays``."""
    poly = vtkPolyData()
    if arrays["points"] is not None:
        points = vtkPoints()
        points.SetData(_vtk(arrays["points"]))
        poly.SetPoints(points)
    for kind in CELL_KINDS:
        if arrays[kind] is not None:
            offsets, connectivity = arrays[kind]
            cells = vtkCellArray()
            cells.SetData(
                _vtk(offsets.array()),
                _vtk(connectivity.array()),
            )
            getattr(poly, f"Set{kind}")(cells)
    for data, key in ((poly.GetPointData(), "point_data"), (poly.GetCellData(), "cell_data"),
                      (poly.GetFieldData(), "field_data")):
        for name, values, attribute in arrays[key]:
            if isinstance(values, list):
                array = vtkStringArray()
                for value in values:
                    array.InsertNextValue(value)
            else:
                array = _vtk(_widened(values))
            if name is not None:
                array.SetName(name)
            data.AddArray(array)
            if attribute >= 0:
                data.SetActiveAttribute(name, attribute)
    return poly


def _vtk(values: np.ndarray):
    """A VTK array on the memory of ``values`` (a copy only when it is not contiguous)."""
    return numpy_support.numpy_to_vtk(np.ascontiguousarray(values), deep=False)


def _cells(cells) -> tuple[np.ndarray, np.ndarray] | None:
    if cells is None or cells.GetNumberOfCells() == 0:
        return None
    return (
        Narrowed(numpy_support.vtk_to_numpy(cells.GetOffsetsArray())),
        Narrowed(numpy_support.vtk_to_numpy(cells.GetConnectivityArray())),
    )


def _data(data, *, attributes: bool) -> list[tuple]:
    out = []
    for i in range(data.GetNumberOfArrays()):
        array = data.GetAbstractArray(i)
        if isinstance(array, vtkStringArray):
            values = [array.GetValue(k) for k in range(array.GetNumberOfValues())]
        else:
            values = _narrowed(numpy_support.vtk_to_numpy(array))
        out.append((array.GetName(), values, data.IsArrayAnAttribute(i) if attributes else -1))
    return out
