"""Units that do not matter: contours far from unit size are matched and stacked in a unit of their own.

:func:`sectiontps.register`, :func:`sectiontps.fit_tps` and
:func:`sectiontps.register_procrustes` divide their landmarks by powers of
two themselves (:func:`sectiontps.tps.landmark_units`). The matching and
the stack have tolerances of their own, tuned on outlines of ordinary
size; for coordinates whose magnitude lies outside :data:`SAFE_MAGNITUDE`
(units of 1e-300 or 1e300) :func:`sectiontps.correspondence.match_sections`
and :func:`sectiontps.stack.register_stack` run on the input divided by a
power of two that brings it to [1, 2), and their results are put back here:
the answer is the same as at ordinary size, up to rounding.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .validation import as_real_array, power_of_two_scale

__all__ = [
    "SAFE_MAGNITUDE",
    "correspondence_in_units",
    "registration_in_units",
    "stack_in_unit",
    "stack_result_in_units",
    "working_unit",
]

#: Coordinates whose largest magnitude lies in this range are used as they
#: are (every result at ordinary scales is untouched).
SAFE_MAGNITUDE = (2.0**-30, 2.0**60)


def working_unit(arrays) -> float:
    """1.0 when the largest magnitude in ``arrays`` is in :data:`SAFE_MAGNITUDE`, else a power of two near it.

    >>> working_unit([np.array([[3.0, 1e-300]])])
    1.0
    >>> unit = working_unit([np.array([[3e-300, 0.0]])])
    >>> unit <= 3e-300 < 2 * unit
    True
    """
    largest = max((float(np.max(np.abs(a))) for a in arrays if np.size(a)), default=0.0)
    if largest == 0 or not np.isfinite(largest) or SAFE_MAGNITUDE[0] <= largest <= SAFE_MAGNITUDE[1]:
        return 1.0
    return power_of_two_scale(np.array([largest]))


def correspondence_in_units(corr, unit: float):
    """A :class:`~sectiontps.correspondence.Correspondence` found in units of ``unit``, in the caller's."""
    if corr is None or unit == 1.0:
        return corr
    return replace(corr, fixed=corr.fixed * unit, moving=corr.moving * unit,
                   translation=corr.translation * unit)


def _rigid_in_units(rigid, unit: float):
    if rigid is None:
        return None
    return type(rigid)(rigid.angle_deg, rigid.translation * unit, rigid.center * unit)


def registration_in_units(reg, unit: float):
    """A :class:`~sectiontps.registration.Registration` of landmarks over ``unit``, in the caller's units.

    Both frames share the unit, so only lengths change: the spline's
    weights, scale, energy and influence have none.
    """
    if reg is None or unit == 1.0:
        return reg
    from .tps import spline_in_units

    rigid = _rigid_in_units(reg.rigid, unit)
    similarity = replace(reg.similarity, translation=reg.similarity.translation * unit)
    spline = None if reg.tps is None else spline_in_units(reg.tps, unit, unit, reg.tps.landmarks * unit)
    return replace(reg, rigid=rigid, translation=rigid.translation, center=rigid.center,
                   similarity=similarity, tps=spline, rms_before=reg.rms_before * unit,
                   rms_after=reg.rms_after * unit)


def _pair_in_units(pair, unit: float):
    if pair is None:
        return None
    return replace(pair, correspondence=correspondence_in_units(pair.correspondence, unit),
                   registration=registration_in_units(pair.registration, unit),
                   rigid=_rigid_in_units(pair.rigid, unit))


def _section_in_units(section, unit: float):
    structures = tuple((name, points * unit) for name, points in section.structures)
    return replace(section, structures=structures)


def stack_result_in_units(result, unit: float):
    """A :class:`~sectiontps.stack.StackResult` registered in units of ``unit`` (x, y), in the caller's."""
    if unit == 1.0:
        return result
    return replace(
        result,
        sections=tuple(_section_in_units(s, unit) for s in result.sections),
        steps=tuple(_pair_in_units(p, unit) for p in result.steps),
        composed=tuple(_rigid_in_units(t, unit) for t in result.composed),
        transforms=tuple(_rigid_in_units(t, unit) for t in result.transforms),
    )


def stack_in_unit(sections) -> tuple[list | None, float]:
    """The sections as :class:`~sectiontps.stack.StackSection` divided by their working unit, and the unit.

    ``(None, 1.0)`` when the stack is of ordinary size (or cannot be read:
    the stack's own checks then say why). The sections keep their order,
    names, z and landmark ids.
    """
    from .sections import StackSection, _from_input

    try:
        items = list(sections)
        parsed = [_from_input(item, index) for index, item in enumerate(items)]
        arrays = [[as_real_array(points, "contour") for _, points, _ in entries] for _, entries, _ in parsed]
    except (TypeError, ValueError):
        return None, 1.0
    unit = working_unit([a for section in arrays for a in section])
    if unit == 1.0:
        return None, 1.0
    out = []
    for (z, entries, name), points in zip(parsed, arrays, strict=True):
        structures = tuple((n, p / unit) for (n, _, _), p in zip(entries, points, strict=True))
        ids = tuple(ids for _, _, ids in entries)
        out.append(StackSection(z, structures, ids, len(out), name))
    return out, unit
