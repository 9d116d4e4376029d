"""Read RECONSTRUCT XML series: a ``.ser`` file and numbered section files.

RECONSTRUCT (Fiala 2005) stores a series as ``NAME.ser`` beside one XML file
per section, ``NAME.1``, ``NAME.2``, ... Each section file is a ``<Section
index thickness>`` holding ``<Transform dim xcoef ycoef>`` elements; the one
that holds the ``<Image>`` is the section's alignment, the others wrap the
traced ``<Contour name closed points>`` elements.

Transform direction (read from RECONSTRUCT's ``nform.cpp`` and
PyReconstruct's importer, not guessed): the stored polynomial maps
**section coordinates -> stored coordinates**. A trace's section coordinates
are ``Nform::XYinverse`` of its stored points (RECONSTRUCT's DXF export calls
it "transform into section coord."), and the image's polynomial maps section
coordinates to image coordinates. So, with ``P_img`` the image transform and
``P_c`` the trace's own transform,

    section = P_c^-1(stored),    image = P_img(section),

and :attr:`Section.transform` (image -> section) is ``P_img^-1``.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ._untrusted import DeclarationRefused, hardened_expat
from .series import PolynomialTransform, Section, Series, SeriesWarning, Trace

__all__ = ["read_reconstruct_series"]

# RECONSTRUCT Nform: which of the 6 coefficients each dim uses
# (nform.cpp Nform::X / Nform::Y). dim 1 and 2 keep the unit diagonal that
# their formulas imply; dim 2 uses b[1] as the y scale, as Nform::Y does.
_MAX_DIM = 6
#: An image domain outlines an area: at least a triangle (RECONSTRUCT writes the 4 image corners).
_DOMAIN_POINTS = 3


@dataclass
class _Node:
    tag: str
    attrs: dict
    line: int
    children: list
    offset: int = -1  # byte offset of the start tag's "<" in the file


def _tree(data: bytes, encoding: str | None) -> _Node:
    parser = hardened_expat(encoding)
    root: list[_Node] = []
    stack: list[_Node] = []

    def start(tag, attrs):
        node = _Node(tag, attrs, parser.CurrentLineNumber, [], parser.CurrentByteIndex)
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.Parse(data, True)
    return root[0]


def _undeclared_8bit(data: bytes) -> bool:
    """True for bytes that are not UTF-8 in a file that declares no encoding."""
    head = data[:200].split(b"?>", 1)[0] if data.startswith(b"<?xml") else b""
    if b"encoding" in head:
        return False
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return True
    return False


def _parse_xml(path: Path, data: bytes | None = None) -> _Node:
    """Parse an XML file into a small tree that remembers element lines and byte offsets.

    The parser is :func:`~sectiontps.io._untrusted.hardened_expat`: a DTD
    with an internal subset, an entity declaration or an external entity is
    refused (file, line, column); RECONSTRUCT's own ``<!DOCTYPE Section
    SYSTEM "section.dtd">`` is allowed and not fetched.

    RECONSTRUCT on Windows writes names in the system code page without
    declaring it; a file that is not UTF-8 and declares no encoding is read
    as Windows-1252, with a :class:`SeriesWarning`.
    """
    if data is None:
        try:
            data = path.read_bytes()
        except OSError as exc:
            msg = f"{path}: cannot read file ({exc.strerror})"
            raise ValueError(msg) from exc
    try:
        return _tree(data, None)
    except DeclarationRefused as exc:
        msg = f"{path}: refused XML at line {exc.lineno}, column {exc.offset}: {exc.problem}"
        raise ValueError(msg) from None
    except expat.ExpatError as exc:
        error = exc
    if _undeclared_8bit(data):
        try:
            root = _tree(data, "windows-1252")
        except expat.ExpatError:  # DeclarationRefused too: the UTF-8 error below is the one to report
            pass
        else:
            warnings.warn(
                f"{path}: not UTF-8 and no encoding declared; read as Windows-1252 "
                "(RECONSTRUCT writes the system code page)",
                SeriesWarning,
                stacklevel=4,
            )
            return root
    problem = expat.ErrorString(error.code)
    msg = f"{path}: malformed XML at line {error.lineno}, column {error.offset}: {problem}"
    raise ValueError(msg) from None


def _where(path: Path, node: _Node) -> str:
    return f"{path}: line {node.line}: <{node.tag}>"


def _attr(path: Path, node: _Node, name: str, default=None) -> str:
    value = node.attrs.get(name)
    if value is None:
        if default is not None:
            return default
        msg = f"{_where(path, node)} is missing attribute {name!r}"
        raise ValueError(msg)
    return value


def _float(path: Path, node: _Node, name: str, default=None) -> float:
    text = _attr(path, node, name, default)
    try:
        value = float(text)
    except ValueError:
        msg = f"{_where(path, node)} attribute {name}={text!r} is not a number"
        raise ValueError(msg) from None
    if not np.isfinite(value):
        msg = f"{_where(path, node)} attribute {name}={text!r} is not finite"
        raise ValueError(msg)
    return value


def _bool(path: Path, node: _Node, name: str, default: str) -> bool:
    text = _attr(path, node, name, default).strip().lower()
    if text not in ("true", "false"):
        msg = f"{_where(path, node)} attribute {name}={text!r} is not 'true' or 'false'"
        raise ValueError(msg)
    return text == "true"


def _numbers(path: Path, node: _Node, name: str) -> np.ndarray:
    text = _attr(path, node, name)
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        msg = f"{_where(path, node)} attribute {name}={text.strip()!r} holds a non-number"
        raise ValueError(msg) from None
    if not np.all(np.isfinite(values)):
        msg = f"{_where(path, node)} attribute {name}={text.strip()!r} holds a non-finite value"
        raise ValueError(msg)
    return values


def _points(path: Path, node: _Node) -> np.ndarray:
    """Parse ``points="x y, x y, ..."`` (RECONSTRUCT ends the list with a comma)."""
    text = _attr(path, node, "points")
    chunks = [c for c in text.split(",") if c.strip()]
    out = _parsed_at_once(chunks)
    if out is not None:
        chunks = []  # every point is two numbers: nothing to name
    else:
        out = np.empty((len(chunks), 2))
    for i, chunk in enumerate(chunks):
        parts = chunk.split()
        try:
            if len(parts) != 2:
                raise ValueError
            out[i] = float(parts[0]), float(parts[1])
        except ValueError:
            msg = (
                f"{_where(path, node)} attribute points: point {i + 1} is {chunk.strip()!r}, "
                "expected two numbers 'x y'"
            )
            raise ValueError(msg) from None
    if not np.all(np.isfinite(out)):
        msg = f"{_where(path, node)} attribute points holds a non-finite value"
        raise ValueError(msg)
    return out


def _parsed_at_once(chunks: list[str]) -> np.ndarray | None:
    """The ``(m, 2)`` points of ``"x y"`` chunks in one numpy call, or None to parse them one by one."""
    tokens = [c.split() for c in chunks]
    if any(len(t) != 2 for t in tokens):
        return None
    try:
        return np.array([float(v) for t in tokens for v in t]).reshape(-1, 2)
    except ValueError:
        return None


def _mapped(path: Path, node: _Node, transform, points: np.ndarray, what: str) -> np.ndarray:
    """``transform(points)`` for the points of element ``node``; a failure or overflow names it."""
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            out = transform(points)
        except (ValueError, np.linalg.LinAlgError) as exc:
            msg = f"{_where(path, node)} attribute points: cannot be mapped by {what} ({exc})"
            raise ValueError(msg) from None
    if not np.all(np.isfinite(out)):
        first = int(np.flatnonzero(~np.all(np.isfinite(out), axis=1))[0])
        msg = (
            f"{_where(path, node)} attribute points: point {first + 1} {points[first].tolist()} "
            f"leaves the float range when mapped by {what}"
        )
        raise ValueError(msg)
    return out


def _domain(path: Path, node: _Node, mag: float) -> np.ndarray:
    """The image domain ``<Contour>`` (pixels) in series units; it must outline an area."""
    pts = _points(path, node)
    if len(pts) < _DOMAIN_POINTS:
        msg = (
            f"{_where(path, node)} attribute points: the image domain has {len(pts)} point(s), "
            f"expected at least {_DOMAIN_POINTS}"
        )
        raise ValueError(msg)
    with np.errstate(over="ignore"):
        out = pts * mag
    if not np.all(np.isfinite(out)):
        msg = (
            f"{_where(path, node)} attribute points: the image domain times mag={mag!r} "
            "leaves the float range"
        )
        raise ValueError(msg)
    return out


def _transform(path: Path, node: _Node) -> PolynomialTransform:
    """The polynomial of a ``<Transform>`` element, with RECONSTRUCT's dim rules."""
    text = _attr(path, node, "dim")
    try:
        dim = int(text)
    except ValueError:
        msg = f"{_where(path, node)} attribute dim={text!r} is not an integer"
        raise ValueError(msg) from None
    if not 0 <= dim <= _MAX_DIM:
        msg = f"{_where(path, node)} attribute dim={dim} is not a RECONSTRUCT transform (0-6)"
        raise ValueError(msg)
    coef = {}
    for name in ("xcoef", "ycoef"):
        values = _numbers(path, node, name)
        if values.size != 6:
            msg = f"{_where(path, node)} attribute {name} has {values.size} numbers, expected 6"
            raise ValueError(msg)
        coef[name] = values
    a, b = coef["xcoef"], coef["ycoef"]
    if dim == 0:
        a, b = np.array([0, 1, 0, 0, 0, 0.0]), np.array([0, 0, 1, 0, 0, 0.0])
    elif dim == 1:
        a = np.array([a[0], 1, 0, 0, 0, 0])
        b = np.array([b[0], 0, 1, 0, 0, 0])
    elif dim == 2:
        a = np.array([a[0], a[1], 0, 0, 0, 0])
        b = np.array([b[0], 0, b[1], 0, 0, 0])
    else:
        keep = np.arange(6) < dim
        a, b = np.where(keep, a, 0.0), np.where(keep, b, 0.0)
    poly = PolynomialTransform(a, b)
    if abs(np.linalg.det(poly.affine[:2, :2])) < 1e-12:
        msg = f"{_where(path, node)} is singular (xcoef {a.tolist()}, ycoef {b.tolist()})"
        raise ValueError(msg)
    return poly


