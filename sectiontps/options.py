"""The user options, each defined once: name, type, default, allowed values, meaning.

Every layer spells an option its own way and checks it here, so that a bad
value is refused with the same text everywhere (only the spelling of the
name differs):

=========================  =================  ==================  ===============
layer                      spelling           "automatic"         example
=========================  =================  ==================  ===============
core and pyvista keywords  ``snake_case``     ``None``            ``drift_sigma``
VTK / ParaView properties  ``CamelCase``      ``0`` (numbers)     ``DriftSigma``
command line               ``--kebab-case``   flag left out       ``--drift-sigma``
=========================  =================  ==================  ===============

"Automatic" is the value that lets the software choose (``drift_sigma``: five
section spacings; ``max_rotation``: any turn; ``spacing``: z from the
points). The registration options that a ``method`` presets (``linear``,
``smoothing``, ``anchor``, ``rigid``, ``drop_suspects``) take the preset's
value when left at None, in every layer, VTK included (ParaView shows it as
the entry "from method"). A VTK number property cannot hold None, so 0
stands for it there (:data:`VTK_AUTOMATIC`); the VTK ``Reference`` is an
index, where 0 is the first section, so its choice ``"middle"`` is spelt -1
(:data:`VTK_MIDDLE`).

The words mean one thing each: ``robust`` is the Tukey-biweight fit
(``rigid="robust"``, :func:`sectiontps.register_procrustes` ``robust=True``);
dropping the landmarks the leave-one-out test flags is ``drop_suspects``
(:data:`RENAMED`: the old spelling is refused naming the new one).

Examples
--------
>>> OPTIONS["smoothing"].check(0.5)
0.5
>>> OPTIONS["smoothing"].check(-1.0, "Smoothing")
Traceback (most recent call last):
...
ValueError: Smoothing must be a finite number >= 0 or 'auto', got -1.0
>>> vtk_name("drift_sigma"), cli_flag("drift_sigma")
('DriftSigma', '--drift-sigma')
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .validation import ArgumentTypeError

__all__ = [
    "OPTIONS",
    "PAIR_METHODS",
    "RENAMED",
    "VTK_AUTOMATIC",
    "VTK_MIDDLE",
    "Option",
    "check_option",
    "cli_flag",
    "refuse_renamed",
    "vtk_name",
]

#: What a VTK number property holds for "automatic" (it cannot hold None).
VTK_AUTOMATIC = 0
#: The VTK ``Reference`` property's spelling of ``reference="middle"`` (0 is a section index).
VTK_MIDDLE = -1
#: The methods of one pair's registration (:data:`sectiontps.METHODS`); a stack also takes "procrustes".
PAIR_METHODS = ("paper", "default")
#: The sample-count budget of the matching (:data:`sectiontps.correspondence.MAX_COUNT`:
#: its anchored resampling holds count x count index arrays, 0.4 GiB at 4096).
MAX_SAMPLES = 4096
#: The fewest samples a structure's matching works with
#: (:func:`sectiontps.correspondence.check_match_options`, ``count >= 8``).
MIN_SAMPLES = 8
#: How much of a refused value a message repeats.
_SHOWN = 40


@dataclass(frozen=True)
class Option:
    """One user option.

    Attributes
    ----------
    name : str
        The core's keyword (``snake_case``); :func:`vtk_name` and
        :func:`cli_flag` give the other layers' spellings.
    kind : str
        ``"choice"``, ``"flag"``, ``"number"``, ``"integer"``,
        ``"number_or_auto"``, ``"reference"``, ``"compression"`` or ``"name"``.
    default
        The core's default; None is "automatic" or "from the method".
    meaning : str
        One line: what it does.
    choices : tuple of str
        The allowed values of a choice (and the word of ``"number_or_auto"``).
    low, high : float, optional
        The range of a number; ``low_open``: ``low`` itself is excluded.
    automatic : str
        What None (VTK: 0) means, where it means something of its own.
    scopes : tuple of str
        Where it applies: ``"pair"`` (one pair: :func:`sectiontps.register`,
        ``register_sections``, ``SectionRegistration``, ``sectiontps
        register``), ``"stack"`` (:func:`sectiontps.stack.register_stack`,
        ``reconstruct``, ``StackRegistration``, ``sectiontps reconstruct``).
    layers : tuple of str
        The layers that have it: ``"core"``, ``"python"`` (the pyvista
        helpers), ``"vtk"``, ``"cli"``, ``"paraview"``.
    absent : tuple of str
        ``"scope/layer"`` entries of :attr:`scopes` x :attr:`layers` where it
        does not apply (``"pair/core"`` for ``max_rotation``: ``register``
        takes landmark pairs, nothing is matched; ``"pair/paraview"`` for
        ``landmarks``: Section Registration chooses an array per input,
        ``FixedLandmarks`` and ``MovingLandmarks``). A VTK filter chooses
        ``landmarks`` with ``SetInputArrayToProcess``, not a property.
    """

    name: str
    kind: str
    default: object
    meaning: str
    choices: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    automatic: str = ""
    scopes: tuple[str, ...] = ("pair", "stack")
    layers: tuple[str, ...] = ("core", "python", "vtk", "cli", "paraview")
    absent: tuple[str, ...] = ()

    @property
    def rule(self) -> str:
        """What a value must be, the text every layer's message carries after the name."""
        if self.kind == "choice":
            return f"one of {', '.join(map(repr, self.choices))}"
        if self.kind == "flag":
            return "True or False"
        if self.kind == "number_or_auto":
            return f"a finite number >= {self.low:g} or {self.choices[0]!r}"
        if self.kind == "reference":
            return "'middle' or a section index >= 0"
        if self.kind == "compression":
            return "in (0, 1] (section height / block face height)"
        if self.kind == "name":
            return "the name of a point array (a non-empty str)"
        what = "an integer" if self.kind == "integer" else "a number"
        if self.low is not None and self.high is not None:
            left = "(" if self.low_open else "["
            unit = " of degrees" if self.name == "max_rotation" else ""
            return f"{what}{unit} in {left}{self.low:g}, {self.high:g}]"
        if self.low == 0 and self.low_open:
            return "a positive number" if self.kind == "number" else "a positive integer"
        return f"{what} >= {self.low:g}" if self.low is not None else what

    def message(self, value, spelled: str | None = None) -> str:
        """The refusal of ``value``: ``"<spelled> must be <rule>, got <value>"``."""
        return f"{spelled or self.name} must be {self.rule}, got {_short(value)}"

    def check(self, value, spelled: str | None = None, *, choices: tuple[str, ...] | None = None):
        """``value`` checked (and normalised: numbers as float or int), else the refusal.

        Parameters
        ----------
        value
            The value given; None is returned as None (automatic, or the
            method's preset) for an option whose default is None.
        spelled : str, optional
            The option's name as the caller's layer spells it (``"Smoothing"``,
            ``"--smoothing"``); default :attr:`name`.
        choices : tuple of str, optional
            A narrower set of choices where the caller takes fewer (one pair's
            ``method``).

        Raises
        ------
        ArgumentTypeError
            A value of the wrong type (a ``TypeError`` and a ``ValueError``).
        ValueError
            A value of the right type outside the allowed ones.
        """
        if value is None and self.default is None:
            return None
        option = self if choices is None else _replace_choices(self, choices)
        return _CHECKS[self.kind](option, value, spelled or self.name)


