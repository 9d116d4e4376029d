"""Section images -> aligned volume: accuracy, speed, memory, agreement with SimpleITK.

Run (from the repository root)::

    python bench/images.py            # about two minutes on 2 idle cores
    python bench/images.py --quick    # smoke run: smaller stacks
    python bench/images.py --full     # memory measured on the whole 1000 x 1024 x 1024 stack too
    python bench/images.py --full --only memory   # one part: memory, accuracy or speed

1. **Accuracy.** pyvista's ``frog_tissues`` label volume (500 x 470 x 136,
   26 labels) is cut into z-slices; each slice is misaligned by a known
   rigid transform (turn uniform in [-10, 10] degrees, shift up to 20 px,
   nearest neighbour onto a padded canvas, as a mounting would) and
   resampled back with the true alignment (``interpolation="nearest"``,
   ``box`` = the original volume). Per-label Dice against the original,
   and the voxel fraction that differs; with the section images at the
   volume's resolution (nearest is then applied twice, misalignment and
   alignment, so a boundary voxel may move by one) and at twice it (as
   section images usually are).
2. **Speed.** A stack of 1024 x 1024 uint8 sections under rigid transforms
   (turns up to 10 degrees, shifts up to 30 px), onto a 1024 x 1024 output
   grid: :func:`sectiontps.resample.resample_sections` (linear, nearest,
   cubic; numba and the numpy fallback), ``scipy.ndimage.affine_transform``
   (order 1, one slice at a time) and SimpleITK's ``Resample`` (linear, 2D,
   one slice at a time, its own threads) on the same sections. Mpixel/s of
   output, medians of interleaved repeats, ratios within the run; and per
   CPU-second (``time.process_time``, all threads), which a busy machine
   changes little, for an estimate of what two idle cores do.
3. **Memory.** N generated 1024 x 1024 uint8 sections (made on the fly,
   never all in memory) resampled, linear, slab by slab into an NRRD file
   (:class:`sectiontps.io.images.NrrdSlabWriter`), each N in a fresh
   subprocess: peak resident set (``resource.getrusage(RUSAGE_SELF).ru_maxrss``,
   and ``VmHWM`` of ``/proc/self/status``, which does not include the
   parent's peak at the fork as ru_maxrss does on Linux) and the same
   process's peak after the imports alone. Run first, from a lean parent.
4. **Agreement with SimpleITK.** The speed stack's linear resampling against
   SimpleITK's ``Resample`` (``sitkLinear``, same output lattice): the
   fraction of pixels within one grey level, and the largest difference.
   Pixel-centre convention for both: index i is the pixel centre, at
   ``origin + i * spacing`` (ITK's and VTK's); sectiontps treats a point
   within half a pixel outside the outer pixel centres as inside (edge
   pixels repeated), as ITK's ``IsInsideBuffer`` does.
5. **Dice on the demo** (``--only dice``, about three minutes: two stack
   registrations). The bundled demo's label images (data/demo_images/labels,
   each mounted and deformed as its contours) resampled, nearest, onto the
   frog's own lattice with the true transforms (exact, and the rigid mounting
   alone) and with the transforms :class:`StackRegistration` finds, onto the
   block faces (``references=``) and reference-free (each section onto its
   neighbour; then the one rigid placement of the whole stack fitted to the
   truth, which nothing in the sections determines). Per-organ Dice against
   the frog's labels on the section slices.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sectiontps.resample import SectionImage, VolumeGrid, resample_section, resample_sections  # noqa: E402


def rigid(angle_deg: float, shift, centre) -> np.ndarray:
    """3x3: turn by `angle_deg` about `centre`, then shift."""
    a = np.radians(angle_deg)
    rotation = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = np.eye(3)
    m[:2, :2] = rotation
    m[:2, 2] = np.asarray(centre) + np.asarray(shift) - rotation @ np.asarray(centre)
    return m


# ---- 1. accuracy -----------------------------------------------------------------------------


def mounted(labels: np.ndarray, factor: int, seed: int = 16):
    """Each slice mounted by a known rigid transform and imaged at `factor` times the volume's resolution.

    Returns the acquired images (nearest neighbour, on a padded slide) and the
    true alignments (image frame -> the volume's frame, in voxel units).
    """
    _, ny, nx = labels.shape
    rng = np.random.default_rng(seed)
    pad, step = 60, 1.0 / factor
    centre = np.array([(nx - 1) / 2, (ny - 1) / 2])
    canvas = ((ny + 2 * pad) * factor, (nx + 2 * pad) * factor)
    # acquired pixel (c, r) is the point (c * step - pad, r * step - pad) of the mounted section
    to_canvas = np.array([[step, 0, -pad], [0, step, -pad], [0, 0, 1]])
    images, align = [], []
    for plane in labels:
        mounting = rigid(rng.uniform(-10, 10), rng.uniform(-20, 20, 2), centre)
        pull = np.linalg.inv(mounting) @ to_canvas
        acquired = resample_section(plane, pull, canvas, interpolation="nearest")
        images.append(SectionImage(acquired, spacing=(step, step), origin=(-pad, -pad)))
        align.append(np.linalg.inv(mounting))
    return images, align


def accuracy(step: int = 1) -> None:
    from pyvista import examples

    frog = examples.load_frog_tissues()
    nx, ny, nz = frog.dimensions
    labels = np.asarray(frog.active_scalars).reshape(nz, ny, nx)[::step]
    print(f"\n## 1. Accuracy: frog_tissues labels ({nx} x {ny} x {len(labels)}), misaligned and "
          "aligned back with the true transforms (nearest)\n")
    results, times = {}, {}
    for factor in (1, 2):
        images, align = mounted(labels, factor)
        t = time.perf_counter()
        volume = resample_sections(images, align, box=(0, nx - 1, 0, ny - 1), pixel_size=1.0,
                                   interpolation="nearest").volume
        times[factor] = time.perf_counter() - t
        assert volume.shape == labels.shape, (volume.shape, labels.shape)
        results[factor] = volume
    print("| label | voxels | Dice, images at the volume's resolution | Dice, images at twice it |")
    print("|---:|---:|---:|---:|")
    dice = {1: {}, 2: {}}
    counts = {}
    for label in np.unique(labels)[1:]:
        a = labels == label
        counts[int(label)] = np.count_nonzero(a)
        for factor, volume in results.items():
            b = volume == label
            overlap = np.count_nonzero(a & b)
            dice[factor][int(label)] = 2 * overlap / (counts[int(label)] + np.count_nonzero(b))
        print(f"| {label} | {counts[int(label)]} | {dice[1][int(label)]:.4f} | {dice[2][int(label)]:.4f} |")
    for factor in (1, 2):
        worst = min(dice[factor], key=dice[factor].get)
        large = [v for k, v in dice[factor].items() if counts[k] >= 200]
        print(f"\nimages at {factor}x: minimum Dice {dice[factor][worst]:.4f} (label {worst}, "
              f"{counts[worst]} voxels), over labels of >= 200 voxels {min(large):.4f}; voxels differing "
              f"{np.mean(results[factor] != labels):.4%}; resampling {times[factor]:.1f} s")
    print("\ntarget: per-label Dice >= 0.98. At 1x the acquisition itself is a nearest resampling, so "
          "nearest is applied twice and a voxel of a structure one voxel thin can be lost; at 2x the "
          "alignment pulls from within a quarter pixel and the volume comes back exactly.")


# ---- 2. speed and 4. agreement ---------------------------------------------------------------


def speed_stack(count: int, size: int = 1024):
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:size, 0:size]
    base = (127 + 60 * np.sin(xx / 37.0) * np.cos(yy / 23.0) + 40 * np.sin((xx + yy) / 91.0))
    sections, transforms = [], []
    for _ in range(count):
        noisy = base + rng.normal(0, 12, base.shape)
        sections.append(np.clip(noisy, 0, 255).astype(np.uint8))
        centre = ((size - 1) / 2, (size - 1) / 2)
        transforms.append(rigid(rng.uniform(-10, 10), rng.uniform(-30, 30, 2), centre))
    return sections, transforms


def _sitk_resample(sitk, pixels, matrix, size):
    image = sitk.GetImageFromArray(pixels)
    inverse = np.linalg.inv(matrix)  # ITK pulls: output point -> input point
    transform = sitk.AffineTransform(2)
    transform.SetMatrix(inverse[:2, :2].ravel().tolist())
    transform.SetTranslation(inverse[:2, 2].tolist())
    reference = sitk.Image(size, size, sitk.sitkUInt8)
    return sitk.GetArrayFromImage(sitk.Resample(image, reference, transform, sitk.sitkLinear, 0.0))


def speed(count: int, repeats: int) -> None:
    import scipy.ndimage as ndi

    try:
        import SimpleITK as sitk
    except ImportError:
        sitk = None
    size = 1024
    sections, transforms = speed_stack(count, size)
    images = [SectionImage(p) for p in sections]
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (count, size, size))
    out = np.empty(grid.shape, np.uint8)

    def ours(kind, engine="auto"):
        return lambda: resample_sections(images, transforms, grid=grid, interpolation=kind, out=out,
                                         engine=engine)

    def scipy_affine():
        for k, (p, m) in enumerate(zip(sections, transforms, strict=True)):
            inverse = np.linalg.inv(m)  # ndimage pulls too, in (row, col) order
            swap = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1]])
            pull = swap @ inverse @ swap
            out[k] = ndi.affine_transform(p, pull[:2, :2], pull[:2, 2], order=1, cval=0)

    def simpleitk():
        for k, (p, m) in enumerate(zip(sections, transforms, strict=True)):
            out[k] = _sitk_resample(sitk, p, m, size)

    cases = {"sectiontps linear (numba)": ours("linear"), "sectiontps nearest (numba)": ours("nearest"),
             "sectiontps cubic (numba)": ours("cubic"), "sectiontps linear (numpy fallback)":
             ours("linear", "numpy"), "scipy.ndimage.affine_transform order=1": scipy_affine}
    if sitk is not None:
        cases["SimpleITK Resample linear"] = simpleitk
    ours("linear")()  # compile (numba caches on disk after the first run)
    ours("nearest")()
    ours("cubic")()
    times = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    for _ in range(repeats):  # interleaved, so a busy moment hits every case alike
        for name, run in cases.items():
            t, c = time.perf_counter(), time.process_time()
            run()
            times[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - c)
    pixels = count * size * size / 1e6
    rates = {name: pixels / np.median(ts) for name, ts in times.items()}
    per_cpu = {name: pixels / np.median(ts) for name, ts in cpu.items()}
    peers = [rates[n] for n in rates if not n.startswith("sectiontps")]
    fastest_peer = max(peers)
    load = os.getloadavg()[0]
    print(f"\n## 2. Speed: {count} rigid sections of {size} x {size} uint8, median of {repeats} "
          f"(load average {load:.1f} on {os.cpu_count()} cores)\n")
    print("| method | Mpixel/s | / fastest peer | Mpixel per CPU-second | 2 idle cores (estimate) |")
    print("|---|---:|---:|---:|---:|")
    for name, rate in rates.items():
        threads = 1 if "scipy" in name or "fallback" in name else 2
        print(f"| {name} | {rate:.1f} | {rate / fastest_peer:.2f} | {per_cpu[name]:.1f} | "
              f"{threads * per_cpu[name]:.0f} |")
    print("\nThe wall-clock rate depends on what else runs; the CPU-second rate does not (much): the "
          "estimate for 2 idle cores is it times the threads used (numba and SimpleITK: 2; scipy, numpy: 1).")
    if sitk is None:
        print("\n(SimpleITK not installed: no peer comparison with it, no agreement check)")
        return
    ours("linear")()
    mine = out.copy()
    theirs = np.stack([_sitk_resample(sitk, p, m, size) for p, m in zip(sections, transforms, strict=True)])
    diff = np.abs(mine.astype(int) - theirs)
    print(f"\n## 4. Agreement with SimpleITK Resample (linear), same {count} sections\n")
    print(f"pixels within one grey level: {np.mean(diff <= 1):.5%}; identical {np.mean(diff == 0):.3%}; "
          f"largest difference {diff.max()}; target >= 99.9 %")


# ---- 3. memory -------------------------------------------------------------------------------

_MEMORY_CHILD = textwrap.dedent("""
    import resource, sys, tempfile
    from pathlib import Path
    import numpy as np
    sys.path.insert(0, {root!r})
    from sectiontps.resample import SectionImage, VolumeGrid, resample_sections
    from sectiontps.io.images import NrrdSlabWriter
    count, size = {count}, 1024
    resample_sections([SectionImage(np.zeros((8, 8), np.uint8))], [np.eye(3)],
                      grid=VolumeGrid((0, 0, 0), (1, 1, 1), (1, 8, 8)))  # compile, warm up
    imports = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def high_water():  # the process's own peak (ru_maxrss also counts the parent's at the fork)
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
        return float("nan")

    hwm_imports = high_water()

    class Generated:  # a lazy image: its pixels made when its section's turn comes
        shape, channels, dtype, spacing, origin = (size, size), 1, np.dtype(np.uint8), (1.0, 1.0), (0.0, 0.0)
        def __init__(self, k):
            self.k = k
        def load(self):
            rng = np.random.default_rng(self.k)
            return SectionImage(rng.integers(0, 256, self.shape, dtype=np.uint8))

    rng = np.random.default_rng(0)
    turns = []
    for k in range(count):
        a = np.radians(rng.uniform(-10, 10))
        turns.append([[np.cos(a), -np.sin(a), 20], [np.sin(a), np.cos(a), -15], [0, 0, 1]])
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (count, size, size))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "stack.nrrd"
        with NrrdSlabWriter(path, grid, np.uint8) as out:
            resample_sections([Generated(k) for k in range(count)], turns, grid=grid, out=out)
        written = path.stat().st_size
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(imports, peak, hwm_imports, high_water(), written)
""")


def memory(counts) -> None:
    print("\n## 3. Memory: N sections of 1024 x 1024 uint8 resampled slab by slab into NRRD "
          "(fresh subprocess each)\n")
    print("| sections | volume | file written | ru_maxrss after imports | ru_maxrss peak | VmHWM after "
          "imports | VmHWM peak | time |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for count in counts:
        code = _MEMORY_CHILD.format(root=str(ROOT), count=count)
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        elapsed = time.perf_counter() - t
        imports, peak, hwm_imports, hwm, written = (float(v) for v in out.stdout.split())
        print(f"| {count} | {count * 2**20 / 2**30:.2f} GiB | {written / 2**30:.2f} GiB | "
              f"{imports:.0f} MiB | {peak:.0f} MiB | {hwm_imports:.0f} MiB | {hwm:.0f} MiB | "
              f"{elapsed:.0f} s |")
    print("\ntarget: peak under 1.5 GB for 1000 sections; it does not grow with the count. Linux starts a "
          "child's ru_maxrss at its parent's peak, so this part runs first, from a lean parent; VmHWM "
          "(/proc/self/status) is the child's own peak.")


# ---- 5. Dice on the demo, with the transforms StackRegistration finds ------------------------

#: The demo's organs and their frog_tissues labels; "tissue" is every labelled voxel.
DEMO_ORGANS = {"tissue": None, "liver": 10, "heart": 6, "stomach": 15, "kidney": 8, "lung": 11}


class TrueMap:
    """A demo section's true map, exact: slide -> tissue frame is D^-1(T^-1(p)) (data/make_demo_images.py)."""

    def __init__(self, section: dict):
        self.section = section
        self.matrix = np.asarray(section["rigid_matrix"], dtype=float)

    def to_section(self, points):
        from make_demo_images import undeform

        back = np.linalg.solve(self.matrix, np.vstack([np.asarray(points, float).T, np.ones(len(points))]))
        return undeform(back[:2].T, self.section)

    def to_image(self, points):
        from make_demo_stack import deform

        return deform(np.asarray(points, float), self.section) @ self.matrix[:2, :2].T + self.matrix[:2, 2]


