"""The README's VTK and pyvista examples run as written on the bundled pair.

The text below is the README's VTK and pyvista section as first written; when
the repository README carries the examples, the test also checks that they are still this exact text.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

VTK_EXAMPLE = '''\
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter
from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import SectionRegistration

registration = SectionRegistration()  # pairs landmarks by their LandmarkId point arrays
for port, path in enumerate((SAMPLE_FIXED, SAMPLE_MOVING)):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    registration.SetInputConnection(port, reader.GetOutputPort())
writer = vtkXMLPolyDataWriter()
writer.SetInputConnection(registration.GetOutputPort(0))  # the moving section, aligned
writer.SetFileName("aligned.vtp")
writer.Write()
params = registration.GetOutputDataObject(2)  # one-row vtkTable
print("rotation", params.GetColumnByName("RotationDeg").GetValue(0))
'''

PYVISTA_EXAMPLE = '''\
import pyvista as pv
from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import register_sections, render_registration

fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
aligned, glyphs, params = register_sections(fixed, moving, method="paper", glyph_geometry=True)
print(f"rotation {params['RotationDeg']:.2f} deg, translation {params['Translation']}")
aligned.save("aligned.vtp")
render_registration(fixed, moving, aligned, glyphs, params, "registration.png")
'''

README = Path(__file__).resolve().parents[2] / "docs" / "manual.md"


def run(code: str, where: Path, monkeypatch) -> str:
    monkeypatch.chdir(where)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README example", "exec"), {"__name__": "__readme__"})
    return out.getvalue()


def read_rotation(path: Path) -> float:
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput().GetFieldData().GetArray("RotationDeg").GetValue(0)


def test_vtk_example(tmp_path, monkeypatch):
    printed = run(VTK_EXAMPLE, tmp_path, monkeypatch)
    rotation = float(printed.split()[-1])
    assert abs(rotation - 60.0) < 1.0
    assert read_rotation(tmp_path / "aligned.vtp") == rotation


def test_pyvista_example(tmp_path, monkeypatch):
    printed = run(PYVISTA_EXAMPLE, tmp_path, monkeypatch)
    assert printed.startswith("rotation 60.")
    assert abs(read_rotation(tmp_path / "aligned.vtp") - 60.0) < 1.0
    assert (tmp_path / "registration.png").stat().st_size > 50_000


@pytest.mark.parametrize(("marker", "example"), [("SectionRegistration()", VTK_EXAMPLE),
                                                  ("register_sections(", PYVISTA_EXAMPLE)])
def test_the_readme_shows_these_examples(marker, example):
    text = README.read_text(encoding="utf-8") if README.exists() else ""
    if marker not in text:
        pytest.skip(f"README.md has no {marker} example yet")
    assert example in text, "the README example drifted from the tested text"
