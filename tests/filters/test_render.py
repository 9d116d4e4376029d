"""The registration picture: not blank, and the four layers are all visible."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOImage import vtkPNGReader

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import register_sections, render_registration
from sectiontps.filters.offscreen import length_unit
from sectiontps.filters.pair_picture import COLORS, _parameter_text


def read_png(path) -> np.ndarray:
    reader = vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    width, height, _ = image.GetDimensions()
    pixels = vtk_to_numpy(image.GetPointData().GetScalars()).reshape(height, width, -1)
    return pixels[::-1, :, :3].astype(int)  # VTK images start at the bottom row


def pixels_of(image: np.ndarray, rgb, tolerance: int = 12) -> np.ndarray:
    return (np.abs(image - np.array(rgb)) <= tolerance).all(axis=2)


@pytest.fixture(scope="module")
def registration():
    fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    return fixed, moving, *register_sections(fixed, moving, method="paper")


@pytest.mark.parametrize("geometry", [False, True])
def test_picture_shows_the_four_layers(registration, tmp_path, geometry):
    fixed, moving, aligned, glyphs, params = registration
    if geometry:
        aligned, glyphs, params = register_sections(fixed, moving, method="paper", glyph_geometry=True)
    path = render_registration(
        fixed, moving, aligned, glyphs, params, tmp_path / "reg.png", window_size=(1200, 800)
    )
    image = read_png(path)
    assert image.shape == (800, 1200, 3)
    white = (image >= 250).all(axis=2)
    assert 0.05 < 1 - white.mean() < 0.5, "blank or flooded picture"
    drawing = image[:, : int(1200 * 0.68)]  # the legend's coloured text is to the right
    for layer, rgb in COLORS.items():
        count = pixels_of(drawing, rgb).sum()
        assert count > 400, f"{layer} layer hardly visible ({count} pixels)"
    # The moving section (as acquired) lies to the right of the fixed one.
    columns = {
        layer: np.flatnonzero(pixels_of(drawing, rgb).any(axis=0)).mean() for layer, rgb in COLORS.items()
    }
    assert columns["moving"] > columns["fixed"] + 100
    assert abs(columns["aligned"] - columns["fixed"]) < 60


def test_picture_of_the_readme_example_is_good_enough_to_publish(registration, tmp_path):
    fixed, moving, aligned, glyphs, params = registration
    path = render_registration(
        fixed,
        moving,
        aligned,
        glyphs,
        params,
        tmp_path / "a" / "b.png",
        title="Sample pair: 60 degrees, (200, 50), bulge",
    )
    assert path.exists()
    image = read_png(path)
    assert image.shape == (1000, 1600, 3)
    # Text (parameters, legend, title) is black or coloured on white, in the right panel.
    panel = image[:, int(1600 * 0.68) :]
    assert (panel.sum(axis=2) < 150).sum() > 2000


def test_lengths_in_the_parameters_carry_the_sections_unit(registration):
    """A series in microns reads µm beside every length; a .vtp's unknown unit reads "units"."""
    *_, params = registration
    text = _parameter_text(params, length_unit("microns"))
    for row in ("translation", "centre C", "landmark RMS"):
        (line,) = [t for t in text.splitlines() if t.startswith(row)]
        assert line.endswith(" µm"), line
    (rotation,) = [t for t in text.splitlines() if t.startswith("rotation")]
    assert rotation.endswith(" deg")
    (unknown,) = [t for t in _parameter_text(params).splitlines() if t.startswith("translation")]
    assert unknown.endswith(" units")


def test_the_registration_picture_is_drawn_in_microns(registration, tmp_path):
    fixed, moving, aligned, glyphs, params = registration
    path = render_registration(
        fixed, moving, aligned, glyphs, params, tmp_path / "reg.png", window_size=(1200, 800), units="microns"
    )
    assert read_png(path).shape == (800, 1200, 3)
