"""One section registered onto its neighbour: landmark pairs found, fitted, judged.

:func:`register_pair` is a top-level function of plain data, so an
executor can run it in another process (:func:`_run_pairs` sends runs of
neighbouring pairs to the workers); what it returns (:class:`PairResult`)
says whether the pair may be composed into the sections beyond it.
"""

from __future__ import annotations

from collections.abc import Mapping
from concurrent.futures import as_completed
from dataclasses import dataclass

import numpy as np

from sectiontps.correspondence import (
    DEFAULT_MAX_AMBIGUITY,
    DEFAULT_MAX_RESIDUAL,
    Correspondence,
    match_sections,
)
from sectiontps.errors import RegistrationError
from sectiontps.flags import Flag
from sectiontps.landmarks import distinct_mask
from sectiontps.registration import Registration, register, register_procrustes
from sectiontps.rigid import RigidTransform
from sectiontps.sections import StackSection

__all__ = ["BEST_GUESS_RESIDUAL", "PairResult", "register_pair"]


#: A pair flagged as failed keeps its fit as the section's best guess only
#: when its residual is below this many times ``max_residual`` (and it is not
#: ambiguous); otherwise the section is carried with its neighbour.
BEST_GUESS_RESIDUAL = 1.25


#: A pair whose fit scales outside this range is degenerate (sections are
#: cut from one block: neighbours are never half or twice the size).
SCALE_RANGE = (0.5, 2.0)


@dataclass(frozen=True)
class PairResult:
    """The registration of one section onto its neighbour towards the reference.

    Attributes
    ----------
    correspondence : Correspondence or None
        The landmark pairs (fixed = neighbour, moving = this section).
    registration : Registration or None
        The fit; None when there are no usable pairs (none matched, a mirror
        image, an ambiguous rotation) or the fit was refused. Pairs flagged as failed are still
        fitted: the result is the section's best guess, but it is not composed
        into the sections beyond it.
    error : str or None
        Why the registration is not to be trusted (None when it is).
    flags : tuple of Flag
        The reasons this pair is marked, as decided while matching and
        fitting it (:class:`sectiontps.flags.Flag`).
    rigid : RigidTransform or None
        The rigid step composed into the stack when it is not the fit's own:
        a component the traces do not determine (the turn of a round
        outline) is kept at its prior, no relative change.

    See Also
    --------
    register_pair : What returns it.

    Examples
    --------
    A round outline does not tell its turn: the pair is trusted (``ok``), its
    shift is used, its turn is kept at the prior (none), and the stack does
    not compose further sections through it:

    >>> import numpy as np
    >>> from sectiontps.stack import as_stack
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> circle = np.column_stack([30 * np.cos(t), 30 * np.sin(t)])
    >>> (s0, s1), _ = as_stack([(0.0, {"cell": circle}), (1.0, {"cell": circle + [2, 1]})])
    >>> pair = register_pair(s0, s1, method="procrustes")
    >>> pair.ok, pair.composable, [flag.value for flag in pair.flags]
    (True, False, ['rotation-undetermined'])
    >>> pair.transform.angle_deg, pair.transform.translation.round(6) + 0.0
    (0.0, array([2., 1.]))
    """

    correspondence: Correspondence | None
    registration: Registration | None
    error: str | None
    flags: tuple = ()
    rigid: RigidTransform | None = None

    @property
    def ok(self) -> bool:
        """True when the registration can be trusted and composed into the stack."""
        return self.error is None and self.registration is not None

    @property
    def composable(self) -> bool:
        """True when the sections beyond may be composed through this one: trusted, and the
        traces determine both its turn and its shift (a step kept at its prior places this
        section as well as can be, but passes no information on)."""
        return self.ok and not {Flag.ROTATION_UNDETERMINED, Flag.TRANSLATION_UNDETERMINED} & set(self.flags)

    @property
    def why_not_composable(self) -> str:
        """Why :attr:`composable` is False, in words (empty when it is True)."""
        if self.composable:
            return ""
        return self.error or "; ".join(self.correspondence.reasons if self.correspondence else ()) or "no fit"

    @property
    def transform(self) -> RigidTransform:
        """The rigid step (fixed -> moving) that the stack composes: the identity without a fit."""
        if self.rigid is not None:
            return self.rigid
        return self.registration.rigid if self.registration is not None else RigidTransform()


