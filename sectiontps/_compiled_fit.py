"""The small dense fit of :func:`sectiontps.fit_tps` in two compiled steps (numba, issue 15).

At section sizes (tens to hundreds of landmarks) a fit is mostly fixed
costs: some sixty numpy and LAPACK calls of a microsecond or more each
around a factorisation that takes ten. With numba installed,
:func:`prepare` runs the landmark checks and the normalisation in one
compiled call and :func:`finish` everything after the factorisation (the
Gram matrix, the Schur complement on the linear part, the weights, the
energy, the spline in the caller's units) in another; the kernel matrix and
the factorisation stay what :mod:`sectiontps.tps` uses.

Neither step decides anything by itself. :func:`prepare` answers "fine"
only where the batched checks (``landmarks._checked_arrays``) pass with a
margin, and :func:`finish` only where the Schur complement is clearly
regular; everything else (a bad input, its message, a borderline verdict,
a singular system) goes through the plain path of ``tps.fit_tps``, which
decides as before. The compiled functions are cached on disk
(``cache=True``), like those of :mod:`sectiontps.kernel`: the first fit in
a fresh environment compiles them (once: 9 s on this project's 2-core
machine at load 1.5, 19 s at load 3), later processes load them in a
fraction of a second.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from . import kernel as _kernel
from .landmarks import _GAP_MARGIN, COLLINEAR_TOLERANCE, DUPLICATE_TOLERANCE

#: Verdicts this close (relatively) to a threshold of the checks or of the
#: Schur complement's condition are left to the plain path: the compiled
#: arithmetic may round differently from numpy's.
_MARGIN = 1e-3
#: The checks' thresholds, passed to :func:`_py_prepare` at every call: numba
#: would freeze globals of another module into its disk cache, which does not
#: notice when they change (it watches this file only).
LIMITS = np.array([DUPLICATE_TOLERANCE, _GAP_MARGIN, COLLINEAR_TOLERANCE])

#: An estimate of :func:`_py_lu_rcond` lets the compiled fit go on only when
#: it is this factor above ``tps._RCOND_MIN``; below, the plain path's
#: ``tps._Factor`` decides with LAPACK's ``gecon``.
RCOND_CLEAR = 100.0

_COMPILED: list = []
_COMPILING = threading.Lock()
# The compiled helpers, filled in by steps() (the functions below call them by these names).
_nb_power_of_two = None
_nb_block_sum = None
_nb_pairwise_sum = None
_nb_spread_clear = None
_nb_clearly_regular = None
_nb_solve_small = None
_nb_lu_solve = None
_nb_first_largest = None
_nb_checks = None
_nb_normalised = None


def steps():
    """``(kernels, prepare, finish, lu_rcond)``, or None without numba or with ``SECTIONTPS_NO_NUMBA`` set.

    ``kernels``: :mod:`sectiontps.kernel`'s, whose ``matrix`` builds ``K``.
    """
    kernels = _kernel._numba_kernels()  # also honours SECTIONTPS_NO_NUMBA, read every call
    if kernels is None:
        return None
    if not _COMPILED:
        with _COMPILING:
            if not _COMPILED:
                import numba

                jit = numba.njit(cache=True, nogil=True, error_model="numpy")
                g = globals()
                g["_nb_power_of_two"] = jit(_power_of_two)
                g["_nb_block_sum"] = jit(_block_sum)
                g["_nb_pairwise_sum"] = jit(_pairwise_sum)
                g["_nb_spread_clear"] = jit(_spread_clear)
                g["_nb_clearly_regular"] = jit(_clearly_regular)
                g["_nb_solve_small"] = jit(_solve_small)
                # The estimate may reassociate its sums (that vectorises the transposed
                # solves: 25 against 32 us at n = 100); nothing else here may.
                estimate = numba.njit(
                    cache=True, nogil=True, error_model="numpy", fastmath={"reassoc", "contract", "arcp"}
                )
                g["_nb_lu_solve"] = estimate(_lu_solve)
                g["_nb_first_largest"] = jit(_first_largest)
                g["_nb_checks"] = jit(_checks)
                g["_nb_normalised"] = jit(_normalised)
                _COMPILED.append((jit(_py_prepare), jit(_py_finish), estimate(_py_lu_rcond)))
    return kernels, *_COMPILED[0]


def _power_of_two(largest):
    # landmarks._power_of_two: a power of two near ``largest`` (> 0, finite), 1.0 otherwise.
    if not largest or not math.isfinite(largest):
        return 1.0
    return math.ldexp(1.0, math.frexp(largest)[1] - 1)


def _spread_clear(u0, u1, aa, bb, ab, collinear):
    """landmarks._spread_ok with a margin: 1 clearly spread, 0 too close to call (or collinear)."""
    if aa >= bb:
        uu, u, v = aa, u0, u1
    else:
        uu, u, v = bb, u1, u0
    if uu == 0:
        return 0
    c = ab / uu
    pp = 0.0
    for i in range(u.shape[0]):
        d = v[i] - c * u[i]
        pp += d * d
    area = math.sqrt(uu * pp)
    total = aa + bb
    s0 = math.sqrt(0.5 * (total + math.sqrt(max(total * total - 4 * area * area, 0.0))))
    if s0 == 0:
        return 0
    s1 = area / s0
    return 1 if s1 > (1 + _MARGIN) * collinear * s0 else 0


def _clearly_regular(s, cond_max):
    """Whether the 2-norm condition of the small square ``s`` is clearly below ``cond_max``.

    Its singular values by one-sided (Hestenes) Jacobi: the columns of a
    copy are rotated until they are orthogonal, and their norms are the
    singular values, to high relative accuracy. No verdict (False) without
    convergence in 30 sweeps, which does not happen in practice.
    """
    a = s.copy()
    size = a.shape[0]
    for _ in range(30):
        rotated = False
        for i in range(size - 1):
            for j in range(i + 1, size):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for k in range(size):
                    alpha += a[k, i] * a[k, i]
                    beta += a[k, j] * a[k, j]
                    gamma += a[k, i] * a[k, j]
                if abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for k in range(size):
                    ai = a[k, i]
                    aj = a[k, j]
                    a[k, i] = c * ai - sn * aj
                    a[k, j] = sn * ai + c * aj
        if not rotated:
            largest = 0.0
            smallest = math.inf
            for j in range(size):
                norm = 0.0
                for k in range(size):
                    norm += a[k, j] * a[k, j]
                norm = math.sqrt(norm)
                largest = max(largest, norm)
                smallest = min(smallest, norm)
            return smallest > 0 and largest <= _MARGIN * cond_max * smallest
    return False


def _solve_small(s, rhs):
    """``s^-1 rhs`` by Gaussian elimination with partial pivoting (what LAPACK ``gesv`` computes).

    For a small ``s`` known to be regular (:func:`_clearly_regular`).
    """
    a = s.copy()
    b = rhs.copy()
    size = a.shape[0]
    width = b.shape[1]
    for col in range(size):
        pivot = col
        for row in range(col + 1, size):
            if abs(a[row, col]) > abs(a[pivot, col]):
                pivot = row
        if pivot != col:
            for k in range(size):
                a[col, k], a[pivot, k] = a[pivot, k], a[col, k]
            for k in range(width):
                b[col, k], b[pivot, k] = b[pivot, k], b[col, k]
        for row in range(col + 1, size):
            factor = a[row, col] / a[col, col]
            for k in range(col + 1, size):
                a[row, k] -= factor * a[col, k]
            for k in range(width):
                b[row, k] -= factor * b[col, k]
    for col in range(size - 1, -1, -1):
        for k in range(width):
            acc = b[col, k]
            for j in range(col + 1, size):
                acc -= a[col, j] * b[j, k]
            b[col, k] = acc / a[col, col]
    return b


def _block_sum(a, start, count):
    """numpy's sum of up to 128 contiguous values: eight running sums (plain below eight values)."""
    if count < 8:
        res = 0.0
        for i in range(start, start + count):
            res += a[i]
        return res
    r = a[start : start + 8].copy()
    i = 8
    while i < count - (count % 8):
        for k in range(8):
            r[k] += a[start + i + k]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < count:
        res += a[start + i]
        i += 1
    return res


