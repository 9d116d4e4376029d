"""Register two sections from corresponding landmarks.

:func:`register` fits the similarity-constrained thin-plate spline and takes
its rigid part (acquisition misalignment) apart from the rest (deformation),
with the diagnostics of docs/method.md (leave-one-out, anisotropy test). :func:`register_procrustes` is
the least-squares baseline that RECONSTRUCT, PyReconstruct and TrakEM2 fit.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from .errors import RegistrationError
from .landmarks import checked_pairs
from .lowrank import LowRankFit, fit_with_choice, plan_centres
from .options import OPTIONS, PAIR_METHODS, refuse_renamed
from .rigid import (
    MAD_TO_SIGMA,
    LinearFit,
    RigidTransform,
    SimilarityTransform,
    _median,
    fit_similarity,
    nearest_rotation_deg,
    nonsimilarity_chi2,
    polar_rotation,
    rigid_about_center,
    tukey_fit,
    tukey_rigid,
)
from .tps import (
    SINGLE_THREAD_BELOW,
    Fit,
    ThinPlateSpline,
    _blas_threads,
    _fit,
    landmark_units,
    leave_one_out_drop,
    spline_in_units,
)
from .tps import normalise as _normalise
from .validation import ArgumentTypeError, as_real_array, check_callable, check_flag, scaled_rms

__all__ = [
    "ANISOTROPY_WARNING",
    "METHODS",
    "Registration",
    "RegistrationError",
    "anisotropy",
    "register",
    "register_procrustes",
]

#: ``|N|_F / |Sim|_F`` of the plain TPS's linear part above which the
#: isotropic (similarity) assumption is reported as not holding. An x-only
#: scale of 0.9 gives 0.053, 0.8 gives 0.111, 0.5 (the paper's test 4) 1/3.
ANISOTROPY_WARNING = 0.1
#: With ``linear="auto"`` the affine part is used above this anisotropy.
ANISOTROPY_AFFINE = 0.02
#: With ``rigid="robust", linear="auto"``: the chi-squared (2 dof) of the robust
#: affine fit's non-similarity part above which the affine part is used
#: (13.8 is the 99.9 % point).
ANISOTROPY_CHI2 = 13.8
#: Robust z-score of the log leave-one-out energy drop above which a landmark is suspect.
SUSPECT_Z = 4.0

#: The option sets ``method`` names. ``"paper"`` is Castanho & Tozzi (1997)
#: exactly: interpolating, similarity linear part, translation from S(C).
METHODS: dict[str, dict] = {
    "paper": {
        "linear": "similarity",
        "smoothing": 0.0,
        "anchor": "similarity",
        "drop_suspects": False,
        "rigid": "spline",
    },
    # Earned in bench/accuracy.py (real frog outlines, 13 deformation kinds,
    # 200 trials each; README "Accuracy"): TRE / least squares, median, is
    # 0.00 under local bumps and compression, 0.76 under warps, 1.00 under
    # noise, 0.54 with all combined; 95th percentile <= 1.00 on every kind.
    # The rigid part comes from the robust linear fit, so smoothing only
    # shapes the spline (warp, deformation), not the rigid estimate.
    "default": {
        "linear": "auto",
        "smoothing": "auto",
        "anchor": "similarity",
        "drop_suspects": False,
        "rigid": "robust",
    },
}
#: The choices of ``anchor`` and ``rigid`` (:data:`sectiontps.options.OPTIONS`).
ANCHORS = OPTIONS["anchor"].choices
RIGID_SOURCES = OPTIONS["rigid"].choices
#: The options :func:`register` takes from ``method`` when left at None.
PRESET_OPTIONS = ("linear", "smoothing", "anchor", "rigid", "drop_suspects")


@dataclass(frozen=True)
class Registration:
    """The result of registering a moving section onto a fixed one.

    Attributes
    ----------
    rigid : RigidTransform
        The acquisition misalignment, fixed -> moving:
        ``T(x) = R (x - center) + center + translation``.
    rotation_deg, scale : float
        Rotation of the linear part (degrees, counter-clockwise) and its
        isotropic scale (treated as deformation, not misalignment).
    translation, center : ndarray, shape (2,)
        ``translation = T(center) - center``; ``center`` is C, the fixed
        contour's centre of mass (or the landmarks' mean).
    similarity : SimilarityTransform
        The linear part ``S`` of the spline (or the fitted similarity).
    tps : ThinPlateSpline or None
        The fitted spline, fixed -> moving (None for Procrustes fits).
    bending_energy : float or None
        8 pi w^T K w (docs/method.md#bending-energy); a stationary value for the
        similarity-constrained fit.
    anisotropy : float or None
        ``|N|_F / |Sim|_F`` of the plain TPS's linear part.
    influence : ndarray, shape (n,), or None
        Leave-one-out energy drop of every landmark (paper section 6).
    suspects : tuple of int
        Indices of landmarks whose drop is an outlier (robust z-score above
        ``SUSPECT_Z``); under ``drop_suspects=True`` these are the ones left
        after the drops.
    dropped : tuple of int
        Indices ``drop_suspects`` removed before the final fit.
    warnings : tuple of str
    options : dict
        The options the fit used (``method`` resolved).
    rms_before, rms_after : float
        RMS landmark distance before and after the rigid alignment
        (moving landmarks brought into the fixed frame), fixed units.
    landmark_weights : ndarray, shape (n,), or None
        The final IRLS weights of a robust rigid fit (``rigid="robust"`` or
        ``register_procrustes(robust=True)``); 0 marks an ignored landmark.
    """

    rigid: RigidTransform
    rotation_deg: float
    scale: float
    translation: np.ndarray
    center: np.ndarray
    similarity: SimilarityTransform
    tps: ThinPlateSpline | None
    bending_energy: float | None
    anisotropy: float | None
    influence: np.ndarray | None
    suspects: tuple[int, ...]
    dropped: tuple[int, ...]
    warnings: tuple[str, ...]
    options: dict = field(default_factory=dict)
    rms_before: float = 0.0
    rms_after: float = 0.0
    landmark_weights: np.ndarray | None = None

    def align(self, points) -> np.ndarray:
        """Bring moving-frame points into the fixed frame (rigid only; z kept).

        Parameters
        ----------
        points : array_like, shape (m, 2) or (m, 3)
            Points of the moving section.

        Returns
        -------
        ndarray, the shape of ``points``
            ``T^-1`` applied (docs/method.md#names-and-directions).
        """
        return self.rigid.inverse()(points)

    def warp(self, points) -> np.ndarray:
        """The full map, fixed -> moving (the spline; the similarity for Procrustes).

        Parameters
        ----------
        points : array_like, shape (m, 2) or (m, 3)
            Points of the fixed section.

        Returns
        -------
        ndarray
            ``f(points)``.
        """
        return self.tps(points) if self.tps is not None else self.similarity(points)

    def deformation(self, points) -> np.ndarray:
        """``T^-1(f(x)) - x`` at fixed-frame points: scale plus spline, beyond the rigid part.

        Parameters
        ----------
        points : array_like, shape (m, 2) or (m, 3)
            Points ``x`` of the fixed section.

        Returns
        -------
        ndarray, shape (m, 2)
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return self.align(self.warp(p))[:, :2] - p[:, :2]

    def spline_deformation(self, points) -> np.ndarray:
        """``R^-1 (f(x) - S(x))``: the spline part alone, without the scale.

        Parameters
        ----------
        points : array_like, shape (m, 2) or (m, 3)
            Points ``x`` of the fixed section.

        Returns
        -------
        ndarray, shape (m, 2)
            Zero for a Procrustes registration (no spline).
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self.tps is None:
            return np.zeros((len(p), 2))
        bent = self.tps(p)[:, :2] - self.tps.linear_map(p)
        return bent @ self.rigid.rotation  # row-vector form of R^T v


def register(
    fixed,
    moving,
    *,
    method: str = "default",
    center=None,
    linear: str | None = None,
    smoothing=None,
    anchor: str | None = None,
    drop_suspects: bool | None = None,
    rigid: str | None = None,
    labels=None,
    progress: Callable[[float], object] | None = None,
    centres="auto",
    **renamed,
) -> Registration:
    """Register a moving section onto a fixed one from corresponding landmarks.

    Parameters
    ----------
    fixed, moving : array_like, shape (n, 2)
        Corresponding landmarks: row ``i`` of ``fixed`` is the same feature
        as row ``i`` of ``moving`` (n >= 3; ``(n, 3)`` with a constant z is
        accepted).
    method : {"default", "paper"}, default: "default"
        A named option set (:data:`METHODS`); the explicit options below
        override it. ``"paper"`` is Castanho & Tozzi's method as published.
    center : array_like, shape (2,), optional
        C, about which the rigid part is taken: pass the fixed contour's area
        centroid (:func:`sectiontps.contours.area_centroid`) when you have the
        contour. Default: the mean of the fixed landmarks.
    linear : {"similarity", "affine", "auto"}, optional
        The spline's linear part. ``"affine"`` is the plain Bookstein TPS with
        the rotation of the polar decomposition of its linear part; ``"auto"``
        uses the affine part where it is warranted. It decides two things,
        each by its own test, and reports each: the spline's linear part
        (``options["linear_used"]``) is affine when the plain spline's
        anisotropy exceeds ``ANISOTROPY_AFFINE``, so that the small
        non-similarity a local bend leaves keeps out of the global linear
        part (the similarity constraint's purpose); the model the rigid part
        is taken from (``options["rigid_linear_used"]``) is, with
        ``rigid="robust"``, affine when the robust affine fit's
        non-similarity part is significant (chi-squared above
        ``ANISOTROPY_CHI2``), and with ``rigid="spline"`` the spline's.
    smoothing : float >= 0 or "auto", optional
        ``lambda`` in normalised coordinates; ``"auto"`` chooses it by
        generalised cross-validation.
    anchor : {"similarity", "spline"}, optional
        Where the centre goes: ``S(C)``, the linear part's image (the paper),
        or ``f(C)``, the full spline's. ``"spline"`` is refused with
        ``rigid="robust"``: it brings the spline's local deformation back
        into the translation the robust fit keeps out of it (bench/accuracy.py:
        3x worse than least squares at the 95th percentile on bumps).
    rigid : {"spline", "robust"}, optional
        Where the rigid part comes from: ``"spline"``, the fitted spline's
        linear part (the paper), or ``"robust"``, a Tukey-biweight IRLS fit
        of the linear model alone to the landmarks (the ``lambda -> inf``
        limit of the smoothing spline, with robust weights), with the linear
        part chosen by a significance test under ``linear="auto"``. The
        spline (``.tps``, ``.warp``, ``.deformation``) is fitted either way.
    drop_suspects : bool, optional
        Drop landmarks flagged by the leave-one-out energy test, one at a
        time, refitting after each, while at least ``max(4, n // 2)`` remain
        (was ``robust``, which now means only the Tukey-biweight fit:
        :data:`sectiontps.options.RENAMED`).
    labels : sequence, optional
        A name or id per landmark row, used in warnings (e.g. the contour's
        ``LandmarkId`` values); default: the row indices.
    progress : callable, optional
        Called with a fraction in [0, 1] as the work proceeds.
    centres : "auto", "all" or int, default: "auto"
        The spline's kernel centres (:mod:`sectiontps.lowrank`): ``"all"``
        the dense fit, one centre per landmark; an int ``m`` the low-rank
        fit on ``m`` landmarks chosen by farthest-point sampling
        (``O(n m)`` memory, ``O(n m^2)`` time); ``"auto"`` the dense fit up
        to ``LOWRANK_ABOVE`` landmarks, ``DEFAULT_CENTRES`` centres above.
        The memory either needs is checked before any work.
    **renamed
        Old spellings (``robust``, now ``drop_suspects``), refused naming the
        new one (:data:`sectiontps.options.RENAMED`); any other keyword is a
        ``TypeError`` as Python's own.

    Returns
    -------
    Registration

    Raises
    ------
    ValueError
        Malformed input or an unknown option value
        (:data:`sectiontps.options.OPTIONS` words the message).
    TypeError
        An unknown keyword, or an old spelling (``robust=``) naming the new one.
    RegistrationError
        Duplicate, collinear or mirrored landmarks, or a singular system.

    Notes
    -----
    Rigid extraction (docs/method.md#rigid-extraction): with ``S(x) = a R(phi) x + t`` the
    linear part, ``T(x) = R(phi) (x - C) + S(C)`` (or ``f(C)``), so the
    translation is ``S(C) - C``. The scale ``a`` is deformation.

    The leave-one-out drop of landmark ``i`` is ``8 pi s_J^T ((M^-1)_JJ)^-1 s_J``
    with ``s = M^-1 d``, ``J = {i, n + i}``, all from one factorisation.

    References
    ----------
    .. [1] Castanho, C. D. and Tozzi, C. L. (1997). Registration of deformed
       images using energy minimization constraints. Proc. SIBGRAPI '97.
       doi:10.1109/SIGRA.1997.625170

    Examples
    --------
    A square section rotated 60 degrees and shifted (20, 20), with one corner
    pushed out by deformation:

    >>> import numpy as np
    >>> fixed = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [0, 1.5], [0, -1.5]]) * 10
    >>> c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    >>> moving = fixed @ np.array([[c, -s], [s, c]]).T + 20
    >>> reg = register(fixed, moving, method="paper")
    >>> round(reg.rotation_deg, 6), reg.translation.round(6)
    (60.0, array([20., 20.]))

    A mirrored section is refused rather than given a rotation:

    >>> register(fixed, moving * [-1, 1])
    Traceback (most recent call last):
    ...
    sectiontps.errors.RegistrationError: the moving landmarks are a mirror image ...
    """
    _refuse_keywords("register", renamed)
    options = _resolve(method, linear=linear, smoothing=smoothing, anchor=anchor,
                       drop_suspects=drop_suspects, rigid=rigid)
    fixed, moving, *scales = checked_pairs(fixed, moving)
    options["centres"] = plan_centres(len(fixed), centres)  # the memory budget, before any work
    names = _check_labels(labels, len(fixed))
    report = check_callable(progress, "progress") or (lambda fraction: None)
    units = landmark_units(fixed, moving, scales=scales)
    c = _check_center(center, fixed, units[0])
    return _register_in_units(fixed, moving, units, c, options, names, report)


def _register_in_units(caller_fixed, caller_moving, units, c, options, names, report) -> Registration:
    """:func:`register` on checked landmarks, computed on them divided by ``units`` (powers of two).

    Each set is divided by a power of two near its size (:func:`landmark_units`)
    and ``c`` comes divided by the fixed set's. The divisions are exact,
    so the answer, put back in the caller's units at the end, has the same
    bits as one computed in those units wherever they neither overflow nor
    underflow, and is sound where they would.
    """
    unit_f, unit_m = units
    fixed, moving = caller_fixed / unit_f, caller_moving / unit_m
    report(0.0)
    with _blas_group(len(fixed), options):
        keep, dropped, fit, aniso, spline_kind, drops, flagged = _fit_dropping(fixed, moving, options, report)
    spline = fit.spline
    notes: list[str] = []
    weights = None
    kind = spline_kind  # the linear model the rigid part is taken from
    if options["rigid"] == "robust":
        # linear="auto": the robust fit's own significance test (docs/method.md#the-anisotropy-test)
        linear_fit = robust_linear_fit(fixed[keep], moving[keep], options["linear"])
        kind, lin, off = linear_fit.model, linear_fit.linear, linear_fit.offset
        weights = np.zeros(len(fixed))
        weights[keep] = linear_fit.weights
        ignored = [names[keep[i]] for i in np.flatnonzero(linear_fit.weights == 0)]
        if ignored:
            notes.append(f"the robust rigid fit gave zero weight to landmarks {', '.join(ignored)}")
    else:
        lin, off = spline.linear, spline.offset
    try:
        rotation = _rotation_of(lin, kind)
    except RegistrationError:  # a folding affine part: said with the caller's determinant
        _rotation_of(lin * (unit_m / unit_f), kind)
        raise
    image = spline(c[None])[0] if options["anchor"] == "spline" else lin @ c + off
    influence = np.zeros(len(fixed))
    influence[keep] = drops
    if dropped:
        notes.append(
            f"dropped landmarks {', '.join(names[i] for i in dropped)} "
            "(drop_suspects: outliers of the leave-one-out energy test) and refitted"
        )
    suspects = tuple(int(keep[i]) for i in flagged)
    if suspects and not options["drop_suspects"]:
        notes.append(
            f"suspect landmarks (an outlying share of the bending energy in the leave-one-out "
            f"test): {', '.join(names[i] for i in suspects)}; check them, or use drop_suspects=True"
        )
    if aniso > ANISOTROPY_WARNING and kind == "similarity":
        notes.append(
            f"anisotropy {aniso:.3f} exceeds {ANISOTROPY_WARNING}: the deformation is not "
            "isotropic (e.g. compression along the cutting direction), so the similarity "
            "assumption does not hold and the rigid estimate may be biased; "
            "consider linear='affine' or 'auto'"
        )
    options = {**options, "linear_used": spline_kind, "rigid_linear_used": kind,
               "smoothing_used": spline.smoothing}
    report(1.0)
    # Back in the caller's units: lengths of the fixed frame times unit_f, of
    # the moving frame times unit_m; the map's scale and its spline's
    # weights (moving over fixed) times their ratio, energies times its square.
    ratio = unit_m / unit_f
    rigid_part = rigid_about_center(rotation, image * unit_m, c * unit_f)
    with np.errstate(over="ignore"):  # (the same bits as in the caller's units, where its square fits)
        in_units = float(np.sqrt(abs(np.linalg.det(lin * ratio))))
    # Where the caller's units overflow it, the scale in the working units times the ratio.
    scale = in_units if np.isfinite(in_units) else float(np.sqrt(abs(np.linalg.det(lin)))) * ratio
    similarity = SimilarityTransform(scale=scale, angle_deg=nearest_rotation_deg(lin),
                                     translation=off * unit_m)
    spline = spline_in_units(spline, unit_f, unit_m, caller_fixed)
    with np.errstate(over="ignore"):  # twice, so that 0 stays 0 where the square overflows
        influence = influence * ratio * ratio
    aligned = rigid_part.inverse()(caller_moving)
    fixed, moving = caller_fixed, caller_moving
    return Registration(
        rigid=rigid_part,
        rotation_deg=rigid_part.angle_deg,
        scale=scale,
        translation=rigid_part.translation,
        center=rigid_part.center,
        similarity=similarity,
        tps=spline,
        bending_energy=spline.bending_energy,
        anisotropy=aniso,
        influence=influence,
        suspects=suspects,
        dropped=tuple(dropped),
        warnings=tuple(notes),
        options=options,
        rms_before=_rms(moving - fixed),
        rms_after=_rms(aligned - fixed),
        landmark_weights=weights,
    )


def _blas_group(n: int, options):
    """One BLAS thread group for a whole GCV registration below ``SINGLE_THREAD_BELOW`` landmarks.

    Its spectral work takes the one-thread group several times (GCV, the
    leave-one-out diagonal, each robust refit); entered once here, the
    calls inside only count themselves (``tps._BlasThreads``), the same
    thread count at a quarter of the cost at n = 31. Other registrations
    take their groups call by call (a small fit needs none).
    """
    if options["smoothing"] == "auto" and not options.get("centres") and n < SINGLE_THREAD_BELOW:
        return _blas_threads(n, spectral=True)
    return contextlib.nullcontext()


def _fit_dropping(fixed, moving, options, report):
    """Fit; with ``drop_suspects`` drop the worst suspect landmark and refit, while enough remain."""
    keep = np.arange(len(fixed))
    dropped: list[int] = []
    while True:
        fit, aniso, kind = _fit_with_choice(fixed[keep], moving[keep], options)
        drops = fit.drops if isinstance(fit, LowRankFit) else leave_one_out_drop(fit)
        flagged = _suspects(drops)
        report(0.5 if not options["drop_suspects"] else min(0.9, 0.5 + 0.1 * len(dropped)))
        if not (options["drop_suspects"] and flagged.size and len(keep) - 1 >= max(4, len(fixed) // 2)):
            return keep, dropped, fit, aniso, kind, drops, flagged
        worst = flagged[np.argmax(drops[flagged])]
        dropped.append(int(keep[worst]))
        keep = np.delete(keep, worst)


def robust_linear_fit(fixed, moving, linear: str) -> LinearFit:
    """The robust linear model behind ``rigid="robust"``.

    ``linear="auto"`` fits the robust affine model and keeps it only when
    its non-similarity part is significant (:func:`nonsimilarity_chi2` above
    ``ANISOTROPY_CHI2``); noise alone makes small, elongated outlines look
    anisotropic, which a plain threshold on the anisotropy cannot tell apart.
    An affine fit that folds the section (det <= 0) falls back to the
    similarity.
    """
    if linear in ("affine", "auto"):
        affine = tukey_fit(fixed, moving, model="affine")
        folds = np.linalg.det(affine.linear) <= 0
        if linear == "affine" and not folds:
            return affine
        if linear == "auto" and not folds and nonsimilarity_chi2(affine, fixed) > ANISOTROPY_CHI2:
            return affine
    return tukey_fit(fixed, moving, model="similarity")


def _resolve(method, **explicit) -> dict:
    """The options of one pair's fit: ``method``'s preset, overridden by the explicit ones (not None).

    Every value is checked by :data:`sectiontps.options.OPTIONS` (one wording
    for every layer); ``anchor="spline"`` with ``rigid="robust"`` is refused.
    """
    method = OPTIONS["method"].check(method, choices=PAIR_METHODS)
    options = {"method": method, **METHODS[method]}
    options.update({k: OPTIONS[k].check(v) for k, v in explicit.items() if v is not None})
    if options["rigid"] == "robust" and options["anchor"] == "spline":
        msg = (
            "anchor='spline' with rigid='robust' is refused: the spline's image of the centre "
            "brings the local deformation the robust fit keeps out back into the translation "
            "(bench/accuracy.py: 3x worse than least squares at the 95th percentile on bumps); "
            "use anchor='similarity' with rigid='robust', or rigid='spline' with anchor='spline'"
        )
        raise ValueError(msg)
    return options


#: The keywords :func:`register_procrustes` takes besides the landmarks and ``center``.
PROCRUSTES_OPTIONS = ("scaling", "robust")


def check_pair_options(method: str, options: Mapping, methods=None) -> dict:
    """The keyword arguments a stack hands to every pair's fit, checked once, where they enter.

    Parameters
    ----------
    method : str
        ``"default"`` or ``"paper"`` (:func:`register`), or ``"procrustes"``
        (:func:`register_procrustes`); checked against ``methods`` (default
        the three).
    options : mapping
        The keywords: :data:`PRESET_OPTIONS` and ``centres`` for
        :func:`register`, :data:`PROCRUSTES_OPTIONS` for Procrustes.

    Returns
    -------
    dict
        The options with their values checked (:data:`sectiontps.options.OPTIONS`).

    Raises
    ------
    ValueError
        A value outside the allowed ones, an option of the other kind of fit
        (``linear`` with ``"procrustes"``), or ``center`` (the stack sets each
        pair's centre: the matched contours' centroid).
    TypeError
        An old spelling (``robust=`` for the spline methods) naming the new
        one, or an unknown keyword.

    Examples
    --------
    >>> check_pair_options("default", {"smoothing": 0.5})
    {'smoothing': 0.5}
    >>> check_pair_options("procrustes", {"linear": "affine"})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: linear does not apply to method='procrustes' (a least-squares rigid fit, no ...
    """
    method = OPTIONS["method"].check(method, choices=methods)
    options = dict(options)
    if "center" in options:
        msg = ("center cannot be given to a stack: each pair is fitted about its matched "
               "contours' centroid, which the stack computes")
        raise ValueError(msg)
    procrustes = method == "procrustes"
    takes = PROCRUSTES_OPTIONS if procrustes else (*PRESET_OPTIONS, "centres")
    for name in options:
        if name in takes:
            continue
        if procrustes and name in PRESET_OPTIONS:
            msg = (f"{name} does not apply to method='procrustes' (a least-squares rigid fit, no "
                   f"spline); it takes {', '.join(PROCRUSTES_OPTIONS)}")
            raise ValueError(msg)
        if not procrustes and name == "scaling":
            msg = f"scaling applies only to method='procrustes', not to method={method!r}"
            raise ValueError(msg)
        refuse_renamed([name])
        msg = (f"unknown registration option {name!r} for method={method!r}; "
               f"known: {', '.join(takes)}")
        raise ArgumentTypeError(msg)
    out = {}
    for name, value in options.items():
        if name == "centres":
            out[name] = value  # (checked by plan_centres, with the landmark count)
        elif name == "scaling":
            out[name] = check_flag(value, "scaling")
        else:
            out[name] = OPTIONS[name].check(value)
    if not procrustes:
        _resolve(method, **{k: v for k, v in out.items() if k in PRESET_OPTIONS})
    return out


def _refuse_keywords(function: str, given: dict) -> None:
    """An old spelling among ``given`` named with the new one; any other keyword is unknown."""
    refuse_renamed(given)
    if given:
        msg = f"{function}() got an unexpected keyword argument {next(iter(given))!r}"
        raise TypeError(msg)


class _RowNames:
    """The default landmark names, the row indices, spelt only when a warning needs one."""

    def __getitem__(self, row) -> str:
        return str(int(row))


def _check_labels(labels, n: int) -> list[str] | _RowNames:
    if labels is None:
        return _RowNames()
    names = [str(v) for v in np.asarray(labels).reshape(-1)]
    if len(names) != n:
        msg = f"labels must name each of the {n} landmark rows, got {len(names)} labels"
        raise ValueError(msg)
    return names


def _check_center(center, fixed, unit: float = 1.0) -> np.ndarray:
    """C divided by ``unit`` (a power of two, :func:`_register_in_units`): the given one or the fixed mean."""
    if center is None:
        return np.add.reduce(fixed / unit, axis=0) / len(fixed)  # .mean(axis=0), without its wrapper
    c = as_real_array(center, "center").reshape(-1)
    if c.shape != (2,) or not np.isfinite(c).all():
        msg = f"center must be two finite numbers (x, y), got {center!r}"
        raise ValueError(msg)
    return c / unit


def _fit_with_choice(fixed, moving, options) -> tuple[Fit, float, str]:
    """Fit the chosen linear part and measure anisotropy from the plain TPS."""
    if options.get("centres"):
        return fit_with_choice(fixed, moving, options)
    norm = _normalise(fixed, moving)
    affine = _fit(norm, fixed, "affine", options["smoothing"])
    aniso = anisotropy(affine.spline.linear)
    kind = options["linear"]
    if kind == "auto":
        folds = np.linalg.det(affine.spline.linear) <= 0  # no rotation to take from it
        kind = "affine" if aniso > ANISOTROPY_AFFINE and not folds else "similarity"
    if kind == "affine":
        return affine, aniso, kind
    lam = affine.spline.smoothing  # "auto" resolved once, for both fits, and X = K^-1 R shared
    return _fit(norm, fixed, "similarity", lam, kernel=affine.kernel, same_system=affine), aniso, kind


def anisotropy(linear) -> float:
    """``|N|_F / |Sim|_F`` where ``L = Sim + N`` splits off the nearest scaled rotation.

    ``Sim = [[p, -q], [q, p]]``, ``p = (L11 + L22) / 2``, ``q = (L21 - L12) / 2``.
    An x-only scale of 0.5 gives 1/3 (docs/method.md#the-anisotropy-test).

    Parameters
    ----------
    linear : array_like, shape (2, 2)
        A linear map, e.g. the plain thin-plate spline's linear part.

    Returns
    -------
    float
        0 for a scaled rotation; ``inf`` when ``L`` has no similarity part.

    Examples
    --------
    >>> round(anisotropy([[0.5, 0.0], [0.0, 1.0]]), 12)
    0.333333333333
    """
    m = np.asarray(linear, dtype=float)
    p, q = (m[0, 0] + m[1, 1]) / 2, (m[1, 0] - m[0, 1]) / 2
    sim = np.array([[p, -q], [q, p]])
    norm = np.linalg.norm(sim)
    if norm == 0:
        return float("inf")
    return float(np.linalg.norm(m - sim) / norm)


def _rotation_of(linear, kind) -> float:
    if kind == "similarity":
        return float(np.rad2deg(np.arctan2(linear[1, 0], linear[0, 0])))
    return polar_rotation(linear)


def _suspects(drops: np.ndarray) -> np.ndarray:
    """Indices whose energy drop is far above the others' (robust z-score of log drop).

    Drops are skewed (roughly a squared leave-one-out prediction error times a
    position-dependent factor), so the score is taken on their logarithm:
    ``z = (log d - median) / (1.4826 MAD)`` (:data:`sectiontps.rigid.MAD_TO_SIGMA`).
    """
    finite = np.isfinite(drops)
    every = bool(finite.all())  # the usual case: the selections below would keep everything
    if (len(drops) if every else np.count_nonzero(finite)) < 4:
        return np.array([], dtype=int)
    # _median is np.median's arithmetic without its checks (the values are finite).
    scale = _median(np.abs(drops if every else drops[finite]))
    if scale <= 1e-12:  # no bending to speak of (an exact similarity): nothing is suspect
        return np.array([], dtype=int)
    logs = np.log(np.maximum(drops if every else np.where(finite, drops, scale), 1e-12 * scale))
    finite_logs = logs if every else logs[finite]
    med = _median(finite_logs)
    mad = MAD_TO_SIGMA * _median(np.abs(finite_logs - med))
    z = (logs - med) / max(mad, 1e-12)
    if not every:
        z = np.where(finite, z, np.inf)
    return np.flatnonzero(z > SUSPECT_Z)


def _rms(d) -> float:
    return scaled_rms(d)


def register_procrustes(
    fixed, moving, *, scaling: bool = False, center=None, robust: bool = False
) -> Registration:
    """Least-squares rigid (Kabsch) or similarity (Umeyama) registration.

    The baseline the paper argues against: deformation is treated as error
    and spread over the section. With ``robust=True`` a Tukey-biweight IRLS
    down-weights landmarks with large residuals. The rigid part is taken with
    the same centring as :func:`register` (rotate about C, move C to S(C)).

    Parameters
    ----------
    fixed, moving : array_like, shape (n, 2)
        Corresponding landmarks, row ``i`` of one with row ``i`` of the other.
    scaling : bool, default: False
        Fit a similarity (isotropic scale) instead of a rigid transform.
    center : array_like, shape (2,), optional
        C, about which the rigid part is taken; default: the fixed landmarks' mean.
    robust : bool, default: False
        Tukey-biweight IRLS instead of plain least squares
        (docs/method.md#the-robust-rigid-part).

    Returns
    -------
    Registration
        Its spline fields (``tps``, ``bending_energy``, ``anisotropy``,
        ``influence``) are None.

    Examples
    --------
    >>> import numpy as np
    >>> fixed = np.array([[0, 0], [4, 0], [4, 3], [0, 3.0]])
    >>> moving = fixed @ np.array([[0, -1], [1, 0]]).T + [10, 0]
    >>> register_procrustes(fixed, moving).rotation_deg
    90.0
    """
    scaling = check_flag(scaling, "scaling")
    robust = check_flag(robust, "robust")
    fixed, moving, *scales = checked_pairs(fixed, moving)
    units = landmark_units(fixed, moving, scales=scales)
    if not scaling:  # a rigid fit has no scale to absorb units of their own: one for both
        units = (max(units),) * 2
    c = _check_center(center, fixed, units[0])
    return _procrustes_in_units(fixed, moving, units, c, scaling, robust)


def _procrustes_in_units(caller_fixed, caller_moving, units, c, scaling: bool, robust: bool) -> Registration:
    """:func:`register_procrustes` on the landmarks divided by ``units`` (as :func:`_register_in_units`)."""
    unit_f, unit_m = units
    fixed, moving = caller_fixed / unit_f, caller_moving / unit_m
    notes: tuple[str, ...] = ()
    weights = None
    if robust:
        scale, angle, offset, weights = tukey_rigid(fixed, moving, scaling=scaling)
        low = np.flatnonzero(weights == 0)
        if low.size:
            notes = (f"robust fit gave zero weight to landmarks {', '.join(map(str, low))}",)
    else:
        scale, angle, offset = fit_similarity(fixed, moving, scaling=scaling)
    image = SimilarityTransform(scale=scale, angle_deg=angle, translation=offset)(c[None])[0]
    # back in the caller's units, as in _register_in_units
    scale *= unit_m / unit_f
    similarity = SimilarityTransform(scale=scale, angle_deg=angle, translation=offset * unit_m)
    c = c * unit_f
    rigid = rigid_about_center(angle, image * unit_m, c)
    options = {"method": "procrustes", "scaling": scaling, "robust": robust}
    fixed, moving = caller_fixed, caller_moving
    aligned = rigid.inverse()(moving)
    return Registration(
        rigid=rigid,
        rotation_deg=rigid.angle_deg,
        scale=scale,
        translation=rigid.translation,
        center=c,
        similarity=similarity,
        tps=None,
        bending_energy=None,
        anisotropy=None,
        influence=None,
        suspects=(),
        dropped=(),
        warnings=notes,
        options=options,
        rms_before=_rms(moving - fixed),
        rms_after=_rms(aligned - fixed),
        landmark_weights=weights,
    )
