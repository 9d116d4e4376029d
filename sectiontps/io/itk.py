"""Transforms and displacement fields for ITK (SimpleITK, 3D Slicer, elastix).

Direction: our transforms map **fixed -> moving** points (``Registration.rigid``,
``Registration.warp``). That is ITK's convention for a registration result:
a transform maps points of the fixed image's physical space to the moving
image's (the resampler pulls moving-image values through it), so the files
written here can be used with ``sitk.Resample(moving, fixed, transform)``
unchanged.

Coordinates: ITK physical space is LPS. Section coordinates are written
**unchanged** as ITK physical coordinates (x -> L, y -> P) unless
``from_ras=True``: then they are taken to be Slicer RAS coordinates (as
:func:`sectiontps.io.read_landmarks` returns them) and converted with
:math:`F = \\mathrm{diag}(-1, -1, 1)`: a point :math:`p \\mapsto F p`, a
transform :math:`M \\mapsto F M F`, a displacement :math:`d \\mapsto F d`.
In 2D, F is a rotation by 180 degrees, so it leaves a rotation's angle and
scale unchanged and negates its translation and centre.
"""

from __future__ import annotations

import math
import os
import tempfile
import zlib
from pathlib import Path

import numpy as np

__all__ = [
    "displacement_grid",
    "read_displacement_field",
    "read_itk_transform",
    "write_displacement_field",
    "write_itk_transform",
    "write_registration",
]


#: How much of a bad header value or line a message shows.
_SHOWN = 60
#: MetaImage sizes: dimensions read, channel counts of a 2D or 3D vector field.
_DIMENSIONS = (2, 3)
#: Longer MetaImage sizes are refused before any arithmetic (10**12 voxels is far beyond any field).
_MAX_SIZE_DIGITS = 12
#: zlib's largest compression ratio (deflate: 258 bytes from 2 bits, about 1032:1).
_ZLIB_MAX_RATIO = 1032


def _shown(text: str) -> str:
    return repr(text) if len(text) <= _SHOWN else repr(text[:_SHOWN]) + f"... ({len(text)} characters)"


def _num(v: float) -> str:
    # repr() is the shortest string that parses back to the same float64.
    return repr(float(v))


def _flip(dim: int) -> np.ndarray:
    return np.diag([-1.0, -1.0] + [1.0] * (dim - 2))


def _homogeneous(matrix) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape == (2, 3):
        m = np.vstack([m, [0.0, 0.0, 1.0]])
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        msg = f"matrix must be a finite (3, 3) homogeneous 2D transform, got shape {m.shape}"
        raise ValueError(msg)
    if not np.allclose(m[2], [0.0, 0.0, 1.0]):
        msg = f"matrix's last row must be (0, 0, 1), got {m[2].tolist()}"
        raise ValueError(msg)
    return m


def _classify(a: np.ndarray) -> tuple[str, float, float]:
    """('rigid' | 'similarity' | 'affine', scale, angle) of a 2x2 linear part."""
    det = float(np.linalg.det(a))
    if det <= 0:
        return "affine", math.nan, math.nan
    scale = math.sqrt(det)
    rot = a / scale
    if np.abs(rot.T @ rot - np.eye(2)).max() > 1e-9:
        return "affine", math.nan, math.nan
    angle = math.atan2(rot[1, 0], rot[0, 0])
    return ("rigid" if abs(scale - 1.0) <= 1e-12 else "similarity"), scale, angle


