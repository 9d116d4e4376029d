"""Checking landmark pairs where they enter: shapes, values, degeneracies."""

from __future__ import annotations

import math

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
    return checked_pairs(fixed, moving, minimum=minimum)[:2]


def checked_pairs(fixed, moving, *, minimum: int = 3) -> tuple[np.ndarray, np.ndarray, float, float]:
    """:func:`as_landmark_pairs`, and :func:`~sectiontps.validation.power_of_two_scale` of each set.

    The fits divide the landmarks by these scales (``tps.landmark_units``),
    which the checks compute anyway. Two float64 ``(n, 2)`` arrays (the
    common case) take :func:`_checked_arrays`, which runs the same tests in
    a few batched calls; anything else, and any test that fails there, goes
    through :func:`_checked_slowly`, whose messages name the problem.
    """
    if _plain_points(fixed) and _plain_points(moving) and len(fixed) == len(moving) >= max(minimum, 2):
        checked = _checked_arrays(np.ascontiguousarray(fixed), np.ascontiguousarray(moving))
        if checked is not None:
            return checked
    return _checked_slowly(fixed, moving, minimum)


def _plain_points(points) -> bool:
    plain = type(points) is np.ndarray and points.dtype == np.float64
    return plain and points.ndim == 2 and points.shape[1] == 2


def _checked_arrays(f: np.ndarray, m: np.ndarray):
    """The tests of :func:`_checked_slowly` on two float64 ``(n, 2)`` arrays; None if any fails.

    The same arithmetic on both sets side by side in one ``(n, 4)`` array:
    extents and magnitudes from one max and one min per column, the x-gap
    pre-test of the duplicate check on both sorted x columns at once, then
    the spread and mirror tests exactly as there. None sends the caller to
    :func:`_checked_slowly` for the message (or for the k-d tree, when two
    landmarks lie within the tolerance in x).
    """
    both = np.concatenate((f, m), axis=1)
    if not np.isfinite(both).all():
        return None
    hi = np.maximum.reduce(both, axis=0).tolist()
    lo = np.minimum.reduce(both, axis=0).tolist()
    # Python floats: a difference beyond the float range is inf, silently.
    extent_f = max(hi[0] - lo[0], hi[1] - lo[1])
    extent_m = max(hi[2] - lo[2], hi[3] - lo[3])
    if not (0 < extent_f < math.inf and 0 < extent_m < math.inf):
        return None  # halved work, coincident points: _check_duplicates' own branches
    xs = np.sort(both[:, ::2], axis=0)
    gap_f, gap_m = np.minimum.reduce(xs[1:] - xs[:-1], axis=0).tolist()
    if gap_f <= _GAP_MARGIN * (DUPLICATE_TOLERANCE * extent_f) or gap_m <= _GAP_MARGIN * (
        DUPLICATE_TOLERANCE * extent_m
    ):
        return None
    # power_of_two_scale of each set, from the same max and min.
    scale_f = _power_of_two(max(hi[0], hi[1], -lo[0], -lo[1]))
    scale_m = _power_of_two(max(hi[2], hi[3], -lo[2], -lo[3]))
    both /= np.array((scale_f, scale_f, scale_m, scale_m))
    both -= np.add.reduce(both, axis=0) / len(both)
    size = np.maximum.reduce(np.abs(both), axis=0).tolist()
    again_f, again_m = _power_of_two(max(size[0], size[1])), _power_of_two(max(size[2], size[3]))
    both /= np.array((again_f, again_f, again_m, again_m))
    scale_f2, scale_m2 = scale_f * again_f, scale_m * again_m
    gram = both.T @ both
    g = gram.tolist()
    if not _spread_ok(both[:, :2], g[0][0], g[1][1], g[0][1]):
        return None
    if not _spread_ok(both[:, 2:], g[2][2], g[3][3], g[2][3]):
        return None
    if g[0][2] * g[1][3] - g[0][3] * g[1][2] < 0:  # _check_mirror's test: it then words the verdict
        _check_mirror(both[:, :2], both[:, 2:], gram[:2, 2:], scale_m2 / scale_f2)
    return f, m, scale_f, scale_m


def _power_of_two(largest: float) -> float:
    """:func:`~sectiontps.validation.power_of_two_scale` from the largest magnitude itself."""
    if not largest or not math.isfinite(largest):
        return 1.0
    return math.ldexp(1.0, math.frexp(largest)[1] - 1)


def _checked_slowly(fixed, moving, minimum: int):
    """Every test one at a time, in the order the messages promise (:func:`as_landmark_pairs`)."""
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
    return f, m, power_of_two_scale(f), power_of_two_scale(m)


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


def _singular_values(centred: np.ndarray, aa: float, bb: float, ab: float) -> tuple[float, float]:
    """Singular values of a centred ``(n, 2)`` array, largest first, without an SVD.

    ``[[aa, ab], [ab, bb]] = centred^T centred``. ``s0 s1 = |u| |v - (u.v / u.u) u|``
    (u the longer column) is accurate to ``eps s0^2`` in absolute terms, where
    ``s0^2 s1^2 = det(gram)`` would lose half the digits;
    ``s0^2 + s1^2 = trace(gram)``.
    """
    first = aa >= bb
    uu = aa if first else bb
    if uu == 0:
        return 0.0, 0.0
    u, v = (centred[:, 0], centred[:, 1]) if first else (centred[:, 1], centred[:, 0])
    perp = v - (ab / uu) * u
    # math.sqrt and np.sqrt are both the correctly rounded square root.
    area = math.sqrt(uu * float(perp @ perp))
    total = aa + bb
    s0 = math.sqrt(0.5 * (total + math.sqrt(max(total * total - 4 * area * area, 0.0))))
    return s0, area / s0


def _spread_ok(centred: np.ndarray, aa: float, bb: float, ab: float) -> bool:
    """The test of :func:`_check_spread`, on the Gram entries."""
    s0, s1 = _singular_values(centred, aa, bb, ab)
    return not (s0 == 0 or s1 <= COLLINEAR_TOLERANCE * s0)


def _check_spread(centred: np.ndarray, gram: np.ndarray, which: str) -> None:
    (aa, ab), (_, bb) = gram.tolist()
    if not _spread_ok(centred, aa, bb, ab):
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
