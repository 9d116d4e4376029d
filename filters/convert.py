"""numpy <-> VTK conversion for the sectiontps filters.

Everything here copies: arrays handed to VTK are deep copies (VTK never holds
a pointer into a numpy buffer that Python may free), arrays read from VTK are
float64 or int64 numpy arrays owned by numpy. Bad input raises
:class:`sectiontps.filters.base.FilterError`-compatible ``ValueError`` with the
offending point ids, so a filter can let it propagate into the error event.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import VTK_DOUBLE, vtkDataArray, vtkPoints, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkPointSet, vtkTable

from sectiontps.contours import listed

__all__ = [
    "array_from_numpy",
    "array_to_numpy",
    "format_ids",
    "points_from_numpy",
    "points_to_numpy",
    "table_from_dict",
]


def format_ids(ids, limit: int = 10) -> str:
    """Return ``"3, 7, 12"`` for a message, eliding after `limit` ids (:func:`sectiontps.contours.listed`).

    Examples
    --------
    >>> format_ids([3, 7, 12])
    '3, 7, 12'
    >>> format_ids(range(14), limit=3)
    '0, 1, 2 (and 11 more)'
    """
    return listed((int(i) for i in ids), limit)


def points_to_numpy(dataset: vtkPointSet, what: str = "input") -> np.ndarray:
    """Return the points of `dataset` as a float64 ``(m, 3)`` array (a copy).

    Parameters
    ----------
    dataset : vtkPointSet
        Any point set (``vtkPolyData``, ``vtkUnstructuredGrid``...).
    what : str, default: "input"
        How to name the dataset in an error message ("the fixed section").

    Raises
    ------
    ValueError
        If a coordinate is NaN or infinite; the message names the point ids.

    Examples
    --------
    >>> from vtkmodules.vtkFiltersSources import vtkRegularPolygonSource
    >>> source = vtkRegularPolygonSource()
    >>> source.SetNumberOfSides(4)
    >>> _ = source.Update()
    >>> points_to_numpy(source.GetOutput()).shape
    (4, 3)
    """
    vtk_points = dataset.GetPoints()
    if vtk_points is None or vtk_points.GetNumberOfPoints() == 0:
        return np.zeros((0, 3))
    points = np.array(numpy_support.vtk_to_numpy(vtk_points.GetData()), dtype=np.float64)
    points = points.reshape(-1, 3)
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        msg = f"{what} has non-finite (NaN or infinite) coordinates at point ids {format_ids(bad)}"
        raise ValueError(msg)
    return points


def points_from_numpy(points) -> vtkPoints:
    """Return a double-precision ``vtkPoints`` holding a copy of `points`.

    `points` is ``(m, 2)`` (z = 0 is added) or ``(m, 3)``.

    Examples
    --------
    >>> points_from_numpy([[0.0, 1.0], [2.0, 3.0]]).GetPoint(1)
    (2.0, 3.0, 0.0)
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        msg = f"points must be an (m, 2) or (m, 3) array, got shape {points.shape}"
        raise ValueError(msg)
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    vtk_points = vtkPoints()
    vtk_points.SetDataType(VTK_DOUBLE)
    vtk_points.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(points), deep=True))
    return vtk_points


def array_to_numpy(array: vtkDataArray) -> np.ndarray:
    """Return a numpy copy of a ``vtkDataArray``: ``(m,)`` or ``(m, k)``.

    Examples
    --------
    >>> from vtkmodules.vtkCommonCore import vtkIntArray
    >>> ids = vtkIntArray()
    >>> for value in (4, -1, 2):
    ...     _ = ids.InsertNextValue(value)
    >>> array_to_numpy(ids)
    array([ 4, -1,  2], dtype=int32)
    """
    return np.array(numpy_support.vtk_to_numpy(array))


def array_from_numpy(values, name: str) -> vtkDataArray:
    """Return a named ``vtkDataArray`` holding a copy of `values`.

    ``(m,)`` gives one component, ``(m, k)`` gives k components. Float input
    becomes a double array; a non-finite value is refused, because a
    filter of this package never writes NaN.

    Examples
    --------
    >>> array = array_from_numpy([[1.0, 0.0, 0.0]], "Deformation")
    >>> array.GetName(), array.GetNumberOfComponents(), array.GetDataTypeAsString()
    ('Deformation', 3, 'double')
    """
    values = np.asarray(values)
    if values.dtype.kind == "f":
        values = values.astype(np.float64)
        if not np.isfinite(values).all():
            msg = f"array {name!r} would contain NaN or infinite values; refusing to write it"
            raise ValueError(msg)
    array = numpy_support.numpy_to_vtk(np.ascontiguousarray(values), deep=True)
    array.SetName(name)
    return array