def _pairwise_sum(a):
    """``numpy.add.reduce(a)`` for a contiguous float64 ``a``, to the bit.

    numpy's pairwise summation: blocks of up to 128 values
    (:func:`_block_sum`), halves (at a multiple of eight) above, added as
    numpy's recursion adds them; here with an explicit stack (numba's disk
    cache does not hold recursive functions safely).
    """
    starts = np.empty(64, np.int64)
    counts = np.empty(64, np.int64)
    right = np.zeros(64, np.bool_)  # the frame's left half is summed, in ``left``
    left = np.empty(64)
    top = 0
    starts[0] = 0
    counts[0] = a.shape[0]
    right[0] = False
    while True:
        if counts[top] > 128:  # split: the left half first
            half = counts[top] // 2
            half -= half % 8
            starts[top + 1] = starts[top]
            counts[top + 1] = half
            right[top + 1] = False
            top += 1
            continue
        value = _nb_block_sum(a, starts[top], counts[top])
        while True:  # hand the value up
            if top == 0:
                return value
            top -= 1
            if not right[top]:  # a left half: keep it, sum the right half
                right[top] = True
                left[top] = value
                half = counts[top] // 2
                half -= half % 8
                starts[top + 1] = starts[top] + half
                counts[top + 1] = counts[top] - half
                right[top + 1] = False
                top += 1
                break
            value = left[top] + value