def _section_files(ser: Path) -> dict[int, Path]:
    """Section number -> file for ``NAME.N`` beside ``NAME.ser``, sorted by number.

    Other ``NAME.*`` entries (``NAME.1x``, ``NAME.one``, ``NAME.x.123``, a
    folder ``NAME.5``) are skipped with a :class:`SeriesWarning` naming them.
    Two files giving the same number (``NAME.3`` and ``NAME.03``, or digits
    of another script) and section files that are symbolic links out of the
    series folder are errors.
    """
    prefix = ser.stem + "."
    folder = ser.parent.resolve()
    found: dict[int, Path] = {}
    skipped = []
    for p in sorted(ser.parent.iterdir(), key=lambda q: q.name):
        if not p.name.startswith(prefix) or p.name == ser.name:
            continue
        suffix = p.name[len(prefix) :]
        if not suffix.isdecimal():
            skipped.append(p.name)
            continue
        if p.is_symlink():
            try:
                target = p.resolve()
            except (OSError, RuntimeError) as exc:  # a loop (RuntimeError before Python 3.13)
                msg = f"{p}: section file is a symbolic link that cannot be followed ({exc})"
                raise ValueError(msg) from None
            if target.parent != folder and folder not in target.parents:
                msg = (
                    f"{p}: section file is a symbolic link to {target}, outside the series folder "
                    f"{folder}; refusing to read it (copy the file into the folder instead)"
                )
                raise ValueError(msg)
        if not p.is_file():
            skipped.append(p.name)
            continue
        number = int(suffix)
        if number in found:
            msg = (
                f"{ser}: section files {found[number].name!r} and {p.name!r} both give section "
                f"{number}; remove or rename one of them"
            )
            raise ValueError(msg)
        found[number] = p
    if skipped:
        shown = ", ".join(skipped[:20]) + (f", ... ({len(skipped)} in all)" if len(skipped) > 20 else "")
        warnings.warn(
            f"{ser}: skipped {len(skipped)} file(s) beside the series that are not section files "
            f"({ser.stem}.N): {shown}",
            SeriesWarning,
            stacklevel=3,
        )
    return dict(sorted(found.items()))


