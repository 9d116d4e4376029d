"""Run by ``pvbatch`` from test_paraview_plugin.py: the sectiontps plugin in a real ParaView.

``pvbatch pv_script.py RESULT.json [--screenshot PNG] [--quick]``

Loads the plugin with ``LoadPlugin`` (as the GUI's plugin manager does),
applies its filters to the bundled data, fetches the outputs to the client
and writes what it measured to RESULT.json; the pytest side checks the
numbers. Bad inputs are set on purpose; before each one a line
``=== CASE <name>`` goes to stderr so the test can find ParaView's error
messages for that case. ``--quick``: only load the plugin and run one
registration (used for the pip-installed variant).
"""

import argparse
import importlib.util
import inspect
import json
import sys
import traceback
from pathlib import Path

import paraview.simple as simple
from paraview import servermanager as sm
from paraview.simple import (
    CreateLayout,
    CreateView,
    Glyph,
    LoadPlugin,
    Render,
    SaveScreenshot,
    Show,
    Text,
    Threshold,
    XMLMultiBlockDataReader,
    XMLPolyDataReader,
)

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "plugin" / "paraview" / "sectiontps_plugin.py"
DATA = ROOT / "data"
#: Layer colours of sectiontps.filters.pair_picture (Okabe-Ito), RGB 0-1.
COLORS = {"fixed": (0.0, 0.62, 0.45), "moving": (0.90, 0.62, 0.0),
          "aligned": (0.0, 0.45, 0.70), "deformation": (0.80, 0.0, 0.40)}


def case(name):
    """Mark the start of a bad-input case in stderr (ParaView writes errors there)."""
    sys.stderr.flush()
    print(f"=== CASE {name}", file=sys.stderr, flush=True)


def table_row(table):
    row = {}
    for i in range(table.GetNumberOfColumns()):
        column = table.GetColumn(i)
        if column.IsA("vtkDataArray"):
            values = [column.GetComponent(0, c) for c in range(column.GetNumberOfComponents())]
            row[column.GetName()] = values[0] if len(values) == 1 else values
        else:
            row[column.GetName()] = column.GetValue(0)
    return row


def array_values(data, name, points=True):
    fields = data.GetPointData() if points else data.GetCellData()
    array = fields.GetArray(name)
    if array is None:
        return None
    return [array.GetTuple(i) if array.GetNumberOfComponents() > 1 else array.GetValue(i)
            for i in range(array.GetNumberOfTuples())]


def describe(proxy, ports):
    """Documentation, domains and port names of a proxy, as ParaView parsed them."""
    properties = {}
    for name in proxy.ListProperties():
        prop = proxy.GetProperty(name).SMProperty
        doc = prop.GetDocumentation()
        domains = []
        iterator = prop.NewDomainIterator()
        iterator.Begin()
        while not iterator.IsAtEnd():
            domains.append(iterator.GetDomain().GetClassName())
            iterator.Next()
        entries = []
        enum = prop.GetDomain("enum")
        if enum is not None:
            entries = [enum.GetEntryText(i) for i in range(enum.GetNumberOfEntries())]
        hints = prop.GetHints()
        properties[name] = {"doc": doc.GetDescription() if doc else "", "domains": domains,
                            "entries": entries, "class": prop.GetClassName(),
                            "optional": hints is not None
                            and hints.FindNestedElementByName("Optional") is not None}
    names = [proxy.SMProxy.GetOutputPortName(i) for i in range(ports)]
    hints = proxy.SMProxy.GetHints()
    menu = hints.FindNestedElementByName("ShowInMenu") if hints is not None else None
    return {"properties": properties, "ports": names, "group": proxy.SMProxy.GetXMLGroup(),
            "label": proxy.SMProxy.GetXMLLabel(),
            "category": menu.GetAttribute("category") if menu is not None else None}


def surface_report(surface):
    """Boundary and non-manifold edge counts (both 0 for a closed surface)."""
    from vtkmodules.vtkFiltersCore import vtkFeatureEdges

    edges = vtkFeatureEdges()
    edges.SetInputData(surface)
    edges.FeatureEdgesOff()
    edges.ManifoldEdgesOff()
    edges.BoundaryEdgesOn()
    edges.NonManifoldEdgesOff()
    edges.Update()
    boundary = edges.GetOutput().GetNumberOfCells()
    edges.BoundaryEdgesOff()
    edges.NonManifoldEdgesOn()
    edges.Update()
    return {"triangles": surface.GetNumberOfCells(), "boundary_edges": boundary,
            "non_manifold_edges": edges.GetOutput().GetNumberOfCells(),
            "normals": surface.GetPointData().GetArray("Normals") is not None}