def _checks(f, m, limits):
    """:func:`_py_prepare`'s checks: ``(ok, scale_f, scale_m, units)``, ``units`` the landmarks divided
    by their powers of two (``(n, 4)``: fixed x, y, moving x, y); ``ok`` 0 when a check fails or is too
    close to call."""
    n = f.shape[0]
    fail = (0, 1.0, 1.0, np.empty((0, 4)))
    hi = np.empty(4)
    lo = np.empty(4)
    for k in range(2):
        hi[k] = lo[k] = f[0, k]
        hi[2 + k] = lo[2 + k] = m[0, k]
    for i in range(n):
        for k in range(2):
            a = f[i, k]
            b = m[i, k]
            if not (math.isfinite(a) and math.isfinite(b)):
                return fail
            hi[k] = max(hi[k], a)
            lo[k] = min(lo[k], a)
            hi[2 + k] = max(hi[2 + k], b)
            lo[2 + k] = min(lo[2 + k], b)
    extent_f = max(hi[0] - lo[0], hi[1] - lo[1])
    extent_m = max(hi[2] - lo[2], hi[3] - lo[3])
    if not (0 < extent_f < math.inf and 0 < extent_m < math.inf):
        return fail
    # The duplicate check's x-gap pre-test: exact arithmetic, the same verdict as numpy's.
    xs_f = np.sort(f[:, 0])
    xs_m = np.sort(m[:, 0])
    gap_f = math.inf
    gap_m = math.inf
    for i in range(n - 1):
        gap_f = min(gap_f, xs_f[i + 1] - xs_f[i])
        gap_m = min(gap_m, xs_m[i + 1] - xs_m[i])
    duplicate, gap_margin, collinear = limits[0], limits[1], limits[2]
    if gap_f <= gap_margin * (duplicate * extent_f) or gap_m <= gap_margin * (duplicate * extent_m):
        return fail
    scale_f = _nb_power_of_two(max(max(hi[0], hi[1]), max(-lo[0], -lo[1])))
    scale_m = _nb_power_of_two(max(max(hi[2], hi[3]), max(-lo[2], -lo[3])))
    # Spread and mirror tests on both sets centred, each over two powers of two (exact).
    both = np.empty((n, 4))
    mean = np.zeros(4)
    for i in range(n):
        both[i, 0] = f[i, 0] / scale_f
        both[i, 1] = f[i, 1] / scale_f
        both[i, 2] = m[i, 0] / scale_m
        both[i, 3] = m[i, 1] / scale_m
        for k in range(4):
            mean[k] += both[i, k]
    units = both.copy()  # the landmarks in units, for the normalisation below
    size = np.zeros(4)
    for k in range(4):
        mean[k] /= n
    for i in range(n):
        for k in range(4):
            both[i, k] -= mean[k]
            size[k] = max(size[k], abs(both[i, k]))
    again_f = _nb_power_of_two(max(size[0], size[1]))
    again_m = _nb_power_of_two(max(size[2], size[3]))
    gram = np.zeros((4, 4))
    for i in range(n):
        both[i, 0] /= again_f
        both[i, 1] /= again_f
        both[i, 2] /= again_m
        both[i, 3] /= again_m
        for a in range(4):
            for b in range(a, 4):
                gram[a, b] += both[i, a] * both[i, b]
    if not _nb_spread_clear(both[:, 0], both[:, 1], gram[0, 0], gram[1, 1], gram[0, 1], collinear):
        return fail
    if not _nb_spread_clear(both[:, 2], both[:, 3], gram[2, 2], gram[3, 3], gram[2, 3], collinear):
        return fail
    # _check_mirror's test, det(cross) < 0 refused: here only a clearly positive one passes.
    p = gram[0, 2] * gram[1, 3]
    q = gram[0, 3] * gram[1, 2]
    if not p - q > _MARGIN * (abs(p) + abs(q)):
        return fail
    return (1, scale_f, scale_m, units)


