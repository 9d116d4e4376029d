"""Both .jser layouts, every named alignment, and the bad input of issue 11 for the readers."""

from __future__ import annotations

import copy
import json
import warnings

import numpy as np
import pytest

from sectiontps.io import Section, Series, SeriesWarning, read_pyreconstruct, read_transform_list

from .jser_files import demo_series, file_mapping, section, trace, write


def _same_series(a: Series, b: Series):
    assert [s.index for s in a] == [s.index for s in b]
    assert a.alignment == b.alignment
    for s, t in zip(a, b, strict=True):
        assert s.z == t.z
        assert s.thickness == t.thickness
        np.testing.assert_array_equal(s.transform, t.transform)
        assert sorted(s.alignments) == sorted(t.alignments)
        for name in s.alignments:
            np.testing.assert_array_equal(s.alignments[name], t.alignments[name])
        assert [(u.name, u.closed) for u in s.traces] == [(u.name, u.closed) for u in t.traces]
        for u, v in zip(s.traces, t.traces, strict=True):
            np.testing.assert_array_equal(u.points, v.points)


def test_file_name_layout_reads_as_the_sections_layout(tmp_path):
    data = demo_series()
    new = read_pyreconstruct(write(tmp_path / "demo.jser", data))
    old = read_pyreconstruct(write(tmp_path / "old.jser", file_mapping(data, "demo")))
    _same_series(new, old)
    assert [s.index for s in new] == [0, 1, 2, 3]
    assert new.trace_names() == ["axon path", "dendrite", "spine"]
    assert len(new.sections[0].traces_named("spine")) == 2


def test_file_name_layout_of_the_public_series(datasets):
    for name in ("shapes1", "shapes2"):
        path = datasets / "pyreconstruct" / f"{name}.jser"
        if not path.exists():
            pytest.skip(f"dataset file {path} is not present")
    import tempfile
    from pathlib import Path

    for name in ("shapes1", "shapes2"):
        path = datasets / "pyreconstruct" / f"{name}.jser"
        with tempfile.TemporaryDirectory() as tmp:
            old = write(Path(tmp) / f"{name}.jser", file_mapping(json.loads(path.read_text()), name))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SeriesWarning)  # shapes2's calibration lines
                _same_series(read_pyreconstruct(path), read_pyreconstruct(old))


def test_file_name_layout_section_numbers_come_from_the_keys(tmp_path):
    """As in openJser: the text after the last dot (the whole key without a dot) is the number."""
    data = demo_series(3)
    secs = data["sections"]
    mapping = {"my.series.ser": data["series"], "my.series.7": secs[0], "2": secs[1], "x.10": secs[2]}
    series = read_pyreconstruct(write(tmp_path / "keys.jser", mapping))
    assert [s.index for s in series] == [2, 7, 10]
    np.testing.assert_allclose([s.z for s in series], np.cumsum([secs[1]["thickness"], 0.05, 0.05]))


def test_null_sections_are_absent_and_numbers_are_positions(tmp_path):
    data = demo_series(3)
    data["sections"].insert(1, None)
    data["log"] = "Date, Time, User, Obj, Sections, Event"
    series = read_pyreconstruct(write(tmp_path / "gap.jser", data))
    assert [s.index for s in series] == [0, 2, 3]


def test_every_named_alignment_is_kept_read_only(tmp_path):
    data = demo_series()
    series = read_pyreconstruct(write(tmp_path / "demo.jser", data))
    assert series.alignment == "default"
    assert series.alignment_names() == ["default", "manual"]
    for s, stored in zip(series, data["sections"], strict=True):
        for name, (a, b, c, d, e, f) in stored["tforms"].items():
            np.testing.assert_array_equal(s.alignments[name], [[a, b, c], [d, e, f], [0, 0, 1]])
        np.testing.assert_array_equal(s.transform, s.alignments["default"])
    s = series.sections[1]
    with pytest.raises(TypeError):
        s.alignments["new"] = np.eye(3)
    with pytest.raises(ValueError, match="read-only"):
        s.alignments["manual"][0, 0] = 2.0


