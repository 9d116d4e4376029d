"""Closed-curve geometry: signed area, area centroid, orientation, length.

A contour is an ``(m, 2)`` array of vertices in order; a closed contour
joins its last vertex to its first (do not repeat the first vertex).
"""

from __future__ import annotations

import numpy as np

from .validation import as_real_array, power_of_two_scale

__all__ = [
    "arc_length",
    "area_centroid",
    "as_contour",
    "orientation",
    "resample",
    "self_intersections",
    "signed_area",
]


def as_contour(points, *, name: str = "points", minimum: int = 3) -> np.ndarray:
    """Check and convert a contour to a float64 ``(m, 2)`` array.

    A third column is accepted when it is constant (a section plane) and
    dropped. Raises ``ValueError`` naming ``name`` for a wrong shape, too few
    vertices or non-finite coordinates.
    """
    arr = as_real_array(points, name)  # strings, complex and objects refused, naming it
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        msg = f"{name} must be an (m, 2) or (m, 3) array, got shape {arr.shape}"
        raise ValueError(msg)
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        msg = f"{name} has NaN or infinite coordinates at rows {listed(bad)}"
        raise ValueError(msg)
    if arr.shape[1] == 3:
        z = arr[:, 2]
        if np.ptp(z) > 1e-9 * max(1.0, float(np.abs(z).max())):
            msg = (
                f"{name} is not planar: z ranges from {z.min():g} to {z.max():g}; "
                "a section must lie in a plane z = const"
            )
            raise ValueError(msg)
        arr = arr[:, :2]
    if len(arr) < minimum:
        msg = f"{name} needs at least {minimum} points, got {len(arr)}"
        raise ValueError(msg)
    return np.ascontiguousarray(arr)


def listed(items, limit: int = 10) -> str:
    """The first ``limit`` items for a message, comma separated, and how many more there are."""
    items = [str(item) for item in items]
    shown = ", ".join(items[:limit])
    return shown + (f" (and {len(items) - limit} more)" if len(items) > limit else "")


def numbered(noun: str, items, limit: int = 10, *, verb: tuple[str, str] | None = None) -> str:
    """``noun`` and its items for a message (:func:`listed`), singular for one item.

    Parameters
    ----------
    noun : str
        The singular noun; its plural adds an "s".
    items : iterable
        What it numbers.
    limit : int, optional
        Items shown before "(and N more)".
    verb : (str, str), optional
        A verb's singular and plural form, put after the items in the form that agrees.

    Returns
    -------
    str
        ``"section 12"``, ``"sections 3, 7"``; with ``verb``: ``"section 12 has"``.

    Examples
    --------
    >>> numbered("section", [12], verb=("has", "have"))
    'section 12 has'
    >>> numbered("section", [3, 7], verb=("has", "have"))
    'sections 3, 7 have'
    """
    items = list(items)
    one = len(items) == 1
    text = f"{noun if one else noun + 's'} {listed(items, limit)}"
    return text if verb is None else f"{text} {verb[0] if one else verb[1]}"


def signed_area(points) -> float:
    """Signed area of a closed contour (shoelace formula).

    Positive when the vertices run counter-clockwise.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        The vertices of a closed contour (the closing segment is implied).

    Returns
    -------
    float
        The enclosed area, positive counter-clockwise, in squared units.

    Examples
    --------
    >>> signed_area([[0, 0], [2, 0], [2, 1], [0, 1]])
    2.0
    """
    p = as_contour(points)
    # sum / count is what ndarray.mean computes, without its overhead (the reader calls this per trace)
    x, y = p[:, 0] - p[:, 0].sum() / len(p), p[:, 1] - p[:, 1].sum() / len(p)
    return float(0.5 * (x * _following(y) - _following(x) * y).sum())


def _following(values: np.ndarray) -> np.ndarray:
    """Each vertex's successor around the closed contour: ``np.roll(values, -1)``, without its overhead."""
    return np.concatenate((values[1:], values[:1]))


def orientation(points) -> int:
    """``+1`` for a counter-clockwise contour, ``-1`` for clockwise.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        The vertices of a closed contour.

    Returns
    -------
    int
        The sign of :func:`signed_area`.

    Examples
    --------
    >>> orientation([[0, 0], [0, 1], [1, 1], [1, 0]])
    -1
    """
    return 1 if signed_area(points) >= 0 else -1


