"""A user's file is damaged (cut short, a byte changed, a wrong type): it is read, or refused by name.

Each example copies the real file (the public series in ../shared/datasets,
the bundled sections in data/, landmark and ITK files written by our own
writers) into a temporary folder, damages it, and reads it in a child
process under the memory and time budget (:mod:`harness`). The reader must
return a series with no NaN in it or raise a ``ValueError`` naming the file.
"""

from __future__ import annotations

import functools
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import strategies as st

from sectiontps.io import (
    read_displacement_field,
    read_itk_transform,
    read_landmarks,
    read_pyreconstruct,
    read_reconstruct_series,
    read_transform_list,
    write_displacement_field,
    write_itk_transform,
    write_landmarks,
)

from .fuzzing import BUDGETS, fuzz, run_and_judge
from .mutations import (
    CUBE,
    DATA,
    JSER,
    MYSTERY,
    ODD_NAMES,
    TFORMS,
    add_odd_name,
    copy_series,
    damaged_bytes,
    damaged_json,
    damaged_lines,
    damaged_xml,
)


@st.composite
def damaged_file(draw, data: bytes, text_kind: str):
    """``data`` damaged as bytes, or as the text format it is (``json``, ``xml``, ``lines``)."""
    if draw(st.integers(0, 2)) == 0:
        return draw(damaged_bytes(data))
    text = data.decode("utf-8")
    damage = {"json": damaged_json, "xml": damaged_xml, "lines": damaged_lines}[text_kind]
    out, description = draw(damage(text))
    return out.encode("utf-8"), description


def _written(name: str, write) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        write(path)
        return path.read_bytes()


@functools.cache
def landmark_file(name: str) -> bytes:
    """A Slicer point list of 6 labelled landmarks, written by :func:`write_landmarks`."""
    points = np.array([[0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0], [5, 12, 0], [3, 3, 0]], float)
    labels = ["L0", "L1", "a, b", 'q"uote', "L4", "L5"]
    return _written(name, lambda p: write_landmarks(p, labels, points))


@functools.cache
def itk_file(name: str) -> bytes:
    """An ITK transform (``.tfm``) or displacement field (``.mha``) written by our writers."""
    if name.endswith(".tfm"):
        matrix = [[0.9, -0.2, 5.0], [0.2, 0.9, -3.0], [0, 0, 1]]
        return _written(name, lambda p: write_itk_transform(p, matrix, center=(1.0, 2.0)))
    field = np.sin(np.arange(4 * 5 * 2, dtype=float)).reshape(4, 5, 2)
    return _written(name, lambda p: write_displacement_field(p, field, (0.0, 0.0), (1.0, 2.0)))


def _read_damaged(name: str, data: bytes, read, description: str, names=()):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(data)
        run_and_judge(lambda: read(path), f"{name}: {description}", (name, *names))


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_reconstruct_series_with_one_damaged_file(datasets, budget):
    names = sorted(p.name for p in CUBE.glob("Cube_Ideal.*"))

    @st.composite
    def case(draw):
        name = draw(st.sampled_from(names))
        return (name, *draw(damaged_file((CUBE / name).read_bytes(), "xml")))

    def check(example):
        name, data, description = example
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            for f in CUBE.glob("Cube_Ideal.*"):
                shutil.copyfile(f, folder / f.name)
            (folder / name).write_bytes(data)
            run_and_judge(lambda: read_reconstruct_series(folder / "Cube_Ideal.ser"),
                          f"{name}: {description}", (name,))

    fuzz(case(), check, budget)


#: Stray names that make a section number ambiguous, or reach out of the folder: only an error is right.
MUST_REFUSE = {"03", "\u0663", "\uff13", "link"}


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_series_folder_with_a_stray_file_name(datasets, budget):
    @st.composite
    def case(draw):
        series = draw(st.sampled_from([(CUBE, "Cube_Ideal"), (CUBE, "Cube_Slices"), (MYSTERY, "mystery2")]))
        return series, draw(st.sampled_from(sorted(ODD_NAMES)))

    def check(example):
        (source, stem), kind = example
        with tempfile.TemporaryDirectory() as tmp:
            folder, outside = Path(tmp) / "series", Path(tmp) / "outside"
            folder.mkdir()
            outside.mkdir()
            ser = copy_series(source, stem, folder)
            name = add_odd_name(ser, kind, outside)
            run_and_judge(lambda: read_reconstruct_series(ser), f"{stem}: {ODD_NAMES[kind]}", (name,),
                          expect="fail" if kind in MUST_REFUSE else "either")

    fuzz(case(), check, budget)


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_pyreconstruct_jser(datasets, budget):
    def check(example):
        data, description = example
        _read_damaged("shapes1.jser", data, read_pyreconstruct, description)

    fuzz(damaged_file(JSER.read_bytes(), "json"), check, budget)


