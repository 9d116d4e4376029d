"""Shared infrastructure of the sectiontps VTK algorithms.

:class:`SectionAlgorithm` is a ``VTKPythonAlgorithmBase`` that behaves like a
well-mannered C++ filter when something goes wrong:

* Any exception raised while the pipeline runs it (``RequestData`` and the
  other passes) becomes a VTK error event on the algorithm, formatted like
  ``vtkErrorMacro`` output and carrying the exception's message. Plain VTK
  would only report ``Failure when calling method: "ProcessRequest"`` and lose
  the message.
* On a failed ``RequestData`` every output is emptied (``Initialize()``), the
  pass returns 0 so ``Update()`` returns False, and the message is kept in
  :attr:`SectionAlgorithm.last_error` so Python helpers can raise it
  (:meth:`SectionAlgorithm.update_or_raise`).
* Ctrl-C while it runs (a ``KeyboardInterrupt`` in Python code it calls)
  empties the outputs like an abort and is raised again by
  :meth:`SectionAlgorithm.update_or_raise` once VTK has returned, instead of
  becoming a ``SystemError`` inside VTK and a generic failure.
* Ports are declared by name and type (:class:`InputPort`); a required port
  without a connection is reported by name inside ``RequestData`` (VTK's own
  check would not empty the outputs nor keep the message).

It also holds the one helper that reads the array chosen with
``SetInputArrayToProcess`` (:meth:`SectionAlgorithm.input_array`; VTK's
``GetInputArrayToProcess`` is not wrapped for Python), the setter pattern
(:meth:`SectionAlgorithm.set_property`: ``Modified()`` only on change) with
validators raising ``ValueError`` where the value enters, and progress
(:meth:`SectionAlgorithm.progress`: the core's ``progress(fraction)`` callback
driving ``UpdateProgress`` and honouring ``CheckAbort``).

Notes
-----
VTK does not re-execute a failed algorithm until it or one of its inputs is
modified; ``Update()`` then returns True with the (empty) outputs of the
failure. :meth:`SectionAlgorithm.update_or_raise` therefore raises whenever
:attr:`SectionAlgorithm.last_error` is set, not only when ``Update()`` fails.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonCore import (
    VTK_STRING,
    vtkCommand,
    vtkLogger,
    vtkObject,
    vtkOutputWindow,
    vtkStringOutputWindow,
)
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkDataSet
from vtkmodules.vtkCommonExecutionModel import vtkAlgorithm, vtkDemandDrivenPipeline

from sectiontps.options import OPTIONS, VTK_AUTOMATIC, VTK_MIDDLE, vtk_name

from .convert import array_to_numpy, format_ids

__all__ = [
    "FilterAborted",
    "FilterError",
    "InputPort",
    "SectionAlgorithm",
    "VtkMessages",
    "captured_vtk_messages",
    "check_bool",
    "check_choice",
    "check_number",
    "check_point",
    "format_ids",
    "set_options",
]

_ASSOCIATIONS = {
    vtkDataObject.FIELD_ASSOCIATION_POINTS: ("point", "GetPointData"),
    vtkDataObject.FIELD_ASSOCIATION_CELLS: ("cell", "GetCellData"),
    vtkDataObject.FIELD_ASSOCIATION_NONE: ("field", "GetFieldData"),
}


class FilterError(ValueError):
    """A sectiontps filter failed; the message is the filter's error message.

    Raise it (or any exception) inside ``RequestData`` to fail cleanly; the
    Python helpers raise it with :attr:`SectionAlgorithm.last_error`.
    """


class FilterAborted(FilterError):
    """The user aborted the execution (``SetAbortExecute`` / ``CheckAbort``)."""


@dataclass(frozen=True)
class InputPort:
    """Declaration of one input port.

    Parameters
    ----------
    name : str
        Human name used in messages ("fixed section").
    data_type : str, default: "vtkPolyData"
        ``INPUT_REQUIRED_DATA_TYPE`` of the port.
    optional : bool, default: False
        When False, ``RequestData`` fails with "input port 1 (moving section)
        is not connected" before the subclass runs.
    repeatable : bool, default: False
        Several connections on the port (``AddInputConnection``).
    """

    name: str
    data_type: str = "vtkPolyData"
    optional: bool = False
    repeatable: bool = False


class SectionAlgorithm(VTKPythonAlgorithmBase):
    """Base class of the sectiontps VTK algorithms.

    Subclasses call ``super().__init__(inputs=[...], outputs=[...])`` and
    implement ``RequestData(self, request, inInfo, outInfo)`` as usual. Inside
    it they raise (:class:`FilterError` for input problems) instead of
    returning 0, read inputs with :meth:`input_data` and the chosen array
    with :meth:`input_array`, and ``ShallowCopy`` results into
    :meth:`output_data`.

    Parameters
    ----------
    inputs : sequence of InputPort
        One entry per input port.
    outputs : sequence of str
        The VTK class name of each output port ("vtkPolyData", "vtkTable").

    Examples
    --------
    >>> from vtkmodules.vtkCommonDataModel import vtkPolyData
    >>> class CountPoints(SectionAlgorithm):
    ...     def __init__(self):
    ...         super().__init__(inputs=[InputPort("contour")], outputs=["vtkPolyData"])
    ...     def RequestData(self, request, inInfo, outInfo):
    ...         contour = self.input_data(inInfo, 0)
    ...         if contour.GetNumberOfPoints() == 0:
    ...             raise FilterError("the contour is empty")
    ...         self.output_data(outInfo, 0).ShallowCopy(contour)
    ...         return 1
    >>> counter = CountPoints()
    >>> counter.SetInputDataObject(0, vtkPolyData())
    >>> messages = []
    >>> observer = counter.AddObserver("ErrorEvent", lambda obj, event: messages.append(event))
    >>> counter.Update()
    False
    >>> counter.last_error
    'the contour is empty'
    """

    def __init__(self, *, inputs: Sequence[InputPort], outputs: Sequence[str]):
        super().__init__(
            nInputPorts=len(inputs),
            inputType=inputs[0].data_type if inputs else "vtkDataObject",
            nOutputPorts=len(outputs),
            outputType=outputs[0] if outputs else "vtkDataObject",
        )
        self._input_ports = tuple(inputs)
        self._output_types = tuple(outputs)
        self._last_error: str | None = None
        self._aborted = False
        self._interrupted = False

    # ---- ports ---------------------------------------------------------------

    def FillInputPortInformation(self, port, info):
        spec = self._input_ports[port]
        info.Set(vtkAlgorithm.INPUT_REQUIRED_DATA_TYPE(), spec.data_type)
        # Every port is optional for the executive: a missing required input
        # is reported by name from RequestData, with the outputs emptied.
        info.Set(vtkAlgorithm.INPUT_IS_OPTIONAL(), 1)
        if spec.repeatable:
            info.Set(vtkAlgorithm.INPUT_IS_REPEATABLE(), 1)
        return 1

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), self._output_types[port])
        return 1

    def input_data(self, inInfo, port: int, connection: int = 0):
        """Return the data object on `port` (`connection`), or None if absent."""
        if inInfo[port].GetNumberOfInformationObjects() <= connection:
            return None
        return inInfo[port].GetInformationObject(connection).Get(vtkDataObject.DATA_OBJECT())

    def input_data_list(self, inInfo, port: int) -> list:
        """Return the data objects of every connection of `port`, in order."""
        return [self.input_data(inInfo, port, i)
                for i in range(inInfo[port].GetNumberOfInformationObjects())]

    def output_data(self, outInfo, port: int):
        """Return the output data object of `port` (created by the executive)."""
        return outInfo.GetInformationObject(port).Get(vtkDataObject.DATA_OBJECT())

    # ---- errors --------------------------------------------------------------

    @property
    def last_error(self) -> str | None:
        """Message of the last failed execution, None after a successful one."""
        return self._last_error

    def ProcessRequest(self, request, inInfo, outInfo):
        is_data = request.Has(vtkDemandDrivenPipeline.REQUEST_DATA())
        if is_data:
            self._last_error = None
            self._aborted = self._interrupted = False
        try:
            if is_data:
                self._check_rejected()
                self._check_connections(inInfo)
            return super().ProcessRequest(request, inInfo, outInfo)
        except FilterAborted as exc:
            # The user asked for it: no error event, but no partial output.
            self._last_error = str(exc)
            self._aborted = True
            self._empty_outputs(outInfo)
            return 1
        except KeyboardInterrupt:
            # Ctrl-C: raised into VTK it would become a SystemError and a generic failure;
            # handled like an abort (empty outputs, no error event), and update_or_raise
            # raises it again once the pipeline has returned.
            self._last_error = f"{type(self).__name__} was interrupted (Ctrl-C)"
            self._interrupted = True
            self._empty_outputs(outInfo)
            return 1
        except Exception as exc:
            self._last_error = self._describe(exc)
            if is_data:
                self._empty_outputs(outInfo)
            self.error(self._last_error, exc)
            return 0

    def _check_rejected(self):
        """A property refused by :meth:`set_option` fails the run with the refusal, until it is set right."""
        rejected = getattr(self, "_rejected", None)
        if rejected:
            raise FilterError("; ".join(rejected.values()))

    def _check_connections(self, inInfo):
        for port, spec in enumerate(self._input_ports):
            if not spec.optional and inInfo[port].GetNumberOfInformationObjects() == 0:
                msg = f"input port {port} ({spec.name}) is not connected"
                raise FilterError(msg)

    def _empty_outputs(self, outInfo):
        for port in range(outInfo.GetNumberOfInformationObjects()):
            data = self.output_data(outInfo, port)
            if data is not None:
                data.Initialize()

    @staticmethod
    def _describe(exc: BaseException) -> str:
        # Messages of input errors stand alone; anything else is a bug whose
        # type and traceback the user needs in the report.
        if isinstance(exc, ValueError | TypeError):
            return str(exc)
        trace = "".join(traceback.format_exception(exc)).rstrip()
        return f"internal error {type(exc).__name__}: {exc}\n{trace}"

    def error(self, message: str, exc: BaseException | None = None) -> None:
        """Emit `message` as a VTK error, like ``vtkErrorMacro`` would.

        Observers of ``ErrorEvent`` on this algorithm receive it; without
        observers it goes to ``vtkOutputWindow`` (ParaView's Output Messages,
        stderr in a script) unless global warning display is off.
        """
        self._emit(vtkCommand.ErrorEvent, "ERROR", message, exc)

    def warning(self, message: str) -> None:
        """Emit `message` as a VTK warning, like ``vtkWarningMacro`` would."""
        self._emit(vtkCommand.WarningEvent, "Warning", message, None)

    def _emit(self, event, label, message, exc):
        where = traceback.extract_tb(exc.__traceback__)[-1] if exc is not None else None
        if where is None:
            where = traceback.extract_stack(limit=3)[0]
        address = self.GetAddressAsString("vtkObject").removeprefix("Addr=")
        text = (f"{label}: In {Path(where.filename).name}, line {where.lineno}\n"
                f"{type(self).__name__} ({address}): {message}\n\n")
        if self.HasObserver(event):
            self.InvokeEvent(event, text)
        elif vtkObject.GetGlobalWarningDisplay():
            window = vtkOutputWindow.GetInstance()
            if event == vtkCommand.ErrorEvent:
                window.DisplayErrorText(text)
            else:
                window.DisplayWarningText(text)

    def update_or_raise(self, port: int | None = None) -> None:
        """``Update()`` and raise :class:`FilterError` if the execution failed.

        Raises
        ------
        FilterError
            With :attr:`last_error` as message (also when VTK did not re-run
            a filter that failed before and was not modified since).
        KeyboardInterrupt
            Ctrl-C while the pipeline ran (its outputs are empty).
        """
        ok = self.Update() if port is None else self.Update(port)
        if ok is None:  # VTK < 9.3 (ParaView 5.11): Update() returns nothing
            ok = self._last_error is None
        if self._interrupted:
            raise KeyboardInterrupt
        if self._last_error is not None:
            cls = FilterAborted if self._aborted else FilterError
            raise cls(self._last_error)
        if not ok:
            msg = f"{type(self).__name__} failed; see the VTK error output"
            raise FilterError(msg)

    def run_for_python(self, *, progress_bar: str | None = None) -> list[str]:
        """Update for the pyvista-level helpers: raise the error, return the warnings.

        VTK's own copies of the messages (and the executive's generic
        "returned failure") are kept off the output window, since the error
        is raised as :class:`FilterError`; `progress_bar` labels a tqdm bar
        driven by ``ProgressEvent``.
        """
        caught = _Messages()
        self.AddObserver("WarningEvent", caught)
        self.AddObserver("ErrorEvent", caught)
        self.GetExecutive().AddObserver("ErrorEvent", caught)
        bar = _progress_bar(self, progress_bar) if progress_bar else None
        try:
            self.update_or_raise()
        finally:
            if bar is not None:
                bar.close()
        return caught.warnings

    # ---- the chosen input array ------------------------------------------------

    def input_array(self, idx: int, dataset: vtkDataSet, *, required: bool = True,
                    integer: bool = False) -> tuple[str, np.ndarray | None]:
        """Read the array chosen with ``SetInputArrayToProcess(idx, ...)``.

        This is the only place the selection is read: through
        ``GetInputArrayInformation(idx)`` (field association, and the array
        name or attribute type), looked up on `dataset` (the data object of
        the selected input port).

        Parameters
        ----------
        idx : int
            Index given to ``SetInputArrayToProcess``.
        dataset : vtkDataSet
            The input the array belongs to.
        required : bool, default: True
            Raise when the array is absent; otherwise return ``(name, None)``.
        integer : bool, default: False
            Require an integer array with one component (landmark ids).

        Returns
        -------
        name : str
            The array name (``""`` if selected by attribute type and unnamed).
        values : ndarray or None
            A numpy copy, ``(m,)`` or ``(m, k)``; a ``vtkStringArray`` (allowed
            unless `integer`) gives an ``(m,)`` array of ``str``.

        Raises
        ------
        FilterError
            Absent array (naming the array, the input port and the arrays that
            are present); non-integer (floating-point or string) or
            multi-component when `integer`.
        """
        info = self.GetInputArrayInformation(idx)
        port = info.Get(vtkAlgorithm.INPUT_PORT()) if info.Has(vtkAlgorithm.INPUT_PORT()) else idx
        where = self._input_ports[port].name if port < len(self._input_ports) else f"port {port}"
        association = (info.Get(vtkDataObject.FIELD_ASSOCIATION())
                       if info.Has(vtkDataObject.FIELD_ASSOCIATION())
                       else vtkDataObject.FIELD_ASSOCIATION_POINTS)
        if association not in _ASSOCIATIONS:
            msg = (f"array {idx} for the {where}: field association {association} is not "
                   "supported (use points, cells or field data)")
            raise FilterError(msg)
        kind, getter = _ASSOCIATIONS[association]
        fields = getattr(dataset, getter)()
        array, name = None, ""
        if info.Has(vtkDataObject.FIELD_NAME()):
            name = info.Get(vtkDataObject.FIELD_NAME())
            array = fields.GetAbstractArray(name)
        elif info.Has(vtkDataObject.FIELD_ATTRIBUTE_TYPE()) and kind != "field":
            array = fields.GetAbstractAttribute(info.Get(vtkDataObject.FIELD_ATTRIBUTE_TYPE()))
            name = (array.GetName() or "") if array is not None else ""
        if array is None:
            if not required:
                return name, None
            present = [fields.GetArrayName(i) or "(unnamed)"
                       for i in range(fields.GetNumberOfArrays())]
            listed = ", ".join(repr(p) for p in present) if present else "none"
            msg = (f"the {where} (input port {port}) has no {kind} array {name!r} "
                   f"(its {kind} arrays: {listed}); choose one with SetInputArrayToProcess({idx}, "
                   f"{port}, 0, FIELD_ASSOCIATION_{kind.upper()}S, name)")
            raise FilterError(msg)
        if not array.IsA("vtkDataArray"):
            if integer:
                msg = (f"the {where}'s {kind} array {name!r} is a {array.GetClassName()}; "
                       "landmark ids must be an integer array (vtkIntArray or similar)")
                raise FilterError(msg)
            # String (or variant) arrays, e.g. structure names: numpy str values.
            values = [array.GetVariantValue(i).ToString() for i in range(array.GetNumberOfValues())]
            return name, np.array(values, dtype=str)
        if integer:
            if array.GetDataTypeAsString() in ("float", "double"):
                msg = (f"the {where}'s {kind} array {name!r} holds {array.GetDataTypeAsString()} "
                       "values; landmark ids must be an integer array (vtkIntArray or similar)")
                raise FilterError(msg)
            if array.GetNumberOfComponents() != 1:
                msg = (f"the {where}'s {kind} array {name!r} has "
                       f"{array.GetNumberOfComponents()} components; landmark ids need 1")
                raise FilterError(msg)
        return name, array_to_numpy(array)

    # ---- properties ------------------------------------------------------------

    def set_property(self, attribute: str, value) -> bool:
        """Store `value` in ``self.<attribute>``; ``Modified()`` only on change.

        Call it from a ``SetX`` method after validating the value (the
        ``check_*`` functions of this module). Returns True if it changed.
        """
        old = getattr(self, attribute, _MISSING)
        if old is not _MISSING and _same(old, value):
            return False
        setattr(self, attribute, value)
        self.Modified()
        return True

    def set_option(self, name: str, value, *, choices: Sequence[str] | None = None,
                   attribute: str | None = None) -> bool:
        """Set the property of user option ``name`` (:data:`sectiontps.options.OPTIONS`), checked there.

        The property is ``vtk_name(name)`` (``drift_sigma`` -> ``DriftSigma``),
        stored in ``self._<name>`` (or ``attribute``). VTK's spellings are
        taken first: None or "" for an option the method presets (or that has
        no other automatic value), :data:`~sectiontps.options.VTK_AUTOMATIC`
        (0) for a number's "automatic", 0 / 1 for a flag, any case for a
        choice. A value the model refuses raises its ``ValueError`` (the same
        text as in every layer) *and* is kept as refused: the next execution
        fails with it (VTK error, empty outputs), as a C++ filter would, until
        the property gets a valid value (ParaView pushes properties without
        looking at what a setter raises).
        """
        prop = vtk_name(name)
        try:
            checked = vtk_option(name, value, choices)
        except (TypeError, ValueError) as exc:
            self.__dict__.setdefault("_rejected", {})[prop] = str(exc)
            self.Modified()
            raise
        if self.__dict__.get("_rejected", {}).pop(prop, None) is not None:
            self.Modified()
        return self.set_property(attribute or f"_{name}", checked)

    # ---- progress ---------------------------------------------------------------

    def progress(self, start: float = 0.0, stop: float = 1.0,
                 text: str | None = None) -> Callable[[float], None]:
        """Return the ``progress(fraction)`` callback to hand to the core.

        The callback maps ``fraction`` in [0, 1] to ``[start, stop]`` of this
        algorithm's progress (``UpdateProgress``, which fires ``ProgressEvent``)
        and raises :class:`FilterAborted` when the user has asked to abort
        (``CheckAbort``), which stops the core's loop.
        """
        if text is not None:
            self.SetProgressText(text)

        def report(fraction: float) -> None:
            fraction = min(max(float(fraction), 0.0), 1.0)
            self.UpdateProgress(start + fraction * (stop - start))
            # CheckAbort (VTK >= 9.3) also sees an abort requested upstream;
            # ParaView 5.11's VTK 9.2 only has the flag.
            aborted = self.CheckAbort() if hasattr(self, "CheckAbort") else False
            if aborted or self.GetAbortExecute():
                msg = f"{type(self).__name__} was aborted by the user"
                raise FilterAborted(msg)

        return report


_MISSING = object()


def _same(old, new) -> bool:
    if isinstance(old, np.ndarray) or isinstance(new, np.ndarray):
        try:
            return bool(np.array_equal(np.asarray(old), np.asarray(new)))
        except (TypeError, ValueError):
            return False
    return type(old) is type(new) and old == new


# ---- validators for setters (raise ValueError where the value enters) -------------


def vtk_option(name: str, value, choices: Sequence[str] | None = None):
    """A VTK property's value of user option ``name``, checked by the options model.

    VTK spellings first (see :meth:`SectionAlgorithm.set_option`); then
    :meth:`sectiontps.options.Option.check` with the property's name, so the
    refusal reads as in every other layer. Returns the value the property
    stores: None (from the method), :data:`~sectiontps.options.VTK_AUTOMATIC`
    for an automatic number, else the checked value.

    Examples
    --------
    >>> vtk_option("smoothing", "AUTO"), vtk_option("max_rotation", 0), vtk_option("drop_suspects", 1)
    ('auto', 0.0, True)
    >>> vtk_option("max_rotation", 200)
    Traceback (most recent call last):
    ...
    ValueError: MaxRotation must be a number of degrees in (0, 180], got 200
    """
    option = OPTIONS[name]
    if option.default is None and (value is None or (isinstance(value, str) and value == "")):
        return None
    if isinstance(value, str) and (option.kind in ("choice", "number_or_auto") or value.lower() == "middle"):
        value = value.lower()
    if option.kind == "flag" and isinstance(value, int | np.integer) and value in (0, 1):
        value = bool(value)
    if option.kind == "number" and option.default is None and _real(value) and value == VTK_AUTOMATIC:
        return float(VTK_AUTOMATIC)
    if option.kind == "reference" and _real(value) and value == VTK_MIDDLE:
        return VTK_MIDDLE
    checked = option.check(value, vtk_name(name), choices=tuple(choices) if choices else None)
    return VTK_MIDDLE if option.kind == "reference" and checked == "middle" else checked


def keyword_option(name: str, value):
    """A pyvista keyword's automatic number for its VTK property: None -> 0, else checked as the keyword.

    The keywords' "automatic" is None, the properties' 0
    (:data:`~sectiontps.options.VTK_AUTOMATIC`); a 0 given to the keyword is
    refused as the core refuses it, naming the keyword.

    >>> keyword_option("max_rotation", None), keyword_option("max_rotation", 45)
    (0, 45.0)
    """
    if value is None:
        return VTK_AUTOMATIC
    try:
        return OPTIONS[name].check(value)
    except (TypeError, ValueError) as exc:
        msg = f"{name}={value!r}: {exc}"
        raise FilterError(msg) from None


def _real(value) -> bool:
    """A real number, not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def check_choice(name: str, value, choices: Sequence[str]) -> str:
    """Return `value` lower-cased if it is one of `choices`, else raise ValueError.

    Examples
    --------
    >>> check_choice("GlyphSampling", "Grid", ("landmarks", "contour", "grid"))
    'grid'
    """
    if isinstance(value, str) and value.lower() in choices:
        return value.lower()
    msg = f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}"
    raise ValueError(msg)


