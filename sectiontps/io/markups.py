"""Landmarks exchanged with 3D Slicer: markups JSON (``.mrk.json``) and ``.fcsv``.

Both are read into ``(labels, points)`` with points in **RAS** (Slicer's
world frame); a file stored in LPS is converted by negating x and y, as
Slicer's own readers do. Correspondence between a fixed and a moving list is
by control-point label (:func:`pair_landmarks`).

Formats (from Slicer's sources, not guessed):

* ``.mrk.json``: ``markups-schema-v1.0.3.json``; ``markups[i].controlPoints``
  is a list of objects with ``label`` and ``position`` (3 numbers);
  ``coordinateSystem`` is ``"LPS"`` (the schema default) or ``"RAS"``.
* ``.fcsv``: ``vtkMRMLMarkupsFiducialStorageNode``; header lines
  ``# Markups fiducial file version = V``, ``# CoordinateSystem = C`` (``RAS``
  / ``LPS``, or Slicer 4's numbers 0 = RAS, 1 = LPS) and ``# columns =
  id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID``; then one
  comma-separated row per point. A file without a ``CoordinateSystem`` line
  is read as RAS (Slicer 4's fcsv default, flag 0).
"""

from __future__ import annotations

import csv
import io
import json
from collections import Counter
from pathlib import Path

import numpy as np

from ._untrusted import decode_utf8, finite_float, load_json, read_bytes

__all__ = ["pair_landmarks", "read_landmarks", "write_landmarks"]

_SCHEMA = (
    "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
    "Markups/Resources/Schema/markups-schema-v1.0.3.json#"
)
_FCSV_COLUMNS = "id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID"
_FLIP = np.array([-1.0, -1.0, 1.0])  # RAS <-> LPS
#: How much of a bad value a message shows.
_SHOWN = 60


def _system(path: Path, where: str, value) -> str:
    text = str(value).strip().upper()
    text = {"0": "RAS", "1": "LPS"}.get(text, text)
    if text not in ("RAS", "LPS"):
        msg = f"{path}: {where}: coordinate system {value!r} is not RAS or LPS"
        raise ValueError(msg)
    return text


def _short(value):
    """A parsed JSON value as shown in a message: long strings and nested lists cut short."""
    text = repr(value)
    return value if len(text) <= _SHOWN else text[:_SHOWN] + f"... ({len(text)} characters)"


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(".fcsv"):
        return "fcsv"
    if name.endswith(".json"):
        return "json"
    msg = f"{path}: unknown landmark file type (expected .mrk.json, .json or .fcsv)"
    raise ValueError(msg)


def _read_json(path: Path, data) -> tuple[list[str], np.ndarray]:
    markups = data.get("markups") if isinstance(data, dict) else None
    if not isinstance(markups, list) or not markups:
        msg = f"{path}: missing key 'markups' (a non-empty list) at the top level"
        raise ValueError(msg)
    labels, points = [], []
    for m, markup in enumerate(markups):
        where = f"markups[{m}]"
        if not isinstance(markup, dict):
            msg = f"{path}: {where} must be an object"
            raise ValueError(msg)
        system = _system(path, f"{where}.coordinateSystem", markup.get("coordinateSystem", "LPS"))
        cps = markup.get("controlPoints")
        if not isinstance(cps, list):
            msg = f"{path}: {where}: missing key 'controlPoints' (a list)"
            raise ValueError(msg)
        for k, cp in enumerate(cps):
            here = f"{where}.controlPoints[{k}]"
            if not isinstance(cp, dict):
                msg = f"{path}: {here} must be an object"
                raise ValueError(msg)
            if cp.get("positionStatus", "defined") != "defined":
                continue  # placeholders Slicer keeps for unplaced points
            for key in ("label", "position"):
                if key not in cp:
                    msg = f"{path}: {here}: missing key {key!r}"
                    raise ValueError(msg)
            pos = cp["position"]
            values = [finite_float(v) for v in pos] if isinstance(pos, list) else []
            if len(values) != 3 or None in values:
                shown = pos if not isinstance(pos, list) else [_short(v) for v in pos]
                msg = f"{path}: {here}.position must be 3 finite numbers, got {shown!r}"
                raise ValueError(msg)
            p = np.asarray(values, dtype=np.float64)
            labels.append(str(cp["label"]))
            points.append(p * _FLIP if system == "LPS" else p)
    return labels, np.array(points, dtype=np.float64).reshape(-1, 3)


