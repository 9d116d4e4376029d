"""The rigid search and the determinacy of a match: roughly aligned sections are never turned over."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sectiontps.correspondence import match_contours, match_sections
from sectiontps.icp import (
    rigid_search,
    rotation_determinacy,
    sample_sections,
    start_angles,
    translation_determinacy,
    trimmed_cost,
)


def turned(points, angle_deg, shift=(0.0, 0.0)):
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return points @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


def blob(count: int = 160) -> np.ndarray:
    """A clearly asymmetric organ-like outline, about 100 units across."""
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 40 + 12 * np.cos(2 * t + 0.4) + 14 * np.sin(3 * t) + 4 * np.cos(t)
    return np.column_stack([1.3 * r * np.cos(t), r * np.sin(t)])


def traced(points, seed, noise=0.3):
    """The outline as a tracer draws it again: jittered vertices, another start."""
    rng = np.random.default_rng(seed)
    return np.roll(points + rng.normal(0, noise, points.shape), int(rng.integers(len(points))), axis=0)


def near_circle(count: int = 180) -> np.ndarray:
    """A cell body or dendrite shaft: round to within 1 %."""
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 50 * (1 + 0.01 * np.cos(2 * t + 0.3) + 0.005 * np.sin(3 * t))
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def angle_off(a, b) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_a_nearly_round_section_already_aligned_is_not_turned_and_says_so():
    """A dendrite cross-section traced on two sections, already aligned by the microscope."""
    fixed = traced(near_circle(), 1)
    moving = traced(near_circle(), 2) + np.array([0.5, -0.3])
    m = match_contours(fixed, moving)
    assert abs(m.rotation_deg) < 2.0
    assert not m.rotation_determined
    assert m.translation_determined
    assert m.failed  # the rule: an undetermined component is always flagged
    assert any(r.startswith("rotation-undetermined") for r in m.reasons), m.reasons
    # the translation is still right (the centre of a circle is well defined)
    np.testing.assert_allclose(m.translation, [0.5, -0.3], atol=0.5)


def test_a_round_shaft_with_an_off_centre_spine_fixes_the_rotation_jointly():
    """Off-centre structures fix the turn that a round outline leaves open."""
    spine = 0.15 * blob() + [80, 20]
    fixed = {"shaft": traced(near_circle(), 3), "spine": traced(spine, 4)}
    moving = {
        "shaft": traced(turned(near_circle(), 35, (10, 5)), 5),
        "spine": traced(turned(spine, 35, (10, 5)), 6),
    }
    joint = match_sections(fixed, moving)
    assert joint.rotation_determined, joint.reasons
    assert not joint.failed, joint.reasons
    assert angle_off(joint.rotation_deg, 35) < 1.0
    alone = match_sections({"shaft": fixed["shaft"]}, {"shaft": moving["shaft"]})
    assert not alone.rotation_determined



def ellipse(a, b, phi, centre, count=36):
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    c, s = np.cos(phi), np.sin(phi)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.column_stack([c * x - s * y, s * x + c * y]) + np.asarray(centre)


@pytest.mark.parametrize("turn", [-4.0, 3.0])
def test_a_small_organelle_inside_a_round_shaft_fixes_the_rotation(turn):
    """Issue 11: a mitochondrion with a tenth of the samples is not trimmed away when turned.

    Trimmed over all points at once, the worst 20 % would be exactly the
    organelle's under a turned placement (a tester's dendrite: every such
    section flagged rotation-undetermined); trimmed per structure it counts.
    """
    mito = ellipse(8, 3.5, 0.6, (11, 6))
    fixed = {"shaft": traced(near_circle(), 7), "mito": traced(mito, 8, noise=0.1)}
    moving = {
        "shaft": traced(turned(1.01 * near_circle(), turn, (4, -3)), 9),
        "mito": traced(turned(mito, turn, (4, -3)), 10, noise=0.1),
    }
    joint = match_sections(fixed, moving)
    assert joint.rotation_determined, joint.reasons
    assert angle_off(joint.rotation_deg, turn) < 1.0
    s = sample_sections(list(fixed.values()), list(moving.values()))
    assert s.fixed.owner.tolist().count(1) < 0.15 * len(s.fixed.owner)  # a small share of the points
    rad = np.radians(turn)
    best = trimmed_cost(s, [np.exp(1j * rad)], [4 - 3j])[0]
    off = trimmed_cost(s, [np.exp(1j * (rad + np.radians(10)))], [4 - 3j])[0]
    assert off > 1.3 * best

def square(count: int = 200) -> np.ndarray:
    side = np.linspace(-40, 40, count // 4, endpoint=False)
    edges = [
        np.column_stack([side, np.full_like(side, -40)]),
        np.column_stack([np.full_like(side, 40), side]),
        np.column_stack([-side, np.full_like(side, 40)]),
        np.column_stack([np.full_like(side, -40), -side]),
    ]
    return np.vstack(edges)


def test_a_square_needs_a_prior():
    """4-fold symmetric: any quarter turn fits; told the slides lie within 30 degrees, it is settled."""
    fixed = traced(square(), 7)
    moving = traced(turned(square(), 12, (30, -10)), 8)
    free = match_contours(fixed, moving)
    assert not free.rotation_determined
    assert free.failed
    settled = match_contours(fixed, moving, max_rotation=30)
    assert settled.rotation_determined, settled.reasons
    assert not settled.failed, settled.reasons
    assert angle_off(settled.rotation_deg, 12) < 1.0


def test_a_long_straight_sided_outline_can_slide_and_says_so():
    """A strip 20 times longer than wide: its ends are the trimmed 20 %, so a shift along it is not seen."""
    t = np.linspace(0, 1, 400, endpoint=False)
    strip = np.column_stack([400 * np.abs(2 * t - 1) - 200, 10 * np.where(t < 0.5, -1.0, 1.0)])
    samples = sample_sections([strip], [strip])
    cost = float(trimmed_cost(samples, 1, 0)[0])
    assert translation_determinacy(samples, 1, 0, cost) < 0.25
    # a compact outline fixes its shift
    samples = sample_sections([blob()], [blob()])
    assert translation_determinacy(samples, 1, 0, float(trimmed_cost(samples, 1, 0)[0])) > 0.9


def _frog(tissue: str, z: int):
    import importlib.util
    import sys
    from pathlib import Path

    pytest.importorskip("vtk")  # the outlines are contoured with VTK
    pytest.importorskip("pyvista")  # frog_tissues.vti ships in the pyvista wheel
    path = Path(__file__).resolve().parents[2] / "bench" / "outlines.py"
    spec = importlib.util.spec_from_file_location("bench_outlines", path)
    outlines = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = outlines
    spec.loader.exec_module(outlines)
    return outlines.section_outline(tissue, z), outlines.section_outline(tissue, z + 1)


@pytest.mark.parametrize(("turn", "prior"), [(0.0, None), (15.0, 30.0), (-60.0, None)])
def test_frog_body_where_a_limb_joins_comes_back_within_5_degrees_or_flagged(turn, prior):
    """Frog slices 95 -> 96 (issue 17): the outline changes as a limb joins the body.

    The old matcher returned it turned by 109 degrees, unflagged, with no
    misalignment at all.
    """
    from sectiontps import RigidTransform

    fixed, neighbour = _frog("body", 95)
    mount = RigidTransform(turn, (40.0, -25.0))
    m = match_contours(fixed, np.roll(mount(neighbour), 123, axis=0), max_rotation=prior)
    assert m.failed or angle_off(m.rotation_deg, turn) < 5.0, (m.rotation_deg, m.reasons)
    assert not m.failed, m.reasons  # and here it is in fact found
    centre = np.append(fixed.mean(axis=0), 1.0)
    found = np.append(m.linear @ centre[:2] + m.translation, 1.0)
    assert np.hypot(*(found - mount.matrix @ centre)[:2]) < 5.0


@settings(max_examples=15, deadline=None)
@given(
    angle=st.floats(-180, 180),
    limit=st.one_of(st.none(), st.floats(10, 180)),
    shift=st.tuples(st.floats(-300, 300), st.floats(-300, 300)),
    seed=st.integers(0, 2**16),
)
@pytest.mark.slow  # 5.4 s of CPU
def test_any_rigid_motion_within_the_prior_of_a_well_determined_outline_is_recovered(
    angle, limit, shift, seed
):
    if limit is not None:
        angle = float(np.clip(angle, 1 - limit, limit - 1))
    fixed = traced(blob(), seed)
    moving = traced(turned(blob(), angle, shift), seed + 1)
    found = rigid_search(sample_sections([fixed], [moving]), max_rotation=limit)
    assert angle_off(found.rotation_deg[0], angle) < 1.0
    m = match_contours(fixed, moving, max_rotation=limit)
    assert not m.failed, m.reasons
    assert m.rotation_determined
    assert m.translation_determined
    assert m.determinacy > 0.5
    assert angle_off(m.rotation_deg, angle) < 0.5


def test_the_search_starts_every_10_degrees_within_the_prior():
    assert start_angles(25).tolist() == [-20.0, -10.0, 0.0, 10.0, 20.0]
    assert len(start_angles(180)) == len(start_angles(None)) == 36
    found = rigid_search(sample_sections([blob()], [turned(blob(), 5)]), max_rotation=25)
    assert sorted(found.start_deg.tolist()) == [-20.0, -10.0, 0.0, 10.0, 20.0]
    assert np.all(np.diff(found.cost) >= 0)  # best first


def test_outline_only_one_section_has_does_not_decide():
    """A limb half as long as the outline appears on the moving section: the trimmed cost of
    either direction alone would be dominated by it; both together still rank the truth first."""
    t = np.linspace(0, 2 * np.pi, 600, endpoint=False)
    r = 80 * (1 + 0.15 * np.cos(3 * t + 0.4) + 0.08 * np.cos(5 * t + 1.1))
    plain = np.column_stack([r * np.cos(t), r * np.sin(t)])
    r = r + 200 * np.exp(-(((t - 1.0) / 0.07) ** 2))
    limb = turned(np.column_stack([r * np.cos(t), r * np.sin(t)]), 50, (20, 20))
    for fixed, moving, angle in (
        (plain, limb, 50.0),
        (turned(limb, -50, (-20, -20)), turned(plain, 50), 50.0),
    ):
        found = rigid_search(sample_sections([fixed], [moving]))
        assert angle_off(found.rotation_deg[0], angle) < 2.0


def test_determinacy_of_a_circle_is_low_and_of_an_asymmetric_outline_high():
    circle = near_circle()
    samples = sample_sections([traced(circle, 9)], [traced(circle, 10)])
    cost = float(trimmed_cost(samples, 1, 0)[0])
    assert rotation_determinacy(samples, 1, 0, cost) < 0.3
    samples = sample_sections([traced(blob(), 11)], [traced(blob(), 12)])
    cost = float(trimmed_cost(samples, 1, 0)[0])
    assert rotation_determinacy(samples, 1, 0, cost) > 0.7


@pytest.mark.parametrize(
    ("fixed", "moving", "count", "message"),
    [
        ([np.eye(3)], [], 64, r"same number \(> 0\) of contours, got 1 and 0"),
        ([blob()], [blob()], 4, "count must be an integer >= 8, got 4"),
        ([blob()], [blob()], 64.0, "count must be an integer >= 8, got 64.0"),
        ([np.zeros((5, 2))], [blob()], 64, "the fixed contours have all their points at one place"),
    ],
)
def test_bad_search_input_is_named(fixed, moving, count, message):
    with pytest.raises(ValueError, match=message):
        sample_sections(fixed, moving, count=count)


def test_starts_run_together_do_not_interact():
    """All starts in one array operation give what each start gives on its own."""
    samples = sample_sections([traced(blob(), 13)], [traced(turned(blob(), 70, (5, 5)), 14)])
    together = rigid_search(samples)
    assert angle_off(together.rotation_deg[0], 70) < 1.0
    few = rigid_search(samples, max_rotation=30)
    for start, rotation, cost in zip(few.start_deg, few.rotation_deg, few.cost, strict=True):
        k = int(np.flatnonzero(together.start_deg == start)[0])
        assert angle_off(rotation, together.rotation_deg[k]) < 1e-9
        assert cost == pytest.approx(together.cost[k], rel=1e-12)
