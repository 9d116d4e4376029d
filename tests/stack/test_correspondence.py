"""Automatic correspondences between the contours of neighbouring sections."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sectiontps.contours import resample
from sectiontps.correspondence import cyclic_similarity_match


def blob(count: int = 96, *, lobes: float = 0.35, phase: float = 0.4) -> np.ndarray:
    """A smooth, clearly asymmetric closed outline (an organ-like blob)."""
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 40 + 12 * np.cos(2 * t + phase) + 40 * lobes * np.sin(3 * t) + 4 * np.cos(t)
    return np.column_stack([r * np.cos(t) * 1.3, r * np.sin(t)])


def similarity(points, angle_deg, scale=1.0, shift=(0.0, 0.0)):
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return scale * points @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


@settings(max_examples=60, deadline=None)
@given(
    offset=st.integers(0, 95),
    angle=st.floats(-179, 179),
    scale=st.floats(0.5, 2.0),
    shift=st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
    backwards=st.booleans(),
)
def test_any_offset_direction_and_similarity_is_recovered(offset, angle, scale, shift, backwards):
    a = blob()
    b = similarity(a, angle, scale, shift)
    if backwards:
        b = b[::-1]
    b = np.roll(b, -offset, axis=0)
    m = cyclic_similarity_match(a, b)
    assert m.reversed == backwards
    assert m.residual < 1e-9
    assert m.scale == pytest.approx(scale, rel=1e-9)
    assert (m.rotation_deg - angle + 180) % 360 - 180 == pytest.approx(0, abs=1e-7)
    np.testing.assert_allclose(m.matched, similarity(a, angle, scale, shift), atol=1e-8)
    np.testing.assert_allclose(
        m.translation, similarity(np.zeros((1, 2)), angle, scale, shift)[0], atol=1e-8
    )


def test_deformed_neighbour_is_matched_at_the_right_place():
    """A bulge on one side, squashed 10 %, turned 30 degrees: the start lands nearby."""
    a = blob(200)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    bulge = 1 + 0.15 * np.exp(-(((t - 1.0) / 0.4) ** 2))
    truth = similarity(a * bulge[:, None] * [1.0, 0.9], 30, 1.05, (120, -40))
    b = resample(np.roll(truth, -37, axis=0), 200)
    m = cyclic_similarity_match(resample(a, 200), b)
    assert not m.reversed
    # within 2 % of the perimeter of where a[0] really went
    perimeter = np.hypot(*np.diff(b, axis=0, append=b[:1]).T).sum()
    assert np.hypot(*(m.matched[0] - truth[0])) < 0.02 * perimeter
    assert abs(m.rotation_deg - 30) < 3
    assert 0 < m.residual < 0.15


def test_mirror_image_needs_a_reflection():
    """A section flipped over: a proper similarity fits badly, a reflection exactly."""
    a = blob()
    mirrored = a * [-1.0, 1.0]
    proper = cyclic_similarity_match(a, mirrored)
    either = cyclic_similarity_match(a, mirrored, allow_reflection=True)
    assert proper.residual > 0.1
    assert either.reflected
    assert either.reversed is False
    assert either.residual < 1e-9
    assert proper.residuals.shape == (2, len(a))


@pytest.mark.parametrize(
    ("a", "b", "message"),
    [
        (np.zeros((10, 2)), blob(10), "contour a has all its points at one place"),
        (blob(10), blob(12), "same number of points, got 10 and 12"),
        (blob(10)[:2], blob(10)[:2], "a needs at least 3 points"),
        (np.full((5, 2), np.nan), blob(5), "a has NaN or infinite coordinates at rows 0, 1"),
    ],
)
def test_bad_contours_are_named(a, b, message):
    with pytest.raises(ValueError, match=message):
        cyclic_similarity_match(a, b)


# --- match_contours / match_sections ------------------------------------------------------

from sectiontps.correspondence import match_contours, match_sections  # noqa: E402


def squash(points, factor, angle_deg):
    """Compress along a cutting direction, as a microtome does."""
    u = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    c = points.mean(axis=0)
    d = points - c
    return c + d - (1 - factor) * np.outer(d @ u, u)


def test_rotated_shifted_section_with_a_bulge_comes_back_within_half_a_degree():
    """The user's case: a neighbour turned 60 degrees, shifted (200, 50), bulging on one side."""
    a = blob(150)
    t = np.linspace(0, 2 * np.pi, 150, endpoint=False)
    bulged = a * (1 + 0.08 * np.exp(-(((t - 2.0) / 0.3) ** 2)))[:, None]
    b = np.roll(similarity(bulged, 60, 1.0, (200, 50)), 41, axis=0)
    m = match_contours(a, b)
    assert not m.failed, m.reasons
    assert abs(m.rotation_deg - 60) < 0.5
    assert m.scale == pytest.approx(1.0, abs=0.02)
    assert m.fixed.shape == m.moving.shape == (128, 2)
    # every pair lands on the moving outline near the true image of its fixed point
    truth = similarity(a, 60, 1.0, (200, 50))
    nearest = np.min(np.hypot(*(m.moving[:, None] - truth[None]).transpose(2, 0, 1)), axis=1)
    assert np.median(nearest) < 2.0


