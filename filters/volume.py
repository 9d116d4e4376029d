"""Section images -> ``volume.nrrd`` and ``volume.png``: behind ``--images`` and ``sectiontps resample``.

The application side of :func:`sectiontps.resample.resample_sections`: it
finds each section's image (a folder, a series' own images, the bundled
demo's), takes each section's alignment from what ``sectiontps reconstruct``
wrote (``aligned.vtm`` and ``sections.csv``) or from a series' stored
alignment, resamples the images one section at a time straight into
``volume.nrrd`` (gzip, LPS header, read by 3D Slicer, pynrrd and SimpleITK)
and draws ``volume.png``: three orthogonal slices of the volume as acquired
(each image where it lay on its slide) above the same three slices aligned.

Every check that needs only the files (an image missing, sizes, kinds, the
memory the volume needs) is made by :func:`check_images` and
:func:`volume_grid` before any resampling; their ``ValueError`` names the
section, the file, the size.
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sectiontps.contours import numbered
from sectiontps.io.images import IMAGE_SUFFIXES, read_folder_sidecar, read_image_folder, read_series_images
from sectiontps.resample import (
    ResampleWarning,
    SectionWarp,
    StackDeformation,
    VolumeGrid,
    covering_grid,
    resample_sections,
    spline_from_array,
)

__all__ = [
    "IMAGE_TRANSFORMS",
    "LABEL_VALUES",
    "PICTURE_FILE",
    "VOLUME_FILE",
    "SectionImages",
    "aligned_contours",
    "aligned_transforms",
    "deformation_transforms",
    "demo_images",
    "folder_images",
    "read_transforms",
    "render_volume",
    "series_images",
    "write_volume_files",
]

#: The volume written beside the surfaces.
VOLUME_FILE = "volume.nrrd"
#: The picture of the volume before and after alignment.
PICTURE_FILE = "volume.png"
#: An integer grey image with at most this many distinct values is taken for a label map.
LABEL_VALUES = 64
#: The picture shows the contours' region widened by this fraction of its size.
PICTURE_MARGIN = 0.08
#: Nominal compression factors closer to 1 than this leave the sections unstretched.
NO_COMPRESSION = 1e-12
#: What the images are pulled through (``--image-transform``): each section's alignment (rigid, its
#: compression undone; a series' stored alignment as stored), or also the pairwise splines of the
#: registration composed towards the reference (:class:`sectiontps.resample.StackDeformation`),
#: which only an aligned stack (``aligned.vtm``) carries.
IMAGE_TRANSFORMS = ("rigid", "deformation")
#: Field data of ``aligned.vtm``'s blocks that the deformation reads
#: (``filters.resample.deformation_fields`` writes them).
PAIR_FIELDS = ("PairNeighbour", "PairStepMatrix", "DecompressionMatrix")


@dataclass(frozen=True)
class SectionImages:
    """The image of every section, and what is known about them.

    Attributes
    ----------
    images : list of ImageFile or None
        One per section, in stack order (None: no image).
    source : str
        Where they came from (a folder, a series), for messages.
    labels : bool or None
        What the images' ``images.json`` says (None: not stated).
    units : str or None
        The length unit the folder states.
    """

    images: list
    source: str
    labels: bool | None = None
    units: str | None = None


# ---- finding the images ------------------------------------------------------------------


def folder_images(folder, names, *, pixel_size=None) -> SectionImages:
    """The images of a folder matched to the sections `names`.

    Files named as the sections (``section_026.png`` for a section
    ``section_026``) are matched by name; otherwise a folder with exactly
    one image per section is matched in order (natural order of the file
    names).

    Parameters
    ----------
    folder : str or Path
    names : sequence of str
        The sections' names (block names of the stack), in stack order.
    pixel_size : float, optional
        Overrides the folder's ``images.json`` and the files' own sizes.

    Returns
    -------
    SectionImages

    Raises
    ------
    ValueError
        A section without its image (naming the section and the file
        expected), a count that does not match, images of different pixel
        sizes and no `pixel_size`.
    """
    folder = Path(folder)
    files = read_image_folder(folder, pixel_size=pixel_size)
    sidecar = read_folder_sidecar(folder)
    by_stem = {f.path.stem: f for f in files}
    named = [n for n in names if n in by_stem]
    if named:
        missing = [(k, n) for k, n in enumerate(names) if n not in by_stem]
        if missing:
            k, name = missing[0]
            more = f" (and {len(missing) - 1} more sections)" if len(missing) > 1 else ""
            msg = (f"section {k} ({name}) has no image in {folder}: expected {folder / name}"
                   f"{IMAGE_SUFFIXES[0]} (or {', '.join(IMAGE_SUFFIXES[1:])}){more}")
            raise ValueError(msg)
        images = [by_stem[n] for n in names]
    elif len(files) == len(names):
        images = list(files)
    else:
        msg = (f"{folder} has {len(files)} images for {len(names)} sections: name them as the sections "
               f"({names[0]}{IMAGE_SUFFIXES[0]}, ...) or give one per section, in stack order")
        raise ValueError(msg)
    return SectionImages(images, str(folder), sidecar.get("labels"), sidecar.get("units"))


def series_images(series_path, *, pixel_size=None) -> SectionImages:
    """The images a RECONSTRUCT or PyReconstruct series references (``src``, ``mag``).

    Raises
    ------
    ValueError
        A referenced image that does not exist (naming the section and the
        file), or no section that references an image.
    """
    images = read_series_images(series_path, pixel_size=pixel_size)
    if all(image is None for image in images):
        msg = f"{series_path}: no section references an image; give a folder of images with --images"
        raise ValueError(msg)
    return SectionImages(images, f"the images of {series_path}")


def demo_images(names, kind: str = "stain") -> SectionImages:
    """The bundled demo's section images (``data/demo_images/stain`` or ``labels``)."""
    from sectiontps.data import DEMO_STACK

    return folder_images(Path(DEMO_STACK).parent / "demo_images" / kind, names)


