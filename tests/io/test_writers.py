"""Writing an alignment back: a .jser copy with a new named alignment, a RECONSTRUCT copy with new
transforms; read back equal to what was asked, the rest untouched, the user's files never written."""

from __future__ import annotations

import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sectiontps.io import (
    SeriesWarning,
    read_pyreconstruct,
    read_reconstruct_series,
    write_pyreconstruct,
    write_reconstruct_series,
)

from .jser_files import demo_series, file_mapping, write
from .test_reconstruct_io import _section, _write


def _affine(rng, scale=(0.5, 2.0), shift=5.0):
    angle = rng.uniform(-np.pi, np.pi)
    s = rng.uniform(*scale)
    m = np.eye(3)
    m[:2, :2] = s * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    m[:2, :2] += rng.normal(0, 0.1, (2, 2))
    m[:2, 2] = rng.normal(0, shift, 2)
    return m


def _read_quiet(reader, path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SeriesWarning)
        return reader(path, **kw)


def _without(data, name):
    """The JSON with alignment ``name`` removed from every section, whatever the layout."""
    data = json.loads(json.dumps(data))
    sections = (
        data["sections"] if "sections" in data else {k: v for k, v in data.items() if not k.endswith(".ser")}
    )
    for sec in sections.values() if isinstance(sections, dict) else sections:
        if sec is not None:
            sec["tforms"].pop(name, None)
    return data


# ---------------------------------------------------------------- .jser


@pytest.mark.parametrize("layout", ["sections", "files"])
def test_jser_copy_gains_one_alignment_and_keeps_the_rest(tmp_path, layout):
    data = demo_series()
    if layout == "files":
        data = file_mapping(data, "demo")
    src = write(tmp_path / "demo.jser", data)
    before = src.read_bytes()
    rng = np.random.default_rng(1)
    new = {k: _affine(rng) for k in range(4)}
    out = write_pyreconstruct(src, tmp_path / "out" / "demo.jser", new)
    assert out == tmp_path / "out" / "demo.jser"
    assert src.read_bytes() == before
    written = json.loads(out.read_text())
    assert list(written) == list(data)  # the layout and the key order
    assert _without(written, "sectiontps") == data
    copy = read_pyreconstruct(out)
    assert copy.alignment == "default"  # the current alignment is kept
    assert copy.alignment_names() == ["default", "manual", "sectiontps"]
    mine = copy.with_alignment("sectiontps")
    original = read_pyreconstruct(src)
    for s, t, o in zip(copy, mine, original, strict=True):
        np.testing.assert_allclose(t.transform, new[s.index], rtol=0, atol=1e-15)
        for name in ("default", "manual"):
            np.testing.assert_array_equal(s.alignments[name], o.alignments[name])
        for u, v in zip(t.transformed_traces(), o.traces, strict=True):
            np.testing.assert_allclose(u.points, v.points @ new[s.index][:2, :2].T + new[s.index][:2, 2])


def test_jser_options(tmp_path):
    src = write(tmp_path / "demo.jser", demo_series(2))
    eye = {0: np.eye(3), 1: np.eye(3)}
    out = write_pyreconstruct(src, tmp_path / "a.jser", eye, name="mine", current=True)
    copy = read_pyreconstruct(out)
    assert copy.alignment == "mine"
    assert copy.alignment_names() == ["default", "manual", "mine"]
    with pytest.raises(ValueError, match=r"section\(s\) \[0, 1\] already have an alignment 'manual'"):
        write_pyreconstruct(src, tmp_path / "b.jser", eye, name="manual")
    write_pyreconstruct(src, tmp_path / "b.jser", eye, name="manual", replace=True)
    assert np.array_equal(
        read_pyreconstruct(tmp_path / "b.jser", alignment="manual").sections[1].transform, np.eye(3)
    )
    # an existing folder as output: the copy takes the source's name
    (tmp_path / "folder").mkdir()
    assert write_pyreconstruct(src, tmp_path / "folder", eye) == tmp_path / "folder" / "demo.jser"


