"""Rigid and similarity transforms of the section plane, and their fits.

Everything here maps **fixed -> moving** unless it says otherwise
(docs/method.md#names-and-directions): ``T(p_i) ~ q_i``. To bring a moving section into the fixed
frame apply ``T.inverse()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import RegistrationError

__all__ = [
    "MAD_TO_SIGMA",
    "TUKEY_C",
    "LinearFit",
    "RigidTransform",
    "SimilarityTransform",
    "fit_similarity",
    "kabsch",
    "nearest_rotation_deg",
    "polar_rotation",
    "rigid_about_center",
    "tukey_fit",
    "tukey_rigid",
    "tukey_weights",
]


def _rotation(angle_deg: float) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _apply_2d(points, linear: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Apply ``x -> linear x + offset`` to (m, 2) or (m, 3) points, z kept."""
    p = np.asarray(points, dtype=float)
    single = p.ndim == 1
    p = np.atleast_2d(p)
    if p.shape[-1] not in (2, 3):
        msg = f"points must have 2 or 3 columns, got shape {np.shape(points)}"
        raise ValueError(msg)
    out = p.copy()
    out[:, :2] = p[:, :2] @ linear.T + offset
    return out[0] if single else out


@dataclass(frozen=True)
class RigidTransform:
    """A rotation about a centre followed by a translation.

    ``T(x) = R(angle) (x - center) + center + translation``, so
    ``translation = T(center) - center``: the paper's convention (section
    4.1), where the centre is the fixed contour's centre of mass.

    Parameters
    ----------
    angle_deg : float, default: 0.0
        Counter-clockwise rotation in degrees.
    translation : array_like, shape (2,), default: (0, 0)
    center : array_like, shape (2,), default: (0, 0)

    Examples
    --------
    >>> t = RigidTransform(angle_deg=90, translation=(1, 0), center=(1, 1))
    >>> t([[2.0, 1.0]]).round(12)
    array([[2., 2.]])
    >>> t.inverse()(t([[2.0, 1.0]])).round(12)
    array([[2., 1.]])
    """

    angle_deg: float = 0.0
    translation: np.ndarray = field(default_factory=lambda: np.zeros(2))
    center: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        for name in ("translation", "center"):
            value = np.array(getattr(self, name), dtype=float).reshape(-1)
            if value.shape != (2,) or not np.isfinite(value).all():
                msg = f"{name} must be two finite numbers, got {getattr(self, name)!r}"
                raise ValueError(msg)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        angle = float(self.angle_deg)
        if not np.isfinite(angle):
            msg = f"angle_deg must be finite, got {self.angle_deg!r}"
            raise ValueError(msg)
        object.__setattr__(self, "angle_deg", angle)

    @classmethod
    def identity(cls) -> RigidTransform:
        """The transform that leaves every point where it is.

        Returns
        -------
        RigidTransform
            Angle 0, translation (0, 0), about the origin.

        Examples
        --------
        >>> RigidTransform.identity()([[3.0, 4.0]]).tolist()
        [[3.0, 4.0]]
        """
        return cls()

    @classmethod
    def from_matrix(cls, matrix, *, center=(0.0, 0.0)) -> RigidTransform:
        """The rigid transform of a 3x3 homogeneous matrix, about ``center``.

        Parameters
        ----------
        matrix : array_like, shape (3, 3)
            ``[[R, t], [0, 0, 1]]`` acting on column vectors.
        center : array_like, shape (2,), default: (0, 0)
            The centre the result is expressed about (the map is the same).

        Returns
        -------
        RigidTransform

        Raises
        ------
        ValueError
            When the matrix is not a proper rotation plus translation (to 1e-9).

        Examples
        --------
        >>> quarter = [[0.0, -1.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # 90 degrees, then (2, 0)
        >>> t = RigidTransform.from_matrix(quarter, center=(1.0, 1.0))
        >>> round(t.angle_deg, 9), t([[1.0, 1.0]]).round(12).tolist()
        (90.0, [[1.0, 1.0]])
        """
        m = np.asarray(matrix, dtype=float)
        if m.shape != (3, 3):
            msg = f"matrix must be 3x3, got shape {m.shape}"
            raise ValueError(msg)
        r = m[:2, :2]
        if (
            not np.allclose(r.T @ r, np.eye(2), atol=1e-9)
            or np.linalg.det(r) < 0
            or not np.allclose(m[2], [0, 0, 1])
        ):
            msg = f"matrix is not a proper rigid transform:\n{m}"
            raise ValueError(msg)
        c = np.asarray(center, dtype=float)
        angle = np.rad2deg(np.arctan2(r[1, 0], r[0, 0]))
        return cls(angle, r @ c + m[:2, 2] - c, c)

    @property
    def rotation(self) -> np.ndarray:
        """The 2x2 rotation matrix."""
        return _rotation(self.angle_deg)

    @property
    def offset(self) -> np.ndarray:
        """``b`` in ``T(x) = R x + b``."""
        return self.center + self.translation - self.rotation @ self.center

    @property
    def matrix(self) -> np.ndarray:
        """3x3 homogeneous matrix acting on column vectors ``(x, y, 1)``."""
        m = np.eye(3)
        m[:2, :2] = self.rotation
        m[:2, 2] = self.offset
        return m

    def __call__(self, points) -> np.ndarray:
        """Apply to ``(m, 2)`` points, or ``(m, 3)`` points keeping z."""
        rotation = self.rotation  # (the offset property would build it again)
        return _apply_2d(points, rotation, self.center + self.translation - rotation @ self.center)

    def inverse(self) -> RigidTransform:
        """The inverse, about the image of the centre.

        Returns
        -------
        RigidTransform
            ``T^-1``: ``T.inverse()(T(x)) == x``.

        Examples
        --------
        >>> t = RigidTransform(30.0, (4.0, -1.0), (2.0, 2.0))
        >>> x = np.array([[0.5, 3.0]])
        >>> bool(np.allclose(t.inverse()(t(x)), x)), round(t.inverse().angle_deg, 9)
        (True, -30.0)
        """
        moved = self.center + self.translation
        return RigidTransform(-self.angle_deg, self.center - moved, moved)

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        """``(a @ b)(x) = a(b(x))``, expressed about ``b``'s centre."""
        if not isinstance(other, RigidTransform):
            return NotImplemented
        return RigidTransform.from_matrix(self.matrix @ other.matrix, center=other.center)


