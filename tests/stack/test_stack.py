"""register_stack: a misaligned stack of sections comes back together."""

from __future__ import annotations

import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sectiontps import RigidTransform
from sectiontps.contours import area_centroid, signed_area
from sectiontps.stack import StackWarning, as_stack, register_stack


def outline(z: float, count: int = 120) -> np.ndarray:
    """Cross-section of a smooth asymmetric body whose shape changes slowly with z."""
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 60 + 8 * (1 + 0.01 * z) * np.cos(2 * t) + 6 * np.sin(3 * t) + 3 * np.cos(t)
    return np.column_stack([1.4 * r * np.cos(t), r * np.sin(t)])


def organ(z: float) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    r = 14 + 3 * np.cos(2 * t) + (2 + 0.02 * z) * np.sin(t)
    return np.column_stack([r * np.cos(t) + 30, r * np.sin(t) - 10])


def misaligned_stack(n=15, *, jitter_deg=15.0, jitter_shift=25.0, curve=0.0, seed=0):
    """Sections of a (possibly banana-curved) body, each mounted with a random rigid error.

    Returns the stack and, per section, the true misalignment (aligned -> stored).
    """
    rng = np.random.default_rng(seed)
    stack, truth = [], []
    for k in range(n):
        z = 3.0 * k
        bend = np.array([curve * (k - (n - 1) / 2) ** 2, 0.0])  # the object's real shape
        mount = RigidTransform(
            rng.uniform(-jitter_deg, jitter_deg), rng.uniform(-jitter_shift, jitter_shift, 2)
        )
        parts = {"body": outline(z) + bend, "organ": organ(z) + bend}
        stack.append((z, {name: mount(p) for name, p in parts.items()}))
        truth.append(mount)
    return stack, truth


def errors(result, truth):
    """Rotation and centroid errors of the recovered transforms against the truth."""
    ref = result.sections[result.reference].index
    rot, shift = [], []
    for k, section in enumerate(result.sections):
        ideal = truth[ref] @ truth[section.index].inverse()
        got = result.transforms[k]
        rot.append(abs((got.angle_deg - ideal.angle_deg + 180) % 360 - 180))
        c = section.structures[0][1].mean(axis=0)[None]
        shift.append(float(np.hypot(*(got(c) - ideal(c))[0])))
    return np.array(rot), np.array(shift)


def test_a_jittered_stack_comes_back_within_a_tenth_of_a_degree():
    stack, truth = misaligned_stack()
    result = register_stack(stack)
    rot, shift = errors(result, truth)
    assert result.reference == 7
    assert result.failed == ()
    assert np.median(rot) < 0.1
    assert np.median(shift) < 0.5
    assert rot.max() < 0.5


def test_the_reference_section_does_not_move_and_can_be_chosen():
    stack, truth = misaligned_stack(9)
    result = register_stack(stack, reference=2, method="procrustes")
    assert result.reference == 2
    assert result.transforms[2].angle_deg == 0
    np.testing.assert_array_equal(result.transforms[2].translation, [0, 0])
    rot, _ = errors(result, truth)
    assert np.median(rot) < 0.1


@pytest.mark.slow  # 7 s of CPU
def test_trend_mode_keeps_a_curved_object_curved():
    """The banana problem: neighbour alignment straightens a bent object; trend mode does not."""
    stack, truth = misaligned_stack(21, jitter_deg=3.0, jitter_shift=4.0, curve=0.4, seed=3)
    plain = register_stack(stack, method="procrustes")
    trend = register_stack(stack, method="procrustes", drift="trend")
    _, shift_plain = errors(plain, truth)
    _, shift_trend = errors(trend, truth)
    # the bend is 0.4 * 10^2 = 40 units at the ends; aligning neighbours removes most of it
    assert np.max(shift_plain) > 20
    assert np.max(shift_trend) < 0.5 * np.max(shift_plain)
    assert trend.transforms[trend.reference].angle_deg == pytest.approx(0, abs=1e-9)
    # the bend is along x: that trend is taken out whole
    assert trend.drift_shares[1] > 0.9
    assert plain.drift_shares == ()


