"""Run inside the real ParaView GUI by test_paraview_gui.py: the sectiontps plugin in ``paraview``.

``paraview --dr --script=pv_gui_script.py --test-script=EXIT.xml --exit``

ParaView 5.11 gives a ``--script`` neither arguments nor ``__file__``, so the
paths come from the environment: ``SECTIONTPS_ROOT`` (the checkout),
``SECTIONTPS_GUI_RESULT`` (the JSON written at the end) and
``SECTIONTPS_GUI_SCREENSHOT`` (the PNG). The script runs in the GUI's own
Python, on the main thread, before the test playback that closes the
application; ``paraview.simple`` here drives the GUI's server manager: the
proxies it makes appear in the Pipeline Browser and are shown in the GUI's
render views.

It loads the plugin with ``LoadPlugin`` (the GUI's vtkSMPluginManager, the one
Tools > Manage Plugins uses), applies Section Registration to the sample
pair and Stack Registration + Loft Sections to the demo stack, shows them in
the GUI's layout (its first render view and a second one split off it), saves
a screenshot of that layout and writes what it measured.
"""

import json
import os
import sys
import traceback
from pathlib import Path

import paraview.simple as simple
from paraview import servermanager as sm

# The GUI runs the script from a string: no __file__, so the checkout comes from the environment.
ROOT = Path(os.environ.get("SECTIONTPS_ROOT") or Path(globals().get("__file__", ".")).resolve().parents[2])
PLUGIN = ROOT / "plugin" / "paraview" / "sectiontps_plugin.py"
DATA = ROOT / "data"
#: Layer colours (Okabe-Ito) of the registration view, RGB 0-1; the test looks for them.
COLORS = {"fixed": (0.0, 0.62, 0.45), "moving": (0.90, 0.62, 0.0),
          "aligned": (0.0, 0.45, 0.70)}
#: The screenshot's size in pixels.
SIZE = (1600, 700)


class Messages:
    """VTK errors and warnings sent to the GUI's output window while the script runs."""

    def __init__(self):
        from vtkmodules.vtkCommonCore import vtkCommand, vtkOutputWindow

        self.errors, self.warnings = [], []
        self.window = vtkOutputWindow.GetInstance()
        self.tags = [self.window.AddObserver(vtkCommand.ErrorEvent, self._error),
                     self.window.AddObserver(vtkCommand.WarningEvent, self._warning)]

    def _error(self, obj, event, text=None):
        self.errors.append(str(text or event))

    def _warning(self, obj, event, text=None):
        self.warnings.append(str(text or event))

    _error.CallDataType = _warning.CallDataType = 13  # VTK_STRING: the message reaches the callback

    def close(self):
        for tag in self.tags:
            self.window.RemoveObserver(tag)


def column(table, name):
    array = table.GetColumnByName(name)
    return [array.GetValue(i) for i in range(table.GetNumberOfRows())]


def closed(surface):
    """Boundary and non-manifold edge counts of a surface (both 0 when closed)."""
    from vtkmodules.vtkFiltersCore import vtkFeatureEdges

    counts = []
    for boundary in (True, False):
        edges = vtkFeatureEdges()
        edges.SetInputData(surface)
        edges.SetFeatureEdges(False)
        edges.SetManifoldEdges(False)
        edges.SetBoundaryEdges(boundary)
        edges.SetNonManifoldEdges(not boundary)
        edges.Update()
        counts.append(edges.GetOutput().GetNumberOfCells())
    return counts


def solid(display, color, width=None, opacity=None):
    display.ColorArrayName = [None, ""]
    display.AmbientColor = display.DiffuseColor = list(color)
    if width is not None:
        display.LineWidth = width
    if opacity is not None:
        display.Opacity = opacity


def white(view):
    view.OrientationAxesVisibility = 0
    if hasattr(view, "UseColorPaletteForBackground"):
        view.UseColorPaletteForBackground = 0
    view.Background = [1.0, 1.0, 1.0]


def gui(result):
    """What shows that this is the GUI client, not pvbatch."""
    from paraview.modules.vtkRemotingCore import vtkProcessModule

    names = {getattr(vtkProcessModule, n): n for n in dir(vtkProcessModule) if n.startswith("PROCESS_")}
    view = simple.GetActiveView()
    result["gui"] = {
        "process_type": names.get(vtkProcessModule.GetProcessType()),
        "executable": sys.executable,
        "active_view": view.GetXMLName() if view is not None else None,
        "view_size": list(view.ViewSize) if view is not None else None,
        "layouts": len(simple.GetLayouts()),
    }
    return view


def plugin_loaded(result):
    """LoadPlugin through the GUI's plugin manager; what that manager then lists."""
    simple.LoadPlugin(str(PLUGIN))
    manager = sm.vtkSMProxyManager.GetProxyManager().GetPluginManager()
    info = manager.GetLocalInformation()
    plugins = [{"name": info.GetPluginName(i), "loaded": bool(info.GetPluginLoaded(i)),
                "file": info.GetPluginFileName(i)} for i in range(info.GetNumberOfPlugins())]
    result["plugins"] = [p for p in plugins if "sectiontps" in (p["file"] or "") + (p["name"] or "")]
    definitions = sm.ProxyManager().SMProxyManager.GetProxyDefinitionManager()
    result["definitions"] = {name: bool(definitions.HasDefinition("filters", name))
                             for name in ("SectionRegistration", "StackRegistration", "LoftSections")}


