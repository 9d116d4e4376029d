"""The bundled demo stack is what data/README.md says it is.

A user loads ``data/demo_stack.vtm``, expects one block per section with the
contours of a few frog organs, each section misaligned by the rigid
transform stored beside it, and the ground truth to score a reconstruction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

DATA = Path(__file__).resolve().parents[2] / "data"




@pytest.fixture(scope="module")
def stack():
    return pv.read(DATA / "demo_stack.vtm")




def loops(section):
    """(points (k, 3), TruePoints, AlignedPoints, name) of each contour cell."""
    names = section.cell_data["StructureName"]
    out = []
    for cell in range(section.n_cells):
        ids = np.asarray(section.get_cell(cell).point_ids)
        assert ids[0] == ids[-1], f"contour {cell} is not closed"
        ids = ids[:-1]
        out.append(
            (
                np.asarray(section.points[ids], dtype=np.float64),
                np.asarray(section.point_data["TruePoints"][ids], dtype=np.float64),
                np.asarray(section.point_data["AlignedPoints"][ids], dtype=np.float64),
                str(names[cell]),
            )
        )
    return out


def signed_area(xy):
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def crossings(xy):
    """Pairs of non-adjacent segments of a closed polygon that cross."""
    a, b = xy, np.roll(xy, -1, axis=0)
    n = len(xy)

    def side(p, q, r):
        return np.sign(
            (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
            - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
        )

    i, j = np.triu_indices(n, 2)
    keep = (j - i) % n != n - 1
    i, j = i[keep], j[keep]
    d1 = side(a[i], b[i], a[j]) * side(a[i], b[i], b[j])
    d2 = side(a[j], b[j], a[i]) * side(a[j], b[j], b[i])
    return int(np.count_nonzero((d1 < 0) & (d2 < 0)))


def test_one_block_per_section_in_z_order(stack, truth):
    assert stack.n_blocks == len(truth["sections"]) == 49
    z = [float(stack[i].field_data["SectionZ"][0]) for i in range(stack.n_blocks)]
    assert z == [s["z"] for s in truth["sections"]]
    assert np.all(np.diff(z) == pytest.approx(truth["section_spacing"]))
    for i in range(stack.n_blocks):
        assert stack.get_block_name(i) == truth["sections"][i]["name"]
        points = stack[i].points
        assert np.all(points[:, 2] == np.float32(z[i])), "a section lies in a plane z = const"


def test_every_contour_is_a_closed_counter_clockwise_simple_loop(stack, truth):
    names = set(truth["structures"])
    for i in range(stack.n_blocks):
        section = stack[i]
        assert list(section.cell_data["ContourId"]) == list(range(section.n_cells))
        ids = section.cell_data["StructureId"]
        for cell, (points, true_points, _, name) in enumerate(loops(section)):
            assert name in names
            assert truth["structures"][ids[cell]] == name
            assert len(points) >= 24
            assert signed_area(true_points[:, :2]) > 0
            assert signed_area(points[:, :2]) > 0, "a rigid mounting keeps the orientation"
            assert crossings(true_points[:, :2]) == 0, f"section {i} contour {cell}"


def test_stored_points_are_the_rigid_mounting_of_the_aligned_points(stack, truth):
    for i, record in enumerate(truth["sections"]):
        section = stack[i]
        matrix = np.asarray(record["rigid_matrix"])
        field = np.asarray(section.field_data["TrueRigidMatrix"]).reshape(4, 4)
        np.testing.assert_allclose(field[:2, :2], matrix[:2, :2])
        np.testing.assert_allclose(field[:2, 3], matrix[:2, 2])
        theta = np.radians(record["rotation_deg"])
        np.testing.assert_allclose(
            matrix[:2, :2], [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
        )
        center = np.asarray(record["rigid_center"])
        np.testing.assert_allclose(
            matrix[:2, :2] @ center + matrix[:2, 2], center + record["translation"]
        )
        aligned = np.asarray(section.point_data["AlignedPoints"], dtype=np.float64)[:, :2]
        mounted = aligned @ matrix[:2, :2].T + matrix[:2, 2]
        np.testing.assert_allclose(section.points[:, :2], mounted, atol=1e-3)


def test_misalignment_and_deformation_stay_in_the_documented_ranges(stack, truth):
    parameters = truth["parameters"]
    rotations = np.array([s["rotation_deg"] for s in truth["sections"]])
    shifts = np.linalg.norm([s["translation"] for s in truth["sections"]], axis=1)
    assert np.abs(rotations).max() <= parameters["max_rotation_deg"]
    assert shifts.max() <= parameters["max_shift"]
    assert np.abs(rotations).max() > 10.0, "the misalignment is not trivially small"
    low, high = parameters["compression_range"]
    for i, record in enumerate(truth["sections"]):
        assert low <= record["compression"] <= high
        true_points = np.asarray(stack[i].point_data["TruePoints"], dtype=np.float64)[:, :2]
        aligned = np.asarray(stack[i].point_data["AlignedPoints"], dtype=np.float64)[:, :2]
        reach = np.linalg.norm(true_points - record["deformation_center"], axis=1)
        bound = (1.0 - record["compression"]) * reach + record["bulge_amplitude"] + 1e-3
        moved = np.linalg.norm(aligned - true_points, axis=1)
        assert np.all(moved <= bound)
        assert moved.max() > 1.0, "every section is deformed"


def test_truth_holds_reference_volumes_of_each_structure(truth):
    spacing = truth["voxel_spacing"]
    assert spacing == [1.0, 1.0, 1.5]
    for name in truth["structures"]:
        reference = truth["reference_surfaces"][name]
        assert reference["volume"] == pytest.approx(reference["voxel_volume"], rel=0.02)
        assert reference["area"] > 0


def test_contours_are_traced_from_the_frog_labels(stack, truth, demo_script):
    """Every true contour point lies on the label boundary of its structure."""
    script = demo_script
    labels, _ = script.load_labels()
    masks = script.structure_masks(labels, [s["slice"] for s in truth["sections"][::12]])
    from scipy import ndimage

    for i in range(0, len(truth["sections"]), 12):
        record = truth["sections"][i]
        for _, true_points, _, name in loops(stack[i]):
            mask = masks[name][record["slice"]]
            edge = ndimage.distance_transform_edt(~mask) + ndimage.distance_transform_edt(mask)
            x, y = true_points[:, 0], true_points[:, 1]
            values = ndimage.map_coordinates(edge, [y, x], order=1)
            assert np.median(values) <= 1.5, f"{name} in {record['name']}"


#: Rebuilt coordinates may differ from the committed ones by round-off of
#: another numpy/scipy (the files store float64): this, relative to the values' size.
REBUILD_RTOL = 1e-9


def assert_same_json(rebuilt, committed, where="demo_truth.json"):
    """The same keys, lists and strings; numbers equal to ``REBUILD_RTOL``."""
    if isinstance(committed, dict):
        assert isinstance(rebuilt, dict), where
        assert sorted(rebuilt) == sorted(committed), where
        for key in committed:
            assert_same_json(rebuilt[key], committed[key], f"{where}[{key!r}]")
    elif isinstance(committed, list):
        assert isinstance(rebuilt, list), where
        assert len(rebuilt) == len(committed), where
        for i, (a, b) in enumerate(zip(rebuilt, committed, strict=True)):
            assert_same_json(a, b, f"{where}[{i}]")
    elif isinstance(committed, float) or isinstance(rebuilt, float):
        assert rebuilt == pytest.approx(committed, rel=REBUILD_RTOL, abs=1e-12), where
    else:
        assert rebuilt == committed, where


def assert_same_arrays(rebuilt, committed, where):
    """Same array names and shapes; strings and integers equal, floats to ``REBUILD_RTOL``."""
    assert sorted(rebuilt.keys()) == sorted(committed.keys()), where
    for name in committed:
        a, b = np.asarray(rebuilt[name]), np.asarray(committed[name])
        assert a.shape == b.shape, f"{where} {name}"
        assert a.dtype.kind == b.dtype.kind, f"{where} {name}"
        if b.dtype.kind == "f":
            scale = max(float(np.abs(b).max(initial=0.0)), 1.0)
            np.testing.assert_allclose(a, b, rtol=0, atol=REBUILD_RTOL * scale, err_msg=f"{where} {name}")
        else:
            np.testing.assert_array_equal(a, b, err_msg=f"{where} {name}")


@pytest.mark.slow
def test_the_script_rebuilds_the_committed_files(tmp_path, demo_script):
    """data/make_demo_stack.py rebuilds what is committed: the same sections, contours and arrays.

    Compared by content, not bytes (a VTK upgrade may write the same data
    differently): block names, point coordinates, the contour cells, every
    point, cell and field array, and the ground truth, floats to ``REBUILD_RTOL``.
    """
    import json

    demo_script.build(tmp_path)
    truth = json.loads((DATA / "demo_truth.json").read_text())
    assert_same_json(json.loads((tmp_path / "demo_truth.json").read_text()), truth)
    written = sorted(p.name for p in (tmp_path / "demo_stack").iterdir())
    assert written == sorted(p.name for p in (DATA / "demo_stack").iterdir())
    rebuilt, committed = pv.read(tmp_path / "demo_stack.vtm"), pv.read(DATA / "demo_stack.vtm")
    assert rebuilt.keys() == committed.keys()
    for name, a, b in zip(committed.keys(), rebuilt, committed, strict=True):
        assert (a.n_points, a.n_cells) == (b.n_points, b.n_cells), name
        scale = max(float(np.abs(b.points).max(initial=0.0)), 1.0)
        np.testing.assert_allclose(a.points, b.points, rtol=0, atol=REBUILD_RTOL * scale, err_msg=name)
        np.testing.assert_array_equal(a.lines, b.lines, err_msg=name)
        np.testing.assert_array_equal(a.faces, b.faces, err_msg=name)
        for kind in ("point_data", "cell_data", "field_data"):
            assert_same_arrays(getattr(a, kind), getattr(b, kind), f"{name} {kind}")
