"""ResampleSections in a VTK pipeline: section images + StackRegistration's alignment -> a volume."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPartitionedDataSetCollection, vtkTable

from sectiontps.filters.base import FilterError
from sectiontps.filters.convert import array_from_numpy
from sectiontps.filters.resample import ResampleSections, ResampleSectionsWarning, resample_images
from sectiontps.filters.stack import StackRegistration
from sectiontps.resample import resample_section

from .sections import rigid, texture

ROWS, COLS = 120, 160
CENTRE = np.array([80.0, 60.0])
TURNS = [(6, (4, -3)), (-5, (-6, 2)), (0, (0, 0)), (4, (3, 5)), (-3, (-2, -4))]


def outline() -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    r = 40 + 8 * np.cos(2 * t) + 5 * np.sin(3 * t)
    return np.column_stack([CENTRE[0] + 1.2 * r * np.cos(t), CENTRE[1] + 0.9 * r * np.sin(t)])


def truth_image() -> np.ndarray:
    from matplotlib.path import Path as Polygon

    yy, xx = np.mgrid[0:ROWS, 0:COLS]
    inside = Polygon(outline()).contains_points(np.column_stack([xx.ravel(), yy.ravel()])).reshape(ROWS, COLS)
    return np.where(inside, np.maximum(texture(ROWS, COLS), 30), 0).astype(np.uint8)


def image_data(pixels, name="Stain") -> pv.ImageData:
    image = pv.ImageData(dimensions=(pixels.shape[1], pixels.shape[0], 1))
    image.point_data[name] = pixels.reshape(pixels.shape[0] * pixels.shape[1], -1).squeeze()
    return image


def mounted_stack(labels=False):
    """Contours and images of the same sections, each mounted by its turn and shift."""
    truth = truth_image()
    if labels:
        truth = np.where(truth > 0, np.where(truth > 120, 2, 1), 0).astype(np.uint8)
    contours, images = pv.MultiBlock(), pv.MultiBlock()
    for k, (angle, shift) in enumerate(TURNS):
        mounting = rigid(angle, shift, CENTRE)  # aligned frame -> section as acquired
        points = outline() @ mounting[:2, :2].T + mounting[:2, 2]
        contours.append(pv.PolyData(np.column_stack([points, np.full(100, 2.0 * k)]),
                                    lines=np.r_[101, np.arange(100), 0]), f"section {k}")
        kind = "nearest" if labels else "linear"
        images.append(image_data(resample_section(truth, np.linalg.inv(mounting), (ROWS, COLS),
                                                  interpolation=kind)), f"section {k}")
    return contours, images, truth


@pytest.fixture(scope="module")
def aligned():
    contours, images, truth = mounted_stack()
    registration = StackRegistration()
    registration.SetInputDataObject(0, contours)
    registration.update_or_raise()
    return registration.GetOutputDataObject(0), images, truth, registration.GetOutputDataObject(1)


def test_mounted_section_images_aligned_by_stack_registration_line_up_with_the_reference(aligned):
    stack, images, _truth, _ = aligned
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, stack)
    algorithm.update_or_raise()
    volume = pv.wrap(algorithm.GetOutputDataObject(0))
    nx, ny, nz = volume.dimensions
    assert nz == 5
    assert volume.spacing == (1.0, 1.0, 2.0)
    values = volume["Stain"].reshape(nz, ny, nx)
    assert values.dtype == np.uint8
    reference = values[2]  # the middle section was not moved
    inner = (reference > 0) & (np.abs(np.gradient(reference.astype(float))[0]) < 20)
    for k in range(nz):
        assert np.median(np.abs(values[k][inner].astype(int) - reference[inner])) <= 3, k


def test_label_images_are_resampled_nearest_and_never_blended(aligned):
    stack = aligned[0]
    _, labels, _ = mounted_stack(labels=True)
    algorithm = ResampleSections()
    algorithm.SetLabels(True)
    algorithm.SetInputDataObject(0, labels)
    algorithm.SetInputDataObject(1, stack)
    algorithm.update_or_raise()
    values = pv.wrap(algorithm.GetOutputDataObject(0))["Stain"]
    assert set(np.unique(values)) == {0, 1, 2}


def test_a_partitioned_collection_of_rgb_images_gives_a_colour_volume(aligned):
    stack = aligned[0]
    _, grey, _ = mounted_stack()
    collection = vtkPartitionedDataSetCollection()
    for k in range(grey.n_blocks):
        pixels = grey[k]["Stain"].reshape(ROWS, COLS)
        collection.SetPartition(k, 0, image_data(np.stack([pixels, pixels // 2, 255 - pixels], axis=-1)))
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, collection)
    algorithm.SetInputDataObject(1, stack)
    algorithm.update_or_raise()
    scalars = pv.wrap(algorithm.GetOutputDataObject(0))["Stain"]
    assert scalars.shape[1] == 3


def test_a_section_without_an_image_is_kept_as_background_and_reported(aligned, expect_vtk_warning):
    stack, images, _, _ = aligned
    holes = pv.MultiBlock([images[0], images[1], vtkImageData(), images[3], images[4]])
    algorithm = ResampleSections()
    algorithm.SetBackground(5)
    algorithm.SetInputDataObject(0, holes)
    algorithm.SetInputDataObject(1, stack)
    with expect_vtk_warning("section 2 has no image: its slice holds the background"):
        assert algorithm.Update()
    volume = pv.wrap(algorithm.GetOutputDataObject(0))
    nx, ny, nz = volume.dimensions
    assert np.all(volume["Stain"].reshape(nz, ny, nx)[2] == 5)
    assert algorithm.result.missing == (2,)


def test_an_image_that_does_not_cover_its_contours_is_reported_by_section(aligned, expect_vtk_warning):
    stack, images, _, _ = aligned
    small = image_data(np.zeros((30, 40), np.uint8))
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, pv.MultiBlock([images[0], small, images[2], images[3], images[4]]))
    algorithm.SetInputDataObject(1, stack)
    with expect_vtk_warning("the image of section 1 does not cover its contours"):
        assert algorithm.Update()


def test_a_table_without_the_centroids_does_not_say_about_which_point_sections_turn(
    aligned, expect_vtk_error
):
    """StackRegistration's table carries CentroidX/Y; one without them cannot place a turned section."""
    _, images, _, table = aligned
    assert table.GetColumnByName("CentroidX") is not None
    bare = vtkTable()
    for k in range(table.GetNumberOfColumns()):
        column = table.GetColumn(k)
        if column.GetName() not in ("CentroidX", "CentroidY"):
            bare.AddColumn(column)
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, bare)
    with expect_vtk_error("which it does not give (columns CentroidX, CentroidY)"):
        assert not algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0


