"""The deformation path's speed beside the rigid one (issue 16's target: within 5x).

Run (from the repository root)::

    python bench/deformation.py            # 16 sections of 1024 x 1024, about a minute
    python bench/deformation.py --quick    # 4 sections

The stack of ``bench/images.py``'s speed part (1024 x 1024 uint8 sections,
turns up to 10 degrees, shifts up to 30 px), made into a registered chain:
the middle section is the reference, every other section's neighbour is the
next one towards it, its rigid step is the true relative mounting, and its
pair's spline bends that step by a few pixels through 200 landmarks on an
outline of radius 400 px (what a pair of ``register_stack`` holds). Then
:func:`sectiontps.resample.resample_sections` with the sections' rigid
alignments, and with :class:`sectiontps.resample.SectionWarp` (the splines
composed towards the reference; exact every ``warp_step`` pixels, bilinear
between), same output grid. Mpixel/s of output, medians of interleaved
repeats, and the ratio to the rigid path within the run.

``--demo``: accuracy on the bundled demo instead. Its 49 sections were
mounted and cut-deformed (compression, a bulge) by known transforms, its
label images (``data/demo_images/labels``) with them. The stack is
registered onto its block faces (the ``TruePoints`` outlines, a frame that
did not move, so the aligned frame is the truth's), and the label images are
resampled nearest with ``Transform`` rigid and deformation. Per-organ Dice
against ``frog_tissues`` (organs of more than 2000 voxels), and the voxels
equal. A few minutes (the registration).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from images import speed_stack  # noqa: E402

from sectiontps.resample import (  # noqa: E402
    SectionImage,
    SectionWarp,
    StackDeformation,
    VolumeGrid,
    resample_sections,
)
from sectiontps.tps import fit_tps  # noqa: E402

LANDMARKS = 200
RADIUS = 400.0
BEND_PX = 3.0


def registered_chain(transforms, size: int, seed: int = 7):
    """Alignments relative to the middle section, and the chain: ``(neighbours, steps, splines)``."""
    count = len(transforms)
    ref = count // 2
    aligned = [np.linalg.inv(transforms[ref]) @ m for m in transforms]  # the reference's frame
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, LANDMARKS, endpoint=False)
    centre = (size - 1) / 2
    outline = np.column_stack([centre + RADIUS * np.cos(t), centre + RADIUS * np.sin(t)])
    neighbours, steps, splines = [], [], []
    for k in range(count):
        if k == ref:
            neighbours.append(-1)
            steps.append(None)
            splines.append(None)
            continue
        nb = k + 1 if k < ref else k - 1
        step = np.linalg.inv(aligned[k]) @ aligned[nb]  # neighbour's frame -> this section's
        bent = outline + rng.normal(0, BEND_PX, outline.shape)
        neighbours.append(nb)
        steps.append(step)
        splines.append(fit_tps(outline, bent @ step[:2, :2].T + step[:2, 2]))
    return aligned, (neighbours, steps, splines)


def demo() -> None:
    import warnings

    import pyvista as pv
    from pyvista import examples
    from vtkmodules.vtkCommonDataModel import vtkMultiBlockDataSet
    from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

    from sectiontps.data import DEMO_STACK
    from sectiontps.filters.resample import ResampleSections, image_data
    from sectiontps.filters.stack import StackRegistration
    from sectiontps.io.images import read_image_folder

    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(DEMO_STACK))
    reader.Update()
    stack = reader.GetOutput()
    faces = vtkMultiBlockDataSet()
    faces.DeepCopy(stack)
    for k in range(faces.GetNumberOfBlocks()):
        block = faces.GetBlock(k)
        block.GetPoints().SetData(block.GetPointData().GetArray("TruePoints"))
    images = pv.MultiBlock([pv.wrap(image_data(im)) for im in read_image_folder(ROOT / "data" / "demo_images"
                                                                                 / "labels")])
    frog = examples.load_frog_tissues()
    nx, ny, nz = frog.dimensions
    truth = np.asarray(frog.active_scalars).reshape(nz, ny, nx)[26:123:2]
    organs = [v for v in np.unique(truth) if v > 0 and np.sum(truth == v) > 2000]
    registration = StackRegistration()
    registration.SetInputDataObject(0, stack)
    registration.SetInputDataObject(1, faces)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = time.perf_counter()
        registration.update_or_raise()
    print(f"\n## The demo onto its block faces: {len(organs)} organs, registered in "
          f"{time.perf_counter() - start:.0f} s\n")
    print("| Transform | median organ Dice | lowest organ Dice | voxels equal | resampling time |")
    print("|---|---:|---:|---:|---:|")
    zmin, zmax = pv.wrap(stack).bounds[4:]
    for transform in ("rigid", "deformation"):
        algorithm = ResampleSections()
        algorithm.SetLabels(True)
        algorithm.SetTransform(transform)
        algorithm.SetBox(0, nx - 1, 0, ny - 1, zmin, zmax)
        algorithm.SetInputDataObject(0, images)
        algorithm.SetInputDataObject(1, registration.GetOutputDataObject(0))
        start = time.perf_counter()
        algorithm.update_or_raise()
        took = time.perf_counter() - start
        volume = pv.wrap(algorithm.GetOutputDataObject(0))
        values = np.asarray(volume.active_scalars).reshape(truth.shape)
        dice = [2 * np.sum((values == v) & (truth == v)) / (np.sum(values == v) + np.sum(truth == v))
                for v in organs]
        print(f"| {transform} | {np.median(dice):.3f} | {min(dice):.3f} | {np.mean(values == truth):.4f} | "
              f"{took:.1f} s |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="4 sections, 3 repeats")
    parser.add_argument("--demo", action="store_true", help="accuracy on the bundled demo instead")
    args = parser.parse_args()
    if args.demo:
        demo()
        return
    count, repeats, size = (4, 3, 1024) if args.quick else (16, 5, 1024)
    sections, transforms = speed_stack(count, size)
    images = [SectionImage(p) for p in sections]
    aligned, chain = registered_chain(transforms, size)
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (count, size, size))
    out = np.empty(grid.shape, np.uint8)

    def rigid(kind="linear", engine="auto"):
        return lambda: resample_sections(images, aligned, grid=grid, interpolation=kind, out=out,
                                         engine=engine)

    def warped(kind="linear", engine="auto", step=8):
        def run():  # a new StackDeformation: no lattice kept from the last run
            deformation = StackDeformation(*chain)
            warps = [SectionWarp(deformation, k, np.linalg.inv(m)) for k, m in enumerate(aligned)]
            resample_sections(images, warps, grid=grid, interpolation=kind, out=out, engine=engine,
                              warp_step=step)
        return run

    cases = {"rigid linear (numba)": rigid(), "deformation linear (numba), lattice 8": warped(),
             "deformation linear (numba), lattice 16": warped(step=16),
             "rigid nearest (numba)": rigid("nearest"),
             "deformation nearest (numba), lattice 8": warped("nearest"),
             "rigid linear (numpy fallback)": rigid(engine="numpy"),
             "deformation linear (numpy fallback), lattice 8": warped(engine="numpy")}
    for run in cases.values():  # compile, warm the caches
        run()
    times = {name: [] for name in cases}
    for _ in range(repeats):
        for name, run in cases.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    pixels = count * size * size / 1e6
    rates = {name: pixels / np.median(ts) for name, ts in times.items()}
    print(f"\n## Deformation path: {count} sections of {size} x {size} uint8, {LANDMARKS} landmarks per "
          f"pair, median of {repeats} (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)\n")
    print("| method | Mpixel/s | time / rigid (same kind and engine) |")
    print("|---|---:|---:|")
    for name, rate in rates.items():
        kind = "nearest" if "nearest" in name else "linear"
        engine = "numpy fallback" if "numpy" in name else "numba"
        base = rates[f"rigid {kind} ({engine})"]
        print(f"| {name} | {rate:.1f} | {base / rate:.2f} |")
    print("\nTarget: the deformation path within 5x the rigid one.")


if __name__ == "__main__":
    main()
