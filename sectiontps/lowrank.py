"""A reduced-centre (low-rank, Nystrom) thin-plate spline for large landmark sets.

The dense fit of :mod:`sectiontps.tps` solves a ``2n + 4`` system with an
``n x n`` kernel: at n = 10,000 that is minutes of CPU and GBs of memory, at
50,000 an 18.6 GiB matrix. Here the same spline model is restricted to ``m``
centres ``c_j``, a subset of the fixed landmarks chosen by farthest-point
sampling, in the normalised coordinates of the dense fit (``docs/method.md``,
"Normalisation"):

.. math::

    f(x) = L x + a + \\sum_{j=1}^{m} w_j U(|x - c_j|)

with ``L`` a similarity ``[[c, -s], [s, c]]`` (or affine). The weights and the
linear part minimise the penalised least-squares functional

.. math::

    \\sum_i |f(p_i) - q_i|^2 + \\lambda \\sum_{k \\in \\{x, y\\}} w_k^T K_{mm} w_k

under the side conditions of the linear part at the centres (``C_m^T w = 0``:
the four similarity conditions, or the plain TPS's three per coordinate).
Both coordinates share ``theta``, so they are solved together, as in the
dense fit. Its stationarity conditions (``mu`` the multipliers of the side
conditions) are

.. math::

    \\begin{bmatrix} K_{nm}^T K_{nm} + \\lambda K_{mm} & K_{nm}^T C_n & C_m \\\\
    C_n^T K_{nm} & C_n^T C_n & 0 \\\\ C_m^T & 0 & 0 \\end{bmatrix}
    \\begin{bmatrix} w \\\\ \\theta \\\\ \\mu \\end{bmatrix} =
    \\begin{bmatrix} K_{nm}^T d \\\\ C_n^T d \\\\ 0 \\end{bmatrix}

(``K_nm`` block-diagonal over the two coordinates). With every landmark a
centre (m = n) the dense solution satisfies them with ``mu = 0``: the two
fits agree. Memory is ``O(n m)`` at most (``O(m^2)`` here: the landmarks are
visited in blocks of rows), time ``O(n m^2)``.

How it is solved. One pass over the landmarks accumulates
``G = K_nm^T K_nm`` (``dsyrk``) and ``K_nm^T [1, x, y, u, v]``. The
generalised eigenproblem ``K_mm V = G V diag(mu)`` (``V^T G V = I``) turns the
penalised block into ``diag(1 + lambda mu)`` for every lambda, so each lambda
of the generalised cross-validation grid costs a Schur complement of size
``2q`` (8 or 12) and ``O(m q)`` products. A second pass gives the residuals
and the 2 x 2 leverage block of every landmark, hence the leave-one-out
energy drops.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, blas, eigh

from .errors import RegistrationError
from .kernel import landmark_kernel

__all__ = [
    "DEFAULT_CENTRES",
    "LOWRANK_ABOVE",
    "LowRankFit",
    "dense_need",
    "farthest_point_centres",
    "fit_lowrank",
    "lowrank_need",
    "memory_budget",
    "plan_centres",
]

#: With ``centres="auto"`` the low-rank path is taken above this many
#: landmarks; at or below it the dense fit runs as before. The dense fit of
#: 5,000 landmarks takes about 30 s of CPU and 0.8 GiB (scaled from
#: bench/large.py's 10,000: 234 s, 3.2 GiB), the low-rank one 2 s and 0.3 GiB.
LOWRANK_ABOVE = 5000
#: Centres of the low-rank path under ``centres="auto"`` (bench/large.py,
#: docs/large.md: the spline's rigid part within 0.004 degrees and 0.003 %
#: of the object size of the dense one at 3,000 and 10,000 landmarks;
#: register at 50,000 in 9 s of CPU, 279 MiB peak).
DEFAULT_CENTRES = 1000
#: Fewest centres an explicit ``centres=m`` may ask for (more than the 6
#: side conditions of the affine part, with room to bend).
MIN_CENTRES = 16
#: Landmark rows per block of ``K_nm`` (16 MiB a block at m = 1000).
BLOCK_ROWS = 2048
#: Peak bytes of a dense ``register`` per landmark squared, rounded up
#: (bench/large.py: 3,255 MiB peak at n = 10,000, 456 MiB at 3,000, about
#: 32 bytes a pair beyond the interpreter's 200 MiB: the kernel, its
#: factors, the inverse of the leave-one-out drops, the GCV search's
#: tridiagonal form).
DENSE_BYTES_PER_PAIR = 40
#: CPU seconds of a dense ``register`` at 10,000 landmarks (bench/large.py:
#: 234 s; issue 13: 216 s); the time grows as n^3.
DENSE_SECONDS_AT_10000 = 234.0
#: ``m x m`` arrays the low-rank path holds at once (G, K_mm, V, eigh's work).
_SQUARES = 6
#: ``m x BLOCK_ROWS`` arrays it holds at once (kernel block, its scratch, V products).
_BLOCKS = 5
#: Doubles per landmark (normalised columns, residuals, leverage, drops).
_PER_LANDMARK = 24
#: Ridge added to G (relative to its mean diagonal) when it is not numerically
#: positive definite: centres whose kernel columns are (nearly) dependent.
_RIDGE = 1e-12
_SCHUR_COND_MAX = 1e12
_DEFAULT_BUDGET = 4 * 2**30

# theta = S^T [1, x, y] per coordinate: the linear part's design rows.
#   similarity theta = (a_x, a_y, s, c): u-row [1, 0, -y, x], v-row [0, 1, x, y]
#   affine theta = (a0x, a1x, a2x, a0y, a1y, a2y)
_SELECT = {
    "similarity": (
        np.array([[1, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0]], float),
        np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float),
    ),
    "affine": (np.eye(3, 6), np.eye(3, 6, 3)),
}


# --------------------------------------------------------------------------
# Budgets and the choice of path


def memory_budget() -> int:
    """Bytes a fit may allocate: half the physical memory, less under an address-space limit.

    Under ``RLIMIT_AS`` (a batch system, the fuzz harness) the headroom
    between the limit and what the process maps already is the budget when
    smaller.

    Returns
    -------
    int
        Bytes.

    Examples
    --------
    >>> memory_budget() > 0
    True
    """
    budget = _physical_half()
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/statm") as statm:
                mapped = int(statm.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            budget = min(budget, max(soft - mapped, 0))
    except (ImportError, OSError, ValueError, AttributeError):
        pass
    return int(budget)


@functools.lru_cache(maxsize=1)
def _physical_half() -> int:
    """Half the physical memory in bytes (asked once: it does not change while the process runs)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):  # not on every platform
        return _DEFAULT_BUDGET


