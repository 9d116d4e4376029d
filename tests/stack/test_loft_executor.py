"""The structures lofted on worker processes: the same surface, bit for bit, as lofted here.

``sectiontps reconstruct`` lofts each structure on the process pool that ran
the registrations (:meth:`LoftSections.SetExecutor`): the contours go out as
plain arrays, the surface and its measurements come back as plain arrays
(:mod:`sectiontps.filters.plain`). Nothing of the result may depend on
where it was computed, the warnings included.
"""

from __future__ import annotations

import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.filters.loft import LoftSectionsWarning, loft_sections  # noqa: E402
from sectiontps.filters.plain import Narrowed, polydata_arrays, polydata_from_arrays  # noqa: E402


def _stack():
    """Five structures on 9 sections: drifting blobs, one in two pieces (and overlapping traces on
    section 2), one on 2 sections only."""
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    blocks = pv.MultiBlock()
    for k in range(9):
        rings = []
        for j in range(3):
            r = 2.0 + 0.3 * np.sin(k / 3 + j) + 0.2 * np.cos(3 * t + j)
            rings.append((f"blob{j}", np.column_stack([8 * j + 0.2 * k + r * np.cos(t), r * np.sin(t)])))
        for x in (-10.0, -4.0) if k != 2 else (-10.0, -9.5, -4.0):  # two pieces, overlapping traces on 2
            rings.append(("pair", np.column_stack([x + np.cos(t), 6 + np.sin(t)])))
        if k in (3, 4):
            rings.append(("slab", np.column_stack([30 + np.cos(t), np.sin(t)])))
        points, lines, names, start = [], [], [], 0
        for name, ring in rings:
            points.append(np.column_stack([ring, np.full(len(ring), 0.5 * k)]))
            lines.append([len(ring) + 1, *range(start, start + len(ring)), start])
            names.append(name)
            start += len(ring)
        poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
        poly.cell_data["StructureName"] = np.array(names)
        blocks.append(poly, f"section_{k}")
    return blocks


def _loft(executor=None, method="implicit"):
    with pytest.warns(LoftSectionsWarning) as caught:
        surface = loft_sections(_stack(), method=method, executor=executor, resolution=40)
    return surface, [str(w.message) for w in caught]


def _assert_same(a, b):
    assert a.n_points == b.n_points
    assert a.n_cells == b.n_cells
    np.testing.assert_array_equal(a.points, b.points)
    assert a.points.dtype == b.points.dtype
    np.testing.assert_array_equal(a.faces, b.faces)
    for data in ("point_data", "cell_data", "field_data"):
        x, y = getattr(a, data), getattr(b, data)
        assert list(x.keys()) == list(y.keys()), data
        for key in x:
            u, v = np.asarray(x[key]), np.asarray(y[key])
            assert u.dtype == v.dtype, key
            np.testing.assert_array_equal(u, v, err_msg=key)
    assert a.point_data.active_normals_name == b.point_data.active_normals_name == "Normals"


@pytest.mark.parametrize("method", ["implicit", "ruled"])
def test_a_process_pool_lofts_the_serial_surface_bit_for_bit(method):
    here, _ = _loft(method=method)
    with ProcessPoolExecutor(2) as pool:
        there, _ = _loft(pool, method=method)
    assert [str(n) for n in there.field_data["StructureName"]] == ["blob0", "blob1", "blob2", "pair", "slab"]
    _assert_same(here, there)


def test_the_warnings_are_the_same_and_in_structure_order():
    _here, notes_here = _loft()
    with ProcessPoolExecutor(2) as pool:
        there, notes_there = _loft(pool)
    assert notes_there == notes_here
    assert any(n.startswith("pair: traces overlap on 1 sections (section_2") for n in notes_there)
    assert list(there.field_data["Pieces"]) == [1, 1, 1, 2, 1]
    assert str(there.field_data["StructureFlags"][4]) == "few-sections"


def test_plain_arrays_rebuild_the_same_polydata_after_pickling():
    surface, _ = _loft()
    arrays = pickle.loads(pickle.dumps(polydata_arrays(surface)))
    _assert_same(pv.wrap(polydata_from_arrays(arrays)), surface)
    # the triangles travel narrowed, the evenly spaced offsets as a step
    offsets, connectivity = arrays["Polys"]
    assert offsets.values is None
    assert offsets.step == 3
    assert connectivity.values.itemsize < 8
    assert connectivity.array().dtype == np.int64


def test_narrowed_keeps_type_and_values_at_the_limits():
    for values in (
        np.array([0, 255], dtype=np.int64),
        np.array([-129, 5, 7], dtype=np.int64),
        np.array([2**40, -3, 9], dtype=np.int64),
        np.array([7], dtype=np.int32),
        np.array([], dtype=np.int64),
        np.array([[1, 2], [3, 4]], dtype=np.int64),
    ):
        back = pickle.loads(pickle.dumps(Narrowed(values))).array()
        assert back.dtype == values.dtype
        assert back.shape == values.shape
        np.testing.assert_array_equal(back, values)
    assert Narrowed(np.array([0, 255, 7], dtype=np.int64)).values.dtype == np.uint8
    assert Narrowed(np.array([2**40, -3, 9])).values.dtype == np.int64
