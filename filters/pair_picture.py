"""Offscreen picture of one registration (a pair of sections): a figure for the lab notebook.

:func:`render_registration` draws, seen from +z in parallel projection, the
fixed section, the moving section as acquired, the moving section rigidly
aligned onto the fixed one, and the deformation left after the alignment as
arrows, with a legend, the parameters in a corner and a scale along the
axes. No display is needed (pyvista ``off_screen=True``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .offscreen import length_unit, prefer_egl

__all__ = ["COLORS", "render_registration"]

#: Layer colours (RGB 0-255), from the Okabe-Ito colour-blind-safe palette
#: plus a deep magenta for the arrows; the picture test looks for them.
COLORS = {
    "fixed": (0, 158, 115),
    "moving": (230, 159, 0),
    "aligned": (0, 114, 178),
    "deformation": (204, 0, 102),
}


#: Share of the width on the left for the drawing; legend and parameters to its right.
PANEL = 0.68


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def _linear_parts(params: dict) -> str:
    """The spline's linear part, and the rigid fit's model where it is another."""
    spline, rigid = params["LinearUsed"], params.get("RigidLinearUsed", params["LinearUsed"])
    return spline if rigid == spline else f"{spline} (rigid part from {rigid})"


def _parameter_text(params: dict, unit: str = "units") -> str:
    tx, ty = params["Translation"]
    cx, cy = params["Center"]
    rows = [
        ("rotation", f"{params['RotationDeg']:.2f} deg"),
        ("translation", f"({tx:.1f}, {ty:.1f}) {unit}"),
        ("scale", f"{params['Scale']:.3f}"),
        ("centre C", f"({cx:.1f}, {cy:.1f}) {unit}"),
        ("bending energy", f"{params['BendingEnergy']:.3g}"),
        ("anisotropy", f"{params['Anisotropy']:.3f}"),
        ("landmark RMS", f"{params['RMSBefore']:.1f} -> {params['RMSAfter']:.1f} {unit}"),
        ("landmarks", f"{params['NumberOfLandmarks']}"),
        ("method", f"{params['Method']}"),
        ("linear part", _linear_parts(params)),
        ("anchor", f"{params['Anchor']}"),
        ("smoothing", f"{params['SmoothingUsed']:.2g}"),
    ]
    if params.get("SuspectLandmarkIds"):
        rows.append(("suspect ids", params["SuspectLandmarkIds"]))
    if params.get("DroppedLandmarkIds"):
        rows.append(("dropped ids", params["DroppedLandmarkIds"]))
    lines = [f"{label:<15}{value}" for label, value in rows]
    return "\n".join(lines)


def render_registration(
    fixed,
    moving,
    aligned,
    glyphs,
    params: dict,
    filename,
    *,
    window_size=(1600, 1000),
    title: str | None = None,
    landmarks: str = "LandmarkId",
    label_landmarks: bool = True,
    scale_factor: float = 1.0,
    units: str | None = None,
) -> Path:
    """Write a PNG of a registration: fixed, moving, aligned, deformation arrows.

    Parameters
    ----------
    fixed, moving : pyvista.PolyData or vtkPolyData
        The input sections.
    aligned, glyphs : pyvista.PolyData or vtkPolyData
        Outputs 0 and 1 of :class:`~sectiontps.filters.SectionRegistration`.
        Bare glyph points are drawn as arrows here (``Deformation`` times
        `scale_factor`); arrow glyphs are drawn as they are.
    params : dict
        The parameter row (``register_sections``' third result).
    filename : str or Path
        Where to write the PNG.
    window_size : (int, int), default: (1600, 1100)
    title : str, optional
        Default: "Section registration".
    landmarks : str, default: "LandmarkId"
        Landmark-id point array used to mark (and label) landmarks.
    label_landmarks : bool, default: True
        Write the landmark ids next to the fixed landmarks.
    scale_factor : float, default: 1.0
        Arrow length per unit of deformation for bare glyph points.
    units : str, optional
        The sections' length unit (a series' ``units``), on the axes and the
        lengths in the parameters; default "units" (:func:`length_unit`).

    Returns
    -------
    Path
        `filename`.

    Examples
    --------
    >>> import pyvista as pv
    >>> from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
    >>> from sectiontps.filters import register_sections
    >>> fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    >>> aligned, glyphs, params = register_sections(fixed, moving, method="paper")
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "registration.png"
    >>> render_registration(fixed, moving, aligned, glyphs, params, out).exists()
    True
    """
    prefer_egl()
    import pyvista as pv

    from .registration import arrow_glyphs

    fixed, moving, aligned, glyphs = (pv.wrap(d) for d in (fixed, moving, aligned, glyphs))
    # Sections sit at their own z; flatten copies so nothing hides another.
    layers = {
        name: _flat(data) for name, data in (("moving", moving), ("fixed", fixed), ("aligned", aligned))
    }
    arrows = glyphs if glyphs.n_cells > glyphs.n_verts else pv.wrap(arrow_glyphs(glyphs, scale_factor))
    arrows = _flat(arrows, z=0.02)

    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    plotter.set_background("white")
    _draw_layers(plotter, layers, arrows, landmarks, scale_factor, label_landmarks)
    unit = length_unit(units)
    _draw_legend(plotter, _parameter_text(params, unit), title, window_size, scale_factor)
    plotter.view_xy()
    plotter.enable_parallel_projection()
    plotter.show_bounds(
        grid=False,
        location="outer",
        ticks="outside",
        xtitle=f"x ({unit})",
        ytitle=f"y ({unit})",
        ztitle="",
        show_zaxis=False,
        font_size=16,
        color="black",
        use_2d=True,
        fmt="%.0f",
    )
    everything = [*layers.values(), arrows]
    lows = np.min([d.bounds[::2] for d in everything if d.n_points], axis=0)
    highs = np.max([d.bounds[1::2] for d in everything if d.n_points], axis=0)
    _frame(plotter, (lows[0], highs[0], lows[1], highs[1]), *window_size)
    path = Path(filename)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(path))
    plotter.close()
    return path


#: The layers' names in the picture's legend.
_LAYER_NAMES = {
    "fixed": "fixed section",
    "moving": "moving section, as acquired",
    "aligned": "moving section, rigidly aligned (T^-1)",
}


def _draw_layers(plotter, layers: dict, arrows, landmarks: str, scale_factor: float,
                 label_landmarks: bool) -> None:
    """The three sections (their landmarks as dots), the deformation arrows, the landmark ids."""
    names = _LAYER_NAMES
    for name, data in layers.items():
        color = _hex(COLORS[name])
        width = 2.5 if name == "moving" else 4
        plotter.add_mesh(data, color=color, line_width=width, lighting=False, label=names[name])
        marks = _landmark_points(data, landmarks)
        if marks is not None:
            plotter.add_mesh(
                marks,
                color=color,
                point_size=11 if name != "moving" else 8,
                render_points_as_spheres=True,
                lighting=False,
            )
    if arrows.n_points:
        plotter.add_mesh(
            arrows,
            color=_hex(COLORS["deformation"]),
            lighting=False,
            label="deformation T^-1(f(x)) - x (true length)"
            if scale_factor == 1.0
            else f"deformation x {scale_factor:g}",
        )
    if label_landmarks:
        marks = _landmark_points(layers["fixed"], landmarks)
        if marks is not None:
            _label_outside(plotter, marks, layers["fixed"], landmarks)


def _draw_legend(plotter, text: str, title: str | None, window_size, scale_factor: float) -> None:
    """The legend and the parameter block ``text`` in the right-hand panel, the title at the top."""
    names = _LAYER_NAMES
    legend = [(names[name], COLORS[name]) for name in ("fixed", "moving", "aligned")]
    legend.append(
        (
            "deformation T^-1(f(x)) - x, "
            + ("true length" if scale_factor == 1.0 else f"x {scale_factor:g}"),
            COLORS["deformation"],
        )
    )
    legend.append(("dots: landmarks (ids on the fixed section)", (90, 90, 90)))
    width, height = window_size
    column = int(width * PANEL)
    top = height - 90
    for i, (entry, color) in enumerate(legend):
        plotter.add_text(
            ("\u2014 " if i < 4 else "") + entry,
            position=(column, top - 34 * i),
            font_size=12,
            color=_hex(color),
        )
    # add_text anchors a block at its bottom-left corner: start it one blank
    # line below the legend whatever the number of rows.
    bottom = top - 34 * len(legend) - 24 * (text.count("\n") + 1)
    plotter.add_text(text, position=(column, max(bottom, 10)), font_size=12, color="black", font="courier")
    plotter.add_text(title or "Section registration", position=(24, height - 50), font_size=18, color="black")


def _frame(plotter, bounds, width: int, height: int) -> None:
    """Fit the scene into the left part of the picture, leaving the right for text.

    Parallel projection from +z: ``parallel_scale`` is half the visible height
    in data units; the drawing region is the left ``PANEL`` of the width and
    the height below the title, with a margin for the axis labels.
    """
    xmin, xmax, ymin, ymax = bounds
    w, h = (xmax - xmin) * 1.25, (ymax - ymin) * 1.3
    region_w, region_h = PANEL, 0.86
    aspect = width / height
    view_h = max(h / region_h, w / (region_w * aspect))
    view_w = view_h * aspect
    cx = (xmin + xmax) / 2 + view_w * (0.5 - region_w / 2)
    cy = (ymin + ymax) / 2 + view_h * (0.5 - (0.02 + region_h / 2))
    camera = plotter.camera
    distance = max(w, h) * 4
    camera.focal_point = (cx, cy, 0.0)
    camera.position = (cx, cy, distance)
    camera.up = (0.0, 1.0, 0.0)
    camera.parallel_scale = view_h / 2
    plotter.renderer.ResetCameraClippingRange()


def _flat(data, z: float = 0.0):
    copy = data.copy(deep=True)
    if copy.n_points:
        copy.points[:, 2] = z
    return copy


def _landmark_points(data, landmarks: str):
    import pyvista as pv

    if landmarks not in data.point_data:
        return None
    ids = np.asarray(data.point_data[landmarks]).reshape(-1)
    keep = ids >= 0
    if not keep.any():
        return None
    marks = pv.PolyData(np.asarray(data.points)[keep] + [0.0, 0.0, 0.01])
    marks.point_data[landmarks] = ids[keep]
    return marks


def _label_outside(plotter, marks, fixed, landmarks):
    """Ids just inside the outline: the arrows and the aligned contour are outside."""
    import pyvista as pv

    centre = np.asarray(fixed.points)[:, :2].mean(axis=0)
    points = np.asarray(marks.points)
    radial = points[:, :2] - centre
    radial /= np.maximum(np.hypot(*radial.T), 1e-12)[:, None]
    extent = float(np.ptp(np.asarray(fixed.points)[:, :2], axis=0).max())
    spots = points.copy()
    spots[:, :2] -= radial * 0.03 * extent
    labels = pv.PolyData(spots)
    labels.point_data["label"] = [str(i) for i in marks.point_data[landmarks]]
    plotter.add_point_labels(
        labels,
        "label",
        font_size=10,
        text_color=_hex(COLORS["fixed"]),
        shape=None,
        show_points=False,
        always_visible=True,
        justification_horizontal="center",
        justification_vertical="center",
    )
