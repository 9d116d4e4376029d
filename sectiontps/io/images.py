"""Section images in, aligned volumes out: image folders, a series' images, NRRD/NIfTI/MetaImage.

Reading
-------
:func:`read_image_folder` lists one image per section (PNG and JPEG through
imageio or Pillow, TIFF through ``tifffile``), ordered as the stack (natural
order of the file names: ``s2`` before ``s10``); :func:`read_series_images`
the images a RECONSTRUCT (``<Image mag src>`` in each section file) or
PyReconstruct (``src``, ``mag`` of each section, ``src_dir`` of the series)
series references. Both return lazy :class:`ImageFile` objects: the header
is read at once (shape, channels, dtype, pixel size), the pixels only when
:meth:`ImageFile.load` is called, one section at a time by
:func:`sectiontps.resample.resample_sections`.

Image frames: an image of a folder has its pixel ``(col, row)`` centre at
``origin + (col, row) * pixel_size`` (rows downwards, as ITK and scikit-image
read a PNG; origin ``(0, 0)`` unless given). A folder may say both in a
sidecar ``images.json`` (:func:`read_folder_sidecar`): ``{"pixel_size": 2.0,
"origin": [-39.5, -39.5], "labels": false, "units": "um"}``. A series image
is placed as RECONSTRUCT and PyReconstruct place it: the origin at the
image's lower-left corner, y up, one pixel ``mag`` units, so the centre of
pixel ``(col, row)`` (row 0 at the top of the file) is ``((col + 1/2) mag, (rows - row - 1/2) mag)``.

Writing
-------
:class:`NrrdSlabWriter` writes an NRRD volume slice by slice (pure Python,
raw or gzip), so a volume larger than memory goes straight to disk;
:func:`write_volume` writes a whole volume as ``.nrrd`` (the same writer),
``.nii``/``.nii.gz``/``.mha``/``.mhd`` (SimpleITK). Orientation as 3D Slicer
expects it: the header is in LPS and the section coordinates are written
unchanged as LPS coordinates (x -> L, y -> P, z -> S), the convention of
:mod:`sectiontps.io.itk`, so a volume and the surfaces and transforms of the
same stack load in the same place; the direction is the identity, the
origin the first voxel's centre.
"""

from __future__ import annotations

import json
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..resample import SectionImage, VolumeGrid

__all__ = [
    "IMAGE_SUFFIXES",
    "SIDECAR",
    "ImageFile",
    "NrrdSlabWriter",
    "read_folder_sidecar",
    "read_image",
    "read_image_folder",
    "read_series_images",
    "write_volume",
]

#: File name endings read as section images.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")

#: The file of a folder of section images that states their pixel size and origin.
SIDECAR = "images.json"

_SIDECAR_KEYS = {"pixel_size", "origin", "labels", "units", "description"}

_MICROMETRES = {"micron": 1.0, "microns": 1.0, "um": 1.0, "\u00b5m": 1.0, "\\u00B5m": 1.0,
                "nm": 1e-3, "nanometer": 1e-3, "mm": 1e3, "millimeter": 1e3, "cm": 1e4, "m": 1e6}


