"""Real series: every series in ../shared/datasets imported, aligned three ways, scored.

Run (from the repository root)::

    python bench/series.py [--datasets ../shared/datasets] [--quick | --only-timing]

For every RECONSTRUCT ``.ser`` and PyReconstruct ``.jser`` there (plus a
copy of each ``.jser`` in the older file-name-mapping layout, made here):

1. **import**: it reads, sections, traces, structures.
2. **stored** (``alignment="stored"``): the aligned output against the
   series' own aligned traces (``Section.transformed_traces``), the largest
   distance relative to the object size (the diagonal of the aligned
   traces' bounding box); lofted volume over the Cavalieri volume (sum of
   trace areas times section thickness) for every structure traced on at
   least 3 sections.
3. **auto** and **refine**: each section's change from its stored
   alignment (the turn of its nearest rotation, the stored alignment may
   scale and shear; and the move of its centroid relative to the object
   size) after taking out the change of the reference section (the
   aligned frame of ``auto`` is the reference section's, not the series',
   unless the table's ``Frame`` says it kept the input's); ``refine`` is
   scored as it is (its frame is the series'). Reported:
   median rotation and translation change, the sections more than 10
   degrees off and how many of them are not flagged. Beside ``auto``: the
   same change for the least-squares similarity that maps each section's
   traces straight onto their stored places in the reference section's frame
   (:func:`similarity_floor`). Where the stored alignment is not a
   similarity (it scales one axis, or shears), no similarity reproduces it,
   and that one, the best a rigid part plus one scale can do section by
   section, shows how far from it a similarity must be.
4. The time of ``sectiontps reconstruct`` (pictures included) on a
   synthetic series of 200 sections and 10 structures written as a
   RECONSTRUCT series: wall-clock and CPU seconds (user + system of the
   command and its worker processes; on a shared machine the wall clock
   grows with the others' load, printed beside it, the CPU time much less).
   ``--only-timing`` runs only this.

Nothing here is asserted; the tests that hold these figures are in
``tests/stack/test_series_alignment.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sectiontps.contours import area_centroid, signed_area  # noqa: E402
from sectiontps.filters.stack import reconstruct  # noqa: E402
from sectiontps.filters.stack_files import read_series, series_to_stack  # noqa: E402

TOLERANCE_DEG = 10.0


def series_files(folder: Path) -> list[Path]:
    return sorted([*folder.rglob("*.ser"), *folder.rglob("*.jser")])


def object_size(series) -> float:
    points = np.vstack([t.points for s in series.sections for t in s.transformed_traces()])
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def cavalieri(series) -> dict[str, tuple[float, int]]:
    """Per structure: sum of trace areas x section thickness (stored frame), and its section count."""
    out: dict[str, list] = {}
    for s in series.sections:
        seen = set()
        for t in s.transformed_traces():
            if not t.closed:
                continue
            entry = out.setdefault(t.name, [0.0, 0])
            entry[0] += abs(signed_area(t.points)) * s.thickness
            seen.add(t.name)
        for name in seen:
            out[name][1] += 1
    return {k: (v[0], v[1]) for k, v in out.items()}


def stored_error(series, aligned) -> float:
    """Largest distance between our aligned points and the series' own aligned traces, over the size."""
    worst = 0.0
    for block, section in zip(aligned, series.sections, strict=True):
        traces = section.transformed_traces()
        if not traces or block is None or block.n_cells == 0:
            continue
        ours = np.asarray(block.points)[:, :2]
        theirs = np.vstack([t.points for t in traces])
        worst = max(worst, float(np.abs(ours - theirs).max()))
    return worst / object_size(series)