def test_jser_public_series(datasets, tmp_path):
    for name in ("shapes1", "shapes2"):
        src = datasets / "pyreconstruct" / f"{name}.jser"
        if not src.exists():
            pytest.skip(f"dataset file {src} is not present")
        series = _read_quiet(read_pyreconstruct, src)
        rng = np.random.default_rng(2)
        new = {s.index: _affine(rng) for s in series}
        out = write_pyreconstruct(src, tmp_path / f"{name}.jser", new)
        assert _without(json.loads(out.read_text()), "sectiontps") == json.loads(src.read_text())
        mine = _read_quiet(read_pyreconstruct, out, alignment="sectiontps")
        for s in mine:
            np.testing.assert_allclose(s.transform, new[s.index], rtol=0, atol=1e-15)


def test_jser_refuses_to_write_the_source(tmp_path):
    src = write(tmp_path / "demo.jser", demo_series(2))
    eye = {0: np.eye(3), 1: np.eye(3)}
    before = src.read_bytes()
    for target in (src, tmp_path, tmp_path / "." / "demo.jser"):
        with pytest.raises(ValueError, match=r"refusing to overwrite the source series"):
            write_pyreconstruct(src, target, eye)
    os.symlink(src, tmp_path / "link.jser")
    with pytest.raises(ValueError, match=r"refusing to overwrite the source series"):
        write_pyreconstruct(src, tmp_path / "link.jser", eye)
    os.link(src, tmp_path / "hard.jser")
    with pytest.raises(ValueError, match=r"refusing to overwrite the source series"):
        write_pyreconstruct(src, tmp_path / "hard.jser", eye)
    with pytest.raises(ValueError, match=r"inside PyReconstruct's working folder .*\.demo"):
        write_pyreconstruct(src, tmp_path / ".demo" / "copy.jser", eye)
    assert src.read_bytes() == before


@pytest.mark.parametrize(
    ("transforms", "pattern"),
    [
        ({0: np.eye(3)}, r"no transform given for section\(s\) \[1\]"),
        (
            {0: np.eye(3), 1: np.eye(3), 5: np.eye(3)},
            r"transforms given for section\(s\) the series does not ",
        ),
        ({0: np.eye(3), 1: np.diag([1.0, 0.0, 1.0])}, r"section 1: transform .* is singular"),
        ({0: np.eye(3), 1: np.ones((3, 3))}, r"section 1: transform is not affine"),
        ({0: np.eye(3), 1: np.eye(2)}, r"section 1: transform must be a finite \(3, 3\) matrix"),
        ({0: np.eye(3), 1: np.full((3, 3), np.nan)}, r"section 1: transform must be a finite"),
        ({0: np.eye(3), "1": np.eye(3)}, r"transforms keys must be section numbers, got '1'"),
        ([np.eye(3)], r"transforms must map section numbers to \(3, 3\) matrices, got list"),
    ],
)
def test_jser_bad_transforms(tmp_path, transforms, pattern):
    src = write(tmp_path / "demo.jser", demo_series(2))
    with pytest.raises(ValueError, match=r"demo\.jser: " + pattern):
        write_pyreconstruct(src, tmp_path / "out.jser", transforms)
    assert not (tmp_path / "out.jser").exists()


def test_jser_bad_name_and_bad_source(tmp_path):
    src = write(tmp_path / "demo.jser", demo_series(1))
    for name in ("", "no-alignment", 3):
        with pytest.raises(ValueError, match="the alignment name must be a non-empty string"):
            write_pyreconstruct(src, tmp_path / "out.jser", {0: np.eye(3)}, name=name)
    bad = write(tmp_path / "bad.jser", {"what": 1})
    with pytest.raises(ValueError, match=r"bad\.jser: top level: neither PyReconstruct layout"):
        write_pyreconstruct(bad, tmp_path / "out.jser", {0: np.eye(3)})


