"""The whole job behind ``sectiontps reconstruct``: a stack's files in, the reconstruction's files out.

:func:`run_reconstruction` reads a stack in any supported format
(:func:`sectiontps.filters.stack_files.read_stack`), aligns it and lofts it
(:func:`sectiontps.filters.stack.reconstruct`), and writes the aligned stack,
the surface and its per-structure files, a per-section table with its
sidecar, a summary and the pictures; a series aligned from its traces is also
written back as a copy with the new alignment (:func:`write_back`). On the
bundled demo it scores the result against the demo's ground truth
(:func:`truth_errors`, :func:`demo_volume_ratios`) and gives the demo's
nominal compression (:func:`demo_compression`, :func:`demo_reference_section`).
The command line (:mod:`sectiontps.app.cli`) parses and checks the arguments
and calls it.
"""

from __future__ import annotations

import csv
import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..filters.stack_files import is_series, read_stack, stack_units
from ..sections import middle_section

__all__ = [
    "demo_compression",
    "demo_reference_section",
    "demo_volume_ratios",
    "format_summary",
    "free_alignment_name",
    "run_reconstruction",
    "truth_errors",
    "write_back",
]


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
    alignment="auto",
    alignment_name=None,
    **register_options,
) -> str:
    """Align and loft a stack; write its files into ``out_dir``; return a summary.

    Writes ``aligned.vtm`` (+ its folder), ``surface.vtp``, the folder
    ``surfaces`` (per structure: ``surface_NAME.stl`` and ``.ply``, one
    ``surface.obj`` + ``.mtl`` and ``surface.glb`` with a named, coloured
    part each, :func:`sectiontps.filters.export.export_structures`),
    ``sections.csv`` with its sidecar ``sections.columns.json`` (every
    column's unit and meaning), ``summary.json``, for a series aligned
    ``auto`` or ``refine`` a copy of it with the result (:func:`write_back`)
    and, with ``pictures``,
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
    neighbour. ``alignment`` (``auto``, ``stored``, ``refine``) says where the
    alignment comes from (:func:`sectiontps.stack.register_stack`), and
    ``alignment_name`` which named alignment of a PyReconstruct series is the
    stored one.
    """
    from concurrent.futures import ProcessPoolExecutor

    from ..filters.export import export_structures
    from ..filters.stack import reconstruct
    from ..filters.stack_pictures import plot_parameters, render_stack, render_surface

    out = Path(out_dir)
    sections = read_stack(stack_path, alignment_name=alignment_name)
    faces = read_stack(references) if references is not None else None
    if jobs is None:
        jobs = min(_usable_cores(), max(1, len(sections) - 1))
    executor = ProcessPoolExecutor(jobs) if jobs > 1 else None
    try:
        if executor is not None:  # the workers start now and import what they need while this one aligns
            for _ in range(jobs):
                executor.submit(_warm_up, pictures)
        aligned, surface, table = reconstruct(
            sections,
            reference=reference,
            drift=drift,
            loft=loft,
            executor=executor,
            progress_bar=progress_bar,
            compression=compression,
            references=faces,
            alignment=alignment,
            **register_options,
        )
        # The per-structure files and the surface's picture take the workers; the rest is written here.
        on_surface = _SurfaceTasks(surface, executor)
        if surface.n_cells:  # per structure, never one mesh of nested shells
            on_surface.run(export_structures, out / "surfaces", stem="surface")
        units = stack_units(sections)
        if pictures:
            on_surface.run(render_surface, out / "surface.png", units=units)
        aligned.save(out / "aligned.vtm")
        _write_surface(surface, out / "surface.vtp")
        rows = _table_rows(table)
        _write_csv(out / "sections.csv", rows)
        (out / "sections.columns.json").write_text(json.dumps(_columns(rows), indent=2) + "\n")
        summary = _summary(surface, rows)
        summary["compression"] = list(compression) if compression is not None else None
        summary["references"] = str(references) if references is not None else None
        summary["alignment"] = alignment if alignment_name is None else f"{alignment} ({alignment_name})"
        summary["written_back"] = None
        summary["written_back_alignment"] = None
        if alignment != "stored" and is_series(stack_path):
            jser = Path(stack_path).suffix.lower() == ".jser"
            try:
                name = free_alignment_name(stack_path) if jser else None
                summary["written_back"] = str(write_back(stack_path, aligned, out, alignment, name=name)
                                             .relative_to(out))
                summary["written_back_alignment"] = name
            except ValueError as exc:  # the writer checks everything before it writes anything
                summary["write_back_error"] = str(exc)
                warnings.warn(f"the series was not written back: {exc}", UserWarning, stacklevel=2)
        if demo_truth:
            summary["ground_truth"] = truth_errors(aligned)
            summary["ground_truth"]["volume_ratio"] = demo_volume_ratios(summary["structures"])
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        if pictures:
            panels = [(sections, "Sections as acquired"), (aligned, "Sections aligned")]
            render_stack(panels, out / "stack.png", units=units)
            plot_parameters(rows, out / "parameters.png", units=units, aligned=aligned)
        on_surface.wait()
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    return format_summary(summary)