def changes(series, aligned, table, rereference: bool):
    """Per section with traces: (rotation change deg, translation change / size, flagged)."""
    size = object_size(series)
    rows = []
    for k, (block, section) in enumerate(zip(aligned, series.sections, strict=True)):
        traces = section.transformed_traces()
        if not traces or block is None or block.n_cells == 0:
            continue
        m = np.asarray(block.field_data["AlignedMatrix"], float).reshape(4, 4)
        affine = np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0, 0, 1.0]])
        change = affine @ np.linalg.inv(section.transform)  # stored frame -> ours
        centre = np.mean([area_centroid(t.points) for t in traces], axis=0)
        rows.append((k, change, centre, str(table["Flags"][k])))
    if rereference and rows:
        ref = next((r for r in rows if "reference" in r[3]), rows[len(rows) // 2])
        undo = np.linalg.inv(ref[1])
        rows = [(k, undo @ c, centre, flags) for k, c, centre, flags in rows]
    out = []
    for _, change, centre, flags in rows:
        # the turn of the nearest rotation (polar decomposition): a stored alignment may scale and shear
        turn = abs(np.degrees(np.arctan2(change[1, 0] - change[0, 1], change[0, 0] + change[1, 1])))
        moved = change[:2, :2] @ centre + change[:2, 2] - centre
        flagged = any(f in flags for f in ("failed", "ambiguous", "jump", "rotation-undetermined"))
        out.append((turn, float(np.linalg.norm(moved)) / size, flagged))
    return out


def similarity_floor(series, table) -> tuple[float, float]:
    """Largest change from stored (degrees, share of the size) of the best similarity per section.

    The similarity fitted by least squares from a section's traces in its own
    frame to their stored places in the reference section's frame (the
    aligned frame of ``auto``), scored as :func:`changes` scores ours.
    """
    size = object_size(series)
    rows = [str(f) for f in table["Flags"]]
    k_ref = next((k for k, f in enumerate(rows) if "reference" in f), len(rows) // 2)
    to_reference = np.linalg.inv(series.sections[k_ref].transform)
    turns, shifts = [0.0], [0.0]
    for section in series.sections:
        traces = section.transformed_traces()
        if not traces:
            continue
        stored = np.vstack([t.points for t in traces])
        own = _apply(np.linalg.inv(section.transform), stored)
        target = _apply(to_reference, stored)
        a, b = own[:, 0] + 1j * own[:, 1], target[:, 0] + 1j * target[:, 1]
        alpha = np.vdot(a - a.mean(), b - b.mean()) / np.vdot(a - a.mean(), a - a.mean())
        t = b.mean() - alpha * a.mean()
        fit = np.array([[alpha.real, -alpha.imag, t.real], [alpha.imag, alpha.real, t.imag], [0, 0, 1.0]])
        change = series.sections[k_ref].transform @ fit @ np.linalg.inv(section.transform)
        centre = np.mean([area_centroid(t.points) for t in traces], axis=0)
        turns.append(abs(np.degrees(np.arctan2(change[1, 0] - change[0, 1], change[0, 0] + change[1, 1]))))
        shifts.append(float(np.linalg.norm(change[:2, :2] @ centre + change[:2, 2] - centre)) / size)
    return max(turns), max(shifts)


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:2, :2].T + matrix[:2, 2]


def score(path: Path) -> list[str]:
    lines = []
    series = read_series(path)
    n_traces = sum(len(s.traces) for s in series.sections)
    lines.append(
        f"| {path.name} | import | {len(series.sections)} sections, {n_traces} traces, "
        f"{len(series.trace_names())} structures |"
    )
    stack = series_to_stack(series)
    for alignment in ("stored", "auto", "refine"):
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                aligned, surface, table = reconstruct(stack, alignment=alignment)
            except ValueError as exc:
                lines.append(f"| {path.name} | {alignment} | failed: {exc} |")
                continue
        took = time.perf_counter() - start
        if alignment == "stored":
            error = stored_error(series, aligned)
            truth = cavalieri(series)
            names = [str(n) for n in surface.field_data.get("StructureName", [])]
            ratios = {
                n: float(surface.field_data["Volume"][i]) / truth[n][0]
                for i, n in enumerate(names)
                if n in truth and truth[n][1] >= 3 and truth[n][0] > 0
            }
            worst = max(ratios.items(), key=lambda kv: abs(kv[1] - 1.0)) if ratios else None
            shown = f"worst {worst[0]} {worst[1]:.4f}" if worst else "none on >= 3 sections"
            lines.append(
                f"| {path.name} | stored | max distance to the series' own aligned traces "
                f"{error:.2e} of the size; volume / Cavalieri ({len(ratios)} structures on >= 3 "
                f"sections): {shown}; {took:.1f} s |"
            )
            continue
        found = changes(series, aligned, table, rereference=str(table["Frame"][0]) == "reference")
        if not found:
            continue
        turns = np.array([f[0] for f in found])
        shifts = np.array([f[1] for f in found])
        off = [f for f in found if f[0] > TOLERANCE_DEG]
        unflagged = sum(1 for f in off if not f[2])
        lines.append(
            f"| {path.name} | {alignment} | change from stored: rotation median "
            f"{np.median(turns):.2f} deg (max {turns.max():.1f}), translation median "
            f"{100 * np.median(shifts):.2f} % of the size (max {100 * shifts.max():.1f} %); "
            f"{len(off)} sections > {TOLERANCE_DEG:g} deg off, {unflagged} unflagged; {took:.1f} s |"
        )
        if alignment == "auto":
            turn, shift = similarity_floor(series, table)
            lines.append(
                f"| {path.name} | best similarity | each section's least-squares similarity onto the "
                f"stored alignment: max rotation change {turn:.1f} deg, max translation "
                f"{100 * shift:.1f} % of the size |"
            )
    return lines


def synthetic_series(folder: Path, sections: int = 200, structures: int = 10) -> Path:
    """A RECONSTRUCT series of ``structures`` drifting blobs on ``sections`` sections."""
    rng = np.random.default_rng(7)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "synth.ser").write_text('<?xml version="1.0"?>\n<Series index="0" zMidSection="false"/>\n')
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    centres = rng.uniform(-3, 3, (structures, 2))
    for k in range(1, sections + 1):
        parts = ['<?xml version="1.0"?>', f'<Section index="{k}" thickness="0.05">']
        parts.append('<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">')
        parts.append(f'<Image mag="0.01" src="synth{k:03d}.tif"/></Transform>')
        parts.append('<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">')
        for j, c in enumerate(centres):
            r = 0.4 + 0.1 * np.sin(k / 15 + j) + 0.05 * np.cos(3 * t + j)
            pts = np.column_stack([c[0] + 0.01 * k + r * np.cos(t), c[1] + r * np.sin(t) * 0.7])
            text = ", ".join(f"{x:.5f} {y:.5f}" for x, y in pts) + ","
            parts.append(f'<Contour name="s{j}" closed="true" points="{text}"/>')
        parts.append("</Transform></Section>")
        (folder / f"synth.{k}").write_text("\n".join(parts) + "\n")
    return folder / "synth.ser"


def timed_cli(series: Path, alignment: str) -> tuple[float, float]:
    """Wall-clock and CPU seconds of ``sectiontps reconstruct SERIES --alignment ALIGNMENT``."""
    with tempfile.TemporaryDirectory() as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(
            ["sectiontps", "reconstruct", str(series), "-o", str(Path(out) / "o"), "--alignment",
             alignment, "--quiet"],
            check=True, capture_output=True,
        )
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        return wall, cpu


def timing_lines() -> list[str]:
    """The table rows of the 200-section timing, one per alignment."""
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        synth = synthetic_series(Path(tmp) / "synth")
        for alignment in ("stored", "auto"):
            load = os.getloadavg()[0]
            wall, cpu = timed_cli(synth, alignment)
            lines.append(
                f"| synthetic 200 sections x 10 structures | {alignment} | `sectiontps reconstruct` with "
                f"pictures: {wall:.1f} s ({cpu:.1f} s CPU; load average {load:.1f} on "
                f"{os.cpu_count()} cores) |"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", type=Path, default=ROOT.parent / "shared" / "datasets")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--quick", action="store_true", help="skip the 200-section timing")
    which.add_argument("--only-timing", action="store_true", help="only the 200-section timing")
    args = parser.parse_args()
    print("| series | alignment | result |\n|---|---|---|")
    if not args.only_timing:
        for path in series_files(args.datasets):
            for line in score(path):
                print(line, flush=True)
    if not args.quick:
        for line in timing_lines():
            print(line, flush=True)
    print(json.dumps({"datasets": str(args.datasets)}))


if __name__ == "__main__":
    main()
