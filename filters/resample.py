"""ResampleSections: section images + their alignment -> one aligned 3D image volume.

The VTK face of :func:`sectiontps.resample.resample_sections`. Input 0: the
section images, a ``vtkMultiBlockDataSet`` or ``vtkPartitionedDataSetCollection``
with one 2D ``vtkImageData`` leaf per section (an empty leaf: no image).
Input 1: the transforms, either the aligned stack that
:class:`sectiontps.filters.StackRegistration` outputs (port 0: each leaf's
``AlignedMatrix``) or a ``vtkTable``. Output: one 3D ``vtkImageData``.
"""

from __future__ import annotations

import warnings

import numpy as np
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

from sectiontps.contours import numbered
from sectiontps.resample import (
    INTERPOLATIONS,
    MEMORY_BUDGET,
    ResampleWarning,
    SectionImage,
    SectionWarp,
    StackDeformation,
    VolumeGrid,
    covering_grid,
    decompression_matrix,
    pair_spline,
    resample_sections,
    spline_from_array,
    spline_to_array,
)

from .base import (
    FilterError,
    InputPort,
    SectionAlgorithm,
    check_bool,
    check_choice,
    check_number,
)
from .convert import array_from_numpy, composite_leaves

__all__ = [
    "TRANSFORM_CHOICES",
    "ResampleSections",
    "ResampleSectionsWarning",
    "deformation_fields",
    "image_data",
    "resample_images",
]

#: ``Transform`` of :class:`ResampleSections`: the rigid part of each section's alignment, the
#: whole stored map (a series' affine alignment included), or that map and the pairwise splines
#: composed towards the reference.
TRANSFORM_CHOICES = ("rigid", "stored", "deformation")
#: Field data of the aligned stack's leaves that ``Transform`` deformation reads
#: (:func:`deformation_fields` writes them).
PAIR_FIELDS = ("PairNeighbour", "PairStepMatrix", "DecompressionMatrix")


class ResampleSectionsWarning(UserWarning):
    """A warning of :class:`ResampleSections`, re-raised by :func:`resample_images`."""


