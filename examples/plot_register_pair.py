"""
Register two sections and look at the fit
=========================================

Two consecutive sections of one outline, 31 landmarks digitised on each: the
moving section was deformed (a bulge on its right side, scale 1.08), turned by
60 degrees and shifted by (200, 50) pixels, as in the tests of Castanho &
Tozzi (1997). :func:`sectiontps.filters.register_sections` fits the
similarity-constrained thin-plate spline, separates the rigid misalignment
from the deformation, and returns the moving section brought back onto the
fixed one.
"""

import pyvista as pv

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import register_sections

fixed = pv.read(SAMPLE_FIXED)
moving = pv.read(SAMPLE_MOVING)
aligned, glyphs, params = register_sections(fixed, moving, method="paper", glyph_geometry=True)

# %%
# The rigid part recovered (the truth is 60 degrees, (200, 50) and 1.08; the
# one-sided bulge biases it a little, as the paper's test c reports):

print(f"rotation    {params['RotationDeg']:.2f} deg")
print(f"translation {params['Translation'][0]:.1f}, {params['Translation'][1]:.1f}")
print(f"scale       {params['Scale']:.3f}")

# %%
# Where the aligned points land against where they truly belong (the sample's
# ``AlignedTruth`` array: the moving points with the true rigid motion undone).
# What is left is the section's own deformation, which the rigid part must not
# absorb:

import numpy as np  # noqa: E402

miss = np.linalg.norm(aligned.points - moving.point_data["AlignedTruth"], axis=1)
print(f"aligned vs truth: median {np.median(miss):.2f} px, max {miss.max():.2f} px")

# %%
# The picture: the fixed section (black), the moving section as it came
# (grey), and the moving section aligned (red): its rigid misalignment
# undone, its deformation kept. That deformation (the 8 % scale and the
# bulge on the right) is what the arrows show: the spline's displacement
# along the fixed outline after the rigid part, coloured by length.

plotter = pv.Plotter(window_size=(900, 700))
plotter.add_mesh(fixed, color="black", line_width=3, label="fixed")
plotter.add_mesh(moving, color="grey", line_width=2, label="moving, as acquired")
plotter.add_mesh(aligned, color="red", line_width=3, label="moving, aligned")
plotter.add_mesh(glyphs, scalars="GlyphVector", cmap="viridis", show_scalar_bar=True,
                 scalar_bar_args={"title": "deformation (px)"})
plotter.add_legend(bcolor="white", face="line", size=(0.4, 0.15), loc="upper left")
plotter.view_xy()
plotter.show()
