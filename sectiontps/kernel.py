"""The thin-plate spline kernel ``U(r) = r^2 log r``: matrices and sums.

Two public functions, both float64 throughout:

- :func:`kernel_matrix` builds ``K_ij = U(|p_i - p_j|)`` for a fit.
- :func:`kernel_apply` evaluates ``sum_j U(|x_i - c_j|) W_jk`` for many points
  without ever holding an ``m x n`` array.

Each has two implementations with the same results (to a few ulp per kernel
value): a numpy one that works everywhere, and a compiled one used when the
optional dependency numba is installed. numba is imported lazily, on the first
call, so ``import sectiontps`` stays fast and numpy/scipy-only; setting the
environment variable ``SECTIONTPS_NO_NUMBA=1`` forces the numpy path (read at
every call, so tests can cover both). The compiled functions are cached on
disk by numba (``cache=True``): the first call in a fresh environment pays a
one-off compilation of a few seconds, later processes load them in
milliseconds.
"""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

__all__ = ["backend", "kernel_apply", "kernel_matrix"]

# The numpy path works on blocks of points whose two scratch arrays of
# distances hold 2**15 doubles each (256 KiB, L2-resident): measured at
# n = 1000, 32-point blocks beat 131-point ones (2**17 doubles) by 1.3x and
# 262-point ones by 1.6x; blocks of 10^5 points are 3x slower (docs/method.md#numerical-traps).
_BLOCK_DOUBLES = 2**15
_MIN_BLOCK_POINTS = 16
# The compiled path keeps a block's coordinates and sums in L1 instead.
_NUMBA_BLOCK_POINTS = 256
_MATRIX_ROWS = 16  # rows of K per parallel task
# Below this many (point, landmark) pairs (~2 ms on one core) both paths stay
# on the calling thread: waking worker threads costs ~10 ms when the other
# core is busy (measured: a 200-landmark K went from 0.05 to 12 ms in numba).
_PARALLEL_MIN_PAIRS = 2**21
# With all |coordinates| below this, r^2 < 1e300 and U(r) is finite.
_SAFE_COORDINATE = 1e149
# log() of the smallest subnormal is finite, so clamping r^2 there makes
# U(0) = 0 * finite = 0 exactly while every representable r^2 > 0 is unchanged.
_SMALLEST_SUBNORMAL = 5e-324


def backend() -> str:
    """Name the implementation the next call will use.

    Returns
    -------
    str
        ``"numba"`` when numba is installed and ``SECTIONTPS_NO_NUMBA`` is not
        set to a true value, otherwise ``"numpy"``.

    Examples
    --------
    >>> backend() in ("numba", "numpy")
    True
    """
    return "numba" if _numba_kernels() is not None else "numpy"


def kernel_matrix(points) -> np.ndarray:
    """Thin-plate spline kernel matrix of a landmark set.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Landmark coordinates (any real dtype; computed in float64).

    Returns
    -------
    numpy.ndarray, shape (n, n), float64
        ``K_ij = U(|p_i - p_j|)``, exactly symmetric with a zero diagonal.

    Raises
    ------
    ValueError
        If ``points`` is not a finite real ``(n, 2)`` array.

    Notes
    -----
    .. math::

        U(r) = r^2 \\log r = \\tfrac12 r^2 \\log r^2, \\qquad U(0) = 0.

    The squared distance is formed from coordinate differences (not from
    ``|p|^2 + |q|^2 - 2 p.q``, which loses all digits for close points), and
    ``U`` is evaluated from ``r^2`` directly, so no square root is taken.

    Examples
    --------
    >>> K = kernel_matrix([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> K.shape
    (3, 3)
    >>> bool(K[0, 2] == 4.0 * np.log(2.0)), float(K[0, 1]), float(K[1, 1])
    (True, 0.0, 0.0)
    """
    p = _check_points(points, "points")
    n = p.shape[0]
    out = np.empty((n, n))
    if n == 0:
        return out
    _fill_matrix(p[:, 0].copy(), p[:, 1].copy(), out)
    # |p_i - p_j|^2 <= 8 max|p|^2: below the bound U cannot overflow, and the
    # full scan of n^2 values (13 ms at n = 3000) is skipped.
    if np.abs(p).max() < _SAFE_COORDINATE:
        return out
    return _check_finite(out, "kernel_matrix", "landmark coordinates")


