"""Every Python block of README.md and docs/*.md runs as written (ParaView's run in tests/hosts)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: Blocks for ParaView's own Python: tests/hosts/test_paraview_plugin.py runs them in pvbatch.
PARAVIEW = "from paraview"


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), re.S)


BLOCKS = [
    pytest.param(code, id=f"{page.relative_to(ROOT)}#{k}")
    for page in PAGES
    for k, code in enumerate(python_blocks(page))
    if not code.startswith(PARAVIEW)
]


def test_the_pages_have_python_examples():
    assert len(BLOCKS) >= 10


@pytest.mark.slow
@pytest.mark.vtk_warnings_expected  # a pipeline on the demo warns about the sections it flags
@pytest.mark.filterwarnings("ignore")  # the demo's flagged sections warn; the block decides what it prints
@pytest.mark.parametrize("code", BLOCKS)
def test_a_documented_python_block_runs_as_written(code, tmp_path, monkeypatch):
    pytest.importorskip("pyvista")
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "documented example", "exec"), {"__name__": "__docs__"})
    if "print(" in code:
        assert out.getvalue().strip(), "the example prints nothing"
