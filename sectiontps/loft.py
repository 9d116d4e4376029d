"""Lofting: from the aligned contours of a stack to a closed 3D surface.

Two methods, both for one structure at a time (the contours of one named
organ on every section; a section may hold several or none):

* :func:`loft_ruled` joins each contour to its partner on the next section by
  a band of triangles and closes the ends by triangulating the end contours.
  The rings are put in correspondence first (:func:`ring_offset`, an FFT
  circular correlation), so loops that start at different points do not make
  the band twist. It needs one-to-one chains of contours; a split or merge is
  reported and the pieces are capped separately.
* :func:`signed_distance_stack` samples, on a regular grid, the signed
  distance of every section to its contours (negative inside), interpolated
  linearly between sections along z with each plane's area kept on the
  linear interpolation of the sections' areas. Its zero level set, extracted
  by an isosurface filter (``vtkFlyingEdges3D`` in :mod:`sectiontps.filters`),
  is a closed surface that handles branching and any number of contours per
  section.

Both produce, for the same contours, surfaces that agree in the interior of
the stack; at the ends :func:`loft_ruled` stops on the end contours while
the implicit surface treats each section as a slab one section spacing
thick, so its caps lie half a spacing beyond the end contours: its volume is
the Cavalieri estimate :func:`cavalieri_volume` (section areas times half
the gap to each neighbour, the full gap at the ends: the section thickness
of an evenly cut series), within 3 % for a structure on 3 sections or more.

The implicit grid is sized to each structure (:func:`grid_spacing`: a
fraction of its own extent, finer across thin contours and for structures
on few sections, within a memory budget), pieces that do not meet get a grid
each (:func:`separate_pieces`), and an oblique piece is lofted in a frame
that follows it (:func:`path_offsets`, :func:`follow_path`), so a thin
dendrite or a blob on three sections keeps its volume. Contours held whole
by another are holes in it; overlapping ones are joined (:func:`nesting`).

This module is numpy and scipy only.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from .contours import area_centroid, as_contour, numbered, resample, signed_area
from .cyclic import cyclic_correlations

__all__ = [
    "RuledLoft",
    "SignedDistanceStack",
    "TriangleMesh",
    "cavalieri_volume",
    "check_stack",
    "ear_clip",
    "follow_path",
    "grid_spacing",
    "loft_ruled",
    "nesting",
    "path_offsets",
    "ring_offset",
    "section_signed_distance",
    "separate_pieces",
    "signed_distance_stack",
]

Progress = Callable[[float], None] | None


# ---- input ----------------------------------------------------------------------


def check_stack(sections, z) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Validate one structure's stack of contours and return float64 copies.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]`` holds the contours, each ``(m, 2)`` (or ``(m, 3)``
        with constant z), of section ``i``; it may be empty (the structure
        is absent from that section).
    z : array_like
        ``(n,)`` section positions, strictly increasing.

    Returns
    -------
    contours : list of list of numpy.ndarray
        Counter-clockwise ``(m, 2)`` copies.
    z : numpy.ndarray
        ``(n,)`` float64.

    Raises
    ------
    ValueError
        Naming the section and contour: fewer than 3 points, NaN or infinite
        coordinates, zero area, z not strictly increasing, lengths differing,
        no contour at all.

    Examples
    --------
    >>> contours, z = check_stack([[[[0, 0], [0, 1], [1, 0]]]], [2.5])
    >>> contours[0][0].tolist(), z.tolist()   # made counter-clockwise
    ([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], [2.5])
    """
    z = np.asarray(z, dtype=float)
    if z.ndim != 1 or len(z) != len(sections):
        msg = f"z must hold one position per section ({len(sections)}), got shape {z.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(z)):
        bad = np.flatnonzero(~np.isfinite(z))
        msg = f"section positions z are NaN or infinite at {numbered('section', bad)}"
        raise ValueError(msg)
    steps = np.diff(z)
    if np.any(steps <= 0):
        bad = np.flatnonzero(steps <= 0)
        pairs = ", ".join(f"{i} and {i + 1} (z = {z[i]:g}, {z[i + 1]:g})" for i in bad[:5])
        msg = f"section positions must increase strictly; they do not between sections {pairs}"
        raise ValueError(msg)
    out = []
    for i, contours in enumerate(sections):
        checked = []
        for j, contour in enumerate(contours):
            name = f"contour {j} of section {i}"
            points = as_contour(contour, name=name)
            area = signed_area(points)
            span = float(np.ptp(points, axis=0).max())
            if abs(area) <= 1e-12 * span**2:
                msg = f"{name} encloses no area (its points are collinear or repeated)"
                raise ValueError(msg)
            checked.append(points if area > 0 else points[::-1].copy())
        out.append(checked)
    if not any(out):
        msg = "the stack has no contour at all; there is nothing to loft"
        raise ValueError(msg)
    return out, z


def _report(progress: Progress, fraction: float) -> None:
    if progress is not None:
        progress(fraction)


def cavalieri_volume(sections, z) -> float:
    """Cavalieri estimate of a structure's volume: section areas times their slabs.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i`` (may be empty).
    z : array_like
        ``(n,)`` strictly increasing section positions.

    Returns
    -------
    float
        :math:`\\sum_i A_i w_i`, with :math:`A_i` the sum of the areas of
        the contours of section ``i``, a contour held whole by an odd number
        of others taken away (a hole, :func:`nesting`), and :math:`w_i` the
        slab it stands for, half the gap to each neighbour (the full gap at
        the two ends; for an evenly cut series, the section thickness); 0
        for a single section
        (no spacing known). Unbiased for systematic uniform random
        sections; the implicit surface's volume tends to it.

    Examples
    --------
    >>> square = [[0, 0], [2, 0], [2, 2], [0, 2]]
    >>> cavalieri_volume([[square], [square], [square]], [0.0, 1.0, 3.0])   # 4 x (1 + 1.5 + 2)
    18.0
    """
    contours, z = check_stack(sections, z)
    gaps = np.diff(z)
    if len(gaps) == 0:
        return 0.0
    edges = np.concatenate([[gaps[0]], gaps, [gaps[-1]]])
    slab = 0.5 * (edges[:-1] + edges[1:])
    areas = [_even_odd_area(section) for section in contours]
    return float(np.dot(areas, slab))


def _even_odd_area(contours) -> float:
    # A contour inside an odd number of others cuts a hole; overlapping ones both add.
    depth, _ = nesting(contours)
    return float(sum((-1) ** int(d) * abs(signed_area(c)) for c, d in zip(contours, depth, strict=True)))


def nesting(contours) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """How the contours of one section lie in each other: holes, islands, overlaps.

    Parameters
    ----------
    contours : sequence of array_like
        ``(m, 2)`` closed contours of one structure on one section.

    Returns
    -------
    depth : numpy.ndarray
        ``(k,)`` int: how many of the other contours hold each one whole
        (every vertex inside). Odd: a hole; even: solid (an island in a hole
        is solid again).
    overlaps : list of (int, int)
        Pairs ``(j, k)``, ``j < k``, that overlap without one holding the
        other (some vertices of one inside the other, not all). The region
        of the section is then their union, not the even-odd rule's (which
        would cut the overlap out), and the Cavalieri sum of trace areas
        counts the overlap twice.

    Examples
    --------
    >>> square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    >>> depth, overlaps = nesting([square, square / 4 + 1, square + 3])
    >>> depth.tolist(), overlaps
    ([0, 1, 0], [(0, 2)])
    """
    rings = [np.asarray(c, dtype=float) for c in contours]
    depth = np.zeros(len(rings), dtype=np.int64)
    overlaps: list[tuple[int, int]] = []
    low = [r.min(axis=0) for r in rings]
    high = [r.max(axis=0) for r in rings]
    inside = {}
    for j in range(len(rings)):
        for k in range(len(rings)):
            if j != k and np.all(low[j] <= high[k]) and np.all(low[k] <= high[j]):
                inside[j, k] = _points_in_polygon(rings[j], rings[k])
    for (j, k), held in inside.items():
        if held.all() and not inside[k, j].all():
            depth[j] += 1
        elif j < k and (held.any() or inside[k, j].any()) and not inside[k, j].all() and not held.all():
            overlaps.append((j, k))
    return depth, overlaps


