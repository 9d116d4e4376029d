"""RECONSTRUCT XML series: the public cube pair and mystery object, and bad files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from sectiontps.io import SeriesWarning, read_reconstruct_series

PIXEL = 0.00254  # the cube images' mag: series units per pixel


def _file(root, rel):
    path = root / rel
    if not path.exists():
        pytest.skip(f"dataset file {path} is not present")
    return path


@pytest.fixture(scope="module")
def cube(datasets):
    ideal = read_reconstruct_series(_file(datasets, "reconstruct-cube/Cube_Ideal.ser"))
    slices = read_reconstruct_series(_file(datasets, "reconstruct-cube/Cube_Slices.ser"))
    return ideal, slices


def test_cube_series_structure(cube):
    ideal, slices = cube
    assert [s.index for s in ideal] == list(range(1, 17))
    assert [s.index for s in slices] == list(range(1, 17))
    assert ideal.trace_names() == ["IdealCube"]
    assert all(len(s.traces) == 1 and s.traces[0].closed for s in ideal)
    # The Slices series holds only image domains (not traces) and transforms.
    assert slices.trace_names() == []
    assert all(s.domain is not None and s.domain.shape == (4, 2) for s in slices)
    # domain1 is stored in pixels (0..399) and scaled by mag into the image frame.
    np.testing.assert_allclose(slices.sections[0].domain.max(axis=0), [399 * PIXEL] * 2)
    # z is RECONSTRUCT's cumulative thickness (0.05 per section, top of section).
    np.testing.assert_allclose([s.z for s in ideal], 0.05 * np.arange(1, 17))
    assert all(s.thickness == 0.05 for s in ideal)


def test_cube_ideal_traces_are_one_cube_in_the_section_frame(cube):
    """The alignment maps every section's cube onto the same square.

    In the image frame the cube is shifted (sections 3, 5), scaled (7, 9) or
    rotated by +-30 degrees (11, 13); applying each section's stored
    transform puts all of them on section 1's square within 2 px. Section
    15 carries a keystone polynomial (dim 6): there the image-frame trace is
    the square and the stored polynomial bends it, so it is checked
    separately below.
    """
    ideal, _ = cube
    ref = ideal.sections[0].transformed_traces()[0].points
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    moved = {3, 5, 7, 9, 11, 13}
    for s in ideal:
        if s.index == 15:
            continue
        aligned = s.transformed_traces()[0].points
        np.testing.assert_allclose(aligned.min(axis=0), lo, atol=2 * PIXEL)
        np.testing.assert_allclose(aligned.max(axis=0), hi, atol=2 * PIXEL)
        raw = s.traces[0].points
        far = max(np.abs(raw.min(axis=0) - lo).max(), np.abs(raw.max(axis=0) - hi).max())
        assert (far > 25 * PIXEL) == (s.index in moved), s.index


def test_cube_keystone_section_is_polynomial_and_exact(cube):
    ideal, _ = cube
    s = ideal.section(15)
    assert s.polynomial is not None
    assert not s.polynomial.is_affine
    raw = s.traces[0].points
    aligned = s.to_section(raw)
    # Exact round trip through the Newton inverse of the stored polynomial.
    np.testing.assert_allclose(s.to_image(aligned), raw, atol=1e-12)
    # The stored section-frame trace is what the file holds (identity contour
    # transform), read straight from the XML.
    text = Path(s.source).read_text()
    block = text[text.index('name="IdealCube"') :]
    stored = np.array(
        [
            [float(v) for v in pair.split()]
            for pair in re.search(r'points="([^"]*)"', block).group(1).split(",")
            if pair.strip()
        ]
    )
    np.testing.assert_allclose(aligned, stored, atol=1e-12)
    # The affine summary (least-squares fit over the image domain) misses the
    # keystone term (x y coefficient ~0.1): 2.4 px off on this trace.
    approx = raw @ s.transform[:2, :2].T + s.transform[:2, 2]
    assert 1 * PIXEL < np.abs(approx - aligned).max() < 4 * PIXEL


def test_cube_slices_transforms_reproduce_the_ideal_ones(cube):
    """Ground truth: the Slices series' transforms were estimated by aligning
    the same images; applied to the Ideal image-frame traces they give the
    Ideal section-frame traces within 2.5 px (measured max 2.28 px, section
    9), and exactly where the two files store the same transform."""
    ideal, slices = cube
    worst = 0.0
    for a, b in zip(ideal, slices, strict=True):
        raw = a.traces[0].points
        err = np.abs(b.to_section(raw) - a.transformed_traces()[0].points).max()
        if a.index in (3, 5, 7, 9):
            worst = max(worst, err)
        else:
            assert err < 1e-12, a.index
    assert 0 < worst < 2.5 * PIXEL


def test_mystery_object_reads_and_flags_its_two_point_trace(datasets):
    path = _file(datasets, "mystery-object/mystery2.ser")
    with pytest.warns(
        SeriesWarning,
        match=r"section 19 \(mystery2\.19\): trace 'Mystery_Object_2' \(line \d+\) "
        r"has 2 point\(s\)",
    ):
        series = read_reconstruct_series(path)
    assert len(series) == 41
    assert series.trace_names() == ["Mystery_Object_2"]
    assert sum(len(s.traces) for s in series) == 46  # 47 stored, one with 2 points dropped
    assert all(len(t.points) >= 3 for s in series for t in s.traces)
    np.testing.assert_allclose(series.sections[-1].z, 41 * 0.05)
    # No section with a trace is left without one except where all were dropped.
    assert all(s.traces for s in series)


# ---------------------------------------------------------------- synthetic files

SER = '<?xml version="1.0"?>\n<Series index="1" zMidSection="{mid}">\n</Series>\n'
IDENTITY = 'dim="0" xcoef=" 0 1 0 0 0 0" ycoef=" 0 0 1 0 0 0"'


def _section(
    index,
    thickness=0.05,
    image='dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0"',
    contour=IDENTITY,
    points="0 0, 1 0, 1 1, 0 1,",
    name="cell",
    closed="true",
):
    return (
        '<?xml version="1.0"?>\n'
        f'<Section index="{index}" thickness="{thickness}" alignLocked="false">\n'
        f"<Transform {image}>\n"
        '<Image mag="0.01" contrast="1" brightness="0" src="img.jpg" />\n'
        '<Contour name="domain1" closed="true" points="0 0, 100 0, 100 100, 0 100," />\n'
        "</Transform>\n"
        f"<Transform {contour}>\n"
        f'<Contour name="{name}" hidden="false" closed="{closed}" points="{points}" />\n'
        "</Transform>\n"
        "</Section>\n"
    )


def _write(tmp_path, sections, mid="false", name="s"):
    (tmp_path / f"{name}.ser").write_text(SER.format(mid=mid))
    for i, text in sections.items():
        (tmp_path / f"{name}.{i}").write_text(text)
    return tmp_path / f"{name}.ser"


def test_affine_image_transform_direction(tmp_path):
    """A trace drawn at section coordinates s is stored as s (identity contour
    transform); the image polynomial P maps section -> image, so the trace's
    image-frame points are P(s) and Section.transform is P^-1."""
    image = 'dim="3" xcoef="0.5 2 0 0 0 0" ycoef="-1 0 2 0 0 0"'
    ser = _write(tmp_path, {1: _section(1, image=image)})
    s = read_reconstruct_series(ser).sections[0]
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    np.testing.assert_allclose(s.traces[0].points, square * 2 + [0.5, -1])
    np.testing.assert_allclose(s.transformed_traces()[0].points, square, atol=1e-15)
    np.testing.assert_allclose(s.transform @ [0.5, -1, 1], [0, 0, 1], atol=1e-15)
    assert s.polynomial is None


def test_contour_under_its_own_transform(tmp_path):
    """A contour stored under a translated transform: section = P_c^-1(stored)."""
    contour = 'dim="1" xcoef="10 1 0 0 0 0" ycoef="20 0 1 0 0 0"'
    ser = _write(tmp_path, {1: _section(1, contour=contour)})
    s = read_reconstruct_series(ser).sections[0]
    np.testing.assert_allclose(s.transformed_traces()[0].points[0], [-10, -20])


def test_dim_rules_follow_nform(tmp_path):
    """dim limits which coefficients count (RECONSTRUCT ignores the rest);
    dim 2 scales y by ycoef[1] as Nform::Y does."""
    image2 = 'dim="2" xcoef="1 3 7 7 7 7" ycoef="2 4 9 9 9 9"'
    image1 = 'dim="1" xcoef="1 3 7 7 7 7" ycoef="2 4 9 9 9 9"'
    ser = _write(tmp_path, {1: _section(1, image=image2), 2: _section(2, image=image1)})
    series = read_reconstruct_series(ser)
    np.testing.assert_allclose(series.section(1).traces[0].points[2], [1 + 3, 2 + 4])
    np.testing.assert_allclose(series.section(2).traces[0].points[2], [1 + 1, 2 + 1])


def test_quadratic_polynomial_is_inverted_exactly(tmp_path):
    image = 'dim="6" xcoef="0.1 1.1 0.05 0.1 0.02 -0.03" ycoef="-0.2 0.03 0.9 -0.05 0.01 0.04"'
    ser = _write(tmp_path, {1: _section(1, image=image, points="0.2 0.3, 0.8 0.25, 0.5 0.9,")})
    s = read_reconstruct_series(ser).sections[0]
    assert s.polynomial is not None
    back = s.transformed_traces()[0].points
    np.testing.assert_allclose(back, [[0.2, 0.3], [0.8, 0.25], [0.5, 0.9]], atol=1e-12)


def test_z_mid_section_and_section_zero(tmp_path):
    secs = {0: _section(0, 0.5), 1: _section(1, 0.1), 2: _section(2, 0.2), 3: _section(3, 0.3)}
    top = read_reconstruct_series(_write(tmp_path, secs, name="top"))
    assert [round(s.z, 12) for s in top] == [0.0, 0.1, 0.3, 0.6]
    mid = read_reconstruct_series(_write(tmp_path, secs, mid="true", name="mid"))
    assert [round(s.z, 12) for s in mid] == [0.0, 0.05, 0.2, 0.45]


def test_open_flag_and_folder_argument(tmp_path):
    ser = _write(tmp_path, {1: _section(1, closed="false")})
    assert read_reconstruct_series(ser.parent).sections[0].traces[0].closed is False


def test_gap_in_numbering_is_named(tmp_path):
    ser = _write(tmp_path, {1: _section(1), 2: _section(2), 5: _section(5)})
    with pytest.warns(SeriesWarning, match=r"missing from the numbering: s\.3, s\.4"):
        series = read_reconstruct_series(ser)
    assert [s.index for s in series] == [1, 2, 5]


def test_short_trace_dropped_with_its_name(tmp_path):
    ser = _write(tmp_path, {1: _section(1), 2: _section(2, points="0 0, 1 1,", name="stub")})
    with pytest.warns(SeriesWarning, match=r"section 2 \(\w+\.2\): trace 'stub' \(line 8\) has 2 point"):
        series = read_reconstruct_series(ser)
    assert series.section(2).traces == ()
    assert len(series.section(1).traces) == 1


def test_index_attribute_mismatch_warns(tmp_path):
    ser = _write(tmp_path, {4: _section(9)})
    with pytest.warns(SeriesWarning, match="differs from the file number 4"):
        assert read_reconstruct_series(ser).sections[0].index == 4


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (_section(1)[:200], r"s\.1: malformed XML at line \d+, column \d+"),
        (
            _section(1).replace('thickness="0.05" ', ""),
            r"s\.1: line 2: <Section> is missing attribute 'thickness'",
        ),
        (_section(1, thickness="thin"), r"s\.1: line 2: <Section> attribute thickness='thin'"),
        (
            _section(1).replace('name="cell" ', ""),
            r"s\.1: line 8: <Contour> is missing attribute 'name'",
        ),
        (
            _section(1, points="0 0, 1 x, 1 1,"),
            r"line 8: <Contour> attribute points: point 2 is '1 x'",
        ),
        (_section(1, points="0 0 0, 1 0, 1 1,"), r"point 1 is '0 0 0'"),
        (
            _section(1, contour='dim="3" xcoef="0 1 0 0 0" ycoef="0 0 1 0 0 0"'),
            r"line 7: <Transform> attribute xcoef has 5 numbers, expected 6",
        ),
        (
            _section(1, image='dim="9" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0"'),
            r"line 3: <Transform> attribute dim=9 is not a RECONSTRUCT transform",
        ),
        (
            _section(1, image='dim="3" xcoef="0 1 nan 0 0 0" ycoef="0 0 1 0 0 0"'),
            r"line 3: <Transform> attribute xcoef=.* non-finite",
        ),
        (
            _section(1, image='dim="3" xcoef="0 0 0 0 0 0" ycoef="0 0 1 0 0 0"'),
            r"line 3: <Transform> is singular",
        ),
        (_section(1, closed="yes"), r"attribute closed='yes' is not 'true' or 'false'"),
        ("<Series/>", r"s\.1: line 1: <Series> is not a RECONSTRUCT section"),
    ],
)
def test_corrupted_section_file_names_file_line_and_element(tmp_path, text, pattern):
    ser = _write(tmp_path, {1: text})
    with pytest.raises(ValueError, match=pattern):
        read_reconstruct_series(ser)


def test_corrupted_series_file(tmp_path):
    ser = _write(tmp_path, {1: _section(1)})
    ser.write_text('<?xml version="1.0"?>\n<Series index="1"\n')
    with pytest.raises(
        ValueError, match=r"s\.ser: malformed XML at line 2, column 0: unclosed token"
    ):
        read_reconstruct_series(ser)
    ser.write_text('<Series zMidSection="maybe"/>')
    with pytest.raises(ValueError, match=r"zMidSection='maybe'"):
        read_reconstruct_series(ser)


def test_missing_section_files_are_named(tmp_path):
    (tmp_path / "lonely.ser").write_text(SER.format(mid="false"))
    with pytest.raises(ValueError, match=r"no section files found: expected lonely\.1, lonely\.2"):
        read_reconstruct_series(tmp_path / "lonely.ser")
    with pytest.raises(ValueError, match="no such RECONSTRUCT series file"):
        read_reconstruct_series(tmp_path / "absent.ser")
