"""The stack as the core sees it: sections at their z, each a list of named contours.

:func:`as_stack` accepts every form a user gives a stack in (``(z,
structures)`` pairs, :class:`StackSection` objects, a series'
:class:`sectiontps.io.series.Section`), checks it where it enters (contours
of fewer than 3 points dropped, self-intersections kept and named, sections
sorted by z, units far apart refused) and returns the sections sorted by z
with the warnings about what was worked around.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sectiontps.contours import arc_length, area_centroid, as_contour, self_intersections, signed_area
from sectiontps.flags import Flag
from sectiontps.validation import ArgumentTypeError, as_real_array, power_of_two_scale

__all__ = ["UNITS_RATIO_MAX", "StackSection", "StackWarning", "as_stack", "middle_section"]


class StackWarning(UserWarning):
    """A stack problem that was worked around (reordered sections, a bad contour)."""


@dataclass(frozen=True)
class StackSection:
    """One section of a stack: its position and its named closed contours.

    Parameters
    ----------
    z : float
        Position along the cutting axis.
    structures : tuple of (str or None, (m, 2) ndarray)
        The closed contours; the name (None when unnamed) pairs structures
        between sections.
    landmark_ids : tuple of ((m,) int ndarray or None)
        Per structure, optional hand-landmark ids per vertex (-1: none);
        equal ids on neighbouring sections are the same landmark.
    index : int
        Position in the input (before sorting by z).
    name : str
        Label used in messages and tables.

    See Also
    --------
    as_stack : Sections of this kind from any form of stack, checked and sorted.

    Examples
    --------
    :func:`as_stack` makes them from what a user gives (and checks it); the
    fields are the registration's input:

    >>> import numpy as np
    >>> square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    >>> (section,), _ = as_stack([(2.5, {"organ": square})])
    >>> section.z, section.index, section.name, [name for name, _ in section.structures]
    (2.5, 0, 'section 0', ['organ'])
    >>> section.centre   # of the structures' areas
    array([2. , 1.5])
    """

    z: float
    structures: tuple
    landmark_ids: tuple
    index: int
    name: str

    @cached_property
    def centre(self) -> np.ndarray:
        """Area-weighted mean of the structures' area centroids (0, 0 when empty; read-only)."""
        centre = _section_centre(self)
        centre.setflags(write=False)
        return centre


def _section_centre(section: StackSection) -> np.ndarray:
    """Area-weighted mean of the structures' area centroids (0, 0 when empty)."""
    if not section.structures:
        return np.zeros(2)
    weights, centres = [], []
    unit = power_of_two_scale(*(pts for _, pts in section.structures))  # exact; areas cannot overflow
    for _, pts in section.structures:
        area = abs(signed_area(pts / unit))
        weights.append(area)
        centres.append(area_centroid(pts) if area > 0 else pts.mean(axis=0))
    weights = np.asarray(weights)
    if weights.sum() <= 0:
        return np.mean(centres, axis=0)
    return np.average(np.asarray(centres), axis=0, weights=weights)


def _structure_entries(structures, where: str):
    """``[(name, points, ids or None), ...]`` from a mapping, an array or a sequence."""
    if isinstance(structures, Mapping):
        return [(str(k), v, None) for k, v in structures.items()]
    arr = None
    try:  # complex values, strings and objects are not converted (an array's: refused, naming it)
        arr = as_real_array(structures, f"{where}, contour 0")
    except ValueError:
        if isinstance(structures, np.ndarray):
            raise
    if arr is not None and arr.ndim == 2:
        return [(None, arr, None)]
    if not isinstance(structures, Sequence) or isinstance(structures, str):
        msg = (
            f"{where}: structures must be a mapping, a sequence or an (m, 2) array, "
            f"got {type(structures).__name__}"
        )
        raise ArgumentTypeError(msg)
    out = []
    for entry in structures:
        if (
            isinstance(entry, tuple | list)
            and len(entry) in (2, 3)
            and (entry[0] is None or isinstance(entry[0], str))
        ):
            out.append((entry[0], entry[1], entry[2] if len(entry) == 3 else None))
        else:
            out.append((None, entry, None))
    return out


