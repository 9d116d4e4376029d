"""A pyvista user passes odd sections or option values to the filters: a result, or a FilterError.

``register_sections`` and ``reconstruct`` promise a ``FilterError`` (a
``ValueError``) with the filter's message for any bad input; the inputs are
the bundled sample pair and the first sections of the bundled demo stack.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import pyvista as pv
from hypothesis import strategies as st

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING
from sectiontps.filters.registration import register_sections
from sectiontps.filters.stack import reconstruct
from sectiontps.filters.stack_files import read_stack

from .fuzzing import BUDGETS, fuzz, run_and_judge
from .mutations import DATA

SECTION_OPTIONS = {
    "method": ["paper", "x", None, 3],
    "linear": ["affine", "x", 1],
    "smoothing": [1.0, "auto", -1.0, float("nan"), "x", True, [1]],
    "anchor": ["spline", "x"],
    "drop_suspects": [True, "yes", 2],
    "rigid": ["robust", "x"],
    "center": [(160.0, 140.0), "ab", (float("nan"), 0.0), (1.0, 2.0, 3.0), 5],
    "landmarks": ["LandmarkId", "Nope", "", 5],
    "glyph_sampling": ["contour", "grid", "x", None],
    "grid_spacing": [0.0, 5.0, -1.0, float("nan"), 1e-9, "x"],
    "glyph_geometry": [True, "yes"],
    "scale_factor": [2.0, float("nan"), -1.0, "x", float("inf")],
    "pair_by_order": [True, "no"],
}
GOOD = {("method", "paper"), ("linear", "affine"), ("smoothing", 1.0), ("smoothing", "auto"),
        ("drop_suspects", True), ("rigid", "robust"), ("center", (160.0, 140.0)),  # (no anchor "spline":
        # with the default's robust rigid part it is refused)
        ("landmarks", "LandmarkId"), ("glyph_sampling", "contour"), ("glyph_sampling", "grid"),
        ("grid_spacing", 0.0), ("grid_spacing", 5.0), ("glyph_geometry", True), ("scale_factor", 2.0)}
#: How the moving section's data can be damaged.
SECTION_DAMAGE = ("nan-point", "inf-point", "huge", "ids-float", "ids-uint64", "ids-duplicate", "ids-none",
                  "one-landmark", "no-cells")


def _damaged(section: pv.PolyData, kind: str) -> pv.PolyData:
    out = section.copy(deep=True)
    ids = np.asarray(out.point_data["LandmarkId"])
    marked = np.flatnonzero(ids >= 0)
    if kind == "nan-point":
        out.points[marked[3], 0] = np.nan
    elif kind == "inf-point":
        out.points[marked[3], 1] = np.inf
    elif kind == "huge":
        out.points = np.asarray(out.points) * 1e250
    elif kind == "ids-float":
        out.point_data["LandmarkId"] = ids.astype(float) + 0.5
    elif kind == "ids-uint64":
        out.point_data["LandmarkId"] = ids.astype(np.int64).astype(np.uint64)
    elif kind == "ids-duplicate":
        changed = ids.copy()
        changed[marked[1]] = changed[marked[0]]
        out.point_data["LandmarkId"] = changed
    elif kind == "ids-none":
        out.point_data["LandmarkId"] = np.full_like(ids, -1)
    elif kind == "one-landmark":
        changed = np.full_like(ids, -1)
        changed[marked[0]] = 0
        out.point_data["LandmarkId"] = changed
    elif kind == "no-cells":
        out = pv.PolyData(np.asarray(out.points))
        out.point_data["LandmarkId"] = ids
    return out


@pytest.fixture(scope="module")
def pair():
    fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    register_sections(fixed, moving)  # warm: the children inherit what this imported
    return fixed, moving


@pytest.mark.parametrize("budget", BUDGETS)
def test_register_sections_with_a_bad_option_or_section(pair, budget):
    fixed, moving = pair

    @st.composite
    def case(draw):
        if draw(st.booleans()):
            kind = draw(st.sampled_from(SECTION_DAMAGE))
            return (fixed, _damaged(moving, kind)), {}, ("moving", "landmark", "LandmarkId", "point"), \
                "either", f"moving section: {kind}"
        name = draw(st.sampled_from(sorted(SECTION_OPTIONS)))
        value = draw(st.sampled_from(SECTION_OPTIONS[name]))
        good = any(name == n and type(value) is type(v) and value == v for n, v in GOOD)
        names = (name, name.replace("_", ""), *([value] if isinstance(value, str) and value else []))
        return (fixed, moving), {name: value}, names, "result" if good else "either", \
            f"register_sections({name}={value!r})"

    def check(example):
        (a, b), options, names, expect, description = example
        run_and_judge(lambda: register_sections(a, b, **options), description, names, expect=expect,
                      error="FilterError")

    fuzz(case(), check, budget)


STACK_OPTIONS = {
    "reference": [0, 99, "x", -1],
    "drift": ["trend", "x"],
    "loft": ["ruled", "x", 3],
    "spacing": [-1.0, float("nan"), "x"],
    "samples": [16, 0, -5, "x", 2.5],
    "max_rotation": [30.0, float("nan"), -1.0, "x"],
    "method": ["procrustes", "x"],
    "compression": [(0.9, 0.0), (0.0, 0.0), "x"],
    "alignment": ["stored", "x"],
    "loft_options": [{"bogus": 1}, "x"],
    "structure_array": ["Nope", 3],
    "smoothing": [-1.0, "x"],
}


@pytest.fixture(scope="module")
def sections():
    blocks = read_stack(DATA / "demo_stack.vtm")
    few = [blocks[i] for i in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reconstruct(few, loft=None, samples=24, method="procrustes")  # warm
    return few


@pytest.mark.parametrize("budget", BUDGETS)
def test_reconstruct_with_a_bad_option(sections, budget):
    @st.composite
    def case(draw):
        name = draw(st.sampled_from(sorted(STACK_OPTIONS)))
        return name, draw(st.sampled_from(STACK_OPTIONS[name]))

    def check(example):
        name, value = example
        options = {"loft": None, "samples": 24, "method": "procrustes", name: value}
        run_and_judge(lambda: reconstruct(sections, **options), f"reconstruct({name}={value!r})",
                      (name, name.replace("_", "")), error="FilterError")

    fuzz(case(), check, budget)
