"""
Resample the section images into an aligned volume
==================================================

Each section's image lies as the section did on its slide. Once the stack is
registered from its contours, :func:`sectiontps.filters.resample_images`
pulls every image through its section's alignment onto one lattice: a 3D
``pyvista.ImageData`` that Slicer, ParaView or napari open.

The images are the bundled demo's synthetic stains (``demo_images/stain``,
one PNG per section named as its block, pixel size and origin in the folder's
``images.json``, read by :func:`sectiontps.io.read_image_folder`); 12
sections keep the example quick.
"""

from pathlib import Path

import numpy as np
import pyvista as pv

from sectiontps.data import DEMO_STACK
from sectiontps.filters import reconstruct, resample_images
from sectiontps.filters.resample import image_data
from sectiontps.io import read_image_folder

demo = pv.read(DEMO_STACK)
names = demo.keys()[16:28]
sections = pv.MultiBlock({name: demo[name] for name in names})
aligned, _, _ = reconstruct(sections, loft=None)

files = {f.path.stem: f for f in read_image_folder(Path(DEMO_STACK).parent / "demo_images" / "stain")}
images = [pv.wrap(image_data(files[name], "Stain")) for name in names]
volume = resample_images(images, aligned)
print(f"volume {volume.dimensions}, spacing {volume.spacing}, origin {np.round(volume.origin, 1)}")

# %%
# For comparison, the same images stacked as they came, one slice per
# section, without any alignment (they share their pixel size and origin).

raw = pv.ImageData(dimensions=(*images[0].dimensions[:2], len(images)),
                   spacing=(*images[0].spacing[:2], volume.spacing[2]),
                   origin=(*images[0].origin[:2], volume.origin[2]))
raw.point_data["Stain"] = np.concatenate([np.asarray(im.point_data["Stain"]) for im in images])

# %%
# Cut through both stacks along the sections (a plane at constant x through
# the middle): unaligned, the tissue jumps from one section to the next;
# aligned, organs run continuously through the stack. The cut is drawn five
# times taller than it is (12 sections of 3 units against 800 across), and
# black is the background where no image reaches.

plotter = pv.Plotter(shape=(1, 2), window_size=(1400, 550))
for column, (title, grid) in enumerate([("as mounted", raw), ("aligned", volume)]):
    plotter.subplot(0, column)
    plotter.add_text(title, font_size=12)
    cut = grid.slice(normal="x", origin=grid.center)
    plotter.add_mesh(cut, scalars="Stain", cmap="gray", clim=(0, 255), show_scalar_bar=False)
    plotter.set_scale(zscale=5)
    plotter.view_yz()
    plotter.reset_camera()
    plotter.camera.zoom(1.4)
plotter.show()
