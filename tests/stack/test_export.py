"""A Blender or Amira user takes the lofted structures home: one named, coloured part each.

The surface of a stack with a cell body around a nucleus (nested shells) and
a dendrite goes out as STL and PLY per structure, one OBJ with a group and a
material per structure, and binary glTF with a named node per structure.
Every file is read back: volumes per structure equal the lofted surface's,
names and colours are the ones asked for, and names such as ``../x`` or
``a/b`` cannot write outside the folder.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.filters.export import (  # noqa: E402
    FORMATS,
    PALETTE,
    export_structures,
    safe_name,
    structure_colours,
)
from sectiontps.filters.loft import loft_sections  # noqa: E402

NAMES = ["cell body", "../x", "a/b"]  # the body, its nucleus, a dendrite


def circle(radius, center=(0.0, 0.0), count=64):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)]) + center


def section(contours, z):
    points, lines, names, start = [], [], [], 0
    for name, ring in contours:
        m = len(ring)
        points.append(np.column_stack([ring, np.full(m, z)]))
        lines.append([m + 1, *range(start, start + m), start])
        names.append(name)
        start += m
    poly = pv.PolyData(np.vstack(points), lines=np.concatenate(lines))
    poly.cell_data["StructureName"] = np.array(names)
    return poly


@pytest.fixture(scope="module")
def surface():
    blocks = pv.MultiBlock()
    for i in range(8):
        shrink = np.sin(np.pi * (i + 0.5) / 8)
        contours = [
            ("cell body", circle(20 * shrink + 2)),
            ("../x", circle(8 * shrink + 1, count=48)),
            ("a/b", circle(1.5, (30.0 + 0.5 * i, 0.0), count=24)),
        ]
        blocks.append(section(contours, 2.0 * i), f"section_{i}")
    return loft_sections(blocks, resolution=48)


@pytest.fixture(scope="module")
def written(surface, tmp_path_factory):
    folder = tmp_path_factory.mktemp("export") / "out"
    return folder, export_structures(surface, folder)


def glb_document(path):
    data = path.read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20 : 20 + length])


def volumes(surface):
    names = [str(n) for n in surface.field_data["StructureName"]]
    return dict(zip(names, map(float, surface.field_data["Volume"]), strict=True))


def test_every_file_is_in_the_folder_with_sanitised_names(written):
    folder, paths = written
    assert [p.name for p in paths] == [
        "surface_cell_body.stl",
        "surface_x.stl",
        "surface_a_b.stl",
        "surface.obj",
        "surface.mtl",
        "surface_cell_body.ply",
        "surface_x.ply",
        "surface_a_b.ply",
        "surface.glb",
    ]
    assert all(p.resolve().parent == folder.resolve() for p in paths)
    assert sorted(folder.iterdir()) == sorted(paths)
    assert not (folder.parent / "x.stl").exists()


@pytest.mark.parametrize("suffix", [".stl", ".ply"])
def test_one_closed_mesh_per_structure_with_the_lofted_volume(surface, written, suffix):
    _, paths = written
    expected = volumes(surface)
    files = [p for p in paths if p.suffix == suffix]
    for name, path in zip(NAMES, files, strict=True):
        mesh = pv.read(path)
        assert mesh.n_open_edges == 0
        assert mesh.volume == pytest.approx(expected[name], rel=1e-5), name
        regions = mesh.connectivity().point_data["RegionId"]
        assert len(np.unique(regions)) == 1, f"{name}: one shell, not nested ones"


def test_ply_vertices_carry_the_structure_colour(written):
    _, paths = written
    colours = structure_colours(NAMES)
    for name, path in zip(NAMES, [p for p in paths if p.suffix == ".ply"], strict=True):
        rgb = np.asarray(pv.read(path).point_data["RGB"])
        assert np.all(rgb == np.round(np.array(colours[name]) * 255).astype(np.uint8))


def test_obj_has_a_group_and_a_coloured_material_per_structure(surface, written):
    folder, _ = written
    obj = (folder / "surface.obj").read_text().splitlines()
    assert "mtllib surface.mtl" in obj
    tokens = ["cell_body", "x", "a_b"]
    assert [line[2:] for line in obj if line.startswith("o ")] == tokens
    assert [line[2:] for line in obj if line.startswith("g ")] == tokens
    assert [line[7:] for line in obj if line.startswith("usemtl ")] == tokens
    mtl = (folder / "surface.mtl").read_text().splitlines()
    diffuse = {}
    for line in mtl:
        if line.startswith("newmtl "):
            current = line.split()[1]
        elif line.startswith("Kd "):
            diffuse[current] = tuple(map(float, line.split()[1:]))
    colours = structure_colours(NAMES)
    for name, token in zip(NAMES, tokens, strict=True):
        assert diffuse[token] == pytest.approx(colours[name], abs=1e-6)
    # pyvista reads it back; its groups are the structures, each with its volume.
    mesh = pv.read(folder / "surface.obj")
    groups = np.asarray(mesh.cell_data["GroupIds"])
    expected = volumes(surface)
    for group, name in enumerate(NAMES):
        part = mesh.extract_cells(np.flatnonzero(groups == group))
        part = part.extract_surface(algorithm="dataset_surface")
        assert part.volume == pytest.approx(expected[name], rel=1e-5)


def test_obj_numbers_are_what_savetxt_prints(surface, written):
    """Every vertex, normal and face line as numpy.savetxt formats it (ids across digit counts)."""
    folder, _ = written
    obj = (folder / "surface.obj").read_text().splitlines()
    mesh = pv.wrap(surface)
    ids = np.asarray(mesh.cell_data["StructureId"])
    triangles = mesh.faces.reshape(-1, 4)[:, 1:]
    points = np.asarray(mesh.points, float)
    normals = np.asarray(mesh.point_data["Normals"], float)
    normals = (normals / np.linalg.norm(normals, axis=1, keepdims=True)).astype(np.float32)
    expected, offset = [], 1
    for sid in range(len(NAMES)):
        used, local = np.unique(triangles[ids == sid], return_inverse=True)
        for fmt, rows in (
            ("v %.9g %.9g %.9g", points[used]),
            ("vn %.6g %.6g %.6g", normals[used]),
            ("f %d//%d %d//%d %d//%d", np.repeat(local.reshape(-1, 3) + offset, 2, axis=1)),
        ):
            expected += [fmt % tuple(row) for row in rows]
        offset += len(used)
    assert offset > 1000  # face ids of one, two, three and four digits
    assert [line for line in obj if line[:2] in ("v ", "vn", "f ")] == expected


def test_gltf_has_a_named_coloured_node_per_structure_with_z_up(surface, written):
    folder, paths = written
    document = glb_document(folder / "surface.glb")
    tokens = ["cell_body", "x", "a_b"]
    assert [n["name"] for n in document["nodes"]] == tokens
    assert [n["extras"]["structure"] for n in document["nodes"]] == NAMES
    assert [m["name"] for m in document["meshes"]] == tokens
    colours = structure_colours(NAMES)
    for name, material in zip(NAMES, document["materials"], strict=True):
        linear = material["pbrMetallicRoughness"]["baseColorFactor"][:3]
        back = [12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055 for c in linear]
        assert back == pytest.approx(colours[name], abs=1e-6)
    stl = [p for p in paths if p.suffix == ".stl"]
    for mesh, path in zip(document["meshes"], stl, strict=True):
        position = document["accessors"][mesh["primitives"][0]["attributes"]["POSITION"]]
        assert position["count"] == pv.read(path).clean().n_points
    # VTK's own glTF reader opens it; y-up there, so the stack's z is its y.
    scene = pv.read(folder / "surface.glb")
    assert scene.n_blocks == 3
    z_low, z_high = surface.bounds[4:6]
    assert scene.bounds[2] == pytest.approx(z_low, abs=1e-4)
    assert scene.bounds[3] == pytest.approx(z_high, abs=1e-4)


def test_colours_belong_to_names_not_to_positions():
    colours = structure_colours(["liver", "heart", "lung", "kidney"])
    assert structure_colours(["kidney", "lung", "heart", "liver"]) == colours
    assert structure_colours(["heart"])["heart"] == colours["heart"]
    assert len(set(colours.values())) == 4
    many = structure_colours([f"structure {k}" for k in range(len(PALETTE))])
    assert len(set(many.values())) == len(PALETTE), "distinct while there are colours left"
    assert all(all(0 <= c <= 1 for c in rgb) for rgb in many.values())


def test_names_that_would_escape_or_clash_are_made_safe():
    taken: set = set()
    names = ["../../etc/passwd", "a/b", "a\\b", "  ", "Ünïcode ñame", "NUL", "x" * 200]
    tokens = [safe_name(n, taken) for n in names]
    assert tokens[:6] == ["etc_passwd", "a_b", "a_b_2", "structure", "Unicode_name", "_NUL"]
    assert len(tokens[6]) == 80
    assert all("/" not in t and "\\" not in t and not t.startswith(".") for t in tokens)


def test_a_surface_without_structure_ids_is_one_part(tmp_path):
    paths = export_structures(pv.Sphere(), tmp_path, stem="ball", formats=("stl", "glb"))
    assert [p.name for p in paths] == ["ball_all.stl", "ball.glb"]
    assert pv.read(paths[0]).volume == pytest.approx(pv.Sphere().volume, rel=1e-5)


def test_bad_requests_name_the_problem(surface, tmp_path):
    with pytest.raises(ValueError, match=r"unknown export formats \['fbx'\]; choose from stl, obj"):
        export_structures(surface, tmp_path, formats=("stl", "fbx"))
    with pytest.raises(ValueError, match="no triangles"):
        export_structures(pv.PolyData(), tmp_path)
    unnamed = surface.copy()
    unnamed.field_data["StructureName"] = ["only one"]
    with pytest.raises(ValueError, match=r"StructureId values \[1, 2\] have no StructureName"):
        export_structures(unnamed, tmp_path)
    with pytest.raises(ValueError, match=r"colour of 'a/b' must be three numbers in \[0, 1\]"):
        export_structures(surface, tmp_path, colours={"a/b": (0, 2, 0)})
    assert FORMATS == ("stl", "obj", "ply", "glb")


def test_ply_is_the_bytes_vtks_writer_writes(surface, written, tmp_path):
    """The numpy PLY writer packs what ``vtkPLYWriter`` (pyvista's ``save``, normals recomputed) wrote."""
    from sectiontps.filters.export import _parts, _polydata

    _, paths = written
    for part in _parts(surface, None):
        ply = tmp_path / f"{part.token}.ply"
        rgb = np.tile(np.round(np.asarray(part.colour) * 255).astype(np.uint8), (len(part.points), 1))
        _polydata(part).save(ply, binary=True, texture=rgb)
        mine = next(p for p in paths if p.name == f"surface_{part.token}.ply")
        assert mine.read_bytes() == ply.read_bytes(), part.name
