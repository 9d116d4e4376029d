"""`sectiontps reconstruct SERIES`: the stored alignment by default, auto and refine written back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.io import read_pyreconstruct, read_reconstruct_series  # noqa: E402

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
SHAPES = DATASETS / "pyreconstruct" / "shapes1.jser"
MYSTERY = DATASETS / "mystery-object" / "mystery2.ser"
#: The sections of MYSTERY that the auto-alignment test copies: enough neighbours to
#: register, and section 19, whose trace of 2 points the reader drops with a warning.
MYSTERY_SUBSET = range(17, 22)
needs_data = pytest.mark.skipif(not SHAPES.exists(), reason=f"the shared datasets are not here ({DATASETS})")


@pytest.fixture
def reconstruct(sectiontps_cli):
    """``reconstruct(*args)``: ``sectiontps reconstruct ARGS --quiet --no-png``, run in this process."""
    return lambda *args: sectiontps_cli("reconstruct", *args, "--quiet", "--no-png")


def _matrices(aligned_path: Path) -> dict[int, np.ndarray]:
    aligned = pv.read(aligned_path)
    out = {}
    for k in range(aligned.n_blocks):
        fd = aligned[k].field_data
        m = np.asarray(fd["AlignedMatrix"]).reshape(4, 4)
        out[int(fd["SectionIndex"][0])] = np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]],
                                                     [0, 0, 1.0]])
    return out


@needs_data
def test_a_series_is_lofted_as_its_authors_aligned_it_by_default(tmp_path, reconstruct):
    done = reconstruct(SHAPES, "-o", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["alignment"] == "stored"
    assert summary["written_back"] is None
    series = read_pyreconstruct(SHAPES)
    for index, matrix in _matrices(tmp_path / "out" / "aligned.vtm").items():
        np.testing.assert_allclose(matrix, series.section(index).transform, atol=1e-12)


@needs_data
def test_refine_writes_the_series_back_with_a_new_alignment_and_leaves_the_stored_ones(tmp_path, reconstruct):
    done = reconstruct(SHAPES, "-o", tmp_path / "out", "--alignment", "refine")
    assert done.returncode == 0, done.stderr
    copy = tmp_path / "out" / SHAPES.name
    written = read_pyreconstruct(copy, alignment="sectiontps")
    original = read_pyreconstruct(SHAPES)
    assert written.alignment_names() == sorted({*original.alignment_names(), "sectiontps"})
    for index, matrix in _matrices(tmp_path / "out" / "aligned.vtm").items():
        np.testing.assert_allclose(written.section(index).transform, matrix, atol=1e-9)
        np.testing.assert_allclose(read_pyreconstruct(copy).section(index).transform,
                                   original.section(index).transform, atol=0)


@needs_data
@pytest.mark.skipif(not MYSTERY.exists(), reason=f"{MYSTERY} is not here")
def test_auto_writes_a_reconstruct_copy_that_reads_back_equal(tmp_path, reconstruct):
    """``--alignment auto`` writes a RECONSTRUCT copy whose transforms read back as the aligned stack's.

    On five of the series' 41 sections (MYSTERY_SUBSET), which the claim does not depend on.
    """
    series_dir = tmp_path / "series"
    series_dir.mkdir()
    shutil.copy(MYSTERY, series_dir)
    for index in MYSTERY_SUBSET:
        shutil.copy(MYSTERY.with_suffix(f".{index}"), series_dir)
    done = reconstruct(series_dir / MYSTERY.name, "-o", tmp_path / "out", "--alignment", "auto")
    assert done.returncode == 0, done.stderr
    with pytest.warns(UserWarning, match="fewer than 3 points"):  # one trace of 2 points, dropped
        copy = read_reconstruct_series(tmp_path / "out" / "series" / MYSTERY.name)
    matrices = _matrices(tmp_path / "out" / "aligned.vtm")
    assert [section.index for section in copy.sections] == list(MYSTERY_SUBSET)
    for section in copy.sections:
        np.testing.assert_allclose(section.transform, matrices[section.index], atol=1e-9)


@needs_data
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--alignment", "stord"], "has no alignment 'stord'; it has 'default'"),
        (["--alignment", "refine", "--drift", "trend"], "takes no --drift trend"),
    ],
)
def test_wrong_alignment_options_on_a_series_are_usage_errors(tmp_path, extra, message, reconstruct):
    done = reconstruct(SHAPES, "-o", tmp_path / "out", *extra)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr
    assert not (tmp_path / "out").exists()


def test_refine_on_a_stack_without_stored_alignments_is_a_usage_error(tmp_path, reconstruct):
    from sectiontps.data import DEMO_STACK

    done = reconstruct(DEMO_STACK, "-o", tmp_path / "out", "--alignment", "refine")
    assert done.returncode == 2
    assert "needs a series with stored alignments" in done.stderr


@needs_data
def test_an_output_folder_inside_the_series_folder_is_refused(tmp_path, reconstruct):
    series_dir = tmp_path / "series"
    shutil.copytree(SHAPES.parent, series_dir)
    before = sorted(p.name for p in series_dir.iterdir())
    done = reconstruct(series_dir / SHAPES.name, "-o", series_dir / "out", "--alignment", "auto")
    assert done.returncode == 2
    assert "inside the series' folder" in done.stderr
    assert sorted(p.name for p in series_dir.iterdir()) == before


def _small_series(folder: Path, sections: int = 4) -> Path:
    """A RECONSTRUCT series of two structures, stored aligned (identity transforms)."""
    folder.mkdir(parents=True)
    (folder / "small.ser").write_text('<?xml version="1.0"?>\n<Series index="0"/>\n')
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    for k in range(1, sections + 1):
        traces = []
        for name, (cx, r) in {"cell": (0.0, 2.0), "nucleus": (0.6, 0.5)}.items():
            pts = np.column_stack([cx + r * np.cos(t) * (1 + 0.1 * np.cos(2 * t)), r * np.sin(t)])
            text = ", ".join(f"{x:.5f} {y:.5f}" for x, y in pts)
            traces.append(f'<Contour name="{name}" closed="true" points="{text},"/>')
        (folder / f"small.{k}").write_text(
            f'<?xml version="1.0"?>\n<Section index="{k}" thickness="0.05">\n'
            '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">\n'
            + "\n".join(traces) + "\n</Transform></Section>\n"
        )
    return folder / "small.ser"


def test_registration_flags_with_the_stored_alignment_are_said_to_have_no_effect(tmp_path, reconstruct):
    """Nothing is registered under the stored alignment: flags that would change a registration are named."""
    series = _small_series(tmp_path / "series")
    done = reconstruct(series, "-o", tmp_path / "out", "--max-rotation", "20", "--method", "paper")
    assert done.returncode == 0, done.stderr
    log = (tmp_path / "out" / "log.txt").read_text()
    assert ("with the stored alignment nothing is registered: --max-rotation 20, --method paper had no "
            "effect") in log
    plain = reconstruct(series, "-o", tmp_path / "plain")
    assert plain.returncode == 0, plain.stderr
    assert "nothing is registered" not in (tmp_path / "plain" / "log.txt").read_text()


def test_warnings_reach_stderr_with_quiet(tmp_path, sectiontps_cli):
    """``--quiet`` leaves out the progress bar and the summary, never the warnings (on stderr)."""
    series = _small_series(tmp_path / "series")
    done = sectiontps_cli("reconstruct", series, "-o", tmp_path / "out", "--no-png", "--quiet",
                          "--method", "paper")
    assert done.returncode == 0, done.stderr
    assert "warning: with the stored alignment nothing is registered: --method paper" in done.stderr
    assert done.stdout == ""
    loud = sectiontps_cli("reconstruct", series, "-o", tmp_path / "loud", "--no-png", "--method", "paper")
    assert "warning: with the stored alignment nothing is registered" in loud.stderr
    assert "sections placed by the series' stored alignment" in loud.stdout


def _shifted_copy(folder: Path, shift=(100.0, 0.0)) -> Path:
    """SHAPES with a second alignment 'shifted': its stored one moved by ``shift``."""
    from sectiontps.io import write_pyreconstruct

    move = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]], [0.0, 0.0, 1.0]])
    series = read_pyreconstruct(SHAPES)
    folder.mkdir()
    return write_pyreconstruct(SHAPES, folder / SHAPES.name,
                               {s.index: move @ s.transform for s in series.sections}, name="shifted")


@needs_data
def test_a_second_write_back_takes_the_next_free_name_and_keeps_the_first(tmp_path, reconstruct):
    """Refining a copy that has an alignment 'sectiontps' writes 'sectiontps-2', never replaces it."""
    first = reconstruct(SHAPES, "-o", tmp_path / "one", "--alignment", "refine")
    assert first.returncode == 0, first.stderr
    copy = tmp_path / "one" / SHAPES.name
    again = reconstruct(copy, "-o", tmp_path / "two", "--alignment", "refine")
    assert again.returncode == 0, again.stderr
    assert "not written back" not in again.stderr
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["written_back"] == SHAPES.name
    assert summary["written_back_alignment"] == "sectiontps-2"
    log = (tmp_path / "two" / "log.txt").read_text()
    assert "the new alignment 'sectiontps-2'" in log
    assert "the Cavalieri volume: each section's trace area times half the gap" in log
    columns = json.loads((tmp_path / "two" / "sections.columns.json").read_text())
    assert "registered past it" in columns["neighbour"]
    assert "MAX_SKIP" in columns["neighbour"]
    twice = tmp_path / "two" / SHAPES.name
    assert read_pyreconstruct(twice).alignment_names() == ["default", "sectiontps", "sectiontps-2"]
    kept = read_pyreconstruct(twice, alignment="sectiontps").sections
    for a, b in zip(kept, read_pyreconstruct(copy, alignment="sectiontps").sections, strict=True):
        np.testing.assert_allclose(a.transform, b.transform, atol=0)
    new = read_pyreconstruct(twice, alignment="sectiontps-2")
    for index, matrix in _matrices(tmp_path / "two" / "aligned.vtm").items():
        np.testing.assert_allclose(new.section(index).transform, matrix, atol=1e-9)


@needs_data
def test_refine_starts_from_the_named_stored_alignment(tmp_path, reconstruct):
    """``--alignment refine --stored-alignment NAME`` corrects that alignment, not the current one."""
    series = _shifted_copy(tmp_path / "series")
    plain = reconstruct(series, "-o", tmp_path / "plain", "--alignment", "refine")
    named = reconstruct(series, "-o", tmp_path / "named", "--alignment", "refine", "--stored-alignment",
                        "shifted")
    assert plain.returncode == 0, plain.stderr
    assert named.returncode == 0, named.stderr
    summary = json.loads((tmp_path / "named" / "summary.json").read_text())
    assert summary["alignment"] == "refine (shifted)"
    assert summary["written_back_alignment"] == "sectiontps"
    a, b = _matrices(tmp_path / "plain" / "aligned.vtm"), _matrices(tmp_path / "named" / "aligned.vtm")
    for index in a:  # the named alignment's frame: 100 units to the right, corrected alike
        np.testing.assert_allclose(b[index][:2, 2] - a[index][:2, 2], [100.0, 0.0], atol=1e-3)
    stored = reconstruct(series, "-o", tmp_path / "stored", "--stored-alignment", "shifted")
    assert stored.returncode == 0, stored.stderr
    shifted = read_pyreconstruct(series, alignment="shifted")
    for index, matrix in _matrices(tmp_path / "stored" / "aligned.vtm").items():
        np.testing.assert_allclose(matrix, shifted.section(index).transform, atol=1e-12)


@needs_data
@pytest.mark.parametrize(
    ("stack", "extra", "message"),
    [
        ("small", ["--alignment", "refine", "--stored-alignment", "default"],
         "--stored-alignment default names an alignment of a PyReconstruct .jser; {stack} is a "
         "RECONSTRUCT series, which stores one alignment and no names"),
        ("small", ["--alignment", "default"], "{stack} is a RECONSTRUCT series, which stores one "
         "alignment and no names"),
        ("demo", ["--stored-alignment", "default"], "the bundled demo (a .vtm stack) stores no alignment"),
        ("shapes", ["--alignment", "auto", "--stored-alignment", "default"],
         "--alignment auto registers from the traces alone: it takes no --stored-alignment"),
        ("shapes", ["--alignment", "refine", "--stored-alignment", "stord"],
         "has no alignment 'stord'; it has 'default'"),
        ("shapes", ["--alignment", "default", "--stored-alignment", "other"],
         "give one (--alignment refine --stored-alignment NAME corrects a named one)"),
    ],
)
def test_a_named_stored_alignment_where_there_is_none_is_a_usage_error(tmp_path, stack, extra, message,
                                                                      sectiontps_cli):
    path = {"small": lambda: _small_series(tmp_path / "series"), "demo": lambda: None,
            "shapes": lambda: SHAPES}[stack]()
    args = ([] if path is None else [path]) + ["-o", tmp_path / "out", "--quiet", "--no-png", *extra]
    done = sectiontps_cli("reconstruct", *args)
    assert done.returncode == 2, done.stderr
    assert message.format(stack=path) in done.stderr
    assert not (tmp_path / "out").exists()
