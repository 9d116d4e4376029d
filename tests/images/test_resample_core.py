"""sectiontps.resample: sections pulled through their alignment into one volume."""

from __future__ import annotations

import numpy as np
import pytest

from sectiontps.resample import (
    ResampleWarning,
    SectionImage,
    VolumeGrid,
    covering_grid,
    resample_section,
    resample_sections,
)

from .sections import rigid, texture


def test_a_section_turned_30_degrees_and_shifted_comes_back_within_two_grey_levels():
    truth = texture()
    centre = (80, 60)
    mounting = rigid(30, (12, -7), centre)  # truth frame -> acquired image
    to_canvas = np.array([[1.0, 0, -40], [0, 1.0, -50], [0, 0, 1]])  # the slide: 280 x 220 px from (-40, -50)
    acquired = resample_section(truth, np.linalg.inv(mounting) @ to_canvas, (220, 280))
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, 120, 160))
    image = SectionImage(acquired, origin=(-40, -50))
    back = resample_sections([image], [np.linalg.inv(mounting)], grid=grid).volume[0]
    inner = (slice(20, -20), slice(20, -20))
    assert np.percentile(np.abs(back[inner].astype(int) - truth[inner]), 99) <= 2


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32, np.float64])
@pytest.mark.parametrize("interpolation", ["linear", "nearest", "cubic"])
def test_the_numba_kernels_and_the_numpy_fallback_give_the_same_pixels(dtype, interpolation):
    pytest.importorskip("numba", reason="the compiled kernels need numba")
    rng = np.random.default_rng(3)
    source = (rng.random((40, 50, 3)) * 200 - (50 if np.dtype(dtype).kind == "i" else 0)).astype(dtype)
    pull = np.linalg.inv(rigid(17, (3.3, -4.1), (25, 20)))
    for pixels in (source[:, :, 0], source):  # grey and colour
        fast = resample_section(pixels, pull, (45, 55), interpolation=interpolation, background=7,
                                engine="numba")
        slow = resample_section(pixels, pull, (45, 55), interpolation=interpolation, background=7,
                                engine="numpy")
        assert fast.dtype == pixels.dtype
        np.testing.assert_allclose(fast.astype(float), slow.astype(float), atol=1e-4 if dtype == np.float32
                                   else 1e-9 if np.dtype(dtype).kind == "f" else 1)
        if np.dtype(dtype).kind != "f":  # integers: a rounding tie may go either way, rarely
            assert np.mean(fast != slow) < 1e-3


def test_labels_resampled_nearest_are_never_blended():
    rng = np.random.default_rng(0)
    labels = rng.choice(np.array([0, 3, 9, 200], np.uint8), size=(60, 60))
    out = resample_section(labels, np.linalg.inv(rigid(13, (2.5, 1.5), (30, 30))), (60, 60),
                           interpolation="nearest")
    assert set(np.unique(out)) <= {0, 3, 9, 200}


def test_cubic_keeps_uint8_in_range_at_a_sharp_edge():
    step = np.zeros((20, 20), np.uint8)
    step[:, 10:] = 255
    out = resample_section(step, [[1, 0, 0.3], [0, 1, 0], [0, 0, 1]], (20, 20), interpolation="cubic")
    assert out.min() == 0
    assert out.max() == 255


def test_rgb_is_kept_channel_by_channel_with_a_background_per_channel():
    rgb = np.stack([texture(), 255 - texture(), np.full((120, 160), 40, np.uint8)], axis=-1)
    grid = VolumeGrid((-20, 0, 0), (1, 1, 1), (1, 120, 200))
    out = resample_sections([SectionImage(rgb)], [np.eye(3)], grid=grid, background=(1, 2, 3)).volume
    assert out.shape == (1, 120, 200, 3)
    assert out[0, 50, 0].tolist() == [1, 2, 3]
    np.testing.assert_array_equal(out[0, :, 20:180], rgb)


