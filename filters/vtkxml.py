"""Checking a VTK XML file in Python before VTK reads it (issue 13: damaged files must not crash).

VTK's XML readers trust the sizes a file declares: a ``NumberOfTuples``
of -1 or 10**11, a ``NumberOfComponents`` of -1, a block header cut short
(``std::bad_alloc`` aborts the process), a ``<DataSet index="-1">`` in a
``.vtm`` (a segfault). Such a file cannot be caught after the fact: the
process is gone. These checks read only the XML structure and the block
headers (and decode the cell ``offsets`` and ``connectivity`` arrays, a
few kilobytes), and refuse, as one ``ValueError`` naming the file and the
element's line, any size that the bytes in the file cannot back:

* every count (``NumberOfPoints``, ``NumberOfLines`` ..., ``NumberOfTuples``,
  ``NumberOfComponents``, ``offset``, ``index``) is a decimal integer in range;
* every array's data (ascii tokens, inline base64, appended raw or base64,
  compressed or not) holds at least the values that VTK will allocate for it
  (tuples x components), and a compressed block never claims more than the
  compressor's largest ratio allows;
* cell offsets are non-decreasing and within the connectivity, and the
  connectivity names existing points (zlib-compressed or uncompressed data;
  other compressors get the size checks only);
* a ``.vtm`` block names a file inside the folder of the ``.vtm``, by a
  relative name the file system accepts, with indices 0 .. n-1.

Reading in a child process would also contain a crash, but costs a fork per
file (and forking ParaView's process is not safe); these checks cost about
as much as parsing the XML head once.
"""

from __future__ import annotations

import base64
import binascii
import math
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

import numpy as np

from sectiontps.io._untrusted import DeclarationRefused, hardened_expat

__all__ = ["check_multiblock_file", "check_polydata_file"]

#: Bytes per value of each VTK XML data type (String and Bit: per stored byte).
ITEM_SIZE = {
    "Int8": 1, "UInt8": 1, "Int16": 2, "UInt16": 2, "Int32": 4, "UInt32": 4, "Int64": 8, "UInt64": 8,
    "Float32": 4, "Float64": 8, "String": 1, "Bit": 1,
}
_NUMPY_TYPE = {name: name.lower() for name in ITEM_SIZE if name not in ("String", "Bit")}
#: Header word sizes (``header_type``); files before VTK 6.2 have no attribute and use UInt32.
HEADER_SIZE = {"UInt32": 4, "UInt64": 8}
#: Largest uncompressed / compressed ratio of each compressor, plus a constant for tiny blocks.
#: zlib: deflate codes 258 bytes in 2 bits (about 1032:1); LZ4: 255:1; LZMA: about 7000:1 (zeros).
MAX_RATIO = {"vtkZLibDataCompressor": 1032, "vtkLZ4DataCompressor": 256, "vtkLZMADataCompressor": 1 << 14}
_RATIO_SLACK = 1024
#: The largest count attribute read: more digits than this is no count of a real file.
MAX_COUNT_DIGITS = 15
#: More components than this per tuple is no section's data (VTK loops over them).
MAX_COMPONENTS = 1 << 12
#: The piece attributes giving the number of points and of each kind of cell.
PIECE_COUNTS = ("NumberOfPoints", "NumberOfVerts", "NumberOfLines", "NumberOfStrips", "NumberOfPolys")
_CELL_ELEMENTS = {"Verts": "NumberOfVerts", "Lines": "NumberOfLines", "Strips": "NumberOfStrips",
                  "Polys": "NumberOfPolys"}
#: File-name limits checked before any file system call (POSIX NAME_MAX and PATH_MAX).
NAME_MAX, PATH_MAX = 255, 4096


def _refuse(path: Path, problem: str):
    msg = f"cannot read {path}: {problem}"
    raise ValueError(msg)


