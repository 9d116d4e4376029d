"""Stack reconstruction: correspondence failures, demo accuracy, end-to-end time, scaling.

Run (from the repository root)::

    python bench/stack.py            # everything (about a minute on 2 cores)
    python bench/stack.py --quick    # every 3rd frog slice for the correspondence part

1. Correspondences on real neighbouring frog sections (pyvista's
   ``frog_tissues.vti``, outlines from :mod:`outlines`): the outline of a
   tissue on slice ``z`` is the fixed contour, the outline on ``z + 1``
   moved by a random rigid transform (rotation uniform in [-180, 180]
   degrees, shift up to 100 px) the moving one. A pair *fails* when the
   recovered rotation is more than 10 degrees off the applied one. Reported
   for organ (viscera) outlines and whole-body outlines (all pairs, and
   ``same``: the pairs whose outlines overlap by at least half before the
   mounting, one structure seen twice rather than, say, the left kidney on
   one slice and the right one on the next), for the naive match
   (best cyclic start offset by least-squares residual,
   :func:`sectiontps.correspondence.cyclic_similarity_match`) and for
   :func:`sectiontps.correspondence.match_contours`, with how many failures
   its flags caught and how many good pairs it flagged, and how many fail
   where the outline itself favours the answer found (it overlaps the fixed
   outline at least as well as the best placement within 10 degrees of the
   truth, :func:`best_overlap`): no matcher that sees only the outlines
   can get those right. ``prior`` rows: the same pairs mounted by turns
   within 45 degrees and matched with ``max_rotation=90`` (the user knows
   the slides were laid the same way up). Then the same on
   the bundled demo's neighbouring sections (their true relative
   mountings): each structure's outline alone (the organs also with
   ``max_rotation=45``: every demo section is mounted within 20 degrees),
   and whole sections matched jointly (``demo joint``), as the stack
   matches them.
2. The bundled demo stack (``data/demo_stack.vtm``, ground truth in
   ``data/demo_truth.json``): per-section recovered misalignment relative to
   the reference section (rotation error, and the error of the recovered
   map at the section's centroid), for both drift modes, and the error of
   each trusted pairwise registration alone (section onto neighbour), next to the same
   pipeline run on the demo's *undeformed, perfectly aligned* points
   (``TruePoints``): what registering neighbours cannot do better than on
   this anatomy.
   Also with the known-compression correction (the demo's nominal
   values: mean factor, the block's cutting direction in the reference
   section's frame), which registers the stack twice. And ``demo onto
   block faces``: every section registered onto its own undeformed,
   unmounted outline (``TruePoints``, what a block-face photograph shows)
   with ``references=``, so nothing is composed; and with a block face on
   every 4th, 8th, 16th section only (the others registered onto their
   neighbours towards the nearest face).
3. End-to-end ``reconstruct`` time of the demo (alignment and implicit
   lofting; with drift control, and onto the block faces), and the
   alignment time of stacks of 49, 98 and 196 sections (the demo repeated
   along z), to show the cost grows linearly.

4. Lofted volumes (implicit) of the demo's structures over the volumes of
   the reference surfaces in ``data/demo_truth.json``, with and without the
   known-compression correction, for the reconstruction and for the
   perfectly aligned (still deformed) sections ``AlignedPoints``, which are
   in the block's frame and so are stretched along the block's direction;
   and for the reconstruction onto the block faces (their frame is the
   volume's, so its distances need no true mounting).

Nothing here is asserted; tests live in ``tests/stack``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from outlines import TISSUES, load_labels, section_outline  # noqa: E402

from sectiontps import RigidTransform  # noqa: E402
from sectiontps.contours import resample  # noqa: E402
from sectiontps.correspondence import (  # noqa: E402
    cyclic_similarity_match,
    match_contours,
    match_sections,
)
from sectiontps.stack import decompress, register_stack  # noqa: E402

ORGANS = ("liver", "stomach", "heart", "kidney", "lung", "intestine", "spleen")
MIN_AREA = 300  # pixels on both slices of a pair: smaller specks are not traced


def _angle(a: float) -> float:
    return abs((a + 180.0) % 360.0 - 180.0)


def frog_pairs(step: int):
    """(kind, fixed, moving outline before the random mounting) on neighbouring slices."""
    labels = load_labels()
    for tissue in ("body", *ORGANS):
        for z in range(0, len(labels) - 1, step):
            if tissue != "body":
                areas = [(labels[k] == TISSUES[tissue]).sum() for k in (z, z + 1)]
                if min(areas) < MIN_AREA:
                    continue
            elif min((labels[k] > 0).sum() for k in (z, z + 1)) < MIN_AREA:
                continue
            try:
                yield tissue, section_outline(tissue, z), section_outline(tissue, z + 1)
            except ValueError:
                continue


def overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of the regions of two closed outlines (on a half-pixel grid)."""
    from matplotlib.path import Path as Outline

    lo = np.minimum(a.min(axis=0), b.min(axis=0)) - 1
    hi = np.maximum(a.max(axis=0), b.max(axis=0)) + 1
    axes = (np.arange(lo[0], hi[0], 0.5), np.arange(lo[1], hi[1], 0.5))
    grid = np.stack(np.meshgrid(*axes), -1).reshape(-1, 2)
    in_a, in_b = Outline(a).contains_points(grid), Outline(b).contains_points(grid)
    return float((in_a & in_b).sum() / max((in_a | in_b).sum(), 1))


