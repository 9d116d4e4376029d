"""Where a series' alignment comes from: stored (the authors'), auto, refine; aligned stacks stay aligned."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from sectiontps.flags import Flag
from sectiontps.io import Section, Series, Trace
from sectiontps.stack import ALIGNMENTS, register_stack

pv = pytest.importorskip("pyvista")

from sectiontps.filters.stack import StackRegistration, reconstruct  # noqa: E402
from sectiontps.filters.stack_files import read_series, series_to_stack  # noqa: E402

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
MYSTERY = DATASETS / "mystery-object" / "mystery2.ser"


def _turn(deg: float, shift=(0.0, 0.0)) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), shift[0]], [np.sin(a), np.cos(a), shift[1]], [0, 0, 1.0]])


def _outline(k: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    r = 40 + 9 * np.cos(2 * t + 0.02 * k) + 4 * np.sin(3 * t)
    return np.column_stack([r * np.cos(t), 0.7 * r * np.sin(t)])


def _series(mountings, stored) -> Series:
    """Sections traced on images mounted by ``mountings`` (aligned frame -> image), stored as ``stored``."""
    sections = []
    for k, (mount, align) in enumerate(zip(mountings, stored, strict=True)):
        truth = _outline(k)
        image = truth @ mount[:2, :2].T + mount[:2, 2]
        organ = 0.2 * truth + [15.0, 5.0]
        organ_image = organ @ mount[:2, :2].T + mount[:2, 2]
        traces = (Trace("body", image), Trace("organ", organ_image))
        sections.append(Section(k + 1, 0.05 * (k + 1), 0.05, traces, align, f"demo.{k + 1}"))
    return Series("demo", tuple(sections), "demo.ser")


def _aligned_points(aligned, k: int) -> np.ndarray:
    return np.asarray(aligned[k].points)[:, :2]


def test_stored_places_every_section_by_its_own_transform_exactly_nothing_registered():
    rng = np.random.default_rng(3)
    mountings = [_turn(rng.uniform(-40, 40), rng.uniform(-30, 30, 2)) for _ in range(8)]
    stored = [np.linalg.inv(m) for m in mountings]
    series = _series(mountings, stored)
    aligned, _, table = reconstruct(series_to_stack(series), alignment="stored", loft=None)
    for k, section in enumerate(series.sections):
        expected = np.vstack([t.points for t in section.transformed_traces()])
        np.testing.assert_allclose(_aligned_points(aligned, k), expected, atol=1e-9)
        assert "stored" in table["Flags"][k].split(",")
    assert set(table["Frame"]) == {"input"}
    np.testing.assert_array_equal(table["RotationDeg"], 0.0)


def test_refine_keeps_a_correctly_stored_series_and_corrects_one_section_that_is_off():
    mountings = [_turn(0.0) for _ in range(9)]
    stored = [np.eye(3) for _ in range(9)]
    stored[4] = _turn(6.0, (3.0, -2.0))  # the author's alignment of one section is off
    series = _series(mountings, stored)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(series.sections, alignment="refine", method="procrustes")
    turns = np.array([t.angle_deg for t in result.transforms])
    assert np.abs(np.delete(turns, [3, 4, 5])).max() < 0.5
    assert np.abs(turns[[3, 5]]).max() < 1.5  # its neighbours are pulled a little towards it
    assert -6.0 < turns[4] < -3.0  # over half of the way back: the prior holds the rest
    assert result.frame == "input"


def test_refine_moves_a_section_stored_far_off_all_the_way_and_leaves_its_neighbours():
    """A mounting slip (one section stored 40 degrees and 8 units off, found with max_rotation 50):
    both its pairs agree where it is, so the prior lets go of it; the neighbours stay where the
    author put them (with the plain quadratic prior it stayed 19 degrees off and dragged them 10)."""
    mountings = [_turn(0.0) for _ in range(9)]
    stored = [np.eye(3) for _ in range(9)]
    stored[4] = _turn(40.0, (8.0, -3.0))
    series = _series(mountings, stored)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(series.sections, alignment="refine", method="procrustes", max_rotation=50)
    turns = np.array([t.angle_deg for t in result.transforms])
    assert abs(turns[4] + 40.0) < 1.0
    assert np.abs(np.delete(turns, 4)).max() < 0.5
    body = series.sections[4].traces[0].points
    placed = result.transforms[4](series.sections[4].to_section(body))
    assert np.abs(placed - body).max() < 0.02 * np.ptp(body)  # where it was traced: the truth
    assert Flag.JUMP in result.flags[4]  # a slip that large is still said


def test_auto_leaves_sections_that_came_in_aligned_where_they_were():
    """Round-ish outlines traced on aligned sections: chaining them would add up every pair's error."""
    series = _series([_turn(0.0) for _ in range(12)], [np.eye(3)] * 12)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = register_stack(series.sections, method="procrustes")
    assert any("came in aligned" in str(w.message) for w in caught)
    assert result.frame == "input"
    assert max(abs(t.angle_deg) for t in result.transforms) < 1.0


