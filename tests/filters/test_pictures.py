"""The offscreen pictures of a reconstruction: what a scientist would put in a paper.

Legends inside the picture, every structure in its ``structure_colours``
colour, the reference section marked, the demo's truth drawn where the
aligned stack carries it, units on the axes.
"""

from __future__ import annotations

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")
matplotlib = pytest.importorskip("matplotlib")

from matplotlib.figure import Figure  # noqa: E402

from sectiontps.filters.export import structure_colours  # noqa: E402
from sectiontps.filters.stack_pictures import (  # noqa: E402
    plot_parameters,
    render_stack,
    render_surface,
    shown_sections,
    true_misalignment,
)


def pixels(path) -> np.ndarray:
    """The PNG as (rows, columns, rgb) integers, top row first."""
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(int)


@pytest.fixture
def figures(monkeypatch):
    """Every matplotlib figure a picture saves, drawn, for inspecting its artists."""
    saved = []
    original = Figure.savefig

    def keep(self, *args, **kwargs):
        original(self, *args, **kwargs)
        saved.append(self)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def _rigid(angle_deg: float, shift, centre) -> np.ndarray:
    """4x4 row-major: turn by `angle_deg` about `centre`, then shift."""
    a = np.radians(angle_deg)
    r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = np.eye(4)
    m[:2, :2] = r
    m[:2, 3] = np.asarray(centre) - r @ np.asarray(centre) + np.asarray(shift)
    return m


def section(z, *, truth=None, flags="", turn=0.0, shift=(0.0, 0.0)):
    """A section of two structures (an ellipse 'liver' in a 'body'), as the stack filter writes it."""
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    a = np.radians(turn)
    parts, names = [], []
    for name, (rx, ry) in (("body", (40.0, 25.0)), ("liver", (12.0, 6.0))):
        x, y = rx * np.cos(t), ry * np.sin(t)
        xy = np.column_stack([np.cos(a) * x - np.sin(a) * y, np.sin(a) * x + np.cos(a) * y]) + shift
        parts.append(np.column_stack([xy, np.full(len(t), float(z))]))
        names.append(name)
    points = np.vstack(parts)
    lines = []
    for k, part in enumerate(parts):
        ids = np.arange(len(part)) + k * len(t)
        lines += [len(ids) + 1, *ids, ids[0]]
    poly = pv.PolyData(points, lines=np.array(lines))
    poly.cell_data["StructureName"] = np.array(names)
    poly.field_data["SectionZ"] = np.array([float(z)])
    poly.field_data["StackFlags"] = np.array([flags])
    if truth is not None:
        poly.field_data["TrueRigidMatrix"] = np.asarray(truth, float).reshape(-1)
    return poly


def stack(**kwargs):
    """Five sections 2 units apart, the middle one the reference, each turned and shifted a little."""
    blocks = pv.MultiBlock()
    for k in range(5):
        blocks.append(
            section(
                2.0 * k,
                flags="reference" if k == 2 else "",
                turn=6.0 * (k - 2),
                shift=(3.0 * (k - 2), -2.0 * k),
                **kwargs,
            ),
            f"section_{k}",
        )
    return blocks


def surface_of(names):
    parts = []
    for k in range(len(names)):
        ball = pv.Sphere(radius=1.0 + k, center=(3.0 * k, 0.0, 0.0)).triangulate()
        ball.cell_data["StructureId"] = np.full(ball.n_cells, k, dtype=np.int32)
        parts.append(ball)
    surface = pv.merge(parts)
    surface.field_data["StructureName"] = np.array(names)
    surface.field_data["Volume"] = np.array([4.19 * (1 + k) ** 3 for k in range(len(names))])
    surface.field_data["SurfaceArea"] = np.array([12.6 * (1 + k) ** 2 for k in range(len(names))])
    return surface


def rows_of(blocks, *, failed=()):
    rows = []
    for k in range(blocks.n_blocks):
        fd = blocks[k].field_data
        rows.append(
            {
                "Section": k,
                "Z": float(fd["SectionZ"][0]),
                "RotationDeg": 6.0 * (k - 2),
                "TranslationX": 3.0 * (k - 2),
                "TranslationY": -2.0 * k,
                "Scale": 1.0,
                "BendingEnergy": 0.5,
                "Failed": k in failed,
                "Flags": str(fd["StackFlags"][0]) + (",failed" if k in failed else ""),
            }
        )
    return rows