def _from_input(item, index: int, stored: bool = False) -> tuple[float, list, str]:
    """(z, entries, name) of one input section of any accepted kind.

    A series section gives its traces in its image frame, or with ``stored``
    in the series' aligned frame (its stored alignment applied exactly).
    """
    if isinstance(item, StackSection):
        entries = [
            (n, p, ids) for (n, p), ids in zip(item.structures, item.landmark_ids, strict=True)
        ]
        return item.z, entries, item.name
    if hasattr(item, "traces") and hasattr(item, "z"):  # sectiontps.io.series.Section
        traces = item.transformed_traces() if stored else item.traces
        entries = [(t.name, t.points, None) for t in traces if t.closed]
        return float(item.z), entries, f"section {getattr(item, 'index', index)}"
    if isinstance(item, tuple | list) and len(item) == 2:
        z, structures = item
        return z, _structure_entries(structures, f"section {index}"), f"section {index}"
    msg = (
        f"section {index} must be a (z, structures) pair, a StackSection or a series Section, "
        f"got {type(item).__name__}"
    )
    raise ArgumentTypeError(msg)


def as_stack(sections, *, stored: bool = False) -> tuple[list[StackSection], list[str]]:
    """Check a stack and sort it by z.

    Returns the sections sorted by z and the warnings about what was worked
    around: sections out of z order (sorted), contours with fewer than 3
    points (dropped), self-intersecting contours (kept), sections left
    without contours (kept, registered to nobody). With ``stored``, series
    sections (:class:`sectiontps.io.series.Section`) give their traces in
    the series' aligned frame instead of their image frame.

    Parameters
    ----------
    sections : iterable
        The stack, in any order, each section one of: a ``(z, structures)``
        pair, ``structures`` a mapping of names to ``(m, 2)`` contours, a
        sequence of contours or of ``(name, contour)`` / ``(name, contour,
        landmark_ids)`` entries (``name`` a str or None, ``landmark_ids``
        ``m`` integers, -1 for none), or one ``(m, 2)`` array; a
        :class:`StackSection` (taken as it is, checked again); or a
        :class:`sectiontps.io.series.Section` (its closed traces; open ones
        are left out). z in the contours' units along the cutting axis.
    stored : bool, default: False
        Series sections give their traces in the series' aligned frame (their
        stored alignment applied) rather than in their image frame; other
        inputs are taken as given either way.

    Returns
    -------
    sections : list of StackSection
        Sorted by z (stable), each with its input position (``index``) and
        a name (``"section <i>"``, or the series section's index), the
        contours as float ``(m, 2)`` arrays.
    notes : list of str
        The warnings, in words, about what was worked around (empty when
        nothing was); the caller decides how to report them.

    Raises
    ------
    ValueError
        An empty stack, a non-finite z, two sections at the same z (named),
        landmark ids that are not one integer per vertex, or a section whose
        outline is more than ``UNITS_RATIO_MAX`` times longer or shorter
        than the median section's (other units).
    sectiontps.validation.ArgumentTypeError
        A section of no accepted kind, a z that is not a number, or
        structures that are neither a mapping, a sequence nor an array.

    Examples
    --------
    Two sections given out of z order, one with a contour of two points:

    >>> import numpy as np
    >>> square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    >>> stack = [(2.0, {"organ": square}), (1.0, [("organ", square + 1), ("cell", [[0, 0], [1, 1]])])]
    >>> ordered, notes = as_stack(stack)
    >>> [(s.z, s.index, [name for name, _ in s.structures]) for s in ordered]
    [(1.0, 1, ['organ']), (2.0, 0, ['organ'])]
    >>> notes
    ['sections were not in z order: sorted by z',
     "section 1, contour 'cell' has 2 points (fewer than 3): dropped"]
    """
    ordered, notes, _ = _checked_stack(sections, stored)
    return ordered, notes


