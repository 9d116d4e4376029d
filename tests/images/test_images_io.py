"""sectiontps.io.images: section images from folders and series, volumes written for Slicer."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sectiontps.io import read_pyreconstruct, read_reconstruct_series
from sectiontps.io.images import (
    NrrdSlabWriter,
    read_image,
    read_image_folder,
    read_series_images,
    write_volume,
)
from sectiontps.resample import SectionImage, VolumeGrid, resample_sections

from .sections import texture

Image = pytest.importorskip("PIL.Image", reason="Pillow writes the PNG files of these tests")


def save_png(path, pixels, dpi=None):
    image = Image.fromarray(pixels)
    image.save(path, dpi=dpi) if dpi else image.save(path)
    return path


def test_a_folder_of_pngs_is_read_in_natural_order_with_the_given_pixel_size(tmp_path):
    for k in (10, 2, 1):
        save_png(tmp_path / f"section{k}.png", np.full((6, 8), k, np.uint8))
    files = read_image_folder(tmp_path, pixel_size=0.25)
    assert [f.path.name for f in files] == ["section1.png", "section2.png", "section10.png"]
    assert files[0].spacing == (0.25, 0.25)
    assert int(files[2].load().pixels[0, 0]) == 10


def test_rgb_png_is_read_with_its_channels(tmp_path):
    rgb = np.stack([texture(20, 30)] * 3, axis=-1)
    image = read_image(save_png(tmp_path / "c.png", rgb))
    assert image.channels == 3
    np.testing.assert_array_equal(image.pixels, rgb)


def test_pngs_of_different_stated_pixel_sizes_are_an_error_without_a_size(tmp_path):
    save_png(tmp_path / "a.png", np.zeros((4, 4), np.uint8), dpi=(2540, 2540))
    save_png(tmp_path / "b.png", np.zeros((4, 4), np.uint8), dpi=(1270, 1270))
    with pytest.raises(ValueError, match=r"different pixel sizes \(10: a.png; 20: b.png\)"):
        read_image_folder(tmp_path)
    assert read_image_folder(tmp_path, pixel_size=1.0)[1].spacing == (1.0, 1.0)


def test_an_empty_folder_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="no section images"):
        read_image_folder(tmp_path)


def test_tiff_pixel_size_comes_from_its_resolution_tags(tmp_path):
    tifffile = pytest.importorskip("tifffile", reason="TIFF images are read with tifffile")
    pixels = np.arange(12, dtype=np.uint16).reshape(3, 4)
    tifffile.imwrite(tmp_path / "s1.tif", pixels, resolution=(2000.0, 2000.0), resolutionunit="CENTIMETER")
    tifffile.imwrite(tmp_path / "s2.tif", pixels, imagej=True, resolution=(2.0, 2.0),
                     metadata={"unit": "um"})
    assert read_image(tmp_path / "s1.tif").spacing == (5.0, 5.0)  # 2000 px per cm: 5 um
    assert read_image(tmp_path / "s2.tif").spacing == (0.5, 0.5)  # ImageJ: 2 px per um
    with pytest.raises(ValueError, match=r"different pixel sizes \(5: s1.tif; 0.5: s2.tif\)"):
        read_image_folder(tmp_path)


def test_tiff_images_are_read_with_their_dtype(tmp_path):
    tifffile = pytest.importorskip("tifffile", reason="TIFF images are read with tifffile")
    pixels = np.arange(12, dtype=np.uint16).reshape(3, 4)
    tifffile.imwrite(tmp_path / "s1.tif", pixels, resolution=(2000.0, 2000.0), resolutionunit="CENTIMETER")
    (file,) = read_image_folder(tmp_path)
    assert file.spacing == (5.0, 5.0)
    assert file.pixel_size_source == "file"
    loaded = file.load()
    assert loaded.dtype == np.uint16
    np.testing.assert_array_equal(loaded.pixels, pixels)


RECONSTRUCT_SECTION = (
    '<?xml version="1.0"?>\n<Section index="{index}" thickness="0.5" alignLocked="false">\n'
    '<Transform dim="1" xcoef="{shift} 1 0 0 0 0" ycoef="0 0 1 0 0 0">\n'
    '{image}<Contour name="domain1" closed="true" points="0 0, 40 0, 40 30, 0 30," />\n</Transform>\n'
    '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">\n'
    '<Contour name="cell" closed="true" points="1 1, 3 1, 3 2," />\n</Transform>\n</Section>\n'
)


def write_reconstruct(folder, sections):
    (folder / "s.ser").write_text('<?xml version="1.0"?>\n<Series index="1" zMidSection="false"></Series>\n')
    for index, (shift, src) in sections.items():
        image = f'<Image mag="0.1" contrast="1" brightness="0" src="{src}" />\n' if src else ""
        (folder / f"s.{index}").write_text(RECONSTRUCT_SECTION.format(index=index, shift=shift, image=image))
    return folder / "s.ser"


def test_a_reconstruct_series_images_resampled_with_its_alignment_line_up(tmp_path):
    block = np.zeros((30, 40), np.uint8)
    block[8:20, 5:15] = 200
    save_png(tmp_path / "a.png", block)
    save_png(tmp_path / "b.png", np.roll(block, 10, axis=1))  # the second image's content 10 px right
    ser = write_reconstruct(tmp_path, {1: (0, "a.png"), 2: (1.0, "b.png")})  # 1 unit = 10 px at mag 0.1
    series = read_reconstruct_series(ser)
    images = read_series_images(ser)
    assert images[1].spacing == (0.1, -0.1)  # y up from the image's lower-left corner
    stack = resample_sections(images, [s.transform for s in series.sections], [s.z for s in series.sections])
    first, second = stack.volume
    np.testing.assert_array_equal(first[stack.volume[0] > 0], second[stack.volume[0] > 0])
    assert np.count_nonzero(first == 200) == np.count_nonzero(block == 200)


def test_a_reconstruct_image_that_is_missing_is_an_error_naming_section_and_file(tmp_path):
    save_png(tmp_path / "a.png", np.zeros((30, 40), np.uint8))
    ser = write_reconstruct(tmp_path, {1: (0, "a.png"), 2: (0, "gone.png")})
    with pytest.raises(ValueError, match=r"section 2 \(s\.2\) references the image .*gone.png, which does"):
        read_series_images(ser)


def test_a_reconstruct_section_without_an_image_gives_none(tmp_path):
    save_png(tmp_path / "a.png", np.zeros((30, 40), np.uint8))
    ser = write_reconstruct(tmp_path, {1: (0, "a.png"), 2: (0, None)})
    assert read_series_images(ser)[1] is None


def test_a_pyreconstruct_series_images_come_from_its_src_dir_with_each_sections_mag(tmp_path):
    (tmp_path / "images").mkdir()
    save_png(tmp_path / "images" / "0.png", np.zeros((10, 20), np.uint8))
    save_png(tmp_path / "images" / "1.png", np.zeros((10, 20), np.uint8))
    section = {"thickness": 0.05, "tforms": {"default": [1, 0, 0, 0, 1, 0]}, "contours": {}}
    data = {"series": {"src_dir": "images", "alignment": "default"},
            "sections": [{**section, "src": "0.png", "mag": 0.5}, {**section, "src": "1.png", "mag": 0.25}]}
    (tmp_path / "d.jser").write_text(json.dumps(data))
    images = read_series_images(tmp_path / "d.jser")
    assert [im.spacing for im in images] == [(0.5, -0.5), (0.25, -0.25)]
    assert len(read_pyreconstruct(tmp_path / "d.jser").sections) == 2
    data["sections"][1]["src"] = "2.png"
    (tmp_path / "d.jser").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"section 1 references the image .*images/2.png"):
        read_series_images(tmp_path / "d.jser")


GRID = VolumeGrid((10.0, -4.0, 2.5), (0.5, 0.25, 2.0), (3, 4, 5))


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_nrrd_is_read_back_by_pynrrd_with_lps_space_directions_and_origin(tmp_path, encoding):
    nrrd = pytest.importorskip("nrrd", reason="pynrrd is the reference NRRD reader")
    volume = np.arange(60, dtype=np.int16).reshape(3, 4, 5)
    write_volume(tmp_path / "v.nrrd", volume, GRID, encoding=encoding)
    data, header = nrrd.read(str(tmp_path / "v.nrrd"))
    assert header["space"] == "left-posterior-superior"
    np.testing.assert_array_equal(header["space directions"], np.diag([0.5, 0.25, 2.0]))
    np.testing.assert_array_equal(header["space origin"], [10.0, -4.0, 2.5])
    np.testing.assert_array_equal(data.transpose(2, 1, 0), volume)


@pytest.mark.parametrize("name", ["v.nrrd", "v.nii.gz", "v.mha"])
def test_simpleitk_reads_back_direction_origin_spacing_and_voxels(tmp_path, name):
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK reads the volumes as Slicer does")
    volume = np.arange(60, dtype=np.uint8).reshape(3, 4, 5)
    write_volume(tmp_path / name, volume, GRID)
    image = sitk.ReadImage(str(tmp_path / name))
    assert image.GetDirection() == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert image.GetOrigin() == GRID.origin
    assert image.GetSpacing() == GRID.spacing
    np.testing.assert_array_equal(sitk.GetArrayFromImage(image), volume)
    # the voxel [k, j, i] is at origin + (i, j, k) * spacing in LPS, as Slicer places it
    assert image.TransformIndexToPhysicalPoint((4, 3, 2)) == (12.0, -3.25, 6.5)


def test_rgb_nrrd_is_a_colour_volume_for_simpleitk(tmp_path):
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK reads the volumes as Slicer does")
    rgb = np.random.default_rng(0).integers(0, 256, (3, 4, 5, 3), dtype=np.uint8)
    write_volume(tmp_path / "c.nrrd", rgb, GRID)
    image = sitk.ReadImage(str(tmp_path / "c.nrrd"))
    assert image.GetNumberOfComponentsPerPixel() == 3
    np.testing.assert_array_equal(sitk.GetArrayFromImage(image), rgb)


def test_a_stack_resampled_slab_by_slab_into_nrrd_equals_the_one_in_memory(tmp_path):
    nrrd = pytest.importorskip("nrrd", reason="pynrrd is the reference NRRD reader")
    images = [SectionImage(np.roll(texture(30, 40), k, axis=0)) for k in range(4)]
    turns = [np.array([[1.0, 0, k], [0, 1.0, -k], [0, 0, 1]]) for k in range(4)]
    memory = resample_sections(images, turns)
    with NrrdSlabWriter(tmp_path / "v.nrrd", memory.grid, np.uint8) as out:
        resample_sections(images, turns, out=out)
    data, _ = nrrd.read(str(tmp_path / "v.nrrd"))
    np.testing.assert_array_equal(data.transpose(2, 1, 0), memory.volume)


def test_an_nrrd_left_unfinished_is_removed_and_says_so(tmp_path):
    with pytest.raises(ValueError, match="only 1 of 3 slices written; file removed"), \
            NrrdSlabWriter(tmp_path / "v.nrrd", GRID, np.uint8) as out:
        out[0] = np.zeros((4, 5), np.uint8)
    assert not (tmp_path / "v.nrrd").exists()
    with pytest.raises(ValueError, match="expected slice 0, got 1"), \
            NrrdSlabWriter(tmp_path / "w.nrrd", GRID, np.uint8) as out:
        out[1] = np.zeros((4, 5), np.uint8)


def test_an_unknown_volume_format_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="unknown volume format"):
        write_volume(tmp_path / "v.xyz", np.zeros((3, 4, 5), np.uint8), GRID)
