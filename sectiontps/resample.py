"""Resample section images with their alignments into one aligned 3D volume.

The image half of a reconstruction: every section's image (grey or RGB, any
dtype) is pulled through its 2D affine alignment (image frame -> aligned
frame) onto one output grid, one section at a time, so memory is bounded by
one output slice plus one section image when the volume is written slab by
slab (:class:`sectiontps.io.images.NrrdSlabWriter`, a zarr array, a
``numpy.memmap``: anything that takes ``out[k] = slice``).

Conventions
-----------
Pixel centres (as VTK and ITK): pixel ``(col, row)`` of an image is the
point ``origin + (col * spacing_x, row * spacing_y)`` of its section's image
frame, and it covers half a pixel on either side. A point of the aligned
frame that lands inside that covered area takes an interpolated value (in
the outer half pixel the edge pixels are repeated, as ITK's
``LinearInterpolateImageFunction`` does); anywhere else it takes the
background. Output voxel ``(i, j, k)`` (array index ``[k, j, i]``) is the
point ``grid.origin + (i, j, k) * grid.spacing``; slice ``k`` holds the
section whose z is nearest to ``origin_z + k * spacing_z``.

Interpolation: ``"linear"`` (bilinear) for intensities, ``"nearest"`` for
label images (values are never blended), ``"cubic"`` (Keys' cubic
convolution, a = -1/2, clipped to the dtype's range for integers). Integer
results are rounded to the nearest integer.

The deformation path (``transform="deformation"`` with a registered stack,
:func:`stack_transforms`): each section is also pulled through the pairwise
splines beyond their rigid steps, composed towards the reference
(:class:`StackDeformation`, fixed -> moving as ``docs/method.md`` ("Names and
directions") defines the direction: the reference frame's point goes through every spline of the
chain to the section's own frame), so that its bending is undone too. The
composed map is evaluated exactly on a lattice every :data:`WARP_STEP`
output pixels, bilinearly between its nodes, and every spline once per
lattice however deep the chain (each section's values are its next
neighbour's starting points).

The kernels run compiled with numba when it is installed (rows in parallel,
source coordinates affine in the column index: one multiply-add per pixel
instead of a matrix product), else with numpy on blocks of rows.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .contours import numbered

__all__ = [
    "INTERPOLATIONS",
    "MEMORY_BUDGET",
    "TRANSFORMS",
    "WARP_STEP",
    "ResampleWarning",
    "ResampledStack",
    "SectionImage",
    "SectionWarp",
    "StackDeformation",
    "VolumeGrid",
    "covering_grid",
    "decompression_matrix",
    "pair_spline",
    "resample_section",
    "resample_sections",
    "spline_from_array",
    "spline_to_array",
    "stack_transforms",
]

#: Interpolation methods of :func:`resample_section`.
INTERPOLATIONS = ("linear", "nearest", "cubic")

#: Default bound, in bytes, on what :func:`resample_sections` keeps in memory.
MEMORY_BUDGET = 4 * 2**30

#: What a registered stack's images are pulled through (:func:`stack_transforms`): ``"rigid"``,
#: each section's rigid alignment; ``"deformation"``, also the pairwise splines beyond their rigid
#: steps, composed towards the reference, so that a section's bending is undone too.
TRANSFORMS = ("rigid", "deformation")

#: Output pixels between the nodes of the lattice on which a nonlinear pull (the composed
#: splines) is evaluated exactly; between the nodes it is interpolated bilinearly. A nearly
#: interpolating spline bends sharply near its landmarks: on a 200 x 160 section bent by a known
#: spline (tests/images) the lattice moved the median source position by 0.013 pixel and the
#: worst by 0.9 pixel at 8 (1.9 at 16), and the label Dice was that of the exact pull.
WARP_STEP = 8

#: Newton steps that invert a warp (aligned frame -> image frame) for :meth:`SectionWarp.to_section`.
INVERSE_ITERATIONS = 30


class ResampleWarning(UserWarning):
    """A section was resampled with a problem: no image, or an image that misses its contours."""


@dataclass(frozen=True)
class SectionImage:
    """One section's image and where its pixels lie in the section's image frame.

    Parameters
    ----------
    pixels : ndarray
        ``(rows, cols)`` grey or ``(rows, cols, channels)`` (RGB, RGBA), any
        numeric dtype.
    spacing : (float, float), default: (1.0, 1.0)
        Length of a pixel step along columns (x) and rows (y); a negative
        y spacing means rows run downwards (RECONSTRUCT's images, y up).
    origin : (float, float), default: (0.0, 0.0)
        Image-frame position of the centre of pixel ``(0, 0)``.

    Examples
    --------
    >>> image = SectionImage(np.zeros((4, 6), np.uint8), spacing=(0.5, 0.5))
    >>> image.shape, image.channels, image.extent()
    ((4, 6), 1, (-0.25, 2.75, -0.25, 1.75))
    """

    pixels: np.ndarray
    spacing: tuple[float, float] = (1.0, 1.0)
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        pixels = np.asarray(self.pixels)
        if pixels.ndim not in (2, 3) or pixels.shape[0] < 1 or pixels.shape[1] < 1:
            msg = f"pixels must have shape (rows, cols) or (rows, cols, channels), got {pixels.shape}"
            raise ValueError(msg)
        if pixels.dtype.kind not in "uifb":
            msg = f"pixels must be numeric, got dtype {pixels.dtype}"
            raise TypeError(msg)
        object.__setattr__(self, "pixels", pixels)
        object.__setattr__(self, "spacing", _pair("spacing", self.spacing, nonzero=True))
        object.__setattr__(self, "origin", _pair("origin", self.origin))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.pixels.shape[:2]

    @property
    def channels(self) -> int:
        """1 for grey images, else the length of the last axis."""
        return 1 if self.pixels.ndim == 2 else self.pixels.shape[2]

    @property
    def dtype(self) -> np.dtype:
        """The pixels' dtype."""
        return self.pixels.dtype

    def load(self) -> SectionImage:
        """This image (the lazy images of :mod:`sectiontps.io.images` read their file here).

        Returns
        -------
        SectionImage
            ``self``.

        Examples
        --------
        >>> image = SectionImage(np.zeros((2, 3), np.uint8))
        >>> image.load() is image
        True
        """
        return self

    def extent(self) -> tuple[float, float, float, float]:
        """The area the pixels cover, in the image frame.

        Returns
        -------
        (float, float, float, float)
            ``(xmin, xmax, ymin, ymax)``, half a pixel beyond the outer
            pixels' centres.

        Examples
        --------
        >>> SectionImage(np.zeros((2, 3), np.uint8), origin=(10.0, 0.0)).extent()
        (9.5, 12.5, -0.5, 1.5)
        """
        return image_extent(self)

    def index_matrix(self) -> np.ndarray:
        """The map from pixel indices to the image frame.

        Returns
        -------
        (3, 3) ndarray
            ``(col, row, 1)`` -> ``(x, y, 1)``.

        Examples
        --------
        >>> SectionImage(np.zeros((2, 3), np.uint8), spacing=(0.5, 2.0), origin=(1.0, 0.0)).index_matrix()
        array([[0.5, 0. , 1. ],
               [0. , 2. , 0. ],
               [0. , 0. , 1. ]])
        """
        return _index_matrix(self)


def _index_matrix(image) -> np.ndarray:
    (sx, sy), (ox, oy) = image.spacing, image.origin
    return np.array([[sx, 0.0, ox], [0.0, sy, oy], [0.0, 0.0, 1.0]])


def image_extent(image) -> tuple[float, float, float, float]:
    """``(xmin, xmax, ymin, ymax)`` covered by `image` (a :class:`SectionImage` or lazy image)."""
    rows, cols = image.shape
    corners = _index_matrix(image) @ np.array([[-0.5, cols - 0.5, -0.5, cols - 0.5],
                                               [-0.5, -0.5, rows - 0.5, rows - 0.5],
                                               [1.0, 1.0, 1.0, 1.0]])
    return (float(corners[0].min()), float(corners[0].max()),
            float(corners[1].min()), float(corners[1].max()))


@dataclass(frozen=True)
class VolumeGrid:
    """The output volume's lattice: voxel ``(i, j, k)`` at ``origin + (i, j, k) * spacing``.

    Parameters
    ----------
    origin : (float, float, float)
    spacing : (float, float, float)
        Pixel size in x and y, section spacing in z (all > 0).
    shape : (int, int, int)
        ``(nz, ny, nx)``, the numpy shape of the volume (channels apart).

    Examples
    --------
    >>> grid = VolumeGrid((0.0, 0.0, 0.0), (0.5, 0.5, 2.0), (3, 100, 200))
    >>> grid.nbytes(np.uint8, channels=3), grid.bounds()
    (180000, (0.0, 99.5, 0.0, 49.5, 0.0, 4.0))
    """

    origin: tuple[float, float, float]
    spacing: tuple[float, float, float]
    shape: tuple[int, int, int]

    def __post_init__(self):
        origin = tuple(float(v) for v in np.ravel(self.origin))
        spacing = tuple(float(v) for v in np.ravel(self.spacing))
        shape = tuple(int(v) for v in np.ravel(self.shape))
        if len(origin) != 3 or not all(map(math.isfinite, origin)):
            msg = f"origin must be 3 finite numbers, got {self.origin!r}"
            raise ValueError(msg)
        if len(spacing) != 3 or not all(math.isfinite(s) and s > 0 for s in spacing):
            msg = f"spacing must be 3 finite numbers > 0, got {self.spacing!r}"
            raise ValueError(msg)
        if len(shape) != 3 or min(shape) < 1:
            msg = f"shape must be 3 integers >= 1 (nz, ny, nx), got {self.shape!r}"
            raise ValueError(msg)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "shape", shape)

    def nbytes(self, dtype, channels: int = 1) -> int:
        """The size of the whole volume in memory.

        Parameters
        ----------
        dtype : numpy dtype
            The voxels' type.
        channels : int, default: 1
            Values per voxel (3 for RGB).

        Returns
        -------
        int
            Bytes.

        Examples
        --------
        >>> VolumeGrid((0, 0, 0), (1, 1, 1), (2, 3, 4)).nbytes(np.float32)
        96
        """
        return math.prod(self.shape) * channels * np.dtype(dtype).itemsize

    def bounds(self) -> tuple[float, ...]:
        """The extent of the voxel centres, as VTK reports an image's bounds.

        Returns
        -------
        tuple of float
            ``(xmin, xmax, ymin, ymax, zmin, zmax)``.

        Examples
        --------
        >>> VolumeGrid((0, 0, 10), (0.5, 0.5, 3), (2, 3, 4)).bounds()
        (0.0, 1.5, 0.0, 1.0, 10.0, 13.0)
        """
        ends = [o + (n - 1) * s for o, s, n in zip(self.origin, self.spacing, self.shape[::-1], strict=True)]
        return (self.origin[0], ends[0], self.origin[1], ends[1], self.origin[2], ends[2])

    def z(self, k: int) -> float:
        """The z of a slice.

        Parameters
        ----------
        k : int
            The slice's index.

        Returns
        -------
        float

        Examples
        --------
        >>> VolumeGrid((0, 0, 10), (0.5, 0.5, 3), (2, 3, 4)).z(1)
        13.0
        """
        return self.origin[2] + k * self.spacing[2]

    def index_matrix(self) -> np.ndarray:
        """The map from in-plane voxel indices to the aligned frame.

        Returns
        -------
        (3, 3) ndarray
            ``(i, j, 1)`` -> ``(x, y, 1)``.

        Examples
        --------
        >>> VolumeGrid((-1, 2, 0), (0.5, 0.5, 3), (2, 3, 4)).index_matrix() @ [2, 1, 1]
        array([0. , 2.5, 1. ])
        """
        return np.array([[self.spacing[0], 0.0, self.origin[0]],
                         [0.0, self.spacing[1], self.origin[1]], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ResampledStack:
    """What :func:`resample_sections` made.

    Attributes
    ----------
    volume : ndarray or the `out` given
        ``(nz, ny, nx)`` or ``(nz, ny, nx, channels)``.
    grid : VolumeGrid
    slices : tuple of int
        The slice of each section (-1: outside the grid, skipped).
    missing : tuple of int
        Sections without an image (their slice holds the background).
    uncovered : tuple of int
        Sections whose image does not cover their contours.
    warnings : tuple of str
        The messages of the :class:`ResampleWarning` issued.

    Examples
    --------
    >>> images = [SectionImage(np.full((4, 5), 7, np.uint8)), None]  # the second section has no image
    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore", ResampleWarning)
    ...     stack = resample_sections(images, [np.eye(3), np.eye(3)])
    >>> stack.volume.shape, stack.slices, stack.missing
    ((2, 4, 5), (0, 1), (1,))
    """

    volume: object
    grid: VolumeGrid
    slices: tuple[int, ...]
    missing: tuple[int, ...] = ()
    uncovered: tuple[int, ...] = ()
    warnings: tuple[str, ...] = field(default=())


def _pair(name: str, value, *, nonzero: bool = False) -> tuple[float, float]:
    values = np.asarray(value, dtype=float).ravel()
    if values.size != 2 or not np.all(np.isfinite(values)) or (nonzero and np.any(values == 0)):
        kind = "non-zero finite" if nonzero else "finite"
        msg = f"{name} must be 2 {kind} numbers, got {value!r}"
        raise ValueError(msg)
    return (float(values[0]), float(values[1]))


def _affine(matrix, what: str) -> np.ndarray:
    m = np.asarray(matrix, dtype=float)
    if m.shape == (4, 4):  # VTK's 4x4 of an in-plane map (AlignedMatrix)
        m = m[np.ix_([0, 1, 3], [0, 1, 3])]
    if m.shape == (2, 3):
        m = np.vstack([m, [0.0, 0.0, 1.0]])
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        msg = f"{what} must be a finite 3x3 (or 2x3, 4x4) affine matrix, got shape {m.shape}"
        raise ValueError(msg)
    if not np.allclose(m[2], [0.0, 0.0, 1.0]) or abs(np.linalg.det(m[:2, :2])) < 1e-300:
        msg = f"{what} must be an invertible affine matrix (last row 0, 0, 1), got {m.tolist()}"
        raise ValueError(msg)
    return m


def _interpolation(value) -> str:
    if value not in INTERPOLATIONS:
        msg = f"interpolation must be one of {', '.join(map(repr, INTERPOLATIONS))}, got {value!r}"
        raise ValueError(msg)
    return value


# ---- one section ------------------------------------------------------------------------


def resample_section(pixels, matrix, shape, *, interpolation: str = "linear", background=0,
                     out=None, engine: str = "auto") -> np.ndarray:
    """Resample one image onto an output lattice through an affine map of indices.

    Parameters
    ----------
    pixels : (rows, cols) or (rows, cols, channels) array_like
        The source image, any numeric dtype.
    matrix : (3, 3) or (2, 3) array_like of float
        Output index ``(col, row, 1)`` -> source index ``(col, row, 1)``
        (pixel centres at integer indices; the pull direction, as
        ``scipy.ndimage.affine_transform`` but with x first).
    shape : (int, int)
        ``(rows, cols)`` of the output.
    interpolation : {"linear", "nearest", "cubic"}, default: "linear"
    background : number or sequence, default: 0
        Value outside the source's pixels (one per channel, or one for all).
    out : ndarray, optional
        Written in place: ``shape`` (+ channels), the source's dtype.
    engine : {"auto", "numba", "numpy"}, default: "auto"
        numba when installed (``"auto"``), or the numpy fallback.

    Returns
    -------
    ndarray
        ``shape`` (+ channels), the source's dtype; integer results rounded.

    Examples
    --------
    Shift a ramp by half a pixel to the right (the output pulls from x - 0.5;
    the image covers half a pixel beyond its last pixel centre):

    >>> ramp = np.array([[0, 10, 20, 30]], dtype=np.uint8)
    >>> resample_section(ramp, [[1, 0, -0.5], [0, 1, 0], [0, 0, 1]], (1, 6))
    array([[ 0,  5, 15, 25, 30,  0]], dtype=uint8)
    >>> resample_section(ramp, np.eye(3), (1, 4), interpolation="cubic").tolist()
    [[0, 10, 20, 30]]
    """
    source = np.asarray(pixels)
    if source.ndim not in (2, 3):
        msg = f"pixels must have shape (rows, cols) or (rows, cols, channels), got {source.shape}"
        raise ValueError(msg)
    grey = source.ndim == 2
    src = source[:, :, None] if grey else source
    channels = src.shape[2]
    rows, cols = (int(v) for v in shape)
    m = _affine(matrix, "matrix")[:2].copy()
    bg = _background(background, channels)
    kind = _interpolation(interpolation)
    if out is None:
        out = np.empty((rows, cols, channels), dtype=source.dtype)
        result = out[:, :, 0] if grey else out
    else:
        want = (rows, cols) if grey else (rows, cols, channels)
        if out.shape != want or out.dtype != source.dtype:
            msg = f"out must have shape {want} and dtype {source.dtype}, got {out.shape} {out.dtype}"
            raise ValueError(msg)
        result = out
        out = out[:, :, None] if grey else out
    bounds = _dtype_range(source.dtype)
    if _use_numba(engine):
        kernel = _numba_kernels()[kind]
        for k in range(channels):  # one plane at a time: the same code for grey and RGB
            kernel(src[:, :, k], m, out[:, :, k], bg[k], bounds[0], bounds[1], bounds[2])
    else:
        _numpy_kernel(src, m, out, bg, kind, bounds)
    return result


# ---- a stack ------------------------------------------------------------------------------


def _check_transforms(transforms, count: int) -> list:
    """Matrices as 3x3 arrays; a map with ``to_section``/``to_image`` (an exact, nonlinear one) kept."""
    transforms = list(transforms)
    if len(transforms) != count:
        msg = f"transforms: got {len(transforms)} for {count} sections; give one per section"
        raise ValueError(msg)
    checked = []
    for k, t in enumerate(transforms):
        if hasattr(t, "to_section") and hasattr(t, "to_image"):
            # a series' section: its matrix when that is exact (no polynomial), else the map itself
            exact = getattr(t, "polynomial", "unknown") is None and hasattr(t, "transform")
            checked.append(_affine(t.transform, f"transforms[{k}].transform") if exact else t)
        else:
            checked.append(_affine(t, f"transforms[{k}]"))
    return checked


def _aligned_corners(image, transform) -> np.ndarray:
    """The aligned-frame outline of the area `image` covers (its edges sampled for a nonlinear map)."""
    x0, x1, y0, y1 = image_extent(image)
    if isinstance(transform, np.ndarray):
        square = np.array([[x0, x1, x0, x1], [y0, y0, y1, y1], [1, 1, 1, 1]])
        return (transform @ square)[:2].T
    t = np.linspace(0.0, 1.0, 33)
    edges = np.vstack([np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y)]) for y in (y0, y1)]
                      + [np.column_stack([np.full_like(t, x), y0 + (y1 - y0) * t]) for x in (x0, x1)])
    return np.asarray(transform.to_section(edges), dtype=float)


