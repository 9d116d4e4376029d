"""VTK XML section files checked before VTK reads them (sectiontps.filters.vtkxml, issue 13).

VTK's readers crash the process (segfault, ``std::bad_alloc``) on some
damaged sizes; each such file must give a ValueError naming the file and
the element's line instead. The damaged files are read in a forked child,
so that a check that lets one through fails this test instead of killing
the test run.
"""

from __future__ import annotations

import multiprocessing
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from sectiontps.filters.readers import read_multiblock_file, read_polydata_file

DATA = Path(__file__).resolve().parents[2] / "data"
BLOCK = DATA / "demo_stack" / "demo_stack_24.vtp"  # appended, zlib-compressed, UInt32 headers
ASCII = DATA / "sample_fixed.vtp"  # ascii arrays


def _child(conn, fn, args):
    try:
        fn(*args)
    except ValueError as exc:
        conn.send(("ValueError", str(exc)))
    except BaseException as exc:  # reported to the parent, which fails the test
        conn.send((type(exc).__name__, str(exc)))
    else:
        conn.send(("ok", ""))


def _outcome(fn, *args, timeout: float = 60.0) -> tuple[str, str]:
    """``fn(*args)`` in a forked child: ("ValueError", message), ("ok", ""), another type, or a crash."""
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, fn, args))
    proc.start()
    child.close()
    got = parent.recv() if parent.poll(timeout) else None
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return "hang", ""
    return got if got is not None else ("crash", f"exit code {proc.exitcode}")


def _attribute(data: bytes, name: str, value: str, occurrence: int = 0) -> bytes:
    found = list(re.finditer(rb'\b' + name.encode() + rb'="([^"]*)"', data))[occurrence]
    return data[: found.start(1)] + value.encode() + data[found.end(1):]


ENCODINGS = [(mode, compress, encode, header64)
             for mode in ("ascii", "binary", "appended") for compress in (False, True)
             for encode in ((False, True) if mode == "appended" else (False,)) for header64 in (False, True)]


@pytest.mark.parametrize(
    ("mode", "compress", "encode", "header64"), ENCODINGS,
    ids=[f"{m}-{'zlib' if c else 'raw'}{'-base64' if e else ''}-{'UInt64' if h else 'UInt32'}"
         for m, c, e, h in ENCODINGS],
)
def test_every_encoding_vtk_writes_passes_the_check_and_reads_the_same(tmp_path, mode, compress, encode,
                                                                       header64):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    source = pv.read(BLOCK)
    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(source)
    writer.SetFileName(str(tmp_path / "s.vtp"))
    {"ascii": writer.SetDataModeToAscii, "binary": writer.SetDataModeToBinary,
     "appended": writer.SetDataModeToAppended}[mode]()
    if not compress:
        writer.SetCompressorTypeToNone()
    writer.SetEncodeAppendedData(encode)
    if header64:
        writer.SetHeaderTypeToUInt64()
    assert writer.Write() == 1
    got = read_polydata_file(tmp_path / "s.vtp")
    np.testing.assert_array_equal(got.points, source.points)
    np.testing.assert_array_equal(got.lines, source.lines)
    assert got.array_names == source.array_names


def test_a_file_pyvista_saved_passes_the_check(tmp_path):
    source = pv.read(ASCII)
    source.save(tmp_path / "s.vtp")
    assert read_polydata_file(tmp_path / "s.vtp").n_points == source.n_points