def test_exact_copy_matches_exactly_whatever_the_sampling():
    a = blob(73)
    b = np.roll(similarity(a, -135, 0.7, (-30, 12)), 29, axis=0)
    m = match_contours(a, b)
    assert m.residual < 1e-4
    assert m.converged
    assert (m.rotation_deg + 135 + 180) % 360 - 180 == pytest.approx(0, abs=0.01)
    assert m.scale == pytest.approx(0.7, rel=1e-4)


def test_a_flipped_over_section_is_reported_mirrored_and_failed():
    a = blob()
    m = match_contours(a, similarity(a * [-1.0, 1.0], 25, 1.0, (10, 10)))
    assert m.mirrored
    assert m.failed
    assert "mirror image" in m.reasons[0]
    assert m.reflected_residual < m.proper_residual


def test_a_circle_has_no_rotation_and_says_so():
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)]) * 30
    noisy = circle + np.random.default_rng(1).normal(0, 0.3, circle.shape)
    m = match_contours(circle, similarity(noisy, 40, 1.0, (5, 5)))
    assert m.ambiguity > 0.8
    assert m.failed
    assert any("ambiguous rotation" in r for r in m.reasons)


def test_hand_landmarks_take_precedence_and_anchor_the_rest():
    """A 180-degree symmetric outline is ambiguous alone; two landmarks settle it."""
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    a = np.column_stack([40 * np.cos(t), 20 * np.sin(t) + 3 * np.sin(3 * t)])
    b = similarity(a, 170, 1.0, (0, 0))  # 170 degrees: nearly the 180-degree twin
    b = np.roll(b, 15, axis=0)
    alone = match_contours(a, b)
    assert alone.failed
    anchored = match_contours(a, b, landmarks=np.array([[0, 15], [60, 75]]))
    assert (anchored.rotation_deg - 170 + 180) % 360 - 180 == pytest.approx(0, abs=0.5)
    # the landmarks themselves are pairs, exactly
    np.testing.assert_allclose(anchored.moving[0], b[15])
    row = np.flatnonzero(np.all(np.isclose(anchored.fixed, a[60]), axis=1))
    assert row.size == 1
    np.testing.assert_allclose(anchored.moving[row[0]], b[75])


@pytest.mark.parametrize(
    ("landmarks", "message"),
    [
        (np.array([[0, 200]]), "landmark vertex indices 200 are outside the moving contour"),
        (np.array([[0, 1], [0, 5]]), "indices 0 are used twice on the fixed contour"),
        (np.array([[0.5, 1.0]]), r"must be an \(p, 2\) integer array"),
        (np.array([[0, 0], [24, 48], [48, 24], [72, 72]]), "run in a different order"),
    ],
)
def test_bad_hand_landmarks_are_named(landmarks, message):
    a = blob(96)
    with pytest.raises(ValueError, match=message):
        match_contours(a, a + 1, landmarks=landmarks)


def organs(angle=0.0, shift=(0.0, 0.0), *, seed=None):
    """A section with a body outline and three organs (the two kidneys look alike)."""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    body = np.column_stack([120 * np.cos(t) + 10 * np.cos(2 * t), 70 * np.sin(t)])
    liver = blob(90) * 0.6 + [-40, 10]
    kidney = np.column_stack([12 * np.cos(t[::3]), 8 * np.sin(t[::3]) + 2 * np.cos(2 * t[::3])])
    parts = {
        "body": body,
        "liver": liver,
        "kidney_l": kidney + np.array([50, -25]),
        "kidney_r": kidney + np.array([50, 25]),
    }
    rng = np.random.default_rng(seed)
    out = []
    for name, p in parts.items():
        q = similarity(p, angle, 1.0, shift)
        if seed is not None:
            q = q + rng.normal(0, 0.2, q.shape)
        out.append((name, np.roll(q, int(rng.integers(len(q))) if seed is not None else 0, axis=0)))
    return out


