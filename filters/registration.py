"""``SectionRegistration``: the core's :func:`sectiontps.register` as a VTK filter.

Two section contours in (fixed on port 0, moving on port 1; landmarked, or
paired by the stack's contour matcher); the moving contour rigidly aligned
into the fixed frame, a deformation glyph field and a one-row parameter
table out. :func:`register_sections` is the pyvista-level call on top of it.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import VTK_STRING
from vtkmodules.vtkCommonDataModel import (
    vtkCellArray,
    vtkDataObject,
    vtkFieldData,
    vtkPolyData,
    vtkPolygon,
    vtkTable,
)
from vtkmodules.vtkFiltersCore import vtkGlyph3D
from vtkmodules.vtkFiltersSources import vtkGlyphSource2D

import sectiontps
from sectiontps.contours import area_centroid, signed_area
from sectiontps.correspondence import match_sections
from sectiontps.landmarks import distinct_mask
from sectiontps.options import OPTIONS, refuse_renamed, vtk_name
from sectiontps.sections import UNITS_RATIO_MAX

from .base import (
    FilterError,
    InputPort,
    SectionAlgorithm,
    check_bool,
    check_choice,
    check_number,
    check_point,
    format_ids,
    keyword_option,
    set_options,
)
from .convert import (
    array_from_numpy,
    array_to_numpy,
    contour_cells,
    points_from_numpy,
    points_to_numpy,
    string_array,
    table_from_dict,
)

__all__ = [
    "SectionRegistration",
    "SectionRegistrationWarning",
    "arrow_glyphs",
    "register_sections",
    "table_to_dict",
]

DEFAULT_LANDMARKS = OPTIONS["landmarks"].default
METHODS = tuple(sectiontps.METHODS)
LINEAR = OPTIONS["linear"].choices
ANCHORS = OPTIONS["anchor"].choices
RIGID_SOURCES = OPTIONS["rigid"].choices
SAMPLINGS = ("landmarks", "contour", "grid")
#: Relative to the section's extent: z varying more than this is "not planar".
PLANAR_TOLERANCE = 1e-6
#: Automatic grid spacing: this many cells across the larger side of the fixed section.
GRID_CELLS = 20


class SectionRegistrationWarning(UserWarning):
    """A warning of :class:`SectionRegistration` (fallbacks, suspect landmarks)."""


class RegistrationOptions:
    """The options of :func:`sectiontps.register` as VTK properties (a mixin).

    ``Method`` (a preset; the subclass's ``METHOD_CHOICES``), ``Linear``,
    ``Smoothing``, ``Anchor``, ``Rigid``, ``DropSuspects``: each checked by
    the options model (:data:`sectiontps.options.OPTIONS`, the same refusal
    as in every layer; :meth:`~sectiontps.filters.base.SectionAlgorithm.set_option`),
    ``Modified()`` only on a change; None (or "") takes the value from
    ``Method``. ``SetRobust`` is refused naming ``DropSuspects`` (the old
    spelling: "robust" is only the Tukey-biweight fit, ``Rigid`` "robust").
    """

    METHOD_CHOICES = METHODS
    _method = "default"
    _linear = _smoothing = _anchor = _drop_suspects = _rigid = None

    def registration_options(self) -> dict:
        """The keyword arguments for :func:`sectiontps.register` (None: from ``Method``)."""
        return {"method": self._method, "linear": self._linear, "smoothing": self._smoothing,
                "anchor": self._anchor, "drop_suspects": self._drop_suspects, "rigid": self._rigid}

    def SetMethod(self, value):
        """Option preset of :func:`sectiontps.register` ("default", "paper", ...)."""
        self.set_option("method", value, choices=self.METHOD_CHOICES)

    def GetMethod(self):
        return self._method

    def SetLinear(self, value):
        """Linear part: "similarity", "affine", "auto", or None (from Method)."""
        self.set_option("linear", value)

    def GetLinear(self):
        return self._linear

    def SetSmoothing(self, value):
        """Smoothing lambda >= 0 (normalised units), "auto" (GCV), or None (from Method)."""
        self.set_option("smoothing", value)

    def GetSmoothing(self):
        return self._smoothing

    def SetAnchor(self, value):
        """Where C goes: "similarity" (S(C), the paper), "spline" (f(C)), or None."""
        self.set_option("anchor", value)

    def GetAnchor(self):
        return self._anchor

    def SetDropSuspects(self, value):
        """Drop landmarks flagged by the leave-one-out test and refit; None: from Method."""
        self.set_option("drop_suspects", value)

    def GetDropSuspects(self):
        return self._drop_suspects

    def SetRobust(self, value):
        """Refused: renamed ``DropSuspects`` (:data:`sectiontps.options.RENAMED`)."""
        refuse_renamed(["robust"], vtk_name)

    def SetRigid(self, value):
        """Rigid part from "spline" (the paper) or "robust" (Tukey-biweight IRLS); None: from Method."""
        self.set_option("rigid", value)

    def GetRigid(self):
        return self._rigid


class SectionRegistration(RegistrationOptions, SectionAlgorithm):
    """Register a moving section onto a fixed one from landmarked contours.

    .. rubric:: Inputs

    port 0 : vtkPolyData
        The fixed (reference) section: closed or open polylines, polygons or
        bare points in a plane z = const, with an integer point array of
        landmark ids (default ``LandmarkId``; -1, or any negative id, marks a
        point that is not a landmark). Chosen with
        ``SetInputArrayToProcess(0, 0, 0, FIELD_ASSOCIATION_POINTS, name)``.
    port 1 : vtkPolyData
        The moving section, its ids chosen with
        ``SetInputArrayToProcess(1, 1, 0, FIELD_ASSOCIATION_POINTS, name)``.
        Landmarks pair by equal id, never by order. When neither input has
        the default array ``LandmarkId`` (and no other array was chosen),
        landmark pairs are found by matching the contours
        (:func:`sectiontps.correspondence.match_sections`, as a stack does),
        with a warning that says so; a chosen array that an input lacks is
        an error naming the arrays it has. Points pair by their order only
        with ``PairByOrder`` on.

    .. rubric:: Outputs

    port 0 : vtkPolyData
        The moving section with ``T^-1`` applied (into the fixed frame; z
        kept), every input array passed through, and field data
        ``RigidMatrix`` (the 4x4 row-major matrix that was applied, i.e.
        ``T^-1``, moving -> fixed), ``RotationDeg``, ``Scale``,
        ``Translation``, ``Center`` (``T``'s parameters, fixed -> moving, as
        in the paper), ``BendingEnergy``, ``Anisotropy``.
    port 1 : vtkPolyData
        The deformation glyph field at sample points ``x`` of the fixed frame
        (``GlyphSampling``): vectors ``Deformation`` ``= T^-1(f(x)) - x``
        (scale plus spline), scalars ``DeformationMagnitude``, vectors
        ``SplineDeformation`` (the spline part alone, without the scale), and
        ``LandmarkId`` when sampling landmarks or contour points. Bare vertices
        by default, ready for ParaView's Glyph filter; with
        ``GlyphGeometry`` on, flat arrows in the section plane, as long as the
        vector times ``ScaleFactor``.
    port 2 : vtkTable
        One row: ``RotationDeg``, ``Scale``, ``Translation``, ``Center``,
        ``BendingEnergy``, ``Anisotropy``, ``RMSBefore``, ``RMSAfter``,
        ``NumberOfLandmarks``, ``SuspectLandmarkIds``, ``DroppedLandmarkIds``
        (space-separated ids), ``Method``, ``Linear``, ``LinearUsed`` (the
        spline's linear part), ``RigidLinearUsed`` (the model of the rigid
        part's fit), ``Smoothing``, ``SmoothingUsed``, ``Anchor``, ``DropSuspects``, ``Rigid``,
        ``CenterSource``, ``Pairing`` (the landmark array's name,
        ``"contours"`` or ``"point order"``), ``Warnings``.

    Its attributes are VTK properties (``SetX`` / ``GetX``; validated,
    ``Modified()`` only on change).

    Attributes
    ----------
    Method : {"default", "paper"}
        Option preset of :func:`sectiontps.register`.
    Linear : {"similarity", "affine", "auto"} or None
    Smoothing : float >= 0, "auto" or None
    Anchor : {"similarity", "spline"} or None
    DropSuspects : bool or None
    Rigid : {"spline", "robust"} or None
        None takes the value from ``Method`` (:data:`sectiontps.options.OPTIONS`
        defines each; a refused value also fails the next run with its message).
    Center : (x, y) or None
        ``C``; None (default): the area centroid of the fixed contour's
        largest closed loop, or the landmarks' mean if it has none.
    GlyphSampling : {"landmarks", "contour", "grid"}
    GridSpacing : float >= 0
        Grid step in data units; 0 (default): 1/20 of the larger side of the
        fixed section. The grid covers the inside of the fixed outline (its
        bounding box when the fixed section has no closed loop).
    GlyphGeometry : bool
    ScaleFactor : float > 0
    PairByOrder : bool, default: False
        Ignore the landmark arrays and pair point ``i`` of the fixed section
        with point ``i`` of the moving one (both must have as many points).

    Notes
    -----
    The mathematics is the core's (:func:`sectiontps.register`); this filter
    only converts, pairs landmarks by id (or has the core's
    :func:`~sectiontps.correspondence.match_sections` find them) and writes
    outputs. With ``f`` the fitted spline (fixed -> moving) and ``T`` its rigid part
    ``T(x) = R (x - C) + C + t``, output 0 is ``T^-1`` applied to the moving
    points and output 1 samples ``T^-1(f(x)) - x``.

    Examples
    --------
    >>> from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    >>> from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
    >>> readers = [vtkXMLPolyDataReader(), vtkXMLPolyDataReader()]
    >>> for reader, path in zip(readers, (SAMPLE_FIXED, SAMPLE_MOVING)):
    ...     reader.SetFileName(str(path))
    >>> registration = SectionRegistration()
    >>> registration.SetInputConnection(0, readers[0].GetOutputPort())
    >>> registration.SetInputConnection(1, readers[1].GetOutputPort())
    >>> registration.SetMethod("paper")
    >>> registration.Update()
    True
    >>> params = registration.GetOutputDataObject(2)
    >>> round(params.GetColumnByName("RotationDeg").GetValue(0))
    60
    """

    def __init__(self):
        super().__init__(
            inputs=[InputPort("fixed section"), InputPort("moving section")],
            outputs=["vtkPolyData", "vtkPolyData", "vtkTable"],
        )
        points = vtkDataObject.FIELD_ASSOCIATION_POINTS
        self.SetInputArrayToProcess(0, 0, 0, points, DEFAULT_LANDMARKS)
        self.SetInputArrayToProcess(1, 1, 0, points, DEFAULT_LANDMARKS)
        self._center = None
        self._glyph_sampling = "landmarks"
        self._grid_spacing = 0.0
        self._glyph_geometry = False
        self._scale_factor = 1.0
        self._pair_by_order = False
        self._max_rotation = 0.0
        self._registration = None
        self._landmark_pairs = None

    # ---- properties -----------------------------------------------------------


    def SetCenter(self, *value):
        """``SetCenter(x, y)``, ``SetCenter((x, y))`` or ``SetCenter(None)`` (automatic)."""
        value = value[0] if len(value) == 1 else value
        self.set_property("_center", _optional(value, lambda v: check_point("Center", v)))

    def GetCenter(self):
        return self._center

    def SetGlyphSampling(self, value):
        """Where output 1 samples the deformation: "landmarks", "contour" or "grid"."""
        self.set_property("_glyph_sampling", check_choice("GlyphSampling", value, SAMPLINGS))

    def GetGlyphSampling(self):
        return self._glyph_sampling

    def SetGridSpacing(self, value):
        """Grid step in data units for GlyphSampling "grid"; 0: 1/20 of the section."""
        self.set_property("_grid_spacing", check_number("GridSpacing", value, minimum=0.0))

    def GetGridSpacing(self):
        return self._grid_spacing

    def SetGlyphGeometry(self, value):
        """True: output 1 holds arrows; False: bare points with vectors."""
        self.set_property("_glyph_geometry", check_bool("GlyphGeometry", value))

    def GetGlyphGeometry(self):
        return self._glyph_geometry

    def GlyphGeometryOn(self):
        self.SetGlyphGeometry(True)

    def GlyphGeometryOff(self):
        self.SetGlyphGeometry(False)

    def SetScaleFactor(self, value):
        """Arrow length per unit of deformation (GlyphGeometry on); > 0."""
        self.set_property("_scale_factor", check_number("ScaleFactor", value, minimum=0.0,
                                                        strict=True))

    def GetScaleFactor(self):
        return self._scale_factor

    def SetPairByOrder(self, value):
        """True: pair points by their order (equal point counts), ignoring landmark arrays."""
        self.set_property("_pair_by_order", check_bool("PairByOrder", value))

    def GetPairByOrder(self):
        return self._pair_by_order

    def SetMaxRotation(self, value):
        """The largest turn between the sections in (0, 180] degrees, for pairs from the contours; 0: any."""
        self.set_option("max_rotation", value)

    def GetMaxRotation(self):
        return self._max_rotation

    def PairByOrderOn(self):
        self.SetPairByOrder(True)

    def PairByOrderOff(self):
        self.SetPairByOrder(False)

    # ---- execution ------------------------------------------------------------

    @property
    def registration(self):
        """The core's :class:`sectiontps.Registration` of the last successful run, else None."""
        return self._registration

    @property
    def landmark_pairs(self):
        """``(ids (k,), fixed (k, 2), moving (k, 2))`` paired in the last successful run, else None.

        With point-order pairing the "ids" are the point indices; with pairs
        found from the contours they number the matched samples.
        """
        return self._landmark_pairs

    def RequestData(self, request, inInfo, outInfo):
        self._registration = None
        self._landmark_pairs = None
        fixed = self.input_data(inInfo, 0)
        moving = self.input_data(inInfo, 1)
        fixed_points = _section_points(fixed, "fixed section", 0)
        moving_points = _section_points(moving, "moving section", 1)
        _check_same_units(fixed_points, moving_points)
        self.UpdateProgress(0.05)
        pairs = self._pair(fixed, moving, fixed_points, moving_points)
        center, center_source = self._center_of(fixed, fixed_points)
        registration = sectiontps.register(
            pairs.fixed, pairs.moving,
            center=center, labels=pairs.ids, progress=self.progress(0.05, 0.8),
            **self.registration_options(),
        )
        notes = list(registration.warnings)
        if pairs.note:
            notes.insert(0, pairs.note)
        aligned = self._aligned(moving, moving_points, registration, pairs.pairing)
        glyphs = self._glyphs(fixed, fixed_points, pairs, registration)
        self.UpdateProgress(0.95)
        table = table_from_dict(_parameters(registration, pairs.ids, center_source, pairs.pairing,
                                            notes))
        self.output_data(outInfo, 0).ShallowCopy(aligned)
        self.output_data(outInfo, 1).ShallowCopy(glyphs)
        self.output_data(outInfo, 2).ShallowCopy(table)
        self._registration = registration
        self._landmark_pairs = (pairs.ids.copy(), pairs.fixed.copy(), pairs.moving.copy())
        for note in notes:
            self.warning(note)
        self.UpdateProgress(1.0)
        return 1

    def _pair(self, fixed, moving, fixed_points, moving_points) -> _Pairs:
        """The landmark pairs: by equal id, from the contours, or (asked for) by point order."""
        if self._pair_by_order:
            n_f, n_m = len(fixed_points), len(moving_points)
            if n_f != n_m:
                msg = (f"PairByOrder is on, but the fixed and moving sections have different "
                       f"point counts ({n_f} and {n_m}), so their points cannot be paired by order")
                raise FilterError(msg)
            rows = np.arange(n_f)
            return _Pairs(fixed_points[:, :2], moving_points[:, :2], rows, rows, "point order", None)
        name_f, ids_f = self.input_array(0, fixed, required=False, integer=True)
        name_m, ids_m = self.input_array(1, moving, required=False, integer=True)
        chosen = {name_f, name_m} != {DEFAULT_LANDMARKS}
        if ids_f is None or ids_m is None:
            if chosen or ids_f is not None or ids_m is not None:
                # A chosen array that is missing is a mistake, never a reason to guess:
                # the one helper produces the standard message naming the arrays there are.
                self.input_array(0, fixed, integer=True)
                self.input_array(1, moving, integer=True)
            return _pairs_from_contours(fixed, moving, fixed_points, moving_points, name_f,
                                        self._max_rotation or None)
        table_f = _landmark_rows(ids_f, "fixed section", name_f)
        table_m = _landmark_rows(ids_m, "moving section", name_m)
        only_f = sorted(set(table_f) - set(table_m))
        only_m = sorted(set(table_m) - set(table_f))
        if only_f or only_m:
            parts = []
            if only_f:
                parts.append(f"landmark ids {format_ids(only_f)} are on the fixed section but "
                             "not on the moving one")
            if only_m:
                parts.append(f"landmark ids {format_ids(only_m)} are on the moving section but "
                             "not on the fixed one")
            msg = "; ".join(parts) + " (set them to -1 to leave them out)"
            raise FilterError(msg)
        ids = np.array(sorted(table_f), dtype=np.int64)
        if len(ids) < 3:
            msg = (f"only {len(ids)} landmark ids are shared by the two sections "
                   f"({format_ids(ids) or 'none'}); at least 3 are needed")
            raise FilterError(msg)
        rows_f = np.array([table_f[i] for i in ids])
        rows_m = np.array([table_m[i] for i in ids])
        pairing = f"{name_f} / {name_m}" if name_f != name_m else name_f
        return _Pairs(fixed_points[rows_f, :2], moving_points[rows_m, :2], ids, rows_f, pairing, None)

    def _center_of(self, fixed, fixed_points):
        if self._center is not None:
            return np.array(self._center), "given"
        loop = _largest_closed_loop(fixed, fixed_points)
        if loop is None:
            return None, "mean of the fixed landmarks"
        return area_centroid(loop), "area centroid of the fixed contour"

    def _aligned(self, moving, moving_points, registration, pairing):
        aligned = vtkPolyData()
        aligned.ShallowCopy(moving)
        # ShallowCopy shares the vtkFieldData object itself: give the output
        # its own container so the input's field data stays untouched.
        field = vtkFieldData()
        field.ShallowCopy(moving.GetFieldData())
        aligned.SetFieldData(field)
        points = np.column_stack([registration.align(moving_points[:, :2]), moving_points[:, 2]])
        aligned.SetPoints(points_from_numpy(points))
        inverse = registration.rigid.inverse().matrix
        matrix = np.eye(4)
        matrix[:2, :2] = inverse[:2, :2]
        matrix[:2, 3] = inverse[:2, 2]
        values = {
            "RigidMatrix": matrix.ravel(),
            "RotationDeg": [registration.rotation_deg],
            "Scale": [registration.scale],
            "Translation": registration.translation,
            "Center": registration.center,
            "BendingEnergy": [registration.bending_energy],
            "Anisotropy": [registration.anisotropy],
        }
        for name, value in values.items():
            field.RemoveArray(name)
            field.AddArray(array_from_numpy(np.asarray(value, dtype=float), name))
        field.RemoveArray("Pairing")
        field.AddArray(string_array("Pairing", [pairing]))
        return aligned

    def _glyphs(self, fixed, fixed_points, pairs, registration):
        z = fixed_points[0, 2]
        labels = None
        if self._glyph_sampling == "landmarks":
            samples, labels = pairs.fixed, pairs.ids
        elif self._glyph_sampling == "contour":
            samples = fixed_points[:, :2]
            labels = np.full(len(samples), -1, dtype=np.int64)
            if pairs.rows_fixed is not None:  # pairs from the contours are not input points
                labels[pairs.rows_fixed] = pairs.ids
        else:
            samples = self._grid(fixed, fixed_points)
        deformation = registration.deformation(samples)
        spline = registration.spline_deformation(samples)
        field = vtkPolyData()
        field.SetPoints(points_from_numpy(np.column_stack([samples, np.full(len(samples), z)])))
        field.SetVerts(_vertices(len(samples)))
        data = field.GetPointData()
        flat = np.zeros((len(samples), 1))
        data.AddArray(array_from_numpy(np.hstack([deformation, flat]), "Deformation"))
        data.SetActiveVectors("Deformation")
        data.AddArray(array_from_numpy(np.hypot(*deformation.T), "DeformationMagnitude"))
        data.SetActiveScalars("DeformationMagnitude")
        data.AddArray(array_from_numpy(np.hstack([spline, flat]), "SplineDeformation"))
        if labels is not None:
            data.AddArray(array_from_numpy(labels.astype(np.int32), "LandmarkId"))
        self.UpdateProgress(0.85)
        return arrow_glyphs(field, self._scale_factor) if self._glyph_geometry else field

    def _grid(self, fixed, fixed_points):
        lo, hi = fixed_points[:, :2].min(axis=0), fixed_points[:, :2].max(axis=0)
        spacing = self._grid_spacing or float((hi - lo).max()) / GRID_CELLS
        if spacing <= 0:
            msg = "the fixed section has no extent: a glyph grid cannot be laid over it"
            raise FilterError(msg)
        counts = np.floor((hi - lo) / spacing).astype(int) + 1
        if counts.prod() > 1_000_000:
            msg = (f"GridSpacing {spacing:g} gives {int(counts.prod())} grid points over the "
                   "fixed section; use a larger spacing (at most 1e6 points)")
            raise FilterError(msg)
        offset = (hi - lo - (counts - 1) * spacing) / 2  # centre the grid on the section
        gx, gy = (lo[k] + offset[k] + spacing * np.arange(counts[k]) for k in (0, 1))
        grid = np.column_stack([a.ravel() for a in np.meshgrid(gx, gy)])
        loop = _largest_closed_loop(fixed, fixed_points)
        if loop is None:
            return grid
        inside = _inside(grid, loop, self.progress(0.8, 0.85))
        if not inside.any():
            msg = (f"no grid point (spacing {spacing:g}) falls inside the fixed contour; "
                   "use a smaller GridSpacing")
            raise FilterError(msg)
        return grid[inside]


# ---- helpers (conversion and bookkeeping only) ---------------------------------


class _Pairs(NamedTuple):
    """Paired landmarks: ``fixed``, ``moving`` (k, 2), ``ids`` (k,), their fixed point rows."""

    fixed: np.ndarray
    moving: np.ndarray
    ids: np.ndarray
    rows_fixed: np.ndarray | None
    pairing: str
    note: str | None


def _pairs_from_contours(fixed, moving, fixed_points, moving_points, name: str, max_rotation=None) -> _Pairs:
    """Landmark pairs found by matching the contours, as the stack registration finds them."""
    sections = []
    for what, section, points in (("fixed", fixed, fixed_points), ("moving", moving, moving_points)):
        loops = [points[ids, :2] for _, ids in contour_cells(section) if len(ids) >= 3]
        if not loops:
            msg = (f"neither section has the landmark point array {name!r}, and the {what} "
                   "section has no contour (polyline or polygon cells) to find landmark pairs "
                   "from; add landmark ids, choose their array with SetInputArrayToProcess, or "
                   "pair the points by their order (PairByOrder on, --pair-by-order)")
            raise FilterError(msg)
        sections.append(loops)
    corr = match_sections(sections[0], sections[1], max_rotation=max_rotation)
    if corr.failed or corr.mirrored or len(corr.fixed) < 3:
        reasons = "; ".join(corr.reasons) or "too few pairs"
        msg = (f"neither section has the landmark point array {name!r}, and matching the "
               f"contours found no landmark pairs to trust: {reasons}; add landmark ids")
        raise FilterError(msg)
    keep = corr.inlier if corr.inlier.sum() >= 3 else np.ones(len(corr.fixed), dtype=bool)
    keep = keep & distinct_mask(corr.moving)  # two samples matched onto one corner: one landmark
    count = int(keep.sum())
    note = (f"neither section has the landmark point array {name!r}: {count} landmark pairs "
            f"were found by matching the contours (turn {corr.rotation_deg:.1f} deg, residual "
            f"{corr.residual:.3f}, ambiguity {corr.ambiguity:.2f})")
    return _Pairs(corr.fixed[keep], corr.moving[keep], np.arange(count), None, "contours", note)


def arrow_glyphs(field, scale_factor: float = 1.0) -> vtkPolyData:
    """Flat arrows in the section plane along ``Deformation``.

    Each arrow starts at its sample point and is ``scale_factor`` times the
    vector long (vtkGlyph3D with a filled ``vtkGlyphSource2D`` arrow); the
    point arrays of `field` are copied onto every arrow.
    """
    arrow = vtkGlyphSource2D()
    arrow.SetGlyphTypeToThickArrow()
    arrow.FilledOn()
    arrow.SetCenter(0.5, 0.0, 0.0)  # tail on the sample point
    glyph = vtkGlyph3D()
    glyph.SetInputData(field)
    glyph.SetSourceConnection(arrow.GetOutputPort())
    glyph.SetInputArrayToProcess(1, 0, 0, vtkDataObject.FIELD_ASSOCIATION_POINTS, "Deformation")
    glyph.SetVectorModeToUseVector()
    glyph.SetScaleModeToScaleByVector()
    glyph.SetScaleFactor(scale_factor)
    glyph.OrientOn()
    glyph.Update()
    arrows = vtkPolyData()
    arrows.ShallowCopy(glyph.GetOutput())
    return arrows


def _optional(value, check: Callable):
    if value is None or (isinstance(value, str) and value == ""):
        return None
    return check(value)


def _section_points(section, what: str, port: int) -> np.ndarray:
    if section.GetNumberOfPoints() == 0:
        msg = f"the {what} (input port {port}) is empty: it has no points"
        raise FilterError(msg)
    points = points_to_numpy(section, f"the {what} (input port {port})")
    z = points[:, 2]
    extent = max(float(np.ptp(points[:, :2], axis=0).max()), 1.0)
    median = float(np.median(z))
    off = np.flatnonzero(np.abs(z - median) > PLANAR_TOLERANCE * extent)
    if off.size:
        msg = (f"the {what} (input port {port}) is not planar: z ranges from {z.min():g} to "
               f"{z.max():g} (point ids {format_ids(off)} are off the plane z = {median:g}); "
               "a section must lie in a plane z = const")
        raise FilterError(msg)
    return points


def _check_same_units(fixed_points: np.ndarray, moving_points: np.ndarray) -> None:
    """Refuse two sections whose sizes are out of all proportion (other units), as a stack does.

    The sizes are the larger sides of the bounding boxes; the limit is
    :data:`sectiontps.sections.UNITS_RATIO_MAX`, the stack's. (Beyond about
    1e154 the map's bending energy would not even fit in a float.)
    """
    sizes = []
    for points in (fixed_points, moving_points):
        with np.errstate(over="ignore"):
            sizes.append(float(np.ptp(points[:, :2] / 2, axis=0).max()))  # halved: no overflow at 1e308
    small, large = sorted(sizes)
    if small > 0 and large / small > UNITS_RATIO_MAX:
        which = "moving" if sizes[1] > sizes[0] else "fixed"
        other = "fixed" if which == "moving" else "moving"
        msg = (f"the {which} section is {large / small:.3g} times the size of the {other} section "
               f"(more than {UNITS_RATIO_MAX:g}): are both sections in the same units?")
        raise FilterError(msg)


def _landmark_rows(ids: np.ndarray, what: str, name: str) -> dict[int, int]:
    """Map landmark id -> point row; refuse an id carried by several points.

    Negative ids mark points that are not landmarks. In an unsigned array
    ids beyond the signed range of its width are read the same way: they
    are negative ids stored unsigned (-1 as 2^64 - 1 in a uint64 array).
    """
    if ids.dtype.kind == "u":
        rows = np.flatnonzero(ids <= np.iinfo(f"int{8 * ids.dtype.itemsize}").max)
    else:
        rows = np.flatnonzero(ids >= 0)
    values = ids[rows].astype(np.int64)
    unique, counts = np.unique(values, return_counts=True)
    repeated = unique[counts > 1]
    if repeated.size:
        where = "; ".join(f"id {i} at point ids {format_ids(rows[values == i])}"
                          for i in repeated[:5])
        msg = (f"the {what} has duplicate landmark ids in {name!r}: {where}; "
               "each landmark id must mark exactly one point")
        raise FilterError(msg)
    return dict(zip(values.tolist(), rows.tolist(), strict=True))


def _loops(section):
    """Point-id lists of the closed loops: polygons and polylines ending where they start."""
    for cells, closed_only in ((section.GetPolys(), False), (section.GetLines(), True)):
        if cells is None or cells.GetNumberOfCells() == 0:
            continue
        offsets = array_to_numpy(cells.GetOffsetsArray())
        connectivity = array_to_numpy(cells.GetConnectivityArray())
        for start, stop in itertools.pairwise(offsets):
            ids = connectivity[start:stop]
            if closed_only:
                if len(ids) < 4 or ids[0] != ids[-1]:
                    continue
                ids = ids[:-1]
            if len(ids) >= 3:
                yield ids


def _largest_closed_loop(section, points):
    best, best_area = None, 0.0
    for ids in _loops(section):
        loop = points[ids, :2]
        area = abs(signed_area(loop))
        if area > best_area:
            best, best_area = loop, area
    return best


def _inside(samples, loop, report) -> np.ndarray:
    """Which samples lie inside the closed loop (``vtkPolygon.PointInPolygon``).

    One call per point, so report progress (and honour an abort) per chunk.
    """
    polygon = np.column_stack([loop, np.zeros(len(loop))]).ravel().tolist()
    lo, hi = loop.min(axis=0), loop.max(axis=0)
    bounds = [lo[0], hi[0], lo[1], hi[1], 0.0, 0.0]
    normal = [0.0, 0.0, 1.0]
    inside = np.zeros(len(samples), dtype=bool)
    chunk = 2000
    for start in range(0, len(samples), chunk):
        for i in range(start, min(start + chunk, len(samples))):
            x, y = samples[i]
            inside[i] = vtkPolygon.PointInPolygon([x, y, 0.0], len(loop), polygon, bounds,
                                                  normal) == 1
        report(min(start + chunk, len(samples)) / len(samples))
    return inside


def _vertices(count: int) -> vtkCellArray:
    verts = vtkCellArray()
    offsets = numpy_support.numpy_to_vtkIdTypeArray(np.arange(count + 1, dtype=np.int64), deep=True)
    ids = numpy_support.numpy_to_vtkIdTypeArray(np.arange(count, dtype=np.int64), deep=True)
    verts.SetData(offsets, ids)
    return verts


def _ids_text(rows, ids) -> str:
    return " ".join(str(int(ids[r])) for r in rows)


def _parameters(registration, ids, center_source, pairing, notes) -> dict:
    options = registration.options
    return {
        "RotationDeg": registration.rotation_deg,
        "Scale": registration.scale,
        "Translation": registration.translation,
        "Center": registration.center,
        "BendingEnergy": registration.bending_energy,
        "Anisotropy": registration.anisotropy,
        "RMSBefore": registration.rms_before,
        "RMSAfter": registration.rms_after,
        "NumberOfLandmarks": len(ids),
        "SuspectLandmarkIds": _ids_text(registration.suspects, ids),
        "DroppedLandmarkIds": _ids_text(registration.dropped, ids),
        "Method": options["method"],
        "Linear": options["linear"],
        "LinearUsed": options["linear_used"],
        "RigidLinearUsed": options["rigid_linear_used"],
        "Smoothing": str(options["smoothing"]),
        "SmoothingUsed": float(options["smoothing_used"]),
        "Anchor": options["anchor"],
        "DropSuspects": bool(options["drop_suspects"]),
        "Rigid": options["rigid"],
        "CenterSource": center_source,
        "Pairing": pairing,
        "Warnings": "\n".join(notes),
    }


# ---- the pyvista-level function --------------------------------------------------


def table_to_dict(table: vtkTable) -> dict:
    """The one-row parameter table as a dict of Python values.

    Numbers become float (int for integer columns), two-component columns
    tuples of floats, string columns str.
    """
    row = {}
    for i in range(table.GetNumberOfColumns()):
        column = table.GetColumn(i)
        name = column.GetName()
        if column.GetDataType() == VTK_STRING or not column.IsA("vtkDataArray"):
            row[name] = column.GetValue(0)
            continue
        values = array_to_numpy(column).reshape(-1)
        cast = int if values.dtype.kind in "iu" else float
        row[name] = cast(values[0]) if values.size == 1 else tuple(cast(v) for v in values)
    if "DropSuspects" in row:
        row["DropSuspects"] = bool(row["DropSuspects"])
    return row


def register_sections(fixed, moving, *, method: str = "default", linear=None, smoothing=None,
                      anchor=None, drop_suspects=None, rigid=None, center=None,
                      landmarks: str = DEFAULT_LANDMARKS,
                      moving_landmarks: str | None = None, glyph_sampling: str = "landmarks",
                      grid_spacing: float = 0.0, glyph_geometry: bool = False,
                      scale_factor: float = 1.0, pair_by_order: bool = False,
                      max_rotation: float | None = None, progress_bar: bool = False, **renamed):
    """Register `moving` onto `fixed` through :class:`SectionRegistration`.

    Parameters
    ----------
    fixed, moving : pyvista.PolyData or vtkPolyData
        Section contours with integer landmark-id point arrays. Without
        them (neither has ``LandmarkId``) the landmark pairs are found by
        matching the contours, with a warning.
    method : {"default", "paper"}, default: "default"
    linear, smoothing, anchor, drop_suspects, rigid : optional
        As in :func:`sectiontps.register`; None takes them from `method`
        (``robust=``, the old spelling of ``drop_suspects``, is refused
        naming it).
    center : (x, y), optional
        ``C``; default the area centroid of the fixed contour.
    landmarks : str, default: "LandmarkId"
        Landmark-id point array of `fixed` (and of `moving`, unless
        `moving_landmarks` is given). A name that an input lacks is an error
        naming the arrays it has.
    moving_landmarks : str, optional
    glyph_sampling : {"landmarks", "contour", "grid"}, default: "landmarks"
    grid_spacing : float, default: 0.0
        0 means 1/20 of the fixed section's larger side.
    glyph_geometry : bool, default: False
        Arrows instead of bare points with vectors.
    scale_factor : float, default: 1.0
        Arrow length per unit of deformation.
    pair_by_order : bool, default: False
        Pair point ``i`` of `fixed` with point ``i`` of `moving`, ignoring
        landmark arrays (both must have as many points).
    max_rotation : float, optional
        Without landmark ids: the largest turn, in degrees, of `moving`
        against `fixed` that the matching considers (``MaxRotation``;
        default any turn).
    progress_bar : bool, default: False
        Show a tqdm bar driven by the filter's ``ProgressEvent``.
    **renamed
        Old spellings (``robust``), refused naming the new one
        (:data:`sectiontps.options.RENAMED`).

    Returns
    -------
    aligned : pyvista.PolyData
        The moving section rigidly aligned into the fixed frame.
    glyphs : pyvista.PolyData
        The deformation glyph field.
    params : dict
        The parameter table's row (``"RotationDeg"``, ``"Translation"``...).

    Raises
    ------
    FilterError
        (a ``ValueError``) with the filter's error message, for any bad input.

    Warns
    -----
    SectionRegistrationWarning
        For every warning of the filter (pairs found from the contours,
        suspect landmarks, anisotropy).

    Examples
    --------
    >>> import pyvista as pv
    >>> from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
    >>> aligned, glyphs, params = register_sections(
    ...     pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING), method="paper")
    >>> round(params["RotationDeg"]), glyphs.n_points
    (60, 31)
    """
    import pyvista as pv

    refuse_renamed(renamed)
    if renamed:
        msg = f"register_sections() got an unexpected keyword argument {next(iter(renamed))!r}"
        raise TypeError(msg)
    algorithm = SectionRegistration()
    points = vtkDataObject.FIELD_ASSOCIATION_POINTS
    try:  # ('' for moving_landmarks, as None, means the same array as landmarks)
        OPTIONS["landmarks"].check(landmarks)
        if moving_landmarks:
            OPTIONS["landmarks"].check(moving_landmarks, "moving_landmarks")
    except ValueError as exc:
        raise FilterError(str(exc)) from None
    algorithm.SetInputArrayToProcess(0, 0, 0, points, landmarks)
    algorithm.SetInputArrayToProcess(1, 1, 0, points, moving_landmarks or landmarks)
    set_options(algorithm, (
        ("method", "Method", method), ("linear", "Linear", linear), ("smoothing", "Smoothing", smoothing),
        ("anchor", "Anchor", anchor), ("drop_suspects", "DropSuspects", drop_suspects),
        ("rigid", "Rigid", rigid),
        ("center", "Center", center), ("glyph_sampling", "GlyphSampling", glyph_sampling),
        ("grid_spacing", "GridSpacing", grid_spacing), ("glyph_geometry", "GlyphGeometry", glyph_geometry),
        ("scale_factor", "ScaleFactor", scale_factor), ("pair_by_order", "PairByOrder", pair_by_order),
        ("max_rotation", "MaxRotation", keyword_option("max_rotation", max_rotation)),
    ))
    for port, data in enumerate((fixed, moving)):
        if not isinstance(data, vtkPolyData):
            kind = type(data).__name__
            which = "fixed" if port == 0 else "moving"
            msg = f"{which} must be a pyvista.PolyData or vtkPolyData, got {kind}"
            raise TypeError(msg)
        algorithm.SetInputDataObject(port, data)
    algorithm.run_for_python(progress_bar="SectionRegistration" if progress_bar else None)
    for note in table_to_dict(algorithm.GetOutputDataObject(2))["Warnings"].split("\n"):
        if note:
            warnings.warn(note, SectionRegistrationWarning, stacklevel=2)
    aligned = pv.wrap(algorithm.GetOutputDataObject(0)).copy(deep=False)
    glyphs = pv.wrap(algorithm.GetOutputDataObject(1)).copy(deep=False)
    return aligned, glyphs, table_to_dict(algorithm.GetOutputDataObject(2))
