"""The paper's refinement of contour correspondences, and the scores that rank its answers.

Register, re-match by proximity along the outlines, repeat until stable
(Castanho & Tozzi 1997): :func:`_refined` runs it from each start the global
match of :mod:`sectiontps.correspondence` proposes (and from half-outline
matches, :func:`_piece_starts`), :func:`_score` and :func:`_rescore` rank the
answers. Everything here is private to :func:`sectiontps.correspondence.match_sections`;
points are complex numbers, ``x + iy``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from sectiontps.rigid import MAD_TO_SIGMA, nearest_rotation_deg, tukey_weights

#: Fewest samples on any structure (small outlines still match their shape).
_MIN_SAMPLES = 16
#: Unweighted refinement iterations before outliers are down-weighted.
_PLAIN_ITERATIONS = 3
#: Iterations each start is refined before the best one is refined to the end.
_SCOUT_ITERATIONS = 8
#: Share of the pairs (the closest) that the residual is computed over.
_TRIM = 0.8
#: Scale of the truncated quadratic that ranks refined answers, relative to
#: each structure's RMS radius.
_ROBUST_SCALE = 0.1
#: Windows of half an outline, this many per outline, start refinements
#: that do not rely on arc length (:func:`_piece_starts`).
_PIECES = 4
#: A window's match must keep the scale within this factor (and its inverse).
_MIN_PIECE_SCALE = 0.5
#: Nearest dense moving points searched for one facing the right way.
_NEIGHBOURS = 8
#: Cosine of the largest angle between a predicted and a matched normal.
_FACING = 0.34
#: A refinement has converged when no match moves further along its dense contour than
#: this share of the dense spacing (and the reweighted phase has begun).
_CONVERGED = 1e-3
#: The Tukey weights' scale is at least this share of the RMS radius: an exact match (all
#: distances zero) keeps its weights.
_SCALE_FLOOR = 1e-3
#: Weight of the point-to-point term against the point-to-line one in the fit
#: (:func:`_fit_to_curve`): small, so pairs slide along the outline, and not zero, so a
#: circle's turn stays determined.
_PAIR_WEIGHT = 0.05


@dataclass
class _Pair:
    """One structure matched between the sections, in complex coordinates."""

    a: np.ndarray  # (k,) fixed samples
    dense: np.ndarray  # (r k,) moving contour, densely resampled
    u: np.ndarray  # (k,) float positions along ``dense`` matched to ``a``
    pinned: np.ndarray  # (k,) bool: hand landmarks, never re-matched
    pinned_at: np.ndarray  # (k,) complex: where the pinned samples go
    cyclic: bool  # u holds all 2k cyclic orderings (no hand landmarks)


class Start(NamedTuple):
    """A placement a refinement starts from: ``z -> alpha z + shift`` (complex coordinates)."""

    score: float  # how well it fits before refining (lower is better)
    alpha: complex
    shift: complex
    choice: list | None  # per structure, the ordering of its moving samples (None: nearest points)


class State(NamedTuple):
    """Where a refinement is: the matches, the map, and the iterations done."""

    u: np.ndarray  # (k,) positions along the dense moving contours matched to the fixed samples
    linear: np.ndarray  # (2, 2)
    shift: np.ndarray  # (2,)
    done: int


@dataclass
class Answer:
    """A refined answer, as :func:`_score` measures it (``robust`` and ``cost`` are set again by
    the choice among answers, :mod:`sectiontps.choice`)."""

    residual: float  # trimmed relative RMS residual of the pairs
    robust: float  # truncated quadratic of the distances, per structure's scale
    rotation: float  # degrees, of the nearest similarity
    linear: np.ndarray  # (2, 2)
    shift: np.ndarray  # (2,)
    moving: np.ndarray  # (k,) complex: the matched moving points
    weights: np.ndarray  # (k,) Tukey biweights of the last fit (0: an outlier)
    iterations: int
    converged: bool
    state: State
    start: float = 0.0  # degrees: the turn of the placement it started from
    cost: float | None = None  # trimmed cost both ways round, once compared (sectiontps.icp.trimmed_cost)


def _along(dense: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points at fractional positions ``u`` along a closed dense polyline."""
    n = len(dense)
    i = np.floor(u).astype(int) % n
    f = u - np.floor(u)
    return dense[i] * (1 - f) + dense[(i + 1) % n] * f