def test_switching_alignment(tmp_path):
    path = write(tmp_path / "demo.jser", demo_series())
    series = read_pyreconstruct(path)
    manual = series.with_alignment("manual")
    assert manual.alignment == "manual"
    assert series.alignment == "default"
    direct = read_pyreconstruct(path, alignment="manual")
    _same_series(manual, direct)
    for s, t in zip(series, manual, strict=True):
        np.testing.assert_array_equal(t.transform, s.alignments["manual"])
        np.testing.assert_allclose(
            t.transformed_traces()[0].points,
            t.traces[0].points @ t.transform[:2, :2].T + t.transform[:2, 2],
        )
    # PyReconstruct's built-in identity alignment, never stored
    none = series.with_alignment("no-alignment")
    assert all(np.array_equal(s.transform, np.eye(3)) for s in none)
    with pytest.raises(
        ValueError,
        match=r"no section has alignment 'other'; the alignments there are "
        r"\['default', 'manual'\]",
    ):
        series.with_alignment("other")
    with pytest.raises(ValueError, match=r"an alignment name must be a string, got \['manual'\]"):
        series.with_alignment(["manual"])


def test_alignment_missing_from_some_sections_names_them(tmp_path):
    data = demo_series()
    del data["sections"][2]["tforms"]["manual"]
    path = write(tmp_path / "demo.jser", data)
    with pytest.raises(
        ValueError,
        match=r"sections\[2\]\.tforms: no alignment 'manual'; this section has "
        r"\['default'\]; 1 of 4 sections lack it",
    ):
        read_pyreconstruct(path, alignment="manual")
    with pytest.raises(ValueError, match=r"alignment 'manual' is missing from 1 section\(s\): 2"):
        read_pyreconstruct(path).with_alignment("manual")


def test_current_alignment_no_alignment_is_the_identity(tmp_path):
    data = demo_series()
    data["series"]["alignment"] = "no-alignment"  # what PyReconstruct saves when chosen
    series = read_pyreconstruct(write(tmp_path / "demo.jser", data))
    assert series.alignment == "no-alignment"
    assert all(np.array_equal(s.transform, np.eye(3)) for s in series)
    assert series.alignment_names() == ["default", "manual"]


def test_section_and_series_check_alignments():
    with pytest.raises(ValueError, match=r"section 1 \(f\.1\) alignment 'a': transform is singular"):
        Section(1, 0.0, 0.1, (), np.eye(3), "f.1", alignments={"a": np.diag([1.0, 0.0, 1.0])})
    with pytest.raises(ValueError, match="alignment names must be strings"):
        Section(1, 0.0, 0.1, (), np.eye(3), "f.1", alignments={3: np.eye(3)})
    with pytest.raises(ValueError, match=r"alignment must be a name, got \['a'\]"):
        Series("n", (), "n.jser", alignment=["a"])
    s = Series("n", (Section(1, 0.0, 0.1, (), np.eye(3), "n.1"),), "n.ser")
    with pytest.raises(ValueError, match="no section has alignment 'x'; it stores no named alignments"):
        s.with_alignment("x")


# ---------------------------------------------------------------- bad input


def _jser(tmp_path, data, name="bad"):
    return write(tmp_path / f"{name}.jser", data)


@pytest.mark.parametrize(
    "data",
    [
        {},
        {"foo": 1},
        {"demo.ser": {"alignment": "default"}},  # a series without sections
        {"demo.0": section({"default": [1, 0, 0, 0, 1, 0]}, {})},  # sections without a series
        {"a.ser": {}, "b.ser": {}, "a.0": section({"default": [1, 0, 0, 0, 1, 0]}, {})},
    ],
)
def test_neither_layout(tmp_path, data):
    with pytest.raises(ValueError, match=r"bad\.jser: top level: neither PyReconstruct layout") as raised:
        read_pyreconstruct(_jser(tmp_path, data))
    # the two layouts spelt as they are written, braces balanced
    assert "expected {'series': ..., 'sections': [...]} or a mapping of file names" in str(raised.value)