def _replace_choices(option: Option, choices: tuple[str, ...]) -> Option:
    return Option(**{**option.__dict__, "choices": tuple(choices)})


def _short(value) -> str:
    try:
        text = repr(value)
    except Exception:  # only for a message
        text = "?"
    return text if len(text) <= _SHOWN else text[: _SHOWN - 3] + "..."


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _choice(option: Option, value, spelled: str):
    if isinstance(value, str) and value in option.choices:
        return value
    error = ValueError if isinstance(value, str) else ArgumentTypeError
    raise error(option.message(value, spelled))


def _flag(option: Option, value, spelled: str):
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise ArgumentTypeError(option.message(value, spelled))


def _in_range(option: Option, number: float) -> bool:
    if not math.isfinite(number):
        return False
    if option.low is not None and (number <= option.low if option.low_open else number < option.low):
        return False
    return option.high is None or number <= option.high


def _number(option: Option, value, spelled: str):
    if not _is_number(value):
        raise ArgumentTypeError(option.message(value, spelled))
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ValueError(option.message(value, spelled)) from None
    if option.kind == "integer" and math.isfinite(number) and number != int(number):
        raise ValueError(option.message(value, spelled))
    if not _in_range(option, number):
        raise ValueError(option.message(value, spelled))
    return int(number) if option.kind == "integer" else number


