"""The whole reconstruction job behind ``sectiontps reconstruct``.

Reads a stack in any supported format into a ``pyvista.MultiBlock`` of
sections, aligns it (:func:`sectiontps.filters.stack.reconstruct`), lofts it
and writes the aligned stack, the surface, a per-section table and the
pictures. Lives in the VTK layer; the command line only parses arguments.
"""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import numpy as np

__all__ = ["read_polydata", "read_stack", "run_reconstruction", "series_to_stack"]

STACK_SUFFIXES = (".vtm", ".ser", ".jser")


def read_stack(path):
    """Read a stack of sections as a ``pyvista.MultiBlock``, one block per section.

    Parameters
    ----------
    path : str or Path
        A ``.vtm`` multiblock, a folder of ``.vtp`` sections (in natural name
        order), a RECONSTRUCT series (``.ser`` beside its numbered section
        files) or a PyReconstruct ``.jser``.

    Returns
    -------
    pyvista.MultiBlock
        Sections as polydata in their own (unaligned) frames: one polyline
        cell per trace, the cell array ``StructureName``, points at the
        section's z. Series files keep each section's stored alignment as
        field data ``StoredTransform`` (9 values, row-major 3x3).

    Raises
    ------
    ValueError
        An unknown format or an unreadable file, naming it.
    """
    import pyvista as pv

    from sectiontps.io import read_pyreconstruct, read_reconstruct_series

    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.vtp"), key=_natural)
        if not files:
            serfiles = sorted(p.glob("*.ser"))
            if len(serfiles) == 1:
                return series_to_stack(read_reconstruct_series(serfiles[0]))
            msg = f"folder {p} holds no .vtp sections and no single .ser series"
            raise ValueError(msg)
        blocks = pv.MultiBlock()
        for f in files:
            blocks.append(read_polydata(f), f.stem)
        return blocks
    suffix = p.suffix.lower()
    if suffix == ".vtm":
        try:
            blocks = pv.read(p)
        except Exception as exc:  # pyvista raises several types for unreadable files
            msg = f"cannot read {p}: {exc}"
            raise ValueError(msg) from exc
        if not isinstance(blocks, pv.MultiBlock) or blocks.n_blocks == 0:
            msg = f"{p} holds no sections"
            raise ValueError(msg)
        return blocks
    if suffix == ".ser":
        return series_to_stack(read_reconstruct_series(p))
    if suffix == ".jser":
        return series_to_stack(read_pyreconstruct(p))
    msg = f"{p}: unknown stack format {suffix!r} (expected a folder of .vtp, {', '.join(STACK_SUFFIXES)})"
    raise ValueError(msg)


def _natural(path: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def read_polydata(path: Path):
    """Read one section file; ``ValueError`` naming it when unreadable or not polydata."""
    import pyvista as pv

    try:
        data = pv.read(path)
    except Exception as exc:  # pyvista raises several types for unreadable files
        msg = f"cannot read {path}: {exc}"
        raise ValueError(msg) from exc
    if not isinstance(data, pv.PolyData):
        msg = f"{path} holds a {type(data).__name__}, not polydata contours"
        raise ValueError(msg)
    return data


def series_to_stack(series):
    """A :class:`sectiontps.io.Series` as a MultiBlock of section polydata (image frames)."""
    import pyvista as pv

    blocks = pv.MultiBlock()
    for section in series.sections:
        points, lines, names = [], [], []
        start = 0
        for trace in section.traces:
            m = len(trace.points)
            points.append(np.column_stack([trace.points, np.full(m, section.z)]))
            ids = list(range(start, start + m)) + ([start] if trace.closed else [])
            lines.append([len(ids), *ids])
            names.append(trace.name)
            start += m
        if points:
            poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
            poly.cell_data["StructureName"] = np.asarray(names, dtype=str)
        else:
            poly = pv.PolyData()
        poly.field_data["SectionZ"] = np.array([section.z])
        poly.field_data["StoredTransform"] = np.asarray(section.transform, float).reshape(-1)
        blocks.append(poly, f"section_{section.index:03d}")
    return blocks


def _usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the platform tells)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        return os.cpu_count() or 1