def dense_need(n: int) -> tuple[float, float]:
    """The peak memory and rough CPU time of the dense fit of ``n`` landmarks.

    Parameters
    ----------
    n : int
        Landmark count.

    Returns
    -------
    bytes : float
        Peak memory, :data:`DENSE_BYTES_PER_PAIR` per landmark pair.
    seconds : float
        CPU time, growing as ``n^3`` from :data:`DENSE_SECONDS_AT_10000`.

    Examples
    --------
    >>> dense_need(10_000)  # 4 GB and four minutes
    (4000000000.0, 234.0)
    """
    return DENSE_BYTES_PER_PAIR * float(n) ** 2, DENSE_SECONDS_AT_10000 * (n / 1e4) ** 3


def lowrank_need(n: int, m: int) -> float:
    """The peak memory of the low-rank fit of ``n`` landmarks on ``m`` centres.

    Parameters
    ----------
    n : int
        Landmark count.
    m : int
        Centre count.

    Returns
    -------
    float
        Bytes.

    Examples
    --------
    >>> lowrank_need(50_000, 1000) < dense_need(50_000)[0] / 100
    True
    """
    return 8.0 * (_SQUARES * float(m) ** 2 + _BLOCKS * m * min(n, BLOCK_ROWS) + _PER_LANDMARK * n)