def test_a_table_with_the_aligned_centroids_gives_the_same_volume_as_the_stack(aligned):
    stack, images, _, table = aligned
    by_stack = ResampleSections()
    by_stack.SetInputDataObject(0, images)
    by_stack.SetInputDataObject(1, stack)
    by_stack.update_or_raise()
    full = vtkTable()
    full.ShallowCopy(table)
    sections = pv.wrap(stack)
    centroids = np.zeros((5, 2))
    for row in range(table.GetNumberOfRows()):
        k = int(table.GetColumnByName("Section").GetValue(row))
        centroids[row] = _area_centroid(np.asarray(sections[k].points)[:, :2])
    full.AddColumn(array_from_numpy(centroids[:, 0], "CentroidX"))
    full.AddColumn(array_from_numpy(centroids[:, 1], "CentroidY"))
    by_table = ResampleSections()
    by_table.SetInputDataObject(0, images)
    by_table.SetInputDataObject(1, full)
    by_table.update_or_raise()
    a = pv.wrap(by_stack.GetOutputDataObject(0))
    b = pv.wrap(by_table.GetOutputDataObject(0))
    assert a.dimensions == b.dimensions
    assert np.mean(np.abs(a["Stain"].astype(int) - b["Stain"]) <= 1) > 0.999


def _area_centroid(points):
    from sectiontps import area_centroid

    return area_centroid(points)


def test_an_output_over_the_memory_budget_fails_the_vtk_way_with_the_size(aligned, expect_vtk_error):
    stack, images, _, _ = aligned
    algorithm = ResampleSections()
    algorithm.SetMemoryBudget(10_000)
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, stack)
    with expect_vtk_error("over the memory budget of 9.8 KiB"):
        assert not algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
    assert "needs" in algorithm.last_error


