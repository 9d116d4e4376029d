"""Hypothesis strategies that damage real files and real inputs the way users' files get damaged.

Every strategy returns ``(value, description)``: the description is what a
failing example prints, so a red run says what the file or call looked like.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data"
DATASETS = Path(os.environ.get("SECTIONTPS_DATASETS", ROOT.parent / "shared" / "datasets"))
CUBE = DATASETS / "reconstruct-cube"
MYSTERY = DATASETS / "mystery-object"
JSER = DATASETS / "pyreconstruct" / "shapes1.jser"
TFORMS = DATASETS / "pyreconstruct" / "tforms.txt"

#: Number-like tokens that a field holding a number may hold instead.
BAD_NUMBERS = (
    "", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "1e308", "1e-320", "0", "-1", "-0",
    "abc", "1,5", "0x10", "9" * 400, "1e300 1e300 1e300 1e300 1e300 1e300", "\u0663",
    "1" * 5000, "2147483648", "4294967296", "99999999999",
)
#: Raw JSON texts put where a value was.
BAD_JSON_VALUES = (
    "null", "true", "false", '""', '"x"', "-1", "0", "1e999", "-1e999", "NaN", "Infinity", "9" * 400,
    "[]", "{}", "[[1]]", '{"a": 1}', '[1, "x"]', '"\\u0663"', '"' + "x" * 200_000 + '"',
    "[" * 50_000 + "]" * 50_000, "[" * 500 + "1" + "]" * 500, "1" * 5000,
)


# ---- bytes ----------------------------------------------------------------


@st.composite
def damaged_bytes(draw, data: bytes):
    """``data`` truncated, with a byte flipped, non-UTF-8 bytes put in, a part cut out or doubled."""
    n = len(data)
    kind = draw(st.sampled_from(["truncate", "flip", "non-utf8", "delete", "repeat", "empty", "nul"]))
    at = draw(st.integers(0, max(n - 1, 0)))
    if kind == "truncate":
        return data[:at], f"truncated to {at} of {n} bytes"
    if kind == "flip":
        value = draw(st.integers(0, 255))
        return data[:at] + bytes([value]) + data[at + 1:], f"byte {at} set to {value:#04x}"
    if kind == "non-utf8":
        return data[:at] + b"\xff\xfe\xc3" + data[at:], f"bytes ff fe c3 put in at {at}"
    if kind == "delete":
        stop = draw(st.integers(at, min(n, at + 200)))
        return data[:at] + data[stop:], f"bytes {at}:{stop} cut out"
    if kind == "repeat":
        stop = draw(st.integers(at, min(n, at + 200)))
        return data[:stop] + data[at:], f"bytes {at}:{stop} doubled"
    if kind == "nul":
        return data[:at] + b"\x00" + data[at:], f"a NUL byte at {at}"
    return b"", "empty file"


# ---- JSON -----------------------------------------------------------------


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _paths(value, (*prefix, i))


def _get(node, path):
    for key in path:
        node = node[key]
    return node


_MARK = "__sectiontps_fuzz__"


@st.composite
def damaged_json(draw, text: str):
    """JSON ``text`` with one value of a wrong type, huge or deep; a key missing, extra or doubled."""
    doc = json.loads(text)
    paths = list(_paths(doc))
    # Leaves are many (coordinates), keys few: draw the kind of place first.
    dict_paths = [p for p in paths if isinstance(_get(doc, p), dict) and _get(doc, p)]
    kind = draw(st.sampled_from(["value", "value", "missing", "extra", "rename", "duplicate"]))
    if kind == "value" or not dict_paths:
        shallow = [p for p in paths if len(p) <= 4]
        path = draw(st.sampled_from(shallow if draw(st.booleans()) else paths))
        raw = draw(st.sampled_from(BAD_JSON_VALUES))
        if not path:
            return raw, f"the whole document replaced by {raw[:40]!r}"
        _get(doc, path[:-1])[path[-1]] = _MARK
        out = json.dumps(doc).replace(json.dumps(_MARK), raw, 1)
        return out, f"value at {list(path)} replaced by {raw[:40]!r} ({len(raw)} chars)"
    path = draw(st.sampled_from(dict_paths))
    node = _get(doc, path)
    key = draw(st.sampled_from(sorted(node, key=str)))
    if kind == "missing":
        del node[key]
        return json.dumps(doc), f"key {key!r} removed at {list(path)}"
    if kind == "extra":
        key = draw(st.sampled_from(["extra", "", "\u0663", "1", "01"]))
        node[key] = draw(st.sampled_from([1, None, "x", []]))
        return json.dumps(doc), f"an extra key at {list(path)}"
    if kind == "rename":
        new = draw(st.sampled_from(["01", "1", "-1", "\u0661", "", " x", str(key).upper()]))
        node[new] = node.pop(key)
        return json.dumps(doc), f"key {key!r} at {list(path)} renamed {new!r}"
    # a key given twice: json.dumps cannot, so splice the text
    out = json.dumps(doc)
    token = json.dumps(key) + ": "
    at = out.find(token)
    if at < 0:
        return out, "no duplicate (key not found)"
    out = out[:at] + token + "0, " + out[at:]
    return out, f"key {key!r} given twice"


# ---- XML and text ---------------------------------------------------------

_ATTRIBUTE = re.compile(r'(\w+)="([^"]*)"')


@st.composite
def damaged_xml(draw, text: str):
    """RECONSTRUCT XML with one attribute's value replaced, removed, doubled, or a DTD entity put in."""
    found = list(_ATTRIBUTE.finditer(text))
    kind = draw(st.sampled_from(["value", "value", "value", "remove", "double", "entity", "unclosed"]))
    if kind == "entity":
        bomb = ('<!DOCTYPE Section [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
                '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;"><!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">]>')
        body = re.sub(r"<!DOCTYPE[^>]*>", "", text, count=1)
        body = body.replace('name="', 'name="&d;', 1)
        at = body.find("?>") + 2
        return body[:at] + bomb + body[at:], "an internal DTD with nested entities used in a name"
    if kind == "unclosed":
        at = draw(st.integers(0, len(text)))
        return text[:at] + "<Contour " + text[at:], f"an unclosed tag at {at}"
    match = draw(st.sampled_from(found))
    name, value = match.group(1), match.group(2)
    if kind == "remove":
        return text[:match.start()] + text[match.end():], f"attribute {name} removed"
    if kind == "double":
        return (text[:match.end()] + f' {name}="{value}"' + text[match.end():],
                f"attribute {name} given twice")
    token = draw(st.sampled_from(BAD_NUMBERS))
    if name == "points" and draw(st.booleans()):
        token = draw(st.sampled_from(["1e308 1e308, 1 1, 2 0,", "nan 0, 1 1, 2 0,", "1 2 3, 4",
                                      "1e999 0, 0 1, 1 0,", ",,,", "1 1, 1 1, 1 1,"]))
    return (text[:match.start(2)] + token + text[match.end(2):],
            f"attribute {name}={value[:30]!r} set to {token[:40]!r} ({len(token)} chars)")


