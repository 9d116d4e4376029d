"""The Slicer module's Slicer-free library (plugin/slicer/SectionTPS/SectionTPSLib) with real VTK.

Slicer cannot run here. What its Logic hands the library is reproduced with
the real thing: the polydata a model node holds (read from the bundled
.vtp files), and the labels and RAS positions of point lists as Slicer saves
and loads them (.mrk.json files written and read by sectiontps.io, which the
io tests check against Slicer's schema). The module file itself and its .ui
are checked statically in test_slicer_module.py.
"""

from __future__ import annotations

import doctest
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkFiltersCore import vtkFeatureEdges
from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader, vtkXMLPolyDataReader

import sectiontps
from sectiontps.contours import area_centroid
from sectiontps.data import DEMO_STACK, SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.io import read_landmarks, write_landmarks

MODULE_DIR = Path(__file__).resolve().parents[2] / "plugin" / "slicer" / "SectionTPS"
sys.path.insert(0, str(MODULE_DIR))
from SectionTPSLib import logic  # noqa: E402


def _read(path):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def _contour_and_landmarks(polydata):
    """Contour points in cell order and {landmark id: position}, as a Slicer user has them."""
    points = vtk_to_numpy(polydata.GetPoints().GetData()).astype(float)
    ids = vtk_to_numpy(polydata.GetPointData().GetArray("LandmarkId"))
    cell = polydata.GetCell(0)
    ring = [cell.GetPointId(i) for i in range(cell.GetNumberOfPoints())]
    if ring[0] == ring[-1]:
        ring = ring[:-1]
    return points[ring], {int(i): points[k] for k, i in enumerate(ids) if i >= 0}


@pytest.fixture
def sample():
    return _read(SAMPLE_FIXED), _read(SAMPLE_MOVING)


@pytest.fixture
def point_list_files(sample, tmp_path):
    """Two .mrk.json point lists of the sample's landmarks; the moving one shuffled."""
    paths = []
    rng = np.random.default_rng(7)
    for name, polydata in zip(("fixed", "moving"), sample, strict=True):
        _, marks = _contour_and_landmarks(polydata)
        labels = [f"L{i}" for i in marks]
        points = np.array(list(marks.values()))
        if name == "moving":
            order = rng.permutation(len(labels))
            labels, points = [labels[k] for k in order], points[order]
        path = tmp_path / f"{name}.mrk.json"
        write_landmarks(path, labels, points)
        paths.append(path)
    return paths


def _core(fixed_points, moving_points, loop):
    return sectiontps.register(np.asarray(fixed_points)[:, :2], np.asarray(moving_points)[:, :2],
                               center=area_centroid(loop[:, :2]))


def test_model_nodes_polydata_registers_like_the_core(sample):
    fixed, moving = sample
    result = logic.register_pair(fixed, moving, **logic.registration_options())
    loop, fixed_marks = _contour_and_landmarks(fixed)
    _, moving_marks = _contour_and_landmarks(moving)
    ids = sorted(fixed_marks)
    core = _core([fixed_marks[i] for i in ids], [moving_marks[i] for i in ids], loop)
    assert result.parameters["RotationDeg"] == pytest.approx(core.rotation_deg, abs=1e-9)
    np.testing.assert_allclose(result.parameters["Translation"], core.translation, atol=1e-9)
    # the transform for a linear transform node maps the moving section onto the aligned one
    moving_xyz = vtk_to_numpy(moving.GetPoints().GetData())
    aligned_xyz = vtk_to_numpy(result.aligned.GetPoints().GetData())
    moved = moving_xyz @ result.moving_to_fixed[:3, :3].T + result.moving_to_fixed[:3, 3]
    np.testing.assert_allclose(aligned_xyz, moved, atol=1e-9)
    assert result.table.GetNumberOfRows() == 1
    assert result.deformation.GetNumberOfPolys() > 0  # arrows, for a model node
    assert result.aligned.GetPointData().GetArray("ArcLength") is not None