def _gaps(numbers: list[int], limit: int = 10) -> tuple[int, list[int]]:
    """How many numbers are missing between the first and last of sorted ``numbers``, and the first few."""
    count = numbers[-1] - numbers[0] + 1 - len(numbers)
    first: list[int] = []
    for a, b in itertools.pairwise(numbers):
        n = a + 1
        while n < b and len(first) < limit:
            first.append(n)
            n += 1
        if len(first) >= limit:
            break
    return count, first


def _fit_affine(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    design = np.column_stack([source, np.ones(len(source))])
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    return np.vstack([coef.T, [0.0, 0.0, 1.0]])


def _transform_nodes(path: Path, root: _Node):
    """A section's ``<Transform>`` nodes: the image's transform, the image domain, the raw traces.

    Returns ``(image transform or None, domain or None, [(name, section-frame
    points, closed, node)])``; the traces' points are mapped into the section
    frame by their own transform's inverse.
    """
    image_poly, domain, raw = None, None, []
    for tnode in (n for n in root.children if n.tag == "Transform"):
        poly = _transform(path, tnode)
        images = [c for c in tnode.children if c.tag == "Image"]
        contours = [c for c in tnode.children if c.tag == "Contour"]
        if images:
            if image_poly is not None:
                warnings.warn(
                    f"{_where(path, tnode)} holds a second <Image>; the first one defines "
                    "the section's image frame",
                    SeriesWarning,
                    stacklevel=4,
                )
                continue
            image_poly = poly
            mag = _float(path, images[0], "mag")
            if mag <= 0:
                msg = (
                    f"{_where(path, images[0])} attribute mag={mag!r} must be positive "
                    "(the size of an image pixel in series units)"
                )
                raise ValueError(msg)
            if contours:  # the image domain, stored in pixels
                domain = _domain(path, contours[0], mag)
            continue
        for c in contours:
            name = _attr(path, c, "name")
            pts = _points(path, c)
            closed = _bool(path, c, "closed", "true")
            section_pts = _mapped(path, c, poly.inverse, pts, "its transform's inverse") if len(pts) else pts
            raw.append((name, section_pts, closed, c))
    return image_poly, domain, raw


def _stored_transform(image_poly, domain, traces) -> tuple[np.ndarray, PolynomialTransform | None]:
    """:attr:`Section.transform` (the inverse of the image's ``<Transform>``, 3x3) and the polynomial.

    A nonlinear image transform is kept as ``polynomial``; the matrix is then
    the best affine fit of its inverse over the image domain (else over the
    traces).
    """
    if image_poly.is_affine:
        transform, polynomial = np.linalg.inv(image_poly.affine), None
    else:
        polynomial = image_poly
        extent = domain if domain is not None else (np.vstack([t.points for t in traces]) if traces else None)
        if extent is None:
            transform = np.linalg.inv(image_poly.affine)
        else:
            lo, hi = extent.min(axis=0), extent.max(axis=0)
            gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 9), np.linspace(lo[1], hi[1], 9))
            grid = np.column_stack([gx.ravel(), gy.ravel()])
            transform = _fit_affine(grid, image_poly.inverse(grid))
    return transform, polynomial