def plan_centres(n: int, centres="auto", *, budget: int | None = None) -> int | None:
    """How many centres to fit ``n`` landmarks on: None for the dense fit.

    Checks the memory the chosen path needs against ``budget`` (default:
    :func:`memory_budget`) before any work.

    Parameters
    ----------
    n : int
        Landmark count.
    centres : "auto", "all" or int
        ``"auto"``: the dense fit up to :data:`LOWRANK_ABOVE` landmarks,
        :data:`DEFAULT_CENTRES` centres above. ``"all"``: the dense fit
        whatever ``n``. An int ``m``: the low-rank path on ``m`` centres
        (the dense fit when ``m >= n``).
    budget : int, optional
        Bytes the fit may use (default: :func:`memory_budget`).

    Returns
    -------
    int or None
        The centre count, or None for the dense fit.

    Raises
    ------
    ValueError
        An unknown ``centres`` value, or a fit that would need more memory
        than the budget (the message says how much, roughly how long, and
        which option lowers it).

    Examples
    --------
    >>> plan_centres(300), plan_centres(50_000), plan_centres(50_000, 500)
    (None, 1000, 500)
    """
    m = _check_centres(centres)
    if m is None and centres == "auto" and n > LOWRANK_ABOVE:
        m = DEFAULT_CENTRES
    if m is not None and m >= n:
        m = None
    budget = memory_budget() if budget is None else budget
    if m is None:
        _check_dense(n, budget)
        return None
    need = lowrank_need(n, m)
    if need > budget:
        msg = (
            f"the low-rank thin-plate spline of {n:,} landmarks on centres={m} would need about "
            f"{_size(need)} of memory, more than the budget of {_size(budget)}; use fewer centres "
            f"(e.g. centres={DEFAULT_CENTRES}) or fewer landmarks"
        )
        raise ValueError(msg)
    return m


def _check_centres(centres) -> int | None:
    if isinstance(centres, str):
        if centres not in ("auto", "all"):
            msg = f"centres must be 'auto', 'all' or an integer >= {MIN_CENTRES}, got {centres!r}"
            raise ValueError(msg)
        return None
    if isinstance(centres, (bool, np.bool_)) or not isinstance(centres, (int, np.integer)):
        msg = f"centres must be 'auto', 'all' or an integer >= {MIN_CENTRES}, got {centres!r}"
        raise ValueError(msg)
    if centres < MIN_CENTRES:
        msg = f"centres must be 'auto', 'all' or an integer >= {MIN_CENTRES}, got {centres!r}"
        raise ValueError(msg)
    return int(centres)


def _check_dense(n: int, budget: int) -> None:
    need, seconds = dense_need(n)
    if need <= budget:
        return
    m = min(DEFAULT_CENTRES, max(MIN_CENTRES, n // 2))
    msg = (
        f"the dense thin-plate spline of {n:,} landmarks would need about {_size(need)} of memory "
        f"and roughly {_duration(seconds)} of CPU (an n x n kernel, O(n^3) to solve), more than "
        f"the budget of {_size(budget)}; use centres={m} (the low-rank path: about "
        f"{_size(lowrank_need(n, m))}), or subsample the landmarks"
    )
    raise ValueError(msg)


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{max(seconds, 1):.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.0f} h"
    return f"{seconds / 86400:.3g} days"


# --------------------------------------------------------------------------
# Centres


def farthest_point_centres(points, m: int) -> np.ndarray:
    """Indices of ``m`` of ``points`` spread over them by farthest-point sampling.

    Starts at the point nearest the centroid; each next centre is the point
    farthest from those chosen (ties: the lowest index), so the choice is
    deterministic and covers the landmarks evenly, outliers included.
    ``O(n m)`` time, ``O(n)`` memory.

    Parameters
    ----------
    points : (n, 2) array_like
        The fixed landmarks.
    m : int
        Centres wanted (all ``n`` when ``m >= n``).

    Returns
    -------
    ndarray of int
        ``min(m, n)`` row indices, in the order chosen.

    Examples
    --------
    >>> farthest_point_centres([[0, 0], [1, 0], [12, 0], [5, 0.1]], 2)
    array([3, 2])
    """
    p = np.asarray(points, dtype=float)
    n = len(p)
    m = min(int(m), n)
    x, y = np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])
    cx, cy = x.mean(), y.mean()
    first = int(np.argmin((x - cx) ** 2 + (y - cy) ** 2))
    chosen = np.empty(m, dtype=np.intp)
    nearest = np.full(n, np.inf)
    d, t = np.empty(n), np.empty(n)
    nxt = first
    for k in range(m):
        chosen[k] = nxt
        np.subtract(x, x[nxt], out=d)
        np.multiply(d, d, out=d)
        np.subtract(y, y[nxt], out=t)
        np.multiply(t, t, out=t)
        np.add(d, t, out=d)
        np.minimum(nearest, d, out=nearest)
        nxt = int(np.argmax(nearest))
    return chosen


