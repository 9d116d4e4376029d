"""
The registration filter in a VTK pipeline
=========================================

:class:`sectiontps.filters.SectionRegistration` is a VTK algorithm
(``VTKPythonAlgorithmBase``): it connects to readers and other filters by
ports, as any VTK filter does, and updates when its inputs change. Input 0 is
the fixed section, input 1 the moving one (landmarks paired by their point
array ``LandmarkId``); output 0 is the moving section aligned, output 1 the
deformation glyphs, output 2 a one-row ``vtkTable`` of the parameters.

Here two XML readers feed the registration, VTK's tube filter thickens its
aligned output for rendering, and pyvista only draws the result.
"""

import pyvista as pv
from vtkmodules.vtkFiltersCore import vtkTubeFilter
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import SectionRegistration

readers = []
for path in (SAMPLE_FIXED, SAMPLE_MOVING):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    readers.append(reader)

registration = SectionRegistration()
registration.SetInputConnection(0, readers[0].GetOutputPort())
registration.SetInputConnection(1, readers[1].GetOutputPort())
registration.SetMethod("paper")

tubes = vtkTubeFilter()
tubes.SetInputConnection(registration.GetOutputPort(0))  # the aligned moving section
tubes.SetRadius(1.5)
tubes.SetNumberOfSides(12)
tubes.Update()  # pulls the readers and the registration through the pipeline

params = registration.GetOutputDataObject(2)
print("rotation", round(params.GetColumnByName("RotationDeg").GetValue(0), 3), "deg")
print("scale   ", round(params.GetColumnByName("Scale").GetValue(0), 4))

# %%
# The fixed section as the reader gave it (black), the aligned moving section
# as tubes (red): turned and shifted back onto the fixed one, and still larger
# by the deformation the registration keeps (the sample's 8 % scale and bulge).

plotter = pv.Plotter(window_size=(800, 650))
plotter.add_mesh(pv.wrap(readers[0].GetOutput()), color="black", line_width=3)
plotter.add_mesh(pv.wrap(tubes.GetOutput()), color="red", smooth_shading=True)
plotter.view_xy()
plotter.show()