def _kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """3x3 rigid map of `source` (n, 2) onto `target` (n, 2), least squares."""
    a, b = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - a).T @ (target - b))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, d]) @ u.T
    m = np.eye(3)
    m[:2, :2], m[:2, 2] = rotation, b - rotation @ a
    return m


def _registered(sections, truth, faces):
    """The demo registered as ``sectiontps reconstruct`` does (nominal compression).

    Returns ``(rigid transforms, deformation-corrected transforms, seconds)``:
    the first as ``sectiontps reconstruct --images`` applies them (from the
    aligned stack and its table), the second through the pairwise splines
    too (:func:`sectiontps.resample.stack_transforms`, ``"deformation"``;
    None reference-free, where the placement fitted afterwards would take the
    compiled warp path away).
    """
    from concurrent.futures import ProcessPoolExecutor

    import pyvista as pv
    from vtkmodules.vtkCommonDataModel import vtkDataObject

    from sectiontps.app.reconstruction import _table_rows
    from sectiontps.filters import StackRegistration
    from sectiontps.filters.volume import aligned_transforms
    from sectiontps.resample import stack_transforms

    records = truth["sections"]
    factor = float(np.mean([s["compression"] for s in records]))
    filled = sorted((s for s in records if s["structures"]), key=lambda s: s["z"])
    reference = filled[(len(filled) - 1) // 2]
    direction = reference["cutting_direction_deg"] + (0.0 if faces is not None else reference["rotation_deg"])
    algorithm = StackRegistration()
    algorithm.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, "StructureName")
    algorithm.SetCompression(factor, direction)
    algorithm.SetInputDataObject(0, sections)
    if faces is not None:
        algorithm.SetInputDataObject(1, faces)
    t = time.perf_counter()
    with ProcessPoolExecutor(2) as executor:
        algorithm.SetExecutor(executor)
        algorithm.run_for_python()
    seconds = time.perf_counter() - t
    aligned = pv.wrap(algorithm.GetOutputDataObject(0))
    result = algorithm.result
    rigid_maps, _, _ = aligned_transforms(aligned, _table_rows(result.table()))
    bent, _ = stack_transforms(result, "deformation")
    if faces is not None:
        return rigid_maps, bent, seconds
    # reference-free: the stack's one free placement, fitted to the truth
    found = np.vstack([np.asarray(aligned[k].points)[:, :2] for k in range(aligned.n_blocks)])
    true = np.vstack([np.asarray(sections[k].point_data["TruePoints"])[:, :2]
                      for k in range(sections.n_blocks)])
    placement = _kabsch(found, true)
    return [placement @ m for m in rigid_maps], None, seconds


