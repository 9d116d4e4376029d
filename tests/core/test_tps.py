"""The spline fit: against the dense reference, invariants, energy, leave-one-out."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sectiontps import fit_tps, register
from sectiontps.kernel import kernel_matrix
from sectiontps.tps import _fit, leave_one_out_drop, normalise, solve_dense

from .shapes import bump, pepper, rotate


def spread_points(min_n=3, max_n=25):
    """Well-spread landmark sets: random in a box of random size, aspect and origin."""

    @st.composite
    def build(draw):
        n = draw(st.integers(min_n, max_n))
        seed = draw(st.integers(0, 2**32 - 1))
        size = draw(st.floats(1e-2, 1e4))
        aspect = draw(st.floats(0.2, 1.0))
        # Offsets up to 100 sizes: larger stage offsets cost input precision
        # and have their own test (test_units_and_stage_origin...).
        origin = np.array(draw(st.tuples(st.floats(-100, 100), st.floats(-100, 100)))) * size
        p = np.random.default_rng(seed).uniform(-1, 1, (n, 2)) * [size, size * aspect] + origin
        sv = np.linalg.svd(p - p.mean(0), compute_uv=False)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 1e300
        assume(sv[1] / sv[0] > 0.05 and d.min() > 1e-3 * size)
        return p

    return build()


# Scale, angle (degrees) and a translation in units of the moved set's size: the
# stage offsets the code promises to take (test_units_and_stage_origin... has the
# larger ones), not an absolute 1e4 that dwarfs a 0.01-wide set.
similarities = st.tuples(
    st.floats(0.2, 5.0), st.floats(-179.0, 179.0), st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)
)
# The first-order bound below is met with a margin of 1.2x or more on 9000
# random sets (sizes 1e-2 to 1e4, 3 to 25 landmarks); 10x leaves room for the
# solver's own rounding.
ROUNDING_MARGIN = 10.0


def similarity_sensitivity(p) -> float:
    """2-norm of the map from the normalised moving landmarks to ``(s, c)`` of the fit.

    The constrained spline's linear part is ``theta = G d`` with ``G`` the
    linear rows of ``M^-1`` (docs/method.md#the-constrained-spline), ``d`` the
    moving landmarks in normalised coordinates; this is ``|G|_2`` restricted to
    ``(s, c)``, computed densely and independently of the code under test.
    """
    centred = p - p.mean(axis=0)
    x = centred / np.sqrt((centred**2).sum(axis=1).mean())
    n = len(x)
    k = kernel_matrix(x)
    one, zero = np.ones(n), np.zeros(n)
    a = np.column_stack([one, zero, -x[:, 1], x[:, 0]])
    b = np.column_stack([zero, one, x[:, 0], x[:, 1]])
    c = np.vstack([a, b])
    m = np.block([[np.kron(np.eye(2), k), c], [c.T, np.zeros((4, 4))]])
    return float(np.linalg.norm(np.linalg.inv(m)[2 * n + 2 :, : 2 * n], 2))


def rounding_in_normalised_units(p, q) -> float:
    """Norm of the input's own rounding, as the solver sees it (normalised, all 2n values).

    ``q`` is rounded at ``eps |q|`` when it is formed and both sets at
    ``eps |x|`` when they are centred; in units of each set's RMS radius.
    """
    def rms_radius(a):
        return np.sqrt(((a - a.mean(axis=0)) ** 2).sum(axis=1).mean())

    eps = np.finfo(float).eps
    relative = np.abs(q).max() / rms_radius(q) + np.abs(p).max() / rms_radius(p)
    return eps * relative * np.sqrt(2 * len(p))


@settings(max_examples=60)
@given(spread_points(), similarities)
def test_exact_similarity_is_recovered_with_no_bending(p, sim):
    """An exact similarity image comes back as that similarity, to what the input's rounding allows.

    The rotation and the relative scale may be off by the input's rounding
    times the conditioning of the linear part (:func:`similarity_sensitivity`),
    divided by the scale, and no more.
    """
    scale, angle, tx, ty = sim
    size = np.ptp(p, axis=0).max()
    q = rotate(scale * p, angle, (tx * scale * size, ty * scale * size))
    reg = register(p, q, method="paper")
    held = ROUNDING_MARGIN * similarity_sensitivity(p) * rounding_in_normalised_units(p, q) / scale
    turn = (reg.rotation_deg - angle + 180) % 360 - 180
    assert abs(turn) <= np.degrees(held)
    assert reg.scale == pytest.approx(scale, rel=held)
    expected = rotate(scale * reg.center[None], angle, (tx * scale * size, ty * scale * size))[0] - reg.center
    np.testing.assert_allclose(reg.translation, expected, rtol=1e-9, atol=1e-9 * (1 + np.abs(q).max()))
    assert abs(reg.bending_energy) < 1e-12


@settings(max_examples=40, deadline=None)
@given(spread_points(4), st.integers(0, 2**32 - 1))
def test_interpolates_the_landmarks(p, seed):
    rng = np.random.default_rng(seed)
    q = p + rng.normal(0, 0.02 * np.ptp(p, axis=0).min(), p.shape)
    for linear in ("similarity", "affine"):
        tps = fit_tps(p, q, linear=linear)
        np.testing.assert_allclose(tps(p), q, atol=1e-7 * np.abs(q).max())


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1e-3, 1e3]), st.booleans())
def test_units_and_stage_origin_do_not_change_the_rotation(seed, factor, shift):
    """docs/method.md#normalisation: solved in pixels or micrometres, the rotation must be the same."""
    rng = np.random.default_rng(seed)
    p = pepper(31) + rng.normal(0, 3, (31, 2))
    q = rotate(bump(p, 40, 10) * 1.05, 25, (30, -12))
    base = register(p, q, method="paper")
    off = 1e6 if shift else 0.0
    other = register(p * factor + off, q * factor + off, method="paper")
    # Shifted stage coordinates keep only eps * off / size of the shape's
    # precision (2e-9 at 1e6 for a 0.1-wide section): allow a small multiple.
    tol = max(1e-9, 1e3 * np.finfo(float).eps * off / (100 * factor))
    assert other.rotation_deg == pytest.approx(base.rotation_deg, abs=100 * tol)
    assert other.scale == pytest.approx(base.scale, rel=tol)
    np.testing.assert_allclose(
        other.translation, base.translation * factor, rtol=1e-6, atol=max(1e-6, tol) * factor * 100
    )


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-180, 180))
def test_rotating_the_fixed_frame_rotates_the_answer(seed, turn):
    rng = np.random.default_rng(seed)
    p = pepper(25) + rng.normal(0, 2, (25, 2))
    q = rotate(bump(p, 100, 8), 30, (5, 7))
    a = register(p, q, method="paper")
    b = register(rotate(p, turn), q, method="paper")
    diff = (b.rotation_deg - (a.rotation_deg - turn) + 180) % 360 - 180
    assert abs(diff) < 1e-7
    assert b.bending_energy == pytest.approx(a.bending_energy, rel=1e-7, abs=1e-12)
    x = rng.normal(0, 80, (10, 2))
    np.testing.assert_allclose(b.warp(rotate(x, turn)), a.warp(x), atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["paper", "default"]))