def write_itk_transform(
    path,
    matrix,
    *,
    dimension: int = 2,
    z: float = 0.0,
    center=None,
    kind: str = "auto",
    from_ras: bool = False,
) -> str:
    """Write a 2D transform as an ITK text transform file (``.tfm``).

    Parameters
    ----------
    path : str or Path
        Output ``.tfm`` (or ``.txt``) file.
    matrix : (3, 3) array_like of float
        Homogeneous transform of the section plane, fixed -> moving:
        :math:`x' = A x + b`.
    dimension : {2, 3}, default: 2
        2 writes a 2D transform; 3 writes the 3D transform of the section
        plane z = ``z`` (z is kept).
    z : float, default: 0.0
        The section plane, for ``dimension=3`` (the centre's z).
    center : (2,) array_like of float, optional
        ITK's centre of rotation (``FixedParameters``); it changes the
        parameters, not the mapping. Default: the origin.
    kind : {"auto", "rigid", "similarity", "affine"}, default: "auto"
        The ITK class. "auto" picks ``Euler2DTransform`` for a rotation,
        ``Similarity2DTransform`` for a scaled rotation and
        ``AffineTransform`` otherwise (3D: ``Euler3DTransform`` for a
        rotation, ``AffineTransform_double_3_3`` otherwise).
    from_ras : bool, default: False
        The matrix acts on Slicer RAS coordinates: convert to ITK's LPS.

    Returns
    -------
    str
        The ITK class written.

    Raises
    ------
    ValueError
        A malformed matrix, a kind that cannot represent it (a "rigid"
        matrix with scale != 1), an unknown kind or dimension.

    Notes
    -----
    ITK maps :math:`T(x) = A (x - c) + c + t`, so the translation written is
    :math:`t = b - c + A c`. Euler2D parameters are (angle [rad], tx, ty),
    Similarity2D (scale, angle, tx, ty), Affine (A row-major, t); Euler3D
    (0, 0, angle, tx, ty, 0) with fixed parameters (cx, cy, z, 0).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "r.tfm"
    >>> c, s = np.cos(0.5), np.sin(0.5)
    >>> write_itk_transform(p, [[c, -s, 1], [s, c, 2], [0, 0, 1]])
    'Euler2DTransform_double_2_2'
    >>> bool(np.allclose(read_itk_transform(p), [[c, -s, 1], [s, c, 2], [0, 0, 1]]))
    True
    """
    m = _homogeneous(matrix)
    if dimension not in (2, 3):
        msg = f"dimension must be 2 or 3, got {dimension!r}"
        raise ValueError(msg)
    if kind not in ("auto", "rigid", "similarity", "affine"):
        msg = f"kind must be 'auto', 'rigid', 'similarity' or 'affine', got {kind!r}"
        raise ValueError(msg)
    c = np.zeros(2) if center is None else np.asarray(center, dtype=np.float64).reshape(-1)[:2]
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        msg = f"center must be 2 finite numbers, got {center!r}"
        raise ValueError(msg)
    if not np.isfinite(z):
        msg = f"z must be finite, got {z!r}"
        raise ValueError(msg)
    if from_ras:
        f = _flip(3)
        m, c = f @ m @ f, -c
    a, b = m[:2, :2], m[:2, 2]
    found, scale, angle = _classify(a)
    if kind == "auto":
        kind = found
    elif kind == "rigid" and found != "rigid":
        msg = (
            f"matrix is not a rotation (linear part {a.tolist()}); "
            "use kind='similarity' or 'affine'"
        )
        raise ValueError(msg)
    elif kind == "similarity" and found == "affine":
        msg = f"matrix is not a scaled rotation (linear part {a.tolist()}); use kind='affine'"
        raise ValueError(msg)
    t = b - c + a @ c

    if dimension == 2:
        if kind == "rigid":
            name, params = "Euler2DTransform_double_2_2", [angle, *t]
        elif kind == "similarity":
            name, params = "Similarity2DTransform_double_2_2", [scale, angle, *t]
        else:
            name, params = "AffineTransform_double_2_2", [*a.ravel(), *t]
        fixed = list(c)
    else:
        if kind == "rigid":
            name, params = "Euler3DTransform_double_3_3", [0.0, 0.0, angle, *t, 0.0]
            fixed = [*c, z, 0.0]
        else:
            a3 = np.eye(3)
            a3[:2, :2] = a
            name, params = "AffineTransform_double_3_3", [*a3.ravel(), *t, 0.0]
            fixed = [*c, z]
    text = (
        "#Insight Transform File V1.0\n#Transform 0\n"
        f"Transform: {name}\n"
        f"Parameters: {' '.join(_num(v) for v in params)}\n"
        f"FixedParameters: {' '.join(_num(v) for v in fixed)}\n"
    )
    Path(path).write_text(text, encoding="ascii")
    return name


