"""Register a whole stack of sections: each to its neighbour, composed towards a reference.

Every section is registered to its neighbour on the side of the reference
section (by default the middle one, which halves the drift of the composed
transforms), from landmark pairs found automatically
(:func:`sectiontps.correspondence.match_sections`) or from hand landmarks.
The pairwise registrations are independent, so they can run on any
:class:`concurrent.futures.Executor`. Composing them gives each section's
rigid transform into the reference frame; ``drift="trend"`` then removes the
slow part of those transforms, which is drift and straightening rather than
acquisition misalignment. A known microtome compression (``compression=``) is
undone in the aligned frame, where the knife's direction is the same for
every section: a first pass aligns the stack as cut, every section is
stretched along the cutting direction turned by its own alignment
(:func:`decompress`), and a second pass registers the corrected sections.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .contours import arc_length, area_centroid, as_contour, listed, self_intersections, signed_area
from .correspondence import (
    DEFAULT_MAX_AMBIGUITY,
    DEFAULT_MAX_RESIDUAL,
    Correspondence,
    check_match_options,
    match_sections,
)
from .errors import RegistrationError
from .flags import Flag
from .landmarks import distinct_mask
from .options import check_option
from .registration import Registration, check_pair_options, register, register_procrustes
from .rigid import RigidTransform
from .units import stack_in_unit, stack_result_in_units
from .validation import ArgumentTypeError, as_real_array, power_of_two_scale

__all__ = [
    "ALIGNMENTS",
    "DRIFT_MODES",
    "STACK_METHODS",
    "TABLE_COLUMNS",
    "PairResult",
    "StackResult",
    "StackSection",
    "StackWarning",
    "as_stack",
    "check_compression",
    "decompress",
    "register_pair",
    "register_stack",
]

#: ``"none"``: compose the pairwise transforms as they are. ``"trend"``: keep
#: the stack's large-scale shape and remove only section-to-section jitter.
DRIFT_MODES = ("none", "trend")
#: How each pair is registered from its landmark pairs: the constrained
#: thin-plate spline (``"default"``, ``"paper"``, see :data:`sectiontps.METHODS`)
#: or the least-squares rigid fit (``"procrustes"``).
STACK_METHODS = ("default", "paper", "procrustes")
#: A pair flagged as failed keeps its fit as the section's best guess only
#: when its residual is below this many times ``max_residual`` (and it is not
#: ambiguous); otherwise the section is carried with its neighbour.
BEST_GUESS_RESIDUAL = 1.25
#: Default width of the drift filter, in section spacings.
DRIFT_SIGMA_SECTIONS = 5.0
#: Where a stack's alignment comes from (see :func:`register_stack`).
ALIGNMENTS = ("auto", "stored", "refine")
#: ``alignment="refine"``: the largest turn of a section against its
#: neighbour searched, in degrees (stored alignments are already close).
REFINE_MAX_ROTATION = 10.0
#: ``alignment="refine"`` (and sections that came in aligned): weight of the
#: prior "no change" on each section against one pairwise step. 1 lets the
#: traces move a section that both its neighbours place elsewhere two thirds of
#: the way, and holds a run of pairs biased alike (outlines that change shape
#: from section to section) to about one step's worth instead of their sum: on
#: the aligned mystery-object series, refine turned sections by a median 0.55
#: and at most 5.0 degrees with 1, 1.1 and 11.2 with 0.25.
REFINE_PRIOR_WEIGHT = 1.0
#: A section whose turn differs from its neighbours' by more than this many
#: degrees is flagged ``jump`` (where neighbours should agree).
JUMP_DEG = 10.0
#: ``alignment="auto"``: sections whose median confident pair turns by less
#: than this (degrees), and whose pairs' shifts change from one pair to the
#: next by less than ``ALIGNED_SHIFT`` of the sections' RMS radius (median),
#: came in aligned (by hand, by the microscope): they are
#: corrected against that, as ``"refine"`` does, rather than chained, which
#: would only add up the pairs' errors (on an aligned RECONSTRUCT series the
#: chain turned sections by a median 6.7 degrees, anchored 0).
ALIGNED_TURN_DEG = 5.0
ALIGNED_SHIFT = 0.05
#: The stack learns how far its confident pairs turn once it has this many.
LEARN_PAIRS = 5
#: A pair turning further than this many times the 90th percentile of the
#: confident pairs' turns (and at least ``JUMP_DEG`` further) is matched again
#: within that range.
LEARN_FACTOR = 3.0
#: A pair whose fit scales outside this range is degenerate (sections are
#: cut from one block: neighbours are never half or twice the size).
SCALE_RANGE = (0.5, 2.0)


class StackWarning(UserWarning):
    """A stack problem that was worked around (reordered sections, a bad contour)."""


@dataclass(frozen=True)
class StackSection:
    """One section of a stack: its position and its named closed contours.

    Parameters
    ----------
    z : float
        Position along the cutting axis.
    structures : tuple of (str or None, (m, 2) ndarray)
        The closed contours; the name (None when unnamed) pairs structures
        between sections.
    landmark_ids : tuple of ((m,) int ndarray or None)
        Per structure, optional hand-landmark ids per vertex (-1: none);
        equal ids on neighbouring sections are the same landmark.
    index : int
        Position in the input (before sorting by z).
    name : str
        Label used in messages and tables.
    """

    z: float
    structures: tuple
    landmark_ids: tuple
    index: int
    name: str

    @cached_property
    def centre(self) -> np.ndarray:
        """Area-weighted mean of the structures' area centroids (0, 0 when empty; read-only)."""
        centre = _section_centre(self)
        centre.setflags(write=False)
        return centre


@dataclass(frozen=True)
class PairResult:
    """The registration of one section onto its neighbour towards the reference.

    Attributes
    ----------
    correspondence : Correspondence or None
        The landmark pairs (fixed = neighbour, moving = this section).
    registration : Registration or None
        The fit; None when there are no usable pairs (none matched, a mirror
        image, an ambiguous rotation) or the fit was refused. Pairs flagged as failed are still
        fitted: the result is the section's best guess, but it is not composed
        into the sections beyond it.
    error : str or None
        Why the registration is not to be trusted (None when it is).
    flags : tuple of Flag
        The reasons this pair is marked, as decided while matching and
        fitting it (:class:`sectiontps.flags.Flag`).
    rigid : RigidTransform or None
        The rigid step composed into the stack when it is not the fit's own:
        a component the traces do not determine (the turn of a round
        outline) is kept at its prior, no relative change.
    """

    correspondence: Correspondence | None
    registration: Registration | None
    error: str | None
    flags: tuple = ()
    rigid: RigidTransform | None = None

    @property
    def ok(self) -> bool:
        """True when the registration can be trusted and composed into the stack."""
        return self.error is None and self.registration is not None

    @property
    def composable(self) -> bool:
        """True when the sections beyond may be composed through this one: trusted, and the
        traces determine both its turn and its shift (a step kept at its prior places this
        section as well as can be, but passes no information on)."""
        return self.ok and not {Flag.ROTATION_UNDETERMINED, Flag.TRANSLATION_UNDETERMINED} & set(self.flags)

    @property
    def why_not_composable(self) -> str:
        """Why :attr:`composable` is False, in words (empty when it is True)."""
        if self.composable:
            return ""
        return self.error or "; ".join(self.correspondence.reasons if self.correspondence else ()) or "no fit"

    @property
    def transform(self) -> RigidTransform:
        """The rigid step (fixed -> moving) that the stack composes: the identity without a fit."""
        if self.rigid is not None:
            return self.rigid
        return self.registration.rigid if self.registration is not None else RigidTransform()


