"""Hostile and damaged files (issue 13, item 3): each reader fails with a ValueError naming file and place.

The cases of the fuzz corpus (tests/fuzz/test_regressions.py) run in a
child under a memory and time budget; these are the same checks in
process, with the exact message asked for.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sectiontps.io import (
    read_displacement_field,
    read_itk_transform,
    read_landmarks,
    read_reconstruct_series,
    write_displacement_field,
    write_itk_transform,
    write_landmarks,
)

SER = (
    '<?xml version="1.0"?>\n<!DOCTYPE Series SYSTEM "series.dtd">\n'
    '<Series index="1" zMidSection="false"/>\n'
)
SECTION_HEAD = '<?xml version="1.0"?>\n<!DOCTYPE Section SYSTEM "section.dtd">\n'
SECTION_BODY = (
    '<Section index="1" thickness="0.05">\n'
    '<Transform dim="0" xcoef="0 1 0 0 0 0" ycoef="0 0 1 0 0 0">\n'
    '<Image mag="{mag}" src="a.jpg"/>\n'
    '<Contour name="domain1" closed="true" points="{domain}"/>\n'
    "</Transform>\n"
    '<Transform dim="{dim}" xcoef="{xcoef}" ycoef="0 0 1 0 0 0">\n'
    '<Contour name="{name}" closed="true" points="{points}"/>\n'
    "</Transform>\n"
    "</Section>\n"
)


def _section(head=SECTION_HEAD, mag="0.01", domain="0 0, 100 0, 100 100, 0 100,", dim="0",
             xcoef="0 1 0 0 0 0", name="cell", points="0 0, 1 0, 1 1, 0 1,"):
    return head + SECTION_BODY.format(mag=mag, domain=domain, dim=dim, xcoef=xcoef, name=name, points=points)


def _series(tmp_path, text):
    (tmp_path / "s.ser").write_text(SER)
    (tmp_path / "s.1").write_text(text)
    return tmp_path / "s.ser"


# ---- RECONSTRUCT XML: the hardened parser -------------------------------------


def test_a_doctype_without_internal_subset_is_read_and_its_dtd_not_fetched(tmp_path):
    """RECONSTRUCT writes ``<!DOCTYPE Section SYSTEM "section.dtd">``; the DTD is not there, nor read."""
    series = read_reconstruct_series(_series(tmp_path, _section()))
    assert series.sections[0].traces[0].name == "cell"
    assert not (tmp_path / "section.dtd").exists()


BILLION_LAUGHS = (
    '<?xml version="1.0"?>\n<!DOCTYPE Section [\n<!ENTITY a "aaaaaaaaaa">\n'
    + "".join(f'<!ENTITY {b} "{("&" + a + ";") * 10}">\n'
              for a, b in zip("abcdefgh", "bcdefghi", strict=True))
    + "]>\n"
)


@pytest.mark.parametrize(
    ("head", "name", "pattern"),
    [
        (BILLION_LAUGHS, "&i;", r"s\.1: refused XML at line 2, column \d+: a DTD with an internal subset"),
        ('<?xml version="1.0"?>\n<!DOCTYPE Section [<!ENTITY x SYSTEM "file:///etc/hostname">]>\n', "&x;",
         r"s\.1: refused XML at line 2, .*internal subset"),
        ('<?xml version="1.0"?>\n<!DOCTYPE Section [<!ELEMENT Section ANY>]>\n', "cell",
         r"s\.1: refused XML at line 2, .*internal subset"),
        ('<?xml version="1.0"?>\n<!DOCTYPE Section SYSTEM "section.dtd" [<!ENTITY % p "x">]>\n', "cell",
         r"s\.1: refused XML at line 2, .*internal subset"),
    ],
    ids=["billion-laughs", "external-entity", "element-declaration", "parameter-entity"],
)
def test_dtd_subsets_and_entities_are_refused_outright(tmp_path, head, name, pattern):
    with pytest.raises(ValueError, match=pattern):
        read_reconstruct_series(_series(tmp_path, _section(head=head, name=name)))


def test_a_reference_to_an_entity_of_the_unread_dtd_is_refused(tmp_path):
    """With only an external DTD (never read), ``&x;`` in text could be anything: refused, not dropped."""
    text = _section().replace("</Section>", "&x;</Section>")
    pattern = r"s\.1: refused XML at line 11, column \d+: reference to entity 'x'"
    with pytest.raises(ValueError, match=pattern):
        read_reconstruct_series(_series(tmp_path, text))


def test_an_undeclared_entity_without_a_doctype_is_malformed_xml(tmp_path):
    with pytest.raises(ValueError, match=r"s\.1: malformed XML at line \d+, column \d+: undefined entity"):
        read_reconstruct_series(_series(tmp_path, _section(head='<?xml version="1.0"?>\n', name="&x;")))


def test_the_hardened_parser_refuses_an_entity_declaration_itself():
    """Below the DOCTYPE check: an entity declaration and an external reference each raise."""
    from sectiontps.io._untrusted import DeclarationRefused, hardened_expat

    parser = hardened_expat()
    parser.StartDoctypeDeclHandler = None  # let the internal subset through to the entity check
    with pytest.raises(DeclarationRefused, match="entity declaration 'a' is not allowed") as caught:
        parser.Parse('<!DOCTYPE r [<!ENTITY a "b">]><r>&a;</r>', True)
    assert caught.value.lineno == 1


# ---- RECONSTRUCT values -------------------------------------------------------


@pytest.mark.parametrize("mag", ["0", "-1", "-0.01"])
def test_an_image_mag_that_is_not_positive_is_refused(tmp_path, mag):
    pattern = rf"s\.1: line 5: <Image> attribute mag={float(mag)!r} must be positive"
    with pytest.raises(ValueError, match=pattern):
        read_reconstruct_series(_series(tmp_path, _section(mag=mag)))


@pytest.mark.parametrize("domain", [",,,", "", "0 0, 1 1,"])
def test_an_image_domain_without_an_area_is_refused(tmp_path, domain):
    pattern = r"s\.1: line 6: <Contour> attribute points: the image domain has \d"
    with pytest.raises(ValueError, match=pattern):
        read_reconstruct_series(_series(tmp_path, _section(domain=domain)))


def test_points_that_overflow_when_transformed_name_file_line_and_point(tmp_path):
    text = _section(dim="3", xcoef="0 1e10 0 0 0 0", points="0 0, 1e308 1e308, 1 0,")
    with pytest.raises(ValueError, match=r"s\.1: line 9: <Contour> attribute points: point 2 "
                                         r"\[1e\+308, 1e\+308\] leaves the float range"):
        read_reconstruct_series(_series(tmp_path, text))


def test_a_section_file_that_is_a_symlink_loop_is_refused(tmp_path):
    ser = _series(tmp_path, _section())
    (tmp_path / "s.2").symlink_to(tmp_path / "s.2")
    with pytest.raises(ValueError, match=r"s\.2: section file is a symbolic link that cannot be followed"):
        read_reconstruct_series(ser)


# ---- Slicer landmarks ---------------------------------------------------------


def _landmarks(tmp_path, name):
    path = tmp_path / name
    write_landmarks(path, ["a", "b", "c"], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    return path


@pytest.mark.parametrize("name", ["f.mrk.json", "f.fcsv"])
def test_landmarks_not_utf8_name_file_and_line(tmp_path, name):
    path = _landmarks(tmp_path, name)
    data = path.read_bytes()
    at = data.index(b"\n") + 1
    path.write_bytes(data[:at] + b"\xff\xfe" + data[at:])
    pattern = rf"{name}: not UTF-8 text: byte 0xff at offset {at} \(line 2, column 1\)"
    with pytest.raises(ValueError, match=pattern):
        read_landmarks(path)


def _position(path, raw: str) -> None:
    doc = json.loads(path.read_text())
    doc["markups"][0]["controlPoints"][1]["position"] = "__X__"
    path.write_text(json.dumps(doc).replace('"__X__"', raw))


@pytest.mark.parametrize(
    "raw", ["[" + "9" * 400 + ", 0, 0]", "[" + "9" * 1_000_000 + ", 0, 0]", "[1e999, 0, 0]", "[true, 0, 0]"],
    ids=["400-digits", "million-digits", "1e999", "bool"],
)
def test_a_position_out_of_float_range_names_the_control_point(tmp_path, raw):
    path = _landmarks(tmp_path, "f.mrk.json")
    _position(path, raw)
    pattern = r"f\.mrk\.json: markups\[0\]\.controlPoints\[1\]\.position must be 3 finite numbers"
    with pytest.raises(ValueError, match=pattern):
        read_landmarks(path)


def test_a_400_digit_position_is_shown_cut_short(tmp_path):
    path = _landmarks(tmp_path, "f.mrk.json")
    _position(path, "[" + "9" * 5000 + ", 0, 0]")
    with pytest.raises(ValueError, match=r"integer of 5000 digits") as caught:
        read_landmarks(path)
    assert len(str(caught.value)) < 400


def test_json_nested_too_deeply_names_the_file(tmp_path):
    path = _landmarks(tmp_path, "f.mrk.json")
    _position(path, "[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match=r"f\.mrk\.json: JSON nested too deeply"):
        read_landmarks(path)


def test_a_huge_fcsv_field_names_file_and_line(tmp_path):
    path = _landmarks(tmp_path, "f.fcsv")
    lines = path.read_text().splitlines()
    row = lines[-1].split(",")
    row[11] = "x" * 200_000
    path.write_text("\n".join([*lines[:-1], ",".join(row)]) + "\n")
    with pytest.raises(ValueError, match=rf"f\.fcsv: line {len(lines)}: not a CSV row \(field larger than"):
        read_landmarks(path)


# ---- ITK ----------------------------------------------------------------------


@pytest.fixture
def tfm(tmp_path):
    path = tmp_path / "t.tfm"
    write_itk_transform(path, [[0.9, -0.2, 5.0], [0.2, 0.9, -3.0], [0, 0, 1]], center=(1.0, 2.0))
    return path


def _line(path, prefix: str, new: str) -> int:
    lines = path.read_text().splitlines()
    number = next(i for i, line in enumerate(lines) if line.startswith(prefix))
    lines[number] = new
    path.write_text("\n".join(lines) + "\n")
    return number + 1


@pytest.mark.parametrize(
    ("prefix", "line", "pattern"),
    [
        ("Parameters:", "Parameters: nan 0.2 4.5 -3.0", r"Parameters\[0\] = nan is not a finite number"),
        ("Parameters:", "Parameters: 0.9 inf 4.5 -3.0", r"Parameters\[1\] = inf is not a finite number"),
        ("Parameters:", "Parameters: 1e999 0.2 4.5 -3.0", r"Parameters\[0\] = inf is not a finite number"),
        ("FixedParameters:", "FixedParameters: 1 -inf", r"FixedParameters\[1\] = -inf is not a finite"),
    ],
    ids=["nan", "angle-inf", "1e999", "centre-inf"],
)
def test_tfm_parameters_must_be_finite(tfm, prefix, line, pattern):
    number = _line(tfm, prefix, line)
    with pytest.raises(ValueError, match=rf"t\.tfm: line {number}: {pattern}"):
        read_itk_transform(tfm)


def test_tfm_that_overflows_names_its_parameters_line(tfm):
    number = _line(tfm, "Parameters:", "Parameters: 1e300 0.2 4.5 -3.0")
    _line(tfm, "FixedParameters:", "FixedParameters: 1e300 1e300")
    with pytest.raises(ValueError, match=rf"t\.tfm: line {number}: the transform overflows the float range"):
        read_itk_transform(tfm)


@pytest.fixture
def mha(tmp_path):
    path = tmp_path / "d.mha"
    write_displacement_field(path, np.sin(np.arange(40.0)).reshape(4, 5, 2), (0.0, 0.0), (1.0, 2.0))
    return path


def _header(path, key: str, new: str) -> int:
    data = path.read_bytes()
    start = data.index(key.encode())
    end = data.index(b"\n", start)
    path.write_bytes(data[:start] + new.encode() + data[end:])
    return data.count(b"\n", 0, start) + 1


@pytest.mark.parametrize(
    ("key", "line", "pattern"),
    [
        ("ElementNumberOfChannels", "ElementNumberOfChannels", r"NumberOfChannels = '' must be 1 non-neg"),
        ("ElementNumberOfChannels", "ElementNumberOfChannels = 1e999", r"'1e999' must be 1 non-negative"),
        ("ElementNumberOfChannels", "ElementNumberOfChannels = NaN", r"'NaN' must be 1 non-negative integer"),
        ("NDims", "NDims =", r"NDims = '' must be 1 non-negative integer"),
        ("NDims", "NDims = 7", r"NDims = 7: not a 2D or 3D displacement field"),
        ("DimSize", "DimSize = 4 -5", r"DimSize = '4 -5' must be 2 non-negative integer"),
        ("DimSize", "DimSize = 4 " + "9" * 400, r"DimSize = '4 9999.*must be 2 non-negative integer"),
        ("TransformMatrix", "TransformMatrix = 1.0 0.0 1.0", r"Matrix = '1.0 0.0 1.0' must be 4 finite"),
        ("ElementSpacing", "ElementSpacing = nan 1", r"ElementSpacing = 'nan 1' must be 2 finite number"),
        ("ElementSpacing", "ElementSpacing = 0 1", r"ElementSpacing = \[0.0, 1.0\] must be positive"),
        ("Offset", "Offset = 1e999 0", r"Offset = '1e999 0' must be 2 finite number"),
    ],
    ids=["channels-cut", "channels-1e999", "channels-nan", "ndims-cut", "ndims-7", "dimsize-negative",
         "dimsize-400-digits", "matrix-3-numbers", "spacing-nan", "spacing-0", "offset-inf"],
)
def test_mha_header_keys_are_checked_naming_file_line_and_key(mha, key, line, pattern):
    number = _header(mha, key, line)
    with pytest.raises(ValueError, match=rf"d\.mha: line {number}: .*{pattern}"):
        read_displacement_field(mha)


def test_mha_without_a_channel_count_is_a_scalar_image_and_refused(mha):
    data = mha.read_bytes()
    start = data.index(b"ElementNumberOfChannels")
    mha.write_bytes(data[:start] + data[data.index(b"\n", start) + 1:])
    pattern = r"d\.mha: no ElementNumberOfChannels line: .* = 1: a 2D displacement"
    with pytest.raises(ValueError, match=pattern):
        read_displacement_field(mha)


def test_mha_data_with_nan_is_refused(mha):
    data = mha.read_bytes()
    mha.write_bytes(data[:-8] + np.array([np.nan]).tobytes())
    with pytest.raises(ValueError, match=r"d\.mha: the data block holds non-finite displacements"):
        read_displacement_field(mha)


def test_mha_compressed_block_is_inflated_within_the_declared_size(mha):
    """A zlib bomb is never inflated beyond what DimSize needs; a damaged block is named."""
    import zlib

    head, sep, _ = mha.read_bytes().partition(b"ElementDataFile = LOCAL\n")
    head = head.replace(b"CompressedData = False", b"CompressedData = True")
    mha.write_bytes(head + sep + zlib.compress(bytes(1 << 24)))  # 16 MiB of zeros for 320 bytes
    d, _, _ = read_displacement_field(mha)
    assert d.shape == (4, 5, 2)
    assert not d.any()
    mha.write_bytes(head + sep + b"not zlib at all")
    with pytest.raises(ValueError, match=r"d\.mha: the compressed data block is damaged"):
        read_displacement_field(mha)


# ---- file names the file system refuses ------------------------------------------


@pytest.mark.parametrize(
    ("reader", "suffix"),
    [
        (read_reconstruct_series, ".ser"), (read_landmarks, ".fcsv"), (read_landmarks, ".mrk.json"),
        (read_itk_transform, ".tfm"), (read_displacement_field, ".mha"),
    ],
    ids=["ser", "fcsv", "mrk.json", "tfm", "mha"],
)
def test_a_name_too_long_for_the_file_system_is_a_value_error_naming_it(tmp_path, reader, suffix):
    path = tmp_path / ("x" * 5000 + suffix)
    with pytest.raises(ValueError, match=r"x{40}.*(File name too long|cannot read)"):
        reader(path)


@pytest.mark.parametrize("suffix", [".ser", ".jser", ".vtm", ".vtp", ""])
def test_read_stack_of_a_name_too_long_is_a_value_error(tmp_path, suffix):
    from sectiontps.filters.stack_files import read_stack

    with pytest.raises(ValueError, match=r"x{40}"):
        read_stack(tmp_path / ("x" * 5000 + suffix))