def _euler3d(ax: float, ay: float, az: float, zyx: bool) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = (
        math.cos(ax),
        math.sin(ax),
        math.cos(ay),
        math.sin(ay),
        math.cos(az),
        math.sin(az),
    )
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    # ITK Euler3DTransform: R = Rz Rx Ry by default, Rz Ry Rx with ComputeZYX.
    return rz @ ry @ rx if zyx else rz @ rx @ ry


def read_itk_transform(path, *, to_ras: bool = False) -> np.ndarray:
    """Read an ITK text transform written by :func:`write_itk_transform`.

    Parameters
    ----------
    path : str or Path
        A ``.tfm`` / ``.txt`` file holding one of Euler2D, Similarity2D,
        Affine (2D or 3D) or Euler3D (``double``).
    to_ras : bool, default: False
        Convert from ITK's LPS to RAS (the inverse of ``from_ras``).

    Returns
    -------
    (3, 3) or (4, 4) ndarray
        Homogeneous matrix of the file's dimension.

    Raises
    ------
    ValueError
        Unknown transform class, a missing ``Parameters`` line, wrong
        parameter count, a parameter that is not a finite number, a
        transform that overflows the float range (naming the file and line,
        and the parameter).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "s.tfm"
    >>> _ = write_itk_transform(p, [[2, 0, 1], [0, 2, 0], [0, 0, 1]], center=(5, 5))
    >>> read_itk_transform(p)[:2].tolist()
    [[2.0, 0.0, 1.0], [0.0, 2.0, 0.0]]
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii", errors="replace").splitlines()
    except OSError as exc:
        msg = f"{path}: cannot read file ({exc.strerror})"
        raise ValueError(msg) from exc
    fields: dict[str, tuple[int, str]] = {}
    for number, line in enumerate(lines, start=1):
        key, sep, value = line.partition(":")
        if sep and not line.startswith("#") and key.strip() not in fields:
            fields[key.strip()] = (number, value.strip())
    for key in ("Transform", "Parameters", "FixedParameters"):
        if key not in fields:
            msg = f"{path}: missing line '{key}: ...'"
            raise ValueError(msg)
    name = fields["Transform"][1]
    values = {}
    for key in ("Parameters", "FixedParameters"):
        number, text = fields[key]
        try:
            values[key] = np.array([float(v) for v in text.split()])
        except ValueError:
            msg = f"{path}: line {number}: {key} holds a non-number: {_shown(text)}"
            raise ValueError(msg) from None
        bad = np.flatnonzero(~np.isfinite(values[key]))
        if bad.size:
            msg = (
                f"{path}: line {number}: {key}[{bad[0]}] = {values[key][bad[0]]} is not a finite "
                "number"
            )
            raise ValueError(msg)
    p, fp = values["Parameters"], values["FixedParameters"]
    expected = {
        "Euler2DTransform_double_2_2": (3, 2),
        "Similarity2DTransform_double_2_2": (4, 2),
        "AffineTransform_double_2_2": (6, 2),
        "Euler3DTransform_double_3_3": (6, 3),
        "AffineTransform_double_3_3": (12, 3),
    }
    if name not in expected:
        msg = f"{path}: line {fields['Transform'][0]}: unsupported transform {name!r}"
        raise ValueError(msg)
    n_par, dim = expected[name]
    if p.size != n_par or fp.size < dim:
        msg = (
            f"{path}: {name} needs {n_par} Parameters and {dim} FixedParameters, "
            f"got {p.size} and {fp.size}"
        )
        raise ValueError(msg)
    c = fp[:dim]
    if name.startswith("Euler2D"):
        a, t = _rot2(p[0]), p[1:3]
    elif name.startswith("Similarity2D"):
        a, t = p[0] * _rot2(p[1]), p[2:4]
    elif name.startswith("Euler3D"):
        zyx = fp.size > 3 and fp[3] != 0
        a, t = _euler3d(p[0], p[1], p[2], zyx), p[3:6]
    else:
        a, t = p[: dim * dim].reshape(dim, dim), p[dim * dim :]
    m = np.eye(dim + 1)
    with np.errstate(over="ignore", invalid="ignore"):  # refused below, naming the line
        m[:dim, :dim] = a
        m[:dim, dim] = t + c - a @ c
    if not np.all(np.isfinite(m)):
        msg = (
            f"{path}: line {fields['Parameters'][0]}: the transform overflows the float range "
            f"(Parameters {p.tolist()}, FixedParameters {fp.tolist()})"
        )
        raise ValueError(msg)
    if to_ras:
        f = _flip(dim + 1)
        m = f @ m @ f
    return m + 0.0  # no negative zeros from the sine of a zero angle


def _rot2(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def displacement_grid(bounds, spacing):
    """Regular grid points over a rectangle (or box) for a displacement field.

    Parameters
    ----------
    bounds : (xmin, xmax, ymin, ymax[, zmin, zmax]) array_like of float
    spacing : float or (2,) / (3,) array_like of float
        Grid step per axis (> 0).

    Returns
    -------
    points : (ny, nx, 2) or (nz, ny, nx, 3) ndarray
        Point ``[j, i]`` is ``origin + (i, j) * spacing``; the grid starts
        at the minimum corner and covers the bounds (the last point may
        fall up to one step short of the maximum).
    origin : ndarray
        The minimum corner.
    spacing : ndarray

    Examples
    --------
    >>> pts, origin, spacing = displacement_grid((0, 2, 0, 1), 0.5)
    >>> pts.shape, pts[1, 3].tolist()
    ((3, 5, 2), [1.5, 0.5])
    """
    b = np.asarray(bounds, dtype=np.float64).reshape(-1)
    if b.size not in (4, 6) or not np.all(np.isfinite(b)):
        msg = (
            "bounds must be 4 or 6 finite numbers (xmin, xmax, ymin, ymax[, zmin, zmax]), "
            f"got {bounds!r}"
        )
        raise ValueError(msg)
    dim = b.size // 2
    lo, hi = b[0::2], b[1::2]
    if np.any(hi < lo):
        msg = f"bounds must have min <= max per axis, got {b.tolist()}"
        raise ValueError(msg)
    step = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (dim,)).copy()
    if not np.all(np.isfinite(step)) or np.any(step <= 0):
        msg = f"spacing must be positive and finite, got {spacing!r}"
        raise ValueError(msg)
    counts = np.floor((hi - lo) / step + 1e-9).astype(int) + 1
    axes = [lo[k] + step[k] * np.arange(counts[k]) for k in range(dim)]
    mesh = np.meshgrid(*axes[::-1], indexing="ij")  # slowest axis first
    points = np.stack(mesh[::-1], axis=-1)
    return points, lo.copy(), step


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        # mkstemp makes the file private (0600); give it the permissions any
        # other file written here would get.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_displacement_field(
    path, displacement, origin, spacing, *, from_ras: bool = False
) -> None:
    """Write a displacement field as a MetaImage (``.mha``, header and data in one file).

    Parameters
    ----------
    path : str or Path
        Output ``.mha`` file.
    displacement : (ny, nx, 2) or (nz, ny, nx, 3) array_like of float
        Vector at grid point ``[j, i]`` = ``origin + (i, j) * spacing``
        (x fastest, as :func:`displacement_grid` returns the points).
    origin, spacing : array_like of float
        Physical position of point ``[0, 0]`` and the grid steps.
    from_ras : bool, default: False
        Positions and vectors are Slicer RAS: convert to ITK's LPS (the
        grid then runs along -x, -y: ``TransformMatrix`` = diag(-1, -1)).

    Notes
    -----
    ``ElementType = MET_DOUBLE``, ``ElementNumberOfChannels`` = 2 or 3,
    little-endian. ITK's ``DisplacementFieldTransform`` maps
    :math:`x \\mapsto x + d(x)` with d linearly interpolated, so a field
    :math:`d = f(x) - x` sampled from a fixed -> moving map f reproduces f
    at the grid points.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "d.mha"
    >>> pts, origin, spacing = displacement_grid((0, 1, 0, 1), 0.5)
    >>> write_displacement_field(p, np.full(pts.shape, 0.25), origin, spacing)
    >>> d, o, s = read_displacement_field(p)
    >>> d.shape, float(d[2, 1, 0])
    ((3, 3, 2), 0.25)
    """
    path = Path(path)
    d = np.asarray(displacement, dtype=np.float64)
    dim = d.ndim - 1
    if dim not in (2, 3) or d.shape[-1] != dim:
        msg = f"displacement must have shape (ny, nx, 2) or (nz, ny, nx, 3), got {d.shape}"
        raise ValueError(msg)
    if d.size == 0 or not np.all(np.isfinite(d)):
        msg = "displacement must be non-empty and finite"
        raise ValueError(msg)
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    s = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (dim,))
    if o.shape != (dim,) or not np.all(np.isfinite(o)):
        msg = f"origin must be {dim} finite numbers, got {origin!r}"
        raise ValueError(msg)
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        msg = f"spacing must be positive and finite, got {spacing!r}"
        raise ValueError(msg)
    direction = np.eye(dim)
    if from_ras:
        f = _flip(dim)
        o, d, direction = f @ o, d @ f, f
    header = (
        "\n".join(
            [
                "ObjectType = Image",
                f"NDims = {dim}",
                "BinaryData = True",
                "BinaryDataByteOrderMSB = False",
                "CompressedData = False",
                f"TransformMatrix = {' '.join(_num(v) for v in direction.ravel())}",
                f"Offset = {' '.join(_num(v) for v in o)}",
                f"CenterOfRotation = {' '.join('0' for _ in range(dim))}",
                f"ElementSpacing = {' '.join(_num(v) for v in s)}",
                f"DimSize = {' '.join(str(n) for n in d.shape[-2::-1])}",
                f"ElementNumberOfChannels = {dim}",
                "ElementType = MET_DOUBLE",
                "ElementDataFile = LOCAL",
            ]
        )
        + "\n"
    )
    _write_atomic(path, header.encode("ascii") + d.astype("<f8").tobytes(order="C"))


def read_displacement_field(path, *, to_ras: bool = False):
    """Read a MetaImage vector field (``.mha``, local data).

    Parameters
    ----------
    path : str or Path
    to_ras : bool, default: False
        Convert a field written with ``from_ras=True`` back to RAS.

    Returns
    -------
    displacement : (ny, nx, 2) or (nz, ny, nx, 3) ndarray
    origin, spacing : ndarray

    Raises
    ------
    ValueError
        A missing header key, unsupported element type, a direction other
        than the identity (or diag(-1, -1[, 1]) with ``to_ras``), a
        truncated data block (naming the file and the key).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "d.mha"
    >>> write_displacement_field(p, np.zeros((2, 3, 2)), (1, 2), (0.5, 0.5))
    >>> read_displacement_field(p)[1].tolist()
    [1.0, 2.0]
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        msg = f"{path}: cannot read file ({exc.strerror})"
        raise ValueError(msg) from exc
    header, pos = _mha_header(path, raw)
    if header["ElementDataFile"][1] != "LOCAL":
        msg = f"{path}: ElementDataFile = {_shown(header['ElementDataFile'][1])}: only LOCAL data is read"
        raise ValueError(msg)
    dim = _mha_integers(path, header, "NDims", 1)[0]
    if dim not in _DIMENSIONS:
        msg = f"{path}: line {header['NDims'][0]}: NDims = {dim}: not a 2D or 3D displacement field"
        raise ValueError(msg)
    sizes = np.array(_mha_integers(path, header, "DimSize", dim), dtype=np.int64)
    channels = _mha_integers(path, header, "ElementNumberOfChannels", 1, default=1)[0]
    if channels != dim:
        where = f"line {header['ElementNumberOfChannels'][0]}" if "ElementNumberOfChannels" in header \
            else "no ElementNumberOfChannels line"
        msg = f"{path}: {where}: ElementNumberOfChannels = {channels}: a {dim}D displacement field has {dim}"
        raise ValueError(msg)
    types = {"MET_DOUBLE": "f8", "MET_FLOAT": "f4"}
    etype = _mha_value(header, "ElementType", "")
    if etype not in types:
        msg = f"{path}: ElementType {_shown(etype)} is not MET_DOUBLE or MET_FLOAT"
        raise ValueError(msg)
    msb = _mha_value(header, "BinaryDataByteOrderMSB", _mha_value(header, "ElementByteOrderMSB", "False"))
    dtype = np.dtype((">" if msb.lower() == "true" else "<") + types[etype])
    count = math.prod(int(n) for n in sizes) * channels
    need = count * dtype.itemsize
    data = raw[pos:]
    if _mha_value(header, "CompressedData", "False").lower() == "true":
        data = _inflate(path, data, min(need, _ZLIB_MAX_RATIO * len(data) + _ZLIB_MAX_RATIO))
    if len(data) < need:
        msg = f"{path}: data block holds {len(data)} bytes, DimSize needs {need}"
        raise ValueError(msg)
    d = np.frombuffer(data, dtype=dtype, count=count).astype(np.float64)
    d = d.reshape(*sizes[::-1], channels)
    if not np.all(np.isfinite(d)):
        msg = f"{path}: the data block holds non-finite displacements (NaN or infinite)"
        raise ValueError(msg)
    origin_key = "Offset" if "Offset" in header else "Origin"
    origin = _mha_floats(path, header, origin_key, dim, np.zeros(dim))
    spacing = _mha_floats(path, header, "ElementSpacing", dim, np.ones(dim))
    if np.any(spacing <= 0):
        where = header["ElementSpacing"][0]
        msg = f"{path}: line {where}: ElementSpacing = {spacing.tolist()} must be positive"
        raise ValueError(msg)
    direction = _mha_floats(path, header, "TransformMatrix", dim * dim, np.eye(dim).ravel()).reshape(dim, dim)
    f = _flip(dim)
    if to_ras and np.allclose(direction, f):
        origin, d = f @ origin, d @ f
    elif not np.allclose(direction, np.eye(dim)):
        msg = f"{path}: TransformMatrix {direction.ravel().tolist()} is not the identity" + (
            "" if to_ras else " (a field written with from_ras=True needs to_ras=True)"
        )
        raise ValueError(msg)
    return d, origin, spacing


