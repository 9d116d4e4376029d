"""Offscreen pictures of a stack: sections before and after alignment, the surface, a plot.

Every picture is a matplotlib figure (Agg backend); the 3D views in it are
pyvista renders with ``off_screen=True`` (VTK's EGL window here), so no
display is needed. Lengths carry the stack's unit (:func:`length_unit`),
angles degrees; a structure has the same colour in every picture and export
(:func:`~sectiontps.filters.export.structure_colours`), named in a legend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sectiontps.contours import area_centroid, signed_area

from .export import structure_colours
from .offscreen import length_unit, prefer_egl

__all__ = ["plot_parameters", "render_stack", "render_surface", "shown_sections", "true_misalignment"]

#: Dots per inch of every figure: ``window_size`` pixels are ``window_size / DPI`` inches.
DPI = 100

#: Colours of the few sections drawn in a stack's view from above (matplotlib's
#: ``tab10`` order without the greys), the reference black.
SECTION_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b")


#: From the scene's centre towards the camera of the oblique 3D views (:func:`_oblique_camera`).
VIEW_DIRECTION = (1.0, -1.0, 0.45)

# Key of the reference section's traces among the structure names (no name is empty).
REFERENCE = ""


def _sections(blocks):
    for i in range(blocks.n_blocks):
        b = blocks[i]
        if b is not None and b.n_points:
            yield b


def _structures(blocks) -> list[str]:
    names: list[str] = []
    for block in _sections(blocks):
        if "StructureName" in block.cell_data:
            for n in block.cell_data["StructureName"]:
                if str(n) not in names:
                    names.append(str(n))
    return names or ["section"]


def _enclosing(name: str, names) -> bool:
    """The body outline around the organs: drawn translucent so it hides nothing."""
    return name == "body" and len(names) > 1


def _flags(block) -> set[str]:
    if "StackFlags" not in block.field_data:
        return set()
    return {f.strip() for v in np.atleast_1d(block.field_data["StackFlags"]) for f in str(v).split(",")}


def _z(block) -> float:
    if "SectionZ" in block.field_data:
        return float(np.asarray(block.field_data["SectionZ"]).reshape(-1)[0])
    return float(np.asarray(block.points)[:, 2].mean())


def _traces(block) -> list[tuple[str, np.ndarray]]:
    """Every cell of a section as ``(structure name, (n, 2) points)``, closed."""
    names = (
        np.asarray(block.cell_data["StructureName"]).astype(str)
        if "StructureName" in block.cell_data
        else np.full(block.n_cells, "section")
    )
    points = np.asarray(block.points)[:, :2]
    out = []
    for i, ids in enumerate(_cell_point_ids(block)):
        if ids.size < 2:
            continue
        xy = points[ids]
        if not _same_point(xy[0], xy[-1]):
            xy = np.vstack([xy, xy[:1]])
        out.append((str(names[i]), xy))
    return out


def _same_point(a: np.ndarray, b: np.ndarray) -> bool:
    """``numpy.allclose(a, b)`` (its default tolerances) for two points, without its overhead per call.

    A section's traces are thousands of calls, where ``allclose`` cost more than the drawing.
    """
    if np.array_equal(a, b):  # also equal infinities
        return True
    return bool(np.all(np.abs(a - b) <= _ALLCLOSE_ATOL + _ALLCLOSE_RTOL * np.abs(b)))


#: ``numpy.allclose``'s default absolute and relative tolerances.
_ALLCLOSE_ATOL, _ALLCLOSE_RTOL = 1e-8, 1e-5


def _cell_point_ids(block):
    """Each cell's point ids in cell-id order (verts, lines, polys, strips), as ``get_cell(i).point_ids``."""
    from vtkmodules.util import numpy_support

    for cells in (block.GetVerts(), block.GetLines(), block.GetPolys(), block.GetStrips()):
        offsets = numpy_support.vtk_to_numpy(cells.GetOffsetsArray())
        connectivity = numpy_support.vtk_to_numpy(cells.GetConnectivityArray())
        for k in range(len(offsets) - 1):
            yield connectivity[offsets[k] : offsets[k + 1]]


def _centre(block) -> np.ndarray:
    """Area-weighted mean of the traces' area centroids: where the table measures a shift."""
    weights, centres = [], []
    for _, xy in _traces(block):
        area = abs(signed_area(xy[:-1])) if len(xy) > 3 else 0.0
        weights.append(area)
        centres.append(area_centroid(xy[:-1]) if area > 0 else xy.mean(axis=0))
    if not weights:
        return np.zeros(2)
    if sum(weights) <= 0:
        return np.mean(centres, axis=0)
    return np.average(np.asarray(centres), axis=0, weights=weights)


def _plane(values) -> np.ndarray:
    m = np.asarray(values, dtype=float).reshape(4, 4)
    return np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0.0, 0.0, 1.0]])


