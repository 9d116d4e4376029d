"""The ParaView plugin in a real ParaView: ``pvbatch`` runs pv_script.py on the bundled data.

The script loads plugin/paraview/sectiontps_plugin.py with ``LoadPlugin``,
applies the filters, fetches their outputs and writes what it measured to a
JSON file; these tests check it against the core run here, under the test's
own Python. Debian's ParaView 5.11 on Python 3.11 needs the plugin's
getargspec shim installed into its Python first (``--install-shim``, into a
temporary user site here); its VTK renders only through X, so the screenshot
is taken under ``xvfb-run`` when there is no display.

Measured on the 2-core CI machine: the main pvbatch run about 10 s, the
pip-installed run about 5 s.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sectiontps
from sectiontps.contours import area_centroid

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "plugin" / "paraview" / "sectiontps_plugin.py"
SCRIPT = Path(__file__).with_name("pv_script.py")
PVBATCH = shutil.which("pvbatch")
PVPYTHON = shutil.which("pvpython")
XVFB_RUN = shutil.which("xvfb-run")
HAS_DISPLAY = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
TIMEOUT = 180

pytestmark = [
    pytest.mark.paraview,
    pytest.mark.slow,  # pvbatch runs take longer than 10 s
    pytest.mark.skipif(PVBATCH is None, reason="pvbatch not found: install ParaView (Debian: "
                                               "apt-get install paraview python3-paraview)"),
]

#: Layer colours of the left panel (pv_script.COLORS), RGB 0-255.
LAYER_COLORS = {"fixed": (0, 158, 115), "moving": (230, 159, 0), "aligned": (0, 114, 178),
                "deformation": (204, 0, 102)}


def _run(args, *, env, timeout=TIMEOUT, display=False):
    command = [*args]
    virtual = display and not HAS_DISPLAY and XVFB_RUN
    if virtual:
        command = [XVFB_RUN, "-a", "-s", "-screen 0 1920x1080x24", *command]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout,
                          check=False)
    if virtual and "bad X server connection" in done.stderr:
        # xvfb-run -a can hand two concurrent runs the same display number: once more.
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout,
                              check=False)
    return done


def _environment(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(extra)
    return env


def _pvbatch_result(completed, result_file):
    assert result_file.exists(), (
        f"pvbatch wrote no result (exit {completed.returncode})\nstdout:\n{completed.stdout}\n"
        f"stderr:\n{completed.stderr[-4000:]}")
    result = json.loads(result_file.read_text(encoding="utf-8"))
    assert "exception" not in result, result["exception"] + "\nstderr:\n" + completed.stderr[-4000:]
    return result


@pytest.fixture(scope="module")
def user_base(tmp_path_factory):
    """A PYTHONUSERBASE whose site-packages holds the shim, installed by the documented command."""
    base = tmp_path_factory.mktemp("pvuser")
    runner = PVPYTHON or PVBATCH
    completed = _run([runner, str(PLUGIN), "--install-shim"], env=_environment(
        PYTHONUSERBASE=str(base)), timeout=60)
    assert completed.returncode == 0, completed.stderr
    return base, completed.stdout


@pytest.fixture(scope="module")
def run(user_base, tmp_path_factory):
    """One pvbatch run of pv_script.py: plain LoadPlugin, sectiontps from this checkout."""
    base, _ = user_base
    out = tmp_path_factory.mktemp("pvrun")
    result_file, screenshot = out / "result.json", out / "paraview_plugin.png"
    render = HAS_DISPLAY or XVFB_RUN is not None
    args = [PVBATCH, "--force-offscreen-rendering", str(SCRIPT), str(result_file)]
    if render:
        args += ["--screenshot", str(screenshot)]
    completed = _run(args, env=_environment(PYTHONUSERBASE=str(base)), display=True)
    result = _pvbatch_result(completed, result_file)
    return {"result": result, "stderr": completed.stderr, "returncode": completed.returncode,
            "screenshot": screenshot if render else None}


def _sample(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    data = reader.GetOutput()
    points = vtk_to_numpy(data.GetPoints().GetData()).astype(float)
    ids = vtk_to_numpy(data.GetPointData().GetArray("LandmarkId"))
    cell = data.GetCell(0)
    loop = [cell.GetPointId(i) for i in range(cell.GetNumberOfPoints())]
    if loop[0] == loop[-1]:
        loop = loop[:-1]
    return points, ids, points[loop, :2]


@pytest.fixture(scope="module")
def core_answer():
    """``sectiontps.register`` on the sample pair, in this Python (numpy 2, scipy 1.17)."""
    from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING

    fixed, fixed_ids, loop = _sample(SAMPLE_FIXED)
    moving, moving_ids, _ = _sample(SAMPLE_MOVING)
    ids = np.intersect1d(fixed_ids[fixed_ids >= 0], moving_ids[moving_ids >= 0])
    rows_f = np.array([np.flatnonzero(fixed_ids == i)[0] for i in ids])
    rows_m = np.array([np.flatnonzero(moving_ids == i)[0] for i in ids])
    # The filter's centre: the area centroid of the fixed contour's closed loop.
    return sectiontps.register(fixed[rows_f, :2], moving[rows_m, :2], center=area_centroid(loop),
                               labels=ids)


def _cases(stderr: str) -> dict[str, str]:
    """stderr split at the script's ``=== CASE name`` markers."""
    parts = re.split(r"^=== CASE (\w+)$", stderr, flags=re.MULTILINE)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_shim_installs_only_what_is_needed(user_base):
    base, message = user_base
    files = sorted(p.name for p in base.rglob("sectiontps_getargspec*"))
    if "no shim needed" in message:  # ParaView's Python still has getargspec (< 3.11)
        assert files == []
    else:
        assert files == ["sectiontps_getargspec.pth", "sectiontps_getargspec.py"], message


