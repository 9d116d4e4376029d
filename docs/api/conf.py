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

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # the source tree, as `python -m pytest` from the root imports it
# Rendering examples offscreen: VTK asks for EGL at once when there is no display.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista  # noqa: E402
from pyvista.plotting.utilities.sphinx_gallery import Scraper  # noqa: E402

import sectiontps  # noqa: E402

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
# yields (RT01, YD01). The codes are numpydoc's (numpydoc.validate.ERROR_MSGS).
numpydoc_validation_checks = {"GL08", "PR01", "PR02", "RT01", "YD01"}
# A class that documents its fields as Attributes (a result: built by the package,
# read by the user) is not asked for a Parameters section of its constructor.
numpydoc_validation_overrides = {"PR01": [r"(?m)^\s*Attributes\n\s*-{10}"]}
# Objects not validated yet, each with the module it lives in: issue 14 (item 6)
# lists what their docstrings lack; other work is rewriting those modules now.
numpydoc_validation_exclude = {
    r"^sectiontps\.Registration$",  # sectiontps/registration.py
    r"^sectiontps\.stack\.",  # sectiontps/stack.py
    r"^sectiontps\.correspondence\.",  # sectiontps/correspondence.py
    r"^sectiontps\.flags\.Flag$",  # an Enum: its constructor is Enum's
    r"^sectiontps\.filters\.SectionAlgorithm\.",  # filters/base.py
    r"^sectiontps\.filters\.SectionRegistration\.",  # filters/registration.py
    r"^sectiontps\.filters\.StackRegistration\.",  # filters/stack.py
    r"^sectiontps\.filters\.LoftSections\.",  # filters/loft.py
}

templates_path: list[str] = []
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "auto_examples/*.zip"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"sectiontps {release}"
nitpicky = False
