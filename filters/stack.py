"""StackRegistration: align a whole stack of sections; ``reconstruct`` for pyvista.

The VTK face of :func:`sectiontps.stack.register_stack`. Input: a
``vtkMultiBlockDataSet`` or ``vtkPartitionedDataSetCollection`` with one
``vtkPolyData`` leaf per section (contours as polyline or polygon cells, a
cell array naming each contour's structure, optionally a point array of hand
landmark ids). Output 0: the aligned stack, same structure and arrays;
output 1: a ``vtkTable``, one row per section; output 2 (with
``GlyphField``): the deformation glyph field of every registered pair.
"""

from __future__ import annotations

import warnings

import numpy as np
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import (
    vtkCompositeDataSet,
    vtkDataObject,
    vtkMultiBlockDataSet,
    vtkPolyData,
    vtkTable,
)

from sectiontps.options import OPTIONS, refuse_renamed
from sectiontps.rigid import RigidTransform
from sectiontps.stack import (
    StackSection,
    StackWarning,
    register_stack,
)

from .base import (
    FilterError,
    InputPort,
    SectionAlgorithm,
    check_bool,
    keyword_option,
    plane_z,
    set_options,
)
from .convert import (
    array_from_numpy,
    composite_leaves,
    contour_cells,
    points_from_numpy,
    points_to_numpy,
    string_array,
)
from .registration import RegistrationOptions
from .resample import deformation_fields

__all__ = ["StackRegistration", "StackRegistrationWarning", "reconstruct"]

#: The choices of the properties ``Drift``, ``Method`` and ``Alignment`` (the options model's).
DRIFT_MODES = OPTIONS["drift"].choices
STACK_METHODS = OPTIONS["method"].choices
ALIGNMENTS = OPTIONS["alignment"].choices


class StackRegistrationWarning(UserWarning):
    """A warning of :class:`StackRegistration`, re-raised by :func:`reconstruct`."""