@dataclass
class _Element:
    tag: str
    attrs: dict
    line: int
    parent: _Element | None
    children: list = field(default_factory=list)
    text: list = field(default_factory=list)

    def where(self) -> str:
        name = f" Name={self.attrs['Name']!r}" if "Name" in self.attrs else ""
        return f"line {self.line}: <{self.tag}{name}>"


def _parse(path: Path, text: bytes, *, final: bool, kind: str) -> _Element:
    """The element tree of ``text`` (the XML before ``<AppendedData>``, unfinished unless ``final``)."""
    parser = hardened_expat()
    root: list[_Element] = []
    stack: list[_Element] = []

    def start(tag, attrs):
        node = _Element(tag, attrs, parser.CurrentLineNumber, stack[-1] if stack else None)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    def chars(data):
        if stack and stack[-1].tag in ("DataArray", "Array"):
            stack[-1].text.append(data)

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(text, final)
    except DeclarationRefused as exc:
        _refuse(path, f"refused XML at line {exc.lineno}, column {exc.offset}: {exc.problem}")
    except expat.ExpatError as exc:
        _refuse(path, f"not a valid VTK XML {kind} file, it may be truncated (malformed XML at line "
                      f"{exc.lineno}, column {exc.offset}: {expat.ErrorString(exc.code)})")
    if not root:
        _refuse(path, "not a VTK XML file (no <VTKFile> element)")
    return root[0]


def _count(path: Path, node: _Element, name: str, default: int | None = None, low: int = 0,
           high: int | None = None) -> int:
    """Attribute ``name`` of ``node`` as a decimal integer in ``[low, high]``."""
    text = node.attrs.get(name)
    if text is None:
        if default is None:
            _refuse(path, f"{node.where()} lacks the attribute {name}")
        return default
    word = text.strip()
    if not (word.isascii() and word.isdigit() and len(word) <= MAX_COUNT_DIGITS):
        shown = word if len(word) <= 40 else word[:40] + f"... ({len(word)} characters)"
        _refuse(path, f"{node.where()} attribute {name}={shown!r} is not a count (a non-negative integer "
                      f"of at most {MAX_COUNT_DIGITS} digits)")
    value = int(word)
    if value < low or (high is not None and value > high):
        _refuse(path, f"{node.where()} attribute {name}={value} is outside {low} .. {high}")
    return value


@dataclass(frozen=True)
class _Layout:
    """How a file stores its binary data: header word, byte order, compressor."""

    word: str  # struct code of a header word
    order: str  # "<" or ">"
    compressor: str | None

    @property
    def word_size(self) -> int:
        return struct.calcsize(self.word)


def _layout(path: Path, root: _Element) -> _Layout:
    header = root.attrs.get("header_type", "UInt32")
    if header not in HEADER_SIZE:
        _refuse(path, f"{root.where()} header_type={header!r} is not UInt32 or UInt64")
    order = root.attrs.get("byte_order", "LittleEndian")
    if order not in ("LittleEndian", "BigEndian"):
        _refuse(path, f"{root.where()} byte_order={order!r} is not LittleEndian or BigEndian")
    compressor = root.attrs.get("compressor") or None
    if compressor is not None and compressor not in MAX_RATIO:
        _refuse(path, f"{root.where()} compressor={compressor!r} is not one VTK has")
    return _Layout("I" if header == "UInt32" else "Q", "<" if order == "LittleEndian" else ">", compressor)


@dataclass
class _Payload:
    """An array's stored data: how many uncompressed bytes it holds, and how to get them."""

    size: int  # uncompressed bytes (ascii: values)
    blocks: list = field(default_factory=list)  # (compressed bytes, uncompressed size) or one raw chunk
    compressed: bool = False
    values: list | None = None  # ascii tokens


def _words(layout: _Layout, data: bytes, count: int) -> tuple[int, ...]:
    return struct.unpack(f"{layout.order}{count}{layout.word}", data[: count * layout.word_size])