def test_a_labelled_frog_misaligned_and_aligned_back_keeps_every_organ_dice_098(frog_labels):
    rng = np.random.default_rng(16)
    _nz, ny, nx = frog_labels.shape
    centre, pad = ((nx - 1) / 2, (ny - 1) / 2), 50
    to_canvas = np.array([[1.0, 0, -pad], [0, 1.0, -pad], [0, 0, 1]])
    images, align = [], []
    for plane in frog_labels:
        mounting = rigid(rng.uniform(-10, 10), rng.uniform(-20, 20, 2), centre)
        acquired = resample_section(plane, np.linalg.inv(mounting) @ to_canvas, (ny + 2 * pad, nx + 2 * pad),
                                    interpolation="nearest")
        images.append(SectionImage(acquired, origin=(-pad, -pad)))
        align.append(np.linalg.inv(mounting))
    volume = resample_sections(images, align, box=(0, nx - 1, 0, ny - 1), interpolation="nearest").volume
    assert volume.shape == frog_labels.shape
    for label in np.unique(frog_labels)[1:]:
        a, b = frog_labels == label, volume == label
        if a.sum() < 500:  # a few voxels: one boundary voxel moved by nearest twice is a large share
            continue
        dice = 2 * np.sum(a & b) / (a.sum() + b.sum())
        assert dice >= 0.98, (label, dice)


def test_a_labelled_frog_imaged_at_twice_the_resolution_comes_back_exactly(frog_labels):
    rng = np.random.default_rng(7)
    _, ny, nx = frog_labels.shape
    centre, pad = ((nx - 1) / 2, (ny - 1) / 2), 40
    to_slide = np.array([[0.5, 0, -pad], [0, 0.5, -pad], [0, 0, 1]])  # 2 pixels per voxel
    images, align = [], []
    for plane in frog_labels[::2]:
        mounting = rigid(rng.uniform(-10, 10), rng.uniform(-20, 20, 2), centre)
        acquired = resample_section(plane, np.linalg.inv(mounting) @ to_slide,
                                    (2 * (ny + 2 * pad), 2 * (nx + 2 * pad)), interpolation="nearest")
        images.append(SectionImage(acquired, spacing=(0.5, 0.5), origin=(-pad, -pad)))
        align.append(np.linalg.inv(mounting))
    volume = resample_sections(images, align, box=(0, nx - 1, 0, ny - 1), pixel_size=1.0,
                               interpolation="nearest").volume
    np.testing.assert_array_equal(volume, frog_labels[::2])


def test_the_same_rigid_resampling_agrees_with_simpleitk_within_one_grey_level():
    sitk = pytest.importorskip("SimpleITK", reason="SimpleITK is the peer compared with")
    image = texture(200, 240)
    align = rigid(8, (6.4, -3.3), (120, 100))
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, 200, 240))
    ours = resample_sections([SectionImage(image)], [align], grid=grid).volume[0]
    inverse = np.linalg.inv(align)
    transform = sitk.AffineTransform(2)
    transform.SetMatrix(inverse[:2, :2].ravel().tolist())
    transform.SetTranslation(inverse[:2, 2].tolist())
    reference = sitk.Image(240, 200, sitk.sitkUInt8)
    theirs = sitk.GetArrayFromImage(sitk.Resample(sitk.GetImageFromArray(image), reference, transform,
                                                  sitk.sitkLinear, 0.0))
    assert np.mean(np.abs(ours.astype(int) - theirs) <= 1) >= 0.999


def test_the_covering_grid_holds_every_aligned_image_and_uses_the_section_spacing():
    image = SectionImage(np.zeros((10, 20), np.uint8), spacing=(0.5, 0.5))
    grid = covering_grid([image, image, image], [np.eye(3), rigid(90, (0, 0)), np.eye(3)], [0.0, 3.0, 6.0])
    assert grid.spacing == (0.5, 0.5, 3.0)
    assert grid.shape == (3, 20, 29)
    assert grid.origin == (-4.5, 0.0, 0.0)


def test_images_of_different_pixel_sizes_need_a_stated_size():
    fine = SectionImage(np.zeros((10, 10), np.uint8), spacing=(0.5, 0.5))
    coarse = SectionImage(np.zeros((5, 5), np.uint8), spacing=(1.0, 1.0))
    sizes = r"different pixel sizes: 0.5 x 0.5 \(section 0\); 1 x 1 \(section 1\)"
    with pytest.raises(ValueError, match=sizes):
        resample_sections([fine, coarse], [np.eye(3)] * 2)
    stack = resample_sections([fine, coarse], [np.eye(3)] * 2, pixel_size=0.5)
    assert stack.grid.spacing[:2] == (0.5, 0.5)


def test_a_section_without_an_image_is_kept_filled_with_the_background_and_reported():
    image = SectionImage(np.full((10, 10), 50, np.uint8))
    with pytest.warns(ResampleWarning, match="section 1 has no image"):
        stack = resample_sections([image, None, image], [np.eye(3)] * 3, background=9)
    assert stack.missing == (1,)
    assert stack.volume.shape == (3, 10, 10)
    assert np.all(stack.volume[1] == 9)
    assert np.all(stack.volume[0] == 50)