def check_images(found: SectionImages) -> tuple[int, np.dtype]:
    """Channels and dtype every image shares; ``ValueError`` naming the sections that differ."""
    present = [(k, im) for k, im in enumerate(found.images) if im is not None]
    grey = [k for k, im in present if im.channels == 1]
    colour = [k for k, im in present if im.channels > 1]
    if grey and colour:
        msg = (f"{found.source}: grey and colour (RGB) images are mixed: "
               f"{numbered('section', grey, limit=8, verb=('is', 'are'))} grey, "
               f"{numbered('section', colour, limit=8)} colour ({found.images[colour[0]].path.name}); "
               "convert them to one kind")
        raise ValueError(msg)
    kinds = {(im.channels, np.dtype(im.dtype)) for _, im in present}
    if len(kinds) > 1:
        kinds_text = ", ".join(f"{c} channel(s) of {d}" for c, d in sorted(kinds, key=str))
        msg = f"{found.source}: the images differ in kind ({kinds_text}); convert them to one"
        raise ValueError(msg)
    return kinds.pop()


def are_labels(found: SectionImages, labels: bool | None = None) -> bool:
    """Whether the images are label maps: as given, as ``images.json`` says, else detected.

    Detected: grey integer images whose first image holds at most
    :data:`LABEL_VALUES` distinct values (a stained or photographed section
    has hundreds).
    """
    if labels is not None:
        return bool(labels)
    if found.labels is not None:
        return found.labels
    first = next((im for im in found.images if im is not None), None)
    if first is None or first.channels != 1 or np.dtype(first.dtype).kind not in "uib":
        return False
    return np.unique(first.load().pixels).size <= LABEL_VALUES


# ---- the transforms -----------------------------------------------------------------------


def _plane(values) -> np.ndarray:
    m = np.asarray(values, dtype=float).reshape(4, 4)
    return m[np.ix_([0, 1, 3], [0, 1, 3])]