def _cross_kernel(centres: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """``U(|c_j - p_i|)`` as an ``(m, b)`` array (centres by rows), as the dense kernel computes it."""
    d = np.subtract.outer(centres[:, 0], px)
    np.multiply(d, d, out=d)
    t = np.subtract.outer(centres[:, 1], py)
    np.multiply(t, t, out=t)
    np.add(d, t, out=d)
    np.maximum(d, 5e-324, out=t)
    np.log(t, out=t)
    np.multiply(d, t, out=d)
    d *= 0.5
    d += 0.0  # a centre on a landmark: 0 * log(tiny) = -0.0, make it +0
    return d


# --------------------------------------------------------------------------
# The reduced system


class _Reduced:
    """The kind- and lambda-independent part of the reduced problem, in the eigenbasis of ``(K_mm, G)``."""

    def __init__(self, columns: np.ndarray, m: int):
        self.columns = columns  # R = [1, x, y, u, v], normalised
        n = len(columns)
        x, y = columns[:, 1], columns[:, 2]
        self.index = farthest_point_centres(columns[:, 1:3], m)
        self.centres = np.column_stack([x[self.index], y[self.index]])
        cx, cy = self.centres[:, 0].copy(), self.centres[:, 1].copy()
        m = len(self.index)
        gram = np.zeros((m, m), order="F")
        projected = np.zeros((m, 5))
        for i0 in range(0, n, BLOCK_ROWS):
            rows = slice(i0, min(i0 + BLOCK_ROWS, n))
            kt = _cross_kernel(self.centres, x[rows], y[rows])
            gram = blas.dsyrk(1.0, kt.T, beta=1.0, c=gram, trans=1, lower=0, overwrite_c=1)
            projected += kt @ columns[rows]
        gram = np.triu(gram) + np.triu(gram, 1).T
        self.mu, self.vectors = _generalised_eigh(landmark_kernel(cx, cy), gram)
        vp = self.vectors.T @ projected
        self.kr3 = vp[:, :3]  # V^T K_mn [1, x, y]
        self.kd = vp[:, 3:5]  # V^T K_mn [u, v]
        ones = np.ones((m, 1))
        self.c3 = self.vectors.T @ np.hstack([ones, self.centres])  # V^T [1, x_c, y_c]
        r3, d = columns[:, :3], columns[:, 3:5]
        self.r3r3 = r3.T @ r3
        self.r3d = r3.T @ d
        self.dd = float(np.add.reduce(d * d, axis=None))

    def blocks(self, kind: str):
        """``F = [F_theta, F_mu]`` (2m, 2q), ``C_n^T C_n``, ``C_n^T d``, ``K^T d`` (2m,) for ``kind``."""
        sx, sy = _SELECT[kind]
        f_theta = np.vstack([self.kr3 @ sx, self.kr3 @ sy])
        f_mu = np.vstack([self.c3 @ sx, self.c3 @ sy])
        tt = sx.T @ self.r3r3 @ sx + sy.T @ self.r3r3 @ sy
        td = sx.T @ self.r3d[:, 0] + sy.T @ self.r3d[:, 1]
        return np.hstack([f_theta, f_mu]), tt, td, np.concatenate([self.kd[:, 0], self.kd[:, 1]])

    def solve(self, kind: str, lam: float) -> _Solution | None:
        """The stationary point at ``lam``; None where the system is singular there."""
        f, tt, td, kd = self.blocks(kind)
        q = len(tt)
        diag = np.tile(1.0 + lam * self.mu, 2)
        if np.abs(diag).min() <= 1e-8 * np.abs(diag).max():
            return None
        fd = f / diag[:, None]
        schur = -(f.T @ fd)
        schur[:q, :q] += tt
        singular = np.linalg.svd(schur, compute_uv=False)
        if not np.isfinite(singular).all() or not singular[0] <= _SCHUR_COND_MAX * singular[-1]:
            return None
        rhs = -(fd.T @ kd)
        rhs[:q] += td
        theta_mu = np.linalg.solve(schur, rhs)
        a = (kd - f @ theta_mu) / diag
        theta = theta_mu[:q]
        fitted_theta = f[:, :q] @ theta
        rss = self.dd - 2 * (a @ kd + theta @ td) + a @ a + 2 * a @ fitted_theta + theta @ tt @ theta
        mu2 = np.tile(self.mu, 2)
        spread = ((f @ np.linalg.inv(schur)) * f).sum(axis=1)
        trace = len(diag) - lam * float(np.add.reduce(mu2 * (1 / diag + spread / diag**2)))
        return _Solution(kind, float(lam), a, theta, diag, f, schur, max(float(rss), 0.0), trace)

    def gcv(self, kind: str, lambdas) -> np.ndarray:
        """``GCV(lambda) = 2n RSS / (2n - trace S)^2`` (the dense fit's score, on the reduced problem)."""
        two_n = 2 * len(self.columns)
        scores = np.full(len(lambdas), np.inf)
        for k, lam in enumerate(lambdas):
            sol = self.solve(kind, float(lam))
            if sol is not None and two_n - sol.trace > 0:
                scores[k] = two_n * sol.rss / (two_n - sol.trace) ** 2
        return scores

    def smoothing(self, kind: str, grid) -> float:
        """The lambda of ``grid`` (refined locally as the dense fit does) that minimises GCV."""
        grid = np.asarray(grid, dtype=float)
        scores = self.gcv(kind, grid)
        if not np.isfinite(scores).any():
            msg = "generalised cross-validation found no regular smoothing value on its grid (low-rank fit)"
            raise RegistrationError(msg)
        best = int(np.argmin(scores))
        fine = np.geomspace(grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)], 9)
        return float(fine[int(np.argmin(self.gcv(kind, fine)))])