def _read_section(path: Path, index: int, data: bytes | None = None) -> tuple[Section, list[str]]:
    """One section; ``z`` is filled in by the caller. Returns skipped-trace notes."""
    root = _parse_xml(path, data)
    if root.tag != "Section":
        msg = f"{_where(path, root)} is not a RECONSTRUCT section (root must be <Section>)"
        raise ValueError(msg)
    thickness = _float(path, root, "thickness")
    if thickness < 0:
        msg = f"{_where(path, root)} attribute thickness={thickness} is negative"
        raise ValueError(msg)
    stored = _attr(path, root, "index")
    if stored.strip() != str(index):
        warnings.warn(
            f"{path}: <Section index={stored!r}> differs from the file number {index}; "
            "using the file number, as RECONSTRUCT does",
            SeriesWarning,
            stacklevel=3,
        )

    image_poly, domain, raw = _transform_nodes(path, root)

    identity = PolynomialTransform([0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0])
    image_poly = image_poly or identity
    traces, skipped = [], []
    for name, section_pts, closed, node in raw:
        if len(section_pts) < 3:
            skipped.append(
                f"section {index} ({path.name}): trace {name!r} (line {node.line}) has "
                f"{len(section_pts)} point(s)"
            )
            continue
        image_pts = _mapped(path, node, image_poly, section_pts, "the image transform")
        traces.append(Trace(name, image_pts, closed))

    transform, polynomial = _stored_transform(image_poly, domain, traces)
    section = Section(
        index,
        0.0,
        thickness,
        tuple(traces),
        transform,
        str(path),
        polynomial=polynomial,
        domain=domain,
    )
    return section, skipped


def series_file(path: Path) -> Path:
    """``path``, or the one ``.ser`` file in it when it is a folder (a ValueError for none or several)."""
    if path.is_dir():
        candidates = sorted(path.glob("*.ser"))
        if len(candidates) != 1:
            msg = f"{path}: expected exactly one .ser file in the folder, found {len(candidates)}"
            raise ValueError(msg)
        return candidates[0]
    return path


