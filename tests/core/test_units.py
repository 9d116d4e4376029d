"""Units do not matter (issue 13, item 5).

The same sections in coordinates scaled by ``10**k``, ``k`` in -300 ... 300
(float64 holds them all), get the same answer as at 1 once it is scaled
back: rotations equal, lengths equal relative to the section's size, no
false "duplicate", "collinear" or overflow message. Tolerances are relative
(rounding of the scaled input is all that may differ).
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sectiontps import fit_tps, register, register_procrustes
from sectiontps.correspondence import match_sections
from sectiontps.stack import register_stack
from sectiontps.tps import landmark_units
from sectiontps.validation import power_of_two_scale

from .shapes import bump, pepper, rotate

#: Relative agreement asked of lengths (in units of the section's size) and of scales.
RELATIVE = 1e-9
#: Agreement asked of angles, degrees.
DEGREES = 1e-9
EXPONENTS = st.integers(min_value=-300, max_value=300)
SETTINGS = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))

FIXED = pepper(24)
MOVING = bump(rotate(FIXED * 0.97, 25, (40, -15)), 60, 6.0) + 0.4 * np.sin(FIXED / 13)
SIZE = float(np.ptp(FIXED, axis=0).max())


def _close(scaled, plain, factor, size=SIZE):
    """``scaled / factor`` agrees with ``plain`` to RELATIVE of ``size``."""
    np.testing.assert_allclose(np.asarray(scaled) / factor, plain, rtol=0, atol=RELATIVE * size)


_PLAIN: dict = {}


def _at_unit_scale(key, call, *args, **kwargs):
    """``call(*args, **kwargs)`` at scale 1, computed once per `key` (it does not depend on ``k``)."""
    if key not in _PLAIN:
        _PLAIN[key] = call(*args, **kwargs)
    return _PLAIN[key]


def _quiet(call, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return call(*args, **kwargs)


@pytest.mark.parametrize("options", [{}, {"method": "paper"}, {"drop_suspects": True}, {"linear": "affine"},
                                     {"rigid": "spline", "smoothing": "auto"}])
@SETTINGS
@given(k=EXPONENTS)
def test_register_is_the_same_in_any_units(options, k):
    s = 10.0**k
    plain = _at_unit_scale(("register", repr(options)), register, FIXED, MOVING, **options)
    scaled = register(FIXED * s, MOVING * s, **options)
    assert scaled.rotation_deg == pytest.approx(plain.rotation_deg, abs=DEGREES)
    assert scaled.scale == pytest.approx(plain.scale, rel=RELATIVE)
    _close(scaled.translation, plain.translation, s)
    _close(scaled.center, plain.center, s)
    _close(scaled.rms_after, plain.rms_after, s)
    probe = FIXED[::3] * 0.9 + 5.0
    _close(scaled.warp(probe * s), plain.warp(probe), s)
    assert scaled.bending_energy == pytest.approx(plain.bending_energy, rel=1e-6, abs=1e-12)
    assert scaled.suspects == plain.suspects
    assert scaled.dropped == plain.dropped
    assert scaled.warnings == plain.warnings


@pytest.mark.parametrize(("linear", "smoothing"),
                         [("similarity", 0.0), ("affine", 0.5), ("similarity", "auto")])
@SETTINGS
@given(k=EXPONENTS)
def test_fit_tps_is_the_same_in_any_units(linear, smoothing, k):
    s = 10.0**k
    plain = _at_unit_scale(("fit_tps", linear, smoothing), fit_tps, FIXED, MOVING, linear=linear,
                           smoothing=smoothing)
    scaled = fit_tps(FIXED * s, MOVING * s, linear=linear, smoothing=smoothing)
    probe = np.vstack([FIXED, FIXED[:5] * 1.3 - 7])
    _close(scaled(probe * s), plain(probe), s)
    np.testing.assert_allclose(scaled.linear, plain.linear, rtol=0, atol=RELATIVE)
    assert scaled.smoothing == pytest.approx(plain.smoothing, rel=1e-6)


@pytest.mark.parametrize("options",
                         [{}, {"scaling": True}, {"robust": True}, {"scaling": True, "robust": True}])
@SETTINGS
@given(k=EXPONENTS)
def test_register_procrustes_is_the_same_in_any_units(options, k):
    s = 10.0**k
    plain = _at_unit_scale(("procrustes", repr(options)), register_procrustes, FIXED, MOVING, **options)
    scaled = register_procrustes(FIXED * s, MOVING * s, **options)
    assert scaled.rotation_deg == pytest.approx(plain.rotation_deg, abs=DEGREES)
    assert scaled.scale == pytest.approx(plain.scale, rel=RELATIVE)
    _close(scaled.translation, plain.translation, s)
    _close(scaled.rms_after, plain.rms_after, s)


@settings(max_examples=8, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(k=EXPONENTS)
def test_match_sections_is_the_same_in_any_units(k):
    s = 10.0**k
    fixed = pepper(64)
    # not an exact similarity: with a perfect fit sectiontps.icp.trimmed_cost can take the square
    # root of a rounding error below 0 (a RuntimeWarning at any scale; reported to its owner)
    moving = rotate(fixed * 1.02, -35, (12, 20)) + 0.3 * np.sin(fixed[:, ::-1] / 7)
    plain = _at_unit_scale("match_sections", match_sections, fixed, moving, count=48)
    scaled = match_sections(fixed * s, moving * s, count=48)
    assert scaled.rotation_deg == pytest.approx(plain.rotation_deg, abs=1e-6)
    assert scaled.failed == plain.failed
    assert scaled.scale == pytest.approx(plain.scale, rel=1e-9)
    size = float(np.ptp(fixed, axis=0).max())
    _close(scaled.translation, plain.translation, s, size)
    _close(scaled.fixed, plain.fixed, s, size)
    _close(scaled.moving, plain.moving, s, size)


def _stack(s):
    return [(2.0 * k, {"organ": rotate(pepper(48), 3.0 * k * (-1) ** k, (k, -2 * k)) * s}) for k in range(4)]


@pytest.mark.parametrize("method", ["procrustes", "default"])
@settings(max_examples=3, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(k=EXPONENTS)
def test_register_stack_is_the_same_in_any_units(method, k):
    s = 10.0**k
    plain = _at_unit_scale(("register_stack", method), _quiet, register_stack, _stack(1.0), method=method,
                           match_options={"count": 32})
    scaled = _quiet(register_stack, _stack(s), method=method, match_options={"count": 32})
    a, b = plain.table(), scaled.table()
    np.testing.assert_allclose(b["RotationDeg"], a["RotationDeg"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(b["Scale"], a["Scale"], rtol=1e-9)
    for key in ("TranslationX", "TranslationY", "CentroidX", "CentroidY"):
        _close(b[key], a[key], s)
    for t_plain, t_scaled in zip(plain.transforms, scaled.transforms, strict=True):
        assert t_scaled.angle_deg == pytest.approx(t_plain.angle_deg, abs=1e-6)
        _close(t_scaled.translation, t_plain.translation, s)
    assert scaled.flags == plain.flags


@pytest.mark.parametrize("k", [-300, -150, 150, 300])
def test_at_ordinary_scales_the_bits_do_not_move(k):
    """The fits divide by powers of two (exact): 2**j-scaled input gives 2**j-scaled output, bit for bit."""
    s = 2.0 ** round(k * np.log2(10))
    plain, scaled = register(FIXED, MOVING), register(FIXED * s, MOVING * s)
    assert scaled.rotation_deg == plain.rotation_deg
    np.testing.assert_array_equal(scaled.translation / s, plain.translation)
    np.testing.assert_array_equal(scaled.warp(FIXED * s) / s, plain.warp(FIXED))


def test_the_two_sections_may_have_units_of_their_own():
    """Only the moving section in other units: the spline's scale takes it up, nothing overflows."""
    plain = register(FIXED, MOVING)
    for s in (1e-250, 1e250):
        scaled = register(FIXED, MOVING * s)
        assert scaled.rotation_deg == pytest.approx(plain.rotation_deg, abs=DEGREES)
        assert scaled.scale == pytest.approx(plain.scale * s, rel=RELATIVE)
        _close(scaled.warp(FIXED), plain.warp(FIXED), s)
    assert landmark_units(FIXED, MOVING * 1e250)[1] == power_of_two_scale(MOVING * 1e250)
    with pytest.raises(ValueError, match="differ in size by a factor of about 2\\^"):
        register(FIXED * 1e-300, MOVING * 1e300)


def test_tiny_and_huge_landmarks_get_no_false_degeneracy_message():
    for s in (1e-300, 1e-150, 1e200, 1e300):
        register(FIXED * s, MOVING * s)  # no 'collinear', 'duplicate' or GCV message
    with pytest.raises(ValueError, match="duplicate fixed landmarks at indices 0 and 23"):
        register(np.vstack([FIXED[:-1], FIXED[:1]]) * 1e-300, MOVING * 1e-300)
    line = np.column_stack([np.arange(24.0), 2 * np.arange(24.0)]) * 1e300
    with pytest.raises(ValueError, match="collinear"):
        register(line, MOVING * 1e300)
