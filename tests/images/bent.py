"""A stack whose one section is bent by a known spline: the deformation path's truth."""

from __future__ import annotations

import numpy as np

from sectiontps.resample import SectionImage, VolumeGrid, resample_sections
from sectiontps.tps import fit_tps

ROWS, COLS = 160, 200
#: The section (of five, 2 apart, the middle one the reference) that is bent.
BENT = 3
#: How far the bend moves the middle of the section (pixels).
BEND = 9.0
LABELS = (1, 2, 3)


def _outline(cx, cy, a, b, lobes=0.0, count=120) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 1 + lobes * np.cos(3 * t)
    return np.column_stack([cx + a * r * np.cos(t), cy + b * r * np.sin(t)])


def structures() -> dict:
    """A body (label 1) with two organs (labels 2 and 3), the truth's contours."""
    return {"body": _outline(100, 80, 70, 50, 0.08), "left": _outline(75, 78, 16, 22),
            "right": _outline(128, 85, 18, 14, 0.1)}


def raster(polygons: dict, shape=(ROWS, COLS)) -> np.ndarray:
    """Label image of the polygons, later ones on top (1, 2, ... in order)."""
    from matplotlib.path import Path as Polygon

    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    points = np.column_stack([xx.ravel(), yy.ravel()])
    labels = np.zeros(len(points), np.uint8)
    for value, points_of in enumerate(polygons.values(), start=1):
        labels[Polygon(points_of).contains_points(points)] = value
    return labels.reshape(shape)


def bend():
    """The known bend as a pull map (bent section -> truth): a spline through seven control points."""
    control = np.array([[30, 30], [170, 30], [30, 130], [170, 130], [100, 80], [100, 30], [100, 130]], float)
    moved = control.copy()
    moved[4] += [0, BEND]
    moved[5:] += [0, 2 * BEND / 3]
    return fit_tps(control, moved)


def inverse(spline, targets, iterations: int = 50) -> np.ndarray:
    """Points x with ``spline(x) = targets`` (Newton steps from the targets)."""
    x = np.array(targets, dtype=float)
    h = 1e-4
    for _ in range(iterations):
        f = spline(x) - targets
        dx, dy = np.array([h, 0.0]), np.array([0.0, h])
        jx = (spline(x + dx) - spline(x - dx)) / (2 * h)
        jy = (spline(x + dy) - spline(x - dy)) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        x -= np.column_stack([(jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det,
                              (jx[:, 0] * f[:, 1] - jx[:, 1] * f[:, 0]) / det])
    return x


class _Pull:
    """The bend as a section transform of :func:`resample_sections` (aligned = truth frame)."""

    def __init__(self, spline):
        self.spline = spline

    def to_image(self, points):
        return self.spline(points)

    def to_section(self, points):
        return inverse(self.spline, points)


def bent_stack():
    """``(sections, images, truth)``: five sections of the truth, section BENT bent (contours and image)."""
    truth = raster(structures())
    spline = bend()
    grid = VolumeGrid((0, 0, 0), (1, 1, 1), (1, ROWS, COLS))
    bent = resample_sections([SectionImage(truth)], [_Pull(spline)], grid=grid,
                             interpolation="nearest").volume[0]
    sections, images = [], []
    for k in range(5):
        polygons = structures()
        image = truth
        if k == BENT:
            polygons = {name: inverse(spline, points) for name, points in polygons.items()}
            image = bent
        sections.append((2.0 * k, list(polygons.items())))
        images.append(image)
    return sections, images, truth


def dice(a: np.ndarray, b: np.ndarray, label: int) -> float:
    both = np.sum(a == label) + np.sum(b == label)
    return 2.0 * np.sum((a == label) & (b == label)) / both if both else 1.0


def bent_blocks():
    """The bent stack as pyvista blocks: ``(contours, label images, truth)``, structures named."""
    import pyvista as pv

    sections, images, truth = bent_stack()
    contours, blocks = pv.MultiBlock(), pv.MultiBlock()
    for k, ((z, structures_of), pixels) in enumerate(zip(sections, images, strict=True)):
        points, lines, names, first = [], [], [], 0
        for name, outline in structures_of:
            points.append(np.column_stack([outline, np.full(len(outline), z)]))
            lines += [len(outline) + 1, *range(first, first + len(outline)), first]
            names.append(name)
            first += len(outline)
        poly = pv.PolyData(np.vstack(points), lines=np.array(lines))
        poly.cell_data["StructureName"] = np.array(names)
        contours.append(poly, f"section {k}")
        image = pv.ImageData(dimensions=(COLS, ROWS, 1))
        image.point_data["Labels"] = pixels.ravel()
        blocks.append(image, f"section {k}")
    return contours, blocks, truth