def _binary(path: Path, node: _Element, layout: _Layout, data: bytes, pos: int, end: int) -> _Payload:
    """An appended raw array at ``data[pos:]`` (not past ``end``): its header checked against the bytes."""
    ws = layout.word_size
    where = node.where()
    if layout.compressor is None:
        if pos + ws > end:
            _refuse(path, f"{where}: its data header at byte {pos} lies beyond the data's end ({end})")
        (size,) = _words(layout, data[pos:], 1)
        if pos + ws + size > end:
            held = max(end - pos - ws, 0)
            _refuse(path, f"{where}: its header declares {size} bytes, the file holds {held}")
        return _Payload(size, [data[pos + ws: pos + ws + size]])
    if pos + 3 * ws > end:
        _refuse(path, f"{where}: its compression header at byte {pos} lies beyond the data's end ({end})")
    blocks, block_size, last_size = _words(layout, data[pos:], 3)
    if pos + (3 + blocks) * ws > end:
        _refuse(path, f"{where}: its compression header declares {blocks} blocks, more than the file holds")
    sizes = _words(layout, data[pos + 3 * ws:], blocks)
    start = pos + (3 + blocks) * ws
    if start + sum(sizes) > end:
        _refuse(path, f"{where}: its {blocks} compressed block(s) declare {sum(sizes)} bytes, the file holds "
                      f"{end - start}")
    return _compressed_payload(path, where, layout, blocks, block_size, last_size, sizes, data, start)


def _compressed_payload(path, where, layout, blocks, block_size, last_size, sizes, data, start) -> _Payload:
    ratio = MAX_RATIO[layout.compressor]
    full = [block_size] * blocks
    if blocks and last_size:
        full[-1] = last_size
    for k, (usize, csize) in enumerate(zip(full, sizes, strict=True)):
        if usize > ratio * csize + _RATIO_SLACK:
            _refuse(path, f"{where}: compressed block {k} claims {usize} bytes from {csize} "
                          f"(more than {layout.compressor} can give)")
    if blocks == 1 and last_size and block_size > ratio * sizes[0] + _RATIO_SLACK + (1 << 26):
        _refuse(path, f"{where}: its block size {block_size} is out of proportion to its one block")
    chunks, at = [], start
    for usize, csize in zip(full, sizes, strict=True):
        chunks.append((data[at: at + csize], usize))
        at += csize
    return _Payload(sum(full), chunks, compressed=True)


def _b64(path: Path, where: str, text: bytes) -> bytes:
    try:
        return base64.b64decode(text, validate=False)
    except (binascii.Error, ValueError) as exc:
        _refuse(path, f"{where}: its base64 data are damaged ({exc})")


def _base64(path: Path, node: _Element, layout: _Layout, text: bytes) -> _Payload:
    """Base64 data (inline binary, or appended base64 from the array's offset on)."""
    ws, where = layout.word_size, node.where()
    text = re.sub(rb"\s+", b"", text)

    def chars(nbytes: int) -> int:
        return 4 * math.ceil(nbytes / 3)

    if layout.compressor is None:
        head = _b64(path, where, text[: chars(ws)])
        if len(head) < ws:
            _refuse(path, f"{where}: its base64 data end before their header")
        (size,) = _words(layout, head, 1)
        body = _b64(path, where, text[: chars(ws + size)])
        if len(body) < ws + size:  # header and data encoded together
            body = _b64(path, where, text[chars(ws):])
            if len(body) < size:
                _refuse(path, f"{where}: its header declares {size} bytes, the base64 data hold {len(body)}")
            return _Payload(size, [body[:size]])
        return _Payload(size, [body[ws: ws + size]])
    head = _b64(path, where, text[: chars(3 * ws)])
    if len(head) < 3 * ws:
        _refuse(path, f"{where}: its base64 data end before their compression header")
    blocks, block_size, last_size = _words(layout, head, 3)
    if chars((3 + blocks) * ws) > len(text):
        _refuse(path, f"{where}: its compression header declares {blocks} blocks, more than the file holds")
    head = _b64(path, where, text[: chars((3 + blocks) * ws)])
    sizes = _words(layout, head[3 * ws:], blocks)
    body = _b64(path, where, text[chars((3 + blocks) * ws): chars((3 + blocks) * ws) + chars(sum(sizes))])
    if len(body) < sum(sizes):
        _refuse(path, f"{where}: its {blocks} compressed block(s) declare {sum(sizes)} bytes, the base64 "
                      f"data hold {len(body)}")
    return _compressed_payload(path, where, layout, blocks, block_size, last_size, sizes, body, 0)


