"""Multi-start trimmed rigid ICP between the outlines of two sections, every start at once.

The global match of :mod:`sectiontps.correspondence` pairs outlines by arc
length, which a changing outline (a limb that joins the body, an organ that
appears) throws off. Iterative closest points (Besl & McKay 1992) does not
need arc length; trimmed, it ignores the worst share of the closest-point
distances (Chetverikov et al. 2002), so outline that only one section has
does not pull the fit. The share is trimmed from each structure's own
points, so a small off-centre structure (an organelle beside a round shaft)
keeps its say on the turn; started from many turns it does not depend on a
first guess. :func:`rigid_search` runs every start as one array operation
per iteration: all starts' points are looked up at once in a table of the
nearest outline point (a distance transform with indices).

The same trimmed cost, measured in both directions (fixed onto moving and
moving onto fixed, so outline that only one of the sections has cannot
decide), scores any placement (:func:`trimmed_cost`), and its shape around
the best placement says how well the outlines fix the rotation
(:func:`rotation_determinacy`) and the translation
(:func:`translation_determinacy`).

Points are complex numbers ``x + iy``; a placement is
``z -> alpha z + beta conj(z) + t`` (fixed to moving): ``beta = 0`` for a
similarity, and also ``|alpha| = 1`` for a rigid one; any affine map of the
plane has this form.

References
----------
.. [1] P. J. Besl and N. D. McKay, "A method for registration of 3-D shapes",
   IEEE Trans. PAMI 14 (1992) 239-256, :doi:`10.1109/34.121791`.
.. [2] D. Chetverikov, D. Svirko, D. Stepanov and P. Krsek, "The Trimmed
   Iterative Closest Point algorithm", ICPR 2002, :doi:`10.1109/ICPR.2002.1047997`.
.. [3] Y. Chen and G. Medioni, "Object modelling by registration of multiple
   range images", Image and Vision Computing 10 (1992) 145-155,
   :doi:`10.1016/0262-8856(92)90066-C`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from itertools import pairwise

import numpy as np
from scipy import ndimage

from sectiontps.contours import arc_length, resample

__all__ = [
    "KEEP",
    "START_STEP_DEG",
    "Outline",
    "RigidHypotheses",
    "SectionSamples",
    "rigid_search",
    "rotation_determinacy",
    "sample_sections",
    "start_angles",
    "translation_determinacy",
    "trimmed_cost",
]

#: Starts of the search every this many degrees (a plain multi-start ICP's).
START_STEP_DEG = 10.0
#: Share of the closest-point distances kept in each direction, of each structure's own
#: points: the worst 20 % are ignored (trimmed ICP, Chetverikov et al. 2002).
KEEP = 0.8
#: Points along all the structures of a section that are mapped and looked up ...
SEARCH_SAMPLES = 192
#: ... on the other section's outline sampled this many times more densely.
DENSE = 4
#: Fewest points on any structure.
MIN_STRUCTURE_SAMPLES = 8
#: Iterations of the search; starts that stop moving leave the arrays earlier.
MAX_ITERATIONS = 40
#: A start has converged when its points move less than this share of the section's RMS
#: radius (a tenth of a pixel on a frog body outline, radius 120 px).
TOLERANCE = 1e-3
#: Iterations that re-fit the translation of a turned placement (its rotation held).
SHIFT_ITERATIONS = 15
#: Damping of each Gauss-Newton step, relative to the trace of its normal matrix: keeps the
#: turn of a circle and the slide of a straight outline solvable (they are then left alone) ...
DAMPING = 1e-9
#: ... and, relative to it, the damping that holds a placement's rotation fixed.
HOLD = 1e12
#: The nearest-point table of a structure reaches this share of its extent beyond it
#: (points mapped further away find the outline point nearest the table's edge: far
#: points are trimmed anyway) ...
MARGIN = 0.75
#: ... and has at most this many cells along a side (else cells of the dense spacing).
MAX_CELLS = 400
#: Steps along the outline from the table's point to the nearest one (a cell holds a few).
CLIMB_STEPS = 8
#: The turn that :func:`rotation_determinacy` probes: the failure threshold of issue 17.
PROBE_TURN_DEG = 10.0
#: The shift that :func:`translation_determinacy` probes, as a share of the RMS radius
#: (a body outline 300 px across, RMS radius 120 px: 24 px, about the 20 px failure threshold of issue 17).
PROBE_SHIFT = 0.2
#: Directions of that shift.
PROBE_DIRECTIONS = 8


@dataclass(frozen=True)
class _Table:
    """Nearest dense outline point of one structure for every cell of a grid around it."""

    origin: complex
    cell: float
    nx: int
    ny: int
    nearest: np.ndarray  # (ny * nx,) int: index into the section's dense points

    @classmethod
    def of(cls, dense: np.ndarray, first: int) -> _Table:
        lo, hi = complex(dense.real.min(), dense.imag.min()), complex(dense.real.max(), dense.imag.max())
        span = max(hi.real - lo.real, hi.imag - lo.imag, 1e-300)
        spacing = float(np.mean(np.abs(np.diff(dense))))
        cell = max(spacing, (1 + 2 * MARGIN) * span / MAX_CELLS)
        origin = lo - MARGIN * span * (1 + 1j)
        nx = int(np.ceil((hi.real - origin.real + MARGIN * span) / cell)) + 1
        ny = int(np.ceil((hi.imag - origin.imag + MARGIN * span) / cell)) + 1
        ix = np.clip(np.floor((dense.real - origin.real) / cell).astype(int), 0, nx - 1)
        iy = np.clip(np.floor((dense.imag - origin.imag) / cell).astype(int), 0, ny - 1)
        empty = np.ones((ny, nx), dtype=bool)
        empty[iy, ix] = False
        owner = np.zeros((ny, nx), dtype=int)
        owner[iy, ix] = first + np.arange(len(dense))
        jy, jx = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        return cls(origin, cell, nx, ny, owner[jy, jx].ravel())


@dataclass(frozen=True)
class Outline:
    """One section's paired structures: sparse points to map, a dense outline to look up.

    Attributes
    ----------
    points : numpy.ndarray
        ``(n,)`` complex: points along every structure, the same spacing
        along all structures of the section.
    owner : numpy.ndarray
        ``(n,)`` int: the structure of each point.
    dense : numpy.ndarray
        ``(N,)`` complex: the structures sampled ``DENSE`` times more densely.
    normals : numpy.ndarray
        ``(N,)`` complex unit normals of the outline at the dense points.
    neighbours : numpy.ndarray
        ``(2, N)`` int: the dense points before and after each one along its outline.
    tables : tuple
        Per structure, the nearest dense point of every cell of a grid
        around it (a distance transform, :func:`scipy.ndimage.distance_transform_edt`
        with indices): a look-up costs two multiplications, where a k-d
        tree query costs a search.
    """

    points: np.ndarray
    owner: np.ndarray
    dense: np.ndarray
    normals: np.ndarray
    neighbours: np.ndarray
    tables: tuple

    @cached_property
    def _runs(self) -> list[slice]:
        """Each structure's run of :attr:`points` (they are consecutive)."""
        return _blocks(self.owner)

    @cached_property
    def _lookup(self) -> tuple:
        """Every structure's table as arrays indexed by structure, and all their cells in one array."""
        sizes = [t.nx * t.ny for t in self.tables]
        return (
            np.array([t.origin.real for t in self.tables]),
            np.array([t.origin.imag for t in self.tables]),
            np.array([t.cell for t in self.tables]),
            np.array([t.nx for t in self.tables]),
            np.array([t.ny for t in self.tables]),
            np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int),
            np.concatenate([t.nearest for t in self.tables]),
        )

    def _looked_up(self, points: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """The table's dense point for each of ``(h, n)`` points on its structure ``owner`` (n,)."""
        x0, y0, cell, nx, ny, first, nearest = self._lookup
        x0, y0, cell, nx, ny, first = x0[owner], y0[owner], cell[owner], nx[owner], ny[owner], first[owner]
        ix = np.minimum(np.maximum(np.floor((points.real - x0) / cell).astype(int), 0), nx - 1)
        iy = np.minimum(np.maximum(np.floor((points.imag - y0) / cell).astype(int), 0), ny - 1)
        return nearest[first + iy * nx + ix]

    @classmethod
    def of(cls, contours: list[np.ndarray], total: int) -> Outline:
        lengths = np.array([arc_length(c) for c in contours])
        counts = np.maximum(MIN_STRUCTURE_SAMPLES, np.round(total * lengths / lengths.sum())).astype(int)
        points, owner, dense, normals, after, tables = [], [], [], [], [], []
        first = 0
        for k, (contour, n) in enumerate(zip(contours, counts, strict=True)):
            p = resample(contour, int(n))
            points.append(p[:, 0] + 1j * p[:, 1])
            owner.append(np.full(int(n), k))
            q = resample(contour, DENSE * int(n))
            d = q[:, 0] + 1j * q[:, 1]
            tangent = np.roll(d, -1) - np.roll(d, 1)
            normals.append(-1j * tangent / np.maximum(np.abs(tangent), 1e-300))
            after.append(first + (np.arange(len(d)) + 1) % len(d))
            tables.append(_Table.of(d, first))
            dense.append(d)
            first += len(d)
        following = np.concatenate(after)
        preceding = np.empty_like(following)
        preceding[following] = np.arange(len(following))
        return cls(
            points=np.concatenate(points),
            owner=np.concatenate(owner),
            dense=np.concatenate(dense),
            normals=np.concatenate(normals),
            neighbours=np.stack([preceding, following]),
            tables=tuple(tables),
        )

    def nearest(self, points: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """``(h, n)`` int: the dense point nearest each of ``(h, n)`` points on its structure.

        The table's cell gives a point within a cell of the nearest; steps
        to a nearer neighbour along the outline then make it the nearest
        (locally), so the answer does not depend on where the cell
        boundaries fall.
        """
        out = self._looked_up(points, owner).ravel()
        flat = np.ravel(points)
        best = np.abs(self.dense[out] - flat)
        # a point that moves on neither side stays where it is: only those that moved climb on
        active = np.arange(out.size)
        for _ in range(CLIMB_STEPS):
            moved = np.zeros(active.size, dtype=bool)
            for side in self.neighbours:
                step = side[out[active]]
                closer = np.abs(self.dense[step] - flat[active])
                better = closer < best[active]
                out[active[better]] = step[better]
                best[active[better]] = closer[better]
                moved |= better
            active = active[moved]
            if not active.size:
                break
        return out.reshape(np.shape(points))

    def distance(self, points: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """``(h, n)``: distances of ``(h, n)`` points to their structures' outline (segments)."""
        near = self.nearest(points, owner)
        base = self.dense[near]
        out = np.abs(base - points)
        for side in self.neighbours:
            edge = self.dense[side[near]] - base
            f = np.clip(
                np.real((points - base) * np.conj(edge)) / np.maximum(np.abs(edge) ** 2, 1e-300), 0, 1
            )
            out = np.minimum(out, np.abs(base + f * edge - points))
        return out


@dataclass(frozen=True)
class SectionSamples:
    """The paired structures of two sections, sampled for the search.

    Attributes
    ----------
    fixed, moving : Outline
        Entry ``i`` of the moving section's structures is the counterpart of
        entry ``i`` of the fixed one's.
    radius : float
        RMS distance of the fixed points from their mean (the lever arm of a turn).
    resolution : float
        Half the spacing of the dense points over ``radius``: the smallest
        cost that tells placements apart (a polygonal circle turned along
        itself fits all but exactly).
    """

    fixed: Outline
    moving: Outline
    radius: float
    resolution: float


def sample_sections(fixed, moving, *, count: int = SEARCH_SAMPLES) -> SectionSamples:
    """Sample paired structures of two sections for :func:`rigid_search`.

    Parameters
    ----------
    fixed, moving : sequence of array_like
        ``(k_i, 2)`` closed contours; entry ``i`` of ``moving`` is the
        counterpart of entry ``i`` of ``fixed``.
    count : int, default: 192
        Points along all structures of one section, spread in proportion to
        perimeter (at least 8 per structure).

    Returns
    -------
    SectionSamples

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)])
    >>> s = sample_sections([ring, 0.2 * ring + 3], [ring, 0.2 * ring + 3], count=60)
    >>> len(s.fixed.points), len(s.moving.dense), s.fixed.owner.tolist().count(1)
    (60, 240, 10)
    """
    if len(fixed) != len(moving) or not len(fixed):
        msg = (
            f"fixed and moving must hold the same number (> 0) of contours, got {len(fixed)} "
            f"and {len(moving)}"
        )
        raise ValueError(msg)
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < MIN_STRUCTURE_SAMPLES:
        msg = f"count must be an integer >= {MIN_STRUCTURE_SAMPLES}, got {count!r}"
        raise ValueError(msg)
    contours = {
        side: [np.asarray(c, dtype=float)[:, :2] for c in group]
        for side, group in (("fixed", fixed), ("moving", moving))
    }
    for side, group in contours.items():
        if not sum(arc_length(c) for c in group) > 0:
            msg = f"the {side} contours have all their points at one place; they cannot be matched"
            raise ValueError(msg)
    f = _outline(contours["fixed"], int(count))
    m = _outline(contours["moving"], int(count))
    radius = float(np.sqrt(np.mean(np.abs(f.points - f.points.mean()) ** 2)))
    spacing = float(np.mean(np.abs(f.dense[f.neighbours[1]] - f.dense)))
    return SectionSamples(fixed=f, moving=m, radius=radius, resolution=0.5 * spacing / radius)


#: Outlines kept for the next pair: along a stack each section is the moving one of one
#: pair and the fixed one of the next (the same contours, the same count).
_OUTLINES_KEPT = 2
_outlines: dict[tuple, Outline] = {}


def _outline(contours: list[np.ndarray], count: int) -> Outline:
    """``Outline.of(contours, count)``, the same object again for the same contours and count."""
    key = (count, *((c.shape, c.tobytes()) for c in contours))
    found = _outlines.pop(key, None)
    if found is None:
        found = Outline.of(contours, count)
    _outlines[key] = found  # the most recent last
    while len(_outlines) > _OUTLINES_KEPT:
        del _outlines[next(iter(_outlines))]
    return found


def _blocks(owner: np.ndarray) -> list[slice]:
    """The runs of equal ``owner`` (each structure's points are consecutive)."""
    cuts = np.flatnonzero(np.diff(owner)) + 1
    edges = [0, *cuts.tolist(), len(owner)]
    return [slice(a, b) for a, b in pairwise(edges)]


def _kept(distance: np.ndarray, blocks: list[slice]) -> np.ndarray:
    """``(h, n)`` bool: the closest ``KEEP`` share of each structure's points, in each row.

    Trimmed per structure, not over all of them: a small structure holds a
    small share of the points, and a placement turned so that only it no
    longer fits would have exactly its points trimmed and cost no more.
    """
    kept = np.empty(distance.shape, dtype=bool)
    for block in blocks:
        d = distance[:, block]
        k = max(1, int(np.ceil(KEEP * d.shape[1])))
        kept[:, block] = d <= np.partition(d, k - 1, axis=1)[:, k - 1 : k]
    return kept


def _trimmed_mean_square(distance: np.ndarray, blocks: list[slice]) -> np.ndarray:
    """``(h,)``: mean of the kept squared distances (:func:`_kept`), every kept point alike."""
    total, count = np.zeros(distance.shape[0]), 0
    for block in blocks:
        d2 = distance[:, block] ** 2
        k = max(1, int(np.ceil(KEEP * d2.shape[1])))
        total += np.partition(d2, k - 1, axis=1)[:, :k].sum(axis=1)
        count += k
    return total / count


def _forward(alpha, beta, shift, z):
    """``(h, n)``: points ``z`` mapped by ``(h,)`` placements."""
    return alpha[:, None] * z + beta[:, None] * np.conj(z) + shift[:, None]


def _backward(alpha, beta, shift, w):
    """``(h, n)``: points ``w`` mapped back by the inverses of ``(h,)`` placements."""
    d = w - shift[:, None]
    det = (np.abs(alpha) ** 2 - np.abs(beta) ** 2)[:, None]
    return (np.conj(alpha)[:, None] * d - beta[:, None] * np.conj(d)) / det


def _scale(alpha, beta):
    """``sqrt|det|`` of placements: how much they stretch lengths on average."""
    return np.sqrt(np.abs(np.abs(alpha) ** 2 - np.abs(beta) ** 2))


def trimmed_cost(samples: SectionSamples, alpha, shift, beta=0.0) -> np.ndarray:
    """Trimmed relative RMS distance between the sections under placements, both directions.

    Parameters
    ----------
    samples : SectionSamples
    alpha, shift : array_like
        ``(h,)`` complex: placements ``z -> alpha z + beta conj(z) + shift``,
        fixed to moving.
    beta : array_like, default: 0
        ``(h,)`` complex: the placements' anti-linear part (0: similarities).

    Returns
    -------
    numpy.ndarray
        ``(h,)``: ``sqrt(2 D_f D_m / (D_f + D_m)) / radius``, where ``D_f``
        is the mean of the smallest 80 % of each structure's squared
        distances from the mapped fixed points to the moving outline (divided by the
        placement's ``|det|``, so both are in fixed units) and ``D_m`` the same from the moving
        points mapped back to the fixed outline; each structure's points
        are measured to their own counterpart only.

    Notes
    -----
    Outline that only one section has (a limb that joins, an organ that
    appears) raises only the cost of the direction that starts from it,
    by the same amount for every placement, and beyond the trimmed 20 % it
    would hide what the other direction sees. The harmonic mean is the
    mean of the two when they agree and twice the smaller one when one is
    far larger, so that direction cannot decide.

    Trimmed over all the points at once, a structure holding less than
    20 % of them (an organelle beside a round shaft: about a tenth) would
    be trimmed away exactly when a turn misplaces it, and the turned
    placement would cost no more than the right one; trimmed per
    structure, 80 % of its points count under every placement. A structure
    on only one of the sections is not paired and not sampled.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    >>> oval = np.column_stack([3 * np.cos(t), np.sin(t)])
    >>> s = sample_sections([oval], [oval + [5, 0]])
    >>> cost = trimmed_cost(s, [1, 1j], [5, 5])
    >>> bool(cost[0] < 1e-3), bool(cost[1] > 0.3)
    (True, True)
    """
    alpha = np.atleast_1d(np.asarray(alpha, dtype=complex))
    shift = np.atleast_1d(np.asarray(shift, dtype=complex))
    beta = np.broadcast_to(np.asarray(beta, dtype=complex), alpha.shape)
    f, m = samples.fixed, samples.moving
    d_f = m.distance(_forward(alpha, beta, shift, f.points), f.owner)
    d_m = f.distance(_backward(alpha, beta, shift, m.points[None, :]), m.owner)
    forward = _trimmed_mean_square(d_f / _scale(alpha, beta)[:, None], f._runs)
    return np.sqrt(_harmonic(forward, _trimmed_mean_square(d_m, m._runs), samples)) / samples.radius


def _harmonic(forward: np.ndarray, backward: np.ndarray, samples: SectionSamples) -> np.ndarray:
    """Harmonic mean of the two directions' trimmed mean squares (floored at the resolution)."""
    floor = (samples.resolution * samples.radius) ** 2
    forward, backward = forward + floor, backward + floor
    # an exact fit gives floor - floor: never below 0 by rounding (its square root is taken)
    return np.maximum(2 * forward * backward / (forward + backward) - floor, 0.0)


@dataclass(frozen=True)
class RigidHypotheses:
    """Where every start of :func:`rigid_search` converged, best first.

    Attributes
    ----------
    start_deg : numpy.ndarray
        ``(h,)``: the turn each hypothesis started from.
    alpha, shift : numpy.ndarray
        ``(h,)`` complex: the placement found, ``z -> alpha z + shift``
        (fixed to moving, ``|alpha| = 1``).
    rotation_deg : numpy.ndarray
        ``(h,)``: ``arg(alpha)`` in degrees, in (-180, 180].
    cost : numpy.ndarray
        ``(h,)``: :func:`trimmed_cost` of the placement.
    iterations : numpy.ndarray
        ``(h,)`` int: iterations until it stopped moving (``MAX_ITERATIONS`` if it did not).
    """

    start_deg: np.ndarray
    alpha: np.ndarray
    shift: np.ndarray
    rotation_deg: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray


def start_angles(max_rotation: float | None = None, step_deg: float = START_STEP_DEG) -> np.ndarray:
    """Start turns every ``step_deg`` degrees: all round, or within ``max_rotation`` of no turn.

    >>> start_angles(30).tolist()
    [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]
    >>> len(start_angles())
    36
    """
    if not step_deg > 0:
        msg = f"step_deg must be positive, got {step_deg!r}"
        raise ValueError(msg)
    if max_rotation is None or max_rotation >= 180:
        return np.arange(-180.0, 180.0, step_deg)
    k = int(np.floor(max_rotation / step_deg + 1e-9))
    return step_deg * np.arange(-k, k + 1, dtype=float)


def _icp(samples: SectionSamples, alpha, shift, free: np.ndarray, iterations: int, beta=None):
    """Symmetric trimmed ICP of many placements at once; ``free`` ones turn, the others only shift.

    ``beta`` (default 0) is the placements' anti-linear part, turned with them.

    Point-to-line (Chen & Medioni): every pair's misfit is its distance
    along the outline's normal, so pairs slide along the outline and the
    search converges in a few iterations where point-to-point ICP creeps.
    One Gauss-Newton step per iteration, a 3 x 3 system per placement.
    """
    alpha, shift = alpha.astype(complex).copy(), shift.astype(complex).copy()
    beta = np.zeros(len(alpha), dtype=complex) if beta is None else beta.astype(complex).copy()
    done = np.zeros(len(alpha), dtype=int)
    active = np.arange(len(alpha))
    fixed, moving, radius = samples.fixed, samples.moving, samples.radius
    for _ in range(iterations):
        a, b, t = alpha[active], beta[active], shift[active]
        placed = _forward(a, b, t, fixed.points)
        near_m = moving.nearest(placed, fixed.owner)
        near_f = fixed.nearest(_backward(a, b, t, moving.points[None, :]), moving.owner)
        source = fixed.dense[near_f]
        mapped = _forward(a, b, t, source)
        d_f = np.abs(moving.dense[near_m] - placed)
        d_m = np.abs(mapped - moving.points)
        # pairs from both directions in the moving frame, the closest 80 % of each structure's:
        # a mapped point, the outline normal at its partner, the partner
        point = np.concatenate([placed, mapped], axis=1)
        normal = np.concatenate(
            [moving.normals[near_m], fixed.normals[near_f] * (a / np.abs(a))[:, None]], axis=1
        )
        goal = np.concatenate([moving.dense[near_m], np.broadcast_to(moving.points, source.shape)], axis=1)
        # each direction weighted by the inverse of its trimmed mean square: the
        # gradient of the harmonic mean that trimmed_cost takes
        floor = (samples.resolution * radius) ** 2
        w = np.concatenate(
            [
                _kept(d_f, fixed._runs) / (_trimmed_mean_square(d_f, fixed._runs) + floor)[:, None],
                _kept(d_m, moving._runs) / (_trimmed_mean_square(d_m, moving._runs) + floor)[:, None],
            ],
            axis=1,
        )
        centre = (w * point).sum(axis=1) / w.sum(axis=1)
        # misfit along the normal, linear in (turn about the centre, shift x, shift y)
        rows = np.stack(
            [np.real(np.conj(normal) * 1j * (point - centre[:, None])), normal.real, normal.imag], axis=2
        )
        r0 = np.real(np.conj(normal) * (point - goal))
        weighted = (w[..., None] * rows).transpose(0, 2, 1)
        lhs = weighted @ rows
        rhs = -(weighted @ r0[..., None])[..., 0]
        damping = DAMPING * np.trace(lhs, axis1=1, axis2=2) + 1e-300
        lhs[:, 0, 0] += np.where(free[active], damping, HOLD * (damping + 1.0))
        lhs[:, 1, 1] += damping
        lhs[:, 2, 2] += damping
        step = np.linalg.solve(lhs, rhs[..., None])[..., 0]
        turn = np.exp(1j * step[:, 0])
        new_t = turn * (t - centre) + centre + step[:, 1] + 1j * step[:, 2]
        moved = np.abs(step[:, 0]) + np.abs(step[:, 1] + 1j * step[:, 2]) / radius
        alpha[active], beta[active], shift[active] = turn * a, turn * b, new_t
        done[active] += 1
        active = active[moved > TOLERANCE]
        if not active.size:
            break
    return alpha, beta, shift, done


def rigid_search(
    samples: SectionSamples, *, max_rotation: float | None = None, step_deg: float = START_STEP_DEG
) -> RigidHypotheses:
    """Multi-start trimmed rigid ICP, all structures jointly, every start at once.

    Parameters
    ----------
    samples : SectionSamples
        From :func:`sample_sections`.
    max_rotation : float, optional
        Start only within this many degrees of no turn (every ``step_deg``,
        no turn included). Default: all round.
    step_deg : float, default: 10

    Returns
    -------
    RigidHypotheses
        One per start, sorted by cost.

    Notes
    -----
    Each start turns the fixed points about their centroid by its angle and
    puts that centroid on the moving one. An iteration maps the fixed points
    and looks up their nearest moving outline points, maps the moving points
    back and looks up their nearest fixed ones, keeps the closest 80 % of
    each structure's points in each set and fits the rigid motion to both sets of pairs in closed form
    (complex Kabsch: ``alpha = c / |c|``, ``c = sum conj(a - mean a) (b - mean b)``).
    The outline is matched to the outline, not points in order, so a piece
    of outline inserted between the sections only shifts the pairs near it.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    >>> shape = np.column_stack([40 * np.cos(t) + 8 * np.cos(2 * t), 25 * np.sin(t) + 5 * np.sin(3 * t)])
    >>> turned = shape @ np.array([[np.cos(1.0), np.sin(1.0)], [-np.sin(1.0), np.cos(1.0)]]) + [90, 10]
    >>> found = rigid_search(sample_sections([shape], [turned]))
    >>> round(float(found.rotation_deg[0]), 2), bool(found.cost[0] < 1e-3)
    (57.3, True)
    """
    angles = start_angles(max_rotation, step_deg)
    alpha0 = np.exp(1j * np.radians(angles))
    shift0 = samples.moving.points.mean() - alpha0 * samples.fixed.points.mean()
    alpha, _, shift, done = _icp(samples, alpha0, shift0, np.ones(len(angles), dtype=bool), MAX_ITERATIONS)
    cost = trimmed_cost(samples, alpha, shift)
    order = np.argsort(cost, kind="stable")
    return RigidHypotheses(
        start_deg=angles[order],
        alpha=alpha[order],
        shift=shift[order],
        rotation_deg=np.degrees(np.angle(alpha[order])),
        cost=cost[order],
        iterations=done[order],
    )


def _ratio(best: float, other: float, floor: float) -> float:
    """``1 - best / other`` in [0, 1], both raised to the cost ``floor`` the sampling resolves."""
    if not np.isfinite(other):
        return 1.0
    return float(np.clip(1.0 - (best + floor) / (other + floor), 0.0, 1.0))


def rotation_determinacy(
    samples: SectionSamples, alpha: complex, shift: complex, cost: float, others=(), beta: complex = 0.0
) -> float:
    """How well the outlines fix the turn of a placement: ``1 - cost / alternative`` in [0, 1].

    Parameters
    ----------
    samples : SectionSamples
    alpha, shift : complex
        The placement (fixed to moving) and its :func:`trimmed_cost` ``cost``.
    others : iterable of float
        Costs of other placements more than 10 degrees away (the search's
        other hypotheses, within the prior).
    beta : complex, default: 0
        The placement's anti-linear part (an affine fit: a compressed section).

    Returns
    -------
    float
        0 when something turned at least 10 degrees away fits as well (a
        circle, a symmetric outline: the rotation is not determined), near 1
        when everything turned that far fits far worse. The alternative is
        the best of ``others`` and of the placement turned 10 degrees either
        way about the mapped centroid with its translation re-fitted (the
        sharpness of the cost about its optimum).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> circle = np.column_stack([np.cos(t), np.sin(t)])
    >>> oval = circle * [2.0, 1.0] + np.column_stack([0.3 * np.cos(3 * t), 0 * t])
    >>> traced = circle + np.random.default_rng(0).normal(0, 0.01, circle.shape)  # a real tracing
    >>> s = sample_sections([circle], [traced])
    >>> rotation_determinacy(s, 1, 0, float(trimmed_cost(s, 1, 0)[0])) < 0.1
    True
    >>> s = sample_sections([oval], [oval])
    >>> rotation_determinacy(s, 1, 0, float(trimmed_cost(s, 1, 0)[0])) > 0.9
    True
    """
    turns = np.exp(1j * np.radians([-PROBE_TURN_DEG, PROBE_TURN_DEG]))
    middle = samples.fixed.points.mean()
    centre = alpha * middle + beta * np.conj(middle) + shift
    a, b = turns * alpha, turns * beta
    t = centre - a * middle - b * np.conj(middle)
    a, b, t, _ = _icp(samples, a, t, np.zeros(len(a), dtype=bool), SHIFT_ITERATIONS, b)
    alternative = min([float(trimmed_cost(samples, a, t, b).min()), *map(float, others)])
    return _ratio(cost, alternative, samples.resolution)


def translation_determinacy(
    samples: SectionSamples, alpha: complex, shift: complex, cost: float, beta: complex = 0.0
) -> float:
    """How well the outlines fix the shift of a placement: ``1 - cost / alternative`` in [0, 1].

    The alternative is the best of the placement (:func:`rotation_determinacy`'s
    arguments) shifted by a fifth of the section's RMS radius in 8
    directions (the rotation kept): near 0 when the outlines can slide (a
    long straight-sided outline whose ends are trimmed away), near 1 for
    any compact closed outline.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> circle = np.column_stack([np.cos(t), np.sin(t)])
    >>> s = sample_sections([circle], [circle])
    >>> translation_determinacy(s, 1, 0, float(trimmed_cost(s, 1, 0)[0])) > 0.9
    True
    """
    step = PROBE_SHIFT * samples.radius * float(_scale(np.array([alpha]), np.array([beta]))[0])
    directions = np.exp(2j * np.pi * np.arange(PROBE_DIRECTIONS) / PROBE_DIRECTIONS)
    costs = trimmed_cost(samples, np.full(PROBE_DIRECTIONS, alpha), shift + step * directions, beta)
    return _ratio(cost, float(costs.min()), samples.resolution)
