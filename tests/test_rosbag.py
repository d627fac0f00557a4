"""ROS 1 / ROS 2 bag import (dualgrasp.io.rosbag), on bags written with rosbags' own writers."""

from __future__ import annotations

import logging
import sys

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbag_helpers import BASE_FRAME, DYNAMIC_TF_STEP, START_S, mcap_writable, write_scene_bag  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from dualgrasp import fuse, load_scene, save_scene  # noqa: E402
from dualgrasp.errors import InputError  # noqa: E402
from dualgrasp.io.rosbag import ROSBAGS_MISSING, CameraTopics, import_rosbag  # noqa: E402
from dualgrasp.sim.world import simulate  # noqa: E402


@pytest.fixture(scope="module")
def sim_obs():
    return simulate("pour", 3).observation


@pytest.fixture(scope="module")
def direct_cloud(sim_obs):
    return fuse(sim_obs)


def _cams(topics: dict) -> list[CameraTopics]:
    return [CameraTopics(t["color"], t["depth"]) for t in topics.values()]


# ROS 2: rgb8 + png CompressedImage, 16UC1 mm + 32FC1 m. ROS 1: bgr8 + rgba8, padded rows,
# big-endian 32FC1 + mono16.
BAGS = {
    "ros2": dict(ros_version=2),
    "ros1": dict(ros_version=1, color_encodings=("bgr8", "rgba8"), depth_encodings=("32FC1", "mono16"),
                 row_padding=3, bigendian=True),
}


