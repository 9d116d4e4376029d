"""A known microtome compression, undone in the aligned stack.

Cutting shortens every section along the knife's direction by a factor the
user measures (section height / block face height); neighbours are shortened
alike, so no registration can see it. The sections are mounted afterwards,
each turned its own way, so the knife's direction is one direction only in
the aligned stack (the reference section's frame), not in the images.
Undone there, the stack has the right areas and shapes; left in, every area
and volume is that factor too small.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
from hypothesis import given
from hypothesis import strategies as st
from vtkmodules.vtkIOXML import vtkXMLMultiBlockDataReader

from sectiontps import RigidTransform, signed_area
from sectiontps.app.cli import main
from sectiontps.filters.loft import LoftSections
from sectiontps.filters.stack import StackRegistration, reconstruct
from sectiontps.stack import StackWarning, check_compression, decompress, register_stack

DATA = Path(__file__).resolve().parents[2] / "data"
FACTOR, BLOCK = 0.8, 30.0  # the knife's direction in the block


def compress(points, factor, direction_deg, center):
    """What the knife does: ``c + (I - (1 - s) u u^T)(x - c)``."""
    a = np.radians(direction_deg)
    u = np.array([np.cos(a), np.sin(a)])
    offset = np.asarray(points, float) - center
    return center + offset - (1 - factor) * np.outer(offset @ u, u)


def outline(z: float) -> np.ndarray:
    """The true cross-section at z: an ellipse, lopsided so no turn maps it onto itself.

    Its size changes along z, its shape does not, so neighbours register
    exactly and what remains is the compression's doing.
    """
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    size = 1 - 0.002 * (z - 12) ** 2
    bump = 1 + 0.3 * np.exp(-4 * (1 - np.cos(t - 0.7)))
    return size * np.column_stack([45 * np.cos(t), 28 * np.sin(t)]) * bump[:, None]


def synthetic_stack(n=9, seed=3, factor=FACTOR, wobble=0.0):
    """Cut at ``factor`` along BLOCK, then mounted (rotated <= 40 deg, shifted <= 20).

    Returns the stack as acquired, the true outlines as mounted (uncompressed)
    and the mountings. ``wobble`` changes the shape from section to section.
    """
    rng = np.random.default_rng(seed)
    mounts = [RigidTransform(rng.uniform(-40, 40), rng.uniform(-20, 20, 2)) for _ in range(n)]
    t = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    stack, truth = [], []
    for k, mount in enumerate(mounts):
        section = outline(3.0 * k) * (1 + wobble * np.sin(3 * t + k))[:, None]
        cut = compress(section, factor, BLOCK, section.mean(axis=0))
        stack.append((3.0 * k, {"organ": mount(cut)}))
        truth.append(mount(section))
    return stack, truth, mounts


def reference_direction(mounts, position=None):
    """The knife's direction in the reference section's frame (the middle one by default)."""
    return BLOCK + mounts[(len(mounts) - 1) // 2 if position is None else position].angle_deg


def wrapped(degrees):
    return (np.asarray(degrees) + 180.0) % 360.0 - 180.0


def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance of the points of ``a`` from the point set ``b``."""
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1).mean())