def registration_part(result, filters):
    fixed = XMLPolyDataReader(FileName=str(DATA / "sample_fixed.vtp"))
    moving = XMLPolyDataReader(FileName=str(DATA / "sample_moving.vtp"))
    # As in the GUI, the inputs exist before the filter: its array lists are filled from them.
    fixed.UpdatePipeline()
    moving.UpdatePipeline()
    registration = filters.SectionRegistration(FixedSection=fixed, MovingSection=moving)
    result["registration_arrays"] = [list(registration.FixedLandmarks),
                                     list(registration.MovingLandmarks)]
    registration.UpdatePipeline()
    aligned = sm.Fetch(registration)
    glyphs = sm.Fetch(registration, None, None, 1)
    params = table_row(sm.Fetch(registration, None, None, 2))
    moving_data = sm.Fetch(moving)
    field = aligned.GetFieldData().GetArray("RigidMatrix")
    result["registration"] = {
        "params": params,
        "aligned_points": aligned.GetNumberOfPoints(),
        "aligned_landmarks": array_values(aligned, "LandmarkId"),
        "moving_landmarks": array_values(moving_data, "LandmarkId"),
        "aligned_arrays": [aligned.GetPointData().GetArrayName(i)
                           for i in range(aligned.GetPointData().GetNumberOfArrays())],
        "aligned_xyz": [aligned.GetPoint(i) for i in range(aligned.GetNumberOfPoints())],
        "rigid_matrix": [field.GetValue(i) for i in range(16)] if field else None,
        "glyph_points": glyphs.GetNumberOfPoints(),
        "glyph_arrays": [glyphs.GetPointData().GetArrayName(i)
                         for i in range(glyphs.GetPointData().GetNumberOfArrays())],
    }
    return fixed, moving, registration


def options_part(result, filters, fixed, moving):
    """Enumerations and mode + value pairs reach the library's options."""
    other = filters.SectionRegistration(FixedSection=fixed, MovingSection=moving)
    other.Method = "paper"
    other.Linear = "affine"
    other.SmoothingMode = "value"
    other.Smoothing = 0.5
    other.CenterMode = "given"
    other.Center = [150.0, 140.0]
    other.GlyphSampling = "grid"
    other.GridSpacing = 20.0
    other.UpdatePipeline()
    result["options"] = {"params": table_row(sm.Fetch(other, None, None, 2)),
                         "glyph_points": sm.Fetch(other, None, None, 1).GetNumberOfPoints()}
    other.SmoothingMode = "auto"
    other.UpdatePipeline()
    result["options"]["auto"] = table_row(sm.Fetch(other, None, None, 2))


def bad_inputs_part(result, filters, fixed):
    bad = {}
    case("scale_factor_zero")
    registration = filters.SectionRegistration(
        FixedSection=fixed, MovingSection=XMLPolyDataReader(
            FileName=str(DATA / "sample_moving.vtp")))
    registration.ScaleFactor = 0.0
    registration.UpdatePipeline()
    bad["scale_factor_zero"] = sm.Fetch(registration, None, None, 2).GetNumberOfRows()
    case("scale_factor_fixed")
    registration.ScaleFactor = 2.0
    registration.UpdatePipeline()
    bad["scale_factor_fixed"] = sm.Fetch(registration, None, None, 2).GetNumberOfRows()

    # An entry that is not in the enumeration: ParaView's domain refuses it in Python.
    try:
        registration.Linear = "curvy"
    except ValueError as exc:
        bad["linear_not_in_domain"] = str(exc)

    case("moving_without_landmarks")
    # The reader leaves LandmarkId out: a moving section without the landmark array.
    bare = XMLPolyDataReader(FileName=str(DATA / "sample_moving.vtp"),
                             PointArrayStatus=["ArcLength"])
    bare.UpdatePipeline()
    registration = filters.SectionRegistration(FixedSection=fixed, MovingSection=bare)
    bad["moving_without_landmarks_array"] = list(registration.MovingLandmarks)
    registration.UpdatePipeline()
    bad["moving_without_landmarks"] = sm.Fetch(registration).GetNumberOfPoints()

    case("ring_points_two")
    stack = XMLMultiBlockDataReader(FileName=str(DATA / "demo_stack.vtm"))
    loft = filters.LoftSections(AlignedStack=stack, Method="ruled")
    loft.RingPoints = 2
    loft.UpdatePipeline()
    bad["ring_points_two"] = sm.Fetch(loft).GetNumberOfCells()
    case("end")
    result["bad"] = bad


def column(table, name):
    array = table.GetColumnByName(name)
    return [array.GetValue(i) for i in range(table.GetNumberOfRows())]