@pytest.mark.slow
def test_trend_mode_leaves_mounting_errors_that_only_look_like_a_trend():
    """A straight object, mounted with large independent errors: nothing slow to take out.

    Smoothing the errors gives a chance curve, and taking all of it out moved
    every section by it (a median 0.15-0.5 of the jitter's spread over four of these
    stacks before the shares). Weighed against the jitter left around it, most
    of it stays: over 8 stacks the median error averages under a sixth of the
    spread (measured 0.02 for rotation, 0.11 for translation).
    """
    rotation, shift = [], []
    for seed in range(8):
        stack, truth = misaligned_stack(25, jitter_deg=20.0, jitter_shift=30.0, seed=seed)
        plain = register_stack(stack, method="procrustes")
        trend = register_stack(stack, method="procrustes", drift="trend")
        rot_plain, shift_plain = errors(plain, truth)
        assert np.median(rot_plain) < 0.1
        assert np.median(shift_plain) < 0.5
        assert all(0.0 <= a <= 1.0 for a in trend.drift_shares)
        rot, sh = errors(trend, truth)
        rotation.append(np.median(rot))
        shift.append(np.median(sh))
    assert np.mean(rotation) < (20.0 / np.sqrt(3)) / 6
    assert np.mean(shift) < (30.0 / np.sqrt(3)) / 6


def test_pairs_run_on_a_process_pool_and_give_the_same_stack():
    stack, _ = misaligned_stack(7)
    here = register_stack(stack, method="procrustes")
    with ProcessPoolExecutor(2) as pool:
        there = register_stack(stack, method="procrustes", executor=pool)
    for a, b in zip(here.transforms, there.transforms, strict=True):
        np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-9)


def test_progress_is_reported_up_to_one():
    stack, _ = misaligned_stack(5)
    seen = []
    register_stack(stack, method="procrustes", progress=seen.append)
    assert seen[0] == 0.0
    assert seen[-1] == 1.0
    assert seen == sorted(seen)


def test_table_has_one_row_per_section_and_no_nan():
    stack, _ = misaligned_stack(6)
    table = register_stack(stack).table()
    assert set(table) >= {
        "Section", "Z", "RotationDeg", "TranslationX", "TranslationY", "Scale",
        "BendingEnergy", "Anisotropy", "CorrespondenceResidual", "Flags", "Failed",
    }  # fmt: skip
    assert all(len(v) == 6 for v in table.values())
    numeric = [v for v in table.values() if v.dtype.kind == "f"]
    assert all(np.isfinite(v).all() for v in numeric)
    assert table["Flags"][2] == "reference"  # the lower middle of an even stack


def test_sections_out_of_z_order_are_sorted_with_a_warning():
    stack, _ = misaligned_stack(7)
    shuffled = [stack[i] for i in (3, 0, 6, 1, 5, 2, 4)]
    with pytest.warns(StackWarning, match="not in z order: sorted by z"):
        result = register_stack(shuffled, method="procrustes")
    assert [s.z for s in result.sections] == sorted(s[0] for s in stack)
    assert [s.index for s in result.sections] == [1, 3, 5, 0, 6, 4, 2]


def test_duplicate_z_is_an_error_naming_the_sections():
    stack, _ = misaligned_stack(4)
    stack[2] = (stack[1][0], stack[2][1])
    with pytest.raises(ValueError, match=r"section 1 and section 2 at z = 3"):
        register_stack(stack)


def test_a_section_without_contours_is_kept_and_bridged():
    stack, truth = misaligned_stack(7)
    stack[5] = (stack[5][0], {})
    with pytest.warns(StackWarning, match="section 5 has no contour: kept, not registered"):
        result = register_stack(stack, method="procrustes")
    assert "no-contour" in result.flags[5]
    assert result.neighbours[6] == 4  # section 6 registered across the gap
    rot, _ = errors_without(result, truth, 5)
    assert np.median(rot) < 0.2


def errors_without(result, truth, skip):
    keep = [k for k in range(len(result.sections)) if k != skip]
    rot, shift = errors(_subset(result, keep), truth)
    return rot, shift


def _subset(result, keep):
    from dataclasses import replace

    return replace(
        result,
        sections=tuple(result.sections[k] for k in keep),
        transforms=tuple(result.transforms[k] for k in keep),
        reference=keep.index(result.reference),
    )