def best_overlap(fixed: np.ndarray, placed: np.ndarray, within_deg: float = 10.0) -> float:
    """The largest overlap with ``fixed`` of ``placed`` moved by a similarity turning at most 10 degrees.

    Nelder-Mead on (turn about the centroid, shift, log scale) from three
    turns (-8, 0, 8 degrees); used on the true placement of a failed pair's
    moving outline and on the placement found, polished the same way. The
    regions are rasterised (about 400 pixels across both, with PIL, which
    matplotlib depends on), so one overlap costs well under a millisecond.
    """
    from PIL import Image, ImageDraw
    from scipy.optimize import minimize

    lo = np.minimum(fixed.min(axis=0), placed.min(axis=0))
    span = float(np.max(np.maximum(fixed.max(axis=0), placed.max(axis=0)) - lo))
    lo, pixel = lo - 0.25 * span, 1.5 * span / 400
    size = (int(1.5 * span / pixel) + 2,) * 2

    def region(points):
        image = Image.new("1", size, 0)
        ImageDraw.Draw(image).polygon([tuple(q) for q in (points - lo) / pixel], fill=1)
        return np.asarray(image, dtype=bool)

    target, centre, limit = region(fixed), placed.mean(axis=0), np.radians(within_deg)

    def put(p):
        c, s = np.cos(p[0]), np.sin(p[0])
        return (placed - centre) @ np.array([[c, s], [-s, c]]) * np.exp(p[3]) + centre + p[1:3]

    def cost(p):
        if abs(p[0]) > limit:
            return 1.0
        other = region(put(p))
        return -float((target & other).sum() / max((target | other).sum(), 1))

    best = -cost(np.zeros(4))
    for a in np.radians([-8.0, 0.0, 8.0]):
        step = 0.02 * span
        simplex = np.array(
            [[a, 0, 0, 0], [a + 0.05, 0, 0, 0], [a, step, 0, 0], [a, 0, step, 0], [a, 0, 0, 0.05]]
        )
        options = {"initial_simplex": simplex, "maxiter": 300}
        best = max(best, -float(minimize(cost, simplex[0], method="Nelder-Mead", options=options).fun))
    return best


#: Outlines of neighbouring slices that overlap less than this (before the mounting) are not
#: one structure seen twice: the tracer's longest loop is the left kidney on one slice and the
#: right on the next, or a lobe that split off.
SAME_OUTLINE = 0.5


#: The mounting prior of the ``prior`` rows: turns drawn within 45 degrees, matched with
#: ``max_rotation`` 90 (slides laid the same way up, to within a quarter turn).
PRIOR_TURN, PRIOR_LIMIT = 45.0, 90.0


