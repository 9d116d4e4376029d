"""Write an alignment back into copies of the user's series files.

* :func:`write_pyreconstruct`: a copy of a ``.jser`` with one more named
  alignment (default ``"sectiontps"``) in every section's ``tforms``; the
  stored alignments and everything else are kept, in the layout the file
  came in, and PyReconstruct opens it.
* :func:`write_reconstruct_series`: a copy of a RECONSTRUCT series (the
  ``.ser`` and its section files) in another folder, with new section
  transforms.

Both take the new alignment as a mapping section number -> (3, 3) matrix
mapping the section's **image frame** to the aligned frame, the convention
of :attr:`sectiontps.io.Section.transform`: reading the copy back gives
``Section.transform`` equal to the matrices given (to rounding, 1e-9 and
better). :func:`write_reconstruct_series` also takes, with
``frame="stored"``, corrections applied after each section's stored
transform, which keeps a RECONSTRUCT polynomial exactly (the copy's traces
then read back where the correction puts the stored ones, to 1e-9).
Neither ever writes into the series it reads: an output equal to the input,
or inside the input series' folder, is a ``ValueError``.
"""

from __future__ import annotations

import json
import operator
import os
import re
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .pyreconstruct import _layout, _load_json, read_pyreconstruct
from .reconstruct import (
    _parse_xml,
    _points,
    _read_section,
    _section_files,
    _transform,
    read_reconstruct_series,
    series_file,
)
from .series import NO_ALIGNMENT, PolynomialTransform, SeriesWarning

__all__ = ["write_pyreconstruct", "write_reconstruct_series"]


def _matrices(transforms, numbers, *, what: str, every: bool) -> dict[int, np.ndarray]:
    """Check ``transforms`` (section -> affine (3, 3) image -> aligned) against the series' numbers."""
    if not isinstance(transforms, Mapping):
        kind = type(transforms).__name__
        msg = f"{what}: transforms must map section numbers to (3, 3) matrices, got {kind}"
        raise ValueError(msg)
    out = {}
    for key, value in transforms.items():
        try:
            number = operator.index(key)
        except TypeError:
            msg = f"{what}: transforms keys must be section numbers, got {key!r}"
            raise ValueError(msg) from None
        try:
            m = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            msg = f"{what}: section {number}: transform is not a (3, 3) matrix of numbers"
            raise ValueError(msg) from None
        if m.shape != (3, 3):
            msg = f"{what}: section {number}: transform must be a finite (3, 3) matrix, got shape {m.shape}"
            raise ValueError(msg)
        if not np.all(np.isfinite(m)):
            msg = f"{what}: section {number}: transform must be a finite (3, 3) matrix, got {m.tolist()}"
            raise ValueError(msg)
        if not np.allclose(m[2], [0.0, 0.0, 1.0], rtol=0.0, atol=1e-12):
            msg = f"{what}: section {number}: transform is not affine (last row {m[2].tolist()})"
            raise ValueError(msg)
        if abs(np.linalg.det(m[:2, :2])) < 1e-12:
            msg = f"{what}: section {number}: transform {m[:2].tolist()} is singular"
            raise ValueError(msg)
        m = m.copy()
        m[2] = (0.0, 0.0, 1.0)
        out[number] = m
    extra = sorted(set(out) - set(numbers))
    if extra:
        msg = f"{what}: transforms given for section(s) the series does not have: {extra[:10]}"
        raise ValueError(msg)
    lacking = sorted(set(numbers) - set(out))
    if every and lacking:
        msg = f"{what}: no transform given for section(s) {lacking[:10]}" + (
            f" ({len(lacking)} in all)" if len(lacking) > 10 else ""
        )
        raise ValueError(msg)
    return out