def _payload(path: Path, node: _Element, layout: _Layout, appended) -> _Payload:
    fmt = node.attrs.get("format", "ascii")
    if fmt == "ascii":
        values = "".join(node.text).split()
        return _Payload(len(values), values=values)
    if fmt == "binary":
        return _base64(path, node, layout, "".join(node.text).encode("ascii", "replace"))
    if fmt != "appended":
        _refuse(path, f"{node.where()} format={fmt!r} is not ascii, binary or appended")
    if appended is None:
        _refuse(path, f"{node.where()} is appended but the file has no <AppendedData>")
    data, base, end, encoding = appended
    offset = _count(path, node, "offset")
    if base + offset >= end:
        _refuse(path, f"{node.where()} attribute offset={offset} lies beyond the appended data ({end - base} "
                      "bytes)")
    if encoding == "base64":
        return _base64(path, node, layout, data[base + offset: end])
    return _binary(path, node, layout, data, base + offset, end)


def _decoded(path: Path, node: _Element, layout: _Layout, payload: _Payload, count: int) -> np.ndarray | None:
    """The first ``count`` values of an integer array (offsets, connectivity); None if not decodable here."""
    kind = node.attrs.get("type")
    if kind not in _NUMPY_TYPE or kind.startswith("Float"):
        _refuse(path, f"{node.where()} type={kind!r}: cell offsets and connectivity must be integers")
    if payload.values is not None:
        try:
            return np.array([int(v) for v in payload.values[:count]], dtype=np.int64)
        except ValueError:
            _refuse(path, f"{node.where()} holds a value that is not an integer")
    if payload.compressed and layout.compressor != "vtkZLibDataCompressor":
        return None
    raw = bytearray()
    for chunk in payload.blocks:
        if payload.compressed:
            block, usize = chunk
            try:
                raw += zlib.decompressobj().decompress(block, usize)
            except zlib.error as exc:
                _refuse(path, f"{node.where()}: a compressed block is damaged ({exc})")
        else:
            raw += chunk
    dtype = np.dtype(layout.order + _NUMPY_TYPE[kind][0] + str(ITEM_SIZE[kind]))
    if len(raw) < count * dtype.itemsize:
        _refuse(path, f"{node.where()}: its data decompress to {len(raw)} bytes, {count * dtype.itemsize} "
                      "declared")
    return np.frombuffer(bytes(raw), dtype=dtype, count=count).astype(np.int64)


def _array_check(path: Path, node: _Element, layout: _Layout, appended, tuples: int | None) -> _Payload:
    """Types, counts and sizes of one ``<DataArray>``: VTK will allocate ``tuples x components`` values."""
    kind = node.attrs.get("type")
    if kind not in ITEM_SIZE:
        _refuse(path, f"{node.where()} type={kind!r} is not a VTK data type")
    components = _count(path, node, "NumberOfComponents", default=1, low=1, high=MAX_COMPONENTS)
    declared = _count(path, node, "NumberOfTuples", default=-1) if "NumberOfTuples" in node.attrs else None
    if tuples is None:
        tuples = declared if declared is not None else 0
    payload = _payload(path, node, layout, appended)
    unit = 1 if payload.values is not None else ITEM_SIZE[kind]
    values = tuples * (1 if kind == "String" else components)
    need = math.ceil(values / 8) if kind == "Bit" else values * unit
    if payload.size < need:
        have = f"{payload.size} value(s)" if payload.values is not None else f"{payload.size} bytes"
        _refuse(path, f"{node.where()} declares {tuples} tuple(s) x {components} component(s) of {kind}, its "
                      f"data hold {have}")
    return payload