@dataclass(frozen=True)
class StackResult:
    """A registered stack.

    Attributes
    ----------
    sections : tuple of StackSection
        Sorted by z.
    reference : int
        Position (in ``sections``) of the reference section.
    drift : str
        The drift mode used.
    steps : tuple of (PairResult or None)
        Per section, its registration onto its neighbour (None for the
        reference and for sections without contours).
    neighbours : tuple of int
        Per section, the position of the section it was registered to (-1
        for the reference and for sections without contours).
    composed : tuple of RigidTransform
        Per section, the composed transform section frame -> reference frame,
        before drift control.
    transforms : tuple of RigidTransform
        The same after drift control: what aligns the stack.
    compression : (float, float) or None
        The ``(factor, cutting_direction_deg)`` undone (None: none), the
        direction in the reference section's frame (the aligned frame).
        ``sections`` then hold the corrected contours, still in each
        section's acquired frame, and ``steps``, ``composed`` and
        ``transforms`` are those of the corrected sections.
    cutting_directions : tuple of float
        Per section, the cutting direction in its own acquired frame, degrees
        (empty without a compression): the direction its contours were
        stretched along, ``cutting_direction_deg`` minus the section's
        rotation into the reference frame found by the first pass.
    flags : tuple of tuple of str
        Per section: ``reference``, ``empty``, ``failed`` (its pairs or fit
        were refused: carried with its neighbour's transform), ``mirrored``,
        ``ambiguous``, ``unmatched`` (structures without a partner),
        ``self-intersecting``, ``dropped-contour``.
    warnings : tuple of str
        Everything that was worked around, in words.
    drift_shares : tuple of float
        With ``drift="trend"``: how much of the smooth trend of the rotation
        and of the x and y translation was taken out (1 all, 0 none; see
        :func:`register_stack`); empty otherwise.
    frame : {"reference", "input", "references"}
        The aligned frame: the reference section's (its neighbours chained
        onto it), the input's own (``alignment`` stored or refine, or
        sections that came in aligned: each corrected against where it
        was; for a series, the series' aligned frame), or that of the
        ``references``. The table's ``Frame`` column.
    """

    sections: tuple[StackSection, ...]
    reference: int
    drift: str
    steps: tuple
    neighbours: tuple[int, ...]
    composed: tuple[RigidTransform, ...]
    transforms: tuple[RigidTransform, ...]
    flags: tuple[tuple[str, ...], ...]
    warnings: tuple[str, ...]
    options: dict = field(default_factory=dict)
    compression: tuple[float, float] | None = None
    cutting_directions: tuple[float, ...] = ()
    drift_shares: tuple[float, ...] = ()
    frame: str = "reference"

    @property
    def failed(self) -> tuple[int, ...]:
        """Positions of the sections whose registration failed."""
        return tuple(i for i, f in enumerate(self.flags) if "failed" in f)

    def decompressed(self, position: int, points) -> np.ndarray:
        """Points ``(m, 2)`` of section ``position`` (acquired frame), compression undone.

        What ``transforms[position]`` expects: the stretch of :func:`decompress`
        by ``1 / factor`` along ``cutting_directions[position]`` about the
        section's contour centroid, as applied to its contours (the points
        unchanged without a compression). ``transforms[position]`` of the
        result is the corrected, aligned geometry.
        """
        points = np.asarray(points, dtype=float)
        section = self.sections[position]
        if self.compression is None or not section.structures:
            return points
        # stretching about the centroid keeps it, so the corrected contours give it back
        centre = np.vstack([p for _, p in section.structures]).mean(axis=0)
        direction = self.cutting_directions[position]
        return decompress(points, self.compression[0], direction, center=centre)

    def aligned(self, position: int) -> list[tuple[str | None, np.ndarray]]:
        """The contours of section ``position`` in the reference frame, ``(m, 3)`` with z."""
        section = self.sections[position]
        out = []
        for name, pts in section.structures:
            moved = self.transforms[position](pts)
            out.append((name, np.column_stack([moved, np.full(len(moved), section.z)])))
        return out

    def table(self) -> dict[str, np.ndarray]:
        """The per-section table: one entry per column, one row per section (sorted by z).

        Every column is described, with its unit, in :data:`TABLE_COLUMNS`.
        Rotations and translations follow one convention, that of
        :func:`sectiontps.register`: the map from the fixed frame to the
        moving section as acquired. ``RotationDeg``, ``TranslationX``,
        ``TranslationY``: the section's misalignment, aligned frame ->
        section, at the section's aligned centroid ``CentroidX``,
        ``CentroidY`` (the inverse of :attr:`transforms`, which align it). ``StepRotationDeg``,
        ``StepTranslationX``, ``StepTranslationY``, ``Scale``,
        ``BendingEnergy``, ``Anisotropy``: the pairwise registration, fixed =
        neighbour, moving = this section (the rigid step composed, about the
        neighbour's matched centroid). Then ``Landmarks``,
        ``CorrespondenceResidual``, ``Ambiguity``, ``Compression`` and
        ``CuttingDirectionDeg`` (the correction undone, the direction in the
        reference frame), ``SectionCuttingDirectionDeg`` (the direction in
        the section's acquired frame, :attr:`cutting_directions`; factor 1
        and directions 0 without a correction), ``Failed``, ``Flags``
        (:class:`sectiontps.flags.Flag` values, comma-separated), ``Frame``
        (:attr:`frame`).
        Values are never NaN: a section without a registration has step
        rotation 0, scale 1, energy and anisotropy 0 and says so in ``Flags``.
        """
        rows = [self._row(i) for i in range(len(self.sections))]
        return {key: np.array([r[key] for r in rows]) for key in rows[0]}

    def _row(self, i: int) -> dict:
        section = self.sections[i]
        final = self.transforms[i]
        centre = section.centre
        # reported as every output reports it: aligned frame -> section as acquired
        # (fixed -> moving, as register() does), the inverse of what aligns it
        aligned_centre = final(centre[None])[0]
        misaligned = centre - aligned_centre
        step = self.steps[i]
        reg = step.registration if step is not None else None
        corr = step.correspondence if step is not None else None
        nb = self.neighbours[i]
        factor, direction = self.compression or (1.0, 0.0)
        own = self.cutting_directions[i] if self.compression is not None else 0.0
        return {
            "Section": section.index,
            "Name": section.name,
            "Z": section.z,
            "Neighbour": self.sections[nb].index if nb >= 0 else -1,
            "RotationDeg": -final.angle_deg,
            "TranslationX": misaligned[0],
            "TranslationY": misaligned[1],
            "CentroidX": aligned_centre[0],
            "CentroidY": aligned_centre[1],
            "StepRotationDeg": step.transform.angle_deg if step is not None else 0.0,
            "StepTranslationX": step.transform.translation[0] if step is not None else 0.0,
            "StepTranslationY": step.transform.translation[1] if step is not None else 0.0,
            "Scale": reg.scale if reg is not None else 1.0,
            "BendingEnergy": float(reg.bending_energy or 0.0) if reg is not None else 0.0,
            "Anisotropy": float(reg.anisotropy or 0.0) if reg is not None else 0.0,
            "Landmarks": len(corr.fixed) if corr is not None else 0,
            "CorrespondenceResidual": corr.residual if corr is not None else 0.0,
            "Ambiguity": corr.ambiguity if corr is not None else 0.0,
            "Compression": factor,
            "CuttingDirectionDeg": direction,
            "SectionCuttingDirectionDeg": own,
            "Failed": "failed" in self.flags[i],
            "Flags": ",".join(self.flags[i]),
            "Frame": self.frame,
        }


#: Every column of :meth:`StackResult.table`: (unit, meaning). ``sections.csv``
#: gets them as a sidecar, ``docs/outputs.md`` lists them.
TABLE_COLUMNS = {
    "Section": ("", "the section's position in the input (before sorting by z)"),
    "Name": ("", "the section's label"),
    "Z": ("length", "position along the cutting axis"),
    "Neighbour": ("", "input position of the section it was registered onto (-1: none)"),
    "RotationDeg": ("degrees", "misalignment: turn of the map aligned frame -> section as acquired, "
                    "counter-clockwise (the inverse of what aligns it)"),
    "TranslationX": ("length", "misalignment: shift of the section's aligned centroid by that map, x"),
    "TranslationY": ("length", "misalignment: shift of the section's aligned centroid by that map, y"),
    "CentroidX": ("length", "the section's centroid in the aligned frame, x: where that map is taken"),
    "CentroidY": ("length", "the section's centroid in the aligned frame, y"),
    "StepRotationDeg": ("degrees", "turn of the rigid step composed: neighbour -> this section"),
    "StepTranslationX": ("length", "shift of that step at the neighbour's matched centroid, x"),
    "StepTranslationY": ("length", "shift of that step at the neighbour's matched centroid, y"),
    "Scale": ("", "isotropic scale of the pairwise fit (1: none; outside [0.5, 2] flagged scale)"),
    "BendingEnergy": ("", "bending energy of the pairwise spline (dimensionless, normalised coordinates)"),
    "Anisotropy": ("", "non-similarity part of the plain spline's linear part (0: isotropic)"),
    "Landmarks": ("", "landmark pairs the pairwise fit used"),
    "CorrespondenceResidual": ("", "trimmed RMS misfit of the matched outlines over their RMS radius"),
    "Ambiguity": ("", "score of the best answer over that of the best one turned > 10 degrees away "
                  "(near 1: the outline does not tell its turn)"),
    "Compression": ("", "microtome compression factor undone (1: none)"),
    "CuttingDirectionDeg": ("degrees", "cutting direction of that correction, in the aligned frame"),
    "SectionCuttingDirectionDeg": ("degrees", "the same direction in the section's acquired frame"),
    "Failed": ("", "1: its registration is not trusted (carried or kept as a best guess)"),
    "Flags": ("", "comma-separated reasons (sectiontps.flags.Flag): " + ", ".join(f.value for f in Flag)),
    "Frame": ("", "the aligned frame: reference (the reference section's), input (the sections' own, "
              "or the series' aligned frame) or references (the block faces')"),
}


def _section_centre(section: StackSection) -> np.ndarray:
    """Area-weighted mean of the structures' area centroids (0, 0 when empty)."""
    if not section.structures:
        return np.zeros(2)
    weights, centres = [], []
    unit = power_of_two_scale(*(pts for _, pts in section.structures))  # exact; areas cannot overflow
    for _, pts in section.structures:
        area = abs(signed_area(pts / unit))
        weights.append(area)
        centres.append(area_centroid(pts) if area > 0 else pts.mean(axis=0))
    weights = np.asarray(weights)
    if weights.sum() <= 0:
        return np.mean(centres, axis=0)
    return np.average(np.asarray(centres), axis=0, weights=weights)


def check_compression(compression) -> tuple[float, float] | None:
    """``(factor, cutting_direction_deg)`` as floats, or None for no correction (also factor 1).

    Raises
    ------
    ValueError
        Not a pair of finite numbers, or a factor outside (0, 1] (a section
        is never longer than the block face it was cut from), naming the value.

    Examples
    --------
    >>> check_compression((0.9, 30))
    (0.9, 30.0)
    >>> check_compression((1.0, 30)) is None
    True
    >>> check_compression((1.2, 30))
    Traceback (most recent call last):
    ...
    ValueError: compression factor must be in (0, 1] (section height / block face height), got 1.2
    """
    if compression is None:
        return None
    try:
        factor, direction = (float(v) for v in compression)
    except (TypeError, ValueError):
        msg = f"compression must be None or (factor, cutting_direction_deg), got {compression!r}"
        raise ValueError(msg) from None
    if not np.isfinite(direction):
        msg = f"compression cutting direction must be a finite angle in degrees, got {direction!r}"
        raise ValueError(msg)
    if not (np.isfinite(factor) and 0.0 < factor <= 1.0):
        msg = (
            "compression factor must be in (0, 1] (section height / block face height), "
            f"got {factor!r}"
        )
        raise ValueError(msg)
    return None if factor == 1.0 else (factor, direction)