def _spread(moving: list[np.ndarray]) -> float:
    return float(sum(np.sum(np.abs(m - m.mean()) ** 2) for m in moving))


@dataclass(frozen=True)
class _Curves:
    """All matched moving contours concatenated, so a refinement step is one array operation."""

    dense: np.ndarray  # (N,) complex: every structure's dense moving contour, one after another
    off: np.ndarray  # (k,) int: where the sample's structure starts in ``dense``
    nd: np.ndarray  # (k,) int: that structure's number of dense points
    half: np.ndarray  # (k,) int: search window along the contour, each side
    pinned: np.ndarray  # (k,) bool
    pinned_at: np.ndarray  # (k,) complex
    sizes: np.ndarray  # (S,) int: samples per structure
    tree: cKDTree  # of every structure's dense moving points
    dense_owner: np.ndarray  # (N,) int: the structure each dense point belongs to
    dense_normals: np.ndarray  # (N,) complex unit normals of ``dense`` (left of the direction of travel)
    sense: np.ndarray  # (k,) +-1: whether the sample's moving contour runs the fixed one's way round

    @classmethod
    def of(cls, pairs: list[_Pair], reflected: bool = False) -> _Curves:
        sizes = np.array([len(p.a) for p in pairs])
        nds = np.array([len(p.dense) for p in pairs])
        starts = np.concatenate([[0], np.cumsum(nds)[:-1]])
        normals = []
        sense = []
        for p in pairs:
            t = np.roll(p.dense, -1) - np.roll(p.dense, 1)
            normals.append(1j * t / np.maximum(np.abs(t), 1e-300))
            a = np.conj(p.a) if reflected else p.a
            sense.append(np.sign(_area(a)) * np.sign(_area(p.dense)) or 1.0)
        return cls(
            tree=cKDTree(np.column_stack([np.concatenate([p.dense.real for p in pairs]),
                                          np.concatenate([p.dense.imag for p in pairs])])),
            dense_owner=np.repeat(np.arange(len(pairs)), nds),
            dense_normals=np.concatenate(normals),
            sense=np.repeat(sense, sizes),
            dense=np.concatenate([p.dense for p in pairs]),
            off=np.repeat(starts, sizes),
            nd=np.repeat(nds, sizes),
            half=np.repeat(np.maximum(2, nds // 32), sizes),
            pinned=np.concatenate([p.pinned for p in pairs]),
            pinned_at=np.concatenate([p.pinned_at for p in pairs]),
            sizes=sizes,
        )

    def at(self, u: np.ndarray) -> np.ndarray:
        """Matched moving points at positions ``u`` (hand landmarks where pinned)."""
        i = np.floor(u).astype(int)
        f = u - i
        p = (
            self.dense[self.off + i % self.nd] * (1 - f)
            + self.dense[self.off + (i + 1) % self.nd] * f
        )
        return np.where(self.pinned, self.pinned_at, p)

    def normals(self, u: np.ndarray) -> np.ndarray:
        """Unit normals (complex) of the moving contours at positions ``u``."""
        i = np.floor(u).astype(int)
        tangent = self.dense[self.off + (i + 1) % self.nd] - self.dense[self.off + i % self.nd]
        return 1j * tangent / np.maximum(np.abs(tangent), 1e-300)

    def split(self, values: np.ndarray) -> list[np.ndarray]:
        return np.split(values, np.cumsum(self.sizes)[:-1])

    def nearest(self, u: np.ndarray, target: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Move each match to the nearest point of its moving contour that faces its way.

        ``direction`` holds the predicted normals of the fixed samples; a
        point of the moving contour is a candidate only where its normal is
        within 70 degrees of the prediction, so a match cannot cross a thin
        limb to the outline's other side, but it may move anywhere along the
        contour (outline inserted or lost between the sections: a limb that
        joins). Samples without a candidate keep their match.
        """
        out = u.copy()
        owner = np.repeat(np.arange(len(self.sizes)), self.sizes)
        points = np.column_stack([target.real, target.imag])
        todo = np.flatnonzero(~self.pinned)
        for k in (_NEIGHBOURS, 8 * _NEIGHBOURS):  # a wider search only where the first finds none
            k = min(k, self.tree.n)
            _, idx = self.tree.query(points[todo], k=k)
            idx = idx.reshape(len(todo), k)
            facing = (self.dense_owner[idx] == owner[todo][:, None]) & (
                np.real(self.dense_normals[idx] * np.conj(direction[todo])[:, None])
                * self.sense[todo][:, None]
                > _FACING
            )
            first = np.argmax(facing, axis=1)
            found = facing[np.arange(len(todo)), first]
            out[todo[found]] = idx[np.arange(len(todo)), first][found] - self.off[todo[found]]
            todo = todo[~found]
            if not todo.size:
                break
        return self._project(out, target, u)

    def _project(self, nearest: np.ndarray, target: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Positions on the segments either side of dense points ``nearest`` closest to ``target``.

        Positions are then not quantised to the dense sampling; pinned
        samples (hand landmarks) keep ``u``.
        """
        nearest = np.round(nearest).astype(int) % self.nd
        best_u = nearest.astype(float)
        p0 = self.dense[self.off + nearest]
        best_d = np.abs(p0 - target)
        for step in (-1, 1):
            seg = self.dense[self.off + (nearest + step) % self.nd] - p0
            f = np.real((target - p0) * np.conj(seg)) / np.maximum(np.abs(seg) ** 2, 1e-300)
            f = np.clip(f, 0, 1)
            d = np.abs(p0 + f * seg - target)
            better = d < best_d
            best_u = np.where(better, nearest + step * f, best_u)
            best_d = np.where(better, d, best_d)
        return np.where(self.pinned, u, np.mod(best_u, self.nd))

    def rematch(self, u: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Slide each match to the point of its moving contour nearest its prediction.

        The search stays within a window along the contour around the current
        match (so a match cannot jump across to another part of the outline)
        and ends with a projection onto the two segments next to the nearest
        dense point, so positions are not quantised to the dense sampling.
        """
        span = np.arange(-int(self.half.max()), int(self.half.max()) + 1)
        local = (np.round(u).astype(int)[:, None] + span[None, :]) % self.nd[:, None]
        dist = np.abs(self.dense[self.off[:, None] + local] - target[:, None])
        dist[np.abs(span)[None, :] > self.half[:, None]] = np.inf
        nearest = local[np.arange(len(u)), np.argmin(dist, axis=1)]
        return self._project(nearest, target, u)


def _apply(linear: np.ndarray, shift: np.ndarray, z: np.ndarray) -> np.ndarray:
    x, y = z.real, z.imag
    return (linear[0, 0] * x + linear[0, 1] * y + shift[0]) + 1j * (
        linear[1, 0] * x + linear[1, 1] * y + shift[1]
    )


def _design(f: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``x`` and ``y`` of the prediction as linear functions of the parameters."""
    fx, fy = f.real, f.imag
    one, zero = np.ones_like(fx), np.zeros_like(fx)
    if model == "similarity":  # (p, q, tx, ty): linear part [[p, -q], [q, p]]
        return (
            np.column_stack([fx, -fy, one, zero]),
            np.column_stack([fy, fx, zero, one]),
        )
    return (  # (a11, a12, a21, a22, tx, ty)
        np.column_stack([fx, fy, zero, zero, one, zero]),
        np.column_stack([zero, zero, fx, fy, zero, one]),
    )


def _unpack(theta: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray]:
    if model == "similarity":
        p, q, tx, ty = theta
        return np.array([[p, -q], [q, p]]), np.array([tx, ty])
    return theta[:4].reshape(2, 2), theta[4:]


def _fit_pairs(f, m, model: str, w=None) -> tuple[np.ndarray, np.ndarray]:
    """(Weighted) least-squares ``m ~ L f + t`` with ``L`` a similarity or any linear map."""
    rx, ry = _design(f, model)
    root = np.ones(len(f)) if w is None else np.sqrt(w)
    rows = np.vstack([rx * root[:, None], ry * root[:, None]])
    rhs = np.concatenate([m.real * root, m.imag * root])
    return _unpack(np.linalg.lstsq(rows, rhs, rcond=None)[0], model)


def _fit_to_curve(f, m, normal, model: str, w, weight: float = _PAIR_WEIGHT):
    """Weighted fit minimising normal distances to the contour, plus a little of the pairs.

    Point-to-line distances let pairs slide along the contour, so the fit
    converges in a few iterations where point-to-point fitting creeps; the
    small point-to-point term keeps it determined on a circle.
    """
    rx, ry = _design(f, model)
    root = np.sqrt(w)[:, None]
    nx, ny = normal.real[:, None], normal.imag[:, None]
    rows = np.vstack(
        [root * (nx * rx + ny * ry), np.sqrt(weight) * root * rx, np.sqrt(weight) * root * ry]
    )
    rhs = np.concatenate(
        [
            root[:, 0] * (normal.real * m.real + normal.imag * m.imag),
            np.sqrt(weight) * root[:, 0] * m.real,
            np.sqrt(weight) * root[:, 0] * m.imag,
        ]
    )
    return _unpack(np.linalg.lstsq(rows, rhs, rcond=None)[0], model)


def _sample_normals(f: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Unit normals (complex, left of the direction of travel) of each structure's samples."""
    out = []
    for part in np.split(f, np.cumsum(sizes)[:-1]):
        t = np.roll(part, -1) - np.roll(part, 1)
        out.append(1j * t / np.maximum(np.abs(t), 1e-300))
    return np.concatenate(out)


def _area(z: np.ndarray) -> float:
    """Signed area of a closed polygon in complex coordinates."""
    return 0.5 * float(np.imag(np.sum(np.conj(z) * np.roll(z, -1))))


def _tukey(r: np.ndarray, floor: float) -> np.ndarray:
    """Tukey biweights of distances, scale from their median absolute size."""
    return tukey_weights(r, max(MAD_TO_SIGMA * float(np.median(r)), floor))


def _refine(curves: _Curves, f, normals, state: State, model, max_iter) -> tuple[State, bool]:
    """Register, re-match by proximity along the contours, repeat until stable.

    ``normals`` are the fixed samples' (:func:`_sample_normals`); returns the
    new state and whether it converged. The first few iterations re-match within a
    window along the contour (the global match's ordering is still right
    there). After them every sample moves to the nearest point of its moving
    contour that faces its way (:meth:`_Curves.nearest`), wherever along the
    contour that is, so the pairs on either side of outline inserted or lost
    between the sections are not dragged along it; and the fit is reweighted
    (Tukey biweight of the distances), so outline that has no counterpart on
    the other section (a limb that joins, a split organ) stops pulling the
    transform.
    """
    u, linear, shift, done = state
    floor = _SCALE_FLOOR * np.sqrt(_spread(curves.split(curves.at(u))) / len(f))
    w = np.ones(len(f))
    converged = False
    while done < max_iter:
        done += 1
        if done > _PLAIN_ITERATIONS:
            direction = _apply(linear, np.zeros(2), normals)
            new_u = curves.nearest(u, _apply(linear, shift, f), direction)
        else:
            new_u = curves.rematch(u, _apply(linear, shift, f))
        moved = float(np.max(np.abs((new_u - u + curves.nd / 2) % curves.nd - curves.nd / 2)))
        u = new_u
        m = curves.at(u)
        if done > _PLAIN_ITERATIONS:
            w = _tukey(np.abs(m - _apply(linear, shift, f)), floor)
        linear, shift = _fit_to_curve(f, m, curves.normals(u), model, w)
        if moved <= _CONVERGED and done > _PLAIN_ITERATIONS:
            converged = True
            break
    return State(u, linear, shift, done), converged


def _rescore(outcomes, best, pairs, reflected) -> None:
    """Score every refined answer again on the scale of the best one's own misfit.

    When much of an outline changed between the sections, a fixed
    truncation scale saturates for every answer and all look alike; a scale
    of three times the best answer's median distance, per structure (never
    below the fixed one), keeps the right answer apart.
    """
    f = np.concatenate([np.conj(p.a) if reflected else p.a for p in pairs])
    sizes = np.array([len(p.a) for p in pairs])
    cuts = np.cumsum(sizes)[:-1]

    def distances(o):
        return np.abs(o.moving - _apply(o.linear, o.shift, f))

    own = np.split(distances(best), cuts)
    radius = [np.sqrt(max(_spread([m]), 1e-300) / len(m)) for m in np.split(best.moving, cuts)]
    scale = np.repeat(
        [max(_ROBUST_SCALE * r, 3 * float(np.median(d))) for r, d in zip(radius, own, strict=True)],
        sizes,
    )
    for o in outcomes:
        o.robust = float(np.mean(np.minimum(distances(o) / scale, 1.0) ** 2))


def _score(curves: _Curves, f, state: State, model, converged, start: float) -> Answer:
    """Fit the pairs of a refinement state and score them by their trimmed relative residual."""
    m = curves.at(state.u)
    spread = _spread(curves.split(m))
    floor = _SCALE_FLOOR * np.sqrt(spread / len(f))
    w = _tukey(np.abs(m - _apply(state.linear, state.shift, f)), floor) if state.done else np.ones(len(f))
    linear, shift = _fit_pairs(f, m, model, w)
    d2 = np.abs(m - _apply(linear, shift, f)) ** 2
    r2 = np.sort(d2)
    kept = max(1, int(np.ceil(_TRIM * len(r2))))
    residual = float(np.sqrt(r2[:kept].mean() / (spread / len(r2))))
    # truncated quadratic with a scale per structure: any share of outline
    # without a counterpart costs a bounded amount, whatever its distance
    radius = np.repeat(
        [np.sqrt(max(_spread([part]), 1e-300) / len(part)) for part in curves.split(m)],
        curves.sizes,
    )
    cap2 = (_ROBUST_SCALE * radius) ** 2
    robust = float(np.mean(np.minimum(d2, cap2) / cap2))
    return Answer(residual=residual, robust=robust, rotation=nearest_rotation_deg(linear), linear=linear,
                  shift=shift, moving=m, weights=w, iterations=state.done, converged=converged,
                  state=state, start=start)


def _refined(pairs, starts: list[Start], reflected, model, refine, max_iter,
             curves: _Curves | None = None) -> list[Answer]:
    """Refine every start a little, then the best of them until it is stable.

    ``curves`` are ``_Curves.of(pairs, reflected)``, when the caller has them already.
    """
    curves = _Curves.of(pairs, reflected) if curves is None else curves
    f = np.concatenate([np.conj(p.a) if reflected else p.a for p in pairs])
    outcomes = []
    normals = _sample_normals(f, curves.sizes)
    for _, alpha, t, choice in starts:  # Start
        linear = np.array([[alpha.real, -alpha.imag], [alpha.imag, alpha.real]])
        shift = np.array([t.real, t.imag])
        if choice is None:  # a piece's match: every sample starts at its nearest facing point
            u = curves.nearest(np.zeros(len(f)), _apply(linear, shift, f), alpha * normals)
            state, scout = State(u, linear, shift, _PLAIN_ITERATIONS), _PLAIN_ITERATIONS
        else:
            u = np.concatenate([p.u[c] for p, c in zip(pairs, choice, strict=True)])
            state, scout = State(u, linear, shift, 0), 0
        converged = not refine
        if refine:
            state, converged = _refine(
                curves, f, normals, state, model, min(max_iter, scout + _SCOUT_ITERATIONS)
            )
        outcomes.append(_score(curves, f, state, model, converged, float(np.degrees(np.angle(alpha)))))
    best = min(range(len(outcomes)), key=lambda i: outcomes[i].robust)
    if refine and not outcomes[best].converged:
        state, converged = _refine(
            curves, f, normals, outcomes[best].state, model, max_iter
        )
        outcomes[best] = _score(curves, f, state, model, converged, outcomes[best].start)
    return outcomes


def _finished(pairs, outcome: Answer, reflected, model, max_iter, curves: _Curves | None = None) -> Answer:
    """One refined answer refined on until it is stable (or ``max_iter``).

    ``curves`` are ``_Curves.of(pairs, reflected)``, when the caller has them already.
    """
    curves = _Curves.of(pairs, reflected) if curves is None else curves
    f = np.concatenate([np.conj(p.a) if reflected else p.a for p in pairs])
    state, converged = _refine(
        curves, f, _sample_normals(f, curves.sizes), outcome.state, model, max_iter
    )
    return _score(curves, f, state, model, converged, outcome.start)


def _piece_starts(pairs: list[_Pair], reflected: bool) -> list[Start]:
    """Similarities that bring half of one fixed outline onto the moving one, anywhere along it.

    The global match pairs whole outlines by arc length, which fails when a
    large piece of outline appears or disappears between the sections (a
    limb that joins, an organ that buds): the rest of the outline is
    unchanged but no longer at the same share of the perimeter. Half an
    outline (windows a quarter apart, both directions) matched against every
    cyclic offset of the moving outline, resampled at the fixed spacing, by
    one FFT cross-correlation each, finds the unchanged part wherever it is.
    Their score is the window's relative residual; their ``choice`` None (every sample
    starts at its nearest facing point).
    """
    out = []
    for pair in pairs:
        a = np.conj(pair.a) if reflected else pair.a
        k = len(a)
        spacing = float(np.sum(np.abs(np.diff(np.append(a, a[0]))))) / k
        path = np.append(pair.dense, pair.dense[0])
        pos = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(path)))])
        nb = round(float(pos[-1]) / max(spacing, 1e-300))
        width = k // 2
        if nb < width + 2 or width < _MIN_SAMPLES // 2:
            continue
        at = np.arange(nb) * pos[-1] / nb
        b = np.interp(at, pos, path.real) + 1j * np.interp(at, pos, path.imag)
        spectrum = np.fft.fft(b)
        wrapped = np.concatenate([b, b[:width]])
        sums = np.concatenate([[0], np.cumsum(wrapped)])
        sums2 = np.concatenate([[0.0], np.cumsum(np.abs(wrapped) ** 2)])
        window = sums[width : width + nb] - sums[:nb]
        spread = np.maximum(sums2[width : width + nb] - sums2[:nb] - np.abs(window) ** 2 / width,
                            1e-300)
        for first in range(0, k, max(1, k // _PIECES)):
            for direction in (1, -1):
                piece = a[(first + direction * np.arange(width)) % k]
                centred = piece - piece.mean()
                norm = max(float(np.vdot(centred, centred).real), 1e-300)
                padded = np.zeros(nb, dtype=complex)
                padded[:width] = centred
                corr = np.fft.ifft(spectrum * np.conj(np.fft.fft(padded)))
                residual = 1.0 - np.abs(corr) ** 2 / (norm * spread)
                s = int(np.argmin(residual))
                alpha = corr[s] / norm
                if not _MIN_PIECE_SCALE < abs(alpha) < 1 / _MIN_PIECE_SCALE:
                    continue
                t = window[s] / width - alpha * piece.mean()
                out.append(Start(float(residual[s]), alpha, t, None))
    return out