def test_section_file_named_in_the_series_but_missing(tmp_path):
    data = file_mapping(demo_series(3), "demo")
    del data["demo.1"]
    with pytest.raises(
        ValueError,
        match=r"bad\.jser: \['demo\.ser'\]\.sections\['1'\]: section file 'demo\.1' named in the series "
        r"is missing",
    ):
        read_pyreconstruct(_jser(tmp_path, data))


def test_other_keys_beside_the_file_layout_are_named(tmp_path):
    data = file_mapping(demo_series(2), "demo")
    data["notes"] = "hello"
    with pytest.warns(SeriesWarning, match=r"ignored key\(s\) 'notes': neither the series \('demo\.ser'\)"):
        assert len(read_pyreconstruct(_jser(tmp_path, data))) == 2


def test_alignment_that_no_section_has_names_the_ones_there_are(tmp_path):
    path = _jser(tmp_path, demo_series())
    with pytest.raises(
        ValueError,
        match=r"bad\.jser: sections\[0\]\.tforms: no alignment 'auto'; this section has \['default', "
        r"'manual'\]; no section has it; the alignments there are \['default', 'manual'\]",
    ):
        read_pyreconstruct(path, alignment="auto")


@pytest.mark.parametrize("layout", ["sections", "files"])
def test_singular_stored_transform_names_the_section(tmp_path, layout):
    data = demo_series()
    data["sections"][2]["tforms"]["manual"] = [1, 2, 0, 2, 4, 0]  # not the chosen one: still refused
    if layout == "files":
        data = file_mapping(data, "demo")
        where = r"\['demo\.2'\]"
    else:
        where = r"sections\[2\]"
    with pytest.raises(
        ValueError,
        match=rf"bad\.jser: {where}\.tforms\['manual'\]: transform \[1, 2, 0, 2, 4, 0\] is singular",
    ):
        read_pyreconstruct(_jser(tmp_path, data))


def test_non_utf8_jser_and_transform_list(tmp_path):
    path = tmp_path / "bad.jser"
    path.write_bytes(json.dumps(demo_series(1)).encode().replace(b"dendrite", b"dendr\xefte"))
    with pytest.raises(ValueError, match=r"bad\.jser: not UTF-8 text: byte 0xef at offset \d+"):
        read_pyreconstruct(path)
    listing = tmp_path / "t.txt"
    listing.write_bytes(b"0 1 0 0 0 1 0\n1 1 0 0 0 1 0 \xff\n")
    with pytest.raises(ValueError, match=r"t\.txt: not UTF-8 text: byte 0xff at offset 28"):
        read_transform_list(listing)


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (lambda s, big: s.update(thickness=big), r"sections\[0\]\.thickness"),
        (
            lambda s, big: s["tforms"]["default"].__setitem__(2, big),
            r"sections\[0\]\.tforms\['default'\]\[2\]",
        ),
        (
            lambda s, big: s["contours"]["dendrite"][0][0].__setitem__(3, big),
            r"sections\[0\]\.contours\['dendrite'\]\[0\] x\[3\]",
        ),
    ],
)
@pytest.mark.parametrize("digits", [400, 320, 5000])
def test_integer_of_hundreds_of_digits(tmp_path, edit, where, digits):
    data = demo_series(1)
    edit(data["sections"][0], "BIG")
    path = tmp_path / "bad.jser"
    path.write_text(json.dumps(data).replace('"BIG"', "9" * digits))
    with pytest.raises(
        ValueError,
        match=rf"bad\.jser: {where}: expected a finite number, got "
        rf"(an )?<?integer of {digits} digits",
    ):
        read_pyreconstruct(path)