def test_grey_and_colour_images_mixed_fail_the_vtk_way(aligned, expect_vtk_error):
    stack, images, _, _ = aligned
    colour = image_data(np.zeros((ROWS, COLS, 3), np.uint8))
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, pv.MultiBlock([images[0], colour, images[2], images[3], images[4]]))
    algorithm.SetInputDataObject(1, stack)
    with expect_vtk_error("grey and colour images are mixed: sections 0, 2, 3, 4 are grey, section 1 has"):
        assert not algorithm.Update()


def test_images_of_different_pixel_sizes_fail_without_a_pixel_size(aligned, expect_vtk_error):
    stack, images, _, _ = aligned
    fine = image_data(np.zeros((2 * ROWS, 2 * COLS), np.uint8))
    fine.spacing = (0.5, 0.5, 1.0)
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, pv.MultiBlock([images[0], fine, images[2], images[3], images[4]]))
    algorithm.SetInputDataObject(1, stack)
    with expect_vtk_error("different pixel sizes"):
        assert not algorithm.Update()
    algorithm.SetPixelSize(1.0)
    assert algorithm.Update()


def test_a_box_sets_the_output_extent(aligned):
    stack, images, _, _ = aligned
    volume = resample_images(list(images), stack, box=(20, 59, 10, 39, 0, 8))
    assert volume.dimensions == (40, 30, 5)
    assert volume.origin == (20.0, 10.0, 0.0)


def test_resample_images_raises_the_filter_error_and_rejects_bad_properties(aligned):
    stack, images, _, _ = aligned
    with pytest.raises(FilterError, match="the aligned stack has 5 sections for 2 section images"):
        resample_images([images[0], images[1]], stack)
    with pytest.raises(ValueError, match="Interpolation must be one of"):
        ResampleSections().SetInterpolation("spline")
    with pytest.warns(ResampleSectionsWarning, match="section 1 has no image"):
        resample_images([images[0], None, images[2], images[3], images[4]], stack)


def test_in_a_pipeline_after_stack_registration_the_volume_is_written_as_vti(tmp_path):
    from vtkmodules.vtkIOXML import vtkXMLImageDataReader, vtkXMLImageDataWriter

    contours, images, _ = mounted_stack()
    registration = StackRegistration()
    registration.SetInputDataObject(0, contours)
    algorithm = ResampleSections()
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputConnection(1, registration.GetOutputPort(0))
    writer = vtkXMLImageDataWriter()
    writer.SetFileName(str(tmp_path / "volume.vti"))
    writer.SetInputConnection(algorithm.GetOutputPort())
    assert writer.Write() == 1
    reader = vtkXMLImageDataReader()
    reader.SetFileName(str(tmp_path / "volume.vti"))
    reader.Update()
    volume = pv.wrap(reader.GetOutput())
    assert volume.dimensions == pv.wrap(algorithm.GetOutputDataObject(0)).dimensions
    assert volume.dimensions[2] == 5
    assert volume["Stain"].max() > 0


def test_a_series_image_with_y_up_gives_the_filter_the_volume_the_core_gives():
    from sectiontps.filters.resample import image_data
    from sectiontps.resample import SectionImage, resample_sections

    pixels = texture(30, 40)
    series_image = SectionImage(pixels, spacing=(0.5, -0.5), origin=(0.25, 14.75))  # RECONSTRUCT, mag 0.5
    core = resample_sections([series_image, series_image], [np.eye(3)] * 2).volume
    table = vtkTable()
    for name, values in (("Z", [0.0, 1.0]), ("RotationDeg", [0.0, 0.0]), ("TranslationX", [0.0, 0.0]),
                         ("TranslationY", [0.0, 0.0])):
        table.AddColumn(array_from_numpy(np.array(values), name))
    volume = resample_images([pv.wrap(image_data(series_image))] * 2, table)
    np.testing.assert_array_equal(volume["Scalars"].reshape(core.shape), core)
    assert volume.origin == (0.25, 0.25, 0.0)


# ---- Transform: rigid, stored, deformation ------------------------------------------------


@pytest.fixture(scope="module")
def bent_aligned():
    from .bent import bent_blocks

    contours, images, truth = bent_blocks()
    registration = StackRegistration()
    registration.SetInputDataObject(0, contours)
    registration.update_or_raise()
    return registration.GetOutputDataObject(0), images, truth, registration.GetOutputDataObject(1)