def _inside(path: Path, folder: Path) -> bool:
    path, folder = path.resolve(), folder.resolve()
    return path == folder or folder in path.parents


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_pyreconstruct(
    source, output, transforms, *, name: str = "sectiontps", replace: bool = False, current: bool = False
) -> Path:
    """Write a copy of a ``.jser`` with a new named alignment in every section.

    Parameters
    ----------
    source : str or Path
        The PyReconstruct ``.jser`` (either layout, see
        :mod:`sectiontps.io.pyreconstruct`).
    output : str or Path
        The file to write, or an existing folder (the copy is then
        ``output / source.name``). Never the source itself, and not inside
        PyReconstruct's working folder of the source (``.NAME`` beside it).
        An existing file there is replaced.
    transforms : mapping of int to (3, 3) array_like
        Section number -> affine matrix, image frame -> aligned frame (as
        :attr:`Section.transform`), for **every** section of the series.
    name : str, optional
        The alignment's name in ``tforms`` (not ``"no-alignment"``).
    replace : bool, optional
        Replace an alignment of that name if the series already has one
        (otherwise that is an error).
    current : bool, optional
        Also make it the series' current alignment (the series'
        ``alignment`` key); by default the current alignment is kept.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        ``source`` does not read (see :func:`read_pyreconstruct`); the
        output is the source or inside its working folder; a transform
        missing for a section, given for a section the series does not
        have, not affine, singular or not finite; ``name`` exists and
        ``replace`` is false.

    Notes
    -----
    Only ``tforms[name]`` of each section (and the series' ``alignment``
    with ``current``) changes; the JSON is otherwise written back as read,
    key order included (numbers keep their values; the file's whitespace is
    not kept). The six numbers are ``[a, b, c, d, e, f]`` of
    ``x' = a x + b y + c``, ``y' = d x + e y + f``, PyReconstruct's
    ``Transform`` convention.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from sectiontps.io import read_pyreconstruct
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> trace = [[0, 1, 0], [0, 0, 1], [0, 0, 0], True, False, False, ["none", "none"], []]
    >>> sec = {"thickness": 0.05, "mag": 0.01, "tforms": {"default": [1, 0, 0, 0, 1, 0]},
    ...        "contours": {"cell": [trace]}}
    >>> _ = (d / "demo.jser").write_text(json.dumps({"series": {"alignment": "default"},
    ...                                              "sections": [sec, sec]}))
    >>> shift = [[1, 0, 2], [0, 1, 3], [0, 0, 1]]
    >>> out = write_pyreconstruct(d / "demo.jser", d / "aligned.jser", {0: shift, 1: shift})
    >>> copy = read_pyreconstruct(out)
    >>> copy.alignment_names(), copy.with_alignment("sectiontps").sections[1].transform[:2, 2].tolist()
    (['default', 'sectiontps'], [2.0, 3.0])
    """
    source = Path(source)
    what = f"{source}"
    if not isinstance(name, str) or not name or name == NO_ALIGNMENT:
        msg = f"{what}: the alignment name must be a non-empty string, not {NO_ALIGNMENT!r}; got {name!r}"
        raise ValueError(msg)
    out = Path(output)
    if out.is_dir():
        out = out / source.name
    if source.exists() and (
        out.resolve() == source.resolve() or (out.exists() and os.path.samefile(out, source))
    ):
        msg = f"{out}: refusing to overwrite the source series {source}; write the copy elsewhere"
        raise ValueError(msg)
    hidden = source.parent / f".{source.stem}"
    if _inside(out, hidden):
        msg = f"{out}: refusing to write inside PyReconstruct's working folder {hidden} of the source series"
        raise ValueError(msg)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)
        read_pyreconstruct(source, alignment=NO_ALIGNMENT)  # validates every section and alignment
        layout = _layout(source, _load_json(source, keep_integers=True))
    numbers = [number for number, _, _ in layout.entries]
    matrices = _matrices(transforms, numbers, what=what, every=True)
    present = [number for number, _, sec in layout.entries if name in sec["tforms"]]
    if present and not replace:
        msg = (
            f"{what}: section(s) {present[:10]} already have an alignment {name!r}; "
            "choose another name or pass replace=True"
        )
        raise ValueError(msg)
    for number, _, sec in layout.entries:
        m = matrices[number]
        sec["tforms"][name] = [float(v) for v in (m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2])]
    if current:
        layout.series["alignment"] = name
    text = json.dumps(layout.data)
    out.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(out, text.encode("ascii"))
    return out


# --------------------------------------------------------------- RECONSTRUCT


def _tag_end(data: bytes, start: int) -> int:
    """Index just past the ``>`` closing the start tag at ``start`` (quotes respected)."""
    quote = None
    for i in range(start, len(data)):
        c = data[i : i + 1]
        if quote:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return i + 1
    return len(data)