class ResampleSections(SectionAlgorithm):
    """Resample every section image through its alignment into one 3D ``vtkImageData``.

    Input port 0: the section images, one 2D ``vtkImageData`` leaf per
    section (its origin and spacing place its pixels in the section's
    acquired frame, the frame of its contours; grey or 3/4-component colour
    point scalars, or the point array chosen with
    ``SetInputArrayToProcess(0, 0, 0, FIELD_ASSOCIATION_POINTS, name)``). An
    empty leaf (or a ``None`` block) is a section without an image: kept, its
    slice filled with ``Background``, reported with a warning.

    Input port 1: the transforms, one per image leaf, in the same order:

    * the aligned stack of :class:`StackRegistration` (output 0): each leaf's
      field data ``AlignedMatrix`` (acquired -> aligned, 4x4 row-major; else
      ``AlignedRigidMatrix``) and the z of its points (else its ``SectionZ``);
      its contours, mapped back by the matrix, are checked against the
      image: an image that does not cover them is reported;
    * or a ``vtkTable`` with a row per section: columns ``Section`` (the
      image leaf it belongs to; default the row number), ``Z``, and either
      ``AlignedMatrix`` (16 components) or the misalignment ``RotationDeg``,
      ``TranslationX``, ``TranslationY`` (as :class:`StackRegistration`'s
      table reports it, about the section's aligned centroid, which the
      columns ``CentroidX``, ``CentroidY`` must then give unless every
      rotation is 0).

    Output: a 3D ``vtkImageData``: spacing the images' pixel size (or
    ``PixelSize``) in x and y and the section spacing in z (or
    ``SectionSpacing``), origin and extent covering every aligned image (or
    ``Box``); point scalars of the input's dtype and components, named as
    the input's; slice k holds the section nearest to its z.

    ``Transform`` says what each image is pulled through: ``rigid``
    (default) the rigid part of its alignment (the nearest rotation of
    ``AlignedMatrix`` about the section's contour centroid, or its image
    centre without contours; ``AlignedMatrix`` itself whenever it is rigid,
    as with ``Alignment`` auto); ``stored`` the whole ``AlignedMatrix`` (a
    series' affine stored alignment included: scale and shear kept);
    ``deformation`` that map and the pairwise splines of the stack beyond
    their rigid steps, composed towards the reference, so that a section's
    bending is undone too (:class:`sectiontps.resample.StackDeformation`;
    it needs the aligned stack, whose leaves carry their pair's spline in the
    field data ``PairSpline``, ``PairNeighbour``, ``PairStepMatrix``,
    ``DecompressionMatrix``; a microtome compression is undone with it).

    Properties: ``Interpolation`` (``linear``, ``nearest``, ``cubic``),
    ``Labels`` (on: nearest, labels never blended, whatever
    ``Interpolation`` says), ``Background``, ``PixelSize`` (0: the images'),
    ``SectionSpacing`` (0: the median step of the sections' z), ``Box``
    (xmin, xmax, ymin, ymax, zmin, zmax in the aligned frame; all 0: cover
    the sections), ``MemoryBudget`` (bytes; a larger output is an error that
    says what it needs).

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> from vtkmodules.vtkCommonDataModel import vtkTable
    >>> from sectiontps.filters.convert import array_from_numpy
    >>> bar = np.zeros((20, 30), np.uint8)
    >>> bar[8:12, 5:25] = 200
    >>> images = pv.MultiBlock()
    >>> for shift in (0, 3):
    ...     image = pv.ImageData(dimensions=(30, 20, 1))
    ...     image.point_data["Stain"] = np.roll(bar, shift, axis=1).ravel()
    ...     images.append(image)
    >>> table = vtkTable()
    >>> for name, values in (("Z", [0.0, 1.0]), ("RotationDeg", [0.0, 0.0]),
    ...                      ("TranslationX", [0.0, 3.0]), ("TranslationY", [0.0, 0.0])):
    ...     table.AddColumn(array_from_numpy(np.array(values), name))
    >>> algorithm = ResampleSections()
    >>> algorithm.SetInputDataObject(0, images)
    >>> algorithm.SetInputDataObject(1, table)
    >>> algorithm.Update()
    True
    >>> volume = pv.wrap(algorithm.GetOutputDataObject(0))
    >>> volume.dimensions, bool(np.all(volume["Stain"].reshape(2, 20, 33)[:, :, 3:] == bar))
    ((33, 20, 2), True)
    """

    def __init__(self):
        super().__init__(
            inputs=[
                InputPort("section images", data_type="vtkDataObjectTree"),
                InputPort("transforms", data_type="vtkDataObject"),
            ],
            outputs=["vtkImageData"],
        )
        self._interpolation = "linear"
        self._labels = False
        self._background = 0.0
        self._pixel_size = 0.0
        self._section_spacing = 0.0
        self._box = (0.0,) * 6
        self._memory_budget = MEMORY_BUDGET
        self._transform = "rigid"
        self._result = None

    # ---- properties ------------------------------------------------------------

    def SetInterpolation(self, value):
        self.set_property("_interpolation", check_choice("Interpolation", value, INTERPOLATIONS))

    def GetInterpolation(self):
        return self._interpolation

    def SetTransform(self, value):
        """What each image is pulled through (see the class docstring).

        Parameters
        ----------
        value : {"rigid", "stored", "deformation"}
            Default ``"rigid"``.
        """
        self.set_property("_transform", check_choice("Transform", value, TRANSFORM_CHOICES))

    def GetTransform(self):
        return self._transform

    def SetLabels(self, value):
        """Whether the images are label maps.

        Parameters
        ----------
        value : bool
            On: resampled nearest, labels never blended.
        """
        self.set_property("_labels", check_bool("Labels", value))

    def GetLabels(self):
        return self._labels

    def SetBackground(self, value):
        self.set_property("_background", check_number("Background", value))

    def GetBackground(self):
        return self._background

    def SetPixelSize(self, value):
        self.set_property("_pixel_size", check_number("PixelSize", value, minimum=0))

    def GetPixelSize(self):
        return self._pixel_size

    def SetSectionSpacing(self, value):
        self.set_property("_section_spacing", check_number("SectionSpacing", value, minimum=0))

    def GetSectionSpacing(self):
        return self._section_spacing

    def SetBox(self, *values):
        """The aligned-frame region to cover.

        Parameters
        ----------
        *values : float or sequence of 6 floats
            xmin, xmax, ymin, ymax, zmin, zmax (six numbers, or one sequence
            of them); all 0: cover the sections.
        """
        values = tuple(np.ravel(values[0] if len(values) == 1 else values).tolist())
        if len(values) != 6:
            msg = f"Box must have 6 values (xmin, xmax, ymin, ymax, zmin, zmax), got {len(values)}"
            raise ValueError(msg)
        values = tuple(check_number(f"Box[{i}]", v) for i, v in enumerate(values))
        if any(values[2 * i] > values[2 * i + 1] for i in range(3)):
            msg = f"Box must be (xmin, xmax, ymin, ymax, zmin, zmax) with min <= max, got {values}"
            raise ValueError(msg)
        self.set_property("_box", values)

    def GetBox(self):
        return self._box

    def SetMemoryBudget(self, value):
        self.set_property("_memory_budget", check_number("MemoryBudget", value, minimum=1, integer=True))

    def GetMemoryBudget(self):
        return self._memory_budget

    @property
    def result(self):
        """The :class:`sectiontps.resample.ResampledStack` of the last run (None after a failure)."""
        return self._result

    # ---- execution -------------------------------------------------------------

    def RequestInformation(self, request, inInfo, outInfo):
        # Downstream image filters size their requests by WHOLE_EXTENT, which depends on the
        # data here: bring the inputs up to date and lay out the grid now (a problem is left
        # for RequestData to report, with the outputs emptied).
        for port in range(2):
            if inInfo[port].GetNumberOfInformationObjects():
                connection = self.GetInputConnection(port, 0)
                connection.GetProducer().Update(connection.GetIndex())
        try:
            grid = self._grid(*self._inputs(inInfo)[:3])
        except Exception:
            return 1
        info = outInfo.GetInformationObject(0)
        nz, ny, nx = grid.shape
        info.Set(vtkStreamingDemandDrivenPipeline.WHOLE_EXTENT(), 0, nx - 1, 0, ny - 1, 0, nz - 1)
        info.Set(vtkDataObject.SPACING(), *grid.spacing)
        info.Set(vtkDataObject.ORIGIN(), *grid.origin)
        return 1

    def RequestData(self, request, inInfo, outInfo):
        self._result = None
        images, matrices, z, contours, name = self._inputs(inInfo)
        grid = self._grid(images, matrices, z)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ResampleWarning)
            result = resample_sections(
                images, matrices, z,
                grid=grid,
                interpolation="nearest" if self._labels else self._interpolation,
                background=self._background,
                contours=contours,
                max_bytes=self._memory_budget,
                progress=self.progress(0.0, 1.0, "resampling sections"),
            )
        for w in caught:
            self.warning(str(w.message))
        self.output_data(outInfo, 0).ShallowCopy(_image_data(result.volume, result.grid, name or "Scalars"))
        self._result = result
        return 1

    def _inputs(self, inInfo):
        """The section images (SectionImage or None), transforms, z, contours and the array name."""
        tree = self.input_data(inInfo, 0)
        leaves = composite_leaves(tree) if tree is not None else []
        if not leaves:
            msg = "the section images have no leaves (one 2D vtkImageData per section)"
            raise FilterError(msg)
        images, name = [], None
        for position, (label, data) in enumerate(leaves):
            image, array_name = self._image(position, label, data)
            images.append(image)
            name = name or array_name
        matrices, z, contours, pairs = self._transforms(self.input_data(inInfo, 1), len(images))
        return images, self._pulls(images, matrices, contours, pairs), z, contours, name

    def _pulls(self, images, matrices, contours, pairs) -> list:
        """Per section what its image is pulled through, as ``Transform`` says."""
        if self._transform == "stored":
            return matrices
        if self._transform == "rigid":
            return [_rigid_part(m, _centre(image, None if contours is None else contours[k], m))
                    for k, (image, m) in enumerate(zip(images, matrices, strict=True))]
        if pairs is None:
            msg = ("Transform 'deformation' needs the pairwise splines, which only the aligned stack "
                   "carries: connect StackRegistration's output 0, not its table")
            raise FilterError(msg)
        lacking = [k for k, pair in enumerate(pairs) if pair is None]
        if lacking:
            msg = (f"aligned {numbered('section', lacking, verb=('has', 'have'))} no "
                   f"{', '.join(PAIR_FIELDS)} in {'its' if len(lacking) == 1 else 'their'} "
                   "field data: connect the aligned stack of StackRegistration (output 0) for Transform "
                   "'deformation'")
            raise FilterError(msg)
        count = len(pairs)
        bad = [k for k, pair in enumerate(pairs) if not -1 <= pair["neighbour"] < count]
        if bad:
            msg = (f"aligned {numbered('section', bad, verb=('names', 'name'))} a PairNeighbour outside "
                   f"the {count} sections")
            raise FilterError(msg)
        try:
            deformation = StackDeformation([p["neighbour"] for p in pairs], [p["step"] for p in pairs],
                                           [p["spline"] for p in pairs])
        except ValueError as exc:
            raise FilterError(f"the aligned stack's pairs: {exc}") from exc
        warps = []
        for k, (m, pair) in enumerate(zip(matrices, pairs, strict=True)):
            rigid = pair["rigid"]
            stored = np.linalg.solve(rigid, m)  # acquired -> the frame it was registered in
            after = np.linalg.inv(pair["decompression"] @ stored)
            warps.append(SectionWarp(deformation, k, np.linalg.inv(rigid), after))
        return warps

    def _grid(self, images, matrices, z) -> VolumeGrid:
        return covering_grid(images, matrices, z, pixel_size=self._pixel_size or None,
                             section_spacing=self._section_spacing or None,
                             box=self._box if any(self._box) else None)

    def _image(self, position: int, label: str, data):
        what = f"section image {position} ({label})"
        if data is None or (data.IsA("vtkDataSet") and data.GetNumberOfPoints() == 0):
            return None, None
        if not data.IsA("vtkImageData"):
            msg = f"{what} is a {data.GetClassName()}; section images must be vtkImageData"
            raise FilterError(msg)
        nx, ny, nz = data.GetDimensions()
        if nz != 1:
            msg = f"{what} has {nz} slices; a section image must be 2D (dimensions nx, ny, 1)"
            raise FilterError(msg)
        direction = np.array([data.GetDirectionMatrix().GetElement(i, j) for i in range(3) for j in range(3)])
        if not np.allclose(direction, np.eye(3).ravel()):
            msg = f"{what} has the direction matrix {direction.round(6).tolist()}; only the identity works"
            raise FilterError(msg)
        name, values = self.input_array(0, data, required=False)
        if values is None:
            scalars = data.GetPointData().GetScalars()
            if scalars is None:
                msg = f"{what} has no point scalars (choose an array with SetInputArrayToProcess(0, ...))"
                raise FilterError(msg)
            name, values = scalars.GetName() or "Scalars", vtk_to_numpy(scalars)
        channels = 1 if values.ndim == 1 else values.shape[1]
        pixels = values.reshape((ny, nx) if channels == 1 else (ny, nx, channels))
        spacing, origin = data.GetSpacing(), data.GetOrigin()
        return SectionImage(pixels, spacing[:2], origin[:2]), name

    def _transforms(self, source, count: int):
        if source is None:
            msg = "input port 1 (transforms) is not connected"
            raise FilterError(msg)
        if source.IsA("vtkTable"):
            matrices, z = _table_transforms(source, count)
            return [_planar(m) for m in matrices], z, None, None
        if not source.IsA("vtkDataObjectTree"):
            msg = (f"the transforms are a {source.GetClassName()}: connect StackRegistration's aligned "
                   "stack (output 0) or its table (output 1)")
            raise FilterError(msg)
        leaves = composite_leaves(source)
        if len(leaves) != count:
            msg = f"the aligned stack has {len(leaves)} sections for {count} section images; give one each"
            raise FilterError(msg)
        matrices, z, contours, pairs = [], [], [], []
        for position, (label, data) in enumerate(leaves):
            what = f"aligned section {position} ({label})"
            fields = data.GetFieldData() if data is not None else None
            array = None
            for name in ("AlignedMatrix", "AlignedRigidMatrix"):
                array = fields.GetArray(name) if fields is not None else None
                if array is not None:
                    break
            if array is None or array.GetNumberOfValues() != 16:
                msg = (f"{what} has no AlignedMatrix (16 values) in its field data: connect the aligned "
                       "stack of StackRegistration (output 0)")
                raise FilterError(msg)
            matrix = vtk_to_numpy(array).astype(float).reshape(4, 4)
            matrices.append(_planar(matrix))
            pairs.append(_pair_fields(fields, what, _planar(matrix)))
            points = vtk_to_numpy(data.GetPoints().GetData()) if data.GetNumberOfPoints() else None
            if points is not None:
                z.append(float(points[:, 2].mean()))
                planar = matrix[np.ix_([0, 1, 3], [0, 1, 3])]
                back = np.linalg.solve(planar, np.vstack([points[:, :2].T, np.ones(len(points))]))
                contours.append(back[:2].T if data.GetNumberOfCells() else None)
            elif fields.GetArray("SectionZ") is not None:
                z.append(float(fields.GetArray("SectionZ").GetValue(0)))
                contours.append(None)
            else:
                msg = f"{what} has neither points nor SectionZ: its z is unknown"
                raise FilterError(msg)
        return matrices, z, contours, pairs


