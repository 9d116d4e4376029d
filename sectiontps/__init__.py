"""sectiontps: put serial sections back together.

Registration of consecutive sections with the similarity-constrained
thin-plate spline of Castanho & Tozzi (1997), which separates the rigid
acquisition misalignment from the natural deformation of each section, and
reconstruction of the aligned stack into a 3D surface.

This package is the numerical core (numpy and scipy only). The VTK filters
are in :mod:`sectiontps.filters`, the command line in :mod:`sectiontps.app.cli`.
"""

from .contours import arc_length, area_centroid, orientation, resample, signed_area
from .errors import RegistrationError
from .registration import (
    ANISOTROPY_WARNING,
    METHODS,
    Registration,
    anisotropy,
    register,
    register_procrustes,
)
from .rigid import RigidTransform, SimilarityTransform
from .tps import ThinPlateSpline, fit_tps

__version__ = "0.1.0"

__all__ = [
    "ANISOTROPY_WARNING",
    "METHODS",
    "Registration",
    "RegistrationError",
    "RigidTransform",
    "SimilarityTransform",
    "ThinPlateSpline",
    "anisotropy",
    "arc_length",
    "area_centroid",
    "fit_tps",
    "orientation",
    "register",
    "register_procrustes",
    "resample",
    "signed_area",
]