def _pixel_size(images, pixel_size) -> tuple[float, float]:
    if pixel_size is not None:
        size = _pair("pixel_size", np.broadcast_to(np.asarray(pixel_size, dtype=float).ravel(), (2,))
                     if np.size(pixel_size) == 1 else pixel_size, nonzero=True)
        if min(size) <= 0:
            msg = f"pixel_size must be > 0, got {pixel_size!r}"
            raise ValueError(msg)
        return size
    sizes = {}
    for k, image in enumerate(images):
        if image is not None:
            sizes.setdefault(tuple(abs(v) for v in image.spacing), []).append(k)
    if not sizes:
        msg = "no section has an image: nothing to resample"
        raise ValueError(msg)
    if len(sizes) > 1:
        shown = "; ".join(f"{size[0]:g} x {size[1]:g} ({numbered('section', ks)})"
                          for size, ks in sizes.items())
        msg = f"the images have different pixel sizes: {shown}; state the output pixel_size"
        raise ValueError(msg)
    return next(iter(sizes))


def _section_spacing(z: np.ndarray, section_spacing) -> float:
    if section_spacing is not None:
        if not (math.isfinite(section_spacing) and section_spacing > 0):
            msg = f"section_spacing must be a finite number > 0, got {section_spacing!r}"
            raise ValueError(msg)
        return float(section_spacing)
    steps = np.diff(np.sort(z))
    steps = steps[steps > 1e-9 * max(1.0, float(np.abs(z).max()))]
    return float(np.median(steps)) if steps.size else 1.0