MAGS = (None, 0.00254, {0: 0.00254, 1: 0.00254, 2: 0.00254, 3: 0.00254, 4: 0.00254}, 0, -1.0, "0",
        float("nan"), float("inf"), True, [1], {2: 0.5}, {"0": 1.0})


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_pyreconstruct_transform_list(datasets, budget):
    @st.composite
    def case(draw):
        return (*draw(damaged_file(TFORMS.read_bytes(), "lines")), draw(st.sampled_from(MAGS)))

    def check(example):
        data, description, mag = example
        _read_damaged("tforms.txt", data, lambda p: read_transform_list(p, mag=mag),
                      f"{description}, mag={mag!r}", ("mag",))

    fuzz(case(), check, budget)


@pytest.mark.parametrize("name", ["fixed.mrk.json", "fixed.fcsv"])
@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_slicer_landmark_file(name, budget):
    def check(example):
        data, description = example
        _read_damaged(name, data, read_landmarks, description)

    fuzz(damaged_file(landmark_file(name), "json" if name.endswith(".json") else "lines"), check, budget)


@pytest.mark.parametrize("name", ["transform.tfm", "field.mha"])
@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_itk_file(name, budget):
    read = read_itk_transform if name.endswith(".tfm") else read_displacement_field
    original = itk_file(name)

    @st.composite
    def case(draw):
        if name.endswith(".tfm") or draw(st.booleans()):
            return draw(damaged_file(original, "lines")) if name.endswith(".tfm") else \
                draw(damaged_bytes(original))
        head, sep, body = original.partition(b"ElementDataFile = LOCAL\n")
        new_head, description = draw(damaged_lines(head.decode()))
        return new_head.encode() + sep + body, f"header: {description}"

    def check(example):
        data, description = example
        _read_damaged(name, data, read, description)

    fuzz(case(), check, budget)


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_vtp_section(budget):
    from sectiontps.filters.readers import read_polydata_file

    def check(example):
        data, description = example
        _read_damaged("sample_fixed.vtp", data, read_polydata_file, description)

    fuzz(damaged_file((DATA / "sample_fixed.vtp").read_bytes(), "xml"), check, budget)


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_appended_binary_vtp_section(budget):
    """A section VTK wrote with appended zlib blocks: its XML sizes or its binary block headers damaged.

    VTK trusts both (a bad size crashed the process); the reader checks them
    first (``sectiontps.filters.vtkxml``).
    """
    from sectiontps.filters.readers import read_polydata_file

    original = (DATA / "demo_stack" / "demo_stack_24.vtp").read_bytes()
    head, appended = original[: original.index(b"<AppendedData")], original[original.index(b"<AppendedData"):]

    @st.composite
    def case(draw):
        if draw(st.booleans()):
            return draw(damaged_bytes(original))
        text, description = draw(damaged_xml(head.decode("ascii")))
        return text.encode("utf-8") + appended, f"XML head: {description}"

    def check(example):
        data, description = example
        _read_damaged("demo_stack_24.vtp", data, read_polydata_file, description)

    fuzz(case(), check, budget)


@pytest.mark.parametrize("budget", BUDGETS)
def test_a_damaged_vtm_stack_or_one_of_its_blocks(budget):
    from sectiontps.filters.stack_files import read_stack

    blocks = sorted(p.name for p in (DATA / "demo_stack").glob("*.vtp"))

    @st.composite
    def case(draw):
        if draw(st.booleans()):
            return ("demo_stack.vtm", *draw(damaged_file((DATA / "demo_stack.vtm").read_bytes(), "xml")))
        name = draw(st.sampled_from(blocks))
        return (f"demo_stack/{name}", *draw(damaged_bytes((DATA / "demo_stack" / name).read_bytes())))

    def check(example):
        name, data, description = example
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            shutil.copyfile(DATA / "demo_stack.vtm", folder / "demo_stack.vtm")
            shutil.copytree(DATA / "demo_stack", folder / "demo_stack")
            (folder / name).write_bytes(data)
            run_and_judge(lambda: read_stack(folder / "demo_stack.vtm"), f"{name}: {description}",
                          (Path(name).name,))

    fuzz(case(), check, budget)