def decompress(points, factor: float, direction_deg: float, center) -> np.ndarray:
    """Undo a section's compression along the cutting direction.

    Parameters
    ----------
    points : (m, 2) array_like
        Points of the section as cut (compressed).
    factor : float
        Compression, in (0, 1]: section length / block face length along the
        cutting direction, as measured by the user.
    direction_deg : float
        Cutting direction (the knife's travel) in the section's frame,
        degrees from the x axis.
    center : (2,) array_like
        The point that stays in place.

    Returns
    -------
    (m, 2) ndarray
        The points stretched by ``1 / factor`` along the cutting direction.

    Notes
    -----
    With the unit cutting direction :math:`u = (\\cos\\alpha, \\sin\\alpha)` and
    the factor :math:`s`, the cut compresses a section to
    :math:`c + (I - (1 - s) u u^T)(x - c)`; its inverse, applied here, is

    .. math:: x' = c + \\left(I + (1/s - 1)\\, u u^T\\right)(x - c),

    which leaves the component across the cut alone and multiplies areas by
    :math:`1/s`. The compression is not visible in the sections themselves
    (neighbours are compressed alike), so it has to be measured: block face
    height over section height.

    Examples
    --------
    A circle of radius 10 cut along the x axis at 80 % comes back round:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    >>> cut = np.column_stack([8 * np.cos(t), 10 * np.sin(t)])
    >>> np.round(np.hypot(*decompress(cut, 0.8, 0.0, (0, 0)).T), 12)
    array([10., 10., 10., 10., 10., 10., 10., 10.])
    """
    points = np.asarray(points, dtype=float)
    centre = np.asarray(center, dtype=float)
    a = np.radians(direction_deg)
    u = np.array([np.cos(a), np.sin(a)])
    offset = points - centre
    return centre + offset + (1.0 / factor - 1.0) * np.outer(offset @ u, u)


def _decompressed(section: StackSection, factor: float, direction: float) -> StackSection:
    """The section with every contour stretched about the centroid of all its contour points."""
    if not section.structures:
        return section
    centre = np.vstack([p for _, p in section.structures]).mean(axis=0)
    structures = tuple(
        (name, decompress(pts, factor, direction, center=centre))
        for name, pts in section.structures
    )
    return replace(section, structures=structures)


def _structure_entries(structures, where: str):
    """``[(name, points, ids or None), ...]`` from a mapping, an array or a sequence."""
    if isinstance(structures, Mapping):
        return [(str(k), v, None) for k, v in structures.items()]
    arr = None
    try:  # complex values, strings and objects are not converted (an array's: refused, naming it)
        arr = as_real_array(structures, f"{where}, contour 0")
    except ValueError:
        if isinstance(structures, np.ndarray):
            raise
    if arr is not None and arr.ndim == 2:
        return [(None, arr, None)]
    if not isinstance(structures, Sequence) or isinstance(structures, str):
        msg = (
            f"{where}: structures must be a mapping, a sequence or an (m, 2) array, "
            f"got {type(structures).__name__}"
        )
        raise ArgumentTypeError(msg)
    out = []
    for entry in structures:
        if (
            isinstance(entry, tuple | list)
            and len(entry) in (2, 3)
            and (entry[0] is None or isinstance(entry[0], str))
        ):
            out.append((entry[0], entry[1], entry[2] if len(entry) == 3 else None))
        else:
            out.append((None, entry, None))
    return out


def _from_input(item, index: int, stored: bool = False) -> tuple[float, list, str]:
    """(z, entries, name) of one input section of any accepted kind.

    A series section gives its traces in its image frame, or with ``stored``
    in the series' aligned frame (its stored alignment applied exactly).
    """
    if isinstance(item, StackSection):
        entries = [
            (n, p, ids) for (n, p), ids in zip(item.structures, item.landmark_ids, strict=True)
        ]
        return item.z, entries, item.name
    if hasattr(item, "traces") and hasattr(item, "z"):  # sectiontps.io.series.Section
        traces = item.transformed_traces() if stored else item.traces
        entries = [(t.name, t.points, None) for t in traces if t.closed]
        return float(item.z), entries, f"section {getattr(item, 'index', index)}"
    if isinstance(item, tuple | list) and len(item) == 2:
        z, structures = item
        return z, _structure_entries(structures, f"section {index}"), f"section {index}"
    msg = (
        f"section {index} must be a (z, structures) pair, a StackSection or a series Section, "
        f"got {type(item).__name__}"
    )
    raise ArgumentTypeError(msg)


def as_stack(sections, *, stored: bool = False) -> tuple[list[StackSection], list[str]]:
    """Check a stack and sort it by z.

    Returns the sections sorted by z and the warnings about what was worked
    around: sections out of z order (sorted), contours with fewer than 3
    points (dropped), self-intersecting contours (kept), sections left
    without contours (kept, registered to nobody). With ``stored``, series
    sections (:class:`sectiontps.io.series.Section`) give their traces in
    the series' aligned frame instead of their image frame.

    Raises
    ------
    ValueError
        An empty stack, a non-finite z, or two sections at the same z (named).
    """
    ordered, notes, _ = _checked_stack(sections, stored)
    return ordered, notes


def _checked_stack(sections, stored: bool = False):
    """:func:`as_stack` and, per sorted section, the flags its contours earned."""
    items = list(sections)
    if not items:
        msg = "the stack has no sections"
        raise ValueError(msg)
    notes: list[str] = []
    parsed, earned = [], []
    for index, item in enumerate(items):
        z, entries, name = _from_input(item, index, stored)
        flags: set[Flag] = set()
        try:
            z = float(z)
        except (TypeError, ValueError, OverflowError):
            msg = f"{name}: z must be a number, got {z!r}"
            raise ArgumentTypeError(msg) from None
        if not np.isfinite(z):
            msg = f"{name}: z must be finite, got {z!r}"
            raise ValueError(msg)
        structures, ids_list = [], []
        for k, (sname, pts, ids) in enumerate(entries):
            label = f"{name}, contour {sname if sname is not None else k!r}"
            arr = as_real_array(pts, label)
            if arr.ndim == 2 and len(arr) < 3:
                notes.append(f"{label} has {len(arr)} points (fewer than 3): dropped")
                flags.add(Flag.DROPPED_CONTOUR)
                continue
            arr = as_contour(arr, name=label)
            if ids is not None:
                ids = np.asarray(ids).reshape(-1)
                if len(ids) != len(arr) or not np.issubdtype(ids.dtype, np.integer):
                    msg = (
                        f"{label}: landmark ids must be {len(arr)} integers, "
                        f"got {ids.dtype} of shape {ids.shape}"
                    )
                    raise ValueError(msg)
            crossings = self_intersections(arr)
            if crossings:
                flags.add(Flag.SELF_INTERSECTING)
                notes.append(
                    f"{label} intersects itself ({len(crossings)} crossing segment pairs, first "
                    f"{crossings[0]}): kept, but its area and matching may be wrong"
                )
            structures.append((sname, arr))
            ids_list.append(ids)
        if not structures:
            notes.append(f"{name} has no contour: kept, not registered")
        parsed.append(StackSection(z, tuple(structures), tuple(ids_list), index, name))
        earned.append(flags)
    zs = np.array([s.z for s in parsed])
    order = np.argsort(zs, kind="stable")
    dup = [
        (parsed[order[i]], parsed[order[i + 1]])
        for i in range(len(order) - 1)
        if zs[order[i]] == zs[order[i + 1]]
    ]
    if dup:
        shown = "; ".join(f"{a.name} and {b.name} at z = {a.z:g}" for a, b in dup)
        msg = f"sections share a z position: {shown}"
        raise ValueError(msg)
    if (np.diff(zs) < 0).any():
        notes.insert(0, "sections were not in z order: sorted by z")
    _check_units(parsed)
    return [parsed[i] for i in order], notes, [earned[i] for i in order]


#: A section whose outline is this many times longer or shorter than the
#: stack's median section's is taken to be in other units (an organ's tip is
#: a few hundred times smaller at most): refused where it enters.
UNITS_RATIO_MAX = 1e5


def _check_units(parsed: list[StackSection]) -> None:
    """Refuse a section whose outline length is out of all proportion to the others' (other units)."""
    lengths = np.array([sum(arc_length(p) for _, p in s.structures) for s in parsed])
    has = lengths > 0
    if has.sum() < 2:
        return
    median = float(np.median(lengths[has]))
    for section, length in zip(parsed, lengths, strict=True):
        if length > 0 and max(length / median, median / length) > UNITS_RATIO_MAX:
            msg = (f"{section.name}: its contours are {length / median:.3g} times as long as the "
                   f"median section's (more than {UNITS_RATIO_MAX:g} times longer or shorter): "
                   "are all sections in the same units?")
            raise ValueError(msg)


def _landmark_map(fixed: StackSection, moving: StackSection) -> dict:
    """Hand landmarks shared by equal ids, for structures named once in each section."""
    out = {}
    names_f = [n for n, _ in fixed.structures]
    names_m = [n for n, _ in moving.structures]
    for k, (name, _) in enumerate(fixed.structures):
        ids_f = fixed.landmark_ids[k]
        if ids_f is None or names_f.count(name) != 1 or names_m.count(name) != 1:
            continue
        ids_m = moving.landmark_ids[names_m.index(name)]
        if ids_m is None:
            continue
        common = np.intersect1d(ids_f[ids_f >= 0], ids_m[ids_m >= 0])
        if common.size:
            rows = [
                (int(np.flatnonzero(ids_f == c)[0]), int(np.flatnonzero(ids_m == c)[0]))
                for c in common
            ]
            out[name if name is not None else f"#{k}"] = np.array(rows, dtype=int)
    return out


