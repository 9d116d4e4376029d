"""Neighbouring frog sections matched under known misalignments, beside VTK's ICP (issue 17).

Run (from the repository root)::

    python bench/pairs.py              # every pair (a few minutes on 2 cores)
    python bench/pairs.py --step 4     # every 4th slice, for a quick look

Pairs: the outline of the body (the largest non-background component,
:func:`outlines.section_outline`) and of each organ on frog slice ``z``
(fixed) and ``z + 1`` (the neighbour), both from pyvista's
``frog_tissues.vti``; the neighbour is then mounted by a rigid motion drawn
by the benchmark and started at a random vertex. The truth is that
mounting (the neighbour itself counts as in place), and a match *fails*
when its map of the fixed section's centroid is more than 20 px from the
truth's or it turns more than 10 degrees off. Cases:

``aligned``
    No misalignment, default options: every pair turned more than 5
    degrees must be flagged.
``+-20 deg, prior 30``
    Turns uniform in +-20 degrees, shifts uniform in +-200 px, matched with
    ``max_rotation=30`` (ICPs started within 30 degrees).
``+-90 deg, no prior``
    Turns uniform in +-90 degrees, shifts in +-200 px, no prior.

Methods, on the same pairs: ``match_contours`` (ours, with its flags), its
rigid search alone (:func:`sectiontps.icp.rigid_search`, no flags), a plain
multi-start trimmed ICP (a Python loop over starts every 10 degrees,
centroids matched, the worst 20 % of closest points ignored, one direction),
and ``vtkIterativeClosestPointTransform`` (rigid, centroids matched first,
200 iterations). Then, for ours: how well each confidence (ambiguity,
residual, 1 - determinacy) separates right from wrong matches (area under
the ROC curve over every case), and the false-positive (good pairs flagged)
and false-negative (failures not flagged) rates of the flags as set.

``--ours-only`` runs only ``match_contours`` (to compare another checkout:
``PYTHONPATH=/other/checkout python bench/pairs.py --ours-only``).
Nothing here is asserted; tests live in ``tests/stack``.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from outlines import TISSUES, load_labels, section_outline  # noqa: E402

from sectiontps import RigidTransform  # noqa: E402
from sectiontps.contours import resample  # noqa: E402
from sectiontps.correspondence import match_contours  # noqa: E402

#: Organs traced (bench/stack.py's), and the fewest pixels on both slices of a pair.
ORGANS = ("liver", "stomach", "heart", "kidney", "lung", "intestine", "spleen")
MIN_AREA = 300
#: Failure thresholds of issue 17 ...
FAIL_DEG, FAIL_PX = 10.0, 20.0
#: ... and the turn an aligned pair may come back with unflagged.
ALIGNED_DEG = 5.0
#: Outlines of neighbouring slices that overlap less than this in place are not one structure
#: seen twice (the largest component is one leg on one slice and the other on the next, an organ
#: split): their "truth" means nothing, and they are reported on their own (bench/stack.py's rule).
SAME_OUTLINE = 0.5
#: The misalignments drawn (issue 17): (name, largest turn, largest shift per axis, max_rotation).
CASES = (
    ("aligned", 0.0, 0.0, None),
    ("+-20 deg, prior 30", 20.0, 200.0, 30.0),
    ("+-90 deg, no prior", 90.0, 200.0, None),
)
#: The plain ICP's starts, trimming and iterations (the project lead's baseline).
PLAIN_STEP_DEG, PLAIN_KEEP, PLAIN_ITERATIONS, PLAIN_SAMPLES = 10.0, 0.8, 50, 192
#: VTK ICP iterations (issue 17).
VTK_ITERATIONS = 200
SEED = 20261217


def _angle(a) -> np.ndarray:
    return np.abs((np.asarray(a, dtype=float) + 180.0) % 360.0 - 180.0)


@functools.cache
def _outline(tissue: str, z: int):
    try:
        return section_outline(tissue, z)
    except ValueError:
        return None


def overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of the regions of two closed outlines (on a half-pixel grid)."""
    from matplotlib.path import Path as Region

    lo = np.minimum(a.min(axis=0), b.min(axis=0)) - 1
    hi = np.maximum(a.max(axis=0), b.max(axis=0)) + 1
    axes = np.arange(lo[0], hi[0], 0.5), np.arange(lo[1], hi[1], 0.5)
    grid = np.stack(np.meshgrid(*axes), -1).reshape(-1, 2)
    in_a, in_b = Region(a).contains_points(grid), Region(b).contains_points(grid)
    return float((in_a & in_b).sum() / max((in_a | in_b).sum(), 1))