def test_auto_still_chains_sections_mounted_each_its_own_way():
    rng = np.random.default_rng(11)
    turns = rng.uniform(-60, 60, 10)
    series = _series([_turn(a) for a in turns], [np.eye(3)] * 10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(series.sections, method="procrustes")
    assert result.frame == "reference"
    found = np.array([t.angle_deg for t in result.transforms])
    relative = found - found[result.reference]
    expected = -(turns - turns[result.reference])
    np.testing.assert_allclose(relative, expected, atol=1.5)  # the outline changes along the stack


def test_a_degenerate_scale_is_flagged_and_not_composed():
    series = _series([_turn(0.0) for _ in range(6)], [np.eye(3)] * 6)
    shrunk = list(series.sections)
    small = tuple(Trace(t.name, 0.3 * t.points) for t in shrunk[4].traces)
    shrunk[4] = Section(5, shrunk[4].z, 0.05, small, np.eye(3), "demo.5")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(shrunk, method="default", reference=1)
    assert Flag.SCALE in result.flags[4]
    assert Flag.FAILED in result.flags[4]


def test_alignment_choices_and_what_does_not_go_with_them():
    series = _series([_turn(0.0) for _ in range(4)], [np.eye(3)] * 4)
    assert ALIGNMENTS == ("auto", "stored", "refine")
    with pytest.raises(ValueError, match="alignment must be one of"):
        register_stack(series.sections, alignment="stord")
    with pytest.raises(ValueError, match="takes no compression"):
        register_stack(series.sections, alignment="refine", compression=(0.9, 0.0))
    with pytest.raises(ValueError, match="drift='trend'"):
        register_stack(series.sections, alignment="stored", drift="trend")


def test_the_filter_refuses_stored_alignment_on_sections_that_have_none(expect_vtk_error):
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    ring = np.column_stack([30 * np.cos(t), 20 * np.sin(t), np.zeros(50)])
    blocks = pv.MultiBlock(
        [pv.PolyData(ring + np.array([0.0, 0.0, z]), lines=np.r_[51, np.arange(50), 0]) for z in (0.0, 1.0)]
    )
    algorithm = StackRegistration()
    algorithm.SetInputDataObject(0, blocks)
    algorithm.SetAlignment("stored")
    with expect_vtk_error("has no stored alignment"):
        assert not algorithm.Update()
    assert "has no stored alignment" in algorithm.last_error
    assert algorithm.GetOutputDataObject(0).GetNumberOfBlocks() == 0


def test_empty_sections_stay_in_the_aligned_stack_with_their_z():
    series = _series([_turn(0.0) for _ in range(5)], [np.eye(3)] * 5)
    sections = list(series.sections)
    sections[2] = Section(3, sections[2].z, 0.05, (), np.eye(3), "demo.3")
    stack = series_to_stack(Series("demo", tuple(sections), "demo.ser"))
    with pytest.warns(UserWarning, match="section 2 .* has no contour: kept, not registered"):
        aligned, _, table = reconstruct(stack, alignment="stored", loft=None)
    assert aligned.n_blocks == 5
    assert aligned[2].n_points == 1
    assert aligned[2].n_cells == 0
    assert aligned[2].points[0, 2] == pytest.approx(sections[2].z)
    assert "no-contour" in table["Flags"][2].split(",")


def test_structure_names_beyond_ascii_are_kept_through_the_stack_and_the_loft():
    """Names a user traced (Zellkern_ü, 线粒体) reach the aligned sections and the surface unchanged."""
    series = _series([_turn(0.0) for _ in range(4)], [np.eye(3)] * 4)
    renamed = {"body": "Zellkern_ü", "organ": "线粒体"}
    sections = tuple(
        Section(s.index, s.z, s.thickness, tuple(Trace(renamed[t.name], t.points) for t in s.traces),
                s.transform, s.source)
        for s in series.sections
    )
    aligned, surface, _ = reconstruct(series_to_stack(Series("demo", sections, "demo.ser")),
                                      alignment="stored")
    assert list(aligned[0].cell_data["StructureName"]) == ["Zellkern_ü", "线粒体"]
    assert sorted(str(n) for n in surface.field_data["StructureName"]) == sorted(renamed.values())


@pytest.mark.skipif(not MYSTERY.exists(), reason=f"the shared datasets are not here ({MYSTERY})")
@pytest.mark.parametrize("alignment", ["auto", "refine"])
@pytest.mark.slow  # the 41 sections: 15-29 s of CPU
def test_the_aligned_mystery_object_is_not_damaged(alignment):
    """Its stored alignment is the identity and right: realignment must keep it (issue: 162 degrees)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        series = read_series(MYSTERY)
        aligned, _, table = reconstruct(series_to_stack(series), alignment=alignment, loft=None)
    turns, flagged = [], []
    for k in range(aligned.n_blocks):
        if aligned[k].n_cells == 0:
            continue
        m = np.asarray(aligned[k].field_data["AlignedMatrix"]).reshape(4, 4)
        turns.append(abs(np.degrees(np.arctan2(m[1, 0], m[0, 0]))))
        flagged.append(bool(set(table["Flags"][k].split(",")) & {"failed", "ambiguous", "jump"}))
    turns = np.array(turns)
    assert set(table["Frame"]) == {"input"}
    assert np.median(turns) <= 1.0
    assert not any(t > 10.0 and not f for t, f in zip(turns, flagged, strict=True))


def test_every_table_column_is_documented_once_with_its_unit():
    series = _series([_turn(0.0) for _ in range(3)], [np.eye(3)] * 3)
    from sectiontps.flags import Flag as Flags
    from sectiontps.stack import TABLE_COLUMNS

    table = register_stack(series.sections, alignment="stored").table()
    assert list(table) == list(TABLE_COLUMNS)
    docs = (Path(__file__).resolve().parents[2] / "docs" / "outputs.md").read_text()
    for name, (unit, meaning) in TABLE_COLUMNS.items():
        assert f"| `{name}` | {unit or '-'} | {meaning} |" in docs
    for flag in Flags:
        assert f"| `{flag.value}` |" in docs


def test_the_misalignment_is_reported_as_register_reports_it():
    """A section mounted turned by +7 degrees reads RotationDeg 7 (fixed -> moving), turned back by -7."""
    series = _series([_turn(0.0), _turn(7.0), _turn(0.0)], [np.eye(3)] * 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(series.sections, method="procrustes", reference=1)
    table = result.table()
    assert table["RotationDeg"][1] == 0.0
    np.testing.assert_allclose(table["RotationDeg"][[0, 2]], -7.0, atol=0.5)
    np.testing.assert_allclose([result.transforms[k].angle_deg for k in (0, 2)], 7.0, atol=0.5)
