"""Microtome compression: a section shortened along the cutting direction, and undone.

:func:`check_compression` checks the ``(factor, cutting_direction_deg)`` a
user gives; :func:`decompress` stretches points back along that direction
about a centre (the section's own, so that its placement is kept).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sectiontps.sections import StackSection

__all__ = ["check_compression", "decompress"]


def check_compression(compression) -> tuple[float, float] | None:
    """``(factor, cutting_direction_deg)`` as floats, or None for no correction (also factor 1).

    Parameters
    ----------
    compression : (float, float) or None
        ``(factor, cutting_direction_deg)`` as the user gives it, a pair of
        numbers: ``factor`` the section's
        length over the block face's along the cutting direction, in (0, 1]
        (1: none); ``cutting_direction_deg`` the knife's direction in
        degrees from the x axis (of the reference section's frame, in
        :func:`register_stack`), any finite angle. None: no correction.

    Returns
    -------
    (float, float) or None
        ``(factor, cutting_direction_deg)`` as floats, the angle as given
        (not wrapped); None for None and for a factor of exactly 1.

    Raises
    ------
    ValueError
        Not a pair of finite numbers, or a factor outside (0, 1] (a section
        is never longer than the block face it was cut from), naming the value.

    Examples
    --------
    >>> check_compression((0.9, 30))
    (0.9, 30.0)
    >>> check_compression((1.0, 30)) is None
    True
    >>> check_compression((1.2, 30))
    Traceback (most recent call last):
    ...
    ValueError: compression factor must be in (0, 1] (section height / block face height), got 1.2
    """
    if compression is None:
        return None
    try:
        factor, direction = (float(v) for v in compression)
    except (TypeError, ValueError):
        msg = f"compression must be None or (factor, cutting_direction_deg), got {compression!r}"
        raise ValueError(msg) from None
    if not np.isfinite(direction):
        msg = f"compression cutting direction must be a finite angle in degrees, got {direction!r}"
        raise ValueError(msg)
    if not (np.isfinite(factor) and 0.0 < factor <= 1.0):
        msg = (
            "compression factor must be in (0, 1] (section height / block face height), "
            f"got {factor!r}"
        )
        raise ValueError(msg)
    return None if factor == 1.0 else (factor, direction)


def decompress(points, factor: float, direction_deg: float, center) -> np.ndarray:
    """Undo a section's compression along the cutting direction.

    Parameters
    ----------
    points : (m, 2) array_like
        Points of the section as cut (compressed).
    factor : float
        Compression, in (0, 1]: section length / block face length along the
        cutting direction, as measured by the user.
    direction_deg : float
        Cutting direction (the knife's travel) in the section's frame,
        degrees from the x axis.
    center : (2,) array_like
        The point that stays in place.

    Returns
    -------
    (m, 2) ndarray
        The points stretched by ``1 / factor`` along the cutting direction.

    Notes
    -----
    With the unit cutting direction :math:`u = (\\cos\\alpha, \\sin\\alpha)` and
    the factor :math:`s`, the cut compresses a section to
    :math:`c + (I - (1 - s) u u^T)(x - c)`; its inverse, applied here, is

    .. math:: x' = c + \\left(I + (1/s - 1)\\, u u^T\\right)(x - c),

    which leaves the component across the cut alone and multiplies areas by
    :math:`1/s`. The compression is not visible in the sections themselves
    (neighbours are compressed alike), so it has to be measured: block face
    height over section height.

    Examples
    --------
    A circle of radius 10 cut along the x axis at 80 % comes back round:

    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    >>> cut = np.column_stack([8 * np.cos(t), 10 * np.sin(t)])
    >>> np.round(np.hypot(*decompress(cut, 0.8, 0.0, (0, 0)).T), 12)
    array([10., 10., 10., 10., 10., 10., 10., 10.])
    """
    points = np.asarray(points, dtype=float)
    centre = np.asarray(center, dtype=float)
    a = np.radians(direction_deg)
    u = np.array([np.cos(a), np.sin(a)])
    offset = points - centre
    return centre + offset + (1.0 / factor - 1.0) * np.outer(offset @ u, u)


def _decompressed(section: StackSection, factor: float, direction: float) -> StackSection:
    """The section with every contour stretched about the centroid of all its contour points."""
    if not section.structures:
        return section
    centre = np.vstack([p for _, p in section.structures]).mean(axis=0)
    structures = tuple(
        (name, decompress(pts, factor, direction, center=centre))
        for name, pts in section.structures
    )
    return replace(section, structures=structures)