def block_faces(stack_path, path):
    """The demo's sections as their block faces showed them (``TruePoints``), written to `path`."""
    from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader, vtkXMLMultiBlockDataWriter

    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(stack_path))
    reader.Update()
    faces = reader.GetOutput()
    for i in range(faces.GetNumberOfBlocks()):
        block = faces.GetBlock(i)
        block.GetPoints().SetData(block.GetPointData().GetArray("TruePoints"))
    writer = vtkXMLMultiBlockDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(faces)
    writer.Write()


def stack_part(result, filters):
    """The demo stack: StackRegistration, then LoftSections on the aligned stack."""
    stack = XMLMultiBlockDataReader(FileName=str(DATA / "demo_stack.vtm"))
    stack.UpdatePipeline()
    registration = filters.StackRegistration(Stack=stack)
    result["stack_arrays"] = [list(registration.StructureArray),
                              list(registration.Landmarks)]
    registration.UpdatePipeline()
    aligned = sm.Fetch(registration)
    table = sm.Fetch(registration, None, None, 1)
    first = aligned.GetBlock(0)
    result["stack"] = {
        "blocks": aligned.GetNumberOfBlocks(),
        "rotation": column(table, "RotationDeg"),
        "failed": column(table, "Failed"),
        "first_block_cell_arrays": [first.GetCellData().GetArrayName(i)
                                    for i in range(first.GetCellData().GetNumberOfArrays())],
        "first_block_matrix": first.GetFieldData().GetArray("AlignedRigidMatrix") is not None,
    }
    faces_path = Path(result["result_folder"]) / "block_faces.vtm"
    block_faces(DATA / "demo_stack.vtm", faces_path)
    onto = filters.StackRegistration(Stack=stack,
                                     References=XMLMultiBlockDataReader(FileName=str(faces_path)))
    onto.UpdatePipeline()
    faced = sm.Fetch(onto, None, None, 1)
    result["stack_references"] = {"path": str(faces_path), "rotation": column(faced, "RotationDeg"),
                                  "neighbour": column(faced, "Neighbour"),
                                  "failed": column(faced, "Failed")}
    loft = filters.LoftSections(AlignedStack=registration, Resolution=96)
    result["loft_array"] = list(loft.StructureArray)
    loft.UpdatePipeline()
    surface = sm.Fetch(loft)
    measurements = sm.Fetch(loft, None, None, 1)
    result["loft"] = {
        **surface_report(surface),
        "structures": dict(zip(column(measurements, "StructureName"),
                               column(measurements, "Volume"), strict=True)),
    }
    return registration, loft


def _caption(view, text, *, color=(0.1, 0.1, 0.1), position=None, size=13, bold=False):
    label = Text(Text=text)
    display = Show(label, view)
    display.Color = list(color)
    display.FontSize = size
    display.Bold = int(bold)
    display.Justification = "Left"
    if position is None:
        display.WindowLocation = "Upper Left Corner"
    else:
        display.WindowLocation = "Any Location"
        display.Position = list(position)
    return display


def _white(view):
    view.OrientationAxesVisibility = 0
    if hasattr(view, "UseColorPaletteForBackground"):
        view.UseColorPaletteForBackground = 0
    view.Background = [1.0, 1.0, 1.0]


def _solid(display, color, width=None, opacity=None):
    display.ColorArrayName = [None, ""]
    display.AmbientColor = display.DiffuseColor = list(color)
    if width is not None:
        display.LineWidth = width
    if opacity is not None:
        display.Opacity = opacity


#: Opacity of the enclosing ``body`` (as in surface.png: it hides no organ).
BODY_OPACITY = 0.18
ARROW_SCALE = 3.0


