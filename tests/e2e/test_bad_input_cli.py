"""Every bad input tried on the command line: what it gets and its exit code.

One row of docs/errors.md per case, and one case per row (a test checks
that the two lists agree). Each case runs the command line's ``main`` in
this process, as the console script does (``sectiontps_cli``: the exit code
is what ``main`` returns); four of them (REAL_PROCESS: exit codes 2 and 1)
run again as the installed ``sectiontps`` command in a new process, where
VTK and Python print straight to its stderr. None may print a traceback, raw VTK error
blocks, a pyvista warning or terminal escape codes (in this process an
uncaught exception or a VTK message fails the test), and none may leave an
output folder or a staging folder behind. Stopping a run and a second run
on a folder another process holds are real processes too.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING  # noqa: E402

SECTIONTPS = shutil.which("sectiontps", path=str(Path(sys.executable).parent)) or "sectiontps"
DATA = Path(SAMPLE_FIXED).parent
DATASETS = Path(__file__).resolve().parents[2].parent / "shared" / "datasets"
ERRORS_MD = Path(__file__).resolve().parents[2] / "docs" / "errors.md"
NOISE = ("Traceback", "\x1b[", "ERROR:", "UserWarning", "vtkXMLParser", "returned failure")


def run(*args, timeout=300):
    return subprocess.run([SECTIONTPS, *map(str, args)], capture_output=True, text=True,
                          check=False, timeout=timeout)


@dataclass(frozen=True)
class Case:
    """A command line (``{name}`` fields are files made by the `files` fixture) and its answer."""

    tried: str
    args: tuple
    code: int
    says: str


# ---- the bad files -------------------------------------------------------------------


def _demo_blocks():
    return pv.read(DATA / "demo_stack.vtm")


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad")
    made = {"fixed": Path(SAMPLE_FIXED), "moving": Path(SAMPLE_MOVING), "demo": DATA / "demo_stack.vtm",
            "missing": root / "missing.vtp", "folder": root / "a_folder",
            "cube": DATASETS / "reconstruct-cube" / "Cube_Ideal.ser",
            "shapes": DATASETS / "pyreconstruct" / "shapes1.jser"}
    made["folder"].mkdir()
    good = Path(SAMPLE_FIXED).read_bytes()
    raw = {
        "garbage.vtp": b"\x00\x01 this is not a VTK file",
        "empty.vtp": b"",
        "truncated.vtp": good[: len(good) // 2],
        "truncated.vtk": b"# vtk DataFile Version 3.0\n",
        "broken.ser": b"<?xml version='1.0'?><Series index='1' ",
        "broken.jser": b'{"series": ',
        "broken.mrk.json": b'{"markups": [',
        "truncated.vtm": (DATA / "demo_stack.vtm").read_bytes()[:120],
    }
    for name, content in raw.items():
        made[name] = root / name
        made[name].write_bytes(content)
    fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    made["grid.vtp"] = root / "grid.vtp"
    fixed.cast_to_unstructured_grid().save(root / "grid.vtu")
    (root / "grid.vtu").rename(made["grid.vtp"])
    made["grid.vtk"] = root / "grid.vtk"
    fixed.cast_to_unstructured_grid().save(made["grid.vtk"])
    one_sided = moving.copy()
    one_sided.point_data.remove("LandmarkId")
    made["no_ids.vtp"] = root / "no_ids.vtp"
    one_sided.save(made["no_ids.vtp"])
    for name, section in (("points_fixed.vtp", fixed), ("points_moving.vtp", moving)):
        bare = pv.PolyData(np.asarray(section.points))
        made[name] = root / name
        bare.save(made[name])
    made["five_points.vtp"] = root / "five_points.vtp"
    pv.PolyData(np.asarray(moving.points)[:5]).save(made["five_points.vtp"])
    mirrored = moving.copy()
    mirrored.points[:, 0] *= -1
    made["mirrored.vtp"] = root / "mirrored.vtp"
    mirrored.save(made["mirrored.vtp"])
    blocks = _demo_blocks()
    for name, damage in (("stack", None), ("stack_truncated", "truncate")):
        folder = root / name
        folder.mkdir()
        for i in range(20, 26):
            blocks[i].save(folder / f"section_{i}.vtp")
        if damage:
            path = folder / "section_22.vtp"
            path.write_bytes(path.read_bytes()[:700])
        made[name] = folder
    for name, damage in (("missing_block.vtm", "remove"), ("truncated_block.vtm", "truncate")):
        folder = root / name.removesuffix(".vtm")
        folder.mkdir()
        pv.MultiBlock([blocks[i] for i in range(20, 26)]).save(folder / "stack.vtm")
        block = folder / "stack" / "stack_2.vtp"
        if damage == "remove":
            block.unlink()
        else:
            block.write_bytes(block.read_bytes()[:500])
        made[name] = folder / "stack.vtm"
    made["a_file"] = root / "a_file.txt"
    made["a_file"].write_text("not a folder")
    made["full"] = root / "full"
    made["full"].mkdir()
    (made["full"] / "results.csv").write_text("an earlier run's\n")
    made["inputs_inside"] = root / "inputs_inside"
    made["inputs_inside"].mkdir()
    shutil.copy(SAMPLE_FIXED, made["inputs_inside"] / "fixed.vtp")
    made["inside_fixed"] = made["inputs_inside"] / "fixed.vtp"
    return made


# ---- the table -------------------------------------------------------------------------

R = ("register", "{fixed}", "{moving}")
CASES = [
    # the command line itself
    Case("no command", (), 2, "usage: sectiontps"),
    Case("an unknown option", (*R, "--colour", "red"), 2, "unrecognized arguments: --colour"),
    Case("no -o", ("register", "{fixed}", "{moving}", "--no-out"), 2,
         "the following arguments are required: -o/--output"),
    # register: its inputs
    Case("register: FIXED does not exist", ("register", "{missing}", "{moving}"), 2,
         "input file {missing} does not exist"),
    Case("register: FIXED is a folder", ("register", "{folder}", "{moving}"), 2,
         "input {folder} is a folder, not a section file"),
    Case("register: a contour and a landmark list", ("register", "{fixed}", "{broken.mrk.json}"), 2,
         "FIXED and MOVING must both be contours"),
    Case("register: a garbage .vtp", ("register", "{garbage.vtp}", "{moving}"), 1,
         "cannot read {garbage.vtp}: not a VTK XML PolyData file"),
    Case("register: an empty .vtp", ("register", "{empty.vtp}", "{moving}"), 1,
         "cannot read {empty.vtp}: the file is empty"),
    Case("register: a truncated .vtp", ("register", "{truncated.vtp}", "{moving}"), 1,
         "cannot read {truncated.vtp}: not a valid VTK XML PolyData file, it may be truncated"),
    Case("register: a .vtp holding an unstructured grid", ("register", "{grid.vtp}", "{moving}"), 1,
         "cannot read {grid.vtp}: a VTK XML UnstructuredGrid file, not PolyData"),
    Case("register: a truncated legacy .vtk", ("register", "{truncated.vtk}", "{moving}"), 1,
         "cannot read {truncated.vtk}: not a valid legacy VTK file"),
    Case("register: a legacy .vtk holding an unstructured grid", ("register", "{grid.vtk}", "{moving}"),
         1, "cannot read {grid.vtk}: it holds a vtkUnstructuredGrid, not polydata contours"),
    Case("register: a malformed landmark list", ("register", "{broken.mrk.json}", "{broken.mrk.json}"),
         1, "{broken.mrk.json}: malformed JSON"),
    # register: landmarks
    Case("register: --landmarks names an array that is not there", (*R, "--landmarks", "Nope"), 2,
         "FIXED has no landmark point array 'Nope' (its point arrays: 'LandmarkId', 'ArcLength')"),
    Case("register: the landmark array on one section only", ("register", "{fixed}", "{no_ids.vtp}"), 2,
         "MOVING has no landmark point array 'LandmarkId' (its point arrays: 'ArcLength'"),
    Case("register: bare points without landmark ids", ("register", "{points_fixed.vtp}",
                                                        "{points_moving.vtp}"), 1,
         "has no contour (polyline or polygon cells) to find landmark pairs from"),
    Case("register: --pair-by-order with different point counts",
         ("register", "{points_fixed.vtp}", "{five_points.vtp}", "--pair-by-order"), 1,
         "different point counts (248 and 5)"),
    Case("register: a mirrored section", ("register", "{fixed}", "{mirrored.vtp}"), 1, "mirror"),
    # register: options and sizes
    Case("register: --smoothing -1", (*R, "--smoothing", "-1"), 2,
         "--smoothing must be a finite number >= 0 or 'auto', got -1"),
    Case("register: --field-spacing -1", (*R, "--field-spacing", "-1"), 2,
         "--field-spacing must be >= 0"),
    Case("register: --field-spacing 0.01", (*R, "--field-spacing", "0.01"), 2,
         "would need about 74.2 GiB of memory"),
    Case("register: --field-spacing 1e-6", (*R, "--field-spacing", "1e-6"), 2,
         "would need about 6.91 EiB of memory"),
    Case("register: --field-spacing 0.2 --max-memory 100M",
         (*R, "--field-spacing", "0.2", "--max-memory", "100M"), 2,
         "(1,556,879 points at spacing 0.2) would need about 190 MiB of memory, more than the budget "
         "of 100 MiB; use a larger --field-spacing, or raise --max-memory"),
    Case("register: --max-memory without a unit", (*R, "--max-memory", "12"), 2,
         "--max-memory must be a size of at least 1M"),
    # the output folder
    Case("-o is a file", (*R, "-o", "{a_file}"), 2, "output folder {a_file} is a file, not a folder"),
    Case("-o is inside a file", (*R, "-o", "{a_file}/out"), 2,
         "cannot be written: {a_file} is a file, not a folder"),
    Case("-o is a folder that is not empty", (*R, "-o", "{full}"), 2,
         "output folder {full} is not empty (1 entries: results.csv); choose a new folder, or pass "
         "--overwrite"),
    Case("--overwrite of a folder holding an input", ("register", "{inside_fixed}", "{moving}", "-o",
                                                      "{inputs_inside}", "--overwrite"), 2,
         "--overwrite would delete {inside_fixed}"),
    # reconstruct: the stack
    Case("reconstruct: the stack does not exist", ("reconstruct", "{missing}"), 2,
         "stack {missing} does not exist"),
    Case("reconstruct: a section file as the stack", ("reconstruct", "{fixed}"), 2,
         "is not a stack: expected a folder of .vtp sections or a .vtm, .ser, .jser file"),
    Case("reconstruct: an empty folder", ("reconstruct", "{folder}"), 2,
         "folder {folder} holds no .vtp sections and no single .ser series"),
    Case("reconstruct: a folder with a truncated section", ("reconstruct", "{stack_truncated}"), 1,
         "cannot read {stack_truncated}/section_22.vtp: not a valid VTK XML PolyData file"),
    Case("reconstruct: a .vtm with a missing block file", ("reconstruct", "{missing_block.vtm}"), 1,
         "its block file"),
    Case("reconstruct: a .vtm with a truncated block file", ("reconstruct", "{truncated_block.vtm}"), 1,
         "(a block of {truncated_block.vtm})"),
    Case("reconstruct: a truncated .vtm", ("reconstruct", "{truncated.vtm}"), 1,
         "cannot read {truncated.vtm}: not a valid VTK XML MultiBlock file"),
    Case("reconstruct: a corrupted .ser", ("reconstruct", "{broken.ser}"), 1, "broken.ser"),
    Case("reconstruct: a corrupted .jser", ("reconstruct", "{broken.jser}"), 1,
         "{broken.jser}: malformed JSON"),
    # reconstruct: --reference, in every format
    Case("reconstruct: --reference 999 on the demo", ("reconstruct", "--reference", "999"), 2,
         "--reference 999 is not a section of"),
    Case("reconstruct: --reference 999 on a folder", ("reconstruct", "{stack}", "--reference", "999"), 2,
         "--reference 999 is not a section of {stack}: it has 6 sections, 0 to 5"),
    Case("reconstruct: --reference 999 on a .vtm", ("reconstruct", "{demo}", "--reference", "999"), 2,
         "it has 49 sections, 0 to 48"),
    Case("reconstruct: --reference 999 on a .ser", ("reconstruct", "{cube}", "--reference", "999"), 2,
         "it has 16 sections, 0 to 15"),
    Case("reconstruct: --reference 999 on a .jser", ("reconstruct", "{shapes}", "--reference", "999"),
         2, "it has 5 sections, 0 to 4"),
    Case("reconstruct: --reference -1", ("reconstruct", "--reference", "-1"), 2,
         "--reference must be 'middle' or a section index >= 0, got -1"),
    Case("reconstruct: --reference -1 on a .ser", ("reconstruct", "{cube}", "--reference", "-1"), 2,
         "--reference must be 'middle' or a section index >= 0, got -1"),
    Case("reconstruct: --reference first", ("reconstruct", "--reference", "first"), 2,
         "--reference must be 'middle' or a section index"),
    # reconstruct: a series' named alignment
    Case("reconstruct: --stored-alignment on a .ser",
         ("reconstruct", "{cube}", "--alignment", "refine", "--stored-alignment", "default"), 2,
         "{cube} is a RECONSTRUCT series, which stores one alignment and no names"),
    Case("reconstruct: --stored-alignment on a .vtm", ("reconstruct", "{demo}", "--stored-alignment", "x"),
         2, "{demo} is a .vtm stack, which stores no alignment"),
    Case("reconstruct: --alignment auto --stored-alignment",
         ("reconstruct", "{shapes}", "--alignment", "auto", "--stored-alignment", "default"), 2,
         "--alignment auto registers from the traces alone: it takes no --stored-alignment"),
    Case("reconstruct: --stored-alignment unknown on a .jser",
         ("reconstruct", "{shapes}", "--alignment", "refine", "--stored-alignment", "manual"), 2,
         "{shapes} has no alignment 'manual'; it has 'default'"),
    # reconstruct: options
    Case("reconstruct: --jobs 0", ("reconstruct", "--jobs", "0"), 2, "--jobs must be >= 1"),
    Case("reconstruct: --jobs 1000", ("reconstruct", "--jobs", "1000"), 2,
         "(processes of about 256 MiB each) would need about 250 GiB of memory"),
    Case("reconstruct: --max-rotation 270", ("reconstruct", "--max-rotation", "270"), 2,
         "--max-rotation must be a number of degrees in (0, 180]"),
    Case("reconstruct: --compression without --cutting-direction",
         ("reconstruct", "{stack}", "--compression", "0.9"), 2,
         "--compression needs --cutting-direction"),
    Case("reconstruct: --references that do not exist", ("reconstruct", "--references", "{missing}"), 2,
         "references {missing} do not exist"),
    Case("reconstruct: a section file as --references", ("reconstruct", "--references", "{fixed}"), 2,
         "is not a stack"),
    Case("reconstruct: --references with --drift trend",
         ("reconstruct", "--references", "{demo}", "--drift", "trend"), 2,
         "--references needs --drift none"),
]


def _fill(text: str, files: dict) -> str:
    return re.sub(r"\{([\w.]+)\}", lambda m: str(files[m.group(1)]), text)


#: Cases run again as the installed command in a new process: usage errors of
#: argparse and of the output folder (exit 2), and unreadable files whose VTK
#: readers would print to the process's stderr (exit 1).
REAL_PROCESS = (
    "an unknown option",
    "-o is a folder that is not empty",
    "register: a garbage .vtp",
    "reconstruct: a .vtm with a truncated block file",
)


@pytest.mark.parametrize("case", CASES, ids=[c.tried for c in CASES])
def test_a_bad_input_gets_its_message_and_exit_code(case, files, tmp_path, sectiontps_cli):
    _check(case, files, tmp_path, sectiontps_cli)


@pytest.mark.parametrize("case", [c for c in CASES if c.tried in REAL_PROCESS],
                         ids=[c.tried for c in CASES if c.tried in REAL_PROCESS])
def test_the_installed_command_gives_a_bad_input_the_same_message_and_exit_code(case, files, tmp_path):
    _check(case, files, tmp_path, run)


def test_the_real_process_cases_are_cases():
    assert set(REAL_PROCESS) <= {c.tried for c in CASES}


def _check(case: Case, files: dict, tmp_path: Path, runner) -> None:
    """Run `case` with `runner` (in this process or the installed command); check its answer."""
    for needed in ("cube", "shapes"):
        if "{" + needed + "}" in case.args and not files[needed].exists():
            pytest.skip(f"public dataset {files[needed]} not found")
    args = [_fill(a, files) for a in case.args]
    out = tmp_path / "out"
    if case.args and "-o" not in case.args and "--no-out" not in case.args:
        args += ["-o", str(out), "--no-png"]
    args = [a for a in args if a != "--no-out"]
    before = {p: sorted(p.iterdir()) for p in (files["full"], files["inputs_inside"])}
    done = runner(*args)
    assert done.returncode == case.code, done.stderr
    assert _fill(case.says, files) in done.stderr + done.stdout
    for noise in NOISE:
        assert noise not in done.stderr, done.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no staging, no lock
    assert {p: sorted(p.iterdir()) for p in before} == before


def test_docs_errors_md_lists_every_case_and_only_those():
    table = ERRORS_MD.read_text().split("## The table", 1)[1].split("\n## ", 1)[0]  # the CLI's table only
    rows = [line.split("|")[1].strip() for line in table.splitlines()
            if line.startswith("| ") and not line.startswith("| Input tried")]
    listed = [r.strip("`") for r in rows]
    tried = [c.tried for c in CASES] + list(RUNNING)
    assert sorted(listed) == sorted(tried)


# ---- runs that are stopped or collide ----------------------------------------------------

RUNNING = {
    "Ctrl-C (SIGINT) during a run": 130,
    "SIGTERM during a run": 143,
    "a second run on a folder that a run holds": 2,
    "the run after one killed with SIGKILL": 0,
    "the run after one killed between the two renames of --overwrite": 2,
}


def _start_demo(out: Path) -> subprocess.Popen:
    """A real ``sectiontps reconstruct`` run, returned once its work has begun."""
    proc = subprocess.Popen([SECTIONTPS, "reconstruct", "-o", str(out), "--no-png", "--jobs", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.parent.glob(f".{out.name}.sectiontps-staging-*")):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never started writing"
        time.sleep(0.1)
    time.sleep(2.0)  # well into the registrations
    return proc


@pytest.mark.parametrize(("signal_number", "tried"),
                         [(2, "Ctrl-C (SIGINT) during a run"), (15, "SIGTERM during a run")])
def test_ctrl_c_and_sigterm_write_nothing_and_leave_no_staging(tmp_path, signal_number, tried):
    out = tmp_path / "demo"
    proc = _start_demo(out)
    proc.send_signal(signal_number)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == RUNNING[tried], stderr
    word = "interrupted" if signal_number == 2 else "terminated"
    assert f"sectiontps reconstruct: {word}; nothing written to {out}" in stderr
    for noise in NOISE:
        assert noise not in stderr, stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_second_run_is_refused_and_a_killed_runs_staging_is_removed_by_the_next(tmp_path):
    out = tmp_path / "demo"
    first = _start_demo(out)
    try:
        second = run("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png")
        assert second.returncode == RUNNING["a second run on a folder that a run holds"]
        assert f"output folder {out} is in use by another sectiontps run (process {first.pid})" in (
            second.stderr)
    finally:
        first.kill()  # as the out-of-memory killer does: no chance to clean up
        first.communicate(timeout=60)
    left = list(tmp_path.glob(".demo.sectiontps-staging-*"))
    assert len(left) == 1
    third = run("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png")
    assert third.returncode == RUNNING["the run after one killed with SIGKILL"], third.stderr
    assert f"removed {left[0]}, left by an earlier run on {out} that was killed" in third.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


def test_an_output_that_a_killed_overwrite_had_moved_aside_is_put_back(tmp_path):
    # --overwrite renames OUT aside, then the new output into place: killed in between
    aside = tmp_path / ".pair.sectiontps-old-x1y2z3"
    aside.mkdir()
    (aside / "parameters.json").write_text("{}\n")
    out = tmp_path / "pair"
    done = run("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png")
    assert done.returncode == RUNNING["the run after one killed between the two renames of --overwrite"]
    assert f"restored {out} from {aside}" in done.stderr
    assert f"output folder {out} is not empty (1 entries: parameters.json)" in done.stderr
    assert (out / "parameters.json").read_text() == "{}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pair"]
