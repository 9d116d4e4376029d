"""Surfaces per structure, for Blender, Amira, MeshLab and any glTF viewer.

:func:`export_structures` takes the surface :class:`~sectiontps.filters.LoftSections`
writes (triangles, cell array ``StructureId``, field data ``StructureName``
indexed by it, point ``Normals``) and writes, into one folder:

- ``STEM_NAME.stl``: one binary STL per structure (never one mesh of nested
  shells, whose volume would be their sum);
- ``STEM.obj`` + ``STEM.mtl``: one OBJ with an object and group per
  structure, each with its own coloured material;
- ``STEM_NAME.ply``: one binary PLY per structure, with per-vertex colours
  and normals;
- ``STEM.glb``: binary glTF 2.0, one named node, mesh and coloured material
  per structure, z (the section axis) up.

:func:`structure_colours` gives every structure name its colour, the same in
every export and picture. File names made from structure names are
sanitised (:func:`safe_name`): a structure called ``../x`` or ``a/b`` cannot
write outside the folder.
"""

from __future__ import annotations

import json
import re
import struct
import unicodedata
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["FORMATS", "PALETTE", "export_structures", "safe_name", "structure_colours"]

#: What :func:`export_structures` can write.
FORMATS = ("stl", "obj", "ply", "glb")

#: Kelly's 20 colours of maximum contrast (white and black left out), sRGB 0-255.
#: K. L. Kelly, "Twenty-two colors of maximum contrast", Color Engineering 3(6), 1965.
PALETTE = (
    (0xFF, 0xB3, 0x00),  # vivid yellow
    (0x80, 0x3E, 0x75),  # strong purple
    (0xFF, 0x68, 0x00),  # vivid orange
    (0xA6, 0xBD, 0xD7),  # very light blue
    (0xC1, 0x00, 0x20),  # vivid red
    (0xCE, 0xA2, 0x62),  # greyish yellow
    (0x81, 0x70, 0x66),  # medium grey
    (0x00, 0x7D, 0x34),  # vivid green
    (0xF6, 0x76, 0x8E),  # strong purplish pink
    (0x00, 0x53, 0x8A),  # strong blue
    (0xFF, 0x7A, 0x5C),  # strong yellowish pink
    (0x53, 0x37, 0x7A),  # strong violet
    (0xFF, 0x8E, 0x00),  # vivid orange yellow
    (0xB3, 0x28, 0x51),  # strong purplish red
    (0xF4, 0xC8, 0x00),  # vivid greenish yellow
    (0x7F, 0x18, 0x0D),  # strong reddish brown
    (0x93, 0xAA, 0x00),  # vivid yellowish green
    (0x59, 0x33, 0x15),  # deep yellowish brown
    (0xF1, 0x3A, 0x13),  # reddish orange
    (0x23, 0x2C, 0x16),  # dark olive green
)

# Names Windows will not create as files, whatever the extension.
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(10)), *(f"LPT{i}" for i in range(10))}


def structure_colours(names) -> dict[str, tuple[float, float, float]]:
    """One categorical colour per structure name, the same wherever it is drawn.

    Parameters
    ----------
    names : iterable of str
        Structure names (duplicates are ignored).

    Returns
    -------
    dict
        ``name -> (r, g, b)``, sRGB in [0, 1], from :data:`PALETTE`.

    Notes
    -----
    A name's colour is chosen by a hash of the name (CRC-32), not by its
    position, so it does not change when structures are added, removed or
    reordered. Names whose hashes collide are separated: in sorted order,
    each later name takes the next colour nobody has, so the names of one
    call have distinct colours while there are colours left (20), and the
    result depends only on the set of names.

    Examples
    --------
    >>> colours = structure_colours(["liver", "heart", "liver"])
    >>> sorted(colours), len(set(colours.values()))
    (['heart', 'liver'], 2)
    >>> structure_colours(["heart"])["heart"] == colours["heart"]
    True
    """
    unique = sorted({str(n) for n in names})
    taken: set[int] = set()
    out = {}
    for name in unique:
        slot = zlib.crc32(name.encode("utf-8")) % len(PALETTE)
        if len(taken) < len(PALETTE):
            while slot in taken:
                slot = (slot + 1) % len(PALETTE)
        taken.add(slot)
        out[name] = tuple(c / 255.0 for c in PALETTE[slot])
    return out


