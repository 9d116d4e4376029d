"""
Read a PyReconstruct series with its stored alignment
=====================================================

A RECONSTRUCT (``.ser``) or PyReconstruct (``.jser``) series holds each
section's traces in the frame of its own image, and the alignment its authors
made from the images: per section a transform from the image frame into the
series' aligned frame. :func:`sectiontps.io.read_pyreconstruct` (and
:func:`sectiontps.io.read_reconstruct_series` for RECONSTRUCT's XML) read
both, exactly; the stack registration can keep that alignment, or correct it
where the traces disagree (``alignment="refine"``).

No series ships with sectiontps, so this example first writes one, as a
PyReconstruct user would have it: the traces of eight sections of the bundled
demo as they lie on their slides (turned and shifted), and as the authors'
alignment ``"default"`` the transforms that undo the mounting. A second
alignment, ``"rough"``, is the same with one section's turn off by 4 degrees.
"""

import json
import tempfile
from pathlib import Path

import numpy as np
import pyvista as pv

import sectiontps.io
from sectiontps.data import DEMO_STACK

demo = pv.read(DEMO_STACK)
blocks = [demo[k] for k in range(10, 18)]  # eight neighbouring sections

# %%
# Writing the series file
# -----------------------
# A PyReconstruct trace is ``[x, y, colour, closed, negative, hidden,
# fill_mode, tags]``; a section's ``tforms`` maps alignment names to the six
# numbers ``[a, b, c, d, e, f]`` of ``x' = a x + b y + c, y' = d x + e y + f``
# (image frame -> aligned frame).


def tform(matrix):
    """The six PyReconstruct numbers of a 3x3 image -> aligned matrix."""
    return [float(v) for v in (*matrix[0], *matrix[1])]


def turn(deg, centre):
    """A 3x3 turn by ``deg`` degrees about ``centre``."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    r = np.array([[c, -s], [s, c]])
    out = np.eye(3)
    out[:2, :2], out[:2, 2] = r, np.asarray(centre) - r @ centre
    return out


sections = []
for k, block in enumerate(blocks):
    # the demo's mounting: aligned -> on the slide (4x4, row-major)
    mounting = block.field_data["TrueRigidMatrix"].reshape(4, 4)[[0, 1, 3]][:, [0, 1, 3]]
    stored = np.linalg.inv(mounting)  # what the authors' alignment undoes
    rough = turn(4.0, stored[:2, :2] @ block.center[:2] + stored[:2, 2]) @ stored if k == 5 else stored
    contours = {}
    for cell in range(block.n_cells):
        name = str(block.cell_data["StructureName"][cell])
        xy = block.get_cell(cell).points[:-1, :2]  # the closing point is implied by closed=True
        trace = [xy[:, 0].round(2).tolist(), xy[:, 1].round(2).tolist(), [255, 0, 0], True, False, False,
                 ["none", "none"], []]
        contours.setdefault(name, []).append(trace)
    sections.append({"thickness": 3.0, "mag": 1.0, "contours": contours,
                     "tforms": {"default": tform(stored), "rough": tform(rough)}})

folder = Path(tempfile.mkdtemp())
path = folder / "frog.jser"
path.write_text(json.dumps({"series": {"alignment": "default"}, "sections": sections}))

# %%
# Reading it
# ----------
# The series' current alignment becomes each section's ``transform``; every
# named alignment is kept, and :meth:`~sectiontps.io.Series.with_alignment`
# switches to another.

series = sectiontps.io.read_pyreconstruct(path)
print(f"{len(series)} sections, alignments {series.alignment_names()}, structures {series.trace_names()}")
section = series.sections[5]
print(f"section {section.index} at z = {section.z}: image -> aligned\n{section.transform.round(3)}")
rough = series.with_alignment("rough")

# %%
# What the alignments do
# ----------------------
# The body outlines as traced on the slides (left), placed by the authors'
# alignment (middle) and by the rough one (right, section 5 off by 4 degrees).


def outlines(sections, aligned, number):
    """The body traces of the sections numbered ``number`` (or not), at their z."""
    lines = []
    for s in sections:
        traces = s.transformed_traces() if aligned else s.traces
        for trace in traces:
            if trace.name == "body" and (s.index == 5) == number:
                xyz = np.column_stack([trace.points, np.full(len(trace.points), s.z)])
                lines.append(pv.lines_from_points(np.vstack([xyz, xyz[:1]])))
    return pv.merge(lines)


plotter = pv.Plotter(shape=(1, 3), window_size=(1500, 550))
for column, (title, sections_shown, aligned) in enumerate(
    [("as traced (image frames)", series.sections, False),
     ("stored alignment 'default'", series.sections, True),
     ("alignment 'rough' (section 5 red)", rough.sections, True)]
):
    plotter.subplot(0, column)
    plotter.add_text(title, font_size=11)
    plotter.add_mesh(outlines(sections_shown, aligned, False), color="saddlebrown", line_width=2)
    plotter.add_mesh(outlines(sections_shown, aligned, True), color="red", line_width=3)
    plotter.camera_position = "xy"
    plotter.camera.elevation = -55
    plotter.reset_camera()
    plotter.camera.zoom(1.25)
plotter.show()

# %%
# Correcting a stored alignment
# -----------------------------
# :func:`sectiontps.stack.register_stack` with ``alignment="refine"`` keeps
# what the traces agree with and corrects the rest. The table's
# ``RotationDeg`` is each section's correction. On the rough alignment section
# 5 is turned back by more than half of its 4 degrees (a section that both
# its neighbours place elsewhere moves about two thirds of the way; running
# refine again goes further), and the others by under a degree.

from sectiontps.stack import register_stack  # noqa: E402

refined = register_stack(rough.sections, alignment="refine")
table = refined.table()
for number, correction in zip(table["Section"], table["RotationDeg"], strict=True):
    print(f"section {number}: corrected by {correction:+.2f} deg")