def true_misalignment(aligned) -> dict[float, tuple[float, float, float]]:
    """The demo's true misalignment of each section, in the table's convention.

    Parameters
    ----------
    aligned : pyvista.MultiBlock
        The aligned stack (``StackRegistration`` output 0): blocks with the
        field data ``TrueRigidMatrix`` (true frame -> acquired, 4x4
        row-major, written by the demo) and ``StackFlags``, whose
        ``reference`` section defines the aligned frame.

    Returns
    -------
    dict
        ``z -> (rotation_deg, shift_x, shift_y)``, like the table's
        ``RotationDeg``, ``TranslationX``, ``TranslationY``; empty when no
        block carries the truth or no block is the reference.

    Notes
    -----
    The aligned frame is the reference section's acquired frame, so the true
    map aligned frame -> section :math:`i` as acquired is
    :math:`M_i = T_i T_r^{-1}` with :math:`T` the ``TrueRigidMatrix`` and
    :math:`r` the reference. Its rotation is the angle of :math:`M_i`; its
    shift is :math:`M_i c_i - c_i` at the section's aligned centroid
    :math:`c_i` (area-weighted mean of its traces' centroids), where the
    table measures it.

    Examples
    --------
    >>> import numpy as np, pyvista as pv
    >>> def section(z, true, flags):
    ...     poly = pv.Circle(radius=1.0).translate((0, 0, z))
    ...     poly.field_data["SectionZ"] = [z]
    ...     poly.field_data["TrueRigidMatrix"] = np.asarray(true, float).reshape(-1)
    ...     poly.field_data["StackFlags"] = [flags]
    ...     return poly
    >>> turned = [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    >>> stack = pv.MultiBlock([section(0.0, np.eye(4), "reference"), section(1.0, turned, "")])
    >>> rotation, *_ = true_misalignment(stack)[1.0]
    >>> round(rotation, 6)
    90.0
    """
    blocks = [b for b in _sections(aligned) if "TrueRigidMatrix" in b.field_data]
    references = [b for b in blocks if "reference" in _flags(b)]
    if not references:
        return {}
    to_true = np.linalg.inv(_plane(references[0].field_data["TrueRigidMatrix"]))
    out = {}
    for block in blocks:
        m = _plane(block.field_data["TrueRigidMatrix"]) @ to_true
        c = np.array([*_centre(block), 1.0])
        shift = (m @ c - c)[:2]
        out[_z(block)] = (float(np.degrees(np.arctan2(m[1, 0], m[0, 0]))), float(shift[0]), float(shift[1]))
    return out


def shown_sections(blocks, count: int = 4) -> list[int]:
    """Which sections a stack's view from above draws: ``count`` around the reference.

    Parameters
    ----------
    blocks : pyvista.MultiBlock
        The stack (the aligned one marks its reference with ``StackFlags``).
    count : int, default: 4
        How many sections.

    Returns
    -------
    list of int
        Block positions, by z: the reference (or the middle section) and its
        nearest neighbours, whose outlines are alike, so that any
        misalignment shows.

    Examples
    --------
    >>> import pyvista as pv
    >>> stack = pv.MultiBlock([pv.Circle().translate((0, 0, z)) for z in range(49)])
    >>> shown_sections(stack)
    [22, 23, 24, 25]
    """
    present = [i for i in range(blocks.n_blocks) if blocks[i] is not None and blocks[i].n_points]
    present.sort(key=lambda i: _z(blocks[i]))
    if not present:
        return []
    flagged = [k for k, i in enumerate(present) if "reference" in _flags(blocks[i])]
    centre = flagged[0] if flagged else len(present) // 2
    first = min(max(centre - count // 2, 0), max(len(present) - count, 0))
    chosen = range(first, min(first + count, len(present)))
    return [present[k] for k in chosen]


def _plotter(window_size):
    import pyvista as pv

    prefer_egl()
    p = pv.Plotter(off_screen=True, window_size=list(window_size), border=False)
    p.set_background("white")
    return p


def _oblique_camera(p, bounds, margin: int = 100) -> float:
    """An oblique parallel view from the side, z (the cutting axis) up, the box filling the window.

    The bounding box, projected, fills the window but `margin` pixels on
    every side (room for the axes drawn by :func:`_box_axes`). Returns the
    projected box's height over its width.
    """
    bounds = np.asarray(bounds, dtype=float)
    centre = (bounds[::2] + bounds[1::2]) / 2
    size = float(np.max(bounds[1::2] - bounds[::2]))
    p.enable_parallel_projection()
    p.camera.focal_point = centre
    p.camera.position = centre + size * np.asarray(VIEW_DIRECTION)
    p.camera.up = (0.0, 0.0, 1.0)
    p.reset_camera(bounds=bounds)
    width, height = p.window_size
    corners = np.array([[x, y, z] for x in bounds[:2] for y in bounds[2:4] for z in bounds[4:]])
    extent = np.ptp(_projector(p, width, height)(corners), axis=0)
    fill = min((width - 2 * margin) / max(extent[0], 1.0), (height - 2 * margin) / max(extent[1], 1.0))
    p.camera.parallel_scale = p.camera.parallel_scale / fill
    p.renderer.ResetCameraClippingRange()
    return float(extent[1] / max(extent[0], 1e-12))


def _projector(p, width: int, height: int):
    """World points (n, 3) -> image (column, row) in the plotter's current view, valid after it closes."""
    m = p.camera.GetCompositeProjectionTransformMatrix(width / height, -1.0, 1.0)
    matrix = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])

    def project(points) -> np.ndarray:
        points = np.atleast_2d(np.asarray(points, dtype=float))
        view = np.column_stack([points, np.ones(len(points))]) @ matrix.T
        view = view[:, :2] / view[:, 3:]
        return np.column_stack([(view[:, 0] + 1) / 2 * width, (1 - view[:, 1]) / 2 * height])

    return project


