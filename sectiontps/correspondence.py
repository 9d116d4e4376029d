"""Landmark correspondences between the closed contours of neighbouring sections.

Real stacks come without hand-placed landmarks. Two outlines of the same
structure on neighbouring sections are resampled by arc length to the same
number of points; what is unknown is where the moving contour "starts" (a
cyclic offset) and in which direction it runs. :func:`cyclic_similarity_match`
solves that for every offset and both directions at once with one FFT circular
cross-correlation, using the closed-form best similarity for each offset.

:func:`match_sections` turns that into landmark pairs between whole
sections: every structure matched jointly (by name, or by position),
refined as the paper proposes (register, re-match by proximity along the
outline, repeat: :mod:`sectiontps.refinement`), a reflection tested, and
the result scored so that a failure is flagged
(:attr:`Correspondence.failed`) rather than passed on.
:func:`match_contours` is the one-structure case.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from sectiontps.contours import arc_length, as_contour, resample, signed_area
from sectiontps.icp import (
    PROBE_SHIFT,
    PROBE_TURN_DEG,
    rigid_search,
    rotation_determinacy,
    sample_sections,
    translation_determinacy,
    trimmed_cost,
)
from sectiontps.landmarks import DUPLICATE_TOLERANCE
from sectiontps.refinement import (
    _MIN_SAMPLES,
    _PLAIN_ITERATIONS,
    _along,
    _Curves,
    _finished,
    _Pair,
    _piece_starts,
    _refined,
    _rescore,
)
from sectiontps.units import correspondence_in_units, working_unit
from sectiontps.validation import ArgumentTypeError, as_real_array, check_flag

__all__ = [
    "FAILURES",
    "Correspondence",
    "CyclicMatch",
    "check_match_options",
    "check_max_rotation",
    "cyclic_correlations",
    "cyclic_similarity_match",
    "match_contours",
    "match_sections",
]


@dataclass(frozen=True)
class CyclicMatch:
    """The best cyclic correspondence of two equally resampled closed contours.

    Attributes
    ----------
    offset : int
        Cyclic start offset ``s``: point ``j`` of ``a`` corresponds to point
        ``(j + s) mod k`` of ``b`` (or ``(s - j) mod k`` when ``reversed``).
    reversed : bool
        ``b`` runs the other way round than ``a``.
    reflected : bool
        The fit is a reflection (``z_b ~ alpha conj(z_a) + t``) rather than a
        proper similarity; only set when reflections were allowed.
    scale, rotation_deg : float
        ``|alpha|`` and ``arg(alpha)`` of the best similarity, in degrees.
    translation : numpy.ndarray
        ``(2,)``: ``t`` in ``b ~ scale R a + t`` (``a``'s coordinates to ``b``'s).
    residual : float
        Relative RMS misfit, ``sqrt(min |b_s - alpha a - t|^2 / |b - mean(b)|^2)``:
        0 for an exact similarity image, 1 when the fit explains nothing.
    matched : numpy.ndarray
        ``(k, 2)``: ``b`` reordered so that row ``j`` corresponds to ``a[j]``.
    residuals : numpy.ndarray
        ``(2, k)``: the relative residual for every offset, forward (row 0)
        and reversed (row 1), for ambiguity tests.
    """

    offset: int
    reversed: bool
    reflected: bool
    scale: float
    rotation_deg: float
    translation: np.ndarray
    residual: float
    matched: np.ndarray
    residuals: np.ndarray


def _as_complex(points, name: str) -> np.ndarray:
    p = as_contour(points, name=name)
    return p[:, 0] + 1j * p[:, 1]


def cyclic_correlations(za: np.ndarray, zb: np.ndarray) -> np.ndarray:
    """Circular correlations of centred complex contours, both directions.

    Returns ``(2, k)`` complex: row 0 ``c[s] = sum_j conj(a_j) b_{j+s}``,
    row 1 ``c[s] = sum_j conj(a_j) b_{s-j}`` (indices mod ``k``), both by FFT.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([3, 1j, -1, 2 - 1j, 0, -2j, 1 + 1j, -1])
    >>> c = cyclic_correlations(a, np.roll(a, 3))   # b_j = a_{j-3}
    >>> int(np.argmax(np.abs(c[0]))), round(float(c[0, 3].real), 6)
    (3, 23.0)
    """
    fa, fb = np.fft.fft(za), np.fft.fft(zb)
    forward = np.fft.ifft(np.conj(fa) * fb)
    # sum_j conj(a_j) b_{s-j} is the circular convolution of conj(a) with b.
    backward = np.fft.ifft(np.fft.fft(np.conj(za)) * fb)
    return np.vstack([forward, backward])


def cyclic_similarity_match(a, b, *, allow_reflection: bool = False) -> CyclicMatch:
    """Best cyclic start offset and direction between two closed contours.

    Parameters
    ----------
    a, b : array_like
        ``(k, 2)`` closed contours with the same number of points, each
        resampled equally by arc length (:func:`sectiontps.contours.resample`).
    allow_reflection : bool, default: False
        Also try reflected fits ``b ~ alpha conj(a) + t`` (a section flipped
        over) and return whichever is better.

    Returns
    -------
    CyclicMatch
        The best offset, direction, similarity and residual.

    Notes
    -----
    With complex coordinates centred on their means, ``a_j`` and ``b_j``, and
    ``b^{(s)}_j = b_{j+s}`` (forward) or ``b_{s-j}`` (reversed), the best
    complex factor ``alpha = scale e^{i phi}`` minimising
    ``E(s) = sum_j |b^{(s)}_j - alpha a_j|^2`` is
    ``alpha(s) = c(s) / |a|^2`` with ``c(s) = sum_j conj(a_j) b^{(s)}_j``, and

    .. math:: E(s) = |b|^2 - |c(s)|^2 / |a|^2 .

    ``c(s)`` for all ``k`` offsets is one circular cross-correlation (forward)
    or convolution (reversed), ``O(k log k)`` by FFT. The translation follows
    from the means, ``t = mean(b) - alpha mean(a)``. A reflection replaces
    ``a`` by ``conj(a)``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> a = np.column_stack([3 * np.cos(t), np.sin(t) + 0.3 * np.cos(2 * t)])
    >>> b = 2 * a @ np.array([[0, 1], [-1, 0]]) + [5, 1]   # rotated 90 deg
    >>> m = cyclic_similarity_match(a, np.roll(b, -10, axis=0))
    >>> m.offset, m.reversed, round(m.scale, 6), round(m.rotation_deg, 6)
    (54, False, 2.0, 90.0)
    """
    za, zb = _as_complex(a, "a"), _as_complex(b, "b")
    k = len(za)
    if len(zb) != k:
        msg = f"a and b must have the same number of points, got {k} and {len(zb)}"
        raise ValueError(msg)
    ma, mb = za.mean(), zb.mean()
    ca, cb = za - ma, zb - mb
    na, nb = float(np.vdot(ca, ca).real), float(np.vdot(cb, cb).real)
    if na <= 0 or nb <= 0:
        which = "a" if na <= 0 else "b"
        msg = f"contour {which} has all its points at one place; it cannot be matched"
        raise ValueError(msg)
    candidates = [(False, cyclic_correlations(ca, cb))]
    if allow_reflection:
        candidates.append((True, cyclic_correlations(np.conj(ca), cb)))
    best = None
    for reflected, corr in candidates:
        energy = np.maximum(nb - np.abs(corr) ** 2 / na, 0.0)
        rel = np.sqrt(energy / nb)
        row, offset = np.unravel_index(int(np.argmin(rel)), rel.shape)
        if best is None or rel[row, offset] < best[0]:
            best = (float(rel[row, offset]), reflected, bool(row), int(offset), corr, rel)
    residual, reflected, backwards, offset, corr, rel = best
    alpha = corr[int(backwards), offset] / na
    source = np.conj(ma) if reflected else ma
    shift = mb - alpha * source
    order = (offset - np.arange(k)) % k if backwards else (np.arange(k) + offset) % k
    matched = np.column_stack([zb.real, zb.imag])[order]
    # |b|^2 - |c|^2/|a|^2 cancels catastrophically near a perfect fit: recompute directly.
    source_pts = np.conj(ca) if reflected else ca
    misfit = cb[order] - alpha * source_pts
    residual = float(np.sqrt(np.vdot(misfit, misfit).real / nb))
    return CyclicMatch(
        offset=offset,
        reversed=backwards,
        reflected=reflected,
        scale=float(abs(alpha)),
        rotation_deg=float(np.degrees(np.angle(alpha))),
        translation=np.array([shift.real, shift.imag]),
        residual=residual,
        matched=matched,
        residuals=rel,
    )


#: The moving contour is resampled this many times more densely than the
#: fixed one, so re-matching by proximity can slide correspondences along it.
_DENSE = 4
#: Default failure thresholds of :func:`match_sections`. The residual's was calibrated
#: on the demo stack (no joint match more than 10 degrees wrong passed); the ambiguity's,
#: like :data:`ROTATION_DETERMINED`, from the ROC curves of ``bench/pairs.py`` (600
#: matches of neighbouring frog outlines, 13 wrong): with determinacy under 0.15,
#: ambiguity over 0.75 or residual over 0.2 flagged, 7.2 % of the right matches are
#: flagged and 0.33 % of all matches are wrong and not flagged (ambiguity over 0.7:
#: 8.3 % and 0.33 %; over 0.8: 6.3 % and 0.33 %, but a frog kidney whose 180-degree
#: twin scores 0.79 passes; over 0.85: 5.3 % and 0.5 %).
DEFAULT_MAX_RESIDUAL = 0.2
DEFAULT_MAX_AMBIGUITY = 0.75
#: Rotations this far apart are different answers (the issue's failure threshold).
_DISTINCT_DEG = 10.0
#: Refinements started from the best global matches at distinct rotations.
_STARTS = 8
#: Relative residual above which a structure counts as not fitting (robust scores).
_CAP = 0.3
#: Refinements from half-outline matches (:func:`sectiontps.refinement._piece_starts`)
#: are only tried when the whole-outline starts leave no clean answer: residual
#: and ambiguity both within this share of their limits.
_CLEAN = 0.5
#: Refinements started from half-outline matches at distinct rotations.
_PIECE_STARTS = 4
#: A match the other way round overrules a failed one only when its answers agree, or
#: when its own best answer scores at most this share of any answer 10 degrees away
#: (twice as good); otherwise the two directions disagree and the pair stays flagged.
_OVERRULE = 0.5
#: With ``max_rotation``, refinements also start from this many of the best global matches
#: beyond the limit; one that scores under this share of the best answer within it means
#: the outlines contradict the limit (a twin that merely fits about as well does not).
_BEYOND_STARTS = 2
_CONTRADICTED = 0.25
#: ... and by at least this much of the score (a square fits its quarter turns all but exactly).
_CONTRADICTED_BY = 0.02
#: Maps the refinement may fit between the sections.
MODELS = ("similarity", "affine")
#: The similarity's answer refined as an affine map is kept where it leaves at
#: most this share of the residual. Traces of one object sheared or scaled
#: unequally by the mounting fit an affine map all but exactly (PyReconstruct's
#: shapes series, sheared by 0.18: 15-22 % of the similarity's residual, and
#: the turn 3 degrees nearer the stored one); where outlines change between
#: sections the extra freedom fits the change and only adds noise (the demo's
#: neighbours: 31-101 %, median 86 %, of the residual kept).
AFFINE_GAIN = 0.25
#: ... refined from the best answer and this many of the next best.
_AFFINE_STARTS = 2
#: ... and only where this many structures are matched: one outline that an affine map
#: fits far better may simply have changed shape (on the frog's neighbouring organ
#: outlines it made one right match fail, bench/pairs.py); several that agree on one
#: affine map are a shear of the whole section.
AFFINE_MIN_STRUCTURES = 2
#: The sample-count budget, checked where ``count`` enters: the anchored
#: resampling holds ``count x count`` index arrays, so 4096 samples are
#: about 0.4 GiB at the peak.
MAX_COUNT = 4096
#: ... and the dense resampling of the other section: a structure is
#: resampled at its partner's sample spacing (``_DENSE`` times finer), so
#: outlines of very different lengths (different units) would need
#: ``_DENSE * count * ratio`` points; beyond this many the entry check refuses them.
MAX_DENSE_SAMPLES = 1 << 22
#: The most samples on a whole section, in units of ``count``: a section of many
#: structures (ten dendrites, a field of cells) shares them in proportion to
#: perimeter, so a pair costs what three large outlines cost (the fit is cubic
#: in the samples). Neighbouring samples are then still closer than the
#: outlines' own detail (at count 128, 384 samples: of the bundled demo's
#: sections, which hold 160-405, three of 396-404 lose a few and its stack
#: figures do not change; the public series hold fewer; ten structures of a
#: 200-section series match in a fifth less time than at 512).
SECTION_SAMPLES = 3
#: The codes of :attr:`Correspondence.failures`: a mirror image, a residual
#: above ``max_residual``, a turn or shift the outlines do not fix, another
#: turn that fits almost as well, no answer within ``max_rotation``, one
#: beyond it that fits clearly better, the two directions of matching
#: disagreeing, no structure pairing at all.
FAILURES = (
    "mirrored",
    "residual",
    "rotation-undetermined",
    "translation-undetermined",
    "ambiguous",
    "outside-limit",
    "beyond-limit",
    "directions-disagree",
    "no-match",
)

#: Hypotheses taken from each structure's residual curve (its lowest local minima).
_HYPOTHESES = 8
#: Refinements started from the best placements of the rigid search at distinct rotations
#: (and from the one that started at no turn, the prior's).
_ICP_STARTS = 3
#: :attr:`Correspondence.rotation_determined` when the rotation determinacy is at least
#: this (the best placement's trimmed cost at most 0.85 of anything turned 10 degrees or
#: more away); chosen from the ROC of ``bench/pairs.py`` (see :data:`DEFAULT_MAX_AMBIGUITY`;
#: at 0.3 it flags 13 % of the right matches and catches one wrong match more in 600).
ROTATION_DETERMINED = 0.15
#: :attr:`Correspondence.translation_determined` likewise, for a shift of a fifth of the radius.
TRANSLATION_DETERMINED = 0.15


@dataclass(frozen=True)
class Correspondence:
    """Landmark pairs found automatically between two sections, with their quality.

    Attributes
    ----------
    fixed, moving : numpy.ndarray
        ``(n, 2)``: row ``i`` of ``fixed`` corresponds to row ``i`` of
        ``moving``; all matched structures concatenated, ready for
        :func:`sectiontps.register`.
    structure : numpy.ndarray
        ``(n,)`` int: which entry of ``names`` each row belongs to.
    names : tuple of str
        The matched structures (the fixed section's names; ``"#i"`` for the
        i-th unnamed contour).
    pairs : tuple of (int, int)
        For each matched structure, its index in the fixed and in the moving
        input.
    unmatched_fixed, unmatched_moving : tuple of str
        Structures of one section that found no partner in the other.
    linear, translation : numpy.ndarray
        ``(2, 2)`` and ``(2,)``: the least-squares fit of the final pairs,
        ``moving ~ linear fixed + translation``, a similarity or an affine map
        (``model``).
    scale, rotation_deg : float
        ``sqrt|det linear|`` and the rotation of the nearest similarity to
        ``linear`` (its polar rotation), counter-clockwise in degrees.
    inlier : numpy.ndarray
        ``(n,)`` bool: pairs the robust refinement kept (non-zero Tukey
        weight); the others lie on outline without a counterpart (a limb
        that joins, a split organ) and should not drive a registration.
    residual : float
        Trimmed relative RMS misfit of that fit: the RMS distance of the
        closest 80 % of the pairs after the fit, over the RMS radius of the
        moving structures about their own centroids.
    initial_rotation_deg : float
        The rotation of the global (FFT) match the best refinement started from.
    proper_residual, reflected_residual : float
        Best global residual with a proper similarity and with a reflection.
    mirrored : bool
        The moving section is a mirror image (flipped over): a reflection fits
        clearly better than any rotation. The pairs are then those of the
        reflection.
    ambiguity : float
        Trimmed cost (both directions, :func:`sectiontps.icp.trimmed_cost`)
        of the answer over that of the best answer or rigid-search placement
        more than 10 degrees away from it (within ``max_rotation``), in
        ``[0, 1]``; near 1 the shape does not tell its rotation (a
        near-circle, a symmetric outline). 1 also when matching the other
        way round found a different answer. With hand landmarks or for a
        mirror image, the ratio of the refinement's own scores.
    iterations : int
        Refinement iterations run.
    converged : bool
        The refinement stopped because the pairs no longer changed.
    failed : bool
        The pairs should not be trusted as they are; ``reasons`` says why.
        Always set when ``rotation_determined`` or ``translation_determined``
        is False (the rule: a placement the outlines do not fix is never
        passed on unflagged).
    reasons : tuple of str
        Human-readable explanations of ``failed``; an undetermined component
        starts with ``rotation-undetermined`` or ``translation-undetermined``.
    rotation_determined : bool
        The outlines fix the rotation: every placement turned 10 degrees or
        more from the answer (the turned neighbours of the optimum with
        their translation re-fitted, and every other optimum of the rigid
        search within ``max_rotation``) has a trimmed cost (both directions,
        :func:`sectiontps.icp.trimmed_cost`) at least 1 / 0.85 times the
        answer's (determinacy at least 0.15). False for a circle, a
        near-circle, a 4-fold symmetric square searched without a prior. The answer is then the placement
        that turns least among those that fit about as well (with no prior,
        that is no relative turn for a round outline), so a caller that keeps
        its prior rotation may still use the pairs for the rest of the map.
    translation_determined : bool
        The outlines fix the translation: shifted by a fifth of the section's
        RMS radius in any direction the cost rises likewise. False for an
        outline that can slide along itself (long and straight-sided).
    determinacy : float
        In [0, 1]: the smaller of the rotation and translation
        determinacies, ``1 - cost / alternative`` (0: something turned or
        shifted fits as well; near 1: everything else fits far worse); 1
        with hand landmarks and for a mirror image, where the rigid search
        does not run.
    failures : tuple of str
        Why ``failed``, one code per reason, in the order of ``reasons``
        (:data:`FAILURES`): the same facts for a program to decide on, where
        ``reasons`` words them for a person.
    """

    fixed: np.ndarray
    moving: np.ndarray
    structure: np.ndarray
    names: tuple[str, ...]
    pairs: tuple[tuple[int, int], ...]
    unmatched_fixed: tuple[str, ...]
    unmatched_moving: tuple[str, ...]
    scale: float
    rotation_deg: float
    translation: np.ndarray
    linear: np.ndarray
    inlier: np.ndarray
    residual: float
    initial_rotation_deg: float
    proper_residual: float
    reflected_residual: float
    mirrored: bool
    ambiguity: float
    iterations: int
    converged: bool
    failed: bool
    reasons: tuple[str, ...]
    rotation_determined: bool = True
    translation_determined: bool = True
    determinacy: float = 1.0
    failures: tuple[str, ...] = ()


def _structures(section, side: str) -> list[tuple[str | None, np.ndarray]]:
    """Normalise a section to ``[(name or None, (m, 2) points), ...]``."""
    if isinstance(section, Mapping):
        items = [(str(k), v) for k, v in section.items()]
    else:
        try:  # complex values, strings and objects are not converted (an array's: refused, naming it)
            arr = as_real_array(section, side)
        except ValueError:
            if isinstance(section, np.ndarray):
                raise
            arr = None
        if arr is not None and arr.ndim == 2:
            items = [(None, arr)]
        elif isinstance(section, Sequence) and not isinstance(section, str):
            items = []
            for entry in section:
                if (
                    isinstance(entry, tuple | list)
                    and len(entry) == 2
                    and (entry[0] is None or isinstance(entry[0], str))
                ):
                    items.append((entry[0], entry[1]))
                else:
                    items.append((None, entry))
        else:
            msg = (
                f"{side} must be an (m, 2) contour, a mapping of names to contours or a "
                f"sequence of contours or (name, contour) pairs, got {type(section).__name__}"
            )
            raise ArgumentTypeError(msg)
    if not items:
        msg = f"{side} has no contour"
        raise ValueError(msg)
    out = []
    for i, (name, pts) in enumerate(items):
        label = name if name is not None else f"#{i}"
        out.append((name, as_contour(pts, name=f"{side} contour {label!r}")))
    return out


def _label(entry, i: int) -> str:
    return entry[0] if entry[0] is not None else f"#{i}"


def _centroid_radius(points: np.ndarray) -> tuple[np.ndarray, float]:
    area = abs(signed_area(points))
    centre = points.mean(axis=0)
    return centre, max(np.sqrt(area / np.pi), 1e-12 * (1 + float(np.abs(points).max())))


def _pair_structures(fixed, moving) -> list[tuple[int, int]]:
    """Pair structures by name; repeated names and unnamed contours by position.

    A name present once in each section pairs directly. The rest (two
    kidneys, unnamed contours) are paired by centroid position after a first
    alignment of the whole section (see :func:`_first_alignments`), group by
    group: same name with same name, unnamed with unnamed.
    """
    groups_f: dict = {}
    groups_m: dict = {}
    for i, (name, _) in enumerate(fixed):
        groups_f.setdefault(name, []).append(i)
    for j, (name, _) in enumerate(moving):
        groups_m.setdefault(name, []).append(j)
    pairs, crowded = [], []
    for name, members in groups_f.items():
        others = groups_m.get(name, [])
        if not others:
            continue
        if len(members) == 1 and len(others) == 1:
            pairs.append((members[0], others[0]))
        else:
            crowded.append((members, others))
    if not crowded:
        return pairs
    geometry_f = [_centroid_radius(p) for _, p in fixed]
    geometry_m = [_centroid_radius(p) for _, p in moving]
    best = None
    for alpha, t in _first_alignments(fixed, moving, pairs, geometry_f, geometry_m):
        found, cost_sum = [], 0.0
        for members, others in crowded:
            mapped = np.array([alpha * complex(*geometry_f[i][0]) + t for i in members])
            target = np.array([complex(*geometry_m[j][0]) for j in others])
            radius = np.array([geometry_f[i][1] * abs(alpha) for i in members])
            cost = np.abs(mapped[:, None] - target[None, :]) / radius[:, None]
            rows, cols = linear_sum_assignment(cost)
            keep = cost[rows, cols] < 1.0
            found += [(members[r], others[c]) for r, c in zip(rows[keep], cols[keep], strict=True)]
            cost_sum += float(cost[rows, cols][keep].sum())
        score = (len(found), -cost_sum)
        if best is None or score > best[0]:
            best = (score, found)
    return pairs + best[1]


def _first_alignments(fixed, moving, pairs, geometry_f, geometry_m):
    """Candidate similarities (alpha, t) of the whole section, for pairing by position.

    From the centroids of the structures already paired by name (when there
    are two or more), from the few best cyclic matches of the largest contour
    of each section, and a plain shift of the mean centroid.
    """
    out = []
    if len(pairs) >= 2:
        f = np.array([complex(*geometry_f[i][0]) for i, _ in pairs])
        m = np.array([complex(*geometry_m[j][0]) for _, j in pairs])
        out.append(_similarity(f, m))
    big_f = fixed[int(np.argmax([r for _, r in geometry_f]))][1]
    big_m = moving[int(np.argmax([r for _, r in geometry_m]))][1]
    a, b = resample(big_f, 128), resample(big_m, 128)
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    ca, cb = za - za.mean(), zb - zb.mean()
    na, nb = np.vdot(ca, ca).real, np.vdot(cb, cb).real
    corr = cyclic_correlations(ca, cb).reshape(-1)
    for c in corr[np.argsort(nb - np.abs(corr) ** 2 / na)[:4]]:
        alpha = c / na
        out.append((alpha, zb.mean() - alpha * za.mean()))
    shift = np.mean([c for c, _ in geometry_m], axis=0) - np.mean(
        [c for c, _ in geometry_f], axis=0
    )
    out.append((1.0 + 0j, complex(*shift)))
    return out


def _arc_positions(points: np.ndarray) -> tuple[np.ndarray, float]:
    seg = np.hypot(*np.diff(np.vstack([points, points[:1]]), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)[:-1]]), float(seg.sum())


def _at_arc(points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc-length positions ``s`` along a closed contour."""
    pos, total = _arc_positions(points)
    path = np.vstack([points, points[:1]])
    knots = np.append(pos, total)
    s = np.mod(s, total)
    return np.interp(s, knots, path[:, 0]) + 1j * np.interp(s, knots, path[:, 1])