def test_named_structures_are_paired_by_name_and_registered_jointly():
    fixed = organs(seed=1)
    moving = organs(-12.0, (30.0, -8.0), seed=2)[::-1]
    m = match_sections(fixed, moving)
    assert not m.failed, m.reasons
    assert set(m.names) == {"body", "liver", "kidney_l", "kidney_r"}
    assert abs(m.rotation_deg + 12) < 0.3
    np.testing.assert_array_equal(
        np.bincount(m.structure), [len(m.fixed[m.structure == i]) for i in range(4)]
    )
    # samples in proportion to perimeter: the body carries the most
    assert np.argmax(np.bincount(m.structure)) == m.names.index("body")


def test_repeated_and_missing_names_are_paired_by_position_and_reported():
    """Two kidneys of one name swap places in the list; the liver is cut away on one side."""
    fixed = [(("kidney" if n.startswith("kidney") else n), p) for n, p in organs(seed=3)]
    moving = [
        (("kidney" if n.startswith("kidney") else n), p) for n, p in organs(8.0, (5, 5), seed=4)
    ]
    moving = [moving[0], moving[3], moving[2]]  # no liver; kidneys in the other order
    m = match_sections(fixed, moving)
    assert m.unmatched_fixed == ("liver",)
    assert m.unmatched_moving == ()
    assert abs(m.rotation_deg - 8) < 0.3
    # the left kidney went to the left kidney (fixed index 2 -> moving index 2)
    assert (2, 2) in m.pairs
    assert (3, 1) in m.pairs


def test_unnamed_contours_are_paired_by_position():
    fixed = [p for _, p in organs(seed=5)]
    moving = [p for _, p in organs(-20.0, (40, 0), seed=6)]
    moving = [moving[2], moving[0], moving[3], moving[1]]
    m = match_sections(fixed, moving)
    assert sorted(m.pairs) == [(0, 1), (1, 3), (2, 0), (3, 2)]
    assert abs(m.rotation_deg + 20) < 0.3


def test_nothing_in_common_is_a_reported_failure_not_an_exception():
    m = match_sections({"liver": blob()}, {"heart": blob()})
    assert m.failed
    assert "no structure of the moving section (heart)" in m.reasons[0]
    assert m.fixed.shape == (0, 2)


def test_inputs_are_not_modified():
    fixed, moving = organs(seed=7), organs(5.0, seed=8)
    before = [p.copy() for _, p in fixed + moving]
    match_sections(fixed, moving)
    for (_, p), q in zip(fixed + moving, before, strict=True):
        np.testing.assert_array_equal(p, q)


@settings(max_examples=15, deadline=None)
@given(angle=st.floats(-170, 170), shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)))
def test_joint_rotation_is_recovered_for_any_turn(angle, shift):
    m = match_sections(organs(seed=9), organs(angle, shift, seed=10))
    assert not m.failed
    assert abs((m.rotation_deg - angle + 180) % 360 - 180) < 0.3


def fingered(finger: float, count: int = 600) -> np.ndarray:
    """A lobed outline with a thin finger of ``finger`` units growing out of it (0: none)."""
    t = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = 80 * (1 + 0.15 * np.cos(3 * t + 0.4) + 0.08 * np.cos(5 * t + 1.1) + 0.05 * np.sin(2 * t))
    r = r + finger * np.exp(-(((t - 1.0) / 0.07) ** 2))
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


@pytest.mark.parametrize("finger", [80.0, 240.0, 320.0])
def test_outline_that_grows_a_limb_is_matched_on_the_part_that_did_not_change(finger):
    """A limb as long as the outline is wide shifts every sample after it along the perimeter.

    Matched by arc length alone the rest of the outline lands in the wrong
    place and a wrong turn fits well enough to pass unflagged (-62 degrees
    for the 240-unit finger); half-outlines matched anywhere along the
    moving outline find the true one.
    """
    plain = fingered(0.0)
    grown = np.roll(similarity(fingered(finger), 70.0, 1.0, (30, -20)), 57, axis=0)
    m = match_contours(plain, grown)
    assert not m.failed, m.reasons
    assert abs((m.rotation_deg - 70.0 + 180) % 360 - 180) < 0.5
    # and the other way round (the fixed outline has the limb): found or flagged, never wrong
    back = match_contours(grown, plain)
    assert back.failed or abs((back.rotation_deg + 70.0 + 180) % 360 - 180) < 0.5


def _frog(tissue: str, z: int):
    """Outlines of one tissue on frog slices z and z + 1 (bench/outlines.py, pyvista's frog)."""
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