#: Steps along one axis beyond which a lattice is refused before its size is
#: computed (a pixel size in other units than the images'): far beyond what any
#: memory budget holds, yet far from where the arithmetic overflows.
MAX_GRID_STEPS = 1e12


def covering_grid(images, transforms, z, *, pixel_size=None, section_spacing=None,
                  box=None) -> VolumeGrid:
    """The output lattice that covers every aligned section image (or a given box).

    Parameters
    ----------
    images : sequence of SectionImage, lazy image or None
        One per section (None: no image); only their shapes, spacings and
        origins are read.
    transforms : sequence of (3, 3) array_like or Section
        Per section: image frame -> aligned frame (2x3 and VTK's 4x4 too), or
        a map with ``to_section`` and ``to_image`` (see :func:`resample_sections`).
    z : sequence of float
        The sections' positions along the cutting axis.
    pixel_size : float or (float, float), optional
        Output pixel size in x and y; by default the images' own, which must
        then all be the same.
    section_spacing : float, optional
        Output z spacing; by default the median step between the sections.
    box : (xmin, xmax, ymin, ymax) or (xmin, xmax, ymin, ymax, zmin, zmax), optional
        The region of the aligned frame to cover instead (voxel centres from
        the minimum corner on).

    Returns
    -------
    VolumeGrid

    Raises
    ------
    ValueError
        Images of different pixel sizes without `pixel_size` (naming the sizes
        and their sections), no image at all, a bad box.

    Examples
    --------
    Two 100 x 200 images of 0.5 units per pixel, the second turned 90 degrees
    about the origin, 2 units apart:

    >>> image = SectionImage(np.zeros((100, 200), np.uint8), spacing=(0.5, 0.5))
    >>> turn = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    >>> grid = covering_grid([image, image], [np.eye(3), turn], [0.0, 2.0])
    >>> grid.shape, grid.origin, grid.spacing
    ((2, 200, 299), (-49.5, 0.0, 0.0), (0.5, 0.5, 2.0))
    """
    images = list(images)
    matrices = _check_transforms(transforms, len(images))
    z = np.asarray(z, dtype=float).ravel()
    if z.size != len(images) or not np.all(np.isfinite(z)):
        msg = f"z must hold one finite position per section ({len(images)}), got {z.size} values"
        raise ValueError(msg)
    size = _pixel_size(images, pixel_size)
    dz = _section_spacing(z, section_spacing)
    if box is not None:
        box = np.asarray(box, dtype=float).ravel()
        if box.size not in (4, 6) or not np.all(np.isfinite(box)) or np.any(box[1::2] < box[::2]):
            msg = f"box must be (xmin, xmax, ymin, ymax[, zmin, zmax]) with min <= max, got {box.tolist()}"
            raise ValueError(msg)
        lo, hi = box[0:4:2], box[1:4:2]
        zlo, zhi = (box[4], box[5]) if box.size == 6 else (z.min(), z.max())
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            corners = [_aligned_corners(image, matrix)
                       for image, matrix in zip(images, matrices, strict=True) if image is not None]
        if not corners:
            msg = "no section has an image: nothing to resample"
            raise ValueError(msg)
        points = np.vstack(corners)
        # the first and last voxel centres half a pixel inside the covered area
        if not np.all(np.isfinite(points)):
            msg = (f"the images' extent at pixel size {size[0]:g} x {size[1]:g} is beyond the float "
                   "range: is the pixel size in the images' units?")
            raise ValueError(msg)
        lo, hi = points.min(axis=0) + 0.5 * np.asarray(size), points.max(axis=0) - 0.5 * np.asarray(size)
        hi = np.maximum(hi, lo)
        zlo, zhi = z.min(), z.max()
    with np.errstate(over="ignore", invalid="ignore"):
        spans = [(h - l) / s for l, h, s in zip(lo, hi, size, strict=True)] + [(zhi - zlo) / dz]
    if not all(np.isfinite(spans)) or max(spans) >= MAX_GRID_STEPS:
        msg = (f"the output lattice would have {', '.join(f'{v:.3g}' for v in spans)} steps in x, y "
               f"and z (pixel size {size[0]:g} x {size[1]:g}, section spacing {dz:g}): beyond the "
               f"{MAX_GRID_STEPS:.0e} a lattice may have; is the pixel size in the images' units?")
        raise ValueError(msg)
    counts = [(math.floor(v + 1e-9)) + 1 for v in spans[:2]]
    nz = (math.floor(spans[2] + 1e-9)) + 1
    with np.errstate(over="ignore", invalid="ignore"):
        rounded = np.round(lo, 12)  # no 1e-17 noise in the origin (where it can be rounded)
    lo = np.where(np.isfinite(rounded), rounded, lo) + 0.0  # and -0.0 -> 0.0
    return VolumeGrid((float(lo[0]), float(lo[1]), float(zlo)), (size[0], size[1], dz),
                      (nz, counts[1], counts[0]))


