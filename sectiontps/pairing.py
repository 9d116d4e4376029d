"""Which structure of one section is which of the other: by name, then by position.

:func:`_structures` normalises what a user gives as a section (one contour,
a mapping of names to contours, a sequence of contours or of ``(name,
contour)`` pairs); :func:`_pair_structures` pairs the structures of two
sections, by name where a name is unique, by the positions of their
centroids after a first alignment of the whole section otherwise (a
Hungarian assignment, :func:`scipy.optimize.linear_sum_assignment`).
Private to :func:`sectiontps.correspondence.match_sections`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from sectiontps.contours import as_contour, resample, signed_area
from sectiontps.cyclic import _similarity, cyclic_correlations
from sectiontps.validation import ArgumentTypeError, as_real_array

__all__: list[str] = []


def _structures(section, side: str) -> list[tuple[str | None, np.ndarray]]:
    """Normalise a section to ``[(name or None, (m, 2) points), ...]``."""
    if isinstance(section, Mapping):
        items = [(str(k), v) for k, v in section.items()]
    else:
        try:  # complex values, strings and objects are not converted (an array's: refused, naming it)
            arr = as_real_array(section, side)
        except ValueError:
            if isinstance(section, np.ndarray):
                raise
            arr = None
        if arr is not None and arr.ndim == 2:
            items = [(None, arr)]
        elif isinstance(section, Sequence) and not isinstance(section, str):
            items = []
            for entry in section:
                if (
                    isinstance(entry, tuple | list)
                    and len(entry) == 2
                    and (entry[0] is None or isinstance(entry[0], str))
                ):
                    items.append((entry[0], entry[1]))
                else:
                    items.append((None, entry))
        else:
            msg = (
                f"{side} must be an (m, 2) contour, a mapping of names to contours or a "
                f"sequence of contours or (name, contour) pairs, got {type(section).__name__}"
            )
            raise ArgumentTypeError(msg)
    if not items:
        msg = f"{side} has no contour"
        raise ValueError(msg)
    out = []
    for i, (name, pts) in enumerate(items):
        label = name if name is not None else f"#{i}"
        out.append((name, as_contour(pts, name=f"{side} contour {label!r}")))
    return out


def _label(entry, i: int) -> str:
    return entry[0] if entry[0] is not None else f"#{i}"


def _centroid_radius(points: np.ndarray) -> tuple[np.ndarray, float]:
    area = abs(signed_area(points))
    centre = points.mean(axis=0)
    return centre, max(np.sqrt(area / np.pi), 1e-12 * (1 + float(np.abs(points).max())))


def _pair_structures(fixed, moving) -> list[tuple[int, int]]:
    """Pair structures by name; repeated names and unnamed contours by position.

    A name present once in each section pairs directly. The rest (two
    kidneys, unnamed contours) are paired by centroid position after a first
    alignment of the whole section (see :func:`_first_alignments`), group by
    group: same name with same name, unnamed with unnamed.
    """
    groups_f: dict = {}
    groups_m: dict = {}
    for i, (name, _) in enumerate(fixed):
        groups_f.setdefault(name, []).append(i)
    for j, (name, _) in enumerate(moving):
        groups_m.setdefault(name, []).append(j)
    pairs, crowded = [], []
    for name, members in groups_f.items():
        others = groups_m.get(name, [])
        if not others:
            continue
        if len(members) == 1 and len(others) == 1:
            pairs.append((members[0], others[0]))
        else:
            crowded.append((members, others))
    if not crowded:
        return pairs
    geometry_f = [_centroid_radius(p) for _, p in fixed]
    geometry_m = [_centroid_radius(p) for _, p in moving]
    best = None
    for alpha, t in _first_alignments(fixed, moving, pairs, geometry_f, geometry_m):
        found, cost_sum = [], 0.0
        for members, others in crowded:
            mapped = np.array([alpha * complex(*geometry_f[i][0]) + t for i in members])
            target = np.array([complex(*geometry_m[j][0]) for j in others])
            radius = np.array([geometry_f[i][1] * abs(alpha) for i in members])
            cost = np.abs(mapped[:, None] - target[None, :]) / radius[:, None]
            rows, cols = linear_sum_assignment(cost)
            keep = cost[rows, cols] < 1.0
            found += [(members[r], others[c]) for r, c in zip(rows[keep], cols[keep], strict=True)]
            cost_sum += float(cost[rows, cols][keep].sum())
        score = (len(found), -cost_sum)
        if best is None or score > best[0]:
            best = (score, found)
    return pairs + best[1]


def _first_alignments(fixed, moving, pairs, geometry_f, geometry_m):
    """Candidate similarities (alpha, t) of the whole section, for pairing by position.

    From the centroids of the structures already paired by name (when there
    are two or more), from the few best cyclic matches of the largest contour
    of each section, and a plain shift of the mean centroid.
    """
    out = []
    if len(pairs) >= 2:
        f = np.array([complex(*geometry_f[i][0]) for i, _ in pairs])
        m = np.array([complex(*geometry_m[j][0]) for _, j in pairs])
        out.append(_similarity(f, m))
    big_f = fixed[int(np.argmax([r for _, r in geometry_f]))][1]
    big_m = moving[int(np.argmax([r for _, r in geometry_m]))][1]
    a, b = resample(big_f, 128), resample(big_m, 128)
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    ca, cb = za - za.mean(), zb - zb.mean()
    na, nb = np.vdot(ca, ca).real, np.vdot(cb, cb).real
    corr = cyclic_correlations(ca, cb).reshape(-1)
    for c in corr[np.argsort(nb - np.abs(corr) ** 2 / na)[:4]]:
        alpha = c / na
        out.append((alpha, zb.mean() - alpha * za.mean()))
    shift = np.mean([c for c, _ in geometry_m], axis=0) - np.mean(
        [c for c, _ in geometry_f], axis=0
    )
    out.append((1.0 + 0j, complex(*shift)))
    return out