def _read_fcsv(path: Path, text: str) -> tuple[list[str], np.ndarray]:
    system, columns = "RAS", _FCSV_COLUMNS.split(",")
    labels, points = [], []
    # Only \n ends a row: str.splitlines would also split labels at U+2028 etc.
    for number, line in enumerate(text.split("\n"), start=1):
        line = line.removesuffix("\r")
        if not line.strip():
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition("=")
            key = key.strip().lower()
            if sep and key == "coordinatesystem":
                system = _system(path, f"line {number}", value)
            elif sep and key == "columns":
                columns = [c.strip() for c in value.split(",")]
                missing = [c for c in ("x", "y", "z", "label") if c not in columns]
                if missing:
                    msg = f"{path}: line {number}: '# columns' lacks {', '.join(missing)}"
                    raise ValueError(msg)
            continue
        try:
            row = next(csv.reader(io.StringIO(line)))
        except csv.Error as exc:  # a field over csv.field_size_limit(), a stray NUL
            msg = f"{path}: line {number}: not a CSV row ({exc})"
            raise ValueError(msg) from None
        need = max(columns.index(c) for c in ("x", "y", "z", "label")) + 1
        if len(row) < need:
            msg = (
                f"{path}: line {number}: {len(row)} field(s), expected at least {need} "
                f"({','.join(columns[:need])})"
            )
            raise ValueError(msg)
        try:
            p = np.array([float(row[columns.index(c)]) for c in "xyz"])
        except ValueError:
            bad = [row[columns.index(c)] for c in "xyz"]
            msg = f"{path}: line {number}: x, y, z must be numbers, got {bad}"
            raise ValueError(msg) from None
        if not np.all(np.isfinite(p)):
            msg = f"{path}: line {number}: x, y, z must be finite, got {p.tolist()}"
            raise ValueError(msg)
        labels.append(row[columns.index("label")])
        points.append(p * _FLIP if system == "LPS" else p)
    return labels, np.array(points, dtype=np.float64).reshape(-1, 3)


def read_landmarks(path) -> tuple[list[str], np.ndarray]:
    """Read a Slicer point list (``.mrk.json`` or ``.fcsv``).

    Parameters
    ----------
    path : str or Path
        The file; the type is taken from the name (``.fcsv``, else JSON).

    Returns
    -------
    labels : list of str
        Control-point labels, in file order (all markups of a JSON file, in
        order; points whose ``positionStatus`` is not ``"defined"`` are
        skipped).
    points : (n, 3) ndarray of float
        Positions in RAS.

    Raises
    ------
    ValueError
        A malformed file, naming it and the line (``.fcsv``, JSON syntax) or
        the key (``markups[0].controlPoints[3].position``): bytes that are
        not UTF-8 (offset, line, column), JSON nested deeper than the parser
        allows, a position that is not 3 finite numbers in float range (a
        400-digit integer included), a ``.fcsv`` row that is not CSV (a
        field over ``csv.field_size_limit()``).

    Notes
    -----
    RAS and LPS differ by the sign of the first two axes:
    :math:`(x, y, z)_{RAS} = (-x, -y, z)_{LPS}`.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "f.fcsv"
    >>> write_landmarks(p, ["a", "b"], [[1, 2, 3], [4, 5, 6]], coordinate_system="LPS")
    >>> labels, pts = read_landmarks(p)
    >>> labels, pts[0].tolist()
    (['a', 'b'], [1.0, 2.0, 3.0])
    """
    path = Path(path)
    if _kind(path) == "json":
        return _read_json(path, load_json(path))
    return _read_fcsv(path, decode_utf8(path, read_bytes(path)))


def _check_labels(labels, points) -> tuple[list[str], np.ndarray]:
    labels = [str(v) for v in labels]
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 2 and pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    if pts.ndim != 2 or pts.shape[1] != 3:
        msg = f"points must have shape (n, 2) or (n, 3), got {pts.shape}"
        raise ValueError(msg)
    if len(labels) != len(pts):
        msg = f"{len(labels)} label(s) for {len(pts)} point(s)"
        raise ValueError(msg)
    if not np.all(np.isfinite(pts)):
        bad = [labels[i] for i in np.flatnonzero(~np.all(np.isfinite(pts), axis=1))]
        msg = f"non-finite coordinates for label(s) {bad}"
        raise ValueError(msg)
    return labels, pts


