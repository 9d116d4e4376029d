"""Resample Sections of the ParaView plugin in Debian's pvbatch, against the library run here.

pv_resample_script.py registers the bent stack of tests/images/bent.py
(five sections, one bent by a known spline) with the plugin's Stack
Registration and resamples its label images with Resample Sections
(Transform rigid and deformation from the Aligned Stack, rigid from the
Sections table, cubic with a background); this side reads the volumes it
wrote and checks them against the same filters run under the test's own
Python. ParaView's Python has no numba: the plugin runs the numpy fallback.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_paraview_plugin import PVBATCH, _environment, _pvbatch_result, _run, user_base  # noqa: E402, F401

SCRIPT = HERE / "pv_resample_script.py"

pytestmark = [
    pytest.mark.paraview,
    pytest.mark.slow,  # pvbatch runs take longer than 10 s
    pytest.mark.skipif(PVBATCH is None, reason="pvbatch not found: install ParaView (Debian: "
                                               "apt-get install paraview python3-paraview)"),
]


def _bent():
    sys.path.insert(0, str(HERE.parents[1]))
    from tests.images.bent import BENT, COLS, LABELS, ROWS, bent_blocks, dice

    return BENT, COLS, LABELS, ROWS, bent_blocks, dice


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """The bent stack written as .vtm files, and the library's own volumes from it."""
    from sectiontps.filters.resample import resample_images
    from sectiontps.filters.stack import StackRegistration

    _, cols, _, rows, bent_blocks, _ = _bent()
    folder = tmp_path_factory.mktemp("pvresample")
    contours, images, truth = bent_blocks()
    contours.save(folder / "contours.vtm")
    images.save(folder / "images.vtm")
    registration = StackRegistration()
    registration.SetInputDataObject(0, contours)
    registration.update_or_raise()
    aligned = registration.GetOutputDataObject(0)
    box = (0.0, cols - 1.0, 0.0, rows - 1.0, 0.0, 8.0)
    ours = {name: resample_images(images, aligned, labels=True, box=box, transform=name)
            for name in ("rigid", "deformation")}
    ours["table"] = resample_images(images, registration.GetOutputDataObject(1), labels=True, box=box)
    ours["cubic"] = resample_images(images, aligned, interpolation="cubic", background=7.0, box=box)
    return folder, box, truth, ours


@pytest.fixture(scope="module")
def run(user_base, stack):  # noqa: F811
    base, _ = user_base
    folder, box, _, _ = stack
    result_file = folder / "result.json"
    args = [PVBATCH, str(SCRIPT), str(result_file), str(folder / "contours.vtm"),
            str(folder / "images.vtm"), *map(str, box)]
    completed = _run(args, env=_environment(PYTHONUSERBASE=str(base)))
    return _pvbatch_result(completed, result_file), completed.stderr


def _read(path) -> tuple:
    import pyvista as pv

    volume = pv.read(path)
    return volume, np.asarray(volume.active_scalars)


def test_the_volume_has_the_grid_the_box_asks_for(run):
    result, _ = run
    for name in ("rigid", "deformation", "table"):
        volume = result["volumes"][name]
        assert volume["dimensions"] == [200, 160, 5], name
        assert volume["spacing"] == [1.0, 1.0, 2.0], name
        assert volume["origin"] == [0.0, 0.0, 0.0], name
        assert volume["array"] == "Labels", name
        assert volume["type"] == "unsigned char", name


def test_pvbatch_gives_the_volumes_this_python_gives(run, stack):
    result, _ = run
    _, _, _, ours = stack
    for name in ("rigid", "deformation", "table", "cubic"):
        report = result["volumes"].get(name) or result["cubic_background"]
        volume, values = _read(report["file"])
        assert volume.dimensions == ours[name].dimensions, name
        mine = np.asarray(ours[name].active_scalars)
        # Debian's numpy and scipy register the stack to round-off of ours: a boundary voxel may flip
        assert np.mean(values == mine) > 0.999, name
        assert np.abs(values.astype(int) - mine).max() <= (3 if name != "cubic" else 255), name


def test_in_pvbatch_the_deformation_path_unbends_the_bent_section(run, stack):
    bent, cols, labels, rows, _, dice = _bent()
    result, _ = run
    _, _, truth, _ = stack
    rigid = _read(result["volumes"]["rigid"]["file"])[1].reshape(5, rows, cols)[bent]
    warped = _read(result["volumes"]["deformation"]["file"])[1].reshape(5, rows, cols)[bent]
    assert set(np.unique(warped)) <= {0, 1, 2, 3}  # labels never blended
    rigid_dice = [dice(rigid, truth, label) for label in labels]
    warped_dice = [dice(warped, truth, label) for label in labels]
    assert all(w > r for w, r in zip(warped_dice, rigid_dice, strict=True))
    assert min(warped_dice) >= 0.97


def test_cubic_interpolation_and_the_background_reach_the_library(run):
    result, _ = run
    report = result["cubic_background"]
    assert report["range"][0] == 0.0  # label 0 inside the image, 7 only outside it
    _, values = _read(report["file"])
    volume = values.reshape(5, 160, 200)
    assert np.any(volume == 7)  # the turned sections leave corners of the box uncovered


def test_the_properties_are_described_with_their_entries(run):
    result, _ = run
    properties = result["describe"]["properties"]
    assert properties["Transform"]["entries"] == ["rigid", "stored", "deformation"]
    assert properties["Interpolation"]["entries"] == ["linear", "nearest", "cubic"]
    assert properties["Box"]["elements"] == 6
    for name in ("Labels", "Background", "PixelSize", "SectionSpacing", "MemoryBudget"):
        assert properties[name]["doc"], name
    assert result["describe"]["label"] == "Resample Sections"


def test_deformation_from_the_table_is_an_error_in_paraview_without_a_crash(run):
    result, stderr = run
    assert result["done"]
    assert result["deformation_from_table_points"] == 0
    part = re.search(r"=== CASE deformation_from_table\n(.*?)=== CASE end", stderr, re.S)
    assert part is not None, stderr[-2000:]
    assert "needs the pairwise splines, which only the aligned stack carries" in part.group(1)
