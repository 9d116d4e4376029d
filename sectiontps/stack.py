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

import contextlib
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field, replace

import numpy as np

from .contours import area_centroid, as_contour, listed, self_intersections, signed_area
from .correspondence import (
    DEFAULT_MAX_AMBIGUITY,
    DEFAULT_MAX_RESIDUAL,
    Correspondence,
    check_match_options,
    match_sections,
)
from .errors import RegistrationError
from .registration import Registration, register, register_procrustes
from .rigid import RigidTransform

__all__ = [
    "DRIFT_MODES",
    "STACK_METHODS",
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
    """

    correspondence: Correspondence | None
    registration: Registration | None
    error: str | None

    @property
    def ok(self) -> bool:
        """True when the registration can be trusted and composed into the stack."""
        return self.error is None and self.registration is not None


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

        Columns: ``Section`` (input index), ``Name``, ``Z``, ``Neighbour``
        (input index, -1 for none), ``RotationDeg``, ``TranslationX``,
        ``TranslationY`` (the final transform into the reference frame, about
        the section's centroid), ``StepRotationDeg``, ``StepTranslationX``,
        ``StepTranslationY``, ``Scale``, ``BendingEnergy``, ``Anisotropy``
        (of the pairwise registration, fixed = neighbour), ``Landmarks``,
        ``CorrespondenceResidual``, ``Ambiguity``, ``Compression`` and
        ``CuttingDirectionDeg`` (the correction undone, the direction in the
        reference frame), ``SectionCuttingDirectionDeg`` (the direction in
        the section's acquired frame, :attr:`cutting_directions`; factor 1
        and directions 0 without a correction), ``Failed``, ``Flags``.
        Values are never NaN: a section without a registration has step
        rotation 0, scale 1, energy and anisotropy 0 and says so in ``Flags``.
        """
        rows = [self._row(i) for i in range(len(self.sections))]
        return {key: np.array([r[key] for r in rows]) for key in rows[0]}

    def _row(self, i: int) -> dict:
        section = self.sections[i]
        final = self.transforms[i]
        centre = _section_centre(section)
        moved = final(centre[None])[0] - centre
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
            "RotationDeg": final.angle_deg,
            "TranslationX": moved[0],
            "TranslationY": moved[1],
            "StepRotationDeg": reg.rotation_deg if reg is not None else 0.0,
            "StepTranslationX": reg.translation[0] if reg is not None else 0.0,
            "StepTranslationY": reg.translation[1] if reg is not None else 0.0,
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
        }


def _section_centre(section: StackSection) -> np.ndarray:
    """Area-weighted mean of the structures' area centroids (0, 0 when empty)."""
    if not section.structures:
        return np.zeros(2)
    weights, centres = [], []
    for _, pts in section.structures:
        area = abs(signed_area(pts))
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
    with contextlib.suppress(TypeError, ValueError):
        arr = np.asarray(structures, dtype=float)
    if arr is not None and arr.ndim == 2:
        return [(None, arr, None)]
    if not isinstance(structures, Sequence) or isinstance(structures, str):
        msg = (
            f"{where}: structures must be a mapping, a sequence or an (m, 2) array, "
            f"got {type(structures).__name__}"
        )
        raise TypeError(msg)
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


def _from_input(item, index: int) -> tuple[float, list, str]:
    """(z, entries, name) of one input section of any accepted kind."""
    if isinstance(item, StackSection):
        entries = [
            (n, p, ids) for (n, p), ids in zip(item.structures, item.landmark_ids, strict=True)
        ]
        return item.z, entries, item.name
    if hasattr(item, "traces") and hasattr(item, "z"):  # sectiontps.io.series.Section
        entries = [(t.name, t.points, None) for t in item.traces if t.closed]
        return float(item.z), entries, f"section {getattr(item, 'index', index)}"
    if isinstance(item, tuple | list) and len(item) == 2:
        z, structures = item
        return z, _structure_entries(structures, f"section {index}"), f"section {index}"
    msg = (
        f"section {index} must be a (z, structures) pair, a StackSection or a series Section, "
        f"got {type(item).__name__}"
    )
    raise TypeError(msg)