def frog_pairs(step: int) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """(tissue, z, fixed, neighbour) for every slice ``z`` (every ``step``-th) with both outlines."""
    labels = load_labels()
    out = []
    for tissue in ("body", *ORGANS):
        for z in range(0, len(labels) - 1, step):
            region = [labels[k] > 0 if tissue == "body" else labels[k] == TISSUES[tissue] for k in (z, z + 1)]
            if min(int(r.sum()) for r in region) < MIN_AREA:
                continue
            a, b = _outline(tissue, z), _outline(tissue, z + 1)
            if a is not None and b is not None:
                out.append((tissue, z, a, b))
    return out


def _errors(matrix: np.ndarray, mount: RigidTransform, centre: np.ndarray) -> tuple[float, float]:
    """Turn and centroid errors of a found 3 x 3 map (fixed -> moving) against the mounting."""
    truth = mount.matrix
    turn = np.degrees(np.arctan2(matrix[1, 0], matrix[0, 0]) - np.arctan2(truth[1, 0], truth[0, 0]))
    c = np.append(centre, 1.0)
    return float(_angle(turn)), float(np.hypot(*((matrix @ c) - (truth @ c))[:2]))


def _homogeneous(linear, translation) -> np.ndarray:
    out = np.eye(3)
    out[:2, :2], out[:2, 2] = linear, translation
    return out


def ours(fixed, moving, prior):
    corr = match_contours(fixed, moving, max_rotation=prior)
    confidence = {
        "ambiguity": corr.ambiguity,
        "residual": corr.residual,
        "1 - determinacy": 1.0 - getattr(corr, "determinacy", 1.0),
        "reasons": [r.split(":")[0].split(" ")[0] for r in corr.reasons],
    }
    return _homogeneous(corr.linear, corr.translation), corr.failed, confidence


def rigid_search_alone(fixed, moving, prior):
    from sectiontps.icp import rigid_search, sample_sections

    found = rigid_search(sample_sections([fixed], [moving]), max_rotation=prior)
    a, t = found.alpha[0], found.shift[0]
    return _homogeneous([[a.real, -a.imag], [a.imag, a.real]], [t.real, t.imag]), False, {}