def _stretch(factor: float, direction_deg: float, centre) -> np.ndarray:
    """3x3: stretch by 1 / factor along the direction, about `centre` (the compression undone)."""
    a = math.radians(direction_deg)
    u = np.array([math.cos(a), math.sin(a)])
    m = np.eye(3)
    m[:2, :2] += (1.0 / factor - 1.0) * np.outer(u, u)
    m[:2, 2] = np.asarray(centre) - m[:2, :2] @ np.asarray(centre)
    return m


def _number(row: dict, key: str) -> float | None:
    value = (row or {}).get(key, "")
    try:
        return float(value) if str(value).strip() else None
    except ValueError:
        return None


def aligned_transforms(aligned, rows=None, transform: str = "rigid") -> tuple[list, list[float], list[str]]:
    """Each section's whole alignment (acquired image frame -> aligned frame), z and name.

    Parameters
    ----------
    aligned : pyvista.MultiBlock
        The aligned stack ``sectiontps reconstruct`` wrote (``aligned.vtm``):
        each block's ``AlignedMatrix``.
    rows : list of dict, optional
        The rows of its ``sections.csv``. With a compression correction the
        contours were stretched by ``1 / Compression`` along the section's
        ``SectionCuttingDirectionDeg`` about their centroid before the rigid
        alignment; the images get the same stretch (its centre: the block's
        aligned points' mean mapped back).
    transform : {"rigid", "deformation"}, default: "rigid"
        ``"deformation"``: each section's :class:`~sectiontps.resample.SectionWarp`
        instead of its matrix (:func:`deformation_transforms`).

    Returns
    -------
    transforms, z, names
        ``transforms``: (3, 3) arrays, or SectionWarp with ``"deformation"``.

    Raises
    ------
    ValueError
        A block without ``AlignedMatrix``, a compressed stack without its rows,
        an unknown `transform`, a block without its pair (``"deformation"``).
    """
    _check_transform(transform)
    matrices, z, names = [], [], []
    for k in range(aligned.n_blocks):
        block = aligned[k]
        name = aligned.get_block_name(k) or f"section {k}"
        fields = block.field_data if block is not None else {}
        if block is None or "AlignedMatrix" not in fields:
            msg = (f"aligned section {k} ({name}) has no AlignedMatrix: give the aligned.vtm of "
                   "sectiontps reconstruct")
            raise ValueError(msg)
        matrix = _plane(fields["AlignedMatrix"])
        compression = np.ravel(np.asarray(fields["Compression"], float)) if "Compression" in fields else ()
        if len(compression) and abs(compression[0] - 1.0) > NO_COMPRESSION and block.n_cells:
            row = rows[k] if rows is not None and k < len(rows) else None
            direction = _number(row, "SectionCuttingDirectionDeg")
            if direction is None:
                msg = (f"aligned section {k} ({name}) was corrected for compression, and its direction "
                       "is in sections.csv (SectionCuttingDirectionDeg): keep sections.csv beside "
                       "aligned.vtm")
                raise ValueError(msg)
            centre = np.linalg.solve(matrix, [*np.asarray(block.points)[:, :2].mean(axis=0), 1.0])[:2]
            matrix = matrix @ _stretch(compression[0], direction, centre)
        matrices.append(matrix)
        z.append(float(np.asarray(block.points)[:, 2].mean()) if block.n_points
                 else float(np.ravel(fields["SectionZ"])[0]))
        names.append(name)
    if transform == "deformation":
        matrices = deformation_transforms(aligned)
    return matrices, z, names


def _check_transform(transform: str) -> None:
    if transform not in IMAGE_TRANSFORMS:
        msg = f"transform must be one of {', '.join(IMAGE_TRANSFORMS)}, got {transform!r}"
        raise ValueError(msg)


def _field_matrix(fields, key: str, shape, what: str) -> np.ndarray:
    values = np.asarray(fields[key], dtype=float).ravel()
    if values.size != math.prod(shape) or not np.all(np.isfinite(values)):
        msg = f"{what}: its {key} must be {math.prod(shape)} finite values, got {values.size}"
        raise ValueError(msg)
    return values.reshape(shape)