class _SurfaceTasks:
    """Jobs on the lofted surface (writers, its picture): on the executor's workers, or here without one.

    A worker gets the surface as plain arrays
    (:func:`sectiontps.filters.plain.polydata_arrays`, made once), rebuilds
    the same polydata and runs the job; its warnings come back and are
    raised here again (:meth:`wait`), its errors too.
    """

    def __init__(self, surface, executor):
        self._surface = surface
        self._executor = executor
        self._arrays = None
        self._futures = []

    def run(self, task, *args, **kwargs) -> None:
        """``task(surface, *args, **kwargs)``, in a worker when there is an executor."""
        if self._executor is None:
            task(self._surface, *args, **kwargs)
            return
        if self._arrays is None:
            from ..filters.plain import polydata_arrays

            self._arrays = polydata_arrays(self._surface)
        self._futures.append(self._executor.submit(_surface_task, task, self._arrays, args, kwargs))

    def wait(self) -> None:
        """Wait for the workers' jobs; raise their warnings and errors here, in submission order."""
        for future in self._futures:
            for category, message in future.result():
                warnings.warn(message, category, stacklevel=3)
        self._futures = []


def _warm_up(pictures: bool) -> None:
    """Import in a worker what its jobs use (lofting, exports and, with ``pictures``, matplotlib and
    pyvista's plotting), while the parent process reads and aligns the stack."""
    from ..filters import export, loft, plain  # noqa: F401

    if pictures:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot
        import pyvista.plotting  # noqa: F401

        from ..filters import stack_pictures  # noqa: F401


def _surface_task(task, arrays, args, kwargs) -> list[tuple[type, str]]:
    """``task(surface, *args, **kwargs)`` in a worker, the surface rebuilt from ``arrays``; its warnings."""
    import pyvista as pv

    from ..filters.plain import polydata_from_arrays

    with warnings.catch_warnings(record=True) as caught:
        task(pv.wrap(polydata_from_arrays(arrays)), *args, **kwargs)
    return [(w.category, str(w.message)) for w in caught]


#: zlib level of ``surface.vtp``: the fastest; the default (5) took twice the time for 3 % less on a
#: 44 MB surface.
SURFACE_COMPRESSION_LEVEL = 1


def _write_surface(surface, path: Path) -> None:
    """``surface.save(path)`` (VTK XML, zlib at :data:`SURFACE_COMPRESSION_LEVEL`), appended raw.

    Raw appended data (not base64): a quarter smaller and a third faster to
    write (34 MB in 1.1 s against 45 MB in 1.6 s for a million points); every
    VTK XML reader reads it, and :mod:`sectiontps.filters.vtkxml` checks it.
    """
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(surface)
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    writer.SetCompressorTypeToZLib()
    writer.SetCompressionLevel(SURFACE_COMPRESSION_LEVEL)
    if not writer.Write():
        msg = f"cannot write {path}"
        raise ValueError(msg)


