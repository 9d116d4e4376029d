"""The ParaView plugin in ParaView's GUI: the real ``paraview`` binary, opened under Xvfb.

``paraview --dr --script=pv_gui_script.py --test-script=exit.xml --exit`` under
``xvfb-run -a -s "-screen 0 1920x1080x24"``. ``--script`` runs pv_gui_script.py in the GUI's Python
once the main window is up (``paraview.simple`` there drives the GUI's server manager: the
proxies land in its Pipeline Browser and its render views); the empty QtTesting playback that
follows (``--test-script`` with ``--exit``) then closes the application by itself, with exit code
0. ParaView 5.11 (Debian) plays XML test scripts only: a ``.py`` test script is accepted and
silently not run (this build has no QtTesting Python). ``--dr`` keeps the user's settings out.

The script loads the plugin with ``LoadPlugin`` (after the getargspec shim is installed, as
plugin/paraview/README.md says, into a temporary PYTHONUSERBASE), applies Section Registration
to the sample pair and Stack Registration + Loft Sections to the demo stack, shows them in the
GUI's layout, saves its screenshot and writes what it measured to a JSON file, which this test
checks with the screenshot. The whole run has a timeout; on it, the process group (xvfb-run,
Xvfb, paraview) is killed.

Measured on the shared 2-core machine: about 75 s, nearly all of it Loft Sections.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "plugin" / "paraview" / "sectiontps_plugin.py"
SCRIPT = Path(__file__).with_name("pv_gui_script.py")
PARAVIEW = shutil.which("paraview")
PVPYTHON = shutil.which("pvpython") or shutil.which("pvbatch")
XVFB_RUN = shutil.which("xvfb-run")
XVFB = shutil.which("Xvfb")
TIMEOUT = 420
#: pv_gui_script.SIZE
SIZE = (1600, 700)
#: Layer colours of the registration view (pv_gui_script.COLORS), RGB 0-255.
LAYER_COLORS = {"fixed": (0, 158, 115), "moving": (230, 159, 0), "aligned": (0, 114, 178)}
#: An empty QtTesting playback: once it has played, ``--exit`` closes the GUI.
EXIT_XML = '<?xml version="1.0" ?>\n<pqevents>\n</pqevents>\n'

pytestmark = [
    pytest.mark.paraview,
    pytest.mark.slow,
    pytest.mark.skipif(PARAVIEW is None, reason="the paraview GUI binary is not installed (Debian: "
                                                "apt-get install paraview)"),
    pytest.mark.skipif(XVFB_RUN is None or XVFB is None,
                       reason="xvfb-run / Xvfb not found: the GUI test runs ParaView on a virtual "
                              "X display (Debian: apt-get install xvfb)"),
    pytest.mark.skipif(PVPYTHON is None, reason="pvpython not found: it installs the plugin's "
                                                "getargspec shim (Debian: python3-paraview)"),
]


def _environment(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "DISPLAY",
                                                            "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    env.update(extra)
    return env


def _run_group(command, *, env, cwd, timeout):
    """Run `command` in its own process group; on timeout kill the whole group and fail."""
    process = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        stdout, stderr = process.communicate()
        pytest.fail(f"paraview did not exit within {timeout} s (process group killed)\n"
                    f"stdout:\n{stdout[-3000:]}\nstderr:\n{stderr[-3000:]}")
    finally:
        if process.poll() is None:  # an interrupt (Ctrl-C) while waiting: leave nothing behind
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode, stdout, stderr


@pytest.fixture(scope="module")
def gui(tmp_path_factory):
    """One run of the GUI on pv_gui_script.py: its JSON, the screenshot, exit code and output."""
    out = tmp_path_factory.mktemp("pvgui")
    base = out / "userbase"
    shim = subprocess.run([PVPYTHON, str(PLUGIN), "--install-shim"], env=_environment(
        PYTHONUSERBASE=str(base)), capture_output=True, text=True, timeout=120, check=False)
    assert shim.returncode == 0, shim.stderr
    exit_xml = out / "exit.xml"
    exit_xml.write_text(EXIT_XML, encoding="utf-8")
    result_file, screenshot = out / "result.json", out / "paraview_gui.png"
    env = _environment(PYTHONUSERBASE=str(base), SECTIONTPS_ROOT=str(ROOT),
                       SECTIONTPS_GUI_RESULT=str(result_file), SECTIONTPS_GUI_SCREENSHOT=str(screenshot),
                       XDG_RUNTIME_DIR=str(out), HOME=str(out))  # a fresh ~/.config/ParaView
    command = [XVFB_RUN, "-a", "-s", "-screen 0 1920x1080x24", PARAVIEW, "--dr",
               f"--script={SCRIPT}", f"--test-script={exit_xml}", "--exit"]
    for _ in range(2):  # xvfb-run -a can hand two concurrent runs the same display: once more
        code, stdout, stderr = _run_group(command, env=env, cwd=out, timeout=TIMEOUT)
        if "could not connect to display" not in stderr and "bad X server connection" not in stderr:
            break
    assert result_file.exists(), (f"the GUI wrote no result (exit {code})\nstdout:\n{stdout[-3000:]}\n"
                                  f"stderr:\n{stderr[-4000:]}")
    result = json.loads(result_file.read_text(encoding="utf-8"))
    return {"result": result, "returncode": code, "stdout": stdout, "stderr": stderr,
            "screenshot": screenshot}


def test_the_gui_ran_the_script_and_exited_by_itself(gui):
    result = gui["result"]
    assert "exception" not in result, result["exception"] + "\nstderr:\n" + gui["stderr"][-3000:]
    assert result["done"]
    assert gui["returncode"] == 0, gui["stderr"][-3000:]
    assert "Traceback" not in gui["stderr"]
    assert "Success =  true" in gui["stderr"] or "Success = true" in gui["stderr"]
    # The GUI client (pvbatch would say PROCESS_BATCH), with the render view its window opened.
    assert result["gui"]["process_type"] == "PROCESS_CLIENT"
    assert result["gui"]["active_view"] == "RenderView"
    assert min(result["gui"]["view_size"]) > 100


def test_the_plugin_is_loaded_in_the_guis_plugin_manager(gui):
    result = gui["result"]
    assert [(p["name"], p["loaded"], Path(p["file"])) for p in result["plugins"]] == [
        ("SectionTPS", True, PLUGIN)]
    assert result["definitions"] == {"SectionRegistration": True, "StackRegistration": True,
                                     "LoftSections": True}
    assert result["sources_in_pipeline"] == ["LoftSections", "SectionRegistration",
                                             "StackRegistration", "demo_stack.vtm",
                                             "sample_fixed.vtp", "sample_moving.vtp"]


def test_the_three_filters_gave_the_known_answers(gui):
    result = gui["result"]
    registration = result["registration"]
    assert abs(registration["rotation_deg"] - 60.0) < 1.0
    assert registration["landmarks"] == 31
    assert registration["aligned_points"] == 248
    assert result["stack"] == {"blocks": 49, "rows": 49}
    loft = result["loft"]
    assert loft["cells"] > 1000
    assert (loft["boundary_edges"], loft["non_manifold_edges"]) == (0, 0)
    assert set(loft["structures"]) == {"body", "liver", "heart", "stomach", "kidney", "lung"}
    assert all(volume > 0 for volume in loft["structures"].values())
    assert result["visible"] == {"left": 3, "right": 6}


def test_no_error_message(gui):
    result = gui["result"]
    assert result["errors"] == []
    # Only the demo's known stack warnings (sections whose turn the outlines do not fix).
    assert all("StackRegistration" in w for w in result["warnings"]), result["warnings"]


def _png(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOImage import vtkPNGReader

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    reader = vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    width, height, _ = image.GetDimensions()
    rgb = vtk_to_numpy(image.GetPointData().GetScalars())[:, :3].astype(float)
    # VTK's rows run bottom-up; only left and right matter here
    return (width, height), rgb.reshape(height, width, 3)


def test_screenshot_of_the_gui_layout(gui):
    from sectiontps.filters.export import structure_colours

    result = gui["result"]
    assert result["screenshot"] == {"path": str(gui["screenshot"]), "size": list(SIZE)}
    size, image = _png(gui["screenshot"])
    assert size == SIZE
    assert (np.abs(image - 255).max(axis=2) > 30).mean() > 0.05  # not a blank page
    # Left view: each layer of the registered pair in its colour.
    left = image[:, : SIZE[0] * 2 // 5].reshape(-1, 3)
    for layer, colour in LAYER_COLORS.items():
        close = np.abs(left - np.array(colour)).max(axis=1) < 40
        assert close.sum() > 200, f"the {layer} layer is not in the picture"
    # Right view: every organ in its structure_colours colour, the same as in surface.png
    # (shaded: a darker or lighter shade of it).
    names = list(result["loft"]["structures"])
    expected = {name: [round(255 * c) for c in colour]
                for name, colour in structure_colours(names).items()}
    assert result["colours"] == expected
    right = image[:, SIZE[0] // 2:].reshape(-1, 3)
    for name, colour in expected.items():
        if name == "body":  # translucent over the organs
            continue
        colour = np.array(colour, float)
        shade = right @ colour / (colour @ colour)
        close = (np.abs(right - shade[:, None] * colour).max(axis=1) < 20) & (shade > 0.45) & (shade < 1.15)
        assert close.sum() > 50, f"{name} is not in the picture in its colour {colour}"
