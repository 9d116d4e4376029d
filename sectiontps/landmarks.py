"""Checking landmark pairs where they enter: shapes, values, degeneracies."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .contours import as_contour
from .errors import RegistrationError
from .validation import as_real_array, power_of_two_scale

__all__ = ["as_landmark_pairs"]

# Relative to the landmarks' extent: closer than this counts as the same point,
# flatter than this (smallest / largest singular value) counts as a line.
DUPLICATE_TOLERANCE = 1e-9
COLLINEAR_TOLERANCE = 1e-8
# Slack on the x-gap pre-test of the duplicate check, so that rounding in a
# difference can never hide a pair the tree would find.
_GAP_MARGIN = 1.0 + 1e-6


def as_landmark_pairs(fixed, moving, *, minimum: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Check two arrays of corresponding landmarks; return them as float64 ``(n, 2)`` arrays.

    Row ``i`` of ``fixed`` corresponds to row ``i`` of ``moving``. Lists and
    integer arrays are accepted; a constant third column (the section's z)
    is dropped. A C-contiguous float64 ``(n, 2)`` input is returned as it is
    (not copied); nothing here or downstream writes to it.

    Raises
    ------
    ValueError
        Wrong shapes, different lengths, fewer than ``minimum`` pairs, NaN or
        infinite values, a third coordinate that is not constant; values that
        are not real numbers (strings, complex values with an imaginary part,
        objects, ragged lists).
    RegistrationError
        Duplicate fixed or moving landmarks (their indices are named),
        collinear fixed or moving landmarks, a mirrored correspondence.

    Notes
    -----
    Every test is relative to the landmarks' extent, and the spread and
    mirror tests run on the centred sets divided by a power of two near
    their magnitude (exact), so coordinates in any units float64 holds
    (1e-300 ... 1e300) get the same verdict.
    """
    f = _as_points(fixed, "fixed landmarks")
    m = _as_points(moving, "moving landmarks")
    if len(f) != len(m):
        msg = f"fixed and moving landmarks differ in number: {len(f)} fixed, {len(m)} moving"
        raise ValueError(msg)
    if len(f) < minimum:
        msg = f"at least {minimum} landmark pairs are needed, got {len(f)}"
        raise ValueError(msg)
    _check_duplicates(f, "fixed")
    _check_duplicates(m, "moving")
    # Both sets centred side by side: one product gives the spread of each
    # and the cross-covariance the mirror test needs. Each set divided by a
    # power of two near its size (exact), the product neither overflows nor
    # underflows whatever the units.
    # (Once before centring, so that the mean cannot overflow, once after.)
    scale_f, scale_m = power_of_two_scale(f), power_of_two_scale(m)
    both = np.concatenate([f / scale_f, m / scale_m], axis=1)
    both -= np.add.reduce(both, axis=0) / len(both)
    again_f, again_m = power_of_two_scale(both[:, :2]), power_of_two_scale(both[:, 2:])
    both[:, :2] /= again_f
    both[:, 2:] /= again_m
    scale_f, scale_m = scale_f * again_f, scale_m * again_m
    gram = both.T @ both
    _check_spread(both[:, :2], gram[:2, :2], "fixed")
    _check_spread(both[:, 2:], gram[2:, 2:], "moving")
    _check_mirror(both[:, :2], both[:, 2:], gram[:2, 2:], scale_m / scale_f)
    return f, m


def _as_points(points, name: str) -> np.ndarray:
    # The common case, a finite float (n, 2) array, in four cheap calls;
    # everything else (a z column, bad shapes or values and their messages)
    # goes through as_contour.
    arr = as_real_array(points, name)
    if arr.ndim == 2 and arr.shape[1] == 2 and np.isfinite(arr).all():
        return np.ascontiguousarray(arr)
    return as_contour(points, name=name, minimum=1)