def middle_section(has_contours: Sequence[bool]) -> int:
    """The position of the stack's ``"middle"`` reference section (``reference="middle"``).

    The middle one of the sections with contours, in z order; of an even
    number of them the lower of the two middle ones. The stack registration
    (:func:`sectiontps.stack.register_stack`) picks its reference so; what
    else has to name that section (the demo's nominal values on the command
    line) asks here, so that the rule is written once.

    Parameters
    ----------
    has_contours : sequence of bool
        Per section, in z order, whether it has a contour.

    Returns
    -------
    int
        The position of the middle section in ``has_contours``.

    Raises
    ------
    ValueError
        No section has a contour.

    Examples
    --------
    >>> middle_section([False, True, True, True, True, False])
    2
    >>> middle_section([True, False, True])
    0
    """
    filled = [i for i, has in enumerate(has_contours) if has]
    if not filled:
        msg = "no section of the stack has a contour"
        raise ValueError(msg)
    return filled[(len(filled) - 1) // 2]


def _checked_stack(sections, stored: bool = False):
    """:func:`as_stack` and, per sorted section, the flags its contours earned."""
    items = list(sections)
    if not items:
        msg = "the stack has no sections"
        raise ValueError(msg)
    notes: list[str] = []
    parsed, earned = [], []
    for index, item in enumerate(items):
        z, entries, name = _from_input(item, index, stored)
        flags: set[Flag] = set()
        try:
            z = float(z)
        except (TypeError, ValueError, OverflowError):
            msg = f"{name}: z must be a number, got {z!r}"
            raise ArgumentTypeError(msg) from None
        if not np.isfinite(z):
            msg = f"{name}: z must be finite, got {z!r}"
            raise ValueError(msg)
        structures, ids_list = [], []
        for k, (sname, pts, ids) in enumerate(entries):
            label = f"{name}, contour {sname if sname is not None else k!r}"
            arr = as_real_array(pts, label)
            if arr.ndim == 2 and len(arr) < 3:
                notes.append(f"{label} has {len(arr)} points (fewer than 3): dropped")
                flags.add(Flag.DROPPED_CONTOUR)
                continue
            arr = as_contour(arr, name=label)
            if ids is not None:
                ids = np.asarray(ids).reshape(-1)
                if len(ids) != len(arr) or not np.issubdtype(ids.dtype, np.integer):
                    msg = (
                        f"{label}: landmark ids must be {len(arr)} integers, "
                        f"got {ids.dtype} of shape {ids.shape}"
                    )
                    raise ValueError(msg)
            crossings = self_intersections(arr)
            if crossings:
                flags.add(Flag.SELF_INTERSECTING)
                notes.append(
                    f"{label} intersects itself ({len(crossings)} crossing segment pairs, first "
                    f"{crossings[0]}): kept, but its area and matching may be wrong"
                )
            structures.append((sname, arr))
            ids_list.append(ids)
        if not structures:
            notes.append(f"{name} has no contour: kept, not registered")
        parsed.append(StackSection(z, tuple(structures), tuple(ids_list), index, name))
        earned.append(flags)
    zs = np.array([s.z for s in parsed])
    order = np.argsort(zs, kind="stable")
    dup = [
        (parsed[order[i]], parsed[order[i + 1]])
        for i in range(len(order) - 1)
        if zs[order[i]] == zs[order[i + 1]]
    ]
    if dup:
        shown = "; ".join(f"{a.name} and {b.name} at z = {a.z:g}" for a, b in dup)
        msg = f"sections share a z position: {shown}"
        raise ValueError(msg)
    if (np.diff(zs) < 0).any():
        notes.insert(0, "sections were not in z order: sorted by z")
    _check_units(parsed)
    return [parsed[i] for i in order], notes, [earned[i] for i in order]


#: A section whose outline is this many times longer or shorter than the
#: stack's median section's is taken to be in other units (an organ's tip is
#: a few hundred times smaller at most): refused where it enters.
UNITS_RATIO_MAX = 1e5


def _check_units(parsed: list[StackSection]) -> None:
    """Refuse a section whose outline length is out of all proportion to the others' (other units)."""
    lengths = np.array([sum(arc_length(p) for _, p in s.structures) for s in parsed])
    has = lengths > 0
    if has.sum() < 2:
        return
    median = float(np.median(lengths[has]))
    for section, length in zip(parsed, lengths, strict=True):
        if length > 0 and max(length / median, median / length) > UNITS_RATIO_MAX:
            msg = (f"{section.name}: its contours are {length / median:.3g} times as long as the "
                   f"median section's (more than {UNITS_RATIO_MAX:g} times longer or shorter): "
                   "are all sections in the same units?")
            raise ValueError(msg)