def _planar(matrix) -> np.ndarray:
    """The 3x3 in-plane map of a 4x4 (``AlignedMatrix``) or a 3x3."""
    m = np.asarray(matrix, dtype=float)
    return m[np.ix_([0, 1, 3], [0, 1, 3])] if m.shape == (4, 4) else m


def _rigid_part(matrix: np.ndarray, centre) -> np.ndarray:
    """The nearest rotation of `matrix`'s linear part, moving `centre` where `matrix` moves it."""
    u, _, vt = np.linalg.svd(matrix[:2, :2])
    turn = u @ vt
    if np.linalg.det(turn) < 0:  # a mirrored map: its rotation is that of the unmirrored part
        turn = u @ np.diag([1.0, -1.0]) @ vt
    if np.allclose(turn, matrix[:2, :2], rtol=0, atol=1e-12):
        return matrix
    out = np.eye(3)
    out[:2, :2] = turn
    c = np.asarray(centre, dtype=float)
    out[:2, 2] = matrix[:2, :2] @ c + matrix[:2, 2] - turn @ c
    return out


def _centre(image, contour, matrix) -> np.ndarray:
    """Where a section's rigid part is taken: its contours' mean, else its image's centre."""
    if contour is not None and len(contour):
        return np.asarray(contour, dtype=float).mean(axis=0)
    if image is not None:
        x0, x1, y0, y1 = image.extent()
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return np.linalg.solve(matrix, [0.0, 0.0, 1.0])[:2]