def as_stack(sections) -> tuple[list[StackSection], list[str]]:
    """Check a stack and sort it by z.

    Returns the sections sorted by z and the warnings about what was worked
    around: sections out of z order (sorted), contours with fewer than 3
    points (dropped), self-intersecting contours (kept), sections left
    without contours (kept, registered to nobody).

    Raises
    ------
    ValueError
        An empty stack, a non-finite z, or two sections at the same z (named).
    """
    items = list(sections)
    if not items:
        msg = "the stack has no sections"
        raise ValueError(msg)
    notes: list[str] = []
    parsed = []
    for index, item in enumerate(items):
        z, entries, name = _from_input(item, index)
        try:
            z = float(z)
        except (TypeError, ValueError):
            msg = f"{name}: z must be a number, got {z!r}"
            raise TypeError(msg) from None
        if not np.isfinite(z):
            msg = f"{name}: z must be finite, got {z!r}"
            raise ValueError(msg)
        structures, ids_list = [], []
        for k, (sname, pts, ids) in enumerate(entries):
            label = f"{name}, contour {sname if sname is not None else k!r}"
            arr = np.asarray(pts, dtype=float)
            if arr.ndim == 2 and len(arr) < 3:
                notes.append(f"{label} has {len(arr)} points (fewer than 3): dropped")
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
                notes.append(
                    f"{label} intersects itself ({len(crossings)} crossing segment pairs, first "
                    f"{crossings[0]}): kept, but its area and matching may be wrong"
                )
            structures.append((sname, arr))
            ids_list.append(ids)
        if not structures:
            notes.append(f"{name} has no contour: kept, not registered")
        parsed.append(StackSection(z, tuple(structures), tuple(ids_list), index, name))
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
    return [parsed[i] for i in order], notes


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
    problem = "; ".join(corr.reasons) if corr.failed else None
    ambiguous = corr.ambiguity > options.get("max_ambiguity", DEFAULT_MAX_AMBIGUITY)
    poor = corr.residual > BEST_GUESS_RESIDUAL * options.get("max_residual", DEFAULT_MAX_RESIDUAL)
    # an ambiguous or poor match has no best guess (a symmetric outline turned
    # 180 degrees, an outline that changed too much)
    if corr.mirrored or ambiguous or poor or len(corr.fixed) < 3:
        return PairResult(corr, None, problem)
    centre = _matched_centre(fixed, corr)
    # outline without a counterpart (a joining limb) would only pull the fit
    keep = corr.inlier if corr.inlier.sum() >= 3 else np.ones(len(corr.fixed), dtype=bool)
    pts_f, pts_m = corr.fixed[keep], corr.moving[keep]
    try:
        if method == "procrustes":
            reg = register_procrustes(pts_f, pts_m, center=centre, **(register_options or {}))
        else:
            reg = register(pts_f, pts_m, method=method, center=centre, **(register_options or {}))
    except RegistrationError as exc:
        return PairResult(corr, None, str(exc))
    return PairResult(corr, reg, problem)


def _matched_centre(section: StackSection, corr: Correspondence) -> np.ndarray:
    """The fixed section's centre of mass over the structures that were matched."""
    used = StackSection(
        section.z, tuple(section.structures[i] for i, _ in corr.pairs), (), 0, section.name
    )
    return _section_centre(used)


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
        Keyword arguments of :func:`sectiontps.correspondence.match_sections`.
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
    **register_options
        Passed to :func:`sectiontps.register` (``linear``, ``smoothing``,
        ``anchor``, ``robust``) or :func:`sectiontps.register_procrustes`.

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
    _check_choice("drift", drift, DRIFT_MODES)
    _check_choice("method", method, STACK_METHODS)
    if executor is not None and not isinstance(executor, Executor):
        msg = f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        raise TypeError(msg)
    if drift_sigma is not None and (not np.isfinite(drift_sigma) or drift_sigma <= 0):
        msg = f"drift_sigma must be a positive number, got {drift_sigma!r}"
        raise ValueError(msg)
    compression = check_compression(compression)
    match_options = dict(check_match_options(match_options) or {})
    if references is not None and drift != "none":
        msg = (
            f"drift={drift!r} needs drift='none' with references: they fix the stack's "
            f"large-scale shape, so there is no drift to control"
        )
        raise ValueError(msg)
    ordered, notes = as_stack(sections)
    targets = None
    if references is not None:
        targets, reference_notes = _reference_outlines(ordered, references)
        notes += reference_notes
    for note in notes:
        warnings.warn(note, StackWarning, stacklevel=2)
    ref = _reference_position(reference, ordered)
    kwargs = {
        "method": method,
        "match_options": match_options,
        "register_options": register_options,
    }
    sigma = drift_sigma if drift_sigma is not None else _default_sigma(ordered)
    directions: tuple[float, ...] = ()
    if compression is not None:
        # the first pass only says how each section is turned into the
        # reference frame, where the knife ran the same way for all of them
        *_, first, _, _ = _align(
            ordered, targets, ref, drift, sigma, notes, kwargs, executor, _share(progress, 0.0, 0.5)
        )
        directions = tuple(_wrapped(compression[1] - t.angle_deg) for t in first)
        ordered = [
            _decompressed(s, compression[0], d) for s, d in zip(ordered, directions, strict=True)
        ]
        progress = _share(progress, 0.5, 1.0)
    neighbours, steps, composed, transforms, shares, unplaced = _align(
        ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress
    )
    for i, error in unplaced.items():
        instead = (
            f"registered onto its neighbour {ordered[neighbours[i]].name} instead"
            if neighbours[i] >= 0
            else "no section could be placed on its reference: the stack is aligned to this one"
        )
        message = f"{ordered[i].name}: registration onto its reference outline failed ({error}); {instead}"
        notes.append(message)
        warnings.warn(message, StackWarning, stacklevel=2)
    flags = _flags(ordered, steps, ref, notes)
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
            **kwargs,
        },
        compression=compression,
        cutting_directions=directions,
        drift_shares=shares,
    )