def _mha_header(path: Path, raw: bytes) -> tuple[dict[str, tuple[int, str]], int]:
    """MetaImage header keys -> (line, value text), up to ``ElementDataFile``; where the data start."""
    header: dict[str, tuple[int, str]] = {}
    pos, number = 0, 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            msg = f"{path}: header ends without 'ElementDataFile = LOCAL'"
            raise ValueError(msg)
        number += 1
        key, _, value = raw[pos:end].decode("ascii", errors="replace").partition("=")
        header.setdefault(key.strip(), (number, value.strip()))
        pos = end + 1
        if key.strip() == "ElementDataFile":
            return header, pos


def _mha_value(header: dict, key: str, default: str) -> str:
    return header[key][1] if key in header else default


def _mha_missing(path: Path, key: str):
    msg = f"{path}: header key {key!r} is missing"
    raise ValueError(msg)


def _mha_integers(path: Path, header: dict, key: str, count: int, default=None) -> list[int]:
    """``count`` non-negative integers of header ``key`` (NDims, DimSize, ElementNumberOfChannels)."""
    if key not in header:
        if default is None:
            _mha_missing(path, key)
        return [default] * count
    number, text = header[key]
    words = text.split()
    if len(words) != count or not all(w.isascii() and w.isdigit() and len(w) <= _MAX_SIZE_DIGITS
                                      for w in words):
        msg = (
            f"{path}: line {number}: {key} = {_shown(text)} must be {count} non-negative "
            f"integer(s) of at most {_MAX_SIZE_DIGITS} digits"
        )
        raise ValueError(msg)
    return [int(w) for w in words]


