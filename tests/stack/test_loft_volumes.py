"""Small structures keep their volume: every structure on 3 sections or more within 3 % of Cavalieri.

A user lofts a series as its authors aligned it and compares each
structure's volume with the Cavalieri estimate (trace areas times section
thickness, the number RECONSTRUCT and PyReconstruct report). A grid sized
to the whole stack made a dendrite a few cells wide, or a blob on three
sections, come out at a fraction of it; each structure now gets its own
grid. Structures on one or two sections are flagged ``few-sections`` with
their Cavalieri volume still given; overlapping traces are flagged.

The shared series live in ../shared/datasets (see its README); those tests
skip, saying so, where the folder is absent.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.filters.loft import FLAGS, LoftSections, LoftSectionsWarning, loft_sections  # noqa: E402
from sectiontps.io import read_pyreconstruct, read_reconstruct_series  # noqa: E402
from sectiontps.io.series import SeriesWarning  # noqa: E402
from sectiontps.loft import TriangleMesh, follow_path, path_offsets, signed_distance_stack  # noqa: E402

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
SERIES = {
    "mystery2": ("mystery-object/mystery2.ser", read_reconstruct_series),
    "shapes1": ("pyreconstruct/shapes1.jser", read_pyreconstruct),
    "shapes2": ("pyreconstruct/shapes2.jser", read_pyreconstruct),
    "cube": ("reconstruct-cube/Cube_Ideal.ser", read_reconstruct_series),
}


# ---- stacks --------------------------------------------------------------------------


def circle(radius, center=(0.0, 0.0), count=64):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)]) + center


def stack(layers, gap=1.0):
    """``layers[i]``: the (name, (m, 2) contour) pairs of section i, at z = i * gap."""
    blocks = pv.MultiBlock()
    for i, layer in enumerate(layers):
        points, lines, names, start = [], [], [], 0
        for name, ring in layer:
            m = len(ring)
            points.append(np.column_stack([ring, np.full(m, i * gap)]))
            lines.append([m + 1, *range(start, start + m), start])
            names.append(name)
            start += m
        poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
        poly.cell_data["StructureName"] = np.array(names)
        blocks.append(poly, f"section_{i:03d}")
    return blocks


def aligned_series(series):
    """A series' closed traces in its stored (aligned) frame, one block per section with traces."""
    blocks = pv.MultiBlock()
    for section in series.sections:
        points, lines, names, start = [], [], [], 0
        for trace in section.transformed_traces():
            if not trace.closed:
                continue  # an open trace is a line, not an outline
            m = len(trace.points)
            points.append(np.column_stack([trace.points, np.full(m, section.z)]))
            lines.append([m + 1, *range(start, start + m), start])
            names.append(trace.name)
            start += m
        if points:
            poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
            poly.cell_data["StructureName"] = np.array(names)
            blocks.append(poly, f"section_{section.index:03d}")
    return blocks


def lofted(blocks):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LoftSectionsWarning)
        return loft_sections(blocks)


def rows(surface):
    fd = surface.field_data
    return {
        str(name): {
            "ratio": float(fd["VolumeRatio"][k]),
            "cavalieri": float(fd["CavalieriVolume"][k]),
            "sections": int(fd["Sections"][k]),
            "flags": str(fd["StructureFlags"][k]).split(",") if str(fd["StructureFlags"][k]) else [],
        }
        for k, name in enumerate(fd["StructureName"])
    }


def assert_closed_and_outward(surface):
    faces = surface.faces.reshape(-1, 4)
    assert np.all(faces[:, 0] == 3)
    ids = np.asarray(surface.cell_data["StructureId"])
    for sid in np.unique(ids):
        mesh = TriangleMesh(np.asarray(surface.points, dtype=float), faces[ids == sid, 1:])
        assert mesh.edge_counts() == (0, 0), f"structure {sid} is not closed"
        assert mesh.volume > 0, f"structure {sid} faces inwards"
    normals = np.asarray(surface.point_data["Normals"])
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-3)


def check_targets(table):
    for name, row in table.items():
        assert row["cavalieri"] > 0, name
        if row["sections"] >= 3:
            assert row["ratio"] == pytest.approx(1.0, abs=0.03), f"{name}: {row}"
            assert "few-sections" not in row["flags"], name
        else:
            assert "few-sections" in row["flags"], name
        assert set(row["flags"]) <= set(FLAGS)


# ---- shared real series ---------------------------------------------------------------