def test_landmark_order_does_not_matter(seed, method):
    rng = np.random.default_rng(seed)
    p = pepper(20) + rng.normal(0, 2, (20, 2))
    q = rotate(bump(p, 10, 9) + rng.normal(0, 1, p.shape), -40, (100, 3))
    perm = rng.permutation(20)
    a = register(p, q, method=method)
    b = register(p[perm], q[perm], method=method)
    assert b.rotation_deg == pytest.approx(a.rotation_deg, abs=1e-8)
    np.testing.assert_allclose(b.translation, a.translation, atol=1e-8)
    np.testing.assert_allclose(b.influence, a.influence[perm], rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("linear", ["similarity", "affine"])
@pytest.mark.parametrize("smoothing", [0.0, 0.3])
def test_schur_solution_equals_dense_reference(linear, smoothing):
    rng = np.random.default_rng(3)
    p = pepper(40) + rng.normal(0, 2, (40, 2))
    q = rotate(bump(p, 60, 15) * 0.9, 70, (200, 50))
    tps = fit_tps(p, q, linear=linear, smoothing=smoothing)
    norm = normalise(p, q)
    weights, lin, _off = solve_dense(kernel_matrix(norm.fixed), norm, linear, smoothing)
    np.testing.assert_allclose(tps.weights, weights, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tps.linear, lin, rtol=1e-10, atol=1e-12)


def _second_derivatives(xi, centres, weights):
    """f_xx, f_xy, f_yy of sum_i w_i U(|xi - c_i|) with U = r^2 log r."""
    d = xi[:, None, :] - centres[None]
    r2 = (d**2).sum(-1)
    log_r = 0.5 * np.log(r2)
    dx2, dxy, dy2 = d[..., 0] ** 2 / r2, d[..., 0] * d[..., 1] / r2, d[..., 1] ** 2 / r2
    uxx, uxy, uyy = 2 * log_r + 1 + 2 * dx2, 2 * dxy, 2 * log_r + 1 + 2 * dy2
    return (
        (uxx[..., None] * weights).sum(1),
        (uxy[..., None] * weights).sum(1),
        (uyy[..., None] * weights).sum(1),
    )


@pytest.mark.slow
def test_bending_energy_equals_the_integral_of_squared_second_derivatives():
    rng = np.random.default_rng(7)
    p = rng.uniform(-50, 50, (8, 2))
    q = p + rng.normal(0, 6, p.shape)
    tps = fit_tps(p, q, linear="affine")
    centres = (p - tps.origin) / tps.radius  # the energy is the same in normalised units
    # Inside the disc r < 3 a cell-centred grid (the log singularities are
    # integrable); outside it polar coordinates on a geometric radius grid.
    total, h, r0 = 0.0, 0.004, 3.0
    g = np.arange(-r0 + h / 2, r0, h)
    for row in np.array_split(g, 40):
        xx, yy = np.meshgrid(g, row)
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        pts = pts[(pts**2).sum(1) < r0**2]
        fxx, fxy, fyy = _second_derivatives(pts, centres, tps.weights)
        total += (fxx**2 + 2 * fxy**2 + fyy**2).sum() * h * h
    radii = np.geomspace(r0, 1e4, 800)
    rm, dr = 0.5 * (radii[1:] + radii[:-1]), np.diff(radii)
    ang = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    rr, aa = np.meshgrid(rm, ang)
    pts = np.column_stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel()])
    fxx, fxy, fyy = _second_derivatives(pts, centres, tps.weights)
    dens = (fxx**2 + 2 * fxy**2 + fyy**2).sum(axis=1).reshape(rr.shape)
    total += (dens * rr * dr[None, :]).sum() * (2 * np.pi / len(ang))
    assert tps.bending_energy == pytest.approx(total, rel=5e-3)