def _attr_edits(path: Path, data: bytes, node, values: dict[str, str]) -> list[tuple[int, int, bytes]]:
    """Replacements ``(start, end, bytes)`` of attribute values in ``node``'s start tag."""
    end = _tag_end(data, node.offset)
    tag = data[node.offset : end]
    edits, seen = [], set()
    for m in re.finditer(rb"\s([A-Za-z_:][-\w:.]*)\s*=\s*(\"[^\"]*\"|'[^']*')", tag):
        key = m.group(1).decode("ascii", "replace")
        if key in values:
            start = node.offset + m.start(2) + 1
            edits.append((start, node.offset + m.end(2) - 1, values[key].encode("ascii")))
            seen.add(key)
    missing = sorted(set(values) - seen)
    if missing:  # the reader requires these attributes, so this does not happen with a readable file
        msg = f"{path}: line {node.line}: <{node.tag}> has no attribute(s) {missing} to rewrite"
        raise ValueError(msg)
    return edits


def _coefs(values) -> str:
    return " " + " ".join(repr(float(v)) for v in values)


def _poly_attrs(xcoef, ycoef) -> dict[str, str]:
    quadratic = np.any(np.asarray(xcoef)[3:] != 0) or np.any(np.asarray(ycoef)[3:] != 0)
    return {"dim": "6" if quadratic else "3", "xcoef": _coefs(xcoef), "ycoef": _coefs(ycoef)}


def _affine_attrs(m: np.ndarray) -> dict[str, str]:
    return _poly_attrs([m[0, 2], m[0, 0], m[0, 1], 0, 0, 0], [m[1, 2], m[1, 0], m[1, 1], 0, 0, 0])


