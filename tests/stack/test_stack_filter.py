"""StackRegistration in a VTK pipeline, and reconstruct() on pyvista sections."""

from __future__ import annotations

import contextlib
import json
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from vtkmodules.vtkCommonDataModel import (
    vtkDataObject,
    vtkMultiBlockDataSet,
    vtkPartitionedDataSet,
    vtkPartitionedDataSetCollection,
    vtkPolyData,
)
from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

from sectiontps import RigidTransform
from sectiontps.filters.base import FilterError
from sectiontps.filters.stack import StackRegistration, StackRegistrationWarning, reconstruct

DATA = Path(__file__).resolve().parents[2] / "data"


def body(z: float) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    r = 50 + 7 * np.cos(2 * t) + 5 * np.sin(3 * t) - 0.05 * (z - 10) ** 2
    return np.column_stack([1.3 * r * np.cos(t), r * np.sin(t)])


def organ(z: float) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    r = 12 + 2 * np.cos(2 * t) + 0.02 * z
    return np.column_stack([r * np.cos(t) + 25, r * np.sin(t) - 8])


def section(z: float, mount: RigidTransform, *, landmark=False) -> pv.PolyData:
    """One section: a body and an organ outline, each a closed polyline cell, mounted."""
    rings = [mount(body(z)), mount(organ(z))]
    points = np.vstack([np.column_stack([r, np.full(len(r), z)]) for r in rings])
    n0, n1 = len(rings[0]), len(rings[1])
    lines = np.r_[n0 + 1, np.arange(n0), 0, n1 + 1, np.arange(n0, n0 + n1), n0]
    poly = pv.PolyData(points, lines=lines)
    poly.cell_data["StructureName"] = np.array(["body", "organ"])
    poly.point_data["Thickness"] = np.full(len(points), 0.5)
    ids = np.full(len(points), -1)
    if landmark:
        ids[[0, 30, 60]] = [1, 2, 3]
    poly.point_data["LandmarkId"] = ids
    return poly


def stack_of(n=7, seed=0):
    rng = np.random.default_rng(seed)
    mounts = [RigidTransform(rng.uniform(-15, 15), rng.uniform(-20, 20, 2)) for _ in range(n)]
    return [section(3.0 * k, m) for k, m in enumerate(mounts)], mounts


def recovered_error(aligned, mounts) -> float:
    """Largest distance of an aligned body outline from the reference's true frame."""
    ref = mounts[len(mounts) // 2]
    worst = 0.0
    for k, block in enumerate(aligned):
        truth = ref(body(3.0 * k))
        got = np.asarray(block.points)[: len(truth), :2]
        worst = max(worst, float(np.max(np.hypot(*(got - truth).T))))
    return worst


def test_a_multiblock_stack_is_aligned_with_its_arrays_and_structure_kept():
    sections, mounts = stack_of()
    blocks = pv.MultiBlock(sections)
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, blocks)
    assert algorithm.Update()
    aligned = pv.wrap(algorithm.GetOutputDataObject(0))
    assert isinstance(aligned, pv.MultiBlock)
    assert aligned.n_blocks == 7
    assert recovered_error(aligned, mounts) < 0.5
    for got, original in zip(aligned, sections, strict=True):
        assert set(original.array_names) <= set(got.array_names)
        np.testing.assert_array_equal(got.points[:, 2], original.points[:, 2])  # z kept
        assert got.n_cells == original.n_cells
        assert got.field_data["AlignedRigidMatrix"].size == 16
    # the input is not modified
    assert np.array_equal(blocks[0].points, sections[0].points)
    table = algorithm.GetOutputDataObject(1)
    assert table.GetNumberOfRows() == 7
    assert table.GetColumnByName("Flags").GetValue(3) == "reference"


def test_a_partitioned_collection_comes_out_as_a_partitioned_collection():
    sections, mounts = stack_of(5)
    collection = vtkPartitionedDataSetCollection()
    for k, poly in enumerate(sections):
        part = vtkPartitionedDataSet()
        part.SetPartition(0, poly)
        collection.SetPartitionedDataSet(k, part)
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, collection)
    assert algorithm.Update()
    out = algorithm.GetOutputDataObject(0)
    assert isinstance(out, vtkPartitionedDataSetCollection)
    assert out.GetNumberOfPartitionedDataSets() == 5
    aligned = [pv.wrap(out.GetPartition(k, 0)) for k in range(5)]
    assert recovered_error(aligned, mounts) < 0.5


