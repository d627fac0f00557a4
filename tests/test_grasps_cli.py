"""``dualgrasp grasps`` end to end on a rendered scene, and its error paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cli_helpers import _restore_root_logger, assert_input_error, assert_nothing_written, run  # noqa: F401
from dualgrasp.geometry.transforms import invert
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.io.scene_format import save_scene

import synthetic


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("grasps_cli")
    return save_scene(synthetic.render(synthetic.four_objects()), root / "scene")


def test_grasps_writes_npy_json_and_overviews(scene, tmp_path, capsys):
    out = tmp_path / "grasps"
    code, stdout, err = run(capsys, ["grasps", scene, "--out", out, "--max", "200", "--seed", "3"])
    assert code == 0, err
    g = GraspSet.from_array(np.load(out / "grasps.npy"))
    assert 0 < len(g) <= 200
    assert np.all(np.diff(g.scores) <= 0)
    doc = json.loads((out / "grasps.json").read_text())
    assert doc["schema"] == "dualgrasp.grasps/1" and doc["frame"] == "base" and doc["source"] == "builtin"
    assert doc["num_grasps"] == len(g)
    assert set(doc["per_object"]) <= {"0", "1", "2", "3"}
    # Every object has grasps (the best 200 may all lie on three of them).
    full = tmp_path / "full"
    assert run(capsys, ["grasps", scene, "--out", full, "--seed", "3"])[0] == 0
    assert sorted(json.loads((full / "grasps.json").read_text())["per_object"]) == ["0", "1", "2", "3"]
    best = doc["top"][0]
    assert len(best["tcp"]["quat_xyzw"]) == 4 and best["score"] == pytest.approx(g.scores[0], abs=1e-5)
    assert sorted(p.name for p in (out / "overview").iterdir()) == ["00_front_left.png", "01_front_right.png"]
    assert "grasps" in stdout
    # Same seed, same grasps.
    out2 = tmp_path / "again"
    assert run(capsys, ["grasps", scene, "--out", out2, "--max", "200", "--seed", "3"])[0] == 0
    np.testing.assert_array_equal(np.load(out2 / "grasps.npy"), np.load(out / "grasps.npy"))


def test_external_camera_frame_grasps_are_moved_to_the_base_frame(scene, tmp_path, capsys):
    out = tmp_path / "builtin"
    assert run(capsys, ["grasps", scene, "--out", out, "--max", "50"])[0] == 0
    base = GraspSet.from_array(np.load(out / "grasps.npy"))
    # Express them in the right camera's frame, as AnyGrasp would output them, with no object ids.
    T_base_cam = synthetic.CAMERA_POSES["front_right"]
    cam = base.transformed(invert(T_base_cam))
    cam = GraspSet(cam.scores, cam.widths, cam.heights, cam.depths, cam.rotations, cam.translations,
                   np.full(len(cam), -1))
    cam.save_npy(tmp_path / "anygrasp.npy")
    out2 = tmp_path / "external"
    code, _, err = run(capsys, ["grasps", scene, "--out", out2, "--grasps", tmp_path / "anygrasp.npy",
                                "--grasps-frame", "front_right"])
    assert code == 0, err
    back = GraspSet.from_array(np.load(out2 / "grasps.npy"))
    np.testing.assert_allclose(back.translations, base.translations, atol=1e-9)
    np.testing.assert_allclose(back.rotations, base.rotations, atol=1e-9)
    # Re-attached to the same proposals by position.
    np.testing.assert_array_equal(back.object_ids, base.object_ids)
    assert json.loads((out2 / "grasps.json").read_text())["source"].endswith("anygrasp.npy")


def test_bad_grasp_file_and_frame_are_clean_errors(scene, tmp_path, capsys):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((4, 12)))
    out = tmp_path / "out"
    code, stdout, err = run(capsys, ["grasps", scene, "--out", out, "--grasps", bad])
    assert_input_error(code, stdout, err, bad, "(N, 17)")
    assert_nothing_written(out)
    code, stdout, err = run(capsys, ["grasps", scene, "--out", out, "--grasps", bad, "--grasps-frame", "nope"])
    assert_input_error(code, stdout, err, "--grasps-frame", "nope")
    assert_nothing_written(out)
    code, stdout, err = run(capsys, ["grasps", scene, "--out", out, "--grasps", tmp_path / "missing.npy"])
    assert_input_error(code, stdout, err, "missing.npy")
    assert_nothing_written(out)
    # An object id no int64 holds (found by the fuzz test: it was cast with a RuntimeWarning).
    row = np.zeros(17)
    row[1], row[4:13], row[16] = 0.05, np.eye(3).ravel(), 1e30
    np.save(bad, row[None])
    code, stdout, err = run(capsys, ["grasps", scene, "--out", out, "--grasps", bad])
    assert_input_error(code, stdout, err, bad, "column 16 (the object id) is 1e+30")
    assert_nothing_written(out)
