"""The Slicer module's resample step (SectionTPSLib.logic.resample_stack), with real VTK, no Slicer.

What the module's Logic hands the library is reproduced: the stack model's
polydata (all contours in RAS, one model), and the section volume as
``slicer.util.arrayFromVolume`` gives it (``[k, j, i]``) with its
``GetIJKToRASMatrix`` (RAS, or LPS-like with i towards L and j towards P, as
a volume read from an LPS file is). The volume that comes back is checked
as a volume node would hold it: voxels, and the IJK -> RAS geometry.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "plugin" / "slicer" / "SectionTPS"))
sys.path.insert(0, str(ROOT))
from SectionTPSLib import logic  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkMultiBlockDataSet  # noqa: E402

from tests.images.bent import BENT, COLS, LABELS, ROWS, bent_blocks, dice  # noqa: E402

#: The bent stack's sections lie 2 apart, from S = 0: the section volume's geometry in RAS.
RAS = np.diag([1.0, 1.0, 2.0, 1.0])
BOX = (0.0, COLS - 1.0, 0.0, ROWS - 1.0, 0.0, 8.0)


@pytest.fixture(scope="module")
def stack():
    """``(reconstruct's result, the section volume [k, j, i], the truth)`` of the bent stack."""
    contours, images, truth = bent_blocks()
    result = logic.reconstruct(logic.merge_sections(contours))
    volume = np.stack([np.asarray(images[k].point_data["Labels"]).reshape(ROWS, COLS)
                       for k in range(len(images))])
    return result, volume, truth


def test_the_aligned_label_map_has_the_geometry_a_volume_node_needs(stack):
    result, volume, _ = stack
    out = logic.resample_stack(result.aligned_blocks, volume, RAS, labels=True, box=BOX)
    assert out.labels
    assert out.array.shape == (5, ROWS, COLS)
    assert out.array.dtype == np.uint8
    assert set(np.unique(out.array)) <= {0, *LABELS}
    assert out.image.GetOrigin() == (0.0, 0.0, 0.0)
    assert out.image.GetSpacing() == (1.0, 1.0, 1.0)
    matrix = np.array([[out.ijk_to_ras.GetElement(i, j) for j in range(4)] for i in range(4)])
    np.testing.assert_array_equal(matrix, RAS)  # the box starts at the origin, 1 x 1 x 2 mm voxels
    # the reference section (the middle one) is not moved: its slice is the truth
    np.testing.assert_array_equal(out.array[2], stack[2])


def test_the_deformation_transform_unbends_the_bent_section_in_the_label_map(stack):
    result, volume, truth = stack
    rigid = logic.resample_stack(result.aligned_blocks, volume, RAS, labels=True, box=BOX,
                                 transform="rigid").array[BENT]
    warped = logic.resample_stack(result.aligned_blocks, volume, RAS, labels=True, box=BOX,
                                  transform="deformation").array[BENT]
    rigid_dice = [dice(rigid, truth, label) for label in LABELS]
    warped_dice = [dice(warped, truth, label) for label in LABELS]
    assert all(w > r for w, r in zip(warped_dice, rigid_dice, strict=True))
    assert min(warped_dice) >= 0.97


def test_a_volume_read_from_lps_gives_the_same_aligned_voxels(stack):
    """i towards L and j towards P (IJK -> RAS diag(-1, -1, 2)): every pixel keeps its RAS place."""
    result, volume, _ = stack
    lps = np.diag([-1.0, -1.0, 2.0, 1.0])
    lps[:2, 3] = (COLS - 1, ROWS - 1)
    flipped = volume[:, ::-1, ::-1]
    ras_volume = logic.resample_stack(result.aligned_blocks, volume, RAS, labels=True).array
    lps_volume = logic.resample_stack(result.aligned_blocks, flipped, lps, labels=True).array
    np.testing.assert_array_equal(lps_volume, ras_volume)


def test_intensities_are_resampled_linear_into_a_scalar_volume(stack):
    result, volume, _ = stack
    grey = (volume * 60).astype(np.uint8)
    out = logic.resample_stack(result.aligned_blocks, grey, RAS, box=BOX, background=5.0)
    assert not out.labels
    values = out.array
    assert values.dtype == np.uint8
    assert len(np.unique(values)) > len(LABELS) + 1  # blended at the edges: linear, not nearest
    np.testing.assert_array_equal(values[2], grey[2])


def test_bad_volumes_and_options_are_named(stack):
    result, volume, _ = stack
    oblique = RAS.copy()
    oblique[0, 1] = 0.3
    with pytest.raises(ValueError, match="must be axial and axis-aligned"):
        logic.resample_stack(result.aligned_blocks, volume, oblique)
    shifted = RAS.copy()
    shifted[2, 3] = 1.0  # the slices at S = 1, 3, ...: between the sections
    with pytest.raises(ValueError, match=r"sections 0 \(S 0\), 1 \(S 2\)"):
        logic.resample_stack(result.aligned_blocks, volume, shifted)
    with pytest.raises(ValueError, match="Transform must be one of"):
        logic.resample_stack(result.aligned_blocks, volume, RAS, transform="elastic")
    bare = vtkMultiBlockDataSet()
    bare.DeepCopy(result.aligned_blocks)
    for k in range(bare.GetNumberOfBlocks()):  # an aligned stack from before the pairs were kept
        bare.GetBlock(k).GetFieldData().RemoveArray("PairNeighbour")
    with pytest.raises(ValueError, match=r"sections 0, 1, 2, 3, 4 have no PairNeighbour"):
        logic.resample_stack(bare, volume, RAS, transform="deformation")


def test_slices_between_the_sections_are_reported_not_resampled(stack):
    result, volume, _ = stack
    finer = np.repeat(volume, 2, axis=0)[:9]  # slices every 1 mm: the odd ones lie on no section
    geometry = np.diag([1.0, 1.0, 1.0, 1.0])
    out = logic.resample_stack(result.aligned_blocks, finer, geometry, labels=True)
    assert out.array.shape[0] == 5
    assert any("slices 1, 3, 5, 7 of the section volume lie on no section" in m for m in out.messages)
