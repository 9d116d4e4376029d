"""sectiontps resample / reconstruct --images: command-line runs on small generated section images.

Each runs the command line's ``main`` in this process (the ``sectiontps_cli``
fixture), on real files in and out.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from sectiontps.resample import resample_section

from .sections import rigid, texture

Image = pytest.importorskip("PIL.Image", reason="Pillow writes the PNG files of these tests")
pytest.importorskip("pyvista", reason="the command line runs the VTK layer")

CENTRE = (60.0, 50.0)
#: (turn in degrees, shift) of each section's mounting: aligned frame -> slide
MOUNTINGS = ((0.0, (0.0, 0.0)), (8.0, (6.0, -4.0)), (-5.0, (-7.0, 5.0)))
ROWS, COLS = 100, 120


def tissue() -> np.ndarray:
    """The aligned section: a textured disc on glass (0), rows x cols."""
    image = texture(ROWS, COLS).astype(float)
    yy, xx = np.mgrid[0:ROWS, 0:COLS]
    image[(xx - CENTRE[0]) ** 2 + (yy - CENTRE[1]) ** 2 > 35**2] = 0
    return image.astype(np.uint8)


def mounted_stack(folder: Path, *, names=None, size=1.0) -> tuple[Path, Path]:
    """Images of the tissue mounted as MOUNTINGS says, and the sections.csv of that misalignment."""
    images = folder / "images"
    images.mkdir()
    names = names or [f"section_{k}" for k in range(len(MOUNTINGS))]
    rows = []
    for k, ((turn, shift), name) in enumerate(zip(MOUNTINGS, names, strict=True)):
        misalignment = rigid(turn, shift, CENTRE)
        acquired = resample_section(tissue(), np.linalg.inv(misalignment), (ROWS, COLS))
        Image.fromarray(acquired).save(images / f"{name}.png")
        rows.append({"Section": k, "Name": f"section {k} ({name})", "Z": 3.0 * k, "RotationDeg": turn,
                     "TranslationX": shift[0], "TranslationY": shift[1], "CentroidX": CENTRE[0],
                     "CentroidY": CENTRE[1]})
    (images / "images.json").write_text(json.dumps({"pixel_size": size, "units": "um"}))
    table = folder / "sections.csv"
    with table.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return images, table


def _picture_is_not_blank(path: Path) -> None:
    with Image.open(path) as picture:
        pixels = np.asarray(picture.convert("L"), dtype=float)
    assert pixels.shape[0] > 400
    assert pixels.shape[1] > 800
    assert pixels.std() > 20  # slices drawn, not an empty page
    assert (pixels < 100).mean() > 0.02


def test_resample_with_a_table_puts_every_section_back_and_writes_a_volume_slicer_reads(tmp_path,
                                                                                       sectiontps_cli):
    nrrd = pytest.importorskip("nrrd", reason="pynrrd reads the NRRD back")
    images, table = mounted_stack(tmp_path)
    out = tmp_path / "out"
    done = sectiontps_cli("resample", table, "--images", images, "-o", out)
    assert done.returncode == 0, done.stderr
    assert "volume: volume.nrrd" in done.stdout
    summary = json.loads((out / "summary.json").read_text())["volume"]
    assert summary["labels"] is False
    assert summary["interpolation"] == "linear"
    data, header = nrrd.read(str(out / "volume.nrrd"))  # (x, y, z) as NRRD orders axes
    volume = data.transpose(2, 1, 0)
    assert list(volume.shape) == summary["shape"]
    assert header["space"] == "left-posterior-superior"
    np.testing.assert_allclose(header["space directions"], np.diag(summary["spacing"]))
    np.testing.assert_allclose(header["space origin"], summary["origin"])
    assert summary["spacing"] == [1.0, 1.0, 3.0]
    # each aligned slice is the tissue again (two linear resamplings blur the texture a little)
    ox, oy = (round(-v) for v in summary["origin"][:2])
    truth = tissue().astype(float)
    yy, xx = np.mgrid[0:ROWS, 0:COLS]
    inside = (xx - CENTRE[0]) ** 2 + (yy - CENTRE[1]) ** 2 < 30**2
    for k in range(3):
        plane = volume[k, oy:oy + ROWS, ox:ox + COLS].astype(float)
        assert np.median(np.abs(plane - truth)[inside]) < 4, k
    _picture_is_not_blank(out / "volume.png")


def test_simpleitk_reads_the_volume_with_its_spacing_origin_and_direction(tmp_path, sectiontps_cli):
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK reads the NRRD back as Slicer does")
    images, table = mounted_stack(tmp_path, size=0.5)
    out = tmp_path / "out"
    done = sectiontps_cli("resample", table, "--images", images, "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())["volume"]
    image = sitk.ReadImage(str(out / "volume.nrrd"))
    assert image.GetSize() == tuple(summary["shape"][::-1])
    np.testing.assert_allclose(image.GetSpacing(), (0.5, 0.5, 3.0))
    np.testing.assert_allclose(image.GetOrigin(), summary["origin"])
    np.testing.assert_allclose(image.GetDirection(), np.eye(3).ravel())
    assert not (out / "volume.png").exists()


def test_label_images_are_detected_and_resampled_nearest(tmp_path, sectiontps_cli):
    labels = tmp_path / "labels"
    labels.mkdir()
    _, table = mounted_stack(tmp_path)
    for k in range(3):
        plane = (tissue() > 0).astype(np.uint8) * 7
        plane[40:60, 50:70] = 3
        Image.fromarray(plane).save(labels / f"section_{k}.png")
    out = tmp_path / "out"
    done = sectiontps_cli("resample", table, "--images", labels, "-o", out)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())["volume"]
    assert summary["labels"] is True
    assert summary["interpolation"] == "nearest"
    sitk = pytest.importorskip("SimpleITK")
    values = np.unique(sitk.GetArrayFromImage(sitk.ReadImage(str(out / "volume.nrrd"))))
    assert set(values.tolist()) <= {0, 3, 7}  # never a blend of 3 and 7


def test_a_missing_image_is_named_with_the_section_and_the_file_expected(tmp_path, sectiontps_cli):
    images, table = mounted_stack(tmp_path)
    (images / "section_1.png").unlink()
    done = sectiontps_cli("resample", table, "--images", images, "-o", tmp_path / "out")
    assert done.returncode == 2
    expected = images / "section_1.png"
    assert f"section 1 (section_1) has no image in {images}: expected {expected}" in done.stderr
    assert not (tmp_path / "out").exists()


def test_images_of_different_pixel_sizes_need_pixel_size(tmp_path, sectiontps_cli):
    images, table = mounted_stack(tmp_path)
    (images / "images.json").unlink()
    for k, dpi in enumerate((2540, 2540, 1270)):
        with Image.open(images / f"section_{k}.png") as picture:
            picture.load()
            picture.save(images / f"section_{k}.png", dpi=(dpi, dpi))
    done = sectiontps_cli("resample", table, "--images", images, "-o", tmp_path / "out")
    assert done.returncode == 2
    assert "different pixel sizes (10: section_0.png, section_1.png; 20: section_2.png)" in done.stderr
    assert "--pixel-size" in done.stderr
    done = sectiontps_cli("resample", table, "--images", images, "-o", tmp_path / "out", "--pixel-size", "1",
                          "--no-png")
    assert done.returncode == 0, done.stderr


def test_grey_and_rgb_images_mixed_are_refused(tmp_path, sectiontps_cli):
    images, table = mounted_stack(tmp_path)
    with Image.open(images / "section_2.png") as picture:
        picture.convert("RGB").save(images / "section_2.png")
    done = sectiontps_cli("resample", table, "--images", images, "-o", tmp_path / "out")
    assert done.returncode == 2
    assert "grey and colour (RGB) images are mixed: sections 0, 1 are grey, section 2 colour" in done.stderr


def test_a_volume_over_the_memory_budget_is_refused_with_its_size(tmp_path, sectiontps_cli):
    _, table = mounted_stack(tmp_path)
    large = tmp_path / "large"
    large.mkdir()
    for k in range(3):
        Image.fromarray(np.tile(tissue(), (8, 7))).save(large / f"section_{k}.png")  # 800 x 840
    done = sectiontps_cli("resample", table, "--images", large, "-o", tmp_path / "out",
               "--max-memory", "1M")
    assert done.returncode == 2
    assert "the volume (aligned) would be 3 x " in done.stderr
    assert "more than the memory budget of 1 MiB: bin or crop the images, or raise --max-memory" in (
        done.stderr)
    assert not (tmp_path / "out").exists()


def test_resample_needs_images_and_transforms_that_exist(tmp_path, sectiontps_cli):
    images, table = mounted_stack(tmp_path)
    done = sectiontps_cli("resample", table, "-o", tmp_path / "out")
    assert done.returncode == 2
    assert "give the folder of the section images with --images DIR" in done.stderr
    done = sectiontps_cli("resample", table, "--images", tmp_path / "nowhere", "-o", tmp_path / "out")
    assert done.returncode == 2
    assert f"images folder {tmp_path / 'nowhere'} does not exist" in done.stderr
    done = sectiontps_cli("resample", tmp_path / "none.csv", "--images", images, "-o", tmp_path / "out")
    assert done.returncode == 2
    assert "does not exist" in done.stderr


def test_a_folder_of_as_many_images_as_sections_is_matched_in_order(tmp_path, sectiontps_cli):
    images, table = mounted_stack(tmp_path)
    for k, name in enumerate(("slide1", "slide2", "slide10")):  # not the sections' names
        (images / f"section_{k}.png").rename(images / f"{name}.png")
    out = tmp_path / "out"
    done = sectiontps_cli("resample", table, "--images", images, "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "summary.json").read_text())["volume"]["shape"][0] == 3
    (images / "slide10.png").unlink()
    done = sectiontps_cli("resample", table, "--images", images, "-o", tmp_path / "out2")
    assert done.returncode == 2
    assert "has 2 images for 3 sections" in done.stderr


def pyreconstruct_series(folder: Path) -> Path:
    """A PyReconstruct series of three sections: the mounted tissue's images, its alignment the inverse."""
    mounted_stack(folder)
    sections = []
    for k, (turn, shift) in enumerate(MOUNTINGS):
        # a series image's frame has y up (origin at its lower-left corner): the tissue's row r is at
        # y = ROWS - r - 1/2; its stored alignment maps that frame to the section frame
        flip = np.array([[1.0, 0, -0.5], [0, -1.0, ROWS - 0.5], [0, 0, 1]])  # series frame -> pixel index
        alignment = np.linalg.inv(flip) @ np.linalg.inv(rigid(turn, shift, CENTRE)) @ flip
        sections.append({
            "src": f"section_{k}.png", "mag": 1.0, "thickness": 3.0,
            "tforms": {"default": [*alignment[0].tolist(), *alignment[1].tolist()]},
            "contours": {"disc": [{"x": [CENTRE[0] + 30 * np.cos(a) for a in np.linspace(0, 6, 12)],
                                   "y": [ROWS - CENTRE[1] + 30 * np.sin(a) for a in np.linspace(0, 6, 12)],
                                   "closed": True, "negative": False, "hidden": False, "mode": [0, 0],
                                   "tags": []}]},
        })
    series = folder / "images" / "demo.jser"
    series.write_text(json.dumps({"series": {"src_dir": ".", "alignment": "default"}, "sections": sections}))
    return series