def _normalised(units, origin, moving_origin, columns, xy):
    """:func:`_py_prepare`'s normalisation of ``units`` (:func:`_checks`): ``(radius, kernel_bound)``,
    ``origin``, ``moving_origin``, ``columns``, ``xy`` written."""
    n = units.shape[0]
    # tps.normalise of the landmarks in units (division by a power of two: exact).
    origin[:] = 0.0
    moving_origin[:] = 0.0
    for i in range(n):
        origin[0] += units[i, 0]
        origin[1] += units[i, 1]
        moving_origin[0] += units[i, 2]
        moving_origin[1] += units[i, 3]
    for k in range(2):  # (scalar loops: numba compiles array arithmetic slowly)
        origin[k] /= n
        moving_origin[k] /= n
    # The sums in numpy's order, so that the normalisation has normalise's bits: the
    # centroids row by row (a reduction over the outer axis), the squared radii pairwise.
    square = np.empty(n)
    for i in range(n):
        cx = units[i, 0] - origin[0]
        cy = units[i, 1] - origin[1]
        square[i] = cx * cx + cy * cy
    radius = math.sqrt(_nb_pairwise_sum(square) / n)
    farthest = 0.0
    for i in range(n):
        xy[0, i] = (units[i, 0] - origin[0]) / radius
        xy[1, i] = (units[i, 1] - origin[1]) / radius
        farthest = max(farthest, xy[0, i] * xy[0, i] + xy[1, i] * xy[1, i])
        columns[i, 0] = 1.0
        columns[i, 1] = xy[0, i]
        columns[i, 2] = xy[1, i]
        columns[i, 3] = (units[i, 2] - moving_origin[0]) / radius
        columns[i, 4] = (units[i, 3] - moving_origin[1]) / radius
    # |p_i - p_j|^2 <= 4 max |p|^2 =: d; |U| = |r^2 log r^2| / 2 is at most 1 / (2e)
    # for r^2 <= 1 and grows with r^2 beyond; the factor covers rounding.
    d = 4.0 * farthest
    bound = max(0.5 / math.e, 0.5 * d * math.log(d)) if d > 1.0 else 0.5 / math.e
    return radius, (1.0 + 1e-6) * bound




def _py_prepare(f, m, origin, moving_origin, columns, xy, limits):
    """The checks of ``landmarks._checked_arrays`` and ``tps.normalise`` of ``f / scale_f, m / scale_m``.

    ``f``, ``m``: C-contiguous float64 ``(n, 2)``, ``n >= 2``. Returns ``(ok,
    scale_f, scale_m, radius, kernel_bound)``; ``ok`` is 0 when any check
    fails or is too close to call (the rest is then meaningless), and
    ``kernel_bound`` is at least the largest ``|U(|p_i - p_j|)|`` of the
    normalised landmarks. Written: ``origin``, ``moving_origin`` (2,), the
    centroids; ``columns`` (n, 5), ``R = [1, x, y, u, v]``; ``xy`` (2, n),
    contiguous copies of its normalised ``x``, ``y``. ``limits``: :data:`LIMITS`.
    """
    ok, scale_f, scale_m, units = _nb_checks(f, m, limits)
    if not ok:
        return (0, 1.0, 1.0, 1.0, 1.0)
    radius, bound = _nb_normalised(units, origin, moving_origin, columns, xy)
    return (1, scale_f, scale_m, radius, bound)