def _field_matrix(fields, name: str, what: str):
    array = fields.GetArray(name)
    if array is None:
        return None
    if array.GetNumberOfValues() != 9:
        msg = f"{what}: its {name} must have 9 values (3x3 row-major), got {array.GetNumberOfValues()}"
        raise FilterError(msg)
    matrix = vtk_to_numpy(array).astype(float).reshape(3, 3)
    if not np.all(np.isfinite(matrix)) or abs(np.linalg.det(matrix[:2, :2])) < 1e-300:
        msg = f"{what}: its {name} is not a finite invertible matrix"
        raise FilterError(msg)
    return matrix


def _pair_fields(fields, what: str, applied: np.ndarray):
    """The pair a leaf of the aligned stack carries (None without ``PairNeighbour``)."""
    neighbour = fields.GetArray("PairNeighbour")
    rigid = fields.GetArray("AlignedRigidMatrix")
    if neighbour is None or neighbour.GetNumberOfValues() != 1:
        return None
    step = _field_matrix(fields, "PairStepMatrix", what)
    decompression = _field_matrix(fields, "DecompressionMatrix", what)
    if step is None or decompression is None:
        return None
    spline = fields.GetArray("PairSpline")
    try:
        if spline is not None:
            spline = spline_from_array(vtk_to_numpy(spline), f"{what}: its PairSpline")
    except ValueError as exc:
        raise FilterError(str(exc)) from exc
    rigid = _planar(vtk_to_numpy(rigid).astype(float).reshape(4, 4)) if rigid is not None else applied
    return {"neighbour": int(neighbour.GetValue(0)), "step": step, "spline": spline,
            "decompression": decompression, "rigid": rigid}


