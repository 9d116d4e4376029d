"""The bundled demo's section images: one per section, small, and where the section's contours are."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sectiontps.data import DEMO_STACK, DEMO_TRUTH
from sectiontps.io import read_folder_sidecar, read_image_folder

IMAGES = Path(DEMO_STACK).parent / "demo_images"
SECTIONS = json.loads(Path(DEMO_TRUTH).read_text())["sections"]

pytest.importorskip("PIL.Image", reason="Pillow reads the demo's PNG images")


def test_every_demo_section_has_a_label_and_a_stain_image_and_they_are_small():
    for kind in ("labels", "stain"):
        files = read_image_folder(IMAGES / kind)
        assert [f.path.stem for f in files] == [s["name"] for s in SECTIONS]
    total = sum(f.stat().st_size for f in IMAGES.rglob("*") if f.is_file())
    assert total < 3 * 2**20
    assert read_folder_sidecar(IMAGES / "labels") == {
        "pixel_size": (1.0, 1.0), "origin": (-40.0, -40.0), "labels": True, "units": "voxel",
        "description": read_folder_sidecar(IMAGES / "labels")["description"]}
    stain = read_image_folder(IMAGES / "stain")[0]
    assert stain.spacing == (2.0, 2.0)
    assert stain.origin == (-39.5, -39.5)


def _true_transform(section: dict, points: np.ndarray) -> np.ndarray:
    """T(D(x)) of make_demo_stack: where a tissue point x lies on the slide."""
    import sys

    sys.path.insert(0, str(Path(DEMO_STACK).parent))
    from make_demo_stack import deform

    m = np.asarray(section["rigid_matrix"])
    return deform(points, section) @ m[:2, :2].T + m[:2, 2]


@pytest.mark.parametrize("position", [5, 24, 40])
def test_a_label_image_holds_the_frog_slice_moved_as_its_contours_were(frog_labels, position):
    examples = pytest.importorskip("pyvista.examples")
    section = SECTIONS[position]
    frog = examples.load_frog_tissues()
    nx, ny, nz = frog.dimensions
    plane = np.asarray(frog.active_scalars).reshape(nz, ny, nx)[section["slice"]]
    image = read_image_folder(IMAGES / "labels")[position].load()
    rows, cols = np.indices(plane.shape).reshape(2, -1)
    tissue = np.column_stack([cols, rows]).astype(float)
    slide = _true_transform(section, tissue)
    index = np.floor((slide - image.origin) / image.spacing + 0.5).astype(int)
    inside = (index[:, 0] >= 0) & (index[:, 0] < image.shape[1]) & (index[:, 1] >= 0) & (
        index[:, 1] < image.shape[0])
    assert inside[plane[rows, cols] > 0].all()  # every labelled voxel is on the slide, not every corner
    seen = image.pixels[index[inside, 1], index[inside, 0]]
    # nearest neighbour both ways: only pixels on a boundary may differ
    assert np.mean(seen == plane[rows[inside], cols[inside]]) > 0.985


def test_the_stain_image_shows_tissue_inside_the_body_contour_and_glass_outside():
    pv = pytest.importorskip("pyvista")
    from matplotlib.path import Path as Outline

    stack = pv.read(DEMO_STACK)
    position = 24
    block = stack[position]
    image = read_image_folder(IMAGES / "stain")[position].load()
    names = np.asarray(block.cell_data["StructureName"]).astype(str)
    body = int(np.flatnonzero(names == "body")[0])
    outline = np.asarray(block.points)[np.asarray(block.get_cell(body).point_ids), :2]
    rows, cols = np.mgrid[0:image.shape[0], 0:image.shape[1]]
    centres = np.column_stack([cols.ravel(), rows.ravel()]) * image.spacing + image.origin
    within = Outline(outline).contains_points(centres).reshape(image.shape)
    grey = image.pixels.astype(float)
    # glass is bright (about 228 with its gradient), the tissue darker: the contour separates them
    assert np.median(grey[within]) < np.median(grey[~within]) - 25
    assert np.mean(grey[~within] > 190) > 0.95