def test_sections_without_z_are_placed_by_the_spacing_property():
    sections, _ = stack_of(5)
    for poly in sections:
        poly.points[:, 2] = 0.0
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    algorithm.SetSpacing(3.0)
    algorithm.SetDrift("trend")
    assert algorithm.Update()
    np.testing.assert_allclose(algorithm.result.table()["Z"], [0, 3, 6, 9, 12])


def test_glyph_field_shows_each_pairs_deformation():
    sections, _ = stack_of(5)
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    algorithm.SetGlyphField(True)
    assert algorithm.Update()
    glyphs = algorithm.GetOutputDataObject(2)
    assert isinstance(glyphs, vtkMultiBlockDataSet)
    sizes = [glyphs.GetBlock(k).GetNumberOfPoints() for k in range(5)]
    assert sizes[2] == 0  # the reference has no pair
    assert all(s > 0 for i, s in enumerate(sizes) if i != 2)
    field = pv.wrap(glyphs.GetBlock(0))
    assert field["Deformation"].shape[1] == 3
    assert np.isfinite(field["DeformationMagnitude"]).all()
    np.testing.assert_allclose(field.points[:, 2], 0.0)


def test_hand_landmarks_are_read_from_the_chosen_point_array():
    rng = np.random.default_rng(4)
    mounts = [RigidTransform(rng.uniform(-15, 15), rng.uniform(-20, 20, 2)) for _ in range(5)]
    sections = [section(3.0 * k, m, landmark=True) for k, m in enumerate(mounts)]
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    assert algorithm.Update()
    corr = algorithm.result.steps[0].correspondence
    # the landmark vertices are pairs exactly: body vertex 0 <-> body vertex 0
    np.testing.assert_allclose(corr.moving[0], sections[0].points[0, :2])
    np.testing.assert_allclose(corr.fixed[0], sections[1].points[0, :2])
    assert recovered_error(pv.wrap(algorithm.GetOutputDataObject(0)), mounts) < 0.5


def test_bad_input_fails_cleanly_with_a_message(expect_vtk_error):
    sections, _ = stack_of(3)
    sections[1].points[5, 2] += 1.0  # not planar
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    with expect_vtk_error("section 1 (Block-01) is not planar"):
        assert not algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfBlocks() == 0
    assert algorithm.GetOutputDataObject(1).GetNumberOfRows() == 0
    assert algorithm.result is None
    with pytest.raises(FilterError, match="not planar"):
        algorithm.update_or_raise()


def test_duplicate_z_is_refused_naming_both(expect_vtk_error):
    sections, _ = stack_of(3)
    sections[2].points[:, 2] = sections[1].points[0, 2]
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    with expect_vtk_error("section 1 (Block-01) and section 2 (Block-02) at z = 3"):
        assert not algorithm.Update()


def test_an_empty_section_is_kept_and_reported(expect_vtk_warning):
    sections, _ = stack_of(5)
    blocks = pv.MultiBlock(sections)
    blocks[1] = pv.PolyData()
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, blocks)
    with expect_vtk_warning("section 1 (Block-01) has no contour: kept, not registered"):
        assert algorithm.Update()
    assert "no-contour" in algorithm.result.flags[1]


@pytest.mark.parametrize(
    ("setter", "value", "message"),
    [
        ("SetDrift", "smooth", "Drift must be one of"),
        ("SetMethod", "icp", "Method must be one of"),
        ("SetSamples", 3, "Samples"),
        ("SetReference", -2, "Reference"),
        ("SetRigid", "loose", "Rigid must be one of"),
        ("SetMaxRotation", 200.0, r"MaxRotation must be a number of degrees in \(0, 180\], got 200.0"),
        ("SetMaxRotation", -5.0, r"MaxRotation must be a number of degrees in \(0, 180\], got -5.0"),
        ("SetMaxRotation", float("nan"), r"MaxRotation must be a number of degrees in \(0, 180\], got nan"),
    ],
)
def test_bad_properties_are_refused_where_they_enter(setter, value, message):
    with pytest.raises(ValueError, match=message):
        getattr(StackRegistration(), setter)(value)


