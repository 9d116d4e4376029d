"""Packaging for sectiontps: one distribution, three import packages.

``sectiontps`` is the numerical core (numpy and scipy only), with the command
line in its application subpackage ``sectiontps.app``; ``sectiontps.filters``
(the VTK algorithms) lives in ``filters/`` and ``sectiontps.data`` (the bundled
sample sections) in ``data/``. The links
``sectiontps/filters`` and ``sectiontps/data`` point at those folders, so that
the source tree imports as the installed package does: run from the repository
root (``python -m pytest``, a script saved there), ``import sectiontps`` finds
the source folder first, and without the links it would have no ``filters`` or
``data``.
"""

from pathlib import Path

from setuptools import setup

setup(
    name="sectiontps",
    version="0.1.0",
    description=(
        "Serial-section registration with a similarity-constrained thin-plate "
        "spline (Castanho & Tozzi 1997) and 3D reconstruction for VTK, "
        "ParaView, 3D Slicer and pyvista"
    ),
    long_description=Path(__file__).with_name("README.md").read_text(encoding="utf-8"),
    long_description_content_type="text/markdown",
    license="BSD-3-Clause",
    python_requires=">=3.10",
    packages=["sectiontps", "sectiontps.io", "sectiontps.app", "sectiontps.filters", "sectiontps.data"],
    package_dir={"sectiontps.filters": "filters", "sectiontps.data": "data"},
    package_data={"sectiontps.data": ["*.vtp", "*.vtm", "*.json", "*.csv", "*.md", "*/*.vtp",
                                      "demo_images/*.md", "demo_images/*/*.png", "demo_images/*/*.json"]},
    install_requires=["numpy>=1.24", "scipy>=1.10", "threadpoolctl>=3.1"],
    extras_require={
        # ParaView and Slicer ship their own VTK: never pip-install vtk into them.
        "vtk": ["vtk>=9.2", "pyvista>=0.42", "matplotlib>=3.6", "tqdm>=4.60"],
        "fast": ["numba>=0.58"],
        "test": ["pytest>=7", "hypothesis>=6.70", "SimpleITK>=2.2", "ruff>=0.4", "distributed>=2023.1",
                 "pynrrd>=1.0", "tifffile>=2023.1"],
        # section images: TIFF, PNG/JPEG fallback reader, NIfTI/MetaImage volumes
        "images": ["tifffile>=2023.1", "imageio>=2.30", "SimpleITK>=2.2"],
        # the API reference and its gallery (examples/, run offscreen with pyvista):
        # python -m sphinx -W -b html docs/api build/apidocs
        "docs": ["sphinx>=7", "numpydoc>=1.6", "sphinx-gallery>=0.16", "vtk>=9.2", "pyvista>=0.42",
                 "matplotlib>=3.6"],
    },
    entry_points={"console_scripts": ["sectiontps=sectiontps.app.cli:main"]},
)