def _landmark_map(fixed: StackSection, moving: StackSection) -> dict:
    """Hand landmarks shared by equal ids, for structures named once in each section."""
    out = {}
    names_f = [n for n, _ in fixed.structures]
    names_m = [n for n, _ in moving.structures]
    for k, (name, _) in enumerate(fixed.structures):
        ids_f = fixed.landmark_ids[k]
        if ids_f is None or names_f.count(name) != 1 or names_m.count(name) != 1:
            continue
        ids_m = moving.landmark_ids[names_m.index(name)]
        if ids_m is None:
            continue
        common = np.intersect1d(ids_f[ids_f >= 0], ids_m[ids_m >= 0])
        if common.size:
            rows = [
                (int(np.flatnonzero(ids_f == c)[0]), int(np.flatnonzero(ids_m == c)[0]))
                for c in common
            ]
            out[name if name is not None else f"#{k}"] = np.array(rows, dtype=int)
    return out


def register_pair(
    fixed: StackSection,
    moving: StackSection,
    *,
    method: str = "default",
    match_options: Mapping | None = None,
    register_options: Mapping | None = None,
) -> PairResult:
    """Find landmark pairs between two sections and register them.

    A top-level function of plain data, so an executor can run it in another
    process. Failures are returned, not raised: the pairs are flagged
    (:attr:`Correspondence.failed`) or the fit refused (a
    :class:`~sectiontps.RegistrationError`), and ``error`` says which. Pairs
    flagged only mildly (residual up to ``BEST_GUESS_RESIDUAL`` times the
    limit, not ambiguous, not mirrored) are still fitted, as the section's
    best guess. Only the inlier pairs of the robust matching are fitted.

    Parameters
    ----------
    fixed : StackSection
        The neighbour towards the reference: the fixed side of the landmark
        pairs and of the fit.
    moving : StackSection
        The section registered onto it. Hand landmarks are the vertices
        with equal ``landmark_ids`` in a structure named once in each
        section; they are passed to the matching as its ``landmarks``.
    method : {"default", "paper", "procrustes"}, default: "default"
        ``"default"`` and ``"paper"``: :func:`sectiontps.register` with that
        method (the similarity-constrained thin-plate spline);
        ``"procrustes"``: :func:`sectiontps.register_procrustes` (rigid,
        least squares).
    match_options : mapping, optional
        Keyword arguments of :func:`sectiontps.correspondence.match_sections`
        (not ``landmarks``, which come from the sections). Their
        ``max_residual`` and ``max_ambiguity`` (defaults
        ``DEFAULT_MAX_RESIDUAL``, ``DEFAULT_MAX_AMBIGUITY``) also decide
        whether a flagged pair keeps a best guess.
    register_options : mapping, optional
        Keyword arguments of the fit (:func:`sectiontps.register` or
        :func:`sectiontps.register_procrustes`), except ``center``, which is
        the fixed section's centroid over its matched structures, and
        ``method``.

    Returns
    -------
    PairResult
        The pairs, the fit (None when the pairs are mirrored, ambiguous,
        fewer than 3, too poor for a best guess, or the fit was refused),
        why it is not to be trusted (``error``), its flags and, where the
        traces leave the turn or the shift open, the rigid step kept at no
        change. A fit scaling outside ``SCALE_RANGE`` is kept but flagged
        ``scale`` with an error.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    >>> a = np.column_stack([40 * np.cos(t) + 6 * np.cos(2 * t), 25 * np.sin(t)])
    >>> b = a @ np.array([[0.8, 0.6], [-0.6, 0.8]]) + [5, 3]   # 36.87 degrees
    >>> from sectiontps.stack import as_stack
    >>> (s0, s1), _ = as_stack([(0.0, {"organ": a}), (1.0, {"organ": b})])
    >>> result = register_pair(s0, s1, method="procrustes")
    >>> result.ok, round(result.registration.rotation_deg, 2)
    (True, 36.87)
    """
    options = {**(match_options or {})}
    landmarks = _landmark_map(fixed, moving)
    if landmarks:
        options["landmarks"] = landmarks
    corr = match_sections(list(fixed.structures), list(moving.structures), **options)
    # a turn the outlines do not fix (a round one) is the prior's to keep, not a
    # failure: the pairs still place the rest (Correspondence.rotation_determined)
    turn_open = not corr.rotation_determined
    kept = _KEPT_AT_PRIOR if turn_open else _UNDETERMINED
    reasons = [r for r, code in zip(corr.reasons, corr.failures, strict=True) if code not in kept]
    problem = "; ".join(reasons) if corr.failed and reasons else None
    ambiguous = corr.ambiguity > options.get("max_ambiguity", DEFAULT_MAX_AMBIGUITY)
    poor = corr.residual > BEST_GUESS_RESIDUAL * options.get("max_residual", DEFAULT_MAX_RESIDUAL)
    flags = _match_flags(corr, ambiguous and not turn_open)
    # an ambiguous or poor match has no best guess (a symmetric outline turned
    # 180 degrees, an outline that changed too much)
    if corr.mirrored or (ambiguous and not turn_open) or poor or len(corr.fixed) < 3:
        return PairResult(corr, None, problem, flags)
    centre = _matched_centre(fixed, corr)
    # outline without a counterpart (a joining limb) would only pull the fit
    keep = corr.inlier if corr.inlier.sum() >= 3 else np.ones(len(corr.fixed), dtype=bool)
    # two samples matched onto one point of the other outline (a corner) are one landmark
    keep = keep & distinct_mask(corr.moving)
    pts_f, pts_m = corr.fixed[keep], corr.moving[keep]
    try:
        if method == "procrustes":
            reg = register_procrustes(pts_f, pts_m, center=centre, **(register_options or {}))
        else:
            reg = register(pts_f, pts_m, method=method, center=centre, **(register_options or {}))
    except RegistrationError as exc:  # (the match's own problem, if any, first)
        return PairResult(corr, None, "; ".join(filter(None, [problem, str(exc)])), flags)
    if not SCALE_RANGE[0] <= reg.scale <= SCALE_RANGE[1]:
        problem = "; ".join(
            filter(None, [problem, f"the fit scales by {reg.scale:.3g}, outside {list(SCALE_RANGE)}"])
        )
        return PairResult(corr, reg, problem, (*flags, Flag.SCALE))
    return PairResult(corr, reg, problem, flags, _kept_prior(corr, reg))


