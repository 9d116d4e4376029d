"""LoftSections in a VTK pipeline: closed, outward surfaces with honest numbers.

A user connects an aligned stack (one vtkPolyData per section) and gets a
surface to render, measure and print: watertight, normals outwards, volume
right, no twist where loops start at different points, branching handled,
and bad input reported by a VTK error event rather than a crash.
"""

from __future__ import annotations

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from vtkmodules.util import numpy_support  # noqa: E402
from vtkmodules.vtkCommonDataModel import (  # noqa: E402
    vtkDataObject,
    vtkImageData,
    vtkMultiBlockDataSet,
    vtkPolyData,
)
from vtkmodules.vtkFiltersCore import (  # noqa: E402
    vtkFeatureEdges,
    vtkPolyDataConnectivityFilter,
)
from vtkmodules.vtkFiltersModeling import vtkRuledSurfaceFilter  # noqa: E402

from sectiontps.filters.base import FilterError  # noqa: E402
from sectiontps.filters.loft import LoftSections, LoftSectionsWarning, loft_sections  # noqa: E402
from sectiontps.loft import TriangleMesh  # noqa: E402


def ring(points2d, z, closed_by_repeat=True):
    """One contour as one closed polyline cell at height z."""
    points2d = np.asarray(points2d, dtype=float)
    n = len(points2d)
    points = np.column_stack([points2d, np.full(n, z)])
    ids = np.r_[np.arange(n), 0] if closed_by_repeat else np.arange(n)
    return pv.PolyData(points, lines=np.r_[len(ids), ids])


def section(contours, z, names=None):
    """A section with several contours (cells) and an optional name array."""
    polys = [ring(c, z) for c in contours]
    merged = polys[0].merge(polys[1:]) if len(polys) > 1 else polys[0]
    merged = pv.PolyData(merged.points, lines=merged.lines) if len(polys) > 1 else merged
    if names is not None:
        merged.cell_data["StructureName"] = np.array(names)
    return merged


def circle(radius, count=90, start_deg=0.0, center=(0.0, 0.0)):
    t = np.radians(start_deg) + np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)]) + center


def ellipse(a, b, count=120, center=(0.0, 0.0)):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)]) + center


def stack_of(sections):
    blocks = pv.MultiBlock()
    for i, s in enumerate(sections):
        blocks.append(s, f"section_{i:02d}")
    return blocks


def ellipsoid_stack(a=20.0, b=12.0, c=15.0, count=20):
    # Sections at the midpoints of `count` equal slabs of [-c, c]: the
    # slab-lofted volume is the midpoint rule of the ellipsoid's volume.
    dz = 2 * c / count
    z = -c + dz * (np.arange(count) + 0.5)
    shrink = np.sqrt(1 - (z / c) ** 2)
    return stack_of([ring(ellipse(a * s, b * s), zi) for zi, s in zip(z, shrink, strict=True)])


def run(stack, **properties):
    algorithm = LoftSections()
    for name, value in properties.items():
        getattr(algorithm, f"Set{name}")(value)
    algorithm.SetInputDataObject(0, stack)
    return algorithm


def open_edges(surface) -> tuple[int, int]:
    """(boundary, non-manifold) edge counts found by vtkFeatureEdges."""
    counts = []
    for boundary in (True, False):
        edges = vtkFeatureEdges()
        edges.SetInputData(surface)
        edges.FeatureEdgesOff()
        edges.ManifoldEdgesOff()
        edges.SetBoundaryEdges(boundary)
        edges.SetNonManifoldEdges(not boundary)
        edges.Update()
        counts.append(edges.GetOutput().GetNumberOfCells())
    return tuple(counts)


def as_mesh(surface) -> TriangleMesh:
    surface = pv.wrap(surface)
    faces = surface.faces.reshape(-1, 4)
    assert np.all(faces[:, 0] == 3), "triangles only"
    return TriangleMesh(np.asarray(surface.points, dtype=float), faces[:, 1:])


def field_value(data, name, index=0):
    return data.GetFieldData().GetAbstractArray(name).GetVariantValue(index).ToDouble()


# ---- the surface ---------------------------------------------------------------------


