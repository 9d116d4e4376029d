"""Every kind of bad input the fuzz suite tried, as one explicit case each: the corpus behind docs/fuzz.md.

Each case builds its input deterministically (from the real files, or
inline), runs the call in a child under the budgets (:mod:`harness`) and
checks the invariant: a valid result, or a ``ValueError`` (``FilterError``
for the filters) naming the file or the argument. A case that breaks it
today is a strict xfail whose reason says what is wrong; when the reader
or the core is fixed it XPASSes, and the mark comes off (with its entry in
:data:`fuzzing.KNOWN` and the row of docs/fuzz.md).

``python -m tests.fuzz.report`` (from the repository root) prints the table
of docs/fuzz.md from these cases as they behave now.
"""

from __future__ import annotations

import json
import shutil
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

import sectiontps.filters.readers
import sectiontps.filters.registration
import sectiontps.filters.stack
import sectiontps.filters.stack_files
import sectiontps.io
from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING

from .fuzzing import KNOWN
from .harness import run_case, violation
from .mutations import CUBE, DATA, DATASETS, JSER, TFORMS, add_odd_name, contour, copy_series, landmark_pair

FIXED, MOVING = landmark_pair()


@dataclass(frozen=True)
class Case:
    """One kind of bad input: where it goes, how it is built, what the invariant asks of it."""

    id: str
    what: str  # the input, as the user would describe it
    function: str  # what is called
    setup: Callable[[Path], Callable[[], object]]  # tmp folder -> the call
    names: tuple[str, ...] = ()  # the message must name one of these
    expect: str = "either"  # "fail": no result is right; "result": an error is wrong
    error: str = "ValueError"
    broken: str = ""  # why it breaks the invariant today (a strict xfail)
    check_in: str = ""  # the function that should check it
    datasets: bool = False  # needs ../shared/datasets
    memory: int = 1 << 30


# ---- building inputs --------------------------------------------------------


def _series_copy(tmp: Path, source: Path = CUBE, stem: str = "Cube_Ideal") -> Path:
    return copy_series(source, stem, tmp)


def _ser_with_odd_name(kind: str):
    def setup(tmp: Path):
        from sectiontps.io import read_reconstruct_series

        folder = tmp / "series"
        folder.mkdir()
        outside = tmp / "outside"
        outside.mkdir()
        ser = _series_copy(folder)
        add_odd_name(ser, kind, outside)
        return lambda: read_reconstruct_series(ser)

    return setup


def _ser_with_stray_number(number: str):
    def setup(tmp: Path):
        from sectiontps.io import read_reconstruct_series

        ser = _series_copy(tmp)
        shutil.copyfile(tmp / "Cube_Ideal.3", tmp / f"Cube_Ideal.{number}")
        return lambda: read_reconstruct_series(ser)

    return setup


def _ser_with_section_text(change: Callable[[str], str], name: str = "Cube_Ideal.3"):
    def setup(tmp: Path):
        from sectiontps.io import read_reconstruct_series

        ser = _series_copy(tmp)
        section = tmp / name
        section.write_text(change(section.read_text()))
        return lambda: read_reconstruct_series(ser)

    return setup


def _ser_with_section_bytes(change: Callable[[bytes], bytes], name: str = "Cube_Ideal.3"):
    def setup(tmp: Path):
        from sectiontps.io import read_reconstruct_series

        ser = _series_copy(tmp)
        section = tmp / name
        section.write_bytes(change(section.read_bytes()))
        return lambda: read_reconstruct_series(ser)

    return setup


def _first_transform(text: str, xcoef: str, dim: str = "6") -> str:
    start = text.index("<Transform")
    end = text.index(">", start)
    return text[:start] + f'<Transform dim="{dim}" xcoef="{xcoef}" ycoef=" 0 0 1 0 0 0"' + text[end:]


def _last_points(text: str, points: str) -> str:
    at = text.rindex('points="')
    end = text.index('"', at + 8)
    return text[: at + 8] + points + text[end:]


def _first_points(text: str, points: str) -> str:
    at = text.index('points="')
    end = text.index('"', at + 8)
    return text[: at + 8] + points + text[end:]


BILLION_LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE Section [<!ENTITY a "aaaaaaaaaa">'
                  + "".join(f'<!ENTITY {b} "{("&" + a + ";") * 10}">'
                            for a, b in zip("abcdefgh", "bcdefghi", strict=True))
                  + ']>\n<Section index="3" thickness="0.05"><Transform dim="0" xcoef="0 1 0 0 0 0" '
                    'ycoef="0 0 1 0 0 0"><Contour name="&i;" closed="true" points="0 0, 1 0, 0 1,"/>'
                    "</Transform></Section>\n")
EXTERNAL_ENTITY = ('<?xml version="1.0"?>\n<!DOCTYPE Section [<!ENTITY x SYSTEM "file:///etc/hostname">]>\n'
                   '<Section index="3" thickness="0.05"><Transform dim="0" xcoef="0 1 0 0 0 0" '
                   'ycoef="0 0 1 0 0 0"><Contour name="&x;" closed="true" points="0 0, 1 0, 0 1,"/>'
                   "</Transform></Section>\n")


def _jser(change: Callable[[dict], object], raw: Callable[[str], str] | None = None):
    def setup(tmp: Path):
        from sectiontps.io import read_pyreconstruct

        doc = json.loads(JSER.read_text())
        changed = change(doc)
        text = json.dumps(doc if changed is None else changed)
        path = tmp / "shapes1.jser"
        path.write_text(text if raw is None else raw(text))
        return lambda: read_pyreconstruct(path)

    return setup


