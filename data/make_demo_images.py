"""Make the section images of the bundled demo stack (``data/demo_images/``).

Run from anywhere (``python data/make_demo_images.py``, about 2 CPU-minutes); it
rewrites ``data/demo_images/labels/`` and ``data/demo_images/stain/``, one
PNG per section of ``demo_stack.vtm`` (``section_026.png`` ...
``section_122.png``, the block names) and an ``images.json`` in each folder
(pixel size and origin, :func:`sectiontps.io.images.read_folder_sidecar`).
Everything is deterministic (fixed seed): running it again gives the same
files.

Each section is imaged as it lies on its slide: the pixel at acquired
position ``p`` shows the tissue at ``x = D^-1(T^-1(p))``, with ``T`` and
``D`` the mounting and the cutting deformation of that section in
``demo_truth.json`` (the very transforms its contours went through,
:mod:`make_demo_stack`), so the images and the contours of a section agree.
``D`` is inverted by a fixed-point iteration (its compression is inverted
exactly, the bulge of at most 5 px iterated). The slide is the tissue's
500 x 470 frame with a margin of ``MARGIN`` on every side, so a section
moved by its mounting stays on it.

- ``labels/``: the slice of ``frog_tissues`` labels (uint8, nearest), one
  pixel per voxel: origin ``(-MARGIN, -MARGIN)``, pixel size 1. Ground
  truth: the label volume itself (``pyvista.examples.load_frog_tissues()``,
  slices ``make_demo_stack.FIRST_SLICE`` to ``LAST_SLICE`` step ``STEP``).
- ``stain/``: a synthetic stained section made from the labels: a grey
  level and a texture per tissue (two sine gratings anchored to the tissue,
  so they move with it), the body's unlabelled tissue lighter, the glass
  bright; then a stain gradient across the slide (``STAIN_GRADIENT``, a
  random direction per section) and noise (``NOISE`` grey levels). Made at
  one pixel per voxel and averaged over ``STAIN_BIN`` x ``STAIN_BIN``
  blocks (as a camera bins), so its pixel size is 2 and its first pixel's
  centre ``(-MARGIN + 0.5, -MARGIN + 0.5)``.

The PNGs are written with the strongest zlib compression; together about
2.2 MB (2.0 of them the stain images).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from make_demo_stack import FIRST_SLICE, LAST_SLICE, STEP, deform, load_labels, structure_masks
from PIL import Image

HERE = Path(__file__).resolve().parent
OUT = HERE / "demo_images"
SEED = 20261216
MARGIN = 40  # pixels of glass around the tissue's 500 x 470 frame
STAIN_BIN = 2  # stain pixels are STAIN_BIN x STAIN_BIN voxels
GLASS = 228.0  # grey level of the empty slide
BODY_GREY = 176.0  # the body's tissue that has no label
TISSUE_GREY = (70.0, 160.0)  # range of the labelled tissues' grey levels
TEXTURE = 14.0  # grey levels of each tissue's gratings
STAIN_GRADIENT = 0.12  # relative change of the stain across the slide's half width
NOISE = 3.0  # grey levels (standard deviation)
INVERSE_ITERATIONS = 12


def tissue_look(labels: np.ndarray, rng: np.random.Generator) -> dict[int, tuple]:
    """Per label: grey level and two gratings ((kx, ky, phase) each, cycles per voxel)."""
    look = {}
    for label in np.unique(labels)[1:]:
        gratings = []
        for _ in range(2):
            angle, period = rng.uniform(0, np.pi), rng.uniform(4.0, 14.0)
            gratings.append((np.cos(angle) / period, np.sin(angle) / period, rng.uniform(0, 2 * np.pi)))
        look[int(label)] = (float(rng.uniform(*TISSUE_GREY)), gratings)
    return look


def mounting(section: dict) -> np.ndarray:
    """T as 3x3 (aligned, deformed frame -> slide), from ``demo_truth.json``."""
    return np.asarray(section["rigid_matrix"], dtype=float)


def undeform(y: np.ndarray, section: dict) -> np.ndarray:
    """x with D(x) = y, (n, 2): the compression undone exactly, the bulge by fixed-point iteration."""
    c = np.asarray(section["deformation_center"])
    angle = np.radians(section["cutting_direction_deg"])
    u = np.array([np.cos(angle), np.sin(angle)])
    squeeze = np.eye(2) - (1.0 - section["compression"]) * np.outer(u, u)
    unsqueeze = np.linalg.inv(squeeze)
    x = c + (y - c) @ unsqueeze.T
    for _ in range(INVERSE_ITERATIONS):
        bulge = deform(x, section) - (c + (x - c) @ squeeze.T)  # the bump term of D at x
        x = c + (y - bulge - c) @ unsqueeze.T
    return x


def slide_points(shape: tuple[int, int]) -> np.ndarray:
    """Slide positions (n, 2) of the centres of a full-resolution slide image, row by row."""
    rows, cols = shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    return np.column_stack([xx.ravel() - MARGIN, yy.ravel() - MARGIN]).astype(float)


def tissue_at(plane: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Nearest value of a (ny, nx) plane at tissue positions (n, 2); 0 off the plane."""
    col, row = np.floor(x[:, 0] + 0.5).astype(int), np.floor(x[:, 1] + 0.5).astype(int)
    inside = (col >= 0) & (col < plane.shape[1]) & (row >= 0) & (row < plane.shape[0])
    out = np.zeros(len(x), dtype=plane.dtype)
    out[inside] = plane[row[inside], col[inside]]
    return out