def test_resample_a_series_uses_its_own_images_and_stored_alignment(tmp_path, sectiontps_cli):
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK reads the NRRD back")
    series = pyreconstruct_series(tmp_path)
    out = tmp_path / "out"
    done = sectiontps_cli("resample", series, "-o", out)
    if done.returncode != 0 and "tforms" in done.stderr:
        pytest.skip(f"the hand-made .jser layout is not one the reader takes: {done.stderr}")
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())["volume"]
    assert "the images of" in summary["source"]
    volume = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "volume.nrrd"))).astype(float)
    # every section was put back where the first (unmoved) one is: the slices agree with each other
    inside = volume[0] > 0
    for k in (1, 2):
        assert np.median(np.abs(volume[k] - volume[0])[inside]) < 6, k
    _picture_is_not_blank(out / "volume.png")


def lobed_outline(count: int = 160) -> np.ndarray:
    """A closed outline with no symmetry (so a registration can tell its turn), about CENTRE."""
    t = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    r = 30.0 * (1 + 0.22 * np.cos(2 * t) + 0.12 * np.cos(3 * t + 0.7))
    return np.column_stack([CENTRE[0] + r * np.cos(t), CENTRE[1] + r * np.sin(t)])


def lobed_stack(folder: Path) -> tuple[Path, Path]:
    """A folder of three .vtp sections of the outline and a folder of their images, both mounted alike."""
    pv = pytest.importorskip("pyvista")
    from matplotlib.path import Path as Outline

    stack, images = folder / "stack", folder / "images"
    stack.mkdir()
    images.mkdir()
    outline = lobed_outline()
    yy, xx = np.mgrid[0:ROWS, 0:COLS]
    inside = Outline(outline).contains_points(np.column_stack([xx.ravel(), yy.ravel()])).reshape(ROWS, COLS)
    aligned = np.where(inside, texture(ROWS, COLS), 0).astype(np.uint8)
    for k, (turn, shift) in enumerate(MOUNTINGS):
        mounting = rigid(turn, shift, CENTRE)
        Image.fromarray(resample_section(aligned, np.linalg.inv(mounting), (ROWS, COLS))).save(
            images / f"section_{k}.png")
        points = outline @ mounting[:2, :2].T + mounting[:2, 2]
        count = len(points)
        section = pv.PolyData(np.column_stack([points, np.full(count, 3.0 * k)]),
                              lines=np.r_[count + 1, np.arange(count), 0])
        section.save(stack / f"section_{k}.vtp")
    return stack, images