@pytest.mark.parametrize("linear", ["similarity", "affine"])
def test_leave_one_out_drops_equal_refitting_without_each_landmark(linear):
    rng = np.random.default_rng(11)
    p = pepper(24) + rng.normal(0, 2, (24, 2))
    q = rotate(bump(p, 200, 12), 15, (3, 4))
    norm = normalise(p, q)
    fit = _fit(norm, p, linear, 0.0)
    drops = leave_one_out_drop(fit)
    full = fit.spline.bending_energy
    for i in range(len(p)):
        keep = np.arange(len(p)) != i
        # The same normalisation: the similarity-constrained energy depends on
        # the unit of length (docs/method.md#normalisation), the drop formula keeps it.
        sub = replace(norm, columns=norm.columns[keep])
        refit = _fit(sub, p[keep], linear, 0.0).spline
        assert drops[i] == pytest.approx(full - refit.bending_energy, rel=1e-8, abs=1e-10 * abs(full))


def test_one_displaced_landmark_among_40_is_flagged_and_robust_mode_recovers():
    rng = np.random.default_rng(5)
    p = pepper(40) + rng.normal(0, 1, (40, 2))
    q = rotate(bump(p, 30, 6) * 1.04, 50, (120, -40))
    q_bad = q.copy()
    q_bad[17] += [25.0, -18.0]
    plain = register(p, q_bad)
    assert plain.suspects == (17,)
    assert any("17" in w for w in plain.warnings)
    assert register(p, q).suspects == ()
    for method in ("paper", "default"):
        assert np.argmax(register(p, q_bad, method=method).influence) == 17
        robust = register(p, q_bad, method=method, drop_suspects=True)
        assert robust.dropped == (17,)
        assert robust.suspects == ()
        keep = np.arange(40) != 17
        ref = register(p[keep], q_bad[keep], method=method, center=robust.center)
        assert robust.rotation_deg == pytest.approx(ref.rotation_deg, abs=1e-9)
        np.testing.assert_allclose(robust.translation, ref.translation, atol=1e-9)


