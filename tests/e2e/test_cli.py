"""The command line as a user runs it: real files in, real files out, exit codes.

Most runs call the command line's ``main`` in this process (the
``sectiontps_cli`` fixture: what the console script runs, without a new
Python and VTK import each time); the bundled pair and a mirrored section
run the installed ``sectiontps`` console script in a new process, for its
outputs and its exit code.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from sectiontps.data import SAMPLE_FIXED, SAMPLE_MOVING  # noqa: E402

DATASETS = Path(
    os.environ.get("SECTIONTPS_DATASETS", Path(__file__).resolve().parents[2].parent / "shared" / "datasets")
)


#: The installed console script, as a user runs it (beside this interpreter in a venv).
SECTIONTPS = shutil.which("sectiontps", path=str(Path(sys.executable).parent)) or "sectiontps"


def run(*args, cwd=None):
    return subprocess.run(
        [SECTIONTPS, *map(str, args)],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        timeout=300,
    )


def _png_is_a_picture(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as picture:
        pixels = np.asarray(picture.convert("RGB"))
    assert pixels.shape[0] > 300
    assert pixels.shape[1] > 300
    assert (pixels < 200).any(axis=2).mean() > 0.01  # something drawn on the white page


@pytest.fixture(scope="module")
def bundled_pair(tmp_path_factory):
    """One run of the installed console script on the bundled pair: its result and output folder."""
    out = tmp_path_factory.mktemp("bundled") / "pair"
    return run("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out), out


@pytest.mark.slow  # a new process, pictures and field: 5.7 s of CPU
def test_register_the_bundled_pair_writes_every_output(bundled_pair):
    done, out = bundled_pair
    assert done.returncode == 0, done.stderr
    assert "rotation 60." in done.stdout
    names = {p.name for p in out.iterdir()}
    assert names == {
        "aligned.vtp",
        "glyphs.vtp",
        "parameters.json",
        "registration.png",
        "rigid.tfm",
        "displacement.mha",
    }
    params = json.loads((out / "parameters.json").read_text())
    assert params["RotationDeg"] == pytest.approx(60, abs=1)
    aligned = pv.read(out / "aligned.vtp")
    assert "LandmarkId" in aligned.point_data
    _png_is_a_picture(out / "registration.png")


@pytest.mark.slow
def test_contours_without_landmark_ids_are_matched_not_paired_by_order(tmp_path, sectiontps_cli):
    bare = []
    for path in (SAMPLE_FIXED, SAMPLE_MOVING):
        section = pv.read(path)
        section.point_data.remove("LandmarkId")
        bare.append(tmp_path / Path(path).name)
        section.save(bare[-1])
    done = sectiontps_cli("register", *bare, "-o", tmp_path / "matched", "--no-png")
    assert done.returncode == 0, done.stderr
    assert "pairs, found by matching the contours" in done.stdout
    params = json.loads((tmp_path / "matched" / "parameters.json").read_text())
    assert params["Pairing"] == "contours"
    assert params["RotationDeg"] == pytest.approx(60, abs=2)
    done = sectiontps_cli("register", *bare, "-o", tmp_path / "ordered", "--no-png", "--pair-by-order")
    assert done.returncode == 0, done.stderr
    assert "248 pairs, paired by point order" in done.stdout
    params = json.loads((tmp_path / "ordered" / "parameters.json").read_text())
    assert params["Pairing"] == "point order"
    assert abs(params["RotationDeg"] - 60) > 30  # why it is never done unasked


@pytest.mark.slow  # the bundled pair's run
def test_the_itk_rigid_transform_maps_fixed_landmarks_as_ours(bundled_pair):
    sitk = pytest.importorskip("SimpleITK")
    done, out = bundled_pair
    assert done.returncode == 0, done.stderr
    params = json.loads((out / "parameters.json").read_text())
    # ITK's transform maps fixed -> moving points, as T(x) = R (x - C) + C + t does.
    a = np.deg2rad(params["RotationDeg"])
    r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c, t = np.asarray(params["Center"]), np.asarray(params["Translation"])
    transform = sitk.ReadTransform(str(out / "rigid.tfm"))
    fixed = pv.read(SAMPLE_FIXED)
    for x, y, _ in np.asarray(fixed.points)[::17]:
        expected = r @ ([x, y] - c) + c + t
        np.testing.assert_allclose(transform.TransformPoint((float(x), float(y))), expected, atol=1e-6)


@pytest.mark.parametrize("prefix", ["L", "Punkt_ü"])
def test_register_slicer_landmark_lists_matched_by_label(tmp_path, prefix, sectiontps_cli):
    """Lists in any order, labels in any script (Punkt_ü: pyvista refused it), give the direct answer."""
    from sectiontps.io import write_landmarks

    fixed, moving = pv.read(SAMPLE_FIXED), pv.read(SAMPLE_MOVING)
    lists = []
    rng = np.random.default_rng(0)
    for name, section in (("fixed", fixed), ("moving", moving)):
        ids = np.asarray(section.point_data["LandmarkId"])
        rows = np.flatnonzero(ids >= 0)
        rows = rows[rng.permutation(len(rows))]  # order must not matter, labels do
        path = tmp_path / f"{name}.mrk.json"
        write_landmarks(path, [f"{prefix}{i}" for i in ids[rows]], np.asarray(section.points)[rows])
        lists.append(path)
    out = tmp_path / "landmarks"
    done = sectiontps_cli("register", *lists, "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr
    params = json.loads((out / "parameters.json").read_text())
    _, _, direct = __import__("sectiontps.filters", fromlist=["register_sections"]).register_sections(
        fixed, moving
    )
    assert params["RotationDeg"] == pytest.approx(direct["RotationDeg"], abs=1e-6)


@pytest.mark.parametrize(
    ("args", "code", "words"),
    [
        (["register", "missing.vtp", SAMPLE_MOVING], 2, "does not exist"),
        (["register", SAMPLE_FIXED, SAMPLE_MOVING, "--smoothing", "-1"], 2, "--smoothing"),
        (["reconstruct", "nowhere.vtm"], 2, "does not exist"),
        (["reconstruct", "--jobs", "0"], 2, "--jobs"),
        (["reconstruct", "--max-rotation", "270"], 2, "--max-rotation must be a number of degrees in"),
        (["reconstruct", "--references", "nowhere.vtm"], 2, "references nowhere.vtm do not exist"),
        (["reconstruct", "--references", Path(SAMPLE_FIXED).parent / "demo_stack.vtm", "--drift", "trend"], 2,
         "--references needs --drift none"),
    ],
)
def test_usage_mistakes_exit_2_and_write_nothing(tmp_path, args, code, words, sectiontps_cli):
    out = tmp_path / "out"
    done = sectiontps_cli(*args, "-o", out)
    assert done.returncode == code
    assert words in done.stderr
    assert not out.exists() or not any(out.iterdir())


def test_an_unwritable_output_folder_is_refused_before_any_work(tmp_path, sectiontps_cli):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    done = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", blocker / "out")
    assert done.returncode == 2
    assert "cannot be written" in done.stderr


def test_a_mirrored_section_fails_with_exit_1_and_leaves_nothing_half_written(tmp_path):
    moving = pv.read(SAMPLE_MOVING)
    moving.points[:, 0] *= -1
    flipped = tmp_path / "flipped.vtp"
    moving.save(flipped)
    out = tmp_path / "out"
    done = run("register", SAMPLE_FIXED, flipped, "-o", out)
    assert done.returncode == 1
    assert "mirror" in done.stderr
    assert not out.exists()


@pytest.mark.slow
def test_reconstruct_the_bundled_demo(demo_reconstruction):
    done, out = demo_reconstruction
    assert done.returncode == 0, done.stderr[-3000:]
    for name in (
        "aligned.vtm",
        "surface.vtp",
        "surfaces/surface_body.stl",
        "surfaces/surface_liver.ply",
        "surfaces/surface.obj",
        "surfaces/surface.glb",
        "sections.csv",
        "sections.columns.json",
        "summary.json",
        "log.txt",
        "stack.png",
        "surface.png",
        "parameters.png",
    ):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sections"] == 49
    assert summary["open_or_non_manifold_edges"] == 0
    assert set(summary["structures"]) == {"body", "liver", "heart", "stomach", "kidney", "lung"}
    assert "ground_truth" in summary
    assert "against the demo's ground truth" in done.stdout
    rows = (out / "sections.csv").read_text().splitlines()
    assert len(rows) == 50
    for png in ("stack.png", "surface.png", "parameters.png"):
        _png_is_a_picture(out / png)


def demo_block_faces(path: Path) -> Path:
    """The demo's sections as their block faces showed them: ``TruePoints`` (undeformed, unmounted)."""
    blocks = pv.read(Path(SAMPLE_FIXED).parent / "demo_stack.vtm")
    faces = pv.MultiBlock()
    for block in blocks:
        face = block.copy()
        face.points = np.asarray(block.point_data["TruePoints"], dtype=float)
        faces.append(face, block.field_data["SectionZ"].astype(str)[0])
    faces.save(path)
    return path