def _label_volume(stack, images, transform):
    from .bent import COLS, ROWS

    algorithm = ResampleSections()
    algorithm.SetLabels(True)
    algorithm.SetTransform(transform)
    algorithm.SetBox(0, COLS - 1, 0, ROWS - 1, 0, 8)
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, stack)
    algorithm.update_or_raise()
    volume = pv.wrap(algorithm.GetOutputDataObject(0))
    assert volume.dimensions == (COLS, ROWS, 5)
    return volume["Labels"].reshape(5, ROWS, COLS)


def test_transform_deformation_after_stack_registration_unbends_the_bent_section(bent_aligned):
    from .bent import BENT, LABELS, dice

    stack, images, truth, _ = bent_aligned
    leaf = stack.GetBlock(BENT).GetFieldData()
    assert leaf.GetArray("PairSpline") is not None
    assert leaf.GetArray("PairNeighbour").GetValue(0) == 2
    assert stack.GetBlock(2).GetFieldData().GetArray("PairNeighbour").GetValue(0) == -1  # the reference
    rigid_volume = _label_volume(stack, images, "rigid")
    warped = _label_volume(stack, images, "deformation")
    rigid_dice = [dice(rigid_volume[BENT], truth, label) for label in LABELS]
    warped_dice = [dice(warped[BENT], truth, label) for label in LABELS]
    assert min(rigid_dice) < 0.9
    assert all(w > r for w, r in zip(warped_dice, rigid_dice, strict=True))
    assert min(warped_dice) >= 0.97
    assert min(dice(warped[k], truth, label) for k in (0, 1, 2, 4) for label in LABELS) >= 0.99
    assert set(np.unique(warped)) <= {0, 1, 2, 3}


def test_transform_deformation_gives_the_volume_the_core_gives(bent_aligned):
    import warnings

    from sectiontps.resample import SectionImage, resample_sections
    from sectiontps.stack import register_stack

    from .bent import COLS, ROWS, bent_stack

    stack, images, _, _ = bent_aligned
    sections, pixels, _ = bent_stack()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(sections)
    core = resample_sections([SectionImage(p) for p in pixels], result, box=(0, COLS - 1, 0, ROWS - 1),
                             interpolation="nearest", transform="deformation").volume
    assert np.mean(_label_volume(stack, images, "deformation") == core) > 0.999


def test_transform_deformation_from_the_table_fails_the_vtk_way(bent_aligned, expect_vtk_error):
    _, images, _, table = bent_aligned
    algorithm = ResampleSections()
    algorithm.SetTransform("deformation")
    algorithm.SetInputDataObject(0, images)
    algorithm.SetInputDataObject(1, table)
    with expect_vtk_error("needs the pairwise splines, which only the aligned stack carries"):
        assert not algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
    with pytest.raises(ValueError, match="Transform must be one of"):
        algorithm.SetTransform("elastic")


def test_transform_rigid_keeps_only_the_turn_of_a_scaled_stored_alignment():
    """A table's AlignedMatrix that scales by 2: stored keeps the scale, rigid only the turn."""
    pixels = texture(41, 61)  # its centre (30, 20): the scaled map moves it by a whole (30, 20)
    images = [image_data(pixels), image_data(pixels)]
    table = vtkTable()
    table.AddColumn(array_from_numpy(np.array([0.0, 1.0]), "Z"))
    scaled = np.eye(4)
    scaled[0, 0] = scaled[1, 1] = 2.0
    table.AddColumn(array_from_numpy(np.stack([np.eye(4).ravel(), scaled.ravel()]), "AlignedMatrix"))
    box = (0, 139, 0, 99, 0, 1)
    stored = resample_images(images, table, transform="stored", box=box)["Stain"].reshape(2, 100, 140)
    rigid_volume = resample_images(images, table, transform="rigid", box=box)["Stain"].reshape(2, 100, 140)
    np.testing.assert_array_equal(stored[1, ::2, ::2][:41, :61], pixels)
    np.testing.assert_array_equal(rigid_volume[1, 20:61, 30:91], pixels)
    np.testing.assert_array_equal(rigid_volume[0, :41, :61], pixels)  # the identity is rigid already