def test_a_kidney_that_changed_shape_by_half_stays_flagged_whichever_way_round():
    """Real frog kidney outlines (slices 30 and 31) that changed shape by half between slices.

    The true turn is 151.3 degrees; the 180-degree twin fits about as well
    in either direction (matched the other way round it used to replace
    the right answer and pass unflagged, 176 degrees wrong). Whichever
    answer is kept, the pair must stay flagged: the outlines do not fix
    the rotation, or the two directions disagree.
    """
    from sectiontps import RigidTransform
    from sectiontps.correspondence import match_contours

    fixed, neighbour = _frog("kidney", 30)
    mount = RigidTransform(151.3200832871422, (29.968635430235707, 19.836986109450933))
    m = match_contours(fixed, np.roll(mount(neighbour), 57, axis=0))
    assert m.failed
    assert not m.rotation_determined or any("the two directions disagree" in r for r in m.reasons)
    assert m.ambiguity > 0.7
    assert any("ambiguous rotation" in r for r in m.reasons), m.reasons


@pytest.mark.parametrize(("tissue", "z"), [("liver", 38), ("stomach", 72), ("intestine", 62)])
def test_max_rotation_settles_an_outline_that_fits_itself_turned_half_round(tissue, z):
    """Real frog organs whose neighbour fits a 180-degree turn about as well as the truth.

    Without a limit the answer may be half a turn off (the liver's twin
    really fits better, on both outlines' trimmed cost); told that the
    slides were laid within 45 degrees of each other, the matching finds
    the true turn, unflagged.
    """
    from sectiontps import RigidTransform
    from sectiontps.correspondence import match_contours

    fixed, neighbour = _frog(tissue, z)
    mount = RigidTransform(15.0, (12.0, -30.0))
    moving = np.roll(mount(neighbour), 40, axis=0)
    free = match_contours(fixed, moving)
    off = abs((free.rotation_deg - 15.0 + 180) % 360 - 180)
    assert off < 10 or off > 170 or free.failed  # the truth, its twin, or flagged
    settled = match_contours(fixed, moving, max_rotation=45)
    assert not settled.failed, settled.reasons
    assert abs(settled.rotation_deg - 15.0) < 10


@settings(max_examples=25, deadline=None)
@given(angle=st.floats(-179, 179), limit=st.floats(10, 180), offset=st.integers(0, 95))
@pytest.mark.slow  # 6.8 s of CPU
def test_max_rotation_is_never_exceeded_by_an_answer_that_passes(angle, limit, offset):
    """An answer that passes turns by at most max_rotation; a turn within it is recovered."""
    from sectiontps.correspondence import match_contours

    a = blob()
    b = np.roll(similarity(a, angle, 1.1, (40, -25)), -offset, axis=0)
    m = match_contours(a, b, max_rotation=limit)
    assert m.failed or abs(m.rotation_deg) <= limit + 1e-9
    if abs(angle) <= limit - 1:
        assert not m.failed, m.reasons
        assert abs(m.rotation_deg - angle) < 0.5
    elif abs(angle) > limit + 10:
        assert m.failed


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        (0, ValueError, r"max_rotation must be in \(0, 180\] degrees \(or None: any turn\), got 0"),
        (-30.0, ValueError, "got -30.0"),
        (181, ValueError, "got 181"),
        (float("nan"), ValueError, "got nan"),
        ("45", TypeError, "max_rotation must be a number of degrees in \\(0, 180\\] or None, got '45'"),
        (True, TypeError, "got True"),
    ],
)
def test_bad_max_rotation_is_refused_naming_the_value(value, error, message):
    from sectiontps.correspondence import match_contours

    with pytest.raises(error, match=message):
        match_contours(blob(), blob(), max_rotation=value)


def test_match_options_are_checked_by_name_and_value():
    from sectiontps.correspondence import check_match_options

    assert check_match_options(None) == {}
    assert check_match_options({"max_iter": 5.0, "refine": False}) == {"max_iter": 5, "refine": False}
    with pytest.raises(TypeError, match=r"unknown match option\(s\) \['landmarks', 'size'\]"):
        check_match_options({"size": 3, "landmarks": {}})
    with pytest.raises(ValueError, match="model must be one of 'similarity', 'affine', got 'rigid'"):
        check_match_options({"model": "rigid"})
    with pytest.raises(ValueError, match=r"max_iter must be an integer >= 1, got 2\.5"):
        check_match_options({"max_iter": 2.5})
    with pytest.raises(TypeError, match="refine must be True or False, got 1"):
        check_match_options({"refine": 1})
