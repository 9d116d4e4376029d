"""Large landmark sets: the low-rank spline agrees with the dense one, and budgets are checked first."""

import subprocess
import sys

import numpy as np
import pytest

from sectiontps import fit_tps, lowrank, register
from sectiontps.lowrank import DEFAULT_CENTRES, LOWRANK_ABOVE, fit_lowrank, plan_centres
from sectiontps.tps import _fit, leave_one_out_drop, normalise

#: What issue 13 asks of the low-rank rigid part against the dense one.
ROTATION_TOLERANCE_DEG = 0.05
TRANSLATION_TOLERANCE = 0.05 / 100  # of the object size


def scattered_section(n: int, seed: int = 5, noise: float = 0.2):
    """``n`` landmarks over a 100 x 100 section, turned 20 degrees, shifted, bent, with landmark noise."""
    rng = np.random.default_rng(seed)
    fixed = rng.uniform(0, 100, (n, 2))
    turn = np.radians(20)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    moving = fixed @ rot.T + [5.0, -3.0] + 0.5 * np.sin(fixed / 17) + rng.normal(0, noise, (n, 2))
    return fixed, moving


def spline_rigid(spline, center):
    """Rotation (degrees) of a similarity spline's linear part and the translation ``S(C) - C``."""
    lin = spline.linear
    return np.degrees(np.arctan2(lin[1, 0], lin[0, 0])), lin @ center + spline.offset - center


def rms(d):
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def test_every_landmark_a_centre_gives_the_dense_fit():
    # With m = n the reduced system's stationary point is the dense one (mu = 0).
    fixed, moving = scattered_section(150, seed=1, noise=0.3)
    norm = normalise(fixed, moving)
    for kind in ("similarity", "affine"):
        dense = _fit(norm, fixed, kind, 0.5)
        low = fit_lowrank(fixed, moving, kind, 0.5, len(fixed))
        probe = np.random.default_rng(2).uniform(-10, 110, (40, 2))
        np.testing.assert_allclose(low.spline(probe), dense.spline(probe), atol=1e-8)
        np.testing.assert_allclose(low.spline.linear, dense.spline.linear, atol=1e-10)
        assert low.spline.bending_energy == pytest.approx(dense.spline.bending_energy, rel=1e-8)
        np.testing.assert_allclose(low.drops, leave_one_out_drop(dense), rtol=1e-6)


def test_every_landmark_a_centre_gives_the_dense_smoothing_choice():
    fixed, moving = scattered_section(150, seed=3, noise=0.5)
    dense = _fit(normalise(fixed, moving), fixed, "similarity", "auto")
    low = fit_lowrank(fixed, moving, "similarity", "auto", len(fixed))
    assert low.spline.smoothing == pytest.approx(dense.spline.smoothing, rel=1e-9)


def test_2000_landmarks_on_600_centres_keep_the_dense_rigid_part_and_residuals():
    fixed, moving = scattered_section(2000)
    size = np.hypot(*np.ptp(fixed, axis=0))
    center = fixed.mean(axis=0)
    dense = fit_tps(fixed, moving, smoothing=2.0, centres="all")
    low = fit_tps(fixed, moving, smoothing=2.0, centres=600)
    assert low.weights.shape == (600, 2)
    assert dense.weights.shape == (2000, 2)
    rot_dense, shift_dense = spline_rigid(dense, center)
    rot_low, shift_low = spline_rigid(low, center)
    assert abs(rot_low - rot_dense) < ROTATION_TOLERANCE_DEG
    assert np.hypot(*(shift_low - shift_dense)) < TRANSLATION_TOLERANCE * size
    res_dense, res_low = rms(dense(fixed) - moving), rms(low(fixed) - moving)
    assert res_low == pytest.approx(res_dense, rel=0.02)  # both at the 0.2 noise
    probe = np.random.default_rng(4).uniform(5, 95, (200, 2))
    assert np.abs(low(probe) - dense(probe)).max() < 0.05  # a quarter of the landmark noise


def test_register_on_centres_finds_the_same_misplaced_landmark():
    fixed, moving = scattered_section(1000, seed=7)
    moving[17] += [8.0, -6.0]
    dense = register(fixed, moving, rigid="spline", centres="all")
    low = register(fixed, moving, rigid="spline", centres=300)
    assert low.options["centres"] == 300
    assert dense.options["centres"] is None
    assert dense.suspects == low.suspects == (17,)
    assert np.corrcoef(np.log(low.influence), np.log(dense.influence))[0, 1] > 0.99
    assert abs(low.rotation_deg - dense.rotation_deg) < ROTATION_TOLERANCE_DEG
    size = np.hypot(*np.ptp(fixed, axis=0))
    assert np.hypot(*(low.translation - dense.translation)) < TRANSLATION_TOLERANCE * size
    # The result is a full Registration: warp, align, deformation all work.
    assert np.isfinite(low.deformation(fixed[:5])).all()
    np.testing.assert_allclose(low.align(low.rigid(fixed[:5])), fixed[:5], atol=1e-9)