def _points_in_polygon(points, polygon) -> np.ndarray:
    """``(m,)`` bool: which points lie inside the closed polygon (crossing parity)."""
    x, y = points[:, :1], points[:, 1:2]
    p, q = polygon, np.roll(polygon, -1, axis=0)
    crosses = (p[None, :, 1] > y) != (q[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = p[None, :, 0] + (y - p[None, :, 1]) * (q[None, :, 0] - p[None, :, 0]) / (
            q[None, :, 1] - p[None, :, 1]
        )
    return np.count_nonzero(crosses & (at > x), axis=1) % 2 == 1


# ---- triangle meshes ---------------------------------------------------------


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle surface.

    Triangles run counter-clockwise seen from outside (right-hand normals
    point outwards) when the surface is closed and consistently oriented.

    Parameters
    ----------
    points : (p, 3) ndarray
        The vertices.
    triangles : (t, 3) ndarray of int
        Vertex indices, one row per triangle.

    Examples
    --------
    >>> tetra = TriangleMesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                      np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    >>> round(tetra.volume, 12), tetra.edge_counts()
    (0.166666666667, (0, 0))
    """

    points: np.ndarray
    triangles: np.ndarray

    @property
    def volume(self) -> float:
        """Signed enclosed volume, positive for outward-facing triangles.

        Notes
        -----
        Divergence theorem: :math:`V = \\frac{1}{6} \\sum_t p_0 \\cdot (p_1 \\times p_2)`,
        computed relative to the centroid of the points for round-off.
        """
        if len(self.triangles) == 0:
            return 0.0
        p = self.points - self.points.mean(axis=0)
        a, b, c = (p[self.triangles[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    @property
    def area(self) -> float:
        """Total triangle area."""
        if len(self.triangles) == 0:
            return 0.0
        a, b, c = (self.points[self.triangles[:, k]] for k in range(3))
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())

    def edge_counts(self) -> tuple[int, int]:
        """Count the edges that keep the surface from being closed and manifold.

        Returns
        -------
        boundary : int
            Edges used by one triangle only.
        non_manifold : int
            Edges used by more than two triangles.
            A closed (watertight) manifold surface has ``(0, 0)``.

        Examples
        --------
        >>> square = TriangleMesh(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]),
        ...                       np.array([[0, 1, 2], [0, 2, 3]]))
        >>> square.edge_counts()  # an open sheet: its 4 sides are boundary edges
        (4, 0)
        """
        if len(self.triangles) == 0:
            return 0, 0
        edges = np.concatenate(
            [self.triangles[:, [0, 1]], self.triangles[:, [1, 2]], self.triangles[:, [2, 0]]]
        )
        _, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
        return int(np.count_nonzero(counts == 1)), int(np.count_nonzero(counts > 2))


def ear_clip(polygon) -> np.ndarray:
    """Triangulate a simple polygon by ear clipping.

    Parameters
    ----------
    polygon : array_like
        ``(m, 2)`` vertices of a closed contour, counter-clockwise.

    Returns
    -------
    numpy.ndarray
        ``(m - 2, 3)`` vertex indices, each triangle counter-clockwise. Every
        polygon edge is used by exactly one triangle, so joining the result
        to a band that ends on the same vertices leaves no hole, even when
        the polygon is not simple (then some triangles may overlap).

    Notes
    -----
    A vertex is an ear when it is convex and no reflex vertex lies in the
    triangle it forms with its neighbours (Meisters' two-ears theorem: a
    simple polygon always has one). Cost ``O(m^2)``.

    Examples
    --------
    >>> ear_clip([[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]]).tolist()
    [[1, 2, 3], [0, 1, 3], [0, 3, 4]]
    """
    p = np.asarray(polygon, dtype=float)
    remaining = list(range(len(p)))
    triangles = []
    i = 0
    misses = 0
    while len(remaining) > 3:
        n = len(remaining)
        a, b, c = remaining[(i - 1) % n], remaining[i % n], remaining[(i + 1) % n]
        if _is_ear(p, remaining, a, b, c) or misses > n:
            # After a full round without an ear the polygon is not simple:
            # clip anyway so the cap still closes the band.
            triangles.append((a, b, c))
            del remaining[i % n]
            misses = 0
            i = max(i - 1, 0)
        else:
            i += 1
            misses += 1
    triangles.append(tuple(remaining))
    return np.asarray(triangles, dtype=np.int64)


def _cross(o, a, b) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def _is_ear(p, remaining, a, b, c) -> bool:
    pa, pb, pc = p[a], p[b], p[c]
    scale = float(np.abs(np.array([pa, pb, pc]) - pb).max()) ** 2
    if _cross(pa, pb, pc) <= 1e-14 * scale:
        return False  # reflex or flat
    ring = np.asarray(remaining)
    others = ring[(ring != a) & (ring != b) & (ring != c)]
    q = p[others]
    inside = (_cross(pa, pb, q) >= 0) & (_cross(pb, pc, q) >= 0) & (_cross(pc, pa, q) >= 0)
    # Vertices coinciding with a corner (a pinched polygon) do not block the ear.
    corner = np.isclose(q[:, None, :], np.array([pa, pb, pc])[None], atol=0).all(axis=2).any(axis=1)
    return not np.any(inside & ~corner)


# ---- ruled lofting -------------------------------------------------------------


def ring_offset(a, b) -> int:
    """Cyclic shift of ring ``b`` that best lines it up with ring ``a``, no rotation.

    Parameters
    ----------
    a, b : array_like
        ``(k, 2)`` closed contours, same number of points, same orientation.

    Returns
    -------
    int
        ``s`` such that ``np.roll(b, -s, axis=0)[j]`` is the partner of ``a[j]``.

    Notes
    -----
    With centred complex coordinates, ``sum_j |b_{j+s} - a_j|^2 =
    |a|^2 + |b|^2 - 2 Re c(s)`` with ``c(s) = sum_j conj(a_j) b_{j+s}``, so the
    best offset maximises ``Re c(s)``, computed for every ``s`` by the FFT
    correlation of :func:`sectiontps.correspondence.cyclic_correlations`.
    This is :func:`sectiontps.correspondence.cyclic_similarity_match` with
    the similarity held to the identity: sections being lofted are already
    aligned, and letting a rotation absorb the offset would leave round
    contours (where every offset fits some rotation) free to twist.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> ring = np.column_stack([np.cos(t), np.sin(t)])
    >>> ring_offset(ring, np.roll(ring, -4, axis=0))   # b starts 120 degrees later
    8
    """
    za = np.asarray(a, dtype=float) @ np.array([1.0, 1j])
    zb = np.asarray(b, dtype=float) @ np.array([1.0, 1j])
    corr = cyclic_correlations(za - za.mean(), zb - zb.mean())
    return int(np.argmax(corr[0].real))


@dataclass(frozen=True)
class RuledLoft:
    """Result of :func:`loft_ruled`.

    Attributes
    ----------
    mesh : TriangleMesh
        All tubes of the structure, each closed by its two caps.
    chains : tuple of tuple of (int, int)
        Each tube as its ``(section, contour)`` pairs, bottom to top.
    skipped : tuple of (int, int)
        Contours without a partner on either neighbouring section: a ruled
        surface cannot give them thickness, so they are left out.
    warnings : tuple of str
        Splits and merges met (use the implicit method there), skipped
        contours; when no contour has a partner the mesh is empty and says so here.

    Examples
    --------
    Two sections of a circle and one of a lone small one, which no
    neighbour continues:

    >>> t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    >>> circle = np.column_stack([np.cos(t), np.sin(t)])
    >>> loft = loft_ruled([[circle], [circle, 0.1 * circle + 5]], [0.0, 1.0])
    >>> loft.chains, loft.skipped
    ((((0, 0), (1, 0)),), ((1, 1),))
    """

    mesh: TriangleMesh
    chains: tuple
    skipped: tuple
    warnings: tuple


def loft_ruled(sections, z, *, count: int | None = None, progress: Progress = None) -> RuledLoft:
    """Ruled surface through the contours of one structure, ends capped.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i`` (may be empty).
    z : array_like
        ``(n,)`` strictly increasing section positions.
    count : int, optional
        Resample every ring to this many points by arc length first.
        Default: keep the contours' own points (the surface passes through them).
    progress : callable, optional
        ``progress(fraction)`` called as tubes are built.

    Returns
    -------
    RuledLoft
        The closed, outward-oriented mesh and how it was assembled.

    Notes
    -----
    Contours of neighbouring sections are paired one-to-one (Hungarian
    assignment on centroid distance, among pairs whose equivalent disks,
    radius :math:`\\sqrt{A/\\pi}`, overlap). Each chain of pairs becomes a
    tube. Between two rings, the upper ring starts at the partner of the
    lower ring's first point, found by :func:`ring_offset` (the FFT
    correlation, no rotation); the band then advances greedily on whichever
    ring gives the shorter new edge between the centred rings (Christiansen
    & Sederberg 1978), so every edge of both rings is used once and rings
    with different numbers of points join. The end rings are triangulated
    by :func:`ear_clip`.

    References
    ----------
    H. N. Christiansen, T. W. Sederberg, "Conversion of complex contour line
    definitions into polygonal element mosaics", Computer Graphics 12(3)
    (SIGGRAPH 1978), 187-192.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> circle = np.column_stack([np.cos(t), np.sin(t)])
    >>> loft = loft_ruled([[circle], [circle], [circle]], [0.0, 1.0, 2.0])
    >>> loft.mesh.edge_counts(), round(loft.mesh.volume / (2 * np.pi), 3)
    ((0, 0), 0.998)
    """
    contours, z = check_stack(sections, z)
    if count is not None and (int(count) != count or count < 3):
        msg = f"count must be an integer >= 3, got {count!r}"
        raise ValueError(msg)
    links, warnings = _link_neighbours(contours)
    chains, skipped = _chains(contours, links)
    for i, j in skipped:
        warnings.append(
            f"contour {j} of section {i} has no partner on a neighbouring section; "
            "the ruled surface leaves it out (the implicit method gives it a slab)"
        )
    points, triangles = [], []
    offset = 0
    for done, chain in enumerate(chains):
        rings = [contours[i][j] for i, j in chain]
        tube_points, tube_triangles = _tube(rings, [z[i] for i, _ in chain], count)
        points.append(tube_points)
        triangles.append(tube_triangles + offset)
        offset += len(tube_points)
        _report(progress, (done + 1) / len(chains))
    if not chains:
        warnings.append("no contour has a partner on a neighbouring section: no ruled surface")
        mesh = TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    else:
        mesh = TriangleMesh(np.vstack(points), np.vstack(triangles))
    return RuledLoft(mesh, tuple(tuple(c) for c in chains), tuple(skipped), tuple(warnings))


def _disk(points: np.ndarray) -> tuple[np.ndarray, float]:
    area = signed_area(points)
    return points.mean(axis=0), float(np.sqrt(abs(area) / np.pi))


def _link_neighbours(contours) -> tuple[dict, list[str]]:
    """Partner of each contour on the next section: {(i, j): j_next}."""
    links: dict[tuple[int, int], int] = {}
    warnings: list[str] = []
    for i in range(len(contours) - 1):
        below, above = contours[i], contours[i + 1]
        if not below or not above:
            continue
        db = [_disk(c) for c in below]
        da = [_disk(c) for c in above]
        cost = np.array([[np.linalg.norm(cb - ca) for ca, _ in da] for cb, _ in db])
        reach = np.array([[rb + ra for _, ra in da] for _, rb in db])
        near = cost < reach
        rows, cols = linear_sum_assignment(np.where(near, cost, cost + 1e6 * (1 + reach)))
        for r, c in zip(rows, cols, strict=True):
            if near[r, c]:
                links[(i, int(r))] = int(c)
        for r in np.flatnonzero(near.sum(axis=1) > 1):
            warnings.append(
                f"contour {r} of section {i} overlaps {int(near[r].sum())} contours of section "
                f"{i + 1} (a split); the ruled surface caps the branches separately, "
                "the implicit method joins them"
            )
        for c in np.flatnonzero(near.sum(axis=0) > 1):
            warnings.append(
                f"contour {c} of section {i + 1} overlaps {int(near[:, c].sum())} contours of "
                f"section {i} (a merge); the ruled surface caps the branches separately, "
                "the implicit method joins them"
            )
    return links, warnings


def _chains(contours, links) -> tuple[list[list[tuple[int, int]]], list[tuple[int, int]]]:
    has_below = {(i + 1, j_next) for (i, _), j_next in links.items()}
    chains, skipped = [], []
    for i, section in enumerate(contours):
        for j in range(len(section)):
            if (i, j) in has_below:
                continue
            chain = [(i, j)]
            while (chain[-1][0], chain[-1][1]) in links:
                step = chain[-1]
                chain.append((step[0] + 1, links[step]))
            if len(chain) > 1:
                chains.append(chain)
            else:
                skipped.append((i, j))
    return chains, skipped


def _tube(rings, heights, count) -> tuple[np.ndarray, np.ndarray]:
    if count is not None:
        rings = [resample(ring, count) for ring in rings]
    sizes = [len(r) for r in rings]
    starts = np.concatenate([[0], np.cumsum(sizes)])
    points = np.vstack(
        [np.column_stack([r, np.full(len(r), h)]) for r, h in zip(rings, heights, strict=True)]
    )
    triangles = [
        _band(rings[level], rings[level + 1], starts[level], starts[level + 1])
        for level in range(len(rings) - 1)
    ]
    bottom = ear_clip(rings[0])[:, ::-1]  # facing -z
    top = ear_clip(rings[-1]) + starts[-2]
    return points, np.vstack([*triangles, bottom, top]).astype(np.int64)


#: Points per ring when finding where the upper ring of a band starts.
_MATCH_POINTS = 256


def _band(lower, upper, lower_start, upper_start) -> np.ndarray:
    """Triangles joining two rings, every edge of each ring used once.

    The upper ring's start is its point nearest to the partner of the lower
    ring's first point (:func:`ring_offset` on equally resampled copies);
    from there the band advances on whichever ring gives the shorter new
    edge, with both rings centred on their centroids (Christiansen and
    Sederberg's greedy stitching), so it follows unequal spacing and shape
    change without the long diagonals of a fixed index correspondence.
    """
    m, n = len(lower), len(upper)
    a = resample(lower, _MATCH_POINTS)
    b = resample(upper, _MATCH_POINTS)
    partner = b[ring_offset(a, b)]
    first = int(np.argmin(np.linalg.norm(upper - partner, axis=1)))
    lo = (lower - lower.mean(axis=0)).tolist()
    up = np.roll(upper - upper.mean(axis=0), -first, axis=0).tolist()
    up_ids = (np.arange(n) + first) % n + upper_start
    lo_ids = np.arange(m) + lower_start
    out = []
    i = j = 0
    while i < m or j < n:
        if j == n or (i < m and _gap(lo[(i + 1) % m], up[j % n]) <= _gap(lo[i], up[(j + 1) % n])):
            out.append((lo_ids[i], lo_ids[(i + 1) % m], up_ids[j % n]))
            i += 1
        else:
            out.append((lo_ids[i % m], up_ids[(j + 1) % n], up_ids[j]))
            j += 1
    return np.asarray(out, dtype=np.int64)


def _gap(p, q) -> float:
    return (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2


# ---- implicit lofting -------------------------------------------------------


@dataclass(frozen=True)
class SignedDistanceStack:
    """Signed distance to the contours, sampled on a regular 3D grid.

    Attributes
    ----------
    values : numpy.ndarray
        ``(nz, ny, nx)`` float64, negative inside the structure; every value
        on the grid's outer faces is positive, so the zero level set closes.
    origin : numpy.ndarray
        ``(3,)`` position of ``values[0, 0, 0]`` (x, y, z).
    spacing : numpy.ndarray
        ``(3,)`` grid steps (x, y, z).
    z_steps : int
        Grid planes per gap between the closest sections (1: the planes are
        the sections).
    notes : tuple of str
        What the caller should know about the grid: coarsened to fit the
        memory budget, fewer z planes than the shape change asks for.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> circle = np.column_stack([np.cos(t), np.sin(t)])
    >>> grid = signed_distance_stack([[circle], [circle]], [0.0, 1.0], spacing=0.25)
    >>> grid.spacing.tolist(), grid.z_steps, bool(grid.values.min() < 0 < grid.values.max())
    ([0.25, 0.25, 1.0], 1, True)
    """

    values: np.ndarray
    origin: np.ndarray
    spacing: np.ndarray
    z_steps: int = 1
    notes: tuple = ()

    @property
    def dimensions(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``, VTK's order."""
        nz, ny, nx = self.values.shape
        return nx, ny, nz


def section_signed_distance(contours, origin, spacing: float, shape) -> np.ndarray:
    """Signed distance of grid pixels to the contours of one section.

    Parameters
    ----------
    contours : sequence of array_like
        ``(m, 2)`` closed contours. A contour held whole by another is a
        hole in it (an island in the hole is solid again); contours that
        overlap are joined (their union), see :func:`nesting`.
    origin : array_like
        ``(2,)`` position of pixel ``[0, 0]``.
    spacing : float
        Pixel size.
    shape : tuple of int
        ``(ny, nx)``.

    Returns
    -------
    numpy.ndarray
        ``(ny, nx)``: distance to the nearest contour, negative inside.

    Notes
    -----
    Inside/outside is exact (crossings of each pixel row with the contour
    edges). Far from the contour the distance is scipy's Euclidean distance
    transform to the raster's edge pixels plus half a pixel (within a pixel
    of the truth); within three pixels of the contour it is the exact
    distance to the contour polyline (each edge measured on the pixels
    around it, every pixel keeping its nearest), so the zero level of the
    interpolated field follows the contour to a small fraction of a pixel
    rather than the raster's staircase.

    Examples
    --------
    >>> square = [[1, 1], [5, 1], [5, 5], [1, 5]]
    >>> d = section_signed_distance([square], (0, 0), 1.0, (7, 7))
    >>> d[3, 3], d[3, 0]
    (np.float64(-2.0), np.float64(1.0))
    """
    origin = np.asarray(origin, dtype=float)
    inside = _rasterise(contours, origin, spacing, shape)
    # Pixels with a 4-neighbour on the other side; the contour passes within
    # a pixel of them. One distance transform to them serves both sides.
    edge = np.zeros_like(inside)
    edge[:-1] |= inside[:-1] != inside[1:]
    edge[1:] |= inside[:-1] != inside[1:]
    edge[:, :-1] |= inside[:, :-1] != inside[:, 1:]
    edge[:, 1:] |= inside[:, :-1] != inside[:, 1:]
    far = ndimage.distance_transform_edt(~edge) * spacing + 0.5 * spacing
    signed = np.where(inside, -far, far)
    band = far < BAND_PIXELS * spacing
    if band.any():
        exact = _polyline_distance(contours, origin, spacing, band)
        signed[band] = np.where(inside[band], -exact, exact)
    return signed


def _rasterise(contours, origin, spacing, shape) -> np.ndarray:
    depth, overlaps = nesting(contours) if len(contours) > 1 else (None, [])
    if not overlaps:  # properly nested: the even-odd rule is the nesting rule
        return _crossings(contours, origin, spacing, shape) % 2 == 1
    # Overlapping contours: count solid ones +1, holes -1; inside where positive (their union).
    cover = np.zeros(shape, dtype=np.int64)
    for contour, d in zip(contours, depth, strict=True):
        cover += (-1) ** int(d) * (_crossings([contour], origin, spacing, shape) % 2)
    return cover > 0


def _crossings(contours, origin, spacing, shape) -> np.ndarray:
    """``(ny, nx)`` count of contour edges crossed left of each pixel centre."""
    ny, nx = shape
    toggles = np.zeros((ny, nx + 1), dtype=np.int64)
    for contour in contours:
        p = (np.asarray(contour, dtype=float) - origin) / spacing
        q = np.roll(p, -1, axis=0)
        low, high = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
        # Rows r with low <= r < high cross the edge (half-open: no double count at vertices).
        first = np.clip(np.ceil(low), 0, ny).astype(np.int64)
        stop = np.clip(np.ceil(high), 0, ny).astype(np.int64)
        n_rows = np.maximum(stop - first, 0)
        edge = np.repeat(np.arange(len(p)), n_rows)
        if len(edge) == 0:
            continue
        row = first[edge] + (np.arange(len(edge)) - np.repeat(np.cumsum(n_rows) - n_rows, n_rows))
        t = (row - p[edge, 1]) / (q[edge, 1] - p[edge, 1])
        x = p[edge, 0] + t * (q[edge, 0] - p[edge, 0])
        col = np.clip(np.ceil(x), 0, nx).astype(np.int64)
        np.add.at(toggles, (row, col), 1)
    return np.cumsum(toggles, axis=1)[:, :nx]


#: Pixels (as the distance transform to the edge pixels counts them, plus half a pixel)
#: within which :func:`section_signed_distance` gives the exact distance to the contour.
BAND_PIXELS = 3.5
#: Pixels around a piece of contour within which :func:`_polyline_distance` measures it: more
#: than a band pixel's distance (at most sqrt(8) to an edge pixel, which is within a pixel of
#: the contour: 3.83).
_REACH_PIXELS = 4.0
#: Distances up to this many pixels are exact from the windows alone (a margin inside the reach).
_TRUSTED_PIXELS = 3.9
#: Largest extent (pixels) of the pieces measured together, each in a window of its class's size.
_PIECE_PIXELS = (1, 2, 4, 8)
#: Pixel-piece pairs measured per batch (bounds the temporary arrays).
_PAIRS_PER_BATCH = 1_000_000


def _polyline_distance(contours, origin, spacing, band) -> np.ndarray:
    """Exact distance from the ``band`` pixels (row-major order) to the contours' edges.

    Each edge is cut into pieces at most ``_PIECE_PIXELS[-1]`` pixels across;
    each piece is measured on the pixels of a window around it (its box grown
    by ``_REACH_PIXELS``), and every pixel keeps its smallest distance. A
    pixel nearer than the reach to the contour is in the window of the piece
    nearest to it, so its smallest distance is exact; a band pixel left
    farther away (possible only on grids that cut the contours) is measured
    against every piece.
    """
    ny, nx = band.shape
    starts, steps = _pieces(contours, spacing)
    pad = _window(_PIECE_PIXELS[-1])
    nearest = np.full((ny + 2 * pad, nx + 2 * pad), np.inf)  # squared distances
    extent = np.abs(steps).max(axis=1) / spacing
    smaller = 0.0
    for size in _PIECE_PIXELS:
        chosen = np.flatnonzero((extent > smaller) & (extent <= size) if smaller else extent <= size)
        smaller = size
        window = _window(size)
        batch = max(1, _PAIRS_PER_BATCH // window**2)
        for first in range(0, len(chosen), batch):
            ids = chosen[first : first + batch]
            _window_distances(nearest, starts[ids], steps[ids], origin, spacing, window, pad)
    squared = nearest[pad : pad + ny, pad : pad + nx][band]
    far = np.flatnonzero(squared > (_TRUSTED_PIXELS * spacing) ** 2)
    if len(far):
        rows, cols = np.nonzero(band)
        centres = origin + np.column_stack([cols[far], rows[far]]) * spacing
        squared[far] = [np.min(_squared_segment_distance(c, starts, steps)) for c in centres]
    return np.sqrt(squared)


def _window(size: float) -> int:
    """Pixels along the side of the window that holds a piece ``size`` pixels across and its reach."""
    return int(np.ceil(size + 2 * _REACH_PIXELS)) + 1


def _pieces(contours, spacing) -> tuple[np.ndarray, np.ndarray]:
    """Starts and steps ``(k, 2)`` of the contours' edges, cut to at most ``_PIECE_PIXELS[-1]`` across."""
    starts, steps = [], []
    for contour in contours:
        p = np.asarray(contour, dtype=float)
        step = np.concatenate([p[1:], p[:1]]) - p
        count = np.maximum(np.ceil(np.abs(step).max(axis=1) / (_PIECE_PIXELS[-1] * spacing)), 1)
        if np.all(count == 1):
            starts.append(p)
            steps.append(step)
            continue
        count = count.astype(np.int64)
        edge = np.repeat(np.arange(len(p)), count)
        k = np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count)
        a = p[edge] + (k / count[edge])[:, None] * step[edge]
        b = p[edge] + ((k + 1) / count[edge])[:, None] * step[edge]
        starts.append(a)
        steps.append(b - a)
    return np.concatenate(starts), np.concatenate(steps)


def _window_distances(nearest, starts, steps, origin, spacing, window, pad) -> None:
    """Lower ``nearest`` (squared distances, grid padded by ``pad``) to each piece's over its window."""
    ny, nx = nearest.shape[0] - 2 * pad, nearest.shape[1] - 2 * pad
    low = np.floor((np.minimum(starts, starts + steps) - origin) / spacing - _REACH_PIXELS).astype(np.int64)
    inside = (low[:, 0] < nx) & (low[:, 0] + window > 0) & (low[:, 1] < ny) & (low[:, 1] + window > 0)
    if not inside.all():
        starts, steps, low = starts[inside], steps[inside], low[inside]
    offsets = np.arange(window)
    cols = low[:, :1] + offsets  # (k, w) each
    rows = low[:, 1:] + offsets
    u = (origin[0] + cols * spacing - starts[:, :1])[:, None, :]  # (k, 1, w): x from the start
    v = (origin[1] + rows * spacing - starts[:, 1:])[:, :, None]  # (k, w, 1)
    dx, dy = steps[:, 0, None, None], steps[:, 1, None, None]
    length2 = dx * dx + dy * dy
    t = np.clip((u * dx + v * dy) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    ex, ey = u - t * dx, v - t * dy
    flat = (rows[:, :, None] + pad) * nearest.shape[1] + (cols[:, None, :] + pad)
    np.minimum.at(nearest.reshape(-1), flat.ravel(), (ex * ex + ey * ey).ravel())


def _squared_segment_distance(x, starts, steps) -> np.ndarray:
    """Squared distance from the point ``x`` to every piece ``starts + t steps``, 0 <= t <= 1."""
    length2 = np.einsum("ij,ij->i", steps, steps)
    t = np.einsum("ij,ij->i", x - starts, steps) / np.where(length2 > 0, length2, 1.0)
    gap = x - (starts + np.clip(t, 0.0, 1.0)[:, None] * steps)
    return np.einsum("ij,ij->i", gap, gap)


#: Grid cells along a structure's larger side, by default.
RESOLUTION = 128
#: Grid cells across the median width of a structure's contours, by default.
CELLS_ACROSS = 12
#: The width and cap rules refine the grid at most this much beyond ``extent / resolution``.
MAX_REFINEMENT = 8
#: Volume fraction that the caps of a structure may lose to the grid (sets the third rule of grid_spacing).
CAP_LOSS = 0.005


def _memory_budget() -> int:
    # An eighth of the machine's memory (the values, the VTK image and the
    # isosurface coexist), at most 800 MB of float64 values.
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # not on every platform
        return 100_000_000
    return int(min(100_000_000, max(1_000_000, physical // 64)))


#: Largest signed-distance grid (float64 values) built: an eighth of the
#: machine's memory, at most 100 million values (800 MB).
MAX_GRID_VALUES = _memory_budget()
#: Most grid planes per section gap that the automatic z step uses.
MAX_Z_STEPS = 8
#: Volume fraction that the automatic z step lets the blending between sections lose.
BLEND_TOLERANCE = 0.003


def grid_spacing(sections, *, resolution: int = RESOLUTION, cells_across: float = CELLS_ACROSS) -> float:
    """Automatic in-plane grid step for one structure: a fraction of its own size.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i`` (may be empty).
    resolution : int, default: 128
        Grid cells along the larger side of the structure's bounding box.
    cells_across : float, default: 12
        Grid cells at least across the median width of its contours.

    Returns
    -------
    float
        :math:`h = \\min(L / r,\\ \\max(\\min(w / c,\\ 0.02\\, n A / P),\\ L / (8 r),\\ w / (4 c)))`,
        with :math:`L` the larger side of the bounding box of every contour
        of the structure, :math:`r` = ``resolution``, :math:`w` the median
        over its contours of :math:`4 a / p` (area and perimeter: a disk's
        diameter, twice a long strip's width), :math:`c` = ``cells_across``,
        :math:`n` the sections holding it and :math:`A / P` its total
        contour area over total perimeter.

    Notes
    -----
    A grid sized to the whole stack makes a small structure a few cells
    wide. A fixed fraction of the structure's own extent is not enough for
    a thin one that runs obliquely through many sections (its bounding box
    is long, its contours small), hence the width rule; nor for one on few
    sections, whose two caps lose about :math:`P h / 4` each of a volume
    :math:`n A` (per unit gap), hence the third rule, which holds that loss
    near 0.5 %. The floors, :math:`L / (8 r)` and four times the cells
    asked across the width, keep a stray sliver or a sharp speck on two
    sections from asking for a huge grid (and mesh); the memory budget is
    applied by :func:`signed_distance_stack`.

    Examples
    --------
    >>> square = [[0, 0], [10, 0], [10, 10], [0, 10]]
    >>> grid_spacing([[square]] * 20, resolution=100)   # 10 / 100
    0.1
    >>> strip = [[0, 0], [100, 0], [100, 2], [0, 2]]   # 2 wide: width rule, 4 a / p / 12
    >>> round(grid_spacing([[strip]] * 20), 4)
    0.3268
    >>> round(grid_spacing([[strip]] * 3), 4)   # 3 sections: the cap rule, held at 100 / 1024
    0.0977
    """
    contours, _ = check_stack(sections, np.arange(len(sections), dtype=float))
    _check_resolution(resolution, cells_across)
    every = [c for section in contours for c in section]
    extent = float(np.ptp(np.vstack(every), axis=0).max())
    areas = np.array([abs(signed_area(c)) for c in every])
    perimeters = np.array([_perimeter(c) for c in every])
    width = float(np.median(4.0 * areas / perimeters))
    caps = CAP_LOSS * 4.0 * sum(1 for section in contours if section) * areas.sum() / perimeters.sum()
    refined = max(
        min(width / cells_across, caps), extent / (MAX_REFINEMENT * resolution), width / (4.0 * cells_across)
    )
    return min(extent / resolution, refined)


def separate_pieces(sections) -> list[list[list[np.ndarray]]]:
    """Split one structure into pieces that do not meet, to loft each on its own grid.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i`` (may be empty).

    Returns
    -------
    list of list of list of numpy.ndarray
        One entry per piece, each like ``sections`` (same length) with only
        that piece's contours (counter-clockwise copies), the pieces ordered
        by their first contour.

    Notes
    -----
    Two contours belong to one piece when their bounding boxes, each grown
    by a quarter of its larger side, overlap on the same section or on
    neighbouring ones (union-find over those links). A contour inside
    another (a hole) is in its piece. Pieces far apart share no grid cell
    of the implicit surface, so lofting them apart gives the same surface
    on grids sized to each piece instead of to their spread.

    Examples
    --------
    >>> square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    >>> pieces = separate_pieces([[square, square + 50], [square + 0.5]])
    >>> [[len(section) for section in piece] for piece in pieces]
    [[1, 1], [1, 0]]
    """
    contours, _ = check_stack(sections, np.arange(len(sections), dtype=float))
    keys = [(i, j) for i, section in enumerate(contours) for j in range(len(section))]
    index = {key: k for k, key in enumerate(keys)}
    boxes = []
    for section in contours:
        low = np.array([c.min(axis=0) for c in section]).reshape(-1, 2)
        high = np.array([c.max(axis=0) for c in section]).reshape(-1, 2)
        grow = 0.25 * (high - low).max(axis=1, initial=0.0)[:, None] if len(section) else 0.0
        boxes.append((low - grow, high + grow))
    parent = list(range(len(keys)))

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i in range(len(contours)):
        for other in (i, i + 1):
            if other >= len(contours) or not contours[i] or not contours[other]:
                continue
            (la, ha), (lb, hb) = boxes[i], boxes[other]
            meet = np.all((la[:, None] <= hb[None]) & (lb[None] <= ha[:, None]), axis=2)
            for a, b in zip(*np.nonzero(meet), strict=True):
                parent[root(index[(i, int(a))])] = root(index[(other, int(b))])
    groups: dict[int, list[tuple[int, int]]] = {}
    for k, key in enumerate(keys):
        groups.setdefault(root(k), []).append(key)
    pieces = []
    for members in groups.values():
        piece: list[list[np.ndarray]] = [[] for _ in contours]
        for i, j in members:
            piece[i].append(contours[i][j])
        pieces.append(piece)
    return pieces


def path_offsets(sections, z) -> np.ndarray:
    """Where an oblique structure is on each section, to loft it in a frame that follows it.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i`` (may be empty).
    z : array_like
        ``(n,)`` strictly increasing section positions.

    Returns
    -------
    numpy.ndarray
        ``(n, 2)``: the area-weighted centroid of each section's contours
        (holes weigh negative; sections without any: interpolated along z,
        the ends held), or all
        zeros when following it would not at least halve the area of the
        grid (a structure that stays in place).

    Notes
    -----
    A thin structure running obliquely through many sections has a long
    bounding box and small contours: a grid over the box is mostly empty.
    Subtracting each section's offset :math:`c_i` makes it compact; the
    surface found there maps back by :math:`(x, y, z) \\to (x, y, z) +
    c(z)` (:func:`follow_path`), :math:`c` linear in z between sections, a
    translation of every plane: closed surfaces stay closed, orientation and
    volume are kept. Interpolating between sections in that frame also
    blends shapes lined up on their centroids, which loses less volume.

    Examples
    --------
    >>> square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    >>> path_offsets([[square + [4 * i, 0]] for i in range(5)], np.arange(5.0))[:, 0].tolist()
    [0.5, 4.5, 8.5, 12.5, 16.5]
    >>> path_offsets([[square], [square + 0.1]], [0.0, 1.0]).tolist()   # stays in place
    [[0.0, 0.0], [0.0, 0.0]]
    """
    contours, z = check_stack(sections, z)
    present = [i for i, section in enumerate(contours) if section]
    centres = np.zeros((len(contours), 2))
    for i in present:
        depth = nesting(contours[i])[0] if len(contours[i]) > 1 else np.zeros(1)
        signs = (-1.0) ** np.asarray(depth)
        areas = signs * np.array([abs(signed_area(c)) for c in contours[i]])
        centres[i] = np.array([area_centroid(c) for c in contours[i]]).T @ areas / areas.sum()
    for axis in range(2):
        centres[:, axis] = np.interp(z, z[present], centres[present, axis])
    every = np.vstack([c for section in contours for c in section])
    moved = np.vstack([c - centres[i] for i, section in enumerate(contours) for c in section])
    if np.prod(np.ptp(moved, axis=0)) > 0.5 * np.prod(np.ptp(every, axis=0)):
        return np.zeros_like(centres)
    return centres


def follow_path(points, z, offsets) -> np.ndarray:
    """Map points lofted in the frame of :func:`path_offsets` back: ``(x, y) + c(z)``.

    Parameters
    ----------
    points : array_like
        ``(p, 3)`` points.
    z : array_like
        ``(n,)`` section positions, increasing.
    offsets : array_like
        ``(n, 2)`` from :func:`path_offsets` (held constant beyond the ends).

    Returns
    -------
    numpy.ndarray
        ``(p, 3)`` float64 copy.

    Examples
    --------
    >>> follow_path([[0.0, 0.0, 0.5]], [0.0, 1.0], [[0.0, 0.0], [2.0, 4.0]]).tolist()
    [[1.0, 2.0, 0.5]]
    """
    out = np.array(points, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    for axis in range(2):
        out[:, axis] += np.interp(out[:, 2], z, offsets[:, axis])
    return out


def _perimeter(contour) -> float:
    return float(np.linalg.norm(contour - np.roll(contour, -1, axis=0), axis=1).sum())


def _check_resolution(resolution, cells_across) -> None:
    if int(resolution) != resolution or resolution < 2:
        msg = f"resolution must be an integer >= 2, got {resolution!r}"
        raise ValueError(msg)
    if not np.isfinite(cells_across) or cells_across <= 0:
        msg = f"cells_across must be a positive number, got {cells_across!r}"
        raise ValueError(msg)


def signed_distance_stack(
    sections,
    z,
    *,
    spacing: float | None = None,
    resolution: int = RESOLUTION,
    cells_across: float = CELLS_ACROSS,
    z_spacing: float | None = None,
    preserve_area: bool = True,
    max_values: int = MAX_GRID_VALUES,
    progress: Progress = None,
) -> SignedDistanceStack:
    """Signed distance of one structure's stack, for an isosurface at level 0.

    Parameters
    ----------
    sections : sequence of sequence of array_like
        ``sections[i]``: the ``(m, 2)`` contours of section ``i``; an empty
        entry means the structure is absent there (the surface closes before it).
    z : array_like
        ``(n,)`` strictly increasing section positions.
    spacing : float, optional
        In-plane grid step. Default: :func:`grid_spacing` of this structure
        (a fraction of its own size), coarsened if needed to fit ``max_values``.
    resolution : int, default: 128
        Grid cells along the structure's larger side when ``spacing`` is not given.
    cells_across : float, default: 12
        Grid cells across the median width of its contours when ``spacing``
        is not given.
    z_spacing : float, optional
        Grid step along z. Default: the gap between the closest sections
        divided by 1, 2, 4 or 8, the fewest planes for which the blending
        between sections loses less than 0.3 % of the volume (evenly spaced
        identical sections: the grid planes are the sections); at least 2
        when the sections are not evenly spaced.
    preserve_area : bool, default: True
        Offset the level of every grid plane between two sections so that its
        area is the linear interpolation of theirs (see Notes).
    max_values : int, default: MAX_GRID_VALUES
        Memory budget: the most grid values (float64) to build (an eighth
        of the machine's memory, at most 100 million).
    progress : callable, optional
        ``progress(fraction)`` called per section.

    Returns
    -------
    SignedDistanceStack
        Grid values, origin, spacing, planes per gap and notes.

    Raises
    ------
    ValueError
        Bad sections (see :func:`check_stack`), a bad parameter, or a grid
        over ``max_values`` with a ``spacing`` or ``z_spacing`` given (the
        message gives the size it would need).

    Notes
    -----
    Each section's field :math:`s_i(x, y)` comes from
    :func:`section_signed_distance`. Between sections, linear interpolation
    along z: :math:`s(x, y, z) = (1 - t) s_i + t s_{i+1} - c(t)`,
    :math:`t = (z - z_i)/(z_{i+1} - z_i)`. Interpolated distances shrink a
    shape that moves or changes size between sections (two equal disks a
    shift :math:`d` apart blend into an ellipse of area
    :math:`\\pi r \\sqrt{r^2 - d^2/4}` half way), so ``preserve_area`` sets
    the offset :math:`c(t)` of each grid plane (:math:`c = 0` on the
    sections) to give it the area :math:`(1 - t) A_i + t A_{i+1}` (areas of
    the planes' zero levels, measured alike); the volume between two sections
    is then the trapezoid :math:`\\Delta z (A_i + A_{i+1}) / 2`, up to what
    the blend between neighbouring grid planes loses; each plane's area is
    raised once more by 2/3 of the shortfall found half way to its
    neighbours (shared between the planes that can move), and the automatic
    z step keeps the rest small.

    A section without the structure, and a padding plane one gap beyond each
    end section, gets :math:`s = |s_{i}|` where a neighbour is inside (the
    larger such value if both are) and the smaller neighbour distance
    elsewhere, so the surface closes with a flat cap half way to it: each
    end section stands for a slab reaching half a gap beyond it, and the
    volume tends to the Cavalieri sum :math:`\\sum_i A_i w_i` of
    :func:`cavalieri_volume`, :math:`w_i` half the gap to each neighbour
    (the full gap at the ends; the section thickness for evenly cut series).
    An isosurface cuts the sharp edge where a cap meets the side by about
    one grid cell, so the volume comes out low by roughly perimeter x
    ``spacing`` x gap / 4 per cap.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> disk = 10 * np.column_stack([np.cos(t), np.sin(t)])
    >>> field = signed_distance_stack([[disk], [disk]], [0.0, 2.0], spacing=1.0)
    >>> field.dimensions, field.spacing.tolist()
    ((25, 25, 4), [1.0, 1.0, 2.0])
    >>> bool((field.values[0] > 0).all() and (field.values[-1] > 0).all())
    True

    A disk that grows from radius 2 to 6 between two sections: the planes
    in between follow the areas, not the radii.

    >>> field = signed_distance_stack([[0.2 * disk], [0.6 * disk]], [0.0, 2.0])
    >>> field.z_steps, field.spacing[2]
    (4, np.float64(0.5))
    """
    contours, z = check_stack(sections, z)
    _check_resolution(resolution, cells_across)
    if int(max_values) != max_values or max_values < 8:
        msg = f"max_values must be an integer >= 8, got {max_values!r}"
        raise ValueError(msg)
    every = np.vstack([c for section in contours for c in section])
    low, high = every.min(axis=0), every.max(axis=0)
    notes: list[str] = []
    given = spacing is not None
    if not given:
        spacing = grid_spacing(contours, resolution=resolution, cells_across=cells_across)
    if not np.isfinite(spacing) or spacing <= 0:
        msg = f"spacing must be a positive number, got {spacing!r}"
        raise ValueError(msg)
    gaps = np.diff(z)
    end_low, end_high = (gaps[0], gaps[-1]) if len(gaps) else (spacing, spacing)
    planes_z = np.concatenate([[z[0] - end_low], z, [z[-1] + end_high]])
    if z_spacing is not None and (not np.isfinite(z_spacing) or z_spacing <= 0):
        msg = f"z_spacing must be a positive number, got {z_spacing!r}"
        raise ValueError(msg)
    uniform = _uniform(planes_z)
    least = 1 if uniform else 2
    step = z_spacing if z_spacing is not None else float(np.diff(planes_z).min()) / least
    if given or z_spacing is not None:
        _check_grid_size(_shape(low, high, spacing), planes_z, step, spacing, max_values)
    else:
        spacing = _fit_budget(low, high, spacing, _plane_count(planes_z, step), max_values, notes)
    shape = _shape(low, high, spacing)
    origin = low - 2.0 * spacing
    fields: list[np.ndarray | None] = [None]
    for done, section in enumerate(contours):
        fields.append(section_signed_distance(section, origin, spacing, shape) if section else None)
        _report(progress, 0.8 * (done + 1) / len(contours))
    fields.append(None)
    present = [f is not None for f in fields]
    filled = [f if f is not None else _absent(fields, i) for i, f in enumerate(fields)]
    areas = [_level_area(f, spacing) for f in filled]
    steps = least
    if z_spacing is None and preserve_area:
        loss = _blend_loss(filled, present, areas, planes_z, spacing)
        steps = _z_steps(loss, least, planes_z, shape, max_values, notes)
        step = float(np.diff(planes_z).min()) / steps
    values, grid_z, dz = _along_z(filled, planes_z, step, present if preserve_area else None, areas, spacing)
    # An exact zero on a grid node makes degenerate isosurface triangles.
    tiny = 1e-6 * spacing
    values[np.abs(values) < tiny] = tiny
    _report(progress, 1.0)
    return SignedDistanceStack(
        values=values,
        origin=np.array([origin[0], origin[1], grid_z]),
        spacing=np.array([spacing, spacing, dz]),
        z_steps=int(steps) if z_spacing is None else max(1, round(float(np.diff(planes_z).min()) / dz)),
        notes=tuple(notes),
    )


def _uniform(planes_z) -> bool:
    gaps = np.diff(planes_z)
    return bool(np.allclose(gaps, gaps[0], rtol=1e-6, atol=0))


def _shape(low, high, spacing) -> tuple[int, int]:
    # Two empty pixels around the contours keep the outer faces outside.
    origin = low - 2.0 * spacing
    return tuple(int(v) for v in np.ceil((high + 2.0 * spacing - origin) / spacing)[::-1] + 1)


def _plane_count(planes_z, step) -> int:
    if _uniform(planes_z) and np.isclose(step, planes_z[1] - planes_z[0], rtol=1e-6, atol=0):
        return len(planes_z)
    return int(np.ceil((planes_z[-1] - planes_z[0]) / step - 1e-9)) + 1


def _check_grid_size(shape, planes_z, step, spacing, max_values) -> None:
    planes = _plane_count(planes_z, step)
    size = planes * shape[0] * shape[1]
    if size > max_values:
        msg = (
            f"the signed-distance grid would hold {size:,} values ({shape[1]} x {shape[0]} x "
            f"{planes}, {8 * size / 1e9:.3g} GB), more than {max_values:,}; use a larger spacing "
            f"(now {spacing:g}) or z spacing (now {step:g}), or a smaller resolution"
        )
        raise ValueError(msg)


def _fit_budget(low, high, spacing, planes, max_values, notes) -> float:
    """The automatic spacing, or the finest coarser one whose grid fits ``max_values``."""
    shape = _shape(low, high, spacing)
    if planes * shape[0] * shape[1] <= max_values:
        return spacing
    pixels = max_values / planes
    if pixels < 36:  # not even 6 x 6 pixels per plane: a grid cannot hold the sections
        msg = (
            f"the signed-distance grid needs {planes:,} planes along z, so even a 6 x 6 grid "
            f"per plane exceeds {max_values:,} values; raise max_values or loft fewer sections"
        )
        raise ValueError(msg)
    wanted = spacing
    # (ex / h + 5)(ey / h + 5) = pixels, solved for h.
    ex, ey = high - low
    a, b, c = pixels - 25.0, -5.0 * (ex + ey), -ex * ey
    spacing = float((-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)) if a > 0 else float(max(ex, ey))
    while True:
        shape = _shape(low, high, spacing)
        if planes * shape[0] * shape[1] <= max_values:
            break
        spacing *= 1.01
    notes.append(
        f"grid step {spacing:.4g} instead of {wanted:.4g} to stay within {max_values:,} grid values "
        f"({shape[1]} x {shape[0]} x {planes}); small features may lose volume"
    )
    return spacing


def _level_area(values, spacing) -> float:
    """Area of ``values < 0`` on one plane, each pixel counted by its sub-pixel share."""
    return float(np.clip(0.5 - values / spacing, 0.0, 1.0).sum() * spacing * spacing)


def _blend_loss(fields, present, areas, planes_z, spacing) -> float:
    """Volume fraction that plain linear blending loses between sections.

    Half way between two sections the blended field's area falls short of
    the mean of theirs by ``d``; the loss over the gap is about 2/3 of
    ``d`` times the gap (a parabola through 0, d, 0).
    """
    gaps = np.diff(planes_z)
    lost = total = 0.0
    for i in range(len(fields) - 1):
        total += 0.5 * (areas[i] + areas[i + 1]) * gaps[i]
        if present[i] and present[i + 1]:
            mid = _level_area(0.5 * (fields[i] + fields[i + 1]), spacing)
            lost += abs(0.5 * (areas[i] + areas[i + 1]) - mid) * gaps[i] * 2.0 / 3.0
    return lost / total if total > 0 else 0.0


def _z_steps(loss, least, planes_z, shape, max_values, notes) -> int:
    """Planes per smallest gap: the fewest whose left-over blending loss is small.

    With one plane per gap nothing is corrected (``loss`` stays); with ``k``
    planes and the corrections of :func:`_keep_areas` about ``loss / k^4``
    is left (measured on moving and growing disks).
    """
    span, smallest = planes_z[-1] - planes_z[0], float(np.diff(planes_z).min())

    def fits(k):
        return (int(np.ceil(span / (smallest / k) - 1e-9)) + 1) * shape[0] * shape[1] <= max_values

    def left(k):
        return loss if k == 1 else loss / k**4

    wanted = next((k for k in (1, 2, 4, 8) if k >= least and left(k) <= BLEND_TOLERANCE), MAX_Z_STEPS)
    steps = wanted
    while steps > least and not fits(steps):
        steps //= 2
    if steps < wanted:
        notes.append(
            f"{steps} grid planes per section gap instead of {wanted} to stay within {max_values:,} "
            f"grid values; the volume may come out up to {100 * left(steps):.2g} % low"
        )
    return steps


def _absent(fields, i) -> np.ndarray:
    neighbours = [fields[k] for k in (i - 1, i + 1) if 0 <= k < len(fields) and fields[k] is not None]
    if not neighbours:
        # Far from any contour: any positive value; the band's reach will do.
        shape = next(f.shape for f in fields if f is not None)
        scale = max(np.abs(f).max() for f in fields if f is not None)
        return np.full(shape, scale)
    depth = np.max([np.where(f < 0, -f, 0.0) for f in neighbours], axis=0)
    near = np.min([np.abs(f) for f in neighbours], axis=0)
    return np.where(depth > 0, depth, near)


def _along_z(fields, planes_z, step, present, areas, spacing):
    """Grid planes from the section planes; with ``present``, area-preserving between sections."""
    gaps = np.diff(planes_z)
    if _uniform(planes_z) and np.isclose(step, gaps[0], rtol=1e-6, atol=0):
        return np.stack(fields), planes_z[0], float(gaps[0])
    span = planes_z[-1] - planes_z[0]
    count = int(np.ceil(span / step - 1e-9)) + 1
    step = span / (count - 1)  # at most the step asked for, ends on the padding planes
    grid_z = planes_z[0] + step * np.arange(count)
    below = np.clip(np.searchsorted(planes_z, grid_z, side="right") - 1, 0, len(planes_z) - 2)
    t = np.clip((grid_z - planes_z[below]) / gaps[below], 0.0, 1.0)
    values = np.empty((count, *fields[0].shape))
    for j, (i, tj) in enumerate(zip(below, t, strict=True)):
        np.multiply(fields[i], 1.0 - tj, out=values[j])
        values[j] += tj * fields[i + 1]
    if present is not None:
        _keep_areas(values, below, t, present, areas, spacing)
    return values, planes_z[0], float(step)


def _keep_areas(values, below, t, present, areas, spacing) -> None:
    """Offset every grid plane between two sections to the linear interpolation of their areas.

    Then once more, each raised by what the blend between it and its
    neighbouring planes loses (2/3 of the shortfall half way, shared between
    the planes that can move), so the volume between two sections is their
    trapezoid even with few planes between them.
    """
    movable = np.array(
        [bool(present[i] and present[i + 1] and 1e-9 < tj < 1 - 1e-9) for i, tj in zip(below, t, strict=True)]
    )
    targets = (1.0 - t) * np.asarray(areas)[below] + t * np.asarray(areas)[below + 1]
    offsets = np.zeros(len(values))
    for j in np.flatnonzero(movable):
        offsets[j] = _level_for_area(values[j], targets[j], spacing)
        values[j] -= offsets[j]
    raise_by = np.zeros(len(values))
    for j in range(len(values) - 1):
        pair = below[j]
        within = below[j + 1] == pair or t[j + 1] < 1e-9  # not across a section
        if not (within and present[pair] and present[pair + 1] and (movable[j] or movable[j + 1])):
            continue
        ends = 0.5 * (_level_area(values[j], spacing) + _level_area(values[j + 1], spacing))
        short = ends - _level_area(0.5 * (values[j] + values[j + 1]), spacing)
        share = 2.0 / 3.0 / (int(movable[j]) + int(movable[j + 1]))
        raise_by[j] += share * short * movable[j]
        raise_by[j + 1] += share * short * movable[j + 1]
    for j in np.flatnonzero(movable & (raise_by != 0)):
        values[j] += offsets[j]
        values[j] -= _level_for_area(values[j], max(targets[j] + raise_by[j], 0.0), spacing)


def _level_for_area(values, target, spacing) -> float:
    """Offset ``c`` with ``_level_area(values - c) == target``, kept inside the grid's faces.

    The area is piecewise linear and increasing in ``c``: Newton steps,
    bisection where they leave the bracket.
    """
    border = min(values[0].min(), values[-1].min(), values[:, 0].min(), values[:, -1].min())
    flat = values.ravel()
    pixel = spacing * spacing
    lo, hi = float(flat.min()) - spacing, float(border) - 0.01 * spacing
    if hi <= lo:
        return 0.0
    c = min(max(0.0, lo), hi)
    for _ in range(60):
        shifted = (flat - c) / spacing
        err = np.clip(0.5 - shifted, 0.0, 1.0).sum() * pixel - target
        if abs(err) <= 1e-6 * max(target, pixel):
            break
        if err > 0:
            hi = c
        else:
            lo = c
        slope = np.count_nonzero(np.abs(shifted) < 0.5) * spacing
        newton = c - err / slope if slope > 0 else np.nan
        c = newton if lo < newton < hi else 0.5 * (lo + hi)
        if hi - lo < 1e-9 * spacing:
            break
    return float(c)