@pytest.mark.slow
def test_reconstruct_the_demo_onto_its_block_faces(tmp_path, sectiontps_cli):
    faces = demo_block_faces(tmp_path / "faces.vtm")
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", "--references", faces, "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "cutting direction 58.72 deg (the block's)" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["references"] == str(faces)
    truth = summary["ground_truth"]
    assert truth["median_rotation_error_deg"] < 0.5
    assert truth["median_translation_error"] < 1.0
    # the loft follows the Cavalieri estimate (trace areas x their slabs) to 3 %; that estimate
    # itself lies up to 3.3 % above the label volume's (the body's end sections' slabs), so
    # against the truth the volumes are within 4 %
    assert all(abs(s["volume_ratio"] - 1) < 0.03 for s in summary["structures"].values())
    assert all(abs(r - 1) < 0.04 for r in truth["volume_ratio"].values())


@pytest.mark.slow
def test_a_missing_block_face_is_bridged_and_references_elsewhere_fail_with_exit_1(tmp_path, sectiontps_cli):
    faces = pv.read(demo_block_faces(tmp_path / "faces.vtm"))
    del faces[5]
    faces.save(tmp_path / "some.vtm")
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", "--references", tmp_path / "some.vtm", "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr[-3000:]
    assert "1 of 49 sections with contours have no reference outline at their z" in done.stderr
    truth = json.loads((out / "summary.json").read_text())["ground_truth"]
    assert truth["median_rotation_error_deg"] < 0.5
    for face in faces:
        face.points[:, 2] += 1.0  # between the sections' planes
    faces.save(tmp_path / "elsewhere.vtm")
    out = tmp_path / "out2"
    done = sectiontps_cli("reconstruct", "--references", tmp_path / "elsewhere.vtm", "-o", out, "--no-png")
    assert done.returncode == 1
    assert "no section with contours has a reference outline at its z" in done.stderr
    assert not out.exists()