def apply_filters(result, left, right):
    fixed = simple.XMLPolyDataReader(registrationName="sample_fixed.vtp",
                                     FileName=str(DATA / "sample_fixed.vtp"))
    moving = simple.XMLPolyDataReader(registrationName="sample_moving.vtp",
                                      FileName=str(DATA / "sample_moving.vtp"))
    fixed.UpdatePipeline()  # as Apply does: the array lists are filled from the inputs
    moving.UpdatePipeline()
    registration = simple.SectionRegistration(registrationName="SectionRegistration",
                                              FixedSection=fixed, MovingSection=moving)
    registration.UpdatePipeline()
    params = sm.Fetch(registration, None, None, 2)
    result["registration"] = {
        "rotation_deg": column(params, "RotationDeg")[0],
        "landmarks": column(params, "NumberOfLandmarks")[0],
        "aligned_points": sm.Fetch(registration).GetNumberOfPoints(),
    }

    stack = simple.XMLMultiBlockDataReader(registrationName="demo_stack.vtm",
                                           FileName=str(DATA / "demo_stack.vtm"))
    stack.UpdatePipeline()
    aligned = simple.StackRegistration(registrationName="StackRegistration", Stack=stack)
    aligned.UpdatePipeline()
    table = sm.Fetch(aligned, None, None, 1)
    result["stack"] = {"blocks": sm.Fetch(aligned).GetNumberOfBlocks(), "rows": table.GetNumberOfRows()}
    loft = simple.LoftSections(registrationName="LoftSections", AlignedStack=aligned, Resolution=96)
    loft.UpdatePipeline()
    surface = sm.Fetch(loft)
    boundary, non_manifold = closed(surface)
    measurements = sm.Fetch(loft, None, None, 1)
    names = column(measurements, "StructureName")
    result["loft"] = {"cells": surface.GetNumberOfCells(), "points": surface.GetNumberOfPoints(),
                      "boundary_edges": boundary, "non_manifold_edges": non_manifold,
                      "structures": dict(zip(names, column(measurements, "Volume"), strict=True))}
    result["sources_in_pipeline"] = sorted(name for name, _ in simple.GetSources())

    # Left: the registered pair in the GUI's own render view.
    solid(simple.Show(moving, left), COLORS["moving"], width=3.0)
    solid(simple.Show(fixed, left), COLORS["fixed"], width=4.0)
    solid(simple.Show(registration, left), COLORS["aligned"], width=4.0)
    simple.Render(left)
    left.CameraPosition, left.CameraFocalPoint, left.CameraViewUp = [0, 0, 1], [0, 0, 0], [0, 1, 0]
    left.CameraParallelProjection = 1
    left.ResetCamera()
    left.CameraParallelScale = left.CameraParallelScale * 1.2

    # Right: the lofted stack, each structure in its structure_colours colour.
    from sectiontps.filters.export import structure_colours

    colours = structure_colours(names)
    result["colours"] = {name: [round(255 * c) for c in colour] for name, colour in colours.items()}
    for sid, name in enumerate(names):
        part = simple.Threshold(registrationName=f"Loft {name}", Input=loft,
                                Scalars=["CELLS", "StructureId"])
        part.LowerThreshold = part.UpperThreshold = sid
        display = simple.Show(part, right)
        solid(display, colours[name], opacity=0.18 if name == "body" and len(names) > 1 else None)
        display.Ambient, display.Diffuse = 0.35, 0.65  # the organs keep their colour in the light
    simple.Render(right)
    right.CameraPosition, right.CameraFocalPoint, right.CameraViewUp = [1, -1.6, 0.9], [0, 0, 0], [0, 0, 1]
    right.ResetCamera()
    right.GetActiveCamera().Dolly(1.4)
    result["visible"] = {"left": len(left.Representations), "right": len(right.Representations)}


def main():
    result = {"done": False, "python": list(sys.version_info[:2])}
    path = os.environ.get("SECTIONTPS_GUI_RESULT")
    messages = Messages()
    try:
        left = gui(result)
        plugin_loaded(result)
        layout = simple.GetLayout(left)
        right = simple.CreateView("RenderView")
        layout.SplitHorizontal(0, 0.45)
        layout.AssignView(2, right)
        for view in (left, right):
            white(view)
        apply_filters(result, left, right)
        screenshot = os.environ.get("SECTIONTPS_GUI_SCREENSHOT")
        if screenshot:
            simple.SaveScreenshot(screenshot, layout, ImageResolution=list(SIZE))
            result["screenshot"] = {"path": screenshot, "size": list(SIZE)}
        result["done"] = True
    except Exception:
        result["exception"] = traceback.format_exc()
    finally:
        messages.close()
    result["errors"], result["warnings"] = messages.errors, messages.warnings
    if path:
        Path(path).write_text(json.dumps(result, indent=1), encoding="utf-8")
    else:
        print(json.dumps(result, indent=1))


main()