def _box_axes(ax, project, bounds, unit: str) -> None:
    """Axes with ticks in `unit` along three edges of the bounding box, drawn over a 3D render.

    x and y run along the bottom edges nearest the viewer, z up the leftmost
    vertical edge; ticks and labels point away from the box.
    """
    from matplotlib.ticker import MaxNLocator

    lo, hi = np.asarray(bounds[::2], float), np.asarray(bounds[1::2], float)
    middle = project([(lo + hi) / 2])[0]
    for axis, name in enumerate("xyz"):
        others = [k for k in range(3) if k != axis]
        edges = []
        for a in (lo[others[0]], hi[others[0]]):
            for b in (lo[others[1]], hi[others[1]]):
                start, end = lo.copy(), lo.copy()
                start[others], end[others] = (a, b), (a, b)
                end[axis] = hi[axis]
                if axis < 2 and start[2] != lo[2]:
                    continue
                edges.append((start, end))
        # the nearest bottom edge is the lowest on screen; the z axis is the leftmost vertical one
        mids = [project([(s + e) / 2])[0] for s, e in edges]
        pick = int(np.argmax([m[1] for m in mids])) if axis < 2 else int(np.argmin([m[0] for m in mids]))
        start, end = edges[pick]
        ends = project([start, end])
        outward = mids[pick] - middle
        if axis == 2:
            outward = np.array([-1.0, 0.0])
        outward /= max(np.hypot(*outward), 1e-9)
        ax.plot(*ends.T, color="0.35", lw=1, clip_on=False)
        ha = "right" if outward[0] < -0.3 else "left" if outward[0] > 0.3 else "center"
        va = "top" if outward[1] > 0.3 else "bottom" if outward[1] < -0.3 else "center"
        # a tick label needs about 45 pixels of the edge, or they run into each other
        length = float(np.hypot(*(ends[1] - ends[0])))
        ticks = MaxNLocator(int(np.clip(length // 45, 1, 4))).tick_values(lo[axis], hi[axis])
        span = hi[axis] - lo[axis]
        ticks = [v for v in ticks if lo[axis] - 1e-9 * span <= v <= hi[axis] + 1e-9 * span]
        if length < 90:
            ticks = ticks[-1:]
        for value in ticks:
            point = start.copy()
            point[axis] = value
            at = project([point])[0]
            ax.plot(*np.array([at, at + 7 * outward]).T, color="0.35", lw=1, clip_on=False)
            ax.text(*(at + 11 * outward), f"{value:g}", ha=ha, va=va, fontsize=10, clip_on=False)
        direction = ends[1] - ends[0]
        angle = np.degrees(np.arctan2(-direction[1], direction[0]))
        angle = (angle + 90) % 180 - 90
        ax.text(
            *((ends[0] + ends[1]) / 2 + (75 if axis == 2 else 55) * outward),
            f"{name} ({unit})",
            ha="center",
            va="center",
            rotation=90 if axis == 2 else angle,
            rotation_mode="anchor",
            fontsize=12,
            clip_on=False,
        )


def _union_bounds(blocks_list) -> np.ndarray:
    bounds = np.array([np.inf, -np.inf] * 3)
    for blocks in blocks_list:
        b = np.asarray(blocks.bounds, dtype=float)
        bounds[::2] = np.minimum(bounds[::2], b[::2])
        bounds[1::2] = np.maximum(bounds[1::2], b[1::2])
    return bounds


def _figure(window_size, **kwargs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = window_size
    return plt, plt.figure(figsize=(width / DPI, height / DPI), dpi=DPI, layout="constrained", **kwargs)


def _by_z(blocks) -> dict[float, object]:
    return {round(_z(b), 6): b for b in _sections(blocks)}


def render_stack(panels, filename, *, units=None, window_size=(1800, 1400), shown=4) -> Path:
    """The stack before and after alignment: side views above, views from above below.

    Parameters
    ----------
    panels : iterable of (pyvista.MultiBlock, str)
        ``(blocks, title)`` per column, e.g. the sections as acquired and the
        aligned stack (whose ``StackFlags`` mark the reference section).
    filename : str or Path
        Where to write the PNG.
    units : str, optional
        The stack's length unit (a series' ``units``); default "units".
    window_size : (int, int), default: (1800, 1400)
        The picture's size in pixels.
    shown : int, default: 4
        How many sections the views from above overlay (:func:`shown_sections`).

    Returns
    -------
    Path
        `filename`.

    Notes
    -----
    Top row: every trace, coloured by ``StructureName``
    (:func:`~sectiontps.filters.export.structure_colours`), the reference
    section black, seen obliquely in parallel projection with axes in the
    stack's unit, the same box in every column (a stack less than a third
    as high as wide stretched in z, said in the title). Bottom row: the outlines of
    a few sections near the reference, seen down the cutting axis, one
    colour per section: apart before the alignment, on top of each other
    after it.

    Examples
    --------
    >>> import pyvista as pv, tempfile, pathlib
    >>> from sectiontps.data import DEMO_STACK
    >>> stack = pv.read(DEMO_STACK)
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "stack.png"
    >>> render_stack([(stack, "Sections as acquired")], out, window_size=(800, 700)).exists()
    True
    """
    panels = list(panels)
    names: list[str] = []
    for blocks, _ in panels:
        names += [n for n in _structures(blocks) if n not in names]
    colours = structure_colours(names)
    colours = {n: colours[n] for n in names}
    unit = length_unit(units)
    bounds = _union_bounds([b for b, _ in panels])
    plt, fig = _figure(window_size)
    grid = fig.add_gridspec(2, len(panels), height_ratios=[1.1, 1.0])
    extent = np.maximum(bounds[1::2] - bounds[::2], 1e-12)
    # a thin stack of wide sections would be a flat line: its height is stretched to a third of its width
    stretch = max(1.0, extent[:2].max() / 3 / extent[2])
    for k, (blocks, title) in enumerate(panels):
        ax = fig.add_subplot(grid[0, k], projection="3d", proj_type="ortho")
        _side_view(ax, blocks, colours, bounds, unit)
        ax.set_box_aspect(extent * [1.0, 1.0, stretch], zoom=1.0)
        ax.set_title(
            f"{title}: side view" + (f", z stretched \u00d7{stretch:.3g}" if stretch > 1 else ""), fontsize=13
        )
    _stack_legend(fig, colours, any(_reference(b) is not None for b, _ in panels))
    _views_from_above(fig, grid, panels, unit, shown)
    fig.savefig(filename, dpi=DPI)
    plt.close(fig)
    return Path(filename)


def _side_view(ax, blocks, colours, bounds, unit: str) -> None:
    """Every trace in its structure's colour, the reference section black, in a true-scale box."""
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    lines: dict[str, list] = {n: [] for n in [*colours, REFERENCE]}
    for block in _sections(blocks):
        z = _z(block)
        reference = "reference" in _flags(block)
        for name, xy in _traces(block):
            key = REFERENCE if reference else name if name in colours else next(iter(colours))
            lines[key].append(np.column_stack([xy, np.full(len(xy), z)]))
    for name, segments in lines.items():
        if not segments:
            continue
        if name == REFERENCE:
            style = {"colors": "black", "linewidths": 2.2, "zorder": 3}
        elif _enclosing(name, colours):
            style = {"colors": [colours[name]], "linewidths": 0.6, "alpha": 0.45}
        else:
            style = {"colors": [colours[name]], "linewidths": 1.0}
        ax.add_collection3d(Line3DCollection(segments, **style))
    ax.set_xlim(bounds[0], bounds[1])
    ax.set_ylim(bounds[2], bounds[3])
    ax.set_zlim(bounds[4], bounds[5])
    ax.view_init(elev=18, azim=-50)
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    ax.set_zlabel(f"z ({unit})")
    ax.grid(False)
    ax.zaxis.labelpad = 12
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.pane.set_facecolor((0.96, 0.96, 0.96, 1.0))
        axis.pane.set_edgecolor("0.7")


def _reference(blocks):
    return next((b for b in _sections(blocks) if "reference" in _flags(b)), None)


def _stack_legend(fig, colours, reference: bool) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [],
            [],
            color=c,
            lw=1.5 if _enclosing(n, colours) else 2.5,
            alpha=0.6 if _enclosing(n, colours) else 1,
        )
        for n, c in colours.items()
    ]
    labels = list(colours)
    if reference:
        handles.append(Line2D([], [], color="black", lw=3.5))
        labels.append("reference section")
    fig.legend(
        handles, labels, loc="outside upper center", ncols=min(len(labels), 8), frameon=False, fontsize=11
    )


def _views_from_above(fig, grid, panels, unit: str, shown: int) -> None:
    """The few sections' outlines seen down the cutting axis, one colour per section, shared axes."""
    last = panels[-1][0]
    chosen = [round(_z(last[i]), 6) for i in shown_sections(last, shown)]
    reference = _reference(last)
    ref_z = None if reference is None else round(_z(reference), 6)
    axes = []
    for k, (blocks, title) in enumerate(panels):
        ax = fig.add_subplot(grid[1, k], sharex=axes[0] if axes else None, sharey=axes[0] if axes else None)
        axes.append(ax)
        found = _by_z(blocks)
        colour_of = iter(SECTION_COLOURS)
        for z in chosen:
            colour = "black" if z == ref_z else next(colour_of)
            label = f"z = {z:.4g} {unit}" + (" (reference)" if z == ref_z else "")
            block = found.get(z)
            if block is None:
                continue
            for j, (_, xy) in enumerate(_traces(block)):
                ax.plot(*xy.T, color=colour, lw=2.2 if z == ref_z else 1.4, label=label if j == 0 else None)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
        ax.set_title(f"{title}: {len(chosen)} sections seen from above", fontsize=13)
        ax.grid(alpha=0.25)
    handles, labels = axes[-1].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=11, frameon=False)


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def _quantity(value: float) -> str:
    """A measurement for a table: all its digits above 1000 (with separators), 4 significant below."""
    if not np.isfinite(value):
        return "-"
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"


def render_surface(surface, filename, *, units=None, window_size=(1500, 850)) -> Path:
    """The lofted surface, one colour per structure, with its volumes and areas in units.

    Parameters
    ----------
    surface : pyvista.PolyData
        LoftSections' output: cell array ``StructureId`` indexing the field
        data ``StructureName``, ``Volume`` and ``SurfaceArea`` (one value per
        structure).
    filename : str or Path
        Where to write the PNG.
    units : str, optional
        The stack's length unit (a series' ``units``); default "units".
        Volumes are in its cube, areas in its square.
    window_size : (int, int), default: (1500, 850)
        The picture's size in pixels (at most: a flat scene is drawn lower).

    Returns
    -------
    Path
        `filename`.

    Notes
    -----
    Each structure has its :func:`~sectiontps.filters.export.structure_colours`
    colour, seen obliquely in parallel projection with axes in the stack's
    unit; a table beside it names every structure by colour with its volume
    and surface area. A structure that encloses or hides most of a smaller
    one (a dendrite around its mitochondria, a body around its organs, a
    shaft in front of a synapse) is drawn translucent (opacity 0.35, its
    near side only, depth peeled), so that nothing is lost; the others are
    opaque.

    Examples
    --------
    >>> import numpy as np, pyvista as pv, tempfile, pathlib
    >>> ball = pv.Sphere(radius=2.0)
    >>> ball.cell_data["StructureId"] = np.zeros(ball.n_cells, int)
    >>> ball.field_data["StructureName"] = ["ball"]
    >>> ball.field_data["Volume"], ball.field_data["SurfaceArea"] = [ball.volume], [ball.area]
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "surface.png"
    >>> render_surface(ball, out, units="microns").exists()
    True
    """
    fd = surface.field_data
    names = [str(n) for n in fd["StructureName"]] if "StructureName" in fd else ["surface"]
    ids = np.asarray(surface.cell_data["StructureId"]) if "StructureId" in surface.cell_data else None
    colours = structure_colours(names)
    unit = length_unit(units)
    width, height = window_size
    p = _plotter((int(width * 0.58), height - 50))
    parts = {sid: part for sid, part in enumerate(_structure_parts(surface, ids, len(names))) if part.n_cells}
    drawn = list(parts)
    veiled = _enclosing_structures(parts)
    if veiled:
        _peel_depth(p)
    for sid, part in parts.items():
        actor = p.add_mesh(
            part,
            smooth_shading=True,
            color=colours[names[sid]],
            opacity=ENCLOSING_OPACITY if sid in veiled else 1.0,
        )
        # one layer of the veil: its far side would dim what it encloses a second time
        actor.prop.backface_culling = sid in veiled
    bounds = np.asarray(surface.bounds, dtype=float)
    # a flat scene gets a lower picture, not bands of white above and below it
    render_width = int(width * 0.58)
    tall = _oblique_camera(p, bounds)
    p.window_size = [render_width, int(min(height - 50, max(400, render_width * tall + 200)))]
    _oblique_camera(p, bounds)
    image = p.screenshot(return_img=True)
    project = _projector(p, image.shape[1], image.shape[0])
    p.close()

    plt, fig = _figure((width, image.shape[0] + 50))
    grid = fig.add_gridspec(1, 2, width_ratios=[0.58, 0.42])
    ax = fig.add_subplot(grid[0, 0])
    ax.imshow(image)
    ax.set_axis_off()
    _box_axes(ax, project, bounds, unit)
    fig.suptitle("Lofted surface", fontsize=15, x=0.02, ha="left")
    _measurement_table(fig.add_subplot(grid[0, 1]), surface, names, drawn, colours, unit, veiled)
    fig.savefig(filename, dpi=DPI)
    plt.close(fig)
    return Path(filename)


#: Opacity of a structure drawn around others (:func:`_enclosing_structures`) in the surface's picture.
ENCLOSING_OPACITY = 0.35

#: Points of a structure a bigger one is asked to hide: at most this many of its vertices.
SIGHT_SAMPLES = 48

#: The share of those points a structure hides (or encloses) when it is drawn translucent: most of
#: them, not a neighbour's edge (two thirds: the demo's liver hides 76 % of the kidney, the spheres
#: of tests/filters/test_pictures.py overlap by 58 % and stay opaque).
HIDDEN_SHARE = 2 / 3


def _enclosing_structures(parts: dict, towards=VIEW_DIRECTION) -> set:
    """The structures drawn translucent: each that encloses or hides most of a smaller one.

    Parameters
    ----------
    parts : dict
        ``id -> pyvista.PolyData`` of every drawn structure.
    towards : sequence of float, default: VIEW_DIRECTION
        From the scene towards the (parallel projection's) camera.

    Returns
    -------
    set
        The ids of the structures that stand in the line of sight of at
        least :data:`HIDDEN_SHARE` of a smaller structure's sampled vertices
        (:data:`SIGHT_SAMPLES` of them, evenly in its point order; smaller: a
        smaller bounding box): those around it (a dendrite around its
        mitochondria) and those in front of it (a dendrite before a synapse's
        density on its far side). Empty for a single structure.

    Notes
    -----
    Only pairs whose boxes, projected along `towards`, overlap are traced;
    one cell locator per structure traced against.

    Examples
    --------
    >>> import pyvista as pv
    >>> shaft = pv.Sphere(radius=2.0)
    >>> inside, beside = pv.Sphere(radius=0.5), pv.Sphere(radius=0.5, center=(5.0, 0.0, 0.0))
    >>> sorted(_enclosing_structures({0: shaft, 1: inside, 2: beside}))
    [0]
    """
    from vtkmodules.vtkCommonCore import reference
    from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator

    if len(parts) < 2:
        return set()
    d = np.asarray(towards, dtype=float)
    d /= np.linalg.norm(d)
    # the view plane's axes, for the boxes as the camera sees them
    u = np.cross(d, (0.0, 0.0, 1.0) if abs(d[2]) < 0.9 else (1.0, 0.0, 0.0))
    u /= np.linalg.norm(u)
    plane = np.array([u, np.cross(d, u)])
    boxes, screen = {}, {}
    for k, part in parts.items():
        box = np.asarray(part.bounds, dtype=float).reshape(3, 2)
        corners = np.array([[x, y, z] for x in box[0] for y in box[1] for z in box[2]]) @ plane.T
        boxes[k], screen[k] = box, (corners.min(axis=0), corners.max(axis=0))
    volume = {k: float(np.prod(box[:, 1] - box[:, 0])) for k, box in boxes.items()}
    reach = 2.0 * max(float(np.linalg.norm(box[:, 1] - box[:, 0])) for box in boxes.values())
    out = set()
    for k, part in parts.items():
        behind = [
            j
            for j in parts
            if j != k
            and volume[j] < volume[k]
            and np.all(screen[j][0] <= screen[k][1])
            and np.all(screen[k][0] <= screen[j][1])
        ]
        if not behind:
            continue
        locator = vtkStaticCellLocator()
        locator.SetDataSet(part)
        locator.BuildLocator()
        t, x, pcoords, sub = reference(0.0), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], reference(0)
        for j in behind:
            points = np.asarray(parts[j].points, dtype=float)
            points = points[np.linspace(0, len(points) - 1, min(len(points), SIGHT_SAMPLES)).astype(int)]
            hidden = sum(
                bool(locator.IntersectWithLine(q, q + reach * d, 0.0, t, x, pcoords, sub)) for q in points
            )
            if hidden >= HIDDEN_SHARE * len(points):
                out.add(k)
                break
    return out


