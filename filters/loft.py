"""LoftSections: an aligned stack of sections -> a closed 3D surface.

The VTK face of :mod:`sectiontps.loft`. Input: a ``vtkMultiBlockDataSet`` (or
``vtkPartitionedDataSetCollection``) with one ``vtkPolyData`` leaf per section,
as :class:`~sectiontps.filters.StackRegistration` writes it; each contour is a
polyline or polygon cell; a cell array (default ``StructureName``, string or
integer) tells the structures apart. Output 0: the surface (triangles, point
``Normals`` facing outwards, cell array ``StructureId``, field data with the
measurements and ``StructureName`` indexed by ``StructureId``); output 1: a
``vtkTable``, one row per structure. The implicit method sizes its grid to
each structure, so small and thin ones keep their volume (``VolumeRatio``
within 3 % of ``CavalieriVolume`` on 3 sections or more); ``StructureFlags``
says which structures are on fewer sections, overlap or were coarsened.
:mod:`sectiontps.filters.export` writes the surface per structure (STL, OBJ,
PLY, glTF).
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import (
    vtkCellArray,
    vtkDataObject,
    vtkDataObjectTree,
    vtkImageData,
    vtkPolyData,
    vtkTable,
)
from vtkmodules.vtkFiltersCore import (
    vtkAppendPolyData,
    vtkFlyingEdges3D,
    vtkImplicitPolyDataDistance,
    vtkMassProperties,
    vtkPolyDataNormals,
)

from sectiontps import loft
from sectiontps.contours import numbered

from .base import (
    FilterError,
    InputPort,
    SectionAlgorithm,
    check_bool,
    check_choice,
    check_number,
    keyword_option,
    plane_z,
)
from .convert import (
    array_from_numpy,
    composite_leaves,
    contour_cells,
    points_from_numpy,
    points_to_numpy,
    string_array,
)
from .plain import polydata_arrays, polydata_from_arrays

__all__ = ["FLAGS", "METHODS", "LoftSections", "LoftSectionsWarning", "loft_sections"]

#: Lofting methods: ``implicit`` (signed distance + flying edges), ``ruled``.
METHODS = ("implicit", "ruled")
#: Name used for the one structure when contours are not told apart.
ALL = "all"
#: Values of the ``StructureFlags`` field data, one structure's joined by commas:
#: ``few-sections`` (traced on fewer than 3 sections: a slab, not a shape),
#: ``no-surface`` (nothing lofted), ``grid-coarsened`` (the implicit grid was
#: coarsened to fit the memory budget, or given fewer z planes than asked),
#: ``overlapping-traces`` (traces of the structure overlap on a section: the
#: loft takes their union, ``CavalieriVolume`` the sum of their areas).
FLAGS = ("few-sections", "no-surface", "grid-coarsened", "overlapping-traces")
#: Fewest sections a structure needs for a lofted shape rather than slabs.
MIN_SECTIONS = 3
#: Most contour points per structure measured for ``MaxContourDistance`` (evenly picked).
MEASURED_POINTS = 5_000


class LoftSectionsWarning(UserWarning):
    """A warning of :class:`LoftSections`, re-raised by :func:`loft_sections`."""


class LoftSections(SectionAlgorithm):
    """Loft an aligned stack of section contours into a closed surface.

    Input port 0: the aligned stack (``vtkMultiBlockDataSet`` or
    ``vtkPartitionedDataSetCollection``), one ``vtkPolyData`` per section.
    Sections lie in planes z = const; their z is the position (or
    ``Spacing`` times the block's index). Sections out of z order are
    sorted (warning); two sections at one z are an error; a section without
    any contour is kept in the report and lofted across.

    Input array 0 (``SetInputArrayToProcess(0, 0, 0, CELLS, name)``, default
    ``StructureName``): the cell array naming each contour's structure;
    with ``PerStructure`` on, each structure gets its own closed surface.

    Output 0 (``vtkPolyData``): the triangles of every structure's surface,
    point array ``Normals`` (outwards), cell array ``StructureId`` (row of
    the table); field data ``StructureName`` (indexed by ``StructureId``),
    ``Volume``, ``CavalieriVolume`` (section areas x their slabs, see
    :func:`sectiontps.loft.cavalieri_volume`), ``SurfaceArea``,
    ``MaxContourDistance``, ``MeanContourDistance``, ``VolumeRatio``
    (``Volume / CavalieriVolume``), ``GridSpacing`` and ``GridZSpacing``
    (the implicit grid's steps, the coarsest of its pieces'; 0 for ruled),
    ``Sections`` (how many sections hold the structure), ``Pieces`` (parts
    that do not meet, each lofted on its own grid,
    :func:`sectiontps.loft.separate_pieces`), ``StructureFlags`` (comma-separated
    reasons, see :data:`FLAGS`; empty when none), one value per
    structure, then ``Method`` and ``Warnings``. Output 1 (``vtkTable``): one
    row per structure with those columns plus ``Contours``, ``Triangles``.

    Properties: ``Method`` ("implicit" | "ruled"), ``PerStructure`` (bool),
    ``GridSpacing`` (implicit grid step in-plane, one for every structure; 0:
    each structure its own, :func:`sectiontps.loft.grid_spacing`),
    ``Resolution`` (128 cells along each structure's larger side),
    ``CellsAcross`` (12 cells at least across the median width of its
    contours), ``PreserveArea`` (True: the planes between two sections
    keep the linear interpolation of their areas, so the volume is the
    Cavalieri estimate; False: plain interpolation of distances, which
    shrinks shapes that move or change size between sections), ``GridZSpacing``
    (implicit grid step along z; 0: automatic, the
    section spacing or a fraction of it where shapes change between
    sections), ``Spacing`` (the sections' z-spacing, as
    :class:`~sectiontps.filters.stack.StackRegistration`'s; 0: z from the
    points), ``RingPoints``
    (ruled points per ring; 0: the most any contour of the tube has).
    The names follow the output's fields and the options model
    (:data:`sectiontps.options.OPTIONS`): ``Spacing`` is the section
    spacing in every filter; the old ``SectionSpacing`` and ``ZSpacing`` are
    refused naming ``Spacing`` and ``GridZSpacing``;
    ``Executor`` (Python only, :meth:`SetExecutor`) lofts the structures
    side by side.

    Notes
    -----
    The mathematics is in :mod:`sectiontps.loft`. ``implicit``: per-section
    signed distance on a grid sized to each structure, linear along z with
    the areas kept (:func:`sectiontps.loft.signed_distance_stack`),
    ``vtkFlyingEdges3D`` at level 0, then ``vtkPolyDataNormals``
    (consistent, auto-oriented outwards). Its caps lie half a section
    spacing beyond the end contours (each section is a slab), so its volume
    is comparable with ``CavalieriVolume``: on a structure traced on 3
    sections or more it comes within 3 % of it. A structure on 1 or 2
    sections is flagged ``few-sections``: its surface is a slab per section.
    ``ruled``: triangle bands between paired contours, ends triangulated on
    the end contours; use ``implicit`` where structures branch.
    ``MaxContourDistance`` is the largest distance from an input contour
    point to its structure's surface (``vtkImplicitPolyDataDistance``; at
    most :data:`MEASURED_POINTS` points per structure, every k-th).

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> def ring(z):   # one closed polyline cell
    ...     points = np.column_stack([10 * np.cos(t), 10 * np.sin(t), np.full(90, z)])
    ...     return pv.PolyData(points, lines=np.r_[91, np.arange(90), 0])
    >>> stack = pv.MultiBlock([ring(z) for z in (0.0, 2.0, 4.0)])
    >>> algorithm = LoftSections()
    >>> algorithm.SetInputDataObject(0, stack)
    >>> algorithm.SetMethod("ruled")
    >>> algorithm.Update()
    True
    >>> volume = algorithm.GetOutput().GetFieldData().GetArray("Volume").GetValue(0)
    >>> round(volume / (np.pi * 100 * 4), 3)
    0.999
    """

    def __init__(self):
        super().__init__(
            inputs=[InputPort("aligned stack", data_type="vtkDataObjectTree")],
            outputs=["vtkPolyData", "vtkTable"],
        )
        self.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, "StructureName")
        self._method = "implicit"
        self._per_structure = True
        self._grid_spacing = 0.0
        self._resolution = loft.RESOLUTION
        self._cells_across = float(loft.CELLS_ACROSS)
        self._preserve_area = True
        self._grid_z_spacing = 0.0
        self._spacing = 0.0
        self._ring_points = 0
        self._executor = None

    # ---- properties ------------------------------------------------------------

    def SetMethod(self, value):
        self.set_property("_method", check_choice("Method", value, METHODS))

    def GetMethod(self):
        return self._method

    def SetPerStructure(self, value):
        self.set_property("_per_structure", check_bool("PerStructure", value))

    def GetPerStructure(self):
        return self._per_structure

    def SetGridSpacing(self, value):
        """The implicit grid's in-plane step; 0: each structure its own."""
        self.set_property("_grid_spacing", check_number("GridSpacing", value, minimum=0))

    def GetGridSpacing(self):
        return self._grid_spacing

    def SetResolution(self, value):
        self.set_property("_resolution", check_number("Resolution", value, minimum=2, integer=True))

    def GetResolution(self):
        return self._resolution

    def SetCellsAcross(self, value):
        value = check_number("CellsAcross", value, minimum=0)
        if value == 0:
            msg = "CellsAcross must be a positive number, got 0"
            raise ValueError(msg)
        self.set_property("_cells_across", float(value))

    def GetCellsAcross(self):
        return self._cells_across

    def SetPreserveArea(self, value):
        self.set_property("_preserve_area", check_bool("PreserveArea", value))

    def GetPreserveArea(self):
        return self._preserve_area

    def SetGridZSpacing(self, value):
        """The implicit grid's step along z; 0: automatic."""
        self.set_property("_grid_z_spacing", check_number("GridZSpacing", value, minimum=0))

    def GetGridZSpacing(self):
        return self._grid_z_spacing

    def SetSpacing(self, value):
        """The sections' z-spacing (section k at z = k x Spacing); 0: z from the points."""
        self.set_option("spacing", value)

    def GetSpacing(self):
        return self._spacing

    def SetSectionSpacing(self, value):
        """Refused: renamed ``Spacing`` (the section spacing, as in the stack filter)."""
        msg = ("SectionSpacing was renamed Spacing (the sections' z-spacing, as in Stack "
               "Registration); the implicit grid's steps are GridSpacing and GridZSpacing")
        raise TypeError(msg)

    def SetZSpacing(self, value):
        """Refused: renamed ``GridZSpacing`` (the implicit grid's step along z)."""
        msg = "ZSpacing was renamed GridZSpacing (the implicit grid's step along z)"
        raise TypeError(msg)

    def SetRingPoints(self, value):
        value = check_number("RingPoints", value, minimum=0, integer=True)
        if 0 < value < 3:
            msg = f"RingPoints must be 0 (automatic) or at least 3, got {value}"
            raise ValueError(msg)
        self.set_property("_ring_points", value)

    def GetRingPoints(self):
        return self._ring_points

    def SetExecutor(self, executor):
        """Loft the structures on a ``concurrent.futures.Executor`` (None: here); Python only.

        Each structure is lofted on its own (plain arrays go to the
        workers and come back), with the same code and so the same surface.
        """
        if self._executor is not executor:
            self._executor = executor
            self.Modified()

    def GetExecutor(self):
        return self._executor

    def GetOutput(self, port: int = 0):
        return self.GetOutputDataObject(port)

    # ---- execution -------------------------------------------------------------

    def RequestData(self, request, inInfo, outInfo):
        stack = self.input_data(inInfo, 0)
        notes: list[str] = []
        sections = self._read_sections(stack, notes)
        names, per_structure = self._structures(sections)
        z = np.array([s.z for s in sections])
        jobs = []
        for name in names:
            contours = [[c for c, n in zip(s.contours, s.names, strict=True) if n == name] for s in sections]
            overlapping = [s.label for s, c in zip(sections, contours, strict=True) if _overlap(c)]
            jobs.append((contours, overlapping))
        options = self._options()
        results = self._loft_all(names, jobs, z, options)
        surfaces, rows = [], []
        for sid, (name, (_, overlapping), (surface, structure_notes, row)) in enumerate(
            zip(names, jobs, results, strict=True)
        ):
            if overlapping:
                structure_notes.append(
                    f"traces overlap on {len(overlapping)} sections ({', '.join(overlapping[:5])}"
                    f"{', ...' if len(overlapping) > 5 else ''}): lofted as their union, while "
                    "CavalieriVolume, the sum of trace areas, counts each overlap twice"
                )
            notes.extend(f"{name}: {note}" if per_structure else note for note in structure_notes)
            rows.append(row)
            _label_cells(surface, sid)
            surfaces.append(surface)
        for note in notes:
            self.warning(note)
        output = _append(surfaces)
        _attach_field_data(output, rows, self._method, notes)
        self.output_data(outInfo, 0).ShallowCopy(output)
        self.output_data(outInfo, 1).ShallowCopy(_table(rows, self._method))
        return 1

    def _options(self) -> _Options:
        return _Options(
            method=self._method,
            spacing=self._grid_spacing,
            resolution=self._resolution,
            cells_across=self._cells_across,
            preserve_area=self._preserve_area,
            z_spacing=self._grid_z_spacing,
            ring_points=self._ring_points,
        )

    def _loft_all(self, names, jobs, z, options) -> list[tuple[vtkPolyData, list[str], dict]]:
        """``(surface, notes, row)`` per structure: here, or on the executor when there are several.

        The executor gets and returns plain arrays (:func:`_loft_job`); each
        structure runs the same code as here, so the surfaces are the same.
        """
        if self._executor is None or len(names) < 2:
            results = []
            for sid, (name, (contours, overlapping)) in enumerate(zip(names, jobs, strict=True)):
                stages = (sid / len(names), (sid + 1) / len(names))
                surface, notes, grid = _loft(contours, z, options, self.progress, stages)
                row = _measure(surface, contours, z, name, grid, bool(overlapping))
                results.append((surface, notes, row))
            return results
        report = self.progress(0.0, 1.0, "Lofting structures")
        futures = [
            self._executor.submit(_loft_job, contours, z, name, bool(overlapping), options)
            for name, (contours, overlapping) in zip(names, jobs, strict=True)
        ]
        results = []
        try:
            for done, future in enumerate(futures):
                arrays, notes, row = future.result()
                results.append((polydata_from_arrays(arrays), notes, row))
                report((done + 1) / len(futures))
        finally:
            for future in futures:
                future.cancel()
        return results

    def _read_sections(self, stack, notes) -> list[_Section]:
        leaves = composite_leaves(stack)
        if not leaves:
            msg = "the stack has no sections (no vtkPolyData blocks)"
            raise FilterError(msg)
        sections, empty = [], []
        for index, (label, data) in enumerate(leaves):
            what = f"section {index} ({label})"
            if data is None or data.GetNumberOfCells() == 0:
                empty.append(index)
                continue
            if not isinstance(data, vtkPolyData):
                msg = f"{what} is a {data.GetClassName()}; sections must be vtkPolyData"
                raise FilterError(msg)
            points = points_to_numpy(data, what)
            loops, cells = _contours(data, points, what)
            if not loops:
                empty.append(index)
                continue
            z = self._section_z(points, index, what)
            names = self._cell_names(data) if self._per_structure else None
            sections.append(_Section(index, label, z, loops, _names(names, cells)))
        if empty:
            one = len(empty) == 1
            notes.append(
                f"{numbered('section', empty, verb=('has', 'have'))} no contour; "
                f"{'it is' if one else 'they are'} kept in the stack and lofted across"
            )
        if not sections:
            msg = f"none of the {len(leaves)} sections has a contour; there is nothing to loft"
            raise FilterError(msg)
        if len(sections) == 1:
            only = sections[0]
            msg = f"only section {only.index} ({only.label}) has contours; lofting needs two sections or more"
            raise FilterError(msg)
        return _in_z_order(sections, notes)

    def _cell_names(self, data):
        """Values of the structure array (input array 0), or None if absent."""
        return self.input_array(0, data, required=False)[1]

    def _section_z(self, points, index, what) -> float:
        if self._spacing > 0:
            return index * self._spacing
        return plane_z(points, what, "Spacing")

    def _structures(self, sections) -> tuple[list, bool]:
        names = list(dict.fromkeys(n for s in sections for n in s.names))
        return names, names != [ALL]



@dataclass(frozen=True)
class _Options:
    """The lofting properties of :class:`LoftSections` (plain values: they go to worker processes)."""

    method: str
    spacing: float
    resolution: int
    cells_across: float
    preserve_area: bool
    z_spacing: float
    ring_points: int


def _no_progress(start: float = 0.0, stop: float = 1.0, text: str | None = None):
    """A ``SectionAlgorithm.progress`` stand-in for a worker process: reports nothing."""
    return None


def _loft_job(contours, z, name, overlapping, options) -> tuple[dict, list[str], dict]:
    """One structure lofted and measured, for an executor: ``(surface arrays, notes, row)``.

    Takes and returns plain arrays (:func:`sectiontps.filters.plain.polydata_arrays`), no VTK object.
    """
    surface, notes, grid = _loft(contours, z, options, _no_progress, (0.0, 1.0))
    row = _measure(surface, contours, z, name, grid, overlapping)
    return polydata_arrays(surface), notes, row


def _loft(contours, z, options, progress, stages) -> tuple[vtkPolyData, list[str], tuple]:
    """One structure's surface, its notes and its grid ``(in-plane step, z step, pieces, coarsened)``.

    ``progress(start, stop, text)`` makes the core's progress callbacks
    (:meth:`SectionAlgorithm.progress`), ``stages`` the share of the
    filter's progress that this structure takes.
    """
    start, stop = stages
    if options.method == "ruled":
        result = loft.loft_ruled(
            contours,
            z,
            count=options.ring_points or None,
            progress=progress(start, stop, "Ruled lofting"),
        )
        if len(result.mesh.triangles) == 0:
            return vtkPolyData(), list(result.warnings), (0.0, 0.0, 1, False)
        mesh = _polydata(result.mesh.points, result.mesh.triangles)
        return _normals(mesh, auto_orient=False), list(result.warnings), (0.0, 0.0, 1, False)
    # Pieces that do not meet get a grid each, sized to them, not to their spread.
    pieces = loft.separate_pieces(contours)
    surfaces, notes, steps = [], [], []
    for k, piece in enumerate(pieces):
        span = stop - start
        stage = (start + span * k / len(pieces), start + span * (k + 1) / len(pieces))
        surface, field = _implicit_piece(piece, z, options, progress, stage)
        where = f"piece {k + 1} of {len(pieces)}: " if len(pieces) > 1 else ""
        notes.extend(where + note for note in field.notes)
        steps.append((float(field.spacing[0]), float(field.spacing[2])))
        if surface.GetNumberOfCells() == 0:
            notes.append(
                f"{where}its contours are smaller than the grid spacing {field.spacing[0]:g}; no surface"
            )
        else:
            surfaces.append(surface)
    grid = (max(h for h, _ in steps), max(dz for _, dz in steps), len(pieces), any(notes))
    done = progress(start, stop)
    if done is not None:
        done(1.0)
    if not surfaces:
        return vtkPolyData(), notes, grid
    return _normals(_append(surfaces), auto_orient=True), notes, grid


def _implicit_piece(contours, z, options, progress, stage):
    """Flying edges of one piece's signed distance, and the field's description."""
    start, stop = stage
    present = [i for i, c in enumerate(contours) if c]
    # The grid spans only the sections holding the piece (and their
    # neighbours, where the surface closes).
    first, last = max(present[0] - 1, 0), min(present[-1] + 1, len(z) - 1)
    contours, z = contours[first : last + 1], z[first : last + 1]
    # An oblique piece is lofted in a frame that follows it (a compact grid).
    offsets = loft.path_offsets(contours, z)
    field = loft.signed_distance_stack(
        [[c - offsets[i] for c in section] for i, section in enumerate(contours)],
        z,
        spacing=options.spacing or None,
        resolution=options.resolution,
        cells_across=options.cells_across,
        z_spacing=options.z_spacing or None,
        preserve_area=options.preserve_area,
        progress=progress(start, start + 0.8 * (stop - start), "Signed distance"),
    )
    image = vtkImageData()
    image.SetDimensions(*field.dimensions)
    image.SetOrigin(*field.origin)
    image.SetSpacing(*field.spacing)
    image.GetPointData().SetScalars(array_from_numpy(field.values.ravel(), "SignedDistance"))
    contour = vtkFlyingEdges3D()
    contour.SetInputData(image)
    contour.SetValue(0, 0.0)
    contour.ComputeNormalsOff()
    contour.ComputeGradientsOff()
    contour.ComputeScalarsOff()
    contour.Update()
    surface = vtkPolyData()
    surface.ShallowCopy(contour.GetOutput())
    if surface.GetNumberOfPoints() and np.any(offsets):
        moved = loft.follow_path(points_to_numpy(surface, "the lofted surface"), z, offsets)
        surface.SetPoints(points_from_numpy(moved))
    return surface, field


@dataclass(frozen=True)
class _Section:
    index: int  # block position in the input
    label: str  # block name, for messages
    z: float
    contours: list  # (m, 2) arrays
    names: list  # structure of each contour


def _contours(data: vtkPolyData, points: np.ndarray, what: str):
    """Closed contours ``(m, 2)`` of polyline and polygon cells, with their cell ids."""
    if data.GetNumberOfStrips():
        msg = f"{what} has triangle strips; contours must be polyline or polygon cells"
        raise FilterError(msg)
    loops, cells = [], []
    for cell, ids in contour_cells(data):
        if len(ids) < 3:
            msg = f"{what}: contour cell {cell} has {len(ids)} points; a contour needs at least 3"
            raise FilterError(msg)
        loops.append(points[ids, :2])
        cells.append(cell)
    return loops, cells


def _names(values, cells) -> list[str]:
    if values is None:
        return [ALL] * len(cells)
    values = np.asarray(values)
    return [str(v.item() if hasattr(v, "item") else v) for v in values[cells]]


def _in_z_order(sections, notes):
    z = np.array([s.z for s in sections])
    order = np.argsort(z, kind="stable")
    if np.any(np.diff(order) < 0):
        notes.append("sections were not in z order; they are lofted sorted by z")
    sections = [sections[i] for i in order]
    for a, b in itertools.pairwise(sections):
        if b.z - a.z <= 1e-9 * max(1.0, abs(a.z)):
            msg = (
                f"sections {a.index} ({a.label}) and {b.index} ({b.label}) are both at "
                f"z = {a.z:g}; every section needs its own position"
            )
            raise FilterError(msg)
    return sections


def _polydata(points, triangles) -> vtkPolyData:
    poly = vtkPolyData()
    poly.SetPoints(points_from_numpy(points))
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(triangles) + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_support.numpy_to_vtk(offsets, deep=True),
        numpy_support.numpy_to_vtk(np.ascontiguousarray(triangles.ravel(), dtype=np.int64), deep=True),
    )
    poly.SetPolys(cells)
    return poly


