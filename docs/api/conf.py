"""Sphinx configuration of the sectiontps API reference.

Build (warnings are errors, as in CI)::

    pip install ".[docs]"
    python -m sphinx -W -b html docs/api build/apidocs

The pages document the installed (or, run from the repository root, the
source) package: :mod:`sectiontps`, :mod:`sectiontps.io` and
:mod:`sectiontps.filters` (which needs VTK), from their numpydoc docstrings.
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

import sectiontps  # noqa: E402

project = "sectiontps"
author = "the sectiontps developers"
copyright = "2026, the sectiontps developers"
release = version = sectiontps.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
]

# Every public name once, where its package exports it (``__all__``), in source order.
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": False}
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
# VTK's own (wrapped) methods of the filters are VTK's documentation, not ours.
autodoc_inherit_docstrings = False

numpydoc_show_class_members = False  # autodoc lists the members; no autosummary stubs
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = True

templates_path: list[str] = []
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"sectiontps {release}"
nitpicky = False