def _outline_favours(fixed, neighbour, moving, corr) -> bool:
    """The placement found overlaps ``fixed`` at least as well as any within 10 degrees of the truth."""
    found = (moving - corr.translation) @ np.linalg.inv(corr.linear).T
    return best_overlap(fixed, found) >= best_overlap(fixed, neighbour)


def correspondence_failures(step: int, rng) -> dict:
    rows = {"organ": [], "body": [], "organ prior": [], "body prior": []}
    near_rng = np.random.default_rng(20261213)  # its own: the other rows' mounts stay as they were
    for tissue, fixed, neighbour in frog_pairs(step):
        kind = "body" if tissue == "body" else "organ"
        same = overlap(fixed, neighbour)
        mount = RigidTransform(rng.uniform(-180, 180), rng.uniform(-100, 100, 2))
        roll = int(rng.integers(len(neighbour)))
        # the same pair mounted within the prior's turn, matched with max_rotation
        near = RigidTransform(near_rng.uniform(-PRIOR_TURN, PRIOR_TURN), mount.translation)
        for key, turn, options in ((kind, mount, {}), (f"{kind} prior", near, {"max_rotation": PRIOR_LIMIT})):
            moving = np.roll(turn(neighbour), roll, axis=0)
            naive = cyclic_similarity_match(resample(fixed, 128), resample(moving, 128))
            t0 = time.perf_counter()
            ours = match_contours(fixed, moving, **options)
            elapsed = time.perf_counter() - t0
            error = _angle(ours.rotation_deg - turn.angle_deg)
            rows[key].append(
                (
                    _angle(naive.rotation_deg - turn.angle_deg),
                    error,
                    ours.failed,
                    elapsed,
                    same,
                    # a failure: does the outline itself favour the answer found?
                    error > 10 and _outline_favours(fixed, neighbour, moving, ours),
                )
            )
    out = {}
    for kind, values in rows.items():
        v = np.array(values, dtype=float)
        for subset, keep in (("", np.ones(len(v), dtype=bool)), (" same", v[:, 4] >= SAME_OUTLINE)):
            w = v[keep]
            naive_bad, bad, flagged = w[:, 0] > 10, w[:, 1] > 10, w[:, 2] > 0
            out[kind + subset] = {
                "pairs": len(w),
                "naive_failures": float(naive_bad.mean()),
                "failures": float(bad.mean()),
                "undetected_failures": float((bad & ~flagged).mean()),
                "flagged_good_pairs": float((~bad & flagged).mean()),
                "median_error_deg": float(np.median(w[:, 1])),
                "ms_per_pair": 1e3 * float(np.mean(w[:, 3])),
                "failures_outline_favours": float((bad & (w[:, 5] > 0)).mean()),
                "undetected_outline_favours": float((bad & ~flagged & (w[:, 5] > 0)).mean()),
            }
    return out


#: ``max_rotation`` of the ``demo organ prior`` row: the demo mounts every section within
#: 20 degrees, so neighbours are within 40 of each other.
DEMO_PRIOR_LIMIT = 45.0