def deformation_transforms(aligned) -> list[SectionWarp]:
    """Per block of an aligned stack, its pull through the pairwise splines composed towards the reference.

    What ``ResampleSections``' ``Transform`` deformation applies, read from
    the field data ``sectiontps reconstruct`` writes on every block of
    ``aligned.vtm``: ``AlignedMatrix``, ``AlignedRigidMatrix``,
    ``PairNeighbour``, ``PairStepMatrix``, ``DecompressionMatrix`` and, where
    the pair has a spline, ``PairSpline``.

    Parameters
    ----------
    aligned : pyvista.MultiBlock
        ``aligned.vtm``, its blocks in the stack's order.

    Returns
    -------
    list of SectionWarp
        Aligned frame -> image frame, one per block.

    Raises
    ------
    ValueError
        A block without its pair's fields (naming the blocks), a neighbour
        outside the stack, a spline that does not read.
    """
    count = aligned.n_blocks
    lacking, neighbours, steps, splines, frames = [], [], [], [], []
    for k in range(count):
        block = aligned[k]
        fields = block.field_data if block is not None else {}
        what = f"aligned section {k} ({aligned.get_block_name(k) or k})"
        if block is None or any(key not in fields for key in ("AlignedMatrix", *PAIR_FIELDS)):
            lacking.append(k)
            continue
        applied = _plane(_field_matrix(fields, "AlignedMatrix", (4, 4), what))
        rigid = (_plane(_field_matrix(fields, "AlignedRigidMatrix", (4, 4), what))
                 if "AlignedRigidMatrix" in fields else applied)
        neighbour = int(np.ravel(fields["PairNeighbour"])[0])
        if not -1 <= neighbour < count:
            msg = f"{what} names a PairNeighbour {neighbour} outside the {count} sections"
            raise ValueError(msg)
        neighbours.append(neighbour)
        steps.append(_field_matrix(fields, "PairStepMatrix", (3, 3), what))
        splines.append(spline_from_array(np.asarray(fields["PairSpline"]), f"{what}: its PairSpline")
                       if "PairSpline" in fields else None)
        stored = np.linalg.solve(rigid, applied)  # acquired -> the frame it was registered in
        decompression = _field_matrix(fields, "DecompressionMatrix", (3, 3), what)
        frames.append((np.linalg.inv(rigid), np.linalg.inv(decompression @ stored)))
    if lacking:
        msg = (f"aligned {numbered('section', lacking, limit=8, verb=('has', 'have'))} no "
               f"{', '.join(PAIR_FIELDS)}: the "
               "deformation needs the aligned.vtm of sectiontps reconstruct (run it again to write them)")
        raise ValueError(msg)
    deformation = StackDeformation(neighbours, steps, splines)
    return [SectionWarp(deformation, k, before, after) for k, (before, after) in enumerate(frames)]


def table_transforms(rows) -> tuple[list[np.ndarray], list[float], list[str]]:
    """The alignments of a ``sections.csv`` alone (no ``aligned.vtm`` beside it).

    The misalignment ``RotationDeg``, ``TranslationX``, ``TranslationY``
    about ``CentroidX``, ``CentroidY`` inverted, after the compression
    stretch about the centroid (the contours' mean, which the table rounds:
    within a pixel of what ``aligned.vtm`` gives).
    """
    matrices, z, names = [], [], []
    for k, row in enumerate(rows):
        values = {key: _number(row, key) for key in ("Z", "RotationDeg", "TranslationX", "TranslationY",
                                                       "CentroidX", "CentroidY")}
        name = str(row.get("Name", f"section {k}"))
        if values["Z"] is None:
            msg = f"sections.csv row {k + 1} ({name}) has no Z"
            raise ValueError(msg)
        if any(v is None for v in values.values()):  # no contours: no transform, left where it lay
            misalignment = np.eye(3)
        else:
            a = math.radians(values["RotationDeg"])
            rotation = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            c = np.array([values["CentroidX"], values["CentroidY"]])
            misalignment = np.eye(3)
            misalignment[:2, :2] = rotation
            shift = np.array([values["TranslationX"], values["TranslationY"]])
            misalignment[:2, 2] = c + shift - rotation @ c
        matrix = np.linalg.inv(misalignment)
        factor, direction = _number(row, "Compression"), _number(row, "SectionCuttingDirectionDeg")
        if factor is not None and direction is not None and abs(factor - 1.0) > NO_COMPRESSION:
            centre = misalignment @ [values["CentroidX"], values["CentroidY"], 1.0]
            matrix = matrix @ _stretch(factor, direction, centre[:2])
        matrices.append(matrix)
        z.append(values["Z"])
        names.append(name.split("(")[-1].rstrip(")") if "(" in name else name)
    return matrices, z, names