def test_an_image_that_does_not_cover_its_contours_is_reported_by_section():
    image = SectionImage(np.zeros((10, 10), np.uint8))
    inside, outside = np.array([[1.0, 1.0], [8.0, 8.0]]), np.array([[1.0, 1.0], [30.0, 8.0]])
    with pytest.warns(ResampleWarning, match="the image of section 1 does not cover its contours"):
        stack = resample_sections([image, image], [np.eye(3)] * 2, contours=[inside, outside])
    assert stack.uncovered == (1,)


def test_grey_and_colour_images_mixed_are_an_error_naming_the_sections():
    grey = SectionImage(np.zeros((10, 10), np.uint8))
    colour = SectionImage(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match=r"sections 0, 2 are grey, section 1 has \[3\] channels"):
        resample_sections([grey, colour, grey], [np.eye(3)] * 3)


def test_an_output_over_the_memory_budget_is_refused_with_the_size_it_needs():
    image = SectionImage(np.zeros((100, 100), np.uint8))
    with pytest.raises(ValueError, match=r"needs 4.8 MiB with two section images, over the memory budget"):
        resample_sections([image] * 500, [np.eye(3)] * 500, max_bytes=2**20)


def test_two_sections_on_one_slice_are_an_error():
    image = SectionImage(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="fall on the same output slice"):
        resample_sections([image] * 3, [np.eye(3)] * 3, [0.0, 1.0, 1.2], section_spacing=1.0)


def test_bad_transforms_and_backgrounds_are_named():
    image = SectionImage(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="got 1 for 2 sections"):
        resample_sections([image, image], [np.eye(3)])
    with pytest.raises(ValueError, match=r"transforms\[0\] must be an invertible affine"):
        resample_sections([image], [np.zeros((3, 3))])
    with pytest.raises(ValueError, match="background must be one finite value or 1"):
        resample_sections([image], [np.eye(3)], background=(1, 2))
    with pytest.raises(ValueError, match="interpolation must be one of"):
        resample_sections([image], [np.eye(3)], interpolation="bicubic")


def test_the_volume_can_go_to_any_array_slice_by_slice(tmp_path):
    image = SectionImage(texture(30, 40))
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (3, 30, 40))
    target = np.lib.format.open_memmap(tmp_path / "v.npy", mode="w+", dtype=np.uint8, shape=grid.shape)
    stack = resample_sections([image] * 3, [np.eye(3)] * 3, grid=grid, out=target)
    assert stack.volume is target
    np.testing.assert_array_equal(np.load(tmp_path / "v.npy")[2], texture(30, 40))


def test_the_volume_can_go_to_a_zarr_array():
    zarr = pytest.importorskip("zarr", reason="zarr arrays are one of the slab-by-slab targets")
    image = SectionImage(texture(30, 40))
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (2, 30, 40))
    target = zarr.zeros(grid.shape, chunks=(1, 30, 40), dtype=np.uint8)
    resample_sections([image] * 2, [np.eye(3)] * 2, grid=grid, out=target)
    np.testing.assert_array_equal(target[1], texture(30, 40))


def test_a_box_crops_the_output_and_sections_outside_it_in_z_are_skipped():
    image = SectionImage(texture(30, 40))
    with pytest.warns(ResampleWarning, match="section 2 lies outside the output box"):
        stack = resample_sections([image] * 3, [np.eye(3)] * 3, box=(10, 19, 5, 14, 0, 1))
    assert stack.volume.shape == (2, 10, 10)
    assert stack.slices == (0, 1, -1)
    np.testing.assert_array_equal(stack.volume[0], texture(30, 40)[5:15, 10:20])