def resample_sections(images, transforms, z=None, *, grid: VolumeGrid | None = None, pixel_size=None,
                      section_spacing=None, box=None, interpolation: str = "linear", background=0,
                      contours=None, out=None, max_bytes: int = MEMORY_BUDGET,
                      progress: Callable[[float], None] | None = None,
                      engine: str = "auto", transform: str = "rigid",
                      warp_step: int = WARP_STEP) -> ResampledStack:
    """Resample every section's image through its alignment into one 3D volume.

    Sections are read and resampled one at a time (a lazy image is loaded
    only when its section's turn comes), so the memory used is the output
    volume, or with `out` one output slice, plus one section image.

    Parameters
    ----------
    images : sequence of SectionImage, lazy image or None
        One per section. A lazy image has ``shape``, ``channels``, ``dtype``,
        ``spacing``, ``origin`` and a ``load()`` returning the
        :class:`SectionImage` (:class:`sectiontps.io.images.ImageFile`).
        None: the section has no image; its slice is filled with the
        background and it is reported (:class:`ResampleWarning`,
        :attr:`ResampledStack.missing`).
    transforms : sequence of (3, 3) array_like, Section or SectionWarp, or a StackResult
        Per section: image frame -> aligned frame (VTK's 4x4 ``AlignedMatrix``
        accepted too), or an object with ``to_section`` and ``to_image``
        (``(m, 2)`` points each way), such as a
        :class:`sectiontps.io.Section` of a series: its stored alignment, exact
        also for RECONSTRUCT's polynomials (pulled through ``to_image`` with
        numpy; an affine section takes the compiled path). A
        :class:`SectionWarp` (the composed splines) is evaluated exactly every
        `warp_step` output pixels and bilinearly between (compiled). A
        :class:`sectiontps.stack.StackResult`: its sections' transforms, as
        `transform` says (:func:`stack_transforms`; `images` then in the
        stack's input order, `z` by default the sections').
    z : sequence of float, optional
        The sections' positions; default 0, 1, 2, ... (then slice k is section k).
    grid : VolumeGrid, optional
        The output lattice; default :func:`covering_grid` of the images with
        `pixel_size`, `section_spacing` and `box`.
    pixel_size : float, optional
        Without `grid`: the in-plane voxel size (default: the images').
    section_spacing : float, optional
        Without `grid`: the slice spacing (default: the median step of `z`).
    box : (xmin, xmax, ymin, ymax, zmin, zmax), optional
        Without `grid`: the aligned-frame region to cover (default: every
        aligned image).
    interpolation : {"linear", "nearest", "cubic"}, default: "linear"
        ``"nearest"`` for label images: labels are never blended.
    background : number or sequence, default: 0
        Value outside the images and in slices without a section.
    contours : sequence of (m, 2) array_like or None, optional
        Per section, its contour points in the image frame: a section whose
        image does not cover them is reported (warning naming it).
    out : array-like, optional
        Where to write, slice by slice (``out[k] = plane``, k increasing):
        :class:`sectiontps.io.images.NrrdSlabWriter`, a zarr array, a
        ``numpy.memmap``; shape ``grid.shape`` (+ channels).
    max_bytes : int, default: MEMORY_BUDGET (4 GiB)
        Bound on the memory used; a volume that would need more is refused
        before any work (write it with `out` instead).
    progress : callable, optional
        ``progress(fraction)`` after each slice.
    engine : {"auto", "numba", "numpy"}, default: "auto"
    transform : {"rigid", "deformation"}, default: "rigid"
        With a StackResult as `transforms`: the rigid alignment, or also the
        pairwise splines composed towards the reference (:data:`TRANSFORMS`).
    warp_step : int, default: WARP_STEP (8)
        Output pixels between the nodes where a :class:`SectionWarp` is
        evaluated exactly (1: at every pixel).

    Returns
    -------
    ResampledStack
        The volume (or `out`), the grid, the slice of each section, the
        sections reported.

    Raises
    ------
    ValueError
        Grey and colour images mixed (naming the sections of each), images of
        different pixel sizes without `pixel_size`, a volume over `max_bytes`
        (with the size it would need), two sections on one slice, an image
        whose dtype or channels differ from the first's.

    Warns
    -----
    ResampleWarning
        A section without an image; an image that does not cover the
        section's contours.

    Examples
    --------
    Three sections of a bar, each shifted by a known amount, shifted back:

    >>> bar = np.zeros((20, 30), np.uint8)
    >>> bar[8:12, 5:25] = 200
    >>> shifts = [0, 3, -2]
    >>> images = [SectionImage(np.roll(bar, s, axis=1)) for s in shifts]
    >>> align = [[[1, 0, -s], [0, 1, 0], [0, 0, 1]] for s in shifts]
    >>> grid = VolumeGrid((0, 0, 0), (1, 1, 1), (3, 20, 30))
    >>> stack = resample_sections(images, align, grid=grid)
    >>> bool(np.all(stack.volume == bar))
    True
    """
    images = list(images)
    if _is_stack_result(transforms):
        transforms, stack_z = stack_transforms(transforms, transform)
        z = stack_z if z is None else z
    elif transform != "rigid":
        msg = (f"transform={transform!r} needs the registered stack (a StackResult) as transforms; "
               "given matrices or sections are used as they are")
        raise ValueError(msg)
    if int(warp_step) != warp_step or warp_step < 1:
        msg = f"warp_step must be an integer >= 1, got {warp_step!r}"
        raise ValueError(msg)
    matrices = _check_transforms(transforms, len(images))
    z = np.arange(len(images), dtype=float) if z is None else np.asarray(z, dtype=float).ravel()
    if grid is None:
        grid = covering_grid(images, matrices, z, pixel_size=pixel_size,
                             section_spacing=section_spacing, box=box)
    elif not isinstance(grid, VolumeGrid):
        msg = f"grid must be a VolumeGrid, got {type(grid).__name__}"
        raise TypeError(msg)
    channels, dtype = _image_kind(images)
    slices = _slices(grid, z)
    need = 2 * max((math.prod(im.shape) * channels * dtype.itemsize for im in images if im is not None),
                   default=0)
    plane = grid.shape[1] * grid.shape[2] * channels * dtype.itemsize
    need += plane if out is not None else grid.nbytes(dtype, channels)
    if need > max_bytes:
        msg = (f"the output volume {' x '.join(map(str, grid.shape))} x {channels} channel(s) of {dtype} "
               f"needs {_size(need)} with two section images, over the memory budget of "
               f"{_size(max_bytes)}: write it slab by slab (out=, e.g. an NrrdSlabWriter), crop it (box=) "
               f"or raise max_bytes")
        raise ValueError(msg)
    shape = grid.shape + ((channels,) if channels > 1 else ())
    if out is None:
        volume = np.empty(shape, dtype=dtype)
    else:
        if tuple(out.shape) != shape:
            msg = f"out must have shape {shape} (the grid, channels last), got {tuple(out.shape)}"
            raise ValueError(msg)
        volume = out
    notes, missing, uncovered = [], [], []
    by_slice = {k: s for s, k in enumerate(slices) if k >= 0}
    bg = _background(background, channels)
    buffer = np.empty(shape[1:], dtype=dtype)
    to_grid = grid.index_matrix()
    for k in range(grid.shape[0]):
        s = by_slice.get(k)
        image = images[s] if s is not None else None
        if image is None:
            buffer[...] = bg if channels > 1 else bg[0]
            if s is not None:
                missing.append(s)
        else:
            image = image.load()
            _check_same(image, s, channels, dtype)
            if contours is not None and contours[s] is not None and not _covers(image, contours[s]):
                uncovered.append(s)
            if isinstance(matrices[s], np.ndarray):
                pull = np.linalg.inv(image.index_matrix()) @ np.linalg.inv(matrices[s]) @ to_grid
                resample_section(image.pixels, pull, grid.shape[1:], interpolation=interpolation,
                                 background=background, out=buffer, engine=engine)
            elif isinstance(matrices[s], SectionWarp):
                _resample_warped(image, matrices[s], grid, _interpolation(interpolation), background, buffer,
                                 engine, int(warp_step))
            else:
                _resample_mapped(image, matrices[s], grid, _interpolation(interpolation), background, buffer)
        volume[k] = buffer
        if progress is not None:
            progress((k + 1) / grid.shape[0])
    if missing:
        one = len(missing) == 1
        notes.append(f"{numbered('section', missing, verb=('has', 'have'))} no image: "
                     f"{'its slice holds' if one else 'their slices hold'} the background")
    if uncovered:
        one = len(uncovered) == 1
        notes.append(f"the {'image' if one else 'images'} of {numbered('section', uncovered)} "
                     f"{'does not cover its' if one else 'do not cover their'} contours "
                     "(wrong image, pixel size or origin?)")
    outside = [s for s, k in enumerate(slices) if k < 0]
    if outside:
        notes.append(f"{numbered('section', outside, verb=('lies', 'lie'))} outside the output box in z: "
                     "skipped")
    for note in notes:
        warnings.warn(note, ResampleWarning, stacklevel=2)
    return ResampledStack(volume, grid, tuple(slices), tuple(missing), tuple(uncovered), tuple(notes))