def _align(ordered, targets, ref, drift, sigma, notes, kwargs, executor, progress):
    """``(neighbours, steps, composed, transforms, shares, unplaced)`` of one registration.

    ``unplaced``: the sections whose registration onto their reference
    outline failed, with why (they are registered onto a neighbour instead).
    """
    if targets is not None:
        return _align_to_references(ordered, targets, ref, kwargs, executor, progress)
    roots = {ref: RigidTransform()}
    neighbours, steps = _register_chain(ordered, roots, kwargs, executor, progress)
    composed = _compose(ordered, neighbours, steps, roots)
    if drift != "trend":
        return neighbours, steps, composed, composed, (), {}
    flags = _flags(ordered, steps, ref, notes)
    trusted = np.array([not ({"failed", "empty"} & set(f)) for f in flags], dtype=float)
    transforms, shares = _remove_trend(ordered, composed, ref, sigma, trusted)
    return neighbours, steps, composed, transforms, shares, {}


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

    A failed pair must not be composed into the sections beyond it, so those
    are registered again to the failed section's own neighbour (at most
    ``MAX_SKIP`` failed sections skipped in a row). ``steps`` holds the roots'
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
        for i, first in tried.items():  # failed the other way too: the first try stands
            if not steps[i].ok:
                neighbours[i], steps[i] = first
        tried = {}
        todo = []
        # a root that its neighbour on one side cannot be registered onto does
        # not seed that side: those sections go to the root beyond them
        sides = {(nb, 1 if i > nb else -1) for i, nb in enumerate(neighbours)
                 if nb in roots and not steps[i].ok}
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
            if i in crossed or steps[i] is None or steps[i].ok:
                continue
            other = _other_side(ordered, neighbours, roots, i)
            if other is not None:
                crossed.add(i)
                tried[i] = (neighbours[i], steps[i])
                neighbours[i] = other
                todo.append(i)
        for i in _chain_order(neighbours, roots):
            parent = neighbours[i]
            if parent < 0 or parent in roots or steps[parent] is None or steps[parent].ok:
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


def _run_pairs(pairs: Mapping, kwargs, executor):
    """Yield ``(position, PairResult)`` as the registrations of ``{position: (fixed, moving)}`` finish."""
    if executor is None:
        for i, (fixed, moving) in pairs.items():
            yield i, register_pair(fixed, moving, **kwargs)
        return
    futures = {
        executor.submit(register_pair, fixed, moving, **kwargs): i
        for i, (fixed, moving) in pairs.items()
    }
    for future in as_completed(futures):
        yield futures[future], future.result()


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
        i: _about(steps[i].registration.rigid.inverse(), _section_centre(ordered[i]))
        for i in pairs
        if steps[i].ok
    }
    unplaced = {i: steps[i].error or "no fit" for i in pairs if not steps[i].ok}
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
        reg = steps[i].registration
        relative = reg.rigid.inverse() if reg is not None else RigidTransform()
        out[i] = _about(out[nb] @ relative, _section_centre(ordered[i]))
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
    centre = np.mean([_section_centre(s) for s in ordered if s.structures], axis=0)
    zs = np.array([s.z for s in ordered])
    phi = np.unwrap(np.radians([t.angle_deg for t in composed]))
    shift = np.array([t(centre[None])[0] - centre for t in composed])
    values = np.column_stack([phi, shift])
    smooth, traces = _local_quadratic(zs, values, sigma, trusted)
    shares = _trend_shares(values, smooth, trusted > 0, *traces)
    kept = values - shares * (smooth - smooth[ref])
    transforms = [
        _about(RigidTransform(float(np.degrees(row[0])), row[1:], centre), _section_centre(s))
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


def _flags(ordered, steps, ref, notes) -> list[tuple[str, ...]]:
    out = []
    for i, section in enumerate(ordered):
        f = []
        if i == ref:
            f.append("reference")
        if not section.structures:
            f.append("empty")
        step = steps[i]
        if step is not None:
            corr = step.correspondence
            if not step.ok:
                f.append("failed")
            if corr is not None and corr.mirrored:
                f.append("mirrored")
            if corr is not None and any(r.startswith("ambiguous") for r in corr.reasons):
                f.append("ambiguous")
            if corr is not None and (corr.unmatched_fixed or corr.unmatched_moving):
                f.append("unmatched")
        if any(n.startswith(section.name + ",") and "intersects itself" in n for n in notes):
            f.append("self-intersecting")
        if any(n.startswith(section.name + ",") and "dropped" in n for n in notes):
            f.append("dropped-contour")
        if any(n.startswith(section.name + ": registration onto its reference outline") for n in notes):
            f.append("reference-failed")
        out.append(tuple(f))
    return out
