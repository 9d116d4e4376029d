"""A real client checks what we write: PyReconstruct's own ``Series.openJser`` opens every .jser
that :func:`sectiontps.io.write_pyreconstruct` writes.

PyReconstruct (the ``pyreconstruct`` package on PyPI) pins its own numpy and needs PySide6, so it
is installed into a virtual environment of its own, cached under
``~/.cache/sectiontps-tests/pyreconstruct-VERSION-pyXY`` (``SECTIONTPS_TEST_CACHE`` moves the
cache; a second run does not reinstall), and run headless (``QT_QPA_PLATFORM=offscreen``) in a
subprocess by ``pyreconstruct_client.py``, which writes what PyReconstruct read to a JSON file.
The test compares it with what we wrote: section numbers, z, each alignment's six numbers (the new
one equal to the matrices asked for), the current alignment, and every trace's name, closed flag
and points. It skips, with the reason, only where the package cannot be installed or imported.

A second test imports RECONSTRUCT copies written by :func:`write_reconstruct_series` with
PyReconstruct's ``xmlToJSON``: its ``default`` alignment must be the transform asked for, and its
traces (which it rounds to half a pixel and simplifies) must lie where it puts the original
series' traces.

Measured on the shared 2-core machine: the first run installs for about 2-3 minutes (1.8 GB in
the cache); after that the two tests take about 20 s together.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from sectiontps.io import (
    SeriesWarning,
    read_pyreconstruct,
    read_reconstruct_series,
    write_pyreconstruct,
    write_reconstruct_series,
)

from .jser_files import demo_series, file_mapping, write

VERSION = "1.20.0"
#: PyReconstruct 1.20.0 pins numpy 1.24.1, which has wheels up to Python 3.11.
PYTHON = shutil.which("python3.11") or (sys.executable if sys.version_info[:2] <= (3, 11) else None)
CACHE = Path(os.environ.get("SECTIONTPS_TEST_CACHE", Path.home() / ".cache" / "sectiontps-tests"))
SCRIPT = Path(__file__).with_name("pyreconstruct_client.py")
INSTALL_TIMEOUT = 1800
RUN_TIMEOUT = 600

pytestmark = pytest.mark.slow


def _environment(home: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(QT_QPA_PLATFORM="offscreen", HOME=str(home), PYTHONNOUSERSITE="1", PYTHONDONTWRITEBYTECODE="1")
    return env


def _tail(text: str, n: int = 3000) -> str:
    return text[-n:].strip()


@pytest.fixture(scope="session")
def pyreconstruct_python(tmp_path_factory) -> Path:
    """The Python of a virtual environment holding pyreconstruct==VERSION (made once, then reused)."""
    if PYTHON is None:
        pytest.skip(
            f"pyreconstruct {VERSION} needs Python <= 3.11 (it pins numpy 1.24.1); no python3.11 found"
        )
    tag = subprocess.run(
        [PYTHON, "-c", "import sys; print(f'{sys.version_info[0]}{sys.version_info[1]}')"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    venv = CACHE / f"pyreconstruct-{VERSION}-py{tag}"
    python = venv / "bin" / "python"
    marker = venv / ".installed"
    home = tmp_path_factory.mktemp("pyreconstruct-home")
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / f".pyreconstruct-{VERSION}-py{tag}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one install at a time across concurrent runs
        if not marker.exists():
            shutil.rmtree(venv, ignore_errors=True)
            steps = [
                [PYTHON, "-m", "venv", str(venv)],
                [
                    str(python),
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                    f"pyreconstruct=={VERSION}",
                ],
            ]
            for step in steps:
                try:
                    done = subprocess.run(
                        step,
                        capture_output=True,
                        text=True,
                        timeout=INSTALL_TIMEOUT,
                        env=_environment(home),
                        check=False,
                    )
                except subprocess.TimeoutExpired:
                    shutil.rmtree(venv, ignore_errors=True)
                    pytest.skip(f"installing pyreconstruct=={VERSION} took more than {INSTALL_TIMEOUT} s")
                if done.returncode != 0:
                    shutil.rmtree(venv, ignore_errors=True)
                    command = " ".join(step[-3:])
                    pytest.skip(
                        f"cannot install pyreconstruct=={VERSION} ({command} exit {done.returncode}): "
                        f"{_tail(done.stderr or done.stdout, 1500)}"
                    )
            marker.write_text(f"pyreconstruct=={VERSION}\n")
    probe = subprocess.run(
        [str(python), "-c", "from PyReconstruct.modules.datatypes.series import Series"],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT,
        env=_environment(home),
        check=False,
    )
    if probe.returncode != 0:
        why = _tail(probe.stderr, 1500)
        pytest.skip(f"pyreconstruct=={VERSION} is installed in {venv} but does not import: {why}")
    return python


def _pyreconstruct_reads(python: Path, paths: list[Path], work: Path) -> dict:
    result = work / "pyreconstruct_read.json"
    home = work / "home"
    home.mkdir(exist_ok=True)
    done = subprocess.run(
        [str(python), str(SCRIPT), str(result), *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT,
        env=_environment(home),
        check=False,
    )
    assert result.exists(), (
        f"the PyReconstruct client wrote nothing (exit {done.returncode}):\n{_tail(done.stderr)}"
    )
    return json.loads(result.read_text(encoding="utf-8"))


def _pyreconstruct_name(name: str) -> str:
    """PyReconstruct's ``Section.updateJSON`` joins whitespace in contour names with ``_`` (and commas)."""
    return "_".join(name.strip().split()).replace(",", "_")


