"""The cyclic match of two closed contours resampled alike: every start offset and both directions at once.

Two outlines of one structure on neighbouring sections, resampled by arc
length to the same number of points, differ by a similarity and by where
the moving one "starts" (a cyclic offset) and which way it runs.
:func:`cyclic_similarity_match` solves that for every offset and direction
with one FFT circular cross-correlation (:func:`cyclic_correlations`) and
the closed-form best similarity of each offset (:func:`_similarity` for one
ordering). Points are complex numbers, ``x + iy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sectiontps.contours import as_contour

__all__ = ["CyclicMatch", "cyclic_correlations", "cyclic_similarity_match"]


@dataclass(frozen=True)
class CyclicMatch:
    """The best cyclic correspondence of two equally resampled closed contours.

    Attributes
    ----------
    offset : int
        Cyclic start offset ``s``: point ``j`` of ``a`` corresponds to point
        ``(j + s) mod k`` of ``b`` (or ``(s - j) mod k`` when ``reversed``).
    reversed : bool
        ``b`` runs the other way round than ``a``.
    reflected : bool
        The fit is a reflection (``z_b ~ alpha conj(z_a) + t``) rather than a
        proper similarity; only set when reflections were allowed.
    scale, rotation_deg : float
        ``|alpha|`` and ``arg(alpha)`` of the best similarity, in degrees.
    translation : numpy.ndarray
        ``(2,)``: ``t`` in ``b ~ scale R a + t`` (``a``'s coordinates to ``b``'s).
    residual : float
        Relative RMS misfit, ``sqrt(min |b_s - alpha a - t|^2 / |b - mean(b)|^2)``:
        0 for an exact similarity image, 1 when the fit explains nothing.
    matched : numpy.ndarray
        ``(k, 2)``: ``b`` reordered so that row ``j`` corresponds to ``a[j]``.
    residuals : numpy.ndarray
        ``(2, k)``: the relative residual for every offset, forward (row 0)
        and reversed (row 1), for ambiguity tests.

    See Also
    --------
    cyclic_similarity_match : What returns it.

    Examples
    --------
    ``b`` is ``a`` run the other way round from another start, turned by 30
    degrees and shifted: point ``j`` of ``a`` is point ``(4 - j) mod 32`` of
    ``b``, and the best fit is exact:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    >>> a = np.column_stack([3 * np.cos(t) + 0.4 * np.sin(3 * t), np.sin(t) + 0.3 * np.cos(2 * t)])
    >>> c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    >>> turned = a @ [[c, s], [-s, c]]
    >>> m = cyclic_similarity_match(a, np.roll(turned[::-1], 5, axis=0) + [2, -1])
    >>> m.offset, m.reversed, m.reflected, round(m.scale, 6), round(m.rotation_deg, 6)
    (4, True, False, 1.0, 30.0)
    >>> m.translation.round(6) + 0.0, m.residual < 1e-12
    (array([ 2., -1.]), True)
    >>> bool(np.allclose(m.matched, turned + [2, -1])), m.residuals.shape
    (True, (2, 32))
    """

    offset: int
    reversed: bool
    reflected: bool
    scale: float
    rotation_deg: float
    translation: np.ndarray
    residual: float
    matched: np.ndarray
    residuals: np.ndarray


def _as_complex(points, name: str) -> np.ndarray:
    p = as_contour(points, name=name)
    return p[:, 0] + 1j * p[:, 1]


def cyclic_correlations(za: np.ndarray, zb: np.ndarray) -> np.ndarray:
    """Circular correlations of centred complex contours, both directions.

    Returns ``(2, k)`` complex: row 0 ``c[s] = sum_j conj(a_j) b_{j+s}``,
    row 1 ``c[s] = sum_j conj(a_j) b_{s-j}`` (indices mod ``k``), both by FFT.

    Parameters
    ----------
    za, zb : (k,) complex ndarray
        The two contours' points as ``x + iy``, the same number ``k`` of
        each, resampled alike and centred on their means by the caller
        (they are used as given; :func:`cyclic_similarity_match` centres
        them).

    Returns
    -------
    (2, k) complex ndarray
        Row 0: the correlation for ``b`` run forward from offset ``s``;
        row 1: run backward (reversed direction) from offset ``s``. Its
        modulus is largest at the best offset: the least-squares misfit is
        ``|b|^2 - |c[s]|^2 / |a|^2``.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([3, 1j, -1, 2 - 1j, 0, -2j, 1 + 1j, -1])
    >>> c = cyclic_correlations(a, np.roll(a, 3))   # b_j = a_{j-3}
    >>> int(np.argmax(np.abs(c[0]))), round(float(c[0, 3].real), 6)
    (3, 23.0)
    """
    fa, fb = np.fft.fft(za), np.fft.fft(zb)
    forward = np.fft.ifft(np.conj(fa) * fb)
    # sum_j conj(a_j) b_{s-j} is the circular convolution of conj(a) with b.
    backward = np.fft.ifft(np.fft.fft(np.conj(za)) * fb)
    return np.vstack([forward, backward])


def cyclic_similarity_match(a, b, *, allow_reflection: bool = False) -> CyclicMatch:
    """Best cyclic start offset and direction between two closed contours.

    Parameters
    ----------
    a, b : array_like
        ``(k, 2)`` closed contours with the same number of points, each
        resampled equally by arc length (:func:`sectiontps.contours.resample`).
    allow_reflection : bool, default: False
        Also try reflected fits ``b ~ alpha conj(a) + t`` (a section flipped
        over) and return whichever is better.

    Returns
    -------
    CyclicMatch
        The best offset, direction, similarity and residual.

    Notes
    -----
    With complex coordinates centred on their means, ``a_j`` and ``b_j``, and
    ``b^{(s)}_j = b_{j+s}`` (forward) or ``b_{s-j}`` (reversed), the best
    complex factor ``alpha = scale e^{i phi}`` minimising
    ``E(s) = sum_j |b^{(s)}_j - alpha a_j|^2`` is
    ``alpha(s) = c(s) / |a|^2`` with ``c(s) = sum_j conj(a_j) b^{(s)}_j``, and

    .. math:: E(s) = |b|^2 - |c(s)|^2 / |a|^2 .

    ``c(s)`` for all ``k`` offsets is one circular cross-correlation (forward)
    or convolution (reversed), ``O(k log k)`` by FFT. The translation follows
    from the means, ``t = mean(b) - alpha mean(a)``. A reflection replaces
    ``a`` by ``conj(a)``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> a = np.column_stack([3 * np.cos(t), np.sin(t) + 0.3 * np.cos(2 * t)])
    >>> b = 2 * a @ np.array([[0, 1], [-1, 0]]) + [5, 1]   # rotated 90 deg
    >>> m = cyclic_similarity_match(a, np.roll(b, -10, axis=0))
    >>> m.offset, m.reversed, round(m.scale, 6), round(m.rotation_deg, 6)
    (54, False, 2.0, 90.0)
    """
    za, zb = _as_complex(a, "a"), _as_complex(b, "b")
    k = len(za)
    if len(zb) != k:
        msg = f"a and b must have the same number of points, got {k} and {len(zb)}"
        raise ValueError(msg)
    ma, mb = za.mean(), zb.mean()
    ca, cb = za - ma, zb - mb
    na, nb = float(np.vdot(ca, ca).real), float(np.vdot(cb, cb).real)
    if na <= 0 or nb <= 0:
        which = "a" if na <= 0 else "b"
        msg = f"contour {which} has all its points at one place; it cannot be matched"
        raise ValueError(msg)
    candidates = [(False, cyclic_correlations(ca, cb))]
    if allow_reflection:
        candidates.append((True, cyclic_correlations(np.conj(ca), cb)))
    best = None
    for reflected, corr in candidates:
        energy = np.maximum(nb - np.abs(corr) ** 2 / na, 0.0)
        rel = np.sqrt(energy / nb)
        row, offset = np.unravel_index(int(np.argmin(rel)), rel.shape)
        if best is None or rel[row, offset] < best[0]:
            best = (float(rel[row, offset]), reflected, bool(row), int(offset), corr, rel)
    residual, reflected, backwards, offset, corr, rel = best
    alpha = corr[int(backwards), offset] / na
    source = np.conj(ma) if reflected else ma
    shift = mb - alpha * source
    order = (offset - np.arange(k)) % k if backwards else (np.arange(k) + offset) % k
    matched = np.column_stack([zb.real, zb.imag])[order]
    # |b|^2 - |c|^2/|a|^2 cancels catastrophically near a perfect fit: recompute directly.
    source_pts = np.conj(ca) if reflected else ca
    misfit = cb[order] - alpha * source_pts
    residual = float(np.sqrt(np.vdot(misfit, misfit).real / nb))
    return CyclicMatch(
        offset=offset,
        reversed=backwards,
        reflected=reflected,
        scale=float(abs(alpha)),
        rotation_deg=float(np.degrees(np.angle(alpha))),
        translation=np.array([shift.real, shift.imag]),
        residual=residual,
        matched=matched,
        residuals=rel,
    )


def _similarity(f: np.ndarray, m: np.ndarray) -> tuple[complex, complex]:
    """Least-squares ``m ~ alpha f + t`` in complex coordinates (closed form)."""
    cf = f - f.mean()
    alpha = np.vdot(cf, m - m.mean()) / max(np.vdot(cf, cf).real, 1e-300)
    return alpha, m.mean() - alpha * f.mean()
