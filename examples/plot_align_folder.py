"""
Align a stack from a folder of .vtp sections
============================================

A folder with one VTK PolyData file per section, as a segmentation tool
exports them: closed contours (polyline or polygon cells), a cell array
``StructureName`` naming each structure, z in the points.
:func:`sectiontps.filters.reconstruct` registers each section onto its
neighbour (contours matched by shape, no hand landmarks needed), composes the
steps towards the middle section and returns the aligned stack and a
per-section table; ``loft=None`` skips the surface.

The folder here is the bundled demo's (``demo_stack/``, 49 sections of a frog
with known misalignment); the example takes 12 of them to stay quick.
"""

import re
from pathlib import Path

import numpy as np
import pyvista as pv

from sectiontps.data import DEMO_STACK
from sectiontps.filters import reconstruct

folder = Path(DEMO_STACK).parent / "demo_stack"


def natural(path):
    """Sort ``s2`` before ``s10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


files = sorted(folder.glob("*.vtp"), key=natural)[16:28]
sections = [pv.read(f) for f in files]
print(f"{len(files)} sections from {files[0].name} to {files[-1].name}")

aligned, _, table = reconstruct(sections, loft=None)

# %%
# The table: each section's misalignment as found, and its flags
# (``reference``: the section the others are aligned to; ``unmatched``: a
# structure without a partner on the neighbouring section, as organs begin and
# end). The demo knows the truth, in each section's ``TrueRotationDeg``; what
# registration can recover is the turn relative to the reference section.

reference = int(np.flatnonzero(table["Flags"] == "reference")[0])
true_turn = np.array([s.field_data["TrueRotationDeg"][0] for s in sections])
true_turn -= true_turn[reference]
for k in range(len(sections)):
    print(f"z = {table['Z'][k]:6.1f}  found {table['RotationDeg'][k]:+7.2f} deg  "
          f"true {true_turn[k]:+7.2f} deg  {table['Flags'][k]}")

# %%
# The body outlines as they came (left) and aligned (right), coloured by z.


def bodies(stack):
    """The ``body`` contours of every section, one polydata."""
    parts = []
    for block in stack:
        if block is not None and block.n_cells:
            names = np.asarray(block.cell_data["StructureName"])
            parts.append(block.extract_cells(np.flatnonzero(names == "body")))
    merged = pv.merge(parts)
    merged["z"] = merged.points[:, 2]
    return merged


plotter = pv.Plotter(shape=(1, 2), window_size=(1400, 600))
for column, (title, stack) in enumerate([("as acquired", pv.MultiBlock(sections)), ("aligned", aligned)]):
    plotter.subplot(0, column)
    plotter.add_text(title, font_size=12)
    plotter.add_mesh(bodies(stack), scalars="z", cmap="viridis", line_width=2, show_scalar_bar=False)
    plotter.camera_position = "xy"
    plotter.camera.elevation = -60
    plotter.reset_camera()
    plotter.camera.zoom(1.2)
plotter.show()