def _jser_bytes(change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.io import read_pyreconstruct

        path = tmp / "shapes1.jser"
        path.write_bytes(change(JSER.read_bytes()))
        return lambda: read_pyreconstruct(path)

    return setup


def _set(path: tuple, value):
    def change(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _mark(path: tuple):
    return _set(path, "__FUZZ__")


def _raw(token: str):
    return lambda text: text.replace('"__FUZZ__"', token, 1)


def _sections_keyed(doc):
    first, second = doc["sections"][0], doc["sections"][1]
    doc["sections"] = {"0": first, "1": second, "01": json.loads(json.dumps(second))}


def _tforms(text: str | bytes, mag=0.00254):
    def setup(tmp: Path):
        from sectiontps.io import read_transform_list

        path = tmp / "tforms.txt"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        return lambda: read_transform_list(path, mag=mag)

    return setup


LANDMARKS = np.array([[0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0], [5, 12, 0]], float)


def _landmarks(name: str, change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.io import read_landmarks, write_landmarks

        path = tmp / name
        write_landmarks(path, [f"L{i}" for i in range(5)], LANDMARKS)
        path.write_bytes(change(path.read_bytes()))
        return lambda: read_landmarks(path)

    return setup


def _json_value(key: str, token: str):
    """Replace the first value of ``key`` in a JSON file's text by the raw ``token``."""

    def change(data: bytes) -> bytes:
        text = data.decode()
        at = text.index(f'"{key}"')
        colon = text.index(":", at) + 1
        depth, end = 0, colon
        while True:
            ch = text[end]
            if ch in "[{":
                depth += 1
            elif ch in "]}":
                if depth == 0:
                    break
                depth -= 1
            elif ch == "," and depth == 0:
                break
            end += 1
        return (text[:colon] + " " + token + text[end:]).encode()

    return change


def _fcsv_field(value: str):
    def change(data: bytes) -> bytes:
        lines = data.decode().splitlines(keepends=True)
        last = lines[-1].split(",")
        last[11] = value
        lines[-1] = ",".join(last)
        return "".join(lines).encode()

    return change


def _itk(name: str, change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.io import (
            read_displacement_field,
            read_itk_transform,
            write_displacement_field,
            write_itk_transform,
        )

        path = tmp / name
        if name.endswith(".tfm"):
            write_itk_transform(path, [[0.9, -0.2, 5.0], [0.2, 0.9, -3.0], [0, 0, 1]], center=(1.0, 2.0))
            read = read_itk_transform
        else:
            field = np.sin(np.arange(40, dtype=float)).reshape(4, 5, 2)
            write_displacement_field(path, field, (0.0, 0.0), (1.0, 2.0))
            read = read_displacement_field
        path.write_bytes(change(path.read_bytes()))
        return lambda: read(path)

    return setup


def _replace(old: bytes, new: bytes, count: int = 1):
    return lambda data: data.replace(old, new, count)


def _line(prefix: bytes, new: bytes):
    def change(data: bytes) -> bytes:
        start = data.index(prefix)
        end = data.index(b"\n", start)
        return data[:start] + new + data[end:]

    return change


def _vtp(change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.filters.readers import read_polydata_file

        path = tmp / "sample_fixed.vtp"
        path.write_bytes(change((DATA / "sample_fixed.vtp").read_bytes()))
        return lambda: read_polydata_file(path)

    return setup


def _block(name: str, change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.filters.readers import read_polydata_file

        path = tmp / name
        path.write_bytes(change((DATA / "demo_stack" / name).read_bytes()))
        return lambda: read_polydata_file(path)

    return setup


def _attribute(name: str, value: str):
    """Set the first ``name="..."`` attribute of a VTK XML file's bytes to ``value``."""

    def change(data: bytes) -> bytes:
        at = data.index(b" " + name.encode() + b'="') + len(name) + 3
        return data[:at] + value.encode() + data[data.index(b'"', at):]

    return change


def _nan_point(tmp: Path):
    from sectiontps.filters.readers import read_polydata_file

    section = pv.read(DATA / "sample_fixed.vtp")
    section.points[5, 1] = np.nan
    path = tmp / "sample_fixed.vtp"
    section.save(path)
    return lambda: read_polydata_file(path)


def _legacy(change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.filters.readers import read_polydata_file

        path = tmp / "demo_stack_24.vtk"
        pv.read(DATA / "demo_stack" / "demo_stack_24.vtp").save(path, binary=True)
        path.write_bytes(change(path.read_bytes()))
        return lambda: read_polydata_file(path)

    return setup


def _vtm(change: Callable[[bytes], bytes]):
    def setup(tmp: Path):
        from sectiontps.filters.stack_files import read_stack

        shutil.copytree(DATA / "demo_stack", tmp / "demo_stack")
        path = tmp / "demo_stack.vtm"
        path.write_bytes(change((DATA / "demo_stack.vtm").read_bytes()))
        return lambda: read_stack(path)

    return setup


def _core(call: Callable[[], object]):
    return lambda tmp: call


def _register(fixed=FIXED, moving=MOVING, **options):
    def call():
        from sectiontps import register

        return register(fixed, moving, **options)

    return _core(call)


def _fit_tps(fixed=FIXED, moving=MOVING, **options):
    def call():
        from sectiontps import fit_tps

        return fit_tps(fixed, moving, **options)

    return _core(call)


def _procrustes(fixed=FIXED, moving=MOVING, **options):
    def call():
        from sectiontps import register_procrustes

        return register_procrustes(fixed, moving, **options)

    return _core(call)


def _match(fixed=None, moving=None, **options):
    def call():
        from sectiontps.correspondence import match_sections

        a = contour() if fixed is None else fixed
        b = contour(phase=0.4, shift=(3, -2)) if moving is None else moving
        return match_sections(a, b, **{"count": 32, **options})

    return _core(call)


def _stack(z1=2.0, organ1=None, **options):
    def call():
        from sectiontps.stack import register_stack

        sections = [(2.0 * k, {"organ": contour(48, phase=0.1 * k, shift=(k, -k))}) for k in range(3)]
        sections[1] = (z1, {"organ": sections[1][1]["organ"] if organ1 is None else organ1})
        return register_stack(sections, **{"method": "procrustes", "match_options": {"count": 24}, **options})

    return _core(call)


def _threads(n: int = 300, threads: int = 8):
    """``register`` from several threads at once; then BLAS must be as it was (the harness compares)."""

    def call():
        from sectiontps import register

        fixed, moving = landmark_pair(n, seed=1)
        results = [None] * threads

        def work(i):
            results[i] = register(fixed, moving).rotation_deg

        pool = [threading.Thread(target=work, args=(i,)) for i in range(threads)]
        for t in pool:
            t.start()
        for t in pool:
            t.join()
        serial = register(fixed, moving).rotation_deg
        if any(r != serial for r in results):
            msg = f"threads disagree with the serial run: {results} vs {serial}"
            raise AssertionError(msg)
        return results

    return _core(call)


def _sample_pair():
    return pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)


def _sections_filter(change_moving: Callable | None = None, **options):
    def setup(tmp):
        fixed, moving = _sample_pair()
        if change_moving is not None:
            change_moving(moving)
        return lambda: sectiontps.filters.registration.register_sections(fixed, moving, **options)

    return setup


def _uint64_ids(moving):
    ids = np.asarray(moving.point_data["LandmarkId"]).astype(np.int64)
    moving.point_data["LandmarkId"] = ids.astype(np.uint64)


def _nan_landmark(moving):
    ids = np.asarray(moving.point_data["LandmarkId"])
    moving.points[np.flatnonzero(ids >= 0)[3], 0] = np.nan


def _huge_points(moving):
    moving.points = np.asarray(moving.points) * 1e250


def _demo_sections(count: int = 3):
    blocks = sectiontps.filters.stack_files.read_stack(DATA / "demo_stack.vtm")
    return [blocks[i] for i in range(count)]


def _reconstruct(**options):
    def setup(tmp):
        few = _demo_sections()
        return lambda: sectiontps.filters.stack.reconstruct(
            few, **{"loft": None, "samples": 24, "method": "procrustes", **options})

    return setup


# ---- the corpus -------------------------------------------------------------

R = "read_reconstruct_series"
P = "read_pyreconstruct"
CASES = [
    # RECONSTRUCT series: odd file names beside NAME.ser
    Case("ser-stray-3000000", "a stray Cube_Ideal.3000000 beside the series", R,
         _ser_with_stray_number("3000000"), ("Cube_Ideal.3000000",), datasets=True),
    Case("ser-stray-30000000", "a stray Cube_Ideal.30000000 beside the series", R,
         _ser_with_stray_number("30000000"), ("Cube_Ideal.30000000",), datasets=True),
    Case("ser-stray-99999999999", "a stray Cube_Ideal.99999999999 beside the series", R,
         _ser_with_stray_number("99999999999"), ("Cube_Ideal.99999999999",), datasets=True),
    Case("ser-03-beside-3", "Cube_Ideal.03 beside Cube_Ideal.3", R, _ser_with_odd_name("03"),
         ("Cube_Ideal.03",), expect="fail", datasets=True),
    Case("ser-arabic-indic-3", "Cube_Ideal.\u0663 (Arabic-Indic 3) beside Cube_Ideal.3", R,
         _ser_with_odd_name("\u0663"), ("Cube_Ideal.\u0663",), expect="fail", datasets=True),
    Case("ser-fullwidth-3", "Cube_Ideal.\uff13 (full-width 3) beside Cube_Ideal.3", R,
         _ser_with_odd_name("\uff13"), ("Cube_Ideal.\uff13",), expect="fail", datasets=True),
    Case("ser-symlink-out", "Cube_Ideal.17 a symlink to a section file outside the folder", R,
         _ser_with_odd_name("link"), ("Cube_Ideal.17",), expect="fail", datasets=True),
    Case("ser-dangling-symlink", "Cube_Ideal.17 a dangling symlink", R, _ser_with_odd_name("dangling"),
         ("Cube_Ideal.17",), datasets=True),
    Case("ser-folder-as-section", "Cube_Ideal.17 is a folder", R, _ser_with_odd_name("dir"),
         ("Cube_Ideal.17",), datasets=True),
    Case("ser-minus-1", "Cube_Ideal.-1 beside the series", R, _ser_with_odd_name("-1"),
         ("Cube_Ideal.-1",), datasets=True),
    Case("ser-backup-file", "Cube_Ideal.3.bak beside the series", R, _ser_with_odd_name("3.bak"),
         ("Cube_Ideal.3.bak",), datasets=True),
    Case("ser-trailing-space", "'Cube_Ideal.3 ' (trailing space) beside Cube_Ideal.3", R,
         _ser_with_odd_name("3 "), ("Cube_Ideal.3 ",), datasets=True),
    # RECONSTRUCT section XML
    Case("ser-truncated-section", "Cube_Ideal.3 cut off in the middle", R,
         _ser_with_section_bytes(lambda b: b[: len(b) // 2]), ("Cube_Ideal.3",), datasets=True),
    Case("ser-empty-section", "Cube_Ideal.3 empty", R, _ser_with_section_bytes(lambda b: b""),
         ("Cube_Ideal.3",), datasets=True),
    Case("ser-non-utf8-section", "bytes ff fe in a contour name of Cube_Ideal.3", R,
         _ser_with_section_bytes(_replace(b'name="IdealCube"', b'name="Ideal\xff\xfeCube"')),
         ("Cube_Ideal.3",), datasets=True),
    Case("ser-transform-1e300", 'Cube_Ideal.3: <Transform dim="3" xcoef="1e300 1e300 ...">', R,
         _ser_with_section_text(lambda t: _first_transform(t, "1e300 1e300 1e300 1e300 1e300 1e300", "3")),
         ("Cube_Ideal.3",), datasets=True),
    Case("ser-transform-nan", 'Cube_Ideal.3: xcoef="nan 1 0 0 0 0"', R,
         _ser_with_section_text(lambda t: _first_transform(t, "nan 1 0 0 0 0")), ("Cube_Ideal.3",),
         datasets=True),
    Case("ser-transform-400-digits", "Cube_Ideal.3: an xcoef of 400 digits", R,
         _ser_with_section_text(lambda t: _first_transform(t, "9" * 400 + " 1 0 0 0 0")), ("Cube_Ideal.3",),
         datasets=True),
    Case("ser-points-1e308", 'Cube_Ideal.3: points "1e308 1e308, ..."', R,
         _ser_with_section_text(lambda t: _last_points(t, "1e308 1e308, 1 1, 2 0,")), ("Cube_Ideal.3",),
         datasets=True),
    Case("ser-domain-points-commas", 'Cube_Ideal.15 (a polynomial transform): its domain\'s points=",,,"',
         R, _ser_with_section_text(lambda t: _first_points(t, ",,,"), "Cube_Ideal.15"), ("Cube_Ideal.15",),
         datasets=True),
    Case("ser-points-odd-count", 'Cube_Ideal.3: points "1 2 3, 4"', R,
         _ser_with_section_text(lambda t: _last_points(t, "1 2 3, 4")), ("Cube_Ideal.3",), datasets=True),
    Case("ser-mag-0", 'Cube_Ideal.3: <Image mag="0">', R,
         _ser_with_section_text(lambda t: t.replace('mag="0.00254"', 'mag="0"', 1)), ("Cube_Ideal.3",),
         expect="fail", datasets=True),
    Case("ser-mag-minus-1", 'Cube_Ideal.3: <Image mag="-1">', R,
         _ser_with_section_text(lambda t: t.replace('mag="0.00254"', 'mag="-1"', 1)), ("Cube_Ideal.3",),
         expect="fail", datasets=True),
    Case("ser-thickness-nan", 'Cube_Ideal.3: thickness="nan"', R,
         _ser_with_section_text(lambda t: t.replace('thickness="0.05"', 'thickness="nan"', 1)),
         ("Cube_Ideal.3",), datasets=True),
    Case("ser-points-missing", "Cube_Ideal.3: a <Contour> without its points attribute", R,
         _ser_with_section_text(lambda t: _last_points(t, "").replace(' points=""', "")), ("Cube_Ideal.3",),
         datasets=True),
    Case("ser-extra-attribute", 'Cube_Ideal.3: an unknown attribute bogus="1" on <Section>', R,
         _ser_with_section_text(lambda t: t.replace("<Section ", '<Section bogus="1" ', 1)),
         ("Cube_Ideal.3",), datasets=True),
    Case("ser-billion-laughs", "Cube_Ideal.3: nested entities (billion laughs)", R,
         _ser_with_section_text(lambda t: BILLION_LAUGHS), ("Cube_Ideal.3",), expect="fail", datasets=True),
    Case("ser-external-entity", "Cube_Ideal.3: an external entity (file:///etc/hostname)", R,
         _ser_with_section_text(lambda t: EXTERNAL_ENTITY), ("Cube_Ideal.3",), expect="fail", datasets=True),
    Case("ser-internal-subset", "Cube_Ideal.3: a DTD internal subset declaring no entity", R,
         _ser_with_section_text(lambda t: t.replace('<!DOCTYPE Section SYSTEM "section.dtd">',
                                                    "<!DOCTYPE Section [<!ELEMENT Section ANY>]>", 1)),
         ("Cube_Ideal.3",), expect="fail", datasets=True),
    # PyReconstruct .jser
    Case("jser-non-utf8", "bytes ff fe in shapes1.jser", P,
         _jser_bytes(lambda b: b[:100] + b"\xff\xfe" + b[100:]), ("shapes1.jser",), datasets=True),
    Case("jser-truncated", "shapes1.jser cut off in the middle", P, _jser_bytes(lambda b: b[: len(b) // 2]),
         ("shapes1.jser",), datasets=True),
    Case("jser-thickness-400-digits", "a thickness of 400 digits", P,
         _jser(_mark(("sections", 1, "thickness")), _raw("9" * 400)), ("shapes1.jser",), datasets=True),
    Case("jser-tform-400-digits", "a tforms coefficient of 400 digits", P,
         _jser(_mark(("sections", 1, "tforms", "default", 0)), _raw("9" * 400)), ("shapes1.jser",),
         datasets=True),
    Case("jser-coordinate-400-digits", "a trace coordinate of 400 digits", P,
         _jser(_mark(("sections", 1, "contours", "star", 0, 0, 0)), _raw("9" * 400)), ("shapes1.jser",),
         datasets=True),
    Case("jser-thickness-1e999", "a thickness of 1e999", P,
         _jser(_mark(("sections", 1, "thickness")), _raw("1e999")), ("shapes1.jser",), datasets=True),
    Case("jser-thickness-NaN", "a thickness of NaN", P,
         _jser(_mark(("sections", 1, "thickness")), _raw("NaN")), ("shapes1.jser",), datasets=True),
    Case("jser-thickness-string", 'a thickness of "x"', P,
         _jser(_set(("sections", 1, "thickness"), "x")), ("shapes1.jser",), datasets=True),
    Case("jser-tforms-list", "tforms a list instead of a mapping", P,
         _jser(_set(("sections", 1, "tforms"), [1, 0, 0, 0, 1, 0])), ("shapes1.jser",), datasets=True),
    Case("jser-sections-1-and-01", 'sections keyed "1" and "01"', P, _jser(_sections_keyed),
         ("shapes1.jser",), datasets=True),
    Case("jser-alignment-list", 'series.alignment = ["a"]', P, _jser(_set(("series", "alignment"), ["a"])),
         ("shapes1.jser",), datasets=True),
    Case("jser-missing-sections", 'no "sections" key', P, _jser(lambda d: d.pop("sections") and None),
         ("shapes1.jser",), datasets=True),
    Case("jser-extra-key", "an unknown top-level key", P, _jser(_set(("bogus",), {"a": [1]})),
         ("shapes1.jser",), datasets=True),
    Case("jser-deep-nesting", "a value nested 100,000 lists deep", P,
         _jser(_mark(("sections", 1, "thickness")), _raw("[" * 100_000 + "]" * 100_000)), ("shapes1.jser",),
         datasets=True),
    Case("jser-million-digits", "a number of 10^6 digits", P,
         _jser(_mark(("sections", 1, "thickness")), _raw("9" * 1_000_000)), ("shapes1.jser",), datasets=True),
    # PyReconstruct transform list
    Case("tforms-non-utf8", "bytes ff fe in tforms.txt", "read_transform_list",
         _tforms(b"0 1 0 0 0 1 0\n1 1 0 \xff\xfe 0 1 0\n"), ("tforms.txt",)),
    Case("tforms-mag-missing-section", "read_transform_list(mag={2: 0.5})", "read_transform_list",
         lambda tmp: _tforms(TFORMS.read_text(), {2: 0.5})(tmp), ("mag", "tforms.txt"), datasets=True),
    Case("tforms-mag-zero", "read_transform_list(mag=0)", "read_transform_list",
         _tforms("0 1 0 0 0 1 0\n", 0), ("mag",), expect="fail"),
    Case("tforms-400-digits", "a coefficient of 400 digits", "read_transform_list",
         _tforms("0 1 0 " + "9" * 400 + " 0 1 0\n"), ("tforms.txt",)),
    Case("tforms-short-line", "a line of 4 numbers", "read_transform_list", _tforms("0 1 0 0\n"),
         ("tforms.txt",)),
    # Slicer landmarks
    Case("mrk-non-utf8", "bytes ff fe in fixed.mrk.json", "read_landmarks",
         _landmarks("fixed.mrk.json", lambda b: b[:40] + b"\xff\xfe" + b[40:]), ("fixed.mrk.json",)),
    Case("fcsv-non-utf8", "bytes ff fe in fixed.fcsv", "read_landmarks",
         _landmarks("fixed.fcsv", lambda b: b + b"\xff\xfe\n"), ("fixed.fcsv",)),
    Case("mrk-position-400-digits", "a position of 400 digits in fixed.mrk.json", "read_landmarks",
         _landmarks("fixed.mrk.json", _json_value("position", "[" + "9" * 400 + ", 0, 0]")),
         ("fixed.mrk.json",)),
    Case("mrk-position-string", 'a position ["a", 0, 0]', "read_landmarks",
         _landmarks("fixed.mrk.json", _json_value("position", '["a", 0, 0]')), ("fixed.mrk.json",)),
    Case("mrk-missing-control-points", "a markup without its controlPoints key", "read_landmarks",
         _landmarks("fixed.mrk.json", lambda b: b.replace(b'"controlPoints"', b'"controlPointz"', 1)),
         ("fixed.mrk.json",)),
    Case("mrk-deep-nesting", "controlPoints nested 100,000 lists deep", "read_landmarks",
         _landmarks("fixed.mrk.json", _json_value("controlPoints", "[" * 100_000 + "]" * 100_000)),
         ("fixed.mrk.json",)),
    Case("mrk-million-digits", "a position of 10^6 digits", "read_landmarks",
         _landmarks("fixed.mrk.json", _json_value("position", "[" + "9" * 1_000_000 + ", 0, 0]")),
         ("fixed.mrk.json",)),
    Case("fcsv-huge-field", "a .fcsv label field of 200,000 characters", "read_landmarks",
         _landmarks("fixed.fcsv", _fcsv_field("x" * 200_000)), ("fixed.fcsv",)),
    Case("fcsv-coordinate-nan", "a .fcsv x of nan", "read_landmarks",
         _landmarks("fixed.fcsv", _replace(b",10.0,0.0,0.0,", b",nan,0.0,0.0,")), ("fixed.fcsv",)),
    # ITK
    Case("tfm-parameter-nan", "a .tfm Parameters value of nan", "read_itk_transform",
         _itk("transform.tfm", _line(b"Parameters:", b"Parameters: nan 0.2 4.5 -3.0")), ("transform.tfm",)),
    Case("tfm-parameter-1e999", "a .tfm scale parameter of 1e999", "read_itk_transform",
         _itk("transform.tfm", _line(b"Parameters:", b"Parameters: 1e999 0.2 4.5 -3.0")), ("transform.tfm",)),
    Case("tfm-angle-inf", "a .tfm rotation angle of inf", "read_itk_transform",
         _itk("transform.tfm", _line(b"Parameters:", b"Parameters: 0.9 inf 4.5 -3.0")), ("transform.tfm",)),
    Case("tfm-fixed-parameter-inf", "a .tfm FixedParameters of -inf", "read_itk_transform",
         _itk("transform.tfm", _line(b"FixedParameters:", b"FixedParameters: 1 -inf")), ("transform.tfm",)),
    Case("tfm-truncated", ".tfm cut after its first line", "read_itk_transform",
         _itk("transform.tfm", lambda b: b.split(b"\n")[0]), ("transform.tfm",)),
    Case("mha-header-line-cut", ".mha header line ElementSpacing cut in half", "read_displacement_field",
         _itk("field.mha", _line(b"ElementSpacing", b"ElementSpa")), ("field.mha",)),
    Case("mha-channels-cut", ".mha header line 'ElementNumberOfChannels' without its value",
         "read_displacement_field",
         _itk("field.mha", _line(b"ElementNumberOfChannels", b"ElementNumberOfChannels")),
         ("field.mha",)),
    Case("mha-channels-1e999", ".mha ElementNumberOfChannels = 1e999", "read_displacement_field",
         _itk("field.mha", _line(b"ElementNumberOfChannels", b"ElementNumberOfChannels = 1e999")),
         ("field.mha",)),
    Case("mha-channels-nan", ".mha ElementNumberOfChannels = NaN", "read_displacement_field",
         _itk("field.mha", _line(b"ElementNumberOfChannels", b"ElementNumberOfChannels = NaN")),
         ("field.mha",)),
    Case("mha-matrix-3-numbers", ".mha TransformMatrix = 1.0 0.0 1.0 (3 numbers)", "read_displacement_field",
         _itk("field.mha", _line(b"TransformMatrix", b"TransformMatrix = 1.0 0.0 1.0")), ("field.mha",)),
    Case("mha-huge-dimsize", ".mha DimSize = 100000 100000", "read_displacement_field",
         _itk("field.mha", _line(b"DimSize", b"DimSize = 100000 100000")), ("field.mha",)),
    Case("mha-spacing-nan", ".mha ElementSpacing = nan 1", "read_displacement_field",
         _itk("field.mha", _line(b"ElementSpacing", b"ElementSpacing = nan 1")), ("field.mha",)),
    Case("mha-truncated-data", ".mha with its data cut short", "read_displacement_field",
         _itk("field.mha", lambda b: b[:-40]), ("field.mha",)),
    # VTK files
    Case("vtp-truncated", "sample_fixed.vtp cut off in the middle", "read_polydata_file",
         _vtp(lambda b: b[: len(b) // 2]), ("sample_fixed.vtp",)),
    Case("vtp-empty", "sample_fixed.vtp empty", "read_polydata_file", _vtp(lambda b: b""),
         ("sample_fixed.vtp",)),
    Case("vtp-chunk-cut", "demo_stack_24.vtp with bytes 4510:4613 of its compressed data cut out",
         "read_polydata_file", _block("demo_stack_24.vtp", lambda b: b[:4510] + b[4613:]),
         ("demo_stack_24.vtp",)),
    Case("vtm-long-file-name", "demo_stack.vtm naming a block file of 5000 characters", "read_stack",
         _vtm(_replace(b"demo_stack/demo_stack_7.vtp", b"1" * 5000)), ("demo_stack.vtm",)),
    Case("vtm-block-outside", "demo_stack.vtm naming a block file ../../etc/hostname", "read_stack",
         _vtm(_replace(b"demo_stack/demo_stack_0.vtp", b"../../../../etc/hostname")), ("demo_stack.vtm",)),
    Case("vtm-index-minus-1", 'demo_stack.vtm with a <DataSet index="-1">', "read_stack",
         _vtm(_replace(b'index="32"', b'index="-1"')), ("demo_stack.vtm",)),
    Case("vtm-block-missing", "demo_stack.vtm naming a block file that is not there", "read_stack",
         _vtm(_replace(b"demo_stack/demo_stack_0.vtp", b"demo_stack/nope.vtp")), ("nope.vtp",)),
    Case("vtp-tuples-minus-1", 'demo_stack_24.vtp: a field array of NumberOfTuples="-1"',
         "read_polydata_file",
         _block("demo_stack_24.vtp", _attribute("NumberOfTuples", "-1")), ("demo_stack_24.vtp",),
         expect="fail"),
    Case("vtp-tuples-huge", 'sample_fixed.vtp: NumberOfTuples="99999999999"', "read_polydata_file",
         _vtp(_attribute("NumberOfTuples", "99999999999")), ("sample_fixed.vtp",), expect="fail"),
    Case("vtp-components-minus-1", 'sample_fixed.vtp: NumberOfComponents="-1"', "read_polydata_file",
         _vtp(_attribute("NumberOfComponents", "-1")), ("sample_fixed.vtp",), expect="fail"),
    Case("vtp-components-2-31", 'demo_stack_24.vtp: NumberOfComponents="2147483648"', "read_polydata_file",
         _block("demo_stack_24.vtp", _attribute("NumberOfComponents", "2147483648")), ("demo_stack_24.vtp",),
         expect="fail"),
    Case("vtp-points-huge", 'demo_stack_24.vtp: NumberOfPoints="99999999999"', "read_polydata_file",
         _block("demo_stack_24.vtp", _attribute("NumberOfPoints", "99999999999")), ("demo_stack_24.vtp",),
         expect="fail"),
    Case("vtp-offset-1e308", 'demo_stack_24.vtp: an appended array at offset="1e308"', "read_polydata_file",
         _block("demo_stack_24.vtp", _attribute("offset", "1e308")), ("demo_stack_24.vtp",), expect="fail"),
    Case("vtp-nan-point", "sample_fixed.vtp with a NaN point", "read_polydata_file", _nan_point,
         ("sample_fixed.vtp",), expect="fail"),
    Case("vtk-field-count-huge", "a legacy binary demo_stack_24.vtk: FIELD FieldData 99999999999",
         "read_polydata_file", _legacy(_replace(b"FIELD FieldData 7", b"FIELD FieldData 99999999999")),
         ("demo_stack_24.vtk",), expect="fail"),
    Case("vtm-index-huge", 'demo_stack.vtm with a <DataSet index="99999999">', "read_stack",
         _vtm(_replace(b'index="32"', b'index="99999999"')), ("demo_stack.vtm",), expect="fail"),
    # core: landmarks
    Case("register-nan", "a NaN in the moving landmarks", "register",
         _register(moving=np.where(np.arange(24).reshape(12, 2) == 5, np.nan, MOVING)), ("moving",),
         expect="fail"),
    Case("register-complex", "complex fixed landmarks with imaginary parts", "register",
         _register(fixed=FIXED + 1j), ("fixed",), expect="fail"),
    Case("register-number-strings", "fixed landmarks as an array of number strings", "register",
         _register(fixed=FIXED.astype(str)), ("fixed",), expect="fail"),
    Case("register-string-a", "a string 'a' among the fixed landmarks", "register",
         _register(fixed=np.where(np.arange(24).reshape(12, 2) == 3, "a", FIXED.astype(str))), ("fixed",),
         expect="fail"),
    Case("register-object-list", "an object array with a list [1, 2] as a coordinate", "register",
         _register(moving=np.array([*MOVING.tolist()[:-1], [[1, 2], 0.0]], dtype=object)), ("moving",),
         expect="fail"),
    Case("register-object-dict", "an object array with a dict {} as a coordinate", "register",
         _register(moving=np.array([*MOVING.tolist()[:-1], [{}, 0.0]], dtype=object)), ("moving",),
         expect="fail"),
    Case("register-ragged", "fixed landmarks as a ragged list (a row of 3 values)", "register",
         _register(fixed=[*FIXED.tolist()[:-1], [1.0, 2.0, 3.0]]), ("fixed",), expect="fail"),
    Case("register-duplicate-moving", "two moving landmarks at the same place", "register",
         _register(moving=np.vstack([MOVING[:-1], MOVING[:1]])), ("moving",), expect="fail"),
    Case("register-1e200", "coordinates in units 1e200 times smaller (all x 1e200)", "register",
         _register(fixed=FIXED * 1e200, moving=MOVING * 1e200), expect="result"),
    Case("register-1e-150", "coordinates x 1e-150", "register",
         _register(fixed=FIXED * 1e-150, moving=MOVING * 1e-150), expect="result"),
    Case("register-1e-300", "coordinates x 1e-300", "register",
         _register(fixed=FIXED * 1e-300, moving=MOVING * 1e-300), expect="result"),
    Case("fit-tps-1e259", "coordinates x 1e259", "fit_tps",
         _fit_tps(fixed=FIXED * 1e259, moving=MOVING * 1e259), expect="result"),
    Case("fit-tps-1e306", "coordinates x 1e306", "fit_tps",
         _fit_tps(fixed=FIXED * 1e306, moving=MOVING * 1e306), expect="result"),
    Case("procrustes-1e259", "coordinates x 1e259", "register_procrustes",
         _procrustes(fixed=FIXED * 1e259, moving=MOVING * 1e259), expect="result"),
    Case("register-bool", "bool arrays", "register", _register(fixed=FIXED > 50, moving=MOVING > 50),
         ("fixed", "moving")),
    Case("register-wrong-shape", "fixed of shape (12, 4)", "register",
         _register(fixed=np.column_stack([FIXED, FIXED])), ("fixed",), expect="fail"),
    Case("register-10000-landmarks", "10,000 landmarks (memory budget 512 MB)", "register",
         _register(*landmark_pair(10_000, seed=2)), ("landmark",), memory=1 << 29),
    Case("register-8-threads", "register from 8 threads at once, then BLAS's thread count", "register",
         _threads(), ()),
    # core: options
    Case("register-smoothing-true", "register(smoothing=True)", "register", _register(smoothing=True),
         ("smoothing",), expect="fail"),
    Case("register-smoothing-list", "register(smoothing=[1])", "register", _register(smoothing=[1]),
         ("smoothing",), expect="fail"),
    Case("register-smoothing-nan", "register(smoothing=nan)", "register", _register(smoothing=float("nan")),
         ("smoothing",), expect="fail"),
    Case("register-drop-suspects-yes", 'register(drop_suspects="yes")', "register",
         _register(drop_suspects="yes"), ("drop_suspects",), expect="fail"),
    Case("register-drop-suspects-1", "register(drop_suspects=1)", "register", _register(drop_suspects=1),
         ("drop_suspects",), expect="fail"),
    Case("register-progress-5", "register(progress=5)", "register", _register(progress=5), ("progress",),
         expect="fail"),
    Case("register-center-ab", 'register(center="ab")', "register", _register(center="ab"), ("center",),
         expect="fail"),
    Case("register-linear-x", 'register(linear="x")', "register", _register(linear="x"), ("linear",),
         expect="fail"),
    Case("register-method-list", 'register(method=["paper"])', "register", _register(method=["paper"]),
         ("method",), expect="fail"),
    Case("register-labels-short", "register(labels=[0, 1, 2]) for 12 landmarks", "register",
         _register(labels=[0, 1, 2]), ("labels",), expect="fail"),
    Case("fit-tps-smoothing-negative", "fit_tps(smoothing=-1)", "fit_tps", _fit_tps(smoothing=-1.0),
         ("smoothing",), expect="fail"),
    Case("procrustes-scaling-no", 'register_procrustes(scaling="no")', "register_procrustes",
         _procrustes(scaling="no"), ("scaling",), expect="fail"),
    Case("procrustes-scaling-none", "register_procrustes(scaling=None)", "register_procrustes",
         _procrustes(scaling=None), ("scaling",), expect="fail"),
    Case("procrustes-robust-no", 'register_procrustes(robust="no")', "register_procrustes",
         _procrustes(robust="no"), ("robust",), expect="fail"),
    Case("procrustes-center-3", "register_procrustes(center=(1, 2, 3))", "register_procrustes",
         _procrustes(center=(1, 2, 3)), ("center",), expect="fail"),
    Case("procrustes-center-ab", 'register_procrustes(center="ab")', "register_procrustes",
         _procrustes(center="ab"), ("center",), expect="fail"),
    # core: contours and stacks
    Case("match-int64-huge", "an int64 contour with values near 2**55", "match_sections",
         _match(fixed=(contour() * 2**50).astype(np.int64)), ("fixed",)),
    Case("match-int64-ramp", "an int64 contour 0, 2**50, 2*2**50, ... (a straight ramp)", "match_sections",
         _match(fixed=np.arange(128, dtype=np.int64).reshape(64, 2) * 2**50), ("fixed",)),
    Case("match-bool", "a bool contour", "match_sections", _match(fixed=contour() > 0), ("fixed",)),
    Case("match-bool-all-false", "a bool contour, all False (every point the same)", "match_sections",
         _match(fixed=contour() > 50), ("fixed",)),
    Case("match-1e192", "a moving contour x 1e192", "match_sections", _match(moving=contour() * 1e192),
         ("moving",)),
    Case("match-flat", "a flattened (1-D) contour", "match_sections", _match(fixed=contour().ravel()),
         ("fixed",), expect="fail"),
    Case("match-refine-no", 'match_sections(refine="no")', "match_sections", _match(refine="no"),
         ("refine",), expect="fail"),
    Case("match-count-huge", "match_sections(count=10**12)", "match_sections", _match(count=10**12),
         ("count",)),
    Case("match-max-rotation-nan", "match_sections(max_rotation=nan)", "match_sections",
         _match(max_rotation=float("nan")), ("max_rotation",), expect="fail"),
    Case("match-landmarks-string", 'match_sections(landmarks="x")', "match_sections", _match(landmarks="x"),
         ("landmarks",), expect="fail"),
    Case("stack-z-none", "a section at z=None", "register_stack", _stack(z1=None), ("z",), expect="fail"),
    Case("stack-z-nan", "a section at z=nan", "register_stack", _stack(z1=float("nan")), ("z",),
         expect="fail"),
    Case("stack-contour-string", "a string 'a' in a section's contour", "register_stack",
         _stack(organ1=np.where(np.arange(96).reshape(48, 2) == 7, "a", contour(48).astype(str))),
         ("organ", "contour", "section 1"), expect="fail"),
    Case("stack-contour-1e127", "one section's contour in coordinates x 1e127, the others not",
         "register_stack",
         _stack(organ1=contour(48, phase=0.1, shift=(1, -1)) * 1e127), ("section 1", "organ", "contour")),
    Case("stack-contour-1e-100", "one section's contour in coordinates x 1e-100, the others not",
         "register_stack", _stack(organ1=contour(48, phase=0.1, shift=(1, -1)) * 1e-100),
         ("section 1", "organ", "contour")),
    Case("stack-duplicate-z", "two sections at the same z", "register_stack", _stack(z1=0.0), ("z",),
         expect="fail"),
    Case("stack-contour-1e-164", "one section's contour in coordinates x 1e-164, the others not",
         "register_stack", _stack(organ1=contour(48, phase=0.1, shift=(1, -1)) * 1e-164),
         ("section 1", "organ", "contour")),
    Case("stack-reference-99", "register_stack(reference=99) for 3 sections", "register_stack",
         _stack(reference=99), ("reference",), expect="fail"),
    Case("stack-compression-zero", "register_stack(compression=(0, 0))", "register_stack",
         _stack(compression=(0.0, 0.0)), ("compression",), expect="fail"),
    Case("stack-match-options-bogus", 'register_stack(match_options={"bogus": 1})', "register_stack",
         _stack(match_options={"bogus": 1}), ("bogus", "match_options"), expect="fail"),
    Case("stack-match-options-string", 'register_stack(match_options="x")', "register_stack",
         _stack(match_options="x"), ("match_options",), expect="fail"),
    Case("stack-drift-sigma-string", 'register_stack(drift="trend", drift_sigma="x")', "register_stack",
         _stack(drift="trend", drift_sigma="x"), ("drift_sigma",), expect="fail"),
    # filters
    Case("sections-method-x", 'register_sections(method="x")', "register_sections",
         _sections_filter(method="x"), ("method",), expect="fail", error="FilterError"),
    Case("sections-center-ab", 'register_sections(center="ab")', "register_sections",
         _sections_filter(center="ab"), ("center",), expect="fail", error="FilterError"),
    Case("sections-drop-suspects-yes", 'register_sections(drop_suspects="yes")', "register_sections",
         _sections_filter(drop_suspects="yes"), ("drop_suspects",), expect="fail", error="FilterError"),
    Case("sections-grid-spacing-nan", "register_sections(grid_spacing=nan)", "register_sections",
         _sections_filter(grid_spacing=float("nan")), ("gridspacing", "grid_spacing"), expect="fail",
         error="FilterError"),
    Case("sections-landmarks-5", "register_sections(landmarks=5)", "register_sections",
         _sections_filter(landmarks=5), ("landmarks",), expect="fail", error="FilterError"),
    Case("sections-nan-point", "a NaN point among the moving section's landmarks", "register_sections",
         _sections_filter(_nan_landmark), ("moving", "nan", "finite"), expect="fail", error="FilterError"),
    Case("sections-uint64-ids", "moving LandmarkId as uint64 holding -1", "register_sections",
         _sections_filter(_uint64_ids), ("LandmarkId",), error="FilterError"),
    Case("sections-huge-points", "the moving section's points x 1e250 (the sections in other units)",
         "register_sections", _sections_filter(_huge_points), ("moving", "units"), error="FilterError"),
    Case("reconstruct-drift-x", 'reconstruct(drift="x")', "reconstruct", _reconstruct(drift="x"),
         ("drift",), expect="fail", error="FilterError"),
    Case("reconstruct-samples-0", "reconstruct(samples=0)", "reconstruct", _reconstruct(samples=0),
         ("samples",), expect="fail", error="FilterError"),
    Case("reconstruct-loft-x", 'reconstruct(loft="x")', "reconstruct", _reconstruct(loft="x"), ("loft",),
         expect="fail", error="FilterError"),
    Case("reconstruct-max-rotation-string", 'reconstruct(max_rotation="x")', "reconstruct",
         _reconstruct(max_rotation="x"), ("max_rotation", "maxrotation"), expect="fail", error="FilterError"),
    Case("reconstruct-spacing-nan", "reconstruct(spacing=nan)", "reconstruct",
         _reconstruct(spacing=float("nan")), ("spacing",), expect="fail", error="FilterError"),
]

#: Why each case breaks the invariant today (the xfail reason) and the function that should check it.
BROKEN: dict[str, tuple[str, str]] = {
}


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Run each entry point once here, so that the children inherit its imports and caches."""
    from sectiontps import fit_tps, register, register_procrustes
    from sectiontps.correspondence import match_sections
    from sectiontps.stack import register_stack

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        register(FIXED, MOVING)
        fit_tps(FIXED, MOVING)
        register_procrustes(FIXED, MOVING)
        match_sections(contour(), contour(phase=0.4), count=32)
        register_stack([(2.0 * k, contour(48, phase=0.1 * k)) for k in range(3)], method="procrustes",
                       match_options={"count": 24})
        sectiontps.filters.registration.register_sections(*_sample_pair())
        sectiontps.filters.stack.reconstruct(_demo_sections(), loft=None, samples=24, method="procrustes")
        if DATASETS.is_dir():
            sectiontps.io.read_reconstruct_series(CUBE / "Cube_Ideal.ser")
            sectiontps.io.read_pyreconstruct(JSER)


#: Cases over about 4 s of CPU (8 s and more on the shared 2-core machine): run with -m slow.
SLOW = {"register-10000-landmarks"}


def _param(case: Case):
    marks = [pytest.mark.slow] if case.id in SLOW else []
    if case.id in BROKEN:
        marks.append(pytest.mark.xfail(strict=True, reason=BROKEN[case.id][0]))
    return pytest.param(case, id=case.id, marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_bad_input(case: Case, tmp_path):
    if case.datasets and not DATASETS.is_dir():
        pytest.skip(f"public serial-section datasets not found at {DATASETS}")
    call = case.setup(tmp_path)
    outcome = run_case(call, memory=case.memory)
    why = violation(outcome, case.names, expect=case.expect, error=case.error)
    assert not why, f"{case.what} ({case.function}): {why}"


def test_the_unsorted_z_warning_is_given_once():
    """A stack handed over in reverse z order is sorted, and the user is told so once."""
    from sectiontps.filters.stack import reconstruct
    from sectiontps.filters.stack_files import read_stack

    blocks = read_stack(DATA / "demo_stack.vtm")
    few = [blocks[i] for i in (2, 1, 0)]  # the user's list, last section first
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reconstruct(few, loft=None, samples=24, method="procrustes")
    sorted_notes = [str(w.message) for w in caught if "order" in str(w.message) or "sort" in str(w.message)]
    assert len(sorted_notes) == 1, sorted_notes


def test_every_case_has_a_distinct_id_and_the_broken_ones_exist():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))
    assert set(BROKEN) <= set(ids)


def test_every_break_the_properties_let_pass_is_still_pinned_by_an_open_xfail():
    """A known break whose cases were all fixed must go from KNOWN too, or it would hide a regression."""
    stale = {k.key: [c for c in k.cases if c not in BROKEN] for k in KNOWN}
    assert all(k.cases for k in KNOWN)
    assert not {key: cases for key, cases in stale.items() if cases}