def write_landmarks(path, labels, points, coordinate_system: str = "RAS") -> None:
    """Write a Slicer point list (``.mrk.json`` or ``.fcsv``, from the name).

    Parameters
    ----------
    path : str or Path
        Output file.
    labels : sequence of str
        One label per point (commas and quotes are allowed; ``.fcsv`` quotes
        them as Slicer's CSV reader expects).
    points : (n, 3) or (n, 2) array_like of float
        Positions in **RAS** (a 2D list gets z = 0).
    coordinate_system : {"RAS", "LPS"}, default: "RAS"
        The frame the file stores; points are converted on writing.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "f.mrk.json"
    >>> write_landmarks(p, ["F-1"], [[1.5, -2, 0]])
    >>> read_landmarks(p)[1].tolist()
    [[1.5, -2.0, 0.0]]
    """
    path = Path(path)
    kind = _kind(path)
    system = _system(path, "coordinate_system argument", coordinate_system)
    labels, pts = _check_labels(labels, points)
    stored = pts * _FLIP if system == "LPS" else pts
    if kind == "json":
        doc = {
            "@schema": _SCHEMA,
            "markups": [
                {
                    "type": "Fiducial",
                    "coordinateSystem": system,
                    "coordinateUnits": "mm",
                    "controlPoints": [
                        {
                            "id": str(i + 1),
                            "label": lab,
                            "position": [float(v) for v in p],
                            "positionStatus": "defined",
                        }
                        for i, (lab, p) in enumerate(zip(labels, stored, strict=True))
                    ],
                }
            ],
        }
        path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        return
    for lab in labels:
        if "\n" in lab or "\r" in lab:
            msg = f"{path}: label {lab!r} holds a line break, which .fcsv cannot store"
            raise ValueError(msg)
    out = io.StringIO()
    out.write("# Markups fiducial file version = 4.11\n")
    out.write(f"# CoordinateSystem = {system}\n")
    out.write(f"# columns = {_FCSV_COLUMNS}\n")
    writer = csv.writer(out, lineterminator="\n")
    for i, (lab, p) in enumerate(zip(labels, stored, strict=True)):
        # repr() round-trips float64 exactly.
        writer.writerow(
            [
                str(i + 1),
                *(repr(float(v)) for v in p),
                "0",
                "0",
                "0",
                "1",
                "1",
                "1",
                "0",
                lab,
                "",
                "",
            ]
        )
    path.write_text(out.getvalue(), encoding="utf-8")


def pair_landmarks(fixed_labels, fixed_pts, moving_labels, moving_pts):
    """Match two landmark lists by label.

    Parameters
    ----------
    fixed_labels : sequence of str
        The fixed section's landmark labels.
    fixed_pts : (n, 3) or (n, 2) array_like of float
        Its points, one row per label.
    moving_labels : sequence of str
        The moving section's labels.
    moving_pts : (m, 3) or (m, 2) array_like of float
        Its points, one row per label.

    Returns
    -------
    labels : list of str
        The common labels, in the fixed list's order.
    fixed, moving : (k, 3) ndarray
        Row i of each belongs to ``labels[i]``.

    Raises
    ------
    ValueError
        Duplicate labels in either list, or labels present on one side only
        (all of them named, per side).

    Examples
    --------
    >>> labels, f, m = pair_landmarks(["a", "b"], [[0, 0, 0], [1, 0, 0]],
    ...                               ["b", "a"], [[5, 0, 0], [4, 0, 0]])
    >>> labels, m[:, 0].tolist()
    (['a', 'b'], [4.0, 5.0])
    """
    f_labels, f_pts = _check_labels(fixed_labels, fixed_pts)
    m_labels, m_pts = _check_labels(moving_labels, moving_pts)
    problems = []
    for side, labels in (("fixed", f_labels), ("moving", m_labels)):
        dups = sorted(lab for lab, n in Counter(labels).items() if n > 1)
        if dups:
            problems.append(f"duplicate labels in the {side} list: {dups}")
    only_f = [lab for lab in dict.fromkeys(f_labels) if lab not in set(m_labels)]
    only_m = [lab for lab in dict.fromkeys(m_labels) if lab not in set(f_labels)]
    if only_f:
        problems.append(f"labels on the fixed list but not on the moving one: {only_f}")
    if only_m:
        problems.append(f"labels on the moving list but not on the fixed one: {only_m}")
    if problems:
        raise ValueError("; ".join(problems))
    index = {lab: i for i, lab in enumerate(m_labels)}
    order = [index[lab] for lab in f_labels]
    return f_labels, f_pts.copy(), m_pts[order]
