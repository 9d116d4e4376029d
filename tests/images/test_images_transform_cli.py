"""``--image-transform`` of ``sectiontps reconstruct`` and ``resample``: runs on a bent stack.

The command line's ``main`` runs in this process (the ``sectiontps_cli``
fixture), on real files in and out.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from .bent import BENT, COLS, LABELS, ROWS, bent_blocks, dice

Image = pytest.importorskip("PIL.Image", reason="Pillow writes the PNG files of these tests")
pytest.importorskip("pyvista", reason="the command line runs the VTK layer")
nrrd = pytest.importorskip("nrrd", reason="pynrrd reads the volume back")

#: Exit code of a usage error.
USAGE = 2


@pytest.fixture(scope="module")
def bent_files(tmp_path_factory):
    """A folder of five .vtp sections (section BENT bent), their label images and the truth."""
    root = tmp_path_factory.mktemp("bent")
    stack, images = root / "stack", root / "images"
    stack.mkdir()
    images.mkdir()
    contours, blocks, truth = bent_blocks()
    for k in range(contours.n_blocks):
        contours[k].save(stack / f"section_{k}.vtp")
        Image.fromarray(blocks[k]["Labels"].reshape(ROWS, COLS)).save(images / f"section_{k}.png")
    (images / "images.json").write_text(json.dumps({"pixel_size": 1.0, "labels": True}))
    return stack, images, truth


@pytest.fixture(scope="module")
def reconstructed(bent_files, tmp_path_factory, sectiontps_cli):
    """``reconstruct --images`` run with each ``--image-transform``: {transform: output folder}."""
    stack, images, _ = bent_files
    outputs = {}
    for transform in ("rigid", "deformation"):
        out = tmp_path_factory.mktemp(transform) / "out"
        done = sectiontps_cli("reconstruct", stack, "--images", images, "-o", out, "--jobs", "1", "--no-png",
                   "--image-transform", transform)
        assert done.returncode == 0, done.stderr[-3000:]
        assert "volume: volume.nrrd" in done.stdout
        outputs[transform] = out
    return outputs


def truth_on_grid(truth: np.ndarray, summary: dict) -> np.ndarray:
    """The truth's labels at the volume's voxels (nearest pixel, 0 outside): the reference is the truth."""
    _, ny, nx = summary["shape"]
    (x0, y0, _), (sx, sy, _) = summary["origin"], summary["spacing"]
    x = np.rint(x0 + sx * np.arange(nx)).astype(int)
    y = np.rint(y0 + sy * np.arange(ny)).astype(int)
    xx, yy = np.meshgrid(x, y)
    inside = (xx >= 0) & (xx < COLS) & (yy >= 0) & (yy < ROWS)
    out = np.zeros((ny, nx), truth.dtype)
    out[inside] = truth[yy[inside], xx[inside]]
    return out


def section_dice(folder: Path, truth: np.ndarray, section: int) -> list[float]:
    summary = json.loads((folder / "summary.json").read_text())["volume"]
    volume, _ = nrrd.read(str(folder / "volume.nrrd"), index_order="C")
    assert volume.shape == tuple(summary["shape"])
    return [dice(volume[section], truth_on_grid(truth, summary), label) for label in LABELS]


@pytest.mark.slow
def test_reconstruct_deformation_unbends_the_bent_section_where_rigid_does_not(bent_files, reconstructed):
    _, _, truth = bent_files
    rigid = section_dice(reconstructed["rigid"], truth, BENT)
    warped = section_dice(reconstructed["deformation"], truth, BENT)
    assert min(rigid) < 0.9  # the bend moved the right organ off itself
    assert all(w > r for w, r in zip(warped, rigid, strict=True))
    assert min(warped) >= 0.97
    for k in (0, 1, 2, 4):  # the straight sections stay where they were
        assert min(section_dice(reconstructed["deformation"], truth, k)) >= 0.99, k
    volume, _ = nrrd.read(str(reconstructed["deformation"] / "volume.nrrd"), index_order="C")
    assert set(np.unique(volume)) <= {0, *LABELS}  # labels never blended


@pytest.mark.slow
def test_the_choice_is_recorded_in_the_summary_and_the_log(reconstructed):
    for transform, folder in reconstructed.items():
        assert json.loads((folder / "summary.json").read_text())["volume"]["transform"] == transform
    assert "deformation" in (reconstructed["deformation"] / "log.txt").read_text().split("volume:")[-1]


@pytest.mark.slow
def test_resample_from_the_aligned_stack_gives_the_volume_reconstruct_gives(bent_files, reconstructed,
                                                                           tmp_path, sectiontps_cli):
    _, images, _ = bent_files
    made = reconstructed["deformation"]
    out = tmp_path / "resampled"
    done = sectiontps_cli("resample", made / "aligned.vtm", "--images", images, "-o", out, "--no-png",
               "--image-transform", "deformation")
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["volume"]["transform"] == "deformation"
    again, _ = nrrd.read(str(out / "volume.nrrd"), index_order="C")
    first, _ = nrrd.read(str(made / "volume.nrrd"), index_order="C")
    np.testing.assert_array_equal(again, first)


@pytest.mark.slow
def test_deformation_from_a_table_alone_is_a_usage_error_that_asks_for_the_aligned_stack(
        bent_files, reconstructed, tmp_path, sectiontps_cli):
    _, images, _ = bent_files
    table = tmp_path / "sections.csv"  # no aligned.vtm beside it: the rigid alignment only
    shutil.copy(reconstructed["rigid"] / "sections.csv", table)
    out = tmp_path / "out"
    done = sectiontps_cli("resample", table, "--images", images, "-o", out, "--image-transform",
                          "deformation")
    assert done.returncode == USAGE, done.stderr
    assert "--image-transform deformation" in done.stderr
    assert "aligned.vtm" in done.stderr
    assert not out.exists()
    # the table is fine for rigid
    rigid = sectiontps_cli("resample", table, "--images", images, "-o", out, "--no-png")
    assert rigid.returncode == 0, rigid.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["volume"]["transform"] == "rigid"


def test_image_transform_without_images_is_a_usage_error(bent_files, tmp_path, sectiontps_cli):
    stack, _, _ = bent_files
    done = sectiontps_cli("reconstruct", stack, "-o", tmp_path / "out", "--image-transform", "deformation")
    assert done.returncode == USAGE
    assert "--image-transform applies to section images" in done.stderr
    assert not (tmp_path / "out").exists()