def test_point_lists_paired_by_label(sample, point_list_files):
    fixed_poly, moving_poly = sample
    (fixed_labels, fixed_ras), (moving_labels, moving_ras) = map(read_landmarks,
                                                                 point_list_files)
    labels, fixed_marks, moving_marks = logic.pair_point_lists(fixed_labels, fixed_ras,
                                                               moving_labels, moving_ras)
    assert labels == fixed_labels
    fixed_loop, _ = _contour_and_landmarks(fixed_poly)
    moving_loop, _ = _contour_and_landmarks(moving_poly)
    fixed = logic.landmark_section(fixed_loop, fixed_marks, what="fixed section")
    moving = logic.landmark_section(moving_loop, moving_marks, what="moving section")
    result = logic.register_pair(fixed, moving, **logic.registration_options())
    core = _core(fixed_marks, moving_marks, fixed_loop)
    assert result.parameters["RotationDeg"] == pytest.approx(core.rotation_deg, abs=1e-9)
    assert result.parameters["NumberOfLandmarks"] == 31
    assert abs(result.parameters["RotationDeg"] - 60.0) < 1.0


def test_model_with_point_lists(sample, point_list_files):
    fixed_poly, moving_poly = sample
    before = vtk_to_numpy(fixed_poly.GetPointData().GetArray("LandmarkId")).copy()
    (fl, fp), (ml, mp) = map(read_landmarks, point_list_files)
    _, fixed_marks, moving_marks = logic.pair_point_lists(fl, fp, ml, mp)
    fixed = logic.with_landmarks(fixed_poly, fixed_marks)
    moving = logic.with_landmarks(moving_poly, moving_marks)
    assert fixed.GetNumberOfPoints() == fixed_poly.GetNumberOfPoints() + 31
    ids = vtk_to_numpy(fixed.GetPointData().GetArray("LandmarkId"))
    assert (ids[:248] == -1).all()  # the point list decides, not the model's own array
    np.testing.assert_array_equal(ids[248:], np.arange(31))
    result = logic.register_pair(fixed, moving, **logic.registration_options())
    assert abs(result.parameters["RotationDeg"] - 60.0) < 1.0
    # the model's polydata is not modified
    assert fixed_poly.GetNumberOfPoints() == 248
    np.testing.assert_array_equal(
        vtk_to_numpy(fixed_poly.GetPointData().GetArray("LandmarkId")), before)


def test_parent_transform_is_applied(sample):
    fixed, moving = sample
    a = np.radians(10.0)
    turn = np.array([[np.cos(a), -np.sin(a), 0, 5], [np.sin(a), np.cos(a), 0, -3],
                     [0, 0, 1, 0], [0, 0, 0, 1]])
    base = logic.register_pair(fixed, moving, **logic.registration_options())
    turned = logic.register_pair(fixed, logic.transform_polydata(moving, turn),
                                 **logic.registration_options())
    assert turned.parameters["RotationDeg"] == pytest.approx(
        base.parameters["RotationDeg"] + 10.0, abs=1e-6)


def test_options_reach_the_filter(sample):
    options = logic.registration_options(method="paper", linear="affine", smoothing_mode="value",
                                         smoothing=0.5, drop_suspects="off", glyph_sampling="contour",
                                         scale_factor=2.0)
    result = logic.register_pair(*sample, **options)
    row = result.parameters
    assert (row["Method"], row["Linear"], row["SmoothingUsed"], row["DropSuspects"]) == (
        "paper", "affine", 0.5, False)
    auto = logic.register_pair(*sample, **logic.registration_options(smoothing_mode="auto"))
    assert auto.parameters["Smoothing"] == "auto"


@pytest.mark.parametrize(("options", "message"), [
    ({"method": "nope"}, "Method"),
    ({"scale_factor": 0.0}, "ScaleFactor must be > 0"),
    ({"smoothing_mode": "value", "smoothing": -1.0}, "Smoothing"),
    ({"linear": "curvy"}, "Linear"),
])
def test_bad_options_name_the_property(sample, options, message):
    with pytest.raises(ValueError, match=message):
        logic.register_pair(*sample, **logic.registration_options(**options))