@pytest.mark.parametrize("key", sorted(SERIES))
def test_real_series_under_their_stored_alignment_keep_every_volume(key):
    relative, reader = SERIES[key]
    path = DATASETS / relative
    if not path.exists():
        pytest.skip(f"{path} is absent (public series from ../shared/datasets, see its README)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)  # 2-point traces dropped, noted by the reader
        series = reader(path)
    surface = lofted(aligned_series(series))
    table = rows(surface)
    check_targets(table)
    assert_closed_and_outward(surface)
    if key == "shapes2":
        # "linalign" (three specks on two sections) and "merge" (two overlapping
        # traces on one section) are reported, with their Cavalieri volume.
        assert table["linalign"]["sections"] == 2
        assert "few-sections" in table["linalign"]["flags"]
        assert {"few-sections", "overlapping-traces"} <= set(table["merge"]["flags"])


# ---- synthetic small structures --------------------------------------------------------

BODY = ("body", circle(128.0, count=256))  # the stack is 256 wide: its old grid cell was 1


def straight_dendrite():
    """A dendrite 3 old grid cells wide beside the body, straight through 40 sections."""
    return stack([[BODY, ("dendrite", circle(1.5, (60.0, 0.0), 32))] for _ in range(40)])


def oblique_dendrite():
    """The same, moving one radius per section (45 degrees)."""
    return stack([[BODY, ("dendrite", circle(1.5, (20.0 + 1.5 * i, 0.0), 32))] for i in range(40)])


def wavy_dendrite():
    """The same, wandering and swelling."""
    wander = [(20 + 10 * np.sin(i / 5), 5 * np.cos(i / 4)) for i in range(40)]
    return stack([[BODY, ("dendrite", circle(1.5 + 0.5 * np.sin(i / 3), wander[i], 32))] for i in range(40)])


def blob_and_specks():
    """A blob 5 to 8 wide on 3 sections; three triangles 1.6 wide far apart, on 3 sections."""
    layers = []
    triangle = np.array([[0.0, 0.0], [1.6, 0.0], [0.8, 1.5]])
    for i in range(40):
        layer = [BODY]
        if i in (10, 11, 12):
            layer.append(("blob", circle([2.5, 4.0, 2.5][i - 10], (-50.0, 30.0), 48)))
        if i in (20, 21, 22):
            grow = [1.0, 1.2, 1.0][i - 20]
            corners = ((-60, -60), (-60, 0), (0, -60))
            layer += [("specks", triangle * grow + c + 0.3 * (i - 20)) for c in corners]
        layers.append(layer)
    return stack(layers)


def nested_shells():
    """A hollow cell (outline and cavity, one structure) around its core, 12 sections."""
    layers = []
    for i in range(12):
        s = np.sin(np.pi * (i + 0.5) / 12)
        layers.append(
            [
                ("shell", circle(40 * s + 5, count=128)),
                ("shell", circle(30 * s + 3, count=128)),  # the shell's cavity
                ("core", circle(20 * s + 2, count=96)),
            ]
        )
    return stack(layers, gap=4.0)


SYNTHETIC = {
    "straight dendrite": straight_dendrite,
    "oblique dendrite": oblique_dendrite,
    "wavy dendrite": wavy_dendrite,
    "blob and specks": blob_and_specks,
    "nested shells": nested_shells,
}


@pytest.mark.parametrize("make", [straight_dendrite, oblique_dendrite, wavy_dendrite])
def test_a_dendrite_three_old_grid_cells_wide_across_40_sections(make):
    surface = lofted(make())
    table = rows(surface)
    check_targets(table)
    assert table["dendrite"]["ratio"] == pytest.approx(1.0, abs=0.01)
    assert_closed_and_outward(surface)


def test_a_blob_on_three_sections_and_specks_scattered_on_three():
    surface = lofted(blob_and_specks())
    table = rows(surface)
    check_targets(table)
    assert int(surface.field_data["Pieces"][list(table).index("specks")]) == 3
    assert_closed_and_outward(surface)


def test_nested_shells_a_hollow_cell_around_its_core():
    surface = lofted(nested_shells())
    table = rows(surface)
    check_targets(table)
    outer = np.pi * ((40 * np.sin(np.pi * (np.arange(12) + 0.5) / 12) + 5) ** 2)
    assert table["shell"]["cavalieri"] < 4.0 * outer.sum(), "the cavity is taken out"
    assert_closed_and_outward(surface)


def test_structures_on_one_or_two_sections_are_reported_with_their_cavalieri_volume():
    layers = [[BODY] for _ in range(6)]
    layers[2].append(("single", circle(3.0, (40.0, 40.0))))
    layers[3].append(("pair", circle(3.0, (-40.0, 40.0))))
    layers[4].append(("pair", circle(3.0, (-40.0, 40.0))))
    table = rows(lofted(stack(layers, gap=2.0)))
    assert table["single"]["flags"] == ["few-sections"]
    assert table["pair"]["flags"] == ["few-sections"]
    assert table["single"]["cavalieri"] == pytest.approx(2.0 * np.pi * 9, rel=0.01)
    assert table["pair"]["cavalieri"] == pytest.approx(2 * 2.0 * np.pi * 9, rel=0.01)
    assert table["body"]["flags"] == []


def test_overlapping_traces_are_joined_and_flagged():
    layers = [[("cell", circle(10.0)), ("cell", circle(10.0, (8.0, 0.0)))] for _ in range(5)]
    blocks = stack(layers)
    with pytest.warns(LoftSectionsWarning, match=r"traces overlap on 5 sections .* lofted as their union"):
        surface = loft_sections(blocks)
    row = rows(surface)["cell"]
    assert row["flags"] == ["overlapping-traces"]
    # Two disks of radius 10 whose centres are 8 apart: union = 2 pi r^2 - lens.
    d, r = 8.0, 10.0
    lens = 2 * r**2 * np.arccos(d / (2 * r)) - 0.5 * d * np.sqrt(4 * r**2 - d**2)
    union = (2 * np.pi * r**2 - lens) * 5
    volume = row["ratio"] * row["cavalieri"]
    assert volume == pytest.approx(union, rel=0.01)


def test_a_dendrite_crossing_the_stack_obliquely_keeps_a_fine_compact_grid():
    # 60 units sideways over 40 sections (56 degrees off the z axis), 2 wide: its
    # bounding box is 30 times its width.
    layers = [[("dendrite", circle(1.0, (-30.0 + 1.5 * i, 0.0), 32))] for i in range(41)]
    surface = lofted(stack(layers))
    row = rows(surface)["dendrite"]
    assert row["ratio"] == pytest.approx(1.0, abs=0.01)
    assert row["flags"] == []
    assert float(surface.field_data["GridSpacing"][0]) < 2.0 / 12
    assert int(surface.field_data["Pieces"][0]) == 1
    assert surface.bounds[0] == pytest.approx(-31.0, abs=0.05)
    assert surface.bounds[1] == pytest.approx(31.0, abs=0.05)
    assert_closed_and_outward(surface)


def test_path_offsets_follow_an_oblique_structure_and_keep_the_volume():
    sections = [[circle(1.0, (3.0 * i, 0.0))] for i in range(6)]
    z = np.arange(6.0)
    offsets = path_offsets(sections, z)
    np.testing.assert_allclose(offsets[:, 0], 3.0 * np.arange(6), atol=1e-9)
    moved = follow_path(np.array([[0.0, 0.0, 2.5], [0.0, 0.0, -7.0]]), z, offsets)
    np.testing.assert_allclose(moved, [[7.5, 0.0, 2.5], [0.0, 0.0, -7.0]], atol=1e-9)
    assert not np.any(path_offsets([[circle(5.0)], [circle(5.0, (0.5, 0.0))]], [0.0, 1.0]))


def test_an_automatic_grid_over_the_memory_budget_is_coarsened_and_says_so():
    sections = [[circle(50.0, count=256)]] * 10
    fine = signed_distance_stack(sections, np.arange(10.0))
    tight = signed_distance_stack(sections, np.arange(10.0), max_values=200_000)
    assert tight.values.size <= 200_000
    assert tight.spacing[0] > fine.spacing[0]
    assert "to stay within 200,000 grid values" in tight.notes[0]
    with pytest.raises(ValueError, match=r"would hold [\d,]+ values .* more than 200,000"):
        signed_distance_stack(sections, np.arange(10.0), spacing=0.1, max_values=200_000)


def test_plain_interpolation_is_still_there_and_loses_volume_where_shapes_grow():
    layers = [[("blob", circle(r, count=96))] for r in (2.0, 6.0, 10.0, 6.0, 2.0)]
    kept = rows(lofted(stack(layers)))["blob"]["ratio"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LoftSectionsWarning)
        plain = rows(loft_sections(stack(layers), preserve_area=False))["blob"]["ratio"]
    assert kept == pytest.approx(1.0, abs=0.01)
    assert plain < 0.95, "distances interpolated linearly make the radius linear, not the area"
    algorithm = LoftSections()
    with pytest.raises(ValueError, match="CellsAcross must be a positive number, got 0"):
        algorithm.SetCellsAcross(0)
    mtime = algorithm.GetMTime()
    algorithm.SetPreserveArea(True)
    assert algorithm.GetMTime() == mtime, "no change, no Modified()"
    algorithm.SetPreserveArea(False)
    assert algorithm.GetMTime() > mtime
    assert algorithm.GetPreserveArea() is False


def main() -> None:
    """Print lofted / Cavalieri volume per structure: ``python tests/stack/test_loft_volumes.py``."""
    cases = []
    for key, (relative, reader) in sorted(SERIES.items()):
        if (DATASETS / relative).exists():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SeriesWarning)
                cases.append((key, aligned_series(reader(DATASETS / relative))))
        else:
            print(f"{key}: {DATASETS / relative} is absent")
    cases += [(name, make()) for name, make in SYNTHETIC.items()]
    print(f"{'series':18s} {'structure':18s} {'sections':>8s} {'volume / Cavalieri':>19s}  flags")
    for case, blocks in cases:
        for name, row in rows(lofted(blocks)).items():
            flags = ",".join(row["flags"])
            print(f"{case:18s} {name:18s} {row['sections']:8d} {row['ratio']:19.4f}  {flags}")


if __name__ == "__main__":
    main()