def run_reconstruction(
    stack_path,
    out_dir,
    *,
    reference="middle",
    drift="none",
    loft="implicit",
    jobs=None,
    pictures=True,
    progress_bar=False,
    demo_truth=False,
    compression=None,
    references=None,
    **register_options,
) -> str:
    """Align and loft a stack; write its files into ``out_dir``; return a summary.

    Writes ``aligned.vtm`` (+ its folder), ``surface.vtp``, ``surface.stl``,
    ``sections.csv``, ``summary.json`` and, with ``pictures``,
    ``stack.png`` (before and after alignment), ``surface.png`` and
    ``parameters.png``. With ``demo_truth`` the recovered misalignment is
    compared with the ground truth stored in the bundled demo. ``compression``
    is ``(factor, cutting_direction_deg)``, the measured microtome compression,
    undone in the aligned stack (the direction in the reference section's
    frame; the stack is registered twice, :func:`sectiontps.stack.register_stack`).
    ``jobs`` processes run the pairwise registrations (default: one per core
    this process may use, at most one per pair of neighbours; 1 runs them here).
    ``references`` is the path of the sections' block-face outlines (read like
    ``stack_path``), each section's registration target instead of its
    neighbour.
    """
    from concurrent.futures import ProcessPoolExecutor

    from .pictures import plot_parameters, render_stack, render_surface
    from .stack import reconstruct

    out = Path(out_dir)
    sections = read_stack(stack_path)
    faces = read_stack(references) if references is not None else None
    if jobs is None:
        jobs = min(_usable_cores(), max(1, len(sections) - 1))
    executor = ProcessPoolExecutor(jobs) if jobs > 1 else None
    try:
        aligned, surface, table = reconstruct(
            sections,
            reference=reference,
            drift=drift,
            loft=loft,
            executor=executor,
            progress_bar=progress_bar,
            compression=compression,
            references=faces,
            **register_options,
        )
    finally:
        if executor is not None:
            executor.shutdown()
    aligned.save(out / "aligned.vtm")
    surface.save(out / "surface.vtp")
    surface.extract_surface(algorithm=None).triangulate().save(out / "surface.stl")
    rows = _table_rows(table)
    _write_csv(out / "sections.csv", rows)
    summary = _summary(surface, rows)
    summary["compression"] = list(compression) if compression is not None else None
    summary["references"] = str(references) if references is not None else None
    if demo_truth:
        summary["ground_truth"] = truth_errors(aligned)
        summary["ground_truth"]["volume_ratio"] = demo_volume_ratios(summary["structures"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    if pictures:
        render_stack([(sections, "Sections as acquired"), (aligned, "Sections aligned")], out / "stack.png")
        render_surface(surface, out / "surface.png")
        plot_parameters(rows, out / "parameters.png")
    return format_summary(summary)


def _table_rows(table) -> list[dict]:
    if isinstance(table, dict):
        keys = list(table)
        n = len(next(iter(table.values()))) if keys else 0
        return [{k: table[k][i] for k in keys} for i in range(n)]
    return [dict(row) for row in table]


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    keys = list(rows[0])
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(keys)
        for row in rows:
            writer.writerow([_cell(row[k]) for k in keys])


def _cell(value):
    if isinstance(value, (list, tuple, np.ndarray)):
        return " ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in np.ravel(value))
    if isinstance(value, (float, np.floating)):
        return f"{value:.6g}"
    return value


def _summary(surface, rows) -> dict:
    from vtkmodules.vtkFiltersCore import vtkFeatureEdges

    fd = surface.field_data
    names = [str(n) for n in fd["StructureName"]] if "StructureName" in fd else []
    structures = {
        name: {
            "volume": float(fd["Volume"][i]),
            "surface_area": float(fd["SurfaceArea"][i]),
            "max_contour_distance": float(fd["MaxContourDistance"][i]),
        }
        for i, name in enumerate(names)
    }
    edges = vtkFeatureEdges()
    edges.SetInputData(surface)
    for flag in ("BoundaryEdges", "NonManifoldEdges"):
        getattr(edges, f"{flag}On")()
    for flag in ("FeatureEdges", "ManifoldEdges"):
        getattr(edges, f"{flag}Off")()
    edges.Update()
    failed = [r for r in rows if str(r.get("Failed", "")).strip().lower() in ("true", "1")]
    return {
        "sections": len(rows),
        "failed_sections": len(failed),
        "structures": structures,
        "open_or_non_manifold_edges": int(edges.GetOutput().GetNumberOfCells()),
    }


def demo_volume_ratios(structures: dict) -> dict:
    """Lofted volume / the volume of the demo's label-volume surface, per structure."""
    from sectiontps.data import DEMO_TRUTH

    reference = json.loads(Path(DEMO_TRUTH).read_text())["reference_surfaces"]
    return {
        name: s["volume"] / reference[name]["volume"] for name, s in structures.items() if name in reference
    }


def truth_errors(aligned, reference: int | None = None) -> dict:
    """Rotation and translation error of every section against the demo's ground truth.

    Each demo section carries ``TrueRigidMatrix`` (the acquisition
    misalignment applied, true frame -> acquired, 4x4 row-major) and the stack
    filter writes ``AlignedRigidMatrix`` (acquired -> aligned). Their product
    is what the alignment leaves over; it is measured relative to the
    reference section (whose own placement is arbitrary), at each section's
    centroid.
    """
    left, centres = [], []
    for i in range(aligned.n_blocks):
        block = aligned[i]
        if block is None or block.n_points == 0:
            continue
        fd = block.field_data
        if "TrueRigidMatrix" not in fd or "AlignedRigidMatrix" not in fd:
            continue
        mount = _plane(fd["TrueRigidMatrix"])
        found = _plane(fd["AlignedRigidMatrix"])
        left.append(found @ mount)
        centres.append(np.asarray(block.points)[:, :2].mean(axis=0))
    if not left:
        return {}
    ref = left[len(left) // 2 if reference is None else reference]
    ref_inv = np.linalg.inv(ref)
    rot, trans = [], []
    for m, centre in zip(left, centres, strict=True):
        r = ref_inv @ m
        rot.append(abs(np.degrees(np.arctan2(r[1, 0], r[0, 0]))))
        c = ref @ np.linalg.inv(m) @ np.array([*centre, 1.0])  # the centroid in the true frame
        trans.append(float(np.linalg.norm((r @ c)[:2] - c[:2])))
    return {
        "median_rotation_error_deg": float(np.median(rot)),
        "max_rotation_error_deg": float(np.max(rot)),
        "median_translation_error": float(np.median(trans)),
        "max_translation_error": float(np.max(trans)),
    }


def _plane(values) -> np.ndarray:
    """The 3x3 plane part of a 4x4 row-major matrix stored as 16 values."""
    m = np.asarray(values, dtype=float).reshape(4, 4)
    return np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0.0, 0.0, 1.0]])


def format_summary(summary: dict) -> str:
    lines = [
        f"{summary['sections']} sections, {summary['failed_sections']} with a failed or "
        "ambiguous correspondence (flagged, not composed silently)"
    ]
    edges = summary["open_or_non_manifold_edges"]
    lines.append(
        f"surface: {len(summary['structures'])} structures, "
        + ("closed" if edges == 0 else f"{edges} open or non-manifold edges")
    )
    for name, s in summary["structures"].items():
        lines.append(f"  {name}: volume {s['volume']:.6g}, area {s['surface_area']:.6g}")
    truth = summary.get("ground_truth")
    if truth:
        lines.append(
            "against the demo's ground truth: rotation error median "
            f"{truth['median_rotation_error_deg']:.3f} deg (max {truth['max_rotation_error_deg']:.3f}), "
            f"translation error median {truth['median_translation_error']:.3f} "
            f"(max {truth['max_translation_error']:.3f}); volume / true volume: "
            + ", ".join(f"{k} {v:.3f}" for k, v in truth["volume_ratio"].items())
        )
    return "\n".join(lines)