@pytest.fixture(scope="module")
def bags(sim_obs, tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for key, kw in BAGS.items():
        path = root / ("scene.bag" if kw["ros_version"] == 1 else "scene_ros2")
        out[key] = (path, write_scene_bag(path, sim_obs, **kw))
    return out


@pytest.mark.parametrize("which", sorted(BAGS))
def test_import_matches_simulation(which, bags, sim_obs, direct_cloud, tmp_path, record_property):
    path, topics = bags[which]
    imp = import_rosbag(path, _cams(topics), workspace=sim_obs.workspace)
    obs = imp.observation
    assert [v.name for v in obs.views] == [v.name for v in sim_obs.views]
    for got, want in zip(obs.views, sim_obs.views):
        np.testing.assert_array_equal(got.camera.K, want.camera.K)
        np.testing.assert_allclose(got.T_base_cam, want.T_base_cam, atol=1e-6)
        np.testing.assert_array_equal(got.color, want.color)
        assert np.abs(got.depth - want.depth).max() <= 0.0005 + 1e-6  # millimetre rounding at worst
    assert imp.depth_scale == pytest.approx(1e-4)  # one float stream: finer than mm
    assert imp.meta["importer"] == "rosbag" and imp.meta["base_frame"] == BASE_FRAME
    assert imp.meta["ros_version"] == BAGS[which]["ros_version"]
    assert imp.meta["stamp_ns"] == int(round(START_S * 1e9))  # the first frame
    assert imp.meta["cameras"]["front_left"]["color"] == topics["front_left"]["color"]

    cloud = fuse(obs)
    dist, _ = cKDTree(direct_cloud.points).query(cloud.points)
    median_mm = float(np.median(dist)) * 1e3
    record_property("fused_median_nn_mm", median_mm)
    print(f"{which}: fused-cloud median NN distance {median_mm:.4f} mm ({len(cloud)} vs {len(direct_cloud)} points)")
    assert median_mm < 1.0, f"median nearest-neighbour distance {median_mm:.4f} mm"
    assert abs(len(cloud) - len(direct_cloud)) < 0.02 * len(direct_cloud)

    out = save_scene(obs, tmp_path / "scene", depth_scale=imp.depth_scale, meta=imp.meta)
    back = load_scene(out)
    assert back.meta["importer"] == "rosbag"
    for got, want in zip(back.views, obs.views):
        np.testing.assert_array_equal(got.camera.K, want.camera.K)
        np.testing.assert_allclose(got.T_base_cam, want.T_base_cam, atol=1e-9)
        np.testing.assert_array_equal(got.color, want.color)
        assert np.abs(got.depth - want.depth).max() <= imp.depth_scale / 2 + 1e-6


def test_at_and_dynamic_tf_mcap(sim_obs, tmp_path):
    path = tmp_path / "moving"
    storage = "mcap" if mcap_writable() else "sqlite3"  # rosbags < 0.11 writes sqlite3 only
    topics = write_scene_bag(path, sim_obs, storage=storage, dynamic_tf=True, depth_encodings=("16UC1",))
    imp = import_rosbag(path, _cams(topics), at=0.2)
    assert imp.depth_scale == 0.001  # every depth stream in millimetres
    assert imp.meta["stamp_ns"] == int(round(START_S * 1e9)) + 200_000_000  # frame 2
    for got, want in zip(imp.observation.views, sim_obs.views):
        expect = np.array(want.T_base_cam, dtype=float)
        expect[0, 3] += 2 * DYNAMIC_TF_STEP  # the /tf sample of frame 2, not its neighbours
        np.testing.assert_allclose(got.T_base_cam, expect, atol=1e-6)
    with pytest.raises(InputError, match="past the end of the bag"):
        import_rosbag(path, _cams(topics), at=5.0)


def test_zero_stamps_use_receive_time_and_distortion_warns(sim_obs, tmp_path, caplog):
    path = tmp_path / "zero.bag"
    topics = write_scene_bag(path, sim_obs, ros_version=1, frames=2, zero_stamps=True, distortion=True)
    with caplog.at_level(logging.WARNING, logger="dualgrasp.io.rosbag"):
        imp = import_rosbag(path, _cams(topics), at=0.1)
    assert imp.meta["stamp_ns"] == int(round(START_S * 1e9)) + 100_000_000 + 2_000_000  # receive time
    warnings = [r.getMessage() for r in caplog.records if "rectified" in r.getMessage()]
    assert len(warnings) == 1 and "/front_left/color/camera_info" in warnings[0]


def test_missing_topic_lists_the_bag_topics(bags):
    path, topics = bags["ros2"]
    cams = [CameraTopics("/nope/color/image_raw", topics["front_left"]["depth"])]
    with pytest.raises(InputError) as err:
        import_rosbag(path, cams)
    msg = str(err.value)
    assert "'/nope/color/image_raw'" in msg and str(path) in msg
    assert "/front_left/depth/image_raw (sensor_msgs/msg/Image)" in msg
    assert "/front_right/color/image_raw/compressed (sensor_msgs/msg/CompressedImage)" in msg
    assert "/tf_static (tf2_msgs/msg/TFMessage)" in msg
    # The default CameraInfo sibling must exist too.
    cams = [CameraTopics(topics["front_left"]["color"], topics["front_left"]["depth"], info="/front_left/info")]
    with pytest.raises(InputError, match=r"'/front_left/info' is not in the bag.*camera_info \(sensor_msgs/msg/"
                                         r"CameraInfo\)"):
        import_rosbag(path, cams)


def test_no_path_to_base_frame_lists_frames(bags):
    path, topics = bags["ros1"]
    with pytest.raises(InputError) as err:
        import_rosbag(path, _cams(topics), base_frame="world")
    msg = str(err.value)
    assert "'world'" in msg and "'front_left_color_optical_frame'" in msg
    for frame in ("base_link", "front_left_link", "front_right_link", "front_right_color_optical_frame"):
        assert frame in msg


def test_unsynchronised_depth(sim_obs, tmp_path):
    path = tmp_path / "late"
    topics = write_scene_bag(path, sim_obs, frames=1, depth_delay={"front_right": 0.2})
    for at in (None, 0.0):
        with pytest.raises(InputError) as err:
            import_rosbag(path, _cams(topics), at=at, sync_tolerance=0.02)
        msg = str(err.value)
        assert "/front_right/depth/image_raw is 200.0 ms from /front_left/color/image_raw" in msg
        assert "sync tolerance is 20 ms" in msg
        assert "/front_left/depth/image_raw" not in msg  # 5 ms: in sync
    assert import_rosbag(path, _cams(topics), sync_tolerance=0.25).meta["cameras"]["front_right"][
        "depth_stamp_ns"] == int(round(START_S * 1e9)) + 200_000_000


def test_image_size_differs_from_camera_info(sim_obs, tmp_path):
    path = tmp_path / "size"
    w, h = sim_obs.views[0].width, sim_obs.views[0].height
    topics = write_scene_bag(path, sim_obs, frames=1, info_size={"front_left": (w + 2, h)})
    with pytest.raises(InputError) as err:
        import_rosbag(path, _cams(topics))
    msg = str(err.value)
    assert f"{w}x{h}" in msg and f"{w + 2}x{h}" in msg and "/front_left/color/camera_info" in msg


def test_unregistered_depth(sim_obs, tmp_path):
    path = tmp_path / "unreg"
    topics = write_scene_bag(path, sim_obs, frames=1, depth_stride={"front_right": 2})
    with pytest.raises(InputError, match=r"/front_right/depth/image_raw is \d+x\d+ but colour "
                                         r"/front_right/color/image_raw/compressed .*must be registered"):
        import_rosbag(path, _cams(topics))


def test_no_tf(sim_obs, tmp_path, caplog):
    path = tmp_path / "notf"
    topics = write_scene_bag(path, sim_obs, frames=1, tf=False)
    with pytest.raises(InputError, match=r"no /tf or /tf_static.*one base frame"):
        import_rosbag(path, _cams(topics))
    with caplog.at_level(logging.WARNING, logger="dualgrasp.io.rosbag"):
        imp = import_rosbag(path, _cams(topics)[:1])
    np.testing.assert_array_equal(imp.observation.views[0].T_base_cam, np.eye(4))
    assert imp.meta["base_frame"] == "front_left_color_optical_frame"
    assert any("base frame is the camera frame" in r.getMessage() for r in caplog.records)


def test_bad_bag_paths(tmp_path):
    cams = [CameraTopics("/c/color/image_raw", "/c/depth/image_raw")]
    with pytest.raises(InputError, match="not found") as err:
        import_rosbag(tmp_path / "missing.bag", cams)
    assert err.value.path == tmp_path / "missing.bag"
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(InputError, match="no metadata.yaml"):
        import_rosbag(tmp_path / "empty_dir", cams)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all\n" * 10)
    with pytest.raises(InputError, match="cannot read the bag") as err:
        import_rosbag(junk, cams)
    assert err.value.path == junk


def test_without_rosbags(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(InputError) as err:
        import_rosbag(tmp_path / "x.bag", [CameraTopics("/c/color/image_raw", "/c/depth/image_raw")])
    assert str(err.value) == ROSBAGS_MISSING


def test_cli_import_of_a_two_camera_bag_plans_like_the_direct_scene(bags, sim_obs, tmp_path, capsys):
    """`dualgrasp import rosbag` then `dualgrasp plan`: the same plan as on the simulated scene itself.
    The bag holds the same images with depth in float metres (32FC1), so the planner sees the same
    numbers (the calibration composed through TF to 1e-15) and must decide the same: allocation,
    mode, cells, and each grasp within a millimetre. (With one camera's depth in whole millimetres,
    16UC1, the random candidates differ and the best grasp in a cell moves by centimetres.)"""
    import json

    from cli_helpers import run

    path = tmp_path / "float_depth"
    topics = write_scene_bag(path, sim_obs, ros_version=2, depth_encodings=("32FC1",))
    colors = [x for t in topics.values() for x in ("--color-topic", t["color"])]
    depths = [x for t in topics.values() for x in ("--depth-topic", t["depth"])]
    ws = sim_obs.workspace
    box = ",".join(f"{v:g}" for v in (*ws.min, *ws.max))
    code, out, err = run(capsys, ["import", "rosbag", path, tmp_path / "scene", *colors, *depths,
                                  "--base-frame", BASE_FRAME, "--workspace", box])
    assert code == 0, err
    save_scene(sim_obs, tmp_path / "direct")
    plans = {}
    for name in ("scene", "direct"):
        code, out, err = run(capsys, ["plan", tmp_path / name, "--task", "Pour from the bottle into the cup",
                                      "--out", tmp_path / f"plan_{name}", "--seed", 3])
        assert code == 0, out + err
        plans[name] = json.loads((tmp_path / f"plan_{name}" / "plan.json").read_text())
    a, b = plans["scene"], plans["direct"]
    assert a["allocation"] == b["allocation"] and a["mode"] == b["mode"]
    assert [o["cells"] for o in a["objects"]] == [o["cells"] for o in b["objects"]]
    for hand in ("left", "right"):
        assert (a["arms"][hand] is None) == (b["arms"][hand] is None)
        if a["arms"][hand] is not None:
            d = np.linalg.norm(np.subtract(a["arms"][hand]["grasp"]["center"], b["arms"][hand]["grasp"]["center"]))
            assert d < 0.001, (hand, d)


def test_cli_rosbag_needs_matching_topics(bags, tmp_path, capsys):
    from cli_helpers import run

    path, topics = bags["ros2"]
    t = next(iter(topics.values()))
    code, _, err = run(capsys, ["import", "rosbag", path, tmp_path / "s", "--color-topic", t["color"]])
    assert code == 2 and "--depth-topic" in err
    code, _, err = run(capsys, ["import", "rosbag", path, tmp_path / "s", "--color-topic", "/nope",
                                "--depth-topic", t["depth"]])
    assert code == 2 and "/nope" in err and t["color"] in err  # lists what the bag holds
    assert not (tmp_path / "s").exists()