def _compare(path: Path, read: dict, new: dict[int, np.ndarray], name: str):
    """What PyReconstruct read from ``path`` against our own reading of the same file."""
    assert "exception" not in read, f"PyReconstruct cannot open {path}:\n{read['exception']}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)
        ours = read_pyreconstruct(path)
    assert read["alignment"] == ours.alignment
    assert [int(k) for k in read["sections"]] == [s.index for s in ours]
    np.testing.assert_allclose([read["z"][str(s.index)] for s in ours], [s.z for s in ours], rtol=1e-12)
    for s in ours:
        theirs = read["sections"][str(s.index)]
        assert theirs["thickness"] == s.thickness
        tforms = {k: v for k, v in theirs["tforms"].items() if k != "no-alignment"}
        assert sorted(tforms) == sorted(s.alignments), s.index
        for alignment, six in tforms.items():
            a, b, c, d, e, f = six
            np.testing.assert_array_equal([[a, b, c], [d, e, f], [0, 0, 1]], s.alignments[alignment])
        if new:
            np.testing.assert_allclose(s.alignments[name], new[s.index], rtol=0, atol=1e-15)
        # PyReconstruct keeps 2-point traces (as open), we drop traces under 3 points: compare ours.
        kept = {
            cname: [t for t in traces if len(t["points"]) >= 3]
            for cname, traces in theirs["contours"].items()
        }
        kept = {cname: traces for cname, traces in kept.items() if traces}
        mine: dict[str, list] = {}
        for t in s.traces:
            mine.setdefault(_pyreconstruct_name(t.name), []).append(t)
        assert sorted(kept) == sorted(mine), s.index
        for cname, traces in mine.items():
            assert len(kept[cname]) == len(traces), (s.index, cname)
            for t, u in zip(traces, kept[cname], strict=True):
                assert t.closed == u["closed"], (s.index, cname)
                np.testing.assert_array_equal(t.points, np.array(u["points"], dtype=float).reshape(-1, 2))


def _fresh(folder: Path) -> Path:
    """A folder of its own per file: openJser makes its working folder ``.NAME`` beside the file."""
    folder.mkdir(parents=True)
    return folder


