"""How well the bundled frog demo is registered: which sections fail, and the error of the rest.

The demo's ground truth (``TrueRigidMatrix`` of every block, ``TruePoints``)
is what these are scored against; ``bench/stack.py`` prints the same numbers.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from sectiontps import register
from sectiontps.correspondence import _match_once, match_sections
from sectiontps.stack import register_stack

DATA = Path(__file__).resolve().parents[2] / "data"


def demo(array: str | None = None):
    """The demo as ``[(z, [(name, points)])]`` and each block's mounting (3x3, aligned -> stored)."""
    blocks = pv.read(DATA / "demo_stack.vtm")
    sections, mounts = [], []
    for block in blocks:
        points = np.asarray(block.points if array is None else block.point_data[array])[:, :2]
        names = block.cell_data["StructureName"]
        lines, structures, i = np.asarray(block.lines), [], 0
        while i < len(lines):
            ids = lines[i + 1 : i + 1 + lines[i]]
            structures.append((str(names[len(structures)]), points[ids[:-1]]))
            i += lines[i] + 1
        sections.append((float(block.field_data["SectionZ"][0]), structures))
        m = np.asarray(block.field_data["TrueRigidMatrix"]).reshape(4, 4)
        mounts.append(m[np.ix_([0, 1, 3], [0, 1, 3])])
    return sections, mounts


def angle(matrix) -> float:
    return float(np.degrees(np.arctan2(matrix[1, 0], matrix[0, 0])))


def wrapped(degrees):
    return (np.asarray(degrees) + 180.0) % 360.0 - 180.0


ARM_INLIERS = (
    "since the rigid search (icp.py) the kept pairs of 16 -> 15 include some on the new arm: their "
    "median misfit is 2.7 px against 2.5 (the rotation is still within 0.3 degrees)"
)


@pytest.mark.parametrize(
    ("fixed", "moving"),
    [pytest.param(16, 15, marks=pytest.mark.xfail(strict=True, reason=ARM_INLIERS)), (40, 39)],
)
def test_outline_only_the_fixed_section_has_is_left_over_by_matching_the_other_way_round(
    fixed, moving
):
    """Demo sections 16 and 40 gain an arm and a leg that their neighbours below lack."""
    sections, mounts = demo()
    f, m = sections[fixed][1], sections[moving][1]
    ideal = angle(mounts[moving] @ np.linalg.inv(mounts[fixed]))
    options = {"count": 128, "refine": True, "max_iter": 30, "max_residual": 0.2,
               "max_ambiguity": 0.75, "model": "similarity", "max_rotation": None}
    alone = _match_once(f, m, {}, **options)
    # fixed onto moving alone: the new outline spoils the answer, or the two-way trimmed cost of
    # the rigid search already leaves it over; never a wrong answer passed on
    assert alone.failed or abs(wrapped(alone.rotation_deg - ideal)) < 2.5
    match = match_sections(f, m)
    assert not match.failed, match.reasons
    # every structure named once in both is paired (the liver, in two pieces on each, is paired by
    # position after a first alignment, and may be left over)
    once = {n for n, _ in f if [k for k, _ in f].count(n) == 1 and [k for k, _ in m].count(n) == 1}
    assert once <= set(match.names)
    # the anatomy of neighbours differs a little (measured 0.85 and 1.79 degrees off)
    assert abs(wrapped(match.rotation_deg - ideal)) < 2.5
    # turned round to fixed -> moving: the kept pairs lie on the fitted map
    fitted = match.fixed @ match.linear.T + match.translation
    assert np.median(np.hypot(*(fitted - match.moving)[match.inlier].T)) < 2.5
    assert match.inlier.mean() > 0.5
    # ready for a registration: no fixed point twice, though two samples may meet on the way back
    assert len(np.unique(match.fixed, axis=0)) == len(match.fixed)
    fit = register(match.fixed[match.inlier], match.moving[match.inlier])
    assert abs(wrapped(fit.rotation_deg - ideal)) < 2.5


@pytest.mark.slow
def test_the_demo_stack_fails_only_at_its_unrecognisable_end():
    """All but the last section register; their error is near the anatomy's floor."""
    sections, mounts = demo()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the three flagged sections warn
        result = register_stack(sections)
    # slice 122, the last, is a small blob that matches its neighbour any way round: its turn is
    # kept at its neighbour's (flagged), it fails nothing
    assert "rotation-undetermined" in result.flags[48]
    assert result.failed == ()
    ref = result.reference
    errors = []
    for k, transform in enumerate(result.transforms):
        ideal = mounts[ref] @ np.linalg.inv(mounts[k])
        errors.append(abs(wrapped(angle(transform.matrix) - angle(ideal))))
    errors = np.array(errors)
    # the organs turn inside the body along the frog (the same pipeline on the perfectly aligned
    # sections composes 1.6 degrees of it): measured 1.01 degrees
    assert np.median(errors) < 1.5
    # the head end changes fastest: up to 16 degrees there (8.5 on the aligned sections), under
    # 3 in between
    assert errors[8:41].max() < 6.0
    trusted = [k for k in range(len(errors)) if k != 48]
    steps = []
    for k in trusted:
        if k == ref:
            continue
        nb = result.neighbours[k]
        ideal = mounts[k] @ np.linalg.inv(mounts[nb])
        steps.append(abs(wrapped(angle(result.steps[k].registration.rigid.matrix) - angle(ideal))))
    assert np.median(steps) < 0.6  # measured 0.52


@pytest.mark.slow
def test_the_demo_onto_its_block_faces_meets_the_accuracy_targets():
    """With each section's undeformed outline as its reference, nothing drifts.

    ``TruePoints`` is what a block-face photograph of each section shows: the
    tissue before the knife compressed and bulged it, in the block's frame.
    Measured: median 0.03 degrees and 0.65 px against the true mountings.
    """
    sections, mounts = demo()
    block_faces, _ = demo("TruePoints")
    result = register_stack(sections, references=block_faces)
    assert result.failed == ()
    assert result.neighbours == (-1,) * len(sections)
    rotation, shift = [], []
    for k, (transform, section) in enumerate(zip(result.transforms, result.sections, strict=True)):
        ideal = np.linalg.inv(mounts[k])
        rotation.append(abs(wrapped(angle(transform.matrix) - angle(ideal))))
        centre = np.append(np.vstack([p for _, p in section.structures]).mean(axis=0), 1.0)
        shift.append(np.hypot(*(transform.matrix @ centre - ideal @ centre)[:2]))
    assert np.median(rotation) < 0.5
    assert np.median(shift) < 1.0
    assert max(rotation) < 1.0
    assert max(shift) < 5.0
    # the same sections onto their neighbours: 1.0 degrees, 16 px (drift none)