def demo_correspondence_failures() -> dict:
    """Failures on the demo's neighbouring sections: each outline alone, and whole sections.

    Every structure present once in both of two neighbouring sections is
    matched alone (:func:`match_contours`), the organs also with
    ``max_rotation=45`` (``demo organ prior``: each demo section is mounted
    within 20 degrees); every pair of neighbours is also matched jointly
    (:func:`match_sections`, as the stack does). The applied rotation is the
    demo's true relative mounting.
    """
    sections, mounts = demo_sections()
    rows = {"demo organ": [], "demo organ prior": [], "demo body": [], "demo joint": []}
    for k in range(len(sections) - 1):
        fixed, moving = sections[k][1], sections[k + 1][1]
        ideal = mounts[k + 1] @ np.linalg.inv(mounts[k])
        turn = np.degrees(np.arctan2(ideal[1, 0], ideal[0, 0]))
        names_f, names_m = [n for n, _ in fixed], [n for n, _ in moving]
        for name in sorted(set(names_f) & set(names_m)):
            if names_f.count(name) == names_m.count(name) == 1:
                match = match_contours(dict(fixed)[name], dict(moving)[name])
                kind = "demo body" if name == "body" else "demo organ"
                rows[kind].append((_angle(match.rotation_deg - turn), match.failed))
                if kind == "demo organ":  # the demo's mountings: each within 20 degrees
                    match = match_contours(
                        dict(fixed)[name], dict(moving)[name], max_rotation=DEMO_PRIOR_LIMIT
                    )
                    rows["demo organ prior"].append((_angle(match.rotation_deg - turn), match.failed))
        match = match_sections(fixed, moving)
        rows["demo joint"].append((_angle(match.rotation_deg - turn), match.failed))
    out = {}
    for kind, values in rows.items():
        v = np.array(values, dtype=float)
        bad, flagged = v[:, 0] > 10, v[:, 1] > 0
        out[kind] = {
            "pairs": len(v),
            "failures": float(bad.mean()),
            "undetected_failures": float((bad & ~flagged).mean()),
            "flagged_good_pairs": float((~bad & flagged).mean()),
            "median_error_deg": float(np.median(v[:, 0])),
        }
    return out


def demo_sections(array: str | None = None):
    """The demo stack as (z, [(name, points)]) with stored (or truth) coordinates."""
    import pyvista as pv

    blocks = pv.read(ROOT / "data" / "demo_stack.vtm")
    out, mounts = [], []
    for block in blocks:
        points = np.asarray(block.points if array is None else block.point_data[array])
        names = block.cell_data["StructureName"]
        structures, lines, i, c = [], np.asarray(block.lines), 0, 0
        while i < len(lines):
            n = lines[i]
            ids = lines[i + 1 : i + 1 + n]
            ids = ids[:-1] if ids[0] == ids[-1] else ids
            structures.append((str(names[c]), points[ids, :2]))
            i, c = i + n + 1, c + 1
        out.append((float(block.field_data["SectionZ"][0]), structures))
        m = np.asarray(block.field_data["TrueRigidMatrix"]).reshape(4, 4)
        mounts.append(np.array([[*m[0, :2], m[0, 3]], [*m[1, :2], m[1, 3]], [0, 0, 1]]))
    return out, mounts


def stack_errors(result, mounts) -> tuple[np.ndarray, np.ndarray]:
    """Rotation error and centroid error of every section relative to the reference."""
    ref = result.sections[result.reference].index
    # the identity without references; with them, the reference section's own placement
    back = np.linalg.inv(result.transforms[result.reference].matrix)
    rot, shift = [], []
    for k, section in enumerate(result.sections):
        ideal = mounts[ref] @ np.linalg.inv(mounts[section.index])
        got = back @ result.transforms[k].matrix
        angle = np.arctan2(got[1, 0], got[0, 0]) - np.arctan2(ideal[1, 0], ideal[0, 0])
        rot.append(_angle(np.degrees(angle)))
        c = np.append(np.vstack([p for _, p in section.structures]).mean(axis=0), 1.0)
        shift.append(float(np.hypot(*((got @ c) - (ideal @ c))[:2])))
    return np.array(rot), np.array(shift)


def step_errors(result, mounts) -> tuple[np.ndarray, np.ndarray]:
    """Errors of each trusted pairwise registration (section onto its neighbour or block face).

    Measured at the centroid of the fixed section's matched points. Trusted:
    composed into the stack (a pair whose turn or shift the outlines do not
    fix is kept at the prior, not composed, however it fits).
    """
    rot, shift = [], []
    for k, step in enumerate(result.steps):
        if step is None or not step.composable:
            continue
        ideal = mounts[result.sections[k].index]
        if result.neighbours[k] >= 0:  # else onto its block face, in the truth's frame
            ideal = ideal @ np.linalg.inv(mounts[result.sections[result.neighbours[k]].index])
        got = step.registration.rigid.matrix
        angle = np.arctan2(got[1, 0], got[0, 0]) - np.arctan2(ideal[1, 0], ideal[0, 0])
        rot.append(_angle(np.degrees(angle)))
        c = np.append(step.correspondence.fixed.mean(axis=0), 1.0)
        shift.append(float(np.hypot(*((got @ c) - (ideal @ c))[:2])))
    return np.array(rot), np.array(shift)


