"""Where the refinement starts: the joint cyclic match of every structure of two sections.

:func:`_prepare` samples a pair of outlines (the fixed one by arc length,
the moving one densely, every cyclic ordering of it, or piecewise between
hand landmarks); :func:`_global_match` lets each structure's residual curve
propose similarities and scores each proposal on all the structures jointly
(:func:`_refit`); :func:`_distinct` keeps the best proposals at distinct
rotations, :func:`_turning` those within a prior on the turn. The answers
are :class:`sectiontps.refinement.Start`: a score, the map ``z -> alpha z + shift``
in complex coordinates and each structure's ordering. Private to
:func:`sectiontps.correspondence.match_sections`.
"""

from __future__ import annotations

import numpy as np

from sectiontps.contours import arc_length, resample
from sectiontps.cyclic import cyclic_correlations
from sectiontps.refinement import Start, _along, _Pair

__all__: list[str] = []


#: The moving contour is resampled this many times more densely than the
#: fixed one, so re-matching by proximity can slide correspondences along it.
_DENSE = 4


#: Relative residual above which a structure counts as not fitting (robust scores).
_CAP = 0.3


#: Hypotheses taken from each structure's residual curve (its lowest local minima).
_HYPOTHESES = 8


#: Rotations this far apart are different answers (the issue's failure threshold).
_DISTINCT_DEG = 10.0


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


def _refit(pairs: list[_Pair], choices: list, reflected: bool, alpha, t) -> list[Start]:
    """Robust joint similarity of each proposal's orderings, as starts of the refinement.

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
        Start(float(score[i]), alpha[i], t[i], [int(c[i]) for c in choices]) for i in range(len(alpha))
    ]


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


def _turn_deg(alpha):
    """How far a similarity ``alpha`` (complex, or an array of them) turns, in degrees."""
    return np.abs(np.degrees(np.angle(alpha)))


def _turning(results, limit: float | None) -> list:
    """The global matches that turn at most ``limit`` degrees, with a margin of 10 for the refinement."""
    if limit is None:
        return list(results)
    return [r for r in results if _turn_deg(r[1]) <= limit + _DISTINCT_DEG]