def read_rows(path) -> list[dict]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def aligned_contours(aligned) -> list:
    """Per block of an aligned stack, its contour points ``(m, 2)`` in the aligned frame (None: none)."""
    return [np.asarray(aligned[k].points)[:, :2] if aligned[k] is not None and aligned[k].n_cells else None
            for k in range(aligned.n_blocks)]


def read_transforms(path, transform: str = "rigid"):
    """The alignment ``sectiontps resample`` applies: ``(transforms, z, names, contours, series or None)``.

    ``contours`` holds each section's aligned contour points (None where
    there are none, or a table alone), for the picture.

    Parameters
    ----------
    path : str or Path
        An ``aligned.vtm`` (with the ``sections.csv`` beside it), the output
        folder of ``sectiontps reconstruct`` (its ``aligned.vtm``), a
        ``sections.csv``, or a RECONSTRUCT / PyReconstruct series (its stored
        alignment: exact, also for RECONSTRUCT's polynomials).
    transform : {"rigid", "deformation"}, default: "rigid"
        ``"deformation"`` needs an ``aligned.vtm`` (:func:`aligned_transforms`).

    Raises
    ------
    ValueError
        Anything else, a file that does not hold what it should, or
        ``"deformation"`` from a series or a ``sections.csv`` alone (no pairwise
        splines).
    """
    from .stack_files import is_series, read_series, read_stack

    _check_transform(transform)
    p = Path(path)
    if transform == "deformation" and is_series(p):
        msg = (f"{p}: the deformation needs the pairwise splines of the aligned.vtm of sectiontps "
               "reconstruct; a series holds only its stored alignment")
        raise ValueError(msg)
    if is_series(p):
        series = read_series(p)
        sections = list(series.sections)
        names = [f"section_{s.index:03d}" for s in sections]
        contours = [s.to_section(np.vstack([t.points for t in s.traces])) if s.traces else None
                    for s in sections]
        return sections, [float(s.z) for s in sections], names, contours, p
    if p.is_dir() and (p / "aligned.vtm").is_file():
        p = p / "aligned.vtm"
    if p.suffix.lower() == ".vtm":
        table = p.with_name("sections.csv")
        rows = read_rows(table) if table.is_file() else None
        aligned = read_stack(p)
        return (*aligned_transforms(aligned, rows, transform), aligned_contours(aligned), None)
    if p.suffix.lower() == ".csv":
        stack = p.with_name("aligned.vtm")
        if stack.is_file():
            aligned = read_stack(stack)
            return (*aligned_transforms(aligned, read_rows(p), transform), aligned_contours(aligned), None)
        if transform == "deformation":
            msg = (f"{p} holds only the rigid alignment: the deformation needs the pairwise splines of the "
                   f"aligned.vtm of sectiontps reconstruct (keep it beside {p.name}, or give it)")
            raise ValueError(msg)
        rows = read_rows(p)
        if not rows or "RotationDeg" not in rows[0]:
            msg = f"{p} is not the sections.csv of sectiontps reconstruct (no column RotationDeg)"
            raise ValueError(msg)
        return (*table_transforms(rows), None, None)
    msg = (f"{p}: expected the output of sectiontps reconstruct (its folder, aligned.vtm or sections.csv) or "
           "a series (.ser, .jser)")
    raise ValueError(msg)


