"""Correspondences found on outlines may land twice on one point; they are fitted once."""

import numpy as np
import pytest

from sectiontps import register
from sectiontps.errors import RegistrationError
from sectiontps.landmarks import DUPLICATE_TOLERANCE, distinct_mask


def test_the_first_of_each_group_is_kept():
    p = np.array([[0, 0], [1, 1], [0, 0], [2, 2], [1, 1 + 1e-12], [5, 5]], float)
    assert distinct_mask(p).tolist() == [True, True, False, True, False, True]


def test_points_just_beyond_the_tolerance_are_distinct():
    p = np.array([[0, 0], [10 * DUPLICATE_TOLERANCE * 5, 0], [5, 5]], float)
    assert distinct_mask(p).all()


def test_what_it_keeps_register_accepts():
    """Two fixed samples matched onto one corner: refused as they are, fitted once each after the mask."""
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    fixed = np.column_stack([10 * np.cos(t), 6 * np.sin(t)])
    moving = fixed + np.array([3.0, -2.0])
    moving[5] = moving[4]  # a corner two samples landed on
    with pytest.raises(RegistrationError, match="duplicate moving landmarks at indices 4 and 5"):
        register(fixed, moving)
    keep = distinct_mask(moving)
    assert keep.sum() == 39
    assert not keep[5]
    reg = register(fixed[keep], moving[keep])
    assert reg.rotation_deg == pytest.approx(0.0, abs=0.5)


def test_scale_does_not_matter():
    p = np.array([[0, 0], [1, 1], [0, 0], [2, 2]], float)
    for unit in (1e-200, 1.0, 1e200):
        assert distinct_mask(p * unit).tolist() == [True, True, False, True]
