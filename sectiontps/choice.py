"""Which refined answer a match returns, how sure it is, and whether a shear fits better.

The refined answers (:mod:`sectiontps.refinement`) and the rigid search's
placements (:mod:`sectiontps.icp`) compete on one cost, the trimmed
distance between the outlines both ways round (:func:`_chosen`); the
ambiguity and the determinacies measure the margin to anything turned or
shifted away (:func:`_determinacy`); where the turn is not determined the
least-turning answer that fits as well is kept (:func:`_least_turning`);
and a section of several structures is tried as an affine map
(:func:`_affine_if_sheared`). Private to
:func:`sectiontps.correspondence.match_sections`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sectiontps.icp import rotation_determinacy, translation_determinacy, trimmed_cost
from sectiontps.proposals import _DISTINCT_DEG, _angle_gap, _distinct
from sectiontps.refinement import _PLAIN_ITERATIONS, Answer, Start, _Curves, _finished, _rescore

__all__ = ["AFFINE_GAIN", "ROTATION_DETERMINED"]


#: :attr:`Correspondence.rotation_determined` when the rotation determinacy is at least
#: this (the best placement's trimmed cost at most 0.85 of anything turned 10 degrees or
#: more away); chosen from the ROC of ``bench/pairs.py`` (see :data:`DEFAULT_MAX_AMBIGUITY`;
#: at 0.3 it flags 13 % of the right matches and catches one wrong match more in 600).
ROTATION_DETERMINED = 0.15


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


#: Refinements started from the best placements of the rigid search at distinct rotations
#: (and from the one that started at no turn, the prior's).
_ICP_STARTS = 3


def _affine_if_sheared(pairs, best: Answer, outcomes: list[Answer], reflected: bool, max_iter: int,
                       curves: _Curves) -> Answer:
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
            if o is not best and _turn_gap_deg(o.rotation, best.rotation) <= _DISTINCT_DEG]
    others = sorted(near, key=lambda o: o.robust)
    chosen = best
    for outcome in [best, *others[:_AFFINE_STARTS]]:
        # the reweighted phase from the start: the pairs are already about in place
        start = replace(outcome, state=outcome.state._replace(done=_PLAIN_ITERATIONS))
        affine = _finished(pairs, start, reflected, "affine", _PLAIN_ITERATIONS + max_iter, curves)
        if (_turn_gap_deg(affine.rotation, best.rotation) <= _DISTINCT_DEG
                and affine.residual <= AFFINE_GAIN * best.residual
                and (chosen is best or affine.residual < chosen.residual)):
            chosen = affine
    return chosen


def _turn_gap_deg(a: float, b: float) -> float:
    """Absolute difference of two turns in degrees, in [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _ranked(outcomes: list[Answer], pairs, reflected) -> tuple[Answer, float]:
    """The best refined answer and its ambiguity (its score over the best one > 10 degrees away)."""
    best = min(outcomes, key=lambda o: o.robust)
    _rescore(outcomes, best, pairs, reflected)
    best = min(outcomes, key=lambda o: o.robust)
    others = [
        o.robust
        for o in outcomes
        if _angle_gap(np.radians(o.rotation), np.radians(best.rotation)) > _DISTINCT_DEG
    ]
    return best, (best.robust / min(others) if others and min(others) > 0 else 0.0)


def _placement(outcome: Answer) -> tuple[complex, complex, complex]:
    """A refined answer's map as ``z -> alpha z + beta conj(z) + t``: ``(alpha, t, beta)``."""
    lin, shift = outcome.linear, outcome.shift
    alpha = 0.5 * complex(lin[0, 0] + lin[1, 1], lin[1, 0] - lin[0, 1])
    beta = 0.5 * complex(lin[0, 0] - lin[1, 1], lin[1, 0] + lin[0, 1])
    return alpha, complex(shift[0], shift[1]), beta


def _icp_starts(hypotheses) -> list:
    """Starts for the refinement from the rigid search: its best distinct placements and the prior's."""
    found = [
        Start(float(c), complex(a), complex(t), None)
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


def _chosen(outcomes, samples, hypotheses, pairs, reflected, limit) -> tuple[Answer, float]:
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
        o.cost = float(c)
    best = min(allowed, key=lambda o: o.cost)
    _rescore(outcomes, best, pairs, reflected)  # the refinement's score on one scale
    # the cost tells answers apart; among the refinements of that one answer, the
    # refinement's own score (on the pairs, not sampled) ranks more finely
    same = [o for o in allowed if not _away([o.rotation], best.rotation)[0]]
    best = min(same, key=lambda o: o.robust)
    others = _other_costs(allowed, hypotheses, best, limit)
    if not others.size:
        return best, 0.0
    floor = samples.resolution
    return best, float(min(1.0, (best.cost + floor) / (others.min() + floor)))


def _other_costs(allowed, hypotheses, best, limit) -> np.ndarray:
    """Costs of the answers and rigid placements within the limit, more than 10 degrees from ``best``."""
    mine = np.array([o.cost for o in allowed if _away([o.rotation], best.rotation)[0]])
    keep = _away(hypotheses.rotation_deg, best.rotation) & _within(hypotheses.rotation_deg, limit)
    return np.concatenate([mine, hypotheses.cost[keep]])


def _determinacy(samples, hypotheses, outcomes, best, limit) -> tuple[float, float]:
    """How well the outlines fix the rotation and the translation of ``best`` (:mod:`sectiontps.icp`)."""
    alpha, shift, beta = _placement(best)
    others = _other_costs(_allowed(outcomes, limit), hypotheses, best, limit)
    return (
        rotation_determinacy(samples, alpha, shift, best.cost, others, beta),
        translation_determinacy(samples, alpha, shift, best.cost, beta),
    )


def _least_turning(allowed, best, samples) -> Answer:
    """Of the answers that fit about as well as ``best`` (the rotation undetermined), the least turning."""
    floor = samples.resolution
    alike = [
        o
        for o in allowed
        if o.cost is not None and 1.0 - (best.cost + floor) / (o.cost + floor) < ROTATION_DETERMINED
    ]
    return min(alike, key=lambda o: abs(o.rotation))


def _allowed(outcomes: list[Answer], limit: float | None) -> list[Answer]:
    """The refined answers that turn at most ``limit`` degrees (all of them if none does)."""
    if limit is None:
        return outcomes
    return [o for o in outcomes if abs(o.rotation) <= limit] or outcomes
