"""A caller hands the core odd landmarks or option values: a valid registration, or a ValueError naming them.

The arrays start as a well-posed pair and get one kind of damage
(:data:`mutations.ARRAY_DAMAGE`: NaN, complex, strings, duplicates, wrong
shapes, coordinates in very large or very small units...), or the call gets
one bad option value. Damage with no valid answer (a NaN, a duplicate, a
complex coordinate) must be refused; a change of units must not be.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import strategies as st

from sectiontps import fit_tps, register, register_procrustes
from sectiontps.correspondence import match_sections
from sectiontps.stack import register_stack

from .fuzzing import BUDGETS, fuzz, run_and_judge
from .mutations import (
    GOOD_OPTION_VALUES,
    MUST_FAIL,
    REGISTER_OPTIONS,
    contour,
    damaged_array,
    landmark_pair,
)

FIXED, MOVING = landmark_pair()


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Import and cache in this process what the children would otherwise each redo."""
    register(FIXED, MOVING)
    register(FIXED, MOVING, smoothing="auto", rigid="robust")
    register_procrustes(FIXED, MOVING)
    match_sections(contour(), contour(phase=0.3), count=32)


def _expect(kind: str) -> str:
    if kind in MUST_FAIL:
        return "fail"
    return "result" if kind in ("huge", "tiny", "complex-real") else "either"


@st.composite
def damaged_pair(draw):
    """(fixed, moving, which one, kind, description): one of the two arrays damaged."""
    side = draw(st.sampled_from(["fixed", "moving"]))
    array, kind, description = draw(damaged_array(FIXED if side == "fixed" else MOVING))
    if kind in ("huge", "tiny"):  # a change of units applies to both
        factor = array[0, 0] / FIXED[0, 0] if side == "fixed" else array[0, 0] / MOVING[0, 0]
        return FIXED * factor, MOVING * factor, side, kind, f"both {description}"
    if side == "fixed":
        return array, MOVING, side, kind, f"fixed: {description}"
    return FIXED, array, side, kind, f"moving: {description}"


@pytest.mark.parametrize("budget", BUDGETS)
@pytest.mark.parametrize("function", ["register", "fit_tps", "register_procrustes"])
def test_damaged_landmarks(function, budget):
    call = {"register": register, "fit_tps": fit_tps, "register_procrustes": register_procrustes}[function]

    def check(example):
        fixed, moving, side, kind, description = example
        names = (side,) if kind not in ("huge", "tiny") else ()
        run_and_judge(lambda: call(fixed, moving), f"{function}: {description}", names,
                      expect=_expect(kind))

    fuzz(damaged_pair(), check, budget)


@pytest.mark.parametrize("budget", BUDGETS)
def test_one_bad_option_of_register(budget):
    @st.composite
    def case(draw):
        name = draw(st.sampled_from(sorted(REGISTER_OPTIONS)))
        return name, draw(st.sampled_from(REGISTER_OPTIONS[name]))

    def check(example):
        name, value = example
        good = any(name == n and (value is v or (type(value) is type(v) and value == v))
                   for n, v in GOOD_OPTION_VALUES)
        run_and_judge(lambda: register(FIXED, MOVING, **{name: value}), f"register({name}={value!r})",
                      (name,), expect="result" if good else "either")

    fuzz(case(), check, budget)


PROCRUSTES_OPTIONS = {
    "scaling": [True, False, "no", "yes", 1, None, [True]],
    "robust": [True, False, "no", 2],
    "center": [(0, 0), "ab", (np.inf, 0), (1, 2, 3)],
}


@pytest.mark.parametrize("budget", BUDGETS)
def test_one_bad_option_of_register_procrustes(budget):
    @st.composite
    def case(draw):
        name = draw(st.sampled_from(sorted(PROCRUSTES_OPTIONS)))
        return name, draw(st.sampled_from(PROCRUSTES_OPTIONS[name]))

    def check(example):
        name, value = example
        good = (value in (True, False) and type(value) is bool) or (name == "center" and value == (0, 0))
        run_and_judge(lambda: register_procrustes(FIXED, MOVING, **{name: value}),
                      f"register_procrustes({name}={value!r})", (name,),
                      expect="result" if good else "fail")

    fuzz(case(), check, budget)