def check_number(name: str, value, *, minimum: float | None = None,
                 strict: bool = False, integer: bool = False) -> float | int:
    """Return `value` as a finite float (or int), checking a lower bound.

    Examples
    --------
    >>> check_number("ScaleFactor", 2, minimum=0, strict=True)
    2.0
    >>> check_number("GridSpacing", -1.0, minimum=0, strict=True)
    Traceback (most recent call last):
    ...
    ValueError: GridSpacing must be > 0, got -1.0
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        msg = f"{name} must be a number, got {value!r}"
        raise ValueError(msg)
    if integer and float(value) != int(value):
        msg = f"{name} must be an integer, got {value!r}"
        raise ValueError(msg)
    value = int(value) if integer else float(value)
    if not math.isfinite(value):
        msg = f"{name} must be finite, got {value!r}"
        raise ValueError(msg)
    if minimum is not None and (value <= minimum if strict else value < minimum):
        msg = f"{name} must be {'>' if strict else '>='} {minimum:g}, got {value!r}"
        raise ValueError(msg)
    return value


def check_turn_limit(name: str, value) -> float:
    """A turn limit property in degrees, [0, 180], 0 meaning any turn (``ValueError`` naming it).

    Examples
    --------
    >>> check_turn_limit("MaxRotation", 30)
    30.0
    """
    value = float(check_number(name, value, minimum=0))
    if value > 180:
        msg = f"{name} must be in [0, 180] degrees (0: any turn), got {value!r}"
        raise ValueError(msg)
    return value


def check_bool(name: str, value) -> bool:
    """Return `value` as bool; accepts bool and the ints 0 / 1 (VTK's on/off).

    Examples
    --------
    >>> check_bool("Robust", 1)
    True
    """
    if isinstance(value, bool | np.bool_) or (
            isinstance(value, int | np.integer) and value in (0, 1)):
        return bool(value)
    msg = f"{name} must be True/False (or 1/0), got {value!r}"
    raise ValueError(msg)


def check_point(name: str, value, size: int = 2) -> tuple[float, ...]:
    """Return `value` as a tuple of `size` finite floats.

    A 3-component point is accepted for a 2D point (z dropped), because
    VTK/ParaView widgets and ``GetPoint`` hand out 3 components.

    Examples
    --------
    >>> check_point("Center", (1, 2, 0))
    (1.0, 2.0)
    """
    values = np.asarray(value, dtype=object).ravel()
    if values.size == size + 1 and size == 2:
        values = values[:2]
    if values.size != size:
        msg = f"{name} must have {size} coordinates, got {value!r}"
        raise ValueError(msg)
    return tuple(check_number(f"{name}[{i}]", v) for i, v in enumerate(values))


def set_options(algorithm, options: Sequence[tuple[str, str, object]]) -> None:
    """Set the properties behind a Python helper's keyword options; a bad value is a :class:`FilterError`.

    ``options``: ``(option, property, value)`` triples, e.g.
    ``("grid_spacing", "GridSpacing", 0.5)`` calls ``SetGridSpacing(0.5)``.
    The setters' validators raise ``ValueError`` (or ``TypeError``) naming
    the property; here the message also names the helper's keyword and the
    value given (for an option of :data:`sectiontps.options.OPTIONS`, the
    keyword replaces the property's name: the text every layer gives), so
    that every bad option of a helper is a ``FilterError`` naming what the
    caller wrote.

    Examples
    --------
    >>> from sectiontps.filters.registration import SectionRegistration
    >>> try:
    ...     set_options(SectionRegistration(), [("grid_spacing", "GridSpacing", float("nan"))])
    ... except FilterError as exc:
    ...     print(exc)
    grid_spacing=nan: GridSpacing must be finite, got nan
    """
    for option, prop, value in options:
        try:
            getattr(algorithm, f"Set{prop}")(value)
        except (TypeError, ValueError) as exc:
            text = str(exc)
            if option in OPTIONS and text.startswith(f"{prop} "):  # the keyword, where the model words it
                text = option + text[len(prop):]
            msg = f"{option}={value!r}: {text}"
            raise FilterError(msg) from None



class _Messages:
    """Observer keeping a filter's VTK messages, and the text of its warnings."""

    CallDataType = VTK_STRING

    def __init__(self):
        self.warnings: list[str] = []

    def __call__(self, obj, event, text=None):
        if event == "WarningEvent" and text:
            # the message is the second line of vtkWarningMacro's format
            lines = [line for line in str(text).splitlines() if line.strip()]
            message = lines[1] if len(lines) > 1 else lines[0]
            self.warnings.append(message.split("): ", 1)[-1])


@dataclass
class VtkMessages:
    """VTK's errors and warnings caught by :func:`captured_vtk_messages`: the message lines."""

    errors: list[str]
    warnings: list[str]


@contextlib.contextmanager
def captured_vtk_messages() -> Iterator[VtkMessages]:
    """Catch what VTK would print (``vtkOutputWindow`` and its logger) while the block runs.

    Readers fail by printing, not raising: this keeps their output off the
    terminal so the caller can raise one message that names the file. The
    previous output window and logger verbosity come back afterwards.

    Examples
    --------
    >>> from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    >>> reader = vtkXMLPolyDataReader()
    >>> reader.SetFileName("no/such/file.vtp")
    >>> with captured_vtk_messages() as caught:
    ...     reader.Update()
    False
    >>> caught.errors[0]
    'Error opening file no/such/file.vtp'
    """
    caught = VtkMessages([], [])

    def keep(window, event, text):
        # vtkErrorMacro's text: "ERROR: In file, line n\nClass (address): message\n\n"
        lines = [line for line in str(text).splitlines() if line.strip()]
        message = (lines[1] if len(lines) > 1 else lines[0]).split("): ", 1)[-1] if lines else ""
        (caught.errors if event == "ErrorEvent" else caught.warnings).append(message.strip())

    keep.CallDataType = VTK_STRING
    window = vtkStringOutputWindow()
    window.AddObserver(vtkCommand.ErrorEvent, keep)
    window.AddObserver(vtkCommand.WarningEvent, keep)
    previous = vtkOutputWindow.GetInstance()
    previous.Register(None)  # keep it alive while it is not the instance
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkOutputWindow.SetInstance(window)
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        yield caught
    finally:
        vtkOutputWindow.SetInstance(previous)
        previous.UnRegister(None)
        vtkLogger.SetStderrVerbosity(vtkLogger.ConvertToVerbosity(verbosity))


def _progress_bar(algorithm, label: str):
    from tqdm.auto import tqdm

    bar = tqdm(total=100, desc=label, unit="%", leave=False)

    def update(obj, event):
        # Nested work (two registration passes, the loft's sub-filters) reports
        # fractions of its own; the bar only moves forward.
        bar.n = max(bar.n, round(100 * obj.GetProgress()))
        bar.refresh()

    algorithm.AddObserver("ProgressEvent", update)
    return bar


def plane_z(points: np.ndarray, what: str, alternative: str) -> float:
    """The z of a section's plane; ``FilterError`` naming `what` when it is not planar.

    `alternative` says which property places sections without their z.
    """
    z = points[:, 2]
    if np.ptp(z) > 1e-6 * max(1.0, float(np.abs(z).max())):
        msg = (
            f"{what} is not planar: z ranges from {z.min():g} to {z.max():g}; a section must "
            f"lie in a plane z = const (or set {alternative} to place sections by their order)"
        )
        raise FilterError(msg)
    return float(z.mean())
