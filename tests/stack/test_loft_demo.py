"""Lofting the bundled frog demo: accurate against the label volume it came from.

The issue's accuracy check: organ surfaces lofted from the demo's sections,
perfectly aligned (the ground truth ``TruePoints``), lie within 1.5 voxels
mean distance of the surfaces extracted from the full label volume, with
volumes within 3 %. And a user who renders the result sees organs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.filters.loft import loft_sections  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "data"
pytestmark = pytest.mark.slow


def with_points(stack, array):
    out = pv.MultiBlock()
    for i in range(stack.n_blocks):
        block = stack[i].copy()
        block.points = np.asarray(block.point_data[array], dtype=np.float64)
        out.append(block, stack.get_block_name(i))
    return out


@pytest.fixture(scope="module")
def lofted():
    stack = pv.read(DATA / "demo_stack.vtm")
    return loft_sections(with_points(stack, "TruePoints"))


@pytest.fixture(scope="module")
def references(demo_script):
    script = demo_script
    labels, spacing = script.load_labels()
    masks = script.structure_masks(labels)
    return {name: script.reference_surface(mask, spacing) for name, mask in masks.items()}


def structure(surface, name):
    names = [str(n) for n in surface.field_data["StructureName"]]
    ids = np.asarray(surface.cell_data["StructureId"])
    part = surface.extract_cells(np.flatnonzero(ids == names.index(name)))
    return part.extract_surface(algorithm="dataset_surface"), names.index(name)


def mean_distance(a, b):
    return float(np.abs(a.compute_implicit_distance(b)["implicit_distance"]).mean())


@pytest.mark.parametrize("name", ["body", "liver", "heart", "stomach", "kidney", "lung"])
def test_lofted_structure_matches_the_label_volume(lofted, references, truth, name):
    surface, row = structure(lofted, name)
    reference = references[name]
    assert reference.volume == pytest.approx(truth["reference_surfaces"][name]["volume"])
    assert surface.n_open_edges == 0
    volume = float(lofted.field_data["Volume"][row])
    assert volume == pytest.approx(reference.volume, rel=0.03)
    # Both ways: the loft lies on the truth, and the truth is covered (a
    # fragment seen only on unsampled slices counts against the loft).
    there, back = mean_distance(surface, reference), mean_distance(reference, surface)
    voxel = truth["voxel_spacing"][0]
    assert there < 1.0 * voxel
    assert (there + back) / 2 < 1.5 * voxel
    assert float(lofted.field_data["MaxContourDistance"][row]) < 2.0 * voxel


def test_ruled_organs_are_closed_too():
    stack = with_points(pv.read(DATA / "demo_stack.vtm"), "TruePoints")
    with pytest.warns(UserWarning, match="split|merge|no partner"):
        surface = loft_sections(stack, method="ruled")
    assert surface.n_open_edges == 0
    assert np.all(surface.field_data["Volume"] > 0)


def test_render_of_the_lofted_demo_shows_the_organs(lofted, tmp_path):
    colors = {
        "body": "wheat",
        "liver": "sienna",
        "heart": "firebrick",
        "stomach": "lightblue",
        "kidney": "gold",
        "lung": "pink",
    }
    plotter = pv.Plotter(off_screen=True, window_size=(800, 600))
    for name, color in colors.items():
        surface, _ = structure(lofted, name)
        plotter.add_mesh(surface, color=color, opacity=0.25 if name == "body" else 1.0, smooth_shading=True)
    plotter.camera_position = "xy"
    plotter.camera.elevation = -35
    plotter.camera.azimuth = -20
    plotter.camera.zoom(1.5)
    plotter.add_text("frog demo, lofted (implicit)", font_size=10)
    path = tmp_path / "demo_loft.png"
    image = plotter.screenshot(str(path), return_img=True)
    plotter.close()
    assert path.stat().st_size > 10_000
    background = image[0, 0]
    covered = np.any(np.abs(image.astype(int) - background) > 30, axis=2).mean()
    assert covered > 0.2, "the surfaces fill a good part of the picture"