class StackRegistration(RegistrationOptions, SectionAlgorithm):
    """Register every section of a stack to its neighbour and align the stack.

    Input port 0: the stack, one ``vtkPolyData`` leaf per section, in z order
    or not (sorted, with a warning). A section's position is the z of its
    points, or its leaf position times ``Spacing`` when that is set. Input
    array 0 (cells, default ``StructureName``, optional): structure names,
    string or integer; input array 1 (points, default ``LandmarkId``,
    optional): hand landmark ids, -1 for none. Input port 1 (optional): the
    references, a tree of the same kind with the outlines of the sections in
    a frame that did not move (block-face photographs), z and arrays read
    the same way: a section with a reference at its z is then registered
    onto it instead of onto its neighbour (the others onto their neighbours
    towards the nearest such section), and output 0 is in the references'
    frame (``references`` of :func:`sectiontps.stack.register_stack`;
    ``Drift`` must be ``none``).

    ``Alignment`` says where the alignment comes from: ``auto`` (default)
    registers the sections from their points; ``stored`` and ``refine`` start
    from each section's stored alignment (a series read by
    :func:`sectiontps.filters.stack_files.read_stack`: the point array
    ``StoredPoints``, exact, else the field data ``StoredTransform``, 3x3
    row-major image -> aligned; a section with neither is an error) and
    ``stored`` keeps it as it is, ``refine`` corrects it where the traces
    determine it (see :func:`sectiontps.stack.register_stack`).

    Output 0: the aligned stack, same tree and every array kept; each leaf's
    field data gains ``AlignedRigidMatrix`` (16 values, the 4x4 row-major
    rigid matrix that the registration applied, from the frame it registered
    in: acquired, or with ``stored``/``refine`` the stored alignment's),
    ``AlignedMatrix`` (the whole map applied, acquired -> aligned: the rigid
    matrix after the stored affine alignment; equal to ``AlignedRigidMatrix``
    with ``auto``; for a RECONSTRUCT polynomial the points themselves are
    exact, the matrix its affine fit), ``RotationDeg`` and ``Translation``
    (the section's misalignment, as the table reports it: the inverse of
    ``AlignedRigidMatrix``, at the section's aligned centroid; see
    :data:`sectiontps.stack.TABLE_COLUMNS`), ``StackFlags`` and ``Compression`` (factor, cutting
    direction in degrees in the reference section's frame). With a
    compression set, the aligned points are the *corrected* ones: each
    section stretched by ``1 / factor`` about its contour centroid along the
    cutting direction turned by the section's own alignment (table column
    ``SectionCuttingDirectionDeg``), then moved by ``AlignedRigidMatrix``
    (which therefore maps the corrected points of the acquired frame to the
    reference frame; its rotation is still the section's whole turn). Output 1: the per-section
    ``vtkTable`` of :meth:`sectiontps.stack.StackResult.table`. Output 2: a
    ``vtkMultiBlockDataSet`` with, per section, the glyph points of its pair
    (landmarks of its neighbour, in the reference frame, at the section's z)
    with vectors ``Deformation`` and scalars ``DeformationMagnitude``;
    filled only with ``GlyphField`` on.

    Properties (each option checked by :data:`sectiontps.options.OPTIONS`,
    with the text every layer gives; a refused value also fails the next
    run with it; 0 is "automatic" for every number): ``Reference`` (-1 or
    "middle": the middle section, else an input position), ``Drift``
    (``none``, ``trend``), ``DriftSigma`` (0: 5 section spacings), ``Method``
    (``default``, ``paper``, ``procrustes``), ``Rigid``, ``Linear``,
    ``Smoothing``, ``Anchor``, ``DropSuspects`` (None: from the method; as
    :func:`sectiontps.register`; one set with ``procrustes`` fails the run
    naming it), ``Samples`` (samples on the longest
    structure), ``MaxRotation`` (degrees, the largest turn between neighbours
    the mounting allows; 0: any), ``Spacing`` (0: z from the points), ``GlyphField``,
    ``Compression`` (factor, cutting direction in degrees in the reference
    section's frame; factor 1: none; see :func:`sectiontps.stack.register_stack`).
    ``SetExecutor`` (Python only) runs the pairs on a
    ``concurrent.futures.Executor``.

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    >>> body = np.column_stack([60 * np.cos(t) + 9 * np.cos(2 * t), 35 * np.sin(t)])
    >>> def section(z, degrees):
    ...     a = np.radians(degrees)
    ...     p = body @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    ...     points = np.column_stack([p, np.full(100, z)])
    ...     return pv.PolyData(points, lines=np.r_[101, np.arange(100), 0])
    >>> turns = [(0, 5), (2, -4), (4, 0), (6, 3), (8, -2)]
    >>> stack = pv.MultiBlock([section(z, a) for z, a in turns])
    >>> algorithm = StackRegistration()
    >>> algorithm.SetInputDataObject(0, stack)
    >>> algorithm.Update()
    True
    >>> table = algorithm.GetOutputDataObject(1)
    >>> [round(table.GetColumnByName("RotationDeg").GetValue(i), 2) + 0.0 for i in range(5)]  # no -0.0
    [5.0, -4.0, 0.0, 3.0, -2.0]
    """

    METHOD_CHOICES = STACK_METHODS

    def __init__(self):
        super().__init__(
            inputs=[
                InputPort("stack", data_type="vtkDataObjectTree"),
                InputPort("references", data_type="vtkDataObjectTree", optional=True),
            ],
            outputs=["vtkDataObjectTree", "vtkTable", "vtkMultiBlockDataSet"],
        )
        self.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, "StructureName")
        self.SetInputArrayToProcess(1, 0, 0, vtkDataObject.FIELD_ASSOCIATION_POINTS, "LandmarkId")
        self._reference = -1
        self._drift = "none"
        self._drift_sigma = 0.0
        self._samples = 128
        self._max_rotation = 0.0
        self._spacing = 0.0
        self._glyph_field = False
        self._compression = None
        self._alignment = "auto"
        self._executor = None
        self._result = None
        self._frames = {}

    # ---- properties ------------------------------------------------------------

    def SetReference(self, value):
        """The reference section's input position; -1 or "middle": the middle section."""
        self.set_option("reference", value)

    def GetReference(self):
        return self._reference

    def SetDrift(self, value):
        self.set_option("drift", value)

    def GetDrift(self):
        return self._drift

    def SetDriftSigma(self, value):
        """Width of the drift filter in z units; 0: five section spacings."""
        self.set_option("drift_sigma", value)

    def GetDriftSigma(self):
        return self._drift_sigma

    def SetSamples(self, value):
        """Matching: samples on the longest structure of a section, in [8, 4096]."""
        self.set_option("samples", value)

    def GetSamples(self):
        return self._samples

    def SetMaxRotation(self, value):
        """The largest turn of a section against its neighbour, degrees in (0, 180]; 0: any."""
        self.set_option("max_rotation", value)

    def GetMaxRotation(self):
        return self._max_rotation

    def SetSpacing(self, value):
        """The sections' z-spacing (section k at z = k x Spacing); 0: z from the points."""
        self.set_option("spacing", value)

    def GetSpacing(self):
        return self._spacing

    def SetGlyphField(self, value):
        self.set_property("_glyph_field", check_bool("GlyphField", value))

    def GetGlyphField(self):
        return self._glyph_field

    def SetCompression(self, factor, direction_deg=0.0):
        """Known compression: section / block face height in (0, 1] (1: none), cutting direction.

        ``SetCompression(factor, direction_deg)``, or one ``(factor,
        direction_deg)`` pair, or None (none).
        """
        if factor is None:
            factor = (1.0, 0.0)
        if isinstance(factor, str):  # refused by the model as a pair
            value = factor
        elif isinstance(factor, tuple | list | np.ndarray):
            value = tuple(factor)
        else:
            value = (factor, direction_deg)
        self.set_option("compression", value)  # None for factor 1

    def GetCompression(self):
        """``(factor, cutting_direction_deg)``; (1, 0): none."""
        return self._compression or (1.0, 0.0)

    def SetAlignment(self, value):
        """Where the alignment comes from: ``auto``, ``stored`` or ``refine`` (see :func:`register_stack`)."""
        self.set_option("alignment", value)

    def GetAlignment(self):
        return self._alignment

    def SetExecutor(self, executor):
        """Run the pairwise registrations on a ``concurrent.futures.Executor`` (None: here)."""
        if self._executor is not executor:
            self._executor = executor
            self.Modified()

    def GetExecutor(self):
        return self._executor

    @property
    def result(self):
        """The :class:`sectiontps.stack.StackResult` of the last run (None after a failure)."""
        return self._result

    # ---- execution -------------------------------------------------------------

    def RequestDataObject(self, request, inInfo, outInfo):
        stack = self.input_data(inInfo, 0)
        if stack is None:
            return 1
        out = self.output_data(outInfo, 0)
        if out is None or not out.IsA(stack.GetClassName()):
            out = stack.NewInstance()
            outInfo.GetInformationObject(0).Set(vtkDataObject.DATA_OBJECT(), out)
        for port, cls in ((1, vtkTable), (2, vtkMultiBlockDataSet)):
            if self.output_data(outInfo, port) is None:
                outInfo.GetInformationObject(port).Set(vtkDataObject.DATA_OBJECT(), cls())
        return 1

    def RequestData(self, request, inInfo, outInfo):
        self._result = None
        stack = self.input_data(inInfo, 0)
        leaves = composite_leaves(stack)
        if not leaves:
            msg = "the stack has no sections (no leaf data sets)"
            raise FilterError(msg)
        self._frames = {}
        sections = [self._section(i, name, data) for i, (name, data) in enumerate(leaves)]
        references = None
        faces = self.input_data(inInfo, 1)
        if faces is not None:
            found = composite_leaves(faces)
            if not found:
                msg = "the references have no sections (no leaf data sets)"
                raise FilterError(msg)
            references = [
                self._section(i, name, data, "reference") for i, (name, data) in enumerate(found)
            ]
        # every option as it is, so the core refuses what does not apply (Linear with procrustes)
        chosen = self.registration_options()
        options = {k: v for k, v in chosen.items() if v is not None}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", StackWarning)
            result = register_stack(
                sections,
                reference="middle" if self._reference < 0 else self._reference,
                drift=self._drift,
                drift_sigma=self._drift_sigma or None,
                executor=self._executor,
                progress=self.progress(0.0, 0.95, "registering sections"),
                compression=self._compression,
                references=references,
                alignment=self._alignment,
                samples=self._samples,
                max_rotation=self._max_rotation or None,
                **options,
            )
        for w in caught:
            self.warning(str(w.message))
        aligned = self.output_data(outInfo, 0)
        aligned.CopyStructure(stack)
        self._write_aligned(stack, aligned, leaves, result)
        self.output_data(outInfo, 1).ShallowCopy(_table(result.table()))
        glyphs = self.output_data(outInfo, 2)
        glyphs.Initialize()
        if self._glyph_field:
            glyphs.ShallowCopy(_glyph_field(result))
        self._result = result
        return 1

    def _section(self, position: int, name: str, data, kind: str = "section") -> StackSection:
        what = f"{kind} {position} ({name})"
        if data is None or not data.IsA("vtkPolyData") or data.GetNumberOfCells() == 0:
            if data is not None and not data.IsA("vtkPolyData"):
                msg = f"{what} is a {data.GetClassName()}; sections must be vtkPolyData"
                raise FilterError(msg)
            z = position * self._spacing if self._spacing > 0 else _field_z(data, position)
            return StackSection(z, (), (), position, what)
        points = points_to_numpy(data, what)
        z = position * self._spacing if self._spacing > 0 else plane_z(points, what, "Spacing")
        if kind == "section" and self._alignment != "auto":
            points = points.copy()
            points[:, :2] = stored_points(data, points[:, :2], what)
            self._frames[position] = points
        loops, cells = _contours(data, points, what)
        _, names = self.input_array(0, data, required=False)
        _, ids = self.input_array(1, data, required=False, integer=True)
        structures, landmark_ids = [], []
        for loop, cell in zip(loops, cells, strict=True):
            label = None if names is None else str(np.asarray(names)[cell])
            structures.append((label, points[loop, :2]))
            landmark_ids.append(None if ids is None else np.asarray(ids)[loop].astype(np.int64))
        return StackSection(z, tuple(structures), tuple(landmark_ids), position, what)

    def _write_aligned(self, stack, aligned, leaves, result):
        by_input = {s.index: k for k, s in enumerate(result.sections)}
        iterator = stack.NewTreeIterator()
        iterator.VisitOnlyLeavesOn()
        iterator.SkipEmptyNodesOff()
        iterator.InitTraversal()
        position = 0
        while not iterator.IsDoneWithTraversal():
            data = iterator.GetCurrentDataObject()
            if data is not None:
                frame = self._frames.get(position)
                aligned.SetDataSet(iterator, _moved(data, result, by_input[position], frame,
                                                    spaced=self._spacing > 0))
            position += 1
            iterator.GoToNextItem()


