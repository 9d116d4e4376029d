"""Every option of the options model in every layer above the core, checked against it.

Table-driven over :data:`sectiontps.options.OPTIONS` (the core's side is
tests/core/test_options.py): where an option applies, the VTK filter has the
property in CamelCase with the model's default (0 for an automatic number),
the pyvista helper the keyword with the model's default, the command line
the ``--kebab-case`` flag with the model's choices, and the ParaView proxy
the property (read from the plugin's source: ParaView itself runs in
tests/hosts). Then one bad value per option, given to every layer: each
refuses it with the model's text under its own spelling of the name; the VTK
filter also fails its next run with it (VTK error, empty outputs) and the
command line exits 2 with it.
"""

import ast
from pathlib import Path

import pytest
import pyvista as pv
from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader, vtkXMLPolyDataReader

from sectiontps.app.cli import _parser
from sectiontps.data import DEMO_STACK, SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters import FilterError
from sectiontps.filters.registration import SectionRegistration, register_sections
from sectiontps.filters.stack import StackRegistration, reconstruct
from sectiontps.options import OPTIONS, PAIR_METHODS, VTK_AUTOMATIC, VTK_MIDDLE, cli_flag, vtk_name

PLUGIN = Path(__file__).resolve().parents[2] / "plugin" / "paraview" / "sectiontps_plugin.py"
FILTER = {"pair": SectionRegistration, "stack": StackRegistration}
HELPER = {"pair": register_sections, "stack": reconstruct}
COMMAND = {"pair": "register", "stack": "reconstruct"}
PROXY = {"pair": "SectionRegistration", "stack": "StackRegistration"}
METHODS = {"pair": PAIR_METHODS, "stack": OPTIONS["method"].choices}


def _applies(layer: str) -> list[tuple[str, str]]:
    return [(scope, o.name) for o in OPTIONS.values() for scope in o.scopes
            if scope in FILTER and layer in o.layers and f"{scope}/{layer}" not in o.absent]


def _vtk_default(name: str):
    """The model's default as a VTK property holds it."""
    option = OPTIONS[name]
    if option.kind == "number" and option.default is None:
        return VTK_AUTOMATIC
    if option.kind == "reference":
        return VTK_MIDDLE
    if option.kind == "compression":
        return (1.0, 0.0)
    return option.default


@pytest.mark.parametrize(("scope", "name"), _applies("vtk"))
def test_the_vtk_property_has_the_models_default_and_takes_its_choices(scope, name):
    algorithm = FILTER[scope]()
    prop = vtk_name(name)
    assert getattr(algorithm, f"Get{prop}")() == _vtk_default(name)
    option = OPTIONS[name]
    choices = METHODS[scope] if name == "method" else option.choices if option.kind == "choice" else ()
    for choice in choices:
        getattr(algorithm, f"Set{prop}")(choice.upper())  # (VTK's setters take any case)
        assert getattr(algorithm, f"Get{prop}")() == choice
    if name == "method":
        assert METHODS[scope] == algorithm.METHOD_CHOICES


@pytest.mark.parametrize(("scope", "name"), _applies("python"))
def test_the_pyvista_keyword_has_the_models_default(scope, name):
    import inspect

    parameters = inspect.signature(HELPER[scope]).parameters
    assert name in parameters, f"{HELPER[scope].__name__} has no {name}"
    assert parameters[name].default == OPTIONS[name].default


def _flags(command: str) -> dict:
    subcommands = next(a for a in _parser()._actions if a.dest == "command").choices
    return {flag: action for action in subcommands[command]._actions for flag in action.option_strings}


@pytest.mark.parametrize(("scope", "name"), _applies("cli"))
def test_the_command_line_flag_has_the_models_choices(scope, name):
    flags = _flags(COMMAND[scope])
    option = OPTIONS[name]
    flag = cli_flag(name)
    assert flag in flags, f"sectiontps {COMMAND[scope]} has no {flag}"
    action = flags[flag]
    assert action.default in (None, option.default), flag  # left out: the layer below decides
    if option.kind == "choice":
        choices = METHODS[scope] if name == "method" else option.choices
        assert action.metavar.startswith("{" + ",".join(choices) + "}")  # (alignment: "|NAME")