def test_uninstall_shim_removes_what_install_wrote(tmp_path):
    runner = PVPYTHON or PVBATCH
    env = _environment(PYTHONUSERBASE=str(tmp_path))
    installed = _run([runner, str(PLUGIN), "--install-shim"], env=env, timeout=60)
    assert installed.returncode == 0, installed.stderr
    removed = _run([runner, str(PLUGIN), "--uninstall-shim"], env=env, timeout=60)
    assert removed.returncode == 0, removed.stderr
    assert list(tmp_path.rglob("sectiontps_getargspec*")) == []
    if "no shim needed" not in installed.stdout:
        assert "removed" in removed.stdout


def _documented_paraview_blocks() -> list[tuple[str, str]]:
    out = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        blocks = re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), re.S)
        out += [(f"{page.relative_to(ROOT)}#{k}", b) for k, b in enumerate(blocks)
                if b.startswith("from paraview")]
    return out


@pytest.mark.parametrize(("where", "code"), _documented_paraview_blocks())
def test_the_documented_paraview_examples_run_in_pvbatch_as_written(user_base, tmp_path, where, code):
    """The docs' ParaView blocks, from the repository root as they say, in Debian's pvbatch."""
    base, _ = user_base
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    done = subprocess.run([PVBATCH, "--force-offscreen-rendering", str(script)], cwd=ROOT,
                          env=_environment(PYTHONUSERBASE=str(base)), capture_output=True, text=True,
                          timeout=TIMEOUT, check=False)
    assert done.returncode == 0, f"{where}:\n{done.stdout}\n{done.stderr[-3000:]}"
    printed = [float(v) for v in re.findall(r"^(-?\d+\.\d+)\s*$", done.stdout, re.M)]
    assert printed, f"{where} printed no rotation: {done.stdout}"
    assert abs(printed[-1] - 60.0) < 1.0


