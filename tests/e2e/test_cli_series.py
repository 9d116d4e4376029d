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