def _appended(path: Path, data: bytes, at: int, line: int):
    """(data, where the appended bytes start, where they end, encoding) of ``<AppendedData>`` at ``at``."""
    tag = re.match(rb"<AppendedData\b([^>]*)>", data[at:])
    if tag is None:
        _refuse(path, f"line {line}: its <AppendedData> tag is not closed")
    found = re.search(rb'\sencoding\s*=\s*"([^"]*)"', tag.group(1))
    encoding = found.group(1).decode("ascii", "replace") if found else "raw"
    if encoding not in ("raw", "base64"):
        _refuse(path, f"line {line}: <AppendedData> encoding={encoding!r} is not raw or base64")
    marker = data.find(b"_", at + tag.end())
    if marker < 0:
        _refuse(path, f"line {line}: its <AppendedData> has no '_' before the data")
    end = data.rfind(b"</AppendedData>")
    return data, marker + 1, end if end > marker else len(data), encoding


def check_polydata_file(path, data: bytes) -> None:
    """Refuse a ``.vtp`` whose declared sizes its bytes cannot back (see the module docstring).

    Parameters
    ----------
    path : Path
        The file (named in the message).
    data : bytes
        Its contents.

    Raises
    ------
    ValueError
        "cannot read PATH: line N: <DataArray Name='Points'> declares ..."
    """
    path = Path(path)
    at = data.find(b"<AppendedData")
    head = data if at < 0 else data[:at]
    root = _parse(path, head, final=at < 0, kind="PolyData")
    layout = _layout(path, root)
    appended = _appended(path, data, at, head.count(b"\n") + 1) if at >= 0 else None
    for piece in _iter(root, "Piece"):
        _check_piece(path, piece, layout, appended)
    for node in _iter(root, "FieldData"):  # the data set's own (beside the pieces) and the pieces'
        for array in (c for c in node.children if c.tag in ("DataArray", "Array")):
            _array_check(path, array, layout, appended, None)


def _iter(node: _Element, tag: str):
    for child in node.children:
        if child.tag == tag:
            yield child
        yield from _iter(child, tag)


def _check_piece(path: Path, piece: _Element, layout: _Layout, appended) -> None:
    counts = {name: _count(path, piece, name, default=0) for name in PIECE_COUNTS}
    points = counts["NumberOfPoints"]
    cells = sum(counts[name] for name in PIECE_COUNTS[1:])
    for part in piece.children:
        arrays = [c for c in part.children if c.tag in ("DataArray", "Array")]
        if part.tag == "PointData" or part.tag == "Points":
            for node in arrays:
                _array_check(path, node, layout, appended, points)
            three = _count(path, arrays[0], "NumberOfComponents", default=1, low=1) == 3 if arrays else True
            if part.tag == "Points" and points and not three:
                _refuse(path, f"{arrays[0].where()}: points must have 3 components")
        elif part.tag == "CellData":
            for node in arrays:
                _array_check(path, node, layout, appended, cells)
        elif part.tag in _CELL_ELEMENTS:
            _check_cells(path, part, arrays, layout, appended, counts[_CELL_ELEMENTS[part.tag]], points)