def test_pyreconstruct_opens_what_we_write(pyreconstruct_python, tmp_path, datasets):
    rng = np.random.default_rng(11)
    cases = []  # (path, matrices asked for, alignment name)

    def matrices(numbers):
        out = {}
        for k in numbers:
            angle, scale = rng.uniform(-0.5, 0.5), rng.uniform(0.8, 1.25)
            m = np.eye(3)
            m[:2, :2] = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            m[:2, :2] += rng.normal(0, 0.02, (2, 2))
            m[:2, 2] = rng.normal(0, 0.5, 2)
            out[k] = m
        return out

    made = demo_series(5)
    made["sections"][1]["contours"]["dendrite"].append(made["sections"][1]["contours"]["spine"][0])
    for layout in ("sections", "files"):
        data = made if layout == "sections" else file_mapping(made, "made")
        src = write(_fresh(tmp_path / f"made-{layout}") / "made.jser", data)
        cases.append((src, {}, None))  # the file we made, with its two alignments
        new = matrices(range(5))
        out = write_pyreconstruct(src, _fresh(tmp_path / f"ours-{layout}") / "made.jser", new)
        cases.append((out, new, "sectiontps"))
        current = write_pyreconstruct(
            src, _fresh(tmp_path / f"current-{layout}") / "made.jser", new, name="registered", current=True
        )
        cases.append((current, new, "registered"))

    for name in ("shapes1", "shapes2"):
        src = datasets / "pyreconstruct" / f"{name}.jser"
        if not src.exists():
            pytest.skip(f"dataset file {src} is not present")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SeriesWarning)
            numbers = [s.index for s in read_pyreconstruct(src)]
        new = matrices(numbers)
        cases.append(
            (
                write_pyreconstruct(src, _fresh(tmp_path / f"ours-{name}") / f"{name}.jser", new),
                new,
                "sectiontps",
            )
        )
        old = write(
            _fresh(tmp_path / f"old-{name}") / f"{name}.jser", file_mapping(json.loads(src.read_text()), name)
        )
        cases.append(
            (
                write_pyreconstruct(old, _fresh(tmp_path / f"ours-old-{name}") / f"{name}.jser", new),
                new,
                "sectiontps",
            )
        )

    reads = _pyreconstruct_reads(pyreconstruct_python, [c[0] for c in cases], tmp_path)
    for path, new, name in cases:
        _compare(path, reads[str(path)], new, name)
    # the current alignment we set is the one PyReconstruct shows
    assert {reads[str(p)]["alignment"] for p, _, n in cases if n == "registered"} == {"registered"}
    # PyReconstruct normalises whitespace in names: our "axon path" is its "axon_path"
    assert "axon_path" in reads[str(cases[0][0])]["sections"]["0"]["contours"]


def _bounds(traces) -> dict:
    """Per trace name, the bounding box of all its traces' points."""
    out = {}
    for name, items in traces.items():
        pts = np.vstack([np.array(t["points"], dtype=float).reshape(-1, 2) for t in items])
        out[name] = np.concatenate([pts.min(axis=0), pts.max(axis=0)])
    return out


def test_pyreconstruct_imports_our_reconstruct_copies(pyreconstruct_python, tmp_path, datasets):
    """PyReconstruct's own RECONSTRUCT importer reads our copies with the transforms we asked for,
    and the traces where the original series has them (in the image frame: they must not move)."""
    rng = np.random.default_rng(12)
    pairs = []  # (original copied to tmp, our copy, transforms, our reading of the original)
    for rel in ("reconstruct-cube/Cube_Ideal.ser", "mystery-object/mystery2.ser"):
        src = datasets / rel
        if not src.exists():
            pytest.skip(f"dataset file {src} is not present")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SeriesWarning)
            series = read_reconstruct_series(src)
        new = {}
        for s in series:
            angle, scale = rng.uniform(-0.5, 0.5), rng.uniform(0.8, 1.25)
            m = np.eye(3)
            m[:2, :2] = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            m[:2, 2] = rng.normal(0, 0.5, 2)
            new[s.index] = m
        original = tmp_path / f"original-{src.stem}"
        shutil.copytree(src.parent, original)  # xmlToJSON writes its working folder into the series folder
        for f in original.iterdir():
            f.chmod(0o644)
        copy = write_reconstruct_series(src, tmp_path / f"ours-{src.stem}", new).parent
        pairs.append((original, copy, new, series))
    reads = _pyreconstruct_reads(pyreconstruct_python, [p for pair in pairs for p in pair[:2]], tmp_path)
    for original, copy, new, series in pairs:
        before, after = reads[str(original)], reads[str(copy)]
        for read, where in ((before, original), (after, copy)):
            assert "exception" not in read, f"PyReconstruct cannot import {where}:\n{read['exception']}"
        # our reader and PyReconstruct's importer agree on the direction of the stored transforms
        for s in series:
            if s.polynomial is None:  # PyReconstruct truncates a polynomial to its affine part
                a, b, c, d, e, f = before["sections"][str(s.index)]["tforms"]["default"]
                np.testing.assert_allclose([[a, b, c], [d, e, f], [0, 0, 1]], s.transform, atol=1e-12)
        assert [int(k) for k in after["sections"]] == sorted(new)
        for key, section in after["sections"].items():
            a, b, c, d, e, f = section["tforms"]["default"]
            np.testing.assert_allclose([[a, b, c], [d, e, f], [0, 0, 1]], new[int(key)], rtol=0, atol=1e-9)
            # PyReconstruct rounds trace points to half a pixel and simplifies them (cv2.approxPolyDP):
            # the same outlines as its import of the original, within a pixel
            then, now = _bounds(before["sections"][key]["contours"]), _bounds(section["contours"])
            assert sorted(now) == sorted(then), key
            for name in now:
                np.testing.assert_allclose(now[name], then[name], rtol=0, atol=section["mag"], err_msg=name)
