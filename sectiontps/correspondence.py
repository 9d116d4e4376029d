"""Landmark correspondences between the closed contours of neighbouring sections.

Real stacks come without hand-placed landmarks. :func:`match_sections`
finds landmark pairs between whole sections: every structure matched
jointly (by name, or by position), refined as the paper proposes
(register, re-match by proximity along the outline, repeat), a reflection
tested, and the result scored so that a failure is flagged
(:attr:`Correspondence.failed`) rather than passed on.
:func:`match_contours` is the one-structure case.

The steps, one module each:

- :mod:`sectiontps.pairing`: which structure is which (names, then positions);
- :mod:`sectiontps.cyclic`: the FFT match of two resampled outlines over every
  cyclic offset and direction (:func:`cyclic_similarity_match`);
- :mod:`sectiontps.proposals`: the joint cyclic match of all structures, which
  proposes where the refinement starts;
- :mod:`sectiontps.icp`: the rigid search (multi-start trimmed ICP), which
  proposes starts that do not rely on arc length, and the determinacies;
- :mod:`sectiontps.refinement`: the paper's refinement of each start;
- :mod:`sectiontps.choice`: which refined answer is returned, its ambiguity,
  and the affine alternative for a sheared section.

This module holds the result (:class:`Correspondence`), the options and
their checks, the search of one direction (:func:`_search`), the failure
rule (:func:`_failures`) and the second try the other way round.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from sectiontps.choice import (
    AFFINE_GAIN,
    ROTATION_DETERMINED,
    _affine_if_sheared,
    _allowed,
    _chosen,
    _determinacy,
    _icp_starts,
    _least_turning,
    _placement,
)
from sectiontps.contours import arc_length, as_contour
from sectiontps.cyclic import CyclicMatch, cyclic_correlations, cyclic_similarity_match
from sectiontps.icp import PROBE_SHIFT, PROBE_TURN_DEG, rigid_search, sample_sections, trimmed_cost
from sectiontps.landmarks import DUPLICATE_TOLERANCE
from sectiontps.pairing import _label, _pair_structures, _structures
from sectiontps.proposals import (
    _DENSE,
    _DISTINCT_DEG,
    _angle_gap,
    _distinct,
    _global_match,
    _prepare,
    _turn_deg,
    _turning,
)
from sectiontps.refinement import _MIN_SAMPLES, Answer, _Curves, _finished, _piece_starts, _refined, _rescore
from sectiontps.rigid import nearest_rotation_deg
from sectiontps.units import correspondence_in_units, working_unit
from sectiontps.validation import ArgumentTypeError, check_flag

__all__ = [
    "AFFINE_GAIN",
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
#: Refinements started from the best global matches at distinct rotations.
_STARTS = 8
#: A section is a mirror image when its best reflection's global residual is under this
#: share of its best rotation's ...
MIRROR_SHARE = 0.6
#: ... and under it by this much: a shape symmetric about some axis fits its reflection
#: about as well as its rotation, so only a clear gain counts (a frog's body outline
#: flipped over fits the reflection at a fraction of the rotation's residual).
MIRROR_MARGIN = 0.03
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

    See Also
    --------
    match_sections, match_contours : What return it.

    Examples
    --------
    An outline turned by 0.5 radians (28.65 degrees) and shifted: the pairs
    are those of an exact similarity, and nothing is flagged:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    >>> organ = np.column_stack([20 * np.cos(t) + 3 * np.cos(2 * t), 12 * np.sin(t)])
    >>> c, s = np.cos(0.5), np.sin(0.5)
    >>> m = match_sections({"organ": organ}, {"organ": organ @ [[c, s], [-s, c]] + [4, -2]})
    >>> m.names, m.pairs, m.fixed.shape, m.moving.shape
    (('organ',), ((0, 0),), (128, 2), (128, 2))
    >>> round(m.rotation_deg, 3), round(m.scale, 6), m.translation.round(6) + 0.0
    (28.648, 1.0, array([ 4., -2.]))
    >>> bool(np.allclose(m.moving, m.fixed @ m.linear.T + m.translation))
    True
    >>> m.failed, m.reasons, m.rotation_determined, m.translation_determined
    (False, (), True, True)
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
        The most refinement iterations of the answer chosen (at least 1);
        every start is first refined for at most 8 of them.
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


@dataclass
class _Search:
    """What the search of one direction found: the chosen answer and what it is judged by."""

    best: Answer  # the refined answer returned
    ambiguity: float
    outcomes: list  # every refined answer
    mirrored: bool
    limit: float | None  # the prior on the turn in force (None for a mirror image)
    proper: float  # best global residual as a rotation ...
    reflected: float  # ... and as a reflection
    determinacy: tuple[float, float]  # of the rotation and of the translation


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
    contours = ([fs[i][1] for i, _ in pairing], [ms[j][1] for _, j in pairing])
    found = _search(pairs, contours, refine=refine, max_iter=max_iter, model=model,
                    max_rotation=max_rotation, clean_below=(max_residual, max_ambiguity))
    codes, reasons = _failures(found, pairs, max_residual=max_residual, max_ambiguity=max_ambiguity)
    best = found.best
    f, m, linear = np.concatenate([p.a for p in pairs]), best.moving, best.linear
    return Correspondence(
        fixed=np.column_stack([f.real, f.imag]),
        moving=np.column_stack([m.real, m.imag]),
        structure=np.repeat(np.arange(len(pairs)), [len(p.a) for p in pairs]),
        names=names,
        pairs=tuple(pairing),
        unmatched_fixed=unmatched_f,
        unmatched_moving=unmatched_m,
        scale=float(np.sqrt(abs(np.linalg.det(linear)))),
        rotation_deg=best.rotation,
        translation=best.shift,
        linear=linear,
        inlier=best.weights > 0,
        residual=best.residual,
        initial_rotation_deg=best.start,
        proper_residual=found.proper,
        reflected_residual=found.reflected,
        mirrored=found.mirrored,
        ambiguity=float(found.ambiguity),
        iterations=best.iterations,
        converged=best.converged,
        failed=bool(reasons),
        reasons=tuple(reasons),
        failures=tuple(codes),
        rotation_determined=bool(found.determinacy[0] >= ROTATION_DETERMINED),
        translation_determined=bool(found.determinacy[1] >= TRANSLATION_DETERMINED),
        determinacy=float(min(found.determinacy)),
    )


def _search(pairs, contours, *, refine, max_iter, model, max_rotation, clean_below) -> _Search:
    """Propose placements (global match, rigid search, half outlines), refine them, choose one.

    ``contours`` are the paired structures' ``(fixed, moving)`` contours
    for the rigid search; ``clean_below`` the ``(max_residual,
    max_ambiguity)`` that a clean answer keeps well within (then the half
    outlines are not tried).
    """
    proper = _global_match(pairs, reflected=False)
    reflected = _global_match(pairs, reflected=True)
    best_p, best_r = min(proper, key=lambda r: r[0]), min(reflected, key=lambda r: r[0])
    # A reflection must fit clearly better, or a merely symmetric shape would count.
    mirrored = best_r[0] < MIRROR_SHARE * best_p[0] and best_p[0] - best_r[0] > MIRROR_MARGIN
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
    samples = hypotheses = None
    if not mirrored and all(p.cyclic for p in pairs):
        samples = sample_sections(*contours)
        hypotheses = rigid_search(samples, max_rotation=limit)
        starts = starts + (_icp_starts(hypotheses) if refine else [])
    curves = _Curves.of(pairs, mirrored)  # the moving contours' search structure, built once
    outcomes = _refined(pairs, starts, mirrored, model, refine, max_iter, curves)
    best, ambiguity = _chosen(outcomes, samples, hypotheses, pairs, mirrored, limit)
    # under a limit, a low ambiguity may only mean that the twins are beyond it
    max_residual, max_ambiguity = clean_below
    clean = (
        limit is None
        and best.residual <= _CLEAN * max_residual
        and ambiguity <= _CLEAN * max_ambiguity
    )
    pieces = (
        _distinct(_turning(_piece_starts(pairs, mirrored), limit), _PIECE_STARTS)
        if refine and not clean and all(p.cyclic for p in pairs)
        else []
    )
    if pieces:
        outcomes += _refined(pairs, pieces, mirrored, model, refine, max_iter, curves)
        best, ambiguity = _chosen(outcomes, samples, hypotheses, pairs, mirrored, limit)
    determinacy = (1.0, 1.0)
    if samples is not None:
        determinacy = _determinacy(samples, hypotheses, outcomes, best, limit)
        if determinacy[0] < ROTATION_DETERMINED:
            best = _least_turning(_allowed(outcomes, limit), best, samples)
        if refine and not best.converged:
            best = _finished(pairs, best, mirrored, model, max_iter, curves)
            best.cost = float(trimmed_cost(samples, *_placement(best))[0])
    if refine and model == "similarity" and len(pairs) >= AFFINE_MIN_STRUCTURES:
        similar = best
        best = _affine_if_sheared(pairs, best, _allowed(outcomes, limit), mirrored, max_iter, curves)
        if best is not similar and samples is not None:
            # a sheared section: the similarity's residual (a round outline sheared into
            # an oval) hides what the other structures say about the turn; the affine
            # answer's margin does not
            best.cost = float(trimmed_cost(samples, *_placement(best))[0])
            determinacy = _determinacy(samples, hypotheses, outcomes, best, limit)
    return _Search(best=best, ambiguity=ambiguity, outcomes=outcomes, mirrored=bool(mirrored), limit=limit,
                   proper=float(best_p[0]), reflected=float(best_r[0]), determinacy=determinacy)


def _failures(found: _Search, pairs, *, max_residual, max_ambiguity) -> tuple[list[str], list[str]]:
    """The codes (:data:`FAILURES`) and the reasons of a search's answer failing, in that order."""
    best, limit, determinacy = found.best, found.limit, found.determinacy
    rotation = best.rotation
    beyond = []
    if limit is not None:
        beyond = [o for o in found.outcomes if abs(o.rotation) > limit]
        _rescore(beyond, best, pairs, found.mirrored)  # on the best one's scale, as the others are
        beyond = [
            o
            for o in beyond
            if o.robust < _CONTRADICTED * best.robust
            and best.robust - o.robust > _CONTRADICTED_BY
        ]
    reasons, codes = [], []
    if found.mirrored:
        codes.append("mirrored")
        reasons.append(
            f"the moving section is a mirror image (reflected residual {found.reflected:.3f} "
            f"against {found.proper:.3f} for the best rotation): flip it over"
        )
    if best.residual > max_residual:
        codes.append("residual")
        reasons.append(f"residual {best.residual:.3f} is above max_residual {max_residual:g}")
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
    if found.ambiguity > max_ambiguity:
        codes.append("ambiguous")
        reasons.append(
            f"ambiguous rotation: an answer more than {_DISTINCT_DEG:g} degrees away fits almost "
            f"as well (ambiguity {found.ambiguity:.3f} > {max_ambiguity:g})"
        )
    if limit is not None and abs(rotation) > limit:
        codes.append("outside-limit")
        reasons.append(
            f"no answer turns by at most max_rotation {limit:g} degrees: the best turns by "
            f"{rotation:.1f}"
        )
    elif beyond:
        other = min(beyond, key=lambda o: o.robust)
        codes.append("beyond-limit")
        reasons.append(
            f"an answer turning by {other.rotation:.1f} degrees, beyond max_rotation "
            f"{limit:g}, fits clearly better (score {other.robust:.3f} against "
            f"{best.robust:.3f}): is the limit right?"
        )
    return codes, reasons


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
        rotation_deg=nearest_rotation_deg(inverse),
        translation=-inverse @ corr.translation,
        linear=inverse,
        initial_rotation_deg=-corr.initial_rotation_deg,
    )


