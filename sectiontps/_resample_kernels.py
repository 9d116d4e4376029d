"""The compiled resampling kernels of :mod:`sectiontps.resample` (numba; imported only when used).

Each fills one plane: per output row the source position is ``b + d * c``
in the column index ``c``. Integer planes are rounded to the nearest
integer, and clipped to ``[lo, hi]`` where a blend can overshoot. ``fastmath``
doubles the speed (no NaN can occur: coordinates are finite, values
numbers).

``warped`` takes the source positions of a lattice of output pixels, every
``step`` pixels, and interpolates them bilinearly in between (the
deformation path: the composed splines evaluated on the lattice only).

They live in their own module, defined at top level, so numba's on-disk
cache finds them again in the next process (closures miss it).
"""

import math

import numpy as np
from numba import njit, prange

__all__ = ["cubic", "linear", "nearest", "warped"]


@njit(inline="always")
def outside(x, y, w, h):
    return x < -0.5 or x > w - 0.5 or y < -0.5 or y > h - 0.5


@njit(inline="always")
def rounded(v, lo, hi, integer):
    if integer:
        return min(max(math.floor(v + 0.5), lo), hi)
    return v


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def linear(src, m, out, bg, lo, hi, integer):
    h, w = src.shape
    rows, cols = out.shape
    for r in prange(rows):
        bx, by = m[0, 1] * r + m[0, 2], m[1, 1] * r + m[1, 2]
        for c in range(cols):
            x, y = bx + m[0, 0] * c, by + m[1, 0] * c
            if outside(x, y, w, h):
                out[r, c] = bg
                continue
            v = linear_at(src, x, y, w, h)
            if integer and lo >= 0:  # a blend of unsigned values: no clip, truncation rounds
                out[r, c] = v + 0.5
            else:
                out[r, c] = rounded(v, lo, hi, integer)


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def nearest(src, m, out, bg, lo, hi, integer):
    h, w = src.shape
    rows, cols = out.shape
    for r in prange(rows):
        bx, by = m[0, 1] * r + m[0, 2], m[1, 1] * r + m[1, 2]
        for c in range(cols):
            x, y = bx + m[0, 0] * c, by + m[1, 0] * c
            if outside(x, y, w, h):
                out[r, c] = bg
                continue
            ix = min(max((math.floor(x + 0.5)), 0), w - 1)
            iy = min(max((math.floor(y + 0.5)), 0), h - 1)
            out[r, c] = src[iy, ix]


@njit(inline="always")
def keys(t, k):
    # Keys (1981) cubic convolution weights, a = -1/2, of taps -1, 0, 1, 2
    if k == 0:
        return ((-0.5 * t + 1.0) * t - 0.5) * t
    if k == 1:
        return (1.5 * t - 2.5) * t * t + 1.0
    if k == 2:
        return ((-1.5 * t + 2.0) * t + 0.5) * t
    return (0.5 * t - 0.5) * t * t


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def cubic(src, m, out, bg, lo, hi, integer):
    h, w = src.shape
    rows, cols = out.shape
    for r in prange(rows):
        bx, by = m[0, 1] * r + m[0, 2], m[1, 1] * r + m[1, 2]
        for c in range(cols):
            x, y = bx + m[0, 0] * c, by + m[1, 0] * c
            if outside(x, y, w, h):
                out[r, c] = bg
                continue
            out[r, c] = rounded(cubic_at(src, x, y, w, h), lo, hi, integer)


@njit(inline="always")
def linear_at(src, x, y, w, h):
    xf, yf = math.floor(x), math.floor(y)
    ix, iy = int(xf), int(yf)
    fx, fy = x - xf, y - yf
    x0, x1 = max(ix, 0), min(ix + 1, w - 1)
    y0, y1 = max(iy, 0), min(iy + 1, h - 1)
    a, b = np.float64(src[y0, x0]), np.float64(src[y0, x1])
    top = a + fx * (b - a)
    a, b = np.float64(src[y1, x0]), np.float64(src[y1, x1])
    return top + fy * (a + fx * (b - a) - top)


@njit(inline="always")
def cubic_at(src, x, y, w, h):
    xf, yf = math.floor(x), math.floor(y)
    fx, fy = x - xf, y - yf
    v = 0.0
    for a in range(4):
        yy = min(max(int(yf) + a - 1, 0), h - 1)
        line = 0.0
        for b in range(4):
            line += keys(fx, b) * src[yy, min(max(int(xf) + b - 1, 0), w - 1)]
        v += keys(fy, a) * line
    return v


@njit(parallel=True, nogil=True, fastmath=True, cache=True)
def warped(src, lx, ly, step, out, bg, lo, hi, integer, kind):
    """``kind`` 0 linear, 1 nearest, 2 cubic; ``lx``, ``ly`` the source positions of the lattice."""
    h, w = src.shape
    rows, cols = out.shape
    ni, nj = lx.shape
    inv = 1.0 / step
    for r in prange(rows):
        j0 = min(int(r * inv), ni - 2)
        fy = r * inv - j0
        bx = np.empty(nj)
        by = np.empty(nj)
        for j in range(nj):  # the lattice blended to this row
            bx[j] = lx[j0, j] + fy * (lx[j0 + 1, j] - lx[j0, j])
            by[j] = ly[j0, j] + fy * (ly[j0 + 1, j] - ly[j0, j])
        for c in range(cols):
            i0 = min(c // step, nj - 2)
            fx = c * inv - i0
            x = bx[i0] + fx * (bx[i0 + 1] - bx[i0])
            y = by[i0] + fx * (by[i0 + 1] - by[i0])
            if outside(x, y, w, h):
                out[r, c] = bg
                continue
            if kind == 1:
                ix = min(max((math.floor(x + 0.5)), 0), w - 1)
                iy = min(max((math.floor(y + 0.5)), 0), h - 1)
                out[r, c] = src[iy, ix]
            elif kind == 0:
                v = linear_at(src, x, y, w, h)
                if integer and lo >= 0:
                    out[r, c] = v + 0.5
                else:
                    out[r, c] = rounded(v, lo, hi, integer)
            else:
                out[r, c] = rounded(cubic_at(src, x, y, w, h), lo, hi, integer)