def register_pair(
    fixed: StackSection,
    moving: StackSection,
    *,
    method: str = "default",
    match_options: Mapping | None = None,
    register_options: Mapping | None = None,
) -> PairResult:
    """Find landmark pairs between two sections and register them.

    A top-level function of plain data, so an executor can run it in another
    process. Failures are returned, not raised: the pairs are flagged
    (:attr:`Correspondence.failed`) or the fit refused (a
    :class:`~sectiontps.RegistrationError`), and ``error`` says which. Pairs
    flagged only mildly (residual up to ``BEST_GUESS_RESIDUAL`` times the
    limit, not ambiguous, not mirrored) are still fitted, as the section's
    best guess. Only the inlier pairs of the robust matching are fitted.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> a = np.column_stack([40 * np.cos(t) + 6 * np.cos(2 * t), 25 * np.sin(t)])
    >>> b = a @ np.array([[0.8, 0.6], [-0.6, 0.8]]) + [5, 3]   # 36.87 degrees
    >>> (s0, s1), _ = as_stack([(0.0, {"organ": a}), (1.0, {"organ": b})])
    >>> result = register_pair(s0, s1, method="procrustes")
    >>> result.ok, round(result.registration.rotation_deg, 2)
    (True, 36.87)
    """
    options = {**(match_options or {})}
    landmarks = _landmark_map(fixed, moving)
    if landmarks:
        options["landmarks"] = landmarks
    corr = match_sections(list(fixed.structures), list(moving.structures), **options)
    # a turn the outlines do not fix (a round one) is the prior's to keep, not a
    # failure: the pairs still place the rest (Correspondence.rotation_determined)
    turn_open = not corr.rotation_determined
    kept = _KEPT_AT_PRIOR if turn_open else _UNDETERMINED
    reasons = [r for r, code in zip(corr.reasons, corr.failures, strict=True) if code not in kept]
    problem = "; ".join(reasons) if corr.failed and reasons else None
    ambiguous = corr.ambiguity > options.get("max_ambiguity", DEFAULT_MAX_AMBIGUITY)
    poor = corr.residual > BEST_GUESS_RESIDUAL * options.get("max_residual", DEFAULT_MAX_RESIDUAL)
    flags = _match_flags(corr, ambiguous and not turn_open)
    # an ambiguous or poor match has no best guess (a symmetric outline turned
    # 180 degrees, an outline that changed too much)
    if corr.mirrored or (ambiguous and not turn_open) or poor or len(corr.fixed) < 3:
        return PairResult(corr, None, problem, flags)
    centre = _matched_centre(fixed, corr)
    # outline without a counterpart (a joining limb) would only pull the fit
    keep = corr.inlier if corr.inlier.sum() >= 3 else np.ones(len(corr.fixed), dtype=bool)
    # two samples matched onto one point of the other outline (a corner) are one landmark
    keep = keep & distinct_mask(corr.moving)
    pts_f, pts_m = corr.fixed[keep], corr.moving[keep]
    try:
        if method == "procrustes":
            reg = register_procrustes(pts_f, pts_m, center=centre, **(register_options or {}))
        else:
            reg = register(pts_f, pts_m, method=method, center=centre, **(register_options or {}))
    except RegistrationError as exc:  # (the match's own problem, if any, first)
        return PairResult(corr, None, "; ".join(filter(None, [problem, str(exc)])), flags)
    if not SCALE_RANGE[0] <= reg.scale <= SCALE_RANGE[1]:
        problem = "; ".join(
            filter(None, [problem, f"the fit scales by {reg.scale:.3g}, outside {list(SCALE_RANGE)}"])
        )
        return PairResult(corr, reg, problem, (*flags, Flag.SCALE))
    return PairResult(corr, reg, problem, flags, _kept_prior(corr, reg))


#: The :attr:`~sectiontps.correspondence.Correspondence.failures` of a
#: component the outlines do not determine (kept at its prior, not a failure
#: of the pair), and the ambiguity that an undetermined turn is the same fact as.
_UNDETERMINED = ("rotation-undetermined", "translation-undetermined")
_KEPT_AT_PRIOR = (*_UNDETERMINED, "ambiguous")


def _match_flags(corr: Correspondence, ambiguous: bool) -> tuple[Flag, ...]:
    """The flags a correspondence earns, decided from its fields."""
    flags = []
    if corr.mirrored:
        flags.append(Flag.MIRRORED)
    if ambiguous:
        flags.append(Flag.AMBIGUOUS)
    if corr.unmatched_fixed or corr.unmatched_moving:
        flags.append(Flag.UNMATCHED)
    if not corr.rotation_determined:
        flags.append(Flag.ROTATION_UNDETERMINED)
    if not corr.translation_determined:
        flags.append(Flag.TRANSLATION_UNDETERMINED)
    return tuple(flags)


def _kept_prior(corr: Correspondence, reg: Registration) -> RigidTransform | None:
    """The step with what the traces do not determine kept at no change (None: the fit's own)."""
    turn, shift = corr.rotation_determined, corr.translation_determined
    if turn and shift:
        return None
    rigid = reg.rigid
    return RigidTransform(
        rigid.angle_deg if turn else 0.0, rigid.translation if shift else np.zeros(2), rigid.center
    )


def _matched_centre(section: StackSection, corr: Correspondence) -> np.ndarray:
    """The fixed section's centre of mass over the structures that were matched."""
    used = StackSection(
        section.z, tuple(section.structures[i] for i, _ in corr.pairs), (), 0, section.name
    )
    return used.centre


def _reference_position(reference, sections: list[StackSection]) -> int:
    filled = [i for i, s in enumerate(sections) if s.structures]
    if not filled:
        msg = "no section of the stack has a contour"
        raise ValueError(msg)
    if reference == "middle":
        return filled[(len(filled) - 1) // 2]
    if isinstance(reference, bool) or not isinstance(reference, int | np.integer):
        msg = f"reference must be 'middle' or a section index, got {reference!r}"
        raise ValueError(msg)
    matches = [i for i, s in enumerate(sections) if s.index == int(reference)]
    if not matches:
        msg = f"reference {reference} is not a section index (0 to {len(sections) - 1})"
        raise ValueError(msg)
    if not sections[matches[0]].structures:
        msg = f"reference section {reference} ({sections[matches[0]].name}) has no contour"
        raise ValueError(msg)
    return matches[0]


def _neighbours(sections: list[StackSection], roots, blocked=frozenset()) -> list[int]:
    """Per section with contours, the next section with contours towards its root.

    Its root is the nearest one (a tie goes to the lower) whose side towards
    the section is not ``blocked`` (``(root, +1 or -1)``: a section on that
    side could not be registered onto it), else the nearest. The roots (the
    reference section, or the sections placed by their references) get -1,
    as do sections without contours.
    """
    placed = np.sort(np.fromiter(roots, dtype=int))
    out = [-1] * len(sections)
    for i, section in enumerate(sections):
        if i in roots or not section.structures:
            continue
        k = int(np.searchsorted(placed, i))
        candidates = [int(placed[j]) for j in (k - 1, k) if 0 <= j < len(placed)]
        open_ = [r for r in candidates if (r, 1 if i > r else -1) not in blocked] or candidates
        root = min(open_, key=lambda r: (abs(i - r), r))
        out[i] = _next_with_contours(sections, i, 1 if root > i else -1)  # the root has some
    return out


def _next_with_contours(sections, i: int, step: int) -> int:
    """The first section with contours after ``i`` in direction ``step`` (-1: none)."""
    j = i + step
    while 0 <= j < len(sections) and not sections[j].structures:
        j += step
    return j if 0 <= j < len(sections) else -1


def _other_side(sections, neighbours, roots, i: int) -> int | None:
    """The section with contours past ``i``, away from its neighbour, if its chain avoids ``i``."""
    nb = neighbours[i]
    if nb < 0:
        return None
    j = _next_with_contours(sections, i, 1 if i > nb else -1)
    if j < 0:
        return None
    k = j
    while k >= 0 and k not in roots:
        if k == i:
            return None
        k = neighbours[k]
    return j if k in roots else None


def _chain_order(neighbours, roots) -> list[int]:
    """All positions, each after the neighbour it is registered onto."""
    depth = [-1] * len(neighbours)
    for i in range(len(neighbours)):
        path, j = [], i
        while depth[j] < 0 and j not in roots and neighbours[j] >= 0:
            path.append(j)
            j = neighbours[j]
        level = max(depth[j], 0)
        depth[j] = level
        for k in reversed(path):
            level += 1
            depth[k] = level
    return sorted(range(len(neighbours)), key=lambda i: depth[i])


def _check_choice(name: str, value, choices) -> str:
    if value not in choices:
        msg = f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}"
        raise ValueError(msg)
    return value