def _peel_depth(p) -> None:
    """Depth peeling for the translucent structures: each seen through the others in depth order.

    VTK's EGL window (Mesa) drops the translucent geometry from a peeled
    render with multisampling, pyvista's default: it is turned off. Neither
    antialiasing pass takes its place: FXAA falls back to SSAA there, and
    SSAA turns the peeling off.
    """
    p.render_window.SetMultiSamples(0)
    p.enable_depth_peeling(number_of_peels=4, occlusion_ratio=0.0)


def _structure_parts(surface, ids, count: int):
    """The polygons of each structure ``0 .. count-1`` (all of them without ``ids``) as polydata
    of their own points.

    A triangulated surface's parts are made with numpy from its connectivity
    (``extract_cells`` then ``extract_surface`` built the same shapes through
    an unstructured grid, at twice the cost); points keep their order, point
    data comes along.
    """
    import pyvista as pv
    from vtkmodules.util import numpy_support

    if ids is None or not surface.n_cells:  # as before: the whole surface for every name
        for _ in range(count):
            yield surface.extract_surface(algorithm=None)
        return
    polys = surface.GetPolys()
    offsets = numpy_support.vtk_to_numpy(polys.GetOffsetsArray())
    if surface.n_lines or surface.n_verts or surface.n_strips or not np.all(np.diff(offsets) == 3):
        for sid in range(count):
            yield surface.extract_cells(np.flatnonzero(ids == sid)).extract_surface(algorithm=None)
        return
    triangles = numpy_support.vtk_to_numpy(polys.GetConnectivityArray()).reshape(-1, 3)
    points = np.asarray(surface.points)
    data = {key: np.asarray(values) for key, values in surface.point_data.items()}
    used = np.zeros(surface.n_points, dtype=bool)
    for sid in range(count):
        mine = triangles[ids == sid]
        used[:] = False
        used[mine] = True
        local = np.cumsum(used) - 1
        part = pv.PolyData(points[used], faces=np.column_stack([np.full(len(mine), 3), local[mine]]).ravel())
        for key, values in data.items():
            part.point_data[key] = values[used]
        yield part