@dataclass(frozen=True)
class _Solution:
    kind: str
    smoothing: float
    a: np.ndarray  # (2m,) eigenbasis weights, x then y
    theta: np.ndarray  # (q,)
    diag: np.ndarray  # (2m,) 1 + lambda mu
    f: np.ndarray  # (2m, 2q)
    schur: np.ndarray  # (2q, 2q)
    rss: float
    trace: float

    def linear(self) -> tuple[np.ndarray, np.ndarray]:
        """``L`` and the offset, normalised frame."""
        t = self.theta
        if self.kind == "similarity":
            ax, ay, sn, cs = t
            return np.array([[cs, -sn], [sn, cs]]), np.array([ax, ay])
        return np.array([[t[1], t[2]], [t[4], t[5]]]), np.array([t[0], t[3]])


def _generalised_eigh(kmm: np.ndarray, gram: np.ndarray):
    """``K_mm V = G V diag(mu)`` with ``V^T G V = I``; a tiny ridge on G if it is not positive definite."""
    ridge = 0.0
    scale = float(np.trace(gram)) / len(gram)
    for _ in range(4):
        try:
            g = gram if ridge == 0 else gram + ridge * scale * np.eye(len(gram))
            return eigh(kmm, g, driver="gvd", check_finite=False)
        except LinAlgError:
            ridge = _RIDGE if ridge == 0 else ridge * 1e3
    msg = "the low-rank thin-plate spline system is singular: the centres' kernel columns are dependent"
    raise RegistrationError(msg)


