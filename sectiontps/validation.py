"""Checking arguments where they enter: real coordinate arrays, flags, callables, magnitudes.

Every check raises ``ValueError`` naming the argument (docs/fuzz.md, issue
13). An argument of the wrong *type* raises :class:`ArgumentTypeError`,
which is both a ``ValueError`` (what the documentation promises) and a
``TypeError`` (what Python code catching wrong types expects), the way
``numpy.exceptions.AxisError`` is both a ``ValueError`` and an
``IndexError``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = [
    "ArgumentTypeError",
    "as_real_array",
    "check_callable",
    "check_flag",
    "power_of_two_scale",
    "scaled_rms",
]

#: dtype kinds that convert to float64 without losing meaning: bool, signed and unsigned int, float.
_REAL_KINDS = "biuf"
#: How many offending entries a message lists.
_SHOWN = 5


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type: a ``TypeError`` that is also a ``ValueError``."""


def as_real_array(values, name: str) -> np.ndarray:
    """``values`` as a float64 array, refusing what would convert with a loss of meaning.

    Bool, integer and float arrays (and lists of them) convert; a complex
    array converts only when every imaginary part is zero. Strings (even
    ``"1.5"``), objects that are not real numbers (``None``, lists nested
    where a number belongs, dicts), integers beyond the float range and
    ragged lists raise ``ValueError`` naming ``name``. A float64 array is
    returned as it is (not copied).

    Examples
    --------
    >>> as_real_array([[1, 2], [3, 4]], "fixed")
    array([[1., 2.],
           [3., 4.]])
    >>> as_real_array(np.array(["1", "2"]), "fixed")
    Traceback (most recent call last):
    ...
    ValueError: fixed must hold numbers, got an array of strings (dtype <U1)
    """
    if not isinstance(values, np.ndarray):
        try:
            values = np.asarray(values)
        except (ValueError, TypeError) as exc:  # ragged nesting, a failing __array__
            msg = f"{name} must be a rectangular array of numbers: {exc}"
            raise ValueError(msg) from None
    kind = values.dtype.kind
    if values.dtype == np.float64:
        return values
    if kind in _REAL_KINDS:
        return values.astype(float)
    if kind == "c":
        imaginary = np.flatnonzero(values.imag.reshape(-1) != 0)
        if imaginary.size:
            shown = ", ".join(str(v) for v in values.reshape(-1)[imaginary[:_SHOWN]])
            msg = f"{name} must be real numbers, got complex values with an imaginary part ({shown})"
            raise ValueError(msg)
        return values.real.astype(float)
    if kind in "US":
        msg = f"{name} must hold numbers, got an array of strings (dtype {values.dtype})"
        raise ValueError(msg)
    if kind == "O":
        return _real_objects(values, name)
    msg = f"{name} must hold numbers, got an array of dtype {values.dtype}"
    raise ValueError(msg)


def _real_objects(values: np.ndarray, name: str) -> np.ndarray:
    """An object array whose every element is a real number, as float64."""
    flat = values.reshape(-1)
    out = np.empty(flat.shape)
    for i, item in enumerate(flat):
        real = isinstance(item, numbers.Real) and not isinstance(item, (str, bytes))
        if not real:
            msg = (f"{name} must hold numbers, got {type(item).__name__} {_short(item)} "
                   f"at position {np.unravel_index(i, values.shape)}")
            raise ValueError(msg)
        try:
            out[i] = float(item)
        except OverflowError:
            msg = f"{name} holds an integer of {len(str(abs(int(item))))} digits, beyond the float range"
            raise ValueError(msg) from None
    return out.reshape(values.shape)


def _short(item) -> str:
    try:
        text = repr(item)
    except Exception:  # only for a message
        text = "?"
    return text if len(text) <= 40 else text[:37] + "..."


def check_flag(value, name: str) -> bool:
    """``value`` as a bool; only ``True``/``False`` (Python or numpy) are accepted.

    ``"no"`` is truthy and ``None`` falsy, so neither is guessed at.

    >>> check_flag(np.True_, "robust")
    True
    """
    if not isinstance(value, bool | np.bool_):
        msg = f"{name} must be True or False, got {_short(value)}"
        raise ArgumentTypeError(msg)
    return bool(value)


def check_callable(value, name: str):
    """``value`` when it is callable (or None); the error names ``name`` before any work starts."""
    if value is not None and not callable(value):
        msg = f"{name} must be a callable (or None), got {type(value).__name__} {_short(value)}"
        raise ArgumentTypeError(msg)
    return value


def power_of_two_scale(*arrays: np.ndarray) -> float:
    """A power of two near the largest magnitude in ``arrays`` (1.0 for all zeros).

    Dividing by it is exact in binary floating point (no rounding, as long
    as nothing becomes subnormal), so a computation on the divided values
    multiplied back gives the same bits as on the originals wherever the
    originals neither overflow nor underflow, and a sound result where they
    would: the units of the input stop mattering.

    >>> power_of_two_scale(np.array([3.0, -1e300])) == 2.0 ** 996
    True
    """
    largest = 0.0
    for a in arrays:  # (a loop of ndarray methods: this runs several times per registration)
        if a.size:
            largest = max(largest, float(np.abs(a).max()))
    if not largest or not math.isfinite(largest):
        return 1.0
    return math.ldexp(1.0, math.frexp(largest)[1] - 1)


def scaled_rms(d: np.ndarray) -> float:
    """Root mean square length of the rows of ``d``, without squaring overflow or underflow."""
    d = np.asarray(d, dtype=float)
    if not d.size:
        return 0.0
    s = power_of_two_scale(d)
    u = d / s
    # add.reduce / count is what .sum and .mean compute, without their wrappers.
    return float(s * np.sqrt(np.add.reduce(np.add.reduce(u * u, axis=1)) / len(u)))