def deformation_fields(result, position: int) -> list:
    """Field data arrays of one aligned section, for ``ResampleSections``' ``Transform`` deformation.

    ``PairNeighbour`` (the input position of the section it was registered
    onto, -1: none), ``PairStepMatrix`` (its rigid step, neighbour ->
    section, 3x3 row-major), ``DecompressionMatrix`` (acquired -> corrected
    frame, the identity without a compression) and, when the pair has a
    spline to trust, ``PairSpline`` (:func:`sectiontps.resample.spline_to_array`
    of :func:`sectiontps.resample.pair_spline`). `position` is in
    ``result.sections``.
    """
    step = result.steps[position]
    nb = result.neighbours[position]
    arrays = [
        array_from_numpy(np.array([result.sections[nb].index if nb >= 0 else -1], dtype=np.int64),
                         "PairNeighbour"),
        array_from_numpy((np.eye(3) if step is None else step.transform.matrix).reshape(1, 9),
                         "PairStepMatrix"),
        array_from_numpy(decompression_matrix(result, position).reshape(1, 9), "DecompressionMatrix"),
    ]
    spline = pair_spline(step)
    if spline is not None:
        values = spline_to_array(spline)
        arrays.append(array_from_numpy(values, "PairSpline"))
    return arrays


def _column(table, name: str, components: int = 1):
    array = table.GetColumnByName(name)
    if array is None:
        return None
    values = vtk_to_numpy(array).astype(float)
    if (values.ndim == 1 and components != 1) or (values.ndim == 2 and values.shape[1] != components):
        msg = f"the table's column {name!r} must have {components} component(s)"
        raise FilterError(msg)
    return values