def _measurement_table(ax, surface, names, drawn, colours, unit, veiled=frozenset()) -> None:
    """Colour swatch, name, volumes (unit^3) and surface area (unit^2) of every drawn structure.

    The swatches of the `veiled` structures (ids drawn translucent) are pale.

    The Cavalieri estimate (traced areas times section spacing) stands beside
    the lofted volume where LoftSections wrote it. The columns are laid out
    from the measured text and the font shrunk until the table fits its axes.
    """
    fd = surface.field_data

    def values(key):
        if key in fd and len(fd[key]) == len(names):
            return [_number(v) for v in fd[key]]
        return None

    columns = [("", None), ("structure", None), (f"volume ({unit}³)", values("Volume"))]
    if values("CavalieriVolume") is not None:
        columns.append((f"Cavalieri ({unit}³)", values("CavalieriVolume")))
    columns.append((f"surface area ({unit}²)", values("SurfaceArea")))
    ax.set_axis_off()
    if not drawn:
        return
    cells = [[header for header, _ in columns]]
    for sid in drawn:
        cells.append(
            ["\u25a0", names[sid], *("-" if v is None else _quantity(v[sid]) for _, v in columns[2:])]
        )
    ax.figure.canvas.draw()  # lay the figure out first: the columns are placed in this axes' final pixels
    renderer = ax.figure.canvas.get_renderer()
    box = ax.get_window_extent(renderer)
    size = 12.0
    for _ in range(4):
        texts = [
            [
                ax.text(
                    0,
                    0,
                    t,
                    fontsize=size * (5 / 3 if c == 0 and r else 1),
                    fontweight="bold" if r == 0 else "normal",
                    transform=ax.transAxes,
                )
                for c, t in enumerate(row)
            ]
            for r, row in enumerate(cells)
        ]
        for row in texts:
            for t in row:
                t.set_in_layout(False)
        widths = [
            max(texts[r][c].get_window_extent(renderer).width for r in range(len(cells)))
            for c in range(len(columns))
        ]
        pad = 1.2 * size
        total = sum(widths) + pad * (len(columns) - 1)
        if total <= 0.98 * box.width:
            break
        for row in texts:
            for t in row:
                t.remove()
        size *= 0.95 * box.width / total
    line = 3.0 * size / box.height
    left = (box.width - total) / 2
    for c, width in enumerate(widths):
        right = c >= 2
        x = (left + (width if right else 0.0)) / box.width
        for r, text in enumerate(t[c] for t in texts):
            text.set_position((x, 1.0 - (r + 0.5) * line))
            text.set_horizontalalignment("right" if right else "left")
            text.set_verticalalignment("center")
            if c == 0 and r:
                text.set_color(colours[names[drawn[r - 1]]])
                text.set_alpha(0.5 if drawn[r - 1] in veiled else 1.0)
        left += width + pad
    note = "volume: enclosed by the lofted surface"
    if len(columns) == 5:
        note += "\nCavalieri: traced areas \u00d7 section spacing"
    ax.text(
        0.5,
        1.0 - (len(cells) + 0.6) * line,
        note,
        transform=ax.transAxes,
        ha="center",
        va="top",
        fontsize=min(size, 10.0),
        color="0.3",
    )