@pytest.mark.slow  # 5.3 s of CPU
def test_a_stack_cut_then_mounted_gets_its_shapes_back_from_the_aligned_frame_correction():
    stack, truth, mounts = synthetic_stack()
    direction = reference_direction(mounts)
    plain = register_stack(stack, method="procrustes")
    fixed = register_stack(stack, method="procrustes", compression=(FACTOR, direction))
    # the former correction: one direction stretched in every acquired image
    in_images = [
        (z, {"organ": decompress(s["organ"], FACTOR, direction, s["organ"].mean(axis=0))})
        for z, s in stack
    ]
    with warnings.catch_warnings():
        # neighbours stretched along different directions of the block do not
        # even all register (ambiguous rotations): another way it went wrong
        warnings.simplefilter("ignore", StackWarning)
        one_pass = register_stack(in_images, method="procrustes")
    assert fixed.compression == (FACTOR, direction)
    assert fixed.options["compression"] == (FACTOR, direction)
    assert plain.compression is None
    assert plain.cutting_directions == ()
    ref = fixed.sections[fixed.reference].index
    assert plain.sections[plain.reference].index == ref == 4
    errors = {"plain": [], "one pass": [], "fixed": []}
    for k in range(len(stack)):
        # the ideal aligned section: the true outline in the reference's frame
        ideal = mounts[ref](mounts[k].inverse()(truth[k]))
        for key, result in (("plain", plain), ("one pass", one_pass), ("fixed", fixed)):
            aligned = result.aligned(k)[0][1][:, :2]
            ratio = abs(signed_area(aligned)) / abs(signed_area(ideal))
            # the shape and its turn; where a section of another size sits is
            # the registration's business, not the compression's
            shape = mean_distance(aligned - aligned.mean(axis=0), ideal - ideal.mean(axis=0))
            errors[key].append((ratio, shape))
    err = {key: np.array(values) for key, values in errors.items()}
    print(", ".join(f"{key}: area ratio {e[:, 0].mean():.4f}, centred outline's distance from "
                    f"the truth up to {e[:, 1].max():.3f}" for key, e in err.items()))
    np.testing.assert_allclose(err["plain"][:, 0], FACTOR, rtol=1e-9)  # rigid moves keep areas
    # a stretch gives the area back whatever its direction; only the right one the shape
    np.testing.assert_allclose(err["one pass"][:, 0], 1.0, rtol=1e-9)
    np.testing.assert_allclose(err["fixed"][:, 0], 1.0, rtol=1e-9)
    assert err["fixed"][:, 1].max() < 0.1
    assert err["plain"][:, 1].min() > 2.0
    # the reference's own frame is the only one where the former correction was right
    wrong = np.delete(err["one pass"][:, 1], ref)
    assert err["one pass"][ref, 1] < 0.1
    assert wrong.min() > 0.5
    assert wrong.max() > 3.0
    table = fixed.table()
    np.testing.assert_allclose(table["Compression"], FACTOR)
    np.testing.assert_allclose(table["CuttingDirectionDeg"], direction)
    np.testing.assert_allclose(plain.table()["Compression"], 1.0)
    np.testing.assert_allclose(plain.table()["SectionCuttingDirectionDeg"], 0.0)


@pytest.mark.parametrize("drift", ["none", "trend"])
def test_each_section_is_stretched_along_the_knife_turned_by_its_first_pass_alignment(drift):
    stack, _, mounts = synthetic_stack(n=7)
    direction = reference_direction(mounts)
    done = []
    result = register_stack(
        stack, method="procrustes", drift=drift, compression=(FACTOR, direction),
        progress=done.append,
    )
    first = register_stack(stack, method="procrustes", drift=drift)
    expected = wrapped([direction - t.angle_deg for t in first.transforms])
    np.testing.assert_allclose(result.cutting_directions, expected, atol=1e-9)
    np.testing.assert_allclose(result.table()["SectionCuttingDirectionDeg"], expected, atol=1e-9)
    if drift == "none":
        # registration is exact here: that is the knife's direction in each image
        truth = wrapped([BLOCK + m.angle_deg for m in mounts])
        np.testing.assert_allclose(result.cutting_directions, truth, atol=1e-6)
    assert (done[0], done[-1]) == (0.0, 1.0)
    assert np.all(np.diff(done) >= 0)
    for k, (_, structures) in enumerate(stack):
        corrected = result.decompressed(k, structures["organ"])
        np.testing.assert_allclose(corrected, result.sections[k].structures[0][1])
        np.testing.assert_allclose(result.transforms[k](corrected), result.aligned(k)[0][1][:, :2])


@pytest.mark.slow  # 4.2 s of CPU
def test_the_result_is_the_corrected_aligned_sections_registered_again_and_composed():
    """What the correction means, done by hand: align, stretch in the aligned frame, align again."""
    stack, _, mounts = synthetic_stack(n=7, seed=11, wobble=0.03)
    direction = reference_direction(mounts)
    result = register_stack(stack, compression=(FACTOR, direction))
    first = register_stack(stack)
    corrected = []
    for k, (z, _) in enumerate(stack):
        aligned = first.aligned(k)[0][1][:, :2]
        corrected.append((z, {"organ": decompress(aligned, FACTOR, direction, aligned.mean(axis=0))}))
    second = register_stack(corrected, input_aligned=False)  # aligned already: chained all the same
    assert second.failed == result.failed == ()
    assert max(abs(t.angle_deg) for t in second.transforms) > 0.01  # it did correct something
    size = np.ptp(corrected[0][1]["organ"])
    for k in range(len(stack)):
        np.testing.assert_allclose(
            result.aligned(k)[0][1], second.aligned(k)[0][1], rtol=0, atol=1e-7 * size
        )
        # the composed map: the second pass's correction after the first pass's alignment
        composed = second.transforms[k] @ first.transforms[k]
        np.testing.assert_allclose(
            result.transforms[k].matrix, composed.matrix, rtol=0, atol=1e-8 * size
        )


coordinates = st.floats(-1e4, 1e4, allow_nan=False)


