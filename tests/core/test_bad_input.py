"""Every mistake a caller can make gets an error that names it (issue 2, "Bad input")."""

import numpy as np
import pytest

from sectiontps import RegistrationError, fit_tps, register, register_procrustes

from .shapes import pepper, rotate

FIXED = pepper(12)
MOVING = rotate(FIXED, 30, (5, 5))


def test_lists_and_integer_arrays_are_accepted():
    fixed = [[0, 0], [10, 0], [10, 10], [0, 10], [5, 12]]
    moving = np.array(fixed, dtype=np.int64) + 3
    reg = register(fixed, moving)
    np.testing.assert_allclose(reg.translation, [3, 3], atol=1e-9)


def test_constant_z_is_accepted_and_ignored():
    f3 = np.column_stack([FIXED, np.full(12, 4.5)])
    m3 = np.column_stack([MOVING, np.full(12, -2.0)])
    assert register(f3, m3).rotation_deg == pytest.approx(register(FIXED, MOVING).rotation_deg)


@pytest.mark.parametrize(
    ("fixed", "moving", "error", "words"),
    [
        (FIXED[:2], MOVING[:2], ValueError, "at least 3 landmark pairs"),
        (FIXED, MOVING[:-1], ValueError, "12 fixed, 11 moving"),
        (FIXED.ravel(), MOVING, ValueError, "(m, 2) or (m, 3)"),
        (np.zeros((12, 4)), MOVING, ValueError, "shape (12, 4)"),
    ],
)
def test_shape_mistakes(fixed, moving, error, words):
    with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)")):
        register(fixed, moving)


def test_nan_and_inf_name_the_rows():
    bad = MOVING.copy()
    bad[3, 0] = np.nan
    bad[7, 1] = np.inf
    with pytest.raises(ValueError, match="moving landmarks has NaN or infinite coordinates at rows 3, 7"):
        register(FIXED, bad)


def test_a_tilted_section_is_refused():
    f3 = np.column_stack([FIXED, np.linspace(0, 1, 12)])
    with pytest.raises(ValueError, match="not planar"):
        register(f3, MOVING)


def test_duplicate_fixed_landmarks_are_named():
    dup = FIXED.copy()
    dup[9] = dup[2]
    with pytest.raises(RegistrationError, match="duplicate fixed landmarks at indices 2 and 9"):
        register(dup, MOVING)


def test_collinear_landmarks():
    line = np.column_stack([np.arange(6.0), 2 * np.arange(6.0) + 1])
    with pytest.raises(RegistrationError, match="fixed landmarks are collinear"):
        register(line, line + 1)
    with pytest.raises(RegistrationError, match="moving landmarks are collinear"):
        register(FIXED[:6], line)


def test_a_mirrored_section_is_detected_not_rotated():
    with pytest.raises(RegistrationError, match="mirror image"):
        register(FIXED, MOVING * [1, -1])
    with pytest.raises(RegistrationError, match="mirror image"):
        register_procrustes(FIXED, MOVING * [-1, 1])


@pytest.mark.parametrize(
    ("options", "error", "words"),
    [
        ({"smoothing": -1.0}, ValueError, "smoothing must be a finite number >= 0"),
        ({"smoothing": "lots"}, ValueError, "smoothing must be a finite number >= 0 or 'auto', got 'lots'"),
        ({"smoothing": [1]}, TypeError, "smoothing must be"),
        ({"linear": "projective"}, ValueError, "linear must be one of"),
        ({"anchor": "middle"}, ValueError, "anchor must be one of"),
        ({"method": "best"}, ValueError, "method must be one of 'paper', 'default'"),
        ({"drop_suspects": "yes"}, TypeError, "drop_suspects must be True or False"),
        ({"center": (1, 2, 3, 4)}, ValueError, "center must be two finite numbers"),
        ({"center": (np.nan, 0)}, ValueError, "center must be two finite numbers"),
    ],
)
def test_unknown_or_invalid_options(options, error, words):
    with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)")):
        register(FIXED, MOVING, **options)


def test_fit_tps_checks_its_options_too():
    with pytest.raises(ValueError, match="linear must be one of"):
        fit_tps(FIXED, MOVING, linear="auto")
    with pytest.raises(ValueError, match="smoothing must be a finite number >= 0"):
        fit_tps(FIXED, MOVING, smoothing=np.inf)


def test_no_nan_ever_comes_out_of_a_valid_call():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.uniform(-1, 1, (5, 2))
        q = p @ np.array([[0.9, 0.3], [-0.2, 1.1]]) + rng.normal(0, 0.05, (5, 2))
        try:
            reg = register(p, q)
        except RegistrationError:
            continue
        values = [reg.rotation_deg, reg.scale, reg.bending_energy, reg.anisotropy, *reg.translation]
        assert np.isfinite(values).all()
        assert not np.isnan(reg.influence).any()


def test_duplicates_are_found_whether_or_not_x_alone_tells_them_apart():
    """Landmarks sharing an x (a grid) go to the k-d tree; a true duplicate is named either way."""
    grid = np.array([[x, y] for x in range(5) for y in range(4)], float)
    moving = grid * 1.1 + 3
    register(grid, moving, method="paper")  # equal x values, no duplicates: accepted
    twice = np.vstack([grid, grid[7] + 1e-12])
    with pytest.raises(RegistrationError, match="indices 7 and 20"):
        register(twice, np.vstack([moving, moving[7]]), method="paper")


def test_nearly_collinear_landmarks_are_told_from_collinear_ones():
    """The two singular values without an SVD: 1e-9 of the extent off a line is a line, 1e-6 is not."""
    x = np.linspace(0, 100, 12)
    line = np.column_stack([x, 0.5 * x + 2])
    shift = np.array([4.0, -1.0])
    moving = line + shift
    with pytest.raises(RegistrationError, match="collinear"):
        register(line + [[0, 1e-9 * 100 * (i % 2)] for i in range(12)], moving, method="paper")
    bent = line + [[0, 1e-6 * 100 * (i % 2)] for i in range(12)]
    bent_moving = bent + shift
    with pytest.raises(RegistrationError, match="moving landmarks are collinear"):
        register(bent, moving, method="paper")
    assert np.isfinite(register(bent, bent_moving, method="paper").rotation_deg)