def test_plain_loadplugin_loads_the_filters_from_the_checkout(run):
    result = run["result"]
    assert run["returncode"] == 0
    assert result["done"]
    assert Path(result["sectiontps_file"]).is_relative_to(ROOT / "sectiontps")
    assert Path(result["filters_file"]) == ROOT / "filters" / "__init__.py"
    # ParaView 5.11 on Python >= 3.11 got getargspec from the installed .pth shim
    expected = "sectiontps_getargspec" if result["python"] >= [3, 11] else "inspect"
    assert result["getargspec_module"] == expected


def test_registration_matches_the_core(run, core_answer):
    params = run["result"]["registration"]["params"]
    # Same landmarks, same options; only numpy/scipy/LAPACK versions differ.
    assert params["RotationDeg"] == pytest.approx(core_answer.rotation_deg, abs=1e-6)
    assert params["Scale"] == pytest.approx(core_answer.scale, rel=1e-9)
    np.testing.assert_allclose(params["Translation"], core_answer.translation, atol=1e-6)
    np.testing.assert_allclose(params["Center"], core_answer.center, atol=1e-9)
    assert params["BendingEnergy"] == pytest.approx(core_answer.bending_energy, rel=1e-6)
    # and the sample pair was rotated by 60 degrees
    assert abs(params["RotationDeg"] - 60.0) < 1.0
    assert params["NumberOfLandmarks"] == 31


def test_landmark_ids_and_arrays_kept(run):
    reg = run["result"]["registration"]
    assert reg["aligned_landmarks"] == reg["moving_landmarks"]
    assert {"LandmarkId", "ArcLength", "AlignedTruth"} <= set(reg["aligned_arrays"])
    assert reg["aligned_points"] == 248
    assert reg["glyph_points"] == 31
    assert {"Deformation", "DeformationMagnitude", "SplineDeformation"} <= set(reg["glyph_arrays"])
    assert run["result"]["registration_arrays"] == [["POINTS", "LandmarkId"]] * 2


def test_aligned_points_are_the_rigid_matrix_applied(run):
    from sectiontps.data import SAMPLE_MOVING

    reg = run["result"]["registration"]
    moving, _, _ = _sample(SAMPLE_MOVING)
    matrix = np.array(reg["rigid_matrix"]).reshape(4, 4)
    expected = moving @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(reg["aligned_xyz"], expected, atol=1e-9)


def test_enumerations_and_modes_reach_the_library(run):
    options = run["result"]["options"]
    params = options["params"]
    assert (params["Method"], params["Linear"], params["LinearUsed"]) == ("paper", "affine",
                                                                         "affine")
    assert float(params["Smoothing"]) == 0.5
    assert params["SmoothingUsed"] == 0.5
    assert params["Center"] == [150.0, 140.0]
    assert params["CenterSource"] == "given"
    assert options["glyph_points"] > 31  # a grid inside the contour, not the landmarks
    assert options["auto"]["Smoothing"] == "auto"