@pytest.mark.parametrize(
    ("source", "change", "pattern"),
    [
        (BLOCK, lambda b: b[:4510] + b[4613:],
         r"line 14: <DataArray Name='TruePoints'>: its compression header"),
        (BLOCK, lambda b: _attribute(b, "NumberOfTuples", "-1"),
         r"line 4: <DataArray Name='SectionZ'> attribute NumberOfTuples='-1' is not a count"),
        (ASCII, lambda b: _attribute(b, "NumberOfTuples", "99999999999"),
         r"line 5: <DataArray Name='TrueRotationDeg'> declares 99999999999 tuple\(s\) x 1 component\(s\) of "
         r"Float64, its data hold 1 value\(s\)"),
        (BLOCK, lambda b: _attribute(b, "NumberOfTuples", "2147483648"), r"declares 2147483648 tuple"),
        (ASCII, lambda b: _attribute(b, "NumberOfComponents", "-1"),
         r"NumberOfComponents='-1' is not a count"),
        (BLOCK, lambda b: _attribute(b, "NumberOfComponents", "4294967296"),
         r"NumberOfComponents=4294967296 is outside 1 \.\. 4096"),
        (BLOCK, lambda b: _attribute(b, "NumberOfPoints", "99999999999"),
         r"<DataArray Name='TruePoints'> declares 99999999999 tuple\(s\) x 3 component\(s\) of Float32"),
        (BLOCK, lambda b: _attribute(b, "offset", "1e308"), r"attribute offset='1e308' is not a count"),
        (BLOCK, lambda b: _attribute(b, "offset", "999999"),
         r"attribute offset=999999 lies beyond the appended"),
        (ASCII, lambda b: b.replace(b'type="Float64"', b'type="Float77"', 1),
         r"type='Float77' is not a VTK data"),
    ],
    ids=["block-header-cut", "tuples-minus-1", "tuples-huge-ascii", "tuples-2-31", "components-minus-1",
         "components-2-32", "points-huge", "offset-1e308", "offset-past-end", "type-unknown"],
)
def test_sizes_vtk_would_crash_on_are_refused_naming_file_and_line(tmp_path, source, change, pattern):
    path = tmp_path / source.name
    path.write_bytes(change(source.read_bytes()))
    kind, message = _outcome(read_polydata_file, path)
    assert kind == "ValueError", (kind, message)
    assert message.startswith(f"cannot read {path}: ")
    assert re.search(pattern, message), message


def _ascii_cells(tmp_path, connectivity: str, offsets: str) -> Path:
    text = ASCII.read_text()
    lines = re.search(r'<Lines>.*?</Lines>', text, re.S).group()
    new = re.sub(r'(Name="connectivity"[^>]*>)[^<]*', lambda m: m.group(1) + connectivity, lines)
    new = re.sub(r'(Name="offsets"[^>]*>)[^<]*', lambda m: m.group(1) + offsets, new)
    path = tmp_path / "s.vtp"
    path.write_text(text.replace(lines, new))
    return path


def test_cell_offsets_and_point_ids_are_checked(tmp_path):
    points = pv.read(ASCII).n_points
    path = _ascii_cells(tmp_path, "0 1 2", "3")  # one line of 3 points: fine
    assert read_polydata_file(path).n_cells == 1
    for connectivity, offsets, pattern in [
        ("0 1 2", "99999999999", r"the cell offsets must rise from 0 to at most the 3 connectivity entries"),
        ("0 1 2", "-1", r"the cell offsets must rise"),
        (f"0 1 {points}", "3", rf"point id {points} outside the {points} point\(s\)"),
        ("0 -5 2", "3", r"point id -5 outside"),
        ("0 1 x", "3", r"holds a value that is not an integer"),
    ]:
        path = _ascii_cells(tmp_path, connectivity, offsets)
        kind, message = _outcome(read_polydata_file, path)
        assert kind == "ValueError", (connectivity, offsets, kind, message)
        assert re.search(pattern, message), message


@pytest.mark.parametrize(
    ("word", "pattern"),
    [
        (1, r"line 4: <DataArray Name='SectionZ'>: its block size 1073741824 is out of proportion"),
        (2, r"line 4: <DataArray Name='SectionZ'>: compressed block 0 claims 1073741824 bytes from 14"),
        (0, r"line 4: <DataArray Name='SectionZ'>: its compression header declares 1073741824 blocks"),
    ],
    ids=["block-size", "last-block-size", "block-count"],
)
def test_a_compression_header_claiming_more_than_the_file_can_give_is_refused(tmp_path, word, pattern):
    data = bytearray(BLOCK.read_bytes())
    base = data.index(b"_", data.index(b"<AppendedData")) + 1
    data[base + 4 * word: base + 4 * word + 4] = (1 << 30).to_bytes(4, "little")  # a header word: 1 GiB
    path = tmp_path / BLOCK.name
    path.write_bytes(bytes(data))
    kind, message = _outcome(read_polydata_file, path)
    assert kind == "ValueError", (kind, message)
    assert re.search(pattern, message), message