def _optional(value, check):
    if value is None or (isinstance(value, str) and value == ""):
        return None
    return check(value)




def _field_z(data, position: int) -> float:
    """z of an empty section: its ``SectionZ`` field value when present, else its position."""
    if data is not None and data.GetFieldData().GetArray("SectionZ") is not None:
        return float(data.GetFieldData().GetArray("SectionZ").GetValue(0))
    return float(position)


def _contours(data: vtkPolyData, points: np.ndarray, what: str):
    """Point ids of every closed contour (polyline and polygon cells) and their cell ids."""
    if data.GetNumberOfStrips() or data.GetNumberOfVerts():
        msg = f"{what} has vertex or strip cells; contours must be polyline or polygon cells"
        raise FilterError(msg)
    found = contour_cells(data)
    if len(found) >= 3 and all(len(ids) == 2 for _, ids in found):
        msg = (
            f"{what} holds {len(found)} line cells of 2 points each and no contour: a contour is "
            f"one polyline or polygon cell through all its points (pyvista's lines_from_points "
            f"makes a cell per segment; join them with PolyData.strip() or vtkStripper)"
        )
        raise FilterError(msg)
    return [ids for _, ids in found], [cell for cell, _ in found]


def stored_points(data, points: np.ndarray, what: str) -> np.ndarray:
    """A section's ``(m, 2)`` points in its series' aligned frame.

    The point array ``StoredPoints`` when the section has one (exact, also
    for RECONSTRUCT's polynomial transforms), else its field data
    ``StoredTransform`` (3x3 row-major, image -> aligned) applied to the
    points. A ``FilterError`` names the section when it has neither.
    """
    exact = data.GetPointData().GetArray("StoredPoints")
    if exact is not None:
        values = np.asarray(vtk_to_numpy(exact), dtype=float).reshape(exact.GetNumberOfTuples(), -1)
        if values.shape[0] == len(points) and values.shape[1] >= 2 and np.all(np.isfinite(values)):
            return values[:, :2]
        msg = f"{what}: its StoredPoints array does not hold one finite (x, y) per point"
        raise FilterError(msg)
    matrix = _stored_matrix(data)
    if matrix is None:
        msg = (
            f"{what} has no stored alignment (no StoredTransform field data of 9 values, "
            f"no StoredPoints array): use Alignment 'auto' to register it from its traces"
        )
        raise FilterError(msg)
    return points @ matrix[:2, :2].T + matrix[:2, 2]