def _check_cells(path, part, arrays, layout, appended, count, points) -> None:
    """``offsets`` (one per cell) within the ``connectivity``, whose ids name existing points."""
    named = {node.attrs.get("Name"): node for node in arrays}
    if count == 0:
        for node in arrays:
            _array_check(path, node, layout, appended, 0)
        return
    for name in ("offsets", "connectivity"):
        if name not in named:
            _refuse(path, f"line {part.line}: <{part.tag}> of {count} cell(s) has no '{name}' array")
    offsets_node, connectivity_node = named["offsets"], named["connectivity"]
    payload = _array_check(path, offsets_node, layout, appended, count)
    offsets = _decoded(path, offsets_node, layout, payload, count)
    connectivity_payload = _array_check(path, connectivity_node, layout, appended, 0)
    if offsets is None:
        return
    unit = 1 if connectivity_payload.values is not None else ITEM_SIZE[connectivity_node.attrs["type"]]
    available = connectivity_payload.size // unit
    if np.any(offsets < 0) or np.any(np.diff(offsets) < 0) or offsets[-1] > available:
        _refuse(path, f"{offsets_node.where()}: the cell offsets must rise from 0 to at most the "
                      f"{available} connectivity entries, got {offsets[:3].tolist()} ... {int(offsets[-1])}")
    ids = _decoded(path, connectivity_node, layout, connectivity_payload, int(offsets[-1]))
    if ids is not None and ids.size and (ids.min() < 0 or ids.max() >= points):
        bad = int(ids[(ids < 0) | (ids >= points)][0])
        _refuse(path, f"{connectivity_node.where()}: point id {bad} outside the {points} point(s)")


def check_multiblock_file(path, data: bytes) -> list[str]:
    """Refuse a ``.vtm`` with bad block indices or file names; the block files it names, in order.

    A block's ``file`` must be a relative name inside the folder of the
    ``.vtm`` (no ``..`` out of it, no absolute path, no component longer than
    255 bytes); the ``index`` of the blocks at one level must be 0 .. n-1
    (VTK crashes on -1 and allocates up to the largest).

    Raises
    ------
    ValueError
        "cannot read PATH: line N: <DataSet> ..."
    """
    path = Path(path)
    root = _parse(path, data, final=True, kind="MultiBlock")
    if root.tag != "VTKFile" or root.attrs.get("type") != "vtkMultiBlockDataSet":
        _refuse(path, "not a VTK XML MultiBlock file")
    files: list[str] = []
    for top in root.children:
        if top.tag == "vtkMultiBlockDataSet":
            _check_blocks(path, top, files)
    return files


def _check_blocks(path: Path, node: _Element, files: list[str]) -> None:
    children = [c for c in node.children if c.tag in ("Block", "DataSet", "Piece")]
    seen: dict[int, _Element] = {}
    for child in children:
        if "index" in child.attrs:
            index = _count(path, child, "index", high=len(children) - 1)
            if index in seen:
                _refuse(path, f"{child.where()} repeats index {index} of line {seen[index].line}")
            seen[index] = child
        if child.tag in ("Block", "Piece") and child.children:  # a nested multiblock or multipiece
            _check_blocks(path, child, files)
        elif child.attrs.get("file"):
            files.append(_block_name(path, child))


def _block_name(path: Path, node: _Element) -> str:
    name = node.attrs["file"]
    where = node.where()
    shown = name if len(name) <= 60 else name[:60] + f"... ({len(name)} characters)"
    if "\x00" in name or len(os.fsencode(name)) > PATH_MAX or any(
            len(os.fsencode(part)) > NAME_MAX for part in re.split(r"[/\\]", name)):
        _refuse(path, f"{where} names a block file {shown!r} that no file system holds (a name part over "
                      f"{NAME_MAX} bytes or a path over {PATH_MAX})")
    relative = Path(name)
    if relative.is_absolute() or ".." in relative.parts:
        _refuse(path, f"{where} names a block file {shown!r} outside the folder of the .vtm")
    try:
        folder = path.parent.resolve()
        target = (folder / relative).resolve()
    except (OSError, RuntimeError) as exc:  # a symbolic link loop (RuntimeError before Python 3.13)
        _refuse(path, f"{where} names a block file {shown!r} that cannot be followed ({exc})")
    if folder not in target.parents:
        _refuse(path, f"{where} names a block file {shown!r} that leads outside the folder of the .vtm "
                      f"(to {target})")
    return name