MATCH_OPTIONS = {
    "count": [32, 0, -1, 3, 2.5, "x", True, 10**12],
    "max_iter": [0, -1, "x", 2.5],
    "max_residual": [float("nan"), -1.0, float("inf"), "x"],
    "max_ambiguity": [float("nan"), -1.0, 2.0, "x"],
    "model": ["affine", "x", None, 1],
    "max_rotation": [None, 10.0, float("nan"), -5.0, 1e308, "x"],
    "landmarks": [None, {"#0": [[0, 0]]}, {"#0": [[0, 10**6]]}, {"nope": [[0, 0]]}, "x", {"#0": [[0.5, 1]]}],
    "refine": [True, False, "no"],
}


@pytest.mark.parametrize("budget", BUDGETS)
def test_match_sections_with_a_damaged_contour_or_option(budget):
    fixed, moving = contour(), contour(phase=0.4, shift=(3, -2))

    @st.composite
    def case(draw):
        if draw(st.booleans()):
            side = draw(st.sampled_from(["fixed", "moving"]))
            array, kind, description = draw(damaged_array(fixed if side == "fixed" else moving))
            if kind in ("duplicate", "huge", "tiny", "two-rows", "row-missing"):  # contours differ in length
                kind = "either"
            pair = (array, moving) if side == "fixed" else (fixed, array)
            return pair, {"count": 32}, (side,), kind, f"{side}: {description}"
        name = draw(st.sampled_from(sorted(MATCH_OPTIONS)))
        value = draw(st.sampled_from(MATCH_OPTIONS[name]))
        options = {"count": 32, name: value}
        names = (name, name.split("_")[-1].rstrip("s"))  # "landmark vertex indices ..." names it too
        return (fixed, moving), options, names, "either", f"match_sections({name}={value!r})"

    def check(example):
        (a, b), options, names, kind, description = example
        run_and_judge(lambda: match_sections(a, b, **options), description, names,
                      expect="fail" if kind in MUST_FAIL else "either")

    fuzz(case(), check, budget)


STACK_OPTIONS = {
    "reference": ["middle", 0, 99, -1, "x", 1.5],
    "drift": ["trend", "x"],
    "drift_sigma": [0.0, -1.0, float("nan"), "x"],
    "method": ["paper", "x"],
    "compression": [(0.9, 0.0), (0.0, 0.0), (2.0, 0.0), (float("nan"), 0.0), "x", (0.9,)],
    "alignment": ["stored", "x", None],
    "match_options": [{"count": -1}, {"bogus": 1}, "x", {"max_rotation": float("nan")}],
    "linear": ["x"],
    "smoothing": [-1.0, "x"],
}


@pytest.mark.parametrize("budget", BUDGETS)
def test_register_stack_with_a_bad_section_or_option(budget):
    def stack():
        return [(2.0 * k, {"organ": contour(48, phase=0.1 * k, shift=(k, -k))}) for k in range(3)]

    @st.composite
    def case(draw):
        sections = stack()
        options = {"method": "procrustes", "match_options": {"count": 24}}
        what = draw(st.sampled_from(["z", "contour", "option"]))
        if what == "z":
            z = draw(st.sampled_from([float("nan"), float("inf"), "x", None, 0.0, 1e308, "2"]))
            sections[1] = (z, sections[1][1])
            return sections, options, ("z", "section"), f"section 1 at z={z!r}"
        if what == "contour":
            array, _, description = draw(damaged_array(sections[1][1]["organ"]))
            sections[1] = (sections[1][0], {"organ": array})
            return sections, options, ("section", "contour", "organ"), f"section 1's contour: {description}"
        name = draw(st.sampled_from(sorted(STACK_OPTIONS)))
        value = draw(st.sampled_from(STACK_OPTIONS[name]))
        if name in ("linear", "smoothing", "method"):
            options.pop("method")
        options[name] = value
        names = (name, *value) if isinstance(value, dict) else (name,)  # or the option inside it
        return sections, options, names, f"register_stack({name}={value!r})"

    def check(example):
        sections, options, names, description = example
        run_and_judge(lambda: register_stack(sections, **options), description, names)

    fuzz(case(), check, budget)
