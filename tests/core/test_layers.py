"""The core is numpy/scipy only, and runs on the Python ParaView 5.11 ships on Debian."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_import_sectiontps_loads_no_vtk_and_no_pyvista():
    code = (
        "import sys, sectiontps, sectiontps.io; "
        "roots = ('vtk', 'vtkmodules', 'pyvista', 'numba'); "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in roots); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stdout + out.stderr


DEBIAN_PYTHON = "/usr/bin/python3"


def _debian_python_ready() -> str | None:
    if not shutil.which(DEBIAN_PYTHON):
        return f"{DEBIAN_PYTHON} is not installed"
    probe = subprocess.run(
        [
            DEBIAN_PYTHON,
            "-c",
            "import numpy, scipy, pytest, hypothesis; print(numpy.__version__, scipy.__version__)",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        return (
            f"{DEBIAN_PYTHON} lacks numpy/scipy/pytest/hypothesis "
            "(apt packages python3-numpy python3-scipy python3-pytest python3-hypothesis)"
        )
    return None


@pytest.mark.slow
def test_core_tests_pass_under_debians_python_with_numpy_1_24_and_scipy_1_10():
    reason = _debian_python_ready()
    if reason:
        pytest.skip(reason)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONPATH"] = str(ROOT)
    env["PATH"] = "/usr/bin:/bin"
    tests = [
        str(p) for p in sorted((ROOT / "tests" / "core").glob("test_*.py")) if p.name != "test_layers.py"
    ]
    out = subprocess.run(
        [
            DEBIAN_PYTHON,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-x",
            "-m",
            "slow or not slow",  # every core test, not only the default's fast ones
            "-c",
            str(ROOT / "pyproject.toml"),
            "--rootdir",
            str(ROOT),
            *tests,
        ],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=ROOT,
    )
    versions = subprocess.run(
        [DEBIAN_PYTHON, "-c", "import numpy, scipy; print(numpy.__version__, scipy.__version__)"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    assert out.returncode == 0, versions + out.stdout[-4000:] + out.stderr[-2000:]


def test_the_code_passes_ruff():
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed (pip install ruff, or the test extra)")
    out = subprocess.run([ruff, "check", str(ROOT)], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stdout[-4000:]


# --------------------------------------------------------------------------
# The static layering check: every import of every .py file of the repository,
# lazy ones included, against the direction core <- filters <- app, plugin.
#
# The runtime test above sees only what ``import sectiontps`` loads; an import
# inside a function (the CLI's ``from ..filters import ...`` when it sat in the
# core package) is invisible to it. This one reads the source instead.

#: VTK and its Python wrapper: the filters' layer and above.
VTK_MODULES = ("vtk", "vtkmodules", "pyvista")
#: The modules only a host's own Python provides: ParaView's, and 3D Slicer's
#: (``slicer``, and the Qt/CTK bindings its Python ships: ``qt``, ``ctk``).
HOST_MODULES = ("paraview", "slicer", "qt", "ctk")
#: The application layer (the command line) and the VTK layer, by import name.
APP, FILTERS = "sectiontps.app", "sectiontps.filters"
#: Folders never read: version control, build output, virtualenvs, caches.
SKIPPED_DIRS = {"build", "dist", "__pycache__", "venv", "node_modules"}


def _plugin_modules(root: Path) -> tuple[str, ...]:
    """The import names the host plugins' code defines (their files load by path, not as a package)."""
    plugin = root / "plugin"
    names = {"plugin"}
    names.update(p.stem for p in plugin.rglob("*.py") if p.name != "__init__.py")
    names.update(p.parent.name for p in plugin.rglob("__init__.py"))
    return tuple(sorted(names))


def _layer(rel: str) -> str:
    """The layer of a file, from its path relative to the repository root (``/`` separated)."""
    if rel.startswith("sectiontps/app/"):
        return "app"
    if rel.startswith("sectiontps/") or rel == "data/__init__.py":  # data/ is sectiontps.data
        return "core"
    if rel.startswith("filters/"):
        return "filters"
    if rel.startswith("plugin/"):
        return "plugin"
    if rel.startswith("tests/hosts/"):
        return "host tests"  # scripts that pvbatch and Slicer run: they drive the hosts
    return "other"  # tests, bench, docs, data scripts, setup.py, conftest.py