def test_bad_point_lists_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"duplicate labels in the fixed list: \['a'\]"):
        logic.pair_point_lists(["a", "a", "b"], np.zeros((3, 3)), ["a", "b"], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"on the moving list but not on the fixed one: \['c'\]"):
        logic.pair_point_lists(["a", "b"], np.zeros((2, 3)), ["a", "b", "c"], np.zeros((3, 3)))


def test_bad_sections_are_named(sample):
    with pytest.raises(ValueError, match="has 2 points; a contour needs at least 3"):
        logic.landmark_section([[0, 0, 0], [1, 0, 0]], what="fixed section")
    with pytest.raises(ValueError, match=r"non-finite coordinates at points \[1\]"):
        logic.landmark_section([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]])
    fixed, moving = sample
    bare = logic.landmark_section(vtk_to_numpy(moving.GetPoints().GetData())[:50])
    bare.GetPointData().RemoveArray("LandmarkId")
    with pytest.raises(ValueError, match=r"moving section.*no point array 'LandmarkId'"):
        logic.register_pair(fixed, bare)


def _demo_blocks():
    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(DEMO_STACK))
    reader.Update()
    return reader.GetOutput()


def test_stack_model_splits_back_into_its_sections():
    demo = _demo_blocks()
    merged = logic.merge_sections(demo)  # what a Slicer user holds: one model
    blocks = logic.split_sections(merged)
    assert blocks.GetNumberOfBlocks() == demo.GetNumberOfBlocks() == 49
    z_demo = sorted(demo.GetBlock(k).GetPoint(0)[2] for k in range(49))
    for k in range(49):
        block = blocks.GetBlock(k)
        original = next(demo.GetBlock(j) for j in range(49)
                        if demo.GetBlock(j).GetPoint(0)[2] == z_demo[k])
        assert block.GetNumberOfCells() == original.GetNumberOfCells()
        assert block.GetNumberOfPoints() == original.GetNumberOfPoints()
        names = block.GetCellData().GetAbstractArray("StructureName")
        assert names is not None
        assert names.GetNumberOfValues() == original.GetNumberOfCells()


def test_split_refuses_a_tilted_contour():
    tilted = logic.landmark_section([[0, 0, 0], [5, 0, 1], [0, 5, 0]])
    with pytest.raises(ValueError, match="cell 0 of the stack model is not planar"):
        logic.split_sections(tilted)


@pytest.mark.slow
def test_reconstruct_gives_a_closed_surface():
    result = logic.reconstruct(logic.merge_sections(_demo_blocks()),
                               stack_options={"Drift": "trend"},
                               loft_options={"Method": "implicit", "Resolution": 64})
    assert result.sections.GetNumberOfRows() == 49
    assert result.structures.GetNumberOfRows() == 6
    edges = vtkFeatureEdges()
    edges.SetInputData(result.surface)
    edges.FeatureEdgesOff()
    edges.ManifoldEdgesOff()
    edges.BoundaryEdgesOn()
    edges.NonManifoldEdgesOn()
    edges.Update()
    assert result.surface.GetNumberOfCells() > 1000
    assert edges.GetOutput().GetNumberOfCells() == 0
    assert result.aligned.GetNumberOfCells() == logic.merge_sections(
        _demo_blocks()).GetNumberOfCells()


def _block_faces(blocks):
    """The demo's sections as their block faces showed them: points from ``TruePoints``."""
    from vtkmodules.vtkCommonDataModel import vtkMultiBlockDataSet

    faces = vtkMultiBlockDataSet()
    for k in range(blocks.GetNumberOfBlocks()):
        face = vtkPolyData()
        face.DeepCopy(blocks.GetBlock(k))
        face.GetPoints().SetData(face.GetPointData().GetArray("TruePoints"))
        faces.SetBlock(k, face)
    return faces