def test_sections_keyed_1_and_01(tmp_path):
    sec = demo_series(1)["sections"][0]
    data = {"series": {}, "sections": {"1": sec, "01": copy.deepcopy(sec)}}
    with pytest.raises(ValueError, match=r"bad\.jser: sections: keys '1' and '01' both give section 1"):
        read_pyreconstruct(_jser(tmp_path, data))
    old = {"demo.ser": {}, "demo.1": sec, "demo.01": copy.deepcopy(sec)}
    with pytest.raises(
        ValueError,
        match=r"bad\.jser: top level: keys 'demo\.1' and 'demo\.01' both give "
        r"section 1",
    ):
        read_pyreconstruct(_jser(tmp_path, old))
    arabic = {"demo.ser": {}, "demo.3": sec, "demo.\u0663": copy.deepcopy(sec)}
    with pytest.raises(ValueError, match=r"keys 'demo\.3' and 'demo\.\u0663' both give section 3"):
        read_pyreconstruct(_jser(tmp_path, arabic))
    half = {"demo.ser": {}, "demo.\u00bd": sec}
    with pytest.raises(ValueError, match=r"\['demo\.\u00bd'\]: '\u00bd' is not a section number"):
        read_pyreconstruct(_jser(tmp_path, half))
    with pytest.raises(ValueError, match=r"sections\['x1'\]: section keys must be section numbers"):
        read_pyreconstruct(_jser(tmp_path, {"series": {}, "sections": {"x1": sec}}))


def test_series_alignment_not_a_string(tmp_path):
    data = demo_series(1)
    data["series"]["alignment"] = ["a"]
    with pytest.raises(
        ValueError,
        match=r"bad\.jser: series\.alignment: must be an alignment name \(a "
        r"string\), got \['a'\]",
    ):
        read_pyreconstruct(_jser(tmp_path, data))
    with pytest.raises(ValueError, match="alignment must be an alignment name or a mapping"):
        read_pyreconstruct(_jser(tmp_path, demo_series(1)), alignment=["a"])


def test_json_nested_100000_deep(tmp_path):
    path = tmp_path / "bad.jser"
    path.write_text('{"series": {}, "sections": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ValueError, match=r"bad\.jser: JSON nested too deeply"):
        read_pyreconstruct(path)


def test_transform_list_mag_checks(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("0 1 0 4 0 1 2\n1 1 0 4 0 1 2\n")
    with pytest.raises(ValueError, match=r"t\.txt: line 2: no mag given for section 1"):
        read_transform_list(path, mag={0: 0.5})
    assert read_transform_list(path, mag={0: 0.5, 1: 0.25})[1][0, 2] == 1.0
    for bad in (0, -0.5, float("nan"), "a"):
        with pytest.raises(ValueError, match=r"t\.txt: mag: mag of section 0 must be a positive number"):
            read_transform_list(path, mag=bad)
    with pytest.raises(ValueError, match=r"line 2: mag of section 1 must be a positive number, got 0"):
        read_transform_list(path, mag={0: 1.0, 1: 0})


def test_transform_list_out_of_range_number(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("0 1 0 " + "9" * 400 + " 0 1 0\n")
    with pytest.raises(ValueError, match=r"t\.txt: line 1\[2\]: expected a finite number, got inf"):
        read_transform_list(path)
    path.write_text("9" * 5000 + " 1 0 0 0 1 0\n")
    with pytest.raises(ValueError, match=r"t\.txt: line 1: non-number"):
        read_transform_list(path)


def test_trace_helper_matches_pyreconstruct_lists():
    t = trace([0, 1, 0], [0, 0, 1], closed=False)
    assert len(t) == 8
    assert t[3] is False


def test_series_with_alignments_pickles(tmp_path):
    """Sections go to worker processes: the read-only alignments survive pickling, still read-only."""
    import pickle

    series = read_pyreconstruct(write(tmp_path / "demo.jser", demo_series(2)))
    back = pickle.loads(pickle.dumps(series))
    _same_series(series, back)
    assert not back.sections[0].alignments["manual"].flags.writeable