def check_max_rotation(value) -> float | None:
    """``max_rotation`` as a float in (0, 180], or None (any turn); a clear error otherwise.

    Parameters
    ----------
    value : float or None
        The largest turn, in degrees, of a section against its neighbour
        (:func:`match_sections`' ``max_rotation``): a real number (not a
        bool) in (0, 180]; None for any turn.

    Returns
    -------
    float or None
        ``value`` as a float, or None.

    Raises
    ------
    sectiontps.validation.ArgumentTypeError
        ``value`` is not a number (a bool, a string).
    ValueError
        It is not finite or not in (0, 180].

    Examples
    --------
    >>> check_max_rotation(45), check_max_rotation(None)
    (45.0, None)
    >>> check_max_rotation(270)
    Traceback (most recent call last):
    ...
    ValueError: max_rotation must be in (0, 180] degrees (or None: any turn), got 270
    """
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

    Parameters
    ----------
    options : mapping or None
        Option names to values, any of ``count``, ``max_ambiguity``,
        ``max_iter``, ``max_residual``, ``max_rotation``, ``model`` and
        ``refine`` (see :func:`match_sections` for each); None for none.

    Returns
    -------
    dict
        The options given, each checked and converted: ``count`` (in [8,
        4096], ``MAX_COUNT``) and ``max_iter`` (at least 1) as int, the
        thresholds (positive) and ``max_rotation`` as float (or None),
        ``model`` one of ``MODELS``, ``refine`` a bool. Options not given
        are not filled in (empty for None).

    Raises
    ------
    sectiontps.validation.ArgumentTypeError
        ``options`` is not a mapping, or names an unknown option.
    ValueError
        A value out of its range or of the wrong kind.

    Examples
    --------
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

    Parameters
    ----------
    fixed, moving : (m, 2) array_like
        The two closed contours (the structure's name in the result is
        ``"#0"``); an ``(m, 3)`` contour with constant z is accepted. Checked
        by :func:`sectiontps.contours.as_contour`: at least 3 finite vertices.
    count : int, default: 128
        Samples on the fixed contour, in [8, 4096] (see :func:`match_sections`).
    landmarks : (p, 2) array_like of int, optional
        Hand landmarks: rows of (fixed vertex index, moving vertex index),
        kept exactly (see :func:`match_sections`' ``landmarks``).
    refine : bool, default: True
        Refine the global match by re-matching along the outline (see
        :func:`match_sections`).
    max_iter : int, default: 30
        The most refinement iterations (see :func:`match_sections`).
    max_residual : float, default: 0.2
        Flag the pairs as failed above this relative residual (see
        :func:`match_sections`).
    max_ambiguity : float, default: 0.75
        Flag the pairs as failed when a turn more than 10 degrees away fits
        almost as well (see :func:`match_sections`).
    model : {"similarity", "affine"}, default: "similarity"
        The map fitted while refining (see :func:`match_sections`; with one
        structure no affine alternative is tried).
    max_rotation : float, optional
        The largest turn, in degrees in (0, 180], of ``moving`` against
        ``fixed``; default any turn (see :func:`match_sections`).

    Returns
    -------
    Correspondence
        The pairs (``fixed[i]`` onto ``moving[i]``) and their quality, as
        :func:`match_sections` returns them.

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
