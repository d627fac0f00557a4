"""The ``dualgrasp`` command line, run in-process through ``dualgrasp.cli.main``.

Contract (cli.py): input errors print one line starting with ``error:`` that names the
file/field, exit with code 2, never print a traceback and never leave output behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualgrasp.io.atomic import MARKER

ARC2 = "arc2017_tote_2cam"


# --------------------------------------------------------------------------- helpers


from cli_helpers import _restore_root_logger, assert_input_error, assert_nothing_written, call, run, squeeze  # noqa: F401


def edit_scene(scene: Path, edit) -> Path:
    doc = json.loads((scene / "scene.json").read_text())
    edit(doc)
    (scene / "scene.json").write_text(json.dumps(doc))
    return scene / "scene.json"


# --------------------------------------------------------------------------- the real sample end to end


@pytest.fixture(scope="module")
def arc_run(tmp_path_factory, real_data):
    """``dualgrasp import arc2017`` then ``dualgrasp fuse --refine --reference camera-1``, once."""
    root = tmp_path_factory.mktemp("cli_arc")
    scene, fused = root / "scene", root / "fused"
    codes = (call(["import", "arc2017", real_data / ARC2, scene]),
             call(["fuse", scene, "--out", fused, "--refine", "--reference", "camera-1"]))
    return {"root": root, "scene": scene, "fused": fused, "codes": codes}


def test_import_writes_a_scene(arc_run):
    assert arc_run["codes"][0] == 0
    scene = arc_run["scene"]
    doc = json.loads((scene / "scene.json").read_text())
    assert doc["schema"] == "dualgrasp.scene/1"
    assert [c["name"] for c in doc["cameras"]] == ["camera-0", "camera-1"]
    assert all(c["depth_scale"] == 1e-4 and "background_depth" in c for c in doc["cameras"])
    assert "workspace" in doc and doc["meta"]["importer"] == "arc2017"
    assert (scene / "LICENSE").is_file() and (scene / MARKER).is_file()


def test_fuse_writes_all_outputs(arc_run):
    assert arc_run["codes"] == (0, 0)
    fused = arc_run["fused"]
    for name in ("cloud.ply", "proposals.json", "fusion.json", MARKER):
        assert (fused / name).is_file(), name
    overview = sorted(p.name for p in (fused / "overview").glob("*.png"))
    assert overview == ["00_camera-0.png", "01_camera-1.png"]
    fusion = json.loads((fused / "fusion.json").read_text())
    assert fusion["schema"] == "dualgrasp.fusion/1" and fusion["refined"] is True
    header = (fused / "cloud.ply").read_bytes()[:2000].split(b"end_header")[0].decode("ascii")
    assert header.startswith("ply")
    assert f"element vertex {fusion['num_points']}" in header
    assert fusion["num_points"] > 1000
    proposals = json.loads((fused / "proposals.json").read_text())
    assert proposals["schema"] == "dualgrasp.proposals/1" and proposals["frame"] == "base"
    leftovers = [p.name for p in arc_run["root"].iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert not leftovers


def test_fuse_refine_reduces_disagreement(arc_run):
    fusion = json.loads((arc_run["fused"] / "fusion.json").read_text())
    cams = {c["name"]: c for c in fusion["cameras"]}
    assert cams["camera-1"]["reference"] is True and cams["camera-0"]["reference"] is False
    assert cams["camera-1"]["disagreement_m"] == {"before": None, "after": None}
    d = cams["camera-0"]["disagreement_m"]
    assert d["before"] > 0.03  # the sample's known ~9 cm calibration error (data/real/README.md)
    assert d["after"] < 0.01
    assert cams["camera-0"]["refinement"]["translation_m"] > 0.03
    T = np.array(cams["camera-0"]["T_base_cam"])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6)


def test_error_via_subprocess_has_no_traceback(tmp_path):
    out = tmp_path / "out"
    missing = tmp_path / "missing"
    proc = subprocess.run([sys.executable, "-m", "dualgrasp.cli", "fuse", str(missing), "--out", str(out)],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "400"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error:")
    assert "Traceback" not in proc.stderr + proc.stdout
    assert str(missing / "scene.json") in proc.stderr
    # With a console wide enough, the message is one line.
    assert len(proc.stderr.strip().splitlines()) == 1
    assert_nothing_written(out)



def test_console_script_keeps_the_exit_status_and_freezes_the_collector_at_the_end():
    """The ``dualgrasp`` script (``console_main``) exits as ``main`` does, and leaves the objects
    alive out of the collector's last walks (the shutdown's cost, issue 16)."""
    code = ("import gc, sys\n"
            "from dualgrasp.cli import console_main\n"
            "sys.argv = ['dualgrasp'] + sys.argv[1:]\n"
            "try:\n    console_main()\n"
            "finally:\n    print('frozen', gc.get_freeze_count())\n")
    ok = subprocess.run([sys.executable, "-c", code, "--help"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "Usage" in ok.stdout
    frozen = int(ok.stdout.split("frozen")[-1])
    assert frozen > 10_000  # the modules' objects: numpy, typer, rich ...
    bad = subprocess.run([sys.executable, "-c", code, "fuse", "/nonexistent/scene", "--out", "/nonexistent/out"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("error:"), bad.stderr


# --------------------------------------------------------------------------- fuse error paths


def test_fuse_nonexistent_scene(tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = run(capsys, ["fuse", tmp_path / "nope", "--out", out])
    assert_input_error(code, stdout, err, tmp_path / "nope" / "scene.json", "not found")
    assert_nothing_written(out)


def test_fuse_non_rigid_calibration(tiny_scene, tmp_path, capsys):
    scene = tiny_scene()

    def scale(doc):
        T = np.array(doc["cameras"][0]["T_base_cam"])
        T[:3, :3] *= 1.2
        doc["cameras"][0]["T_base_cam"] = T.tolist()

    scene_json = edit_scene(scene, scale)
    out = tmp_path / "out"
    code, stdout, err = run(capsys, ["fuse", scene, "--out", out])
    assert_input_error(code, stdout, err, scene_json, "cameras[0].T_base_cam", "rigid")
    assert_nothing_written(out)


def test_fuse_refuses_foreign_directory(tiny_scene, tmp_path, capsys):
    scene = tiny_scene()
    mine = tmp_path / "my_results"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious\n")
    code, stdout, err = run(capsys, ["fuse", scene, "--out", mine, "--force"])
    assert_input_error(code, stdout, err, mine, "not written by dualgrasp")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert (mine / "notes.txt").read_text() == "precious\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".my_results.")]


def test_fuse_refuses_a_file_as_output(tiny_scene, tmp_path, capsys):
    scene = tiny_scene()
    target = tmp_path / "file.txt"
    target.write_text("x")
    code, stdout, err = run(capsys, ["fuse", scene, "--out", target])
    assert_input_error(code, stdout, err, target, "not a directory")
    assert target.read_text() == "x"


def test_fuse_existing_output_needs_force(tiny_scene, tmp_path, capsys):
    scene = tiny_scene()
    out = tmp_path / "fused"
    code, _, err = run(capsys, ["fuse", scene, "--out", out])
    assert code == 0, err
    first = json.loads((out / "fusion.json").read_text())
    (out / "stale.txt").write_text("from an older run\n")

    code, stdout, err = run(capsys, ["fuse", scene, "--out", out])
    assert_input_error(code, stdout, err, out, "--force")
    assert (out / "stale.txt").is_file()  # untouched

    code, _, err = run(capsys, ["fuse", scene, "--out", out, "--force", "--voxel", "0.01"])
    assert code == 0, err
    assert not (out / "stale.txt").exists()  # replaced, not merged
    second = json.loads((out / "fusion.json").read_text())
    assert second["voxel_size_m"] == 0.01 and first["voxel_size_m"] == 0.005
    assert (out / MARKER).is_file() and (out / "cloud.ply").is_file()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".fused.")]


def test_fuse_unknown_reference(tiny_scene, tmp_path, capsys):
    scene = tiny_scene()
    out = tmp_path / "out"
    code, stdout, err = run(capsys, ["fuse", scene, "--out", out, "--reference", "nope"])
    assert_input_error(code, stdout, err, "--reference", "'nope'", "cam0")
    assert len(err.strip().splitlines()) == 1  # short enough not to be wrapped
    assert_nothing_written(out)


def test_fuse_voxel_out_of_range_is_usage_error(tiny_scene, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = run(capsys, ["fuse", tiny_scene(), "--out", out, "--voxel", "5"])
    assert code != 0
    assert "Traceback" not in err + stdout
    assert_nothing_written(out)


# --------------------------------------------------------------------------- import error paths


def test_import_wrong_layout(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "apc2016", real_data / ARC2, out])
    assert_input_error(code, stdout, err, real_data / ARC2 / "cam.info.txt", "not found")
    assert_nothing_written(out)


def test_import_frame_without_pose(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "apc2016", real_data / "apc2016_shelf_15view", out,
                                     "--frames", "3,99"])
    assert_input_error(code, stdout, err, "cam.info.txt", "no pose for frame 99")
    assert_nothing_written(out)


@pytest.mark.parametrize("option, value", [("--intrinsics", "525,525,319.5"), ("--workspace", "0,0,0,1,1"),
                                           ("--workspace", "0,0,0,1,1,nan")])
def test_import_bad_numbers(tmp_path, real_data, capsys, option, value):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "tum", real_data / "tum_rgbd_desk_1cam", out, option, value])
    assert_input_error(code, stdout, err, option, value)
    assert_nothing_written(out)


def test_import_empty_workspace(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "tum", real_data / "tum_rgbd_desk_1cam", out,
                                     "--workspace", "0,0,0,1,1,0"])
    assert_input_error(code, stdout, err, "workspace", "empty box")
    assert_nothing_written(out)


def test_import_tum_and_reimport_with_force(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    src = real_data / "tum_rgbd_desk_1cam"
    assert run(capsys, ["import", "tum", src, out])[0] == 0
    code, stdout, err = run(capsys, ["import", "tum", src, out])
    assert_input_error(code, stdout, err, out, "--force")
    code, _, err = run(capsys, ["import", "tum", src, out, "--force", "--intrinsics", "520,521,320,240"])
    assert code == 0, err
    K = json.loads((out / "scene.json").read_text())["cameras"][0]["K"]
    assert K == [[520.0, 0.0, 320.0], [0.0, 521.0, 240.0], [0.0, 0.0, 1.0]]
    assert (out / "LICENSE.Open3D").is_file()


def test_import_unknown_format_fails_cleanly(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "bogus", real_data / ARC2, out])
    assert code != 0
    assert "Traceback" not in err + stdout
    assert "bogus" in err
    assert_nothing_written(out)



@pytest.mark.parametrize("argv", [["import", "bogus", "src", "out"], ["fuse"], [],
                                  ["fuse", "scene", "--out", "out", "--voxel", "5"]],
                         ids=["unknown-format", "missing-argument", "no-arguments", "option-out-of-range"])
def test_usage_errors_exit_2(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, argv)
    assert "internal error" not in err
    assert code == 2, (code, err)
    assert not (tmp_path / "out").exists()


def test_import_fractional_frame_rejected(tmp_path, real_data, capsys):
    out = tmp_path / "scene"
    code, stdout, err = run(capsys, ["import", "apc2016", real_data / "apc2016_shelf_15view", out,
                                     "--frames", "1.5"])
    assert_input_error(code, stdout, err, "--frames", "1.5")
    assert_nothing_written(out)


# --------------------------------------------------------------------------- message format


def test_error_message_is_one_line_even_when_long(tmp_path, capsys):
    deep = tmp_path / ("a_rather_long_directory_name_" * 3) / "scene"
    code, stdout, err = run(capsys, ["fuse", deep, "--out", tmp_path / "out"])
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert str(deep / "scene.json") in err


@pytest.mark.parametrize("dirname", ["scene[red]", "run[/b]"])
def test_error_message_keeps_brackets_literally(tmp_path, capsys, dirname):
    parent = tmp_path / "x"
    parent.mkdir()
    missing = parent / dirname  # does not exist
    try:
        code, stdout, err = run(capsys, ["fuse", missing, "--out", tmp_path / "out"])
    except Exception as exc:  # the bug: an exception escapes main()
        pytest.fail(f"main() raised {type(exc).__name__}: {exc}")
    assert code == 2
    assert dirname in squeeze(err), err


# --------------------------------------------------------------------------- help


def test_help(capsys):
    code, out, err = run(capsys, ["--help"])
    assert code == 0, err
    assert "Usage" in out and "import" in out and "fuse" in out


def test_fuse_help(capsys):
    code, out, err = run(capsys, ["fuse", "--help"])
    assert code == 0, err
    for word in ("--out", "--refine", "--reference", "--force", "--voxel"):
        assert word in out


def test_import_help(capsys):
    code, out, err = run(capsys, ["import", "--help"])
    assert code == 0, err
    assert "arc2017" in out and "--frames" in out
