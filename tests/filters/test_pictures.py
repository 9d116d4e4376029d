"""The offscreen pictures: what a user opens first must not be cut off."""

from __future__ import annotations

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.filters.pictures import render_surface  # noqa: E402


def pixels(path) -> np.ndarray:
    image = pv.read(path)
    nx, ny, _ = image.dimensions
    return np.asarray(image.point_data[image.point_data.keys()[0]]).reshape(ny, nx, -1)[..., :3]


@pytest.mark.parametrize("name", ["lung", "Mystery_Object_2"])
def test_a_long_structure_name_stays_inside_the_picture(tmp_path, name):
    """pyvista places an upper-right legend by its height: a wide one ran off the right edge."""
    surface = pv.Sphere(radius=1.0).triangulate()
    surface.cell_data["StructureId"] = np.zeros(surface.n_cells, dtype=np.int32)
    surface.field_data["StructureName"] = np.array([name])
    surface.field_data["Volume"] = np.array([4.18])
    surface.field_data["SurfaceArea"] = np.array([12.5])
    path = render_surface(surface, tmp_path / "surface.png", window_size=(700, 500))
    rgb = pixels(path)
    edge = rgb[:, -3:]  # the last columns: background only
    assert (edge >= 250).all(), f"{np.count_nonzero((edge < 250).any(axis=-1))} coloured pixels at the edge"
    # and the legend is there: coloured pixels in the upper right quarter (the text)
    corner = rgb[rgb.shape[0] // 2 :, rgb.shape[1] // 2 :]  # VTK images start at the bottom row
    assert (np.abs(corner.astype(int) - 255).sum(axis=-1) > 150).sum() > 50