def test_setters_modify_only_on_change():
    algorithm = StackRegistration()
    before = algorithm.GetMTime()
    algorithm.SetDrift("none")
    assert algorithm.GetMTime() == before
    algorithm.SetDrift("trend")
    assert algorithm.GetMTime() > before


def test_reconstruct_runs_the_pairs_on_a_process_pool():
    sections, mounts = stack_of(5)
    with ProcessPoolExecutor(2) as pool:
        aligned, surface, table = reconstruct(sections, executor=pool, loft=None)
    assert recovered_error(aligned, mounts) < 0.5
    assert surface.n_points == 0
    assert list(table["Section"]) == [0, 1, 2, 3, 4]


def test_reconstruct_warns_with_the_filters_warnings():
    sections, _ = stack_of(5)
    shuffled = [sections[i] for i in (2, 0, 1, 4, 3)]
    with pytest.warns(StackRegistrationWarning, match="not in z order: sorted by z"):
        aligned, _, table = reconstruct(shuffled, loft=None)
    assert list(table["Section"]) == [1, 2, 0, 4, 3]
    assert aligned.n_blocks == 5


def test_reconstruct_refuses_what_is_not_a_stack():
    with pytest.raises(TypeError, match=r"sections must be a list of pyvista\.PolyData"):
        reconstruct("demo.vtm")
    with pytest.raises(TypeError, match=r"section 1 must be a pyvista\.PolyData"):
        reconstruct([pv.PolyData(), pv.ImageData()])


@pytest.mark.slow  # 5.6 s of CPU
def test_max_rotation_reaches_the_matching_and_refuses_turns_beyond_it(expect_vtk_warning):
    """A stack whose sections turn 50 degrees each: with MaxRotation 30 no pair can be matched
    (every one flagged: no answer within the limit, or one beyond it fits clearly better);
    with 90 all are, as with no limit (0)."""
    mounts = [RigidTransform(50.0 * k, (0.0, 0.0)) for k in range(5)]
    sections = [section(3.0 * k, m) for k, m in enumerate(mounts)]
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    algorithm.SetMethod("procrustes")
    for limit, flagged in ((0.0, 0), (90.0, 0), (30.0, 4)):
        algorithm.SetMaxRotation(limit)
        expected = expect_vtk_warning("max_rotation 30")
        with expected if flagged else contextlib.nullcontext():
            assert algorithm.Update()
        steps = [s for s in algorithm.result.steps if s is not None]
        assert sum(not s.ok for s in steps) == flagged
        if flagged:
            # no answer within 30 degrees, or one beyond fits clearly better: the limit is wrong
            assert all("max_rotation 30" in s.error for s in steps), [s.error for s in steps]
        else:
            assert recovered_error(pv.wrap(algorithm.GetOutputDataObject(0)), mounts) < 0.5
    with pytest.raises(ValueError, match=r"max_rotation must be a number of degrees in \(0, 180\]"):
        reconstruct(sections, max_rotation=0, loft=None)


def polygon_area(xy: np.ndarray) -> float:
    x, y = xy.T
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_reconstruct_lofts_a_closed_surface():
    """The aligned stack lofts into one closed surface per structure, through the contours,
    holding the volume of the sections (their areas times the spacing, 1 %)."""
    sections, _ = stack_of(7)
    _, surface, _ = reconstruct(sections, method="procrustes")
    assert surface.n_cells > 0
    assert surface.n_open_edges == 0
    assert surface.is_manifold
    fields = surface.field_data
    assert list(fields["StructureName"]) == ["body", "organ"]
    for outline, volume in zip((body, organ), fields["Volume"], strict=True):
        sections_volume = 3.0 * sum(polygon_area(outline(3.0 * k)) for k in range(7))
        assert volume == pytest.approx(sections_volume, rel=0.01)
    # every input contour point lies on the surface (to a small fraction of the 3.0 spacing)
    assert (fields["MaxContourDistance"] < 0.1).all()


