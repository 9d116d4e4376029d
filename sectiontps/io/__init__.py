"""File exchange: RECONSTRUCT and PyReconstruct series, Slicer landmarks, ITK.

Core layer: standard library and numpy only (no VTK, no SimpleITK).

- :func:`read_reconstruct_series`: RECONSTRUCT XML (``.ser`` + ``NAME.N``).
- :func:`read_pyreconstruct`, :func:`read_transform_list`: PyReconstruct
  (both ``.jser`` layouts, every named alignment).
- :class:`Series`, :class:`Section`, :class:`Trace`: what they return
  (traces in each section's image frame, ``Section.transform`` the stored
  alignment image -> section, ``Section.alignments`` all named ones,
  ``Series.with_alignment(name)`` to switch).
- :func:`write_pyreconstruct`, :func:`write_reconstruct_series`: the
  alignment written back into a copy of the user's series.
- :func:`read_landmarks`, :func:`write_landmarks`, :func:`pair_landmarks`:
  Slicer ``.mrk.json`` / ``.fcsv`` point lists (RAS).
- :func:`write_itk_transform`, :func:`write_displacement_field`,
  :func:`write_registration` and readers: ITK ``.tfm`` and MetaImage ``.mha``.
- :func:`read_image_folder`, :func:`read_series_images`, :func:`write_volume`,
  :class:`NrrdSlabWriter`: section images in, aligned volumes out
  (:mod:`sectiontps.io.images`).
"""

from .images import (
    ImageFile,
    NrrdSlabWriter,
    read_folder_sidecar,
    read_image,
    read_image_folder,
    read_series_images,
    write_volume,
)
from .itk import (
    displacement_grid,
    read_displacement_field,
    read_itk_transform,
    write_displacement_field,
    write_itk_transform,
    write_registration,
)
from .markups import pair_landmarks, read_landmarks, write_landmarks
from .pyreconstruct import read_pyreconstruct, read_transform_list
from .reconstruct import read_reconstruct_series
from .series import PolynomialTransform, Section, Series, SeriesWarning, Trace
from .writers import write_pyreconstruct, write_reconstruct_series

__all__ = [
    "ImageFile",
    "NrrdSlabWriter",
    "PolynomialTransform",
    "Section",
    "Series",
    "SeriesWarning",
    "Trace",
    "displacement_grid",
    "pair_landmarks",
    "read_displacement_field",
    "read_folder_sidecar",
    "read_image",
    "read_image_folder",
    "read_itk_transform",
    "read_landmarks",
    "read_pyreconstruct",
    "read_reconstruct_series",
    "read_series_images",
    "read_transform_list",
    "write_displacement_field",
    "write_itk_transform",
    "write_landmarks",
    "write_pyreconstruct",
    "write_reconstruct_series",
    "write_registration",
    "write_volume",
]