@pytest.mark.parametrize("method", ["implicit", "ruled"])
def test_ellipsoid_surface_is_watertight_and_faces_outwards(method):
    algorithm = run(ellipsoid_stack(), Method=method)
    assert algorithm.Update()
    surface = algorithm.GetOutput()
    assert surface.GetNumberOfPolys() > 100
    assert open_edges(surface) == (0, 0)
    mesh = as_mesh(surface)
    assert mesh.volume > 0, "triangles counter-clockwise seen from outside"
    normals = numpy_support.vtk_to_numpy(surface.GetPointData().GetArray("Normals"))
    outward = np.einsum("ij,ij->i", normals, mesh.points - mesh.points.mean(axis=0))
    assert np.all(outward > 0), "a convex shape: every normal points away from the centre"
    assert field_value(surface, "Volume") == pytest.approx(mesh.volume, rel=1e-6)


def test_implicit_ellipsoid_volume_within_one_percent():
    a, b, c = 20.0, 12.0, 15.0
    algorithm = run(ellipsoid_stack(a, b, c), GridSpacing=0.25)
    assert algorithm.Update()
    volume = field_value(algorithm.GetOutput(), "Volume")
    assert volume == pytest.approx(4 / 3 * np.pi * a * b * c, rel=0.01)
    assert field_value(algorithm.GetOutput(), "MaxContourDistance") < 0.25


def test_cylinder_volume_each_method_within_one_percent():
    z = np.arange(6) * 2.0
    stack = stack_of([ring(circle(10.0, 180), zi) for zi in z])
    ruled = run(stack, Method="ruled")
    implicit = run(stack, GridSpacing=0.2)
    assert ruled.Update()
    assert implicit.Update()
    # The ruled surface ends on the end contours, the implicit one a half
    # spacing beyond them (each section a slab).
    assert field_value(ruled.GetOutput(), "Volume") == pytest.approx(np.pi * 100 * 10, rel=0.01)
    assert field_value(implicit.GetOutput(), "Volume") == pytest.approx(np.pi * 100 * 12, rel=0.01)


def test_loops_starting_120_degrees_apart_do_not_twist_unlike_vtk_ruled_surface():
    """docs/method.md#numerical-traps: vtkRuledSurfaceFilter twists such a cylinder (+73 % area)."""
    radius, height = 10.0, 10.0
    loops = [ring(circle(radius, 90, start_deg=0.0), 0.0), ring(circle(radius, 90, 120.0), height)]
    true_side = 2 * np.pi * radius * height
    algorithm = run(stack_of(loops), Method="ruled")
    assert algorithm.Update()
    ours = field_value(algorithm.GetOutput(), "SurfaceArea") - 2 * np.pi * radius**2
    assert ours == pytest.approx(true_side, rel=0.01)

    both = loops[0].merge(loops[1])
    vtk_ruled = vtkRuledSurfaceFilter()
    vtk_ruled.SetInputData(pv.PolyData(both.points, lines=both.lines))
    vtk_ruled.SetRuledModeToResample()
    vtk_ruled.SetResolution(90, 1)
    vtk_ruled.Update()
    twisted = pv.wrap(vtk_ruled.GetOutput()).area
    assert twisted > 1.3 * true_side, "the trap this filter avoids"


def test_one_contour_splitting_into_two_is_one_closed_surface_with_implicit():
    sections = [ring(ellipse(12.0, 5.0), 0.0), ring(ellipse(12.0, 5.0), 2.0)]
    for z in (4.0, 6.0, 8.0):
        sections.append(section([circle(4.0, center=(-7, 0)), circle(4.0, center=(7, 0))], z))
    algorithm = run(stack_of(sections), GridSpacing=0.2)
    assert algorithm.Update()
    surface = algorithm.GetOutput()
    assert open_edges(surface) == (0, 0)
    connectivity = vtkPolyDataConnectivityFilter()
    connectivity.SetInputData(surface)
    connectivity.SetExtractionModeToAllRegions()
    connectivity.Update()
    assert connectivity.GetNumberOfExtractedRegions() == 1, "the branches join the trunk"
    mesh = as_mesh(surface)
    assert mesh.volume > 0
    cavalieri = 2 * (np.pi * 60) * 2 + 3 * (2 * np.pi * 16) * 2
    assert mesh.volume == pytest.approx(cavalieri, rel=0.05)