def register_stack(
    sections,
    *,
    reference="middle",
    drift: str = "none",
    drift_sigma: float | None = None,
    method: str = "default",
    executor: Executor | None = None,
    progress: Callable[[float], object] | None = None,
    match_options: Mapping | None = None,
    compression=None,
    references=None,
    alignment: str = "auto",
    input_aligned: bool | None = None,
    samples: int | None = None,
    max_rotation: float | None = None,
    **register_options,
) -> StackResult:
    """Register every section of a stack to its neighbour and compose towards a reference.

    Parameters
    ----------
    sections : sequence
        The stack, in any order: ``(z, structures)`` pairs (``structures`` a
        mapping of names to ``(m, 2)`` contours, a sequence of contours or of
        ``(name, contour)`` / ``(name, contour, landmark_ids)`` entries, or
        one ``(m, 2)`` array), :class:`StackSection` or
        :class:`sectiontps.io.series.Section` objects (their closed traces,
        in the image frame: the alignment stored in the series is not used,
        this is what replaces it).
    reference : "middle" or int, default: "middle"
        The section whose frame the stack is aligned to: the middle section
        with contours (halves the drift), or an input index.
    drift : {"none", "trend"}, default: "none"
        ``"none"`` composes the pairwise transforms as they are: errors add
        up as a random walk, and a curved object is straightened (every
        section is aligned to its neighbour). ``"trend"`` keeps the stack's
        large-scale shape: the composed transforms' rotation and translation
        are smoothed along z (Gaussian of width ``drift_sigma``) and only the
        departure from that smooth trend (the section-to-section jitter) is
        corrected; each parameter's trend is taken out in proportion to how
        far it stands above what the jitter alone would make (see Notes).
    drift_sigma : float, optional
        Width of the drift filter in z units; default 5 section spacings.
    method : {"default", "paper", "procrustes"}, default: "default"
        ``"default"`` and ``"paper"`` fit the similarity-constrained
        thin-plate spline (:func:`sectiontps.register` with that method);
        ``"procrustes"`` the least-squares rigid fit.
    executor : concurrent.futures.Executor, optional
        Runs the pairwise registrations (a process pool, a
        ``dask.distributed`` client's executor); default: in this process.
    progress : callable, optional
        Called with the fraction of pairs done.
    match_options : mapping, optional
        Keyword arguments of :func:`sectiontps.correspondence.match_sections`
        (``samples`` and ``max_rotation`` are its ``count`` and
        ``max_rotation``, under the names every layer uses).
    compression : (float, float), optional
        ``(factor, cutting_direction_deg)``: the microtome compression
        measured by the user (section height / block face height, in
        (0, 1]; 1 is none) along the cutting direction, in degrees from the
        x axis of the *reference* section's frame, which is the aligned
        output frame (sections are cut, then mounted each turned its own
        way, so only there is the knife's direction the same for all). The
        stack is registered twice: as cut, then with every section's
        contours (hand landmarks with them) stretched by ``1 / factor``
        along that direction once the first pass has brought it into the
        reference frame (see Notes). Without it the stack keeps the
        compression: areas and lofted volumes come out ``factor`` times too
        small.
    references : sequence, optional
        Outlines of the same sections in one frame that did not move from
        section to section, in any form ``sections`` takes: block-face
        photographs (the block's cut face traced before each section is
        cut), or the sections traced before they were mounted. A section
        with a reference at its z (to a thousandth of the section spacing)
        is registered onto it instead of onto its neighbour, and
        ``transforms`` map into the references' frame. A section without
        one, or whose reference could not place it (flagged
        ``reference-failed``), is registered onto its neighbour towards the
        nearest placed section and composed from there, so drift can only
        build up between placed sections and a curved object keeps its
        shape (``drift`` must be ``"none"``; ``reference`` only says which
        section the table marks, or is the one placed section when the
        references placed none). At least one section with contours needs
        a reference at its z. Onto a reference the matching's ``model``
        defaults to ``"affine"``: a section is compressed against its block
        face, and a similarity would let its matched points slide along the
        outline. The rotation is that of the polar decomposition; the
        translation is exact at the reference's contour centroid (a
        compression about another point is the same as one about there plus
        a shift, which is then counted as mounting).
    alignment : {"auto", "stored", "refine"}, default: "auto"
        Where the alignment comes from. ``"auto"``: registered from the
        traces as given (a series section's image frame). ``"stored"``: the
        sections are taken as already aligned (a series section's traces in
        the series' aligned frame, its stored alignment applied exactly;
        other inputs as given): nothing is registered, every transform is
        the identity, every section is flagged ``stored``. ``"refine"``: the
        same frame, then corrected only where the traces determine it: each
        section is matched onto its neighbour with turns limited to
        ``REFINE_MAX_ROTATION`` degrees (unless ``match_options`` give
        ``max_rotation``), and the corrections are the least-squares
        solution of the pairwise steps with a prior of no change
        (``REFINE_PRIOR_WEIGHT``), so errors of the pairs do not add up
        along the stack and a section the traces do not place stays as
        stored (``drift`` must be ``"none"``; no ``compression`` or
        ``references``). ``transforms`` then map the aligned frame to the
        corrected one: they are each section's change from the stored
        alignment.
    input_aligned : bool, optional
        With ``alignment="auto"``: whether the sections came in aligned, so
        that they are corrected against where they are (as ``"refine"``
        does) instead of chained. None (default): decided from the pairs
        (:data:`ALIGNED_TURN_DEG`, :data:`ALIGNED_SHIFT`), with a warning
        when they did; True or False says so.
    samples : int, optional
        Matching: samples on the longest structure of a section, in
        [8, 4096]; default 128 (``match_options`` ``count``).
    max_rotation : float, optional
        Matching: the largest turn, in degrees in (0, 180], of a section
        against its neighbour that the mounting allows; default any turn
        (``REFINE_MAX_ROTATION`` with ``alignment="refine"``).
    **register_options
        Passed to every pair's :func:`sectiontps.register` (``linear``,
        ``smoothing``, ``anchor``, ``rigid``, ``drop_suspects``) or, with
        ``method="procrustes"``, :func:`sectiontps.register_procrustes`
        (``scaling``, ``robust``): checked here, before any work
        (:func:`sectiontps.registration.check_pair_options`), so an option of
        the other kind of fit or ``center`` (the stack sets each pair's) is
        refused by name.

    Returns
    -------
    StackResult

    Notes
    -----
    With ``T_k`` the rigid part of the registration of section ``k`` onto
    its neighbour ``n(k)`` (fixed -> moving, so ``T_k`` maps the neighbour's
    frame to section ``k``'s), the transform of section ``k`` into the
    reference frame is

    .. math:: A_k = A_{n(k)} \\circ T_k^{-1}, \\qquad A_{ref} = I .

    A section whose pairs are flagged as failed keeps its best-guess
    registration, is flagged, and is not composed into the sections beyond
    it: those are registered again past it (at most ``MAX_SKIP`` sections),
    and it is tried once onto the section on its other side when that one
    no longer depends on it (the first try stands if that fails too);
    a section without any usable fit gets ``T_k = I`` (carried with its
    neighbour). Drift control (``"trend"``) writes
    ``A_k(x) = R(\\phi_k)(x - c) + c + d_k`` about the stack's centre ``c``,
    smooths ``\\phi`` (unwrapped) and ``d`` along z by local quadratic
    regression with Gaussian weights ``w_{kj} = \\exp(-(z_k - z_j)^2 /
    2\\sigma^2)`` over the sections whose registration did not fail, and keeps
    ``\\phi_k - a (\\bar\\phi_k - \\bar\\phi_{ref})`` (likewise each
    component of ``d``): the reference section stays where it is, the slow
    part of the composed transforms (drift, and the straightening of a curved
    object) is not applied. Independent mounting errors have a slow part of
    their own, which the smooth curve picks up by chance; the share ``a`` in
    [0, 1] is the positive-part James-Stein factor that weighs the curve
    against the size such a chance curve has, given the jitter left around
    it (``_trend_shares``), so a trend that the jitter alone explains is not
    taken out (on the demo: rotation 0.19, translation 0.91 and 0.66).

    With ``references``, a section placed by its reference outline
    :math:`B_k` (fixed = :math:`B_k`) has :math:`A_k = T_k^{-1}`: its error is
    its own, none is passed on; the others compose as above from the
    nearest placed section. Aligning neighbours cannot tell a slow drift of
    the mountings from a slow bend of the object (the same sections come
    from either); a frame that did not move can.

    With a compression :math:`(s, \\alpha)`, a first pass of all this on the
    sections as cut gives :math:`A^{(1)}_k`, of rotation :math:`\\phi_k`. In
    the reference frame section ``k``'s correction is the stretch of
    :func:`decompress` along :math:`\\alpha` about the image
    :math:`A^{(1)}_k(m_k)` of its contour centroid :math:`m_k`; pulled back
    through :math:`A^{(1)}_k` it is the stretch of the acquired contours about
    :math:`m_k` along :math:`\\alpha_k = \\alpha - \\phi_k`
    (:attr:`StackResult.cutting_directions`), which gives the result's
    ``sections``. The second pass registers those: matching and fit are
    rigidly equivariant, so this is the same as registering the corrected
    sections in the reference frame, :math:`A^{(1)}_k(\\text{sections}_k)`,
    and composing their (small) transforms with :math:`A^{(1)}_k` (with
    ``drift="trend"`` the trend is taken out of the whole second chain). So
    ``transforms[k]`` maps the corrected contours of section ``k`` in its
    acquired frame to the reference frame: its rotation is still the
    section's whole turn, and ``transforms[k](decompressed(k, p))`` is the
    corrected, aligned point of an acquired point ``p``. The stretch lies
    along :math:`\\alpha` in the first pass's frame, so along
    :math:`\\alpha` plus the second pass's small change of rotation in the
    output. A section whose first pass failed is stretched along a
    direction off by its misalignment.

    Examples
    --------
    Five sections of a tilted elliptic cylinder, each turned a few degrees:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    >>> outline = np.column_stack([50 * np.cos(t) + 8 * np.cos(2 * t), 30 * np.sin(t)])
    >>> def turned(p, deg):
    ...     a = np.radians(deg)
    ...     return p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    >>> angles = [4.0, -3.0, 0.0, 2.5, -1.5]
    >>> stack = [(float(z), {"body": turned(outline, a)}) for z, a in enumerate(angles)]
    >>> result = register_stack(stack, method="procrustes")
    >>> [round(t.angle_deg, 3) for t in result.transforms]
    [-4.0, 3.0, 0.0, -2.5, 1.5]
    """
    # every option checked by the options model (sectiontps.options), before any work
    drift = check_option("drift", drift)
    method = check_option("method", method, choices=STACK_METHODS)
    alignment = check_option("alignment", alignment)
    reference = check_option("reference", reference)
    compression = check_option("compression", compression)
    register_options = check_pair_options(method, register_options, STACK_METHODS)
    if alignment != "auto":
        given = [
            name
            for name, value in (("compression", compression), ("references", references))
            if value is not None
        ]
        if drift != "none":
            given.append(f"drift={drift!r}")
        if given:
            msg = (
                f"alignment={alignment!r} keeps the stored alignment's shape of the stack: it "
                f"takes no {' and no '.join(given)} (use alignment='auto')"
            )
            raise ValueError(msg)
    if executor is not None and not isinstance(executor, Executor):
        msg = f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        raise ArgumentTypeError(msg)
    drift_sigma = check_option("drift_sigma", drift_sigma)
    match_options = dict(check_match_options(match_options) or {})
    for name, key, value in (("samples", "count", samples), ("max_rotation", "max_rotation", max_rotation)):
        if value is None:
            continue
        if match_options.get(key) is not None:
            msg = f"{name} and match_options[{key!r}] say the same thing: give one of them"
            raise ValueError(msg)
        match_options[key] = check_option(name, value)
    if references is not None and drift != "none":
        msg = (
            f"drift={drift!r} needs drift='none' with references: they fix the stack's "
            f"large-scale shape, so there is no drift to control"
        )
        raise ValueError(msg)
    scaled, unit = (None, 1.0) if alignment != "auto" or references is not None else stack_in_unit(sections)
    if scaled is not None:  # units far from ordinary (1e-300, 1e300): registered at size 1, then put back
        result = register_stack(
            scaled, reference=reference, drift=drift, drift_sigma=drift_sigma, method=method,
            executor=executor, progress=progress, match_options=match_options, compression=compression,
            input_aligned=input_aligned,
            **register_options)
        return stack_result_in_units(result, unit)
    ordered, notes, earned = _checked_stack(sections, stored=alignment != "auto")
    targets = None
    if references is not None:
        targets, reference_notes = _reference_outlines(ordered, references)
        notes += reference_notes
    for note in notes:
        warnings.warn(note, StackWarning, stacklevel=2)
    ref = _reference_position(reference, ordered)
    if input_aligned is not None and not isinstance(input_aligned, bool):
        msg = f"input_aligned must be True, False or None (decided from the pairs), got {input_aligned!r}"
        raise ValueError(msg)
    kwargs = {
        "method": method,
        "match_options": match_options,
        "register_options": register_options,
    }
    sigma = drift_sigma if drift_sigma is not None else _default_sigma(ordered)
    if alignment == "stored":
        return _stored_result(ordered, ref, notes, earned, kwargs)
    if alignment == "refine":
        if match_options.get("max_rotation") is None:
            match_options["max_rotation"] = REFINE_MAX_ROTATION
        drift = "anchored"
    directions: tuple[float, ...] = ()
    if compression is not None:
        # the first pass only says how each section is turned into the
        # reference frame, where the knife ran the same way for all of them
        first = _align(
            ordered, targets, ref, drift, sigma, notes, kwargs, executor, _share(progress, 0.0, 0.5),
            input_aligned,
        )[3]
        directions = tuple(_wrapped(compression[1] - t.angle_deg) for t in first)
        ordered = [
            _decompressed(s, compression[0], d) for s, d in zip(ordered, directions, strict=True)
        ]
        progress = _share(progress, 0.5, 1.0)
    neighbours, steps, composed, transforms, shares, unplaced, anchored = _align(
        ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress, input_aligned
    )
    extra = {i: {Flag.REFERENCE_FAILED} for i in unplaced}
    for i, trend in _jumps(ordered, steps, transforms, anchored):
        extra.setdefault(i, set()).add(Flag.JUMP)
        message = (
            f"{ordered[i].name}: it is turned by {transforms[i].angle_deg:.1f} degrees, its "
            f"neighbours by {trend:.1f} (median of two a side): more than {JUMP_DEG:g} apart, flagged"
        )
        notes.append(message)
        warnings.warn(message, StackWarning, stacklevel=2)
    if drift == "anchored":
        drift = "none"
    for i, error in unplaced.items():
        instead = (
            f"registered onto its neighbour {ordered[neighbours[i]].name} instead"
            if neighbours[i] >= 0
            else "no section could be placed on its reference: the stack is aligned to this one"
        )
        message = f"{ordered[i].name}: registration onto its reference outline failed ({error}); {instead}"
        notes.append(message)
        warnings.warn(message, StackWarning, stacklevel=2)
    flags = _flags(ordered, steps, ref, earned, extra)
    for i, step in enumerate(steps):
        if step is not None and not step.ok and neighbours[i] >= 0:
            fate = (
                "kept as a best guess"
                if step.registration is not None
                else "carried with its neighbour's transform"
            )
            message = (
                f"{ordered[i].name}: registration onto {ordered[neighbours[i]].name} failed "
                f"({step.error}); {fate}, not composed further"
            )
            notes.append(message)
            warnings.warn(message, StackWarning, stacklevel=2)
        elif step is not None and not step.composable and neighbours[i] >= 0:
            kept = [what for flag, what in ((Flag.ROTATION_UNDETERMINED, "turn"),
                                            (Flag.TRANSLATION_UNDETERMINED, "shift"))
                    if flag in step.flags]
            message = (
                f"{ordered[i].name}: the outlines do not fix its {' and '.join(kept)} against "
                f"{ordered[neighbours[i]].name}: kept as there (no relative {' or '.join(kept)}), "
                f"flagged {', '.join(f.value for f in step.flags if f.value.endswith('undetermined'))}, "
                f"not composed further"
            )
            notes.append(message)
            warnings.warn(message, StackWarning, stacklevel=2)
    return StackResult(
        sections=tuple(ordered),
        reference=ref,
        drift=drift,
        steps=tuple(steps),
        neighbours=tuple(neighbours),
        composed=tuple(composed),
        transforms=tuple(transforms),
        flags=tuple(flags),
        warnings=tuple(notes),
        options={
            "method": method,
            "drift_sigma": drift_sigma,
            "compression": compression,
            "references": targets is not None,
            "alignment": alignment,
            "anchored": anchored,
            **kwargs,
        },
        compression=compression,
        cutting_directions=directions,
        drift_shares=shares,
        frame="references" if targets is not None else ("input" if anchored else "reference"),
    )