#: The name of the alignment that ``sectiontps reconstruct`` adds to a copy of a PyReconstruct series;
#: when the series has one of that name already, the next free one of ``sectiontps-2``, ``sectiontps-3``, ...
WRITE_BACK_ALIGNMENT = "sectiontps"


def free_alignment_name(series_path, base: str = WRITE_BACK_ALIGNMENT) -> str:
    """The name a new alignment of a PyReconstruct series gets: ``base``, else ``base-2``, ``base-3``, ...

    The first that no section of the series has (the series' own alignments
    are never replaced).

    Parameters
    ----------
    series_path : str or Path
        The ``.jser``.
    base : str, optional
        The name wanted.

    Returns
    -------
    str
        ``base`` or the first free ``base-N``, N >= 2.
    """
    from ..filters.stack_files import read_series

    taken = set(read_series(series_path).alignment_names()) | {"no-alignment"}
    name, n = base, 1
    while name in taken:
        n += 1
        name = f"{base}-{n}"
    return name


def write_back(series_path, aligned, out_dir, alignment: str = "auto", *, name: str | None = None) -> Path:
    """Write a copy of the series with the alignment found, in ``out_dir``; return its path.

    PyReconstruct: ``out_dir / NAME.jser``, the series with a new named
    alignment ``name`` (default: :data:`WRITE_BACK_ALIGNMENT`, or the next
    free name, :func:`free_alignment_name`) in every section (its stored
    alignments untouched), each section's ``AlignedMatrix`` (image frame -> aligned
    frame). RECONSTRUCT: ``out_dir / series / NAME.ser`` and its section
    files, with the new transforms: ``auto`` writes each ``AlignedMatrix``;
    ``refine`` writes its correction of the stored alignment
    (``AlignedMatrix`` after the inverse of ``StoredTransform``) after the
    stored transform, so that a RECONSTRUCT polynomial is kept exactly, as
    the aligned traces have it. The user's files are never written
    (:func:`sectiontps.io.write_pyreconstruct`,
    :func:`sectiontps.io.write_reconstruct_series`).
    """
    from sectiontps.io import write_pyreconstruct, write_reconstruct_series

    source = Path(series_path)
    jser = source.suffix.lower() == ".jser"
    after_stored = alignment == "refine" and not jser
    transforms = {}
    for k in range(aligned.n_blocks):
        fd = aligned[k].field_data
        m = np.asarray(fd["AlignedMatrix"], dtype=float).reshape(4, 4)
        matrix = np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0, 0, 1.0]])
        if after_stored:
            matrix = matrix @ np.linalg.inv(np.asarray(fd["StoredTransform"], dtype=float).reshape(3, 3))
        transforms[int(np.asarray(fd["SectionIndex"])[0])] = matrix
    out = Path(out_dir)
    if jser:
        return write_pyreconstruct(source, out / source.name, transforms,
                                   name=name if name is not None else free_alignment_name(source))
    return write_reconstruct_series(source, out / "series", transforms,
                                    frame="stored" if after_stored else "image")


def _table_rows(table) -> list[dict]:
    if isinstance(table, dict):
        keys = list(table)
        n = len(next(iter(table.values()))) if keys else 0
        return [{k: table[k][i] for k in keys} for i in range(n)]
    return [dict(row) for row in table]


#: Columns a section without contours has no value for: left empty in ``sections.csv``.
_TRANSFORM_COLUMNS = (
    "RotationDeg", "TranslationX", "TranslationY", "CentroidX", "CentroidY", "StepRotationDeg",
    "StepTranslationX", "StepTranslationY", "Scale", "BendingEnergy", "Anisotropy", "CorrespondenceResidual",
    "Ambiguity",
)


#: Why the table's ``Neighbour`` is often 2-3 sections away (``sectiontps.chain``), in the sidecar.
NEIGHBOUR_NOTE = (
    "Neighbour is the next section with contours towards the reference, unless that one's own step is "
    "not passed on (flags failed, rotation-undetermined, translation-undetermined: e.g. a round outline "
    "that fits itself turned): then the section is registered past it, onto that one's neighbour, over "
    "at most 2 sections with contours (sectiontps.chain.MAX_SKIP), so it may read 2-3 sections away"
)