def test_ruled_split_warns_and_names_the_sections(expect_vtk_warning):
    sections = [ring(ellipse(12.0, 5.0), 0.0), ring(ellipse(12.0, 5.0), 2.0)]
    sections.append(section([circle(4.0, center=(-7, 0)), circle(4.0, center=(7, 0))], 4.0))
    sections.append(section([circle(4.0, center=(-7, 0)), circle(4.0, center=(7, 0))], 6.0))
    algorithm = run(stack_of(sections), Method="ruled")
    with expect_vtk_warning("contour 0 of section 1 overlaps 2 contours of section 2 (a split)"):
        assert algorithm.Update()
    assert open_edges(algorithm.GetOutput()) == (0, 0)


# ---- structures and outputs ---------------------------------------------------------


def two_structure_stack():
    sections = []
    for k in range(5):
        contours = [circle(5.0, 120), [[10, -3], [16, -3], [16, 3], [10, 3]]]
        names = ["heart", "liver"]
        if k == 4:
            contours, names = contours[:1], names[:1]
        sections.append(section(contours, 2.0 * k, names))
    return stack_of(sections)


def test_each_structure_gets_its_own_closed_surface_and_table_row():
    algorithm = run(two_structure_stack(), GridSpacing=0.25)
    assert algorithm.Update()
    surface, table = algorithm.GetOutput(0), algorithm.GetOutputDataObject(1)
    ids = numpy_support.vtk_to_numpy(surface.GetCellData().GetArray("StructureId"))
    assert set(ids.tolist()) == {0, 1}
    assert table.GetNumberOfRows() == 2
    names = table.GetColumnByName("StructureName")
    assert [names.GetValue(i) for i in range(2)] == ["heart", "liver"]
    sections = numpy_support.vtk_to_numpy(table.GetColumnByName("Sections"))
    assert sections.tolist() == [5, 4]
    volume = numpy_support.vtk_to_numpy(table.GetColumnByName("Volume"))
    np.testing.assert_allclose(volume / [np.pi * 25 * 10, 36 * 8], 1.0, rtol=0.025)
    cavalieri = numpy_support.vtk_to_numpy(table.GetColumnByName("CavalieriVolume"))
    np.testing.assert_allclose(cavalieri / [np.pi * 25 * 10, 36 * 8], 1.0, rtol=0.002)
    for sid in (0, 1):
        part = (
            pv.wrap(surface)
            .extract_cells(np.flatnonzero(ids == sid))
            .extract_surface(algorithm="dataset_surface")
        )
        assert part.n_open_edges == 0
    method = surface.GetFieldData().GetAbstractArray("Method").GetValue(0)
    assert method == "implicit"


def test_per_structure_off_lofts_everything_as_one():
    algorithm = run(two_structure_stack(), PerStructure=False, GridSpacing=0.25)
    assert algorithm.Update()
    table = algorithm.GetOutputDataObject(1)
    assert table.GetNumberOfRows() == 1
    assert table.GetColumnByName("StructureName").GetValue(0) == "all"


def test_integer_structure_array_is_chosen_like_any_vtk_array():
    stack = two_structure_stack()
    for i in range(stack.n_blocks):
        stack[i].cell_data["Organ"] = np.arange(stack[i].n_cells) + 7
    algorithm = run(stack, GridSpacing=0.25)
    algorithm.SetInputArrayToProcess(0, 0, 0, vtkDataObject.FIELD_ASSOCIATION_CELLS, "Organ")
    assert algorithm.Update()
    names = algorithm.GetOutputDataObject(1).GetColumnByName("StructureName")
    assert [names.GetValue(i) for i in range(2)] == ["7", "8"]


def test_inputs_are_not_modified():
    stack = two_structure_stack()
    before = [(s.points.copy(), s.lines.copy(), list(s.cell_data.keys())) for s in stack]
    assert run(stack).Update()
    for s, (points, lines, arrays) in zip(stack, before, strict=True):
        np.testing.assert_array_equal(s.points, points)
        np.testing.assert_array_equal(s.lines, lines)
        assert list(s.cell_data.keys()) == arrays