def _normals(surface, *, auto_orient: bool) -> vtkPolyData:
    normals = vtkPolyDataNormals()
    normals.SetInputData(surface)
    normals.ComputePointNormalsOn()
    normals.ComputeCellNormalsOff()
    normals.SplittingOff()
    normals.ConsistencyOn()
    # Flying edges' triangle winding follows the scalar gradient, not "out":
    # auto-orientation makes every closed region face outwards.
    normals.SetAutoOrientNormals(auto_orient)
    normals.Update()
    out = vtkPolyData()
    out.ShallowCopy(normals.GetOutput())
    return out


def _overlap(contours) -> bool:
    return len(contours) > 1 and bool(loft.nesting(contours)[1])


def _measure(surface, contours, z, name, grid, overlapping) -> dict:
    points = np.vstack(
        [
            np.column_stack([c, np.full(len(c), zi)])
            for section, zi in zip(contours, z, strict=True)
            for c in section
        ]
    )
    sections = sum(1 for c in contours if c)
    flags = [
        flag
        for flag, on in zip(
            FLAGS,
            (sections < MIN_SECTIONS, surface.GetNumberOfCells() == 0, grid[3], overlapping),
            strict=True,
        )
        if on
    ]
    row = {
        "StructureName": name,
        "Sections": sections,
        "Contours": sum(len(c) for c in contours),
        "Triangles": surface.GetNumberOfCells(),
        "Volume": 0.0,
        "CavalieriVolume": loft.cavalieri_volume(contours, z),
        "SurfaceArea": 0.0,
        "MaxContourDistance": 0.0,
        "MeanContourDistance": 0.0,
        "VolumeRatio": 0.0,
        "GridSpacing": grid[0],
        "GridZSpacing": grid[1],
        "Pieces": grid[2],
        "StructureFlags": ",".join(flags),
    }
    if surface.GetNumberOfCells() == 0:
        return row
    mass = vtkMassProperties()
    mass.SetInputData(surface)
    mass.Update()
    # Every contour point of a long series would cost more than the loft.
    points = points[:: -(-len(points) // MEASURED_POINTS)]
    distance = vtkImplicitPolyDataDistance()
    distance.SetInput(surface)
    values = numpy_support.numpy_to_vtk(np.zeros(len(points)), deep=True)
    distance.FunctionValue(numpy_support.numpy_to_vtk(points, deep=True), values)
    gaps = np.abs(numpy_support.vtk_to_numpy(values))
    volume = float(mass.GetVolume())
    row.update(
        Volume=volume,
        VolumeRatio=volume / row["CavalieriVolume"] if row["CavalieriVolume"] > 0 else 0.0,
        SurfaceArea=float(mass.GetSurfaceArea()),
        MaxContourDistance=float(gaps.max()),
        MeanContourDistance=float(gaps.mean()),
    )
    return row


def _label_cells(surface, sid: int) -> None:
    # One int per triangle; the names are in the field data (a string per
    # triangle would cost more than the lofting).
    count = surface.GetNumberOfCells()
    surface.GetCellData().AddArray(array_from_numpy(np.full(count, sid, np.int64), "StructureId"))


def _append(surfaces) -> vtkPolyData:
    append = vtkAppendPolyData()
    for surface in surfaces:
        if surface.GetNumberOfCells():
            append.AddInputData(surface)
    if append.GetNumberOfInputConnections(0) == 0:
        msg = "lofting produced no surface for any structure"
        raise FilterError(msg)
    append.Update()
    out = vtkPolyData()
    out.ShallowCopy(append.GetOutput())
    return out


_NUMBERS = (
    "Volume",
    "CavalieriVolume",
    "SurfaceArea",
    "MaxContourDistance",
    "MeanContourDistance",
    "VolumeRatio",
    "GridSpacing",
    "GridZSpacing",
)
_COUNTS = ("Sections", "Pieces", "Contours", "Triangles")


def _attach_field_data(output, rows, method, notes) -> None:
    field = output.GetFieldData()
    field.AddArray(string_array("StructureName", [r["StructureName"] for r in rows]))
    for key in _NUMBERS:
        field.AddArray(array_from_numpy(np.array([r[key] for r in rows], dtype=float), key))
    for key in ("Sections", "Pieces"):
        field.AddArray(array_from_numpy(np.array([r[key] for r in rows], dtype=np.int64), key))
    field.AddArray(string_array("StructureFlags", [r["StructureFlags"] for r in rows]))
    field.AddArray(string_array("Method", [method]))
    field.AddArray(string_array("Warnings", notes))


def _table(rows, method) -> vtkTable:
    table = vtkTable()
    table.AddColumn(string_array("StructureName", [r["StructureName"] for r in rows]))
    for key in _NUMBERS:
        table.AddColumn(array_from_numpy(np.array([r[key] for r in rows], dtype=float), key))
    for key in _COUNTS:
        table.AddColumn(array_from_numpy(np.array([r[key] for r in rows], dtype=np.int64), key))
    table.AddColumn(string_array("StructureFlags", [r["StructureFlags"] for r in rows]))
    table.AddColumn(string_array("Method", [method] * len(rows)))
    return table


# ---- pyvista helper -------------------------------------------------------------


def loft_sections(
    stack,
    *,
    method: str = "implicit",
    per_structure: bool = True,
    structure_array: str = "StructureName",
    grid_spacing: float = 0.0,
    resolution: int = 128,
    cells_across: float = 12.0,
    preserve_area: bool = True,
    grid_z_spacing: float = 0.0,
    spacing: float | None = None,
    ring_points: int = 0,
    progress_bar: bool = False,
    executor=None,
    **renamed,
):
    """Loft an aligned stack into a closed surface through :class:`LoftSections`.

    Parameters
    ----------
    stack : pyvista.MultiBlock, vtkMultiBlockDataSet or list of pyvista.PolyData
        One section per block, contours as polyline or polygon cells.
    method : {"implicit", "ruled"}, default: "implicit"
    per_structure : bool, default: True
        One surface per value of `structure_array`.
    structure_array : str, default: "StructureName"
        Cell array (string or integer) naming each contour's structure.
    grid_spacing, resolution, cells_across, preserve_area, grid_z_spacing, ring_points : optional
        As the filter's properties; 0 means automatic.
    spacing : float, optional
        The sections' z-spacing (section k at z = k x spacing), as in
        :func:`sectiontps.filters.stack.reconstruct`; default: z from the
        points. The old ``section_spacing`` and ``z_spacing`` are refused
        naming ``spacing`` and ``grid_z_spacing``.
    progress_bar : bool, default: False
        Show a tqdm bar driven by the filter's ``ProgressEvent``.
    executor : concurrent.futures.Executor, optional
        Lofts the structures side by side (a process pool); the surface is
        the same as without it.
    **renamed
        Old spellings (``section_spacing``, ``z_spacing``), refused naming the
        new ones.

    Returns
    -------
    pyvista.PolyData
        The surface; ``field_data`` holds ``StructureName``, ``Volume``,
        ``CavalieriVolume``, ``VolumeRatio``, ``SurfaceArea``,
        ``MaxContourDistance``, ``MeanContourDistance``, ``GridSpacing``,
        ``GridZSpacing``, ``Sections``, ``Pieces``, ``StructureFlags`` (one per
        structure, as in :class:`LoftSections`), ``Method``, ``Warnings``.

    Raises
    ------
    FilterError
        (a ``ValueError``) with the filter's message, for any bad input.

    Warns
    -----
    LoftSectionsWarning
        For every warning of the filter (empty sections, splits in ruled mode).

    Examples
    --------
    Two structures, a disk and a square, on five sections 2 units apart:

    >>> import numpy as np, pyvista as pv
    >>> t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    >>> disk = np.column_stack([5 * np.cos(t), 5 * np.sin(t)])
    >>> square = [[10, -3], [16, -3], [16, 3], [10, 3]]
    >>> def section(z):
    ...     rings = [np.column_stack([r, np.full(len(r), z)]) for r in (disk, square)]
    ...     lines = np.r_[121, np.arange(120), 0, 5, np.arange(120, 124), 120]
    ...     poly = pv.PolyData(np.vstack(rings), lines=lines)
    ...     poly.cell_data["StructureId"] = [0, 1]
    ...     return poly
    >>> surface = loft_sections([section(2.0 * k) for k in range(5)],
    ...                         structure_array="StructureId", grid_spacing=0.25)
    >>> [str(name) for name in surface.field_data["StructureName"]]
    ['0', '1']
    >>> cavalieri = np.array([np.pi * 25, 36.0]) * 5 * 2.0   # area x sections x spacing
    >>> np.round(surface.field_data["Volume"] / cavalieri, 2)   # corners of the caps cut
    array([0.99, 0.98])
    """
    import pyvista as pv

    for old, new in (("section_spacing", "spacing"), ("z_spacing", "grid_z_spacing")):
        if old in renamed:
            msg = f"{old} was renamed {new}"
            raise TypeError(msg)
    if renamed:
        msg = f"loft_sections() got an unexpected keyword argument {next(iter(renamed))!r}"
        raise TypeError(msg)
    if isinstance(stack, list | tuple):
        blocks = pv.MultiBlock()
        for i, section in enumerate(stack):
            if not isinstance(section, vtkPolyData):
                msg = f"section {i} must be a pyvista.PolyData or vtkPolyData, got {type(section)}"
                raise TypeError(msg)
            blocks.append(section)
        stack = blocks
    if not isinstance(stack, vtkDataObjectTree):
        msg = f"stack must be a MultiBlock of sections or a list of PolyData, got {type(stack).__name__}"
        raise TypeError(msg)
    algorithm = LoftSections()
    algorithm.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, structure_array)
    for setter, value in (
        ("Method", method),
        ("PerStructure", per_structure),
        ("GridSpacing", grid_spacing),
        ("Resolution", resolution),
        ("CellsAcross", cells_across),
        ("PreserveArea", preserve_area),
        ("GridZSpacing", grid_z_spacing),
        ("Spacing", keyword_option("spacing", spacing)),
        ("RingPoints", ring_points),
    ):
        getattr(algorithm, f"Set{setter}")(value)
    algorithm.SetExecutor(executor)
    algorithm.SetInputDataObject(0, stack)
    algorithm.run_for_python(progress_bar="LoftSections" if progress_bar else None)
    surface = pv.wrap(algorithm.GetOutputDataObject(0)).copy(deep=False)
    for note in surface.field_data.get("Warnings", []):
        warnings.warn(str(note), LoftSectionsWarning, stacklevel=2)
    return surface