def landmark_kernel(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`kernel_matrix` of points already checked, given as two coordinate columns.

    For the fit, whose normalised landmarks are finite and bounded by
    construction (``|p| <= sqrt(n)``, so ``U`` cannot overflow): the checks
    and copies of :func:`kernel_matrix` would be a third of its cost at
    n = 31.

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,), float64
        Contiguous (or not: then copied) finite coordinates.

    Returns
    -------
    numpy.ndarray, shape (n, n), float64
        The same values as ``kernel_matrix(np.column_stack([x, y]))``.
    """
    out = np.empty((len(x), len(x)))
    if len(x):
        _fill_matrix(np.ascontiguousarray(x), np.ascontiguousarray(y), out)
    return out


def _fill_matrix(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    kernels = _numba_kernels()
    if kernels is not None:
        kernels.matrix(x, y, out)
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is the callers' to report
            _matrix_numpy(x, y, out)


def kernel_apply(points, centres, weights, *, out=None) -> np.ndarray:
    """Weighted sum of kernel values at many points, in bounded memory.

    Parameters
    ----------
    points : array_like, shape (m, 2)
        Where to evaluate.
    centres : array_like, shape (n, 2)
        Kernel centres (the landmarks).
    weights : array_like, shape (n, k)
        One column of weights per output component.
    out : numpy.ndarray, shape (m, k), float64, optional
        C-contiguous array to write the result into (overwritten).

    Returns
    -------
    numpy.ndarray, shape (m, k), float64
        ``out_ik = sum_j U(|x_i - c_j|) W_jk`` (``out`` itself if given).

    Raises
    ------
    ValueError
        On shapes that do not match, non-finite or non-real input, an
        unusable ``out``, or coordinates so large that the sum overflows.

    Notes
    -----
    .. math::

        s_{ik} = \\sum_{j=1}^{n} U(\\lVert x_i - c_j \\rVert) W_{jk},
        \\qquad U(r) = \\tfrac12 r^2 \\log r^2,\\ U(0) = 0.

    Points are processed in blocks: the numpy path forms an L2-sized
    ``b x n`` block of kernel values (``b = max(16, 2^15 / n)``) and
    multiplies it by ``W``; the numba path loops over landmarks for an
    L1-resident block of 256 points with an inlined, vectorisable logarithm
    (exponent/mantissa split and a minimax ``atanh`` series, within 2.6 ulp).
    Problems above ``2^21`` pairs use one thread per core. Extra memory is a
    few MiB whatever ``m``.
    A point on a centre contributes exactly ``U(0) = 0``; squared distances
    that underflow to subnormal numbers or zero are handled exactly.

    Examples
    --------
    >>> c = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> w = np.array([[1.0], [2.0]])
    >>> s = kernel_apply([[0.0, 0.0], [0.0, 1.0]], c, w)
    >>> s.shape
    (2, 1)
    >>> float(s[0, 0]), bool(np.isclose(s[1, 0], 2.0 * np.log(2.0)))
    (0.0, True)
    """
    x = _check_points(points, "points")
    c = _check_points(centres, "centres")
    w = _check_weights(weights, c.shape[0])
    m, k = x.shape[0], w.shape[1]
    out = _check_out(out, (m, k))
    if m == 0 or k == 0:
        return out
    if c.shape[0] == 0:
        out[...] = 0.0
        return out
    kernels = _numba_kernels()
    if kernels is not None:
        kernels.apply(x, c[:, 0].copy(), c[:, 1].copy(), w, out, _NUMBA_BLOCK_POINTS)
    else:
        _apply_numpy(x, c, w, out)
    return _check_finite(out, "kernel_apply", "point or centre coordinates (or weights)")


# --- input checks ---------------------------------------------------------


def _as_real(a, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype.kind not in "iuf":
        msg = f"{name} must hold real numbers, got dtype {arr.dtype}"
        raise ValueError(msg)
    return np.ascontiguousarray(arr, dtype=np.float64)


def _check_points(a, name: str) -> np.ndarray:
    arr = _as_real(a, name)
    if arr.ndim != 2 or arr.shape[1] != 2:
        msg = f"{name} must have shape (count, 2), got {arr.shape}"
        raise ValueError(msg)
    _reject_nonfinite(arr, name)
    return arr


def _check_weights(a, n: int) -> np.ndarray:
    arr = _as_real(a, "weights")
    if arr.ndim != 2 or arr.shape[0] != n:
        msg = f"weights must have shape (n, k) with n = {n} centres, got {arr.shape}"
        raise ValueError(msg)
    _reject_nonfinite(arr, "weights")
    return arr


def _reject_nonfinite(arr: np.ndarray, name: str) -> None:
    finite = np.isfinite(arr)
    if not finite.all():
        rows = np.flatnonzero(~finite.reshape(arr.shape[0], -1).all(axis=1))
        msg = f"{name} has NaN or infinite values in rows {rows[:10].tolist()}"
        if rows.size > 10:
            msg += f" and {rows.size - 10} more"
        raise ValueError(msg)


def _check_out(out, shape: tuple[int, int]) -> np.ndarray:
    if out is None:
        return np.empty(shape)
    if not isinstance(out, np.ndarray):
        msg = f"out must be a numpy array, got {type(out).__name__}"
        raise ValueError(msg)
    if out.shape != shape or out.dtype != np.float64:
        msg = f"out must be float64 with shape {shape}, got {out.dtype} {out.shape}"
        raise ValueError(msg)
    if not (out.flags.c_contiguous and out.flags.writeable):
        msg = "out must be C-contiguous and writeable"
        raise ValueError(msg)
    return out


def _check_finite(result: np.ndarray, func: str, what: str) -> np.ndarray:
    # Only reachable with coordinates near 1e150 or weights near 1e300; never
    # hand back inf or NaN.
    if not np.isfinite(result).all():
        rows = np.flatnonzero(~np.isfinite(result).reshape(result.shape[0], -1).all(axis=1))
        msg = (
            f"{func} overflowed in rows {rows[:10].tolist()}: the {what} are too "
            "large; normalise them first"
        )
        raise ValueError(msg)
    return result


# --- numpy path -----------------------------------------------------------


def _block_points(n: int) -> int:
    return max(_MIN_BLOCK_POINTS, _BLOCK_DOUBLES // max(n, 1))


def _r2_log_r2(px, py, cx, cy, d: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Overwrite ``d`` with ``r^2 log r^2`` (= 2 U) for points (px, py) x centres.

    ``px, py`` are ``(b, 1)`` columns, ``cx, cy`` contiguous ``(n,)`` rows;
    ``t`` is scratch of ``d``'s shape. Two arrays only, so that a block stays
    in L2 (six passes over it, the log the costliest).
    """
    np.subtract(px, cx, out=d)
    np.multiply(d, d, out=d)
    np.subtract(py, cy, out=t)
    np.multiply(t, t, out=t)
    np.add(d, t, out=d)
    np.maximum(d, _SMALLEST_SUBNORMAL, out=t)
    np.log(t, out=t)
    np.multiply(d, t, out=d)
    return d