def _mha_floats(path: Path, header: dict, key: str, count: int, default) -> np.ndarray:
    """``count`` finite numbers of header ``key`` (Offset, ElementSpacing, TransformMatrix)."""
    if key not in header:
        return np.asarray(default, dtype=np.float64)
    number, text = header[key]
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        msg = f"{path}: line {number}: header key {key} = {_shown(text)} holds a non-number"
        raise ValueError(msg) from None
    if values.size != count or not np.all(np.isfinite(values)):
        msg = f"{path}: line {number}: header key {key} = {_shown(text)} must be {count} finite number(s)"
        raise ValueError(msg)
    return values


def _inflate(path: Path, data: bytes, need: int) -> bytes:
    """Decompress a zlib data block, never to more than ``need`` bytes (a damaged block is named)."""
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(data, need)
    except zlib.error as exc:
        msg = f"{path}: the compressed data block is damaged ({exc})"
        raise ValueError(msg) from None
    return out


def write_registration(
    out_dir,
    registration,
    bounds,
    spacing,
    *,
    from_ras: bool = False,
    dimension: int = 2,
    z: float = 0.0,
) -> dict[str, Path]:
    """Write a registration as ``rigid.tfm`` and ``displacement.mha`` for ITK/Slicer.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created if needed). Checked for writability before
        any work; each file is written whole or not at all.
    registration : Registration
        Uses only ``registration.rigid.matrix`` (fixed -> moving) and
        ``registration.warp(points)`` (the full spline, fixed -> moving).
    bounds : (xmin, xmax, ymin, ymax) array_like of float
        The fixed section's extent to sample the field over.
    spacing : float or (2,) array_like of float
        Grid step of the field.
    from_ras : bool, default: False
        Section coordinates are Slicer RAS (see the module docstring).
    dimension : {2, 3}, default: 2
        3 writes the rigid transform as the 3D transform of the plane z
        (``Euler3DTransform``); the field stays 2D.
    z : float, default: 0.0

    Returns
    -------
    dict
        ``{"rigid": path, "displacement": path}``.

    Notes
    -----
    The field holds :math:`d(x) = f(x) - x` at the grid points, so ITK's
    ``DisplacementFieldTransform`` maps them exactly as ``warp`` does and
    interpolates linearly in between; the ITK centre of the rigid transform
    is the centre of ``bounds``.

    Examples
    --------
    >>> import tempfile
    >>> import sectiontps
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> fixed = np.column_stack([10 * np.cos(t), 7 * np.sin(t)])
    >>> reg = sectiontps.register(fixed, fixed + (3.0, -1.0))  # a pure shift
    >>> files = write_registration(tempfile.mkdtemp(), reg, (-10, 10, -7, 7), 2.0)
    >>> sorted(p.name for p in files.values())
    ['displacement.mha', 'rigid.tfm']
    >>> field, origin, spacing = read_displacement_field(files["displacement"])
    >>> field.shape, bool(np.allclose(field, (3.0, -1.0)))
    ((8, 11, 2), True)
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        msg = f"output folder {out} cannot be created ({exc.strerror})"
        raise ValueError(msg) from exc
    try:  # a probe file: os.access says yes for root even on read-only mounts
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        msg = f"output folder {out} is not writable ({exc.strerror})"
        raise ValueError(msg) from exc
    points, origin, step = displacement_grid(bounds, spacing)
    if points.shape[-1] != 2:
        msg = "bounds must be 2D (xmin, xmax, ymin, ymax) for a section registration"
        raise ValueError(msg)
    flat = points.reshape(-1, 2)
    warped = np.asarray(registration.warp(flat), dtype=np.float64)[:, :2]
    if warped.shape != flat.shape or not np.all(np.isfinite(warped)):
        msg = "registration.warp returned a wrong shape or non-finite values on the grid"
        raise ValueError(msg)
    displacement = (warped - flat).reshape(points.shape)
    b = np.asarray(bounds, dtype=np.float64).reshape(-1)
    center = (b[0::2] + b[1::2]) / 2.0

    rigid, field = out / "rigid.tfm", out / "displacement.mha"
    tmp = out / f".{rigid.name}.partial"
    try:
        write_itk_transform(
            tmp,
            registration.rigid.matrix,
            dimension=dimension,
            z=z,
            center=center,
            from_ras=from_ras,
        )
        os.replace(tmp, rigid)
    finally:
        tmp.unlink(missing_ok=True)
    write_displacement_field(field, displacement, origin, step, from_ras=from_ras)
    return {"rigid": rigid, "displacement": field}