@pytest.mark.slow
def test_reconstruct_onto_a_block_face_model():
    """Both the stack and its block faces as one model each, as a Slicer user holds them."""
    demo = _demo_blocks()
    faces = logic.merge_sections(_block_faces(demo))
    result = logic.reconstruct(logic.merge_sections(demo), references=faces,
                               loft_options={"Resolution": 64})
    table = result.sections
    neighbour = table.GetColumnByName("Neighbour")
    assert [neighbour.GetValue(i) for i in range(49)] == [-1] * 49
    failed = table.GetColumnByName("Failed")
    assert not any(failed.GetValue(i) for i in range(49))
    with pytest.raises(ValueError, match="needs drift='none' with references"):
        logic.reconstruct(logic.merge_sections(demo), references=faces,
                          stack_options={"Drift": "trend"})


def test_reconstruct_bad_option_named():
    with pytest.raises(ValueError, match="Drift"):
        logic.reconstruct(logic.merge_sections(_demo_blocks()), stack_options={"Drift": "wild"})
    with pytest.raises(ValueError, match="has no property 'Wobble'"):
        logic.reconstruct(logic.merge_sections(_demo_blocks()), loft_options={"Wobble": 1})
    with pytest.raises(ValueError, match=r"MaxRotation must be a number of degrees in \(0, 180\]"):
        logic.reconstruct(logic.merge_sections(_demo_blocks()), stack_options={"MaxRotation": 270})


def test_docstring_examples():
    failures, tried = doctest.testmod(logic, optionflags=doctest.ELLIPSIS)
    assert tried >= 9
    assert failures == 0


# ---- invariants ------------------------------------------------------------------------

@st.composite
def stacks(draw):
    """A few sections at distinct z, each with one to three small polygons."""
    zs = draw(st.lists(st.integers(-50, 50), min_size=1, max_size=6, unique=True))
    sections = []
    for z in zs:
        rings = []
        for _ in range(draw(st.integers(1, 3))):
            n = draw(st.integers(3, 12))
            cx, cy = draw(st.floats(-100, 100)), draw(st.floats(-100, 100))
            t = np.linspace(0, 2 * np.pi, n, endpoint=False)
            rings.append(np.column_stack([cx + 5 * np.cos(t), cy + 3 * np.sin(t),
                                          np.full(n, 1.5 * z)]))
        sections.append(rings)
    return sections


@settings(max_examples=25, deadline=None)
@given(stacks())
def test_split_inverts_merge(sections):
    blocks = [logic.merge_sections([logic.landmark_section(ring) for ring in rings])
              for rings in sections]
    split = logic.split_sections(logic.merge_sections(blocks))
    by_z = sorted(range(len(sections)), key=lambda k: sections[k][0][0, 2])
    assert split.GetNumberOfBlocks() == len(sections)
    for k, original in enumerate(by_z):
        block = split.GetBlock(k)
        assert block.GetNumberOfCells() == len(sections[original])
        got = vtk_to_numpy(block.GetPoints().GetData())
        want = np.vstack(sections[original])
        assert np.allclose(np.sort(got, axis=0), np.sort(want, axis=0))


@settings(max_examples=25, deadline=None)
@given(st.permutations(range(8)), st.booleans())
def test_pairing_ignores_list_order(order, repeat_first):
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    marks = np.column_stack([10 * np.cos(t), 6 * np.sin(t) + t, np.zeros(8)])
    labels = [f"p{i}" for i in range(8)]
    shift = np.array([3.0, -2.0, 0.0])
    moved = marks + shift
    _, fixed, moving = logic.pair_point_lists(labels, marks, [labels[i] for i in order],
                                              moved[list(order)])
    np.testing.assert_allclose(moving - fixed, np.tile(shift, (8, 1)))
    contour = np.vstack([marks, marks[:1]]) if repeat_first else marks
    section = logic.landmark_section(contour, fixed)
    ids = vtk_to_numpy(section.GetPointData().GetArray("LandmarkId"))
    np.testing.assert_array_equal(ids, np.r_[np.full(8, -1), np.arange(8)])
