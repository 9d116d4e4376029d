"""The application layer: the command line and its file-to-file pipelines.

The top of the stack, and the only part of the ``sectiontps`` package that may
import the VTK filters (:mod:`sectiontps.filters`), pyvista and VTK: it reads
files, runs the filters and writes aligned sections, surfaces, tables and
pictures (:mod:`sectiontps.app.cli`, the ``sectiontps`` command;
:mod:`sectiontps.app.reconstruction`, the whole job behind ``sectiontps
reconstruct`` and the demo's scoring). Dependencies
point one way, core <- filters <- app: no module of the numerical core
(``sectiontps/*.py``, :mod:`sectiontps.io`) imports this package, and
``tests/core/test_layers.py`` checks it statically, lazy imports included.

Importing this package imports nothing: the command line is
:mod:`sectiontps.app.cli` (``python -m sectiontps.app.cli`` runs it).
"""