def test_non_finite_points_are_refused_naming_the_array(tmp_path):
    data = pv.read(ASCII)
    data.points[5, 1] = np.nan
    data.save(tmp_path / "s.vtp")
    with pytest.raises(ValueError, match=r"s\.vtp: its points hold non-finite values .* first at tuple 5"):
        read_polydata_file(tmp_path / "s.vtp")
    data = pv.read(ASCII)
    data.field_data["SectionZ"] = np.array([2.0, np.nan])
    data.save(tmp_path / "s.vtp")
    with pytest.raises(ValueError, match=r"its field array 'SectionZ' holds non-finite values .* tuple 1"):
        read_polydata_file(tmp_path / "s.vtp")


def test_a_users_own_array_may_hold_nan(tmp_path):
    """NaN for "not measured" in an array sectiontps does not read as geometry is the user's business."""
    data = pv.read(ASCII)
    data.point_data["Thickness"] = np.where(np.arange(data.n_points) == 7, np.nan, 1.0)
    data.save(tmp_path / "s.vtp")
    back = read_polydata_file(tmp_path / "s.vtp")
    assert np.isnan(back.point_data["Thickness"][7])
    assert back.n_points == data.n_points


# ---- .vtm ---------------------------------------------------------------------


@pytest.fixture
def stack(tmp_path):
    shutil.copytree(DATA / "demo_stack", tmp_path / "demo_stack")
    shutil.copyfile(DATA / "demo_stack.vtm", tmp_path / "demo_stack.vtm")
    return tmp_path / "demo_stack.vtm"


def test_the_demo_stack_reads(stack):
    assert read_multiblock_file(stack).n_blocks == 49


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        (b'index="32"', b'index="-1"', r"line 35: <DataSet> attribute index='-1' is not a count"),
        (b'index="32"', b'index="99999999"',
         r"line 35: <DataSet> attribute index=99999999 is outside 0 \.\. 48"),
        (b'index="32"', b'index="31"', r"line 35: <DataSet> repeats index 31 of line 34"),
        (b"demo_stack/demo_stack_7.vtp", b"1" * 5000, r"line 10: <DataSet> names a block file '1111.*\(5000 "
                                                       r"characters\)' that no file system holds"),
        (b"demo_stack/demo_stack_7.vtp", b"/etc/hostname", r"names a block file '/etc/hostname' outside the"),
        (b"demo_stack/demo_stack_7.vtp", b"demo_stack/../../x.vtp", r"outside the folder of the \.vtm"),
    ],
    ids=["index-minus-1", "index-huge", "index-twice", "name-5000", "absolute", "dot-dot"],
)
def test_bad_block_indices_and_names_are_refused_naming_the_line(stack, old, new, pattern):
    stack.write_bytes(stack.read_bytes().replace(old, new, 1))
    kind, message = _outcome(read_multiblock_file, stack)
    assert kind == "ValueError", (kind, message)
    assert message.startswith(f"cannot read {stack}: ")
    assert re.search(pattern, message), message


def test_a_block_symlinked_out_of_the_folder_is_refused(stack, tmp_path):
    outside = tmp_path.parent / f"{tmp_path.name}-outside.vtp"
    shutil.copyfile(DATA / "demo_stack" / "demo_stack_7.vtp", outside)
    link = stack.parent / "demo_stack" / "demo_stack_7.vtp"
    link.unlink()
    link.symlink_to(outside)
    try:
        with pytest.raises(ValueError, match=r"line 10: <DataSet> names a block file 'demo_stack/demo_stack_7"
                                             r"\.vtp' that leads outside the folder"):
            read_multiblock_file(stack)
    finally:
        outside.unlink()