# ---- the volume ---------------------------------------------------------------------------


def volume_grid(images, transforms, z, *, pixel_size=None, max_bytes=None) -> VolumeGrid:
    """The lattice covering the aligned images; ``ValueError`` with the size when over `max_bytes`."""
    present = [im for im in images if im is not None]
    grid = covering_grid(images, transforms, z, pixel_size=pixel_size)
    channels, dtype = present[0].channels, np.dtype(present[0].dtype)
    need = grid.nbytes(dtype, channels)
    if max_bytes is not None and need > max_bytes:
        msg = (f"the volume would be {' x '.join(map(str, grid.shape))} voxels x {channels} channel(s) of "
               f"{dtype} ({_size(need)}), more than the memory budget of {_size(max_bytes)}: bin or crop "
               "the images, or raise --max-memory")
        raise ValueError(msg)
    return grid


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return ""


class _Slices:
    """An ``out`` for :func:`resample_sections` that keeps one row, one column and one plane.

    Each slice written (``out[k] = plane``) is passed on to `writer` (or
    dropped), and its row `j`, its column `i` and, for slice `k`, the whole
    plane are kept for the picture.
    """

    def __init__(self, shape, dtype, at, writer=None):
        self.shape, self._writer = tuple(shape), writer
        nz, ny, nx = shape[:3]
        self.i, self.j, self.k = at
        rest = tuple(shape[3:])
        self.xz = np.zeros((nz, nx, *rest), dtype)
        self.yz = np.zeros((nz, ny, *rest), dtype)
        self.xy = np.zeros((ny, nx, *rest), dtype)

    def __setitem__(self, k, plane):
        if self._writer is not None:
            self._writer[k] = plane
        self.xz[k], self.yz[k] = plane[self.j], plane[:, self.i]
        if k == self.k:
            self.xy[...] = plane


def _index(grid: VolumeGrid, point) -> tuple[int, int, int]:
    """The voxel of `grid` nearest to `point` (x, y, z), clipped into it."""
    (nz, ny, nx), out = grid.shape, []
    for value, o, s, n in zip(point, grid.origin, grid.spacing, (nx, ny, nz), strict=True):
        out.append(int(np.clip(round((value - o) / s), 0, n - 1)))
    return tuple(out)


