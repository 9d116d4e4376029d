"""Everything of the SectionTPS Slicer module that does not need Slicer.

The module's Logic hands this code what it reads from MRML nodes -- a model
node's ``vtkPolyData``, a curve's points, a point list's labels and
positions (all in RAS, millimetres) -- and writes what comes back into
output nodes. The registration itself is :mod:`sectiontps.filters`
(``SectionRegistration``, ``StackRegistration``, ``LoftSections``); this
module only builds their inputs, maps the module's parameters to their
properties, runs them and unpacks their outputs. It imports VTK (Slicer's
own) and sectiontps, never ``slicer``, ``qt`` or ``ctk``, so it is tested
outside Slicer.

Sections are axial: a section lies in a plane S = const (RAS z), which is
the filters' "z = const". RAS x and y are the in-plane coordinates.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import VTK_STRING, vtkIdList, vtkIntArray, vtkPoints
from vtkmodules.vtkCommonDataModel import (
    vtkCellArray,
    vtkImageData,
    vtkMultiBlockDataSet,
    vtkPolyData,
    vtkTable,
)
from vtkmodules.vtkCommonMath import vtkMatrix4x4
from vtkmodules.vtkCommonTransforms import vtkTransform
from vtkmodules.vtkFiltersCore import vtkAppendPolyData

try:
    from vtkmodules.vtkFiltersCore import vtkExtractCells
except ImportError:  # VTK < 9.3 (Slicer 5.6, ParaView 5.11) keeps it in FiltersExtraction
    from vtkmodules.vtkFiltersExtraction import vtkExtractCells
from vtkmodules.vtkFiltersGeneral import vtkTransformFilter
from vtkmodules.vtkFiltersGeometry import vtkGeometryFilter

__all__ = [
    "FROM_METHOD",
    "LANDMARKS",
    "PairResult",
    "StackResult",
    "VolumeResult",
    "error_text",
    "landmark_section",
    "matrix_to_vtk",
    "merge_sections",
    "pair_point_lists",
    "reconstruct",
    "register_pair",
    "registration_options",
    "resample_stack",
    "split_sections",
    "table_to_dict",
    "transform_polydata",
    "volume_sections",
    "with_landmarks",
]

#: Choice meaning "take the value from the method preset" (None in the library).
FROM_METHOD = "from method"
#: Point array marking landmarks in the sections built here (the filters' default).
LANDMARKS = "LandmarkId"


def _import_sectiontps():
    """Import :mod:`sectiontps.filters`: installed in Slicer's Python, or from this checkout.

    In Slicer, install it once with ``slicer.util.pip_install("sectiontps")``
    (or the path of a checkout; never with the ``vtk`` extra, Slicer has its
    own VTK). Without an installed copy, the checkout this module sits in
    (``plugin/slicer/SectionTPS/SectionTPSLib/../../../../``) is used, with
    ``sectiontps.filters`` and ``sectiontps.data`` registered from their
    folders as setup.py maps them.
    """
    root = Path(__file__).resolve().parents[4]
    if importlib.util.find_spec("sectiontps") is None:
        if not (root / "sectiontps" / "__init__.py").is_file():
            msg = (f"sectiontps is not installed in this Python ({sys.executable}) and {root} "
                   "is not a sectiontps checkout; in Slicer run "
                   "slicer.util.pip_install('sectiontps') or pip_install('<path of a checkout>')")
            raise ImportError(msg)
        sys.path.insert(0, str(root))
    import sectiontps

    for name in ("filters", "data"):
        qualified = f"sectiontps.{name}"
        if qualified in sys.modules or importlib.util.find_spec(qualified) is not None:
            continue
        init = root / name / "__init__.py"
        if not init.is_file():
            msg = f"{qualified} not found: neither installed nor at {init}"
            raise ImportError(msg)
        spec = importlib.util.spec_from_file_location(
            qualified, init, submodule_search_locations=[str(init.parent)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[qualified] = module
        spec.loader.exec_module(module)
        setattr(sectiontps, name, module)
    import sectiontps.filters

    return sectiontps


_sectiontps = _import_sectiontps()

from sectiontps.filters import loft as _loft  # noqa: E402
from sectiontps.filters import registration as _registration  # noqa: E402
from sectiontps.filters import resample as _resample  # noqa: E402
from sectiontps.filters import stack as _stack  # noqa: E402
from sectiontps.filters.base import FilterError  # noqa: E402
from sectiontps.io import pair_landmarks  # noqa: E402

# The choices offered by the module, in the library's own words, and the
# library's defaults (read from the filters, so the module cannot drift).
METHODS = tuple(_registration.METHODS)
LINEAR_CHOICES = (FROM_METHOD, *_registration.LINEAR)
ANCHOR_CHOICES = (FROM_METHOD, *_registration.ANCHORS)
RIGID_CHOICES = (FROM_METHOD, *_registration.RIGID_SOURCES)
DROP_SUSPECTS_CHOICES = (FROM_METHOD, "off", "on")
SMOOTHING_MODES = (FROM_METHOD, "value", "auto")
SAMPLINGS = tuple(_registration.SAMPLINGS)
DRIFT_MODES = tuple(_stack.DRIFT_MODES)
STACK_METHODS = tuple(_stack.STACK_METHODS)
LOFT_METHODS = tuple(_loft.METHODS)
_PAIR, _STACK, _LOFT = (_registration.SectionRegistration(), _stack.StackRegistration(),
                        _loft.LoftSections())
DEFAULT_METHOD = _PAIR.GetMethod()
DEFAULT_SAMPLING = _PAIR.GetGlyphSampling()
DEFAULT_DRIFT = _STACK.GetDrift()
DEFAULT_STACK_METHOD = _STACK.GetMethod()
DEFAULT_MAX_ROTATION = _STACK.GetMaxRotation()
DEFAULT_LOFT_METHOD = _LOFT.GetMethod()
#: What the module's section volume holds: intensities (a scalar volume out, interpolated) or
#: labels (a label map and a segmentation out, never blended).
IMAGE_KINDS = ("intensities", "labels")
DEFAULT_IMAGE_KIND = IMAGE_KINDS[0]
IMAGE_TRANSFORMS = tuple(_resample.TRANSFORM_CHOICES)
INTERPOLATIONS = tuple(_resample.INTERPOLATIONS)
DEFAULT_IMAGE_TRANSFORM = _resample.ResampleSections().GetTransform()
DEFAULT_INTERPOLATION = _resample.ResampleSections().GetInterpolation()
#: How far (in slice spacings) a volume slice's S may lie from its section's z.
SLICE_TOLERANCE = 0.25


# ---- building inputs ---------------------------------------------------------------------


def pair_point_lists(fixed_labels, fixed_points, moving_labels, moving_points):
    """Pair two point lists (markups control points) by label.

    Parameters
    ----------
    fixed_labels, moving_labels : sequence of str
        Control-point labels.
    fixed_points, moving_points : (n, 3) array_like of float
        Positions (RAS).

    Returns
    -------
    labels : list of str
        Common labels in the fixed list's order; label ``labels[i]`` gets
        landmark id ``i``.
    fixed, moving : (k, 3) ndarray
        Row i of each belongs to ``labels[i]``.

    Raises
    ------
    ValueError
        Duplicate labels on either side, or labels on one side only, all named
        (:func:`sectiontps.io.pair_landmarks`).

    Examples
    --------
    >>> labels, f, m = pair_point_lists(["tip", "base"], [[0, 0, 5], [9, 0, 5]],
    ...                                 ["base", "tip"], [[1, 8, 7], [1, 1, 7]])
    >>> labels, m[0].tolist()
    (['tip', 'base'], [1.0, 1.0, 7.0])
    """
    return pair_landmarks(fixed_labels, fixed_points, moving_labels, moving_points)


def landmark_section(contour, landmarks=None, *, closed: bool = True,
                     what: str = "section") -> vtkPolyData:
    """A section for the filters: a contour polyline plus landmark points.

    Parameters
    ----------
    contour : (m, 3) array_like of float
        Contour points in order (a closed curve's points, RAS); the polyline
        is closed back to its first point when `closed` (a last point equal
        to the first is dropped first).
    landmarks : (k, 3) array_like of float, optional
        Landmark positions; point ``i`` gets ``LandmarkId`` ``i`` (pair the
        lists first with :func:`pair_point_lists`). Contour points get -1.
    closed : bool, default: True
    what : str
        Name used in error messages ("fixed section").

    Returns
    -------
    vtkPolyData
        Contour points then landmark points; one polyline cell, one vertex
        per landmark; point array ``LandmarkId`` (int).

    Raises
    ------
    ValueError
        Fewer than 3 contour points, a wrong shape, or non-finite values.

    Examples
    --------
    >>> square = [[0, 0, 2], [10, 0, 2], [10, 10, 2], [0, 10, 2]]
    >>> section = landmark_section(square, [[0, 0, 2], [10, 10, 2]])
    >>> section.GetNumberOfPoints(), section.GetNumberOfLines(), section.GetNumberOfVerts()
    (6, 1, 2)
    """
    contour = _points(contour, f"the {what}'s contour")
    if closed and len(contour) > 1 and np.array_equal(contour[0], contour[-1]):
        contour = contour[:-1]  # a closed curve's points may repeat the first at the end
    if len(contour) < 3:
        msg = f"the {what}'s contour has {len(contour)} points; a contour needs at least 3"
        raise ValueError(msg)
    marks = (np.empty((0, 3)) if landmarks is None
             else _points(landmarks, f"the {what}'s landmarks"))
    everything = np.vstack([contour, marks])
    points = vtkPoints()
    points.SetDataTypeToDouble()
    points.SetData(numpy_support.numpy_to_vtk(everything, deep=True))
    section = vtkPolyData()
    section.SetPoints(points)
    ring = list(range(len(contour))) + ([0] if closed else [])
    lines = vtkCellArray()
    lines.InsertNextCell(len(ring), ring)
    section.SetLines(lines)
    if len(marks):
        verts = vtkCellArray()
        for i in range(len(marks)):
            verts.InsertNextCell(1, [len(contour) + i])
        section.SetVerts(verts)
    ids = np.concatenate([np.full(len(contour), -1), np.arange(len(marks))]).astype(np.int32)
    array = numpy_support.numpy_to_vtk(ids, deep=True, array_type=vtkIntArray().GetDataType())
    array.SetName(LANDMARKS)
    section.GetPointData().AddArray(array)
    return section


def with_landmarks(section: vtkPolyData, landmarks, *, what: str = "section") -> vtkPolyData:
    """A copy of `section` (a model's contours) with landmark points appended.

    The section's own points get ``LandmarkId`` -1 (an existing ``LandmarkId``
    array is replaced: the point list decides), landmark ``i`` gets ``i``.

    Examples
    --------
    >>> ring = landmark_section([[0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]])
    >>> marked = with_landmarks(ring, [[0, 0, 0], [4, 4, 0], [0, 4, 0]])
    >>> marked.GetNumberOfPoints(), marked.GetPointData().GetArray("LandmarkId").GetValue(5)
    (7, 1)
    """
    if section.GetNumberOfPoints() == 0:
        msg = f"the {what} has no points"
        raise ValueError(msg)
    marks = _points(landmarks, f"the {what}'s landmarks")
    n = section.GetNumberOfPoints()
    out = vtkPolyData()
    out.DeepCopy(section)
    out.GetPointData().RemoveArray(LANDMARKS)
    # Every existing point array needs a value for the new points: pad it.
    data = out.GetPointData()
    for k in reversed(range(data.GetNumberOfArrays())):
        array = data.GetAbstractArray(k)
        if not array.IsA("vtkDataArray"):
            data.RemoveArray(k)
            continue
        for _ in range(len(marks)):
            array.InsertNextTuple([0.0] * array.GetNumberOfComponents())
    for point in marks:
        out.GetPoints().InsertNextPoint(*point)
    verts = vtkCellArray()
    verts.DeepCopy(out.GetVerts())
    for i in range(len(marks)):
        verts.InsertNextCell(1, [n + i])
    out.SetVerts(verts)
    ids = np.concatenate([np.full(n, -1), np.arange(len(marks))]).astype(np.int32)
    array = numpy_support.numpy_to_vtk(ids, deep=True, array_type=vtkIntArray().GetDataType())
    array.SetName(LANDMARKS)
    data.AddArray(array)
    return out


def _points(values, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        msg = f"{what} must be an (n, 3) array of points, got shape {array.shape}"
        raise ValueError(msg)
    if array.shape[1] == 2:
        array = np.column_stack([array, np.zeros(len(array))])
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if bad.size:
        msg = f"{what} has non-finite coordinates at points {bad[:10].tolist()}"
        raise ValueError(msg)
    return array


def transform_polydata(polydata: vtkPolyData, matrix) -> vtkPolyData:
    """`polydata` with the 4x4 `matrix` applied (e.g. a node's parent transform, to world).

    Examples
    --------
    >>> section = landmark_section([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> shift = [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1]]
    >>> moved = transform_polydata(section, shift)
    >>> moved.GetPoint(1)
    (6.0, 0.0, 3.0)
    """
    transform = vtkTransform()
    transform.SetMatrix(matrix_to_vtk(matrix))
    apply = vtkTransformFilter()  # polydata in, polydata out
    apply.SetTransform(transform)
    apply.SetOutputPointsPrecision(1)  # DOUBLE_PRECISION: keep sub-micron landmark positions
    apply.SetInputData(polydata)
    apply.Update()
    out = vtkPolyData()
    out.ShallowCopy(apply.GetOutput())
    return out


def matrix_to_vtk(matrix) -> vtkMatrix4x4:
    """A (4, 4) array (or 16 row-major values) as a ``vtkMatrix4x4``.

    Examples
    --------
    >>> matrix_to_vtk(range(16)).GetElement(1, 2)
    6.0
    """
    values = np.asarray(matrix, dtype=float).reshape(4, 4)
    out = vtkMatrix4x4()
    for i in range(4):
        for j in range(4):
            out.SetElement(i, j, values[i, j])
    return out


# ---- one pair ----------------------------------------------------------------------------


def registration_options(*, method="default", linear=FROM_METHOD, anchor=FROM_METHOD,
                         rigid=FROM_METHOD, drop_suspects=FROM_METHOD, smoothing_mode=FROM_METHOD,
                         smoothing=0.0, glyph_sampling="landmarks", scale_factor=1.0) -> dict:
    """The module's parameters as ``SectionRegistration`` property values.

    "from method" becomes None (the method preset decides), the smoothing
    mode and value become one ``Smoothing`` value, "on"/"off" a bool. Values
    are not checked here: the filter's setters check them and name the
    property.

    Examples
    --------
    >>> registration_options(smoothing_mode="value", smoothing=0.5)["Smoothing"]
    0.5
    >>> registration_options(drop_suspects="on")["DropSuspects"], registration_options()["Linear"]
    (True, None)
    """
    def preset(value):
        return None if value == FROM_METHOD else value

    smoothing_value = {FROM_METHOD: None, "value": smoothing}.get(smoothing_mode, smoothing_mode)
    return {
        "Method": method,
        "Linear": preset(linear),
        "Anchor": preset(anchor),
        "Rigid": preset(rigid),
        "DropSuspects": {"on": True, "off": False}.get(drop_suspects, preset(drop_suspects)),
        "Smoothing": smoothing_value,
        "GlyphSampling": glyph_sampling,
        "GlyphGeometry": True,  # Slicer shows a model: arrows, not bare vectors
        "ScaleFactor": scale_factor,
    }


@dataclass(frozen=True)
class PairResult:
    """What :func:`register_pair` returns.

    Attributes
    ----------
    aligned : vtkPolyData
        The moving section rigidly aligned onto the fixed one (arrays kept).
    deformation : vtkPolyData
        Arrow glyphs of the deformation beyond the rigid part.
    table : vtkTable
        The one-row parameter table (for a ``vtkMRMLTableNode``).
    parameters : dict
        The same row as Python values.
    moving_to_fixed : (4, 4) ndarray
        The rigid transform that was applied (RAS), for a linear transform
        node: applied to the moving section's image, it aligns it too.
    """

    aligned: vtkPolyData
    deformation: vtkPolyData
    table: vtkTable
    parameters: dict
    moving_to_fixed: np.ndarray


def register_pair(fixed: vtkPolyData, moving: vtkPolyData, **options) -> PairResult:
    """Run ``SectionRegistration`` on two sections.

    Parameters
    ----------
    fixed, moving : vtkPolyData
        Sections with a ``LandmarkId`` point array (from a model node, or
        built by :func:`landmark_section`).
    **options
        Property values, as :func:`registration_options` returns them.

    Returns
    -------
    PairResult

    Raises
    ------
    ValueError
        A bad option (naming the property) or the filter's error message
        (:class:`sectiontps.filters.FilterError`) for bad input.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> ring = np.column_stack([30 * np.cos(t), 20 * np.sin(t), np.zeros(40)])
    >>> a = np.radians(20)
    >>> turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    >>> marks = ring[::5]
    >>> result = register_pair(landmark_section(ring, marks),
    ...                        landmark_section(ring @ turn.T, marks @ turn.T))
    >>> round(result.parameters["RotationDeg"], 6)
    20.0
    """
    algorithm = _registration.SectionRegistration()
    _apply(algorithm, options)
    algorithm.SetInputDataObject(0, fixed)
    algorithm.SetInputDataObject(1, moving)
    messages = _quiet(algorithm)
    algorithm.update_or_raise()
    table = vtkTable()
    table.ShallowCopy(algorithm.GetOutputDataObject(2))
    aligned, deformation = vtkPolyData(), vtkPolyData()
    aligned.ShallowCopy(algorithm.GetOutputDataObject(0))
    deformation.ShallowCopy(algorithm.GetOutputDataObject(1))
    matrix = aligned.GetFieldData().GetArray("RigidMatrix")
    moving_to_fixed = np.array([matrix.GetValue(i) for i in range(16)]).reshape(4, 4)
    parameters = table_to_dict(table)
    parameters["Messages"] = messages
    return PairResult(aligned, deformation, table, parameters, moving_to_fixed)


def _apply(algorithm, options: dict) -> None:
    for name, value in options.items():
        setter = getattr(algorithm, f"Set{name}", None)
        if setter is None:
            msg = f"{type(algorithm).__name__} has no property {name!r}"
            raise ValueError(msg)
        setter(value)


def _quiet(algorithm) -> list[str]:
    """Collect the algorithm's warnings (they become the caller's to show)."""
    messages: list[str] = []

    def keep(obj, event, text=None):
        messages.append(text or "")

    keep.CallDataType = VTK_STRING  # the observer receives the message text
    algorithm.AddObserver("WarningEvent", keep)
    algorithm.AddObserver("ErrorEvent", keep)
    # VTK's executive adds its generic "returned failure"; the filter's own
    # message is what update_or_raise raises.
    algorithm.GetExecutive().AddObserver("ErrorEvent", keep)
    return messages


def table_to_dict(table: vtkTable) -> dict:
    """Row 0 of a ``vtkTable`` as Python values (numbers, tuples, str)."""
    return _registration.table_to_dict(table)


# ---- a stack -----------------------------------------------------------------------------


def split_sections(polydata: vtkPolyData, *, tolerance: float | None = None,
                   name: str = "section") -> vtkMultiBlockDataSet:
    """One block per section of a model holding a whole stack of contours.

    Cells are grouped by the z (RAS S) of their points; every array is kept
    (cell and point data restricted to each block).

    Parameters
    ----------
    polydata : vtkPolyData
        Contours (polyline or polygon cells) of several sections, each cell
        in one plane z = const.
    tolerance : float, optional
        Cells whose z differ by less are one section; default 1e-6 of the
        model's extent.
    name : str
        Block names are ``f"{name}_{k:03d}"`` in z order.

    Returns
    -------
    vtkMultiBlockDataSet

    Raises
    ------
    ValueError
        No cells, or a cell that is not planar (naming it).

    Examples
    --------
    >>> stack = merge_sections([landmark_section([[0, 0, z], [5, 0, z], [0, 5, z]])
    ...                         for z in (0.0, 2.0, 4.0)])
    >>> split_sections(stack).GetNumberOfBlocks()
    3
    """
    count = polydata.GetNumberOfCells()
    if count == 0:
        msg = "the stack model has no cells (no contours)"
        raise ValueError(msg)
    points = numpy_support.vtk_to_numpy(polydata.GetPoints().GetData()).astype(float)
    extent = max(float(np.ptp(points, axis=0).max()), 1.0)
    tolerance = 1e-6 * extent if tolerance is None else float(tolerance)
    z = np.empty(count)
    for cell in range(count):
        ids = polydata.GetCell(cell).GetPointIds()
        zs = points[[ids.GetId(k) for k in range(ids.GetNumberOfIds())], 2]
        if np.ptp(zs) > tolerance:
            msg = (f"cell {cell} of the stack model is not planar: z from {zs.min():g} to "
                   f"{zs.max():g}; every contour must lie in one plane z = const (axial)")
            raise ValueError(msg)
        z[cell] = zs.mean()
    order = np.argsort(z, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(z[order]) > tolerance) + 1)
    stack = vtkMultiBlockDataSet()
    for k, cells in enumerate(groups):
        extract = vtkExtractCells()
        extract.SetInputData(polydata)
        chosen = vtkIdList()
        for cell in np.sort(cells):
            chosen.InsertNextId(int(cell))
        extract.SetCellList(chosen)
        surface = vtkGeometryFilter()
        surface.SetInputConnection(extract.GetOutputPort())
        surface.Update()
        block = vtkPolyData()
        block.ShallowCopy(surface.GetOutput())
        for arr in ("vtkOriginalPointIds", "vtkOriginalCellIds"):
            block.GetPointData().RemoveArray(arr)
            block.GetCellData().RemoveArray(arr)
        stack.SetBlock(k, block)
        stack.GetMetaData(k).Set(vtkMultiBlockDataSet.NAME(), f"{name}_{k:03d}")
    return stack


def merge_sections(blocks) -> vtkPolyData:
    """The sections of a stack (a multiblock or a list of polydata) as one polydata.

    Examples
    --------
    >>> merged = merge_sections([landmark_section([[0, 0, z], [5, 0, z], [0, 5, z]])
    ...                          for z in (0.0, 2.0)])
    >>> merged.GetNumberOfCells()
    2
    """
    items = _leaves(blocks) if hasattr(blocks, "NewIterator") else list(blocks)
    append = vtkAppendPolyData()
    for item in items:
        if item is not None and item.GetNumberOfPoints():
            append.AddInputData(item)
    if append.GetNumberOfInputConnections(0) == 0:
        return vtkPolyData()
    append.Update()
    out = vtkPolyData()
    out.ShallowCopy(append.GetOutput())
    return out


def _leaves(tree) -> list:
    iterator = tree.NewIterator()
    iterator.InitTraversal()
    leaves = []
    while not iterator.IsDoneWithTraversal():
        leaves.append(iterator.GetCurrentDataObject())
        iterator.GoToNextItem()
    return leaves


@dataclass(frozen=True)
class StackResult:
    """What :func:`reconstruct` returns.

    Attributes
    ----------
    aligned : vtkPolyData
        Every section's contours in the reference frame, as one model.
    surface : vtkPolyData
        The lofted closed surface (cell array ``StructureId``, ``Normals``).
    sections : vtkTable
        One row per section (rotation, translation, flags...).
    structures : vtkTable
        One row per structure (volume, area, contour distance...).
    messages : list of str
        The filters' warnings (flagged sections, sorting).
    aligned_blocks : vtkMultiBlockDataSet
        The aligned stack as ``StackRegistration`` outputs it, one block per
        section with its transform and pair in the field data: what
        :func:`resample_stack` reads.
    """

    aligned: vtkPolyData
    surface: vtkPolyData
    sections: vtkTable
    structures: vtkTable
    messages: list
    aligned_blocks: vtkMultiBlockDataSet | None = None


def reconstruct(stack, *, references=None, stack_options=None, loft_options=None) -> StackResult:
    """``StackRegistration`` then ``LoftSections``: a stack of contours to a surface.

    Parameters
    ----------
    stack : vtkPolyData or vtkMultiBlockDataSet
        All sections in one model (split with :func:`split_sections`) or one
        block per section.
    references : vtkPolyData or vtkMultiBlockDataSet, optional
        The sections' outlines in a frame that did not move (block-face
        photographs), given the same way: a section with one in its plane
        is registered onto it instead of onto its neighbour.
    stack_options, loft_options : dict, optional
        Property values of the two filters (``{"Drift": "trend"}``,
        ``{"Method": "ruled"}``).

    Returns
    -------
    StackResult

    Raises
    ------
    ValueError
        A bad option, naming the property, or a filter's error message.
    """
    # Both option sets are checked before the (long) registration runs.
    registration, loft = _stack.StackRegistration(), _loft.LoftSections()
    _apply(registration, stack_options or {})
    _apply(loft, loft_options or {})
    blocks = split_sections(stack) if isinstance(stack, vtkPolyData) else stack
    registration.SetInputDataObject(0, blocks)
    if references is not None:
        faces = split_sections(references) if isinstance(references, vtkPolyData) else references
        registration.SetInputDataObject(1, faces)
    messages = _quiet(registration)
    registration.update_or_raise()
    loft.SetInputConnection(registration.GetOutputPort(0))
    messages += _quiet(loft)
    loft.update_or_raise()
    sections, structures, surface = vtkTable(), vtkTable(), vtkPolyData()
    sections.ShallowCopy(registration.GetOutputDataObject(1))
    structures.ShallowCopy(loft.GetOutputDataObject(1))
    surface.ShallowCopy(loft.GetOutputDataObject(0))
    blocks = vtkMultiBlockDataSet()
    blocks.ShallowCopy(registration.GetOutputDataObject(0))
    return StackResult(merge_sections(blocks), surface, sections, structures, messages, blocks)


def error_text(exc: BaseException) -> str:
    """The message to show a user for `exc` (a filter error stands alone)."""
    if isinstance(exc, FilterError | ValueError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


# ---- section images -> an aligned volume ---------------------------------------------------


def _axial_axes(ijk_to_ras) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(signs, spacing, origin)`` of an axis-aligned IJK -> RAS matrix (i: R or L, j: A or P, k: S)."""
    m = np.asarray(ijk_to_ras, dtype=float)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        msg = f"ijk_to_ras must be a finite 4x4 matrix, got shape {m.shape}"
        raise ValueError(msg)
    linear = m[:3, :3]
    diagonal = np.diag(linear)
    if not np.allclose(linear - np.diag(diagonal), 0.0, atol=1e-9 * max(1.0, np.abs(linear).max())) \
            or np.any(diagonal == 0) or diagonal[2] <= 0:
        msg = ("the section volume must be axial and axis-aligned: IJK -> RAS with i along R (or L), "
               "j along A (or P) and k along S, slices S = const in increasing order; got the "
               f"directions {np.round(linear, 6).tolist()} (resample the volume first)")
        raise ValueError(msg)
    return np.sign(diagonal), np.abs(diagonal), m[:3, 3].copy()


def volume_sections(array, ijk_to_ras, section_z, *, name: str = "Scalars"):
    """The slices of a Slicer volume holding the unaligned stack, as the section images of the filters.

    Parameters
    ----------
    array : (slices, rows, columns) or (slices, rows, columns, components) array_like
        The volume's voxels as ``slicer.util.arrayFromVolume`` gives them (``[k, j, i]``).
    ijk_to_ras : (4, 4) array_like
        The volume's ``GetIJKToRASMatrix``: axis-aligned, slices axial
        (S = const); i and j may run towards L and P (a volume read from an
        LPS file): those slices are flipped so every pixel keeps its RAS place.
    section_z : sequence of float
        The S of each section of the stack, in the aligned stack's block order.
    name : str
        The point array name of the images.

    Returns
    -------
    images : vtkMultiBlockDataSet
        One 2D ``vtkImageData`` per section (RAS x, y; origin and positive spacing).
    unused : list of int
        Slices that no section lies on (not resampled).

    Raises
    ------
    ValueError
        An oblique volume; a section with no slice within ``SLICE_TOLERANCE``
        slice spacings of its z (naming the sections and the slices' range).

    Examples
    --------
    A volume read from LPS (i towards L): its slices come back with x increasing.

    >>> voxels = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    >>> lps = np.diag([-0.5, -0.5, 2.0, 1.0])
    >>> images, unused = volume_sections(voxels, lps, [0.0, 2.0])
    >>> first = images.GetBlock(0)
    >>> first.GetOrigin(), first.GetSpacing(), unused
    ((-1.0, -0.5, 0.0), (0.5, 0.5, 1.0), [])
    >>> numpy_support.vtk_to_numpy(first.GetPointData().GetScalars()).tolist()
    [5, 4, 3, 2, 1, 0]
    """
    voxels = np.asarray(array)
    if voxels.ndim not in (3, 4):
        msg = f"the section volume must be (slices, rows, columns[, components]), got shape {voxels.shape}"
        raise ValueError(msg)
    signs, spacing, origin = _axial_axes(ijk_to_ras)
    slices, rows, cols = voxels.shape[:3]
    s_of_slice = origin[2] + spacing[2] * np.arange(slices)
    z = np.asarray(section_z, dtype=float).ravel()
    nearest = np.clip(np.round((z - origin[2]) / spacing[2]).astype(int), 0, slices - 1)
    off = np.abs(s_of_slice[nearest] - z) > SLICE_TOLERANCE * spacing[2]
    if np.any(off):
        missing = ", ".join(f"{k} (S {z[k]:g})" for k in np.flatnonzero(off)[:10])
        msg = (f"sections {missing} have no slice of the section volume at their S: its {slices} "
               f"slices run from S {s_of_slice[0]:g} to {s_of_slice[-1]:g} every {spacing[2]:g}")
        raise ValueError(msg)
    images = vtkMultiBlockDataSet()
    for k, slice_index in enumerate(nearest):
        pixels = voxels[slice_index]
        x0, y0 = origin[0], origin[1]
        if signs[0] < 0:  # i runs towards L: the last column is the smallest R
            pixels, x0 = pixels[:, ::-1], origin[0] - (cols - 1) * spacing[0]
        if signs[1] < 0:
            pixels, y0 = pixels[::-1], origin[1] - (rows - 1) * spacing[1]
        image = vtkImageData()
        image.SetDimensions(cols, rows, 1)
        image.SetSpacing(spacing[0], spacing[1], 1.0)
        image.SetOrigin(x0, y0, 0.0)
        values = np.ascontiguousarray(pixels).reshape(rows * cols, -1)
        scalars = numpy_support.numpy_to_vtk(values[:, 0] if values.shape[1] == 1 else values, deep=True)
        scalars.SetName(name)
        image.GetPointData().SetScalars(scalars)
        images.SetBlock(k, image)
        images.GetMetaData(k).Set(vtkMultiBlockDataSet.NAME(), f"section_{k:03d}")
    unused = sorted(set(range(slices)) - set(nearest.tolist()))
    return images, unused


@dataclass(frozen=True)
class VolumeResult:
    """What :func:`resample_stack` returns: the aligned volume as a Slicer volume node holds it.

    Attributes
    ----------
    image : vtkImageData
        The voxels with origin (0, 0, 0) and spacing (1, 1, 1), as a volume
        node's image data (the geometry lives in the node).
    ijk_to_ras : vtkMatrix4x4
        For ``SetIJKToRASMatrix``: the output spacing on the diagonal (i along
        R, j along A, k along S) and the RAS position of voxel (0, 0, 0).
    labels : bool
        True: a label map (resampled nearest): a ``vtkMRMLLabelMapVolumeNode``
        or a segmentation; False: a ``vtkMRMLScalarVolumeNode``.
    messages : list of str
        The filter's warnings (sections without an image, unused slices).
    """

    image: object
    ijk_to_ras: vtkMatrix4x4
    labels: bool
    messages: list

    @property
    def array(self) -> np.ndarray:
        """The voxels as ``[k, j, i]`` (``slicer.util.updateVolumeFromArray`` order)."""
        nx, ny, nz = self.image.GetDimensions()
        values = numpy_support.vtk_to_numpy(self.image.GetPointData().GetScalars())
        return values.reshape((nz, ny, nx, *values.shape[1:]))


def resample_stack(aligned_blocks, array, ijk_to_ras, *, labels: bool = False,
                   transform: str = DEFAULT_IMAGE_TRANSFORM, interpolation: str = "linear",
                   background: float = 0.0, box=None) -> VolumeResult:
    """Resample a volume of unaligned section images with a registered stack: ``ResampleSections``.

    Parameters
    ----------
    aligned_blocks : vtkMultiBlockDataSet
        The aligned stack (:attr:`StackResult.aligned_blocks`), RAS.
    array, ijk_to_ras
        The section volume's voxels ``[k, j, i]`` and IJK -> RAS matrix
        (:func:`volume_sections`); each section takes the slice at its S.
    labels : bool
        A label map: resampled nearest, never blended.
    transform : {"rigid", "stored", "deformation"}
        What each slice is pulled through (``ResampleSections.Transform``).
    interpolation : {"linear", "nearest", "cubic"}
        For intensities (ignored with `labels`).
    background : float
        Value outside the images.
    box : (6,) sequence, optional
        R, A, S bounds to cover (xmin, xmax, ymin, ymax, zmin, zmax); default
        every aligned slice.

    Returns
    -------
    VolumeResult

    Raises
    ------
    ValueError
        A bad option (naming it), an oblique volume, a section without a slice,
        or the filter's error message.
    """
    sections = _leaves(aligned_blocks)
    z = []
    for position, block in enumerate(sections):
        if block is None or not block.GetNumberOfPoints():
            msg = f"aligned section {position} has no points: its S is unknown"
            raise ValueError(msg)
        z.append(float(numpy_support.vtk_to_numpy(block.GetPoints().GetData())[:, 2].mean()))
    images, unused = volume_sections(array, ijk_to_ras, z)
    algorithm = _resample.ResampleSections()
    _apply(algorithm, {"Labels": bool(labels), "Transform": transform, "Interpolation": interpolation,
                       "Background": background})
    if box is not None:
        _apply(algorithm, {"Box": tuple(box)})
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, aligned_blocks)
    messages = _quiet(algorithm)
    algorithm.update_or_raise()
    if unused:
        messages.append(f"slices {', '.join(map(str, unused[:10]))} of the section volume lie on no "
                        "section of the stack: not resampled")
    volume = algorithm.GetOutputDataObject(0)
    matrix = vtkMatrix4x4()
    for axis in range(3):
        matrix.SetElement(axis, axis, volume.GetSpacing()[axis])
        matrix.SetElement(axis, 3, volume.GetOrigin()[axis])
    image = vtkImageData()
    image.ShallowCopy(volume)
    image.SetOrigin(0.0, 0.0, 0.0)
    image.SetSpacing(1.0, 1.0, 1.0)
    return VolumeResult(image, matrix, bool(labels), messages)