def _number_or_auto(option: Option, value, spelled: str):
    if isinstance(value, str):
        if value in option.choices:
            return value
        raise ValueError(option.message(value, spelled))
    return _number(option, value, spelled)


def _reference(option: Option, value, spelled: str):
    if isinstance(value, str) and value == "middle":
        return value
    if isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_) and value >= 0:
        return int(value)
    raise ValueError(option.message(value, spelled))


def _compression(option: Option, value, spelled: str):
    """``(factor, cutting_direction_deg)`` as floats; None (also factor 1) for none."""
    try:
        if isinstance(value, str | bytes):  # (its characters would read as numbers)
            raise TypeError
        factor, direction = (float(v) for v in value)
    except (TypeError, ValueError):
        msg = f"{spelled} must be None or (factor, cutting_direction_deg), got {_short(value)}"
        raise ValueError(msg) from None
    if not math.isfinite(direction):
        msg = f"{spelled} cutting direction must be a finite angle in degrees, got {direction!r}"
        raise ValueError(msg)
    if not (math.isfinite(factor) and 0 < factor <= 1):
        raise ValueError(option.message(factor, f"{spelled} factor"))
    return None if factor == 1 else (factor, direction)


def _name(option: Option, value, spelled: str):
    if isinstance(value, str) and value:
        return value
    error = ValueError if isinstance(value, str) else ArgumentTypeError
    raise error(option.message(value, spelled))


_CHECKS = {
    "choice": _choice,
    "flag": _flag,
    "number": _number,
    "integer": _number,
    "number_or_auto": _number_or_auto,
    "reference": _reference,
    "compression": _compression,
    "name": _name,
}

_ALL = ("core", "python", "vtk", "cli", "paraview")
_FILTERS = ("python", "vtk", "cli", "paraview")

