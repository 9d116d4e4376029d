"""sectiontps filters for ParaView: Tools > Manage Plugins > Load New, pick this file.

The plugin exposes the VTK algorithms of :mod:`sectiontps.filters` as
ParaView filters in the "Sections" category, with the decorators of
``paraview.util.vtkAlgorithm``. Every class here is a thin subclass of the
library's algorithm: the decorators describe ports and properties to
ParaView, and the property setters translate ParaView's values (an
enumeration index, a mode plus a value) to the library's setters. There is
no mathematics in this file.

ParaView 5.11 with Python >= 3.11 (Debian 12's ``paraview`` package)
-------------------------------------------------------------------
Its ``paraview/detail/pythonalgorithm.py`` does ``from inspect import
getargspec``, which Python 3.11 removed (fixed in ParaView 5.12). This file
adds ``inspect.getargspec`` (only where it is missing) before it imports the
decorators, which is enough when the plugin is imported from a script. But
ParaView's plugin loader imports ``pythonalgorithm`` *before* it runs this
file, so for ``LoadPlugin`` and the GUI the shim must be in place when
ParaView's Python starts::

    pvpython sectiontps_plugin.py --install-shim      # once per user

writes ``sectiontps_getargspec.py`` and a ``.pth`` file that imports it into
the user site-packages of ParaView's Python (``--target DIR`` for another
site directory, ``--uninstall-shim`` to remove them). On ParaView >= 5.12,
or Python < 3.11, nothing needs installing and the command says so.

Finding sectiontps
------------------
``import sectiontps.filters`` is tried first (sectiontps pip-installed into
ParaView's Python -- Debian's ParaView uses ``/usr/bin/python3``, so
``python3 -m pip install --user --no-deps /path/to/sectiontps`` -- never with
the ``vtk`` extra, which would shadow ParaView's own VTK). Failing that, the
checkout this file sits in (``plugin/paraview/../../``) is used.
"""

from __future__ import annotations

import collections
import importlib.util
import inspect
import sys
from pathlib import Path

paraview_plugin_name = "SectionTPS"
paraview_plugin_version = "0.1.0"

#: Menu category of every filter of this plugin.
CATEGORY = "Sections"
SHIM_MODULE = "sectiontps_getargspec"
#: True once this module has added inspect.getargspec itself.
_SHIM_ADDED = False


def _install_getargspec():
    """Give Python >= 3.11 back ``inspect.getargspec`` for ParaView 5.11.

    ParaView 5.11's decorators only read ``getargspec(func).args``; the
    replacement returns the four fields of the old ``ArgSpec`` built from
    ``inspect.getfullargspec``. An existing ``getargspec`` is left alone.
    Returns True if it was added.
    """
    if hasattr(inspect, "getargspec"):
        return False
    arg_spec = collections.namedtuple("ArgSpec", "args varargs keywords defaults")

    def getargspec(func):
        spec = inspect.getfullargspec(func)
        return arg_spec(spec.args, spec.varargs, spec.varkw, spec.defaults)

    inspect.getargspec = getargspec
    return True


def _shim_files(target: Path) -> tuple[Path, Path]:
    return target / f"{SHIM_MODULE}.py", target / f"{SHIM_MODULE}.pth"


def install_shim(target=None) -> str:
    """Write the getargspec shim as a module plus a ``.pth`` file importing it.

    Parameters
    ----------
    target : path-like, optional
        A site directory of ParaView's Python (one whose ``.pth`` files are
        read at start-up). Default: the user site-packages.

    Returns
    -------
    str
        What was done, for the command line.
    """
    import site

    if hasattr(inspect, "getargspec") and not _SHIM_ADDED:
        return (f"Python {sys.version.split()[0]} still has inspect.getargspec: "
                "no shim needed, nothing written")
    target = Path(target) if target is not None else Path(site.getusersitepackages())
    target.mkdir(parents=True, exist_ok=True)
    module, pth = _shim_files(target)
    source = inspect.getsource(_install_getargspec)
    module.write_text(
        '"""Written by sectiontps_plugin.py --install-shim: inspect.getargspec for '
        'ParaView 5.11 on Python >= 3.11."""\n\nimport collections\nimport inspect\n\n\n'
        f"{source}\n\n_install_getargspec()\n", encoding="utf-8")
    pth.write_text(f"import {SHIM_MODULE}\n", encoding="utf-8")
    return f"wrote {module} and {pth}"


def uninstall_shim(target=None) -> str:
    """Remove the files written by :func:`install_shim`."""
    import site

    target = Path(target) if target is not None else Path(site.getusersitepackages())
    removed = [str(path) for path in _shim_files(target) if path.exists()]
    for path in _shim_files(target):
        path.unlink(missing_ok=True)
    return "removed " + ", ".join(removed) if removed else f"no shim in {target}"


def _main(argv) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="pvpython sectiontps_plugin.py",
        description="Set up ParaView's Python for the sectiontps plugin (ParaView 5.11 on "
                    "Python >= 3.11 needs inspect.getargspec back before the plugin loads).")
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--install-shim", action="store_true",
                        help="write the getargspec shim into a site directory")
    action.add_argument("--uninstall-shim", action="store_true", help="remove it")
    parser.add_argument("--target", help="site directory (default: the user site-packages)")
    args = parser.parse_args(argv)
    print(install_shim(args.target) if args.install_shim else uninstall_shim(args.target))
    return 0


if __name__ == "__main__":
    # The set-up command must work where the decorators cannot be imported yet.
    sys.exit(_main(sys.argv[1:]))

_SHIM_ADDED = _install_getargspec()

from paraview.util.vtkAlgorithm import smdomain, smhint, smproperty, smproxy  # noqa: E402


