"""The README as a newcomer reads it: the set-up commands; the manual's examples print what they say."""

from __future__ import annotations

import contextlib
import io
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
MANUAL = (ROOT / "docs" / "manual.md").read_text()
INSTALL = 'pip install ".[vtk,fast,test]" && sectiontps reconstruct -o out'
TEST = "python -m pytest"


def _blocks(heading: str) -> list[str]:
    section = MANUAL.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def _run(code: str, where: Path, monkeypatch) -> str:
    monkeypatch.chdir(where)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README example", "exec"), {"__name__": "__readme__"})
    return out.getvalue()


def test_the_two_set_up_commands_are_there_and_ci_runs_both_as_written():
    """Both commands in the README, CI running them as written, then the slow tests the second leaves out."""
    assert f"```bash\n{INSTALL}\n```" in README
    assert f"```bash\n{TEST}\n```" in README
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert any(f"( {INSTALL} )" in line for line in ci), "CI runs the README's first command as written"
    first = next(i for i, line in enumerate(ci) if f"( {INSTALL} )" in line)
    assert TEST in ci[first:], "CI runs the README's second command as written, after the first"
    second = ci.index(TEST, first)
    assert f"{TEST} -m slow" in ci[second:], "CI runs the slow tests the default leaves out, after it"


def test_the_core_example_runs_and_recovers_the_rotation(tmp_path, monkeypatch):
    (code,) = _blocks("The core: numpy in, numbers out")
    printed = _run(code, tmp_path, monkeypatch)
    angle = float(re.search(r"rotation (-?[\d.]+) deg", printed).group(1))
    assert angle == pytest.approx(60, abs=0.5)


@pytest.mark.slow
def test_the_scripted_reconstruction_runs_and_renders(tmp_path, monkeypatch):
    pytest.importorskip("pyvista")
    from sectiontps.filters import StackRegistrationWarning

    code = _blocks("Reconstructing a stack")[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StackRegistrationWarning)  # the sections it flags, if any
        printed = _run(code, tmp_path, monkeypatch)
    assert "sections flagged" in printed
    from PIL import Image

    with Image.open(tmp_path / "frog.png") as picture:
        assert picture.size[0] > 300
