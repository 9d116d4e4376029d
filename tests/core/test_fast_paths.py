"""The lean paths of the small fits give what the plain ones give (issue 15).

Each shortcut taken for speed is checked against the code it replaces:
the batched landmark checks against the one-at-a-time ones (verdicts,
messages and the units), the direct LAPACK calls against numpy's and
scipy's wrappers, fit_tps's overwritten kernel against a kept one,
including the dense fallback that has to build K again, and fit_tps's
compiled steps (numba) against its plain path: the same verdicts and
messages, the same spline to ~1e-12, LAPACK's condition estimate.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigvalsh_tridiagonal, lapack

from sectiontps import _compiled_fit, fit_tps, kernel, register, registration, rigid, tps
from sectiontps import landmarks as lm
from sectiontps.errors import RegistrationError
from sectiontps.validation import power_of_two_scale


def _pairs(n, seed, scale=1.0, shift=0.0):
    rng = np.random.default_rng(seed)
    fixed = rng.random((n, 2)) * scale + shift
    angle = rng.uniform(-np.pi, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moving = fixed @ rot.T * 1.05 + rng.normal(size=2) * scale + 0.01 * scale * rng.normal(size=(n, 2))
    return fixed, moving


def _outcome(call):
    try:
        return "ok", call()
    except (ValueError, RegistrationError) as exc:
        return type(exc).__name__, str(exc)


def _bad_sets():
    fixed, moving = _pairs(12, 1)
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.2]])
    duplicate = fixed.copy()
    duplicate[7] = duplicate[2]
    near = fixed.copy()
    near[5, 0] = near[3, 0]  # the same x, not the same point: the tree decides
    nan = fixed.copy()
    nan[4, 1] = np.nan
    line = np.column_stack([np.arange(6.0), 2 * np.arange(6.0)])
    yield "fine", fixed, moving
    yield "tiny units", fixed * 1e-300, moving * 1e-300
    yield "huge units", fixed * 1e300, moving * 1e300
    yield "stage offset", fixed + 1e6, moving - 3e5
    yield "duplicate fixed", duplicate, moving
    yield "duplicate moving", fixed, duplicate
    yield "same x", near, moving
    yield "NaN", nan, moving
    yield "collinear fixed", line, line[:, ::-1] + 1
    yield "collinear moving", square, np.column_stack([np.arange(5.0), np.arange(5.0)])
    yield "mirror", square, square * [-1, 1]
    yield "coincident", np.ones((5, 2)), square
    yield "overflowing extent", np.array([[-1e308, 0], [1e308, 1], [0, -1e308]]), square[:3]
    yield "three", square[:3], square[:3] @ [[0, -1], [1, 0]]


@pytest.mark.parametrize(("name", "fixed", "moving"), list(_bad_sets()), ids=[c[0] for c in _bad_sets()])
def test_batched_checks_agree_with_the_slow_ones(name, fixed, moving):
    fast = _outcome(lambda: lm.checked_pairs(fixed, moving))
    slow = _outcome(lambda: lm._checked_slowly(fixed, moving, 3))
    assert fast[0] == slow[0], name
    if fast[0] != "ok":
        assert fast[1] == slow[1]
        return
    f, m, scale_f, scale_m = fast[1]
    assert f is fixed
    assert m is moving
    assert (scale_f, scale_m) == (power_of_two_scale(fixed), power_of_two_scale(moving))
    assert (scale_f, scale_m) == slow[1][2:]


def _plain_fit_tps(monkeypatch, *args, **kwargs):
    """fit_tps without its compiled steps (what it computes without numba)."""
    with monkeypatch.context() as patch:
        patch.setattr(_compiled_fit, "steps", lambda: None)
        return fit_tps(*args, **kwargs)


@pytest.mark.parametrize("n", [40, 250])
def test_fit_tps_with_its_kernel_overwritten_equals_a_kept_one(n, monkeypatch):
    # From LU_BELOW on both are L D L^T: the same bits. Below, the overwritten
    # K is factorised by LU (no drops are asked of it), the kept one by L D L^T.
    fixed, moving = _pairs(n, 3)
    for kind in tps.LINEAR_PARTS:
        for lam in (0.0, 0.01):
            spline = _plain_fit_tps(monkeypatch, fixed, moving, linear=kind, smoothing=lam)
            kept = tps._fit(tps.normalise(fixed, moving), fixed, kind, lam)
            if n >= tps.LU_BELOW:
                np.testing.assert_array_equal(spline.weights, kept.spline.weights)
                np.testing.assert_array_equal(spline.linear, kept.spline.linear)
                assert spline.bending_energy == kept.spline.bending_energy
            else:  # two factorisations: rounding of order cond(K) eps (7e-12 with Debian's LAPACK)
                _same_spline(spline, kept.spline, rtol=1e-10)


def _same_spline(a, b, rtol=1e-12):
    # Weights and the linear part share their units (moving over fixed); an
    # exactly affine fit has weights of rounding size only.
    scale = max(np.abs(b.weights).max(), np.abs(b.linear).max())
    np.testing.assert_allclose(a.weights, b.weights, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(a.linear, b.linear, rtol=rtol, atol=rtol * np.abs(b.linear).max())
    # The offset is what is left of L origin after the moving centroid: its scale is theirs.
    shifts = max(np.abs(b.offset).max(), np.abs(b.linear).max() * np.abs(b.origin).max())
    np.testing.assert_allclose(a.offset, b.offset, rtol=rtol, atol=rtol * shifts)
    np.testing.assert_allclose(a.origin, b.origin, rtol=rtol, atol=rtol * np.abs(b.origin).max())
    assert a.radius == pytest.approx(b.radius, rel=rtol)
    assert a.bending_energy == pytest.approx(b.bending_energy, rel=1e-10, abs=1e-12 * scale**2)
    assert (a.smoothing, a.linear_kind) == (b.smoothing, b.linear_kind)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    points = np.random.default_rng(0).random((200, 2)) * np.ptp(b.landmarks, axis=0) + b.landmarks.min(axis=0)
    np.testing.assert_allclose(a(points), b(points), rtol=0, atol=rtol * np.abs(b(points)).max())


def _rounding_level(fixed, moving, kind, lam):
    """How much the plain fit's linear part moves when only its 5 x 5 Gram matrix is summed in another order.

    Interpolating noisy random landmarks makes K ill-conditioned, and then
    ~1e-11 of the linear part is rounding (n = 1000 here): what any other
    order of the same sums gives, the compiled steps' included.
    """
    fixed, moving = fixed / power_of_two_scale(fixed), moving / power_of_two_scale(moving)  # as fit_tps does
    norm = tps.normalise(fixed, moving)
    fit = tps._fit(norm, fixed, kind, lam)
    other = tps._linear_part(np.einsum("ia,ib->ab", norm.columns, fit.columns_solved), kind)
    return np.abs(other.linear - fit.solution.linear).max() / np.abs(fit.solution.linear).max()


@pytest.mark.skipif(kernel.backend() != "numba", reason="the compiled steps need numba")
@pytest.mark.parametrize("n", [3, 5, 31, 100, 300, tps.COMPILED_UP_TO])
def test_compiled_fit_equals_the_plain_one(n, monkeypatch):
    for seed, scale, shift in ((1, 1.0, 0.0), (2, 3e4, 1e6), (3, 1e-200, 0.0), (4, 1e200, -1e201)):
        fixed, moving = _pairs(n, seed, scale, shift)
        for kind in tps.LINEAR_PARTS:
            for lam in (0.0, 0.01, 2):
                assert tps._fit_compiled(fixed, moving, kind, lam, "auto") is not None
                compiled = fit_tps(fixed, moving, linear=kind, smoothing=lam)
                plain = _plain_fit_tps(monkeypatch, fixed, moving, linear=kind, smoothing=lam)
                rtol = max(1e-12, 20 * _rounding_level(fixed, moving, kind, lam))
                assert rtol < 1e-8
                _same_spline(compiled, plain, rtol=rtol)


@pytest.mark.skipif(kernel.backend() != "numba", reason="the compiled steps need numba")
@pytest.mark.parametrize(("name", "fixed", "moving"), list(_bad_sets()), ids=[c[0] for c in _bad_sets()])
def test_compiled_fit_refuses_what_the_plain_one_refuses(name, fixed, moving, monkeypatch):
    compiled = _outcome(lambda: fit_tps(fixed, moving))
    plain = _outcome(lambda: _plain_fit_tps(monkeypatch, fixed, moving))
    assert compiled[0] == plain[0], name
    if compiled[0] != "ok":
        assert compiled[1] == plain[1]
    else:
        _same_spline(compiled[1], plain[1], rtol=1e-10)


@pytest.mark.skipif(kernel.backend() != "numba", reason="the compiled steps need numba")
def test_compiled_fit_checks_the_options_as_the_plain_one(monkeypatch):
    fixed, moving = _pairs(20, 5)
    for options in (
        {"linear": "rigid"}, {"linear": 3}, {"smoothing": -1.0}, {"smoothing": float("nan")},
        {"smoothing": float("inf")}, {"smoothing": "gcv"}, {"smoothing": True}, {"smoothing": 10**400},
        {"centres": "some"}, {"centres": 2}, {"centres": 1.5}, {"linear": "rigid", "smoothing": -1.0},
    ):
        compiled = _outcome(lambda options=options: fit_tps(fixed, moving, **options))
        plain = _outcome(lambda options=options: _plain_fit_tps(monkeypatch, fixed, moving, **options))
        assert compiled == plain, options
    # Taken elsewhere by the plain path: GCV, low-rank centres, other array types.
    for options in ({"smoothing": "auto"}, {"centres": 16}):
        assert tps._fit_compiled(fixed, moving, options.get("linear", "similarity"),
                                 options.get("smoothing", 0.0), options.get("centres", "auto")) is None
        _same_spline(fit_tps(fixed, moving, **options), _plain_fit_tps(monkeypatch, fixed, moving, **options))
    assert tps._fit_compiled(fixed.tolist(), moving, "similarity", 0.0, "auto") is None
    assert tps._fit_compiled(fixed.astype(np.float32), moving, "similarity", 0.0, "auto") is None


@pytest.mark.skipif(kernel.backend() != "numba", reason="the compiled steps need numba")
@pytest.mark.parametrize(
    ("n", "rcond"),
    # The compiled LU's estimate: singular, below the threshold, too close to it;
    # sycon's (from LU_BELOW on): singular, below the threshold.
    [(25, 0.0), (25, 1e-13), (25, 1e-12), (250, 0.0), (250, 1e-13)],
)
def test_compiled_fit_leaves_an_ill_conditioned_kernel_to_the_plain_path(n, rcond, monkeypatch):
    fixed, moving = _pairs(n, 4)
    plain = _plain_fit_tps(monkeypatch, fixed, moving)
    kernels, prepare, finish, _ = _compiled_fit.steps()
    monkeypatch.setattr(_compiled_fit, "steps", lambda: (kernels, prepare, finish, lambda lu, anorm: rcond))
    monkeypatch.setattr(tps.lapack, "dsycon", lambda *args, **kwargs: (rcond, 0))
    calls = []
    original = tps._Factor.__init__

    def spy(self, *args, **kwargs):
        calls.append(kwargs.get("kernel_bound"))
        original(self, *args, **kwargs)

    monkeypatch.setattr(tps._Factor, "__init__", spy)
    assert tps._fit_compiled(fixed, moving, "similarity", 0.0, "auto") is None
    calls.clear()
    again = fit_tps(fixed, moving)  # the plain path's _Factor decides (without the bound)
    assert calls[-1] is None
    if n > 200:  # sycon (patched) says singular there too: the dense fallback
        _same_spline(again, plain, rtol=1e-9)
    else:
        _same_spline(again, plain, rtol=0)


@pytest.mark.skipif(kernel.backend() != "numba", reason="the compiled steps need numba")
def test_compiled_condition_estimate_equals_lapacks():
    _, _, _, lu_rcond = _compiled_fit.steps()
    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 10, 31, 100, 399):
        for spread in (0, 8, 16):
            u, _ = np.linalg.qr(rng.normal(size=(n, n)))
            v, _ = np.linalg.qr(rng.normal(size=(n, n)))
            a = (u * np.logspace(0, -spread, n)) @ v.T
            lu, _, info = lapack.dgetrf(a)
            assert info == 0
            anorm = np.abs(a).sum(axis=0).max()
            assert lu_rcond(lu, anorm) == pytest.approx(lapack.dgecon(lu, anorm)[0], rel=1e-6)


def test_dense_fallback_builds_the_overwritten_kernel_again(monkeypatch):
    fixed, moving = _pairs(25, 4)
    reference = fit_tps(fixed, moving)
    # The plain path's fallback (the compiled one hands a singular K to it: see
    # test_compiled_fit_leaves_an_ill_conditioned_kernel_to_the_plain_path).
    monkeypatch.setattr(_compiled_fit, "steps", lambda: None)
    # Every factorisation of K now counts as singular: the saddle system is solved densely.
    original_init = tps._Factor.__init__

    def singular(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        self.ok = False

    monkeypatch.setattr(tps._Factor, "__init__", singular)
    calls = []
    original = tps.solve_dense

    def spy(kernel, norm, kind, smoothing):
        calls.append(kernel.copy())
        return original(kernel, norm, kind, smoothing)

    monkeypatch.setattr(tps, "solve_dense", spy)
    dense = fit_tps(fixed, moving)
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0], tps._kernel_of(tps.normalise(fixed, moving)))
    np.testing.assert_allclose(dense(fixed), moving, atol=1e-9)
    np.testing.assert_allclose(dense.weights, reference.weights, rtol=1e-7, atol=1e-9)


def test_solve_small_equals_numpy():
    rng = np.random.default_rng(5)
    for size, width in ((4, None), (3, 2)):
        for _ in range(50):
            a = rng.normal(size=(size, size))
            s = a @ a.T
            rhs = rng.normal(size=size if width is None else (size, width))
            np.testing.assert_allclose(tps._solve_small(s, rhs), np.linalg.solve(s, rhs), rtol=1e-12)
    singular = np.diag([1.0, 1.0, 1e-14])
    assert tps._solve_small(singular, np.ones((3, 2))) is None
    assert tps._solve_small(np.full((3, 3), np.nan), np.ones((3, 2))) is None


def test_geomspace_and_sterf_equal_numpy_and_scipy():
    for a, b in zip(tps.GCV_GRID[:-1], tps.GCV_GRID[1:], strict=True):
        np.testing.assert_array_equal(tps._geomspace(float(a), float(b), 9), np.geomspace(a, b, 9))
    rng = np.random.default_rng(6)
    for n in (2, 3, 50, 301):
        d, e = rng.normal(size=n), rng.normal(size=n - 1)
        np.testing.assert_array_equal(
            tps._tridiagonal_eigenvalues(d, e), eigvalsh_tridiagonal(d, e, lapack_driver="sterf")
        )


def test_median_equals_numpy():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 10, 31, 100):
        values = rng.random(n)
        before = values.copy()
        assert rigid._median(values) == float(np.median(values))
        np.testing.assert_array_equal(values, before)  # the input is left as it was


def test_register_choices_unchanged_by_the_shared_blas_group():
    # One group for the whole GCV registration, or none (paper): same answers
    # as the calls made one by one inside a group of their own.
    fixed, moving = _pairs(60, 8)
    moving[9] += 0.5
    for method in ("default", "paper"):
        reg = register(fixed, moving, method=method)
        with tps._BLAS.single():
            again = register(fixed, moving, method=method)
        assert reg.suspects == again.suspects
        assert reg.options == again.options
        np.testing.assert_array_equal(reg.influence, again.influence)
        assert reg.rotation_deg == again.rotation_deg


def _suspects_as_before(drops):
    """registration._suspects as it was before its all-finite shortcut (np.median for _median)."""
    finite = np.isfinite(drops)
    if finite.sum() < 4:
        return np.array([], dtype=int)
    scale = float(np.median(np.abs(drops[finite])))
    if scale <= 1e-12:
        return np.array([], dtype=int)
    logs = np.log(np.maximum(np.where(finite, drops, scale), 1e-12 * scale))
    med = float(np.median(logs[finite]))
    mad = 1.4826 * float(np.median(np.abs(logs[finite] - med)))
    z = np.where(finite, (logs - med) / max(mad, 1e-12), np.inf)
    return np.flatnonzero(z > registration.SUSPECT_Z)


def test_suspects_equal_the_plain_computation():
    rng = np.random.default_rng(9)
    for n in (3, 4, 5, 8, 31, 100):
        for infinite in (0, 1, 3):
            drops = rng.lognormal(size=n)
            drops[rng.integers(n)] *= 1e4  # an outlier
            drops[rng.choice(n, size=min(infinite, n), replace=False)] = np.inf
            np.testing.assert_array_equal(registration._suspects(drops), _suspects_as_before(drops))
    np.testing.assert_array_equal(registration._suspects(np.zeros(10)), [])