def stain(labels: np.ndarray, body: np.ndarray, x: np.ndarray, z: float, look: dict) -> np.ndarray:
    """Grey level of the stained tissue at tissue positions x (n, 2) (before gradient and noise)."""
    grey = np.where(body, BODY_GREY, GLASS)
    for label, (level, gratings) in look.items():
        mine = labels == label
        if not mine.any():
            continue
        texture = sum(np.sin(2 * np.pi * (kx * x[mine, 0] + ky * x[mine, 1] + 0.05 * z) + phase)
                      for kx, ky, phase in gratings)
        grey[mine] = level + 0.5 * TEXTURE * texture
    return grey


def binned(image: np.ndarray, factor: int) -> np.ndarray:
    rows, cols = (s // factor * factor for s in image.shape)
    return image[:rows, :cols].reshape(rows // factor, factor, cols // factor, factor).mean(axis=(1, 3))


def section_images(volume, body_volume, section: dict, look: dict, rng: np.random.Generator):
    """The (labels, stain) images of one section as they lie on the slide."""
    plane, body_plane = volume[section["slice"]], body_volume[section["slice"]]
    shape = (plane.shape[0] + 2 * MARGIN, plane.shape[1] + 2 * MARGIN)
    p = slide_points(shape)
    aligned = np.column_stack([p, np.ones(len(p))]) @ np.linalg.inv(mounting(section)).T
    x = undeform(aligned[:, :2], section)
    labels = tissue_at(plane, x)
    body = tissue_at(body_plane, x).astype(bool) | (labels > 0)
    grey = binned(stain(labels, body, x, section["z"], look).reshape(shape), STAIN_BIN)
    direction = rng.uniform(0, 2 * np.pi)
    rows, cols = grey.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    across = ((xx - cols / 2) * np.cos(direction) + (yy - rows / 2) * np.sin(direction)) / (cols / 2)
    grey = grey * (1.0 + STAIN_GRADIENT * across) + rng.normal(0.0, NOISE, grey.shape)
    return labels.reshape(shape), np.clip(np.round(grey), 0, 255).astype(np.uint8)


def sidecar(pixel_size: float, origin: float, labels: bool, what: str) -> dict:
    return {"pixel_size": pixel_size, "origin": [origin, origin], "labels": labels, "units": "voxel",
            "description": f"{what}; made by data/make_demo_images.py, see data/demo_images/README.md"}


def build(out_dir: Path = OUT) -> dict:
    """Write the demo's section images; return the sizes written per folder (bytes)."""
    truth = json.loads((HERE / "demo_truth.json").read_text())
    volume, _ = load_labels()
    body_volume = structure_masks(volume)["body"]
    rng = np.random.default_rng(SEED)
    look = tissue_look(volume, rng)
    folders = {"labels": out_dir / "labels", "stain": out_dir / "stain"}
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("*.png"):
            old.unlink()
    slices = range(FIRST_SLICE, LAST_SLICE + 1, STEP)
    sections = [s for s in truth["sections"] if s["slice"] in slices]
    for section in sections:
        labels, grey = section_images(volume, body_volume, section, look, rng)
        for kind, pixels in (("labels", labels), ("stain", grey)):
            Image.fromarray(pixels).save(folders[kind] / f"{section['name']}.png", optimize=True,
                                         compress_level=9)
    half = 0.5 * (STAIN_BIN - 1)
    descriptions = {
        "labels": sidecar(1.0, -float(MARGIN), True,
                          "frog_tissues labels of each demo section, as mounted and deformed"),
        "stain": sidecar(float(STAIN_BIN), -MARGIN + half, False,
                         "synthetic stained images of each demo section, as mounted and deformed"),
    }
    sizes = {}
    for kind, folder in folders.items():
        (folder / "images.json").write_text(json.dumps(descriptions[kind], indent=1) + "\n")
        sizes[kind] = sum(f.stat().st_size for f in folder.iterdir())
    return sizes


if __name__ == "__main__":
    written = build()
    total = sum(written.values())
    sizes = ", ".join(f"{k}: {v / 2**20:.2f} MiB" for k, v in written.items())
    print(f"{sizes}; total {total / 2**20:.2f} MiB in {OUT}")