def plain_icp(fixed, moving, prior):
    """Multi-start trimmed rigid ICP as one would write it: a loop over starts and iterations."""
    f, m = resample(fixed, PLAIN_SAMPLES), resample(moving, 4 * PLAIN_SAMPLES)
    tree = cKDTree(m)
    kept = int(PLAIN_KEEP * len(f))
    if prior is None:
        angles = np.arange(-180.0, 180.0, PLAIN_STEP_DEG)
    else:
        angles = PLAIN_STEP_DEG * np.arange(-(prior // PLAIN_STEP_DEG), prior // PLAIN_STEP_DEG + 1)
    best = (np.inf, None)
    for angle in angles:
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        rotation = np.array([[c, -s], [s, c]])
        shift = m.mean(axis=0) - rotation @ f.mean(axis=0)
        for _ in range(PLAIN_ITERATIONS):
            placed = f @ rotation.T + shift
            distance, index = tree.query(placed)
            keep = np.argsort(distance)[:kept]
            a, b = f[keep], m[index[keep]]
            ma, mb = a.mean(axis=0), b.mean(axis=0)
            u, _, vt = np.linalg.svd((b - mb).T @ (a - ma))
            d = np.sign(np.linalg.det(u @ vt))
            new = u @ np.diag([1.0, d]) @ vt
            new_shift = mb - new @ ma
            moved = np.abs(new - rotation).max() + np.abs(new_shift - shift).max() / 100.0
            rotation, shift = new, new_shift
            if moved < 1e-6:
                break
        distance, _ = tree.query(f @ rotation.T + shift)
        cost = float(np.mean(np.sort(distance)[:kept] ** 2))
        if cost < best[0]:
            best = (cost, _homogeneous(rotation, shift))
    return best[1], False, {}


def vtk_icp(fixed, moving, prior):
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk

    def polydata(points):
        p = vtk.vtkPoints()
        p.SetData(numpy_to_vtk(np.column_stack([points, np.zeros(len(points))]), deep=True))
        out = vtk.vtkPolyData()
        out.SetPoints(p)
        cells = vtk.vtkCellArray()  # the ICP's cell locator needs cells: one vertex per point
        cells.SetData(
            numpy_to_vtk(np.arange(len(points) + 1), deep=True, array_type=vtk.VTK_ID_TYPE),
            numpy_to_vtk(np.arange(len(points)), deep=True, array_type=vtk.VTK_ID_TYPE),
        )
        out.SetVerts(cells)
        return out

    icp = vtk.vtkIterativeClosestPointTransform()
    icp.SetSource(polydata(fixed))
    icp.SetTarget(polydata(moving))
    icp.GetLandmarkTransform().SetModeToRigidBody()
    icp.StartByMatchingCentroidsOn()
    icp.SetMaximumNumberOfIterations(VTK_ITERATIONS)
    icp.Modified()
    icp.Update()
    m = icp.GetMatrix()
    matrix = np.array([[m.GetElement(i, j) for j in (0, 1, 3)] for i in (0, 1, 3)])
    matrix[2] = [0, 0, 1]
    return matrix, False, {}


METHODS = {
    "ours (match_contours)": ours,
    "rigid search alone": rigid_search_alone,
    "plain multi-start ICP": plain_icp,
    "VTK ICP": vtk_icp,
}


def run(pairs, methods, rng) -> list[dict]:
    """Every case, every pair, every method: errors, flags, confidences and times."""
    rows = []
    same = {(tissue, z): overlap(fixed, neighbour) >= SAME_OUTLINE for tissue, z, fixed, neighbour in pairs}
    for case, turn, shift, prior in CASES:
        for tissue, z, fixed, neighbour in pairs:
            mount = RigidTransform(rng.uniform(-turn, turn), rng.uniform(-shift, shift, 2))
            moving = np.roll(mount(neighbour), int(rng.integers(len(neighbour))), axis=0)
            centre = fixed.mean(axis=0)
            for name in methods:
                t0 = time.perf_counter()
                matrix, flagged, confidence = METHODS[name](fixed, moving, prior)
                seconds = time.perf_counter() - t0
                rot, px = _errors(matrix, mount, centre)
                rows.append(
                    {
                        "case": case,
                        "kind": ("body" if tissue == "body" else "organ")
                        if same[tissue, z]
                        else "not the same outline",
                        "tissue": tissue,
                        "z": z,
                        "method": name,
                        "rotation_error": rot,
                        "shift_error": px,
                        "wrong": (rot > ALIGNED_DEG)
                        if case == "aligned"
                        else (rot > FAIL_DEG or px > FAIL_PX),
                        "flagged": bool(flagged),
                        "seconds": seconds,
                        **confidence,
                    }
                )
    return rows


def _table(rows) -> list[str]:
    lines = [
        "| case | outlines | method | pairs | failures | unflagged failures | good pairs flagged "
        "| median error (deg / px) | ms per pair |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case, *_ in CASES:
        for kind in ("body", "organ", "not the same outline"):
            for name in METHODS:
                sel = [r for r in rows if r["case"] == case and r["kind"] == kind and r["method"] == name]
                if not sel:
                    continue
                wrong = np.array([r["wrong"] for r in sel])
                flagged = np.array([r["flagged"] for r in sel])
                has_flags = name.startswith("ours")
                lines.append(
                    f"| {case} | {kind} | {name} | {len(sel)} | {100 * wrong.mean():.1f} % | "
                    + (f"{100 * (wrong & ~flagged).mean():.1f} %" if has_flags else "-")
                    + " | "
                    + (f"{100 * (~wrong & flagged).mean():.1f} %" if has_flags else "-")
                    + f" | {np.median([r['rotation_error'] for r in sel]):.2f} / "
                    f"{np.median([r['shift_error'] for r in sel]):.1f} | "
                    f"{1e3 * np.mean([r['seconds'] for r in sel]):.0f} |"
                )
    return lines


def auc(scores: np.ndarray, wrong: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` (higher: more likely wrong), Mann-Whitney with ties."""
    from scipy.stats import rankdata

    if wrong.all() or not wrong.any():
        return float("nan")
    ranks = rankdata(scores)
    n1, n0 = wrong.sum(), (~wrong).sum()
    return float((ranks[wrong].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def _roc(rows) -> list[str]:
    mine = [r for r in rows if r["method"].startswith("ours") and r["kind"] != "not the same outline"]
    if not mine:
        return []
    wrong = np.array([r["wrong"] for r in mine])
    flagged = np.array([r["flagged"] for r in mine])
    lines = [
        "",
        f"Confidences of ours over all {len(mine)} matches ({wrong.sum()} wrong): area under the ROC curve",
        "",
        "| confidence | AUC, all | AUC, body | AUC, organs | threshold with <= 1 % of pairs wrong "
        "unflagged | good pairs it flags |",
        "|---|---|---|---|---|---|",
    ]
    kinds = np.array([r["kind"] for r in mine])
    for key in ("ambiguity", "residual", "1 - determinacy"):
        if key not in mine[0]:
            continue
        score = np.array([r[key] for r in mine])
        cut, false_pos = _threshold(score, wrong)
        body, organ = kinds == "body", kinds == "organ"
        lines.append(
            f"| {key} | {auc(score, wrong):.3f} | {auc(score[body], wrong[body]):.3f} | "
            f"{auc(score[organ], wrong[organ]):.3f} | {cut:.3f} | {100 * false_pos:.1f} % |"
        )
    false_pos = (flagged & ~wrong).sum() / max((~wrong).sum(), 1)
    false_neg = (~flagged & wrong).sum() / max(wrong.sum(), 1)
    lines += [
        "",
        f"Flags as set: false positives (good pairs flagged) {100 * false_pos:.1f} % of good pairs, "
        f"false negatives (wrong pairs not flagged) {100 * false_neg:.1f} % of wrong pairs "
        f"({(~flagged & wrong).sum()} of {len(mine)} pairs).",
    ]
    return lines


def _threshold(score: np.ndarray, wrong: np.ndarray) -> tuple[float, float]:
    """The largest threshold (flag above it) leaving at most 1 % of all pairs wrong and unflagged."""
    for cut in np.sort(np.unique(score))[::-1]:
        if (wrong & (score <= cut)).sum() <= 0.01 * len(score):
            return float(cut), float((~wrong & (score > cut)).sum() / max((~wrong).sum(), 1))
    return float("nan"), float("nan")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=1, help="every n-th slice (default: all)")
    parser.add_argument("--ours-only", action="store_true", help="only match_contours")
    parser.add_argument("--organs", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--json", type=Path, help="also write every match here")
    args = parser.parse_args(argv)
    pairs = frog_pairs(args.step)
    if not args.organs:
        pairs = [p for p in pairs if p[0] == "body"]
    methods = ["ours (match_contours)"] if args.ours_only else list(METHODS)
    rows = run(pairs, methods, np.random.default_rng(SEED))
    print("\n".join(_table(rows) + _roc(rows)))
    if args.json:
        args.json.write_text(json.dumps(rows, default=str))
    bad = [r for r in rows if r["method"].startswith("ours") and r["wrong"] and not r["flagged"]]
    if bad:
        print("\nours, wrong and not flagged:")
        for r in bad:
            print(
                f"  {r['case']:20s} {r['tissue']:10s} z={r['z']:3d}  {r['rotation_error']:6.1f} deg "
                f"{r['shift_error']:6.1f} px"
            )


if __name__ == "__main__":
    main()