def inside(fig, artist) -> bool:
    """The artist's extent lies in the picture (the figure redrawn on an Agg canvas: pyplot closed it)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    box = artist.get_window_extent(canvas.get_renderer())
    return box.x0 >= 0 and box.y0 >= 0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height


@pytest.mark.parametrize("name", ["lung", "Mystery_Object_2", "a structure with a long name indeed"])
def test_a_long_structure_name_stays_inside_the_picture(tmp_path, name, figures):
    """pyvista placed an upper-right legend by its height: a wide one ran off the right edge."""
    path = render_surface(surface_of([name]), tmp_path / "surface.png", window_size=(900, 500))
    rgb = pixels(path)
    for edge in (rgb[:, -3:], rgb[:, :3], rgb[-3:], rgb[:3]):
        assert (edge >= 250).all(), (
            f"{np.count_nonzero((edge < 250).any(axis=-1))} coloured pixels at an edge"
        )
    (fig,) = figures
    texts = [t for ax in fig.axes for t in ax.texts]
    assert any(t.get_text() == name for t in texts)
    assert all(inside(fig, t) for t in texts if t.get_text())


def test_every_structure_has_its_export_colour_and_its_volume_in_cubed_units(tmp_path, figures):
    names = ["heart", "liver", "stomach"]
    path = render_surface(surface_of(names), tmp_path / "surface.png", units="microns")
    rgb = pixels(path)
    for name, colour in structure_colours(names).items():
        near = (np.abs(rgb - np.round(np.array(colour) * 255)) <= 4).all(axis=-1)
        assert near.sum() > 100, f"{name} hardly drawn in its colour {colour} ({near.sum()} pixels)"
    (fig,) = figures
    headers = {t.get_text() for t in fig.axes[-1].texts}
    assert {"volume (µm³)", "surface area (µm²)"} <= headers


def shaft_scene(inside=True):
    """A round shaft (radius 3) around a small ball, a smaller one just outside it on its far side.

    PyReconstruct's dendrite d01 with a mitochondrion inside (without
    `inside`, none) and a synapse's density behind it, seen from
    surface.png's camera (issue 11).
    """
    from sectiontps.filters.stack_pictures import VIEW_DIRECTION

    towards = np.asarray(VIEW_DIRECTION) / np.linalg.norm(VIEW_DIRECTION)
    named = {
        "d01": pv.Sphere(radius=3.0),
        "mito1": pv.Sphere(radius=0.8, center=(0.5, 0.5, 0.5)),
        "psd1": pv.Sphere(radius=0.5, center=tuple(-3.6 * towards)),
    }
    if not inside:
        del named["mito1"]
    balls = list(named.values())
    for k, ball in enumerate(balls):
        ball.cell_data["StructureId"] = np.full(ball.n_cells, k, dtype=np.int32)
    surface = pv.merge(balls)
    surface.field_data["StructureName"] = np.array(list(named))
    surface.field_data["Volume"] = np.array([ball.volume for ball in balls])
    surface.field_data["SurfaceArea"] = np.array([ball.area for ball in balls])
    return surface


def test_a_structure_enclosed_or_hidden_by_another_shows_in_its_colour(tmp_path, figures):
    """Issue 11: the opaque shaft hid the ball inside it and the one behind it (none of their pixels).

    Seen through the translucent shaft a ball's colour is mixed with the
    shaft's and shaded: its hue is the legend's, saturated, unlike the
    shaft's pale blue-grey and the white around.
    """
    from matplotlib.colors import rgb_to_hsv

    path = render_surface(shaft_scene(), tmp_path / "surface.png", units="microns")
    (fig,) = figures
    view = fig.axes[0].get_window_extent()
    rgb = pixels(path)[:, : int(view.x1)] / 255.0
    hsv = rgb_to_hsv(rgb)
    colours = structure_colours(["d01", "mito1", "psd1"])
    for name in ("mito1", "psd1"):
        hue = rgb_to_hsv(np.array(colours[name]))[0]
        off = np.abs((hsv[..., 0] - hue + 0.5) % 1.0 - 0.5) * 360
        shown = np.count_nonzero((off <= 10) & (hsv[..., 1] >= 0.25))
        assert shown > 300, f"{name} hardly shows in its legend's hue ({shown} pixels)"
    swatches = {t.get_text(): t for t in fig.axes[-1].texts if t.get_text() in colours}
    assert set(swatches) == set(colours)


def test_only_a_structure_that_encloses_or_hides_another_is_translucent():
    from sectiontps.filters.stack_pictures import _enclosing_structures, _structure_parts

    def translucent(surface):
        names = list(surface.field_data["StructureName"])
        parts = _structure_parts(surface, np.asarray(surface.cell_data["StructureId"]), len(names))
        return {names[k] for k in _enclosing_structures(dict(enumerate(parts)))}

    assert translucent(shaft_scene()) == {"d01"}
    assert translucent(shaft_scene(inside=False)) == {"d01"}  # it only hides psd1
    assert translucent(surface_of(["heart", "liver", "stomach"])) == set()  # overlapping neighbours
    assert translucent(surface_of(["lung"])) == set()


def test_the_stack_picture_marks_the_reference_and_keeps_its_legends_inside(tmp_path, figures):
    aligned = stack()
    render_stack(
        [(aligned, "Sections as acquired"), (aligned, "Sections aligned")],
        tmp_path / "stack.png",
        units="microns",
        window_size=(1200, 1000),
    )
    (fig,) = figures
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    assert len(legends) == 2
    assert all(inside(fig, legend) for legend in legends)
    labels = [t.get_text() for legend in legends for t in legend.get_texts()]
    assert {"body", "liver", "reference section", "z = 4 µm (reference)"} <= set(labels)
    structure_legend = fig.legends[0]
    for handle, text in zip(structure_legend.legend_handles, structure_legend.get_texts(), strict=True):
        if text.get_text() in ("body", "liver"):
            assert matplotlib.colors.to_rgb(handle.get_color()) == pytest.approx(
                structure_colours(["body", "liver"])[text.get_text()]
            )
    above = [ax for ax in fig.axes if ax.name != "3d"]
    assert [ax.get_xlabel() for ax in above] == ["x (µm)", "x (µm)"]
    assert all(ax.get_zlabel() == "z (µm)" for ax in fig.axes if ax.name == "3d")


def test_the_view_from_above_draws_the_reference_and_its_nearest_neighbours():
    assert shown_sections(stack()) == [0, 1, 2, 3]
    assert shown_sections(stack(), 3) == [1, 2, 3]


def test_truth_of_a_section_turned_10_degrees_about_its_centre_relative_to_the_reference():
    # both mounted about the origin after a shift (1, 2): relative to the reference, a turn about (1, 2)
    reference = section(0.0, truth=_rigid(5.0, (1.0, 2.0), (0.0, 0.0)), flags="reference", shift=(1.0, 2.0))
    turned = section(1.0, truth=_rigid(15.0, (1.0, 2.0), (0.0, 0.0)), shift=(1.0, 2.0))
    truth = true_misalignment(pv.MultiBlock([reference, turned]))
    rotation, x, y = truth[1.0]
    assert rotation == pytest.approx(10.0)
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-9)  # its centroid (1, 2) does not move
    assert truth[0.0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_parameters_on_z_with_the_reference_marked_and_failures_shaded(tmp_path, figures):
    blocks = stack()
    plot_parameters(rows_of(blocks, failed=(4,)), tmp_path / "parameters.png", units="microns")
    (fig,) = figures
    axes = fig.axes
    assert axes[-1].get_xlabel() == "z, position along the cutting axis (µm)"
    assert axes[1].get_ylabel() == "translation (µm)"
    for ax in axes:
        verticals = [
            line for line in ax.lines if len(set(line.get_xdata())) == 1 and line.get_linestyle() == "--"
        ]
        assert [line.get_xdata()[0] for line in verticals] == [4.0], "the reference section at z = 4"
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "reference section (z = 4 µm)" in labels
    assert "registration failed (1 section)" in labels
    assert all(inside(fig, ax.get_legend()) for ax in axes if ax.get_legend())
    assert not any("true" in (line.get_label() or "") for ax in axes for line in ax.lines)


def test_the_demo_truth_is_drawn_where_the_aligned_stack_carries_it(tmp_path, figures):
    blocks = pv.MultiBlock()
    for k in range(5):
        blocks.append(
            section(2.0 * k, truth=_rigid(6.0 * (k - 2), (0, 0), (0, 0)), flags="reference" if k == 2 else "")
        )
    plot_parameters(rows_of(blocks), tmp_path / "parameters.png", aligned=blocks)
    (fig,) = figures
    true = {line.get_label(): line for ax in fig.axes for line in ax.lines if "true" in line.get_label()}
    assert set(true) == {"true", "x true", "y true"}
    assert list(true["true"].get_ydata()) == pytest.approx([-12.0, -6.0, 0.0, 6.0, 12.0])
    assert list(true["x true"].get_ydata()) == pytest.approx([0.0] * 5, abs=1e-9)


def test_a_section_without_contours_leaves_a_gap_not_a_zero(tmp_path, figures):
    """The VTK table holds 0 where a no-contour section has no value: drawn, it would look aligned."""
    rows = rows_of(stack())
    rows[3]["Flags"] = "no-contour"
    plot_parameters(rows, tmp_path / "parameters.png")
    (fig,) = figures
    (rotation,) = [line for line in fig.axes[0].lines if len(line.get_xdata()) == 5]
    assert np.isnan(rotation.get_ydata()[3])
    assert np.isfinite(np.delete(rotation.get_ydata(), 3)).all()