def test_a_vtm_with_an_internal_dtd_is_refused(stack):
    text = stack.read_text()
    stack.write_text('<!DOCTYPE VTKFile [<!ENTITY a "b">]>\n' + text)
    with pytest.raises(ValueError, match=r"demo_stack\.vtm: refused XML at line 1, column \d+: a DTD with an "
                                         r"internal subset"):
        read_multiblock_file(stack)


# ---- legacy .vtk ----------------------------------------------------------------


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_legacy_files_pyvista_writes_are_read(tmp_path, binary):
    source = pv.read(BLOCK)
    source.save(tmp_path / "s.vtk", binary=binary)
    got = read_polydata_file(tmp_path / "s.vtk")
    np.testing.assert_allclose(got.points, source.points, rtol=1e-5)  # ascii keeps 6 digits
    assert got.n_cells == source.n_cells


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
@pytest.mark.parametrize(
    ("line", "new", "pattern"),
    [
        (b"FIELD FieldData 7", b"FIELD FieldData 99999999999",
         r"line 5: 'FIELD FieldData 99999999999' declares 99999999999 values, more than the file's"),
        (b"TrueRigidMatrix 1 16 double", b"TrueRigidMatrix 1 2147483648 double",
         r"declares 2147483648 values"),
        (b"POINTS 657 float", b"POINTS 4294967296 float", r"'POINTS 4294967296 float' declares 4294967296"),
        (b"FIELD FieldData 7", b"FIELD FieldData -1", r"'FIELD FieldData -1' declares a negative count"),
    ],
    ids=["field-count", "field-array-tuples", "points", "negative"],
)
def test_legacy_counts_beyond_the_file_are_refused_naming_the_line(tmp_path, binary, line, new, pattern):
    pv.read(BLOCK).save(tmp_path / "s.vtk", binary=binary)
    data = (tmp_path / "s.vtk").read_bytes()
    assert line in data
    (tmp_path / "s.vtk").write_bytes(data.replace(line, new, 1))
    kind, message = _outcome(read_polydata_file, tmp_path / "s.vtk")
    assert kind == "ValueError", (kind, message)
    assert message.startswith(f"cannot read {tmp_path / 's.vtk'}: ")
    assert re.search(pattern, message), message


def test_a_block_file_that_is_not_vtp_is_refused(stack):
    stack.write_bytes(stack.read_bytes().replace(b"demo_stack/demo_stack_7.vtp", b"demo_stack/grid.vtu", 1))
    pattern = r"demo_stack\.vtm: its block file 'demo_stack/grid\.vtu' is not \.vtp"
    with pytest.raises(ValueError, match=pattern):
        read_multiblock_file(stack)


def test_a_block_that_is_a_symlink_loop_is_refused(stack):
    link = stack.parent / "demo_stack" / "demo_stack_7.vtp"
    link.unlink()
    link.symlink_to(link)
    pattern = r"line 10: <DataSet> names a block file 'demo_stack/demo_stack_7\.vtp' that cannot be followed"
    with pytest.raises(ValueError, match=pattern):
        read_multiblock_file(stack)


def test_blocks_nested_in_a_block_or_a_piece_are_checked_too(stack):
    nested = ('<Block index="49" name="more"><Piece index="0"><DataSet index="0" file="../outside.vtp"/>'
              "</Piece></Block>")
    stack.write_bytes(stack.read_bytes().replace(b"</vtkMultiBlockDataSet>", nested.encode() +
                                                 b"</vtkMultiBlockDataSet>", 1))
    with pytest.raises(ValueError, match=r"names a block file '\.\./outside\.vtp' outside the folder"):
        read_multiblock_file(stack)


def test_a_nested_multiblock_vtk_writes_passes_the_check(tmp_path):
    section = pv.read(ASCII)
    inner = pv.MultiBlock([section, section.copy()])
    pv.MultiBlock({"first": section, "inner": inner}).save(tmp_path / "nested.vtm")
    got = read_multiblock_file(tmp_path / "nested.vtm")
    assert got.n_blocks == 2
    assert got["inner"].n_blocks == 2
    assert got["inner"][1].n_points == section.n_points