def _import_filters():
    """Return :mod:`sectiontps.filters`, pip-installed or from this checkout.

    The distribution maps ``sectiontps.filters`` to ``filters/`` and
    ``sectiontps.data`` to ``data/`` (setup.py ``package_dir``); in a bare
    checkout those two packages are registered from their folders.
    """
    root = Path(__file__).resolve().parents[2]
    if importlib.util.find_spec("sectiontps") is None:
        if not (root / "sectiontps" / "__init__.py").is_file():
            msg = (f"sectiontps is not installed in ParaView's Python ({sys.executable}) and "
                   f"{root} is not a sectiontps checkout; install it with the pip of "
                   "ParaView's Python: pip install --no-deps /path/to/sectiontps")
            raise ImportError(msg)
        sys.path.insert(0, str(root))
    import sectiontps

    for name, folder in (("filters", "filters"), ("data", "data")):
        qualified = f"sectiontps.{name}"
        if qualified in sys.modules or importlib.util.find_spec(qualified) is not None:
            continue
        init = root / folder / "__init__.py"
        if not init.is_file():
            msg = f"{qualified} not found: neither installed nor at {init}"
            raise ImportError(msg)
        spec = importlib.util.spec_from_file_location(
            qualified, init, submodule_search_locations=[str(init.parent)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[qualified] = module
        spec.loader.exec_module(module)
        setattr(sectiontps, name, module)
    import sectiontps.filters

    return sectiontps.filters


_filters = _import_filters()

from vtkmodules.vtkCommonCore import (  # noqa: E402
    VTK_CHAR,
    VTK_ID_TYPE,
    VTK_INT,
    VTK_LONG,
    VTK_LONG_LONG,
    VTK_SHORT,
    VTK_SIGNED_CHAR,
    VTK_STRING,
    VTK_UNSIGNED_CHAR,
    VTK_UNSIGNED_INT,
    VTK_UNSIGNED_LONG,
    VTK_UNSIGNED_LONG_LONG,
    VTK_UNSIGNED_SHORT,
)
from vtkmodules.vtkCommonDataModel import vtkDataObject  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkAlgorithm  # noqa: E402

from sectiontps.filters import loft as _loft  # noqa: E402
from sectiontps.filters import registration as _registration  # noqa: E402
from sectiontps.filters import resample as _resample  # noqa: E402
from sectiontps.filters import stack as _stack  # noqa: E402
from sectiontps.filters.base import FilterError  # noqa: E402

try:
    from paraview.modules.vtkPVVTKExtensionsCore import vtkPVPostFilterExecutive
except ImportError:  # a ParaView without post-filters has nothing to work around
    _POST_ARRAYS = None
else:
    _POST_ARRAYS = vtkPVPostFilterExecutive.POST_ARRAYS_TO_PROCESS()


# ---- XML pieces ------------------------------------------------------------------------


def _text(text: str) -> str:
    """`text` on one line, escaped for an XML element or attribute."""
    text = " ".join(text.split())
    return (text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


def _doc(text: str):
    """Nest ``<Documentation>`` in the property (ParaView 5.11 ignores docstrings)."""
    return smdomain.xml(f"<Documentation>{_text(text)}</Documentation>")


def _visible_when(prop: str, value: int):
    """Show a property in the panel only while enumeration `prop` has `value`."""
    return smhint.xml(f'<PropertyWidgetDecorator type="GenericDecorator" mode="visibility" '
                      f'property="{prop}" value="{value}"/>')


def _enum(name: str, choices, default, text: str, *, command=None):
    """An enumeration property: ParaView passes the index of the chosen entry."""
    entries = "".join(f'<Entry value="{i}" text="{_text(label)}"/>'
                      for i, label in enumerate(choices))
    return smproperty.xml(
        f'<IntVectorProperty name="{name}" command="{command or "Set" + name}" '
        f'number_of_elements="1" default_values="{choices.index(default)}">'
        f'<EnumerationDomain name="enum">{entries}</EnumerationDomain>'
        f"<Documentation>{_text(text)}</Documentation></IntVectorProperty>")


def _array_choice(name: str, idx: int, port: int, input_name: str, association: int,
                  default: str, domain: str, types, text: str) -> str:
    """XML of a ``SetInputArrayToProcess`` property (idx, port, connection, association, name).

    Only arrays of the VTK data `types` are listed, after the entry
    :data:`NO_ARRAY`, which ParaView picks when `default` is not listed;
    without it, ParaView would silently pick another array or, with none to
    list, put the index digit in place of the name.
    """
    return f"""
        <StringVectorProperty name="{name}" command="SetInputArrayToProcess"
            number_of_elements="5" element_types="0 0 0 0 2"
            default_values="{idx};{port};0;{association};{default}"
            default_values_delimiter=";" animateable="0">
          <ArrayListDomain name="array_list" input_domain_name="{domain}"
              data_type="{' '.join(str(t) for t in types)}" none_string="{NO_ARRAY}">
            <RequiredProperties>
              <Property name="{input_name}" function="Input"/>
            </RequiredProperties>
          </ArrayListDomain>
          <Documentation>{_text(text)}</Documentation>
        </StringVectorProperty>"""


def _input_domain(name: str, association: str):
    """Optional array domain of an input: the arrays listed, and no array is no obstacle."""
    return smdomain.xml(f'<InputArrayDomain name="{name}" attribute_type="{association}" '
                        'number_of_components="1" optional="1"/>')


def _output_ports(*ports):
    """Name the output ports (``<OutputPort>`` elements of the proxy)."""
    return smproperty.xml("".join(
        f'<OutputPort name="{name}" index="{i}"><Documentation>{_text(text)}</Documentation>'
        "</OutputPort>" for i, (name, text) in enumerate(ports)))


def _proxy_doc(short: str, long: str):
    return smproperty.xml(f'<Documentation short_help="{_text(short)}" '
                          f'long_help="{_text(short)}">{_text(long)}</Documentation>')


#: First entry of the array lists. ParaView selects it when the default array is
#: not listed (absent, or the input has not run yet); the filter then looks for
#: its default name, and reports it missing by that name.
NO_ARRAY = "(none)"
_POINTS = vtkDataObject.FIELD_ASSOCIATION_POINTS
_CELLS = vtkDataObject.FIELD_ASSOCIATION_CELLS
# VTK type codes, as numbers: ParaView 5.11 reads unknown type names (e.g.
# VTK_UNSIGNED_LONG) with atoi, i.e. as VTK_VOID, which admits every array.
_INTEGER_TYPES = (VTK_CHAR, VTK_SIGNED_CHAR, VTK_UNSIGNED_CHAR, VTK_SHORT, VTK_UNSIGNED_SHORT,
                  VTK_INT, VTK_UNSIGNED_INT, VTK_LONG, VTK_UNSIGNED_LONG, VTK_LONG_LONG,
                  VTK_UNSIGNED_LONG_LONG, VTK_ID_TYPE)

# ---- what every filter needs inside ParaView ---------------------------------------------


def _drop_unnamed_post_arrays(algorithm):
    """Work around a ParaView pipeline bug with arrays chosen on two inputs.

    ``vtkPVCompositeDataPipeline::CopyDefaultInformation`` hands each named
    input array to the post-filter of the input it comes from, numbering the
    entries across all inputs: the post-filter of the second input gets its
    array as entry 1 and an empty entry 0, and ``vtkPVPostFilter`` then builds
    a ``std::string`` from that entry's null name and aborts ParaView
    (verified with 5.11; the numbering is unchanged in ParaView's current
    source). Run from ``RequestUpdateExtent``, after the executive has filled
    the entries and before the inputs execute, this removes the post-array
    requests of any input whose list has an unnamed entry. They only ask for
    component extraction or cell-to-point conversion, which the sectiontps
    filters never need: they read the arrays as they are.
    """
    if _POST_ARRAYS is None:
        return
    for port in range(algorithm.GetNumberOfInputPorts()):
        for connection in range(algorithm.GetNumberOfInputConnections(port)):
            info = algorithm.GetInputAlgorithm(port, connection).GetInformation()
            if not info.Has(_POST_ARRAYS):
                continue
            entries = info.Get(_POST_ARRAYS)
            if any(not entries.GetInformationObject(i).Has(vtkDataObject.FIELD_NAME())
                   for i in range(entries.GetNumberOfInformationObjects())):
                info.Remove(_POST_ARRAYS)


def _default_arrays(algorithm) -> dict:
    """Array name chosen for each ``SetInputArrayToProcess`` index of `algorithm`."""
    chosen = algorithm.GetInformation().Get(vtkAlgorithm.INPUT_ARRAYS_TO_PROCESS())
    count = chosen.GetNumberOfInformationObjects() if chosen is not None else 0
    names = {}
    for idx in range(count):
        info = algorithm.GetInputArrayInformation(idx)
        if info.Has(vtkDataObject.FIELD_NAME()):
            names[idx] = info.Get(vtkDataObject.FIELD_NAME())
    return names


def _pick(choices, value, *, none_first: bool = True):
    """ParaView's enumeration index -> the library's value (a str passes as it is).

    With `none_first`, entry 0 ("from method") means None: take the method's preset.
    """
    if isinstance(value, str):
        return value
    index = int(value)
    if not 0 <= index < len(choices):
        msg = f"enumeration index {index} out of range 0..{len(choices) - 1} ({', '.join(choices)})"
        raise ValueError(msg)
    return None if none_first and index == 0 else choices[index]


class _InParaView:
    """Mixin of the ParaView classes: rejected values, the post-filter workaround.

    A library setter refuses a bad value with ``ValueError``; called from
    ParaView's property push, that would only print a traceback and leave the
    filter running with the previous value. :meth:`_delegate` keeps the
    message instead, and the next execution fails with it (error message,
    empty outputs) until the property gets a valid value.

    The :data:`NO_ARRAY` entry of an array list stands for the array name the
    library's constructor chose for that ``SetInputArrayToProcess`` index.
    """

    def __init__(self):
        super().__init__()
        self._pv_rejected = {}
        self._pv_default_arrays = _default_arrays(self)

    def _smoothing_state(self) -> list:
        """``[SmoothingMode, Smoothing]`` as ParaView last set them (the library takes one value)."""
        if "_pv_smoothing" not in self.__dict__:
            self._pv_smoothing = [SMOOTHING_MODES.index(FROM_METHOD), 0.0]
        return self._pv_smoothing

    def _delegate(self, name, setter, *values):
        try:
            setter(*values)
        except (TypeError, ValueError) as exc:
            self._pv_rejected[name] = str(exc)
            self.Modified()
        else:
            if self._pv_rejected.pop(name, None) is not None:
                self.Modified()

    def SetInputArrayToProcess(self, *args):
        if len(args) == 5 and args[4] == NO_ARRAY:
            args = (*args[:4], self._pv_default_arrays.get(int(args[0]), NO_ARRAY))
        super().SetInputArrayToProcess(*args)

    def RequestUpdateExtent(self, request, inInfo, outInfo):
        _drop_unnamed_post_arrays(self)
        return super().RequestUpdateExtent(request, inInfo, outInfo)

    def RequestData(self, request, inInfo, outInfo):
        if self._pv_rejected:
            msg = ("property value rejected, the filter did not run: "
                   + "; ".join(self._pv_rejected.values()))
            raise FilterError(msg)
        return super().RequestData(request, inInfo, outInfo)


# ---- SectionRegistration ---------------------------------------------------------------

FROM_METHOD = "from method"
LINEAR_CHOICES = (FROM_METHOD, *_registration.LINEAR)
ANCHOR_CHOICES = (FROM_METHOD, *_registration.ANCHORS)
DROP_SUSPECTS_CHOICES = (FROM_METHOD, "off", "on")
RIGID_CHOICES = (FROM_METHOD, *_registration.RIGID_SOURCES)
SMOOTHING_MODES = (FROM_METHOD, "value", "auto")
CENTER_MODES = ("automatic", "given")
_REGISTRATION = _filters.SectionRegistration()  # the library's defaults
#: The library's setters of the registration options, shared by both registration filters.
_OPTIONS = _registration.RegistrationOptions


# The registration options of Section Registration and Stack Registration, built once for
# both (ParaView reads a proxy's properties from its own class, not from a base class).
# Their meanings are sectiontps.options.OPTIONS'.


def _linear_property():
    @_enum("Linear", LINEAR_CHOICES, FROM_METHOD,
           "Linear part of the spline: 'similarity' (rotation, uniform scale and translation: "
           "the constrained spline of the paper), 'affine' (Bookstein's spline, the comparison "
           "the paper argues against) or 'auto' (affine where the landmarks show it).")
    def SetLinear(self, value):
        self._delegate("Linear", lambda v: _OPTIONS.SetLinear(self, v), _pick(LINEAR_CHOICES, value))

    return SetLinear


def _anchor_property():
    @_enum("Anchor", ANCHOR_CHOICES, FROM_METHOD,
           "Where the rigid part is read: 'similarity' (the similarity part at the centre C, "
           "as in the paper) or 'spline' (the full spline at C; needs Rigid 'spline').")
    def SetAnchor(self, value):
        self._delegate("Anchor", lambda v: _OPTIONS.SetAnchor(self, v), _pick(ANCHOR_CHOICES, value))

    return SetAnchor


def _drop_suspects_property():
    @_enum("DropSuspects", DROP_SUSPECTS_CHOICES, FROM_METHOD,
           "Drop the landmarks flagged by the leave-one-out bending-energy test and fit again "
           "(was Robust).")
    def SetDropSuspects(self, value):
        choice = _pick(DROP_SUSPECTS_CHOICES, value)
        self._delegate("DropSuspects", lambda v: _OPTIONS.SetDropSuspects(self, v),
                       {"off": False, "on": True}.get(choice, choice))

    return SetDropSuspects


def _rigid_property(text: str):
    @_enum("Rigid", RIGID_CHOICES, FROM_METHOD, text)
    def SetRigid(self, value):
        self._delegate("Rigid", lambda v: _OPTIONS.SetRigid(self, v), _pick(RIGID_CHOICES, value))

    return SetRigid


def _smoothing_properties():
    """``SmoothingMode`` and ``Smoothing`` (ParaView sets a mode and a value; the library takes one)."""

    @_enum("SmoothingMode", SMOOTHING_MODES, FROM_METHOD,
           "Spline smoothing: the method's preset, the Smoothing value, or 'auto' "
           "(generalised cross-validation).")
    def SetSmoothingMode(self, value):
        self._smoothing_state()[0] = value
        _push_smoothing(self)

    @smproperty.doublevector(name="Smoothing", default_values=0.0)
    @smdomain.doublerange(min=0.0)
    @_visible_when("SmoothingMode", SMOOTHING_MODES.index("value"))
    @_doc("Smoothing of the spline, >= 0 (0 interpolates the landmarks); used when "
          "SmoothingMode is 'value'.")
    def SetSmoothingValue(self, value):
        self._smoothing_state()[1] = value
        _push_smoothing(self)

    return SetSmoothingMode, SetSmoothingValue


def _push_smoothing(algorithm):
    mode, value = algorithm._smoothing_state()
    choice = _pick(SMOOTHING_MODES, mode)
    algorithm._delegate("Smoothing", lambda v: _OPTIONS.SetSmoothing(algorithm, v),
                        value if choice == "value" else choice)


@smproxy.filter(name="SectionRegistration", label="Section Registration")
@smhint.xml(f'<ShowInMenu category="{CATEGORY}"/>')
@_proxy_doc(
    "Register a moving section onto a fixed one (similarity-constrained thin-plate spline).",
    "Two landmarked contours of serial sections in; landmarks pair by equal id in the chosen "
    "integer point arrays (-1: not a landmark). Out: the moving section rigidly aligned into "
    "the fixed frame (field data RigidMatrix, RotationDeg, Scale, Translation, BendingEnergy, "
    "Anisotropy), the deformation left after the rigid alignment as vectors for the Glyph "
    "filter, and a one-row table of the parameters. Castanho and Tozzi (1997).")
@_output_ports(
    ("Aligned Section", "The moving section with the rigid part removed (moving -> fixed "
                        "frame), every input array kept."),
    ("Deformation", "Sample points of the fixed frame with vectors Deformation (scale plus "
                    "spline beyond the rigid part), DeformationMagnitude and SplineDeformation."),
    ("Parameters", "One row: rotation, scale, translation, centre, bending energy, anisotropy, "
                   "RMS before and after, landmark counts and the options used."))
@smproperty.input(name="MovingSection", port_index=1)
@smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
@_input_domain("landmark_ids", "point")
@_doc("The moving section: a contour (polylines, polygons or points) in a plane z = const "
      "with an integer landmark-id point array.")
@smproperty.input(name="FixedSection", port_index=0)
@smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
@_input_domain("landmark_ids", "point")
@_doc("The fixed (reference) section: a contour in a plane z = const with an integer "
      "landmark-id point array.")
class SectionRegistration(_InParaView, _filters.SectionRegistration):
    """:class:`sectiontps.filters.SectionRegistration` described for ParaView."""

    def __init__(self):
        super().__init__()
        # ParaView sets a mode and a value separately; the library takes one value.
        self._pv_center = [CENTER_MODES.index("automatic"), (0.0, 0.0)]

    @smproperty.xml(
        _array_choice("FixedLandmarks", 0, 0, "FixedSection", _POINTS,
                      _registration.DEFAULT_LANDMARKS, "landmark_ids", _INTEGER_TYPES,
                      "Integer point array of landmark ids on the fixed section (-1: not a "
                      "landmark). Ids pair with equal ids of the moving section, never by "
                      "order; without the array on both inputs, points pair by order.")
        + _array_choice("MovingLandmarks", 1, 1, "MovingSection", _POINTS,
                        _registration.DEFAULT_LANDMARKS, "landmark_ids", _INTEGER_TYPES,
                        "Integer point array of landmark ids on the moving section."))
    def SetInputArrayToProcess(self, *args):
        super().SetInputArrayToProcess(*args)

    @_enum("Method", _registration.METHODS, _REGISTRATION.GetMethod(),
           "Option preset: 'default' (this package's choices) or 'paper' (the published "
           "method exactly). Options left at 'from method' take the preset's value.")
    def SetMethod(self, value):
        self._delegate("Method", super().SetMethod,
                       _pick(_registration.METHODS, value, none_first=False))

    SetLinear = _linear_property()
    SetAnchor = _anchor_property()
    SetDropSuspects = _drop_suspects_property()
    SetRigid = _rigid_property("Where the rigid part comes from: 'spline' (the fitted spline's "
                               "linear part, as in the paper) or 'robust' (Tukey-biweight fit of the "
                               "landmarks' linear model, which a few displaced landmarks do not pull).")
    SetSmoothingMode, SetSmoothingValue = _smoothing_properties()

    @_enum("CenterMode", CENTER_MODES, "automatic",
           "Centre C of the rotation: 'automatic' (area centroid of the fixed contour's "
           "largest closed loop, else the landmarks' mean) or 'given' (Center).")
    def SetCenterMode(self, value):
        self._pv_center[0] = value
        self._push_center()

    @smproperty.doublevector(name="Center", default_values=[0.0, 0.0])
    @_visible_when("CenterMode", CENTER_MODES.index("given"))
    @_doc("Centre C (x, y) in the fixed section's coordinates; used when CenterMode is "
          "'given'.")
    def SetCenterValue(self, x, y):
        self._pv_center[1] = (x, y)
        self._push_center()

    def _push_center(self):
        mode, point = self._pv_center
        given = _pick(CENTER_MODES, mode, none_first=False) == "given"
        self._delegate("Center", super().SetCenter, point if given else None)

    @_enum("GlyphSampling", _registration.SAMPLINGS, _REGISTRATION.GetGlyphSampling(),
           "Where the Deformation output samples: at the fixed landmarks, at every fixed "
           "contour point, or on a regular grid inside the fixed contour.")
    def SetGlyphSampling(self, value):
        self._delegate("GlyphSampling", super().SetGlyphSampling,
                       _pick(_registration.SAMPLINGS, value, none_first=False))

    @smproperty.doublevector(name="GridSpacing", default_values=_REGISTRATION.GetGridSpacing())
    @smdomain.doublerange(min=0.0)
    @_visible_when("GlyphSampling", _registration.SAMPLINGS.index("grid"))
    @_doc("Grid step in data units for GlyphSampling 'grid'; 0: 1/20 of the larger side of "
          "the fixed section.")
    def SetGridSpacing(self, value):
        self._delegate("GridSpacing", super().SetGridSpacing, value)

    @smproperty.intvector(name="GlyphGeometry",
                          default_values=int(_REGISTRATION.GetGlyphGeometry()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_doc("Emit flat arrows (deformation times ScaleFactor long) instead of bare points with "
          "vectors for ParaView's Glyph filter.")
    def SetGlyphGeometry(self, value):
        self._delegate("GlyphGeometry", super().SetGlyphGeometry, value)

    @smproperty.doublevector(name="ScaleFactor", default_values=_REGISTRATION.GetScaleFactor())
    @smdomain.doublerange(min=0.0)
    @_doc("Arrow length per unit of deformation, > 0 (with GlyphGeometry).")
    def SetScaleFactor(self, value):
        self._delegate("ScaleFactor", super().SetScaleFactor, value)

    @smproperty.intvector(name="PairByOrder", default_values=int(_REGISTRATION.GetPairByOrder()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_doc("Pair point i of the fixed section with point i of the moving one, ignoring the "
          "landmark arrays (equal point counts). Off: pairs by equal landmark id, or, when "
          "neither section has LandmarkId, found by matching the contours.")
    def SetPairByOrder(self, value):
        self._delegate("PairByOrder", super().SetPairByOrder, value)

    @smproperty.doublevector(name="MaxRotation", default_values=_REGISTRATION.GetMaxRotation())
    @smdomain.doublerange(min=0.0, max=180.0)
    @_doc("Without landmark ids: the largest turn, in degrees, of the moving section against the "
          "fixed one that matching the contours considers; 0: any.")
    def SetMaxRotation(self, value):
        self._delegate("MaxRotation", super().SetMaxRotation, value)


# ---- LoftSections ------------------------------------------------------------------------

_LOFT = _loft.LoftSections()
_LOFT_STRUCTURES = _default_arrays(_LOFT)[0]


@smproxy.filter(name="LoftSections", label="Loft Sections")
@smhint.xml(f'<ShowInMenu category="{CATEGORY}"/>')
@_proxy_doc(
    "Loft an aligned stack of section contours into a closed surface.",
    "Input: the aligned stack, one polydata block per section in planes z = const (the output "
    "of Stack Registration). Out: a closed, consistently oriented triangle surface per "
    "structure with outward Normals and cell array StructureId (field data Volume, "
    "SurfaceArea, MaxContourDistance), and a table with one row per structure.")
@_output_ports(
    ("Surface", "Closed triangle surface of every structure, outward point Normals, cell "
                "array StructureId; measurements in the field data."),
    ("Measurements", "One row per structure: volume, surface area, largest and mean distance "
                     "from the input contours to the surface, sections, contours, triangles."))
@smproperty.input(name="AlignedStack", port_index=0)
@smdomain.datatype(dataTypes=["vtkMultiBlockDataSet", "vtkPartitionedDataSetCollection"],
                   composite_data_supported=True)
@_input_domain("structure_names", "cell")
@_doc("The aligned stack: a multiblock (or partitioned dataset collection) with one "
      "vtkPolyData of closed contours per section.")
class LoftSections(_InParaView, _loft.LoftSections):
    """:class:`sectiontps.filters.loft.LoftSections` described for ParaView."""

    @smproperty.xml(_array_choice(
        "StructureArray", 0, 0, "AlignedStack", _CELLS, _LOFT_STRUCTURES, "structure_names",
        (*_INTEGER_TYPES, VTK_STRING),
        "Cell array naming (string) or numbering the structure of each contour; with "
        "PerStructure, each structure gets its own closed surface. Without it, all contours "
        "form one structure."))
    def SetInputArrayToProcess(self, *args):
        super().SetInputArrayToProcess(*args)

    @_enum("Method", _loft.METHODS, _LOFT.GetMethod(),
           "'implicit': signed distance of each section, linear between sections, surface by "
           "flying edges (handles branching and several contours per section); 'ruled': "
           "triangle bands between matched neighbouring contours, ends capped.")
    def SetMethod(self, value):
        self._delegate("Method", super().SetMethod, _pick(_loft.METHODS, value, none_first=False))

    @smproperty.intvector(name="PerStructure", default_values=int(_LOFT.GetPerStructure()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_doc("One surface per structure (StructureArray) instead of one for all contours.")
    def SetPerStructure(self, value):
        self._delegate("PerStructure", super().SetPerStructure, value)

    @smproperty.doublevector(name="GridSpacing", default_values=_LOFT.GetGridSpacing())
    @smdomain.doublerange(min=0.0)
    @_visible_when("Method", _loft.METHODS.index("implicit"))
    @_doc("In-plane grid step of the implicit method, in data units, for every structure; 0: "
          "each structure its own, from Resolution and CellsAcross.")
    def SetGridSpacing(self, value):
        self._delegate("GridSpacing", super().SetGridSpacing, value)

    @smproperty.intvector(name="Resolution", default_values=_LOFT.GetResolution())
    @smdomain.intrange(min=2, max=4096)
    @_visible_when("Method", _loft.METHODS.index("implicit"))
    @_doc("Grid cells across each structure's larger side when GridSpacing is 0 (implicit method), "
          ">= 2; finer where CellsAcross asks for it.")
    def SetResolution(self, value):
        self._delegate("Resolution", super().SetResolution, value)

    @smproperty.doublevector(name="CellsAcross", default_values=_LOFT.GetCellsAcross())
    @smdomain.doublerange(min=0.5)
    @_visible_when("Method", _loft.METHODS.index("implicit"))
    @_doc("Grid cells at least across a structure's median width when GridSpacing is 0, so a thin "
          "structure (a dendrite) keeps its volume.")
    def SetCellsAcross(self, value):
        self._delegate("CellsAcross", super().SetCellsAcross, value)

    @smproperty.intvector(name="PreserveArea", default_values=int(_LOFT.GetPreserveArea()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_visible_when("Method", _loft.METHODS.index("implicit"))
    @_doc("Give each grid plane between two sections the interpolation of their areas, so the "
          "volume follows the Cavalieri estimate; off: plain interpolation of the distances.")
    def SetPreserveArea(self, value):
        self._delegate("PreserveArea", super().SetPreserveArea, value)

    @smproperty.doublevector(name="GridZSpacing", default_values=_LOFT.GetGridZSpacing())
    @smdomain.doublerange(min=0.0)
    @_visible_when("Method", _loft.METHODS.index("implicit"))
    @_doc("Grid step along z of the implicit method; 0: the section spacing.")
    def SetGridZSpacing(self, value):
        self._delegate("GridZSpacing", super().SetGridZSpacing, value)

    @smproperty.doublevector(name="Spacing", default_values=_LOFT.GetSpacing())
    @smdomain.doublerange(min=0.0)
    @_doc("The sections' z-spacing, as in Stack Registration: section k at z = k x Spacing "
          "(from the block index instead of the points); 0: each section's z from its points.")
    def SetSpacing(self, value):
        self._delegate("Spacing", super().SetSpacing, value)

    @smproperty.intvector(name="RingPoints", default_values=_LOFT.GetRingPoints())
    @smdomain.intrange(min=0)
    @_visible_when("Method", _loft.METHODS.index("ruled"))
    @_doc("Points per ring of the ruled method: 0 (the most any contour of the tube has) or "
          "at least 3.")
    def SetRingPoints(self, value):
        self._delegate("RingPoints", super().SetRingPoints, value)


# ---- StackRegistration -------------------------------------------------------------------

_STACK = _stack.StackRegistration()


@smproxy.filter(name="StackRegistration", label="Stack Registration")
@smhint.xml(f'<ShowInMenu category="{CATEGORY}"/>')
@_proxy_doc(
    "Align a stack of serial sections: each section to its neighbour, composed to a reference.",
    "Input: a stack, one polydata block of closed contours per section (a multiblock or a "
    "partitioned dataset collection); correspondences come from the contours themselves "
    "(hand landmark ids anchor them where given). Each section is registered to its neighbour "
    "and the transforms are composed towards the reference section (the middle one by "
    "default); Drift 'trend' keeps the stack's large-scale shape and removes only the "
    "section-to-section jitter. With References (block-face outlines), a section with one "
    "is registered onto it instead, and drift builds up only between them. Out: the aligned stack "
    "(same blocks, every array kept), a table with one row per section, and optionally the "
    "deformation glyphs of every pair.")
@_output_ports(
    ("Aligned Stack", "The stack in the reference frame: same blocks and arrays; field data "
                      "AlignedRigidMatrix, RotationDeg, Translation, StackFlags per section."),
    ("Sections", "One row per section: rotation, translation, scale, bending energy, "
                 "anisotropy, correspondence quality and flags."),
    ("Deformation", "With GlyphField: per section, the landmarks of its pair with vectors "
                    "Deformation and scalars DeformationMagnitude."))
@smproperty.input(name="References", port_index=1)
@smdomain.datatype(dataTypes=["vtkMultiBlockDataSet", "vtkPartitionedDataSetCollection"],
                   composite_data_supported=True)
@smhint.xml("<Optional/>")
@_doc("Optional: the sections' outlines in a frame that did not move (block-face "
      "photographs), one polydata block per section, read like the stack. A section with one "
      "at its z is then registered onto it instead of onto its neighbour (the others onto "
      "their neighbours towards the nearest such section); Drift must be 'none'; the aligned "
      "stack is in their frame.")
@smproperty.input(name="Stack", port_index=0)
@smdomain.datatype(dataTypes=["vtkMultiBlockDataSet", "vtkPartitionedDataSetCollection"],
                   composite_data_supported=True)
@_input_domain("structure_names", "cell")
@_input_domain("landmark_ids", "point")
@_doc("The stack: one vtkPolyData of closed contours (polyline or polygon cells) per section, "
      "each section in a plane z = const.")
class StackRegistration(_InParaView, _stack.StackRegistration):
    """:class:`sectiontps.filters.stack.StackRegistration` described for ParaView."""

    @smproperty.xml(
        _array_choice("StructureArray", 0, 0, "Stack", _CELLS, _default_arrays(_STACK)[0],
                      "structure_names", (*_INTEGER_TYPES, VTK_STRING),
                      "Cell array naming (string) or numbering each contour's structure; "
                      "contours of neighbouring sections are matched by it (by position after "
                      "a first alignment without it).")
        + _array_choice("Landmarks", 1, 0, "Stack", _POINTS, _default_arrays(_STACK)[1],
                        "landmark_ids", _INTEGER_TYPES,
                        "Integer point array of hand landmark ids (-1: none); where present "
                        "they take precedence and anchor the automatic correspondences."))
    def SetInputArrayToProcess(self, *args):
        super().SetInputArrayToProcess(*args)

    @smproperty.intvector(name="Reference", default_values=_STACK.GetReference())
    @smdomain.intrange(min=-1)
    @_doc("Block position of the reference section, whose frame the stack is aligned to; -1: "
          "the middle section (which halves the drift).")
    def SetReference(self, value):
        self._delegate("Reference", super().SetReference, value)

    @_enum("Drift", _stack.DRIFT_MODES, _STACK.GetDrift(),
           "'none': compose the neighbour transforms as they are; 'trend': keep the "
           "large-scale trend of the stack (the object's real shape) and remove only the "
           "section-to-section jitter.")
    def SetDrift(self, value):
        self._delegate("Drift", super().SetDrift,
                       _pick(_stack.DRIFT_MODES, value, none_first=False))

    @smproperty.doublevector(name="DriftSigma", default_values=_STACK.GetDriftSigma())
    @smdomain.doublerange(min=0.0)
    @_visible_when("Drift", _stack.DRIFT_MODES.index("trend"))
    @_doc("Width of the trend kept by Drift 'trend', in section spacings' units of z; 0: five "
          "section spacings.")
    def SetDriftSigma(self, value):
        self._delegate("DriftSigma", super().SetDriftSigma, value)

    @_enum("Method", _stack.STACK_METHODS, _STACK.GetMethod(),
           "Pairwise registration: 'default' and 'paper' as in Section Registration, "
           "'procrustes' a least-squares rigid fit (the baseline).")
    def SetMethod(self, value):
        self._delegate("Method", super().SetMethod,
                       _pick(_stack.STACK_METHODS, value, none_first=False))

    SetRigid = _rigid_property("Where each pair's rigid part comes from: the method's preset, "
                               "'spline' (the spline's linear part) or 'robust' (Tukey-biweight fit).")
    SetLinear = _linear_property()
    SetAnchor = _anchor_property()
    SetDropSuspects = _drop_suspects_property()
    SetSmoothingMode, SetSmoothingValue = _smoothing_properties()

    @smproperty.intvector(name="Samples", default_values=_STACK.GetSamples())
    @smdomain.intrange(min=8, max=4096)
    @_doc("Automatic landmarks per pair, placed on the longest structure, >= 8.")
    def SetSamples(self, value):
        self._delegate("Samples", super().SetSamples, value)

    @_enum("Alignment", _stack.ALIGNMENTS, _STACK.GetAlignment(),
           "Where the alignment comes from: 'auto' registers the sections from their traces; "
           "'stored' keeps a series' own alignment (StoredPoints / StoredTransform, as the "
           "series readers write them), nothing registered; 'refine' corrects it only where the "
           "traces determine it.")
    def SetAlignment(self, value):
        self._delegate("Alignment", super().SetAlignment,
                       _pick(_stack.ALIGNMENTS, value, none_first=False))

    @smproperty.doublevector(name="MaxRotation", default_values=_STACK.GetMaxRotation())
    @smdomain.doublerange(min=0.0, max=180.0)
    @_doc("The largest turn, in degrees, of a section against its neighbour that the mounting "
          "allows (slides laid about the same way up); answers turning further are not "
          "considered, which settles outlines that fit themselves turned half round. 0: any.")
    def SetMaxRotation(self, value):
        self._delegate("MaxRotation", super().SetMaxRotation, value)

    @smproperty.doublevector(name="Spacing", default_values=_STACK.GetSpacing())
    @smdomain.doublerange(min=0.0)
    @_doc("Distance between sections when positions should come from the block order; 0: "
          "each section's z from its points.")
    def SetSpacing(self, value):
        self._delegate("Spacing", super().SetSpacing, value)

    @smproperty.doublevector(name="Compression", default_values=list(_STACK.GetCompression()))
    @smdomain.xml('<DoubleRangeDomain name="range" min="0.01 -360" max="1 360"/>')
    @_doc("Known section compression: factor (section height / block face height, 1: no "
          "correction) and the cutting direction in degrees, in the reference section's frame. "
          "Each section is stretched back by 1/factor along that direction, turned by its "
          "own alignment (the stack is registered twice).")
    def SetCompression(self, factor, direction):
        self._delegate("Compression", super().SetCompression, factor, direction)

    @smproperty.intvector(name="GlyphField", default_values=int(_STACK.GetGlyphField()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_doc("Fill the Deformation output with the deformation glyphs of every registered pair.")
    def SetGlyphField(self, value):
        self._delegate("GlyphField", super().SetGlyphField, value)


# ---- ResampleSections --------------------------------------------------------------------

_RESAMPLE = _resample.ResampleSections()
#: MemoryBudget is shown in MiB (ParaView's int properties are 32-bit).
MIB = 2**20


@smproxy.filter(name="ResampleSections", label="Resample Sections")
@smhint.xml(f'<ShowInMenu category="{CATEGORY}"/>')
@_proxy_doc(
    "Resample the section images with the stack's alignment into one aligned image volume.",
    "Input SectionImages: one 2D image (vtkImageData, grey or RGB) per section, in the acquired "
    "frame of its contours (an empty block: a section without an image, filled with the "
    "background). Input Transforms: the Aligned Stack of Stack Registration (or its Sections "
    "table). Out: one 3D image, spacing the pixel size in-plane and the section spacing in z, "
    "every section pulled through its alignment: rigid, the whole stored map, or with the "
    "pairwise splines composed towards the reference (deformation).")
@_output_ports(("Volume", "The aligned image volume: point scalars of the images' type and "
                          "components; slice k holds the section nearest to its z."))
@smproperty.input(name="Transforms", port_index=1)
@smdomain.datatype(dataTypes=["vtkMultiBlockDataSet", "vtkPartitionedDataSetCollection", "vtkTable"],
                   composite_data_supported=True)
@_doc("The alignment: Stack Registration's Aligned Stack (output 0: each block's AlignedMatrix, "
      "and for Transform 'deformation' its pair's spline) or its Sections table (output 1), one "
      "block or row per section image.")
@smproperty.input(name="SectionImages", port_index=0)
@smdomain.datatype(dataTypes=["vtkMultiBlockDataSet", "vtkPartitionedDataSetCollection"],
                   composite_data_supported=True)
@_doc("The section images: one 2D vtkImageData block per section, in the same order as the "
      "stack's sections, origin and spacing placing the pixels in the section's frame.")
class ResampleSections(_InParaView, _resample.ResampleSections):
    """:class:`sectiontps.filters.resample.ResampleSections` described for ParaView."""

    @_enum("Transform", _resample.TRANSFORM_CHOICES, _RESAMPLE.GetTransform(),
           "What each image is pulled through: 'rigid' (the rigid part of its alignment), "
           "'stored' (the whole map, a series' affine alignment included), 'deformation' (that "
           "map and the pairwise splines composed towards the reference, so that a section's "
           "bending is undone too; needs the Aligned Stack).")
    def SetTransform(self, value):
        self._delegate("Transform", super().SetTransform,
                       _pick(_resample.TRANSFORM_CHOICES, value, none_first=False))

    @_enum("Interpolation", _resample.INTERPOLATIONS, _RESAMPLE.GetInterpolation(),
           "'linear' for intensities, 'nearest' for labels, 'cubic' (Keys) for sharper "
           "intensities (clipped to the type's range).")
    def SetInterpolation(self, value):
        self._delegate("Interpolation", super().SetInterpolation,
                       _pick(_resample.INTERPOLATIONS, value, none_first=False))

    @smproperty.intvector(name="Labels", default_values=int(_RESAMPLE.GetLabels()))
    @smdomain.xml('<BooleanDomain name="bool"/>')
    @_doc("The images are label maps: resampled nearest, labels never blended, whatever "
          "Interpolation says.")
    def SetLabels(self, value):
        self._delegate("Labels", super().SetLabels, value)

    @smproperty.doublevector(name="Background", default_values=_RESAMPLE.GetBackground())
    @_doc("Value outside the images and in slices without a section.")
    def SetBackground(self, value):
        self._delegate("Background", super().SetBackground, value)

    @smproperty.doublevector(name="PixelSize", default_values=_RESAMPLE.GetPixelSize())
    @smdomain.doublerange(min=0.0)
    @_doc("Output pixel size in x and y; 0: the images' own (which must then all be the same).")
    def SetPixelSize(self, value):
        self._delegate("PixelSize", super().SetPixelSize, value)

    @smproperty.doublevector(name="SectionSpacing", default_values=_RESAMPLE.GetSectionSpacing())
    @smdomain.doublerange(min=0.0)
    @_doc("Output spacing in z; 0: the median step between the sections' z.")
    def SetSectionSpacing(self, value):
        self._delegate("SectionSpacing", super().SetSectionSpacing, value)

    @smproperty.doublevector(name="Box", default_values=list(_RESAMPLE.GetBox()))
    @_doc("The region of the aligned frame to cover: xmin, xmax, ymin, ymax, zmin, zmax (voxel "
          "centres from the minimum corner on); all 0: every aligned section image.")
    def SetBox(self, xmin, xmax, ymin, ymax, zmin, zmax):
        self._delegate("Box", super().SetBox, xmin, xmax, ymin, ymax, zmin, zmax)

    @smproperty.intvector(name="MemoryBudget", default_values=_RESAMPLE.GetMemoryBudget() // MIB)
    @smdomain.intrange(min=1)
    @_doc("Largest output the filter may hold, in MiB; a larger one is an error that says what it "
          "would need (crop it with Box, or use a coarser PixelSize).")
    def SetMemoryBudget(self, value):
        self._delegate("MemoryBudget", super().SetMemoryBudget, int(value) * MIB)