def demo_dice() -> None:
    import json

    import pyvista as pv
    from pyvista import examples

    from sectiontps.data import DEMO_STACK, DEMO_TRUTH
    from sectiontps.io.images import read_image_folder

    sys.path.insert(0, str(Path(DEMO_STACK).parent))
    truth = json.loads(Path(DEMO_TRUTH).read_text())
    records = truth["sections"]
    sections = pv.read(DEMO_STACK)
    faces = sections.copy()
    for k in range(faces.n_blocks):
        faces[k].points = np.asarray(sections[k].point_data["TruePoints"], dtype=float)
    frog = examples.load_frog_tissues()
    nx, ny, nz = frog.dimensions
    labels = np.asarray(frog.active_scalars).reshape(nz, ny, nx)[[s["slice"] for s in records]]
    images = read_image_folder(Path(DEMO_STACK).parent / "demo_images" / "labels")
    z = [s["z"] for s in records]
    cases = {
        "true transforms (mounting and cutting deformation undone, exact)": (
            [TrueMap(s) for s in records], 0.0),
        "true mounting only (rigid; the cutting deformation left)": (
            [np.linalg.inv(np.asarray(s["rigid_matrix"])) for s in records], 0.0),
    }
    modes = (("onto block faces (--references)", faces),
             ("reference-free (each onto its neighbour), after the best rigid placement", None))
    for label, references in modes:
        rigid_maps, bent, seconds = _registered(sections, truth, references)
        cases[f"StackRegistration {label}, nominal compression"] = (rigid_maps, seconds)
        if bent is not None:
            cases[f"StackRegistration {label}, deformation-corrected"] = (bent, seconds)
    print(f"\n## 5. Dice on the demo: its label images ({len(images)} sections) resampled (nearest) onto the "
          f"frog's own lattice ({nx} x {ny}, the {len(records)} section slices) and compared with it\n")
    print("| transforms | registration | " + " | ".join(DEMO_ORGANS) + " |")
    print("|---|---:|" + "---:|" * len(DEMO_ORGANS))
    for name, (transforms, seconds) in cases.items():
        volume = resample_sections(images, transforms, z, pixel_size=1.0, box=(0, nx - 1, 0, ny - 1),
                                   interpolation="nearest").volume
        dice = []
        for label in DEMO_ORGANS.values():
            a = labels > 0 if label is None else labels == label
            b = volume > 0 if label is None else volume == label
            dice.append(2 * np.count_nonzero(a & b) / (np.count_nonzero(a) + np.count_nonzero(b)))
        took = f"{seconds:.0f} s" if seconds else "-"
        print(f"| {name} | {took} | " + " | ".join(f"{d:.3f}" for d in dice) + " |")
    print("\ntarget: >= 0.95 onto block faces (issue 16); the true transforms give what interpolation alone "
          "loses. A rigid alignment cannot undo the cutting deformation (5-15 % compression, a bulge of "
          "2-5 px), which is what the nominal compression correction and the block faces are for.")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller stacks, fewer repeats")
    parser.add_argument("--full", action="store_true", help="also measure memory on 1000 sections")
    parser.add_argument("--only", choices=("memory", "accuracy", "speed", "dice"), help="run one part")
    args = parser.parse_args()
    print(f"# bench/images.py ({'quick' if args.quick else 'full' if args.full else 'default'} run)")
    parts = [args.only] if args.only else ["memory", "accuracy", "speed", "dice"]
    if "memory" in parts:  # first: the children's ru_maxrss starts at this process's peak
        memory([20, 60] if args.quick else [50, 200, 1000] if args.full else [50, 200])
    if "accuracy" in parts:
        accuracy(step=4 if args.quick else 1)
    if "speed" in parts:
        speed(count=4 if args.quick else 16, repeats=3 if args.quick else 5)
    if "dice" in parts:
        demo_dice()


if __name__ == "__main__":
    main()