@dataclass(frozen=True, kw_only=True)
class SimilarityTransform:
    """``S(x) = scale * R(angle) x + translation``: the TPS's linear part.

    Built by keyword only: scikit-image's ``SimilarityTransform`` takes
    ``(matrix=None, *, scale, rotation, translation)`` with the rotation in
    radians, so a positional ``(scale, angle, translation)`` meant for one
    would silently be misread by the other; here it is refused.

    Parameters
    ----------
    scale : float, default: 1.0
        The isotropic scale.
    angle_deg : float, default: 0.0
        The rotation, in degrees, counter-clockwise.
    translation : (2,) array_like, default: (0, 0)
        Added after the scaled rotation (read-only once built).

    Examples
    --------
    >>> SimilarityTransform(scale=2.0, angle_deg=90.0, translation=(1, 0))([[1.0, 0.0]]).round(12)
    array([[1., 2.]])
    """

    scale: float = 1.0
    angle_deg: float = 0.0
    translation: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        t = np.array(self.translation, dtype=float).reshape(-1)
        t.setflags(write=False)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "angle_deg", float(self.angle_deg))

    @property
    def linear(self) -> np.ndarray:
        """The 2x2 matrix ``scale * R(angle)``."""
        return self.scale * _rotation(self.angle_deg)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 homogeneous matrix."""
        m = np.eye(3)
        m[:2, :2] = self.linear
        m[:2, 2] = self.translation
        return m

    def __call__(self, points) -> np.ndarray:
        return _apply_2d(points, self.linear, self.translation)


def rigid_about_center(rotation_deg: float, image_of_center, center) -> RigidTransform:
    """The paper's rigid part: rotate about ``C``, then move ``C`` to ``S(C)``.

    ``T(x) = R(phi) (x - C) + S(C)`` (docs/method.md#rigid-extraction), so the translation
    is ``S(C) - C``. Removing the scale about ``C`` instead of the origin is
    what keeps the translation right.
    """
    c = np.asarray(center, dtype=float)
    return RigidTransform(rotation_deg, np.asarray(image_of_center, float) - c, c)


def polar_rotation(linear) -> float:
    """Rotation angle (degrees) of the polar decomposition ``L = R P``.

    Raises ``RegistrationError`` when ``det(L) <= 0``, where no rotation
    describes ``L`` (mirrored input is refused earlier, from the landmarks'
    least-squares fit; a fitted linear part can still fold under noise).
    """
    m = np.asarray(linear, dtype=float)
    det = np.linalg.det(m)
    if not det > 0:
        msg = (
            f"the fitted affine linear part has determinant {det:.3g} <= 0 (it folds the "
            "section), so it has no rotation: use smoothing or a similarity linear part"
        )
        raise RegistrationError(msg)
    return nearest_rotation_deg(m)


def nearest_rotation_deg(linear) -> float:
    """Angle (degrees) of the scaled rotation nearest a 2x2 matrix (Frobenius norm).

    ``atan2(l21 - l12, l11 + l22)``: for ``det > 0`` also the rotation of its
    polar decomposition, the closed form in 2D.

    >>> nearest_rotation_deg([[0.0, -2.0], [2.0, 0.0]])
    90.0
    """
    m = np.asarray(linear, dtype=float)
    return float(np.rad2deg(np.arctan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1])))


def _centered(fixed, moving, weights):
    w = np.ones(len(fixed)) if weights is None else np.asarray(weights, dtype=float)
    total = np.add.reduce(w)
    # add.reduce is ndarray.sum without its Python wrapper (IRLS calls this
    # a few times per iteration).
    mf = np.add.reduce(w[:, None] * fixed, axis=0) / total
    mm = np.add.reduce(w[:, None] * moving, axis=0) / total
    return w, total, mf, mm, fixed - mf, moving - mm


def fit_similarity(fixed, moving, *, scaling: bool = True, weights=None):
    """Least-squares similarity (Umeyama) or rigid (Kabsch) fit.

    Returns ``(scale, angle_deg, translation)`` of
    ``q ~ scale R p + translation`` minimising the weighted sum of squared
    residuals. In 2D the optimal rotation has a closed form from the
    cross-covariance; a reflection is never returned (the caller checks for
    mirrored input separately).
    """
    scale, angle, translation, _ = _similarity_parts(fixed, moving, scaling, weights)
    return scale, angle, translation


def _similarity_parts(fixed, moving, scaling: bool, weights):
    """:func:`fit_similarity`, and the rotation matrix it built on the way (IRLS reuses it)."""
    w, _total, mf, mm, pf, pm = _centered(fixed, moving, weights)
    sxx = np.add.reduce(w[:, None] * pf * pm, axis=0)  # (sum x u, sum y v)
    cross = np.add.reduce(w * (pf[:, 0] * pm[:, 1] - pf[:, 1] * pm[:, 0]))
    dot = np.add.reduce(sxx)
    angle = np.arctan2(cross, dot)
    scale = 1.0
    if scaling:
        var = np.add.reduce(w * np.add.reduce(pf * pf, axis=1))
        scale = float(np.hypot(cross, dot) / var)
    r = _rotation(np.rad2deg(angle))
    translation = mm - scale * (r @ mf)
    return scale, float(np.rad2deg(angle)), translation, r


def kabsch(fixed, moving, *, weights=None) -> tuple[float, np.ndarray]:
    """Least-squares rigid fit; returns ``(angle_deg, offset)`` of ``q ~ R p + b``."""
    _, angle, offset = fit_similarity(fixed, moving, scaling=False, weights=weights)
    return angle, offset


@dataclass(frozen=True)
class LinearFit:
    """A (robustly) weighted least-squares fit ``q ~ L p + offset``."""

    linear: np.ndarray  # (2, 2)
    offset: np.ndarray  # (2,)
    weights: np.ndarray  # (n,) final IRLS weights in [0, 1]
    residual_variance: float  # per coordinate, with the fit's degrees of freedom
    model: str

    def __call__(self, points) -> np.ndarray:
        return _apply_2d(points, self.linear, self.offset)


LINEAR_MODELS = {"rigid": 3, "similarity": 4, "affine": 6}  # parameters of each
# IRLS stops when no weight changes by more than this (np.allclose's test).
_IRLS_ATOL = 1e-10
_IRLS_RTOL = 1e-5


def _inverse_2x2(m: np.ndarray) -> np.ndarray:
    """The inverse of a 2x2 matrix by its adjugate (a covariance: positive definite here)."""
    (a, b), (c, d) = m.tolist()  # Python floats: the same products, without numpy scalars
    det = a * d - b * c
    if det == 0:
        msg = "the weighted landmarks are collinear: no affine fit"
        raise RegistrationError(msg)
    return np.array([[d, -b], [-c, a]]) / det


#: Tukey's biweight constant: 95 % asymptotic efficiency when the errors are Gaussian
#: (Holland & Welsch 1977), the usual choice.
TUKEY_C = 4.685
#: The median absolute deviation times this estimates a Gaussian's standard deviation:
#: ``1 / Phi^-1(3/4)``.
MAD_TO_SIGMA = 1.482602218505602


def tukey_weights(r: np.ndarray, scale: float, c: float = TUKEY_C) -> np.ndarray:
    """Tukey biweights ``(1 - (r / (c scale))^2)^2`` of residual sizes ``r``, 0 from ``c scale`` on.

    Parameters
    ----------
    r : numpy.ndarray
        Residual sizes (non-negative).
    scale : float
        The residuals' scale (e.g. ``MAD_TO_SIGMA`` times their median).
    c : float, default: TUKEY_C
        Tuning constant, in units of ``scale``.

    Returns
    -------
    numpy.ndarray
        The weights, in [0, 1].

    Examples
    --------
    >>> tukey_weights(np.array([0.0, 2.3425, 10.0]), 1.0, c=4.685).round(4).tolist()
    [1.0, 0.5625, 0.0]
    """
    u = r / (c * scale)
    return np.where(u < 1, np.square(1 - np.square(u)), 0.0)


def _weighted_linear(fixed, moving, weights, model: str):
    if model == "affine":
        w, _, mf, mm, pf, pm = _centered(fixed, moving, weights)
        weighted = w[:, None] * pf
        cov = weighted.T @ pf  # sum_i w_i p_i p_i^T
        cross = pm.T @ weighted  # sum_i w_i q_i p_i^T
        linear = cross @ _inverse_2x2(cov)
        return linear, mm - linear @ mf
    scale, _, offset, rotation = _similarity_parts(fixed, moving, model == "similarity", weights)
    return scale * rotation, offset


def tukey_fit(fixed, moving, *, model: str = "rigid", c: float = TUKEY_C, max_iter: int = 50) -> LinearFit:
    """Robust linear fit by iteratively reweighted least squares (Tukey biweight).

    Starts from the unweighted least-squares fit of ``model`` ("rigid",
    "similarity" or "affine") and reweights the residuals
    ``r_i = |q_i - (L p_i + t)|`` by ``(1 - (r_i / (c s))^2)^2`` for
    ``r_i < c s`` (zero beyond, :func:`tukey_weights`), with ``s = 1.4826 median(r)``
    (:data:`MAD_TO_SIGMA`) floored at
    ``1e-9`` of the moving landmarks' extent (so an exact fit stays exact).
    Stops when the weights change by less than 1e-10 or when fewer than 4
    landmarks would keep a weight.

    This is the ``lambda -> infinity`` limit of the smoothing spline with
    robust weights: the linear model alone, fitted to the landmarks that
    agree with it.
    """
    if model not in LINEAR_MODELS:
        msg = f"model must be one of {', '.join(map(repr, LINEAR_MODELS))}, got {model!r}"
        raise ValueError(msg)
    fixed = np.asarray(fixed, dtype=float)
    moving = np.asarray(moving, dtype=float)
    weights = np.ones(len(fixed))
    linear, offset = _weighted_linear(fixed, moving, weights, model)
    spread = max(float(np.max(np.abs(moving - np.add.reduce(moving, axis=0) / len(moving)))), 1e-300)
    for _ in range(max_iter):
        res = _residual_norms(moving, fixed, linear, offset)
        s = max(MAD_TO_SIGMA * _median(res), 1e-9 * spread)
        new = tukey_weights(res, s, c)
        # np.allclose(new, weights, atol=1e-10) (its rtol 1e-5 included), minus its overhead.
        if np.count_nonzero(new) < 4 or (np.abs(new - weights) <= _IRLS_ATOL + _IRLS_RTOL * weights).all():
            break
        weights = new
        linear, offset = _weighted_linear(fixed, moving, weights, model)
    res2 = ((moving - fixed @ linear.T - offset) ** 2).sum(axis=1)
    dof = 2 * (weights.sum() - LINEAR_MODELS[model] / 2)
    variance = float((weights * res2).sum() / dof) if dof > 0 else 0.0
    return LinearFit(linear, offset, weights, variance, model)


def _residual_norms(moving, fixed, linear, offset) -> np.ndarray:
    """``|q_i - (L p_i + t)|`` for every landmark."""
    r = moving - fixed @ linear.T - offset
    return np.hypot(r[:, 0], r[:, 1])


def _median(values: np.ndarray) -> float:
    """``np.median`` of a finite 1-D array, the same arithmetic without its checks."""
    n = len(values)
    half = n // 2
    # ndarray.partition on a copy is what np.partition does, without its wrapper.
    part = values.copy()
    if n % 2:
        part.partition(half)
        return float(part[half])
    part.partition([half - 1, half])
    low, high = part[half - 1 : half + 1]
    return float((low + high) / 2)


def nonsimilarity_chi2(fit: LinearFit, fixed) -> float:
    """Chi-squared (2 dof) of the non-similarity part of an affine fit.

    With ``L = Sim + N``, ``N = [[n1, n2], [n2, -n1]]``,
    ``n1 = (L11 - L22) / 2``, ``n2 = (L12 + L21) / 2``, each of ``n1, n2``
    has variance ``s^2 trace(Cov^-1) / 4`` under isotropic landmark noise of
    variance ``s^2`` per coordinate (``Cov = sum w p~ p~^T``). A value above
    13.8 (the 99.9 % point) says the anisotropy is real, not noise.
    """
    m = fit.linear
    n1, n2 = (m[0, 0] - m[1, 1]) / 2, (m[0, 1] + m[1, 0]) / 2
    w, _, _, _, pf, _ = _centered(np.asarray(fixed, float), np.asarray(fixed, float), fit.weights)
    cov = np.einsum("i,ij,ik->jk", w, pf, pf)
    var = fit.residual_variance * np.trace(np.linalg.inv(cov)) / 4
    size = n1**2 + n2**2
    if var <= 0:
        return float("inf") if size > 1e-24 * (m**2).sum() else 0.0
    return float(size / var)


def tukey_rigid(fixed, moving, *, scaling=False, c: float = TUKEY_C, max_iter: int = 50):
    """Robust rigid (or similarity) fit; returns ``(scale, angle_deg, translation, weights)``.

    See :func:`tukey_fit`.
    """
    fit = tukey_fit(fixed, moving, model="similarity" if scaling else "rigid", c=c, max_iter=max_iter)
    scale = float(np.sqrt(np.linalg.det(fit.linear)))
    angle = float(np.rad2deg(np.arctan2(fit.linear[1, 0], fit.linear[0, 0])))
    return scale, angle, fit.offset, fit.weights