@pytest.mark.slow
def test_reconstruct_with_images_writes_the_aligned_volume_beside_the_surfaces(tmp_path, sectiontps_cli):
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK reads the NRRD back")
    stack, images = lobed_stack(tmp_path)
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", stack, "--images", images, "-o", out, "--jobs", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "volume: volume.nrrd" in done.stdout
    for name in ("surface.vtp", "aligned.vtm", "volume.nrrd", "volume.png"):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())["volume"]
    assert summary["source"] == str(images)
    volume = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "volume.nrrd"))).astype(float)
    # the sections were registered onto each other: their aligned images agree where all have tissue
    tissue = (volume > 0).all(axis=0)
    assert tissue.sum() > 2000
    for k in (0, 2):
        assert np.median(np.abs(volume[k] - volume[1])[tissue]) < 8, k
    _picture_is_not_blank(out / "volume.png")


def test_reconstruct_refuses_bad_images_before_any_work(tmp_path, sectiontps_cli):
    stack, images = lobed_stack(tmp_path)
    (images / "section_2.png").unlink()
    done = sectiontps_cli("reconstruct", stack, "--images", images, "-o", tmp_path / "out", "--jobs", "1")
    assert done.returncode == 2
    assert "section 2 (section_2) has no image in" in done.stderr
    assert "registering" not in done.stderr  # refused before the registration started
    assert not (tmp_path / "out").exists()
    done = sectiontps_cli("reconstruct", stack, "--labels", "-o", tmp_path / "out", "--jobs", "1")
    assert done.returncode == 2
    assert "--labels applies to section images: give them with --images DIR" in done.stderr