def _table_transforms(table, count: int):
    rows = table.GetNumberOfRows()
    z = _column(table, "Z")
    if z is None:
        msg = "the transforms table has no column 'Z' (StackRegistration's table, output 1, has it)"
        raise FilterError(msg)
    sections = _column(table, "Section")
    sections = np.arange(rows) if sections is None else sections.astype(int)
    if sorted(sections.tolist()) != list(range(count)):
        msg = (f"the transforms table has {numbered('section', sorted(sections.tolist()))} for {count} "
               f"section images; it needs one row for each image leaf 0..{count - 1}")
        raise FilterError(msg)
    matrices = [None] * count
    full = _column(table, "AlignedMatrix", 16)
    if full is not None:
        for row, s in enumerate(sections):
            matrices[s] = full[row].reshape(4, 4)
    else:
        missing = [c for c in ("RotationDeg", "TranslationX", "TranslationY") if _column(table, c) is None]
        if missing:
            msg = f"the transforms table has no column(s) {', '.join(missing)} nor AlignedMatrix"
            raise FilterError(msg)
        angle = np.radians(_column(table, "RotationDeg"))
        shift = np.column_stack([_column(table, "TranslationX"), _column(table, "TranslationY")])
        cx, cy = _column(table, "CentroidX"), _column(table, "CentroidY")
        if cx is None or cy is None:
            turned = [int(s) for s, a in zip(sections, angle, strict=True) if a != 0]
            if turned:
                msg = (f"{numbered('section', turned, verb=('is', 'are'))} turned, and the table's "
                       "RotationDeg, "
                       "TranslationX, TranslationY are about each section's aligned centroid, which it "
                       "does not give (columns CentroidX, CentroidY): connect the aligned stack "
                       "(StackRegistration output 0) instead")
                raise FilterError(msg)
            cx, cy = np.zeros(rows), np.zeros(rows)
        for row, s in enumerate(sections):
            # misalignment M(y) = R (y - c) + c + t (aligned -> acquired); the alignment is its inverse
            c, s_, t = np.array([cx[row], cy[row]]), np.sin(angle[row]), shift[row]
            rotation = np.array([[np.cos(angle[row]), -s_], [s_, np.cos(angle[row])]])
            misalignment = np.eye(3)
            misalignment[:2, :2] = rotation
            misalignment[:2, 2] = c + t - rotation @ c
            matrices[s] = np.linalg.inv(misalignment)
    ordered = np.empty(count)
    ordered[sections] = z
    return matrices, ordered.tolist()


