"""A section sheared by its mounting: the affine refinement follows it where several structures agree."""

import numpy as np
import pytest

from sectiontps.correspondence import AFFINE_GAIN, match_sections


def _blob(centre, radius, phase, count=90):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = radius * (1 + 0.18 * np.cos(3 * t + phase) + 0.07 * np.sin(5 * t))
    return np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)])


SECTION = [("a", _blob((0, 0), 10, 0.3)), ("b", _blob((40, 5), 7, 1.1)), ("c", _blob((15, 30), 6, 2.0))]


def _polar_deg(linear):
    return float(np.degrees(np.arctan2(linear[1, 0] - linear[0, 1], linear[0, 0] + linear[1, 1])))


def test_a_sheared_section_is_matched_by_the_polar_turn_of_its_shear():
    shear = np.array([[1.0, -0.18], [0.0, 1.0]])  # as PyReconstruct's shapes1 section 3
    turn = np.radians(4.0)
    linear = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]) @ shear
    moving = [(name, pts @ linear.T + [3.0, -2.0]) for name, pts in SECTION]
    corr = match_sections(SECTION, moving)
    assert not corr.failed, corr.reasons
    # the similarity alone turns by what the outlines' spread weighs, several degrees off
    assert corr.rotation_deg == pytest.approx(_polar_deg(linear), abs=0.3)
    assert corr.residual < AFFINE_GAIN * 0.1


def test_one_outline_is_not_taken_as_sheared():
    """A single structure keeps the similarity's answer: its change of shape is not a shear."""
    shear = np.array([[1.0, -0.18], [0.0, 1.0]])
    name, pts = SECTION[0]
    sim = match_sections([(name, pts)], [(name, pts @ shear.T)], model="similarity")
    aff = match_sections([(name, pts)], [(name, pts @ shear.T)], model="affine")
    assert abs(sim.rotation_deg - aff.rotation_deg) > 0.3  # the affine answer would differ...
    assert np.allclose(sim.linear[0, 0], sim.linear[1, 1])  # ...but the similarity's is kept