def distinct_mask(points: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the first of every group of points that :func:`as_landmark_pairs` takes as one.

    For correspondences found on outlines (two samples projected onto one
    corner of the other outline), so that they can be fitted: the
    duplicates after the first are left out.
    """
    points = np.asarray(points, dtype=float)
    keep = np.ones(len(points), dtype=bool)
    if len(points) < 2:
        return keep
    unit = power_of_two_scale(points)
    scaled = points / unit
    extent = float(np.max(np.ptp(scaled, axis=0))) or max(float(np.max(np.abs(scaled))), np.finfo(float).tiny)
    for i, j in sorted(cKDTree(scaled).query_pairs(DUPLICATE_TOLERANCE * extent)):
        if keep[i]:
            keep[j] = False
    return keep


def _check_duplicates(points: np.ndarray, which: str) -> None:
    with np.errstate(over="ignore"):
        extent = float(np.max(np.maximum.reduce(points, axis=0) - np.minimum.reduce(points, axis=0)))
    if not np.isfinite(extent):  # beyond the float range only as a difference: work halved (exact)
        points = points / 2
        extent = float(np.max(np.maximum.reduce(points, axis=0) - np.minimum.reduce(points, axis=0)))
    if not extent:  # every point the same (the spread test names it), or one point
        extent = max(float(np.max(np.abs(points))), np.finfo(float).tiny)
    radius = DUPLICATE_TOLERANCE * extent
    # Two points within ``radius`` are within it in x, and then so are two
    # neighbours in x order: when no x gap is that small (the usual case)
    # there are no duplicates and the tree is not needed.
    gaps = np.diff(np.sort(points[:, 0]))
    if not (gaps <= _GAP_MARGIN * radius).any():
        return
    unit = power_of_two_scale(points)  # exact; squared distances cannot overflow or underflow
    pairs = cKDTree(points / unit).query_pairs(radius / unit)
    if pairs:
        groups = sorted(pairs)[:10]
        shown = "; ".join(f"{i} and {j}" for i, j in groups)
        more = f" (and {len(pairs) - 10} more pairs)" if len(pairs) > 10 else ""
        msg = f"duplicate {which} landmarks at indices {shown}{more}: each landmark must be distinct"
        raise RegistrationError(msg)


def _singular_values(centred: np.ndarray, gram: np.ndarray) -> tuple[float, float]:
    """Singular values of a centred ``(n, 2)`` array, largest first, without an SVD.

    ``gram = centred^T centred``. ``s0 s1 = |u| |v - (u.v / u.u) u|`` (u the
    longer column) is accurate to ``eps s0^2`` in absolute terms, where
    ``s0^2 s1^2 = det(gram)`` would lose half the digits;
    ``s0^2 + s1^2 = trace(gram)``.
    """
    aa, bb, ab = float(gram[0, 0]), float(gram[1, 1]), float(gram[0, 1])
    first = aa >= bb
    uu = aa if first else bb
    if uu == 0:
        return 0.0, 0.0
    u, v = (centred[:, 0], centred[:, 1]) if first else (centred[:, 1], centred[:, 0])
    perp = v - (ab / uu) * u
    area = np.sqrt(uu * float(perp @ perp))
    total = aa + bb
    s0 = np.sqrt(0.5 * (total + np.sqrt(max(total * total - 4 * area * area, 0.0))))
    return float(s0), float(area / s0)


def _check_spread(centred: np.ndarray, gram: np.ndarray, which: str) -> None:
    s0, s1 = _singular_values(centred, gram)
    if s0 == 0 or s1 <= COLLINEAR_TOLERANCE * s0:
        msg = (
            f"all {which} landmarks are collinear (or coincide): a plane transform is not "
            "determined by points on one line"
        )
        raise RegistrationError(msg)


def _check_mirror(pf: np.ndarray, pm: np.ndarray, cross: np.ndarray, ratio: float = 1.0) -> None:
    # The least-squares affine map between the (centred) sets is
    # (pf^T pf)^-1 pf^T pm; pf^T pf is positive definite (not collinear), so
    # its determinant has the sign of det(pf^T pm) = det(cross). Negative means
    # the correspondence is a reflection, which no rotation describes.
    (c00, c01), (c10, c11) = cross.tolist()
    if c00 * c11 - c01 * c10 >= 0:
        return
    linear, *_ = np.linalg.lstsq(pf, pm, rcond=None)
    det = np.linalg.det(linear)
    if det < 0:
        with np.errstate(over="ignore", under="ignore"):
            det = det * ratio * ratio
        msg = (
            "the moving landmarks are a mirror image of the fixed ones (the best affine map "
            f"between them has determinant {det:.3g} < 0): the section may be flipped over; "
            "flip it (or reverse the landmark correspondence) before registering"
        )
        raise RegistrationError(msg)