def _size(nbytes: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if nbytes < 1024 or unit == "GiB":
            return f"{nbytes:.0f} {unit}" if unit == "bytes" else f"{nbytes:.1f} {unit}"
        nbytes /= 1024
    return ""


def _image_kind(images) -> tuple[int, np.dtype]:
    present = [(k, im) for k, im in enumerate(images) if im is not None]
    if not present:
        msg = "no section has an image: nothing to resample"
        raise ValueError(msg)
    grey = [k for k, im in present if im.channels == 1]
    colour = [k for k, im in present if im.channels > 1]
    if grey and colour:
        msg = (f"grey and colour images are mixed: {numbered('section', grey, verb=('is', 'are'))} grey, "
               f"{numbered('section', colour, verb=('has', 'have'))} "
               f"{sorted({images[k].channels for k in colour})} channels; "
               "convert them to one kind")
        raise ValueError(msg)
    counts = {im.channels for _, im in present}
    if len(counts) > 1:
        msg = f"the images have different numbers of channels: {sorted(counts)}"
        raise ValueError(msg)
    dtypes = {np.dtype(im.dtype) for _, im in present}
    if len(dtypes) > 1:
        shown = ", ".join(f"{d} ({numbered('section', (k for k, im in present if im.dtype == d))})"
                          for d in dtypes)
        msg = f"the images have different dtypes: {shown}; convert them to one"
        raise ValueError(msg)
    return counts.pop(), dtypes.pop()


def _check_same(image, s: int, channels: int, dtype) -> None:
    if image.channels != channels or image.dtype != dtype:
        msg = (f"section {s}: its image read as {image.channels} channel(s) of {image.dtype}, "
               f"its header said {channels} of {dtype}")
        raise ValueError(msg)


def _covers(image, points) -> bool:
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if pts.size == 0:
        return True
    x0, x1, y0, y1 = image_extent(image)
    tol = 1e-9 * max(1.0, abs(x1 - x0), abs(y1 - y0))
    return bool(np.all((pts[:, 0] >= x0 - tol) & (pts[:, 0] <= x1 + tol)
                       & (pts[:, 1] >= y0 - tol) & (pts[:, 1] <= y1 + tol)))


def _slices(grid: VolumeGrid, z: np.ndarray) -> list[int]:
    """The output slice of each section (-1: outside); two sections on one slice is an error."""
    position = (z - grid.origin[2]) / grid.spacing[2]
    slices = np.floor(position + 0.5).astype(int)
    slices[(slices < 0) | (slices >= grid.shape[0])] = -1
    taken: dict[int, int] = {}
    for s, k in enumerate(slices.tolist()):
        if k >= 0 and k in taken:
            msg = (f"sections {taken[k]} and {s} (z {z[taken[k]]:g} and {z[s]:g}) fall on the same "
                   f"output slice {k} (spacing {grid.spacing[2]:g}): give a smaller section_spacing")
            raise ValueError(msg)
        taken[k] = s
    return slices.tolist()


def _background(background, channels: int) -> np.ndarray:
    values = np.asarray(background, dtype=np.float64).ravel()
    if values.size not in (1, channels) or not np.all(np.isfinite(values)):
        msg = f"background must be one finite value or {channels} (one per channel), got {background!r}"
        raise ValueError(msg)
    return np.broadcast_to(values, (channels,)).copy()


def _dtype_range(dtype) -> tuple[float, float, bool]:
    dtype = np.dtype(dtype)
    if dtype.kind in "ui":
        info = np.iinfo(dtype)
        return float(info.min), float(info.max), True
    if dtype.kind == "b":
        return 0.0, 1.0, True
    return -np.inf, np.inf, False


def _use_numba(engine: str) -> bool:
    if engine not in ("auto", "numba", "numpy"):
        msg = f"engine must be 'auto', 'numba' or 'numpy', got {engine!r}"
        raise ValueError(msg)
    if engine == "numpy":
        return False
    try:
        _numba_kernels()
    except ImportError:
        if engine == "numba":
            raise
        return False
    return True


def _cubic_weights(t):
    t2, t3 = t * t, t * t * t
    return (-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0,
            -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2)


def _numpy_kernel(src, m, out, bg, kind, bounds, block: int = 64):
    """The fallback: the same arithmetic as the compiled kernels, on blocks of rows."""
    rows, cols = out.shape[:2]
    c = np.arange(cols, dtype=np.float64)
    for start in range(0, rows, block):
        r = np.arange(start, min(start + block, rows), dtype=np.float64)[:, None]
        x = m[0, 0] * c + m[0, 1] * r + m[0, 2]
        y = m[1, 0] * c + m[1, 1] * r + m[1, 2]
        out[start:start + len(r)] = _gather(src, x, y, bg, kind, bounds).astype(out.dtype)


def _gather(src, x, y, bg, kind, bounds) -> np.ndarray:
    """Values of `src` (rows, cols, channels) at source indices `x`, `y` (same shape), background outside."""
    h, w, _ = src.shape
    lo, hi, integer = bounds
    inside = (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
    x, y = np.where(inside, x, 0.0), np.where(inside, y, 0.0)
    if kind == "nearest":
        ix = np.clip(np.floor(x + 0.5).astype(np.intp), 0, w - 1)
        iy = np.clip(np.floor(y + 0.5).astype(np.intp), 0, h - 1)
        values = src[iy, ix].astype(np.float64)
    else:
        xf, yf = np.floor(x), np.floor(y)
        fx, fy = (x - xf)[..., None], (y - yf)[..., None]
        ix, iy = xf.astype(np.intp), yf.astype(np.intp)
        taps = (0, 1) if kind == "linear" else (-1, 0, 1, 2)
        wx = (1 - fx, fx) if kind == "linear" else _cubic_weights(fx)
        wy = (1 - fy, fy) if kind == "linear" else _cubic_weights(fy)
        values = 0.0
        for a, ty in zip(wy, taps, strict=True):
            yy = np.clip(iy + ty, 0, h - 1)
            line = 0.0
            for b, tx in zip(wx, taps, strict=True):
                line = line + b * src[yy, np.clip(ix + tx, 0, w - 1)]
            values = values + a * line
    if integer:
        values = np.clip(np.floor(values + 0.5), lo, hi)
    return np.where(inside[..., None], values, bg)


def _resample_mapped(image, section, grid: VolumeGrid, kind: str, background, out, block: int = 128):
    """Pull `image` through ``section.to_image`` (aligned -> image frame, any map), rows in blocks."""
    pixels = image.pixels if image.pixels.ndim == 3 else image.pixels[:, :, None]
    target = out if out.ndim == 3 else out[:, :, None]
    bg = _background(background, pixels.shape[2])
    bounds = _dtype_range(pixels.dtype)
    inverse = np.linalg.inv(image.index_matrix())
    rows, cols = grid.shape[1:]
    x = grid.origin[0] + grid.spacing[0] * np.arange(cols)
    for start in range(0, rows, block):
        y = grid.origin[1] + grid.spacing[1] * np.arange(start, min(start + block, rows))
        points = np.column_stack([np.tile(x, len(y)), np.repeat(y, cols)])
        mapped = np.asarray(section.to_image(points), dtype=float) @ inverse[:2, :2].T + inverse[:2, 2]
        shape = (len(y), cols)
        values = _gather(pixels, mapped[:, 0].reshape(shape), mapped[:, 1].reshape(shape), bg, kind, bounds)
        target[start:start + len(y)] = values.astype(target.dtype)


def _numba_kernels() -> dict[str, Callable]:
    """The compiled kernels (:mod:`sectiontps._resample_kernels`; ImportError without numba)."""
    from . import _resample_kernels as kernels

    return {"linear": kernels.linear, "nearest": kernels.nearest, "cubic": kernels.cubic}


# ---- the deformation path ---------------------------------------------------------------------

#: Field of a flattened spline (:func:`spline_to_array`): the header before the landmarks.
_SPLINE_HEADER = 10


def spline_to_array(spline) -> np.ndarray:
    """A fitted :class:`sectiontps.tps.ThinPlateSpline` as one flat float array (VTK field data).

    Layout: ``n, radius, origin (2), offset (2), linear (4, row-major)``,
    then the ``n`` landmarks and the ``n`` kernel weights, ``(x, y)`` each.
    :func:`spline_from_array` reads it back; the map is the same to the last bit.

    Parameters
    ----------
    spline : ThinPlateSpline
        A dense fit (:func:`sectiontps.fit_tps`).

    Returns
    -------
    ndarray
        ``10 + 4 n`` float64 values (``n`` landmarks).

    Examples
    --------
    >>> from sectiontps.tps import fit_tps
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
    >>> moving = fixed + (5.0, 0.0)
    >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
    >>> spline = fit_tps(fixed, moving)
    >>> values = spline_to_array(spline)
    >>> values.shape, bool(np.array_equal(spline_from_array(values)(fixed), spline(fixed)))
    ((58,), True)
    """
    landmarks = np.asarray(spline.landmarks, dtype=float).reshape(-1, 2)
    weights = np.asarray(spline.weights, dtype=float).reshape(-1, 2)
    header = [len(landmarks), float(spline.radius), *np.ravel(spline.origin), *np.ravel(spline.offset),
              *np.ravel(spline.linear)]
    return np.concatenate([np.asarray(header, dtype=float), landmarks.ravel(), weights.ravel()])


def spline_from_array(values, what: str = "spline"):
    """The :class:`sectiontps.tps.ThinPlateSpline` that :func:`spline_to_array` flattened.

    Parameters
    ----------
    values : array_like of float
        What :func:`spline_to_array` returned (a VTK field data array read
        back, for example).
    what : str, default: "spline"
        What to call it in an error message.

    Returns
    -------
    ThinPlateSpline
        The same map.

    Raises
    ------
    ValueError
        A length that does not match the header's landmark count, or values that are not finite.

    Examples
    --------
    >>> from sectiontps.tps import fit_tps
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
    >>> moving = fixed + (5.0, 0.0)
    >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
    >>> spline = fit_tps(fixed, moving)
    >>> spline_from_array(spline_to_array(spline)).landmarks.shape
    (12, 2)
    >>> spline_from_array([3.0, 1.0])
    Traceback (most recent call last):
    ...
    ValueError: spline is not a flattened spline ...
    """
    from .tps import ThinPlateSpline

    values = np.asarray(values, dtype=float).ravel()
    n = int(values[0]) if values.size and np.isfinite(values[0]) and values[0] >= 1 else -1
    if n < 1 or values.size != _SPLINE_HEADER + 4 * n or not np.all(np.isfinite(values)) or values[1] <= 0:
        msg = (f"{what} is not a flattened spline (n, radius, origin, offset, linear, landmarks, weights): "
               f"{values.size} values")
        raise ValueError(msg)
    body = values[_SPLINE_HEADER:]
    return ThinPlateSpline(
        landmarks=body[:2 * n].reshape(n, 2), weights=body[2 * n:].reshape(n, 2),
        linear=values[6:10].reshape(2, 2), offset=values[4:6].copy(), bending_energy=0.0,
        smoothing=0.0, linear_kind="similarity", origin=values[2:4].copy(), radius=float(values[1]))


def _composed_with(rigid: np.ndarray, spline):
    """``rigid o spline`` as one spline (a rigid map of a spline is a spline: its terms turn)."""
    from dataclasses import replace

    turn, shift = rigid[:2, :2], rigid[:2, 2]
    return replace(spline, linear=turn @ spline.linear, offset=turn @ spline.offset + shift,
                   weights=spline.weights @ turn.T)


def pair_spline(step):
    """The spline of one :class:`sectiontps.stack.PairResult`, fixed -> moving, on its composed rigid step.

    ``T o R^-1 o f``: the fitted spline ``f`` with its own rigid part ``R``
    (the registration's) replaced by the step ``T`` the stack composed (they
    differ where a component the traces do not determine was kept at its
    prior). None when the pair has no spline to trust: no fit, a failed
    pair, a Procrustes fit.

    Parameters
    ----------
    step : sectiontps.stack.PairResult
        One entry of :attr:`sectiontps.stack.StackResult.steps`.

    Returns
    -------
    ThinPlateSpline or None

    Examples
    --------
    >>> from sectiontps.stack import register_stack
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> radius = 10 + 3 * np.cos(3 * t) + np.sin(2 * t)
    >>> outline = np.column_stack([np.cos(t), np.sin(t)]) * radius[:, None]
    >>> turn = np.radians(20.0)
    >>> rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    >>> result = register_stack([(0.0, outline), (1.0, outline @ rotation.T + (5.0, 0.0))], reference=0)
    >>> pair_spline(result.steps[0]) is None  # the reference: registered to nobody
    True
    >>> spline = pair_spline(result.steps[1])
    >>> bool(np.allclose(spline(outline), outline @ rotation.T + (5.0, 0.0)))
    True
    """
    if step is None or not step.ok or step.registration is None or step.registration.tps is None:
        return None
    spline = step.registration.tps
    if step.rigid is None:
        return spline
    return _composed_with(step.transform.matrix @ np.linalg.inv(step.registration.rigid.matrix), spline)


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:2, :2].T + matrix[:2, 2]


class StackDeformation:
    """The pairwise splines of a registered stack, composed towards the reference.

    Per section ``i`` with neighbour ``n(i)`` (the section it was registered
    onto), rigid step ``T_i`` and spline ``f_i`` (both fixed -> moving, the
    neighbour's frame to this section's, ``docs/method.md``, "Names and
    directions"), the deformation of section ``i`` in its own frame is

        E_i = f_i o E_n(i) o T_i^-1,      E_n(i) = identity without a neighbour

    (a section registered onto its reference outline has a step and no
    neighbour; the reference section and sections without contours have
    neither: their ``E`` is the identity). With the composed alignment
    ``A_i = A_n(i) o T_i^-1`` (section -> reference frame), ``E_i o A_i^-1 =
    f_i o f_n(i) o ... `` is the chain of splines from the reference frame to
    section ``i``: pulling section ``i``'s image through it lays it onto the
    reference's shape, bending included. A pair without a trusted spline
    (:func:`pair_spline` None) contributes its rigid step only.

    Parameters
    ----------
    neighbours : sequence of int
        Per section, the position of its neighbour (-1: none).
    steps : sequence of (3, 3) array_like or None
        Per section, its rigid step ``T_i`` (None: the identity).
    splines : sequence of ThinPlateSpline or None
        Per section, ``f_i`` (None: ``T_i`` itself).

    Raises
    ------
    ValueError
        Lengths that differ, a neighbour outside the stack, neighbours that form a loop.

    Examples
    --------
    Section 1 registered onto section 0 by a shift and a spline that bends
    one landmark further:

    >>> from sectiontps.tps import fit_tps
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
    >>> moving = fixed + (5.0, 0.0)
    >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
    >>> spline = fit_tps(fixed, moving)
    >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the rigid part: a shift
    >>> deformation = StackDeformation([-1, 0], [None, step], [None, spline])
    >>> bent = deformation.lattice(1, np.eye(3), fixed + (5.0, 0.0))  # E_1 = f_1 o T_1^-1
    >>> bool(np.allclose(bent, moving))
    True
    """

    def __init__(self, neighbours, steps, splines):
        self.neighbours = [int(v) for v in neighbours]
        count = len(self.neighbours)
        if len(steps) != count or len(splines) != count:
            msg = f"neighbours, steps and splines must have one entry per section ({count})"
            raise ValueError(msg)
        self.steps = [np.eye(3) if s is None else _affine(s, f"steps[{k}]") for k, s in enumerate(steps)]
        self.splines = list(splines)
        for k, nb in enumerate(self.neighbours):
            if nb < -1 or nb >= count or nb == k:
                msg = f"section {k}: neighbour {nb} is not another section of the {count}"
                raise ValueError(msg)
        for k in range(count):
            self._chain(k)  # raises on a loop
        self._cache: dict[int, list] = {}
        self._nodes_key = None

    @classmethod
    def from_result(cls, result) -> StackDeformation:
        """The deformation of a registered stack.

        Parameters
        ----------
        result : sectiontps.stack.StackResult
            Its pairs' steps and splines (:func:`pair_spline`).

        Returns
        -------
        StackDeformation
            Positions as ``result.sections``.

        Examples
        --------
        >>> from sectiontps.stack import register_stack
        >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        >>> radius = 10 + 3 * np.cos(3 * t) + np.sin(2 * t)
        >>> outline = np.column_stack([np.cos(t), np.sin(t)]) * radius[:, None]
        >>> turn = np.radians(20.0)
        >>> rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        >>> result = register_stack([(0.0, outline), (1.0, outline @ rotation.T + (5.0, 0.0))], reference=0)
        >>> StackDeformation.from_result(result).neighbours
        [-1, 0]
        """
        steps = [None if s is None else s.transform.matrix for s in result.steps]
        return cls(result.neighbours, steps, [pair_spline(s) for s in result.steps])

    def _chain(self, i: int) -> list[int]:
        """``[i, n(i), n(n(i)), ...]`` up to a section without a neighbour."""
        chain, seen = [i], {i}
        while self.neighbours[chain[-1]] >= 0:
            nb = self.neighbours[chain[-1]]
            if nb in seen:
                msg = f"the neighbours of {numbered('section', sorted(seen))} form a loop"
                raise ValueError(msg)
            chain.append(nb)
            seen.add(nb)
        return chain

    def _pair(self, i: int, points: np.ndarray) -> np.ndarray:
        spline = self.splines[i]
        return _apply(self.steps[i], points) if spline is None else spline(points)

    def _maps(self, i: int, matrix) -> tuple[list[int], list[np.ndarray]]:
        """The chain from `i` and, per section of it, the map of the points into its frame.

        One map more than sections: the last one's neighbour frame (a
        reference outline's, or nothing beyond: its step is then the identity).
        """
        chain = self._chain(i)
        matrices = [np.asarray(matrix, dtype=float)]
        for k in chain:  # points of section k -> its neighbour's frame
            matrices.append(np.linalg.solve(self.steps[k], matrices[-1]))
        return chain, matrices

    def __call__(self, i: int, points) -> np.ndarray:
        """``E_i`` at ``(m, 2)`` points of section ``i``'s frame (exact)."""
        chain, matrices = self._maps(i, np.eye(3))
        values = _apply(matrices[-1], np.asarray(points, dtype=float).reshape(-1, 2))
        for k in reversed(chain):
            values = self._pair(k, values)
        return values

    def lattice(self, i: int, matrix, nodes: np.ndarray) -> np.ndarray:
        """``E_i(matrix(nodes))`` for a lattice of ``(m, 2)`` points, shared along the chain.

        What each section's evaluation computes for its neighbours is kept
        (per section, per map of the nodes), so that when the sections'
        maps of the nodes follow the chain (``matrix_n(i) = T_i^-1
        matrix_i``, as for a composed alignment) every spline is evaluated
        once per lattice, however deep the chain. A new lattice clears it.

        Parameters
        ----------
        i : int
            The section's position.
        matrix : (3, 3) array_like
            Applied to the nodes first (the inverse of the section's
            alignment, aligned frame -> its own frame).
        nodes : (m, 2) ndarray
            The lattice, one point per row.

        Returns
        -------
        (m, 2) ndarray
            ``E_i(matrix(nodes))``.

        Examples
        --------
        >>> from sectiontps.tps import fit_tps
        >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
        >>> moving = fixed + (5.0, 0.0)
        >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
        >>> spline = fit_tps(fixed, moving)
        >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the rigid part: a shift
        >>> deformation = StackDeformation([-1, 0], [None, step], [None, spline])
        >>> bool(np.allclose(deformation.lattice(1, step, fixed), moving))  # E_1(T_1(x)) = f_1(x)
        True
        """
        key = (nodes.shape, nodes[:1].tobytes(), nodes[-1:].tobytes())
        if key != self._nodes_key:
            self._cache, self._nodes_key = {}, key
        chain, matrices = self._maps(i, matrix)
        start, values = len(chain), None
        for depth, k in enumerate(chain):
            values = self._cached(k, matrices[depth])
            if values is not None:
                start = depth
                break
        if values is None:
            values = _apply(matrices[-1], nodes)
        for depth in range(start - 1, -1, -1):
            values = self._pair(chain[depth], values)
            self._cache.setdefault(chain[depth], []).append((matrices[depth], values))
        return values

    def _cached(self, k: int, matrix: np.ndarray):
        scale = 1e-9 * max(1.0, float(np.abs(matrix[:2, 2]).max()))
        for m, values in self._cache.get(k, ()):
            if np.allclose(m[:2, :2], matrix[:2, :2], rtol=0, atol=1e-12) and \
                    np.allclose(m[:2, 2], matrix[:2, 2], rtol=0, atol=scale):
                return values
        return None


@dataclass(frozen=True)
class SectionWarp:
    """One section's pull through the composed splines: aligned frame -> image frame.

    ``to_image(y) = after(E(before(y)))`` with ``E`` section ``position``'s
    deformation (:class:`StackDeformation`), ``before`` the inverse of its
    rigid alignment (aligned frame -> the frame it was registered in) and
    ``after`` that frame -> its image frame (the inverse of a compression
    undone, of a stored affine alignment; the identity otherwise).
    :func:`resample_sections` takes it as a section's transform and
    evaluates it exactly every :data:`WARP_STEP` output pixels, bilinearly
    between.

    Parameters
    ----------
    deformation : StackDeformation
        The stack's composed splines.
    position : int
        The section's position in `deformation`.
    before, after : (3, 3) array_like
        As above (``after`` default: the identity).

    Examples
    --------
    Section 1 registered onto section 0 by a shift and a spline that bends
    one landmark further; its warp takes reference-frame points to where
    they are in section 1's image:

    >>> from sectiontps.tps import fit_tps
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
    >>> moving = fixed + (5.0, 0.0)
    >>> moving[0] += (0.5, 0.0)
    >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    >>> deformation = StackDeformation([-1, 0], [None, step], [None, fit_tps(fixed, moving)])
    >>> warp = SectionWarp(deformation, 1, before=step)
    >>> (warp.to_image(fixed[:1]).round(9) + 0.0).tolist(), warp.matrix[:2, 2].tolist()
    ([[15.5, 0.0]], [-5.0, 0.0])
    """

    deformation: StackDeformation
    position: int
    before: np.ndarray
    after: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        object.__setattr__(self, "before", _affine(self.before, "before"))
        object.__setattr__(self, "after", _affine(self.after, "after"))

    @property
    def matrix(self) -> np.ndarray:
        """The rigid (affine) part alone, image frame -> aligned: ``(after o before)^-1``."""
        return np.linalg.inv(self.after @ self.before)

    def to_image(self, points) -> np.ndarray:
        """Map aligned-frame points into the section's image frame, exactly.

        Parameters
        ----------
        points : (m, 2) array_like
            Points in the aligned (reference) frame.

        Returns
        -------
        (m, 2) ndarray

        Examples
        --------
        >>> from sectiontps.tps import fit_tps
        >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
        >>> moving = fixed + (5.0, 0.0)
        >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
        >>> spline = fit_tps(fixed, moving)
        >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the rigid part: a shift
        >>> deformation = StackDeformation([-1, 0], [None, step], [None, spline])
        >>> warp = SectionWarp(deformation, 1, before=step)  # its alignment T_1^-1, undone
        >>> bool(np.allclose(warp.to_image(fixed), moving))
        True
        """
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        return _apply(self.after, self.deformation(self.position, _apply(self.before, p)))

    def to_section(self, points) -> np.ndarray:
        """Map image-frame points into the aligned frame: :meth:`to_image` inverted by Newton steps.

        Parameters
        ----------
        points : (m, 2) array_like
            Points in the section's image frame.

        Returns
        -------
        (m, 2) ndarray

        Examples
        --------
        >>> from sectiontps.tps import fit_tps
        >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
        >>> moving = fixed + (5.0, 0.0)
        >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
        >>> spline = fit_tps(fixed, moving)
        >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the rigid part: a shift
        >>> deformation = StackDeformation([-1, 0], [None, step], [None, spline])
        >>> warp = SectionWarp(deformation, 1, before=step)  # its alignment T_1^-1, undone
        >>> bool(np.allclose(warp.to_section(moving), fixed))
        True
        """
        x = np.asarray(points, dtype=float).reshape(-1, 2)
        y = _apply(self.matrix, x)
        h = 1e-6 * max(1.0, float(np.abs(y).max()))
        for _ in range(INVERSE_ITERATIONS):
            f = self.to_image(y) - x
            if np.all(np.abs(f) <= 1e-9 * max(1.0, float(np.abs(x).max()))):
                break
            dx, dy = np.array([h, 0.0]), np.array([0.0, h])
            jx = (self.to_image(y + dx) - self.to_image(y - dx)) / (2 * h)
            jy = (self.to_image(y + dy) - self.to_image(y - dy)) / (2 * h)
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            det = np.where(np.abs(det) > 1e-12, det, 1.0)
            y = y - np.column_stack([(jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det,
                                     (jx[:, 0] * f[:, 1] - jx[:, 1] * f[:, 0]) / det])
        return y

    def lattice(self, grid: VolumeGrid, step: int = WARP_STEP) -> tuple[np.ndarray, np.ndarray]:
        """Image-frame positions of the output lattice nodes, every `step` pixels: ``(lx, ly)`` arrays.

        The nodes are the output pixels ``(i, j) = (a, b) * step`` for
        ``a * step`` up to the first at or past the last column (likewise
        rows), at least two along each axis.

        Parameters
        ----------
        grid : VolumeGrid
            The output volume.
        step : int, default: WARP_STEP
            Output pixels between nodes.

        Returns
        -------
        lx, ly : ndarray
            The nodes' image-frame x and y, one row per node row.

        Examples
        --------
        >>> from sectiontps.tps import fit_tps
        >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
        >>> moving = fixed + (5.0, 0.0)
        >>> moving[0] += (0.5, 0.0)  # one landmark bent aside
        >>> spline = fit_tps(fixed, moving)
        >>> step = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the rigid part: a shift
        >>> deformation = StackDeformation([-1, 0], [None, step], [None, spline])
        >>> warp = SectionWarp(deformation, 1, before=step)  # its alignment T_1^-1, undone
        >>> lx, ly = warp.lattice(VolumeGrid((-15, -15, 0), (1, 1, 1), (1, 31, 31)), step=8)
        >>> lx.shape, ly.shape
        ((5, 5), (5, 5))
        """
        rows, cols = grid.shape[1:]
        ai, aj = _lattice_counts(rows, step), _lattice_counts(cols, step)
        jj, ii = np.mgrid[0:ai, 0:aj]
        nodes = np.column_stack([ii.ravel() * float(step), jj.ravel() * float(step)])
        before = self.before @ grid.index_matrix()
        values = _apply(self.after, self.deformation.lattice(self.position, before, nodes))
        return values[:, 0].reshape(ai, aj), values[:, 1].reshape(ai, aj)


def _lattice_counts(size: int, step: int) -> int:
    return max(2, -(-(size - 1) // step) + 1)


def _affine_of_decompression(factor: float, direction_deg: float, centre) -> np.ndarray:
    """3x3 of :func:`sectiontps.stack.decompress` (acquired -> corrected), an affine stretch."""
    a = np.radians(direction_deg)
    u = np.array([np.cos(a), np.sin(a)])
    m = np.eye(3)
    m[:2, :2] = np.eye(2) + (1.0 / factor - 1.0) * np.outer(u, u)
    m[:2, 2] = np.asarray(centre, dtype=float) - m[:2, :2] @ np.asarray(centre, dtype=float)
    return m


def decompression_matrix(result, position: int) -> np.ndarray:
    """The compression correction of one section of a stack.

    Parameters
    ----------
    result : sectiontps.stack.StackResult
        A registered stack.
    position : int
        The section's position in ``result.sections``.

    Returns
    -------
    (3, 3) ndarray
        Acquired -> corrected frame (the identity without a compression).

    Examples
    --------
    >>> from sectiontps.stack import register_stack
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> radius = 10 + 3 * np.cos(3 * t) + np.sin(2 * t)
    >>> outline = np.column_stack([np.cos(t), np.sin(t)]) * radius[:, None]
    >>> turn = np.radians(20.0)
    >>> rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    >>> result = register_stack([(0.0, outline), (1.0, outline @ rotation.T + (5.0, 0.0))], reference=0)
    >>> decompression_matrix(result, 1)
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    section = result.sections[position]
    if result.compression is None or not section.structures:
        return np.eye(3)
    centre = np.vstack([p for _, p in section.structures]).mean(axis=0)
    return _affine_of_decompression(result.compression[0], result.cutting_directions[position], centre)


def stack_transforms(result, transform: str = "rigid") -> tuple[list, np.ndarray]:
    """What each section's image of a registered stack is pulled through, in the stack's input order.

    Parameters
    ----------
    result : sectiontps.stack.StackResult
        The images must be in the acquired frame of the contours given to
        :func:`sectiontps.stack.register_stack`, one per input section.
    transform : {"rigid", "deformation"}, default: "rigid"
        ``"rigid"``: each section's alignment (``result.transforms``, after
        the compression undone when there is one), a 3x3 matrix.
        ``"deformation"``: also the pairwise splines composed towards the
        reference (:class:`StackDeformation`), a :class:`SectionWarp`.

    Returns
    -------
    transforms : list
        One per input section (``result.sections[k].index`` order), for :func:`resample_sections`.
    z : ndarray
        The sections' z, same order.

    Raises
    ------
    ValueError
        An unknown `transform`.

    Examples
    --------
    >>> from sectiontps.stack import register_stack
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> radius = 10 + 3 * np.cos(3 * t) + np.sin(2 * t)
    >>> outline = np.column_stack([np.cos(t), np.sin(t)]) * radius[:, None]
    >>> turn = np.radians(20.0)
    >>> rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    >>> result = register_stack([(0.0, outline), (1.0, outline @ rotation.T + (5.0, 0.0))], reference=0)
    >>> transforms, z = stack_transforms(result)
    >>> np.round(transforms[1], 3).tolist(), z.tolist()  # section 1 turned back by 20 degrees
    ([[0.94, 0.342, -4.698], [-0.342, 0.94, 1.71], [0.0, 0.0, 1.0]], [0.0, 1.0])
    >>> type(stack_transforms(result, "deformation")[0][1]).__name__
    'SectionWarp'
    """
    if transform not in TRANSFORMS:
        msg = f"transform must be one of {', '.join(map(repr, TRANSFORMS))}, got {transform!r}"
        raise ValueError(msg)
    count = len(result.sections)
    out, z = [None] * count, np.zeros(count)
    deformation = StackDeformation.from_result(result) if transform == "deformation" else None
    for k, section in enumerate(result.sections):
        stretch = decompression_matrix(result, k)
        aligned = result.transforms[k].matrix
        if deformation is None:
            out[section.index] = aligned @ stretch
        else:
            out[section.index] = SectionWarp(deformation, k, np.linalg.inv(aligned), np.linalg.inv(stretch))
        z[section.index] = section.z
    return out, z


def _is_stack_result(value) -> bool:
    return all(hasattr(value, name) for name in ("sections", "steps", "neighbours", "transforms"))


def _resample_warped(image, warp, grid: VolumeGrid, kind: str, background, out, engine: str,
                     step: int = WARP_STEP, block: int = 64):
    """Pull `image` through a :class:`SectionWarp`: exact on a lattice, bilinear between its nodes."""
    lx, ly = warp.lattice(grid, step)
    inverse = np.linalg.inv(image.index_matrix())
    ix = inverse[0, 0] * lx + inverse[0, 1] * ly + inverse[0, 2]  # -> source pixel indices
    iy = inverse[1, 0] * lx + inverse[1, 1] * ly + inverse[1, 2]
    pixels = image.pixels if image.pixels.ndim == 3 else image.pixels[:, :, None]
    target = out if out.ndim == 3 else out[:, :, None]
    bg = _background(background, pixels.shape[2])
    bounds = _dtype_range(pixels.dtype)
    if _use_numba(engine):
        from . import _resample_kernels as kernels

        code = INTERPOLATIONS.index(kind)
        for c in range(pixels.shape[2]):
            kernels.warped(pixels[:, :, c], ix, iy, step, target[:, :, c], bg[c], bounds[0], bounds[1],
                           bounds[2], code)
        return
    rows, cols = target.shape[:2]
    for start in range(0, rows, block):
        stop = min(start + block, rows)
        x, y = _lattice_positions(ix, iy, step, start, stop, cols)
        target[start:stop] = _gather(pixels, x, y, bg, kind, bounds).astype(target.dtype)


def _lattice_positions(lx, ly, step: int, start: int, stop: int, cols: int):
    """Bilinear interpolation of the lattice values at output rows ``start:stop``, columns ``0:cols``."""
    r = np.arange(start, stop, dtype=np.float64) / step
    j0 = np.minimum(np.floor(r).astype(np.intp), lx.shape[0] - 2)
    fy = (r - j0)[:, None]
    c = np.arange(cols, dtype=np.float64) / step
    i0 = np.minimum(np.floor(c).astype(np.intp), lx.shape[1] - 2)
    fx = c - i0
    result = []
    for lattice in (lx, ly):
        rows = lattice[j0] + fy * (lattice[j0 + 1] - lattice[j0])
        a, b = rows[:, i0], rows[:, i0 + 1]
        result.append(a + fx * (b - a))
    return result[0], result[1]
