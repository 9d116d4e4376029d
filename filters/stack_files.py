"""Reading a stack of sections from its files, as a ``pyvista.MultiBlock`` of sections.

A stack comes as a ``.vtm`` multiblock, a folder of ``.vtp`` sections, a
RECONSTRUCT series (``.ser`` beside its numbered section files) or a
PyReconstruct ``.jser`` (:data:`STACK_SUFFIXES`); :func:`read_stack` reads
any of them into one block per section, what
:class:`sectiontps.filters.StackRegistration` takes. A series becomes
section polydata with its stored alignment attached (:func:`series_to_stack`).
Every file is read with its errors named (:mod:`sectiontps.filters.readers`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .convert import string_array
from .readers import read_multiblock_file, read_polydata_file

__all__ = ["STACK_SUFFIXES", "is_series", "read_series", "read_stack", "series_to_stack", "stack_units"]

#: The suffixes of the stack files :func:`read_stack` reads (besides a folder of ``.vtp`` sections).
STACK_SUFFIXES = (".vtm", ".ser", ".jser")


def read_stack(path, *, alignment_name=None):
    """Read a stack of sections as a ``pyvista.MultiBlock``, one block per section.

    Parameters
    ----------
    path : str or Path
        A ``.vtm`` multiblock, a folder of ``.vtp`` sections (in natural name
        order), a RECONSTRUCT series (``.ser`` beside its numbered section
        files) or a PyReconstruct ``.jser``.
    alignment_name : str, optional
        Which named alignment of a PyReconstruct series is the stored one
        (default: the series' current ``alignment``); see :func:`read_series`.

    Returns
    -------
    pyvista.MultiBlock
        Sections as polydata in their own (unaligned) frames: one polyline
        cell per trace, the cell array ``StructureName``, points at the
        section's z. Series keep each section's stored alignment
        (:func:`series_to_stack`: the point array ``StoredPoints``, the field
        data ``StoredTransform``).

    Raises
    ------
    ValueError
        An unknown format or an unreadable file, naming it.
    """
    import pyvista as pv

    p = Path(path)
    if is_series(p):
        return series_to_stack(read_series(p, alignment_name=alignment_name))
    if _is_dir(p):
        files = sorted(p.glob("*.vtp"), key=_natural)
        if not files:
            msg = f"folder {p} holds no .vtp sections and no single .ser series"
            raise ValueError(msg)
        blocks = pv.MultiBlock()
        for f in files:
            blocks.append(read_polydata_file(f), f.stem)
        return blocks
    suffix = p.suffix.lower()
    if suffix == ".vtm":
        blocks = read_multiblock_file(p)
        if not isinstance(blocks, pv.MultiBlock) or blocks.n_blocks == 0:
            msg = f"{p} holds no sections"
            raise ValueError(msg)
        return blocks
    msg = f"{p}: unknown stack format {suffix!r} (expected a folder of .vtp, {', '.join(STACK_SUFFIXES)})"
    raise ValueError(msg)


def read_series(path, *, alignment_name=None):
    """The :class:`sectiontps.io.Series` of a ``.ser``, a ``.jser`` or a folder holding one ``.ser``.

    ``alignment_name`` picks a PyReconstruct series' named alignment as each
    section's stored one (an error naming the ones there are when a section
    lacks it); a RECONSTRUCT series has one alignment, and no names.
    """
    from sectiontps.io import read_pyreconstruct, read_reconstruct_series

    p = Path(path)
    if p.suffix.lower() == ".jser":
        return read_pyreconstruct(p, alignment=alignment_name)
    if alignment_name is not None:
        msg = f"{p}: a RECONSTRUCT series has one stored alignment, no named ones ({alignment_name!r})"
        raise ValueError(msg)
    return read_reconstruct_series(p)


def is_series(path) -> bool:
    """True for a RECONSTRUCT or PyReconstruct series: a ``.ser``, a ``.jser``, or a folder
    with one ``.ser`` and no ``.vtp`` sections (what :func:`read_stack` reads as a series)."""
    p = Path(path)
    if _is_dir(p):
        return not any(p.glob("*.vtp")) and len(list(p.glob("*.ser"))) == 1
    return p.suffix.lower() in (".ser", ".jser")


def _is_dir(p: Path) -> bool:
    try:
        return p.is_dir()
    except OSError:  # a name the file system refuses (too long): not a folder; its reader names it
        return False


def _natural(path: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def series_to_stack(series):
    """A :class:`sectiontps.io.Series` as a MultiBlock of section polydata.

    Points are in each section's image frame (what ``Alignment`` auto
    registers), one polyline cell per trace, the cell arrays ``StructureName``
    and ``Closed`` (0 for an open trace: kept, never registered or lofted as
    a contour); the point array ``StoredPoints`` holds the same points in the
    series' aligned frame, mapped exactly by the stored alignment (also a
    RECONSTRUCT polynomial), and the field data ``StoredTransform`` its 3x3
    matrix (row-major, image -> aligned; a polynomial's affine fit),
    ``SectionZ`` and ``SectionIndex`` the section's z and number, ``Units``
    the series' length unit when it names one. A section
    without traces is one point at the origin of its image frame and no
    cells (VTK's ``.vtm`` writer drops a block without points).
    """
    import pyvista as pv

    blocks = pv.MultiBlock()
    for section in series.sections:
        points, stored, lines, names = [], [], [], []
        start = 0
        closed = []
        for trace in section.traces:
            m = len(trace.points)
            points.append(np.column_stack([trace.points, np.full(m, section.z)]))
            stored.append(section.to_section(trace.points))
            ids = list(range(start, start + m)) + ([start] if trace.closed else [])
            lines.append([len(ids), *ids])
            names.append(trace.name)
            closed.append(trace.closed)
            start += m
        if points:
            poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
            # by VTK itself: pyvista refuses names beyond ASCII (Zellkern_ü, 线粒体), VTK keeps UTF-8
            poly.GetCellData().AddArray(string_array("StructureName", names))
            poly.cell_data["Closed"] = np.asarray(closed, dtype=np.uint8)
            poly.point_data["StoredPoints"] = np.vstack(stored)
        else:
            poly = pv.PolyData()  # points only, no vertex cells: still a section without contours
            poly.points = np.array([[0.0, 0.0, section.z]])
            poly.point_data["StoredPoints"] = section.to_section(np.zeros((1, 2)))
        poly.field_data["SectionZ"] = np.array([section.z])
        poly.field_data["SectionIndex"] = np.array([section.index])
        poly.field_data["StoredTransform"] = np.asarray(section.transform, float).reshape(-1)
        if getattr(series, "units", None):
            poly.field_data["Units"] = np.array([str(series.units)])
        blocks.append(poly, f"section_{section.index:03d}")
    return blocks


def stack_units(blocks) -> str | None:
    """The stack's length unit: the field data ``Units`` that :func:`series_to_stack` writes, else None.

    The first block that has it says it (the aligned stack keeps it too).
    """
    for k in range(blocks.n_blocks):
        block = blocks[k]
        if block is not None and "Units" in block.field_data:
            return str(block.field_data["Units"][0])
    return None