#: Every option a user sets through more than one layer, by its core name.
OPTIONS: dict[str, Option] = {
    o.name: o
    for o in (
        Option("method", "choice", "default",
               "the option preset: 'default' (this package's), 'paper' (Castanho & Tozzi as "
               "published), for a stack also 'procrustes' (least-squares rigid fits)",
               choices=("default", "paper", "procrustes")),
        Option("linear", "choice", None,
               "the spline's linear part: 'similarity' (the paper), 'affine' (Bookstein's) or "
               "'auto' (affine where the landmarks show it, decided once per pair)",
               choices=("similarity", "affine", "auto"), automatic="from the method"),
        Option("smoothing", "number_or_auto", None,
               "the spline's smoothing lambda in normalised units (0 interpolates); 'auto' "
               "chooses it by generalised cross-validation",
               choices=("auto",), low=0.0, automatic="from the method"),
        Option("anchor", "choice", None,
               "where the centre C goes: 'similarity' (S(C), the paper) or 'spline' (f(C))",
               choices=("similarity", "spline"), automatic="from the method"),
        Option("rigid", "choice", None,
               "where the rigid part comes from: 'spline' (its linear part, the paper) or "
               "'robust' (a Tukey-biweight fit of the linear model)",
               choices=("spline", "robust"), automatic="from the method"),
        Option("drop_suspects", "flag", None,
               "drop the landmarks the leave-one-out energy test flags, one at a time, and refit "
               "(was robust=)", automatic="from the method"),
        Option("robust", "flag", False,
               "register_procrustes: a Tukey-biweight fit instead of plain least squares",
               scopes=("procrustes",), layers=("core",)),
        Option("samples", "integer", 128,
               "matching: samples on the longest structure of a section (the others in "
               "proportion to their perimeter)",
               low=MIN_SAMPLES, high=MAX_SAMPLES, scopes=("stack",)),
        Option("max_rotation", "number", None,
               "matching: the largest turn, in degrees, of a section against its neighbour "
               "that the mounting allows",
               low=0.0, high=180.0, low_open=True, automatic="any turn", absent=("pair/core",)),
        Option("drift", "choice", "none",
               "'none' composes the pairwise transforms as they are; 'trend' keeps the stack's "
               "large-scale shape and removes only section-to-section jitter",
               choices=("none", "trend"), scopes=("stack",)),
        Option("drift_sigma", "number", None,
               "the width of the drift filter, in z units",
               low=0.0, low_open=True, automatic="five section spacings", scopes=("stack",)),
        Option("alignment", "choice", "auto",
               "where the alignment comes from: registered from the traces ('auto'), a series' "
               "stored one ('stored') or the stored one corrected ('refine')",
               choices=("auto", "stored", "refine"), scopes=("stack",)),
        Option("reference", "reference", "middle",
               "the section whose frame the stack is aligned to: 'middle' or a section index",
               scopes=("stack",)),
        Option("spacing", "number", None,
               "the sections' z-spacing: section k at z = k x spacing",
               low=0.0, low_open=True, automatic="z from the points", scopes=("stack",),
               layers=_FILTERS),
        Option("compression", "compression", None,
               "(factor, cutting direction in degrees): the measured microtome compression, "
               "undone in the aligned stack",
               automatic="none", scopes=("stack",)),
        Option("landmarks", "name", "LandmarkId",
               "the integer point array of hand landmark ids (-1: not a landmark)",
               layers=("python", "cli", "paraview"), absent=("pair/paraview",)),
    )
}

#: Old spellings, refused naming the new one: ``old -> (new, what the new one means)``.
RENAMED: dict[str, tuple[str, str]] = {
    "robust": (
        "drop_suspects",
        "drop the landmarks the leave-one-out energy test flags, and refit; 'robust' now means "
        "only the Tukey-biweight fit (rigid='robust', register_procrustes(robust=True))",
    ),
    "landmark_array": ("landmarks", "the point array of hand landmark ids"),
}


def check_option(name: str, value, spelled: str | None = None, **kwargs):
    """``OPTIONS[name].check(value, spelled)``: the one check of option ``name``.

    >>> check_option("drift", "trend")
    'trend'
    >>> check_option("drift", "smooth", "--drift")
    Traceback (most recent call last):
    ...
    ValueError: --drift must be one of 'none', 'trend', got 'smooth'
    """
    return OPTIONS[name].check(value, spelled, **kwargs)


def refuse_renamed(given, spell=None) -> None:
    """Raise for a name of :data:`RENAMED` among ``given`` (an old spelling), naming the new one.

    Parameters
    ----------
    given : iterable of str
        The keywords (core names) the caller was given.
    spell : callable, optional
        The caller's layer's spelling of a core name (:func:`vtk_name`,
        :func:`cli_flag`); default the core name.

    Raises
    ------
    ArgumentTypeError
        A ``TypeError`` (as Python's own for an unknown keyword) and a
        ``ValueError``.

    >>> refuse_renamed({"robust": True}, vtk_name)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    sectiontps.validation.ArgumentTypeError: Robust was renamed DropSuspects: drop the landmarks ...
    """
    spell = spell or (lambda name: name)
    for old in given:
        if old in RENAMED:
            new, meaning = RENAMED[old]
            msg = f"{spell(old)} was renamed {spell(new)}: {meaning}"
            raise ArgumentTypeError(msg)


def vtk_name(name: str) -> str:
    """The VTK / ParaView property of option ``name``: ``drift_sigma`` -> ``DriftSigma``."""
    return "".join(part.capitalize() for part in name.split("_"))


def cli_flag(name: str) -> str:
    """The command-line flag of option ``name``: ``drift_sigma`` -> ``--drift-sigma``."""
    return "--" + name.replace("_", "-")
