"""SectionRegistration in real VTK pipelines, against the core, and with bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
import pyvista as pv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkDataObject, vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter

import sectiontps
from sectiontps.contours import area_centroid
from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import (
    FilterError,
    SectionRegistration,
    SectionRegistrationWarning,
    register_sections,
)
from sectiontps.filters.convert import array_from_numpy, array_to_numpy, points_to_numpy
from sectiontps.filters.registration import table_to_dict

POINTS = vtkDataObject.FIELD_ASSOCIATION_POINTS


# ---- helpers -------------------------------------------------------------------


def landmarks(section, name="LandmarkId"):
    """(ids, points (n, 3)) of the landmarks, sorted by id: what the filter must pair."""
    ids = array_to_numpy(section.GetPointData().GetArray(name))
    rows = np.flatnonzero(ids >= 0)
    rows = rows[np.argsort(ids[rows])]
    return ids[rows], points_to_numpy(section)[rows]


def connect(fixed, moving=None, **properties):
    registration = SectionRegistration()
    registration.SetInputDataObject(0, fixed)
    if moving is not None:
        registration.SetInputDataObject(1, moving)
    for name, value in properties.items():
        getattr(registration, f"Set{name}")(value)
    return registration


def outputs(registration):
    return [registration.GetOutputDataObject(port) for port in range(3)]


def params_of(registration):
    return table_to_dict(registration.GetOutputDataObject(2))


def field_value(polydata, name):
    return array_to_numpy(polydata.GetFieldData().GetArray(name))


def copy(polydata):
    duplicate = vtkPolyData()
    duplicate.DeepCopy(polydata)
    return duplicate


def snapshot(polydata):
    """Everything a filter could touch, as plain Python values."""
    state = {"points": points_to_numpy(polydata).tolist(), "mtime": polydata.GetMTime()}
    for kind in ("Point", "Cell", "Field"):
        data = getattr(polydata, f"Get{kind}Data")()
        for i in range(data.GetNumberOfArrays()):
            array = data.GetAbstractArray(i)
            values = [array.GetVariantValue(j).ToString() for j in range(array.GetNumberOfValues())]
            state[f"{kind}:{array.GetName()}"] = values
    state["lines"] = array_to_numpy(polydata.GetLines().GetConnectivityArray()).tolist()
    return state


def reorder(section, order):
    """The same closed outline with its points stored in `order` (cells renumbered)."""
    order = np.asarray(order)
    result = vtkPolyData()
    result.DeepCopy(section)
    points = points_to_numpy(section)[order]
    result.GetPoints().SetData(array_from_numpy(points, "Points"))
    for i in range(section.GetPointData().GetNumberOfArrays()):
        name = section.GetPointData().GetArrayName(i)
        values = array_to_numpy(section.GetPointData().GetArray(i))[order]
        result.GetPointData().RemoveArray(name)
        result.GetPointData().AddArray(array_from_numpy(values, name))
    new_index = np.empty_like(order)
    new_index[order] = np.arange(len(order))
    old = array_to_numpy(section.GetLines().GetConnectivityArray())
    lines = vtkCellArray()
    lines.InsertNextCell(len(old))
    for i in new_index[old]:
        lines.InsertCellPoint(int(i))
    result.SetLines(lines)
    return result


def assert_failed_cleanly(registration):
    assert registration.last_error
    aligned, glyphs, table = outputs(registration)
    assert aligned.GetNumberOfPoints() == 0
    assert glyphs.GetNumberOfPoints() == 0
    assert table.GetNumberOfRows() == 0
    assert table.GetNumberOfColumns() == 0


def assert_finite(registration):
    aligned, glyphs, _ = outputs(registration)
    for data in (aligned, glyphs):
        assert np.isfinite(points_to_numpy(data)).all()
        for i in range(data.GetPointData().GetNumberOfArrays()):
            array = data.GetPointData().GetArray(i)
            if array is not None and array.GetDataTypeAsString() in ("float", "double"):
                assert np.isfinite(array_to_numpy(array)).all(), array.GetName()
    for value in params_of(registration).values():
        if isinstance(value, float):
            assert np.isfinite(value)


# ---- the user's situations -------------------------------------------------------


def test_a_vtk_pipeline_reader_filter_writer_round_trip(tmp_path):
    """A section rotated 60 degrees, shifted (200, 50), bulged: back within 1 degree and 3 px."""
    readers = []
    for path in (SAMPLE_FIXED, SAMPLE_MOVING):
        reader = vtkXMLPolyDataReader()
        reader.SetFileName(str(path))
        readers.append(reader)
    registration = SectionRegistration()
    registration.SetInputConnection(0, readers[0].GetOutputPort())
    registration.SetInputConnection(1, readers[1].GetOutputPort())
    registration.SetMethod("paper")
    for port, name in ((0, "aligned.vtp"), (1, "glyphs.vtp")):
        writer = vtkXMLPolyDataWriter()
        writer.SetInputConnection(registration.GetOutputPort(port))
        writer.SetFileName(str(tmp_path / name))
        assert writer.Write() == 1
    back = vtkXMLPolyDataReader()
    back.SetFileName(str(tmp_path / "aligned.vtp"))
    back.Update()
    aligned = back.GetOutput()
    assert aligned.GetNumberOfPoints() == 248
    assert aligned.GetNumberOfLines() == 1
    truth = array_to_numpy(aligned.GetPointData().GetArray("AlignedTruth"))
    error = np.hypot(*(points_to_numpy(aligned) - truth)[:, :2].T)
    # The bulge (12 % of the radius) is deformation, not misalignment; what is
    # left after the rigid part is that deformation, a few pixels at most
    # away from the bulge.
    assert np.median(error) < 3.0
    assert field_value(aligned, "RigidMatrix").shape == (16,)
    assert abs(field_value(aligned, "RotationDeg")[0] - 60.0) < 1.0
    np.testing.assert_allclose(field_value(aligned, "Translation"), [200.0, 50.0], atol=3.0)
    assert field_value(aligned, "Scale")[0] == pytest.approx(1.08, abs=0.05)
    assert np.ptp(points_to_numpy(aligned)[:, 2]) == 0.0
    assert points_to_numpy(aligned)[0, 2] == 10.0  # the moving section's z is kept
    back.SetFileName(str(tmp_path / "glyphs.vtp"))
    back.Update()
    glyphs = back.GetOutput()
    assert glyphs.GetNumberOfPoints() == 31
    for name in ("Deformation", "DeformationMagnitude", "SplineDeformation", "LandmarkId"):
        assert glyphs.GetPointData().GetArray(name) is not None, name
    assert glyphs.GetPointData().GetVectors().GetName() == "Deformation"


def test_the_same_through_pyvista(fixed, moving):
    registration = connect(fixed, moving, Method="paper")
    assert registration.Update()
    aligned, glyphs, params = register_sections(pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING),
                                                method="paper")
    assert isinstance(aligned, pv.PolyData)
    assert isinstance(glyphs, pv.PolyData)
    assert params == params_of(registration)
    np.testing.assert_array_equal(aligned.points, points_to_numpy(outputs(registration)[0]))
    np.testing.assert_array_equal(glyphs["Deformation"],
                                  array_to_numpy(outputs(registration)[1].GetPointData()
                                                 .GetArray("Deformation")))
    # vtkPolyData in works as well as pyvista objects.
    _, _, again = register_sections(fixed, moving, method="paper")
    assert again == params


@pytest.mark.parametrize("method", ["paper", "default"])
def test_parity_with_the_core(fixed, moving, method):
    registration = connect(fixed, moving, Method=method)
    assert registration.Update()
    ids, fixed_landmarks = landmarks(fixed)
    moving_ids, moving_landmarks = landmarks(moving)
    np.testing.assert_array_equal(ids, moving_ids)
    outline = points_to_numpy(fixed)[:, :2]
    core = sectiontps.register(fixed_landmarks[:, :2], moving_landmarks[:, :2], method=method,
                               center=area_centroid(outline))
    params = params_of(registration)
    assert params["RotationDeg"] == core.rotation_deg
    assert params["Scale"] == core.scale
    assert params["Translation"] == tuple(core.translation)
    assert params["Center"] == tuple(core.center)
    assert params["BendingEnergy"] == core.bending_energy
    assert params["Anisotropy"] == core.anisotropy
    assert params["RMSBefore"] == core.rms_before
    assert params["RMSAfter"] == core.rms_after
    assert params["NumberOfLandmarks"] == 31
    assert params["Method"] == method
    assert params["LinearUsed"] == core.options["linear_used"]
    assert params["RigidLinearUsed"] == core.options["rigid_linear_used"]
    assert params["SmoothingUsed"] == core.options["smoothing_used"]
    assert params["CenterSource"] == "area centroid of the fixed contour"
    assert params["Pairing"] == "LandmarkId"
    aligned, glyphs, _ = outputs(registration)
    moving_points = points_to_numpy(moving)
    np.testing.assert_array_equal(points_to_numpy(aligned)[:, :2],
                                  core.align(moving_points[:, :2]))
    deformation = array_to_numpy(glyphs.GetPointData().GetArray("Deformation"))
    np.testing.assert_array_equal(deformation[:, :2], core.deformation(fixed_landmarks[:, :2]))
    np.testing.assert_array_equal(deformation[:, 2], 0.0)
    spline = array_to_numpy(glyphs.GetPointData().GetArray("SplineDeformation"))
    np.testing.assert_array_equal(spline[:, :2],
                                  core.spline_deformation(fixed_landmarks[:, :2]))
    magnitude = array_to_numpy(glyphs.GetPointData().GetArray("DeformationMagnitude"))
    np.testing.assert_allclose(magnitude, np.hypot(*deformation[:, :2].T), rtol=1e-15)
    # The matrix written is the one applied: T^-1, moving -> fixed.
    matrix = field_value(aligned, "RigidMatrix").reshape(4, 4)
    homogeneous = np.column_stack([moving_points, np.ones(len(moving_points))])
    np.testing.assert_allclose((homogeneous @ matrix.T)[:, :3], points_to_numpy(aligned),
                               atol=1e-10)
    assert_finite(registration)


def test_the_inputs_are_not_modified(fixed, moving):
    before = (snapshot(fixed), snapshot(moving))
    for sampling in ("landmarks", "contour", "grid"):
        registration = connect(fixed, moving, GlyphSampling=sampling, GlyphGeometry=True)
        assert registration.Update()
        # Writing into the outputs must not reach the inputs either.
        outputs(registration)[0].GetFieldData().AddArray(array_from_numpy([1.0], "Scratch"))
        outputs(registration)[0].GetPointData().AddArray(array_from_numpy(np.zeros(248), "X"))
    assert (snapshot(fixed), snapshot(moving)) == before


def test_every_input_array_reaches_the_aligned_output(fixed, moving):
    count = moving.GetNumberOfPoints()
    moving.GetPointData().AddArray(array_from_numpy(np.arange(3 * count, dtype=float)
                                                    .reshape(-1, 3), "Normals"))
    labels = vtkStringArray()
    labels.SetName("Stain")
    for i in range(count):
        labels.InsertNextValue(f"H&E {i}")
    moving.GetPointData().AddArray(labels)
    moving.GetCellData().AddArray(array_from_numpy(np.array([7.5]), "Thickness"))
    moving.GetFieldData().AddArray(array_from_numpy(np.array([3]), "SectionIndex"))
    registration = connect(fixed, moving)
    assert registration.Update()
    aligned = outputs(registration)[0]
    for kind in ("Point", "Cell", "Field"):
        source = getattr(moving, f"Get{kind}Data")()
        target = getattr(aligned, f"Get{kind}Data")()
        for i in range(source.GetNumberOfArrays()):
            name = source.GetArrayName(i)
            out = target.GetAbstractArray(name)
            assert out is not None, f"{kind} array {name} lost"
            original = source.GetAbstractArray(name)
            assert [out.GetVariantValue(j).ToString() for j in range(out.GetNumberOfValues())] \
                == [original.GetVariantValue(j).ToString()
                    for j in range(original.GetNumberOfValues())]
    for name in ("RigidMatrix", "RotationDeg", "Scale", "Translation", "Center",
                 "BendingEnergy", "Anisotropy"):
        assert aligned.GetFieldData().GetArray(name) is not None, name


def test_a_non_default_landmark_array_name(fixed, moving):
    reference = connect(copy(fixed), copy(moving))
    assert reference.Update()
    for section, name in ((fixed, "Marker"), (moving, "Pin")):
        ids = array_to_numpy(section.GetPointData().GetArray("LandmarkId"))
        section.GetPointData().RemoveArray("LandmarkId")
        section.GetPointData().AddArray(array_from_numpy(ids.astype(np.int16), name))
    registration = connect(fixed, moving)
    registration.SetInputArrayToProcess(0, 0, 0, POINTS, "Marker")
    registration.SetInputArrayToProcess(1, 1, 0, POINTS, "Pin")
    assert registration.Update()
    got, expected = params_of(registration), params_of(reference)
    assert got.pop("Pairing") == "Marker / Pin"
    expected.pop("Pairing")
    assert got == expected
    _, _, params = register_sections(fixed, moving, landmarks="Marker", moving_landmarks="Pin")
    assert params["RotationDeg"] == expected["RotationDeg"]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.randoms(use_true_random=False))
def test_shuffled_point_order_gives_the_same_result(random):
    fixed = vtkXMLPolyDataReader()
    fixed.SetFileName(str(SAMPLE_FIXED))
    fixed.Update()
    moving = vtkXMLPolyDataReader()
    moving.SetFileName(str(SAMPLE_MOVING))
    moving.Update()
    reference = connect(fixed.GetOutput(), moving.GetOutput())
    assert reference.Update()
    order = list(range(moving.GetOutput().GetNumberOfPoints()))
    random.shuffle(order)
    shuffled = reorder(moving.GetOutput(), order)
    registration = connect(fixed.GetOutput(), shuffled)
    assert registration.Update()
    # Same landmarks in the same (id) order: the same floats, not just close ones.
    assert params_of(registration) == params_of(reference)
    np.testing.assert_array_equal(points_to_numpy(outputs(registration)[0]),
                                  points_to_numpy(outputs(reference)[0])[order])


def test_points_pair_by_order_only_when_asked(fixed, moving):
    # The paper's simulated case: no landmark arrays, the same points in the same order.
    _, fixed_landmarks = landmarks(fixed)
    _, moving_landmarks = landmarks(moving)
    bare = [pv.PolyData(points) for points in (fixed_landmarks, moving_landmarks)]
    registration = connect(bare[0], bare[1], Method="paper", PairByOrder=True)
    assert registration.Update()
    params = params_of(registration)
    assert params["Pairing"] == "point order"
    assert params["Warnings"] == ""
    # Bare points: no closed contour, so C is the landmarks' mean.
    assert params["CenterSource"] == "mean of the fixed landmarks"
    core = sectiontps.register(fixed_landmarks[:, :2], moving_landmarks[:, :2], method="paper")
    assert params["RotationDeg"] == core.rotation_deg
    assert params["Translation"] == tuple(core.translation)
    _, _, direct = register_sections(bare[0], bare[1], method="paper", pair_by_order=True)
    assert direct["RotationDeg"] == core.rotation_deg


def test_bare_points_without_landmark_ids_are_never_paired_by_order(fixed, moving,
                                                                     expect_vtk_error):
    _, fixed_landmarks = landmarks(fixed)
    _, moving_landmarks = landmarks(moving)
    registration = connect(pv.PolyData(fixed_landmarks), pv.PolyData(moving_landmarks))
    with expect_vtk_error("neither section has the landmark point array 'LandmarkId'",
                          "PairByOrder"):
        assert not registration.Update()
    assert_failed_cleanly(registration)


def test_pair_by_order_needs_equal_counts(expect_vtk_error):
    square = pv.PolyData(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]]))
    five = pv.PolyData(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 2, 0.0]]))
    registration = connect(square, five, PairByOrder=True)
    with expect_vtk_error("different point counts (4 and 5)"):
        assert not registration.Update()
    assert_failed_cleanly(registration)


def test_contours_without_landmark_ids_are_matched_by_shape(expect_vtk_warning):
    """The sample pair (truth: 60 degrees) with its landmark ids removed: pairs come from the
    outlines, as in a stack, and the result says so; pairing the 248 points by their order
    (they start 37 points apart) would give 114 degrees."""
    bare = []
    for path in (SAMPLE_FIXED, SAMPLE_MOVING):
        section = pv.read(path)
        section.point_data.remove("LandmarkId")
        bare.append(section)
    registration = connect(bare[0], bare[1])
    with expect_vtk_warning("neither section has the landmark point array 'LandmarkId'",
                            "found by matching the contours"):
        assert registration.Update()
    params = params_of(registration)
    assert params["Pairing"] == "contours"
    assert params["RotationDeg"] == pytest.approx(60, abs=2)
    aligned = outputs(registration)[0]
    assert aligned.GetFieldData().GetAbstractArray("Pairing").GetValue(0) == "contours"
    with pytest.warns(SectionRegistrationWarning, match="found by matching the contours"):
        _, glyphs, direct = register_sections(*bare, glyph_sampling="contour")
    assert direct["RotationDeg"] == params["RotationDeg"]
    assert glyphs.n_points == bare[0].n_points
    _, _, by_order = register_sections(*bare, pair_by_order=True)
    assert abs(by_order["RotationDeg"] - 60) > 30


def test_a_named_landmark_array_that_is_missing_is_an_error(fixed, moving, expect_vtk_error):
    registration = connect(fixed, moving)
    registration.SetInputArrayToProcess(0, 0, 0, POINTS, "Nope")
    registration.SetInputArrayToProcess(1, 1, 0, POINTS, "Nope")
    with expect_vtk_error("has no point array 'Nope'", "'LandmarkId', 'ArcLength'"):
        assert not registration.Update()
    assert_failed_cleanly(registration)
    with pytest.raises(FilterError, match=r"no point array 'Nope' \(its point arrays: 'LandmarkId'"):
        register_sections(fixed, moving, landmarks="Nope")


def test_options_reach_the_core(fixed, moving):
    _, f = landmarks(fixed)
    _, m = landmarks(moving)
    centre = (150.0, 150.0)
    registration = connect(fixed, moving, Method="paper", Linear="affine", Smoothing=0.01,
                           Anchor="spline", Center=centre)
    assert registration.Update()
    core = sectiontps.register(f[:, :2], m[:, :2], method="paper", linear="affine",
                               smoothing=0.01, anchor="spline", center=centre)
    params = params_of(registration)
    assert params["RotationDeg"] == core.rotation_deg
    assert params["Translation"] == tuple(core.translation)
    assert params["LinearUsed"] == "affine"
    assert params["Anchor"] == "spline"
    assert params["SmoothingUsed"] == 0.01
    assert params["Center"] == centre
    assert params["CenterSource"] == "given"


def test_auto_smoothing_and_robust_mode(fixed, moving):
    registration = connect(fixed, moving, Smoothing="auto", DropSuspects=True)
    assert registration.Update()
    params = params_of(registration)
    assert params["Smoothing"] == "auto"
    assert params["DropSuspects"] is True
    assert params["SmoothingUsed"] >= 0.0


def test_glyph_sampling_contour_and_grid(fixed, moving):
    registration = connect(fixed, moving, GlyphSampling="contour")
    assert registration.Update()
    glyphs = outputs(registration)[1]
    assert glyphs.GetNumberOfPoints() == fixed.GetNumberOfPoints()
    ids = array_to_numpy(glyphs.GetPointData().GetArray("LandmarkId"))
    assert (ids >= 0).sum() == 31
    registration.SetGlyphSampling("grid")
    registration.SetGridSpacing(10.0)
    assert registration.Update()
    grid = points_to_numpy(outputs(registration)[1])
    steps = np.diff(np.unique(grid[:, 0]))
    np.testing.assert_allclose(steps, 10.0, rtol=1e-9)
    # Inside the outline only: the outline's area over the cell area, roughly.
    outline = points_to_numpy(fixed)[:, :2]
    area = abs(sectiontps.signed_area(outline))
    assert abs(len(grid) - area / 100.0) < 0.1 * area / 100.0
    assert outputs(registration)[1].GetPointData().GetArray("LandmarkId") is None


def test_arrow_geometry_scales_with_the_factor(fixed, moving):
    """Each arrow starts on its sample point, in the section plane, and is ``ScaleFactor``
    times its ``Deformation`` vector long, pointing along it."""
    bare = connect(fixed, moving)
    assert bare.Update()
    field = pv.wrap(outputs(bare)[1])
    samples, vectors = np.asarray(field.points), np.asarray(field.point_data["Deformation"])
    lengths = np.linalg.norm(vectors, axis=1)
    assert lengths.max() > 1.0
    direction = vectors / lengths[:, None]
    registration = connect(fixed, moving, GlyphGeometry=True)
    for factor in (1.0, 3.0):
        registration.SetScaleFactor(factor)
        assert registration.Update()
        arrows = pv.wrap(outputs(registration)[1])
        assert arrows.n_cells > 0
        # vtkGlyph3D writes one copy of the arrow per sample point, in their order, with
        # points of its own precision (float32): positions hold to its rounding
        points = np.asarray(arrows.points)
        held = 8 * np.finfo(points.dtype).eps * (np.abs(samples).max() + factor * lengths.max())
        per_arrow = points.reshape(len(samples), -1, 3).astype(float) - samples[:, None]
        along = np.einsum("akj,aj->ak", per_arrow, direction)
        np.testing.assert_allclose(along.min(axis=1), 0.0, atol=held)
        np.testing.assert_allclose(along.max(axis=1), factor * lengths, rtol=0, atol=held)
        np.testing.assert_allclose(per_arrow[..., 2], 0.0, atol=held)


def test_progress_reaches_one(fixed, moving):
    registration = connect(fixed, moving)
    seen = []
    registration.AddObserver("ProgressEvent", lambda obj, event: seen.append(obj.GetProgress()))
    assert registration.Update()
    assert seen == sorted(seen)
    assert seen[-1] == 1.0
    assert len(seen) >= 4


def test_setters_validate_and_modify_only_on_change():
    registration = SectionRegistration()
    before = registration.GetMTime()
    registration.SetMethod("default")
    registration.SetGlyphSampling("landmarks")
    registration.SetCenter(None)
    assert registration.GetMTime() == before
    registration.SetSmoothing("AUTO")
    assert registration.GetSmoothing() == "auto"
    assert registration.GetMTime() > before
    registration.SetCenter(1, 2)
    assert registration.GetCenter() == (1.0, 2.0)
    registration.SetCenter((1.0, 2.0, 0.0))
    assert registration.GetCenter() == (1.0, 2.0)
    bad = [("Method", "fastest", "Method must be one of"),
           ("Linear", "projective", "Linear must be one of"),
           ("Smoothing", -1.0, "Smoothing must be a finite number >= 0 or 'auto', got -1.0"),
           ("Smoothing", "gcv", "Smoothing must be a finite number >= 0 or 'auto', got 'gcv'"),
           ("Anchor", "centroid", "Anchor must be one of"),
           ("DropSuspects", "yes", "DropSuspects must be True or False"),
           ("Center", (1.0, np.nan), "must be finite"),
           ("GlyphSampling", "random", "GlyphSampling must be one of"),
           ("GridSpacing", -2.0, "GridSpacing must be >= 0"),
           ("ScaleFactor", 0.0, "ScaleFactor must be > 0"),
           ("GlyphGeometry", 3, "GlyphGeometry must be")]
    for name, value, message in bad:
        with pytest.raises(ValueError, match=message):
            getattr(registration, f"Set{name}")(value)
    registration.SetLinear(None)
    assert registration.GetLinear() is None


# ---- bad input through the pipeline --------------------------------------------------


def _drop_array(section, name="LandmarkId"):
    section.GetPointData().RemoveArray(name)


def _float_ids(section):
    ids = array_to_numpy(section.GetPointData().GetArray("LandmarkId"))
    section.GetPointData().RemoveArray("LandmarkId")
    section.GetPointData().AddArray(array_from_numpy(ids.astype(float), "LandmarkId"))


def _set_ids(section, change):
    ids = array_to_numpy(section.GetPointData().GetArray("LandmarkId"))
    change(ids)
    section.GetPointData().RemoveArray("LandmarkId")
    section.GetPointData().AddArray(array_from_numpy(ids.astype(np.int32), "LandmarkId"))


def _unpaired(section):
    def change(ids):
        ids[ids == 4] = 40
        ids[ids == 9] = 90

    _set_ids(section, change)


def _duplicate(section):
    def change(ids):
        rows = np.flatnonzero(ids == 5)
        ids[rows[0] + 1] = 5  # a non-landmark neighbour gets id 5 as well

    _set_ids(section, change)


def _two_shared(section, other):
    for data in (section, other):
        _set_ids(data, lambda ids: ids.__setitem__(ids > 1, -1))


def _empty(section):
    section.Initialize()


def _nan(section):
    section.GetPoints().SetPoint(17, (np.nan, 1.0, 10.0))


def _tilted(section):
    points = points_to_numpy(section)
    points[:, 2] += 0.01 * points[:, 0]
    section.GetPoints().SetData(array_from_numpy(points, "Points"))


def _reflected(section):
    points = points_to_numpy(section)
    points[:, 0] *= -1
    section.GetPoints().SetData(array_from_numpy(points, "Points"))


BAD_INPUTS = {
    "missing landmark array": (_drop_array, ["moving section (input port 1) has no point array "
                                             "'LandmarkId'", "LandmarkId"]),
    "float landmark array": (_float_ids, ["holds double values", "integer"]),
    "ids on one input only": (_unpaired, ["landmark ids 4, 9 are on the fixed section but not "
                                          "on the moving one", "ids 40, 90 are on the moving"]),
    "duplicate ids": (_duplicate, ["duplicate landmark ids", "id 5 at point ids"]),
    "fewer than 3 shared ids": (None, ["only 2 landmark ids are shared", "0, 1",
                                       "at least 3"]),
    "empty polydata": (_empty, ["moving section (input port 1) is empty"]),
    "NaN point": (_nan, ["non-finite", "point ids 17"]),
    "not planar": (_tilted, ["moving section (input port 1) is not planar", "z = const"]),
    "reflected": (_reflected, ["mirror image"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_an_error_event_and_the_filter_recovers(case, fixed, moving,
                                                             expect_vtk_error):
    breaker, messages = BAD_INPUTS[case]
    good = copy(moving)
    broken = copy(moving)
    if breaker is None:
        fixed_broken = copy(fixed)
        _two_shared(fixed_broken, broken)
        registration = connect(fixed_broken, broken)
    else:
        breaker(broken)
        registration = connect(fixed, broken)
    with expect_vtk_error(*messages):
        assert not registration.Update()
    assert_failed_cleanly(registration)
    for message in messages:
        assert message in registration.last_error
    with pytest.raises(FilterError, match=re.escape(messages[0])):
        registration.update_or_raise()
    # Fixed input: the same filter runs again and gives the normal answer.
    registration.SetInputDataObject(0, fixed)
    registration.SetInputDataObject(1, good)
    assert registration.Update()
    assert registration.last_error is None
    assert abs(params_of(registration)["RotationDeg"] - 60.0) < 1.0
    assert_finite(registration)


def test_port_one_not_connected(fixed, moving, expect_vtk_error):
    registration = connect(fixed)
    with expect_vtk_error("input port 1 (moving section) is not connected"):
        assert not registration.Update()
    assert_failed_cleanly(registration)
    registration.SetInputDataObject(1, moving)
    assert registration.Update()
    assert outputs(registration)[0].GetNumberOfPoints() == 248


def test_register_sections_raises_the_filter_message(fixed, moving):
    _unpaired(moving)
    with pytest.raises(FilterError, match="landmark ids 4, 9 are on the fixed section"):
        register_sections(fixed, moving)
    with pytest.raises(ValueError, match="landmark ids 4, 9"):  # FilterError is a ValueError
        register_sections(fixed, moving)
    with pytest.raises(TypeError, match=r"moving must be a pyvista\.PolyData or vtkPolyData"):
        register_sections(fixed, points_to_numpy(moving))
    with pytest.raises(ValueError, match="GlyphSampling must be one of"):
        register_sections(fixed, moving, glyph_sampling="everywhere")


def test_an_edited_input_refreshes_the_output(fixed, moving, expect_vtk_error):
    """Fixing the input in place (and marking it modified) re-runs the filter."""
    registration = connect(fixed, moving)
    assert registration.Update()
    ids = array_to_numpy(moving.GetPointData().GetArray("LandmarkId"))
    _float_ids(moving)
    moving.Modified()
    with expect_vtk_error("holds double values"):
        assert not registration.Update()
    moving.GetPointData().RemoveArray("LandmarkId")
    moving.GetPointData().AddArray(array_from_numpy(ids, "LandmarkId"))
    moving.Modified()
    assert registration.Update()
    assert registration.last_error is None


@settings(max_examples=25, deadline=None)
@given(angle=st.floats(-179.0, 179.0), tx=st.floats(-500.0, 500.0), ty=st.floats(-500.0, 500.0),
       z=st.floats(-100.0, 100.0), method=st.sampled_from(["paper", "default"]))
def test_a_purely_rigid_copy_comes_back_exactly(angle, tx, ty, z, method):
    """No deformation: any rotation and shift is recovered, and aligned == fixed."""
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(SAMPLE_FIXED))
    reader.Update()
    fixed = reader.GetOutput()
    points = points_to_numpy(fixed)
    centre = area_centroid(points[:, :2])
    a = np.radians(angle)
    rotation = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = copy(fixed)
    placed = (points[:, :2] - centre) @ rotation.T + centre + [tx, ty]
    moved.GetPoints().SetData(array_from_numpy(np.column_stack([placed, np.full(len(placed), z)]),
                                               "Points"))
    registration = connect(fixed, moved, Method=method)
    assert registration.Update()
    params = params_of(registration)
    assert params["RotationDeg"] == pytest.approx(angle, abs=1e-7)
    np.testing.assert_allclose(params["Translation"], [tx, ty], atol=1e-6)
    assert params["Scale"] == pytest.approx(1.0, abs=1e-10)
    aligned = points_to_numpy(outputs(registration)[0])
    np.testing.assert_allclose(aligned[:, :2], points[:, :2], atol=1e-6)
    np.testing.assert_array_equal(aligned[:, 2], z)
    deformation = array_to_numpy(outputs(registration)[1].GetPointData().GetArray("Deformation"))
    np.testing.assert_allclose(deformation, 0.0, atol=1e-6)


def test_a_displaced_landmark_is_named_by_its_id(fixed, moving, expect_vtk_warning):
    ids = array_to_numpy(moving.GetPointData().GetArray("LandmarkId"))
    row = int(np.flatnonzero(ids == 12)[0])
    x, y, z = moving.GetPoint(row)
    moving.GetPoints().SetPoint(row, (x, y + 25.0, z))  # a 25 px digitising slip
    registration = connect(fixed, moving, Method="paper")
    with expect_vtk_warning("suspect landmarks", "12"):
        assert registration.Update()
    assert "12" in params_of(registration)["SuspectLandmarkIds"].split()
    registration.SetDropSuspects(True)
    with expect_vtk_warning("dropped landmarks 12"):
        assert registration.Update()
    params = params_of(registration)
    assert params["DroppedLandmarkIds"] == "12"
    assert params["NumberOfLandmarks"] == 31
    with pytest.warns(SectionRegistrationWarning, match="dropped landmarks 12"):
        register_sections(fixed, moving, method="paper", drop_suspects=True)


def test_the_last_registration_and_its_landmark_pairs_are_kept(fixed, moving, expect_vtk_error):
    registration = connect(fixed, moving, Method="paper")
    assert registration.registration is None
    assert registration.Update()
    core = registration.registration
    assert isinstance(core, sectiontps.Registration)
    assert core.rotation_deg == params_of(registration)["RotationDeg"]
    ids, fixed_pairs, moving_pairs = registration.landmark_pairs
    expected_ids, expected_fixed = landmarks(fixed)
    np.testing.assert_array_equal(ids, expected_ids)
    np.testing.assert_array_equal(fixed_pairs, expected_fixed[:, :2])
    np.testing.assert_array_equal(moving_pairs, landmarks(moving)[1][:, :2])
    _unpaired(moving)
    moving.Modified()
    with expect_vtk_error("landmark ids 4, 9"):
        assert not registration.Update()
    assert registration.registration is None
    assert registration.landmark_pairs is None


def test_an_abort_stops_the_run_and_leaves_the_outputs_empty(fixed, moving):
    registration = connect(fixed, moving, GlyphSampling="grid", GridSpacing=2.0)

    def abort_midway(obj, event):
        if obj.GetProgress() >= 0.5:
            obj.SetAbortExecute(1)

    registration.AddObserver("ProgressEvent", abort_midway)
    registration.Update()
    assert "aborted" in registration.last_error
    assert_failed_cleanly(registration)
    assert registration.registration is None


def test_register_sections_progress_bar(fixed, moving, capsys):
    _, _, params = register_sections(fixed, moving, progress_bar=True)
    assert abs(params["RotationDeg"] - 60.0) < 1.0
    assert "SectionRegistration" in capsys.readouterr().err