def _align(ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress, input_aligned=None):
    """``(neighbours, steps, composed, transforms, shares, unplaced, anchored)`` of one registration.

    ``unplaced``: the sections whose registration onto their reference
    outline failed, with why (they are registered onto a neighbour instead).
    ``anchored``: the sections were corrected against where they were
    (``drift="anchored"``, or they came in aligned), not chained.
    """
    if targets is not None:
        return (*_align_to_references(ordered, targets, ref, kwargs, executor, progress), False)
    roots = {ref: RigidTransform()}
    neighbours, steps = _register_chain(ordered, roots, kwargs, executor, progress)
    came = _came_aligned(ordered, neighbours, steps) if input_aligned is None else input_aligned
    if drift != "anchored" and came and input_aligned is None:
        notes.append(
            f"the sections came in aligned (half of the confident pairs turn by less than "
            f"{ALIGNED_TURN_DEG:g} degrees, and their shifts change from pair to pair by less than "
            f"{100 * ALIGNED_SHIFT:g} % of the sections' size): corrected against that, as with "
            f"alignment='refine', instead of chained"
        )
        warnings.warn(notes[-1], StackWarning, stacklevel=3)
    if came:
        drift = "anchored"
    if drift == "anchored":
        anchored = _anchored(ordered, neighbours, steps, ref)
        return neighbours, steps, anchored, anchored, (), {}, True
    composed = _compose(ordered, neighbours, steps, roots)
    if drift != "trend":
        return neighbours, steps, composed, composed, (), {}, False
    trusted = np.array(
        [bool(s.structures) and (step is None or step.ok) for s, step in zip(ordered, steps, strict=True)],
        dtype=float,
    )
    transforms, shares = _remove_trend(ordered, composed, ref, sigma, trusted)
    return neighbours, steps, composed, transforms, shares, {}, False


def _stored_result(ordered, ref, notes, earned, kwargs) -> StackResult:
    """The stack as stored: every transform the identity, nothing registered."""
    n = len(ordered)
    identity = tuple(_about(RigidTransform(), s.centre) for s in ordered)
    extra = {i: {Flag.STORED} for i in range(n)}
    return StackResult(
        sections=tuple(ordered),
        reference=ref,
        drift="none",
        steps=(None,) * n,
        neighbours=(-1,) * n,
        composed=identity,
        transforms=identity,
        flags=tuple(_flags(ordered, [None] * n, ref, earned, extra)),
        warnings=tuple(notes),
        options={"alignment": "stored", **kwargs},
        frame="input",
    )