def string_array(name: str, values) -> vtkStringArray:
    """A ``vtkStringArray`` of ``values`` (any text: VTK keeps it as UTF-8).

    pyvista refuses text beyond ASCII when it converts a numpy array (its
    fonts cannot draw it), but a structure's name is the user's
    (``Zellkern_ü``, ``线粒体``): names go to VTK this way.

    Examples
    --------
    >>> string_array("StructureName", ["Zellkern_ü", "线粒体"]).GetValue(1)
    '线粒体'
    """
    array = vtkStringArray()
    array.SetName(name)
    for value in values:
        array.InsertNextValue(str(value))
    return array


def table_from_dict(row: dict) -> vtkTable:
    """Return a one-row ``vtkTable`` with one column per entry of `row`.

    Values are scalars (number or str) or short sequences of numbers; a
    sequence becomes a multi-component column. Strings become
    ``vtkStringArray`` columns; bool becomes an integer 0/1 column.

    Examples
    --------
    >>> table = table_from_dict({"RotationDeg": 60.0, "Translation": [200.0, 50.0]})
    >>> table.GetNumberOfRows(), table.GetColumnByName("Translation").GetNumberOfComponents()
    (1, 2)
    """
    from vtkmodules.vtkCommonCore import vtkStringArray

    table = vtkTable()
    for name, value in row.items():
        if isinstance(value, str):
            column = vtkStringArray()
            column.SetName(name)
            column.InsertNextValue(value)
        else:
            values = np.asarray(value)
            if values.dtype == bool:
                values = values.astype(np.int64)
            if values.dtype.kind not in "iuf":
                msg = f"table column {name!r}: cannot store a value of type {type(value).__name__}"
                raise ValueError(msg)
            column = array_from_numpy(values.reshape(1, -1) if values.ndim else values[None], name)
        table.AddColumn(column)
    return table


def composite_leaves(composite) -> list[tuple[str, object]]:
    """``(name, data object or None)`` of every leaf of a composite data set, in order.

    Unnamed blocks are called ``"block N"`` (N counts leaves from 0).
    """
    from vtkmodules.vtkCommonDataModel import vtkCompositeDataSet

    iterator = composite.NewTreeIterator()
    iterator.VisitOnlyLeavesOn()
    iterator.SkipEmptyNodesOff()
    iterator.InitTraversal()
    found = []
    while not iterator.IsDoneWithTraversal():
        meta = iterator.GetCurrentMetaData() if iterator.HasCurrentMetaData() else None
        has_name = meta is not None and meta.Has(vtkCompositeDataSet.NAME())
        name = meta.Get(vtkCompositeDataSet.NAME()) if has_name else None
        found.append((name or f"block {len(found)}", iterator.GetCurrentDataObject()))
        iterator.GoToNextItem()
    return found


def contour_cells(data) -> list[tuple[int, np.ndarray]]:
    """``(cell id, point ids)`` of every closed contour: polyline and polygon cells, closing point dropped.

    Cell ids count vertices first, as VTK numbers a polydata's cells. A cell
    whose cell array ``Closed`` (as the series readers write it) is 0 is an
    open trace, not a contour, and is left out.
    """
    found = []
    flags = data.GetCellData().GetArray("Closed")
    open_cells = set()
    if flags is not None:
        open_cells = set(np.flatnonzero(numpy_support.vtk_to_numpy(flags) == 0).tolist())
    first = data.GetNumberOfVerts()
    for cell_array in (data.GetLines(), data.GetPolys()):
        offsets = numpy_support.vtk_to_numpy(cell_array.GetOffsetsArray())
        connectivity = numpy_support.vtk_to_numpy(cell_array.GetConnectivityArray())
        for k in range(len(offsets) - 1):
            ids = connectivity[offsets[k] : offsets[k + 1]]
            if first + k in open_cells:
                continue
            if len(ids) > 1 and ids[0] == ids[-1]:
                ids = ids[:-1]
            found.append((first + k, np.asarray(ids, dtype=np.int64)))
        first += cell_array.GetNumberOfCells()
    return found