def picture(path, fixed, moving, registration, stack, loft):
    """Left: the registered sample pair; right: the lofted demo stack. One PNG."""
    layout = CreateLayout("sectiontps")
    left, right = CreateView("RenderView"), CreateView("RenderView")
    layout.AssignView(0, left)
    layout.SplitHorizontal(0, 0.45)
    layout.AssignView(2, right)
    for view in (left, right):
        _white(view)

    _solid(Show(moving, left), COLORS["moving"], width=2.0)
    _solid(Show(fixed, left), COLORS["fixed"], width=3.0)
    _solid(Show(registration, left), COLORS["aligned"], width=3.0)
    arrows = Glyph(Input=sm.OutputPort(registration, 1), GlyphType="2D Glyph")
    arrows.OrientationArray = ["POINTS", "Deformation"]
    arrows.ScaleArray = ["POINTS", "DeformationMagnitude"]
    arrows.ScaleFactor = ARROW_SCALE
    arrows.GlyphMode = "All Points"
    _solid(Show(arrows, left), COLORS["deformation"], width=2.5)
    Render(left)  # the representations get their data (and bounds) here
    left.CameraPosition = [0, 0, 1]
    left.CameraFocalPoint = [0, 0, 0]
    left.CameraViewUp = [0, 1, 0]
    left.CameraParallelProjection = 1
    left.ResetCamera()
    left.CameraParallelScale = left.CameraParallelScale * 1.25
    row = table_row(sm.Fetch(registration, None, None, 2))
    _caption(left, "Section Registration: the bundled sample pair", size=15, bold=True)
    for k, (name, key) in enumerate((("fixed section", "fixed"), ("moving section", "moving"),
                                     ("moving, rigidly aligned", "aligned"),
                                     (f"deformation beyond the rigid part (x{ARROW_SCALE:g})",
                                      "deformation"))):
        _caption(left, name, color=COLORS[key], position=[0.02, 0.16 - 0.04 * k], size=12)
    _caption(left, f"rotation {row['RotationDeg']:.2f} deg,  scale {row['Scale']:.4f}\n"
                   f"translation ({row['Translation'][0]:.1f}, {row['Translation'][1]:.1f}),  "
                   f"bending energy {row['BendingEnergy']:.3g}",
             position=[0.02, 0.84], size=12)

    measurements = sm.Fetch(loft, None, None, 1)
    names = column(measurements, "StructureName")
    volumes = column(measurements, "Volume")
    # Each structure in its structure_colours colour, as in surface.png and every export. The
    # plugin registered sectiontps.filters (pip-installed or from this checkout) on loading;
    # filters/export.py is numpy and the standard library only.
    from sectiontps.filters.export import structure_colours

    colours = structure_colours(names)
    organ = 0
    for sid, name in enumerate(names):
        part = Threshold(Input=loft, Scalars=["CELLS", "StructureId"])
        if hasattr(part, "LowerThreshold"):
            part.LowerThreshold = part.UpperThreshold = sid
        else:  # ParaView < 5.10
            part.ThresholdRange = [sid, sid]
        display = Show(part, right)
        color = colours[name]
        if name == "body" and len(names) > 1:
            _solid(display, color, opacity=BODY_OPACITY)
            continue
        _solid(display, color)
        display.Specular = 0.3
        _caption(right, f"{name}: volume {volumes[sid]:,.0f}", color=color,
                 position=[0.03, 0.05 + 0.04 * organ], size=12)
        organ += 1
    Render(right)
    right.CameraPosition = [1, -1.6, 0.9]
    right.CameraFocalPoint = [0, 0, 0]
    right.CameraViewUp = [0, 0, 1]
    right.ResetCamera()
    right.GetActiveCamera().Dolly(1.5)
    _caption(right, "Stack Registration + Loft Sections: demo stack, 49 sections", size=15,
             bold=True)
    _caption(right, "body translucent; implicit lofting, closed surfaces", position=[0.03, 0.90],
             size=12)
    SaveScreenshot(str(path), layout, ImageResolution=[1600, 700])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("result")
    parser.add_argument("--screenshot")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--import-first", action="store_true",
                        help="import the plugin file as a module before LoadPlugin (the "
                             "scripted route: its own shim then serves ParaView 5.11)")
    args = parser.parse_args()
    result = {"done": False, "python": list(sys.version_info[:2]),
              "result_folder": str(Path(args.result).parent)}
    try:
        if args.import_first:
            spec = importlib.util.spec_from_file_location("sectiontps_plugin", PLUGIN)
            spec.loader.exec_module(importlib.util.module_from_spec(spec))
        getargspec = getattr(inspect, "getargspec", None)
        result["getargspec_module"] = getattr(getargspec, "__module__", None)
        # Without ns, LoadPlugin adds the filters' constructors to paraview.simple.
        LoadPlugin(str(PLUGIN))
        filters = simple
        import sectiontps

        # Resolved: the checkout's sectiontps/filters and sectiontps/data link to filters/ and data/.
        result["sectiontps_file"] = str(Path(sectiontps.__file__).resolve())
        result["filters_file"] = str(Path(sys.modules["sectiontps.filters"].__file__).resolve())
        fixed, moving, registration = registration_part(result, filters)
        if not args.quick:
            result["describe"] = {
                "SectionRegistration": describe(registration, 3),
            }
            options_part(result, filters, fixed, moving)
            stack, loft = stack_part(result, filters)
            result["describe"]["StackRegistration"] = describe(stack, 3)
            result["describe"]["LoftSections"] = describe(loft, 2)
            bad_inputs_part(result, filters, fixed)
            if args.screenshot:
                picture(args.screenshot, fixed, moving, registration, stack, loft)
        result["done"] = True
    except Exception:
        result["exception"] = traceback.format_exc()
    Path(args.result).write_text(json.dumps(result, indent=1), encoding="utf-8")


main()