def test_sections_out_of_z_order_are_sorted_with_a_warning(expect_vtk_warning):
    ordered = two_structure_stack()
    shuffled = stack_of([ordered[i] for i in (2, 0, 4, 1, 3)])
    reference = run(ordered, GridSpacing=0.5)
    assert reference.Update()
    algorithm = run(shuffled, GridSpacing=0.5)
    with expect_vtk_warning("not in z order"):
        assert algorithm.Update()
    a = numpy_support.vtk_to_numpy(reference.GetOutputDataObject(1).GetColumnByName("Volume"))
    b = numpy_support.vtk_to_numpy(algorithm.GetOutputDataObject(1).GetColumnByName("Volume"))
    np.testing.assert_allclose(a, b)


def test_section_spacing_places_flat_sections():
    flat = stack_of([ring(circle(5.0), 0.0) for _ in range(4)])
    algorithm = run(flat, Spacing=3.0, GridSpacing=0.2)
    assert algorithm.Update()
    bounds = algorithm.GetOutput().GetBounds()
    assert bounds[4] == pytest.approx(-1.5, abs=0.01)
    assert bounds[5] == pytest.approx(10.5, abs=0.01)


def test_setters_check_values_and_modify_only_on_change():
    algorithm = LoftSections()
    mtime = algorithm.GetMTime()
    algorithm.SetMethod("IMPLICIT")
    assert algorithm.GetMTime() == mtime
    algorithm.SetMethod("ruled")
    assert algorithm.GetMTime() > mtime
    with pytest.raises(ValueError, match="Method"):
        algorithm.SetMethod("spline")
    with pytest.raises(ValueError, match="Spacing"):
        algorithm.SetSpacing(-1.0)
    with pytest.raises(ValueError, match="RingPoints must be 0"):
        algorithm.SetRingPoints(2)
    with pytest.raises(ValueError, match="Resolution"):
        algorithm.SetResolution(1)


# ---- bad input -------------------------------------------------------------------------


def assert_failed_empty(algorithm):
    assert algorithm.GetOutput(0).GetNumberOfPoints() == 0
    assert algorithm.GetOutputDataObject(1).GetNumberOfRows() == 0
    assert algorithm.last_error