# --------------------------------------------------------------------------
# Public fit


@dataclass(frozen=True)
class LowRankFit:
    """A low-rank spline with its diagnostics (internal to sectiontps).

    Attributes
    ----------
    spline : ThinPlateSpline
        Its ``landmarks`` are the centres (caller's units), ``weights`` theirs.
    drops : ndarray, shape (n,)
        Leave-one-out drop of the penalised functional per landmark,
        ``(8 pi / lambda) e_i^T ((I - H)_ii)^-1 e_i`` with ``e_i`` the
        residual and ``H_ii`` the 2 x 2 leverage block: the dense fit's
        drop when every landmark is a centre (``8 pi e^T (I - H)^-1 e`` at
        ``lambda = 0``).
    residuals : ndarray, shape (n, 2)
        ``q_i - f(p_i)``, caller's units.
    centre_index : ndarray of int, shape (m,)
        Rows of the fixed landmarks that are centres.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> fixed = rng.uniform(0, 100, (400, 2))
    >>> fit = fit_lowrank(fixed, fixed + (2.0, 1.0), "similarity", 0.0, 40)
    >>> fit.centre_index.shape, fit.drops.shape, bool(np.abs(fit.residuals).max() < 1e-6)
    ((40,), (400,), True)
    """

    spline: object
    drops: np.ndarray
    residuals: np.ndarray
    centre_index: np.ndarray


class LowRankFitter:
    """Fits of both linear parts on one reduced system (built once, ``O(n m^2)``)."""

    def __init__(self, fixed: np.ndarray, moving: np.ndarray, m: int):
        from .tps import normalise

        self.fixed = fixed
        self.norm = normalise(fixed, moving)
        self.system = _Reduced(self.norm.columns, m)

    def smoothing(self, kind: str, smoothing) -> float:
        """``smoothing`` as a number: GCV on the reduced problem for ``"auto"``."""
        if smoothing == "auto":
            from .tps import GCV_GRID

            return self.system.smoothing(kind, GCV_GRID)
        return float(smoothing)

    def solve(self, kind: str, lam: float) -> _Solution:
        sol = self.system.solve(kind, lam)
        if sol is None:
            msg = (
                f"the low-rank thin-plate spline system for these {len(self.fixed)} landmarks is singular "
                f"at smoothing {lam:g}; try another smoothing value"
            )
            raise RegistrationError(msg)
        return sol

    def spline(self, sol: _Solution):
        """The :class:`~sectiontps.tps.ThinPlateSpline` of a solution (centres as its landmarks)."""
        from .tps import _spline

        m = len(self.system.index)
        weights = np.column_stack([self.system.vectors @ sol.a[:m], self.system.vectors @ sol.a[m:]])
        quad = float(np.add.reduce(np.tile(self.system.mu, 2) * sol.a * sol.a))
        lin, off = sol.linear()
        centres = self.fixed[self.system.index]
        return _spline(self.norm, centres, sol.kind, sol.smoothing, quad, weights, lin, off)

    def fit(self, kind: str, lam: float) -> LowRankFit:
        """The fit of ``kind`` at ``lam`` with its residuals and leave-one-out drops (one more pass)."""
        from .tps import _drop_from_blocks

        sol = self.solve(kind, lam)
        residuals, gxx, gxy, gyy = self._residuals_and_leverage(sol)
        drops = _drop_from_blocks(residuals, gxx, gxy, gyy)
        if lam > 0:
            drops = drops / lam
        return LowRankFit(self.spline(sol), drops, residuals * self.norm.radius, self.system.index.copy())

    def _residuals_and_leverage(self, sol: _Solution):
        """Normalised residuals and the blocks of ``I - H`` per landmark, in blocks of rows."""
        system, columns = self.system, self.norm.columns
        n, m = len(columns), len(system.index)
        sx, sy = _SELECT[sol.kind]
        q = len(sol.theta)
        schur_inv = np.linalg.inv(sol.schur)
        inv_diag = 1.0 / sol.diag[:m]
        weights = np.column_stack([sol.a[:m], sol.a[m:]])
        residuals = np.empty((n, 2))
        g = np.empty((3, n))
        x, y = columns[:, 1], columns[:, 2]
        for i0 in range(0, n, BLOCK_ROWS):
            rows = slice(i0, min(i0 + BLOCK_ROWS, n))
            basis = _cross_kernel(system.centres, x[rows], y[rows]).T @ system.vectors  # K_bm V
            r3 = columns[rows, :3]
            tx, ty = r3 @ sx, r3 @ sy
            fitted = basis @ weights + np.column_stack([tx @ sol.theta, ty @ sol.theta])
            residuals[rows] = columns[rows, 3:5] - fitted
            scaled = basis * inv_diag
            own = np.add.reduce(scaled * basis, axis=1)
            zeros = np.zeros((len(r3), q))
            zx = scaled @ sol.f[:m] - np.hstack([tx, zeros])
            zy = scaled @ sol.f[m:] - np.hstack([ty, zeros])
            zx_s = zx @ schur_inv
            g[0, rows] = 1.0 - own - (zx_s * zx).sum(axis=1)
            g[1, rows] = -(zx_s * zy).sum(axis=1)
            g[2, rows] = 1.0 - own - ((zy @ schur_inv) * zy).sum(axis=1)
        return residuals, g[0], g[1], g[2]