def _stored_matrix(data) -> np.ndarray | None:
    """The section's ``StoredTransform`` field data as a 3x3 matrix (None when absent or unusable)."""
    array = data.GetFieldData().GetArray("StoredTransform") if data is not None else None
    if array is None or array.GetNumberOfValues() != 9:
        return None
    matrix = np.array([array.GetValue(i) for i in range(9)], dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(matrix)) or abs(np.linalg.det(matrix[:2, :2])) < 1e-300:
        return None
    return matrix


def _moved(data, result, k: int, frame=None, spaced: bool = False):
    """A copy of a section with its points aligned (z kept) and the transform as field data.

    ``frame``: the section's points in the frame it was registered in (the
    series' aligned frame for ``Alignment`` stored and refine), None for its own.
    ``spaced``: the section's z is its position times ``Spacing``, not its
    points': the aligned points are put at that z (so that a loft sees it).
    """
    out = data.NewInstance()
    out.DeepCopy(data)
    transform = result.transforms[k]
    if data.GetNumberOfPoints():
        points = frame if frame is not None else points_to_numpy(data, result.sections[k].name)
        corrected = points.copy()
        corrected[:, :2] = result.decompressed(k, points[:, :2])
        if spaced:
            corrected[:, 2] = result.sections[k].z
        out.SetPoints(points_from_numpy(transform(corrected)))
    else:  # one point keeps the section's z: VTK's .vtm writer drops a block with none
        marker = np.array([[*transform(np.zeros((1, 2)))[0], result.sections[k].z]])
        out.SetPoints(points_from_numpy(marker))
    matrix = np.eye(4)
    matrix[:2, :2] = transform.matrix[:2, :2]
    matrix[:2, 3] = transform.matrix[:2, 2]
    applied = matrix.copy()
    stored = _stored_matrix(data) if result.options.get("alignment", "auto") != "auto" else None
    if stored is not None:  # acquired -> stored frame -> corrected
        applied = matrix @ np.array(
            [[*stored[0, :2], 0, stored[0, 2]], [*stored[1, :2], 0, stored[1, 2]], [0, 0, 1, 0], [0, 0, 0, 1]]
        )
    fields = out.GetFieldData()
    fields.AddArray(array_from_numpy(matrix.reshape(1, 16), "AlignedRigidMatrix"))
    fields.AddArray(array_from_numpy(applied.reshape(1, 16), "AlignedMatrix"))
    # the misalignment, as the table reports it: aligned frame -> section, at its aligned centroid
    fields.AddArray(array_from_numpy(np.array([-transform.angle_deg]), "RotationDeg"))
    fields.AddArray(array_from_numpy(-transform.translation.reshape(1, 2), "Translation"))
    compression = np.array([result.compression or (1.0, 0.0)])
    fields.AddArray(array_from_numpy(compression, "Compression"))
    fields.AddArray(string_array("StackFlags", [",".join(result.flags[k])]))
    for array in deformation_fields(result, k):  # the pair's spline, for ResampleSections' deformation
        fields.AddArray(array)
    return out