def _anchored_samples(fixed, moving, anchors, count, label):
    """Piecewise arc-length samples between hand landmarks.

    Returns the fixed samples, the candidate positions along the moving
    contour (one per possible direction) and which samples are landmarks.
    """
    anchors = np.asarray(anchors)
    if anchors.ndim != 2 or anchors.shape[1] != 2 or not np.issubdtype(anchors.dtype, np.integer):
        msg = (
            f"landmarks of {label!r} must be an (p, 2) integer array of (fixed vertex, "
            f"moving vertex) index pairs, got {anchors.dtype} of shape {anchors.shape}"
        )
        raise ValueError(msg)
    for col, pts, side in ((0, fixed, "fixed"), (1, moving, "moving")):
        bad = anchors[(anchors[:, col] < 0) | (anchors[:, col] >= len(pts)), col]
        if bad.size:
            msg = (
                f"landmark vertex indices {', '.join(map(str, bad))} are outside the {side} "
                f"contour {label!r} of {len(pts)} points"
            )
            raise ValueError(msg)
        dup = np.unique(anchors[:, col], return_counts=True)
        if (dup[1] > 1).any():
            msg = (
                f"landmark vertex indices {', '.join(map(str, dup[0][dup[1] > 1]))} are used "
                f"twice on the {side} contour {label!r}"
            )
            raise ValueError(msg)
    anchors = anchors[np.argsort(anchors[:, 0])]
    sf, lf = _arc_positions(fixed)
    sm, lm = _arc_positions(moving)
    af, am = sf[anchors[:, 0]], sm[anchors[:, 1]]
    p = len(anchors)
    arc_f = np.diff(np.append(af, af[0] + lf)) if p > 1 else np.array([lf])
    directions = []
    for sign in (1, -1):
        steps = np.mod(sign * np.diff(np.append(am, am[0])), lm) if p > 1 else np.array([lm])
        if p <= 2 or np.isclose(steps.sum(), lm, rtol=1e-9):
            directions.append((sign, steps))
    if not directions:
        msg = (
            f"hand landmarks of {label!r} run in a different order around the fixed and the "
            f"moving contour (fixed vertices {anchors[:, 0].tolist()}, moving vertices "
            f"{anchors[:, 1].tolist()})"
        )
        raise ValueError(msg)
    counts = np.maximum(1, np.round(count * arc_f / lf).astype(int))
    frac = np.concatenate([np.arange(c) / c for c in counts])
    arc = np.repeat(np.arange(p), counts)
    a = _at_arc(fixed, af[arc] + frac * arc_f[arc])
    pinned = frac == 0
    candidates = [am[arc] + sign * frac * steps[arc] for sign, steps in directions]
    pinned_at = moving[anchors[arc, 1], 0] + 1j * moving[anchors[arc, 1], 1]
    return a, [np.mod(c, lm) / lm for c in candidates], pinned, pinned_at


