"""Doctest collection of the package (``--doctest-modules`` over ``sectiontps/``).

The ``Examples`` sections of the package's docstrings run as tests with the
suite. Not collected for doctests:

- the scripts that build the bundled data (``data/make_*.py``, run by hand
  from their folder, they import each other by file name);
- where VTK is not installed (a core-only install, or a host Python without
  it), ``sectiontps.filters``: the VTK layer cannot be imported there.
"""

from __future__ import annotations

import importlib.util

collect_ignore_glob = ["sectiontps/data/make_*.py", "data/make_*.py"]

if importlib.util.find_spec("vtkmodules") is None:
    collect_ignore_glob += ["sectiontps/filters/*.py", "filters/*.py"]