def image_data(image, name: str = "Scalars") -> vtkImageData:
    """A section image (:class:`sectiontps.resample.SectionImage` or a lazy one) as a 2D ``vtkImageData``.

    VTK spacings are positive: an image whose rows or columns run towards
    negative coordinates (a series image, y up) is flipped so that every
    pixel keeps its position.

    Examples
    --------
    >>> from sectiontps.resample import SectionImage
    >>> flipped = SectionImage(np.array([[1, 2], [3, 4]], np.uint8), spacing=(0.5, -0.5), origin=(0.25, 0.75))
    >>> vtk_image = image_data(flipped)
    >>> vtk_image.GetOrigin(), vtk_image.GetSpacing()
    ((0.25, 0.25, 0.0), (0.5, 0.5, 1.0))
    >>> vtk_to_numpy(vtk_image.GetPointData().GetScalars()).tolist()
    [3, 4, 1, 2]
    """
    image = image.load()
    pixels, (sx, sy), (ox, oy) = image.pixels, image.spacing, image.origin
    rows, cols = image.shape
    if sx < 0:
        pixels, ox, sx = pixels[:, ::-1], ox + (cols - 1) * sx, -sx
    if sy < 0:
        pixels, oy, sy = pixels[::-1], oy + (rows - 1) * sy, -sy
    out = vtkImageData()
    out.SetDimensions(cols, rows, 1)
    out.SetSpacing(sx, sy, 1.0)
    out.SetOrigin(ox, oy, 0.0)
    values = pixels.reshape(rows * cols, -1)
    out.GetPointData().SetScalars(array_from_numpy(values[:, 0] if values.shape[1] == 1 else values, name))
    return out