@st.composite
def damaged_lines(draw, text: str):
    """A whitespace-separated text file with one token replaced, a field lengthened, a line cut."""
    tokens = list(re.finditer(r"[^\s,]+", text))
    kind = draw(st.sampled_from(["token", "token", "token", "line-cut", "line-extra", "line-double"]))
    lines = text.splitlines(keepends=True)
    i = draw(st.integers(0, max(len(lines) - 1, 0)))
    if kind == "line-cut" and lines:
        words = lines[i].split(" ")
        half = " ".join(words[: len(words) // 2]) + "\n"
        return "".join([*lines[:i], half, *lines[i + 1:]]), f"line {i + 1} cut in half"
    if kind == "line-extra":
        extra = draw(st.sampled_from(["garbage\n", "1 2 3\n", "\n", "#\n", "1 " * 100 + "\n",
                                      "x" * 200_000 + "\n"]))
        return "".join([*lines[:i], extra, *lines[i:]]), f"line {extra[:20]!r} put in before line {i + 1}"
    if kind == "line-double" and lines:
        return "".join([*lines[: i + 1], lines[i], *lines[i + 1:]]), f"line {i + 1} given twice"
    match = draw(st.sampled_from(tokens))
    token = draw(st.sampled_from((*BAD_NUMBERS, "x" * 200_000, '"a,b"', "\u0661\u0662")))
    return (text[:match.start()] + token + text[match.end():],
            f"token {match.group()[:20]!r} set to {token[:40]!r} ({len(token)} chars)")


# ---- file names in a series folder ----------------------------------------

#: Stray files put beside a RECONSTRUCT series ``NAME.ser`` (suffix -> what it is).
ODD_NAMES = {
    "03": "NAME.03 beside NAME.3",
    "\u0663": "NAME.<Arabic-Indic 3> beside NAME.3",
    "\uff13": "NAME.<full-width 3> beside NAME.3",
    "3000000": "a stray NAME.3000000",
    "99999999999": "a stray NAME.99999999999",
    "-1": "NAME.-1",
    "3.bak": "NAME.3.bak",
    "3 ": "NAME.3 with a trailing space",
    "link": "NAME.N a symlink to a section file outside the folder",
    "dangling": "NAME.N a dangling symlink",
    "dir": "NAME.N a folder",
}


def copy_series(source: Path, stem: str, folder: Path) -> Path:
    """Copy series ``stem`` (``stem.ser``, ``stem.N``) from ``source`` into ``folder``; the new ``.ser``."""
    for f in sorted(source.glob(stem + ".*")):
        shutil.copyfile(f, folder / f.name)
    return folder / f"{stem}.ser"


def add_odd_name(ser: Path, kind: str, outside: Path) -> str:
    """Put the stray file ``kind`` of :data:`ODD_NAMES` beside ``ser``; the name it got."""
    stem, folder = ser.stem, ser.parent
    source = folder / f"{stem}.3"
    if kind == "link":
        target = outside / "elsewhere.3"
        shutil.copyfile(source, target)
        name = f"{stem}.{_next_index(ser)}"
        (folder / name).symlink_to(target)
        return name
    if kind == "dangling":
        name = f"{stem}.{_next_index(ser)}"
        (folder / name).symlink_to(outside / "missing.3")
        return name
    name = f"{stem}.{kind}"
    if kind == "dir":
        name = f"{stem}.{_next_index(ser)}"
        (folder / name).mkdir()
        return name
    shutil.copyfile(source, folder / name)
    return name


def _next_index(ser: Path) -> int:
    numbers = [int(p.suffix[1:]) for p in ser.parent.glob(ser.stem + ".*") if p.suffix[1:].isdigit()]
    return max(numbers, default=0) + 1


# ---- core inputs ----------------------------------------------------------


def landmark_pair(n: int = 12, seed: int = 0):
    """A well-posed pair: ``n`` scattered landmarks, the moving ones turned 20 degrees, shifted, bent."""
    rng = np.random.default_rng(seed)
    fixed = rng.uniform(0, 100, (n, 2))
    angle = np.radians(20)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moving = fixed @ rot.T + [5.0, -3.0] + 0.5 * np.sin(fixed / 17)
    return fixed, moving


def contour(m: int = 64, phase: float = 0.0, shift=(0.0, 0.0), scale: float = 1.0):
    """A closed lobed outline (no repeated end point), turned by ``phase`` radians."""
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    r = 30 * (1 + 0.2 * np.cos(3 * t + 0.3) + 0.08 * np.sin(2 * t))
    pts = np.column_stack([r * np.cos(t + phase), r * np.sin(t + phase)])
    return pts * scale + np.asarray(shift)


#: What one landmark array can be turned into; "must-fail" kinds have no valid answer.
ARRAY_DAMAGE = (
    "nan", "inf", "complex", "complex-real", "strings", "number-strings", "objects", "bool", "huge",
    "tiny", "duplicate", "row-missing", "column-missing", "column-extra", "flat", "3d", "empty", "two-rows",
    "ragged", "none", "scalar", "int64-max", "float16", "tilted-z",
)
MUST_FAIL = {"nan", "inf", "complex", "strings", "objects", "duplicate", "row-missing", "column-extra",
             "column-missing", "flat", "3d", "empty", "two-rows", "ragged", "none", "scalar", "tilted-z"}


@st.composite
def damaged_array(draw, points: np.ndarray):
    """``points`` ((n, 2) floats) damaged one way of :data:`ARRAY_DAMAGE`: (array, kind, description)."""
    kind = draw(st.sampled_from(ARRAY_DAMAGE))
    pts = np.array(points, dtype=float)
    n = len(pts)
    row = draw(st.integers(0, n - 1))
    if kind in ("nan", "inf"):
        pts[row, draw(st.integers(0, 1))] = np.nan if kind == "nan" else -np.inf
        return pts, kind, f"a {kind} at row {row}"
    if kind == "complex":
        return pts + 1j * (np.arange(n) % 3)[:, None], kind, "complex with imaginary parts"
    if kind == "complex-real":
        return pts.astype(complex), kind, "complex with zero imaginary parts"
    if kind == "strings":
        out = pts.astype(object)
        out[row, 0] = "a"
        return out.astype(str), kind, f"a string 'a' at row {row}"
    if kind == "number-strings":
        return pts.astype(str), kind, "the numbers as strings"
    if kind == "objects":
        out = pts.astype(object)
        out[row, 1] = draw(st.sampled_from([None, "x", [1, 2], {}]))
        return out, kind, f"an object array with {out[row, 1]!r} at row {row}"
    if kind == "bool":
        return pts > 50, kind, "a bool array"
    if kind == "huge":
        k = draw(st.integers(100, 305))  # coordinates reach 110: 1.1e307 still fits a float64
        return pts * 10.0**k, kind, f"scaled by 1e{k}"
    if kind == "tiny":
        k = draw(st.integers(100, 307))
        return pts * 10.0**-k, kind, f"scaled by 1e-{k}"
    if kind == "duplicate":
        other = (row + 1 + draw(st.integers(0, n - 2))) % n
        pts[other] = pts[row]
        return pts, kind, f"row {other} a copy of row {row}"
    if kind == "row-missing":
        return pts[:-1], kind, "one row fewer"
    if kind == "column-missing":
        return pts[:, :1], kind, "shape (n, 1)"
    if kind == "column-extra":
        return np.column_stack([pts, pts]), kind, "shape (n, 4)"
    if kind == "flat":
        return pts.ravel(), kind, "flattened to 1-D"
    if kind == "3d":
        return pts[None], kind, "shape (1, n, 2)"
    if kind == "empty":
        return np.empty((0, 2)), kind, "shape (0, 2)"
    if kind == "two-rows":
        return pts[:2], kind, "two rows"
    if kind == "ragged":
        rows = [list(p) for p in pts]
        rows[row] = [*rows[row], 1.0]
        return rows, kind, f"a ragged list (row {row} has 3 values)"
    if kind == "none":
        return None, kind, "None"
    if kind == "scalar":
        return 3.0, kind, "a scalar"
    if kind == "int64-max":
        return np.full_like(pts, 0, dtype=np.int64) + (np.arange(pts.size).reshape(pts.shape) * 2**50), \
            kind, "int64 values near 2**55"
    if kind == "float16":
        return pts.astype(np.float16), kind, "float16"
    z = np.linspace(0, 5, n)
    return np.column_stack([pts, z]), kind, "a third column that is not constant"


#: Bad values per option of ``register`` (and what the call must then do: None = either).
REGISTER_OPTIONS = {
    "method": ["paper", "default", "x", 1, None, ["paper"]],
    "linear": ["affine", "auto", "similarity", "x", 1, True],
    "smoothing": [0.0, 1.0, "auto", -1.0, float("nan"), float("inf"), "x", True, [1], 1e308, 1e-320],
    "center": [(0, 0), (1e308, 1e308), "ab", (np.nan, 0.0), (1, 2, 3), [[0, 0]], 5, (1e-320, 0)],
    "anchor": ["spline", "similarity", "x", 0],
    "drop_suspects": [True, False, "yes", 1, np.bool_(True), None],
    "rigid": ["robust", "spline", "x", 2],
    "labels": [None, "abc", list(range(3)), [None] * 12, [float("nan")] * 12],
    "progress": [None, 5, "x", True],
}
#: Option values that are right: the call must succeed with them.
GOOD_OPTION_VALUES = {
    ("method", "paper"), ("method", "default"), ("linear", "affine"), ("linear", "auto"),
    ("linear", "similarity"), ("smoothing", 0.0), ("smoothing", 1.0), ("smoothing", "auto"),
    # (no ("anchor", "spline"): with the default's robust rigid part it is refused)
    ("center", (0, 0)), ("anchor", "similarity"), ("drop_suspects", True),
    ("drop_suspects", False), ("rigid", "robust"), ("rigid", "spline"), ("labels", None), ("progress", None),
}
