"""Reading section files so that a bad one is named: "cannot read FILE: what is wrong".

VTK's readers do not raise: they print errors (through ``vtkOutputWindow``
and its logger, with colour codes) and hand out empty data, which a stack
would take as a section with no contour. These functions read with those
messages captured (:func:`sectiontps.filters.base.captured_vtk_messages`)
and raise one ``ValueError`` that names the file and says what is wrong.

VTK XML files (``.vtp``, ``.vtm``) are checked in Python first
(:mod:`sectiontps.filters.vtkxml`): sizes, offsets, block headers, cell
offsets and block file names that VTK would trust and crash on (a segfault
or ``std::bad_alloc`` ends the process, no error can be caught) are refused
as a ``ValueError`` naming the file and the element's line.
"""

from __future__ import annotations

import re
from pathlib import Path

from .base import captured_vtk_messages
from .vtkxml import check_multiblock_file, check_polydata_file

__all__ = ["read_multiblock_file", "read_polydata_file"]

#: How much of a file's head is looked at to tell what it is.
_HEAD_BYTES = 4096


def read_polydata_file(path):
    """One section file (``.vtp``, legacy ``.vtk``; others through pyvista) as ``pyvista.PolyData``.

    Raises
    ------
    ValueError
        "cannot read FILE: ..." when it is missing, empty, not the format its
        name says, truncated or corrupted, or holds something else than
        polydata.

    Examples
    --------
    >>> read_polydata_file("/nonexistent/section.vtp")
    Traceback (most recent call last):
    ...
    ValueError: cannot read /nonexistent/section.vtp: No such file or directory
    """
    import pyvista as pv

    p = Path(path)
    head = _head(p)
    suffix = p.suffix.lower()
    if suffix == ".vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

        if _declared_type(head) == "PolyData":  # sizes VTK would trust, checked first (it may crash)
            check_polydata_file(p, _contents(p))
        data = _read_xml(p, head, vtkXMLPolyDataReader(), "PolyData")
    elif suffix == ".vtk":
        data = _read_legacy(p, head)
    else:
        with captured_vtk_messages() as caught:
            try:
                data = pv.read(p)
            except Exception as exc:  # pyvista raises several types for unreadable files
                msg = f"cannot read {p}: {exc}"
                raise ValueError(msg) from exc
        if caught.errors:
            msg = f"cannot read {p}: {caught.errors[0]}"
            raise ValueError(msg)
        if not isinstance(data, pv.PolyData):
            msg = f"cannot read {p}: it holds a {type(data).__name__}, not polydata contours"
            raise ValueError(msg)
        return _finite(p, data)
    return _finite(p, pv.wrap(data))


#: The float arrays sectiontps reads as geometry (a section's place, its stored
#: alignment, the registration it carries): NaN there is damage, refused on
#: reading. A user's other arrays (a stain, a thickness with NaN for "not
#: measured") pass through untouched.
GEOMETRY_ARRAYS = (
    "StoredPoints", "StoredTransform", "SectionZ", "AlignedMatrix", "AlignedRigidMatrix",
    "PairStepMatrix", "PairSpline", "DecompressionMatrix",
)


def _finite(p: Path, data):
    """``data``, refused when its points or a geometry array hold NaN or infinities (damaged binary data)."""
    import numpy as np

    arrays = [("points", "", data.points)]
    for kind, table in (("point", data.point_data), ("cell", data.cell_data), ("field", data.field_data)):
        arrays += [(kind, name, table[name]) for name in table if name in GEOMETRY_ARRAYS]
    for kind, name, values in arrays:
        values = np.asarray(values)
        if values.dtype.kind != "f" or np.all(np.isfinite(values)):
            continue
        rows = ~np.isfinite(values).reshape(max(len(values), 1), -1).all(axis=1)
        what = "its points hold" if kind == "points" else f"its {kind} array {name!r} holds"
        msg = (f"cannot read {p}: {what} non-finite values (NaN or infinite), first at tuple "
               f"{int(np.flatnonzero(rows)[0])}")
        raise ValueError(msg)
    return data


def read_multiblock_file(path):
    """A ``.vtm`` multiblock and its block files as ``pyvista.MultiBlock``.

    A block file that is missing or unreadable is named, not read as an
    empty section; block indices and names are checked first
    (:func:`sectiontps.filters.vtkxml.check_multiblock_file`), and a block
    file that is not ``.vtp`` is refused (VTK would read it unchecked).
    """
    import pyvista as pv
    from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

    p = Path(path)
    head = _head(p)
    blocks = check_multiblock_file(p, _contents(p)) if _declared_type(head) == "vtkMultiBlockDataSet" else []
    others = [f for f in blocks if not f.lower().endswith(".vtp")]
    if others:  # VTK would read them unchecked (see vtkxml); a stack's sections are polydata
        msg = (f"cannot read {p}: its block file{'s' if len(others) > 1 else ''} "
               f"{', '.join(repr(f) for f in others[:5])} {'are' if len(others) > 1 else 'is'} not .vtp "
               "polydata sections")
        raise ValueError(msg)
    missing = [f for f in blocks if not (p.parent / f).is_file()]
    if missing:
        msg = (f"cannot read {p}: its block file{'s' if len(missing) > 1 else ''} "
               f"{', '.join(str(p.parent / f) for f in missing)} "
               f"{'are' if len(missing) > 1 else 'is'} missing")
        raise ValueError(msg)
    for f in blocks:  # name a broken block file rather than the reader's anonymous error
        try:
            read_polydata_file(p.parent / f)
        except ValueError as exc:
            msg = f"{exc} (a block of {p})"
            raise ValueError(msg) from exc
    data = _read_xml(p, head, vtkXMLMultiBlockDataReader(), "vtkMultiBlockDataSet")
    return pv.wrap(data)