def test_properties_documented_with_domains(run):
    described = run["result"]["describe"]
    for proxy, info in described.items():
        assert (info["group"], info["category"]) == ("filters", "Sections"), proxy
        for name, prop in info["properties"].items():
            assert prop["doc"].strip(), f"{proxy}.{name} has no documentation"
    registration = described["SectionRegistration"]["properties"]
    from sectiontps.filters import registration as library

    expected_entries = {
        "Method": list(library.METHODS),
        "Linear": ["from method", *library.LINEAR],
        "Anchor": ["from method", *library.ANCHORS],
        "DropSuspects": ["from method", "off", "on"],
        "Rigid": ["from method", *library.RIGID_SOURCES],
        "SmoothingMode": ["from method", "value", "auto"],
        "CenterMode": ["automatic", "given"],
        "GlyphSampling": list(library.SAMPLINGS),
    }
    for name, entries in expected_entries.items():
        assert registration[name]["entries"] == entries, name
    for name in ("FixedLandmarks", "MovingLandmarks"):
        assert "vtkSMArrayListDomain" in registration[name]["domains"]
    for name in ("FixedSection", "MovingSection"):
        assert "vtkSMDataTypeDomain" in registration[name]["domains"]
        assert registration[name]["class"] == "vtkSMInputProperty"
    assert "vtkSMDoubleRangeDomain" in registration["Smoothing"]["domains"]
    assert described["SectionRegistration"]["ports"] == ["Aligned Section", "Deformation",
                                                          "Parameters"]
    stack = described["StackRegistration"]["properties"]
    from sectiontps import stack as stack_core

    assert stack["Drift"]["entries"] == list(stack_core.DRIFT_MODES)
    assert stack["Method"]["entries"] == list(stack_core.STACK_METHODS)
    assert stack["Rigid"]["entries"] == ["from method", *library.RIGID_SOURCES]
    assert "vtkSMDoubleRangeDomain" in stack["MaxRotation"]["domains"]
    assert described["StackRegistration"]["ports"] == ["Aligned Stack", "Sections", "Deformation"]
    loft = described["LoftSections"]
    assert loft["properties"]["Method"]["entries"] == ["implicit", "ruled"]
    assert "vtkSMArrayListDomain" in loft["properties"]["StructureArray"]["domains"]
    assert loft["ports"] == ["Surface", "Measurements"]
    assert run["result"]["loft_array"] == ["CELLS", "StructureName"]


def _stack_rotations(*paths) -> list[float]:
    """StackRegistration in this Python on the stack file (and the references file): rotations."""
    from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

    from sectiontps.filters.stack import StackRegistration

    algorithm = StackRegistration()
    readers = []
    for port, path in enumerate(paths):
        readers.append(vtkXMLMultiBlockDataReader())
        readers[-1].SetFileName(str(path))
        algorithm.SetInputConnection(port, readers[-1].GetOutputPort())
    # Its warnings (sections flagged as failed) are the stack's business, not this test's.
    warnings = []
    algorithm.AddObserver("WarningEvent", lambda obj, event: warnings.append(event))
    algorithm.update_or_raise()
    table = algorithm.GetOutputDataObject(1)
    rotation = table.GetColumnByName("RotationDeg")
    return [rotation.GetValue(i) for i in range(table.GetNumberOfRows())]


@pytest.fixture(scope="module")
def stack_answer():
    """StackRegistration on the demo stack in this Python: rotation per section."""
    return _stack_rotations(ROOT / "data" / "demo_stack.vtm")


def test_stack_registration_matches_this_python(run, stack_answer):
    stack = run["result"]["stack"]
    assert stack["blocks"] == 49
    np.testing.assert_allclose(stack["rotation"], stack_answer, atol=1e-6)
    assert {"StructureName", "StructureId", "ContourId"} <= set(stack["first_block_cell_arrays"])
    assert stack["first_block_matrix"]
    assert run["result"]["stack_arrays"] == [["CELLS", "StructureName"], ["POINTS", "(none)"]]


def test_stack_registration_onto_block_faces_matches_this_python(run):
    """The optional References input: each section onto its block face, as in this Python."""
    faced = run["result"]["stack_references"]
    here = _stack_rotations(ROOT / "data" / "demo_stack.vtm", faced["path"])
    np.testing.assert_allclose(faced["rotation"], here, atol=1e-6)
    assert faced["neighbour"] == [-1] * 49
    assert not any(faced["failed"])
    described = run["result"]["describe"]["StackRegistration"]["properties"]
    assert described["References"]["class"] == "vtkSMInputProperty"
    assert "vtkSMDataTypeDomain" in described["References"]["domains"]
    assert described["References"]["optional"]  # the GUI applies the filter without it
    assert not described["Stack"]["optional"]