def nominal_compression(frame: str = "reference") -> tuple[float, float]:
    """The demo's compression as a user would enter it: the mean factor and the cutting direction.

    The direction is the block's (``frame="block"``) or, as ``register_stack``
    wants it, the block's turned by the mounting rotation of the reference
    section (the middle one: every demo section has contours), whose frame
    the aligned stack is in (stored = T(D(true)), T turning by rotation_deg).
    """
    sections = json.loads((ROOT / "data" / "demo_truth.json").read_text())["sections"]
    factor = float(np.mean([s["compression"] for s in sections]))
    ref = sections[(len(sections) - 1) // 2]
    turn = float(ref["rotation_deg"]) if frame == "reference" else 0.0
    return factor, float(ref["cutting_direction_deg"]) + turn


def demo_accuracy() -> list[dict]:
    stored, mounts = demo_sections()
    truth, _ = demo_sections("TruePoints")
    identity = [np.eye(3)] * len(mounts)
    rows = []
    for drift in ("none", "trend"):
        cases = [
            ("demo", stored, mounts, None, None),
            ("demo, compression undone", stored, mounts, nominal_compression(), None),
            ("aligned truth (floor)", truth, identity, None, None),
        ]
        if drift == "none":  # onto the block faces nothing drifts
            cases.append(("demo onto block faces", stored, mounts, None, truth))
            for every in (4, 8, 16):  # the sections between chained to the nearest face
                cases.append((f"block faces every {every}th", stored, mounts, None, truth[::every]))
        for label, sections, reference, compression, faces in cases:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = register_stack(
                    sections, drift=drift, compression=compression, references=faces
                )
            rot, shift = stack_errors(result, reference)
            step_rot, step_shift = step_errors(result, reference)
            rows.append(
                {
                    "pair_median_rotation_error_deg": float(np.median(step_rot)),
                    "pair_median_translation_error_px": float(np.median(step_shift)),
                    "pair_mean_translation_error_px": float(np.mean(step_shift)),
                    "trusted_pairs": len(step_shift),
                    "stack": label,
                    "drift": drift,
                    "median_rotation_error_deg": float(np.median(rot)),
                    "max_rotation_error_deg": float(rot.max()),
                    "median_translation_error_px": float(np.median(shift)),
                    "max_translation_error_px": float(shift.max()),
                    "flagged_sections": len(result.failed),
                }
            )
    return rows


def _median_bound(d: np.ndarray) -> float:
    """The largest ``x`` with ``sum min(1, 2 x / d) <= len(d) / 2`` (bisection)."""
    lo, hi = 0.0, float(d.max())
    for _ in range(60):
        x = (lo + hi) / 2
        if np.sum(np.minimum(1.0, 2 * x / np.maximum(d, 1e-300))) <= len(d) / 2:
            lo = x
        else:
            hi = x
    return lo


def identifiability_floor() -> list[dict]:
    """The slow part of the demo's own mounting errors, which no method can tell from anatomy.

    Let ``D`` be the smooth curve through the true relative mountings (the
    smoother ``drift="trend"`` uses, Gaussian-weighted local quadratic, at a
    width of 5 and of 12 section spacings), relative to the reference. A frog
    whose sections were turned and shifted by ``D`` along z (a gentle twist
    and bend), mounted with the errors less ``D``, gives exactly the same
    sections, so any method returns the same transforms for both frogs. Its
    errors on the two add up to at least ``|D|`` on every section: on one of
    them its mean error is at least half the mean of ``|D|`` (``half``).

    The median, over the frogs bent by ``t D`` (``0 <= t <= 1``): section
    ``k``'s error is under ``x`` only for ``t`` in a range of length
    ``2 x / |D_k|``; if every ``t`` had a median error under ``x``, more than
    half the sections would be under it at every ``t``, so
    ``sum_k min(1, 2 x / |D_k|) > n / 2``. The largest ``x`` for which that
    sum is at most ``n / 2`` (``median_bound``) is a median error that any
    method reaches or exceeds on one of those frogs.
    """
    from sectiontps.drift import DRIFT_SIGMA_SECTIONS, _local_quadratic

    sections, mounts = demo_sections()
    ref = (len(sections) - 1) // 2
    centre = np.mean([np.vstack([p for _, p in s]).mean(axis=0) for _, s in sections], axis=0)
    relative = [mounts[ref] @ np.linalg.inv(m) for m in mounts]
    phi = np.unwrap([np.arctan2(m[1, 0], m[0, 0]) for m in relative])
    shift = np.array([(m @ np.append(centre, 1.0))[:2] - centre for m in relative])
    values = np.column_stack([phi, shift])
    zs = np.array([z for z, _ in sections])
    spacing = float(np.median(np.diff(zs)))
    rows = []
    for width in (DRIFT_SIGMA_SECTIONS, 12.0):
        smooth, _ = _local_quadratic(zs, values, width * spacing, np.ones(len(zs)))
        d = smooth - smooth[ref]
        rot, move = np.degrees(np.abs(d[:, 0])), np.hypot(d[:, 1], d[:, 2])
        rows.append(
            {
                "width_sections": width,
                "mean_rotation_deg": float(rot.mean()),
                "mean_translation_px": float(move.mean()),
                "half_rotation_deg": float(rot.mean() / 2),
                "half_translation_px": float(move.mean() / 2),
                "median_rotation_deg": float(np.median(rot)),
                "median_translation_px": float(np.median(move)),
                "median_bound_rotation_deg": _median_bound(rot),
                "median_bound_translation_px": _median_bound(move),
            }
        )
    return rows


def demo_block_faces(stack):
    """The demo's sections as their block faces showed them: ``TruePoints`` (undeformed, unmounted)."""
    import pyvista as pv

    faces = pv.MultiBlock()
    for i in range(stack.n_blocks):
        face = stack[i].copy()
        face.points = np.asarray(face.point_data["TruePoints"], dtype=float)
        faces.append(face, stack.get_block_name(i))
    return faces


def end_to_end() -> list[dict]:
    import pyvista as pv

    from sectiontps.filters.stack import reconstruct

    stack = pv.read(ROOT / "data" / "demo_stack.vtm")
    rows = []
    for label, options in (
        ("drift='trend'", {"drift": "trend"}),
        ("references=block faces", {"references": demo_block_faces(stack)}),
    ):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            aligned, surface, table = reconstruct(stack, **options)
        rows.append(
            {
                "run": label,
                "sections": aligned.n_blocks,
                "seconds": time.perf_counter() - t0,
                "surface_cells": surface.n_cells,
                "flagged": int(np.sum(table["Failed"])),
            }
        )
    return rows


def reference_surfaces() -> dict:
    """The ground-truth surface of every demo structure, from the full label volume."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_demo_stack", ROOT / "data" / "make_demo_stack.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    labels, spacing = script.load_labels()
    masks = script.structure_masks(labels)
    return {name: script.reference_surface(mask, spacing) for name, mask in masks.items()}


def surface_distances(surface, references, to_volume=None) -> dict:
    """Mean distance (both ways, averaged) of each lofted structure to its reference, voxels.

    ``to_volume`` (3x3, in-plane) maps the surface into the volume frame first.
    """
    surface = surface.copy()
    if to_volume is not None:
        points = np.asarray(surface.points, dtype=float).copy()
        points[:, :2] = points[:, :2] @ to_volume[:2, :2].T + to_volume[:2, 2]
        surface.points = points
    names = [str(n) for n in surface.field_data["StructureName"]]
    ids = np.asarray(surface.cell_data["StructureId"])
    out = {}
    for name, reference in references.items():
        part = surface.extract_cells(np.flatnonzero(ids == names.index(name)))
        part = part.extract_surface(algorithm="dataset_surface")
        there = np.abs(part.compute_implicit_distance(reference)["implicit_distance"]).mean()
        back = np.abs(reference.compute_implicit_distance(part)["implicit_distance"]).mean()
        out[name] = float((there + back) / 2)
    return out


def demo_volumes() -> list[dict]:
    """Lofted / reference volume per structure, with and without the compression undone.

    With the compression undone, also the mean distance of each lofted
    surface to the reference surface (the reconstruction, in the reference
    section's frame, is taken back into the volume's by the inverse of that
    section's true mounting).
    """
    import pyvista as pv

    from sectiontps.filters.loft import loft_sections
    from sectiontps.filters.stack import reconstruct

    truth = json.loads((ROOT / "data" / "demo_truth.json").read_text())
    stack = pv.read(ROOT / "data" / "demo_stack.vtm")
    nominal, block = nominal_compression(), nominal_compression("block")
    _, mounts = demo_sections()
    references = reference_surfaces()
    faces = demo_block_faces(stack)

    def ratios(surface) -> dict:
        names = [str(n) for n in surface.field_data["StructureName"]]
        volumes = dict(zip(names, map(float, surface.field_data["Volume"]), strict=True))
        return {n: volumes[n] / r["volume"] for n, r in truth["reference_surfaces"].items()}

    def perfectly_aligned(compression):
        out = pv.MultiBlock()
        for i in range(stack.n_blocks):
            block = stack[i].copy()
            points = np.asarray(block.point_data["AlignedPoints"], dtype=float).copy()
            if compression is not None:
                points[:, :2] = decompress(points[:, :2], *compression, points[:, :2].mean(axis=0))
            block.points = points
            out.append(block, stack.get_block_name(i))
        return out

    rows = []
    for compression, in_block in ((None, None), (nominal, block)):
        for drift in ("none", "trend"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, surface, table = reconstruct(stack, compression=compression, drift=drift)
            done = "undone" if compression else "kept"
            row = {"stack": f"reconstructed, drift {drift}", "compression": done, **ratios(surface)}
            if compression is not None:
                ref = next(k for k, f in enumerate(table["Flags"]) if "reference" in str(f))
                row["distance"] = surface_distances(surface, references, np.linalg.inv(mounts[ref]))
            rows.append(row)
        if compression is not None:  # in the block faces' frame: the volume's
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, surface, _ = reconstruct(stack, compression=block, references=faces)
            row = {"stack": "onto block faces", "compression": done, **ratios(surface)}
            row["distance"] = surface_distances(surface, references)
            rows.append(row)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ideal = loft_sections(perfectly_aligned(in_block))
        row = {"stack": "perfectly aligned", "compression": done, **ratios(ideal)}
        if compression is not None:
            row["distance"] = surface_distances(ideal, references)
        rows.append(row)
    return rows


def scaling() -> list[dict]:
    stored, _ = demo_sections()
    span = stored[-1][0] - stored[0][0] + 3.0
    rows = []
    for repeat in (1, 2, 4):
        sections = [(z + r * span, s) for r in range(repeat) for z, s in stored]
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            register_stack(sections)
        seconds = time.perf_counter() - t0
        rows.append({"sections": len(sections), "seconds": seconds})
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every 3rd frog slice")
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(20261212)
    report = {}

    print("1. correspondences on neighbouring frog sections (failure: > 10 degrees off)")
    report["correspondence"] = correspondence_failures(3 if args.quick else 1, rng)
    for kind, r in report["correspondence"].items():
        ratio = r["naive_failures"] / r["failures"] if r["failures"] else float("inf")
        print(
            f"   {kind:16s} {r['pairs']:4d} pairs: failures naive "
            f"{100 * r['naive_failures']:5.1f} %,"
            f" match_contours {100 * r['failures']:5.1f} % ({ratio:.1f}x fewer),"
            f" undetected {100 * r['undetected_failures']:4.1f} %,"
            f" good pairs flagged {100 * r['flagged_good_pairs']:4.1f} %,"
            f" median error {r['median_error_deg']:.2f} deg, {r['ms_per_pair']:.0f} ms/pair"
        )
        print(
            f"   {'':16s} failures where the answer found overlaps the fixed outline at least"
            f" as well as any within 10 deg of the truth: {100 * r['failures_outline_favours']:4.1f}"
            f" % ({100 * r['undetected_outline_favours']:4.1f} % undetected)"
        )

    report["demo_correspondence"] = demo_correspondence_failures()
    for kind, r in report["demo_correspondence"].items():
        print(
            f"   {kind:16s} {r['pairs']:4d} pairs: failures {100 * r['failures']:5.1f} %,"
            f" undetected {100 * r['undetected_failures']:4.1f} %,"
            f" good pairs flagged {100 * r['flagged_good_pairs']:4.1f} %,"
            f" median error {r['median_error_deg']:.2f} deg"
        )

    print("2. demo stack, recovered misalignment relative to the reference section")
    report["demo"] = demo_accuracy()
    for r in report["demo"]:
        print(
            f"   {r['stack']:22s} drift={r['drift']:5s}: rotation median "
            f"{r['median_rotation_error_deg']:5.2f} max {r['max_rotation_error_deg']:6.1f} deg,"
            f" translation median {r['median_translation_error_px']:5.1f}"
            f" max {r['max_translation_error_px']:6.1f} px, flagged {r['flagged_sections']};"
            f" trusted pairs alone: median {r['pair_median_rotation_error_deg']:.2f} deg,"
            f" {r['pair_median_translation_error_px']:.2f} px (mean"
            f" {r['pair_mean_translation_error_px']:.2f} px, {r['trusted_pairs']} pairs)"
        )

    report["floor"] = identifiability_floor()
    for r in report["floor"]:
        print(
            f"   slow part of the true mountings (width {r['width_sections']:g} sections): mean"
            f" {r['mean_rotation_deg']:.2f} deg, {r['mean_translation_px']:.2f} px (median"
            f" {r['median_rotation_deg']:.2f} deg, {r['median_translation_px']:.2f} px); so on it or on"
            f" the frog bent by it any method's mean error is at least {r['half_rotation_deg']:.2f}"
            f" deg, {r['half_translation_px']:.2f} px; on one bent by t D (0 <= t <= 1) its median"
            f" error at least {r['median_bound_rotation_deg']:.2f} deg,"
            f" {r['median_bound_translation_px']:.2f} px"
        )

    print("3. time")
    report["end_to_end"] = end_to_end()
    for e2e in report["end_to_end"]:
        print(
            f"   reconstruct(demo, {e2e['run']}) with implicit lofting: {e2e['seconds']:.1f} s "
            f"for {e2e['sections']} sections (target < 15 s)"
        )
    report["scaling"] = rows = scaling()
    base = rows[0]["seconds"] / rows[0]["sections"]
    for r in rows:
        per = r["seconds"] / r["sections"]
        print(
            f"   register_stack, {r['sections']:4d} sections: {r['seconds']:6.2f} s "
            f"({1e3 * per:.0f} ms/section, x{per / base:.2f} of the 49-section rate)"
        )
    factor, direction = nominal_compression()
    print(
        f"4. demo, lofted / reference volume (compression {factor:.4f} along {direction:.2f} deg "
        f"in the reference frame, {nominal_compression('block')[1]:.2f} deg in the block's)"
    )
    report["volumes"] = demo_volumes()
    meta = ("stack", "compression", "distance")
    for r in report["volumes"]:
        ratios = [v for k, v in r.items() if k not in meta]
        organs = [v for k, v in r.items() if k not in (*meta, "body")]
        print(
            f"   {r['stack']:26s} compression {r['compression']:6s}: "
            + " ".join(f"{k} {v:.3f}" for k, v in r.items() if k not in meta)
            + f"; organs mean {np.mean(organs):.3f}, worst |1 - ratio| "
            f"{np.max(np.abs(1 - np.array(ratios))):.3f}"
        )
        if "distance" in r:
            print(
                f"   {'':26s} mean distance to the reference surface, voxels: "
                + " ".join(f"{k} {v:.2f}" for k, v in r["distance"].items())
            )
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
