"""Run by ``pvbatch`` from test_paraview_resample.py: Resample Sections in a real ParaView.

``pvbatch pv_resample_script.py RESULT.json CONTOURS.vtm IMAGES.vtm XMIN XMAX YMIN YMAX ZMIN ZMAX``

Loads the plugin with ``LoadPlugin``, registers the contour stack (Stack
Registration), resamples the label images with its Aligned Stack (Transform
rigid and deformation) and with its Sections table (rigid), writes each
volume as ``<case>.vti`` beside RESULT.json, and what it measured (extent,
spacing, origin, the array, the proxy's properties) to RESULT.json. A bad
input (Transform deformation from the table) follows a line ``=== CASE
<name>`` on stderr. Importing this file does nothing (the suite collects
doctests everywhere): pvbatch runs it as ``__main__``.
"""

import json
import sys
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "plugin" / "paraview" / "sectiontps_plugin.py"


def case(name):
    sys.stderr.flush()
    print(f"=== CASE {name}", file=sys.stderr, flush=True)


def describe(proxy):
    """Property names, enumeration entries, element counts and documentation, as ParaView parsed them."""
    properties = {}
    for name in proxy.ListProperties():
        prop = proxy.GetProperty(name).SMProperty
        enum = prop.GetDomain("enum")
        entries = [enum.GetEntryText(i) for i in range(enum.GetNumberOfEntries())] if enum else []
        doc = prop.GetDocumentation()
        count = prop.GetNumberOfElements() if hasattr(prop, "GetNumberOfElements") else None
        properties[name] = {"entries": entries, "elements": count,
                            "doc": doc.GetDescription() if doc else ""}
    return {"properties": properties, "label": proxy.SMProxy.GetXMLLabel()}


def volume_report(volume, path):
    from vtkmodules.vtkIOXML import vtkXMLImageDataWriter

    scalars = volume.GetPointData().GetScalars()
    report = {"dimensions": list(volume.GetDimensions()), "spacing": list(volume.GetSpacing()),
              "origin": list(volume.GetOrigin()), "points": volume.GetNumberOfPoints(),
              "array": scalars.GetName() if scalars else None,
              "type": scalars.GetDataTypeAsString() if scalars else None,
              "range": list(scalars.GetRange()) if scalars else None}
    writer = vtkXMLImageDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(volume)
    writer.Write()
    report["file"] = str(path)
    return report


def main():
    import paraview.simple as simple
    from paraview import servermanager as sm
    from paraview.simple import LoadPlugin, OutputPort, XMLMultiBlockDataReader

    result_path, contours_path, images_path = sys.argv[1:4]
    box = [float(v) for v in sys.argv[4:10]]
    folder = Path(result_path).parent
    result = {"done": False}
    try:
        LoadPlugin(str(PLUGIN))
        contours = XMLMultiBlockDataReader(FileName=contours_path)
        images = XMLMultiBlockDataReader(FileName=images_path)
        contours.UpdatePipeline()
        images.UpdatePipeline()
        registration = simple.StackRegistration(Stack=contours)
        registration.UpdatePipeline()
        volumes = {}
        for name, transform, source in (("rigid", "rigid", registration),
                                        ("deformation", "deformation", registration),
                                        ("table", "rigid", OutputPort(registration, 1))):
            resample = simple.ResampleSections(SectionImages=images, Transforms=source)
            resample.Transform = transform
            resample.Labels = 1
            resample.Box = box
            resample.UpdatePipeline()
            volumes[name] = volume_report(sm.Fetch(resample), folder / f"{name}.vti")
        result["volumes"] = volumes
        result["describe"] = describe(resample)
        linear = simple.ResampleSections(SectionImages=images, Transforms=registration,
                                         Interpolation="cubic", Background=7.0, Box=box)
        linear.UpdatePipeline()
        result["cubic_background"] = volume_report(sm.Fetch(linear), folder / "cubic.vti")
        case("deformation_from_table")
        bad = simple.ResampleSections(SectionImages=images, Transforms=OutputPort(registration, 1),
                                      Transform="deformation")
        bad.UpdatePipeline()
        result["deformation_from_table_points"] = sm.Fetch(bad).GetNumberOfPoints()
        case("end")
        result["done"] = True
    except Exception:
        result["exception"] = traceback.format_exc()
    Path(result_path).write_text(json.dumps(result, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