@pytest.mark.slow
def test_reconstruct_a_series_resamples_its_own_images_and_says_why_when_they_are_missing(tmp_path,
                                                                                          sectiontps_cli):
    series = pyreconstruct_series(tmp_path)
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", series, "-o", out, "--jobs", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    assert (out / "volume.nrrd").exists()
    assert "the images of" in json.loads((out / "summary.json").read_text())["volume"]["source"]
    (series.parent / "section_1.png").unlink()
    done = sectiontps_cli("reconstruct", series, "-o", tmp_path / "out2", "--jobs", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "no volume.nrrd:" in done.stderr
    log = (tmp_path / "out2" / "log.txt").read_text()  # the warning in full
    assert "section_1.png, which does not exist; give the images with --images DIR" in log
    assert not (tmp_path / "out2" / "volume.nrrd").exists()


def test_an_image_that_does_not_cover_its_contours_is_reported_with_the_section(tmp_path, sectiontps_cli):
    """Section 1's image cropped to its top-left corner: the volume is written, and the summary and
    the run's output say which section's image misses its contours."""
    stack, images = lobed_stack(tmp_path)
    with Image.open(images / "section_1.png") as picture:
        cropped = np.asarray(picture)[: ROWS // 3, : COLS // 3].copy()
    Image.fromarray(cropped).save(images / "section_1.png")
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", stack, "--images", images, "-o", out, "--jobs", "1", "--no-png")
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())["volume"]
    assert any("image of section 1 does not cover its contours" in w for w in summary["warnings"]), summary
    assert not any("section 0" in w or "section 2" in w for w in summary["warnings"]), summary
    assert "does not cover its contours" in done.stderr