def _densify(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed contour with its vertices kept and every edge subdivided.

    Returns complex points and their arc-length positions. Keeping the
    original vertices makes an exact copy of a contour match exactly.
    """
    z = points[:, 0] + 1j * points[:, 1]
    edge = np.roll(z, -1) - z
    pieces = np.maximum(1, np.ceil(np.abs(edge) / spacing).astype(int))
    start = np.repeat(np.arange(len(z)), pieces)
    frac = np.concatenate([np.arange(n) / n for n in pieces])
    dense = z[start] + frac * edge[start]
    pos = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(dense)))])
    return dense, pos


def _prepare(fixed, moving, count, anchors, label) -> _Pair:
    length = arc_length(moving)
    dense, pos = _densify(moving, length / (_DENSE * count))
    knots = np.append(pos, length)
    index = np.arange(len(dense) + 1, dtype=float)

    def to_u(arc):
        return np.interp(np.mod(arc, length), knots, index) % len(dense)

    if anchors is None or len(anchors) == 0:
        a_pts = resample(fixed, count)
        a = a_pts[:, 0] + 1j * a_pts[:, 1]
        base = to_u(np.arange(count) * length / count)
        j = np.arange(count)
        s = np.arange(count)[:, None]
        u = np.vstack([base[(s + j) % count], base[(s - j) % count]])
        pinned = np.zeros(count, dtype=bool)
        pinned_at = np.zeros(count, dtype=complex)
    else:
        a, fractions, pinned, pinned_at = _anchored_samples(fixed, moving, anchors, count, label)
        u = np.array([to_u(f * length) for f in fractions])
    return _Pair(
        a=a,
        dense=dense,
        u=u,
        pinned=pinned,
        pinned_at=pinned_at,
        cyclic=anchors is None or len(anchors) == 0,
    )


def _candidate_stats(pair: _Pair, reflected: bool):
    """Correlations, spreads and means of every candidate ordering of the moving points."""
    a = np.conj(pair.a) if reflected else pair.a
    ca = a - a.mean()
    na = float(np.vdot(ca, ca).real)
    if not pair.cyclic:
        pts = np.where(pair.pinned, pair.pinned_at, _along(pair.dense, pair.u))
        mb = pts.mean(axis=1)
        cb = pts - mb[:, None]
        corr = cb @ np.conj(ca)
        nb = np.einsum("ij,ij->i", cb.real, cb.real) + np.einsum("ij,ij->i", cb.imag, cb.imag)
    else:
        b = _along(pair.dense, pair.u[0])
        mb0 = b.mean()
        cb0 = b - mb0
        corr = cyclic_correlations(ca, cb0).reshape(-1)
        nb = np.full(corr.shape, float(np.vdot(cb0, cb0).real))
        mb = np.full(corr.shape, mb0)
    return corr, na, nb, mb, a.mean()


def _similarity(f: np.ndarray, m: np.ndarray) -> tuple[complex, complex]:
    """Least-squares ``m ~ alpha f + t`` in complex coordinates (closed form)."""
    cf = f - f.mean()
    alpha = np.vdot(cf, m - m.mean()) / max(np.vdot(cf, cf).real, 1e-300)
    return alpha, m.mean() - alpha * f.mean()


def _global_match(pairs: list[_Pair], reflected: bool, limit: float | None = None):
    """Jointly best candidate ordering of every structure, and the ambiguity.

    Each structure's lowest local minima of its own residual curve propose a
    similarity ``alpha``; under each proposal every structure picks its best
    ordering in closed form, the joint fit is redone on those orderings, and
    the proposal with the smallest joint residual wins. With ``limit``
    (degrees) only minima turning at most that far (plus a margin for the
    refinement, :func:`_turning`) propose.
    """
    stats = [_candidate_stats(p, reflected) for p in pairs]
    weights = np.array([len(p.a) for p in pairs], dtype=float)
    proposals = []
    for (corr, na, nb, mb, ma), pair in zip(stats, pairs, strict=True):
        rel = np.sqrt(np.maximum(nb - np.abs(corr) ** 2 / na, 0.0) / nb)
        if pair.cyclic:
            ring = rel.reshape(2, -1)
            low = (ring <= np.roll(ring, 1, axis=1)) & (ring <= np.roll(ring, -1, axis=1))
            idx = np.flatnonzero(low.reshape(-1))
        else:
            idx = np.arange(len(rel))
        if limit is not None:
            idx = idx[_turn_deg(corr[idx]) <= limit + _DISTINCT_DEG]
        idx = idx[np.argsort(rel[idx])][:_HYPOTHESES]
        # the proposing structure's own translation: a structure that changed
        # shape (a body with a limb joining) must not drag the others'
        proposals.extend(
            (c / na, m - (c / na) * ma) for c, m in zip(corr[idx], mb[idx], strict=True)
        )
    if not proposals:
        return []
    alpha = np.array([a for a, _ in proposals], dtype=complex)
    t = np.array([b for _, b in proposals], dtype=complex)
    # under each proposal every structure's best ordering, all proposals at once
    choices = []
    for (corr, na, nb, mb, ma), w in zip(stats, weights, strict=True):
        energy = (
            nb[None, :]
            + (np.abs(alpha) ** 2 * na)[:, None]
            - 2 * np.real(np.conj(alpha)[:, None] * corr[None, :])
            + w * np.abs(mb[None, :] - (alpha * ma + t)[:, None]) ** 2
        )
        choices.append(np.argmin(energy, axis=1))
    return _refit(pairs, choices, reflected, alpha, t)


def _refit(pairs: list[_Pair], choices: list, reflected: bool, alpha, t) -> list:
    """Robust joint similarity of each proposal's orderings: [(score, alpha, t, choice)].

    ``choices`` holds, per structure, the ordering chosen under each of the
    proposals ``alpha``, ``t`` (arrays). The structures that fit a proposal
    (relative residual under ``_CAP``) are fitted together by least squares;
    the score is the sample-weighted mean of every structure's squared
    relative residual, capped at ``_CAP**2``, so one outline that changed
    cannot outvote the rest.
    """
    sources = [np.conj(p.a) if reflected else p.a for p in pairs]
    # (proposals, samples) per structure
    moving = [
        np.where(p.pinned, p.pinned_at, _along(p.dense, p.u[c]))
        for p, c in zip(pairs, choices, strict=True)
    ]
    sizes = np.array([len(f) for f in sources], dtype=float)
    spreads = np.column_stack(
        [np.maximum(np.sum(np.abs(m - m.mean(axis=1, keepdims=True)) ** 2, axis=1), 1e-300)
         for m in moving]
    )

    def relative(alpha, t):
        return np.column_stack(
            [np.sum(np.abs(m - alpha[:, None] * f - t[:, None]) ** 2, axis=1)
             for f, m in zip(sources, moving, strict=True)]
        ) / spreads

    good = relative(alpha, t) < _CAP**2
    # the closed-form similarity over each proposal's good structures (as
    # _similarity over their concatenated samples), from per-structure sums
    n = good @ sizes
    sum_f = good @ np.array([f.sum() for f in sources])
    sum_ff = good @ np.array([float(np.vdot(f, f).real) for f in sources])
    sum_m = np.sum(good * np.column_stack([m.sum(axis=1) for m in moving]), axis=1)
    sum_fm = np.sum(good * np.column_stack([m @ np.conj(f) for f, m in zip(sources, moving, strict=True)]),
                    axis=1)
    any_good = n > 0
    safe = np.where(any_good, n, 1.0)
    fitted = (sum_fm - np.conj(sum_f) * sum_m / safe) / np.maximum(sum_ff - np.abs(sum_f) ** 2 / safe, 1e-300)
    alpha = np.where(any_good, fitted, alpha)
    t = np.where(any_good, (sum_m - fitted * sum_f) / safe, t)
    score = np.sqrt(np.minimum(relative(alpha, t), _CAP**2) @ sizes / sizes.sum())
    return [
        (float(score[i]), alpha[i], t[i], [int(c[i]) for c in choices]) for i in range(len(alpha))
    ]


def match_sections(
    fixed,
    moving,
    *,
    count: int = 128,
    landmarks: Mapping | None = None,
    refine: bool = True,
    max_iter: int = 30,
    max_residual: float = DEFAULT_MAX_RESIDUAL,
    max_ambiguity: float = DEFAULT_MAX_AMBIGUITY,
    model: str = "similarity",
    max_rotation: float | None = None,
) -> Correspondence:
    """Automatic landmark pairs between all the structures of two sections.

    Parameters
    ----------
    fixed, moving : array_like, mapping or sequence
        One section each: an ``(m, 2)`` closed contour, a mapping of structure
        names to contours, or a sequence of contours or ``(name, contour)``
        pairs (``name`` may be None). An ``(m, 3)`` contour with constant z is
        accepted.
    count : int, default: 128
        Samples on the longest fixed structure; the others get samples in
        proportion to their perimeter (at least 16). Fixed contours are
        resampled by arc length, the moving ones 4 times more densely.
    landmarks : mapping, optional
        Hand landmarks per structure name (``"#i"`` for the i-th unnamed
        contour): ``(p, 2)`` integer arrays of (fixed vertex index, moving
        vertex index). They take precedence: they are kept exactly, and the
        samples between them are spread by arc length piecewise, landmark to
        landmark, so they anchor the matching of the rest.
    refine : bool, default: True
        After the global match, iterate: fit the similarity, re-match every
        sample to the nearest point of the moving contour (within a window
        along it), until the pairs stop moving.
    max_iter : int, default: 30
    max_residual : float, default: 0.2
        Flag the pairs as failed when the final relative residual is larger.
    max_ambiguity : float, default: 0.75
        Flag the pairs as failed when an answer rotated more than 10 degrees
        away fits almost as well (ratio of the trimmed costs above this).
    model : {"similarity", "affine"}, default: "similarity"
        The map fitted while refining (the global search is always a
        similarity). ``"affine"`` follows a compression along the cutting
        direction, but on outlines that change from section to section its
        extra freedom makes the rotation noisier (measured on the demo stack:
        median pairwise error 1.1 against 0.9 degrees). With ``"similarity"``
        the answer of a section of several structures is refined once more as
        an affine map, and that is kept where it leaves at most ``AFFINE_GAIN``
        of the residual: a section sheared or scaled unequally by its mounting
        (its traces fit an affine map all but exactly), not an outline that
        changed.
    max_rotation : float, optional
        The largest turn, in degrees, of the moving section against the
        fixed one: what the user knows of the mounting (sections laid on the
        slides about the same way up). Answers turning further are not
        considered, so a shape that fits itself turned 180 degrees (an
        elongated organ) is no longer ambiguous. The pairs are flagged when
        no answer turns so little (the best is returned) or when one beyond
        the limit fits clearly better (under a quarter of the score, and by
        0.02 of it): the outlines then say the limit is wrong. A mirror
        image is not limited. Default: any turn.

    Returns
    -------
    Correspondence

    Notes
    -----
    Structures are paired by name, then unnamed ones by the positions of
    their centroids after a first alignment (Hungarian assignment, a pair is
    kept when its centroids are closer than the fixed structure's equivalent
    radius). All structures are matched *jointly*: each structure's cyclic
    residual curve (:func:`cyclic_similarity_match`) proposes similarities
    :math:`\\alpha`; for each proposal every structure chooses its best
    ordering in closed form,

    .. math:: E_j(s) = |b_j|^2 + |\\alpha|^2 |a_j|^2
              - 2 \\operatorname{Re}(\\bar\\alpha c_j(s))
              + k_j |\\bar b_j - \\alpha \\bar a_j - t|^2,

    with the proposing structure's own translation :math:`t` (so an outline
    that changed shape cannot drag the others); the structures that fit a
    proposal (relative residual under 0.3) are refitted together, and a
    proposal is scored by the sample-weighted mean of every structure's
    squared relative residual capped at :math:`0.3^2`. The same search with
    the fixed contours conjugated tests a reflection: a section flipped over
    fits a reflection much better than any rotation (``mirrored``).

    Beside these, a rigid search (:func:`sectiontps.icp.rigid_search`)
    proposes placements that do not rely on arc length: a trimmed ICP of
    all the structures jointly (off-centre structures fix the turn that a
    round one leaves open), started every 10 degrees (within
    ``max_rotation`` when it is given) with the centroids matched, the
    worst 20 % of closest points ignored in each direction. Its 3 best
    distinct placements and the one started at no turn seed refinements
    too.

    The refinement follows the paper: register, re-match by proximity along
    the contour, repeat until stable. It starts from the 8 best global
    answers at distinct rotations and the rigid search's (8 iterations
    each, then the chosen one to convergence). For 3 iterations a sample
    re-matches within a window along the contour; after that to the nearest
    moving point whose normal is within 70 degrees of its own (mapped)
    normal, anywhere on the contour, so it cannot cross a thin limb but is
    not tied to arc length where outline was inserted or lost. The fits are
    least squares on point-to-line distances (pairs may slide along the
    outline; the interpolating spline's linear part would amplify landmark
    noise many times, docs/method.md#the-constrained-spline), with Tukey biweights after 3
    iterations.

    All refined answers compete on one cost, the trimmed relative RMS
    distance between the outlines measured both ways round
    (:func:`sectiontps.icp.trimmed_cost`: outline that only one section
    has cannot decide). ``ambiguity`` is the best cost over the best cost
    of an answer or rigid placement more than 10 degrees away; the
    determinacies (:func:`sectiontps.icp.rotation_determinacy`,
    :func:`sectiontps.icp.translation_determinacy`) also probe the cost
    turned 10 degrees and shifted a fifth of the radius about the answer.
    When the rotation is not determined the answer turning least among
    those that fit as well is returned, and flagged. With hand landmarks or
    for a mirror image the rigid search does not run and the refinement's
    own score ranks (a truncated quadratic of the distances, on a scale of
    3 times the best answer's median distance per structure).

    **The rule for** ``failed``: set when the residual is above
    ``max_residual``, the ambiguity above ``max_ambiguity``, the rotation
    or the translation is not determined (``rotation_determined`` or
    ``translation_determined`` False), the section is a mirror image, no
    answer keeps within ``max_rotation`` or one beyond it fits clearly
    better, or no structure pairs. A caller that keeps its prior for an
    undetermined component (no relative turn) may still use the pairs and
    the other component; everything else about a failed match is a guess.

    The scores are taken on the fixed samples, so outline only the fixed
    section has (an arm that appears) counts against every answer. A match
    that fails (not as a mirror image) is therefore tried the other way
    round, moving onto fixed. When that one passes it is returned, turned
    round to fixed onto moving, if the two agree (rotations within 10
    degrees) or if its best answer scores at most half of any other
    (``ambiguity <= 0.5``). Otherwise the two directions disagree: it is
    still returned (it passed its own tests, the first did not), but
    flagged, with the first one's reasons and that one, and an ambiguity of
    1 (the shape does not tell its rotation).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    >>> liver = np.column_stack([30 * np.cos(t), 18 * np.sin(t) + 5 * np.cos(3 * t)])
    >>> heart = np.column_stack([8 * np.cos(t) + 60, 6 * np.sin(t) + 4 * np.sin(2 * t)])
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> turn = lambda p: p @ [[c, s], [-s, c]] + [12, -7]
    >>> m = match_sections({"liver": liver, "heart": heart},
    ...                    {"heart": turn(heart)[::-1], "liver": np.roll(turn(liver), 9, axis=0)})
    >>> m.names, round(m.rotation_deg, 3), m.failed
    (('liver', 'heart'), 17.189, False)
    """
    options = check_match_options(
        {
            "count": count,
            "refine": refine,
            "max_iter": max_iter,
            "max_residual": max_residual,
            "max_ambiguity": max_ambiguity,
            "model": model,
            "max_rotation": max_rotation,
        }
    )
    if landmarks is not None and not isinstance(landmarks, Mapping):
        msg = (f"landmarks must be a mapping of structure names to (p, 2) vertex index arrays, "
               f"got {type(landmarks).__name__}")
        raise ArgumentTypeError(msg)
    landmarks = dict(landmarks or {})
    fs, ms = _structures(fixed, "fixed"), _structures(moving, "moving")
    _check_sizes(fs, ms, options.get("count", count))
    unit = working_unit([p for _, p in (*fs, *ms)])
    if unit != 1.0:  # units far from ordinary (1e-300, 1e300): matched at size 1, then put back
        corr = match_sections([(n, p / unit) for n, p in fs], [(n, p / unit) for n, p in ms],
                              landmarks=landmarks, **options)
        return correspondence_in_units(corr, unit)
    corr = _match_once(fixed, moving, landmarks, **options)
    if not corr.failed or corr.mirrored:
        return corr
    # The scores are taken on the fixed outline, so outline that only the
    # fixed section has (an arm that appears) counts against every answer;
    # matched the other way round it is simply left over.
    index = {f"#{i}": f"#{j}" for i, j in corr.pairs}
    back_marks = {index.get(k, k): np.asarray(v)[:, ::-1] for k, v in landmarks.items()}
    back = _match_once(moving, fixed, back_marks, **options)
    if back.failed:
        return corr
    turned = _reversed(back)
    gap = _angle_gap(np.radians(turned.rotation_deg), np.radians(corr.rotation_deg))
    if gap <= _DISTINCT_DEG or back.ambiguity <= _OVERRULE:
        return turned
    reason = (
        f"the two directions disagree: fixed onto moving the best answer turns by "
        f"{corr.rotation_deg:.1f} degrees, the other way round by {turned.rotation_deg:.1f} "
        f"(ambiguity {back.ambiguity:.3f}, kept as the best guess)"
    )
    return replace(turned, ambiguity=1.0, failed=True, reasons=(*corr.reasons, reason),
                   failures=(*corr.failures, "directions-disagree"))


def _sample_counts(perimeters: np.ndarray, count: int) -> np.ndarray:
    """Samples per structure: ``count`` on the longest, the others in proportion
    (at least ``_MIN_SAMPLES``), all within ``SECTION_SAMPLES * count``."""
    share = count * perimeters / perimeters.max()
    share *= min(1.0, SECTION_SAMPLES * count / share.sum())
    return np.maximum(_MIN_SAMPLES, np.round(share)).astype(int)


def _check_sizes(fs, ms, count: int) -> None:
    """Refuse sections whose outlines have no length, or lengths too far apart for the sample budget.

    Each section's outline is resampled at the other's sample spacing
    (``_DENSE`` times finer), so their lengths may differ by at most
    ``MAX_DENSE_SAMPLES / (_DENSE * count)`` (8192 at count 128): sections in
    different units. The lengths are compared as ratios (units do not matter).
    """
    lengths = {}
    for side, structures in (("fixed", fs), ("moving", ms)):
        total = sum(arc_length(points) for _, points in structures)
        if not total > 0:
            msg = f"the {side} section's outline has no length: all its points coincide"
            raise ValueError(msg)
        lengths[side] = total
    ratio = max(lengths["fixed"] / lengths["moving"], lengths["moving"] / lengths["fixed"])
    limit = MAX_DENSE_SAMPLES / (_DENSE * count)
    if ratio > limit:
        longer = "moving" if lengths["moving"] > lengths["fixed"] else "fixed"
        shorter = "fixed" if longer == "moving" else "moving"
        msg = (f"the {longer} section's outline is {ratio:.3g} times as long as the {shorter} "
               f"section's, beyond the {limit:.0f} that the sample budget allows at count {count}: "
               "are both sections in the same units?")
        raise ValueError(msg)


def _match_once(
    fixed,
    moving,
    landmarks,
    *,
    count,
    refine,
    max_iter,
    max_residual,
    max_ambiguity,
    model,
    max_rotation,
) -> Correspondence:
    """One :func:`match_sections`, fixed onto moving only."""
    fs, ms = _structures(fixed, "fixed"), _structures(moving, "moving")
    pairing = _pair_structures(fs, ms)
    names = tuple(_label(fs[i], i) for i, _ in pairing)
    unknown = sorted(set(landmarks) - set(names))
    if unknown:
        msg = f"landmarks given for structures {unknown} that are not matched in both sections"
        raise ValueError(msg)
    unmatched_f = tuple(
        _label(fs[i], i) for i in range(len(fs)) if i not in {p for p, _ in pairing}
    )
    unmatched_m = tuple(
        _label(ms[j], j) for j in range(len(ms)) if j not in {q for _, q in pairing}
    )
    if not pairing:
        return _no_match(unmatched_f, unmatched_m)
    # Samples in proportion to perimeter: each unit of outline weighs the same
    # in the joint fit, so a large outline (long lever arm) is not outvoted by
    # small organs that twist along the stack.
    perimeters = np.array([arc_length(fs[i][1]) for i, _ in pairing])
    counts = _sample_counts(perimeters, count)
    pairs = [
        _prepare(fs[i][1], ms[j][1], int(n), landmarks.get(name), name)
        for (i, j), name, n in zip(pairing, names, counts, strict=True)
    ]
    proper = _global_match(pairs, reflected=False)
    reflected = _global_match(pairs, reflected=True)
    best_p, best_r = min(proper, key=lambda r: r[0]), min(reflected, key=lambda r: r[0])
    # A reflection must fit clearly better, or a merely symmetric shape would count.
    mirrored = best_r[0] < 0.6 * best_p[0] and best_p[0] - best_r[0] > 0.03
    # the prior on the turn is the mounting's; a flipped-over section has no such turn
    limit = None if mirrored else max_rotation
    pool = reflected if mirrored else proper
    starts = _distinct(pool, _STARTS if refine else 1)
    if limit is not None:
        # the best answers within the limit, and the best beyond it to see whether the
        # outlines contradict the limit
        within = _turning(pool, limit) + _turning(_global_match(pairs, False, limit), limit)
        far = [r for r in starts if _turn_deg(r[1]) > limit + _DISTINCT_DEG][:_BEYOND_STARTS]
        starts = _distinct(within, _STARTS if refine else 1) + far
    # the rigid search (hand landmarks take precedence; a mirror image is not turned)
    samples = None
    if not mirrored and all(p.cyclic for p in pairs):
        samples = sample_sections([fs[i][1] for i, _ in pairing], [ms[j][1] for _, j in pairing])
        hypotheses = rigid_search(samples, max_rotation=limit)
        starts = starts + (_icp_starts(hypotheses) if refine else [])
    curves = _Curves.of(pairs, mirrored)  # the moving contours' search structure, built once
    outcomes = _refined(pairs, starts, mirrored, model, refine, max_iter, curves)
    best, ambiguity = _chosen(outcomes, samples, hypotheses if samples else None, pairs, mirrored, limit)
    # under a limit, a low ambiguity may only mean that the twins are beyond it
    clean = (
        limit is None
        and best["residual"] <= _CLEAN * max_residual
        and ambiguity <= _CLEAN * max_ambiguity
    )
    pieces = (
        _distinct(_turning(_piece_starts(pairs, mirrored), limit), _PIECE_STARTS)
        if refine and not clean and all(p.cyclic for p in pairs)
        else []
    )
    if pieces:
        outcomes += _refined(pairs, pieces, mirrored, model, refine, max_iter, curves)
        best, ambiguity = _chosen(outcomes, samples, hypotheses if samples else None, pairs, mirrored, limit)
    determinacy = (1.0, 1.0)
    if samples is not None:
        determinacy = _determinacy(samples, hypotheses, outcomes, best, limit)
        if determinacy[0] < ROTATION_DETERMINED:
            best = _least_turning(_allowed(outcomes, limit), best, samples)
        if refine and not best["converged"]:
            best = _finished(pairs, best, mirrored, model, max_iter, curves)
            best["cost"] = float(trimmed_cost(samples, *_placement(best))[0])
    if refine and model == "similarity" and len(pairs) >= AFFINE_MIN_STRUCTURES:
        best = _affine_if_sheared(pairs, best, _allowed(outcomes, limit), mirrored, max_iter, curves)
    residual, rotation, linear, shift = (
        best[k] for k in ("residual", "rotation", "linear", "shift")
    )
    beyond = []
    if limit is not None:
        beyond = [o for o in outcomes if abs(o["rotation"]) > limit]
        _rescore(beyond, best, pairs, mirrored)  # on the best one's scale, as the others are
        beyond = [
            o
            for o in beyond
            if o["robust"] < _CONTRADICTED * best["robust"]
            and best["robust"] - o["robust"] > _CONTRADICTED_BY
        ]
    f = np.concatenate([p.a for p in pairs])
    m = best["moving"]
    reasons, codes = [], []
    if mirrored:
        codes.append("mirrored")
        reasons.append(
            f"the moving section is a mirror image (reflected residual {best_r[0]:.3f} "
            f"against {best_p[0]:.3f} for the best rotation): flip it over"
        )
    if residual > max_residual:
        codes.append("residual")
        reasons.append(f"residual {residual:.3f} is above max_residual {max_residual:g}")
    if determinacy[0] < ROTATION_DETERMINED:
        codes.append("rotation-undetermined")
        reasons.append(
            f"rotation-undetermined: the outlines fit about as well turned {PROBE_TURN_DEG:g} degrees "
            f"or more (rotation determinacy {determinacy[0]:.3f} < {ROTATION_DETERMINED:g}); the "
            f"least-turning placement that fits as well is kept ({rotation:.1f} degrees)"
        )
    if determinacy[1] < TRANSLATION_DETERMINED:
        codes.append("translation-undetermined")
        reasons.append(
            f"translation-undetermined: the outlines fit about as well shifted by "
            f"{PROBE_SHIFT:g} of their radius (translation determinacy {determinacy[1]:.3f} < "
            f"{TRANSLATION_DETERMINED:g})"
        )
    if ambiguity > max_ambiguity:
        codes.append("ambiguous")
        reasons.append(
            f"ambiguous rotation: an answer more than {_DISTINCT_DEG:g} degrees away fits almost "
            f"as well (ambiguity {ambiguity:.3f} > {max_ambiguity:g})"
        )
    if limit is not None and abs(rotation) > limit:
        codes.append("outside-limit")
        reasons.append(
            f"no answer turns by at most max_rotation {limit:g} degrees: the best turns by "
            f"{rotation:.1f}"
        )
    elif beyond:
        other = min(beyond, key=lambda o: o["robust"])
        codes.append("beyond-limit")
        reasons.append(
            f"an answer turning by {other['rotation']:.1f} degrees, beyond max_rotation "
            f"{limit:g}, fits clearly better (score {other['robust']:.3f} against "
            f"{best['robust']:.3f}): is the limit right?"
        )
    iterations, converged, rotation0 = best["iterations"], best["converged"], best["start"]
    return Correspondence(
        fixed=np.column_stack([f.real, f.imag]),
        moving=np.column_stack([m.real, m.imag]),
        structure=np.repeat(np.arange(len(pairs)), [len(p.a) for p in pairs]),
        names=names,
        pairs=tuple(pairing),
        unmatched_fixed=unmatched_f,
        unmatched_moving=unmatched_m,
        scale=float(np.sqrt(abs(np.linalg.det(linear)))),
        rotation_deg=rotation,
        translation=shift,
        linear=linear,
        inlier=best["weights"] > 0,
        residual=residual,
        initial_rotation_deg=rotation0,
        proper_residual=float(best_p[0]),
        reflected_residual=float(best_r[0]),
        mirrored=bool(mirrored),
        ambiguity=float(ambiguity),
        iterations=iterations,
        converged=converged,
        failed=bool(reasons),
        reasons=tuple(reasons),
        failures=tuple(codes),
        rotation_determined=bool(determinacy[0] >= ROTATION_DETERMINED),
        translation_determined=bool(determinacy[1] >= TRANSLATION_DETERMINED),
        determinacy=float(min(determinacy)),
    )


def _affine_if_sheared(pairs, best: dict, outcomes: list, reflected: bool, max_iter: int,
                       curves: _Curves) -> dict:
    """``best`` or another good answer refined on as an affine map, where that leaves at most
    ``AFFINE_GAIN`` of the best one's residual.

    The answers refined on are the best one and the ``_AFFINE_STARTS`` best-scoring
    others that turn within ``_DISTINCT_DEG`` of it: under a shear the
    similarity's best may have settled where the affine map cannot follow
    (pairs slid along the outline). An affine answer turning further from the
    best is not taken (a symmetric outline's twin is not a shear). ``curves`` are
    ``_Curves.of(pairs, reflected)``.
    """
    near = [o for o in outcomes
            if o is not best and _turn_gap_deg(o["rotation"], best["rotation"]) <= _DISTINCT_DEG]
    others = sorted(near, key=lambda o: o["robust"])
    chosen = best
    for outcome in [best, *others[:_AFFINE_STARTS]]:
        u, linear, shift, _ = outcome["state"]
        # the reweighted phase from the start: the pairs are already about in place
        start = {**outcome, "state": (u, linear, shift, _PLAIN_ITERATIONS)}
        affine = _finished(pairs, start, reflected, "affine", _PLAIN_ITERATIONS + max_iter, curves)
        if (_turn_gap_deg(affine["rotation"], best["rotation"]) <= _DISTINCT_DEG
                and affine["residual"] <= AFFINE_GAIN * best["residual"]
                and (chosen is best or affine["residual"] < chosen["residual"])):
            chosen = affine
    return chosen


def _turn_gap_deg(a: float, b: float) -> float:
    """Absolute difference of two turns in degrees, in [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _reversed(corr: Correspondence) -> Correspondence:
    """The correspondence of the moving section onto the fixed one, turned round.

    Matched points there may repeat (two samples sent to one point); as fixed
    landmarks they must not, so the first pair of each is kept. Only a match
    that passed is turned round, so there are pairs.
    """
    extent = max(float(np.ptp(corr.moving, axis=0).max()), 1e-300)
    repeated = cKDTree(corr.moving).query_pairs(DUPLICATE_TOLERANCE * extent)
    keep = np.setdiff1d(np.arange(len(corr.moving)), sorted({j for _, j in repeated}))
    inverse = np.linalg.inv(corr.linear)
    # unnamed structures are labelled by their index in the fixed section
    names = tuple(
        f"#{j}" if name == f"#{i}" else name
        for name, (i, j) in zip(corr.names, corr.pairs, strict=True)
    )
    angle = np.arctan2(inverse[1, 0] - inverse[0, 1], inverse[0, 0] + inverse[1, 1])
    return replace(
        corr,
        fixed=corr.moving[keep],
        moving=corr.fixed[keep],
        structure=corr.structure[keep],
        inlier=corr.inlier[keep],
        names=names,
        pairs=tuple((j, i) for i, j in corr.pairs),
        unmatched_fixed=corr.unmatched_moving,
        unmatched_moving=corr.unmatched_fixed,
        scale=1.0 / corr.scale,
        rotation_deg=float(np.degrees(angle)),
        translation=-inverse @ corr.translation,
        linear=inverse,
        initial_rotation_deg=-corr.initial_rotation_deg,
    )


def _ranked(outcomes: list[dict], pairs, reflected) -> tuple[dict, float]:
    """The best refined answer and its ambiguity (its score over the best one > 10 degrees away)."""
    best = min(outcomes, key=lambda o: o["robust"])
    _rescore(outcomes, best, pairs, reflected)
    best = min(outcomes, key=lambda o: o["robust"])
    others = [
        o["robust"]
        for o in outcomes
        if _angle_gap(np.radians(o["rotation"]), np.radians(best["rotation"])) > _DISTINCT_DEG
    ]
    return best, (best["robust"] / min(others) if others and min(others) > 0 else 0.0)


def _placement(outcome: dict) -> tuple[complex, complex, complex]:
    """A refined answer's map as ``z -> alpha z + beta conj(z) + t``: ``(alpha, t, beta)``."""
    lin, shift = outcome["linear"], outcome["shift"]
    alpha = 0.5 * complex(lin[0, 0] + lin[1, 1], lin[1, 0] - lin[0, 1])
    beta = 0.5 * complex(lin[0, 0] - lin[1, 1], lin[1, 0] + lin[0, 1])
    return alpha, complex(shift[0], shift[1]), beta


def _icp_starts(hypotheses) -> list:
    """Starts for the refinement from the rigid search: its best distinct placements and the prior's."""
    found = [
        (float(c), complex(a), complex(t), None)
        for c, a, t in zip(hypotheses.cost, hypotheses.alpha, hypotheses.shift, strict=True)
    ]
    starts = _distinct(found, _ICP_STARTS)
    prior = found[int(np.argmin(np.abs(hypotheses.start_deg)))]
    if all(_angle_gap(np.angle(prior[1]), np.angle(k[1])) > _DISTINCT_DEG for k in starts):
        starts.append(prior)
    return starts


def _away(rotations, rotation: float) -> np.ndarray:
    """Which of ``rotations`` (degrees) are more than 10 degrees from ``rotation``."""
    gap = np.abs((np.asarray(rotations, dtype=float) - rotation + 180.0) % 360.0 - 180.0)
    return gap > _DISTINCT_DEG


def _within(rotations, limit: float | None) -> np.ndarray:
    rotations = np.asarray(rotations, dtype=float)
    return np.ones(rotations.shape, dtype=bool) if limit is None else np.abs(rotations) <= limit


def _chosen(outcomes, samples, hypotheses, pairs, reflected, limit) -> tuple[dict, float]:
    """The refined answer of least trimmed cost (both directions), and its ambiguity.

    Refinements that reach that answer (within 10 degrees) are ranked by the
    refinement's own score, which measures the pairs themselves.

    Ambiguity: the best cost over the best cost of an answer or rigid
    placement more than 10 degrees away (both raised by the cost the
    sampling resolves). Without the rigid search (hand landmarks, a mirror
    image) the refinement's own score ranks (:func:`_ranked`).
    """
    allowed = _allowed(outcomes, limit)
    if samples is None:
        return _ranked(allowed, pairs, reflected)
    placements = np.array([_placement(o) for o in allowed])
    costs = trimmed_cost(samples, placements[:, 0], placements[:, 1], placements[:, 2])
    for o, c in zip(allowed, costs, strict=True):
        o["cost"] = float(c)
    best = min(allowed, key=lambda o: o["cost"])
    _rescore(outcomes, best, pairs, reflected)  # the refinement's score on one scale
    # the cost tells answers apart; among the refinements of that one answer, the
    # refinement's own score (on the pairs, not sampled) ranks more finely
    same = [o for o in allowed if not _away([o["rotation"]], best["rotation"])[0]]
    best = min(same, key=lambda o: o["robust"])
    others = _other_costs(allowed, hypotheses, best, limit)
    if not others.size:
        return best, 0.0
    floor = samples.resolution
    return best, float(min(1.0, (best["cost"] + floor) / (others.min() + floor)))


def _other_costs(allowed, hypotheses, best, limit) -> np.ndarray:
    """Costs of the answers and rigid placements within the limit, more than 10 degrees from ``best``."""
    mine = np.array([o["cost"] for o in allowed if _away([o["rotation"]], best["rotation"])[0]])
    keep = _away(hypotheses.rotation_deg, best["rotation"]) & _within(hypotheses.rotation_deg, limit)
    return np.concatenate([mine, hypotheses.cost[keep]])


def _determinacy(samples, hypotheses, outcomes, best, limit) -> tuple[float, float]:
    """How well the outlines fix the rotation and the translation of ``best`` (:mod:`sectiontps.icp`)."""
    alpha, shift, beta = _placement(best)
    others = _other_costs(_allowed(outcomes, limit), hypotheses, best, limit)
    return (
        rotation_determinacy(samples, alpha, shift, best["cost"], others, beta),
        translation_determinacy(samples, alpha, shift, best["cost"], beta),
    )


def _least_turning(allowed, best, samples) -> dict:
    """Of the answers that fit about as well as ``best`` (the rotation undetermined), the least turning."""
    floor = samples.resolution
    alike = [
        o
        for o in allowed
        if "cost" in o and 1.0 - (best["cost"] + floor) / (o["cost"] + floor) < ROTATION_DETERMINED
    ]
    return min(alike, key=lambda o: abs(o["rotation"]))


def _turn_deg(alpha):
    """How far a similarity ``alpha`` (complex, or an array of them) turns, in degrees."""
    return np.abs(np.degrees(np.angle(alpha)))


def _turning(results, limit: float | None) -> list:
    """The global matches that turn at most ``limit`` degrees, with a margin of 10 for the refinement."""
    if limit is None:
        return list(results)
    return [r for r in results if _turn_deg(r[1]) <= limit + _DISTINCT_DEG]


def _allowed(outcomes: list[dict], limit: float | None) -> list[dict]:
    """The refined answers that turn at most ``limit`` degrees (all of them if none does)."""
    if limit is None:
        return outcomes
    return [o for o in outcomes if abs(o["rotation"]) <= limit] or outcomes


def check_max_rotation(value) -> float | None:
    """``max_rotation`` as a float in (0, 180], or None (any turn); a clear error otherwise."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        msg = f"max_rotation must be a number of degrees in (0, 180] or None, got {value!r}"
        raise ArgumentTypeError(msg)
    if not np.isfinite(value) or not 0 < value <= 180:
        msg = f"max_rotation must be in (0, 180] degrees (or None: any turn), got {value!r}"
        raise ValueError(msg)
    return float(value)


def check_match_options(options: Mapping | None) -> dict:
    """Keyword arguments of :func:`match_sections` given as a mapping, checked where they enter.

    Unknown names are an :class:`~sectiontps.validation.ArgumentTypeError`
    (a ``TypeError`` and a ``ValueError``) naming them; bad values a
    ``ValueError`` naming the option and the value.
    ``landmarks`` is not among them: a stack's come with its sections.

    >>> check_match_options({"count": 64, "max_rotation": 45})
    {'count': 64, 'max_rotation': 45.0}
    >>> check_match_options({"max_rotaton": 45})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    sectiontps.validation.ArgumentTypeError: unknown match option(s) ['max_rotaton']; known: count, ...
    """
    known = ("count", "max_ambiguity", "max_iter", "max_residual", "max_rotation", "model", "refine")
    if options is not None and not isinstance(options, Mapping):
        msg = f"match_options must be a mapping of option names to values, got {type(options).__name__}"
        raise ArgumentTypeError(msg)
    options = dict(options or {})
    unknown = sorted(set(options) - set(known), key=repr)
    if unknown:
        msg = f"unknown match option(s) {unknown}; known: {', '.join(known)}"
        raise ArgumentTypeError(msg)
    out = {}
    for name, value in options.items():
        if name == "max_rotation":
            value = check_max_rotation(value)
        elif name == "model":
            if not isinstance(value, str) or value not in MODELS:
                msg = f"model must be one of {', '.join(map(repr, MODELS))}, got {value!r}"
                raise ValueError(msg)
        elif name == "refine":
            value = check_flag(value, "refine")
        else:
            value = _checked_number(name, value)
        out[name] = value
    return out


def _checked_number(name: str, value) -> int | float:
    """``count`` and ``max_iter`` as integers (at least 8 and 1), the thresholds as positive floats."""
    lowest = {"count": 8, "max_iter": 1}.get(name)
    kind = "a positive number" if lowest is None else f"an integer >= {lowest}"
    number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not number or not np.isfinite(value):
        ok = False
    elif lowest is None:
        ok = value > 0
    else:
        ok = int(value) == value and value >= lowest
    if not ok:
        msg = f"{name} must be {kind}, got {value!r}"
        raise ValueError(msg)
    if name == "count" and value > MAX_COUNT:
        msg = (f"count {int(value):,} is beyond the sample budget of {MAX_COUNT:,} samples (its "
               f"resampling grows as count^2: about {8 * 3 * float(value) ** 2 / 2**30:.3g} GiB); "
               f"use a count of at most {MAX_COUNT:,}")
        raise ValueError(msg)
    return float(value) if lowest is None else int(value)


def _distinct(results, limit: int) -> list:
    """The best global matches whose rotations are pairwise more than 10 degrees apart."""
    kept = []
    for r in sorted(results, key=lambda r: r[0]):
        if all(_angle_gap(np.angle(r[1]), np.angle(k[1])) > _DISTINCT_DEG for k in kept):
            kept.append(r)
        if len(kept) == limit:
            break
    return kept


def _angle_gap(a: float, b: float) -> float:
    """Absolute difference of two angles in radians, in degrees, in [0, 180]."""
    return float(abs(np.degrees((a - b + np.pi) % (2 * np.pi) - np.pi)))


def _no_match(unmatched_f, unmatched_m) -> Correspondence:
    empty = np.zeros((0, 2))
    return Correspondence(
        fixed=empty,
        moving=empty.copy(),
        structure=np.zeros(0, dtype=int),
        names=(),
        pairs=(),
        unmatched_fixed=unmatched_f,
        unmatched_moving=unmatched_m,
        scale=1.0,
        rotation_deg=0.0,
        translation=np.zeros(2),
        linear=np.eye(2),
        inlier=np.zeros(0, dtype=bool),
        residual=1.0,
        initial_rotation_deg=0.0,
        proper_residual=1.0,
        reflected_residual=1.0,
        mirrored=False,
        ambiguity=1.0,
        iterations=0,
        converged=False,
        failed=True,
        reasons=(
            f"no structure of the moving section ({', '.join(unmatched_m) or 'none'}) matches "
            f"one of the fixed section ({', '.join(unmatched_f) or 'none'})",
        ),
        rotation_determined=False,
        translation_determined=False,
        determinacy=0.0,
        failures=("no-match",),
    )


def match_contours(
    fixed,
    moving,
    *,
    count: int = 128,
    landmarks=None,
    refine: bool = True,
    max_iter: int = 30,
    max_residual: float = DEFAULT_MAX_RESIDUAL,
    max_ambiguity: float = DEFAULT_MAX_AMBIGUITY,
    model: str = "similarity",
    max_rotation: float | None = None,
) -> Correspondence:
    """Automatic landmark pairs between two closed contours of one structure.

    :func:`match_sections` for a single contour per section; ``landmarks``
    is then a ``(p, 2)`` integer array of (fixed vertex, moving vertex)
    index pairs.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    >>> fixed = np.column_stack([20 * np.cos(t) + 3 * np.cos(2 * t), 12 * np.sin(t)])
    >>> moving = np.roll(fixed @ [[0, 1], [-1, 0]], 17, axis=0) + [40, 5]
    >>> m = match_contours(fixed, moving)
    >>> round(m.rotation_deg, 2), bool(m.failed), m.fixed.shape
    (90.0, False, (128, 2))
    """
    fixed = as_contour(fixed, name="fixed")
    moving = as_contour(moving, name="moving")
    marks = None if landmarks is None else {"#0": landmarks}
    return match_sections(
        fixed,
        moving,
        count=count,
        landmarks=marks,
        refine=refine,
        max_iter=max_iter,
        max_residual=max_residual,
        max_ambiguity=max_ambiguity,
        model=model,
        max_rotation=max_rotation,
    )