def _columns(rows: list[dict]) -> dict:
    """The sidecar of ``sections.csv``: every column's unit and meaning (docs/outputs.md)."""
    from sectiontps.stack import TABLE_COLUMNS

    keys = list(rows[0]) if rows else list(TABLE_COLUMNS)
    return {
        "units": "length is the stack's own unit (a series': its units; .vtp: the points'); "
        "angles are degrees, counter-clockwise",
        "convention": "rotations and translations map the fixed (aligned, reference) frame to the "
        "section as acquired, as register() reports them; the alignment applied is their inverse",
        "empty": "a section without contours (flag no-contour) leaves its transform columns empty",
        "neighbour": NEIGHBOUR_NOTE,
        "columns": {k: {"unit": TABLE_COLUMNS[k][0], "meaning": TABLE_COLUMNS[k][1]} for k in keys},
    }


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    keys = list(rows[0])
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(keys)
        for row in rows:
            empty = "no-contour" in str(row.get("Flags", "")).split(",")
            writer.writerow(["" if empty and k in _TRANSFORM_COLUMNS else _cell(row[k]) for k in keys])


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
    def value(key, i, kind=float, default=None):
        return kind(fd[key][i]) if key in fd else default

    structures = {
        name: {
            "volume": float(fd["Volume"][i]),
            "cavalieri_volume": value("CavalieriVolume", i),
            "volume_ratio": value("VolumeRatio", i),
            "sections": value("Sections", i, int),
            "flags": [f for f in str(value("StructureFlags", i, str, "")).split(",") if f],
            "surface_area": float(fd["SurfaceArea"][i]),
            "max_contour_distance": float(fd["MaxContourDistance"][i]),
            "grid_spacing": value("GridSpacing", i),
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
    frames = {str(r.get("Frame", "")) for r in rows}
    return {
        "sections": len(rows),
        "frame": frames.pop() if len(frames) == 1 else None,
        "failed_sections": len(failed),
        "structures": structures,
        "open_or_non_manifold_edges": int(edges.GetOutput().GetNumberOfCells()),
    }


def _demo_truth() -> dict:
    """The bundled demo's ground truth (``sectiontps.data.DEMO_TRUTH``, data/README.md)."""
    from sectiontps.data import DEMO_TRUTH

    return json.loads(Path(DEMO_TRUTH).read_text())


def demo_volume_ratios(structures: dict) -> dict:
    """Lofted volume / the volume of the demo's label-volume surface, per structure."""
    reference = _demo_truth()["reference_surfaces"]
    return {
        name: s["volume"] / reference[name]["volume"] for name, s in structures.items() if name in reference
    }


def demo_reference_section(reference="middle") -> dict:
    """The demo truth's entry of the reference section, as the stack registration picks it.

    ``"middle"`` is the stack's rule (:func:`sectiontps.sections.middle_section`,
    the sections in z order); an index is the section at that position. A
    ``ValueError`` when it is not a section of the demo with contours.
    """
    sections = _demo_truth()["sections"]
    if reference == "middle":
        ordered = sorted(sections, key=lambda s: s["z"])
        return ordered[middle_section([bool(s["structures"]) for s in ordered])]
    if not 0 <= reference < len(sections) or not sections[reference]["structures"]:
        msg = (f"reference {reference} is not a section of the demo with contours "
               f"(0 to {len(sections) - 1})")
        raise ValueError(msg)
    return sections[reference]


def demo_compression(reference="middle", *, block_frame: bool = False) -> dict:
    """The bundled demo's nominal microtome compression, as a user enters their measured one.

    Returns ``{"factor", "direction", "factor_source", "direction_source"}``:
    the mean compression of its sections; the cutting direction in degrees in
    the aligned output's frame, the reference section's (the block's
    direction turned by that section's mounting: stored = T(D(true)), T
    turning by its ``rotation_deg``), or with ``block_frame`` the block's own
    (the frame of block-face references); and each value's provenance in
    words. ``reference`` as for :func:`demo_reference_section`.
    """
    sections = _demo_truth()["sections"]
    factor = float(np.mean([s["compression"] for s in sections]))
    ref = demo_reference_section(reference)
    block = float(ref["cutting_direction_deg"])
    if block_frame:
        direction, source = block, f"cutting direction {block:.2f} deg (the block's)"
    else:
        direction = block + float(ref["rotation_deg"])
        source = (f"cutting direction {direction:.2f} deg (the block's {block:.2f} deg turned by the "
                  f"{ref['rotation_deg']:.2f} deg mounting of the reference {ref['name']})")
    return {"factor": factor, "direction": direction,
            "factor_source": f"compression {factor:.4f} (mean of its sections)", "direction_source": source}


def truth_errors(aligned, reference: int | None = None) -> dict:
    """Rotation and translation error of every section against the demo's ground truth.

    Each demo section carries ``TrueRigidMatrix`` (the acquisition
    misalignment applied, true frame -> acquired, 4x4 row-major) and the stack
    filter writes ``AlignedRigidMatrix`` (acquired -> aligned). Their product
    is what the alignment leaves over; it is measured relative to the
    reference section (whose own placement is arbitrary; by default the
    middle one of those scored, as the stack's ``"middle"`` rule picks it,
    :func:`sectiontps.sections.middle_section`; else ``reference``, a position
    among them), at each section's centroid.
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
    ref = left[middle_section([True] * len(left)) if reference is None else reference]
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


_DONE = {
    "stored": "placed by the series' stored alignment, nothing registered",
    "refine": "aligned as the series stores them, corrected where the traces determine it",
    "auto": "registered from their traces",
}
_FRAMES = {
    "reference": "each onto its neighbour, towards the reference section",
    "input": "each against where it came in (they came in aligned)",
    "references": "onto their block faces",
}


#: What the summary's "of its Cavalieri volume" compares with (:func:`sectiontps.loft.cavalieri_volume`).
CAVALIERI_WORDS = ("each section's trace area times half the gap to each neighbouring section with "
                   "traces, the whole gap at the stack's ends (docs/outputs.md)")


def format_summary(summary: dict) -> str:
    """A few lines a new user reads: what was done, how good it is, what it made."""
    alignment = str(summary.get("alignment") or "auto")
    done = _DONE.get(alignment.split(" ")[0], alignment)
    frame = _FRAMES.get(summary.get("frame") or "", "")
    plain = alignment.startswith(("stored", "refine")) or not frame  # refine: against the stored places
    how = done if plain else f"{done}, {frame}"
    lines = [
        f"{summary['sections']} sections {how} (alignment {alignment}); "
        f"{summary['failed_sections']} flagged as failed, not composed into their neighbours "
        "(sections.csv, column Flags)"
    ]
    edges = summary["open_or_non_manifold_edges"]
    lines.append(
        f"surface: {len(summary['structures'])} structures, "
        + ("closed" if edges == 0 else f"{edges} open or non-manifold edges")
    )
    for name, s in summary["structures"].items():
        few = " (on fewer than 3 sections)" if "few-sections" in s.get("flags", []) else ""
        ratio = f", {s['volume_ratio']:.3f} of its Cavalieri volume" if s.get("volume_ratio") else ""
        lines.append(f"  {name}: volume {s['volume']:.6g}{ratio}, area {s['surface_area']:.6g}{few}")
    if any(s.get("volume_ratio") for s in summary["structures"].values()):
        lines.append(f"  the Cavalieri volume: {CAVALIERI_WORDS}")
    if summary.get("written_back"):
        named = summary.get("written_back_alignment")
        lines.append(f"written back: {summary['written_back']}, a copy of the series with "
                     + (f"the new alignment {named!r} (its own alignments kept)" if named
                        else "the new transforms"))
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