def write_volume_files(found: SectionImages, transforms, z, out_dir, *, labels: bool | None = None,
                       pixel_size=None, contours=None, max_bytes=None, picture: bool = True,
                       units=None, transform: str = "rigid") -> dict:
    """Resample the section images into ``out_dir/volume.nrrd``; draw ``volume.png``; return a summary.

    Parameters
    ----------
    found : SectionImages
    transforms : sequence of (3, 3) array_like, Section or SectionWarp
        Per section: acquired image frame -> aligned frame (a SectionWarp:
        aligned -> image, the composed splines).
    z : sequence of float
    out_dir : Path
    labels : bool, optional
        Label maps (nearest, never blended); default :func:`are_labels`.
    pixel_size : float, optional
        The output pixel size (default the images').
    contours : sequence of (m, 2) array_like or None, optional
        Per section, its contour points in the aligned frame: the picture
        shows the region around them and cuts through their centre (the
        unaligned views where they lay); default the whole volume.
    max_bytes : int, optional
        Refuse a volume larger than this (the size it needs in the message).
    picture : bool, default: True
    units : str, optional
        The length unit for the picture's axes.
    transform : {"rigid", "deformation"}, default: "rigid"
        What `transforms` are (:data:`IMAGE_TRANSFORMS`), for the summary.

    Returns
    -------
    dict
        ``file``, ``shape`` (nz, ny, nx), ``spacing``, ``origin``, ``dtype``,
        ``channels``, ``labels``, ``interpolation``, ``transform``, ``source``,
        ``missing``, ``warnings``.
    """
    from sectiontps.io.images import NrrdSlabWriter

    _check_transform(transform)
    out_dir = Path(out_dir)
    channels, dtype = check_images(found)
    is_labels = are_labels(found, labels)
    interpolation = "nearest" if is_labels else "linear"
    grid = volume_grid(found.images, transforms, z, pixel_size=pixel_size, max_bytes=max_bytes)
    shape = grid.shape + ((channels,) if channels > 1 else ())
    middle = grid.origin[2] + grid.spacing[2] * (grid.shape[0] // 2)
    aligned_box = _box([c for c in contours or () if c is not None and len(c)])
    if aligned_box is None:
        aligned_box = (*grid.origin[:2], *grid.bounds()[1:4:2])
    centre = 0.5 * (np.array(aligned_box[:2]) + aligned_box[2:])
    at = _index(grid, (*centre, middle))
    # each section's contours where they lay (the images' frame): an image that does not cover
    # them is reported, naming the section
    acquired = None if contours is None else [
        _to_image(t, c) if c is not None and len(c) else None
        for t, c in zip(transforms, contours, strict=True)
    ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResampleWarning)
        with NrrdSlabWriter(out_dir / VOLUME_FILE, grid, dtype, channels, encoding="gzip") as writer:
            after = _Slices(shape, dtype, at, writer)
            result = resample_sections(found.images, transforms, z, grid=grid, interpolation=interpolation,
                                       contours=acquired, out=after, max_bytes=max_bytes or 2**62)
    notes = [str(w.message) for w in caught if issubclass(w.category, ResampleWarning)]
    for note in notes:
        warnings.warn(f"volume: {note}", UserWarning, stacklevel=2)
    summary = {
        "file": VOLUME_FILE, "shape": list(grid.shape), "spacing": list(grid.spacing),
        "origin": list(grid.origin), "dtype": str(dtype), "channels": channels, "labels": is_labels,
        "interpolation": interpolation, "transform": transform, "source": found.source,
        "missing": list(result.missing), "warnings": notes,
    }
    if picture:
        before = _unaligned_slices(found, transforms, z, centre, at[2], pixel_size, interpolation, shape,
                                   dtype, _box([a for a in acquired or () if a is not None]))
        render_volume(before, (after, grid, aligned_box), out_dir / PICTURE_FILE, labels=is_labels,
                      units=units or found.units)
        summary["picture"] = PICTURE_FILE
    return summary


def _box(points) -> tuple[float, float, float, float] | None:
    """``(xmin, ymin, xmax, ymax)`` of point sets, widened by ``MARGIN`` of its size; None for none."""
    if not points:
        return None
    stacked = np.vstack([np.asarray(p, dtype=float)[:, :2] for p in points])
    lo, hi = stacked.min(axis=0), stacked.max(axis=0)
    pad = PICTURE_MARGIN * max(float(np.max(hi - lo)), 1e-9)
    return (*(lo - pad), *(hi + pad))


def _to_image(transform, points) -> np.ndarray:
    """Aligned-frame points mapped back to where they lay (acquired frame)."""
    points = np.asarray(points, dtype=float)[:, :2]
    if isinstance(transform, np.ndarray):
        back = np.linalg.solve(transform, np.vstack([points.T, np.ones(len(points))]))
        return back[:2].T
    return np.asarray(transform.to_image(points), dtype=float)


def _unaligned_slices(found, transforms, z, centre, k, pixel_size, interpolation, shape, dtype, box):
    """The same three slices with every image where it lay (identity transforms): ``(_Slices, grid, box)``."""
    identity = [np.eye(3)] * len(found.images)
    grid = covering_grid(found.images, identity, z, pixel_size=pixel_size)
    if box is None:
        s = next(s for s, im in enumerate(found.images) if im is not None)  # where the centre lay on a slide
        point = _to_image(transforms[s], [centre])[0]
        box = (*grid.origin[:2], *grid.bounds()[1:4:2])
    else:
        point = 0.5 * (np.array(box[:2]) + box[2:])
    at = _index(grid, (*point, 0.0))
    slices = _Slices(grid.shape + tuple(shape[3:]), dtype, (at[0], at[1], min(k, grid.shape[0] - 1)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResampleWarning)  # already reported by the aligned pass
        resample_sections(found.images, identity, z, grid=grid, interpolation=interpolation, out=slices,
                          max_bytes=2**62)
    return slices, grid, box


# ---- the picture --------------------------------------------------------------------------


def render_volume(before, after, filename, *, labels: bool = False, units=None) -> Path:
    """Three orthogonal slices of the volume as acquired (top) and aligned (bottom).

    Parameters
    ----------
    before, after : (slices, VolumeGrid, box)
        The slices kept while resampling (one plane xy, one xz, one yz), their
        grid and the region ``(xmin, ymin, xmax, ymax)`` to show.
    filename : Path
    labels : bool
        Label maps get a categorical colour per label; intensities are grey.
    units : str, optional
        The length unit of the axes.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .offscreen import length_unit

    unit = length_unit(units)
    colour = after[0].xy.ndim == 3
    both = np.concatenate([np.ravel(getattr(s, v)) for s, *_ in (before, after) for v in ("xy", "xz", "yz")])
    style = {} if colour else _style(both, labels)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.6), dpi=100)
    for row, ((slices, grid, box), title) in enumerate(((before, "as acquired"), (after, "aligned"))):
        x, y, z = (_edges(grid, axis) for axis in range(3))
        shown = ((box[0], box[2]), (box[1], box[3]))
        at_x, at_y = grid.origin[0] + slices.i * grid.spacing[0], grid.origin[1] + slices.j * grid.spacing[1]
        views = (
            (slices.xy, (*x, *y), "x", "y", f"the section at z = {grid.z(slices.k):.4g} {unit}"),
            (slices.xz, (*x, *z), "x", "z", f"xz slice at y = {at_y:.4g} {unit}"),
            (slices.yz, (*y, *z), "y", "z", f"yz slice at x = {at_x:.4g} {unit}"),
        )
        limits = ((shown[0], shown[1]), (shown[0], z), (shown[1], z))
        for ax, (image, extent, h, v, what), (across, up) in zip(axes[row], views, limits, strict=True):
            ax.imshow(image, extent=extent, origin="lower", interpolation="nearest", **style)
            ax.set_xlim(*across)
            ax.set_ylim(*up)
            ax.set_xlabel(f"{h} ({unit})")
            ax.set_ylabel(f"{v} ({unit})")
            ax.set_title(f"{title}: {what}", fontsize=10)
    fig.suptitle("Section images resampled into one volume, as acquired (top) and aligned (bottom): "
                 "the xz and yz slices cut across the sections", fontsize=12)
    fig.tight_layout()
    fig.savefig(filename)
    plt.close(fig)
    return Path(filename)


def _edges(grid: VolumeGrid, axis: int) -> tuple[float, float]:
    """The outer edges of the voxels along `axis` (0: x, 1: y, 2: z)."""
    half = 0.5 * grid.spacing[axis]
    low = grid.origin[axis]
    return low - half, low + (grid.shape[2 - axis] - 1) * grid.spacing[axis] + half


def _style(values: np.ndarray, labels: bool) -> dict:
    if labels:
        import matplotlib
        from matplotlib.colors import ListedColormap

        top = int(values.max()) if values.size else 1
        colours = matplotlib.colormaps["tab20"](np.arange(max(top, 1) + 1) % 20)
        colours[0] = (1.0, 1.0, 1.0, 1.0)  # the background white
        return {"cmap": ListedColormap(colours), "vmin": -0.5, "vmax": max(top, 1) + 0.5}
    lo, hi = np.percentile(values, (0.5, 99.5)) if values.size else (0, 1)
    return {"cmap": "gray", "vmin": float(lo), "vmax": float(max(hi, lo + 1))}