def test_empty_stack_is_an_error_event_with_empty_outputs(expect_vtk_error):
    algorithm = run(vtkMultiBlockDataSet())
    with expect_vtk_error("the stack has no sections"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_stack_without_any_contour_is_an_error(expect_vtk_error):
    algorithm = run(stack_of([pv.PolyData(), pv.PolyData()]))
    with expect_vtk_error("none of the 2 sections has a contour"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_a_single_section_cannot_be_lofted(expect_vtk_error):
    algorithm = run(stack_of([pv.PolyData(), ring(circle(5.0), 0.0)]))
    with expect_vtk_error("only section 1 (section_01) has contours; lofting needs two"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_section_without_contours_is_kept_and_reported(expect_vtk_warning):
    sections = [ring(circle(5.0), 2.0 * k) for k in range(4)]
    sections.insert(2, pv.PolyData())
    algorithm = run(stack_of(sections), GridSpacing=0.25)
    with expect_vtk_warning("section 2 has no contour; it is kept"):
        assert algorithm.Update()
    volume = field_value(algorithm.GetOutput(), "Volume")
    assert volume == pytest.approx(np.pi * 25 * 8, rel=0.03), "lofted across the gap"


def test_contour_with_two_points_is_named(expect_vtk_error):
    sections = [ring(circle(5.0), 0.0), ring([[0, 0], [1, 0]], 2.0, closed_by_repeat=False)]
    algorithm = run(stack_of(sections))
    with expect_vtk_error("section 1 (section_01): contour cell 0 has 2 points"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_nan_coordinates_are_named(expect_vtk_error):
    bad = ring(circle(5.0), 2.0)
    points = bad.points.copy()
    points[7] = np.nan
    bad.points = points
    algorithm = run(stack_of([ring(circle(5.0), 0.0), bad]))
    with expect_vtk_error("section 1 (section_01)", "7"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_two_sections_at_one_z_are_an_error(expect_vtk_error):
    algorithm = run(stack_of([ring(circle(5.0), 1.0), ring(circle(4.0), 1.0)]))
    with expect_vtk_error("sections 0 (section_00) and 1 (section_01) are both at z = 1"):
        assert not algorithm.Update()
    assert_failed_empty(algorithm)


def test_tilted_section_is_an_error(expect_vtk_error):
    tilted = ring(circle(5.0), 0.0)
    points = tilted.points.copy()
    points[:, 2] = points[:, 0] * 0.1
    tilted.points = points
    algorithm = run(stack_of([tilted, ring(circle(5.0), 3.0)]))
    with expect_vtk_error("section 0 (section_00) is not planar"):
        assert not algorithm.Update()


def test_a_block_that_is_not_polydata_is_named(expect_vtk_error):
    image = vtkImageData()
    image.SetDimensions(2, 2, 2)
    stack = stack_of([ring(circle(5.0), 0.0)])
    stack.append(image, "volume")
    algorithm = run(stack)
    with expect_vtk_error("section 1 (volume) is a vtkImageData"):
        assert not algorithm.Update()


def test_unconnected_input_is_an_error(expect_vtk_error):
    algorithm = LoftSections()
    with expect_vtk_error("input port 0 (aligned stack) is not connected"):
        assert not algorithm.Update()


# ---- the pyvista helper -------------------------------------------------------------------


def test_helper_takes_a_list_and_returns_a_pyvista_surface():
    surface = loft_sections([ring(circle(5.0), 2.0 * k) for k in range(3)], grid_spacing=0.25)
    assert isinstance(surface, pv.PolyData)
    assert surface.n_open_edges == 0
    assert surface.field_data["Volume"][0] == pytest.approx(np.pi * 25 * 6, rel=0.03)


def test_helper_raises_the_filter_message_and_warns():
    with pytest.raises(FilterError, match="the stack has no sections"):
        loft_sections(pv.MultiBlock())
    with pytest.raises(TypeError, match=r"section 1 must be a pyvista\.PolyData"):
        loft_sections([ring(circle(5.0), 0.0), np.zeros((3, 3))])
    with pytest.raises(TypeError, match="stack must be a MultiBlock"):
        loft_sections(ring(circle(5.0), 0.0))
    sections = [ring(circle(5.0), 2.0 * k) for k in range(3)]
    sections.insert(1, pv.PolyData())
    with pytest.warns(LoftSectionsWarning, match="section 1 has no contour"):
        loft_sections(sections)


def test_helper_shows_a_progress_bar(capsys):
    pytest.importorskip("tqdm")
    loft_sections([ring(circle(5.0), 2.0 * k) for k in range(3)], progress_bar=True)
    assert "LoftSections" in capsys.readouterr().err


def test_vtk_polydata_input_works_too():
    blocks = vtkMultiBlockDataSet()
    for k in range(3):
        poly = vtkPolyData()
        poly.ShallowCopy(ring(circle(5.0), 2.0 * k))
        blocks.SetBlock(k, poly)
    surface = loft_sections(blocks, method="ruled")
    assert surface.n_open_edges == 0


def test_abort_leaves_the_outputs_empty_without_an_error():
    algorithm = run(ellipsoid_stack())
    algorithm.SetAbortExecute(1)
    algorithm.Update()
    assert algorithm.GetOutput().GetNumberOfPoints() == 0
    assert "aborted" in algorithm.last_error
    with pytest.raises(FilterError, match="aborted"):
        algorithm.update_or_raise()


def test_a_partitioned_dataset_collection_is_a_stack_too():
    from vtkmodules.vtkCommonDataModel import vtkPartitionedDataSetCollection

    collection = vtkPartitionedDataSetCollection()
    for k in range(4):
        collection.SetPartition(k, 0, ring(circle(5.0), 2.0 * k))
    algorithm = run(collection, GridSpacing=0.25)
    assert algorithm.Update()
    assert field_value(algorithm.GetOutput(), "Volume") == pytest.approx(np.pi * 25 * 8, rel=0.03)
