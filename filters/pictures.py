"""Offscreen pictures of a stack: sections before and after alignment, the surface, a plot.

All renders use pyvista with ``off_screen=True`` (VTK's EGL window here), so
no display is needed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_parameters", "render_stack", "render_surface"]

# Colour-blind-safe (Okabe-Ito), one per structure name in order of appearance.
PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]


def _structures(blocks) -> list[str]:
    names: list[str] = []
    for block in _sections(blocks):
        if "StructureName" in block.cell_data:
            for n in block.cell_data["StructureName"]:
                if str(n) not in names:
                    names.append(str(n))
    return names or ["section"]


def _legend(plotter, names, face: str) -> None:
    """A legend in the upper right corner of the current panel, as wide as the longest name.

    Placed by hand: pyvista's ``loc="upper right"`` puts the box's left edge at
    one minus its *height*, so a legend wider than tall runs off the panel.
    """
    width = min(0.45, 0.02 * max(len(n) for n in names) + 0.06)
    height = 0.035 * len(names) + 0.02
    legend = plotter.add_legend(bcolor="white", face=face, size=(width, height), loc="upper right")
    legend.SetPosition(1.0 - width - 0.02, 1.0 - height - 0.02)


def _sections(blocks):
    for i in range(blocks.n_blocks):
        b = blocks[i]
        if b is not None and b.n_points:
            yield b


def _plotter(window_size, shape=(1, 1)):
    import pyvista as pv

    from .render import _prefer_egl

    _prefer_egl()
    p = pv.Plotter(off_screen=True, window_size=window_size, shape=shape, border=False)
    p.set_background("white")
    return p


def _side_view(p, bounds) -> None:
    """An oblique view from the side, z (the cutting axis) up."""
    centre = np.array([(bounds[0] + bounds[1]) / 2, (bounds[2] + bounds[3]) / 2, (bounds[4] + bounds[5]) / 2])
    size = max(bounds[1] - bounds[0], bounds[3] - bounds[2], bounds[5] - bounds[4])
    p.enable_parallel_projection()
    p.camera.focal_point = centre
    p.camera.position = centre + size * np.array([1.0, -1.0, 0.45])
    p.camera.up = (0.0, 0.0, 1.0)
    p.reset_camera(bounds=bounds)
    p.camera.zoom(1.3)


def _draw_sections(p, blocks, colour) -> None:
    import pyvista as pv

    merged: dict[str, list] = {n: [] for n in colour}
    for block in _sections(blocks):
        if "StructureName" in block.cell_data:
            names = np.asarray(block.cell_data["StructureName"]).astype(str)
            for n in colour:
                ids = np.flatnonzero(names == n)
                if ids.size:
                    merged[n].append(block.extract_cells(ids).extract_surface(algorithm=None))
        else:
            merged[next(iter(colour))].append(block)
    for n, parts in merged.items():
        if parts:
            outline = n in ("body", "section") and len(colour) > 1
            p.add_mesh(
                pv.merge(parts),
                color="#9a9a9a" if outline else colour[n],
                line_width=1 if outline else 2,
                opacity=0.45 if outline else 1.0,
                label=n,
            )


def render_stack(panels, filename, *, window_size=(1800, 900)) -> Path:
    """Sections in 3D, one panel per ``(blocks, title)``, side by side with one camera.

    Structures are coloured by ``StructureName`` (an enclosing ``body``
    outline in grey), seen obliquely from the side with the cutting axis up.
    """
    panels = list(panels)
    names = []
    for blocks, _ in panels:
        names += [n for n in _structures(blocks) if n not in names]
    colour = {n: PALETTE[i % len(PALETTE)] for i, n in enumerate(names)}
    p = _plotter(window_size, shape=(1, len(panels)))
    bounds = None
    for k, (blocks, title) in enumerate(panels):
        p.subplot(0, k)
        _draw_sections(p, blocks, colour)
        p.add_text(title, font_size=14, color="black")
        if k == len(panels) - 1:
            _legend(p, names, "line")
        b = np.asarray(blocks.bounds, dtype=float)
        if bounds is not None:
            b[::2], b[1::2] = np.minimum(bounds[::2], b[::2]), np.maximum(bounds[1::2], b[1::2])
        bounds = b
    for k in range(len(panels)):
        p.subplot(0, k)
        p.add_axes(color="black", line_width=2, labels_off=False)
        _side_view(p, bounds)
    p.screenshot(str(filename))
    p.close()
    return Path(filename)


def render_surface(surface, filename, *, window_size=(1400, 1000)) -> Path:
    """The lofted surface, one colour per structure (an enclosing body translucent grey).

    Reads LoftSections' cell array ``StructureId`` and field data
    ``StructureName``, ``Volume`` and ``SurfaceArea`` (one value per structure).
    """
    p = _plotter(window_size)
    fd = surface.field_data
    names = [str(n) for n in fd["StructureName"]] if "StructureName" in fd else ["surface"]
    ids = np.asarray(surface.cell_data["StructureId"]) if "StructureId" in surface.cell_data else None
    lines = ["Lofted surface"]
    for sid, name in enumerate(names):
        part = surface if ids is None else surface.extract_cells(np.flatnonzero(ids == sid))
        if part.n_cells == 0:
            continue
        body = name == "body" and len(names) > 1
        p.add_mesh(
            part.extract_surface(algorithm=None),
            smooth_shading=True,
            label=name,
            color="#b0b0b0" if body else PALETTE[sid % len(PALETTE)],
            opacity=0.18 if body else 1.0,
        )
        if "Volume" in fd and len(fd["Volume"]) == len(names):
            lines.append(
                f"{name}: volume {float(fd['Volume'][sid]):.4g}, area {float(fd['SurfaceArea'][sid]):.4g}"
            )
    _legend(p, names, "rectangle")
    p.add_text("\n".join(lines), font_size=11, color="black")
    p.add_axes(color="black", line_width=2)
    _side_view(p, np.asarray(surface.bounds, dtype=float))
    p.screenshot(str(filename))
    p.close()
    return Path(filename)


def plot_parameters(rows: list[dict], filename) -> Path:
    """Rotation, translation, scale and bending energy per section (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def column(*keys):
        for k in keys:
            if rows and k in rows[0]:
                return np.array([_number(r[k]) for r in rows], dtype=float)
        return np.full(len(rows), np.nan)

    index = column("Section", "Index")
    if np.isnan(index).all():
        index = np.arange(len(rows), dtype=float)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True, constrained_layout=True)
    panels = [
        ("rotation to the\nreference (deg)", [("RotationDeg", None)]),
        ("translation to the\nreference", [("TranslationX", "x"), ("TranslationY", "y")]),
        ("scale", [("Scale", None)]),
        ("bending energy", [("BendingEnergy", None)]),
    ]
    for ax, (label, series) in zip(axes, panels, strict=True):
        for key, name in series:
            ax.plot(index, column(key), marker="o", ms=3, lw=1.2, label=name)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if label == "bending energy" and np.nanmin(np.abs(column("BendingEnergy"))) >= 0:
            ax.set_yscale("symlog", linthresh=1e-3)
        if any(name for _, name in series):
            ax.legend(loc="best", fontsize=8)
    failed = [str(r.get("Failed", "")).strip().lower() in ("true", "1") for r in rows]
    flagged = index[np.asarray(failed, dtype=bool)]
    for ax in axes:
        for x in flagged:
            ax.axvline(x, color="#D55E00", alpha=0.3, lw=3)
    axes[-1].set_xlabel("section")
    axes[0].set_title("Per-section alignment (sections with a failed correspondence shaded)")
    fig.savefig(filename, dpi=110)
    plt.close(fig)
    return Path(filename)


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")