def test_short_and_self_intersecting_contours_are_reported():
    stack, _ = misaligned_stack(5)
    body = stack[1][1]["body"]
    bow_tie = np.array([[0, 0], [10, 10], [10, 0], [0, 10]], dtype=float) + body.mean(axis=0)
    stack[1] = (stack[1][0], {**stack[1][1], "speck": body[:2], "knot": bow_tie})
    with pytest.warns(StackWarning) as record:
        result = register_stack(stack, method="procrustes")
    text = " | ".join(str(w.message) for w in record)
    assert "contour 'speck' has 2 points (fewer than 3): dropped" in text
    assert "contour 'knot' intersects itself" in text
    assert {"dropped-contour", "self-intersecting"} <= set(result.flags[1])


def test_structures_missing_on_a_neighbour_are_matched_where_possible():
    stack, truth = misaligned_stack(7)
    stack[2] = (stack[2][0], {"body": stack[2][1]["body"]})  # organ not traced there
    result = register_stack(stack, method="procrustes")
    assert "unmatched" in result.flags[2]
    step = result.steps[2]
    assert step.correspondence.unmatched_moving == ()
    assert step.correspondence.unmatched_fixed == ("organ",)
    rot, _ = errors(result, truth)
    assert np.median(rot) < 0.2


@pytest.mark.slow  # 4.6 s of CPU
def test_a_round_section_keeps_its_neighbours_turn_is_flagged_and_skipped_by_the_next():
    """A circular section cannot tell its rotation: it keeps no turn against its neighbour
    (the prior), is flagged rotation-undetermined, and the next section is registered past it."""
    stack, truth = misaligned_stack(9)
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    centre = stack[6][1]["body"].mean(axis=0)
    stack[6] = (stack[6][0], {"body": 50 * np.column_stack([np.cos(t), np.sin(t)]) + centre})
    undetermined = "section 6: the outlines do not fix its turn( and shift)? against section 5"
    with pytest.warns(StackWarning, match=undetermined):
        result = register_stack(stack, method="procrustes")
    assert "rotation-undetermined" in result.flags[6]
    assert "failed" not in result.flags[6]
    assert result.neighbours[7] == 5  # registered past the undetermined section
    rot, _ = errors_without(result, truth, 6)
    assert np.median(rot) < 0.2
    assert result.table()["StepRotationDeg"][6] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"drift": "spline"}, ValueError, "drift must be one of 'none', 'trend'"),
        ({"method": "icp"}, ValueError, "method must be one of 'default', 'paper', 'procrustes'"),
        ({"reference": 99}, ValueError, "reference 99 is not a section index"),
        ({"reference": "first"}, ValueError, "reference must be 'middle' or a section index"),
        ({"drift_sigma": -1.0}, ValueError, "drift_sigma must be a positive number"),
        ({"executor": "pool"}, TypeError, "executor must be a concurrent.futures.Executor"),
        ({"match_options": {"max_rotaton": 30}}, TypeError, r"unknown match option\(s\) \['max_rotaton'\]"),
        ({"match_options": {"max_rotation": 200}}, ValueError, r"max_rotation must be in \(0, 180\]"),
        ({"match_options": {"count": 4}}, ValueError, "count must be an integer >= 8, got 4"),
        ({"match_options": {"max_residual": -0.1}}, ValueError, "max_residual must be a positive"),
    ],
)
def test_bad_options_are_named(kwargs, error, message):
    stack, _ = misaligned_stack(3)
    with pytest.raises(error, match=message):
        register_stack(stack, **kwargs)


def block_faces(stack, truth, keep=None):
    """The sections as their block faces show them (the mountings undone), at ``keep`` or all."""
    return [
        (z, {name: truth[k].inverse()(p) for name, p in parts.items()})
        for k, (z, parts) in enumerate(stack)
        if keep is None or k in keep
    ]


def made_round(stack, k: int) -> None:
    """Section ``k`` becomes a circle: any turn fits it, so no registration onto or of it holds."""
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    centre = stack[k][1]["body"].mean(axis=0)
    stack[k] = (stack[k][0], {"body": 50 * np.column_stack([np.cos(t), np.sin(t)]) + centre})


