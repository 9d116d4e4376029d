"""Polydata as plain arrays, to send to a worker process and back.

A ``vtkPolyData`` pickled through pyvista goes through a VTK writer (about
a second for a lofted surface of a million points); its arrays pickle as
fast as memory copies. :func:`polydata_arrays` takes the points, the four
cell arrays, and the point, cell and field data (each array with its type,
name and active attribute, string arrays as lists of ``str``), and
:func:`polydata_from_arrays` rebuilds the same polydata from them.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import vtkPoints, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

__all__ = ["polydata_arrays", "polydata_from_arrays"]

#: The cell arrays of a polydata, by the name of their getter and setter.
CELL_KINDS = ("Verts", "Lines", "Polys", "Strips")


def polydata_arrays(poly: vtkPolyData) -> dict:
    """The arrays of ``poly``: ``points``, ``Verts`` ... ``Strips`` as ``(offsets, connectivity)``,
    ``point_data``, ``cell_data`` and ``field_data`` as ``(name, values, attribute)`` triples.

    ``values`` is a numpy copy, or a list of ``str`` for a ``vtkStringArray``;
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
        "points": None if points is None else numpy_support.vtk_to_numpy(points.GetData()).copy(),
        **{kind: _cells(getattr(poly, f"Get{kind}")()) for kind in CELL_KINDS},
        "point_data": _data(poly.GetPointData(), attributes=True),
        "cell_data": _data(poly.GetCellData(), attributes=True),
        "field_data": _data(poly.GetFieldData(), attributes=False),
    }


def polydata_from_arrays(arrays: dict) -> vtkPolyData:
    """The polydata whose :func:`polydata_arrays` are ``arrays``."""
    poly = vtkPolyData()
    if arrays["points"] is not None:
        points = vtkPoints()
        points.SetData(numpy_support.numpy_to_vtk(arrays["points"], deep=True))
        poly.SetPoints(points)
    for kind in CELL_KINDS:
        if arrays[kind] is not None:
            offsets, connectivity = arrays[kind]
            cells = vtkCellArray()
            cells.SetData(
                numpy_support.numpy_to_vtk(offsets, deep=True),
                numpy_support.numpy_to_vtk(connectivity, deep=True),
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
                array = numpy_support.numpy_to_vtk(values, deep=True)
            if name is not None:
                array.SetName(name)
            data.AddArray(array)
            if attribute >= 0:
                data.SetActiveAttribute(name, attribute)
    return poly


def _cells(cells) -> tuple[np.ndarray, np.ndarray] | None:
    if cells is None or cells.GetNumberOfCells() == 0:
        return None
    return (
        numpy_support.vtk_to_numpy(cells.GetOffsetsArray()).copy(),
        numpy_support.vtk_to_numpy(cells.GetConnectivityArray()).copy(),
    )


def _data(data, *, attributes: bool) -> list[tuple]:
    out = []
    for i in range(data.GetNumberOfArrays()):
        array = data.GetAbstractArray(i)
        if isinstance(array, vtkStringArray):
            values = [array.GetValue(k) for k in range(array.GetNumberOfValues())]
        else:
            values = numpy_support.vtk_to_numpy(array).copy()
        out.append((array.GetName(), values, data.IsArrayAnAttribute(i) if attributes else -1))
    return out
