"""Two sections without landmark ids: the matching takes the user's prior on the turn."""

from __future__ import annotations

import subprocess

import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING  # noqa: E402
from sectiontps.filters import FilterError, register_sections  # noqa: E402


def _without_ids(path):
    data = pv.read(path)
    del data.point_data["LandmarkId"]
    return data


def test_a_prior_that_admits_the_turn_finds_it():
    """The sample pair is turned by 60 degrees: within a 90-degree prior it comes back."""
    with pytest.warns(UserWarning, match="found by matching the contours"):
        _, _, params = register_sections(_without_ids(SAMPLE_FIXED), _without_ids(SAMPLE_MOVING),
                                         max_rotation=90)
    assert params["RotationDeg"] == pytest.approx(60, abs=2)


def test_a_prior_that_excludes_the_turn_refuses_the_pairs():
    with pytest.raises(FilterError, match="found no landmark pairs to trust"):
        register_sections(_without_ids(SAMPLE_FIXED), _without_ids(SAMPLE_MOVING), max_rotation=20)


def test_the_command_line_checks_its_prior(tmp_path):
    done = subprocess.run(["sectiontps", "register", str(SAMPLE_FIXED), str(SAMPLE_MOVING), "-o",
                           str(tmp_path / "out"), "--max-rotation", "400"],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 2
    assert "--max-rotation must be a number of degrees in (0, 180], got 400" in done.stderr
