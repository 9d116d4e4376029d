"""Lofting in the numerical core: closed surfaces from stacks of contours.

The user has aligned sections and wants the 3D shape back: a closed surface
whose volume is right, that does not twist where loops start at different
points, and that tells them plainly when the input cannot be lofted.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sectiontps.contours import signed_area
from sectiontps.loft import (
    TriangleMesh,
    cavalieri_volume,
    check_stack,
    ear_clip,
    loft_ruled,
    ring_offset,
    section_signed_distance,
    signed_distance_stack,
)


def circle(radius=1.0, count=64, start_deg=0.0, center=(0.0, 0.0)):
    t = np.radians(start_deg) + np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)]) + center


def ellipse(a, b, count=96, center=(0.0, 0.0)):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)]) + center


def star(radii):
    """A star-shaped polygon (simple) with the given radii at equal angles."""
    t = np.linspace(0, 2 * np.pi, len(radii), endpoint=False)
    return np.column_stack([radii * np.cos(t), radii * np.sin(t)])


def zero_level_area(field, plane):
    """Area where the field is negative on one grid plane (pixel count x pixel area)."""
    return np.count_nonzero(field.values[plane] < 0) * field.spacing[0] * field.spacing[1]


# ---- input checks ------------------------------------------------------------


def test_bad_stacks_are_refused_with_the_section_and_contour_named():
    ring = circle()
    with pytest.raises(ValueError, match="no contour at all"):
        check_stack([[], []], [0.0, 1.0])
    with pytest.raises(ValueError, match="contour 1 of section 2 needs at least 3 points"):
        check_stack([[ring], [ring], [ring, ring[:2]]], [0, 1, 2])
    bad = ring.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match=r"contour 0 of section 1 has NaN .* rows 5"):
        check_stack([[ring], [bad]], [0, 1])
    with pytest.raises(ValueError, match="do not between sections 1 and 2"):
        check_stack([[ring], [ring], [ring]], [0, 2, 2])
    with pytest.raises(ValueError, match="one position per section"):
        check_stack([[ring], [ring]], [0.0])
    with pytest.raises(ValueError, match=r"NaN or infinite at section 1$"):
        check_stack([[ring], [ring]], [0.0, np.inf])
    with pytest.raises(ValueError, match="contour 0 of section 0 encloses no area"):
        check_stack([[[[0, 0], [1, 1], [2, 2]]]], [0.0])


def test_contours_come_back_counter_clockwise_and_input_is_not_modified():
    clockwise = circle()[::-1].copy()
    before = clockwise.copy()
    contours, _ = check_stack([[clockwise]], [0.0])
    assert signed_area(contours[0][0]) > 0
    np.testing.assert_array_equal(clockwise, before)


# ---- ear clipping ------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.3, 1.0), min_size=3, max_size=60))
def test_ear_clipping_tiles_any_star_shaped_polygon(radii):
    polygon = star(np.asarray(radii))
    triangles = ear_clip(polygon)
    assert triangles.shape == (len(polygon) - 2, 3)
    areas = [signed_area(polygon[t]) for t in triangles]
    assert min(areas) > -1e-12, "every triangle counter-clockwise"
    assert sum(areas) == pytest.approx(signed_area(polygon), rel=1e-9)
    edges = np.sort(
        np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1
    )
    boundary = {tuple(sorted((i, (i + 1) % len(polygon)))) for i in range(len(polygon))}
    _, counts = np.unique(edges, axis=0, return_counts=True)
    used = {tuple(e) for e, c in zip(np.unique(edges, axis=0), counts, strict=True) if c == 1}
    assert used == boundary, "each polygon edge once, each diagonal twice"


def test_ear_clipping_a_comb_with_deep_notches():
    top = [[x, y] for k in range(4, 0, -1) for x, y in ((2 * k + 1, 5), (2 * k + 0.5, 1), (2 * k, 5))]
    comb = np.array([[0, 0], [11, 0], [11, 5], *top, [0, 5]], dtype=float)
    triangles = ear_clip(comb)
    assert sum(signed_area(comb[t]) for t in triangles) == pytest.approx(signed_area(comb))
    assert min(signed_area(comb[t]) for t in triangles) > 0


# ---- ring correspondence -----------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 95), st.floats(-3, 3), st.floats(-3, 3))
def test_ring_offset_undoes_any_start_shift(shift, dx, dy):
    ring = ellipse(3.0, 1.0) + 0.2 * np.column_stack([np.cos(np.arange(96)), np.zeros(96)])
    shift_xy = np.array([dx, dy])
    moved = np.roll(ring, -shift, axis=0) + shift_xy
    s = ring_offset(ring, moved)
    np.testing.assert_allclose(np.roll(moved, -s, axis=0), ring + shift_xy)


def test_ring_offset_pairs_round_loops_that_start_120_degrees_apart():
    # Every offset fits a round loop equally well under some rotation; with
    # the rotation held at zero only the true partner fits.
    a, b = circle(10.0, 90), circle(10.0, 90, start_deg=120.0)
    s = ring_offset(a, b)
    np.testing.assert_allclose(np.roll(b, -s, axis=0), a, atol=1e-9)


# ---- ruled lofting -------------------------------------------------------------------


def test_ruled_cylinder_from_loops_starting_120_degrees_apart_does_not_twist():
    z = np.arange(6) * 2.0
    sections = [[circle(10.0, 90, start_deg=120.0 * (i % 2))] for i in range(6)]
    loft = loft_ruled(sections, z)
    mesh = loft.mesh
    assert mesh.edge_counts() == (0, 0)
    polygon = 0.5 * 90 * 100 * np.sin(2 * np.pi / 90)
    side = 90 * 2 * 10 * np.sin(np.pi / 90) * 10.0
    assert mesh.volume == pytest.approx(polygon * 10.0, rel=1e-9)
    assert mesh.area == pytest.approx(side + 2 * polygon, rel=1e-6)
    assert loft.warnings == ()


def test_ruled_ellipsoid_volume_within_one_percent():
    a, b, c = 20.0, 12.0, 15.0
    z = np.linspace(-0.95 * c, 0.95 * c, 25)
    sections = [[ellipse(a * np.sqrt(1 - (h / c) ** 2), b * np.sqrt(1 - (h / c) ** 2), 120)] for h in z]
    mesh = loft_ruled(sections, z).mesh
    # The ruled surface stops on the end sections: compare with the ellipsoid
    # between them.
    exact = np.pi * a * b * (z[-1] - z[0] - (z[-1] ** 3 - z[0] ** 3) / (3 * c**2))
    assert mesh.edge_counts() == (0, 0)
    assert mesh.volume > 0
    assert mesh.volume == pytest.approx(exact, rel=0.01)


def test_ruled_rings_with_different_point_counts_join_without_holes():
    sections = [[circle(5.0, 40)], [circle(6.0, 97, start_deg=33)], [ellipse(7.0, 4.0, 61)]]
    loft = loft_ruled(sections, [0.0, 1.0, 2.5])
    assert loft.mesh.edge_counts() == (0, 0)
    assert len(loft.mesh.points) == 40 + 97 + 61, "the surface passes through the input points"
    assert loft.mesh.volume > 0


def test_ruled_split_is_reported_and_each_branch_closed():
    sections = [
        [ellipse(8.0, 3.0)],
        [ellipse(8.0, 3.0)],
        [circle(3.0, center=(-5, 0)), circle(3.0, center=(5, 0))],
        [circle(3.0, center=(-5, 0)), circle(3.0, center=(5, 0))],
    ]
    loft = loft_ruled(sections, [0, 1, 2, 3])
    assert any("split" in w for w in loft.warnings)
    assert len(loft.chains) == 2
    assert loft.mesh.edge_counts() == (0, 0)


def test_ruled_contour_without_partner_is_left_out_and_named():
    sections = [[circle(5.0)], [circle(5.0), circle(1.0, center=(30, 0))], [circle(5.0)]]
    loft = loft_ruled(sections, [0, 1, 2])
    assert loft.skipped == ((1, 1),)
    assert any("contour 1 of section 1 has no partner" in w for w in loft.warnings)
    alone = loft_ruled([[circle()], [], [circle()]], [0, 1, 2])
    assert len(alone.mesh.triangles) == 0
    assert any("no ruled surface" in w for w in alone.warnings)


def test_ruled_count_resamples_every_ring():
    loft = loft_ruled([[circle(5.0, 40)], [circle(5.0, 70)]], [0, 1], count=32)
    assert len(loft.mesh.points) == 64
    with pytest.raises(ValueError, match="count must be an integer >= 3"):
        loft_ruled([[circle()], [circle()]], [0, 1], count=2)


# ---- implicit lofting --------------------------------------------------------------


def test_signed_distance_of_a_disk_is_exact_near_its_outline():
    radius, h = 10.0, 0.5
    ring = circle(radius, 720)
    shape = (61, 61)
    field = section_signed_distance([ring], (-15.0, -15.0), h, shape)
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]] * h - 15.0
    exact = np.hypot(x, y) - radius
    near = np.abs(exact) < 1.5 * h
    # The polygon's chords sit inside the circle by up to r (1 - cos(pi/720)).
    assert np.abs(field[near] - exact[near]).max() < 1e-3
    assert np.abs(field - exact).max() < h, "far away within a pixel"


def polygon_distance(polygons, points):
    """Distance from every point to the nearest edge of the polygons, by brute force."""
    best = np.full(len(points), np.inf)
    for polygon in polygons:
        a = np.asarray(polygon, float)
        ab = np.roll(a, -1, axis=0) - a
        rel = points[:, None, :] - a[None]
        t = np.clip(np.einsum("pkj,kj->pk", rel, ab) / np.einsum("kj,kj->k", ab, ab), 0.0, 1.0)
        gap = rel - t[..., None] * ab[None]
        best = np.minimum(best, np.sqrt(np.einsum("pkj,pkj->pk", gap, gap)).min(axis=1))
    return best


@pytest.mark.parametrize(
    ("origin", "shape"),
    [((-9.0, -7.0), (60, 75)), ((-3.0, -2.0), (30, 40))],  # the whole section; a grid that cuts it
    ids=["whole", "cut"],
)
def test_near_the_outline_the_distance_is_that_to_the_nearest_edge(origin, shape):
    """Edges from a tenth of a pixel to 60 pixels long, a hole and a sharp notch: exact to round-off."""
    h = 0.25
    notched = np.array([[-8, -6], [7, -6], [7, 6], [0.4, 6], [0, -3], [-0.4, 6], [-8, 6]], float)
    fine = circle(1.5, 400, center=(-4.0, 2.0))  # edges of about a tenth of a pixel: a hole
    field = section_signed_distance([notched, fine], origin, h, shape)
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    points = np.column_stack([cols.ravel(), rows.ravel()]) * h + origin
    exact = polygon_distance([notched, fine], points).reshape(shape)
    near = np.abs(field) < 3.0 * h
    assert near.sum() > 200
    np.testing.assert_allclose(np.abs(field[near]), exact[near], rtol=1e-12, atol=1e-12 * h)


def test_a_contour_inside_another_is_a_hole():
    field = section_signed_distance([circle(10.0, 200), circle(4.0, 120)], (-12, -12), 0.5, (49, 49))
    assert field[24, 24] > 0, "the centre is in the hole"
    assert field[24, 24 + 14] < 0, "the ring between the outlines is inside"


@settings(max_examples=15, deadline=None)
@given(
    st.lists(st.floats(0.5, 1.5), min_size=8, max_size=30),
    st.lists(st.floats(0.5, 1.5), min_size=8, max_size=30),
    st.floats(0.2, 3.0),
)
def test_the_grid_is_outside_on_every_face_so_the_surface_closes(r1, r2, gap):
    sections = [[10 * star(np.asarray(r1))], [], [10 * star(np.asarray(r2)) + 3.0]]
    field = signed_distance_stack(sections, [0.0, gap, 2.5 * gap], spacing=0.7)
    v = field.values
    for face in (v[0], v[-1], v[:, 0], v[:, -1], v[:, :, 0], v[:, :, -1]):
        assert np.all(face > 0)
    assert np.all(np.isfinite(v))
    assert np.count_nonzero(v == 0) == 0, "no node exactly on the level"


def test_cylinder_volume_is_area_times_the_slabs():
    z = np.arange(8) * 3.0
    field = signed_distance_stack([[circle(10.0, 360)]] * 8, z, spacing=0.25)
    # Every section plane holds the disk; the padding planes hold nothing.
    area = np.pi * 100
    for plane in range(1, 9):
        assert zero_level_area(field, plane) == pytest.approx(area, rel=0.01)
    assert np.all(field.values[0] > 0)
    assert np.all(field.values[-1] > 0)
    assert field.origin[2] == pytest.approx(-3.0)
    assert field.spacing.tolist() == [0.25, 0.25, 3.0]


def test_absent_sections_close_the_surface_half_way():
    ring = circle(5.0, 200)
    field = signed_distance_stack([[ring], [], [ring]], [0.0, 2.0, 4.0], spacing=0.25)
    middle = field.values[2]
    below = field.values[1]
    # At the absent section's plane the field is positive and mirrors the
    # neighbour's depth, so the linear interpolation reaches 0 half way.
    inside = below < 0
    assert np.all(middle > 0)
    np.testing.assert_allclose(middle[inside], -below[inside], rtol=1e-12)


def test_uneven_section_positions_are_resampled_along_z():
    ring = circle(5.0, 200)
    z = [0.0, 1.0, 3.0, 3.5]
    field = signed_distance_stack([[ring]] * 4, z, spacing=0.5)
    assert field.spacing[2] == pytest.approx(0.25)
    grid_z = field.origin[2] + field.spacing[2] * np.arange(field.values.shape[0])
    assert grid_z[0] == pytest.approx(-1.0)
    assert grid_z[-1] == pytest.approx(4.0)
    for zi in z:
        plane = int(np.argmin(np.abs(grid_z - zi)))
        assert grid_z[plane] == pytest.approx(zi)
        assert zero_level_area(field, plane) == pytest.approx(np.pi * 25, rel=0.03)
    coarse = signed_distance_stack([[ring]] * 4, z, spacing=0.5, z_spacing=0.7)
    assert coarse.spacing[2] <= 0.7
    with pytest.raises(ValueError, match="z_spacing must be a positive number"):
        signed_distance_stack([[ring]] * 4, z, z_spacing=-1.0)


def test_default_spacing_follows_the_resolution():
    # 20 sections: the caps ask for no finer grid than the resolution does.
    field = signed_distance_stack([[ellipse(20.0, 5.0)]] * 20, np.arange(20.0), resolution=100)
    assert field.spacing[0] == pytest.approx(40.0 / 100)
    with pytest.raises(ValueError, match="resolution must be an integer >= 2"):
        signed_distance_stack([[circle()]], [0.0], resolution=1)
    with pytest.raises(ValueError, match="spacing must be a positive number"):
        signed_distance_stack([[circle()]], [0.0], spacing=0.0)


def test_mesh_measures_of_a_unit_cube():
    points = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    triangles = np.array([t for f in faces for t in ((f[0], f[1], f[2]), (f[0], f[2], f[3]))])
    cube = TriangleMesh(points, triangles)
    assert cube.volume == pytest.approx(1.0)
    assert cube.area == pytest.approx(6.0)
    assert cube.edge_counts() == (0, 0)
    assert TriangleMesh(points, triangles[:, ::-1]).volume == pytest.approx(-1.0)
    assert TriangleMesh(points, triangles[1:]).edge_counts() == (3, 0)


def test_cavalieri_volume_counts_slabs_and_holes():
    annulus = [circle(10.0, 400), circle(4.0, 300)]
    area = signed_area(annulus[0]) - signed_area(annulus[1])
    z = [0.0, 2.0, 4.0, 7.0]
    assert cavalieri_volume([annulus] * 4, z) == pytest.approx(area * (2 + 2 + 2.5 + 3))
    # With the grid planes on evenly spaced sections, counting inside nodes
    # is the Cavalieri sum itself.
    even = [0.0, 2.0, 4.0, 6.0]
    field = signed_distance_stack([annulus] * 4, even, spacing=0.25)
    inside = np.count_nonzero(field.values < 0) * np.prod(field.spacing)
    assert inside == pytest.approx(cavalieri_volume([annulus] * 4, even), rel=0.01)
    assert cavalieri_volume([[circle()]], [1.0]) == 0.0


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(0.6, 1.4), min_size=5, max_size=40),
            st.integers(0, 39),
            st.floats(-2.0, 2.0),
        ),
        min_size=2,
        max_size=6,
    )
)
def test_ruled_surface_of_any_star_shaped_stack_is_closed_and_outward(rings):
    sections = []
    for radii, start, shift in rings:
        polygon = 10 * star(np.asarray(radii))
        sections.append([np.roll(polygon, -(start % len(polygon)), axis=0) + shift])
    loft = loft_ruled(sections, np.arange(len(sections)) * 3.0)
    assert loft.mesh.edge_counts() == (0, 0)
    assert loft.mesh.volume > 0
    # Euler: a closed surface of sphere topology has F = 2 V - 4.
    assert len(loft.mesh.triangles) == 2 * len(loft.mesh.points) - 4


def test_a_grid_too_large_for_memory_is_refused_before_it_is_built():
    with pytest.raises(ValueError, match=r"would hold [\d,]+ values .* use a larger spacing"):
        signed_distance_stack([[circle(1000.0)]] * 3, [0.0, 1.0, 2.0], spacing=0.1)