def test_the_low_rank_answer_does_not_depend_on_units():
    fixed, moving = scattered_section(800, seed=9)
    base = fit_tps(fixed, moving, smoothing="auto", centres=100)
    scaled = fit_tps(fixed * 1e3 + 1e6, moving * 1e3 - 1e6, smoothing="auto", centres=100)
    np.testing.assert_allclose(scaled.linear, base.linear, atol=1e-9)
    expected = base(fixed[:20]) * 1e3 - 1e6
    np.testing.assert_allclose(scaled(fixed[:20] * 1e3 + 1e6), expected, rtol=0, atol=1e-3)


def test_below_the_threshold_auto_is_the_dense_fit_bit_for_bit():
    fixed, moving = scattered_section(120, seed=11)
    auto, dense = register(fixed, moving), register(fixed, moving, centres="all")
    assert auto.options["centres"] is None
    assert auto.rotation_deg == dense.rotation_deg
    np.testing.assert_array_equal(auto.tps.weights, dense.tps.weights)
    np.testing.assert_array_equal(auto.influence, dense.influence)


def test_above_the_threshold_auto_takes_the_low_rank_path():
    assert plan_centres(LOWRANK_ABOVE) is None
    assert plan_centres(LOWRANK_ABOVE + 1) == DEFAULT_CENTRES
    assert plan_centres(LOWRANK_ABOVE + 1, "all", budget=2**40) is None
    assert plan_centres(500, 800) is None  # more centres than landmarks: every landmark one


def test_a_dense_fit_over_the_budget_says_what_it_needs_and_which_option_lowers_it():
    with pytest.raises(ValueError, match=r"dense .* 50,000 landmarks would need about 93.1 GiB .* centres="):
        plan_centres(50_000, "all", budget=2 * 2**30)
    with pytest.raises(ValueError, match=r"roughly .* of CPU"):
        plan_centres(50_000, "all", budget=2 * 2**30)


def test_a_low_rank_fit_over_the_budget_names_centres():
    with pytest.raises(ValueError, match=r"centres=20000 would need .* fewer centres"):
        plan_centres(50_000, 20_000, budget=2 * 2**30)


@pytest.mark.parametrize("value", ["some", 3, True, 2.5, None, [100]])
def test_bad_centres_values_are_refused_naming_the_option(value):
    fixed, moving = scattered_section(30, seed=2)
    with pytest.raises(ValueError, match="centres must be"):
        register(fixed, moving, centres=value)
    with pytest.raises(ValueError, match="centres must be"):
        fit_tps(fixed, moving, centres=value)


def test_under_an_address_space_limit_register_refuses_a_dense_fit_before_any_work():
    # A process under RLIMIT_AS (a batch system) has the headroom under it as its budget:
    # the dense fit of 5,000 landmarks (about 1 GB) is refused there, naming the option.
    script = (
        "import os, resource, sys\n"
        "sys.path.insert(0, os.path.dirname(sys.argv[1]))\n"
        "from test_large import scattered_section\n"
        "from sectiontps import fit_tps, register\n"
        "from sectiontps.lowrank import memory_budget\n"
        "fixed, moving = scattered_section(5000)\n"
        "mapped = int(open('/proc/self/statm').read().split()[0]) * os.sysconf('SC_PAGE_SIZE')\n"
        "resource.setrlimit(resource.RLIMIT_AS, (mapped + 300 * 2**20, resource.RLIM_INFINITY))\n"
        "assert memory_budget() <= 300 * 2**20, memory_budget()\n"
        "for call in (register, fit_tps):\n"
        "    try:\n"
        "        call(fixed, moving)\n"
        "    except ValueError as exc:\n"
        "        print(f\"{type(exc).__name__}: {exc}\")\n"
    )
    out = subprocess.run([sys.executable, "-c", script, __file__], capture_output=True, text=True,
                         check=True, timeout=300)
    lines = out.stdout.splitlines()
    assert len(lines) == 2
    for line in lines:
        assert line.startswith("ValueError: the dense thin-plate spline of 5,000 landmarks would need")
        assert "use centres=1000" in line


def test_the_dense_estimate_is_the_measured_one():
    need, seconds = lowrank.dense_need(10_000)
    assert need == pytest.approx(lowrank.DENSE_BYTES_PER_PAIR * 1e8)
    assert seconds == pytest.approx(lowrank.DENSE_SECONDS_AT_10000)


def test_farthest_point_centres_spread_over_the_landmarks():
    fixed, _ = scattered_section(3000, seed=4)
    index = lowrank.farthest_point_centres(fixed, 100)
    assert len(set(index.tolist())) == 100
    # Every landmark lies within about one centre spacing of a centre (100 centres over 100 x 100: ~10).
    gaps = np.min(np.hypot(*(fixed[:, None, :] - fixed[index][None]).transpose(2, 0, 1)), axis=1)
    assert gaps.max() < 10
    np.testing.assert_array_equal(index, lowrank.farthest_point_centres(fixed, 100))