def test_gcv_chooses_little_smoothing_without_noise_and_much_with_it():
    rng = np.random.default_rng(2)
    p = pepper(60)
    q = rotate(bump(p, 80, 10), 20, (10, 10))
    clean = fit_tps(p, q, smoothing="auto")
    noisy = fit_tps(p, q + rng.normal(0, 3, q.shape), smoothing="auto")
    assert clean.smoothing < 1e-2
    assert noisy.smoothing > 100 * clean.smoothing


def test_evaluation_of_many_points_matches_a_direct_sum():
    rng = np.random.default_rng(4)
    p = pepper(50)
    q = rotate(bump(p, 0, 10), 10, (1, 2))
    tps = fit_tps(p, q, smoothing=0.01)
    x = rng.uniform(-150, 150, (3000, 2))
    c = (p - tps.origin) / tps.radius
    xn = (x - tps.origin) / tps.radius
    r2 = ((xn[:, None] - c[None]) ** 2).sum(-1)
    u = np.where(r2 > 0, 0.5 * r2 * np.log(np.where(r2 > 0, r2, 1)), 0)
    direct = x @ tps.linear.T + tps.offset + tps.radius * (u @ tps.weights)
    np.testing.assert_allclose(tps(x), direct, rtol=1e-11, atol=1e-9)
    xyz = np.column_stack([x, np.full(len(x), 7.5)])
    np.testing.assert_allclose(tps(xyz)[:, 2], 7.5)


@pytest.mark.parametrize("backend", ["_Eigen", "_Tridiagonal"])
@pytest.mark.parametrize("linear", ["similarity", "affine"])
def test_gcv_scores_equal_the_dense_formula(linear, backend):
    """GCV from one spectral form equals 2n |lambda w|^2 / trace(lambda G)^2 from M^-1."""
    import sectiontps.tps as tps_module
    from sectiontps.tps import gcv_scores, saddle_matrix

    rng = np.random.default_rng(8)
    p = pepper(30) + rng.normal(0, 2, (30, 2))
    q = rotate(bump(p, 120, 10), 35, (40, 9)) + rng.normal(0, 1.5, p.shape)
    norm = normalise(p, q)
    kernel = kernel_matrix(norm.fixed)
    spectrum = getattr(tps_module, backend)(kernel, norm.columns)
    lambdas = np.array([1e-4, 1e-2, 0.3, 5.0, 80.0])
    fast = gcv_scores(spectrum, linear, lambdas)
    n = len(p)
    for lam, score in zip(lambdas, fast, strict=True):
        m, rhs = saddle_matrix(kernel, norm, linear, lam)
        minv = np.linalg.inv(m)
        if linear == "similarity":
            g = minv[: 2 * n, : 2 * n]
            w = (minv @ rhs)[: 2 * n]
            trace = np.trace(g)
        else:
            g = minv[:n, :n]
            w = (minv @ rhs)[:n]
            trace = 2 * np.trace(g)
        dense = 2 * n * np.sum((lam * w) ** 2) / (lam * trace) ** 2
        assert score == pytest.approx(dense, rel=1e-8)