@dataclass(frozen=True)
class ImageFile:
    """One section image on disk: its header now, its pixels when :meth:`load` is called.

    Parameters
    ----------
    path : Path
    shape : (int, int)
        ``(rows, cols)``.
    channels : int
        1 (grey), 3 (RGB) or 4 (RGBA).
    dtype : numpy.dtype
    spacing, origin : (float, float)
        As :class:`sectiontps.resample.SectionImage`.
    pixel_size_source : str
        Where the pixel size came from: ``"given"``, ``"file"``, ``"series"``
        or ``"none"`` (1 per pixel).

    Examples
    --------
    The bundled demo's stain images, listed with their headers only:

    >>> from sectiontps.data import DEMO_STACK
    >>> files = read_image_folder(Path(DEMO_STACK).parent / "demo_images" / "stain")
    >>> first = files[0]
    >>> first.path.name, first.spacing, first.origin, first.pixel_size_source
    ('section_026.png', (2.0, 2.0), (-39.5, -39.5), 'given')
    """

    path: Path
    shape: tuple[int, int]
    channels: int
    dtype: np.dtype
    spacing: tuple[float, float]
    origin: tuple[float, float] = (0.0, 0.0)
    pixel_size_source: str = "given"

    def load(self) -> SectionImage:
        """Read the pixels.

        Returns
        -------
        SectionImage
            The pixels, with this file's pixel size and origin.

        Raises
        ------
        ValueError
            The file cannot be read, or no longer matches the header read
            when it was listed (naming the file).

        Examples
        --------
        >>> from sectiontps.data import DEMO_STACK
        >>> first = read_image_folder(Path(DEMO_STACK).parent / "demo_images" / "stain")[0]
        >>> image = first.load()
        >>> image.shape == first.shape, image.pixels.dtype
        (True, dtype('uint8'))
        """
        try:
            pixels = _read_pixels(self.path)
        except (OSError, ValueError, SyntaxError) as exc:  # Pillow: a truncated or damaged file
            msg = f"{self.path}: cannot read the image: {exc}"
            raise ValueError(msg) from None
        image = SectionImage(pixels, self.spacing, self.origin)
        if image.shape != self.shape or image.channels != self.channels or image.dtype != self.dtype:
            msg = (f"{self.path}: read as {image.shape} x {image.channels} {image.dtype}, its header said "
                   f"{self.shape} x {self.channels} {self.dtype}")
            raise ValueError(msg)
        return image