def safe_name(name, taken: set | None = None) -> str:
    """A file-name-safe token for a structure name, unique among ``taken``.

    Parameters
    ----------
    name : str
        The structure's name as stored.
    taken : set of str, optional
        Tokens already used (compared case-insensitively, as on Windows and
        macOS); the new one is added to it.

    Returns
    -------
    str
        Letters, digits, ``.``, ``_`` and ``-`` only (runs of anything else
        become one ``_``), no leading or trailing dots, at most 80
        characters, never empty nor a Windows device name; ``_2``, ``_3``...
        appended when the token is taken.

    Examples
    --------
    >>> taken = set()
    >>> [safe_name(n, taken) for n in ["../x", "a/b", "a b", "A_B", "", "con"]]
    ['x', 'a_b', 'a_b_2', 'A_B_3', 'structure', '_con']
    """
    text = unicodedata.normalize("NFKD", str(name)).encode("ascii", "ignore").decode()
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:80] or "structure"
    if text.split(".")[0].upper() in _RESERVED:
        text = "_" + text
    if taken is None:
        return text
    base, count = text, 2
    while text.lower() in taken:
        text = f"{base}_{count}"
        count += 1
    taken.add(text.lower())
    return text


@dataclass(frozen=True)
class _Part:
    name: str  # as stored
    token: str  # for file and object names
    colour: tuple  # sRGB 0-1
    points: np.ndarray  # (p, 3) float64
    normals: np.ndarray  # (p, 3) float32, unit
    triangles: np.ndarray  # (t, 3) int64, into points


def export_structures(surface, folder, *, stem: str = "surface", formats=FORMATS, colours=None) -> list[Path]:
    """Write a lofted surface as one part per structure, in the formats Blender and Amira read.

    Parameters
    ----------
    surface : pyvista.PolyData or vtkPolyData
        What :class:`~sectiontps.filters.LoftSections` outputs: triangles,
        cell array ``StructureId`` and field data ``StructureName`` (without
        them the whole surface is one structure, ``all``); point
        ``Normals`` are used when present, else computed.
    folder : str or Path
        Where the files go (made if missing). Nothing is written elsewhere.
    stem : str, default: "surface"
        Start of every file name (sanitised like the structure names).
    formats : sequence of str, default: ("stl", "obj", "ply", "glb")
        Any of :data:`FORMATS`.
    colours : dict, optional
        ``name -> (r, g, b)`` in [0, 1], for some or all structures; the
        rest from :func:`structure_colours`.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order STL, OBJ, MTL, PLY, GLB.

    Raises
    ------
    ValueError
        An unknown format, a surface without triangles, a ``StructureId``
        with no name, a colour outside [0, 1].

    Notes
    -----
    Coordinates are written as they are (the section axis is z). glTF is
    y-up, so its nodes carry the rotation :math:`(x, y, z) \\to (x, z, -y)`
    that Blender's importer undoes: the stack stands on z in Blender, as in
    VTK. glTF colours are linear (the sRGB palette converted); OBJ/MTL and
    PLY colours are sRGB. STL has no colour or name beyond its file name.

    Examples
    --------
    >>> import tempfile, pyvista as pv
    >>> ball, box = pv.Sphere(), pv.Cube(center=(3, 0, 0)).triangulate()
    >>> surface = ball.merge(box)
    >>> surface.cell_data["StructureId"] = [0] * ball.n_cells + [1] * box.n_cells
    >>> surface.field_data["StructureName"] = ["cell body", "../box"]
    >>> folder = tempfile.mkdtemp()
    >>> [p.name for p in export_structures(surface, folder, formats=("stl", "obj"))]
    ['surface_cell_body.stl', 'surface_box.stl', 'surface.obj', 'surface.mtl']
    """
    formats = tuple(formats)
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        msg = f"unknown export formats {unknown}; choose from {', '.join(FORMATS)}"
        raise ValueError(msg)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stem = safe_name(stem)
    parts = _parts(surface, colours)
    written: list[Path] = []
    if "stl" in formats:
        written += [_write_stl(folder / f"{stem}_{p.token}.stl", p) for p in parts]
    if "obj" in formats:
        written += _write_obj(folder, stem, parts)
    if "ply" in formats:
        written += [_write_ply(folder / f"{stem}_{p.token}.ply", p) for p in parts]
    if "glb" in formats:
        written.append(_write_glb(folder / f"{stem}.glb", parts))
    return written


