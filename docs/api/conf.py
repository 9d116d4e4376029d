"""Sphinx configuration of the sectiontps API reference.

Build (warnings are errors, as in CI)::

    pip install ".[docs]"
    python -m sphinx -W -b html docs/api build/apidocs

The pages document the installed (or, run from the repository root, the
source) package: :mod:`sectiontps`, :mod:`sectiontps.io` and
:mod:`sectiontps.filters` (which needs VTK), from their numpydoc docstrings,
and a gallery: sphinx-gallery runs every script of the repository's
``examples/`` folder offscreen and puts its output and its pyvista (and
matplotlib) pictures in ``auto_examples/``. Set ``SECTIONTPS_GALLERY=0`` to
build the pages without running the examples (the gallery then shows their
code only).
"""

from __future__ import annotations

import inspect
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # the source tree, as `python -m pytest` from the root imports it
# Rendering examples offscreen: VTK asks for EGL at once when there is no display.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista  # noqa: E402
from pyvista.plotting.utilities.sphinx_gallery import Scraper  # noqa: E402
from sphinx.util import logging  # noqa: E402

import sectiontps  # noqa: E402

_LOGGER = logging.getLogger("sectiontps.docs")

# The examples render offscreen, and pyvista hands its plotters to the scraper.
pyvista.OFF_SCREEN = True
pyvista.BUILDING_GALLERY = True

project = "sectiontps"
author = "the sectiontps developers"
copyright = "2026, the sectiontps developers"
release = version = sectiontps.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

# The gallery: each ``examples/plot_*.py`` runs at build time (in the repository
# root's source tree, as above); pyvista's static scraper saves every open
# plotter as a PNG, matplotlib's every open figure. An example that raises fails
# the build (abort_on_example_error), as a warning would under -W.
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "image_scrapers": (Scraper(), "matplotlib"),
    "plot_gallery": os.environ.get("SECTIONTPS_GALLERY", "1") != "0",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "min_reported_time": 1,
    "reset_modules": ("matplotlib",),
}

# Every public name once, where its package exports it (``__all__``), in source order.
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": False}
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
# VTK's own (wrapped) methods of the filters are VTK's documentation, not ours.
autodoc_inherit_docstrings = False

numpydoc_show_class_members = False  # autodoc lists the members; no autosummary stubs
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = True

# Validation (warnings, so errors under -W) of every docstring the reference shows:
# no public object without a docstring (GL08), every parameter documented and none
# that does not exist (PR01, PR02), a Returns or Yields section for what returns or
# yields (RT01, YD01), known sections in numpydoc's order (GL06, GL07), "name : type"
# spaced (PR10). The codes are numpydoc's (numpydoc.validate.ERROR_MSGS). Not yet:
# PR03 (parameters in signature order), which sectiontps.register fails.
numpydoc_validation_checks = {"GL06", "GL07", "GL08", "PR01", "PR02", "PR10", "RT01", "YD01"}
# A class that documents its fields as Attributes (a result: built by the package,
# read by the user) is not asked for a Parameters section of its constructor.
numpydoc_validation_overrides = {"PR01": [r"(?m)^\s*Attributes\n\s*-{10}"]}
# Objects not validated yet, each with the module it lives in: issue 14 (item 6)
# lists what their docstrings lack; other work is rewriting those modules now.
numpydoc_validation_exclude = {
    r"^sectiontps\.Registration$",  # sectiontps/registration.py
    r"^sectiontps\.flags\.Flag$",  # an Enum: its constructor is Enum's
    r"^sectiontps\.filters\.SectionAlgorithm\.",  # filters/base.py
    r"^sectiontps\.filters\.SectionRegistration\.",  # filters/registration.py
    r"^sectiontps\.filters\.StackRegistration\.",  # filters/stack.py
    r"^sectiontps\.filters\.LoftSections\.",  # filters/loft.py
    # The options model (issue 14, item 1) is changing these signatures now: their new
    # ``**renamed`` (old spellings, refused naming the new ones) is not documented yet.
    r"^sectiontps\.register$",  # sectiontps/registration.py
    r"^sectiontps\.filters\.(register_sections|reconstruct|loft_sections)$",  # filters/*.py
}

templates_path: list[str] = []
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "auto_examples/*.zip"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"sectiontps {release}"
nitpicky = False


# ---- every function, class and method shown has an Examples section ------------------------
# numpydoc's EX01 would also ask it of properties, constants, exceptions and enum members;
# this asks it of what a user calls. The examples run as doctests (pytest
# --doctest-modules). VTK property accessors (SetX/GetX) are shown by their class's
# example; the objects excluded from validation above are excluded here too, and the
# methods of sectiontps.Registration (sectiontps/registration.py, being rewritten).
_EXAMPLES_HEADING = re.compile(r"(?m)^\s*Examples\n\s*-{8}")
_VTK_ACCESSOR = re.compile(r"\.(Set|Get)[A-Z]\w*$")
_NO_EXAMPLES_YET = re.compile("|".join([*numpydoc_validation_exclude, r"^sectiontps\.Registration\."]))


def _require_examples(app, what, name, obj, options, lines):
    """Warn (an error under -W) about a public callable without an Examples section."""
    if what not in ("function", "class", "method") or name.split(".")[-1].startswith("_"):
        return
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return
    if _VTK_ACCESSOR.search(name) or _NO_EXAMPLES_YET.search(name):
        return
    if not _EXAMPLES_HEADING.search(inspect.getdoc(obj) or ""):
        try:
            where = inspect.getsourcefile(obj)
        except TypeError:
            where = None
        _LOGGER.warning("%s %s has no Examples section", what, name, location=where)


# ---- no public callable left out for want of a docstring ---------------------------------
# autodoc shows documented members only, so numpydoc's GL08 never sees a public function,
# class or method without a docstring: it would just be missing from the reference. VTK's
# pipeline overrides (RequestData, FillInputPortInformation, ...) and property accessors
# (SetX/GetX/XOn/XOff, described in their class's docstring) are VTK's interface.
_VTK_INTERFACE = re.compile(r"^(Set|Get|Request|Fill|Process)[A-Z]\w*$|^[A-Z]\w*(On|Off)$")


def _require_docstring(app, what, name, obj, skip, options):
    """Warn about a public callable that autodoc skips because it has no docstring."""
    public = not name.startswith("_") and not _VTK_INTERFACE.match(name)
    callable_kind = inspect.isfunction(obj) or inspect.isclass(obj) or inspect.ismethod(obj)
    if skip and public and callable_kind and not (getattr(obj, "__doc__", None) or "").strip():
        _LOGGER.warning("%s, a member of a %s, has no docstring (so it is not in the reference)",
                        name, what, location=getattr(obj, "__module__", None))


def setup(app):
    """Register the Examples and docstring checks before numpydoc rewrites the docstrings."""
    app.connect("autodoc-process-docstring", _require_examples, priority=100)
    app.connect("autodoc-skip-member", _require_docstring)