def test_a_series_section_with_a_reconstruct_polynomial_is_pulled_through_it_exactly():
    from sectiontps.io import PolynomialTransform, Section

    truth = texture(80, 100)
    # section -> image: a shift and a gentle quadratic bend (RECONSTRUCT dim 6)
    bend = PolynomialTransform([3.0, 1.0, 0.02, 0.0005, 0.0004, 0.0], [-2.0, 0.0, 1.0, 0.0, 0.0, 0.0006])
    section = Section(1, 0.0, 0.1, (), np.eye(3), "s.1", polynomial=bend)
    rows, cols = np.mgrid[0:90, 0:115]
    aligned = section.to_section(np.column_stack([cols.ravel(), rows.ravel()]).astype(float))
    # the acquired image: each of its pixels shows the truth at its aligned position
    from scipy.ndimage import map_coordinates

    acquired = map_coordinates(truth.astype(float), [aligned[:, 1], aligned[:, 0]], order=1, cval=0)
    acquired = np.round(acquired).astype(np.uint8).reshape(90, 115)
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, 80, 100))
    back = resample_sections([SectionImage(acquired)], [section], grid=grid).volume[0]
    inner = (slice(15, -15), slice(15, -15))
    assert np.percentile(np.abs(back[inner].astype(int) - truth[inner]), 99) <= 2
    assert np.abs(back[inner].astype(int) - truth[inner]).max() <= 8
    # the affine fit alone would leave the bend in
    affine = resample_sections([SectionImage(acquired)], [np.linalg.inv(bend.affine)], grid=grid).volume[0]
    assert np.abs(affine[inner].astype(int) - truth[inner]).max() > 8


def test_an_affine_series_section_takes_its_stored_matrix():
    from sectiontps.io import Section

    image = SectionImage(texture(30, 40))
    section = Section(1, 0.0, 0.1, (), [[1, 0, 5], [0, 1, -2], [0, 0, 1]], "s.1")
    stack = resample_sections([image], [section])
    assert stack.grid.origin[:2] == (5.0, -2.0)
    np.testing.assert_array_equal(stack.volume[0], texture(30, 40))


def test_without_numba_the_numpy_fallback_runs_and_asking_for_numba_says_why(monkeypatch):
    import sectiontps.resample as resample

    def missing():
        msg = "No module named 'numba'"
        raise ImportError(msg)

    monkeypatch.setattr(resample, "_numba_kernels", missing)
    image = texture(30, 40)
    out = resample_section(image, np.eye(3), (30, 40))
    np.testing.assert_array_equal(out, image)
    with pytest.raises(ImportError, match="numba"):
        resample_section(image, np.eye(3), (30, 40), engine="numba")


# ---- the deformation path -------------------------------------------------------------------


@pytest.fixture(scope="module")
def bent():
    """The bent stack registered by register_stack: (result, images, truth)."""
    import warnings

    from sectiontps.stack import register_stack

    from .bent import bent_stack

    sections, images, truth = bent_stack()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(sections)
    return result, [SectionImage(p) for p in images], truth


def _dice_per_section(volume, truth):
    from .bent import LABELS, dice

    return np.array([[dice(volume[k], truth, label) for label in LABELS] for k in range(len(volume))])


def test_a_section_bent_by_a_known_spline_comes_back_straight_through_the_composed_splines(bent):
    from .bent import BENT, COLS, ROWS

    result, images, truth = bent
    box = (0, COLS - 1, 0, ROWS - 1)
    rigid_volume = resample_sections(images, result, box=box, interpolation="nearest").volume
    warped = resample_sections(images, result, box=box, interpolation="nearest", transform="deformation")
    rigid_dice, warped_dice = _dice_per_section(rigid_volume, truth), _dice_per_section(warped.volume, truth)
    # the rigid path leaves the bend: the small organ near it loses an eighth of its overlap
    assert rigid_dice[BENT].min() < 0.9
    assert np.all(warped_dice[BENT] > rigid_dice[BENT])
    assert warped_dice[BENT].min() >= 0.97
    # the section beyond it, registered onto the bent one, is unbent by the composition
    assert warped_dice[BENT + 1].min() >= 0.99
    assert warped_dice[[0, 1, 2]].min() >= 0.99
    assert set(np.unique(warped.volume)) <= {0, 1, 2, 3}