def _head(p: Path) -> bytes:
    try:
        with p.open("rb") as f:
            head = f.read(_HEAD_BYTES)
    except OSError as exc:
        msg = f"cannot read {p}: {exc.strerror or exc}"
        raise ValueError(msg) from exc
    if not head:
        msg = f"cannot read {p}: the file is empty"
        raise ValueError(msg)
    return head


def _declared_type(head: bytes) -> str | None:
    found = re.search(rb'<VTKFile[^>]*\stype="(\w+)"', head)
    return found.group(1).decode() if found else None


def _read_xml(p: Path, head: bytes, reader, kind: str):
    declared = _declared_type(head)
    name = kind.removeprefix("vtk").replace("DataSet", "")
    if declared is None:
        msg = f"cannot read {p}: not a VTK XML {name} file"
        raise ValueError(msg)
    if declared != kind:
        msg = f"cannot read {p}: a VTK XML {declared} file, not {name}"
        raise ValueError(msg)
    reader.SetFileName(str(p))
    with captured_vtk_messages() as caught:
        reader.Update()
        data = reader.GetOutputDataObject(0)
    if caught.errors:
        detail = caught.errors[0].replace(" in stream", "")
        msg = f"cannot read {p}: not a valid VTK XML {name} file, it may be truncated ({detail})"
        raise ValueError(msg)
    return data


def _read_legacy(p: Path, head: bytes):
    from vtkmodules.vtkIOLegacy import vtkDataSetReader

    if not head.startswith(b"# vtk DataFile"):
        msg = f"cannot read {p}: not a legacy VTK file (no '# vtk DataFile' header)"
        raise ValueError(msg)
    _check_legacy_counts(p, _contents(p))
    reader = vtkDataSetReader()
    reader.SetFileName(str(p))
    with captured_vtk_messages() as caught:
        reader.Update()
        data = reader.GetOutputDataObject(0)
    # the legacy reader only warns when the data end early ("Error reading binary data!")
    problems = caught.errors + caught.warnings
    if problems or data is None:
        detail = problems[0] if problems else "no data set in it"
        msg = f"cannot read {p}: not a valid legacy VTK file, it may be truncated ({detail})"
        raise ValueError(msg)
    if not data.IsA("vtkPolyData"):
        msg = f"cannot read {p}: it holds a {data.GetClassName()}, not polydata contours"
        raise ValueError(msg)
    return data


#: Legacy keyword lines and their counts (VTK allocates by them before reading: a huge one crashes it).
_LEGACY_COUNTS = re.compile(
    rb"^(?:POINTS|VERTICES|LINES|POLYGONS|TRIANGLE_STRIPS|POINT_DATA|CELL_DATA|FIELD[ \t]+\S+"
    rb"|COLOR_SCALARS[ \t]+\S+|LOOKUP_TABLE[ \t]+\S+|TEXTURE_COORDINATES[ \t]+\S+)"
    rb"[ \t]+(-?\d+)(?:[ \t]+(-?\d+))?", re.M)
#: A legacy FIELD array's header line: name, components, tuples, type.
_LEGACY_FIELD_ARRAY = re.compile(
    rb"^\S+[ \t]+(-?\d+)[ \t]+(-?\d+)[ \t]+(?:bit|unsigned_char|char|unsigned_short|short|unsigned_int|int"
    rb"|unsigned_long|long|float|double|vtkIdType|vtktypeint64|vtktypeuint64|string|utf8_string)[ \t]*\r?$",
    re.M | re.I)


def _check_legacy_counts(p: Path, data: bytes) -> None:
    """Refuse a legacy file whose keyword lines declare more values than its bytes can hold.

    Every value takes at least one byte (binary) or two characters (ascii),
    so no real count exceeds the file's size; VTK allocates by the count
    before reading (``FIELD FieldData 99999999999`` crashes it).
    """
    size = len(data)
    for pattern, product in ((_LEGACY_COUNTS, False), (_LEGACY_FIELD_ARRAY, True)):
        for found in pattern.finditer(data):
            counts = [int(g) for g in found.groups() if g is not None]
            total = counts[0] * counts[1] if product else max(counts)
            if min(counts) < 0 or total > size:
                line = data.count(b"\n", 0, found.start()) + 1
                end = data.find(b"\n", found.start())
                text = data[found.start(): end if end >= 0 else None].decode("ascii", "replace").strip()
                msg = (f"cannot read {p}: line {line}: {text[:60]!r} declares {total} values, more than the "
                       f"file's {size} bytes can hold" if min(counts) >= 0 else
                       f"cannot read {p}: line {line}: {text[:60]!r} declares a negative count")
                raise ValueError(msg)


def _contents(p: Path) -> bytes:
    try:
        return p.read_bytes()
    except OSError as exc:
        msg = f"cannot read {p}: {exc.strerror or exc}"
        raise ValueError(msg) from exc
