"""Every bad option of the filters' Python helpers is a FilterError naming it (issue 13, "Filters")."""

import numpy as np
import pytest
import pyvista as pv

from sectiontps.data import DEMO_STACK, SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import FilterError
from sectiontps.filters.registration import register_sections
from sectiontps.filters.stack import reconstruct
from sectiontps.filters.stack_files import read_stack


@pytest.fixture
def pair():
    return pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"method": "x"}, "method='x'"),
        ({"method": ["paper"]}, "method=['paper']"),
        ({"center": "ab"}, "center='ab'"),
        ({"drop_suspects": "yes"}, "drop_suspects='yes'"),
        ({"grid_spacing": float("nan")}, "grid_spacing=nan"),
        ({"scale_factor": -1.0}, "scale_factor=-1.0"),
        ({"glyph_sampling": 3}, "glyph_sampling=3"),
        ({"max_rotation": "x"}, "max_rotation='x'"),
        ({"smoothing": [1]}, "smoothing=[1]"),
        ({"landmarks": 5}, "landmarks must be the name of a point array"),
        ({"landmarks": ""}, "landmarks must be the name of a point array (a non-empty str), got ''"),
        ({"moving_landmarks": 2.5}, "moving_landmarks must be the name of a point array"),
    ],
)
def test_register_sections_names_the_bad_option(pair, options, named):
    with pytest.raises(FilterError) as raised:
        register_sections(*pair, **options)
    assert named in str(raised.value)


def test_unsigned_landmark_ids_holding_minus_one_are_not_landmarks(pair):
    """-1 ("not a landmark") stored in a uint64 array is 2^64 - 1: not a landmark either."""
    fixed, moving = pair
    _, _, expected = register_sections(fixed, moving)
    ids = np.asarray(moving.point_data["LandmarkId"]).astype(np.int64)
    assert (ids < 0).any()
    moving.point_data["LandmarkId"] = ids.astype(np.uint64)
    _, _, params = register_sections(fixed, moving)
    assert params["RotationDeg"] == pytest.approx(expected["RotationDeg"], abs=1e-9)


def test_sections_in_different_units_are_refused_by_name(pair):
    fixed, moving = pair
    moving.points = np.asarray(moving.points) * 1e250
    with pytest.raises(FilterError, match=r"the moving section is .* times the size of the fixed section"):
        register_sections(fixed, moving)


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"drift": "x"}, "drift='x'"),
        ({"samples": 0}, "samples=0"),
        ({"loft": "x"}, "loft must be None or one of"),
        ({"max_rotation": "x"}, "max_rotation must be"),
        ({"spacing": float("nan")}, "spacing=nan"),
        ({"reference": "first"}, "reference='first'"),
        ({"method": 3}, "method=3"),
        ({"executor": "pool"}, "executor must be a concurrent.futures.Executor"),
        ({"compression": (0.0, 0.0)}, "compression factor must be in (0, 1]"),
    ],
)
def test_reconstruct_names_the_bad_option(options, named):
    blocks = read_stack(DEMO_STACK)
    few = [blocks[i] for i in range(3)]
    with pytest.raises(FilterError) as raised:
        reconstruct(few, **{"loft": None, "samples": 24, "method": "procrustes", **options})
    assert named in str(raised.value)