#: What the demo's sections are recovered to (docs/stack.md, "Measured": a
#: composed median of 1.0 degrees with drift="trend"), with room for the
#: matching to change: median and worst turn error of the middle sections, and
#: the error beyond which a section must not pass unflagged.
DEMO_MEDIAN_DEG, DEMO_MIDDLE_MAX_DEG, DEMO_UNFLAGGED_MAX_DEG = 2.0, 4.0, 5.0


@pytest.mark.slow
def test_the_demo_stack_reconstructs_and_flags_its_hard_sections():
    """The bundled frog demo: every section aligned, the middle ones recovered within a few
    degrees, a closed surface; no section fails, and every section whose turn is far off
    carries a flag: the end sections, where organs appear and vanish (``unmatched``
    structures, 7-9 degrees off at the first three), or an undetermined turn (the last,
    a small blob)."""
    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(DATA / "demo_stack.vtm"))
    reader.Update()
    stack = pv.wrap(reader.GetOutput())
    truth = json.loads((DATA / "demo_truth.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StackRegistrationWarning)  # sections it flags, if any
        aligned, surface, table = reconstruct(stack, drift="trend")
    assert aligned.n_blocks == len(truth["sections"])
    for block in aligned:  # every section placed: a proper rigid matrix applied
        matrix = np.asarray(block.field_data["AlignedRigidMatrix"]).reshape(4, 4)
        assert np.isfinite(matrix).all()
        np.testing.assert_allclose(matrix[:2, :2] @ matrix[:2, :2].T, np.eye(2), atol=1e-9)
    assert set(surface.field_data["StructureName"]) == set(truth["structures"])
    assert surface.n_open_edges == 0
    # pairs in the middle of the stack are recovered
    middle = slice(16, 39)
    flags = table["Flags"].astype(str)
    ref = int(np.flatnonzero(np.char.find(flags, "reference") >= 0)[0])
    true_ref = truth["sections"][ref]["rotation_deg"]
    # the misalignment against the reference
    ideal = np.array([s["rotation_deg"] - true_ref for s in truth["sections"]])
    errors = np.abs((table["RotationDeg"] - ideal + 180) % 360 - 180)
    assert np.median(errors[middle]) < DEMO_MEDIAN_DEG
    assert errors[middle].max() < DEMO_MIDDLE_MAX_DEG
    assert not table["Failed"].any()
    # anywhere in the stack, a turn far off is flagged, not passed as a clean registration
    hidden = [
        (int(k), round(float(errors[k]), 1))
        for k in np.flatnonzero(errors > DEMO_UNFLAGGED_MAX_DEG)
        if flags[k] in ("", "reference")
    ]
    assert not hidden, hidden


def test_a_stack_without_sections_is_refused(expect_vtk_error):
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, vtkMultiBlockDataSet())
    with expect_vtk_error("the stack has no sections"):
        assert not algorithm.Update()
    algorithm.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, "Name")
    blocks = vtkMultiBlockDataSet()
    blocks.SetBlock(0, vtkPolyData())
    algorithm.SetInputDataObject(0, blocks)
    with expect_vtk_error("no section of the stack has a contour"):
        assert not algorithm.Update()


def block_faces(n=7):
    """The sections' outlines in the block's frame: unmounted, with a slow bend of the object."""
    return [section(3.0 * k, RigidTransform(0.0, (2.0 * (k - 3) ** 2, 0.0))) for k in range(n)]