@pytest.mark.slow
def test_reconstruct_a_folder_of_vtp_sections(tmp_path, sectiontps_cli):
    """A folder of six of the demo's sections (section_6.vtp ... section_11.vtp) is a stack of six."""
    blocks = pv.read(Path(SAMPLE_FIXED).parent / "demo_stack.vtm")
    folder = tmp_path / "sections"
    folder.mkdir()
    for i in range(6, 12):
        blocks[i].save(folder / f"section_{i}.vtp")
    out = tmp_path / "out"
    done = sectiontps_cli("reconstruct", folder, "-o", out, "--no-png")
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["sections"] == 6


def test_reconstruct_a_reconstruct_series_and_a_pyreconstruct_file(tmp_path, sectiontps_cli):
    cube = DATASETS / "reconstruct-cube" / "Cube_Ideal.ser"
    shapes = DATASETS / "pyreconstruct" / "shapes1.jser"
    if not cube.exists() or not shapes.exists():
        pytest.skip(f"public datasets not found under {DATASETS}")
    for source in (cube, shapes):
        out = tmp_path / source.stem
        done = sectiontps_cli("reconstruct", source, "-o", out, "--no-png")
        assert done.returncode == 0, done.stderr[-3000:]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["sections"] >= 5
        assert summary["open_or_non_manifold_edges"] == 0