def _compose_affine(poly: PolynomialTransform, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of ``poly(a(x))`` (a quadratic after an affine map is a quadratic), exactly expanded."""
    u = (a[0, 2], a[0, 0], a[0, 1])  # constant, x, y parts of the first output of a
    v = (a[1, 2], a[1, 0], a[1, 1])

    def linear(p):
        return np.array([p[0], p[1], p[2], 0.0, 0.0, 0.0])

    def product(p, q):
        c, px, py = p
        d, qx, qy = q
        return np.array([c * d, c * qx + d * px, c * qy + d * py, px * qy + py * qx, px * qx, py * qy])

    basis = np.stack([np.eye(6)[0], linear(u), linear(v), product(u, v), product(u, u), product(v, v)])
    return poly.xcoef @ basis, poly.ycoef @ basis


def _retransform(path: Path, data: bytes, matrix: np.ndarray, frame: str = "image") -> bytes:
    """The section file ``data`` with its image transform mapping the image frame by ``matrix``.

    ``frame="image"``: ``matrix`` maps the image frame to the new aligned
    frame; the image ``<Transform>`` (section -> image) becomes
    ``matrix^-1`` (dim 3). The traces keep their image-frame position: every
    contour transform ``P_c`` becomes ``P_c o P_img^-1 o matrix^-1`` (exact,
    dim 3 or 6) when the old image transform ``P_img`` is affine; under a
    nonlinear ``P_img`` (not expressible that way) the contour points are
    rewritten in the new section frame under the identity (dim 0).

    ``frame="stored"``: ``matrix`` (``C``) maps the stored alignment's
    section frame to the new one, after the stored transform: the image
    transform becomes ``P_img o C^-1`` and every contour transform
    ``P_c o C^-1``, both exact (an affine map after a quadratic is a
    quadratic), so a RECONSTRUCT polynomial is kept, not approximated.
    """
    root = _parse_xml(path, data)
    nodes = [n for n in root.children if n.tag == "Transform"]
    image = next((n for n in nodes if any(c.tag == "Image" for c in n.children)), None)
    if image is None:
        if np.allclose(matrix, np.eye(3), rtol=0.0, atol=1e-15):
            return data
        msg = (
            f"{path}: the section has no <Image>, so its image frame is its section frame and "
            "cannot take a new alignment (only the identity)"
        )
        raise ValueError(msg)
    p_img = _transform(path, image)
    inverse = np.linalg.inv(matrix)
    if frame == "stored":
        edits = _attr_edits(path, data, image, _poly_attrs(*_compose_affine(p_img, inverse)))
        for node in (n for n in nodes if n is not image):
            composed = _compose_affine(_transform(path, node), inverse)
            edits += _attr_edits(path, data, node, _poly_attrs(*composed))
        return _edited(data, edits)
    edits = _attr_edits(path, data, image, _affine_attrs(inverse))
    for node in nodes:
        if node is image:
            continue
        p_c = _transform(path, node)
        if p_img.is_affine:
            back = np.linalg.inv(p_img.affine) @ inverse  # new section frame -> old section frame
            edits += _attr_edits(path, data, node, _poly_attrs(*_compose_affine(p_c, back)))
            continue
        identity = {"dim": "0", "xcoef": " 0 1 0 0 0 0", "ycoef": " 0 0 1 0 0 0"}
        edits += _attr_edits(path, data, node, identity)
        for contour in (c for c in node.children if c.tag == "Contour"):
            pts = _points(path, contour)
            if len(pts):
                img = p_img(p_c.inverse(pts))
                new = img @ matrix[:2, :2].T + matrix[:2, 2]
                text = "".join(f"{x!r} {y!r}, " for x, y in new.tolist()).rstrip()
                edits += _attr_edits(path, data, contour, {"points": text})
    return _edited(data, edits)


def _edited(data: bytes, edits: list[tuple[int, int, bytes]]) -> bytes:
    out = bytearray(data)
    for start, end, value in sorted(edits, reverse=True):
        out[start:end] = value
    return bytes(out)


def _check_copy(path: Path, before, data: bytes, matrix: np.ndarray, frame: str) -> None:
    """The rewritten section reads back as asked (before anything is written).

    Its traces keep their image-frame points, and they and the stored
    transform land where ``matrix`` puts them: ``matrix`` itself (``frame``
    "image"), or ``matrix`` after the section's stored alignment ``before``
    (``frame`` "stored": ``Section.transform`` is ``matrix @ before.transform``,
    the traces ``matrix`` of where ``before`` put them, a polynomial kept).
    """
    number = before.index
    try:
        section, _ = _read_section(path, number, data)
    except ValueError as exc:
        msg = f"{path}: section {number}: the new transform gives a section file that does not read: {exc}"
        raise ValueError(msg) from None
    expected = matrix @ before.transform if frame == "stored" else matrix
    scale = max(1.0, float(np.abs(expected).max()))
    problems = []
    if not np.allclose(section.transform, expected, rtol=0.0, atol=1e-9 * scale):
        problems.append(f"transform {section.transform[:2].tolist()}, not {expected[:2].tolist()}")
    if frame == "image" and section.polynomial is not None:
        problems.append("a polynomial transform where an affine one was written")
    if before.traces:
        image_old = np.vstack([t.points for t in before.traces])
        image_new = np.vstack([t.points for t in section.traces]) if section.traces else np.zeros((0, 2))
        size = max(1.0, float(np.abs(image_old).max()))
        placed_old = before.to_section(image_old) if frame == "stored" else image_old
        aligned = placed_old @ matrix[:2, :2].T + matrix[:2, 2]
        if image_new.shape != image_old.shape or not np.allclose(image_new, image_old, rtol=0.0,
                                                                 atol=1e-9 * size):
            problems.append("traces that moved in the image frame")
        elif not np.allclose(section.to_section(image_new), aligned, rtol=0.0, atol=1e-9 * size * scale):
            problems.append("traces that the new transform does not place where it was asked to")
    if problems:
        msg = f"{path}: section {number}: the rewritten file reads back with {'; '.join(problems)}"
        raise ValueError(msg)


def write_reconstruct_series(source, output, transforms, *, frame: str = "image") -> Path:
    """Write a copy of a RECONSTRUCT series into another folder with new section transforms.

    Parameters
    ----------
    source : str or Path
        The ``.ser`` file, or a folder holding exactly one (as
        :func:`read_reconstruct_series`).
    output : str or Path
        The folder to write the copy to (created if needed). Not the source
        folder nor inside it. Files of the same names there are replaced;
        section files of the series' name that the copy would not replace
        are an error (they would be read as part of the copy).
    transforms : mapping of int to (3, 3) array_like
        Section number -> affine matrix, image frame -> aligned frame (as
        :attr:`Section.transform`), or with ``frame="stored"`` the stored
        alignment's frame -> the new one. Sections not in the mapping are
        copied unchanged.
    frame : {"image", "stored"}, optional
        What the matrices start from. ``"stored"``: they are applied after
        each section's stored transform, exactly, a RECONSTRUCT polynomial
        (``dim`` 4-6) included, which ``"image"`` replaces by an affine map
        (what ``--alignment refine`` needs: its corrections are of the
        stored alignment; ``auto`` registers the image frame).

    Returns
    -------
    Path
        The ``.ser`` file of the copy.

    Raises
    ------
    ValueError
        The source does not read; the output is the source folder or inside
        it; stale section files in the output; a transform not affine,
        singular or for a section the series does not have; a new transform
        for a section without an image (other than the identity).

    Notes
    -----
    RECONSTRUCT's image ``<Transform>`` maps section -> image coordinates
    (see :mod:`sectiontps.io.reconstruct`), so it becomes ``T^-1`` for the
    requested ``T``, written as ``dim="3"``. Each trace keeps its image-frame
    position: its own transform ``P_c`` (section -> stored) becomes
    ``P_c o P_img^-1 o T^-1`` (``dim`` 3, or 6 when ``P_c`` is quadratic),
    the stored points untouched, as RECONSTRUCT does when a section is moved.
    Where the old image transform was nonlinear that composition is not a
    polynomial; there the points are rewritten in the new section frame
    under the identity (``dim="0"``). The ``.ser`` and everything else in
    the section files are copied byte for byte; the images are not copied
    (their ``src`` is kept as written).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sectiontps.io import read_reconstruct_series
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "in").mkdir()
    >>> _ = (d / "in" / "demo.ser").write_text('<Series index="1"/>')
    >>> _ = (d / "in" / "demo.1").write_text(
    ...     '<Section index="1" thickness="0.05">'
    ...     '<Transform dim="1" xcoef="1 1 0 0 0 0" ycoef="2 0 1 0 0 0">'
    ...     '<Image mag="0.01" src="a.jpg"/></Transform>'
    ...     '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">'
    ...     '<Contour name="cell" closed="true" points="0 0, 1 0, 0 1,"/>'
    ...     '</Transform></Section>')
    >>> turn = [[0, -1, 5], [1, 0, 0], [0, 0, 1]]
    >>> ser = write_reconstruct_series(d / "in", d / "out", {1: turn})
    >>> s = read_reconstruct_series(ser).sections[0]
    >>> bool(np.allclose(s.transform, turn)), s.traces[0].points[0].tolist()
    (True, [1.0, 2.0])
    """
    if frame not in ("image", "stored"):
        msg = f"frame must be 'image' or 'stored', got {frame!r}"
        raise ValueError(msg)
    ser = series_file(Path(source))
    out_dir = Path(output)
    if _inside(out_dir, ser.parent):
        msg = (
            f"{out_dir}: refusing to write the copy into the source series folder {ser.parent} "
            "or inside it; choose another folder"
        )
        raise ValueError(msg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)
        series = read_reconstruct_series(ser)  # validates everything the copy will hold
        files = _section_files(ser)
    sections = {section.index: section for section in series.sections}
    matrices = _matrices(transforms, list(files), what=str(ser), every=False)
    if out_dir.is_dir():
        stale = sorted(
            p.name
            for p in out_dir.iterdir()
            if p.name.startswith(ser.stem + ".")
            and p.name[len(ser.stem) + 1 :].isdecimal()
            and p.name not in {f.name for f in files.values()}
        )
        if stale:
            msg = (
                f"{out_dir}: holds section files of {ser.stem!r} that the copy would not replace "
                f"({', '.join(stale[:10])}); remove them or write to an empty folder"
            )
            raise ValueError(msg)
    written = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)  # said when the series was read
        for number, file in files.items():
            data = file.read_bytes()
            if number in matrices:
                data = _retransform(file, data, matrices[number], frame)
                _check_copy(file, sections[number], data, matrices[number], frame)
            written[file.name] = data
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, data in written.items():
        _write_atomic(out_dir / name, data)
    _write_atomic(out_dir / ser.name, ser.read_bytes())
    return out_dir / ser.name
