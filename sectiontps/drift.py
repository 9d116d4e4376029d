"""The slow part of the composed transforms (drift, straightening), removed with ``drift="trend"``.

A local quadratic in z of each section's rotation and translation
(:func:`_local_quadratic`, a Gaussian window of ``DRIFT_SIGMA_SECTIONS``
sections by default) is the stack's trend; what is removed is the share of
it that the pairwise registrations' noise does not explain
(:func:`_trend_shares`).
"""

from __future__ import annotations

import numpy as np

from sectiontps.chain import _about
from sectiontps.rigid import RigidTransform

__all__ = ["DRIFT_SIGMA_SECTIONS"]


#: Default width of the drift filter, in section spacings.
DRIFT_SIGMA_SECTIONS = 5.0


def _default_sigma(ordered) -> float:
    zs = np.array([s.z for s in ordered])
    spacing = float(np.median(np.diff(zs))) if len(zs) > 1 else 1.0
    return DRIFT_SIGMA_SECTIONS * spacing


def _remove_trend(ordered, composed, ref, sigma, trusted):
    """Keep only the departure of the composed transforms from their smooth trend along z.

    The trend is estimated from the ``trusted`` sections only, so one failed
    section cannot bend it, and shrunk towards none by how much of it the
    jitter alone would make (:func:`_trend_shares`).
    """
    centre = np.mean([s.centre for s in ordered if s.structures], axis=0)
    zs = np.array([s.z for s in ordered])
    phi = np.unwrap(np.radians([t.angle_deg for t in composed]))
    shift = np.array([t(centre[None])[0] - centre for t in composed])
    values = np.column_stack([phi, shift])
    smooth, traces = _local_quadratic(zs, values, sigma, trusted)
    shares = _trend_shares(values, smooth, trusted > 0, *traces)
    kept = values - shares * (smooth - smooth[ref])
    transforms = [
        _about(RigidTransform(float(np.degrees(row[0])), row[1:], centre), s.centre)
        for row, s in zip(kept, ordered, strict=True)
    ]
    return transforms, tuple(float(a) for a in shares)


def _trend_shares(values, smooth, trusted, rest_trace: float, trend_trace: float) -> np.ndarray:
    """How much of each column's smooth trend to take out: 1 all of it, 0 none.

    The composed transforms are the mounting errors (independent from section
    to section, variance ``s2``) plus the slow drift. Smoothing white noise
    alone (smoother ``S``, trusted rows, ``C`` centring) leaves a trend of
    expected size ``s2 tr(S^T C S)`` (``trend_trace``); ``s2`` is estimated
    from what the smoother leaves, ``|(I - S) v|^2 / tr((I - S)^T (I - S))``
    (``rest_trace``). The share is the positive-part James-Stein factor
    ``max(0, 1 - s2 tr(S^T C S) / |C S v|^2)``: a trend much larger than the
    jitter could make is taken out whole, one the jitter alone explains is
    left (taking it out would only move sections by the jitter's chance slow
    part).
    """
    shares = []
    for v, sv in zip(values[trusted].T, smooth[trusted].T, strict=True):
        residual = v - sv
        noise = float(residual @ residual) / max(rest_trace, 1e-300)
        trend = sv - sv.mean()
        size = float(trend @ trend)
        shares.append(max(0.0, 1.0 - noise * trend_trace / size) if size > 0 else 0.0)
    return np.array(shares)


def _local_quadratic(z, values, sigma, trusted) -> tuple[np.ndarray, tuple[float, float]]:
    """Gaussian-weighted local quadratic regression of ``values`` (rows) along ``z``.

    Unlike a plain Gaussian average it follows a bend up to the ends of the
    stack instead of flattening it there. The smooth values are linear in
    ``values``, ``S values``; also returns, over the trusted rows,
    ``tr((I - S)^T (I - S))`` and ``tr(S^T C S)`` (``C`` centring), one row of
    ``S`` at a time, so a long stack needs no ``n x n`` matrix.
    """
    out = np.empty_like(values)
    rest, squares, total = 0.0, 0.0, np.zeros(len(z))
    for k, zk in enumerate(z):
        d = (z - zk) / sigma
        w = np.exp(-0.5 * d**2) * trusted
        design = np.column_stack([np.ones_like(d), d, d**2])
        gram = design.T @ (w[:, None] * design)
        if np.linalg.cond(gram) > 1e10:  # too few trusted sections nearby: a local mean
            row = w / max(w.sum(), 1e-300)
        else:
            row = np.linalg.solve(gram, (w[:, None] * design).T)[0]
        out[k] = row @ values
        if trusted[k]:
            square = float(row @ row)
            rest += 1.0 - 2.0 * row[k] + square
            squares += square
            total += row
    count = max(float(np.count_nonzero(trusted)), 1.0)
    return out, (rest, squares - float(total @ total) / count)