@pytest.mark.slow
def test_max_rotation_settles_the_cubes_quarter_turns(tmp_path, sectiontps_cli):
    """The RECONSTRUCT cube's square sections fit themselves a quarter turn round: without a
    limit their turns are undetermined and kept as stored (the cube is aligned: nothing turns);
    told that neighbours turn by at most 30 degrees, the outlines fix them."""
    cube = DATASETS / "reconstruct-cube" / "Cube_Ideal.ser"
    if not cube.exists():
        pytest.skip(f"public datasets not found under {DATASETS}")
    rows = {}
    for limit in (None, "30"):
        out = tmp_path / f"cube_{limit}"
        extra = ["--max-rotation", limit] if limit else []
        done = sectiontps_cli("reconstruct", cube, "-o", out, "--no-png", "--quiet", "--alignment", "auto",
                              *extra)
        assert done.returncode == 0, done.stderr[-3000:]
        rows[limit] = list(csv.DictReader((out / "sections.csv").read_text().splitlines()))
    open_turn = [r for r in rows[None] if "rotation-undetermined" in r["Flags"]]
    assert len(open_turn) >= len(rows[None]) - 2  # all but the reference, and one too small to match
    assert all(abs(float(r["RotationDeg"])) < 0.1 for r in rows[None])
    assert sum("rotation-undetermined" in r["Flags"] for r in rows["30"]) <= 1
    # the cube's 9th section is a quarter of the others' area: a degenerate scale, flagged
    assert "scale" in rows[None][8]["Flags"]


def test_a_corrupted_series_names_the_file(tmp_path, sectiontps_cli):
    (tmp_path / "series").mkdir()
    ser = tmp_path / "series" / "broken.ser"
    ser.write_text("<?xml version='1.0'?><Series index='1' ")
    done = sectiontps_cli("reconstruct", ser, "-o", tmp_path / "out")
    assert done.returncode == 1
    assert "broken.ser" in done.stderr


def test_registration_options_reach_the_filter(tmp_path, sectiontps_cli):
    out = tmp_path / "options"
    done = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png", "--method", "paper",
               "--rigid", "spline", "--smoothing", "0.5", "--anchor", "spline", "--linear", "affine")
    assert done.returncode == 0, done.stderr
    params = json.loads((out / "parameters.json").read_text())
    assert (params["Method"], params["Rigid"], params["Anchor"], params["Linear"]) == (
        "paper", "spline", "spline", "affine")  # (anchor spline with rigid robust is refused)
    assert params["SmoothingUsed"] == pytest.approx(0.5)


# ---- outputs: all or nothing, one run at a time ---------------------------------------


def test_an_existing_output_folder_is_refused_unless_overwrite_replaces_it_whole(tmp_path, sectiontps_cli):
    out = tmp_path / "pair"
    assert sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png").returncode == 0
    (out / "notes.txt").write_text("from an earlier run")
    done = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png")
    assert done.returncode == 2
    assert "is not empty (6 entries: aligned.vtp" in done.stderr
    assert "--overwrite" in done.stderr
    done = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", out, "--no-png", "--overwrite")
    assert done.returncode == 0, done.stderr
    assert not (out / "notes.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pair"]  # no lock, no staging


def test_overwrite_never_deletes_an_input(tmp_path, sectiontps_cli):
    out = tmp_path / "work"
    out.mkdir()
    fixed = out / "fixed.vtp"
    shutil.copy(SAMPLE_FIXED, fixed)
    done = sectiontps_cli("register", fixed, SAMPLE_MOVING, "-o", out, "--overwrite")
    assert done.returncode == 2
    assert "--overwrite would delete" in done.stderr
    assert fixed.exists()


def test_a_failed_run_leaves_no_folder_behind(tmp_path, sectiontps_cli):
    garbage = tmp_path / "garbage.vtp"
    garbage.write_bytes(b"\x00 not a section")
    done = sectiontps_cli("register", garbage, SAMPLE_MOVING, "-o", tmp_path / "new" / "out")
    assert done.returncode == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["garbage.vtp"]


def test_the_folder_a_shell_is_in_is_filled_in_place(tmp_path, sectiontps_cli):
    here = tmp_path / "here"
    here.mkdir()
    inode = here.stat().st_ino
    done = sectiontps_cli("register", SAMPLE_FIXED, SAMPLE_MOVING, "-o", ".", "--no-png", cwd=here)
    assert done.returncode == 0, done.stderr
    assert here.stat().st_ino == inode  # not replaced by another folder under the shell's feet
    assert (here / "parameters.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here"]