def test_references_on_port_1_from_a_reader_align_into_their_frame(tmp_path):
    faces = block_faces()
    turns, shifts = (9, -12, 4, 0, 14, -6, 3), np.linspace(-20, 20, 7)
    bends = [RigidTransform(0.0, (2.0 * (k - 3) ** 2, 0.0)) for k in range(7)]
    sections = [
        section(3.0 * k, RigidTransform(a, (t, -t)) @ bend)
        for k, (a, t, bend) in enumerate(zip(turns, shifts, bends, strict=True))
    ]
    pv.MultiBlock(faces).save(tmp_path / "faces.vtm")
    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(tmp_path / "faces.vtm"))
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    algorithm.SetInputConnection(1, reader.GetOutputPort())
    assert algorithm.Update()
    aligned = pv.wrap(algorithm.GetOutputDataObject(0))
    for got, face in zip(aligned, faces, strict=True):  # the bend kept, the mountings undone
        assert np.abs(got.points - face.points).max() < 0.2
    table = algorithm.GetOutputDataObject(1)
    assert [table.GetColumnByName("Neighbour").GetValue(k) for k in range(7)] == [-1] * 7
    # and through reconstruct, with a list
    aligned, _, table = reconstruct(sections, references=faces, loft=None)
    assert np.abs(aligned[6].points - faces[6].points).max() < 0.2


def test_bad_references_fail_cleanly_naming_the_sections(expect_vtk_error, expect_vtk_warning):
    sections, _ = stack_of(4)
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, pv.MultiBlock(sections))
    elsewhere = block_faces(4)
    for face in elsewhere:
        face.points[:, 2] += 100.0
    algorithm.SetInputDataObject(1, pv.MultiBlock(elsewhere))
    with expect_vtk_error("no section with contours has a reference outline at its z: "
                          "section 0 (Block-00) (z = 0)"):
        assert not algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfBlocks() == 0
    assert algorithm.GetOutputDataObject(1).GetNumberOfRows() == 0
    algorithm.SetInputDataObject(1, vtkMultiBlockDataSet())
    with expect_vtk_error("the references have no sections"):
        assert not algorithm.Update()
    faces = block_faces(4)
    faces[1].points[3, 2] += 1.0
    algorithm.SetInputDataObject(1, pv.MultiBlock(faces))
    with expect_vtk_error("reference 1 (Block-01) is not planar"):
        assert not algorithm.Update()
    algorithm.SetInputDataObject(1, pv.MultiBlock(block_faces(4)))
    algorithm.SetDrift("trend")
    with expect_vtk_error("needs drift='none' with references"):
        assert not algorithm.Update()
    algorithm.SetDrift("none")
    with expect_vtk_warning("references: 2 of 4 sections with contours have no reference outline"):
        algorithm.SetInputDataObject(1, pv.MultiBlock(block_faces(2)))  # the rest are chained
        assert algorithm.Update()
    assert algorithm.GetOutputDataObject(0).GetNumberOfBlocks() == 4
    with pytest.raises(TypeError, match=r"reference 1 must be a pyvista\.PolyData"):
        reconstruct(sections, references=[block_faces(1)[0], pv.ImageData()])


def test_sections_made_of_two_point_segments_are_refused_with_the_way_to_join_them():
    """lines_from_points(close=True) makes a cell per segment: refused, naming the fix, which works."""
    sections = []
    for z in (0.0, 1.0, 2.0):
        points = np.column_stack([body(z), np.full(120, z)])
        sections.append(pv.lines_from_points(points, close=True))
    refused = r"section 0 .* holds 120 line cells of 2 points each .*PolyData\.strip\(\)"
    with pytest.raises(FilterError, match=refused):
        reconstruct(sections, loft=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        aligned, _, _ = reconstruct([s.strip() for s in sections], loft=None)
    assert aligned.n_blocks == 3
    assert all(aligned[k].n_cells == 1 for k in range(3))


def test_spacing_places_the_aligned_sections_at_their_z_so_that_they_loft():
    """Sections whose points all lie at z = 0, with spacing: aligned at k * spacing, and lofted between."""
    sections = []
    for k in range(5):
        outline = body(float(k))
        points = np.column_stack([outline, np.zeros(len(outline))])
        sections.append(pv.PolyData(points, lines=np.r_[len(outline) + 1, np.arange(len(outline)), 0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        aligned, surface, table = reconstruct(sections, spacing=2.0)
    for k in range(5):
        assert np.all(aligned[k].points[:, 2] == pytest.approx(2.0 * k))
    np.testing.assert_allclose(np.asarray(table["Z"], float), 2.0 * np.arange(5))
    assert surface.n_cells > 0
    assert surface.bounds[5] - surface.bounds[4] >= 8.0