def _paraview_properties() -> dict[str, set[str]]:
    """Each ParaView proxy's property names, read from the plugin's source (ParaView runs in tests/hosts)."""
    tree = ast.parse(PLUGIN.read_text())

    def named(node) -> set[str]:
        names = set()
        for call in ast.walk(node):
            if not isinstance(call, ast.Call):
                continue
            func = call.func.id if isinstance(call.func, ast.Name) else getattr(call.func, "attr", "")
            if func in ("_enum", "_array_choice") and isinstance(call.args[0], ast.Constant):
                names.add(call.args[0].value)
            names.update(k.value.value for k in call.keywords
                         if k.arg == "name" and isinstance(k.value, ast.Constant))
        return names

    builders = {f.name: named(f) for f in tree.body if isinstance(f, ast.FunctionDef)}
    out = {}
    for cls in (c for c in tree.body if isinstance(c, ast.ClassDef)):
        names = set()
        for item in cls.body:
            if isinstance(item, ast.FunctionDef):
                names |= named(ast.Module(body=item.decorator_list, type_ignores=[]))
            elif isinstance(item, ast.Assign) and isinstance(item.value, ast.Call):
                names |= builders.get(getattr(item.value.func, "id", ""), set())
            elif isinstance(item, ast.Assign) and isinstance(item.value, ast.Tuple):
                for element in item.value.elts:
                    names |= builders.get(getattr(getattr(element, "func", None), "id", ""), set())
        out[cls.name] = names
    return out


PARAVIEW = _paraview_properties()


@pytest.mark.parametrize(("scope", "name"), _applies("paraview"))
def test_the_paraview_proxy_has_the_property(scope, name):
    assert vtk_name(name) in PARAVIEW[PROXY[scope]], f"{PROXY[scope]} has no {vtk_name(name)}"


def test_the_paraview_proxies_have_no_old_spelling():
    for proxy in PROXY.values():
        assert not {"Robust", "StackLandmarks"} & PARAVIEW[proxy], proxy


# ---- one bad value, every layer -------------------------------------------------------------

#: (scope, option, bad value, its command-line text or None where the flag takes no such text).
BAD = [
    ("pair", "method", "icp", "icp"),
    ("pair", "linear", "projective", "projective"),
    ("pair", "smoothing", -1, "-1"),
    ("pair", "anchor", "centroid", "centroid"),
    ("pair", "rigid", "median", "median"),
    ("pair", "drop_suspects", "yes", None),  # a switch: --drop-suspects / --no-drop-suspects
    ("pair", "max_rotation", 200, "200"),
    ("stack", "method", "icp", "icp"),
    ("stack", "smoothing", -1, "-1"),
    ("stack", "drift", "smooth", "smooth"),
    ("stack", "drift_sigma", -1, "-1"),
    ("stack", "samples", 4, "4"),
    ("stack", "max_rotation", 200, "200"),
    ("stack", "reference", -2, "-2"),
    ("stack", "spacing", -1, "-1"),
    ("stack", "alignment", "guess", None),  # the flag also takes a PyReconstruct alignment's name
    ("stack", "compression", (1.5, 0.0), "1.5"),
]


def _text(scope, name, value, spelled):
    """The model's refusal under ``spelled`` (compression: of its factor)."""
    option = OPTIONS[name]
    if option.kind == "compression":
        return option.message(value[0], spelled if spelled.startswith("--") else f"{spelled} factor")
    narrower = {"choices": PAIR_METHODS} if (scope, name) == ("pair", "method") else {}
    with pytest.raises(ValueError, match=" must be ") as raised:
        option.check(value, spelled, **narrower)
    return str(raised.value)


def _read(path, reader):
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutputDataObject(0)


def _connected(scope):
    algorithm = FILTER[scope]()
    if scope == "pair":
        algorithm.SetInputDataObject(0, _read(SAMPLE_FIXED, vtkXMLPolyDataReader()))
        algorithm.SetInputDataObject(1, _read(SAMPLE_MOVING, vtkXMLPolyDataReader()))
    else:
        algorithm.SetInputDataObject(0, _read(DEMO_STACK, vtkXMLMultiBlockDataReader()))
    return algorithm


def _set(algorithm, name, value):
    setter = getattr(algorithm, f"Set{vtk_name(name)}")
    return setter(*value) if OPTIONS[name].kind == "compression" else setter(value)