def area_centroid(points) -> np.ndarray:
    """Centre of mass of the region a closed contour encloses.

    This is the paper's "centre of mass of the contour" (section 4.1): the
    centroid of the enclosed area, not the mean of the vertices, so it does
    not move when the contour is sampled more densely on one side.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        The vertices of a closed contour, either orientation.

    Returns
    -------
    ndarray, shape (2,)
        The centroid of the enclosed area.

    Notes
    -----
    With ``x_i`` relative to the vertex mean (for round-off) and
    ``w_i = x_i y_{i+1} - x_{i+1} y_i``,
    ``C = sum((x_i + x_{i+1}) w_i) / (6 A)``, ``A = sum(w_i) / 2``.

    Raises ``ValueError`` for a contour of zero area.

    Examples
    --------
    >>> area_centroid([[0, 0], [4, 0], [4, 2], [0, 2]])
    array([2., 1.])
    """
    p = as_contour(points)
    origin = p.mean(axis=0)
    q = p - origin
    unit = power_of_two_scale(q)  # exact: no product below overflows or underflows, in any units
    q = q / unit
    x, y = q[:, 0], q[:, 1]
    xn, yn = _following(x), _following(y)
    w = x * yn - xn * y
    area = 0.5 * w.sum()
    scale = float(np.abs(q).max()) ** 2
    if abs(area) <= 1e-12 * scale:
        msg = "contour encloses no area (its points are collinear); it has no area centroid"
        raise ValueError(msg)
    cx = np.sum((x + xn) * w) / (6 * area)
    cy = np.sum((y + yn) * w) / (6 * area)
    return origin + np.array([cx, cy]) * unit


def arc_length(points, *, closed: bool = True) -> float:
    """Length of the polyline, including the closing segment when ``closed``.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        The vertices, in order.
    closed : bool, default: True
        Add the segment from the last vertex back to the first.

    Returns
    -------
    float
        The summed segment lengths, in the points' units.

    Examples
    --------
    >>> arc_length([[0, 0], [3, 0], [3, 4]], closed=False)
    7.0
    """
    p = as_contour(points, minimum=2)
    seg = np.diff(np.vstack([p, p[:1]]) if closed else p, axis=0)
    return float(np.hypot(seg[:, 0], seg[:, 1]).sum())


def resample(points, count: int, *, closed: bool = True) -> np.ndarray:
    """``count`` points equally spaced by arc length, starting at ``points[0]``.

    Examples
    --------
    >>> resample([[0, 0], [4, 0], [4, 4], [0, 4]], 8)[:3]
    array([[0., 0.],
           [2., 0.],
           [4., 0.]])
    """
    if int(count) != count or count < 2:
        msg = f"count must be an integer >= 2, got {count!r}"
        raise ValueError(msg)
    p = as_contour(points, minimum=2)
    path = np.vstack([p, p[:1]]) if closed else p
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        msg = "contour has zero length; it cannot be resampled"
        raise ValueError(msg)
    t = np.linspace(0.0, s[-1], int(count), endpoint=not closed)
    return np.column_stack([np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])])


def self_intersections(points, *, closed: bool = True) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` of non-adjacent segments that cross.

    Segment ``i`` joins vertex ``i`` to ``i + 1`` (and the last to the first
    when ``closed``). Vectorised over segment pairs in blocks, so it costs
    ``O(m^2)`` time but ``O(m)`` memory per block.
    """
    p = as_contour(points, minimum=2)
    a = p
    b = np.roll(p, -1, axis=0) if closed else p[1:]
    a = a[: len(b)]
    m = len(a)
    found: list[tuple[int, int]] = []
    d = b - a
    for start in range(0, m, 256):
        i = np.arange(start, min(start + 256, m))[:, None]
        j = np.arange(m)[None, :]
        ai, di = a[i[:, 0]][:, None, :], d[i[:, 0]][:, None, :]
        aj, dj = a[None], d[None]
        denom = di[..., 0] * dj[..., 1] - di[..., 1] * dj[..., 0]
        diff = aj - ai
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (diff[..., 0] * dj[..., 1] - diff[..., 1] * dj[..., 0]) / denom
            u = (diff[..., 0] * di[..., 1] - diff[..., 1] * di[..., 0]) / denom
        adjacent = (np.abs(i - j) <= 1) | (closed & (np.abs(i - j) == m - 1))
        hit = (j > i) & ~adjacent & (denom != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        found.extend((int(start + r), int(c)) for r, c in zip(*np.nonzero(hit), strict=True))
    return found
