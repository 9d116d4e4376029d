"""Fit and evaluate 2D thin-plate splines with a similarity or affine linear part.

The spline maps the fixed section to the moving one (docs/method.md#names-and-directions):

.. math::

    f(x) = L x + a + \\sum_i w_i U(|x - p_i|), \\qquad U(r) = r^2 \\log r

With ``linear="similarity"`` (Castanho & Tozzi 1997, eqs. 9-11) ``L`` is
``[[c, -s], [s, c]]`` and both coordinates are solved together in one
``2n + 4`` saddle-point system; with ``linear="affine"`` it is the plain
Bookstein TPS, one ``n + 3`` system per coordinate.

How it is solved. Both point sets are first normalised by the fixed
landmarks' centroid and RMS radius (the kernel is not scale-invariant, so
this makes the answer independent of units and origin). Then one
factorisation of the kernel matrix (symmetric indefinite ``K = L D L^T``,
LAPACK ``sytrf``; LU below ``LU_BELOW`` and above ``SINGLE_THREAD_BELOW``
landmarks), shared by both coordinates, gives ``X = K^-1 R`` for the five
columns ``R = [1, x, y, u, v]``; every linear part is a small system on the
Gram matrix ``R^T X`` (the Schur complement on the 4 or 3 linear unknowns).
With numba installed, :func:`fit_tps` runs the steps around the
factorisation compiled (:mod:`sectiontps._compiled_fit`), the same
arithmetic in a few calls instead of some sixty.
For ``smoothing="auto"`` one tridiagonal reduction ``K = Q T Q^T`` gives
``(K + lambda I)^-1 R`` for every lambda of a generalised cross-validation
grid in ``O(n)`` each.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import threading
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigvalsh_tridiagonal, lapack

from . import _compiled_fit
from .errors import RegistrationError
from .kernel import kernel_apply, landmark_kernel
from .landmarks import _plain_points, checked_pairs
from .lowrank import fit_lowrank, plan_centres
from .validation import ArgumentTypeError, power_of_two_scale

__all__ = ["ThinPlateSpline", "fit_tps"]

LINEAR_PARTS = ("similarity", "affine")
# GCV grid over the dimensionless lambda (normalised coordinates): a prototype
# picked ~1e-4 for noise-free deformation and ~100 for 1-3 px landmark noise.
GCV_GRID = np.logspace(-6, 4, 41)
# Below this many landmarks threaded BLAS loses badly on a loaded machine
# (docs/method.md#numerical-traps: a 200-landmark LU went from 1.2 ms to 152 ms); above it, two
# threads pay for themselves.
SINGLE_THREAD_BELOW = 1500
# Below this many landmarks OpenBLAS runs sytrf/sycon/sytri and the
# products of a fit on the calling thread whatever its thread count
# (measured: no work reaches its worker threads up to n = 200, it does at
# 250), so these fits need no thread limit and never wait for one. Not so
# eigh: see _blas_threads.
BLAS_SERIAL_BELOW = 200
# Below this many landmarks K is factorised by LU (``gesv``) rather than
# ``L D L^T`` (``sysv``): at these sizes the unblocked ``sytrs`` that the
# condition estimate ``sycon`` runs five times costs as much as the
# factorisation (14 us at n = 31, against 6.5 us for ``gecon``); measured on
# one thread, gesv + gecon against sysv + sycon: 21 against 34 us at
# n = 31, 96 against 145 us at 100; even at 200 to 400, slower from 600 on.
# (From 200 on, where the factors change with BLAS_SERIAL_BELOW anyway, the
# answers stay LDL^T's bit for bit.)
LU_BELOW = 200
_RCOND_MIN = 1e-13

# Column selections of R = [1, x, y, u, v] (normalised coordinates).
#   similarity: A = [1, 0, -y, x], B = [0, 1, x, y]   (docs/method.md#the-constrained-spline)
#   affine:     P = [1, x, y]
_E_A = np.array([[1, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0], [0, 0, 0, 0], [0, 0, 0, 0]], float)
_E_B = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], float)
# The same selections as flat indices into the 5x5 Gram matrix G = R^T X and
# signs (0: no entry), for the similarity Schur complement
#   S = E_A^T G E_A + E_B^T G E_B  and  E_A^T G e_u + E_B^T G e_v,
# each entry a sum of at most two signed Gram entries.
_S_FIRST = np.array([[0, 0, 2, 1], [0, 0, 0, 0], [10, 0, 12, 11], [5, 0, 7, 6]])
_S_FIRST_SIGN = np.array([[1, 0, -1, 1], [0, 0, 0, 0], [-1, 0, 1, -1], [1, 0, -1, 1]], float)
_S_SECOND = np.array([[0, 0, 0, 0], [0, 0, 1, 2], [0, 5, 6, 7], [0, 10, 11, 12]])
_S_SECOND_SIGN = np.array([[0, 0, 0, 0], [0, 1, 1, 1], [0, 1, 1, 1], [0, 1, 1, 1]], float)
_RHS_FIRST, _RHS_FIRST_SIGN = np.array([3, 0, 13, 8]), np.array([1, 0, -1, 1], float)
_RHS_SECOND, _RHS_SECOND_SIGN = np.array([0, 4, 9, 14]), np.array([0, 1, 1, 1], float)
_IDENTITY_2 = np.eye(2)
# A Schur complement (4x4 or 3x3) with a larger 2-norm condition number is
# treated as singular: the full saddle system is solved densely instead.
_SCHUR_COND_MAX = 1e12


@dataclass(frozen=True)
class ThinPlateSpline:
    """A fitted thin-plate spline, callable on ``(m, 2)`` points (fixed -> moving).

    Do not construct directly: use :func:`fit_tps`.

    Attributes
    ----------
    landmarks : ndarray, shape (n, 2)
        The fixed landmarks, in the caller's units.
    weights : ndarray, shape (n, 2)
        Kernel weights in normalised coordinates: with ``c`` = :attr:`origin`
        and ``r`` = :attr:`radius``,
        ``f(x) = L x + offset + r * sum_i w_i U(|x - p_i| / r)``.
    linear : ndarray, shape (2, 2)
        ``L``: a scaled rotation for ``linear_kind="similarity"``.
    offset : ndarray, shape (2,)
        Translation of the linear part, in the caller's units.
    bending_energy : float
        ``8 pi sum_k w_k^T K w_k`` over both coordinates (dimensionless).
        For the plain TPS this is the integral of
        ``f_xx^2 + 2 f_xy^2 + f_yy^2``; for the similarity-constrained fit the
        same quadratic form is a stationary value, not a minimum (the system
        is a saddle point and the form can be negative under strongly
        anisotropic deformation).
    smoothing : float
        ``lambda``: 0 interpolates the landmarks.
    linear_kind : str
        ``"similarity"`` or ``"affine"``.
    origin, radius
        The normalisation: fixed landmarks' centroid and RMS radius.

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    >>> fixed = np.column_stack([np.cos(t), np.sin(t)])
    >>> moving = 2.0 * fixed + (3.0, 0.0)
    >>> moving[0] += (0.2, 0.0)  # one landmark pulled aside
    >>> spline = fit_tps(fixed, moving)
    >>> bool(np.allclose(spline(fixed), moving)), spline.linear_kind, spline.smoothing
    (True, 'similarity', 0.0)
    """

    landmarks: np.ndarray
    weights: np.ndarray
    linear: np.ndarray
    offset: np.ndarray
    bending_energy: float
    smoothing: float
    linear_kind: str
    origin: np.ndarray
    radius: float

    def __call__(self, points) -> np.ndarray:
        """Map ``(m, 2)`` points of the fixed frame to the moving frame.

        ``(m, 3)`` points keep their third column.
        """
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            msg = f"points must be an (m, 2) or (m, 3) array, got shape {np.shape(points)}"
            raise ValueError(msg)
        if not np.isfinite(p).all():
            msg = "points have NaN or infinite coordinates"
            raise ValueError(msg)
        out = p.copy()
        xy = p[:, :2]
        normalised = (xy - self.origin) / self.radius
        bent = kernel_apply(normalised, (self.landmarks - self.origin) / self.radius, self.weights)
        out[:, :2] = xy @ self.linear.T + self.offset + self.radius * bent
        return out[0] if single else out

    def linear_map(self, points) -> np.ndarray:
        """The linear part alone, ``L x + offset``.

        Parameters
        ----------
        points : array_like, shape (m, 2) or (m, 3)
            Points of the fixed frame (a third column is ignored).

        Returns
        -------
        ndarray, shape (m, 2)

        Examples
        --------
        >>> t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        >>> fixed = np.column_stack([np.cos(t), np.sin(t)])
        >>> spline = fit_tps(fixed, 2.0 * fixed + (3.0, 0.0))  # a pure similarity: no bending
        >>> spline.linear_map([[1.0, 1.0]]).round(9).tolist()
        [[5.0, 2.0]]
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return p[:, :2] @ self.linear.T + self.offset


# --------------------------------------------------------------------------
# Normalisation and factorisation


@dataclass(frozen=True)
class _Normalised:
    origin: np.ndarray  # fixed centroid
    radius: float  # fixed RMS radius
    moving_origin: np.ndarray  # moving centroid
    columns: np.ndarray  # R = [1, x, y, u, v], shape (n, 5), Fortran order

    @property
    def fixed(self) -> np.ndarray:
        """Normalised fixed landmarks, (n, 2)."""
        return self.columns[:, 1:3]

    @property
    def moving(self) -> np.ndarray:
        """Normalised moving landmarks, (n, 2)."""
        return self.columns[:, 3:5]


def normalise(fixed: np.ndarray, moving: np.ndarray) -> _Normalised:
    """Centre both sets and divide them by the fixed landmarks' RMS radius.

    Centring both on the fixed centroid (docs/method.md#normalisation) or the moving set on its
    own is the same solution (the constant columns absorb it) and keeps stage
    coordinates (a shift of 1e6 between sections) from costing precision.
    The results land in the columns ``R = [1, x, y, u, v]`` directly; stored
    in Fortran order, each is contiguous (what the kernel builder and
    LAPACK read without a copy).
    """
    n = len(fixed)
    # add.reduce / n is what ndarray.mean computes, without its wrapper.
    origin = np.add.reduce(fixed, axis=0) / n
    moving_origin = np.add.reduce(moving, axis=0) / n
    centred = fixed - origin
    radius = float(np.sqrt(np.add.reduce(np.add.reduce(centred * centred, axis=1)) / n))
    columns = np.empty((5, n)).T
    columns[:, 0] = 1.0
    np.divide(centred, radius, out=columns[:, 1:3])
    np.subtract(moving, moving_origin, out=columns[:, 3:5])
    columns[:, 3:5] /= radius
    return _Normalised(origin, radius, moving_origin, columns)


def _kernel_of(norm: _Normalised) -> np.ndarray:
    """``K`` of the normalised fixed landmarks (checked already, and bounded: |p| <= sqrt(n))."""
    return landmark_kernel(norm.columns[:, 1], norm.columns[:, 2])


class _BlasThreads:
    """Process-wide BLAS thread count shared safely by every calling thread.

    OpenBLAS (pthreads build) keeps one thread count for the whole process,
    so a per-call ``threadpool_limits`` from several threads at once undoes
    itself in the wrong order (after overlapping calls the process stays at
    one thread) and a large solve can run with whatever count another
    thread's small solve set. Here calls are grouped instead:

    - ``single()``: medium systems, one BLAS thread (docs/method.md#numerical-traps: threaded
      BLAS collapses when another process keeps a core busy). The first
      call to enter lowers the count, the last to leave restores what it
      found; calls in between only count themselves.
    - ``default()``: large systems, the process's own thread count.

    The two groups exclude each other (a waiting ``default()`` call stops new
    ``single()`` calls from entering, so neither starves), which makes every
    result independent of what other threads are doing: the same as in a
    fresh single-threaded process. Small systems take neither: OpenBLAS runs
    them on the calling thread whatever the count (measured below
    ``BLAS_SERIAL_BELOW``), so they never wait. A thread already inside a
    group re-enters it without waiting. Libraries whose limit is per thread
    (OpenMP builds) are set and restored by each call on its own thread.
    While a ``single()`` group is active, other BLAS users in the process see
    one thread too; the count is back as it was when the group ends.
    """

    def __init__(self):
        self._cond = threading.Condition()
        self._active = {"single": 0, "default": 0}
        self._waiting_default = 0
        self._held = threading.local()
        self._controllers: list | None = None
        self._saved: list[tuple[object, int]] = []

    def _libraries(self) -> list:
        # Scanning the loaded libraries costs milliseconds: once, under the lock.
        if self._controllers is None:
            try:
                from threadpoolctl import ThreadpoolController
            except ImportError:  # e.g. ParaView's or Slicer's own Python
                self._controllers = []
            else:
                found = ThreadpoolController().lib_controllers
                self._controllers = [c for c in found if c.user_api == "blas"]
        return self._controllers

    @staticmethod
    def _per_thread(controller) -> bool:
        return getattr(controller, "threading_layer", None) == "openmp"

    @staticmethod
    def _set(controller, threads: int) -> None:
        # threadpoolctl's public setter ignores calls from any thread but the
        # first one that used it (its guard against fighting threads); the
        # lock here is that guard, so call the library itself.
        setter = getattr(controller, "_real_set_num_threads", controller.set_num_threads)
        setter(threads)

    @contextlib.contextmanager
    def single(self):
        """Run the block with one BLAS thread."""
        depth = getattr(self._held, "single", 0)
        if depth or getattr(self._held, "default", 0):
            # Nested in a group this thread holds: waiting would deadlock.
            self._held.single = depth + 1
            try:
                yield
            finally:
                self._held.single = depth
            return
        with self._cond:
            while self._active["default"] or self._waiting_default:
                self._cond.wait()
            if self._active["single"] == 0:
                self._saved = []
                for c in self._libraries():
                    threads = c.get_num_threads()
                    if not self._per_thread(c) and threads is not None and threads > 1:
                        self._saved.append((c, threads))
                        self._set(c, 1)
            self._active["single"] += 1
        local = [(c, c.get_num_threads()) for c in self._libraries() if self._per_thread(c)]
        for c, threads in local:
            if threads is not None and threads > 1:
                self._set(c, 1)
        self._held.single = 1
        try:
            yield
        finally:
            self._held.single = 0
            for c, threads in local:
                if threads is not None and threads > 1:
                    self._set(c, threads)
            with self._cond:
                self._active["single"] -= 1
                if self._active["single"] == 0:
                    for c, threads in self._saved:
                        self._set(c, threads)
                    self._saved = []
                    self._cond.notify_all()

    @contextlib.contextmanager
    def default(self):
        """Run the block with the process's own BLAS thread count."""
        if getattr(self._held, "single", 0) or getattr(self._held, "default", 0):
            yield
            return
        with self._cond:
            self._waiting_default += 1
            try:
                while self._active["single"]:
                    self._cond.wait()
            finally:
                self._waiting_default -= 1
            self._active["default"] += 1
        self._held.default = 1
        try:
            yield
        finally:
            self._held.default = 0
            with self._cond:
                self._active["default"] -= 1
                if self._active["default"] == 0:
                    self._cond.notify_all()


_BLAS = _BlasThreads()


def _blas_threads(n: int, *, spectral: bool = False):
    """The BLAS thread group for a system of ``n`` landmarks (see :class:`_BlasThreads`).

    ``spectral``: the work includes an eigendecomposition or its products with
    the eigenvectors, which OpenBLAS does thread at any size (numpy's
    ``eigh`` of a 31 x 31 matrix took 15 ms under load), so the limit is
    taken below ``BLAS_SERIAL_BELOW`` too.
    """
    if n < BLAS_SERIAL_BELOW and not spectral:
        return contextlib.nullcontext()
    if n < SINGLE_THREAD_BELOW:
        return _BLAS.single()
    return _BLAS.default()


class _Factor:
    """``(K + lambda I) X = R`` solved once, its factorisation kept.

    From ``LU_BELOW`` to ``SINGLE_THREAD_BELOW`` landmarks: LAPACK ``sysv``,
    Bunch-Kaufman ``L D L^T`` (``sytrf``) plus the solve in one call (scipy
    1.10, Debian's for ParaView 5.11, has no ``sytrs``), on one BLAS thread.
    Above it: LU (``gesv``), twice the flops but OpenBLAS's own parallel
    ``getrf``, where reference ``sytrf`` (level-2 panels, a thread sync per
    panel) collapses when the other core is busy (2.6 s against 0.44 s at
    n = 3000, measured). Below ``LU_BELOW`` LU too when only the solution is
    wanted (``overwrite``, :func:`fit_tps`): there the fixed costs of the
    level-2 calls decide, and ``gecon`` has fewer of them than ``sycon``;
    the leave-one-out drops keep ``L D L^T``, whose ``sytri`` runs on the
    calling thread at these sizes where OpenBLAS's ``getri`` starts threads
    (6 ms instead of 0.1 ms at n = 100 with the other core busy).
    The factors serve the reciprocal condition number and the inverse diagonal.
    """

    def __init__(
        self, kernel: np.ndarray, smoothing: float, rhs: np.ndarray, *, overwrite: bool = False,
        kernel_bound=None,
    ):
        n = len(kernel)
        # ``overwrite``: the caller needs K no more (fit_tps), so the factors take its place.
        self.n, self.kernel, self.smoothing = n, None if overwrite else kernel, smoothing
        # Overwritten by the factors. The transpose of a C-ordered copy is the
        # Fortran-ordered array LAPACK wants (K is symmetric), so f2py copies nothing.
        a = kernel.T if overwrite else kernel.copy().T
        if smoothing:
            a.flat[:: n + 1] += smoothing
        # n max|a_ij| bounds the 1-norm (by at most a factor n) without an
        # n x n temporary; the condition estimate only has to catch singularity.
        # ``kernel_bound``: the caller's bound on max|K_ij| instead of the scan
        # (larger, so the verdict "regular" can only be more cautious).
        if kernel_bound is None:
            anorm = n * max(float(a.max()), -float(a.min()))
        else:
            anorm = n * max(kernel_bound, smoothing)
        # A factorisation that is overwritten serves no inverse diagonal: LU below LU_BELOW.
        self.symmetric = (n >= LU_BELOW or not overwrite) and n < SINGLE_THREAD_BELOW
        if self.symmetric:
            # The default lwork makes sytrf run unblocked (3.6x slower at n = 3000).
            lwork = int(lapack.dsysv_lwork(n, lower=1)[0])
            self.lu, self.ipiv, self.solution, info = lapack.dsysv(
                a, rhs, lwork=max(lwork, 1), lower=1, overwrite_a=1
            )
        else:
            self.lu, self.ipiv, self.solution, info = lapack.dgesv(a, rhs, overwrite_a=1)
        if info < 0:  # pragma: no cover - an argument error is a bug here
            msg = f"LAPACK {'dsysv' if self.symmetric else 'dgesv'} argument {-info} was illegal"
            raise RuntimeError(msg)
        rcond = 0.0
        if info == 0:
            if self.symmetric:
                rcond, _ = lapack.dsycon(self.lu, self.ipiv, anorm, lower=1)
            else:
                rcond, _ = lapack.dgecon(self.lu, anorm)
        self.ok = info == 0 and rcond > _RCOND_MIN

    def inverse_diagonal(self) -> np.ndarray:
        """``diag((K + lambda I)^-1)`` from the factors (``sytri`` or ``getri``)."""
        if not self.symmetric:
            lwork = int(lapack.dgetri_lwork(self.n)[0])
            inv, info = lapack.dgetri(self.lu, self.ipiv, lwork=max(lwork, 1))
        elif hasattr(lapack, "dsytri"):
            inv, info = lapack.dsytri(self.lu, self.ipiv, lower=1)
        else:  # scipy < 1.11 (never with overwrite: fit_tps asks for no diagonal)
            a = self.kernel + self.smoothing * np.eye(self.n)
            return np.diag(np.linalg.inv(a)).copy()
        if info != 0:  # pragma: no cover - ok=True excludes a singular factor
            msg = f"LAPACK inverse from the factors failed with info={info}"
            raise RuntimeError(msg)
        return np.diag(inv).copy()


# --------------------------------------------------------------------------
# The linear part from the Gram matrices


@dataclass(frozen=True)
class _LinearSolution:
    """Coefficients of ``w = (K + lambda I)^-1 R alpha`` and the linear part."""

    alpha: np.ndarray  # (5, 2): w_x = X alpha[:, 0], w_y = X alpha[:, 1]
    linear: np.ndarray  # (2, 2), normalised frame (= caller's frame)
    offset: np.ndarray  # (2,), normalised frame
    schur: np.ndarray  # S: (4, 4) or (3, 3)


def _linear_part(gram: np.ndarray, kind: str) -> _LinearSolution | None:
    """Solve the Schur complement on the linear unknowns; None when singular.

    ``S = E_A^T G E_A + E_B^T G E_B`` and its right-hand side pick (signed)
    entries of the Gram matrix ``G``, so they are gathered by index rather
    than multiplied out (the same numbers, a tenth of the calls).
    """
    g = gram.reshape(-1)
    if kind == "similarity":
        s = g[_S_FIRST] * _S_FIRST_SIGN + g[_S_SECOND] * _S_SECOND_SIGN
        rhs = g[_RHS_FIRST] * _RHS_FIRST_SIGN + g[_RHS_SECOND] * _RHS_SECOND_SIGN
        theta = _solve_small(s, rhs)
        if theta is None:
            return None
        ax, ay, sn, cs = theta.tolist()
        alpha = np.array([[-ax, -ay], [-cs, -sn], [sn, -cs], [1.0, 0.0], [0.0, 1.0]])
        return _LinearSolution(alpha, np.array([[cs, -sn], [sn, cs]]), np.array([ax, ay]), s)
    s = gram[:3, :3].copy()
    coef = _solve_small(s, gram[:3, 3:5])
    if coef is None:
        return None
    alpha = np.concatenate([-coef, _IDENTITY_2])
    return _LinearSolution(alpha, coef[1:].T.copy(), coef[0].copy(), s)


def _solve_small(s: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
    """``S^-1 rhs``, or None when ``S`` is not finite or its 2-norm condition exceeds ``_SCHUR_COND_MAX``.

    LAPACK's ``gesdd`` (singular values only) and ``gesv`` called directly:
    what ``np.linalg.svd(compute_uv=False)`` and ``np.linalg.solve`` run,
    without their wrappers (a third of the cost of a fit at n = 31).
    """
    if not np.isfinite(s).all():
        return None
    _, singular, _, info = lapack.dgesdd(s, compute_uv=0)
    if info != 0 or not singular[0] <= _SCHUR_COND_MAX * singular[-1]:  # the 2-norm condition number
        return None
    _, _, solution, info = lapack.dgesv(s, rhs)
    return solution if info == 0 else None


# --------------------------------------------------------------------------
# Public fit


def fit_tps(fixed, moving, *, linear: str = "similarity", smoothing=0.0, centres="auto") -> ThinPlateSpline:
    """Fit a thin-plate spline mapping ``fixed`` landmarks onto ``moving`` ones.

    Parameters
    ----------
    fixed, moving : array_like, shape (n, 2)
        Corresponding landmarks, row ``i`` of one with row ``i`` of the other
        (``(n, 3)`` with a constant third column is accepted).
    linear : {"similarity", "affine"}, default: "similarity"
        The linear part: the paper's similarity (solved jointly for x and y)
        or Bookstein's plain affine TPS.
    smoothing : float or "auto", default: 0.0
        ``lambda >= 0`` in normalised coordinates (dimensionless): ``K`` is
        replaced by ``K + lambda I``, so 0 interpolates. ``"auto"`` picks
        lambda by generalised cross-validation.
    centres : "auto", "all" or int, default: "auto"
        Kernel centres: ``"all"`` one per landmark (the dense fit); an int
        ``m`` the low-rank least-squares fit on ``m`` of them
        (:mod:`sectiontps.lowrank`; ``smoothing=0`` is then unpenalised
        least squares, not interpolation); ``"auto"`` the dense fit up to
        ``lowrank.LOWRANK_ABOVE`` landmarks.

    Returns
    -------
    ThinPlateSpline

    Raises
    ------
    ValueError
        For malformed input (shape, NaN, fewer than 3 landmarks, bad option).
    RegistrationError
        For duplicate or collinear fixed landmarks, or a singular system.

    Notes
    -----
    The similarity-constrained system (docs/method.md#the-constrained-spline) is

    .. math::

        \\begin{bmatrix} K & 0 & A \\\\ 0 & K & B \\\\ A^T & B^T & 0 \\end{bmatrix}
        \\begin{bmatrix} b \\\\ c \\\\ \\theta \\end{bmatrix} =
        \\begin{bmatrix} u \\\\ v \\\\ 0 \\end{bmatrix},
        \\quad A_i = [1, 0, -y_i, x_i],\\ B_i = [0, 1, x_i, y_i],

    solved through the Schur complement
    ``S = A^T K^-1 A + B^T K^-1 B``: ``S theta = A^T K^-1 u + B^T K^-1 v``.
    When ``K`` itself is singular (it can be: only the whole saddle matrix
    must be regular) the full ``2n + 4`` system is solved densely instead.

    References
    ----------
    .. [1] Castanho, C. D. and Tozzi, C. L. (1997). Registration of deformed
       images using energy minimization constraints. Proc. SIBGRAPI '97,
       pp. 66-73. doi:10.1109/SIGRA.1997.625170
    .. [2] Bookstein, F. L. (1989). Principal warps: thin-plate splines and
       the decomposition of deformations. IEEE TPAMI 11(6), 567-585.
       doi:10.1109/34.24792

    Examples
    --------
    >>> import numpy as np
    >>> fixed = np.array([[0, 0], [10, 0], [10, 5], [0, 5], [5, 8.0]])
    >>> c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    >>> moving = 0.5 * fixed @ np.array([[c, -s], [s, c]]).T + 20
    >>> tps = fit_tps(fixed, moving)
    >>> np.allclose(tps(fixed), moving), abs(tps.bending_energy) < 1e-20
    (True, True)
    """
    compiled = _fit_compiled(fixed, moving, linear, smoothing, centres)
    if compiled is not None:
        return compiled
    fixed, moving, *scales = checked_pairs(fixed, moving)
    kind = check_linear(linear)
    lam = check_smoothing(smoothing)
    # Divided by a power of two near their size (exact): no product below
    # overflows or underflows whatever the units, and the answer multiplied
    # back is the one in the caller's units (bit for bit where those are safe).
    unit_f, unit_m = landmark_units(fixed, moving, scales=scales)
    unit_fixed, unit_moving = fixed / unit_f, moving / unit_m
    centres = plan_centres(len(fixed), centres)  # the memory budget, before any work
    if centres is not None:
        spline = fit_lowrank(unit_fixed, unit_moving, kind, lam, centres).spline
    else:
        spline = _fit(normalise(unit_fixed, unit_moving), unit_fixed, kind, lam, scratch_kernel=True).spline
    return spline_in_units(spline, unit_f, unit_m, fixed)


#: fit_tps takes the compiled steps (:mod:`sectiontps._compiled_fit`) up to
#: this many landmarks; above it the fixed costs they save are lost in the
#: factorisation.
COMPILED_UP_TO = 1000


def _fit_compiled(fixed, moving, linear, smoothing, centres) -> ThinPlateSpline | None:
    """:func:`fit_tps` through the compiled steps, or None: the plain path then decides.

    Taken for two float64 ``(n, 2)`` arrays, ``3 <= n <= COMPILED_UP_TO``,
    with numba installed, where the checks pass clearly and the dense fit
    applies (a numeric smoothing, no low-rank centres). The options are
    checked here in the order of the plain path (their messages are its
    own); the kernel and its factorisation are the plain path's, and a
    singular one goes back to it (the dense fallback).
    """
    n = len(fixed)
    if not (3 <= n <= COMPILED_UP_TO and _plain_points(fixed) and _plain_points(moving) and len(moving) == n):
        return None
    steps = _compiled_fit.steps()
    if steps is None:
        return None
    kernels, prepare, finish, lu_rcond = steps
    f, m = np.ascontiguousarray(fixed), np.ascontiguousarray(moving)
    origin, moving_origin, columns, xy = np.empty(2), np.empty(2), np.empty((5, n)).T, np.empty((2, n))
    limits = _compiled_fit.LIMITS
    ok, unit_f, unit_m, radius, kernel_bound = prepare(f, m, origin, moving_origin, columns, xy, limits)
    if not ok:
        return None
    kind = check_linear(linear)
    # A float takes check_smoothing's path in two comparisons (NaN and inf fail them).
    plain_float = type(smoothing) is float and 0.0 <= smoothing < math.inf
    lam = smoothing if plain_float else check_smoothing(smoothing)
    landmark_units(f, m, scales=(unit_f, unit_m))  # its size check
    if plan_centres(n, centres) is not None or lam == "auto":
        return None
    kernel = np.empty((n, n))
    kernels.matrix(xy[0], xy[1], kernel)  # kernel.landmark_kernel without its second look-up
    if n < LU_BELOW and n < BLAS_SERIAL_BELOW:  # no thread limit to take
        solution = _solved_small(kernel, lam, columns, kernel_bound, lu_rcond)
    else:
        with _blas_threads(n):
            factor = _Factor(kernel, lam, columns, overwrite=True, kernel_bound=kernel_bound)
        solution = factor.solution if factor.ok else None
    if solution is None:  # singular, or not clearly regular: the plain path decides
        return None
    weights, lin, offset = np.empty((n, 2)), np.empty((2, 2)), np.empty(2)
    ok, energy = finish(
        columns, solution, kind == "similarity", lam, origin, moving_origin, radius, unit_f, unit_m,
        weights, lin, offset, _SCHUR_COND_MAX,
    )
    if not ok:
        return None
    # The frozen dataclass's __init__ sets its nine fields one object.__setattr__
    # at a time (2 us, a twentieth of this fit): the same instance, filled at once.
    spline = object.__new__(ThinPlateSpline)
    spline.__dict__.update(
        landmarks=f, weights=weights, linear=lin, offset=offset, bending_energy=energy, smoothing=lam,
        linear_kind=kind, origin=origin, radius=radius * unit_f,
    )
    return spline


def _solved_small(kernel, smoothing, rhs, kernel_bound, lu_rcond):
    """:class:`_Factor`'s LU branch for :func:`_fit_compiled`: ``X``, or None for the plain path to decide.

    ``gesv`` overwrites ``kernel``; the condition is the compiled ``gecon``
    estimate (:func:`sectiontps._compiled_fit._py_lu_rcond`) on the bound
    ``n max(kernel_bound, lambda)`` of the 1-norm, and only a clear "regular"
    passes: whatever else, the plain path's own ``_Factor`` decides.
    """
    n = len(kernel)
    a = kernel.T  # K is symmetric: the Fortran-ordered array LAPACK wants, no copy
    if smoothing:
        a.flat[:: n + 1] += smoothing
    lu, _, solution, info = lapack.dgesv(a, rhs, overwrite_a=1)
    if info != 0:
        return None
    rcond = lu_rcond(lu, n * max(kernel_bound, smoothing))
    return solution if rcond > _compiled_fit.RCOND_CLEAR * _RCOND_MIN else None


#: Two landmark sets whose sizes differ by more than this factor have no map
#: between them that float64 can hold (its scale would overflow).
_UNITS_APART_MAX = 2.0**1000


def landmark_units(fixed: np.ndarray, moving: np.ndarray, *, scales=None) -> tuple[float, float]:
    """The powers of two the fit divides the fixed and the moving landmarks by.

    Each near its set's largest magnitude
    (:func:`sectiontps.validation.power_of_two_scale`): the divided values
    are below 2 in magnitude, so no product of the fit overflows or
    underflows in any units float64 holds, and the division is exact, so
    the answer multiplied back (:func:`spline_in_units`) has the same bits
    as one computed in the caller's units wherever those are safe. The
    fixed set fixes the kernel's geometry; the moving set only enters the
    right-hand side, linearly, so the two may have units of their own.
    ``scales``: the two powers of two when known already
    (:func:`sectiontps.landmarks.checked_pairs` computes them).
    """
    unit_f, unit_m = (power_of_two_scale(fixed), power_of_two_scale(moving)) if scales is None else scales
    if not 1 / _UNITS_APART_MAX < unit_m / unit_f < _UNITS_APART_MAX:
        msg = (f"the fixed and moving landmarks differ in size by a factor of about 2^"
               f"{abs(math.frexp(unit_m)[1] - math.frexp(unit_f)[1])}: no map between them fits in float64")
        raise ValueError(msg)
    return unit_f, unit_m


def spline_in_units(spline: ThinPlateSpline, unit_f: float, unit_m: float, fixed: np.ndarray):
    """A spline fitted to fixed landmarks over ``unit_f``, moving ones over ``unit_m``, in the caller's units.

    ``unit_f``, ``unit_m``: powers of two (:func:`landmark_units`). The
    fixed frame's lengths (origin, radius) are multiplied by ``unit_f``, the
    moving frame's (offset) by ``unit_m``, the linear part and the kernel
    weights (moving over fixed) by their ratio and the energy by its
    square, all exactly; lambda has no units. ``fixed``: the caller's
    landmarks, which the spline keeps.
    """
    if unit_f == unit_m == 1.0:
        return spline
    ratio = unit_m / unit_f
    # The low-rank spline keeps its centres, not every landmark (lowrank.py).
    landmarks = fixed if len(fixed) == len(spline.landmarks) else spline.landmarks * unit_f
    # Python floats: an energy beyond the float range is inf, silently (twice: 0 stays 0).
    energy = float(spline.bending_energy) * ratio * ratio
    return ThinPlateSpline(
        landmarks=landmarks,
        weights=spline.weights * ratio,
        linear=spline.linear * ratio,
        offset=spline.offset * unit_m,
        bending_energy=energy,
        smoothing=spline.smoothing,
        linear_kind=spline.linear_kind,
        origin=spline.origin * unit_f,
        radius=spline.radius * unit_f,
    )


def check_linear(linear) -> str:
    if not isinstance(linear, str) or linear not in LINEAR_PARTS:
        msg = f"linear must be one of {', '.join(map(repr, LINEAR_PARTS))}, got {linear!r}"
        raise ValueError(msg)
    return linear


def check_smoothing(smoothing):
    if isinstance(smoothing, str):
        if smoothing != "auto":
            msg = f"smoothing must be a number >= 0 or 'auto', got {smoothing!r}"
            raise ValueError(msg)
        return smoothing
    if isinstance(smoothing, bool | np.bool_) or not isinstance(smoothing, numbers.Real):
        msg = f"smoothing must be a number >= 0 or 'auto', got {smoothing!r}"
        raise ArgumentTypeError(msg)
    try:
        value = float(smoothing)
    except OverflowError:  # an integer beyond the float range
        digits = len(str(smoothing))
        msg = f"smoothing must be a finite number >= 0 or 'auto', got an integer of {digits} digits"
        raise ValueError(msg) from None
    if not np.isfinite(value) or value < 0:
        msg = f"smoothing must be a finite number >= 0 or 'auto', got {smoothing!r}"
        raise ValueError(msg)
    return value


@dataclass(frozen=True)
class Fit:
    """A spline with what its diagnostics need (internal to sectiontps).

    ``factor``, ``spectrum`` and ``columns_solved`` describe how
    ``(K + lambda I)^-1 R`` was obtained (a factorisation, or the spectral
    form that chose lambda; both None when ``K + lambda I`` was singular);
    ``solution`` is None when the full saddle system was solved densely.
    """

    spline: ThinPlateSpline
    norm: _Normalised
    kernel: np.ndarray
    factor: _Factor | None
    columns_solved: np.ndarray | None  # X = (K + lambda I)^-1 R
    solution: _LinearSolution | None
    spectrum: _Eigen | _Tridiagonal | None = None


def _fit(
    norm: _Normalised, fixed: np.ndarray, kind: str, smoothing, *, kernel=None, same_system=None,
    scratch_kernel: bool = False,
) -> Fit:
    """Fit ``kind``; ``same_system``: a fit of the other kind on the same K, R and lambda.

    The fits of the two linear parts share ``X = (K + lambda I)^-1 R``, so
    with ``same_system`` the second costs only its 5x5 algebra.
    ``scratch_kernel``: only the spline is wanted (:func:`fit_tps`), so the
    factorisation may overwrite K instead of a copy (``Fit.kernel`` is then None).
    """
    n = len(fixed)
    spectral = smoothing == "auto" or (same_system is not None and same_system.spectrum is not None)
    with _blas_threads(n, spectral=spectral):
        kernel = _kernel_of(norm) if kernel is None else kernel
        r = norm.columns
        factor = spectrum = None
        if same_system is not None:
            factor, spectrum, x = same_system.factor, same_system.spectrum, same_system.columns_solved
            smoothing = same_system.spline.smoothing
        elif smoothing == "auto":
            # The spectral form that chose lambda also solves at it; the
            # factorisation is made only if leave-one-out drops are asked for.
            smoothing, spectrum = gcv_smoothing(kernel, norm, kind)
            x = spectrum.solve(smoothing)
        else:
            scratch = scratch_kernel and kernel is not None
            factor = _Factor(kernel, smoothing, r, overwrite=scratch)
            x = factor.solution if factor.ok else None
            if scratch:
                kernel = None
        if x is not None:
            sol = _linear_part(r.T @ x, kind)
            if sol is not None:
                weights = x @ sol.alpha
                # (K + lambda I) w = R alpha, so w^T K w needs no n x n product.
                quad = float(np.add.reduce(weights * (r @ sol.alpha), axis=None))
                if smoothing:
                    quad -= smoothing * float(np.add.reduce(weights * weights, axis=None))
                spline = _spline(norm, fixed, kind, smoothing, quad, weights, sol.linear, sol.offset)
                return Fit(spline, norm, kernel, factor, x, sol, spectrum)
        if kernel is None:  # overwritten by the factors: built again for the dense fallback
            kernel = _kernel_of(norm)
        weights, lin, off = solve_dense(kernel, norm, kind, smoothing)
        quad = float(np.sum(weights * (kernel @ weights)))
    spline = _spline(norm, fixed, kind, smoothing, quad, weights, lin, off)
    return Fit(spline, norm, kernel, factor, x, None, spectrum)


def _spline(norm, fixed, kind, smoothing, quad, weights, lin, off) -> ThinPlateSpline:
    """The spline in the caller's units; ``quad = sum_k w_k^T K w_k``."""
    energy = 8 * np.pi * quad
    offset_user = norm.moving_origin - lin @ norm.origin + norm.radius * off
    return ThinPlateSpline(
        landmarks=fixed,
        weights=weights,
        linear=lin,
        offset=offset_user,
        bending_energy=energy,
        smoothing=float(smoothing),
        linear_kind=kind,
        origin=norm.origin,
        radius=norm.radius,
    )


def saddle_matrix(kernel: np.ndarray, norm: _Normalised, kind: str, smoothing: float):
    """The full saddle-point matrix and right-hand side (the dense reference)."""
    n = len(kernel)
    x, y = norm.fixed.T
    k = kernel + smoothing * np.eye(n)
    one, zero = np.ones(n), np.zeros(n)
    if kind == "similarity":
        a = np.column_stack([one, zero, -y, x])
        b = np.column_stack([zero, one, x, y])
        m = np.zeros((2 * n + 4, 2 * n + 4))
        m[:n, :n] = k
        m[n : 2 * n, n : 2 * n] = k
        m[:n, 2 * n :] = a
        m[n : 2 * n, 2 * n :] = b
        m[2 * n :, :n] = a.T
        m[2 * n :, n : 2 * n] = b.T
        rhs = np.concatenate([norm.moving[:, 0], norm.moving[:, 1], np.zeros(4)])
        return m, rhs
    p = np.column_stack([one, x, y])
    m = np.zeros((n + 3, n + 3))
    m[:n, :n] = k
    m[:n, n:] = p
    m[n:, :n] = p.T
    rhs = np.zeros((n + 3, 2))
    rhs[:n] = norm.moving
    return m, rhs


def solve_dense(kernel, norm, kind, smoothing):
    """Solve the saddle system with one dense LU: the reference, and the fallback."""
    m, rhs = saddle_matrix(kernel, norm, kind, smoothing)
    n = len(kernel)
    lu, piv, info = lapack.dgetrf(m)
    rcond = 0.0
    if info == 0:
        rcond, _ = lapack.dgecon(lu, np.abs(m).sum(axis=0).max())
    if info != 0 or rcond < _RCOND_MIN:
        msg = (
            f"the thin-plate spline system for these {n} landmarks is singular "
            f"(reciprocal condition {rcond:.2g}); the landmarks may be (nearly) collinear "
            "or the smoothing value hits a singular point: try another smoothing value"
        )
        raise RegistrationError(msg)
    sol, _ = lapack.dgetrs(lu, piv, rhs)
    if kind == "similarity":
        weights = np.column_stack([sol[:n], sol[n : 2 * n]])
        ax, ay, sn, cs = sol[2 * n :]
        return weights, np.array([[cs, -sn], [sn, cs]]), np.array([ax, ay])
    return sol[:n], sol[n + 1 :].T.copy(), sol[n].copy()


# --------------------------------------------------------------------------
# Leave-one-out energy drops


def leave_one_out_drop(fit: Fit) -> np.ndarray:
    """Drop of the (penalised) bending energy when each landmark is left out.

    With ``s = M^-1 d`` and ``J_i = {i, n + i}``,
    ``drop_i = 8 pi s_J^T ((M^-1)_JJ)^-1 s_J`` (docs/method.md#leave-one-out), every
    drop from one factorisation: ``(M^-1)_JJ`` is ``diag(K^-1)`` corrected
    by the Schur complement's rank-4 (or rank-3) term. Values are ``inf``
    where leaving a landmark out makes the system singular (too few left).
    """
    factor, x, sol = fit.factor, fit.columns_solved, fit.solution
    if sol is None:
        # Solved densely (K + lambda I or the Schur complement is singular).
        m, _ = saddle_matrix(fit.kernel, fit.norm, fit.spline.linear_kind, fit.spline.smoothing)
        with _blas_threads(len(fit.norm.columns)):
            return _drop_dense(np.linalg.inv(m), fit)
    if factor is not None:
        with _blas_threads(factor.n):
            kinv = factor.inverse_diagonal()
    elif isinstance(fit.spectrum, _Eigen):
        # diag((K + lambda I)^-1) = sum_k V_ik^2 / (mu_k + lambda): O(n^2)
        # from the eigenvectors that chose lambda, no factorisation.
        with _blas_threads(len(x), spectral=True):
            kinv = fit.spectrum.inverse_diagonal(fit.spline.smoothing)
    else:  # the tridiagonal form (large n): factorise once, at the chosen lambda
        with _blas_threads(len(x)):
            factor = _Factor(fit.kernel, fit.spline.smoothing, fit.norm.columns)
            if not factor.ok:
                m, _ = saddle_matrix(fit.kernel, fit.norm, fit.spline.linear_kind, fit.spline.smoothing)
                return _drop_dense(np.linalg.inv(m), fit)
            kinv = factor.inverse_diagonal()
    w = fit.spline.weights
    sinv = np.linalg.inv(sol.schur)
    if fit.spline.linear_kind == "similarity":
        za, zb = x @ _E_A, x @ _E_B  # rows: (K^-1 A)_i, (K^-1 B)_i
        za_s = za @ sinv
        gxx = kinv - (za_s * za).sum(axis=1)
        gyy = kinv - ((zb @ sinv) * zb).sum(axis=1)
        gxy = -(za_s * zb).sum(axis=1)
    else:
        zp = x[:, :3]
        gxx = gyy = kinv - ((zp @ sinv) * zp).sum(axis=1)
        gxy = np.zeros_like(gxx)
    return _drop_from_blocks(w, gxx, gxy, gyy)


def _drop_from_blocks(w, gxx, gxy, gyy) -> np.ndarray:
    det = gxx * gyy - gxy**2
    quad = gyy * w[:, 0] ** 2 - 2 * gxy * w[:, 0] * w[:, 1] + gxx * w[:, 1] ** 2
    scale = np.maximum(np.abs(gxx) * np.abs(gyy), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        drop = np.where(np.abs(det) > 1e-12 * scale, quad / det, np.inf)
    return 8 * np.pi * drop


def _drop_dense(minv: np.ndarray, fit: Fit) -> np.ndarray:
    n = len(fit.kernel)
    w = fit.spline.weights
    if fit.spline.linear_kind == "similarity":
        i = np.arange(n)
        return _drop_from_blocks(w, minv[i, i], minv[i, n + i], minv[n + i, n + i])
    g = np.diag(minv)[:n]
    return _drop_from_blocks(w, g, np.zeros(n), g)


# --------------------------------------------------------------------------
# Generalised cross-validation


def gcv_smoothing(kernel: np.ndarray, norm: _Normalised, kind: str, grid=GCV_GRID):
    """The lambda of ``grid`` (refined locally) that minimises GCV, and the spectral form.

    See :func:`gcv_scores`. Raises ``RegistrationError`` when every lambda
    of the grid makes the system singular.
    """
    spectrum = spectral_form(kernel, norm.columns)
    grid = np.asarray(grid, dtype=float)
    scores = gcv_scores(spectrum, kind, grid)
    if not np.isfinite(scores).any():
        msg = "generalised cross-validation found no regular smoothing value on its grid"
        raise RegistrationError(msg)
    best = int(np.argmin(scores))
    fine = _geomspace(float(grid[max(best - 1, 0)]), float(grid[min(best + 1, len(grid) - 1)]), 9)
    return float(fine[int(np.argmin(gcv_scores(spectrum, kind, fine)))]), spectrum


def _geomspace(start: float, stop: float, num: int) -> np.ndarray:
    """``np.geomspace(start, stop, num)`` for ``0 < start, stop``: the same numbers, a quarter of the cost.

    What geomspace computes for positive ends: ``logspace`` of their
    ``log10``, with the ends put back exactly.
    """
    result = np.logspace(np.log10(start), np.log10(stop), num)
    result[0], result[-1] = start, stop
    return result


def gcv_scores(spectrum, kind: str, lambdas) -> np.ndarray:
    """``GCV(lambda) = 2n |lambda w|^2 / trace(lambda G)^2`` for each lambda.

    ``G`` is the top-left ``2n x 2n`` block of ``M(lambda)^-1``
    (docs/method.md#smoothing-and-gcv), ``w`` the kernel weights; lambda cancels, leaving
    ``2n |w|^2 / trace(G)^2``. From ``spectrum`` (:func:`spectral_form`)
    come, for every lambda, the Gram matrices ``R^T (K + lambda I)^-1 R``
    and ``R^T (K + lambda I)^-2 R`` and ``trace (K + lambda I)^-1``; all
    else is batched 5x5 algebra. Lambdas where ``M(lambda)`` is singular (at
    minus an eigenvalue of ``K``, or with a singular Schur complement) score
    ``inf``.
    """
    lambdas = np.asarray(lambdas, dtype=float)
    shifted = spectrum.eigenvalues[None, :] + lambdas[:, None]  # mu_k + lambda
    regular = np.abs(shifted).min(axis=1) > 1e-8 * spectrum.spread
    out = np.full(len(lambdas), np.inf)
    if not regular.any():
        return out
    # (Selections are skipped when they would keep everything, the usual case: the same numbers.)
    every = bool(regular.all())
    lam = lambdas if every else lambdas[regular]
    inverse = 1.0 / (shifted if every else shifted[regular])  # 1 / (mu_k + lambda)
    g1, g2 = spectrum.grams(lam, inverse=inverse)
    trace_k = inverse.sum(axis=1)
    s, rhs, zz = _schur_stack(g1, kind), _schur_rhs_stack(g1, kind), _schur_stack(g2, kind)
    ok = np.isfinite(s).all(axis=(1, 2))
    ok[ok] = np.linalg.cond(s if ok.all() else s[ok]) < _SCHUR_COND_MAX
    scores = np.full(len(lam), np.inf)
    if ok.any():
        if not ok.all():
            s, rhs, zz, g2, trace_k = s[ok], rhs[ok], zz[ok], g2[ok], trace_k[ok]
        coef = np.linalg.solve(s, rhs)
        alpha = _alpha_stack(coef, kind)
        trace = np.trace(np.linalg.solve(s, zz), axis1=1, axis2=2)
        trace = 2 * trace_k - trace if kind == "similarity" else 2 * (trace_k - trace)
        w2 = (np.matmul(g2, alpha) * alpha).sum(axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            scores[ok] = np.where(trace > 0, 2 * len(spectrum.eigenvalues) * w2 / trace**2, np.inf)
    out[regular] = scores
    return out


def _schur_stack(g: np.ndarray, kind: str) -> np.ndarray:
    """The Schur complement of :func:`_linear_part` for a stack of Gram matrices, (L, 4, 4) or (L, 3, 3)."""
    if kind == "similarity":
        flat = g.reshape(len(g), -1)
        return flat[:, _S_FIRST] * _S_FIRST_SIGN + flat[:, _S_SECOND] * _S_SECOND_SIGN
    return g[:, :3, :3]


def _schur_rhs_stack(g: np.ndarray, kind: str) -> np.ndarray:
    """Its right-hand sides: (L, 4, 1) or (L, 3, 2)."""
    if kind == "similarity":
        flat = g.reshape(len(g), -1)
        return (flat[:, _RHS_FIRST] * _RHS_FIRST_SIGN + flat[:, _RHS_SECOND] * _RHS_SECOND_SIGN)[..., None]
    return g[:, :3, 3:5]


def _alpha_stack(coef: np.ndarray, kind: str) -> np.ndarray:
    """``alpha`` (L, 5, 2) of :func:`_linear_part` from the solved linear unknowns."""
    alpha = np.zeros((len(coef), 5, 2))
    alpha[:, 3, 0] = alpha[:, 4, 1] = 1.0
    if kind == "similarity":
        ax, ay, sn, cs = coef[:, :, 0].T
        alpha[:, 0, 0], alpha[:, 0, 1] = -ax, -ay
        alpha[:, 1, 0], alpha[:, 1, 1] = -cs, -sn
        alpha[:, 2, 0], alpha[:, 2, 1] = sn, -cs
    else:
        alpha[:, :3] = -coef
    return alpha


#: Up to this many landmarks a full eigendecomposition of K is cheap and lets
#: every lambda be scored at once (and gives the leave-one-out diagonal in
#: O(n^2)); above it one tridiagonal reduction (4/3 n^3 flops, a third of
#: eigh's) and an O(n) solve per lambda win. Measured on one BLAS thread,
#: reduction + 41 scores: 1.2 against 1.5 ms at n = 100, 3.5 against 3.1 ms
#: at 200, 10.3 against 5.9 ms at 300.
EIGH_UP_TO = 150


def spectral_form(kernel: np.ndarray, columns: np.ndarray):
    """What GCV needs of ``K`` for every lambda: eigenvalues and the Gram matrices."""
    if len(kernel) <= EIGH_UP_TO:
        return _Eigen(kernel, columns)
    return _Tridiagonal(kernel, columns)


class _Eigen:
    """``K = V diag(mu) V^T``: ``(K + lambda I)^-1 R = V diag(1 / (mu + lambda)) V^T R``."""

    def __init__(self, kernel: np.ndarray, columns: np.ndarray):
        self.eigenvalues, self.vectors = np.linalg.eigh(kernel)
        self.spread = max(float(np.abs(self.eigenvalues).max()), 1e-300)
        self.projected = self.vectors.T @ columns  # (n, 5)
        self.outer = self.projected[:, :, None] * self.projected[:, None, :]  # (n, 5, 5)
        self.outer_flat = self.outer.reshape(len(self.outer), -1)

    def solve(self, lam: float) -> np.ndarray:
        """``(K + lambda I)^-1 R``."""
        return self.vectors @ (self.projected / (self.eigenvalues + lam)[:, None])

    def inverse_diagonal(self, lam: float) -> np.ndarray:
        """``diag((K + lambda I)^-1)``."""
        return np.square(self.vectors) @ (1.0 / (self.eigenvalues + lam))

    def grams(self, lambdas: np.ndarray, *, inverse=None):
        """``R^T (K + lambda I)^-k R`` for k = 1, 2 and every lambda: two products with ``P_n P_n^T``.

        ``inverse``: ``1 / (mu_k + lambda)``, (L, n), when the caller has it already.
        """
        inv = 1.0 / (self.eigenvalues[None, :] + lambdas[:, None]) if inverse is None else inverse
        shape = (len(lambdas), *self.outer.shape[1:])
        return (inv @ self.outer_flat).reshape(shape), (np.square(inv) @ self.outer_flat).reshape(shape)


def _tridiagonal_eigenvalues(d: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Eigenvalues of the symmetric tridiagonal ``(d, e)``, ascending: LAPACK ``sterf`` called directly.

    What ``eigvalsh_tridiagonal(d, e, lapack_driver="sterf")`` runs, without
    its input checks (a quarter of the time at n = 512; ``d`` and ``e``
    come from ``sytrd`` of a finite matrix).
    """
    values, info = lapack.dsterf(d, e)
    if info != 0:  # pragma: no cover - sterf failing to converge
        return eigvalsh_tridiagonal(d, e, lapack_driver="sterf")
    return values


class _Tridiagonal:
    """``K = Q T Q^T`` by LAPACK ``sytrd``, with Q kept as Householder reflectors."""

    def __init__(self, kernel: np.ndarray, columns: np.ndarray):
        n = len(kernel)
        lwork = int(lapack.dsytrd_lwork(n, lower=1)[0])
        c, d, e, tau, info = lapack.dsytrd(kernel, lower=1, lwork=max(lwork, 1))
        if info != 0:  # pragma: no cover
            msg = f"LAPACK dsytrd failed with info={info}"
            raise RuntimeError(msg)
        self.reflectors, self.tau = c, tau
        self.diagonal, self.off = d, e
        self.eigenvalues = _tridiagonal_eigenvalues(d, e) if n > 1 else d.copy()
        self.spread = max(float(np.abs(self.eigenvalues).max()), 1e-300)
        self.projected = np.asfortranarray(self.apply_qt(columns))  # Q^T R, as gtsv reads it

    def grams(self, lambdas: np.ndarray, *, inverse=None):
        """As :meth:`_Eigen.grams`, one tridiagonal solve per lambda (``inverse`` is not needed)."""
        g1, g2 = [], []
        for lam in lambdas:
            y = self.solve_shifted(lam, self.projected)  # Q^T (K + lambda I)^-1 R
            g1.append(self.projected.T @ y)
            g2.append(y.T @ y)
        return np.array(g1), np.array(g2)

    def solve(self, lam: float) -> np.ndarray:
        """``(K + lambda I)^-1 R = Q (T + lambda I)^-1 Q^T R``."""
        return self.apply_qt(self.solve_shifted(lam, self.projected), transpose=False)

    def apply_qt(self, r: np.ndarray, *, transpose: bool = True) -> np.ndarray:
        """``Q^T R`` (or ``Q R``): Q's reflectors act on rows 1..n-1, stored as a QR factor (``ormqr``)."""
        out = np.array(r, dtype=float, copy=True)
        n = len(out)
        if n < 2:
            return out
        a = self.reflectors[1:, : n - 1]
        trans = "T" if transpose else "N"
        lwork = int(lapack.dormqr("L", trans, a, self.tau, out[1:], -1)[1][0])
        out[1:], _, info = lapack.dormqr("L", trans, a, self.tau, out[1:], max(lwork, 1))
        if info != 0:  # pragma: no cover
            msg = f"LAPACK dormqr failed with info={info}"
            raise RuntimeError(msg)
        return out

    def solve_shifted(self, lam: float, rhs: np.ndarray) -> np.ndarray:
        """``(T + lambda I)^-1 rhs`` by LAPACK ``gtsv`` (one call: ``solve_banded``'s checks cost 10x it)."""
        if len(self.diagonal) == 1:
            return rhs / (self.diagonal + lam)
        _, _, _, out, info = lapack.dgtsv(self.off, self.diagonal + lam, self.off, rhs)
        if info != 0:  # an exactly singular T + lambda I; gcv_scores skips such lambdas
            msg = f"LAPACK dgtsv found T + lambda I singular (info={info})"
            raise RegistrationError(msg)
        return out