def _image_data(volume: np.ndarray, grid: VolumeGrid, name: str) -> vtkImageData:
    out = vtkImageData()
    nz, ny, nx = grid.shape
    out.SetDimensions(nx, ny, nz)
    out.SetSpacing(grid.spacing)
    out.SetOrigin(grid.origin)
    channels = volume.shape[3] if volume.ndim == 4 else 1
    values = volume.reshape(-1, channels) if channels > 1 else volume.reshape(-1)
    out.GetPointData().SetScalars(array_from_numpy(values, name))
    return out


def resample_images(images, transforms, *, interpolation: str = "linear", labels: bool = False,
                    background: float = 0.0, pixel_size: float = 0.0, section_spacing: float = 0.0,
                    box=None, memory_budget: int = MEMORY_BUDGET, array: str | None = None,
                    transform: str = "rigid"):
    """Resample pyvista section images with a stack's alignment into one ``pyvista.ImageData``.

    Parameters
    ----------
    images : list of pyvista.ImageData (None: no image) or pyvista.MultiBlock
        One 2D image per section, in the acquired frame of its contours.
    transforms : pyvista.MultiBlock or vtkTable
        The aligned stack of :func:`sectiontps.filters.reconstruct` (or
        ``StackRegistration`` output 0), or a table (see :class:`ResampleSections`).
    interpolation, labels, background, pixel_size, section_spacing, box, memory_budget
        The properties of :class:`ResampleSections` (0: automatic).
    array : str, optional
        The point array to resample (default: the active scalars).
    transform : {"rigid", "stored", "deformation"}, default: "rigid"
        What each image is pulled through (the ``Transform`` property of
        :class:`ResampleSections`).

    Returns
    -------
    pyvista.ImageData

    Raises
    ------
    FilterError
        (a ``ValueError``) with the filter's message.

    Warns
    -----
    ResampleSectionsWarning
        Sections without an image, images that do not cover their contours.

    Examples
    --------
    Two images of a bar, the second taken 3 pixels further right, placed by a
    table that says so:

    >>> import pyvista as pv
    >>> from vtkmodules.vtkCommonDataModel import vtkTable
    >>> from sectiontps.filters.convert import array_from_numpy
    >>> bar = np.zeros((20, 30), np.uint8)
    >>> bar[8:12, 5:25] = 200
    >>> images = []
    >>> for shift in (0, 3):
    ...     image = pv.ImageData(dimensions=(30, 20, 1))
    ...     image.point_data["Stain"] = np.roll(bar, shift, axis=1).ravel()
    ...     images.append(image)
    >>> table = vtkTable()
    >>> for name, values in (("Z", [0.0, 1.0]), ("RotationDeg", [0.0, 0.0]),
    ...                      ("TranslationX", [0.0, 3.0]), ("TranslationY", [0.0, 0.0])):
    ...     table.AddColumn(array_from_numpy(np.array(values), name))
    >>> volume = resample_images(images, table)
    >>> stain = np.asarray(volume.point_data["Stain"]).reshape(volume.dimensions[::-1])
    >>> volume.dimensions[2], bool((stain[0] == stain[1]).all())  # the bar lines up
    (2, True)
    """
    import pyvista as pv

    if isinstance(images, list | tuple):
        blocks = pv.MultiBlock()
        for k, image in enumerate(images):
            blocks.append(image if image is not None else vtkImageData(), f"section {k}")
        images = blocks
    algorithm = ResampleSections()
    algorithm.SetInterpolation(interpolation)
    algorithm.SetLabels(labels)
    algorithm.SetBackground(background)
    algorithm.SetPixelSize(pixel_size)
    algorithm.SetSectionSpacing(section_spacing)
    if box is not None:
        algorithm.SetBox(box)
    algorithm.SetMemoryBudget(memory_budget)
    algorithm.SetTransform(transform)
    if array is not None:
        algorithm.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_POINTS, array)
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, transforms)
    for note in algorithm.run_for_python():
        warnings.warn(note, ResampleSectionsWarning, stacklevel=2)
    return pv.wrap(algorithm.GetOutputDataObject(0)).copy(deep=False)