def _anchored(ordered, neighbours, steps, ref) -> list[RigidTransform]:
    """Corrections that fit the pairwise steps and a prior of no change, by least squares.

    With ``p_k = (phi_k, d_k)`` the turn and shift of section ``k``'s
    correction about the stack's centre ``c``, a step ``T_k`` onto neighbour
    ``n(k)`` says ``p_k - p_{n(k)} = (phi, e)`` of ``T_k^{-1}`` about ``c``
    (to first order in the small turns); each equation of a trusted step
    has weight 1 (its turn 0 where the traces do not determine it), and
    ``REFINE_PRIOR_WEIGHT * |p_k|^2`` pulls every section towards its stored
    place. Solved as one sparse system for all sections.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    filled = [s for s in ordered if s.structures]
    centre = np.mean([s.centre for s in filled], axis=0) if filled else np.zeros(2)
    n = len(ordered)
    rows, cols, vals, rhs, weights = [], [], [], [], []
    for k, step in enumerate(steps):
        nb = neighbours[k]
        if step is None or nb < 0 or not step.ok:
            continue
        relative = RigidTransform.from_matrix(step.transform.inverse().matrix, center=centre)
        measured = [np.radians(relative.angle_deg), *relative.translation]
        turn_known = Flag.ROTATION_UNDETERMINED not in step.flags
        shift_known = Flag.TRANSLATION_UNDETERMINED not in step.flags
        known_parts = (turn_known, shift_known, shift_known)
        for column, (value, known) in enumerate(zip(measured, known_parts, strict=True)):
            if not known:
                continue
            row = len(rhs)
            rows += [row, row]
            cols += [3 * k + column, 3 * nb + column]
            vals += [1.0, -1.0]
            rhs.append(value)
            weights.append(1.0)
    for k in range(n):
        for column in range(3):
            row = len(rhs)
            rows.append(row)
            cols.append(3 * k + column)
            vals.append(1.0)
            rhs.append(0.0)
            weights.append(REFINE_PRIOR_WEIGHT)
    design = coo_matrix((vals, (rows, cols)), shape=(len(rhs), 3 * n)).tocsr()
    w = np.asarray(weights)
    normal = (design.T @ design.multiply(w[:, None])).tocsc()
    solution = np.atleast_1d(spsolve(normal, design.T @ (w * np.asarray(rhs)))).reshape(n, 3)
    return [
        _about(RigidTransform(float(np.degrees(p[0])), p[1:], centre), s.centre)
        for p, s in zip(solution, ordered, strict=True)
    ]


def _came_aligned(ordered, neighbours, steps) -> bool:
    """True when the sections came in aligned: at least ``LEARN_PAIRS`` confident pairs, their
    median turn under ``ALIGNED_TURN_DEG``, and their shifts steady.

    A shift between neighbours is no sign of misalignment by itself (a
    slanted object's outlines move steadily from section to section); what
    mounting adds is jitter, so the shifts are compared pair to pair: the
    median change of the shift from one confident pair to the next must stay
    under ``ALIGNED_SHIFT`` of the sections' RMS radius.
    """
    turns, shifts = [], []
    for i, step in enumerate(steps):
        if step is None or not step.ok or Flag.ROTATION_UNDETERMINED in step.flags:
            continue
        points = np.vstack([p for _, p in ordered[neighbours[i]].structures])
        radius = float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))
        turns.append(abs(step.transform.angle_deg))
        shifts.append(step.transform.translation / max(radius, 1e-300))
    if len(turns) < LEARN_PAIRS:
        return False
    jitter = np.linalg.norm(np.diff(np.asarray(shifts), axis=0), axis=1)
    return bool(np.median(turns) < ALIGNED_TURN_DEG and np.median(jitter) < ALIGNED_SHIFT)


def _jumps(ordered, steps, transforms, anchored: bool) -> list[tuple[int, float]]:
    """Sections whose turn stands more than ``JUMP_DEG`` from their neighbours' (median of 2 a side).

    Neighbours' turns should agree where the stack is corrected from a stored
    alignment (``anchored``) or where its confident pairs all turn by less
    than ``JUMP_DEG`` (90 % of them): sections mounted alike. Elsewhere each
    section is turned by its own mounting and nothing is checked. Returns
    ``(position, the neighbours' median turn)`` pairs.
    """
    turns = [abs(s.transform.angle_deg) for s in steps if s is not None and s.ok]
    if not anchored and (len(turns) < LEARN_PAIRS or np.percentile(turns, 90) >= JUMP_DEG):
        return []
    filled = [i for i, s in enumerate(ordered) if s.structures]
    angles = {i: transforms[i].angle_deg for i in filled}
    out = []
    for k, i in enumerate(filled):
        around = filled[max(0, k - 2) : k] + filled[k + 1 : k + 3]
        if not around:
            continue
        trend = float(np.median([angles[j] for j in around]))
        if abs(_wrapped(angles[i] - trend)) > JUMP_DEG:
            out.append((i, trend))
    return out


def _share(progress, start: float, stop: float):
    """The progress callback of one pass, reporting into ``[start, stop]``."""
    if progress is None:
        return None
    return lambda fraction: progress(start + (stop - start) * fraction)


def _wrapped(degrees: float) -> float:
    """The angle in [-180, 180)."""
    return (degrees + 180.0) % 360.0 - 180.0


#: A section whose registration failed is skipped: the next one is registered
#: past it, to the last good section, over at most this many failed ones.
MAX_SKIP = 2


def _register_chain(ordered, roots, kwargs, executor, progress, steps=None):
    """Register every section but the roots to its neighbour; re-register past failed sections.

    A failed pair, or one whose turn or shift the traces do not determine,
    must not be composed into the sections beyond it (:attr:`PairResult.composable`),
    so those are registered again to that section's own neighbour (at most
    ``MAX_SKIP`` such sections skipped in a row). ``steps`` holds the roots'
    own registrations, if any.
    """
    neighbours = _neighbours(ordered, roots)
    steps = list(steps) if steps is not None else [None] * len(ordered)
    blocked: set[tuple[int, int]] = set()
    crossed: set[int] = set()
    todo = [i for i, nb in enumerate(neighbours) if nb >= 0]
    report = progress if progress is not None else (lambda fraction: None)
    report(0.0)
    total = len(todo)
    done = 0
    tried: dict[int, tuple] = {}
    while todo:
        pairs = {i: (ordered[neighbours[i]], ordered[i]) for i in todo}
        for i, result in _run_pairs(pairs, kwargs, executor):
            steps[i] = result
            done += 1
            report(min(1.0, done / max(total, 1)))
        _rematch(ordered, neighbours, steps, list(pairs), kwargs, executor)
        for i, first in tried.items():  # failed the other way too: the first try stands
            if not steps[i].composable:
                neighbours[i], steps[i] = first
        tried = {}
        todo = []
        # a root that its neighbour on one side cannot be registered onto does
        # not seed that side: those sections go to the root beyond them
        sides = {(nb, 1 if i > nb else -1) for i, nb in enumerate(neighbours)
                 if nb in roots and not steps[i].composable}
        if len(roots) > 1 and sides - blocked:
            before = _neighbours(ordered, roots, blocked)
            blocked |= sides
            for i, nb in enumerate(_neighbours(ordered, roots, blocked)):
                if nb >= 0 and (nb > i) != (before[i] > i):  # its side of the stack changed
                    neighbours[i], steps[i] = nb, None
                    todo.append(i)
        # a section that fails onto one side is tried once onto the other,
        # where the section there does not depend on it (registered past
        # it, or chained to another root)
        for i in range(len(ordered)):
            if i in crossed or steps[i] is None or steps[i].composable:
                continue
            other = _other_side(ordered, neighbours, roots, i)
            if other is not None:
                crossed.add(i)
                tried[i] = (neighbours[i], steps[i])
                neighbours[i] = other
                todo.append(i)
        for i in _chain_order(neighbours, roots):
            parent = neighbours[i]
            if parent < 0 or parent in roots or steps[parent] is None or steps[parent].composable:
                continue
            further = neighbours[parent]
            # sections with contours strictly between i and its new neighbour
            skipped = sum(
                1 for j in range(min(i, further) + 1, max(i, further)) if ordered[j].structures
            )
            if skipped > MAX_SKIP:
                continue
            neighbours[i] = further
            todo.append(i)
        total += len(todo)
    report(1.0)
    return neighbours, steps


def _rematch(ordered, neighbours, steps, batch, kwargs, executor) -> None:
    """Match again, within the turns the stack's confident pairs show, the pairs far outside them.

    Without a prior from the user every turn is as likely as any other, but
    a stack's sections are mounted alike: once ``LEARN_PAIRS`` pairs are
    confident (passed, their turn determined), a pair of ``batch`` that
    failed, or that turns by more than ``LEARN_FACTOR`` times the 90th
    percentile of their turns (and ``JUMP_DEG`` beyond it), is matched again
    with ``max_rotation`` at that limit. An answer found within it replaces
    the first (flagged ``rematched``); a confident answer outside it that is
    not confirmed within it is flagged failed, so it is not composed further.
    """
    confident = [
        abs(s.transform.angle_deg)
        for s in steps
        if s is not None and s.ok and Flag.ROTATION_UNDETERMINED not in s.flags
    ]
    if len(confident) < LEARN_PAIRS:
        return
    spread = float(np.percentile(confident, 90))
    limit = min(max(LEARN_FACTOR * spread, spread + JUMP_DEG), 180.0)
    user = kwargs["match_options"].get("max_rotation")
    if user is not None and limit >= user:  # the user's own limit is as tight already
        return
    far = [
        i
        for i in batch
        if steps[i] is not None and (not steps[i].ok or abs(steps[i].transform.angle_deg) > limit)
    ]
    if not far:
        return
    within = {**kwargs, "match_options": {**kwargs["match_options"], "max_rotation": limit}}
    again = {i: (ordered[neighbours[i]], ordered[i]) for i in far}
    for i, result in _run_pairs(again, within, executor):
        first = steps[i]
        if result.ok:
            steps[i] = replace(result, flags=(*result.flags, Flag.REMATCHED))
        elif first.ok:
            problem = (
                f"it turns by {first.transform.angle_deg:.1f} degrees, far beyond the "
                f"{spread:.1f} degrees that 90 % of the stack's confident pairs keep within, "
                f"and matched within {limit:.1f} degrees it fails ({result.error})"
            )
            steps[i] = replace(first, error=problem, flags=(*first.flags, Flag.REMATCHED))


#: Pairs sent to an executor's worker at once, at most: neighbouring pairs share a section,
#: whose sampled outline the worker then reuses (:func:`sectiontps.icp.sample_sections`),
#: and one message carries that section once ...
PAIRS_PER_TASK = 8
#: ... while a batch still makes at least this many tasks (or one per pair), so that
#: the workers share out a few pairs, and the last tasks, evenly.
MIN_TASKS = 16


def _register_pairs(pairs: list, kwargs) -> list:
    """``[(position, PairResult)]`` of ``[(position, fixed, moving)]``, in order (one worker's task)."""
    return [(i, register_pair(fixed, moving, **kwargs)) for i, fixed, moving in pairs]


def _run_pairs(pairs: Mapping, kwargs, executor):
    """Yield ``(position, PairResult)`` as the registrations of ``{position: (fixed, moving)}`` finish.

    With an executor, runs of up to ``PAIRS_PER_TASK`` neighbouring pairs go
    to a worker together (the results are those of one pair at a time).
    """
    if executor is None:
        for i, (fixed, moving) in pairs.items():
            yield i, register_pair(fixed, moving, **kwargs)
        return
    items = [(i, *pairs[i]) for i in sorted(pairs)]
    size = max(1, min(PAIRS_PER_TASK, len(items) // MIN_TASKS))
    futures = [
        executor.submit(_register_pairs, items[k : k + size], kwargs)
        for k in range(0, len(items), size)
    ]
    for future in as_completed(futures):
        yield from future.result()


def _reference_outlines(ordered, references) -> tuple[list[StackSection | None], list[str]]:
    """Per section, the reference outline at its z (None where there is none).

    Raises ValueError when no section with contours has a reference with
    contours at its z; names the sections without one in a note otherwise.
    """
    refs, notes = as_stack(references)
    notes = [f"references: {note}" for note in notes]
    zs = np.array([s.z for s in ordered])
    spacing = float(np.median(np.diff(zs))) if len(zs) > 1 else 1.0
    tolerance = 1e-3 * spacing
    usable = [r for r in refs if r.structures]
    found = np.array([r.z for r in usable])
    targets, missing = [], []
    for section in ordered:
        target = None
        if section.structures:
            near = np.flatnonzero(np.abs(found - section.z) <= tolerance)
            if near.size:
                target = replace(usable[near[0]], name=f"reference {usable[near[0]].name}")
            else:
                missing.append(f"{section.name} (z = {section.z:g})")
        targets.append(target)
    if not missing:
        return targets, notes
    shown = listed(missing, limit=8)
    filled = sum(1 for s in ordered if s.structures)
    if len(missing) == filled:
        have = listed((f"{z:g}" for z in found), limit=8)
        msg = (
            f"no section with contours has a reference outline at its z: {shown} (the "
            f"references with contours are at z = {have or 'nowhere'})"
        )
        raise ValueError(msg)
    notes.append(
        f"references: {len(missing)} of {filled} sections with contours have no reference "
        f"outline at their z ({shown}): registered onto their neighbours towards the nearest "
        f"section placed by its reference"
    )
    return targets, notes


def _align_to_references(ordered, targets, ref, kwargs, executor, progress):
    """Sections onto their reference outlines; the rest chained onto the nearest placed one.

    The roots are the sections whose registration onto their reference
    passed (``A_k = T_k^{-1}``); every other section with contours is
    registered onto its neighbour towards the nearest root and composed from
    there, as without references. Without any root, the reference section
    is the one root (``A = I``).
    """
    pairs = {i: (t, s) for i, (t, s) in enumerate(zip(targets, ordered, strict=True)) if t is not None}
    steps: list[PairResult | None] = [None] * len(ordered)
    report = _share(progress, 0.0, len(pairs) / len(ordered)) or (lambda fraction: None)
    report(0.0)
    # a section is compressed against its block face: a similarity would let
    # the matched points slide along the outline (neighbours are compressed alike)
    onto_faces = {**kwargs, "match_options": {"model": "affine", **kwargs["match_options"]}}
    for done, (i, result) in enumerate(_run_pairs(pairs, onto_faces, executor), start=1):
        steps[i] = result
        report(done / len(pairs))
    roots = {
        i: _about(steps[i].transform.inverse(), ordered[i].centre)
        for i in pairs
        if steps[i].composable
    }
    unplaced = {i: steps[i].why_not_composable for i in pairs if not steps[i].composable}
    for i in unplaced:
        steps[i] = None
    if not roots:
        roots = {ref: RigidTransform()}
    neighbours, steps = _register_chain(
        ordered, roots, kwargs, executor, _share(progress, len(pairs) / len(ordered), 1.0), steps
    )
    composed = _compose(ordered, neighbours, steps, roots)
    return neighbours, steps, composed, composed, (), unplaced


def _compose(ordered, neighbours, steps, roots) -> list[RigidTransform]:
    """``A_k = A_{n(k)} T_k^{-1}``, walking out from the roots (``{position: A}``)."""
    out: list[RigidTransform | None] = [None] * len(ordered)
    for i, placed in roots.items():
        out[i] = placed
    for i in _chain_order(neighbours, roots):
        if i in roots:
            continue
        nb = neighbours[i]
        if nb < 0:  # no contour: take the nearest composed section's transform
            continue
        out[i] = _about(out[nb] @ steps[i].transform.inverse(), ordered[i].centre)
    for i in range(len(ordered)):
        if out[i] is None:
            out[i] = _nearest_transform(out, i)
    return out


def _about(t: RigidTransform, centre) -> RigidTransform:
    return RigidTransform.from_matrix(t.matrix, center=centre)


def _nearest_transform(transforms, i: int) -> RigidTransform:
    known = [j for j, t in enumerate(transforms) if t is not None and j != i]
    return transforms[min(known, key=lambda j: (abs(j - i), j))]


def _default_sigma(ordered) -> float:
    zs = np.array([s.z for s in ordered])
    spacing = float(np.median(np.diff(zs))) if len(zs) > 1 else 1.0
    return DRIFT_SIGMA_SECTIONS * spacing


def _remove_trend(ordered, composed, ref, sigma, trusted):
    """Keep only the departure of the composed transforms from their smooth trend along z.

    The trend is estimated from the ``trusted`` sections only, so one failed
    section cannot bend it, and shrunk towards none by how much of it the
    jitter alone would make (:func:`_trend_shares`).
    """
    centre = np.mean([s.centre for s in ordered if s.structures], axis=0)
    zs = np.array([s.z for s in ordered])
    phi = np.unwrap(np.radians([t.angle_deg for t in composed]))
    shift = np.array([t(centre[None])[0] - centre for t in composed])
    values = np.column_stack([phi, shift])
    smooth, traces = _local_quadratic(zs, values, sigma, trusted)
    shares = _trend_shares(values, smooth, trusted > 0, *traces)
    kept = values - shares * (smooth - smooth[ref])
    transforms = [
        _about(RigidTransform(float(np.degrees(row[0])), row[1:], centre), s.centre)
        for row, s in zip(kept, ordered, strict=True)
    ]
    return transforms, tuple(float(a) for a in shares)


def _trend_shares(values, smooth, trusted, rest_trace: float, trend_trace: float) -> np.ndarray:
    """How much of each column's smooth trend to take out: 1 all of it, 0 none.

    The composed transforms are the mounting errors (independent from section
    to section, variance ``s2``) plus the slow drift. Smoothing white noise
    alone (smoother ``S``, trusted rows, ``C`` centring) leaves a trend of
    expected size ``s2 tr(S^T C S)`` (``trend_trace``); ``s2`` is estimated
    from what the smoother leaves, ``|(I - S) v|^2 / tr((I - S)^T (I - S))``
    (``rest_trace``). The share is the positive-part James-Stein factor
    ``max(0, 1 - s2 tr(S^T C S) / |C S v|^2)``: a trend much larger than the
    jitter could make is taken out whole, one the jitter alone explains is
    left (taking it out would only move sections by the jitter's chance slow
    part).
    """
    shares = []
    for v, sv in zip(values[trusted].T, smooth[trusted].T, strict=True):
        residual = v - sv
        noise = float(residual @ residual) / max(rest_trace, 1e-300)
        trend = sv - sv.mean()
        size = float(trend @ trend)
        shares.append(max(0.0, 1.0 - noise * trend_trace / size) if size > 0 else 0.0)
    return np.array(shares)


def _local_quadratic(z, values, sigma, trusted) -> tuple[np.ndarray, tuple[float, float]]:
    """Gaussian-weighted local quadratic regression of ``values`` (rows) along ``z``.

    Unlike a plain Gaussian average it follows a bend up to the ends of the
    stack instead of flattening it there. The smooth values are linear in
    ``values``, ``S values``; also returns, over the trusted rows,
    ``tr((I - S)^T (I - S))`` and ``tr(S^T C S)`` (``C`` centring), one row of
    ``S`` at a time, so a long stack needs no ``n x n`` matrix.
    """
    out = np.empty_like(values)
    rest, squares, total = 0.0, 0.0, np.zeros(len(z))
    for k, zk in enumerate(z):
        d = (z - zk) / sigma
        w = np.exp(-0.5 * d**2) * trusted
        design = np.column_stack([np.ones_like(d), d, d**2])
        gram = design.T @ (w[:, None] * design)
        if np.linalg.cond(gram) > 1e10:  # too few trusted sections nearby: a local mean
            row = w / max(w.sum(), 1e-300)
        else:
            row = np.linalg.solve(gram, (w[:, None] * design).T)[0]
        out[k] = row @ values
        if trusted[k]:
            square = float(row @ row)
            rest += 1.0 - 2.0 * row[k] + square
            squares += square
            total += row
    count = max(float(np.count_nonzero(trusted)), 1.0)
    return out, (rest, squares - float(total @ total) / count)


def _flags(ordered, steps, ref, earned, extra) -> list[tuple[str, ...]]:
    """Per section, its flags in one order: those its contours, its pair and the stack earned."""
    out = []
    for i, section in enumerate(ordered):
        found = set(earned[i]) | set(extra.get(i, ()))
        if i == ref:
            found.add(Flag.REFERENCE)
        if not section.structures:
            found.add(Flag.NO_CONTOUR)
        step = steps[i]
        if step is not None:
            found |= set(step.flags)
            if not step.ok:
                found.add(Flag.FAILED)
        out.append(tuple(f.value for f in Flag if f in found))
    return out
