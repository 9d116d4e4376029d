"""
Reconstruct the bundled demo and show the surface
=================================================

The whole task in one call: :func:`sectiontps.filters.reconstruct` aligns the
49 sections of the bundled frog (six structures, each section turned, shifted,
compressed and bulged as cutting and mounting do) and lofts every structure
into a closed surface, with the defaults of ``sectiontps reconstruct``.
"""

import numpy as np
import pyvista as pv

from sectiontps.data import DEMO_STACK
from sectiontps.filters import reconstruct

aligned, surface, table = reconstruct(pv.read(DEMO_STACK))
flagged = int(np.count_nonzero(table["Failed"]))
print(f"{len(table['Section'])} sections, {flagged} failed, {surface.n_cells} triangles")

# %%
# One surface, its cells labelled by structure (``StructureId``, an index into
# the field data ``StructureName``): the body as a translucent envelope, the
# organs inside it, each in the colour that
# :func:`sectiontps.filters.structure_colours` gives it everywhere (the
# pictures of the command line, the files exported for Blender).

from sectiontps.filters import structure_colours  # noqa: E402

names = [str(n) for n in surface.field_data["StructureName"]]
colours = structure_colours(names)
plotter = pv.Plotter(window_size=(1000, 750))
for k, name in enumerate(names):
    part = surface.threshold((k - 0.5, k + 0.5), scalars="StructureId")
    if name == "body":
        plotter.add_mesh(part, color="tan", opacity=0.15)
    else:
        plotter.add_mesh(part, color=colours[name], label=name)
plotter.add_legend(bcolor="white", size=(0.2, 0.25))
plotter.camera_position = "yz"
plotter.camera.azimuth = 35
plotter.camera.elevation = 25
plotter.camera.zoom(1.4)
plotter.show()