def test_the_composed_splines_run_from_the_reference_to_each_section():
    from sectiontps.resample import SectionWarp, StackDeformation
    from sectiontps.tps import fit_tps

    rng = np.random.default_rng(3)
    fixed = rng.uniform(0, 100, (12, 2))
    turn = rigid(5.0, (3.0, -2.0), (50, 50))
    bend_one = fit_tps(fixed, fixed @ turn[:2, :2].T + turn[:2, 2] + rng.normal(0, 2, (12, 2)))
    bend_two = fit_tps(fixed, fixed + rng.normal(0, 2, (12, 2)))
    steps = [None, turn, np.eye(3)]  # the rigid steps, fixed -> moving
    deformation = StackDeformation([-1, 0, 1], steps, [None, bend_one, bend_two])
    # section 2's alignment is the composed rigid steps, A_2 = A_1 T_2^-1 = T_1^-1 T_2^-1
    aligned = np.linalg.inv(turn)
    warp = SectionWarp(deformation, 2, before=np.linalg.inv(aligned))
    points = rng.uniform(0, 100, (50, 2))
    # reference frame -> section 1 -> section 2: f_2(f_1(y))
    np.testing.assert_allclose(warp.to_image(points), bend_two(bend_one(points)), atol=1e-9)
    np.testing.assert_allclose(warp.to_section(warp.to_image(points)), points, atol=1e-6)
    # the lattice evaluation shares section 1's values and gives the same map
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, 30, 40))
    lx, ly = warp.lattice(grid, step=1)
    yy, xx = np.mgrid[0:30, 0:40]
    exact = bend_two(bend_one(np.column_stack([xx.ravel(), yy.ravel()]).astype(float)))
    np.testing.assert_allclose(np.column_stack([lx.ravel(), ly.ravel()]), exact, atol=1e-9)
    # a section registered onto its reference outline (a block face) has a step and no neighbour:
    # the reference frame -> its frame is its own spline
    onto_face = StackDeformation([-1, 0], [turn, np.eye(3)], [bend_one, bend_two])
    face_warp = SectionWarp(onto_face, 1, before=np.linalg.inv(aligned))
    np.testing.assert_allclose(face_warp.to_image(points), bend_two(bend_one(points)), atol=1e-9)
    np.testing.assert_allclose(SectionWarp(onto_face, 0, before=np.linalg.inv(aligned)).to_image(points),
                               bend_one(points), atol=1e-9)


def test_the_lattice_is_close_to_the_exact_pull_and_the_kernels_agree(bent):
    from sectiontps.resample import _lattice_positions, stack_transforms

    from .bent import BENT, COLS, ROWS

    result, images, _ = bent
    warps, _ = stack_transforms(result, "deformation")
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, ROWS, COLS))
    ex, ey = warps[BENT].lattice(grid, step=1)
    lx, ly = warps[BENT].lattice(grid, step=8)
    x, y = _lattice_positions(lx, ly, 8, 0, ROWS, COLS)
    error = np.hypot(x - ex, y - ey)
    assert np.median(error) < 0.05
    assert error.max() < 1.0
    box = (0, COLS - 1, 0, ROWS - 1)
    for kind in ("linear", "nearest", "cubic"):
        fast = resample_sections(images, result, box=box, interpolation=kind, transform="deformation").volume
        slow = resample_sections(images, result, box=box, interpolation=kind, transform="deformation",
                                 engine="numpy").volume
        assert np.abs(fast.astype(int) - slow).max() <= 1, kind
        assert np.mean(fast == slow) > 0.999, kind
    exact = resample_sections(images, result, box=box, interpolation="nearest", transform="deformation",
                              warp_step=1).volume
    lattice = resample_sections(images, result, box=box, interpolation="nearest",
                                transform="deformation").volume
    assert np.mean(exact == lattice) > 0.995


def test_a_flattened_spline_reads_back_as_the_same_map():
    from sectiontps.resample import spline_from_array, spline_to_array
    from sectiontps.tps import fit_tps

    rng = np.random.default_rng(5)
    fixed = rng.uniform(0, 50, (9, 2))
    spline = fit_tps(fixed, fixed + rng.normal(0, 1, (9, 2)))
    back = spline_from_array(spline_to_array(spline))
    points = rng.uniform(-10, 60, (20, 2))
    np.testing.assert_array_equal(back(points), spline(points))
    with pytest.raises(ValueError, match="not a flattened spline"):
        spline_from_array(spline_to_array(spline)[:-1])


def test_the_deformation_path_needs_a_registered_stack_and_a_whole_warp_step(bent):
    result, images, _ = bent
    with pytest.raises(ValueError, match="needs the registered stack"):
        resample_sections(images, [np.eye(3)] * len(images), transform="deformation")
    with pytest.raises(ValueError, match="transform must be one of"):
        resample_sections(images, result, transform="bent")
    with pytest.raises(ValueError, match="warp_step"):
        resample_sections(images, result, transform="deformation", warp_step=0)


def test_a_stack_of_contour_loops_without_a_neighbour_loop_is_refused():
    from sectiontps.resample import StackDeformation

    with pytest.raises(ValueError, match="form a loop"):
        StackDeformation([1, 0], [None, None], [None, None])
    with pytest.raises(ValueError, match="neighbour 5"):
        StackDeformation([5, -1], [None, None], [None, None])
