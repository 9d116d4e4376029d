"""The chain of neighbours: who registers onto whom, failed pairs routed round, the composition.

Every section is registered onto its neighbour on the side of the nearest
root (the reference section, or the sections placed by their block-face
references); a pair that fails, or whose turn or shift the traces do not
determine, is not composed into the sections beyond it: those are
registered past it (:data:`MAX_SKIP`). Without a prior from the user the
stack learns one from its confident pairs (:func:`_rematch`).
:func:`_compose` composes the pairwise transforms towards the roots.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sectiontps.contours import listed
from sectiontps.flags import Flag
from sectiontps.pairwise import PairResult, _run_pairs
from sectiontps.rigid import RigidTransform
from sectiontps.sections import StackSection, as_stack, middle_section

__all__: list[str] = []


def _reference_position(reference, sections: list[StackSection]) -> int:
    middle = middle_section([bool(s.structures) for s in sections])  # also: no contour at all is refused
    if reference == "middle":
        return middle
    if isinstance(reference, bool) or not isinstance(reference, int | np.integer):
        msg = f"reference must be 'middle' or a section index, got {reference!r}"
        raise ValueError(msg)
    matches = [i for i, s in enumerate(sections) if s.index == int(reference)]
    if not matches:
        msg = f"reference {reference} is not a section index (0 to {len(sections) - 1})"
        raise ValueError(msg)
    if not sections[matches[0]].structures:
        msg = f"reference section {reference} ({sections[matches[0]].name}) has no contour"
        raise ValueError(msg)
    return matches[0]


def _neighbours(sections: list[StackSection], roots, blocked=frozenset()) -> list[int]:
    """Per section with contours, the next section with contours towards its root.

    Its root is the nearest one (a tie goes to the lower) whose side towards
    the section is not ``blocked`` (``(root, +1 or -1)``: a section on that
    side could not be registered onto it), else the nearest. The roots (the
    reference section, or the sections placed by their references) get -1,
    as do sections without contours.
    """
    placed = np.sort(np.fromiter(roots, dtype=int))
    out = [-1] * len(sections)
    for i, section in enumerate(sections):
        if i in roots or not section.structures:
            continue
        k = int(np.searchsorted(placed, i))
        candidates = [int(placed[j]) for j in (k - 1, k) if 0 <= j < len(placed)]
        open_ = [r for r in candidates if (r, 1 if i > r else -1) not in blocked] or candidates
        root = min(open_, key=lambda r: (abs(i - r), r))
        out[i] = _next_with_contours(sections, i, 1 if root > i else -1)  # the root has some
    return out


def _next_with_contours(sections, i: int, step: int) -> int:
    """The first section with contours after ``i`` in direction ``step`` (-1: none)."""
    j = i + step
    while 0 <= j < len(sections) and not sections[j].structures:
        j += step
    return j if 0 <= j < len(sections) else -1


def _other_side(sections, neighbours, roots, i: int) -> int | None:
    """The section with contours past ``i``, away from its neighbour, if its chain avoids ``i``."""
    nb = neighbours[i]
    if nb < 0:
        return None
    j = _next_with_contours(sections, i, 1 if i > nb else -1)
    if j < 0:
        return None
    k = j
    while k >= 0 and k not in roots:
        if k == i:
            return None
        k = neighbours[k]
    return j if k in roots else None


def _chain_order(neighbours, roots) -> list[int]:
    """All positions, each after the neighbour it is registered onto."""
    depth = [-1] * len(neighbours)
    for i in range(len(neighbours)):
        path, j = [], i
        while depth[j] < 0 and j not in roots and neighbours[j] >= 0:
            path.append(j)
            j = neighbours[j]
        level = max(depth[j], 0)
        depth[j] = level
        for k in reversed(path):
            level += 1
            depth[k] = level
    return sorted(range(len(neighbours)), key=lambda i: depth[i])


#: A section whose registration failed is skipped: the next one is registered
#: past it, to the last good section, over at most this many failed ones.
MAX_SKIP = 2


def _register_chain(ordered, roots, kwargs, executor, progress, steps=None):
    """Register every section but the roots to its neighbour; re-register past failed sections.

    A failed pair, or one whose turn or shift the traces do not determine,
    must not be composed into the sections beyond it (:attr:`PairResult.composable`),
    so those are registered again to that section's own neighbour (at most
    ``MAX_SKIP`` such sections skipped in a row). ``steps`` holds the roots'
    own registrations, if any.
    """
    neighbours = _neighbours(ordered, roots)
    steps = list(steps) if steps is not None else [None] * len(ordered)
    blocked: set[tuple[int, int]] = set()
    crossed: set[int] = set()
    todo = [i for i, nb in enumerate(neighbours) if nb >= 0]
    report = progress if progress is not None else (lambda fraction: None)
    report(0.0)
    total = len(todo)
    done = 0
    tried: dict[int, tuple] = {}
    while todo:
        pairs = {i: (ordered[neighbours[i]], ordered[i]) for i in todo}
        for i, result in _run_pairs(pairs, kwargs, executor):
            steps[i] = result
            done += 1
            report(min(1.0, done / max(total, 1)))
        _rematch(ordered, neighbours, steps, list(pairs), kwargs, executor)
        for i, first in tried.items():  # failed the other way too: the first try stands
            if not steps[i].composable:
                neighbours[i], steps[i] = first
        tried = {}
        todo = []
        # a root that its neighbour on one side cannot be registered onto does
        # not seed that side: those sections go to the root beyond them
        sides = {(nb, 1 if i > nb else -1) for i, nb in enumerate(neighbours)
                 if nb in roots and not steps[i].composable}
        if len(roots) > 1 and sides - blocked:
            before = _neighbours(ordered, roots, blocked)
            blocked |= sides
            for i, nb in enumerate(_neighbours(ordered, roots, blocked)):
                if nb >= 0 and (nb > i) != (before[i] > i):  # its side of the stack changed
                    neighbours[i], steps[i] = nb, None
                    todo.append(i)
        # a section that fails onto one side is tried once onto the other,
        # where the section there does not depend on it (registered past
        # it, or chained to another root)
        for i in range(len(ordered)):
            if i in crossed or steps[i] is None or steps[i].composable:
                continue
            other = _other_side(ordered, neighbours, roots, i)
            if other is not None:
                crossed.add(i)
                tried[i] = (neighbours[i], steps[i])
                neighbours[i] = other
                todo.append(i)
        for i in _chain_order(neighbours, roots):
            parent = neighbours[i]
            if parent < 0 or parent in roots or steps[parent] is None or steps[parent].composable:
                continue
            further = neighbours[parent]
            # sections with contours strictly between i and its new neighbour
            skipped = sum(
                1 for j in range(min(i, further) + 1, max(i, further)) if ordered[j].structures
            )
            if skipped > MAX_SKIP:
                continue
            neighbours[i] = further
            todo.append(i)
        total += len(todo)
    report(1.0)
    return neighbours, steps


def _rematch(ordered, neighbours, steps, batch, kwargs, executor) -> None:
    """Match again, within the turns the stack's confident pairs show, the pairs far outside them.

    Without a prior from the user every turn is as likely as any other, but
    a stack's sections are mounted alike: once ``LEARN_PAIRS`` pairs are
    confident (passed, their turn determined), a pair of ``batch`` that
    failed, or that turns by more than ``LEARN_FACTOR`` times the 90th
    percentile of their turns (and ``JUMP_DEG`` beyond it), is matched again
    with ``max_rotation`` at that limit. An answer found within it replaces
    the first (flagged ``rematched``); a confident answer outside it that is
    not confirmed within it is flagged failed, so it is not composed further.
    """
    confident = [
        abs(s.transform.angle_deg)
        for s in steps
        if s is not None and s.ok and Flag.ROTATION_UNDETERMINED not in s.flags
    ]
    if len(confident) < LEARN_PAIRS:
        return
    spread = float(np.percentile(confident, 90))
    limit = min(max(LEARN_FACTOR * spread, spread + JUMP_DEG), 180.0)
    user = kwargs["match_options"].get("max_rotation")
    if user is not None and limit >= user:  # the user's own limit is as tight already
        return
    far = [
        i
        for i in batch
        if steps[i] is not None and (not steps[i].ok or abs(steps[i].transform.angle_deg) > limit)
    ]
    if not far:
        return
    within = {**kwargs, "match_options": {**kwargs["match_options"], "max_rotation": limit}}
    again = {i: (ordered[neighbours[i]], ordered[i]) for i in far}
    for i, result in _run_pairs(again, within, executor):
        first = steps[i]
        if result.ok:
            steps[i] = replace(result, flags=(*result.flags, Flag.REMATCHED))
        elif first.ok:
            problem = (
                f"it turns by {first.transform.angle_deg:.1f} degrees, far beyond the "
                f"{spread:.1f} degrees that 90 % of the stack's confident pairs keep within, "
                f"and matched within {limit:.1f} degrees it fails ({result.error})"
            )
            steps[i] = replace(first, error=problem, flags=(*first.flags, Flag.REMATCHED))


#: The stack learns how far its confident pairs turn once it has this many.
LEARN_PAIRS = 5


#: A pair turning further than this many times the 90th percentile of the
#: confident pairs' turns (and at least ``JUMP_DEG`` further) is matched again
#: within that range.
LEARN_FACTOR = 3.0


#: A section whose turn differs from its neighbours' by more than this many
#: degrees is flagged ``jump`` (where neighbours should agree).
JUMP_DEG = 10.0


def _compose(ordered, neighbours, steps, roots) -> list[RigidTransform]:
    """``A_k = A_{n(k)} T_k^{-1}``, walking out from the roots (``{position: A}``)."""
    out: list[RigidTransform | None] = [None] * len(ordered)
    for i, placed in roots.items():
        out[i] = placed
    for i in _chain_order(neighbours, roots):
        if i in roots:
            continue
        nb = neighbours[i]
        if nb < 0:  # no contour: take the nearest composed section's transform
            continue
        out[i] = _about(out[nb] @ steps[i].transform.inverse(), ordered[i].centre)
    for i in range(len(ordered)):
        if out[i] is None:
            out[i] = _nearest_transform(out, i)
    return out


def _about(t: RigidTransform, centre) -> RigidTransform:
    return RigidTransform.from_matrix(t.matrix, center=centre)


def _nearest_transform(transforms, i: int) -> RigidTransform:
    known = [j for j, t in enumerate(transforms) if t is not None and j != i]
    return transforms[min(known, key=lambda j: (abs(j - i), j))]


def _share(progress, start: float, stop: float):
    """The progress callback of one pass, reporting into ``[start, stop]``."""
    if progress is None:
        return None
    return lambda fraction: progress(start + (stop - start) * fraction)


def _wrapped(degrees: float) -> float:
    """The angle in [-180, 180)."""
    return (degrees + 180.0) % 360.0 - 180.0


def _reference_outlines(ordered, references) -> tuple[list[StackSection | None], list[str]]:
    """Per section, the reference outline at its z (None where there is none).

    Raises ValueError when no section with contours has a reference with
    contours at its z; names the sections without one in a note otherwise.
    """
    refs, notes = as_stack(references)
    notes = [f"references: {note}" for note in notes]
    zs = np.array([s.z for s in ordered])
    spacing = float(np.median(np.diff(zs))) if len(zs) > 1 else 1.0
    tolerance = 1e-3 * spacing
    usable = [r for r in refs if r.structures]
    found = np.array([r.z for r in usable])
    targets, missing = [], []
    for section in ordered:
        target = None
        if section.structures:
            near = np.flatnonzero(np.abs(found - section.z) <= tolerance)
            if near.size:
                target = replace(usable[near[0]], name=f"reference {usable[near[0]].name}")
            else:
                missing.append(f"{section.name} (z = {section.z:g})")
        targets.append(target)
    if not missing:
        return targets, notes
    shown = listed(missing, limit=8)
    filled = sum(1 for s in ordered if s.structures)
    if len(missing) == filled:
        have = listed((f"{z:g}" for z in found), limit=8)
        msg = (
            f"no section with contours has a reference outline at its z: {shown} (the "
            f"references with contours are at z = {have or 'nowhere'})"
        )
        raise ValueError(msg)
    notes.append(
        f"references: {len(missing)} of {filled} sections with contours have no reference "
        f"outline at their z ({shown}): registered onto their neighbours towards the nearest "
        f"section placed by its reference"
    )
    return targets, notes


def _align_to_references(ordered, targets, ref, kwargs, executor, progress):
    """Sections onto their reference outlines; the rest chained onto the nearest placed one.

    The roots are the sections whose registration onto their reference
    passed (``A_k = T_k^{-1}``); every other section with contours is
    registered onto its neighbour towards the nearest root and composed from
    there, as without references. Without any root, the reference section
    is the one root (``A = I``).
    """
    pairs = {i: (t, s) for i, (t, s) in enumerate(zip(targets, ordered, strict=True)) if t is not None}
    steps: list[PairResult | None] = [None] * len(ordered)
    report = _share(progress, 0.0, len(pairs) / len(ordered)) or (lambda fraction: None)
    report(0.0)
    # a section is compressed against its block face: a similarity would let
    # the matched points slide along the outline (neighbours are compressed alike)
    onto_faces = {**kwargs, "match_options": {"model": "affine", **kwargs["match_options"]}}
    for done, (i, result) in enumerate(_run_pairs(pairs, onto_faces, executor), start=1):
        steps[i] = result
        report(done / len(pairs))
    roots = {
        i: _about(steps[i].transform.inverse(), ordered[i].centre)
        for i in pairs
        if steps[i].composable
    }
    unplaced = {i: steps[i].why_not_composable for i in pairs if not steps[i].composable}
    for i in unplaced:
        steps[i] = None
    if not roots:
        roots = {ref: RigidTransform()}
    neighbours, steps = _register_chain(
        ordered, roots, kwargs, executor, _share(progress, len(pairs) / len(ordered), 1.0), steps
    )
    composed = _compose(ordered, neighbours, steps, roots)
    return neighbours, steps, composed, composed, (), unplaced
