"""VTK algorithms of sectiontps (``VTKPythonAlgorithmBase`` subclasses).

Thin layers over the numerical core :mod:`sectiontps`: they convert VTK data
to numpy, call the core, and write VTK outputs. See
:mod:`sectiontps.filters.base` for the shared error, array and progress
handling.

- :class:`SectionRegistration`: two landmarked contours -> the aligned
  contour, a deformation glyph field, the parameters.
- :class:`StackRegistration`: an ordered stack of sections -> the aligned
  stack and a per-section table.
- :class:`LoftSections`: an aligned stack -> a closed surface.
- :class:`ResampleSections`: section images and an aligned stack -> one
  aligned image volume.
- :func:`register_sections`, :func:`reconstruct`, :func:`loft_sections`:
  the same for pyvista scripts.
- :func:`export_structures`, :func:`structure_colours`: a surface per
  structure for Blender and Amira, one colour per structure everywhere.
"""

from .base import FilterAborted, FilterError, SectionAlgorithm
from .export import export_structures, structure_colours
from .loft import LoftSections, LoftSectionsWarning, loft_sections
from .pair_picture import render_registration
from .registration import SectionRegistration, SectionRegistrationWarning, register_sections
from .resample import ResampleSections, ResampleSectionsWarning, resample_images
from .stack import StackRegistration, StackRegistrationWarning, reconstruct

__all__ = [
    "FilterAborted",
    "FilterError",
    "LoftSections",
    "LoftSectionsWarning",
    "ResampleSections",
    "ResampleSectionsWarning",
    "SectionAlgorithm",
    "SectionRegistration",
    "SectionRegistrationWarning",
    "StackRegistration",
    "StackRegistrationWarning",
    "export_structures",
    "loft_sections",
    "reconstruct",
    "register_sections",
    "render_registration",
    "resample_images",
    "structure_colours",
]