def test_the_lu_path_for_large_systems_gives_the_same_fit_and_drops(monkeypatch):
    """Above SINGLE_THREAD_BELOW landmarks K is factorised by LU; same answers as LDL^T.

    (Below LU_BELOW too when the factors overwrite K: fit_tps, which needs no drops.)
    """
    import sectiontps.tps as tps_module

    rng = np.random.default_rng(12)
    p = pepper(60) + rng.normal(0, 2, (60, 2))
    q = rotate(bump(p, 10, 12), 25, (4, 4)) + rng.normal(0, 1, p.shape)
    norm = normalise(p, q)
    assert not _fit(norm, p, "similarity", 0.01, scratch_kernel=True).factor.symmetric  # 60 < LU_BELOW
    ldl = _fit(norm, p, "similarity", 0.01)
    monkeypatch.setattr(tps_module, "SINGLE_THREAD_BELOW", 10)
    lu = _fit(norm, p, "similarity", 0.01)
    assert not lu.factor.symmetric
    assert ldl.factor.symmetric
    np.testing.assert_allclose(lu.spline.weights, ldl.spline.weights, rtol=1e-9, atol=1e-12)
    assert lu.spline.bending_energy == pytest.approx(ldl.spline.bending_energy, rel=1e-9)
    np.testing.assert_allclose(leave_one_out_drop(lu), leave_one_out_drop(ldl), rtol=1e-7)


@pytest.mark.parametrize("eigh_up_to", [10_000, 0])
def test_auto_smoothing_solves_at_its_lambda_exactly_as_an_explicit_fit(eigh_up_to, monkeypatch):
    """The spectral form that chose lambda also solves there (eigh or tridiagonal)."""
    import sectiontps.tps as tps_module

    monkeypatch.setattr(tps_module, "EIGH_UP_TO", eigh_up_to)
    rng = np.random.default_rng(21)
    p = pepper(45) + rng.normal(0, 2, (45, 2))
    q = rotate(bump(p, 70, 9), -20, (30, 3)) + rng.normal(0, 1.5, p.shape)
    norm = normalise(p, q)
    auto = _fit(norm, p, "similarity", "auto")
    explicit = _fit(norm, p, "similarity", auto.spline.smoothing)
    assert auto.factor is None
    np.testing.assert_allclose(auto.spline.weights, explicit.spline.weights, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(auto.spline.linear, explicit.spline.linear, rtol=1e-10, atol=1e-13)
    assert auto.spline.bending_energy == pytest.approx(explicit.spline.bending_energy, rel=1e-8)
    np.testing.assert_allclose(leave_one_out_drop(auto), leave_one_out_drop(explicit), rtol=1e-7)


def test_the_gathered_schur_complement_is_the_matrix_products_exactly():
    """_linear_part's and the GCV stacks' index tables pick what E_A^T G E_A + E_B^T G E_B picks."""
    from sectiontps.tps import _E_A, _E_B, _linear_part, _schur_rhs_stack, _schur_stack

    gram = np.random.default_rng(3).normal(size=(5, 5)) + 5 * np.eye(5)
    e_u, e_v = np.eye(5)[3], np.eye(5)[4]
    schur = _E_A.T @ gram @ _E_A + _E_B.T @ gram @ _E_B
    rhs = _E_A.T @ gram @ e_u + _E_B.T @ gram @ e_v
    sol = _linear_part(gram, "similarity")
    np.testing.assert_array_equal(sol.schur, schur)
    np.testing.assert_array_equal(_schur_stack(gram[None], "similarity")[0], schur)
    np.testing.assert_array_equal(_schur_rhs_stack(gram[None], "similarity")[0, :, 0], rhs)
    theta = np.linalg.solve(schur, rhs)
    alpha = np.column_stack([e_u - _E_A @ theta, e_v - _E_B @ theta])
    np.testing.assert_array_equal(sol.alpha, alpha)
    affine = _linear_part(gram, "affine")
    np.testing.assert_array_equal(affine.schur, gram[:3, :3])