@pytest.mark.parametrize(("scope", "name", "value", "text"), BAD)
def test_a_bad_value_is_refused_with_the_same_text_in_every_layer(scope, name, value, text, tmp_path,
                                                                   expect_vtk_error, sectiontps_cli):
    prop = vtk_name(name)
    # VTK: the setter raises it, and the next run fails with it: a VTK error, empty outputs
    algorithm = _connected(scope)
    expected = _text(scope, name, value, prop)
    with pytest.raises(ValueError, match=" must be ") as raised:
        _set(algorithm, name, value)
    assert str(raised.value) == expected
    with expect_vtk_error(expected):
        assert not algorithm.Update()
    assert algorithm.last_error == expected
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() == 0
    # pyvista: a FilterError naming the keyword, with the same text
    if scope == "pair":
        pair = [_read(SAMPLE_FIXED, vtkXMLPolyDataReader()), _read(SAMPLE_MOVING, vtkXMLPolyDataReader())]
        call = lambda: register_sections(*pair, **{name: value})  # noqa: E731
    else:
        stack = pv.read(DEMO_STACK)
        call = lambda: reconstruct(stack, loft=None, **{name: value})  # noqa: E731
    with pytest.raises(FilterError, match=" must be ") as raised:
        call()
    assert _text(scope, name, value, name) in str(raised.value)
    # the command line: exit code 2 with the same text
    if text is None:
        return
    flag = cli_flag(name)
    inputs = [SAMPLE_FIXED, SAMPLE_MOVING] if scope == "pair" else []
    extra = ["--cutting-direction", "0"] if name == "compression" else []
    run = sectiontps_cli(COMMAND[scope], *inputs, "-o", tmp_path / "out", flag, text, *extra)
    assert run.returncode == 2, run.stderr
    assert _text(scope, name, value, flag) in run.stderr
    assert not (tmp_path / "out").exists()


def test_a_refused_property_set_right_runs_again(expect_vtk_error):
    algorithm = _connected("pair")
    with pytest.raises(ValueError, match="Smoothing must be"):
        algorithm.SetSmoothing(-1)
    with expect_vtk_error("Smoothing must be"):
        assert not algorithm.Update()
    algorithm.SetSmoothing("auto")
    assert algorithm.Update()
    assert algorithm.last_error is None
    assert algorithm.GetOutputDataObject(0).GetNumberOfPoints() > 0


# ---- renamed, and what does not go together ---------------------------------------------------


def test_the_old_spellings_name_the_new_ones(tmp_path, sectiontps_cli):
    with pytest.raises(TypeError, match="Robust was renamed DropSuspects"):
        SectionRegistration().SetRobust(True)
    with pytest.raises(TypeError, match="Robust was renamed DropSuspects"):
        StackRegistration().SetRobust(True)
    pair = [_read(SAMPLE_FIXED, vtkXMLPolyDataReader()), _read(SAMPLE_MOVING, vtkXMLPolyDataReader())]
    with pytest.raises(TypeError, match="robust was renamed drop_suspects"):
        register_sections(*pair, robust=True)
    with pytest.raises(TypeError, match="robust was renamed drop_suspects"):
        reconstruct([], robust=True)
    with pytest.raises(TypeError, match="landmark_array was renamed landmarks"):
        reconstruct([], landmark_array="Ids")
    run = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", tmp_path / "o", "--robust")
    assert run.returncode == 2
    assert "--robust was renamed --drop-suspects" in run.stderr


def test_procrustes_with_a_spline_option_is_refused_by_name_in_every_layer(tmp_path, expect_vtk_error,
                                                                          sectiontps_cli):
    words = "linear does not apply to method='procrustes'"
    algorithm = _connected("stack")
    algorithm.SetMethod("procrustes")
    algorithm.SetLinear("affine")
    with expect_vtk_error(words):
        assert not algorithm.Update()
    with pytest.raises(FilterError, match=words):
        reconstruct(pv.read(DEMO_STACK), loft=None, method="procrustes", linear="affine")
    run = sectiontps_cli("reconstruct", "-o", tmp_path / "o", "--method", "procrustes", "--linear", "affine")
    assert run.returncode == 2
    assert words in run.stderr


def test_anchor_spline_with_the_robust_rigid_part_is_refused_in_every_layer(tmp_path, expect_vtk_error,
                                                                           sectiontps_cli):
    words = "anchor='spline' with rigid='robust' is refused"
    algorithm = _connected("pair")
    algorithm.SetAnchor("spline")  # the default method's rigid part is the robust one
    with expect_vtk_error(words):
        assert not algorithm.Update()
    run = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", tmp_path / "o", "--anchor", "spline")
    assert run.returncode == 2
    assert words in run.stderr