def _py_finish(
    columns, solved, similarity, smoothing, origin, moving_origin, radius, unit_f, unit_m,
    weights, linear, offset, cond_max,
):
    """``tps._fit`` after the factorisation, and ``tps.spline_in_units``.

    ``solved``: ``X = (K + lambda I)^-1 R``; ``origin``, ``moving_origin``,
    ``radius``: from :func:`_py_prepare`. Writes ``weights`` (n, 2),
    ``linear`` (2, 2) and ``offset`` (2,) in the caller's units, and
    ``origin`` too (in place), and returns ``(ok, energy)``; ``ok`` is 0
    when the Schur complement is not finite or not clearly regular (then
    the plain path decides, and ``origin`` is as it was). ``cond_max``:
    ``tps._SCHUR_COND_MAX``.
    """
    n = columns.shape[0]
    gram = np.zeros((5, 5))
    for a in range(5):
        for b in range(5):
            acc = 0.0
            for i in range(n):
                acc += columns[i, a] * solved[i, b]
            gram[a, b] = acc
    alpha = np.zeros((5, 2))
    alpha[3, 0] = 1.0
    alpha[4, 1] = 1.0
    off = np.empty(2)
    fail = (0, 0.0)
    if similarity:
        # S = E_A^T G E_A + E_B^T G E_B and E_A^T G e_u + E_B^T G e_v (tps._linear_part),
        # with A = [1, 0, -y, x] and B = [0, 1, x, y] as selections of R = [1, x, y, u, v].
        s = np.empty((4, 4))
        s[0, 0] = gram[0, 0]
        s[0, 1] = 0.0
        s[0, 2] = -gram[0, 2]
        s[0, 3] = gram[0, 1]
        s[1, 0] = 0.0
        s[1, 1] = gram[0, 0]
        s[1, 2] = gram[0, 1]
        s[1, 3] = gram[0, 2]
        s[2, 0] = -gram[2, 0]
        s[2, 1] = gram[1, 0]
        s[2, 2] = gram[2, 2] + gram[1, 1]
        s[2, 3] = -gram[2, 1] + gram[1, 2]
        s[3, 0] = gram[1, 0]
        s[3, 1] = gram[2, 0]
        s[3, 2] = -gram[1, 2] + gram[2, 1]
        s[3, 3] = gram[1, 1] + gram[2, 2]
        rhs = np.empty((4, 1))
        rhs[0, 0] = gram[0, 3]
        rhs[1, 0] = gram[0, 4]
        rhs[2, 0] = -gram[2, 3] + gram[1, 4]
        rhs[3, 0] = gram[1, 3] + gram[2, 4]
    else:
        s = gram[:3, :3].copy()
        rhs = gram[:3, 3:5].copy()
    for a in range(s.shape[0]):
        for b in range(s.shape[1]):
            if not math.isfinite(s[a, b]):
                return fail
    if not _nb_clearly_regular(s, cond_max):
        return fail
    coef = _nb_solve_small(s, rhs)
    if similarity:
        ax, ay, sn, cs = coef[0, 0], coef[1, 0], coef[2, 0], coef[3, 0]
        alpha[0, 0], alpha[0, 1] = -ax, -ay
        alpha[1, 0], alpha[1, 1] = -cs, -sn
        alpha[2, 0], alpha[2, 1] = sn, -cs
        linear[0, 0], linear[0, 1], linear[1, 0], linear[1, 1] = cs, -sn, sn, cs
        off[0], off[1] = ax, ay
    else:
        for a in range(3):
            alpha[a, 0] = -coef[a, 0]
            alpha[a, 1] = -coef[a, 1]
        linear[0, 0], linear[0, 1] = coef[1, 0], coef[2, 0]
        linear[1, 0], linear[1, 1] = coef[1, 1], coef[2, 1]
        off[0], off[1] = coef[0, 0], coef[0, 1]
    # w = X alpha; (K + lambda I) w = R alpha, so w^T K w = w . (R alpha) - lambda |w|^2.
    ratio = unit_m / unit_f
    quad = 0.0
    penalty = 0.0
    for i in range(n):
        for k in range(2):
            w = 0.0
            r = 0.0
            for a in range(5):
                w += solved[i, a] * alpha[a, k]
                r += columns[i, a] * alpha[a, k]
            quad += w * r
            penalty += w * w
            weights[i, k] = w * ratio
    if smoothing:
        quad -= smoothing * penalty
    for k in range(2):
        # tps._spline's moving_origin - linear @ origin + radius * off, then in the caller's units.
        moved = linear[k, 0] * origin[0] + linear[k, 1] * origin[1]
        offset[k] = (moving_origin[k] - moved + radius * off[k]) * unit_m
    for k in range(2):
        linear[k, 0] *= ratio
        linear[k, 1] *= ratio
        origin[k] *= unit_f
    return (1, 8 * math.pi * quad * ratio * ratio)