def _natural(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _is_tiff(path: Path) -> bool:
    return path.suffix.lower() in (".tif", ".tiff")


def _need(module: str, why: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        msg = f"reading {why} needs the package {module!r} (pip install {module})"
        raise ImportError(msg) from None


def _pil_or_imageio(path: Path):
    try:
        from PIL import Image
    except ImportError:
        Image = None
    if Image is not None:
        return "pil", Image
    try:
        import imageio.v3 as iio
    except ImportError:
        msg = (f"{path}: reading PNG and JPEG images needs Pillow or imageio "
               "(pip install pillow, or pip install imageio)")
        raise ImportError(msg) from None
    return "imageio", iio


_PIL_MODES = {"L": (1, np.uint8), "I;16": (1, np.uint16), "I;16B": (1, np.uint16), "I": (1, np.int32),
              "F": (1, np.float32), "RGB": (3, np.uint8), "RGBA": (4, np.uint8), "1": (1, np.bool_),
              "LA": (2, np.uint8), "P": (3, np.uint8)}


def _header(path: Path) -> tuple[tuple[int, int], int, np.dtype, float | None]:
    """(rows, cols), channels, dtype and the pixel size in micrometres the file states (None)."""
    if not path.is_file():
        msg = f"{path}: no such image file"
        raise ValueError(msg)
    if _is_tiff(path):
        tifffile = _need("tifffile", f"TIFF images ({path.name})")
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            shape = page.shape
            if page.samplesperpixel > 1 and page.planarconfig == 2:  # separate planes
                rows, cols, channels = shape[-2], shape[-1], shape[0]
            else:
                rows, cols = shape[:2]
                channels = shape[2] if len(shape) > 2 else 1
            return (rows, cols), channels, np.dtype(page.dtype), _tiff_pixel_size(tif, page)
    kind, module = _pil_or_imageio(path)
    if kind == "pil":
        with module.open(path) as image:
            if image.mode not in _PIL_MODES:
                msg = f"{path}: image mode {image.mode!r} is not supported (grey, RGB, RGBA)"
                raise ValueError(msg)
            channels, dtype = _PIL_MODES[image.mode]
            dpi = image.info.get("dpi")
            size = 25400.0 / float(dpi[0]) if dpi and float(dpi[0]) > 0 else None
            return (image.height, image.width), channels, np.dtype(dtype), size
    meta = module.improps(path)
    shape = meta.shape
    return shape[:2], (shape[2] if len(shape) > 2 else 1), np.dtype(meta.dtype), None


def _tiff_pixel_size(tif, page) -> float | None:
    tags = page.tags
    if "XResolution" not in tags:
        return None
    num, den = tags["XResolution"].value
    if not num or not den:
        return None
    per_unit = num / den  # pixels per unit
    if tif.is_imagej:
        unit = str((tif.imagej_metadata or {}).get("unit", "")).strip()
        factor = _MICROMETRES.get(unit.lower()) or _MICROMETRES.get(unit)
        return factor / per_unit if factor else None
    unit = int(tags["ResolutionUnit"].value) if "ResolutionUnit" in tags else 2
    factor = {2: 25400.0, 3: 10000.0}.get(unit)  # inch, centimetre; 1: no absolute unit
    return factor / per_unit if factor else None


def _read_pixels(path: Path) -> np.ndarray:
    if _is_tiff(path):
        tifffile = _need("tifffile", f"TIFF images ({path.name})")
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            pixels = page.asarray()
            if page.samplesperpixel > 1 and page.planarconfig == 2:
                pixels = np.moveaxis(pixels, 0, -1)
        return np.ascontiguousarray(pixels)
    kind, module = _pil_or_imageio(path)
    if kind == "pil":
        with module.open(path) as image:
            if image.mode == "P":
                image = image.convert("RGB")
            if image.mode.startswith("I;16"):
                return np.asarray(image, dtype=np.uint16)
            return np.asarray(image)
    return np.asarray(module.imread(path))


def read_image(path, *, pixel_size=None, origin=(0.0, 0.0)) -> SectionImage:
    """Read one section image (PNG, JPEG, TIFF) with its pixel size.

    Parameters
    ----------
    path : str or Path
    pixel_size : float or (float, float), optional
        Length of a pixel (x, y); default the file's own (micrometres, from
        TIFF resolution or ImageJ tags, PNG/JPEG dpi), else 1.
    origin : (float, float), default: (0, 0)
        Position of the centre of the first pixel.

    Returns
    -------
    SectionImage

    Examples
    --------
    >>> import tempfile
    >>> from PIL import Image
    >>> folder = Path(tempfile.mkdtemp())
    >>> Image.fromarray(np.full((4, 6), 7, np.uint8)).save(folder / "s1.png")
    >>> image = read_image(folder / "s1.png", pixel_size=0.5)
    >>> image.shape, image.spacing, int(image.pixels[0, 0])
    ((4, 6), (0.5, 0.5), 7)
    """
    return _image_file(Path(path), pixel_size, origin).load()


def _image_file(path: Path, pixel_size, origin, size_from_file: bool = True) -> ImageFile:
    shape, channels, dtype, stated = _header(path)
    if pixel_size is not None:
        size = np.broadcast_to(np.asarray(pixel_size, dtype=float).ravel(), (2,))
        if not np.all(np.isfinite(size)) or np.any(size <= 0):
            msg = f"pixel_size must be > 0, got {pixel_size!r}"
            raise ValueError(msg)
        spacing, source = (float(size[0]), float(size[1])), "given"
    elif stated is not None and size_from_file:
        spacing, source = (stated, stated), "file"
    else:
        spacing, source = (1.0, 1.0), "none"
    return ImageFile(path, tuple(shape), channels, dtype, spacing, tuple(origin), source)


def read_folder_sidecar(folder) -> dict:
    """What a folder's ``images.json`` says about its images (an empty dict without one).

    Parameters
    ----------
    folder : str or Path

    Returns
    -------
    dict
        Any of ``pixel_size`` (float or (float, float), > 0), ``origin``
        ((float, float): the centre of every image's first pixel), ``labels``
        (bool: the images are label maps), ``units`` (str), ``description``.

    Raises
    ------
    ValueError
        Malformed JSON, an unknown key or a bad value, naming the file.

    Examples
    --------
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / SIDECAR).write_text('{"pixel_size": 2, "origin": [-0.5, 1]}')
    >>> read_folder_sidecar(folder)
    {'pixel_size': (2.0, 2.0), 'origin': (-0.5, 1.0)}
    """
    path = Path(folder) / SIDECAR
    if not path.is_file():
        return {}
    try:
        found = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        msg = f"{path}: not valid JSON ({exc})"
        raise ValueError(msg) from None
    if not isinstance(found, dict) or set(found) - _SIDECAR_KEYS:
        unknown = sorted(set(found) - _SIDECAR_KEYS) if isinstance(found, dict) else found
        msg = f"{path}: expected an object with keys {', '.join(sorted(_SIDECAR_KEYS))}, got {unknown!r}"
        raise ValueError(msg)
    out = {}
    for key, count in (("pixel_size", 2), ("origin", 2)):
        if key in found:
            values = np.broadcast_to(np.asarray(found[key], dtype=object).ravel(), (count,)) \
                if np.size(found[key]) == 1 else np.asarray(found[key], dtype=object).ravel()
            ok = values.size == count and all(isinstance(v, int | float) and not isinstance(v, bool)
                                              and np.isfinite(v) for v in values)
            if not ok or (key == "pixel_size" and min(values) <= 0):
                kind = "a number > 0 or two" if key == "pixel_size" else "two finite numbers"
                msg = f"{path}: {key} must be {kind}, got {found[key]!r}"
                raise ValueError(msg)
            out[key] = (float(values[0]), float(values[1]))
    if "labels" in found:
        if not isinstance(found["labels"], bool):
            msg = f"{path}: labels must be true or false, got {found['labels']!r}"
            raise ValueError(msg)
        out["labels"] = found["labels"]
    for key in ("units", "description"):
        if key in found:
            out[key] = str(found[key])
    return out


def read_image_folder(folder, *, pixel_size=None, pattern: str | None = None,
                      origin=None) -> list[ImageFile]:
    """List a folder's section images, one per section, ordered as the stack.

    Parameters
    ----------
    folder : str or Path
    pixel_size : float or (float, float), optional
        The pixel size of every image. Default: the folder's ``images.json``
        (:func:`read_folder_sidecar`), else what the files state (then they
        must all state the same, or none, which means 1 per pixel).
    pattern : str, optional
        A glob (``"*.tif"``); default every PNG, JPEG and TIFF file.
    origin : (float, float), optional
        The centre of every image's first pixel; default the ``images.json``'s,
        else ``(0, 0)``.

    Returns
    -------
    list of ImageFile
        In natural order of the file names (``s2`` before ``s10``).

    Raises
    ------
    ValueError
        No image in the folder, images of different pixel sizes (or some
        with a size and some without) and no `pixel_size` (naming them).

    Examples
    --------
    >>> import tempfile
    >>> from PIL import Image
    >>> folder = Path(tempfile.mkdtemp())
    >>> for k in (1, 2, 10):
    ...     Image.fromarray(np.full((4, 6), k, np.uint8)).save(folder / f"s{k}.png")
    >>> [f.path.name for f in read_image_folder(folder, pixel_size=2.0)]
    ['s1.png', 's2.png', 's10.png']
    """
    folder = Path(folder)
    if not folder.is_dir():
        msg = f"{folder}: not a folder of section images"
        raise ValueError(msg)
    paths = folder.glob(pattern) if pattern else (p for p in folder.iterdir()
                                                   if p.suffix.lower() in IMAGE_SUFFIXES)
    paths = sorted((p for p in paths if p.is_file()), key=lambda p: _natural(p.name))
    if not paths:
        wanted = pattern or ", ".join(IMAGE_SUFFIXES)
        msg = f"{folder}: no section images ({wanted})"
        raise ValueError(msg)
    sidecar = read_folder_sidecar(folder)
    if pixel_size is None and "pixel_size" in sidecar:
        pixel_size = sidecar["pixel_size"]
    origin = _pair_of(origin if origin is not None else sidecar.get("origin", (0.0, 0.0)), "origin")
    files = [_image_file(p, pixel_size, origin) for p in paths]
    if pixel_size is None:
        sizes: dict[str, list[str]] = {}
        for f in files:
            key = f"{f.spacing[0]:g}" if f.pixel_size_source == "file" else "none stated"
            sizes.setdefault(key, []).append(f.path.name)
        if len(sizes) > 1:
            listed = "; ".join(f"{size}: {', '.join(names[:5])}{' ...' if len(names) > 5 else ''}"
                               for size, names in sizes.items())
            msg = (f"{folder}: the images have different pixel sizes ({listed}); "
                   "state the pixel size (pixel_size=)")
            raise ValueError(msg)
    return files


def _pair_of(value, name: str) -> tuple[float, float]:
    values = np.asarray(value, dtype=float).ravel()
    if values.size != 2 or not np.all(np.isfinite(values)):
        msg = f"{name} must be two finite numbers, got {value!r}"
        raise ValueError(msg)
    return (float(values[0]), float(values[1]))


def _series_file(path: Path) -> Path:
    if path.is_dir():
        found = sorted([*path.glob("*.ser"), *path.glob("*.jser")])
        if len(found) != 1:
            msg = f"{path}: expected one .ser or .jser series file in the folder, found {len(found)}"
            raise ValueError(msg)
        return found[0]
    return path


def read_series_images(path, *, pixel_size=None) -> list[ImageFile | None]:
    """The section images a RECONSTRUCT or PyReconstruct series references, one per section.

    Parameters
    ----------
    path : str or Path
        A ``.ser`` (RECONSTRUCT) or ``.jser`` (PyReconstruct) file, or a
        folder holding one.
    pixel_size : float, optional
        Overrides the series' ``mag`` (length per pixel).

    Returns
    -------
    list of ImageFile or None
        In the order of the sections of :func:`sectiontps.io.read_reconstruct_series`
        / :func:`sectiontps.io.read_pyreconstruct` (by section number); None
        for a section that references no image. Each is placed in its
        section's image frame (see the module docstring).

    Raises
    ------
    ValueError
        A referenced image that does not exist: naming the section and the
        file expected.

    Examples
    --------
    >>> import json, tempfile
    >>> from PIL import Image
    >>> folder = Path(tempfile.mkdtemp())
    >>> Image.fromarray(np.zeros((10, 20), np.uint8)).save(folder / "s0.png")
    >>> section = {"src": "s0.png", "mag": 0.5, "thickness": 0.1, "tforms": {}, "contours": {}}
    >>> _ = (folder / "demo.jser").write_text(json.dumps({"series": {}, "sections": [section]}))
    >>> image = read_series_images(folder / "demo.jser")[0]
    >>> image.shape, image.spacing, image.origin
    ((10, 20), (0.5, -0.5), (0.25, 4.75))
    """
    path = _series_file(Path(path))
    if path.suffix.lower() == ".jser":
        entries = _pyreconstruct_images(path)
    elif path.suffix.lower() == ".ser":
        entries = _reconstruct_images(path)
    else:
        msg = f"{path}: not a series file (.ser for RECONSTRUCT, .jser for PyReconstruct)"
        raise ValueError(msg)
    images = []
    for number, src, mag in entries:
        if src is None:
            images.append(None)
            continue
        if not src.is_file():
            named = f" ({path.stem}.{number})" if path.suffix.lower() == ".ser" else ""
            msg = f"{path}: section {number}{named} references the image {src}, which does not exist"
            raise ValueError(msg)
        step = float(pixel_size) if pixel_size is not None else mag
        shape, channels, dtype, _ = _header(src)
        rows = shape[0]
        images.append(ImageFile(src, tuple(shape), channels, dtype, (step, -step),
                                (0.5 * step, (rows - 0.5) * step),
                                "given" if pixel_size is not None else "series"))
    return images


def _reconstruct_images(ser: Path) -> list[tuple[int, Path | None, float]]:
    from .reconstruct import _float, _parse_xml, _section_files

    entries = []
    for number, file in _section_files(ser).items():
        root = _parse_xml(file)
        found = [c for t in root.children if t.tag == "Transform" for c in t.children if c.tag == "Image"]
        if not found or not found[0].attrs.get("src"):
            entries.append((number, None, 1.0))
            continue
        mag = _float(file, found[0], "mag")
        entries.append((number, ser.parent / found[0].attrs["src"], mag))
    return entries


def _pyreconstruct_images(jser: Path) -> list[tuple[int, Path | None, float]]:
    from .pyreconstruct import _load_layout

    layout = _load_layout(jser)
    src_dir = layout.series.get("src_dir") or ""
    folder = Path(src_dir) if Path(src_dir).is_absolute() else jser.parent / src_dir
    if not folder.is_dir():  # a project moved: PyReconstruct looks beside the series too
        folder = jser.parent
    entries = []
    for number, where, section in layout.entries:
        src = section.get("src")
        if not src:
            entries.append((number, None, 1.0))
            continue
        mag = section.get("mag", 1.0)
        if not isinstance(mag, int | float) or not mag > 0:
            msg = f"{jser}: {where}.mag must be a positive number, got {mag!r}"
            raise ValueError(msg)
        entries.append((number, folder / src, float(mag)))
    return entries


# ---- writing ------------------------------------------------------------------------------

_NRRD_TYPES = {"uint8": "uint8", "int8": "int8", "uint16": "uint16", "int16": "int16", "uint32": "uint32",
               "int32": "int32", "uint64": "uint64", "int64": "int64", "float32": "float",
               "float64": "double"}


class NrrdSlabWriter:
    """Write an NRRD volume slice by slice: ``writer[k] = plane`` for k = 0, 1, 2, ...

    The header (LPS space, space directions and origin of `grid`) is written
    at once; each slice is appended (raw, or compressed as it comes with
    ``encoding="gzip"``), so only one slice is ever in memory. Hand it to
    :func:`sectiontps.resample.resample_sections` as ``out``.

    Parameters
    ----------
    path : str or Path
        The ``.nrrd`` file (written in full, or removed, by the ``with`` block).
    grid : VolumeGrid
    dtype : numpy dtype
    channels : int, default: 1
        3 or 4 for RGB(A): the first NRRD axis, of kind ``RGB-color`` / ``RGBA-color``.
    encoding : {"raw", "gzip"}, default: "raw"

    Examples
    --------
    >>> import tempfile
    >>> grid = VolumeGrid((0, 0, 0), (0.5, 0.5, 2.0), (2, 3, 4))
    >>> path = Path(tempfile.mkdtemp()) / "v.nrrd"
    >>> with NrrdSlabWriter(path, grid, np.uint8) as volume:
    ...     volume[0] = np.zeros((3, 4), np.uint8)
    ...     volume[1] = np.ones((3, 4), np.uint8)
    >>> path.read_bytes().split(b"\\n")[4]
    b'space: left-posterior-superior'
    """

    def __init__(self, path, grid: VolumeGrid, dtype, channels: int = 1, *, encoding: str = "raw"):
        self.path = Path(path)
        self.grid = grid
        self.dtype = np.dtype(dtype).newbyteorder("<")
        if self.dtype.name not in _NRRD_TYPES:
            msg = f"dtype {np.dtype(dtype)} cannot be written to NRRD (one of {', '.join(_NRRD_TYPES)})"
            raise ValueError(msg)
        if encoding not in ("raw", "gzip"):
            msg = f"encoding must be 'raw' or 'gzip', got {encoding!r}"
            raise ValueError(msg)
        self.channels = int(channels)
        self.shape = grid.shape + ((self.channels,) if self.channels > 1 else ())
        self._next = 0
        self._encoding = encoding
        self._file = None
        self._compressor = None

    def header(self) -> bytes:
        """The NRRD header.

        Returns
        -------
        bytes
            ASCII text ending with the blank line that separates it from the
            data.

        Examples
        --------
        >>> import tempfile
        >>> grid = VolumeGrid((0, 0, 0), (0.5, 0.5, 2.0), (2, 3, 4))
        >>> writer = NrrdSlabWriter(Path(tempfile.mkdtemp()) / "v.nrrd", grid, np.uint8)
        >>> [line for line in writer.header().decode().splitlines() if line.startswith("sizes")]
        ['sizes: 4 3 2']
        """
        (ox, oy, oz), (sx, sy, sz), (nz, ny, nx) = self.grid.origin, self.grid.spacing, self.grid.shape
        sizes, kinds, directions = f"{nx} {ny} {nz}", "domain domain domain", \
            f"({sx!r},0,0) (0,{sy!r},0) (0,0,{sz!r})"
        if self.channels > 1:
            kind = {3: "RGB-color", 4: "RGBA-color"}.get(self.channels, "vector")
            sizes, kinds, directions = f"{self.channels} {sizes}", f"{kind} {kinds}", f"none {directions}"
        lines = [
            "NRRD0004",
            "# Complete NRRD file format specification at:",
            "# http://teem.sourceforge.net/nrrd/format.html",
            f"type: {_NRRD_TYPES[self.dtype.name]}",
            "space: left-posterior-superior",
            f"dimension: {4 if self.channels > 1 else 3}",
            f"sizes: {sizes}",
            f"space directions: {directions}",
            f"kinds: {kinds}",
            "endian: little",
            f"encoding: {self._encoding}",
            f"space origin: ({ox!r},{oy!r},{oz!r})",
        ]
        return ("\n".join(lines) + "\n\n").encode("ascii")

    def __enter__(self) -> NrrdSlabWriter:
        self._file = open(self.path, "wb")
        self._file.write(self.header())
        if self._encoding == "gzip":
            self._compressor = zlib.compressobj(6, zlib.DEFLATED, 31)
        return self

    def __setitem__(self, k: int, plane) -> None:
        if self._file is None:
            msg = "NrrdSlabWriter: write inside its with block"
            raise ValueError(msg)
        if k != self._next:
            msg = f"NrrdSlabWriter writes slices in order: expected slice {self._next}, got {k}"
            raise ValueError(msg)
        plane = np.ascontiguousarray(plane, dtype=self.dtype)
        if plane.shape != self.shape[1:]:
            msg = f"slice {k} must have shape {self.shape[1:]}, got {plane.shape}"
            raise ValueError(msg)
        data = plane.tobytes()
        self._file.write(self._compressor.compress(data) if self._compressor else data)
        self._next += 1

    def __exit__(self, kind, value, traceback):
        if self._compressor is not None:
            self._file.write(self._compressor.flush())
        self._file.close()
        self._file = None
        if kind is None and self._next != self.grid.shape[0]:
            self.path.unlink()
            msg = f"{self.path}: only {self._next} of {self.grid.shape[0]} slices written; file removed"
            raise ValueError(msg)
        if kind is not None:
            self.path.unlink(missing_ok=True)
        return False


def write_volume(path, volume, grid: VolumeGrid, *, encoding: str = "gzip") -> Path:
    """Write a resampled volume: ``.nrrd`` (pure Python), ``.nii``/``.nii.gz``/``.mha``/``.mhd`` (SimpleITK).

    Parameters
    ----------
    path : str or Path
    volume : (nz, ny, nx) or (nz, ny, nx, channels) ndarray
    grid : VolumeGrid
        Its lattice (``ResampledStack.grid``).
    encoding : {"gzip", "raw"}, default: "gzip"
        NRRD only.

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile
    >>> grid = VolumeGrid((1.0, 2.0, 3.0), (0.5, 0.5, 2.0), (2, 3, 4))
    >>> path = write_volume(Path(tempfile.mkdtemp()) / "v.nrrd", np.ones((2, 3, 4), np.uint8), grid)
    >>> b"space origin: (1.0,2.0,3.0)" in path.read_bytes()
    True
    """
    path = Path(path)
    volume = np.asarray(volume)
    channels = volume.shape[3] if volume.ndim == 4 else 1
    if volume.shape[:3] != grid.shape or volume.ndim not in (3, 4):
        msg = f"volume shape {volume.shape} does not match the grid {grid.shape} (+ channels)"
        raise ValueError(msg)
    name = path.name.lower()
    if name.endswith(".nrrd"):
        with NrrdSlabWriter(path, grid, volume.dtype, channels, encoding=encoding) as out:
            for k in range(grid.shape[0]):
                out[k] = volume[k]
        return path
    if name.endswith((".nii", ".nii.gz", ".mha", ".mhd")):
        try:
            import SimpleITK as sitk
        except ImportError:
            msg = f"writing {path.name} needs SimpleITK (pip install SimpleITK); .nrrd needs nothing"
            raise ImportError(msg) from None
        image = sitk.GetImageFromArray(volume, isVector=channels > 1)
        image.SetSpacing(grid.spacing)
        image.SetOrigin(grid.origin)
        image.SetDirection((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
        sitk.WriteImage(image, str(path), useCompression=name.endswith((".mha", ".mhd")))
        return path
    msg = f"{path.name}: unknown volume format (.nrrd, .nii, .nii.gz, .mha, .mhd; .vti through the filters)"
    raise ValueError(msg)