def _parts(surface, colours) -> list[_Part]:
    import pyvista as pv

    mesh = pv.wrap(surface)
    if not isinstance(mesh, pv.PolyData) or mesh.n_cells == 0:
        msg = "the surface has no triangles: there is nothing to export"
        raise ValueError(msg)
    if not mesh.is_all_triangles:
        mesh = mesh.triangulate()
    if "Normals" not in mesh.point_data:
        mesh = mesh.compute_normals(cell_normals=False, auto_orient_normals=True, split_vertices=False)
    triangles = mesh.faces.reshape(-1, 4)[:, 1:]
    if "StructureId" in mesh.cell_data:
        ids = np.asarray(mesh.cell_data["StructureId"]).astype(np.int64)
        names = [str(n) for n in mesh.field_data.get("StructureName", [])]
    else:
        ids, names = np.zeros(mesh.n_cells, dtype=np.int64), ["all"]
    missing = sorted(set(ids.tolist()) - set(range(len(names))))
    if missing:
        msg = (
            f"StructureId values {missing} have no StructureName (field data holds "
            f"{len(names)} names); cannot name those parts"
        )
        raise ValueError(msg)
    palette = structure_colours(names)
    for name, colour in (colours or {}).items():
        rgb = np.asarray(colour, dtype=float)
        if rgb.shape != (3,) or np.any(~np.isfinite(rgb)) or np.any((rgb < 0) | (rgb > 1)):
            msg = f"the colour of {name!r} must be three numbers in [0, 1], got {colour!r}"
            raise ValueError(msg)
        palette[str(name)] = tuple(float(c) for c in rgb)
    points = np.asarray(mesh.points, dtype=np.float64)
    normals = np.asarray(mesh.point_data["Normals"], dtype=np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    taken: set[str] = set()
    parts = []
    for sid, name in enumerate(names):
        mine = triangles[ids == sid]
        if len(mine) == 0:
            continue  # a structure that produced no surface has no part
        used, local = _used_points(mine, len(points))
        parts.append(
            _Part(
                name=name,
                token=safe_name(name, taken),
                colour=palette[name],
                points=points[used],
                normals=normals[used].astype(np.float32),
                triangles=local.reshape(-1, 3).astype(np.int64),
            )
        )
    return parts


def _used_points(triangles: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(triangles, return_inverse=True)`` for point ids below ``count``, in linear time."""
    used = np.zeros(count, dtype=bool)
    used[triangles] = True
    local = np.cumsum(used) - 1
    return np.flatnonzero(used), local[triangles]


def _polydata(part: _Part):
    import pyvista as pv

    faces = np.column_stack([np.full(len(part.triangles), 3), part.triangles]).ravel()
    mesh = pv.PolyData(part.points, faces=faces)
    mesh.point_data["Normals"] = part.normals
    return mesh


def _write_stl(path: Path, part: _Part) -> Path:
    # STL stores a normal per triangle, from its corners: point normals pyvista would recompute go unused.
    _polydata(part).save(path, binary=True, recompute_normals=False)
    return path


#: The header of a binary PLY as VTK's ``vtkPLYWriter`` writes it, with normals and colours.
_PLY_HEADER = (
    "ply\nformat binary_little_endian 1.0\ncomment VTK generated PLY File\n"
    "obj_info vtkPolyData points and polygons: vtk4.0\nelement vertex {points}\n"
    "property float x\nproperty float y\nproperty float z\n"
    "property float nx\nproperty float ny\nproperty float nz\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    "element face {triangles}\nproperty list uchar int vertex_indices\nend_header\n"
)
_PLY_VERTEX = np.dtype([("point", "<f4", 3), ("normal", "<f4", 3), ("rgb", "u1", 3)])
_PLY_FACE = np.dtype([("count", "u1"), ("ids", "<i4", 3)])


def _write_ply(path: Path, part: _Part) -> Path:
    """Binary PLY with per-vertex normals and colour, the bytes of pyvista's ``save(binary=True)``.

    As pyvista's ``save`` does for PLY, the normals written are recomputed
    from the part's triangles (``compute_normals`` with its defaults); the
    records are packed by numpy.
    """
    normals = np.asarray(_polydata(part).compute_normals().point_data["Normals"])
    vertices = np.zeros(len(part.points), dtype=_PLY_VERTEX)
    vertices["point"] = part.points
    vertices["normal"] = normals
    vertices["rgb"] = np.round(np.asarray(part.colour) * 255).astype(np.uint8)
    faces = np.zeros(len(part.triangles), dtype=_PLY_FACE)
    faces["count"] = 3
    faces["ids"] = part.triangles
    with path.open("wb") as f:
        f.write(_PLY_HEADER.format(points=len(vertices), triangles=len(faces)).encode("ascii"))
        f.write(vertices.tobytes())
        f.write(faces.tobytes())
    return path


def _write_obj(folder: Path, stem: str, parts) -> list[Path]:
    obj, mtl = folder / f"{stem}.obj", folder / f"{stem}.mtl"
    materials = ["# sectiontps: one material per structure (sRGB diffuse colour)"]
    for part in parts:
        r, g, b = part.colour
        materials += [
            "",
            f"newmtl {part.token}",
            f"Ka {0.2 * r:.6f} {0.2 * g:.6f} {0.2 * b:.6f}",
            f"Kd {r:.6f} {g:.6f} {b:.6f}",
            "Ks 0.000000 0.000000 0.000000",
            "d 1.000000",
            "illum 1",
        ]
    mtl.write_text("\n".join(materials) + "\n")
    with obj.open("wb") as f:
        f.write(f"# sectiontps: one object, group and material per structure\nmtllib {mtl.name}\n".encode())
        offset = 1  # OBJ counts vertices from 1, over the whole file
        for part in parts:
            header = f"\n# structure {part.name!r}\no {part.token}\ng {part.token}\nusemtl {part.token}\n"
            f.write(header.encode("utf-8"))
            _write_rows(f, "v %.9g %.9g %.9g\n", part.points)
            _write_rows(f, "vn %.6g %.6g %.6g\n", part.normals)
            _write_faces(f, part.triangles + offset)
            offset += len(part.points)
    return [obj, mtl]


#: Rows formatted per ``%`` call or per face block: bounds the text held in memory (tens of MB).
_ROWS_PER_WRITE = 200_000


def _write_rows(f, line: str, values: np.ndarray) -> None:
    """``line % row`` for every row, as ``numpy.savetxt`` writes it, one ``%`` per block of rows."""
    for start in range(0, len(values), _ROWS_PER_WRITE):
        block = values[start : start + _ROWS_PER_WRITE]
        f.write(((line * len(block)) % tuple(block.ravel().tolist())).encode("ascii"))


def _write_faces(f, triangles: np.ndarray) -> None:
    """``f a//a b//b c//c`` per triangle (vertex and normal ids alike), the digits made by numpy.

    Each corner's text is looked up in a table of every vertex's, as one
    fixed-width record; a mask drops the padding of the shorter numbers.
    """
    first, last = int(triangles.min()), int(triangles.max())
    tokens, valid = _vertex_tokens(np.arange(first, last + 1))
    for start in range(0, len(triangles), _ROWS_PER_WRITE):
        rows = triangles[start : start + _ROWS_PER_WRITE] - first
        ends = np.ones((len(rows), 1), dtype=bool)
        text = np.column_stack(
            [
                np.full((len(rows), 1), ord("f"), np.uint8),
                *(tokens[rows[:, k]].view(np.uint8).reshape(len(rows), -1) for k in range(3)),
                np.full((len(rows), 1), ord("\n"), np.uint8),
            ]
        )
        keep = np.column_stack(
            [ends, *(valid[rows[:, k]].view(bool).reshape(len(rows), -1) for k in range(3)), ends]
        )
        f.write(text[keep].tobytes())


def _vertex_tokens(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`` i//i`` for every id, as fixed-width records, and the mask of their characters.

    Returns ``(tokens, valid)``, ``(n,)`` arrays of records of 8k bytes
    (fast to gather): viewed as ``uint8`` rows, the digits are
    right-aligned, and ``tokens[valid]`` of a row is its text.
    """
    count, width = len(ids), len(str(int(ids.max())))
    powers = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    digits = (ids[:, None] // powers % 10 + ord("0")).astype(np.uint8)
    used = (ids[:, None] >= powers) | (powers == 1)  # no leading zeros; 0 is "0"
    size = -(-(2 * width + 3) // 8) * 8
    tokens = np.zeros((count, size), np.uint8)
    valid = np.zeros((count, size), bool)
    tokens[:, 0], tokens[:, width + 1 : width + 3] = ord(" "), ord("/")
    valid[:, 0], valid[:, width + 1 : width + 3] = True, True
    tokens[:, 1 : width + 1], tokens[:, width + 3 : 2 * width + 3] = digits, digits
    valid[:, 1 : width + 1], valid[:, width + 3 : 2 * width + 3] = used, used
    record = np.dtype(f"V{size}")
    return tokens.view(record).ravel(), valid.view(record).ravel()


#: glTF is y-up: this node matrix (column-major) takes (x, y, z) to (x, z, -y).
_Y_UP = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def _linear(srgb: float) -> float:
    return srgb / 12.92 if srgb <= 0.04045 else ((srgb + 0.055) / 1.055) ** 2.4


def _write_glb(path: Path, parts) -> Path:
    blob = bytearray()
    views, accessors, meshes, nodes, materials = [], [], [], [], []

    def add(array: np.ndarray, target: int, component: int, kind: str, bounds: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        blob.extend(b"\0" * (-len(blob) % 4))
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data), "target": target})
        blob.extend(data)
        accessor = {
            "bufferView": len(views) - 1,
            "componentType": component,
            "count": len(array),
            "type": kind,
        }
        if bounds:
            accessor["min"] = array.min(axis=0).tolist()
            accessor["max"] = array.max(axis=0).tolist()
        accessors.append(accessor)
        return len(accessors) - 1

    for k, part in enumerate(parts):
        position = add(part.points.astype(np.float32), 34962, 5126, "VEC3", bounds=True)
        normal = add(part.normals.astype(np.float32), 34962, 5126, "VEC3")
        indices = add(part.triangles.astype(np.uint32).ravel(), 34963, 5125, "SCALAR")
        materials.append(
            {
                "name": part.token,
                "pbrMetallicRoughness": {
                    "baseColorFactor": [*(_linear(c) for c in part.colour), 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.8,
                },
                "doubleSided": False,
            }
        )
        primitive = {
            "attributes": {"POSITION": position, "NORMAL": normal},
            "indices": indices,
            "material": k,
        }
        meshes.append({"name": part.token, "primitives": [primitive], "extras": {"structure": part.name}})
        nodes.append({"name": part.token, "mesh": k, "matrix": _Y_UP, "extras": {"structure": part.name}})
    blob.extend(b"\0" * (-len(blob) % 4))
    document = {
        "asset": {"version": "2.0", "generator": "sectiontps"},
        "scene": 0,
        "scenes": [{"name": "sections", "nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
    }
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    with path.open("wb") as f:
        f.write(struct.pack("<4sII", b"glTF", 2, total))
        f.write(struct.pack("<I4s", len(text), b"JSON") + text)
        f.write(struct.pack("<I4s", len(blob), b"BIN\0") + bytes(blob))
    return path