def read_reconstruct_series(path) -> Series:
    """Read a RECONSTRUCT series (``NAME.ser`` and its section files ``NAME.N``).

    Parameters
    ----------
    path : str or Path
        The ``.ser`` file, or a folder holding exactly one.

    Returns
    -------
    Series
        Sections sorted by number. Trace points are in each section's image
        frame; ``Section.transform`` maps them into the aligned section
        frame (see :mod:`sectiontps.io.series`). Image domains (the
        ``domain1`` outlines, stored in pixels) become ``Section.domain``,
        scaled by the image's ``mag``; they are not traces.

    Raises
    ------
    ValueError
        Malformed XML (file, line and column), a DTD internal subset or
        entity declaration (refused outright, file, line and column), a
        missing or non-numeric attribute (file, line, element, attribute),
        a transform with ``dim`` outside 0-6, an ``<Image mag>`` that is not
        positive, an image domain of fewer than 3 points, trace points that
        leave the float range when transformed (file, line, point), no
        section files for the series.

    Warns
    -----
    SeriesWarning
        Traces with fewer than 3 points are dropped and listed (section and
        trace name); gaps in the section numbering are listed; a section
        whose ``index`` attribute differs from its file number.

    Notes
    -----
    Transforms: ``dim`` 0-3 are affine and read exactly. ``dim`` 4-6 are
    RECONSTRUCT's quadratic polynomial (``x y``, ``x^2``, ``y^2`` terms);
    they are kept exactly in ``Section.polynomial`` (section -> image) and
    inverted by Newton's method, and ``Section.transform`` is then the
    least-squares affine fit over the image domain. Coefficients beyond a
    transform's ``dim`` are ignored, as RECONSTRUCT ignores them; ``dim`` 2
    uses ``ycoef[1]`` as the y scale (``Nform::Y``).

    z (RECONSTRUCT ``SectionsInfo::ZDistance``): the summed thickness of all
    sections numbered up to and including this one, section 0 excluded
    (conventionally a calibration grid); with the series attribute
    ``zMidSection="true"`` half of the section's own thickness is taken
    instead of all of it. Section 0, if present, has z = 0.

    References
    ----------
    J. C. Fiala, "Reconstruct: a free editor for serial section microscopy",
    J. Microsc. 218 (2005) 52-61. https://doi.org/10.1111/j.1365-2818.2005.01466.x

    Examples
    --------
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "demo.ser").write_text('<Series index="1" zMidSection="false"/>')
    >>> _ = (d / "demo.1").write_text(
    ...     '<Section index="1" thickness="0.05">'
    ...     '<Transform dim="1" xcoef="1 1 0 0 0 0" ycoef="2 0 1 0 0 0">'
    ...     '<Image mag="0.01" src="a.jpg"/></Transform>'
    ...     '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">'
    ...     '<Contour name="cell" closed="true" points="0 0, 1 0, 0 1,"/>'
    ...     '</Transform></Section>')
    >>> s = read_reconstruct_series(d / "demo.ser").sections[0]
    >>> s.z, s.traces[0].points[0].tolist(), s.transformed_traces()[0].points[0].tolist()
    (0.05, [1.0, 2.0], [0.0, 0.0])
    """
    ser = Path(path)
    try:
        ser = series_file(ser)
        found = ser.is_file()
    except OSError as exc:  # a name the file system refuses (too long), a folder that cannot be listed
        msg = f"{ser}: cannot read the series ({exc.strerror or exc})"
        raise ValueError(msg) from exc
    if not found:
        msg = f"{ser}: no such RECONSTRUCT series file"
        raise ValueError(msg)
    root = _parse_xml(ser)
    if root.tag != "Series":
        msg = f"{_where(ser, root)} is not a RECONSTRUCT series (root must be <Series>)"
        raise ValueError(msg)
    mid = _bool(ser, root, "zMidSection", "false")

    files = _section_files(ser)
    if not files:
        msg = f"{ser}: no section files found: expected {ser.stem}.1, {ser.stem}.2, ... in {ser.parent}"
        raise ValueError(msg)
    numbers = [n for n in files if n > 0]
    if numbers:
        count, first = _gaps(numbers)
        if count:
            names = ", ".join(f"{ser.stem}.{n}" for n in first)
            if count > len(first):
                names += f", ... ({count} in all)"
            warnings.warn(
                f"{ser}: section files missing from the numbering: {names}",
                SeriesWarning,
                stacklevel=2,
            )

    sections, skipped, total = [], [], 0.0
    for index, file in files.items():
        section, notes = _read_section(file, index)
        skipped += notes
        z = 0.0
        if index > 0:
            z = total + (section.thickness / 2.0 if mid else section.thickness)
            total += section.thickness
        sections.append(
            Section(
                section.index,
                z,
                section.thickness,
                section.traces,
                section.transform,
                section.source,
                polynomial=section.polynomial,
                domain=section.domain,
            )
        )
    if skipped:
        warnings.warn(
            f"{ser}: dropped {len(skipped)} trace(s) with fewer than 3 points: " + "; ".join(skipped),
            SeriesWarning,
            stacklevel=2,
        )
    units = (root.attrs.get("units") or "").strip() or None
    return Series(ser.stem, tuple(sections), str(ser), units=units)