def _matrix_numpy(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    n = x.shape[0]
    b = min(n, _block_points(n))
    tmp = np.empty((b, n))
    for i0 in range(0, n, b):
        i1 = min(i0 + b, n)
        rows = out[i0:i1]
        _r2_log_r2(x[i0:i1, None], y[i0:i1, None], x, y, rows, tmp[: i1 - i0])
        rows *= 0.5
        rows += 0.0  # coincident points: r2 log r2 = 0 * -744 = -0.0, make it +0


def _apply_numpy(x: np.ndarray, c: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    m, n = x.shape[0], c.shape[0]
    b = _block_points(n)
    half_w = 0.5 * w  # exact (a power of two), saves a pass over each block
    cx, cy = c[:, 0].copy(), c[:, 1].copy()  # contiguous rows: SIMD loops
    starts = range(0, m, b)
    # Threads only pay for themselves on large problems (see _PARALLEL_MIN_PAIRS).
    workers = min(_cpu_count(), len(starts)) if m * n >= _PARALLEL_MIN_PAIRS else 1

    def run(first_block: int) -> None:
        # Each worker owns its scratch; ufuncs and matmul release the GIL.
        # (errstate is per thread: overflow is reported by the caller.)
        d = np.empty((b, n))
        t = np.empty((b, n))
        with np.errstate(over="ignore", invalid="ignore"):
            for i0 in starts[first_block::workers]:
                i1 = min(i0 + b, m)
                r = i1 - i0
                block = _r2_log_r2(x[i0:i1, 0, None], x[i0:i1, 1, None], cx, cy, d[:r], t[:r])
                np.matmul(block, half_w, out=out[i0:i1])

    if workers <= 1:
        run(0)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for future in [pool.submit(run, i) for i in range(workers)]:
            future.result()


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# --- numba path -----------------------------------------------------------
#
# The functions below are plain Python at import time. _numba_kernels() jits
# them on first use; they call each other through the module globals _nb_*,
# which it fills in, so that numba's on-disk cache (keyed by module and
# qualified name) works and nothing imports numba unless it is used.

# log(2)/2 in two parts (fdlibm's ln2_hi, ln2_lo, halved): the high part has
# 32 trailing zero bits, so e * _LN2_HALF_HI is exact for every exponent.
_LN2_HALF_HI = 0.5 * 6.93147180369123816490e-01
_LN2_HALF_LO = 0.5 * 1.90821492927058770002e-10
_SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # bit pattern of sqrt(1/2)
_MANTISSA_BITS = 52
_TWO54 = 2.0**54  # lifts subnormal r^2 into the normal range
_TINY = 2.2250738585072014e-308  # smallest normal double
# atanh(s) = s + s z (c0 + c1 z + ... + c6 z^6), z = s^2, |s| <= 0.1716: the
# minimax coefficients of fdlibm's e_log.c (Lg1..Lg7, halved), error < 2^-58.
_ATANH = (
    0.5 * 6.666666666666735130e-01,
    0.5 * 3.999999999940941908e-01,
    0.5 * 2.857142874366239149e-01,
    0.5 * 2.222219843214978396e-01,
    0.5 * 1.818357216161805012e-01,
    0.5 * 1.531383769920937332e-01,
    0.5 * 1.479819860511658591e-01,
)

_nb_as_int = None
_nb_as_float = None
_nb_u = None
_nb_matrix_rows = None
_nb_apply_block = None
_nb_prange = range


def _py_u(r2):
    """``U = 0.5 r2 log(r2)`` with an inlined log, from ``r2 >= 0``.

    ``r2 = 2^e m`` with ``m`` in ``[sqrt(1/2), sqrt(2))`` (found by integer
    arithmetic on the bit pattern, so it vectorises), then
    ``log r2 = e log 2 + 2 atanh((m - 1) / (m + 1))``.
    """
    small = r2 < _TINY
    x = r2 * _TWO54 if small else r2
    shift = -54 if small else 0
    bits = _nb_as_int(x)
    e = (bits - _SQRT_HALF_BITS) >> _MANTISSA_BITS
    mant = _nb_as_float(bits - (e << _MANTISSA_BITS))
    s = (mant - 1.0) / (mant + 1.0)
    z = s * s
    q = _ATANH[6]
    q = q * z + _ATANH[5]
    q = q * z + _ATANH[4]
    q = q * z + _ATANH[3]
    q = q * z + _ATANH[2]
    q = q * z + _ATANH[1]
    q = q * z + _ATANH[0]
    ee = e + shift
    # Keeping s exact and e log(2)/2 in two parts holds the error near 1 ulp
    # where the two terms cancel (r2 just below 1/sqrt(2)).
    return r2 * (ee * _LN2_HALF_HI + (s + (ee * _LN2_HALF_LO + s * (z * q))))


def _py_matrix_rows(x, y, out, i0, i1):
    n = x.shape[0]
    for i in range(i0, i1):
        xi = x[i]
        yi = y[i]
        for j in range(n):
            dx = xi - x[j]
            dy = yi - y[j]
            # + 0.0 turns the -0.0 of coincident points (0 * negative) into +0.
            out[i, j] = _nb_u(dx * dx + dy * dy) + 0.0


def _py_matrix_serial(x, y, out):
    _nb_matrix_rows(x, y, out, 0, x.shape[0])


def _py_matrix_parallel(x, y, out):
    n = x.shape[0]
    for blk in _nb_prange((n + _MATRIX_ROWS - 1) // _MATRIX_ROWS):
        i0 = blk * _MATRIX_ROWS
        _nb_matrix_rows(x, y, out, i0, min(i0 + _MATRIX_ROWS, n))


def _py_apply_block(points, cx, cy, w, out, i0, block):
    m = points.shape[0]
    n = cx.shape[0]
    k = w.shape[1]
    b = min(block, m - i0)
    px = np.empty(block)
    py = np.empty(block)
    u = np.empty(block)
    acc = np.zeros((k, block))
    for i in range(b):
        px[i] = points[i0 + i, 0]
        py[i] = points[i0 + i, 1]
    if k == 2:
        # The spline's case: both sums fused, no u store.
        for j in range(n):
            cxj = cx[j]
            cyj = cy[j]
            w0 = w[j, 0]
            w1 = w[j, 1]
            for i in range(b):
                dx = px[i] - cxj
                dy = py[i] - cyj
                uij = _nb_u(dx * dx + dy * dy)
                acc[0, i] += uij * w0
                acc[1, i] += uij * w1
    else:
        for j in range(n):
            cxj = cx[j]
            cyj = cy[j]
            for i in range(b):
                dx = px[i] - cxj
                dy = py[i] - cyj
                u[i] = _nb_u(dx * dx + dy * dy)
            for kk in range(k):
                wjk = w[j, kk]
                for i in range(b):
                    acc[kk, i] += u[i] * wjk
    for i in range(b):
        for kk in range(k):
            out[i0 + i, kk] = acc[kk, i]


def _py_apply_serial(points, cx, cy, w, out, block):
    for i0 in range(0, points.shape[0], block):
        _nb_apply_block(points, cx, cy, w, out, i0, block)


def _py_apply_parallel(points, cx, cy, w, out, block):
    for blk in _nb_prange((points.shape[0] + block - 1) // block):
        _nb_apply_block(points, cx, cy, w, out, blk * block, block)


@dataclass(frozen=True)
class _Kernels:
    matrix_serial: Callable
    matrix_parallel: Callable
    apply_serial: Callable
    apply_parallel: Callable
    chunksize: Callable  # numba.parallel_chunksize

    def matrix(self, x, y, out):
        if x.shape[0] ** 2 < _PARALLEL_MIN_PAIRS:
            self.matrix_serial(x, y, out)
            return
        with _PARALLEL_LAUNCH, self.chunksize(1):
            self.matrix_parallel(x, y, out)

    def apply(self, points, cx, cy, w, out, block):
        if points.shape[0] * cx.shape[0] < _PARALLEL_MIN_PAIRS:
            self.apply_serial(points, cx, cy, w, out, block)
            return
        with _PARALLEL_LAUNCH, self.chunksize(1):
            self.apply_parallel(points, cx, cy, w, out, block)


_COMPILED: list[_Kernels] = []
_COMPILING = threading.Lock()
# numba's "workqueue" threading layer (the one left when neither TBB nor
# OpenMP is available) aborts the process when two Python threads launch
# parallel kernels at once; a launch already uses every core, so taking turns
# costs nothing.
_PARALLEL_LAUNCH = threading.Lock()


def _numba_kernels() -> _Kernels | None:
    """The jitted kernels, or None when numba is absent or disabled."""
    if os.environ.get("SECTIONTPS_NO_NUMBA", "").strip().lower() in ("1", "true", "yes", "on"):
        return None
    if not _COMPILED:
        try:
            import numba  # noqa: F401  (optional dependency)
        except ImportError:
            return None
        with _COMPILING:  # two threads must not fill in the _nb_* globals at once
            if not _COMPILED:
                _COMPILED.append(_build_numba())
    return _COMPILED[0]


def _build_numba() -> _Kernels:
    import numba
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def as_int(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.IntType(64))

        return types.int64(types.float64), codegen

    @intrinsic
    def as_float(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.DoubleType())

        return types.float64(types.int64), codegen

    # No nnan/ninf: an overflow must stay inf so that _check_finite sees it.
    # No reassoc: it would fold the split log(2) back together, and the loops
    # vectorise over points without it (no reductions). No nsz: it would drop
    # the + 0.0 that gives coincident points +0 rather than -0.
    flags = {"arcp", "contract", "afn"}
    g = globals()
    g["_nb_as_int"] = as_int
    g["_nb_as_float"] = as_float
    g["_nb_prange"] = numba.prange
    # error_model="numpy": no ZeroDivisionError branch, which would stop the
    # loops from vectorising.
    jit = functools.partial(numba.njit, fastmath=flags, cache=True, error_model="numpy")
    g["_nb_u"] = jit(inline="always")(_py_u)
    g["_nb_matrix_rows"] = jit(_py_matrix_rows)
    g["_nb_apply_block"] = jit(_py_apply_block)
    parallel = jit(parallel=True, nogil=True)
    return _Kernels(
        matrix_serial=jit(nogil=True)(_py_matrix_serial),
        matrix_parallel=parallel(_py_matrix_parallel),
        apply_serial=jit(nogil=True)(_py_apply_serial),
        apply_parallel=parallel(_py_apply_parallel),
        chunksize=numba.parallel_chunksize,
    )
