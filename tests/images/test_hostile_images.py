"""Image input found hostile by a new user's first hour: each a ValueError naming what is wrong."""

import numpy as np
import pytest

from sectiontps.io.images import read_image
from sectiontps.resample import SectionImage, covering_grid

PIL = pytest.importorskip("PIL.Image")


def test_a_truncated_png_is_named(tmp_path):
    path = tmp_path / "s1.png"
    PIL.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8)).save(path)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"s1\.png: cannot read the image"):
        read_image(path, pixel_size=1.0)


@pytest.mark.parametrize("size", [1e-308, 1e-13])
def test_a_pixel_size_in_other_units_is_refused_before_the_lattice(size):
    image = SectionImage(np.zeros((10, 20), np.uint8), spacing=(1.0, 1.0))
    with pytest.raises(ValueError, match=r"steps in x, y and z .* is the pixel size in the images' units"):
        covering_grid([image, image], [np.eye(3), np.eye(3)], [0.0, 1.0], pixel_size=size)


def test_a_huge_pixel_size_gives_a_lattice_of_one_pixel_not_a_warning():
    image = SectionImage(np.zeros((10, 20), np.uint8), spacing=(1.0, 1.0))
    with np.errstate(all="raise"):
        grid = covering_grid([image, image], [np.eye(3), np.eye(3)], [0.0, 1.0], pixel_size=1e308)
    assert grid.shape == (2, 1, 1)
    assert np.all(np.isfinite(grid.origin))