def test_jser_copies_long_integers_it_does_not_use(tmp_path):
    data = demo_series(1)
    data["series"]["huge"] = "BIG"
    src = tmp_path / "demo.jser"
    src.write_text(json.dumps(data).replace('"BIG"', "7" * 500))
    out = write_pyreconstruct(src, tmp_path / "out.jser", {0: np.eye(3)})
    assert json.loads(out.read_text())["series"]["huge"] == int("7" * 500)


# ---------------------------------------------------------------- RECONSTRUCT


def _check_reconstruct_copy(original, copy, new):
    for o, c in zip(original, copy, strict=True):
        assert o.index == c.index
        assert c.z == o.z
        m = new.get(o.index)
        if m is None:
            np.testing.assert_array_equal(c.transform, o.transform)
            continue
        np.testing.assert_allclose(c.transform, m, rtol=0, atol=1e-9)
        assert c.polynomial is None
        for u, v in zip(o.traces, c.traces, strict=True):
            assert (u.name, u.closed) == (v.name, v.closed)
            np.testing.assert_allclose(v.points, u.points, rtol=0, atol=1e-9)
        for u, v in zip(o.traces, c.transformed_traces(), strict=True):
            np.testing.assert_allclose(v.points, u.points @ m[:2, :2].T + m[:2, 2], rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "rel",
    ["reconstruct-cube/Cube_Ideal.ser", "reconstruct-cube/Cube_Slices.ser", "mystery-object/mystery2.ser"],
)
def test_reconstruct_public_series_round_trip(datasets, tmp_path, rel):
    src = datasets / rel
    if not src.exists():
        pytest.skip(f"dataset file {src} is not present")
    original = _read_quiet(read_reconstruct_series, src)
    rng = np.random.default_rng(3)
    new = {s.index: _affine(rng) for s in original}
    ser = write_reconstruct_series(src, tmp_path / "copy", new)
    assert ser == tmp_path / "copy" / src.name
    assert ser.read_bytes() == src.read_bytes()
    _check_reconstruct_copy(original, _read_quiet(read_reconstruct_series, ser), new)


def test_reconstruct_untouched_sections_are_byte_copies(datasets, tmp_path):
    src = datasets / "reconstruct-cube" / "Cube_Ideal.ser"
    if not src.exists():
        pytest.skip(f"dataset file {src} is not present")
    m = np.array([[0.9, -0.1, 0.3], [0.1, 0.9, -0.2], [0, 0, 1]])
    ser = write_reconstruct_series(src, tmp_path / "copy", {3: m, 15: m})
    for k in range(1, 17):
        same = (ser.parent / f"Cube_Ideal.{k}").read_bytes() == (src.parent / f"Cube_Ideal.{k}").read_bytes()
        assert same == (k not in (3, 15)), k
    # section 15 has a keystone image polynomial (dim 6): its trace is rewritten in the new frame
    text = (ser.parent / "Cube_Ideal.15").read_text()
    assert text.count('dim="0"') == 1
    assert text.count('dim="3"') == 1
    _check_reconstruct_copy(
        _read_quiet(read_reconstruct_series, src), _read_quiet(read_reconstruct_series, ser), {3: m, 15: m}
    )


def test_reconstruct_quadratic_contour_transform_is_composed_exactly(tmp_path):
    """Affine image transform, quadratic contour transform: the contour transform is composed with
    the change of frame (dim 6), the stored points are untouched."""
    image = 'dim="3" xcoef="0.5 2 0.1 0 0 0" ycoef="-1 -0.1 2 0 0 0"'
    contour = 'dim="6" xcoef="0.1 1.1 0.05 0.1 0.02 -0.03" ycoef="-0.2 0.03 0.9 -0.05 0.01 0.04"'
    points = "0.2 0.3, 0.8 0.25, 0.5 0.9, 0.3 0.6,"
    (tmp_path / "in").mkdir()
    sections = {
        1: _section(1, image=image, contour=contour, points=points),
        2: _section(2, image=image, points=points),
    }
    src = _write(tmp_path / "in", sections)
    m = np.array([[0.0, -1.5, 3.0], [1.5, 0.0, -1.0], [0, 0, 1]])
    ser = write_reconstruct_series(src, tmp_path / "out", {1: m, 2: m})
    text = (ser.parent / "s.1").read_text()
    assert f'points="{points}"' in text
    assert text.count('dim="6"') == 1
    assert text.count('dim="3"') == 1
    assert 'dim="3"' in (ser.parent / "s.2").read_text()
    _check_reconstruct_copy(read_reconstruct_series(src), read_reconstruct_series(ser), {1: m, 2: m})