def plot_parameters(rows: list[dict], filename, *, units=None, aligned=None) -> Path:
    """Misalignment, scale and bending energy of every section against its z.

    Parameters
    ----------
    rows : list of dict
        The stack's table, one dict per section (``sections.csv``'s columns:
        ``Z``, ``RotationDeg``, ``TranslationX``, ``TranslationY``, ``Scale``,
        ``BendingEnergy``, ``Failed``, ``Flags``).
    filename : str or Path
        Where to write the PNG.
    units : str, optional
        The stack's length unit (a series' ``units``); default "units".
    aligned : pyvista.MultiBlock, optional
        The aligned stack: where its blocks carry the demo's
        ``TrueRigidMatrix``, the true misalignment
        (:func:`true_misalignment`) is drawn beside the recovered one.

    Returns
    -------
    Path
        `filename`.

    Notes
    -----
    The reference section (``Flags`` contains ``reference``) is a dashed
    vertical line and a star, sections whose registration failed are shaded,
    and sections without contours (flag ``no-contour``) leave a gap. A stack
    placed entirely by a stored alignment (every section flagged ``stored``)
    says so in the title: its misalignment is zero by construction.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> rows = [{"Z": z, "RotationDeg": 2.0 * z, "TranslationX": z, "TranslationY": -z,
    ...          "Scale": 1.0, "BendingEnergy": 0.1, "Failed": False,
    ...          "Flags": "reference" if z == 1 else ""} for z in range(3)]
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "parameters.png"
    >>> plot_parameters(rows, out, units="microns").exists()
    True
    """
    plt, fig = _figure((1000, 1150))
    unit = length_unit(units)
    flags = [{f.strip() for f in str(r.get("Flags", "")).split(",")} for r in rows]
    empty = np.array(["no-contour" in f for f in flags], dtype=bool)

    def column(key):
        if not rows or key not in rows[0]:
            return np.full(len(rows), np.nan)
        values = np.array([_number(r[key]) for r in rows], dtype=float)
        values[empty] = np.nan
        return values

    z = np.array([_number(r.get("Z")) for r in rows], dtype=float)
    on_z = bool(rows) and np.isfinite(z).all()
    if not on_z:
        z = np.arange(len(rows), dtype=float)
    order = np.argsort(z, kind="stable")
    truth = true_misalignment(aligned) if aligned is not None else {}
    true_rows = np.full((len(rows), 3), np.nan)
    for i, zi in enumerate(z):
        true_rows[i] = truth.get(round(float(zi), 6), (np.nan,) * 3)
    axes = fig.subplots(4, 1, sharex=True)
    panels = [
        ("rotation (deg)", [("RotationDeg", "", "#000000", 0)]),
        (f"translation ({unit})", [("TranslationX", "x", "#0072B2", 1), ("TranslationY", "y", "#D55E00", 2)]),
        ("scale (1: none)", [("Scale", "", "#000000", None)]),
        ("bending energy\n(dimensionless)", [("BendingEnergy", "", "#000000", None)]),
    ]
    for ax, (label, series) in zip(axes, panels, strict=True):
        for key, name, colour, truth_col in series:
            if truth_col is not None and np.isfinite(true_rows[:, truth_col]).any():
                ax.plot(
                    z[order],
                    true_rows[order, truth_col],
                    color=colour,
                    lw=4,
                    alpha=0.3,
                    label=f"{name} true".strip(),
                )
            recovered = f"{name} recovered".strip() if truth_col is not None and truth else name
            ax.plot(
                z[order], column(key)[order], color=colour, marker="o", ms=3, lw=1.1, label=recovered or None
            )
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax is not axes[0] and ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=9, ncols=2)
    axes[3].set_yscale("symlog", linthresh=1e-3)
    _mark_sections(
        axes,
        z,
        flags,
        rows,
        [[column(key) for key, *_ in series] for _, series in panels],
        unit,
    )
    axes[-1].set_xlabel(f"z, position along the cutting axis ({unit})" if on_z else "section (z unknown)")
    title = "Misalignment of each section (aligned frame \u2192 section as acquired)"
    if rows and all("stored" in f for f in flags):
        title += "\nevery section placed by the series' stored alignment: nothing registered"
    fig.suptitle(title, fontsize=13)
    fig.savefig(filename, dpi=110)
    plt.close(fig)
    return Path(filename)


