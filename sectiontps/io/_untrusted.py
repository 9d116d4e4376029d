"""Reading files that may be damaged or hostile: every failure a ``ValueError`` naming the file.

* :func:`read_bytes`, :func:`decode_utf8`: an unreadable file or bytes that
  are not UTF-8 (named by byte offset, line and column).
* :func:`load_json`: JSON with integers too long for a float kept as
  :class:`LongInteger` (not turned into Python ints, which refuse more than
  4300 digits and take quadratic time), nesting too deep for the parser
  (``RecursionError``) and syntax errors, all named.
* :func:`finite_float`: a parsed JSON value as a finite float, or ``None``.
* :func:`hardened_expat`: an expat parser that refuses internal DTD subsets,
  entity declarations and external entities outright (issue 13, item 3),
  instead of relying on expat's defaults and its amplification limit. A
  ``<!DOCTYPE Section SYSTEM "section.dtd">`` line, as RECONSTRUCT writes
  it, is allowed: it declares nothing and nothing is fetched.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

__all__ = [
    "MAX_DIGITS",
    "DeclarationRefused",
    "LongInteger",
    "decode_utf8",
    "finite_float",
    "hardened_expat",
    "load_json",
    "read_bytes",
]

#: Integers longer than this are not turned into Python ints while parsing
#: (Python refuses more than 4300 digits; no float holds more than 309).
MAX_DIGITS = 400


@dataclass(frozen=True)
class LongInteger:
    """A JSON integer too long to be a float (kept as its text)."""

    text: str

    def __repr__(self) -> str:
        return f"<integer of {len(self.text.lstrip('-'))} digits>"


def _parse_int(text: str):
    if len(text) > MAX_DIGITS:
        return LongInteger(text)
    return int(text)


def read_bytes(path: Path) -> bytes:
    """The bytes of ``path``; an ``OSError`` (missing, a folder, a name too long) as a ``ValueError``."""
    try:
        return path.read_bytes()
    except OSError as exc:
        msg = f"{path}: cannot read file ({exc.strerror or exc})"
        raise ValueError(msg) from exc


def decode_utf8(path: Path, raw: bytes) -> str:
    """``raw`` as UTF-8 text; bytes that are not UTF-8 are named by offset, line and column."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        msg = (
            f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
            f"(line {line}, column {column})"
        )
        raise ValueError(msg) from None


def load_json(path: Path, *, keep_integers: bool = False):
    """The JSON value of ``path``; every failure is a ``ValueError`` naming the file.

    Integers longer than :data:`MAX_DIGITS` become :class:`LongInteger`
    (reported where a number is needed) unless ``keep_integers`` (a writer
    copying them through), where only Python's own limit applies.
    """
    text = decode_utf8(path, read_bytes(path))
    try:
        return json.loads(text, parse_int=int if keep_integers else _parse_int)
    except json.JSONDecodeError as exc:
        msg = f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        raise ValueError(msg) from None
    except ValueError as exc:  # an integer beyond Python's digit limit (keep_integers)
        msg = f"{path}: cannot read a number: {exc}"
        raise ValueError(msg) from None
    except RecursionError:
        msg = f"{path}: JSON nested too deeply (more levels than the parser allows)"
        raise ValueError(msg) from None


def finite_float(value) -> float | None:
    """``value`` (a parsed JSON value) as a finite float; ``None`` when it is not a finite number.

    Booleans, strings, :class:`LongInteger`, integers beyond the float range
    and NaN or infinities all give ``None``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        out = float(value)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


class DeclarationRefused(expat.ExpatError):
    """Raised from a handler of :func:`hardened_expat`: the document declares what is not allowed."""

    def __init__(self, problem: str, line: int, column: int):
        super().__init__(problem)
        self.problem, self.lineno, self.offset = problem, line, column


def hardened_expat(encoding: str | None = None):
    """An expat parser that refuses DTD internal subsets, entity declarations and external entities.

    A document type declaration without an internal subset (``<!DOCTYPE
    Section SYSTEM "section.dtd">``) is allowed; external DTDs and
    parameter entities are never read, and a reference to an entity they
    might declare is refused in text (in an attribute value expat itself
    drops it: nothing is expanded). A refused declaration raises
    :class:`DeclarationRefused` (an ``ExpatError`` with ``problem``,
    ``lineno`` and ``offset``) out of ``Parse``.
    """
    parser = expat.ParserCreate(encoding)
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def refuse(problem: str):
        raise DeclarationRefused(problem, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)

    def doctype(name, system_id, public_id, has_internal_subset):
        if has_internal_subset:
            refuse(f"a DTD with an internal subset (<!DOCTYPE {name} [...]>) is not allowed")

    def entity(name, is_parameter, value, base, system_id, public_id, notation):
        refuse(f"entity declaration {name!r} is not allowed")

    def unparsed(name, base, system_id, public_id, notation):
        refuse(f"unparsed entity declaration {name!r} is not allowed")

    def external(context, base, system_id, public_id):
        refuse(f"external entity {system_id or public_id!r} is not allowed")

    def skipped(name, is_parameter):
        refuse(f"reference to entity {name!r}, declared nowhere that is read")

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.UnparsedEntityDeclHandler = unparsed
    parser.ExternalEntityRefHandler = external
    parser.SkippedEntityHandler = skipped
    return parser