#: The :attr:`~sectiontps.correspondence.Correspondence.failures` of a
#: component the outlines do not determine (kept at its prior, not a failure
#: of the pair), and the ambiguity that an undetermined turn is the same fact as.
_UNDETERMINED = ("rotation-undetermined", "translation-undetermined")


_KEPT_AT_PRIOR = (*_UNDETERMINED, "ambiguous")


def _match_flags(corr: Correspondence, ambiguous: bool) -> tuple[Flag, ...]:
    """The flags a correspondence earns, decided from its fields."""
    flags = []
    if corr.mirrored:
        flags.append(Flag.MIRRORED)
    if ambiguous:
        flags.append(Flag.AMBIGUOUS)
    if corr.unmatched_fixed or corr.unmatched_moving:
        flags.append(Flag.UNMATCHED)
    if not corr.rotation_determined:
        flags.append(Flag.ROTATION_UNDETERMINED)
    if not corr.translation_determined:
        flags.append(Flag.TRANSLATION_UNDETERMINED)
    return tuple(flags)


def _kept_prior(corr: Correspondence, reg: Registration) -> RigidTransform | None:
    """The step with what the traces do not determine kept at no change (None: the fit's own)."""
    turn, shift = corr.rotation_determined, corr.translation_determined
    if turn and shift:
        return None
    rigid = reg.rigid
    return RigidTransform(
        rigid.angle_deg if turn else 0.0, rigid.translation if shift else np.zeros(2), rigid.center
    )


def _matched_centre(section: StackSection, corr: Correspondence) -> np.ndarray:
    """The fixed section's centre of mass over the structures that were matched."""
    used = StackSection(
        section.z, tuple(section.structures[i] for i, _ in corr.pairs), (), 0, section.name
    )
    return used.centre


#: Pairs sent to an executor's worker at once, at most: neighbouring pairs share a section,
#: whose sampled outline the worker then reuses (:func:`sectiontps.icp.sample_sections`),
#: and one message carries that section once ...
PAIRS_PER_TASK = 8


#: ... while a batch still makes at least this many tasks (or one per pair), so that
#: the workers share out a few pairs, and the last tasks, evenly.
MIN_TASKS = 16


def _register_pairs(pairs: list, kwargs) -> list:
    """``[(position, PairResult)]`` of ``[(position, fixed, moving)]``, in order (one worker's task)."""
    return [(i, register_pair(fixed, moving, **kwargs)) for i, fixed, moving in pairs]


def _run_pairs(pairs: Mapping, kwargs, executor):
    """Yield ``(position, PairResult)`` as the registrations of ``{position: (fixed, moving)}`` finish.

    With an executor, runs of up to ``PAIRS_PER_TASK`` neighbouring pairs go
    to a worker together (the results are those of one pair at a time).
    """
    if executor is None:
        for i, (fixed, moving) in pairs.items():
            yield i, register_pair(fixed, moving, **kwargs)
        return
    items = [(i, *pairs[i]) for i in sorted(pairs)]
    size = max(1, min(PAIRS_PER_TASK, len(items) // MIN_TASKS))
    futures = [
        executor.submit(_register_pairs, items[k : k + size], kwargs)
        for k in range(0, len(items), size)
    ]
    for future in as_completed(futures):
        yield from future.result()