def _forbidden(layer: str, plugin_modules: tuple[str, ...]) -> dict[str, str]:
    """``{import name prefix: why}`` for the imports a layer must not make."""
    host = dict.fromkeys(HOST_MODULES, "only the host plugins import a host's modules")
    plugin = dict.fromkeys(plugin_modules, "the host plugins are loaded by the hosts, not imported")
    if layer == "core":
        return {
            **dict.fromkeys(VTK_MODULES, "the core is numpy/scipy only: no VTK"),
            FILTERS: "the core must not import the VTK layer",
            "filters": "the core must not import the VTK layer",
            APP: "the core must not import the application layer",
            **host,
            **plugin,
        }
    if layer == "filters":
        return {APP: "the filters must not import the application layer", **host, **plugin}
    if layer == "app":
        return {**host, **plugin}
    if layer == "other":
        return host
    return {}  # plugin, host tests


def _module_name(rel: str) -> tuple[str, bool]:
    """``(dotted module name, is a package __init__)`` of a file, as it imports when installed."""
    parts = rel[: -len(".py")].split("/")
    if parts[0] in ("filters", "data"):  # package_dir: sectiontps.filters, sectiontps.data
        parts = ["sectiontps", *parts]
    init = parts[-1] == "__init__"
    if init:
        parts = parts[:-1]
    return ".".join(parts), init


def _resolve(package: str, module: str | None, level: int) -> str | None:
    """The absolute name of ``from <level dots><module> import ...`` in ``package`` (None: beyond the top)."""
    if level == 0:
        return module
    base = package.split(".") if package else []
    if len(base) < level:  # one dot is the package itself, each further dot its parent
        return None
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, module] if module else base)


def _is_import_module_call(node: ast.Call) -> bool:
    """``importlib.import_module(...)``, ``import_module(...)`` or ``__import__(...)``."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    return name in ("import_module", "__import__")


def imports_of(source: str, rel: str) -> list[tuple[int, str]]:
    """Every import in ``source`` (the text of the file ``rel``): ``[(line, absolute name), ...]``.

    Top-level and lazy (in functions, methods, ``try``/``if`` blocks) alike:
    ``import x``, ``from x import y`` (both ``x`` and ``x.y``, since ``y`` may
    be a submodule), relative imports resolved against the file's package, and
    ``importlib.import_module("x")`` / ``__import__("x")`` with a string literal.
    """
    module, init = _module_name(rel)
    package = module if init else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source, filename=rel)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(package, node.module, node.level)
            if base is None:
                found.append((node.lineno, "." * node.level + (node.module or "")))
                continue
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{a.name}" if base else a.name)
                      for a in node.names if a.name != "*"]
        elif (isinstance(node, ast.Call) and _is_import_module_call(node) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            name = node.args[0].value
            if name.startswith("."):
                given = next((k.value for k in node.keywords if k.arg == "package"), None)
                anchor = given.value if isinstance(given, ast.Constant) else package
                level = len(name) - len(name.lstrip("."))
                name = _resolve(anchor, name.lstrip(".") or None, level) or name
            found.append((node.lineno, name))
    return sorted(set(found))


def violations(source: str, rel: str, plugin_modules: tuple[str, ...] = ()) -> list[str]:
    """``["file:line: <layer> imports <name> (<why>)", ...]``: the imports of ``source`` against the layers.

    One report per line and rule, naming the shortest name that breaks it
    (``from pyvista import plotting`` is reported as ``pyvista``).
    """
    layer = _layer(rel)
    rules = _forbidden(layer, plugin_modules)
    out = {}
    for line, name in imports_of(source, rel):
        hit = next((p for p in rules if name == p or name.startswith(p + ".")), None)
        if hit is not None:
            out.setdefault((line, hit), f"{rel}:{line}: {layer} imports {name} ({rules[hit]})")
        elif name.startswith("."):
            out.setdefault((line, name), f"{rel}:{line}: relative import {name} goes beyond the top package")
    return list(out.values())


def _python_files(root: Path):
    """The repository's .py files (relative, ``/`` separated); symlinked folders are not followed."""
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in SKIPPED_DIRS
                         and not d.endswith(".egg-info") and not (Path(folder) / d).is_symlink())
        for name in sorted(files):
            if name.endswith(".py"):
                yield (Path(folder) / name).relative_to(root).as_posix()


def test_no_import_of_the_repository_goes_against_the_layers():
    plugin_modules = _plugin_modules(ROOT)
    files = list(_python_files(ROOT))
    layers = {rel: _layer(rel) for rel in files}
    # the walk sees every layer (an empty walk would pass anything)
    assert {"core", "filters", "app", "plugin"} <= set(layers.values()), sorted(set(layers.values()))
    assert "sectiontps/filters/base.py" not in layers  # the symlink: read once, as filters/
    bad = []
    for rel in files:
        source = (ROOT / rel).read_text(encoding="utf-8")
        bad += violations(source, rel, plugin_modules)
    assert not bad, "imports against the layers (core <- filters <- app, plugin):\n" + "\n".join(bad)