def fit_lowrank(fixed, moving, kind: str, smoothing, m: int) -> LowRankFit:
    """Fit the low-rank spline of ``kind`` on ``m`` centres (``smoothing`` a number or ``"auto"``).

    Parameters
    ----------
    fixed, moving : (n, 2) ndarray of float
        Checked landmark pairs (:func:`sectiontps.landmarks.as_landmark_pairs`).
    kind : {"similarity", "affine"}
        The linear part.
    smoothing : float or "auto"
        ``lambda`` (0 interpolates the centres as far as ``m`` allows), or
        chosen by generalised cross-validation.
    m : int
        Centres (:func:`farthest_point_centres`).

    Returns
    -------
    LowRankFit

    Examples
    --------
    A smooth bend of 6,000 scattered landmarks, turned 20 degrees, on 300 centres:

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> fixed = rng.uniform(0, 100, (6000, 2))
    >>> turn = np.deg2rad(20)
    >>> rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    >>> moving = fixed @ rot.T + 0.5 * np.sin(fixed / 17)
    >>> fit = fit_lowrank(fixed, moving, "similarity", "auto", 300)
    >>> fit.spline.weights.shape, bool(np.abs(fit.residuals).max() < 0.01)
    ((300, 2), True)
    """
    from .tps import _blas_threads

    with _blas_threads(len(fixed), spectral=True):
        fitter = LowRankFitter(fixed, moving, m)
        return fitter.fit(kind, fitter.smoothing(kind, smoothing))


def fit_with_choice(fixed, moving, options: dict) -> tuple[LowRankFit, float, str]:
    """:func:`sectiontps.registration._fit_with_choice` on the low-rank path.

    The plain (affine) fit measures the anisotropy and, under
    ``smoothing="auto"``, chooses lambda; the similarity fit shares its
    reduced system and lambda, as the dense path shares ``K``.
    """
    from .registration import ANISOTROPY_AFFINE, anisotropy
    from .tps import _blas_threads

    with _blas_threads(len(fixed), spectral=True):
        fitter = LowRankFitter(fixed, moving, options["centres"])
        lam = fitter.smoothing("affine", options["smoothing"])
        affine = fitter.solve("affine", lam)
        lin = affine.linear()[0]
        aniso = anisotropy(lin)
        kind = options["linear"]
        if kind == "auto":
            folds = np.linalg.det(lin) <= 0
            kind = "affine" if aniso > ANISOTROPY_AFFINE and not folds else "similarity"
        return fitter.fit(kind, lam), aniso, kind