def test_references_take_the_place_of_the_neighbours():
    """Each section registered onto an outline in a frame that did not move: no drift."""
    stack, truth = misaligned_stack(9, curve=0.4, seed=5)
    faces = block_faces(stack, truth)
    result = register_stack(stack, references=faces)
    assert result.failed == ()
    assert result.options["references"] is True
    for k, transform in enumerate(result.transforms):
        ideal = truth[k].inverse()
        c = stack[k][1]["body"].mean(axis=0)[None]
        assert abs((transform.angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.05
        assert np.hypot(*(transform(c) - ideal(c))[0]) < 0.1  # the bend is kept: no banana
    table = result.table()
    assert (table["Neighbour"] == -1).all()


@settings(max_examples=25, deadline=None)
@given(
    turns=st.lists(st.floats(-179, 179), min_size=3, max_size=3),
    shift=st.tuples(st.floats(-200, 200), st.floats(-200, 200)),
    factor=st.floats(0.8, 1.0),
    direction=st.floats(0, 180),
)
@pytest.mark.slow
def test_any_mounting_of_a_compressed_section_is_recovered_from_its_block_face(
    turns, shift, factor, direction
):
    """Compression is not a similarity: the affine matching onto the block face undoes it."""
    u = np.array([np.cos(np.radians(direction)), np.sin(np.radians(direction))])
    squash = np.eye(2) - (1 - factor) * np.outer(u, u)
    stack, faces, mounts = [], [], []
    for k, turn in enumerate(turns):
        z = 3.0 * k
        mount = RigidTransform(turn, shift)
        parts = {"body": outline(z), "organ": organ(z)}
        # about the contours' centroid: where the rigid part is taken (elsewhere a
        # compression is the same as one about there plus a shift)
        areas = [abs(signed_area(p)) for p in parts.values()]
        centre = np.average([area_centroid(p) for p in parts.values()], axis=0, weights=areas)
        cut = {name: (p - centre) @ squash.T + centre for name, p in parts.items()}
        stack.append((z, {name: mount(p) for name, p in cut.items()}))
        faces.append((z, parts))
        mounts.append(mount)
    result = register_stack(stack, references=faces)
    assert result.failed == ()
    for k, transform in enumerate(result.transforms):
        ideal = mounts[k].inverse()
        assert abs((transform.angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.1
        c = stack[k][1]["body"].mean(axis=0)[None]
        assert np.hypot(*(transform(c) - ideal(c))[0]) < 0.2


def test_sections_without_a_reference_are_chained_to_the_nearest_placed_one():
    """Block faces on every 4th section only: the rest are registered onto their neighbours."""
    stack, truth = misaligned_stack(9, curve=0.4, seed=5)
    faces = block_faces(stack, truth, keep=range(0, 9, 4))
    with pytest.warns(StackWarning, match=r"references: 6 of 9 sections with contours have no "
                      r"reference outline at their z \(section 1 \(z = 3\), section 2"):
        result = register_stack(stack, references=faces)
    assert result.neighbours == (-1, 0, 1, 4, -1, 4, 5, 8, -1)  # towards the nearest face
    roots = (0, 0, 0, 4, 4, 4, 4, 8, 8)  # a tie goes to the lower one
    for k, transform in enumerate(result.transforms):
        ideal = truth[k].inverse()
        c = stack[k][1]["body"].mean(axis=0)[None]
        assert abs((transform.angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.1
        # aligning neighbours straightens the bend, but only from the nearest face on
        straightened = 0.4 * abs((k - 4) ** 2 - (roots[k] - 4) ** 2)
        assert np.hypot(*(transform(c) - ideal(c))[0]) == pytest.approx(straightened, abs=0.5)


def test_where_two_chains_meet_a_section_failing_onto_one_side_takes_the_other():
    """Faces at both ends; section 2 cannot be registered onto the round section 1, so onto 3."""
    stack, truth = misaligned_stack(5, seed=2)
    made_round(stack, 1)
    faces = block_faces(stack, truth, keep=(0, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sections 1-3 have no face; 1 is round both ways
        result = register_stack(stack, references=faces)
    assert result.failed == ()
    assert "rotation-undetermined" in result.flags[1]
    assert result.neighbours[2] == 3  # the tie went to section 0's side first
    ideal = truth[2].inverse()
    assert abs((result.transforms[2].angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.1


@pytest.mark.slow  # 4.7 s of CPU
def test_a_placed_section_its_neighbour_fails_onto_does_not_seed_that_side():
    """Section 5 cannot be registered onto the placed section 6: 4 and 5 go to section 0's side."""
    stack, truth = misaligned_stack(7, seed=4)
    made_round(stack, 5)
    faces = block_faces(stack, truth, keep=(0, 6))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = register_stack(stack, references=faces)
    assert result.neighbours[4] == 3  # was 5, towards section 6
    assert result.failed == ()
    assert "rotation-undetermined" in result.flags[5]
    for k in (1, 2, 3, 4):
        ideal = truth[k].inverse()
        assert abs((result.transforms[k].angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.1


def test_references_that_place_no_section_are_refused_naming_them():
    stack, _ = misaligned_stack(5)
    moved = [(z + 100.0, parts) for z, parts in stack]
    named = (
        r"no section with contours has a reference outline at its z: section 0 \(z = 0\), "
        r".* \(the references with contours are at z = 100, 103, 106, 109, 112\)"
    )
    with pytest.raises(ValueError, match=named):
        register_stack(stack, references=moved)
    with pytest.raises(ValueError, match="drift='trend' needs drift='none' with references"):
        register_stack(stack, references=stack, drift="trend")
    with pytest.raises(TypeError, match="section 0 must be a"):
        register_stack(stack, references=[1, 2])


@pytest.mark.slow  # 6.5 s of CPU
def test_a_section_its_reference_cannot_place_is_chained_to_its_neighbour_and_flagged():
    stack, truth = misaligned_stack(4)
    faces = block_faces(stack, truth)
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    circle = np.column_stack([50 * np.cos(t), 50 * np.sin(t)])  # any turn fits a circle
    faces[2] = (faces[2][0], {"body": circle})
    with pytest.warns(StackWarning, match=r"section 2: registration onto its reference outline "
                      r"failed \(.*\); registered onto its neighbour section [13] instead"):
        result = register_stack(stack, references=faces)
    assert result.failed == ()
    assert "reference-failed" in result.flags[2]
    assert result.neighbours[2] in (1, 3)
    ideal = truth[2].inverse()
    assert abs((result.transforms[2].angle_deg - ideal.angle_deg + 180) % 360 - 180) < 0.1
    # no reference places anything: aligned neighbour to neighbour, as without references
    circles = [(z, {"body": circle}) for z, _ in stack]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alone = register_stack(stack, references=circles)
    plain = register_stack(stack)
    assert alone.neighbours == plain.neighbours
    for a, b in zip(alone.transforms, plain.transforms, strict=True):
        assert np.allclose(a.matrix, b.matrix)
    assert all("reference-failed" in f for f in alone.flags)


def test_bad_sections_are_named():
    with pytest.raises(ValueError, match="the stack has no sections"):
        register_stack([])
    with pytest.raises(TypeError, match="section 0 must be a"):
        register_stack([42])
    with pytest.raises(ValueError, match="z must be finite"):
        register_stack([(np.nan, {"a": outline(0)})])
    with (
        pytest.warns(StackWarning, match="has no contour"),
        pytest.raises(ValueError, match="no section of the stack has a contour"),
    ):
        register_stack([(0.0, {}), (1.0, {})])


def test_input_is_not_modified():
    stack, _ = misaligned_stack(4)
    copies = [{k: v.copy() for k, v in s.items()} for _, s in stack]
    register_stack(stack)
    for (_, s), c in zip(stack, copies, strict=True):
        for k in s:
            np.testing.assert_array_equal(s[k], c[k])


def test_aligned_contours_carry_their_z():
    stack, _ = misaligned_stack(3)
    result = register_stack(stack, method="procrustes")
    name, pts = result.aligned(2)[0]
    assert name == "body"
    assert pts.shape[1] == 3
    np.testing.assert_array_equal(pts[:, 2], 6.0)


def test_as_stack_accepts_series_sections():
    from sectiontps.io.series import Section, Trace

    sections = [
        Section(
            i,
            0.05 * i,
            0.05,
            (Trace("a", outline(i)), Trace("open", outline(i)[:5], False)),
            np.eye(3),
            "s",
        )
        for i in range(3)
    ]
    ordered, notes = as_stack(sections)
    assert [len(s.structures) for s in ordered] == [1, 1, 1]
    assert notes == []
