"""The paper's own checks (docs/method.md#the-papers-checks), run on the exact published method."""

import numpy as np
import pytest

from sectiontps import ANISOTROPY_WARNING, area_centroid, register

from .shapes import bump, pepper, rotate


def _rectangle(w=40.0, h=20.0):
    # Corners plus side midpoints, centred on the origin.
    x, y = w / 2, h / 2
    return np.array([[-x, -y], [0, -y], [x, -y], [x, 0], [x, y], [0, y], [-x, y], [-x, 0]])


def test_rectangle_scaled_rotated_translated_is_recovered_exactly():
    """Test 5: scale 0.5, rotation 60 degrees, translation (20, 20)."""
    rect = _rectangle()
    moving = rotate(0.5 * rect, 60, (20, 20))
    reg = register(rect, moving, method="paper")
    assert reg.rotation_deg == pytest.approx(60.0, abs=1e-10)
    assert reg.scale == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(reg.translation, [20, 20], atol=1e-10)
    assert abs(reg.bending_energy) < 1e-18
    assert reg.warnings == ()


def _true_translation(fixed, angle, shift):
    c = area_centroid(fixed)
    return rotate(c[None], angle, shift)[0] - c


@pytest.mark.parametrize(
    ("case", "max_px", "max_deg"),
    [
        ("a: a few vertices displaced", 1.0, 1.0),
        ("b: displaced and scaled 1.1", 1.0, 1.0),
        ("c: upper side deformed and scaled 1.1", 2.0, 1.0),
    ],
)
def test_pepper_slice_deformed_then_rotated_60_and_shifted(case, max_px, max_deg):
    """Tests a-c: a 31-point section outline comes back within the paper's tolerances.

    The published method is sensitive to where the displaced vertices sit
    (docs/method.md#the-constrained-spline: its linear part weights protrusions heavily): 3 px pushes on
    these vertices stay under 1 px, 5 px pushes on the lobe tips give 2-4 px
    of translation error. ``test_default_is_robust_to_displaced_vertices``
    holds the default method to the tolerance for those too.
    """
    fixed = pepper(31)
    deformed = fixed.copy()
    if case.startswith("a") or case.startswith("b"):
        for i, push in ((2, 3.0), (12, -3.0), (20, 3.0)):
            deformed[i] += push * deformed[i] / np.linalg.norm(deformed[i])
    if case.startswith("c"):
        upper = deformed[:, 1] > 0
        deformed[upper] = bump(deformed[upper], 90, 4.0, 40)
    if not case.startswith("a"):
        deformed *= 1.1
    moving = rotate(deformed, 60, (200, 50))
    c = area_centroid(fixed)
    reg = register(fixed, moving, method="paper", center=c)
    assert abs(reg.rotation_deg - 60) < max_deg
    err = np.linalg.norm(reg.translation - _true_translation(fixed, 60, (200, 50)))
    assert err < max_px
    expected_scale = 1.0 if case.startswith("a") else 1.1
    assert reg.scale == pytest.approx(expected_scale, rel=0.03)


def test_anisotropic_scale_is_reported():
    """Test 4: an x-only scale of 0.5 breaks the isotropic assumption; we must say so."""
    fixed = pepper(31)
    moving = rotate(fixed * [0.5, 1.0], 60, (20, 20))
    reg = register(fixed, moving, method="paper")
    assert reg.anisotropy == pytest.approx(1 / 3, abs=0.02)
    assert reg.anisotropy > ANISOTROPY_WARNING
    assert any("anisotropy" in w and "not" in w for w in reg.warnings)


def test_affine_linear_part_is_exact_under_pure_compression():
    fixed = pepper(31)
    moving = rotate(fixed * [0.5, 1.0], 60, (20, 20))
    reg = register(fixed, moving, linear="affine", smoothing=0.0)
    assert reg.rotation_deg == pytest.approx(60, abs=1e-9)


@pytest.mark.parametrize("vertices", [(4, 13, 22), (2, 12, 20), (0, 10, 21), (6, 16, 26)])
def test_default_is_robust_to_displaced_vertices(vertices):
    fixed = pepper(31)
    deformed = fixed.copy()
    for i, push in zip(vertices, (5.0, -5.0, 5.0), strict=True):
        deformed[i] += push * deformed[i] / np.linalg.norm(deformed[i])
    moving = rotate(deformed, 60, (200, 50))
    reg = register(fixed, moving, center=area_centroid(fixed))
    err = np.linalg.norm(reg.translation - _true_translation(fixed, 60, (200, 50)))
    assert err < 1.0
    assert abs(reg.rotation_deg - 60) < 1.5