def _table(columns: dict) -> vtkTable:
    table = vtkTable()
    for name, values in columns.items():
        values = np.asarray(values)
        if values.dtype.kind in "US":
            column = string_array(name, values)
        else:
            column = array_from_numpy(
                values.astype(np.int64 if values.dtype == bool else values.dtype), name
            )
        table.AddColumn(column)
    return table


def _glyph_field(result) -> vtkMultiBlockDataSet:
    """Per section: its pair's deformation at the neighbour's landmarks, in the reference frame."""
    out = vtkMultiBlockDataSet()
    out.SetNumberOfBlocks(len(result.sections))
    for k, step in enumerate(result.steps):
        poly = vtkPolyData()
        reg = step.registration if step is not None else None
        if reg is not None and step.correspondence is not None:
            nb = result.neighbours[k]
            frame = result.transforms[nb] if nb >= 0 else RigidTransform()  # onto its reference
            fixed = step.correspondence.fixed
            deformation = reg.deformation(fixed) @ frame.rotation.T
            z = np.full((len(fixed), 1), result.sections[k].z)
            poly.SetPoints(points_from_numpy(np.hstack([frame(fixed), z])))
            vectors = np.hstack([deformation, np.zeros((len(fixed), 1))])
            poly.GetPointData().AddArray(array_from_numpy(vectors, "Deformation"))
            poly.GetPointData().SetActiveVectors("Deformation")
            magnitude = np.hypot(*deformation.T)
            poly.GetPointData().AddArray(array_from_numpy(magnitude, "DeformationMagnitude"))
            poly.GetPointData().SetActiveScalars("DeformationMagnitude")
        out.SetBlock(k, poly)
        out.GetMetaData(k).Set(vtkCompositeDataSet.NAME(), result.sections[k].name)
    return out


