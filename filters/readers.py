"""Reading section files so that a bad one is named: "cannot read FILE: what is wrong".

VTK's readers do not raise: they print errors (through ``vtkOutputWindow``
and its logger, with colour codes) and hand out empty data, which a stack
would take as a section with no contour. These functions read with those
messages captured (:func:`sectiontps.filters.base.captured_vtk_messages`)
and raise one ``ValueError`` that names the file and says what is wrong.
"""

from __future__ import annotations

import re
from pathlib import Path

from .base import captured_vtk_messages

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
        return data
    return pv.wrap(data)


def read_multiblock_file(path):
    """A ``.vtm`` multiblock and its block files as ``pyvista.MultiBlock``.

    A block file that is missing or unreadable is named, not read as an
    empty section.
    """
    import pyvista as pv
    from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

    p = Path(path)
    head = _head(p)
    blocks = _block_files(p, head)
    missing = [f for f in blocks if not (p.parent / f).is_file()]
    if missing:
        msg = (f"cannot read {p}: its block file{'s' if len(missing) > 1 else ''} "
               f"{', '.join(str(p.parent / f) for f in missing)} "
               f"{'are' if len(missing) > 1 else 'is'} missing")
        raise ValueError(msg)
    for f in blocks:  # name a broken block file rather than the reader's anonymous error
        if f.lower().endswith(".vtp"):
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


def _block_files(p: Path, head: bytes) -> list[str]:
    """The block files a ``.vtm`` refers to (relative to its folder), in order."""
    import xml.etree.ElementTree as ET

    if _declared_type(head) != "vtkMultiBlockDataSet":
        return []  # _read_xml says what it is
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        msg = f"cannot read {p}: not a valid VTK XML MultiBlock file, it may be truncated ({exc})"
        raise ValueError(msg) from exc
    return [d.get("file") for d in root.iter("DataSet") if d.get("file")]