def test_reconstruct_refuses_the_source_folder(tmp_path):
    (tmp_path / "in").mkdir()
    src = _write(tmp_path / "in", {1: _section(1)})
    before = {p.name: p.read_bytes() for p in src.parent.iterdir()}
    for target in (tmp_path / "in", tmp_path / "in" / "sub", tmp_path / "in" / "sub" / "deeper"):
        with pytest.raises(ValueError, match=r"refusing to write the copy into the source series folder"):
            write_reconstruct_series(src, target, {1: np.eye(3)})
    os.symlink(tmp_path / "in", tmp_path / "alias")
    with pytest.raises(ValueError, match=r"refusing to write the copy into the source series folder"):
        write_reconstruct_series(src, tmp_path / "alias", {1: np.eye(3)})
    assert {p.name: p.read_bytes() for p in src.parent.iterdir()} == before


def test_reconstruct_bad_requests(tmp_path):
    (tmp_path / "in").mkdir()
    src = _write(tmp_path / "in", {1: _section(1), 2: _section(2)})
    with pytest.raises(
        ValueError, match=r"s\.ser: transforms given for section\(s\) the series does not have: \[7\]"
    ):
        write_reconstruct_series(src, tmp_path / "out", {7: np.eye(3)})
    with pytest.raises(ValueError, match=r"section 1: transform .* is singular"):
        write_reconstruct_series(src, tmp_path / "out", {1: np.zeros((3, 3)) + np.diag([0, 0, 1])})
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "s.9").write_text(_section(9))
    with pytest.raises(
        ValueError, match=r"out: holds section files of 's' that the copy would not replace \(s\.9\)"
    ):
        write_reconstruct_series(src, tmp_path / "out", {1: np.eye(3)})
    os.remove(tmp_path / "out" / "s.9")
    # files the copy replaces are fine (a second run into the same folder)
    write_reconstruct_series(src, tmp_path / "out", {1: np.eye(3)})
    ser = write_reconstruct_series(src, tmp_path / "out", {2: np.diag([2.0, 2.0, 1.0])})
    np.testing.assert_allclose(read_reconstruct_series(ser).section(2).transform, np.diag([2.0, 2.0, 1.0]))


def test_reconstruct_section_without_image(tmp_path):
    (tmp_path / "in").mkdir()
    text = _section(1)
    start, end = text.index("<Transform"), text.index("</Transform>") + len("</Transform>")
    src = _write(tmp_path / "in", {1: text[:start] + text[end:]})
    ser = write_reconstruct_series(src, tmp_path / "same", {1: np.eye(3)})
    assert (ser.parent / "s.1").read_bytes() == (src.parent / "s.1").read_bytes()
    with pytest.raises(ValueError, match=r"s\.1: the section has no <Image>"):
        write_reconstruct_series(src, tmp_path / "out", {1: np.diag([2.0, 1.0, 1.0])})


# ---------------------------------------------------------------- properties

_angles = st.floats(-np.pi, np.pi)
_scales = st.floats(0.2, 5.0)
_shears = st.floats(-0.5, 0.5)
_shifts = st.floats(-1e3, 1e3)