def test_the_static_check_sees_the_clis_lazy_relative_imports_of_the_filters():
    # sectiontps/app/cli.py imports the filters only inside functions, relatively
    # (``from ..filters.stack_files import read_stack``): the collector
    # must see those as sectiontps.filters.*, or the check above proves nothing.
    rel = "sectiontps/app/cli.py"
    names = {name for _, name in imports_of((ROOT / rel).read_text(encoding="utf-8"), rel)}
    assert "sectiontps.filters.stack_files.read_stack" in names
    # and its sibling of the application layer (``from .reconstruction import run_reconstruction``)
    assert "sectiontps.app.reconstruction.run_reconstruction" in names
    assert "pyvista" in names
    assert "sectiontps.registration" in names
    # and in the core, the same lines would be reported
    assert violations((ROOT / rel).read_text(encoding="utf-8"), "sectiontps/cli.py")


LAZY_PYVISTA = '''\
import numpy as np


def show(points):
    """A plot, for convenience."""
    import pyvista as pv

    return pv.PolyData(np.asarray(points))
'''


@pytest.mark.parametrize(
    ("rel", "source", "expected"),
    [
        pytest.param("sectiontps/contours.py", LAZY_PYVISTA,
                     ["sectiontps/contours.py:6: core imports pyvista"], id="core-lazy-pyvista"),
        pytest.param("sectiontps/io/series.py", "def f():\n    from ..filters.readers import read\n",
                     ["sectiontps/io/series.py:2: core imports sectiontps.filters.readers"],
                     id="core-relative-filters"),
        pytest.param("sectiontps/stack.py", "try:\n    from . import app\nexcept ImportError:\n    pass\n",
                     ["sectiontps/stack.py:2: core imports sectiontps.app"], id="core-from-dot-import-app"),
        pytest.param("sectiontps/loft.py",
                     "import importlib\n\n\ndef f():\n"
                     "    return importlib.import_module('vtkmodules.vtkCommonCore')\n",
                     ["sectiontps/loft.py:5: core imports vtkmodules.vtkCommonCore"],
                     id="core-import-module"),
        pytest.param("sectiontps/io/images.py", "def f():\n    import paraview.simple\n",
                     ["sectiontps/io/images.py:2: core imports paraview.simple"], id="core-paraview"),
        pytest.param("filters/stack.py", "def f():\n    from ..app.cli import main\n",
                     ["filters/stack.py:2: filters imports sectiontps.app.cli"], id="filters-relative-app"),
        pytest.param("filters/render.py", "def f():\n    import slicer\n",
                     ["filters/render.py:2: filters imports slicer"], id="filters-slicer"),
        pytest.param("filters/render.py", "from SectionTPSLib import logic\n",
                     ["filters/render.py:1: filters imports SectionTPSLib"], id="filters-plugin-code"),
        pytest.param("sectiontps/app/cli.py", "def f():\n    from paraview import simple\n",
                     ["sectiontps/app/cli.py:2: app imports paraview"], id="app-paraview"),
        pytest.param("bench/speed.py", "import slicer.util\n",
                     ["bench/speed.py:1: other imports slicer.util"], id="bench-slicer"),
        # allowed: the app imports the filters and pyvista, filters VTK, plugins anything
        pytest.param("sectiontps/app/cli.py",
                     "def f():\n    import pyvista\n    from ..filters import volume\n",
                     [], id="app-may-import-filters"),
        pytest.param("filters/base.py", "import vtk\nfrom ..stack import register_stack\n", [],
                     id="filters-may-import-vtk-and-core"),
        pytest.param("plugin/paraview/sectiontps_plugin.py",
                     "from paraview.util.vtkAlgorithm import smproxy\n",
                     [], id="plugin-may-import-paraview"),
        pytest.param("sectiontps/contours.py", "import numpy\nfrom .errors import RegistrationError\n", [],
                     id="core-numpy-and-itself"),
    ],
)
def test_the_static_check_reports_an_import_against_the_layers(rel, source, expected):
    found = violations(source, rel, ("SectionTPS", "SectionTPSLib", "plugin", "sectiontps_plugin"))
    assert [v.split(" (")[0] for v in found] == expected, found