def _py_lu_rcond(lu, anorm):
    """LAPACK ``gecon``'s estimate of the reciprocal 1-norm condition from ``getrf``'s factors.

    The same algorithm: Higham's ``lacn2`` (Hager's method, at most five
    iterations, then the alternating-sign test vector) on solves with
    ``L U`` and its transpose, here plain triangular solves where ``gecon``
    calls the scaled ``latrs``. ``lu``: the factors, Fortran order; ``anorm``:
    the 1-norm of the matrix (or a bound on it). Returns -1.0 where a solve
    overflows (LAPACK's own estimate must decide).
    """
    n = lu.shape[0]
    x = np.full(n, 1.0 / n)
    _nb_lu_solve(lu, x, False)
    if n == 1:
        est = abs(x[0])
    else:
        est = 0.0
        for i in range(n):
            est += abs(x[i])
        sign = np.empty(n)
        for i in range(n):
            sign[i] = 1.0 if x[i] >= 0 else -1.0
            x[i] = sign[i]
        _nb_lu_solve(lu, x, True)
        j = _nb_first_largest(x)
        iteration = 2
        while True:
            x[:] = 0.0
            x[j] = 1.0
            _nb_lu_solve(lu, x, False)
            estold = est
            est = 0.0
            for i in range(n):
                est += abs(x[i])
            repeated = True
            for i in range(n):
                if (1.0 if x[i] >= 0 else -1.0) != sign[i]:
                    repeated = False
                    break
            if repeated or est <= estold:
                break
            for i in range(n):
                sign[i] = 1.0 if x[i] >= 0 else -1.0
                x[i] = sign[i]
            _nb_lu_solve(lu, x, True)
            jlast = j
            j = _nb_first_largest(x)
            if x[jlast] != abs(x[j]) and iteration < 5:
                iteration += 1
                continue
            break
        alternating = 1.0
        for i in range(n):
            x[i] = alternating * (1.0 + i / (n - 1))
            alternating = -alternating
        _nb_lu_solve(lu, x, False)
        temp = 0.0
        for i in range(n):
            temp += abs(x[i])
        temp = 2.0 * (temp / (3 * n))
        est = max(est, temp)
    if not math.isfinite(est):
        return -1.0
    return (1.0 / est) / anorm if est != 0 else 0.0


def _lu_solve(lu, x, transpose):
    """``x <- (L U)^-1 x`` or ``(L U)^-T x`` in place (``L`` unit lower, ``U`` upper, one array)."""
    n = lu.shape[0]
    if not transpose:
        for j in range(n):
            xj = x[j]
            for i in range(j + 1, n):
                x[i] -= lu[i, j] * xj
        for j in range(n - 1, -1, -1):
            x[j] /= lu[j, j]
            xj = x[j]
            for i in range(j):
                x[i] -= lu[i, j] * xj
    else:
        for j in range(n):
            acc = x[j]
            for i in range(j):
                acc -= lu[i, j] * x[i]
            x[j] = acc / lu[j, j]
        for j in range(n - 1, -1, -1):
            acc = x[j]
            for i in range(j + 1, n):
                acc -= lu[i, j] * x[i]
            x[j] = acc


def _first_largest(x):
    """The first index of the largest ``|x_i|`` (BLAS ``idamax``)."""
    best = 0
    for i in range(1, x.shape[0]):
        if abs(x[i]) > abs(x[best]):
            best = i
    return best