def _mark_sections(axes, z, flags, rows, values, unit: str) -> None:
    """The reference section (dashed line, star) and failed registrations (shaded), in a top legend."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    failed = np.array([str(r.get("Failed", "")).strip().lower() in ("true", "1") for r in rows], dtype=bool)
    spacing = np.median(np.diff(np.unique(z))) if np.unique(z).size > 1 else 1.0
    reference = [i for i, f in enumerate(flags) if "reference" in f]
    for ax, panel in zip(axes, values, strict=True):
        for x in z[failed]:
            ax.axvspan(x - 0.5 * spacing, x + 0.5 * spacing, color="#D55E00", alpha=0.18, lw=0)
        for i in reference:
            ax.axvline(z[i], color="black", ls="--", lw=1)
            for v in panel:
                if np.isfinite(v[i]):
                    ax.plot(z[i], v[i], marker="*", ms=13, color="black", zorder=5)
    handles, labels = axes[0].get_legend_handles_labels()
    if reference:
        handles.append(Line2D([], [], color="black", ls="--", marker="*", ms=11))
        labels.append(f"reference section (z = {z[reference[0]]:.4g} {unit})")
    if failed.any():
        handles.append(Patch(color="#D55E00", alpha=0.3))
        count = int(failed.sum())
        labels.append(f"registration failed ({count} section{'s' if count > 1 else ''})")
    axes[0].legend(
        handles,
        labels,
        loc="lower left",
        bbox_to_anchor=(0.0, 1.01),
        ncols=len(labels),
        frameon=False,
        fontsize=10,
        borderaxespad=0.0,
    )