def reconstruct(
    sections,
    *,
    reference="middle",
    drift: str = "none",
    loft: str | None = "implicit",
    executor=None,
    progress_bar: bool = False,
    structure_array: str = "StructureName",
    landmarks: str = "LandmarkId",
    spacing: float | None = None,
    samples: int = 128,
    max_rotation: float | None = None,
    method: str = "default",
    rigid: str | None = None,
    linear: str | None = None,
    smoothing=None,
    anchor: str | None = None,
    drop_suspects: bool | None = None,
    compression=None,
    references=None,
    alignment: str = "auto",
    drift_sigma: float | None = None,
    loft_options: dict | None = None,
    **renamed,
):
    """Align a stack of pyvista sections and loft it into a surface.

    Parameters
    ----------
    sections : list of pyvista.PolyData or pyvista.MultiBlock
        One section per entry or block, contours as polyline or polygon
        cells, z from the points (or ``spacing``).
    reference : "middle" or int, default: "middle"
    drift : {"none", "trend"}, default: "none"
        See :func:`sectiontps.stack.register_stack`.
    loft : {"implicit", "ruled"} or None, default: "implicit"
        Lofting method of :func:`sectiontps.filters.loft.loft_sections`; None
        skips the surface.
    executor : concurrent.futures.Executor, optional
        Runs the pairwise registrations (a process pool, a dask client's)
        and the structures' lofts.
    progress_bar : bool, default: False
        A tqdm bar over the registrations (and the lofting).
    structure_array, landmarks : str
        Cell array of structure names, point array of hand landmark ids
        (both optional on the data; ``landmark_array=``, the old spelling
        of ``landmarks``, is refused naming it).
    spacing : float, optional
        The sections' z-spacing: section k at z = k x spacing (default: z
        from the points).
    samples : int, default: 128
        Matching: samples on the longest structure of a section, in [8, 4096].
    max_rotation : float, optional
        The largest turn, in degrees, of a section against its neighbour
        that the mounting allows (the slides laid about the same way up);
        answers turning further are not considered, which settles outlines
        that fit themselves turned 180 degrees. Default: any turn.
    method : {"default", "paper", "procrustes"}, default: "default"
    rigid, linear, smoothing, anchor, drop_suspects : optional
        Passed to :func:`sectiontps.register` (None: from ``method``); with
        ``"procrustes"`` (no spline) giving one is an error naming it.
        ``robust=``, the old spelling of ``drop_suspects``, is refused naming it.
    compression : (float, float), optional
        ``(factor, cutting_direction_deg)``, the measured microtome
        compression, undone in the aligned stack (the direction in the
        reference section's frame; the stack is registered twice, see
        :func:`sectiontps.stack.register_stack`); the aligned sections and the
        surface are then the corrected ones.
    references : list of pyvista.PolyData or pyvista.MultiBlock, optional
        The sections' outlines in a frame that did not move (block-face
        photographs), z read as for ``sections``: a section with a reference
        at its z is registered onto it instead of onto its neighbour (the
        others onto their neighbours towards the nearest such section), so
        drift builds up only between them (``drift`` must be ``"none"``);
        the aligned stack is in the references' frame.
    alignment : {"auto", "stored", "refine"}, default: "auto"
        Where the alignment comes from (``Alignment`` of
        :class:`StackRegistration`): ``stored`` and ``refine`` need sections
        that carry their stored alignment, as a series read by
        :func:`sectiontps.filters.stack_files.read_stack` does.
    drift_sigma : float, optional
        Width of the drift filter of ``drift="trend"`` in z units; default
        five section spacings.
    loft_options : dict, optional
        More keyword arguments of ``loft_sections``.
    **renamed
        Old spellings (``robust``, ``landmark_array``), refused naming the new
        one (:data:`sectiontps.options.RENAMED`).

    Every option is checked by :data:`sectiontps.options.OPTIONS`, with the
    text every layer gives for a bad value.

    Returns
    -------
    aligned : pyvista.MultiBlock
        The sections in the reference frame, arrays kept, the applied
        transform in each block's field data.
    surface : pyvista.PolyData
        The lofted surface (empty when ``loft`` is None).
    table : dict of numpy.ndarray
        The per-section table, one entry per column.

    Raises
    ------
    FilterError
        (a ``ValueError``) with the filter's message, for any bad input.

    Warns
    -----
    StackRegistrationWarning
        For every warning of the filter (sorted sections, failed pairs...).

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    >>> def section(z, degrees):
    ...     a = np.radians(degrees)
    ...     r = 30 + 5 * np.cos(2 * t) + 3 * np.sin(3 * t) - 0.3 * (z - 6) ** 2
    ...     p = np.column_stack([r * np.cos(t + a), r * np.sin(t + a), np.full(100, z)])
    ...     return pv.PolyData(p, lines=np.r_[101, np.arange(100), 0])
    >>> stack = [section(2.0 * k, a) for k, a in enumerate([4, -6, 2, 0, 5, -3, 1])]
    >>> aligned, surface, table = reconstruct(stack, method="procrustes")
    >>> np.round(table["RotationDeg"], 1) + 0.0  # the reference section: 0, not -0
    array([ 4., -6.,  2.,  0.,  5., -3.,  1.])
    >>> surface.n_cells > 0, bool(surface.field_data["Volume"][0] > 0)
    (True, True)
    """
    import pyvista as pv

    refuse_renamed(renamed)
    if renamed:
        msg = f"reconstruct() got an unexpected keyword argument {next(iter(renamed))!r}"
        raise TypeError(msg)
    stack = _as_multiblock(sections)
    algorithm = StackRegistration()
    try:
        OPTIONS["landmarks"].check(landmarks)
    except ValueError as exc:
        raise FilterError(str(exc)) from None
    algorithm.SetInputArrayToProcess(
        0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, structure_array
    )
    algorithm.SetInputArrayToProcess(
        1, 0, 0, vtkDataObject.FIELD_ASSOCIATION_POINTS, landmarks
    )
    if loft is not None:
        from .loft import METHODS as LOFT_METHODS  # lazily, as below

        if not isinstance(loft, str) or loft.lower() not in LOFT_METHODS:
            msg = f"loft must be None or one of {', '.join(map(repr, LOFT_METHODS))}, got {loft!r}"
            raise FilterError(msg)
    set_options(algorithm, (
        ("reference", "Reference", reference),
        ("drift", "Drift", drift), ("method", "Method", method), ("rigid", "Rigid", rigid),
        ("linear", "Linear", linear), ("smoothing", "Smoothing", smoothing), ("anchor", "Anchor", anchor),
        ("drop_suspects", "DropSuspects", drop_suspects), ("samples", "Samples", samples),
        ("max_rotation", "MaxRotation", keyword_option("max_rotation", max_rotation)),
        ("spacing", "Spacing", keyword_option("spacing", spacing)),
        ("drift_sigma", "DriftSigma", keyword_option("drift_sigma", drift_sigma)),
        ("executor", "Executor", executor), ("compression", "Compression", compression),
        ("alignment", "Alignment", alignment),
    ))
    algorithm.SetInputDataObject(0, stack)
    if references is not None:
        algorithm.SetInputDataObject(1, _as_multiblock(references, "reference"))
    notes = algorithm.run_for_python(progress_bar="registering" if progress_bar else None)
    for note in notes:
        warnings.warn(note, StackRegistrationWarning, stacklevel=2)
    aligned = pv.wrap(algorithm.GetOutputDataObject(0)).copy(deep=False)
    table = algorithm.result.table()
    if loft is None:
        return aligned, pv.PolyData(), table
    from .loft import loft_sections  # lazily: lofting is optional

    surface = loft_sections(
        aligned,
        method=loft,
        structure_array=structure_array,
        progress_bar=progress_bar,
        executor=executor,
        **(loft_options or {}),
    )
    return aligned, surface, table


def _as_multiblock(sections, item: str = "section"):
    import pyvista as pv
    from vtkmodules.vtkCommonDataModel import vtkDataObjectTree

    if isinstance(sections, vtkDataObjectTree):
        return sections
    if not isinstance(sections, list | tuple):
        msg = (
            f"{item}s must be a list of pyvista.PolyData or a pyvista.MultiBlock, "
            f"got {type(sections).__name__}"
        )
        raise TypeError(msg)
    blocks = pv.MultiBlock()
    for i, section in enumerate(sections):
        if not isinstance(section, vtkPolyData):
            msg = (
                f"{item} {i} must be a pyvista.PolyData or vtkPolyData, "
                f"got {type(section).__name__}"
            )
            raise TypeError(msg)
        blocks.append(section, f"section {i}")
    return blocks