@given(
    points=st.lists(st.tuples(coordinates, coordinates), min_size=1, max_size=30),
    factor=st.floats(0.05, 1.0),
    direction=st.floats(-720.0, 720.0),
    center=st.tuples(coordinates, coordinates),
)
def test_decompress_inverts_the_knife_exactly(points, factor, direction, center):
    x = np.array(points)
    c = np.array(center)
    back = decompress(compress(x, factor, direction, c), factor, direction, c)
    np.testing.assert_allclose(back, x, rtol=0, atol=1e-9 * (1 + np.abs(x - c).max()) / factor)
    # across the cut nothing moves
    a = np.radians(direction)
    across = np.array([-np.sin(a), np.cos(a)])
    stretched = decompress(x, factor, direction, c)
    np.testing.assert_allclose((stretched - c) @ across, (x - c) @ across, atol=1e-7)


@given(factor=st.floats(0.05, 1.0), direction=st.floats(-360.0, 360.0))
def test_decompress_multiplies_areas_by_one_over_the_factor(factor, direction):
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 7.0], [0.0, 7.0]])
    area = signed_area(decompress(square, factor, direction, (3.0, -2.0)))
    assert area == pytest.approx(70.0 / factor, rel=1e-12)


@pytest.mark.parametrize(
    ("compression", "shown"),
    [
        ((0.0, 30.0), "got 0.0"),
        ((1.5, 30.0), "got 1.5"),
        ((-0.9, 30.0), "got -0.9"),
        ((float("nan"), 30.0), "got nan"),
        ((0.9, float("inf")), "got inf"),
        ((0.9,), "got (0.9,)"),
        ("0.9", "got '0.9'"),
        ((0.9, "north"), "got (0.9, 'north')"),
    ],
)
def test_bad_compressions_are_refused_naming_the_value(compression, shown):
    stack, _, _ = synthetic_stack(n=3)
    with pytest.raises(ValueError, match=re.escape(shown)) as error:
        register_stack(stack, compression=compression)
    assert "compression" in str(error.value)
    with pytest.raises(ValueError, match="ompression"):
        reconstruct([], compression=compression)


def test_factor_one_is_no_correction():
    assert check_compression(None) is None
    assert check_compression((1, 45)) is None
    stack, _, _ = synthetic_stack(n=3)
    result = register_stack(stack, method="procrustes", compression=(1.0, 45.0))
    assert result.compression is None
    np.testing.assert_array_equal(result.sections[0].structures[0][1], stack[0][1]["organ"])


def write_vtm(stack, path: Path) -> Path:
    blocks = pv.MultiBlock()
    for z, structures in stack:
        pts = structures["organ"]
        poly = pv.PolyData(np.column_stack([pts, np.full(len(pts), z)]),
                           lines=np.r_[len(pts) + 1, np.arange(len(pts)), 0])
        poly.cell_data["StructureName"] = np.array(["organ"])
        blocks.append(poly, f"section {z:g}")
    blocks.save(path)
    return path


def test_stack_registration_compression_in_a_vtk_pipeline(tmp_path):
    stack, truth, mounts = synthetic_stack()
    direction = reference_direction(mounts)
    reader = vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(write_vtm(stack, tmp_path / "cut.vtm")))
    registration = StackRegistration()
    registration.SetMethod("procrustes")
    registration.SetInputConnection(reader.GetOutputPort())
    loft = LoftSections()
    loft.SetInputConnection(registration.GetOutputPort(0))
    assert registration.GetCompression() == (1.0, 0.0)
    loft.Update()
    plain_volume = loft.GetOutput().GetFieldData().GetArray("Volume").GetValue(0)

    registration.SetCompression(FACTOR, direction)
    mtime = registration.GetMTime()
    registration.SetCompression(FACTOR, direction)
    assert registration.GetMTime() == mtime  # Modified only on change
    assert registration.GetCompression() == (FACTOR, direction)
    with pytest.raises(ValueError, match=r"Compression factor must be in \(0, 1\].*got 1\.2"):
        registration.SetCompression(1.2, direction)
    with pytest.raises(ValueError, match="Compression cutting direction must be a finite angle"):
        registration.SetCompression(FACTOR, float("nan"))
    assert registration.GetCompression() == (FACTOR, direction)
    registration.SetCompression(FACTOR, direction)  # a refused value fails the runs until set right
    loft.Update()
    volume = loft.GetOutput().GetFieldData().GetArray("Volume").GetValue(0)
    print(f"lofted volume with / without the correction: {volume / plain_volume:.4f}")
    assert volume / plain_volume == pytest.approx(1 / FACTOR, rel=0.01)

    aligned = pv.wrap(registration.GetOutputDataObject(0))
    result = registration.result
    table = registration.GetOutputDataObject(1)
    own = table.GetColumnByName("SectionCuttingDirectionDeg")
    for k in range(aligned.n_blocks):
        block = aligned[k]
        np.testing.assert_allclose(block.field_data["Compression"], [[FACTOR, direction]])
        assert own.GetValue(k) == pytest.approx(result.cutting_directions[k])
        points = np.asarray(block.points)
        area = abs(signed_area(points[:, :2]))
        assert area == pytest.approx(abs(signed_area(truth[k])), rel=1e-9)
        np.testing.assert_allclose(points[:, 2], stack[k][0])
        # the output is the corrected section in the reference frame...
        ideal = mounts[4](mounts[k].inverse()(truth[k]))
        assert mean_distance(points[:, :2] - points[:, :2].mean(axis=0),
                             ideal - ideal.mean(axis=0)) < 0.1
        # ... and AlignedRigidMatrix the section's whole turn, applied to its corrected points
        matrix = np.asarray(block.field_data["AlignedRigidMatrix"]).reshape(4, 4)
        corrected = result.decompressed(k, stack[k][1]["organ"])
        np.testing.assert_allclose(corrected @ matrix[:2, :2].T + matrix[:2, 3], points[:, :2],
                                   atol=1e-9)
        turn = np.degrees(np.arctan2(matrix[1, 0], matrix[0, 0]))
        assert wrapped(turn - (mounts[4].angle_deg - mounts[k].angle_deg)) == pytest.approx(
            0, abs=1e-6)