@st.composite
def affines(draw):
    a, s1, s2, sh = draw(_angles), draw(_scales), draw(_scales), draw(_shears)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = np.eye(3)
    m[:2, :2] = rot @ np.array([[s1, sh], [0.0, s2]])
    m[:2, 2] = draw(_shifts), draw(_shifts)
    return m


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(matrices=st.lists(affines(), min_size=4, max_size=4), layout=st.sampled_from(["sections", "files"]))
def test_jser_round_trips_any_affine_alignment(tmp_path, matrices, layout):
    data = demo_series()
    if layout == "files":
        data = file_mapping(data, "demo")
    src = write(tmp_path / "prop.jser", data)
    new = dict(enumerate(matrices))
    out = write_pyreconstruct(src, tmp_path / "prop_out.jser", new, name="p")
    for s in read_pyreconstruct(out, alignment="p"):
        np.testing.assert_allclose(s.transform, new[s.index], rtol=0, atol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(before=affines(), after=affines(), quadratic=st.booleans())
def test_reconstruct_round_trips_any_affine_alignment(tmp_path, before, after, quadratic):
    """Whatever the stored image transform (affine or quadratic), the copy reads back with the asked
    transform and the same image-frame traces, to 1e-9."""
    inv = np.linalg.inv(before).tolist()
    quad = " 0.01 -0.02 0.015" if quadratic else " 0 0 0"
    image = (
        f'dim="6" xcoef="{inv[0][2]!r} {inv[0][0]!r} {inv[0][1]!r}{quad}" '
        f'ycoef="{inv[1][2]!r} {inv[1][0]!r} {inv[1][1]!r}{quad}"'
    )
    folder = tmp_path / "prop_in"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    src = _write(folder, {1: _section(1, image=image, points="0.2 0.3, 0.8 0.25, 0.5 0.9,")})
    try:
        original = read_reconstruct_series(src)
    except ValueError:  # a quadratic that folds over the trace: not a series anyone stores
        assume(False)
    ser = write_reconstruct_series(src, tmp_path / "prop_out", {1: after})
    _check_reconstruct_copy(original, read_reconstruct_series(ser), {1: after})


@st.composite
def corrections(draw):
    """What refine changes of a stored alignment: any turn, a scale and shear near 1, a shift within
    the image (1 wide here). Far outside it a quadratic is not one-to-one, and RECONSTRUCT's inverse
    (Newton's, ours too) cannot tell its branches apart: the writer refuses that copy (tested above)."""
    a, s, sh = draw(_angles), draw(st.floats(0.8, 1.25)), draw(st.floats(-0.05, 0.05))
    m = np.eye(3)
    m[:2, :2] = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ [[1.0, sh], [0.0, 1.0]]
    m[:2, 2] = draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5))
    return m


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(before=affines(), after=corrections(), quadratic=st.booleans(), contour_quadratic=st.booleans())
def test_a_correction_after_the_stored_transform_keeps_a_polynomial_exactly(
        tmp_path, before, after, quadratic, contour_quadratic):
    """``frame="stored"`` (what ``--alignment refine`` writes): the correction is applied after the
    stored transform, a quadratic one included, exactly: the traces keep their image-frame points and
    land at the correction of where the stored alignment put them, to 1e-9; the polynomial stays one.
    The stored transform keeps the section near its image (shift within it), where a keystone's
    quadratic is one-to-one, as RECONSTRUCT's are."""
    before = before.copy()
    before[:2, 2] /= 1e3
    inv = np.linalg.inv(before).tolist()
    quad = " 0.01 -0.02 0.015" if quadratic else " 0 0 0"
    image = (
        f'dim="6" xcoef="{inv[0][2]!r} {inv[0][0]!r} {inv[0][1]!r}{quad}" '
        f'ycoef="{inv[1][2]!r} {inv[1][0]!r} {inv[1][1]!r}{quad}"'
    )
    contour = ('dim="6" xcoef="0.1 1.1 0.05 0.1 0.02 -0.03" ycoef="-0.2 0.03 0.9 -0.05 0.01 0.04"'
               if contour_quadratic else 'dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0"')
    folder = tmp_path / "stored_in"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    src = _write(folder, {1: _section(1, image=image, contour=contour, points="0.2 0.3, 0.8 0.25, 0.5 0.9,")})
    try:
        original = read_reconstruct_series(src)
    except ValueError:  # a quadratic that folds over the trace: not a series anyone stores
        assume(False)
    ser = write_reconstruct_series(src, tmp_path / "stored_out", {1: after}, frame="stored")
    o, c = original.sections[0], read_reconstruct_series(ser).sections[0]
    assert (c.polynomial is not None) == quadratic
    scale = max(1.0, float(np.abs(after @ o.transform).max()))
    np.testing.assert_allclose(c.transform, after @ o.transform, rtol=0, atol=1e-9 * scale)
    for u, v, w in zip(o.traces, c.traces, c.transformed_traces(), strict=True):
        np.testing.assert_allclose(v.points, u.points, rtol=0, atol=1e-9)
        placed = o.to_section(u.points) @ after[:2, :2].T + after[:2, 2]
        np.testing.assert_allclose(w.points, placed, rtol=0, atol=1e-9 * scale)


