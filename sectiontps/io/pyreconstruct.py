"""Read PyReconstruct ``.jser`` series (one JSON file).

Layouts (both read by PyReconstruct's own ``Series.openJser``):

* ``{"series": {...}, "sections": [...]}``: the sections in a list, the
  section number is the position (``null`` entries are absent sections);
  this reader also takes the sections keyed by number, ``{"0": {...}, ...}``.
* the older mapping of file names: ``"NAME.ser"`` (the series dict, whose
  ``"sections"`` maps section numbers to file names) and ``"NAME.0"``,
  ``"NAME.1"``, ... (one section dict each). As in ``openJser``, the section
  number is the text after the key's last dot (the whole key if it has none),
  and the one key that is not a number is the series.

Each section holds ``thickness``, ``mag``, ``tforms`` (alignment name -> six
numbers ``[a, b, c, d, e, f]``) and ``contours`` (name -> list of traces). A
trace is PyReconstruct's list ``[x, y, color, closed, negative, hidden,
fill_mode, tags(, history)]`` or, in older files, a dict with ``x``, ``y``
and ``closed``.

Trace points are stored in the section's image frame and the six numbers map
them into the field (PyReconstruct ``Transform.map`` through ``QTransform``):

    x' = a x + b y + c,    y' = d x + e y + f,

so :attr:`Section.transform` is ``[[a, b, c], [d, e, f], [0, 0, 1]]``.
Every named alignment is kept in :attr:`Section.alignments`; the series'
``alignment`` key names the current one (PyReconstruct's built-in
``"no-alignment"`` is the identity).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._untrusted import MAX_DIGITS as _MAX_DIGITS
from ._untrusted import LongInteger as _LongInteger
from ._untrusted import load_json as _load_json
from .series import NO_ALIGNMENT, Section, Series, SeriesWarning, Trace

__all__ = ["read_pyreconstruct", "read_transform_list"]


def _fail(path: Path, where: str, problem: str):
    msg = f"{path}: {where}: {problem}"
    raise ValueError(msg)


def _number(path: Path, where: str, value) -> float:
    if isinstance(value, _LongInteger):
        _fail(path, where, f"expected a finite number, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, where, f"expected a finite number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:
        _fail(path, where, f"expected a finite number, got an integer of {len(str(abs(value)))} digits")
    if not math.isfinite(out):
        _fail(path, where, f"expected a finite number, got {value!r}")
    return out


def _tform(path: Path, where: str, value) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 6:
        _fail(path, where, f"expected a list of 6 numbers, got {value!r}")
    a, b, c, d, e, f = (_number(path, f"{where}[{i}]", v) for i, v in enumerate(value))
    matrix = np.array([[a, b, c], [d, e, f], [0.0, 0.0, 1.0]])
    if abs(a * e - b * d) < 1e-12:
        _fail(path, where, f"transform {value} is singular")
    return matrix


def _trace(path: Path, where: str, name: str, value) -> Trace:
    if isinstance(value, Mapping):
        for key in ("x", "y"):
            if key not in value:
                _fail(path, where, f"missing key {key!r}")
        x, y, closed = value["x"], value["y"], value.get("closed", True)
    elif isinstance(value, list) and len(value) >= 4:
        x, y, closed = value[0], value[1], value[3]
    else:
        _fail(path, where, "a trace must be [x, y, color, closed, ...] or {'x', 'y', 'closed'}")
    if not isinstance(x, list) or not isinstance(y, list) or len(x) != len(y):
        _fail(path, where, "x and y must be lists of equal length")
    if not isinstance(closed, bool):
        _fail(path, where, f"closed must be true or false, got {closed!r}")
    pts = np.array(
        [
            [_number(path, f"{where} x[{i}]", u), _number(path, f"{where} y[{i}]", v)]
            for i, (u, v) in enumerate(zip(x, y, strict=True))
        ],
        dtype=np.float64,
    ).reshape(-1, 2)
    return Trace(name, pts, closed)


def _shown(keys, limit: int = 8) -> str:
    keys = list(keys)
    text = ", ".join(repr(k) for k in keys[:limit])
    return text + (f", ... ({len(keys)} in all)" if len(keys) > limit else "")


def _add_section(path: Path, found: dict, number: int, key: str, value, where: str) -> None:
    if number in found:
        other = found[number][0]
        _fail(path, "top level", f"keys {other!r} and {key!r} both give section {number}")
    found[number] = (key, value, where)


@dataclass
class _Layout:
    """What a ``.jser`` holds, independent of its layout.

    ``entries`` is ``[(number, where, section dict)]`` sorted by number, the
    dicts being the very objects inside ``data`` (a writer edits them in
    place and dumps ``data``: the layout is kept).
    """

    data: dict
    kind: str  # "sections" or "files"
    series: dict
    entries: list


def _layout(path: Path, data) -> _Layout:
    """Find the series dict and the sections of either layout (see the module docstring)."""
    if not isinstance(data, Mapping):
        _fail(path, "top level", "a .jser file must hold a JSON object")
    if "series" in data or "sections" in data:
        return _sections_layout(path, data)
    return _files_layout(path, data)


def _sections_layout(path: Path, data) -> _Layout:
    series = data.get("series", {})
    if not isinstance(series, Mapping):
        _fail(path, "series", "must be a JSON object")
    sections = data.get("sections")
    found: dict[int, tuple] = {}
    if isinstance(sections, list):
        for number, value in enumerate(sections):
            if value is not None:  # PyReconstruct skips empty entries
                found[number] = (str(number), value, f"sections[{number}]")
    elif isinstance(sections, Mapping):
        for key, value in sections.items():
            if not key.isdecimal():
                _fail(path, f"sections[{key!r}]", "section keys must be section numbers")
            number = int(key)
            if number in found:
                other = found[number][0]
                _fail(path, "sections", f"keys {other!r} and {key!r} both give section {number}")
            if value is not None:
                found[number] = (key, value, f"sections[{number}]")
    else:
        _fail(path, "top level", "missing key 'sections' (a list or a mapping of sections)")
    entries = []
    for number in sorted(found):
        _, value, where = found[number]
        if not isinstance(value, Mapping):
            _fail(path, where, "a section must be a JSON object")
        entries.append((number, where, value))
    return _Layout(data, "sections", series, entries)


def _files_layout(path: Path, data) -> _Layout:
    found: dict[int, tuple] = {}
    others = []
    for key, value in data.items():
        ext = key[key.rfind(".") + 1 :] if "." in key else key
        if not ext.isnumeric():
            others.append(key)
            continue
        if not ext.isdecimal():
            _fail(path, f"[{key!r}]", f"{ext!r} is not a section number")
        _add_section(path, found, int(ext), key, value, f"[{key!r}]")
    named = [k for k in others if k.endswith(".ser")]
    if not found or not others or (len(others) > 1 and len(named) != 1):
        msg = (
            f"{path}: top level: neither PyReconstruct layout: expected {{'series': ..., "
            "'sections': [...]} or a mapping of file names ('NAME.ser' for the series, "
            f"'NAME.0', 'NAME.1', ... for the sections); found keys {_shown(data) or 'none'}"
        )
        raise ValueError(msg)
    series_key = others[0] if len(others) == 1 else named[0]
    if len(others) > 1:
        warnings.warn(
            f"{path}: ignored key(s) {_shown(k for k in others if k != series_key)}: "
            f"neither the series ({series_key!r}) nor a section",
            SeriesWarning,
            stacklevel=5,
        )
    series = data[series_key]
    if not isinstance(series, Mapping):
        _fail(path, f"[{series_key!r}]", "the series must be a JSON object")
    listed = series.get("sections", {})
    if not isinstance(listed, Mapping):
        _fail(path, f"[{series_key!r}].sections", "must map section numbers to file names")
    for number, name in listed.items():
        if not isinstance(name, str):
            _fail(path, f"[{series_key!r}].sections[{number!r}]", f"expected a file name, got {name!r}")
        if name not in data:
            _fail(
                path,
                f"[{series_key!r}].sections[{number!r}]",
                f"section file {name!r} named in the series is missing from the file",
            )
    entries = []
    for number in sorted(found):
        key, value, where = found[number]
        if value is None:
            continue
        if not isinstance(value, Mapping):
            _fail(path, where, "a section must be a JSON object")
        entries.append((number, where, value))
    return _Layout(data, "files", series, entries)


def _load_layout(path: Path) -> _Layout:
    return _layout(path, _load_json(path))


def _alignment_name(path: Path, series: Mapping, alignment):
    if alignment is None:
        alignment = series.get("alignment", "default")
        if not isinstance(alignment, str):
            _fail(path, "series.alignment", f"must be an alignment name (a string), got {alignment!r}")
    elif not isinstance(alignment, (str, Mapping)):
        msg = f"{path}: alignment must be an alignment name or a mapping section -> matrix, got {alignment!r}"
        raise ValueError(msg)
    return alignment


def read_pyreconstruct(path, *, alignment=None) -> Series:
    """Read a PyReconstruct ``.jser`` series (either layout).

    Parameters
    ----------
    path : str or Path
        The ``.jser`` file.
    alignment : str or mapping of int to (3, 3) array, optional
        Which stored alignment becomes ``Section.transform``: a ``tforms``
        name (default: the series' current ``alignment``, else
        ``"default"``; ``"no-alignment"`` is PyReconstruct's identity), or a
        mapping section number -> matrix (for example from
        :func:`read_transform_list`); sections missing from a mapping get the
        identity.

    Returns
    -------
    Series
        Sections sorted by number (PyReconstruct's numbers: the list
        position, or the number in the key), traces in the image frame, in
        the order of the file (by name, then as listed). Every named
        alignment is in ``Section.alignments``; ``Series.alignment`` is the
        chosen name (None for a mapping), and ``Series.with_alignment``
        switches to another.

    Raises
    ------
    ValueError
        A file that is not UTF-8, malformed or too deeply nested JSON (file,
        line, column), neither layout, a section file named in the series
        but missing, two keys giving the same section number, a missing key
        or a wrong value (file, section, key; numbers too long for a float
        included), a singular stored transform (naming the section), an
        alignment absent from a section (naming the ones it has, and the ones
        the series has when no section has it).

    Warns
    -----
    SeriesWarning
        Traces with fewer than 3 points are dropped and listed (PyReconstruct
        itself keeps 2-point traces, as open ones); in the file-name layout,
        keys that are neither the series nor a section are ignored and named.

    Notes
    -----
    Contour names are kept as stored; PyReconstruct, when it opens a file,
    joins whitespace inside a name with ``_`` (``"axon path"`` shows as
    ``"axon_path"``).

    z follows PyReconstruct's ``Series.getZValues``: the summed thickness of
    all sections numbered up to and including this one.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "demo.jser"
    >>> trace = [[0, 1, 0], [0, 0, 1], [0, 0, 0], True, False, False, ["none", "none"], []]
    >>> sec = {"thickness": 0.05, "mag": 0.01, "contours": {"cell": [trace]},
    ...        "tforms": {"default": [1, 0, 2, 0, 1, 3], "other": [1, 0, 0, 0, 1, 0]}}
    >>> _ = p.write_text(json.dumps({"series": {"alignment": "default"}, "sections": [sec]}))
    >>> series = read_pyreconstruct(p)
    >>> s = series.sections[0]
    >>> s.z, s.transformed_traces()[0].points[0].tolist(), series.alignment_names()
    (0.05, [2.0, 3.0], ['default', 'other'])
    >>> series.with_alignment("other").sections[0].transformed_traces()[0].points[0].tolist()
    [0.0, 0.0]
    """
    path = Path(path)
    layout = _load_layout(path)
    alignment = _alignment_name(path, layout.series, alignment)

    sections, skipped, z = [], [], 0.0
    missing = []  # (where, names it has) of sections without the chosen alignment
    for index, where, sec in layout.entries:
        for key in ("thickness", "contours"):
            if key not in sec:
                _fail(path, where, f"missing key {key!r}")
        thickness = _number(path, f"{where}.thickness", sec["thickness"])
        if thickness < 0:
            _fail(path, f"{where}.thickness", f"is negative ({thickness})")
        tforms = sec.get("tforms")
        if not isinstance(tforms, Mapping):
            _fail(path, where, "missing key 'tforms' (alignment name -> 6 numbers)")
        named = {name: _tform(path, f"{where}.tforms[{name!r}]", value) for name, value in tforms.items()}
        if isinstance(alignment, Mapping):
            matrix = np.asarray(alignment.get(index, np.eye(3)), dtype=np.float64)
        elif alignment in named:
            matrix = named[alignment]
        else:
            matrix = np.eye(3)
            if alignment != NO_ALIGNMENT:
                missing.append((where, sorted(named)))
        contours = sec["contours"]
        if not isinstance(contours, Mapping):
            _fail(path, f"{where}.contours", "must map contour names to lists of traces")
        traces = []
        for name, items in contours.items():
            if not isinstance(items, list):
                _fail(path, f"{where}.contours[{name!r}]", "must be a list of traces")
            for k, item in enumerate(items):
                trace = _trace(path, f"{where}.contours[{name!r}][{k}]", name, item)
                if len(trace.points) < 3:
                    skipped.append(f"section {index}: trace {name!r} #{k} has {len(trace.points)} point(s)")
                    continue
                traces.append(trace)
        z += thickness
        sections.append(Section(index, z, thickness, tuple(traces), matrix, str(path), alignments=named))
    if missing:
        where, have = missing[0]
        names = sorted({name for s in sections for name in s.alignments})
        if len(missing) == len(sections):
            rest = f"no section has it; the alignments there are {names}"
        else:
            rest = f"{len(missing)} of {len(sections)} sections lack it"
        _fail(path, f"{where}.tforms", f"no alignment {alignment!r}; this section has {have}; {rest}")
    if skipped:
        warnings.warn(
            f"{path}: dropped {len(skipped)} trace(s) with fewer than 3 points: " + "; ".join(skipped),
            SeriesWarning,
            stacklevel=2,
        )
    name = alignment if isinstance(alignment, str) else None
    return Series(path.stem, tuple(sections), str(path), alignment=name)


def _mag(path: Path, where: str, mag, section: int) -> float:
    if isinstance(mag, Mapping):
        if section not in mag:
            _fail(path, where, f"no mag given for section {section} (mag has sections {sorted(mag)[:10]})")
        value = mag[section]
    else:
        value = mag
    try:
        value = float(value)
    except (TypeError, ValueError, OverflowError):
        _fail(path, where, f"mag of section {section} must be a positive number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        _fail(path, where, f"mag of section {section} must be a positive number, got {value!r}")
    return value


def read_transform_list(path, *, mag=None) -> dict[int, np.ndarray]:
    """Read a PyReconstruct transform list (``Import transforms`` text file).

    Each line is ``section a b c d e f`` with ``x' = a x + b y + c``,
    ``y' = d x + e y + f``; the translations ``c``, ``f`` are in **pixels**
    (PyReconstruct's ``importTransforms`` multiplies them by the section's
    ``mag``).

    Parameters
    ----------
    path : str or Path
        The text file (UTF-8).
    mag : float or mapping of int to float, optional
        Image magnification (units per pixel, > 0) to turn the translations
        into series units; a mapping must give every listed section. None
        leaves them in pixels.

    Returns
    -------
    dict of int to (3, 3) ndarray
        Section number -> matrix (image -> section frame), ready for
        ``read_pyreconstruct(..., alignment=...)``.

    Raises
    ------
    ValueError
        Not UTF-8, a line without 7 fields, a non-number or a number out of
        range (naming file and line), a section listed twice, a singular
        transform, a section missing from ``mag``, a ``mag`` that is not a
        positive number.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "t.txt"
    >>> _ = p.write_text("3 1 0 10 0 1 -5\\n")
    >>> read_transform_list(p, mag=0.5)[3][:2].tolist()
    [[1.0, 0.0, 5.0], [0.0, 1.0, -2.5]]
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        msg = f"{path}: cannot read file ({exc.strerror})"
        raise ValueError(msg) from exc
    try:
        lines = raw.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        msg = f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start}"
        raise ValueError(msg) from None
    if mag is not None and not isinstance(mag, Mapping):
        _mag(path, "mag", mag, 0)
    out: dict[int, np.ndarray] = {}
    for number, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            continue
        where = f"line {number}"
        if len(fields) != 7:
            _fail(path, where, f"expected 7 fields 'section a b c d e f', got {line!r}")
        try:
            if len(fields[0]) > _MAX_DIGITS:
                raise ValueError
            section = int(fields[0])
            a, b, c, d, e, f = (float(v) for v in fields[1:])
        except ValueError:
            _fail(path, where, f"non-number in {line!r}")
        if section in out:
            _fail(path, where, f"section {section} is listed twice")
        scale = 1.0 if mag is None else _mag(path, where, mag, section)
        out[section] = _tform(path, where, [a, b, c * scale, d, e, f * scale])
    return out