def test_lofted_surface_closed(run):
    loft = run["result"]["loft"]
    assert loft["triangles"] > 1000
    assert (loft["boundary_edges"], loft["non_manifold_edges"]) == (0, 0)
    assert loft["normals"]
    assert set(loft["structures"]) == {"body", "liver", "heart", "stomach", "kidney", "lung"}
    assert all(volume > 0 for volume in loft["structures"].values())


def test_bad_input_reported_in_paraview_output_without_crash(run):
    # the script went on to the end
    assert run["returncode"] == 0
    assert run["result"]["done"]
    bad = run["result"]["bad"]
    cases = _cases(run["stderr"])
    assert "ScaleFactor must be > 0, got 0.0" in cases["scale_factor_zero"]
    assert bad["scale_factor_zero"] == 0  # outputs emptied
    assert "ERROR" not in cases["scale_factor_fixed"]  # a valid value: runs again
    assert bad["scale_factor_fixed"] == 1
    assert "curvy" in bad["linear_not_in_domain"]
    assert bad["moving_without_landmarks_array"] == ["POINTS", "(none)"]
    assert ("the moving section (input port 1) has no point array 'LandmarkId' "
            "(its point arrays: 'ArcLength')") in cases["moving_without_landmarks"]
    assert bad["moving_without_landmarks"] == 0
    assert "RingPoints must be 0 (automatic) or at least 3, got 2" in cases["ring_points_two"]
    assert bad["ring_points_two"] == 0
    assert "Traceback" not in run["stderr"]


def test_screenshot(run):
    if run["screenshot"] is None:
        pytest.skip("no display and no xvfb-run: Debian's ParaView 5.11 renders only through "
                    "X (vtkXOpenGLRenderWindow, no EGL/OSMesa); apt-get install xvfb")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOImage import vtkPNGReader

    reader = vtkPNGReader()
    reader.SetFileName(str(run["screenshot"]))
    reader.Update()
    image = reader.GetOutput()
    width, height, _ = image.GetDimensions()
    assert (width, height) == (1600, 700)
    rgb = vtk_to_numpy(image.GetPointData().GetScalars())[:, :3].astype(int)
    for layer, color in LAYER_COLORS.items():
        close = np.abs(rgb - np.array(color)).max(axis=1) < 40
        assert close.sum() > 200, f"the {layer} layer is not in the picture"
    assert (np.abs(rgb - 255).max(axis=1) > 30).mean() > 0.05  # not a blank page


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """sectiontps pip-installed (no deps) into a folder on ParaView's PYTHONPATH."""
    target = tmp_path_factory.mktemp("pvsite")
    attempts = []
    for isolation in (["--no-build-isolation"], []):
        completed = subprocess.run(
            [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", *isolation,
             "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=300,
            check=False)
        attempts.append(completed.stderr[-2000:])
        if completed.returncode == 0:
            return target
    pytest.fail("pip could not install sectiontps into a target folder:\n" + "\n".join(attempts))


def test_pip_installed_sectiontps_and_the_import_route(installed, tmp_path):
    # No shim on the path: importing the plugin file first installs its own,
    # which is what a pvpython script does; sectiontps comes from the install.
    result_file = tmp_path / "result.json"
    completed = _run([PVBATCH, str(SCRIPT), str(result_file), "--quick", "--import-first"],
                     env=_environment(PYTHONPATH=str(installed),
                                      PYTHONUSERBASE=str(tmp_path / "empty")))
    result = _pvbatch_result(completed, result_file)
    assert result["done"]
    assert Path(result["sectiontps_file"]).is_relative_to(installed)
    assert Path(result["filters_file"]).is_relative_to(installed)
    # On Python >= 3.11 the shim came from the plugin module itself.
    expected = "sectiontps_plugin" if result["python"] >= [3, 11] else "inspect"
    assert result["getargspec_module"] == expected
    assert abs(result["registration"]["params"]["RotationDeg"] - 60.0) < 1.0