def demo_volumes(surface) -> dict[str, float]:
    names = [str(n) for n in surface.field_data["StructureName"]]
    return dict(zip(names, map(float, surface.field_data["Volume"]), strict=True))


@pytest.mark.slow
def test_demo_with_its_nominal_compression_lofts_closer_to_the_true_volumes(demo_reconstruction):
    """``sectiontps reconstruct`` on the demo undoes its nominal compression by default."""
    truth = json.loads((DATA / "demo_truth.json").read_text())
    factor = float(np.mean([s["compression"] for s in truth["sections"]]))
    middle = truth["sections"][24]  # all 49 demo sections have contours
    block = middle["cutting_direction_deg"]
    direction = block + middle["rotation_deg"]  # stored = T(D(true)): the knife turns with T
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the demo's flagged sections; tested elsewhere
        _, plain, _ = reconstruct(pv.read(DATA / "demo_stack.vtm"))
    done, out = demo_reconstruction
    assert done.returncode == 0, done.stderr[-3000:]
    said = done.stdout
    assert f"the demo: using its nominal compression {factor:.4f}" in said
    assert (f"cutting direction {direction:.2f} deg (the block's {block:.2f} deg turned by the "
            f"{middle['rotation_deg']:.2f} deg mounting of the reference section_074)") in said
    summary = json.loads((out / "summary.json").read_text())
    assert summary["compression"] == pytest.approx([factor, direction])
    aligned = pv.read(out / "aligned.vtm")
    assert aligned[0].field_data["Compression"][0] == pytest.approx([factor, direction])
    before = demo_volumes(plain)
    after = demo_volumes(pv.read(out / "surface.vtp"))
    for name, reference in truth["reference_surfaces"].items():
        was, now = before[name] / reference["volume"], after[name] / reference["volume"]
        print(f"{name}: lofted / true volume {was:.3f} without, {now:.3f} with the correction")
        assert abs(1 - now) < abs(1 - was), name


def test_the_demo_default_direction_follows_the_reference_section(tmp_path, capsys):
    sections = json.loads((DATA / "demo_truth.json").read_text())["sections"]
    blocked = tmp_path / "a file"  # an output folder that cannot be made: nothing is run
    blocked.write_text("")
    assert main(["reconstruct", "--reference", "10", "-o", str(blocked)]) == 2
    direction = sections[10]["cutting_direction_deg"] + sections[10]["rotation_deg"]
    said = capsys.readouterr().out
    assert f"cutting direction {direction:.2f} deg" in said
    assert f"mounting of the reference {sections[10]['name']})" in said


def test_cli_refuses_bad_compressions_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    for args in (["--compression", "1.5", "--cutting-direction", "10"],
                 ["--compression", "0", "--cutting-direction", "10"],
                 ["--cutting-direction", "inf", "--compression", "0.9"],
                 [str(DATA / "demo_stack.vtm"), "--compression", "0.9"],
                 [str(DATA / "demo_stack.vtm"), "--cutting-direction", "20"],
                 ["--reference", "49"]):
        assert main(["reconstruct", *args, "-o", str(out)]) == 2, args
        assert not out.exists()
    err = capsys.readouterr().err
    assert "--compression must be in (0, 1] (section height / block face height), got 1.5" in err
    assert "--compression must be in (0, 1] (section height / block face height), got 0.0" in err
    assert "--cutting-direction must be a finite angle" in err
    assert "--compression needs --cutting-direction" in err
    assert "--cutting-direction needs --compression" in err
    assert "--reference 49 is not a section of" in err
    assert "0 to 48" in err
