"""RECONSTRUCT series folders: which files are sections, numbering, links, and every transform dim."""

from __future__ import annotations

import os
import time
import tracemalloc

import numpy as np
import pytest

from sectiontps.io import SeriesWarning, read_reconstruct_series

from .test_reconstruct_io import _section, _write


def _nform(dim, a, b, x, y):
    """RECONSTRUCT's Nform::X and Nform::Y (nform.cpp), case by case."""
    if dim == 1:
        return a[0] + x, b[0] + y
    if dim == 2:
        return a[0] + a[1] * x, b[0] + b[1] * y
    if dim == 3:
        return a[0] + a[1] * x + a[2] * y, b[0] + b[1] * x + b[2] * y
    if dim == 4:
        return (a[0] + (a[1] + a[3] * y) * x + a[2] * y, b[0] + (b[1] + b[3] * y) * x + b[2] * y)
    if dim == 5:
        return (
            a[0] + (a[1] + a[3] * y + a[4] * x) * x + a[2] * y,
            b[0] + (b[1] + b[3] * y + b[4] * x) * x + b[2] * y,
        )
    if dim == 6:
        return (
            a[0] + (a[1] + a[3] * y + a[4] * x) * x + (a[2] + a[5] * y) * y,
            b[0] + (b[1] + b[3] * y + b[4] * x) * x + (b[2] + b[5] * y) * y,
        )
    return x, y


@pytest.mark.parametrize("dim", range(7))
def test_every_dim_maps_as_nform(tmp_path, dim):
    """Image-frame points are Nform(section points) for the image transform of every dim, and
    Section.to_section undoes it exactly (to 1e-12)."""
    a = [0.3, 1.1, 0.2, 0.04, -0.03, 0.02]
    b = [-0.2, -0.15, 0.9, 0.03, 0.02, -0.04]
    image = f'dim="{dim}" xcoef="{" ".join(map(str, a))}" ycoef="{" ".join(map(str, b))}"'
    section_pts = np.array([[0.2, 0.3], [0.8, 0.25], [0.5, 0.9], [0.1, 0.7]])
    points = ", ".join(f"{x} {y}" for x, y in section_pts) + ","
    s = read_reconstruct_series(_write(tmp_path, {1: _section(1, image=image, points=points)})).sections[0]
    expected = np.column_stack(_nform(dim, a, b, section_pts[:, 0], section_pts[:, 1]))
    np.testing.assert_allclose(s.traces[0].points, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.transformed_traces()[0].points, section_pts, rtol=0, atol=1e-12)
    assert (s.polynomial is not None) == (dim >= 4)


def test_files_that_are_not_sections_are_skipped_and_named(tmp_path):
    ser = _write(tmp_path, {1: _section(1), 2: _section(2)})
    for name in ("s.1x", "s.one", "s.x.123", "s.ser~", "s.2.bak"):
        (tmp_path / name).write_text("not a section")
    (tmp_path / "s.7").mkdir()
    (tmp_path / "other.3").write_text("another series")
    with pytest.warns(
        SeriesWarning,
        match=r"s\.ser: skipped 6 file\(s\) beside the series that are not section files \(s\.N\): "
        r"s\.1x, s\.2\.bak, s\.7, s\.one, s\.ser~, s\.x\.123",
    ):
        series = read_reconstruct_series(ser)
    assert [s.index for s in series] == [1, 2]


@pytest.mark.parametrize("other", ["s.03", "s.\u0663", "s.003"])
def test_two_files_giving_one_section_number(tmp_path, other):
    ser = _write(tmp_path, {3: _section(3)})
    (tmp_path / other).write_text(_section(3))
    first, second = sorted(["s.3", other])
    with pytest.raises(
        ValueError, match=rf"s\.ser: section files '{first}' and '{second}' both give section 3"
    ):
        read_reconstruct_series(ser)


def test_symlinks_out_of_the_folder_are_refused(tmp_path):
    inside = tmp_path / "series"
    inside.mkdir()
    ser = _write(inside, {1: _section(1)})
    elsewhere = tmp_path / "elsewhere.2"
    elsewhere.write_text(_section(2))
    os.symlink(elsewhere, inside / "s.2")
    with pytest.raises(
        ValueError, match=r"s\.2: section file is a symbolic link to .*elsewhere\.2, outside the series"
    ):
        read_reconstruct_series(ser)
    os.remove(inside / "s.2")
    (inside / "copy_of_2").write_text(_section(2))
    os.symlink("copy_of_2", inside / "s.2")  # a link within the folder is fine
    assert [s.index for s in read_reconstruct_series(ser)] == [1, 2]


def test_a_stray_huge_section_number_is_counted_not_listed(tmp_path):
    ser = _write(tmp_path, {1: _section(1), 2: _section(2), 4: _section(4)})
    (tmp_path / "s.99999999999").write_text(_section(99999999999))
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.warns(
        SeriesWarning,
        match=r"missing from the numbering: s\.3, s\.5, s\.6, s\.7, s\.8, s\.9, s\.10, s\.11, s\.12, "
        r"s\.13, \.\.\. \(99999999995 in all\)",
    ):
        series = read_reconstruct_series(ser)
    elapsed = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert [s.index for s in series] == [1, 2, 4, 99999999999]
    assert elapsed < 5
    assert peak < 50e6


def test_windows_code_page_names_are_read_and_copied(tmp_path):
    """RECONSTRUCT on Windows writes names in the system code page, undeclared."""
    from sectiontps.io import write_reconstruct_series

    (tmp_path / "in").mkdir()
    text = _section(1, name="caf\u00e9 \u00b5m", image='dim="3" xcoef="0.5 2 0 0 0 0" ycoef="-1 0 2 0 0 0"')
    ser = _write(tmp_path / "in", {1: "x"})
    (tmp_path / "in" / "s.1").write_bytes(text.encode("cp1252"))
    with pytest.warns(SeriesWarning, match=r"s\.1: not UTF-8 and no encoding declared; read as Windows-1252"):
        series = read_reconstruct_series(ser)
    assert series.trace_names() == ["caf\u00e9 \u00b5m"]
    m = np.array([[0.0, -1.0, 2.0], [1.0, 0.0, 0.0], [0, 0, 1]])
    with pytest.warns(SeriesWarning, match="Windows-1252"):
        copy = read_reconstruct_series(write_reconstruct_series(ser, tmp_path / "out", {1: m}))
    np.testing.assert_allclose(copy.sections[0].transform, m, atol=1e-12)
    np.testing.assert_allclose(copy.sections[0].traces[0].points, series.sections[0].traces[0].points)
    assert copy.trace_names() == series.trace_names()
    # bytes that are not UTF-8 in a file that declares UTF-8 are malformed XML, not guessed
    declared = text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="UTF-8"?>')
    assert declared != text
    (tmp_path / "in" / "s.1").write_bytes(declared.encode("cp1252"))
    with pytest.raises(ValueError, match=r"s\.1: malformed XML at line \d+"):
        read_reconstruct_series(ser)