def test_refine_writes_back_a_keystone_section_exactly(tmp_path, sectiontps_cli):
    """``sectiontps reconstruct SERIES --alignment refine -o OUT`` on a series with a quadratic
    (dim 6) section: the copy keeps the polynomial, and its traces read back where aligned.vtm has
    them (the affine alone would be 1e-2 off on this keystone)."""
    import pyvista as pv

    folder = tmp_path / "keystone"
    folder.mkdir()
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    sections = {}
    for k in range(1, 6):
        r = 0.5 + 0.1 * np.cos(3 * t + 0.2 * k)
        blob = np.column_stack([0.8 * np.cos(t + 0.05 * k), 0.4 * np.sin(t)]) * 0.3 + (0.6, 0.1)
        traces = {"shaft": np.column_stack([r * np.cos(t), r * np.sin(t)]), "blob": blob}
        quad = " 0.004 0.006 -0.003" if k == 3 else " 0 0 0"
        a = np.radians(2.0 * k)
        c, s = float(np.cos(a)), float(np.sin(a))
        image = (f'dim="{6 if k == 3 else 3}" xcoef="{0.01 * k!r} {c!r} {-s!r}{quad}" '
                 f'ycoef="{-0.02 * k!r} {s!r} {c!r}{quad}"')
        body = "".join(
            '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">'
            f'<Contour name="{name}" closed="true" points="'
            + "".join(f"{x!r} {y!r}, " for x, y in pts.tolist()) + '"/></Transform>'
            for name, pts in traces.items())
        sections[k] = _section(k, image=image).split("<Transform dim=\"0\"")[0] + body + "</Section>"
    src = _write(folder, sections)
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", src, "--alignment", "refine", "-o", out, "--jobs", "1", "--no-png")
    assert done.returncode == 0, done.stderr[-2000:]
    copy = _read_quiet(read_reconstruct_series, out / "series" / src.name)
    assert copy.section(3).polynomial is not None
    aligned = pv.read(out / "aligned.vtm")
    for k in range(aligned.n_blocks):
        block = aligned[k]
        section = copy.section(int(np.asarray(block.field_data["SectionIndex"])[0]))
        placed = np.vstack([t.points for t in section.transformed_traces()])
        np.testing.assert_allclose(placed, np.asarray(block.points)[:, :2], rtol=0, atol=1e-9)


def test_writers_are_exported():
    import sectiontps.io as io

    assert {"write_pyreconstruct", "write_reconstruct_series"} <= set(io.__all__)
    assert Path(io.writers.__file__).name == "writers.py"


def test_reconstruct_copy_that_would_not_read_is_refused_before_writing(tmp_path):
    """A transform whose inverse RECONSTRUCT's rules call singular (scale 1e7): nothing is written."""
    (tmp_path / "in").mkdir()
    src = _write(tmp_path / "in", {1: _section(1)})
    with pytest.raises(
        ValueError,
        match=r"s\.1: section 1: the new transform gives a section file that does "
        r"not read: .* is singular",
    ):
        write_reconstruct_series(src, tmp_path / "out", {1: np.diag([1e7, 1e7, 1.0])})
    assert not (tmp_path / "out").exists()
