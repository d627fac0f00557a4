"""Importers on the real third-party samples in data/real, checked against data/real/README.md.

The numbers asserted here are the ones the README states (its "Verification" bullets);
where the README does not hold exactly, the test asserts what the data really shows
and the comment says how and why it differs.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from dualgrasp.errors import DualgraspError, InputError, SceneError
from dualgrasp.geometry.transforms import apply
from dualgrasp.io.importers import (
    ARC_DEPTH_SCALE,
    TUM_DEFAULT_K,
    TUM_DEPTH_SCALE,
    import_apc2016,
    import_arc2017,
    import_tum,
)
from dualgrasp.io.scene_format import load_scene, save_scene

ARC2 = "arc2017_tote_2cam"
ARC1 = "arc2017_tote_suction_1cam"
APC = "apc2016_shelf_15view"
TUM = "tum_rgbd_desk_1cam"


# --------------------------------------------------------------------------- helpers


def valid_count(depth: np.ndarray) -> int:
    return int(np.count_nonzero(depth > 0))


def cam_points(view, mask=None) -> np.ndarray:
    """Camera-frame points of the valid (or ``mask``) pixels, float64 (N, 3)."""
    if mask is None:
        mask = view.depth > 0
    return view.camera.backproject(view.depth)[mask].astype(np.float64)


def world_points(view, mask=None, T=None) -> np.ndarray:
    return apply(view.T_base_cam if T is None else T, cam_points(view, mask))


def assert_bbox(points: np.ndarray, lo, hi, atol: float) -> None:
    np.testing.assert_allclose(points.min(axis=0), lo, atol=atol, rtol=0)
    np.testing.assert_allclose(points.max(axis=0), hi, atol=atol, rtol=0)


def read_matrices(path: Path, header: str, n: int) -> list[np.ndarray]:
    """Every n x n matrix following a line that starts with ``header``."""
    lines = path.read_text().splitlines()
    return [np.array([[float(x) for x in lines[i + 1 + r].split()] for r in range(n)])
            for i, line in enumerate(lines) if line.startswith(header)]


# --------------------------------------------------------------------------- imported scenes (once per module)


@pytest.fixture(scope="module")
def arc2(real_data):
    return import_arc2017(real_data / ARC2)


@pytest.fixture(scope="module")
def arc1(real_data):
    return import_arc2017(real_data / ARC1)


@pytest.fixture(scope="module")
def apc(real_data):
    return import_apc2016(real_data / APC)


@pytest.fixture(scope="module")
def tum(real_data):
    return import_tum(real_data / TUM)


# --------------------------------------------------------------------------- arc2017, two cameras


def test_arc2017_two_cameras(arc2):
    obs = arc2.observation
    assert [v.name for v in obs.views] == ["camera-0", "camera-1"]
    assert all((v.width, v.height) == (640, 480) for v in obs.views)
    assert arc2.depth_scale == ARC_DEPTH_SCALE == 1e-4
    assert arc2.meta["importer"] == "arc2017" and arc2.meta["layout"] == "arc2017-parallel-jaw"
    assert "LICENSE" in arc2.license_files and arc2.license_files["LICENSE"].is_file()


@pytest.mark.parametrize("index, count, zmin, zmax", [(0, 192_143, 0.457, 1.304), (1, 226_104, 0.312, 0.858)])
def test_arc2017_valid_points_and_depth_range(arc2, index, count, zmin, zmax):
    depth = arc2.observation.views[index].depth
    assert valid_count(depth) == count
    valid = depth[depth > 0]
    # README rounds to mm; camera-1's maximum is exactly 0.8575 m, which it rounds up.
    assert valid.min() == pytest.approx(zmin, abs=1e-3)
    assert valid.max() == pytest.approx(zmax, abs=1e-3)


@pytest.mark.parametrize("index, fx, fy, cx, cy", [
    (0, 619.871, 619.871, 314.241, 238.906),
    (1, 616.850, 616.850, 310.509, 247.691),
])
def test_arc2017_intrinsics(arc2, index, fx, fy, cx, cy):
    cam = arc2.observation.views[index].camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == pytest.approx((fx, fy, cx, cy), abs=1e-3)


@pytest.mark.parametrize("index, centre", [(0, (1.318, 0.196, 0.453)), (1, (0.537, 0.188, 0.280))])
def test_arc2017_camera_centres(arc2, index, centre):
    np.testing.assert_allclose(arc2.observation.views[index].camera_position, centre, atol=1e-3, rtol=0)


def test_arc2017_cameras_face_each_other_tilted_down(arc2):
    axes = [v.T_base_cam[:3, 2] for v in arc2.observation.views]  # optical axes in the world (z up)
    tilt = [np.degrees(np.arcsin(-a[2])) for a in axes]
    assert tilt[0] == pytest.approx(60, abs=2) and tilt[1] == pytest.approx(45, abs=2)
    assert np.dot(axes[0][:2], axes[1][:2]) < 0  # horizontal viewing directions are opposite


@pytest.mark.parametrize("index, cam_lo, cam_hi, world_lo, world_hi", [
    (0, [-0.477, -0.467, 0.457], [0.499, 0.342, 1.304], [0.257, -0.276, -0.717], [1.234, 0.689, 0.001]),
    (1, [-0.400, -0.340, 0.312], [0.425, 0.223, 0.858], [0.676, -0.225, -0.474], [1.377, 0.593, 0.097]),
])
def test_arc2017_bounding_boxes(arc2, index, cam_lo, cam_hi, world_lo, world_hi):
    view = arc2.observation.views[index]
    assert_bbox(cam_points(view), cam_lo, cam_hi, atol=1.5e-3)
    assert_bbox(world_points(view), world_lo, world_hi, atol=1.5e-3)


def test_arc2017_background_attached(arc2, real_data):
    for i, view in enumerate(arc2.observation.views):
        bg = view.background_depth
        assert bg is not None and bg.shape == view.depth.shape and bg.dtype == np.float32
        raw = np.asarray(Image.open(real_data / ARC2 / f"background-{i}.depth.png"))
        np.testing.assert_allclose(bg, raw * 1e-4, rtol=1e-6)
        # Same fixed camera, empty tote: most pixels seen in both agree to a few mm.
        both = (bg > 0) & (view.depth > 0)
        assert both.sum() > 150_000
        assert np.mean(np.abs(bg[both] - view.depth[both]) < 0.005) > 0.7
    assert all(v.background_depth is None
               for v in import_arc2017(real_data / ARC2, use_background=False).observation.views)


def test_arc2017_workspace_around_bin_position(arc2, real_data):
    ws = arc2.observation.workspace
    assert ws is not None
    bin_pos = np.loadtxt(real_data / ARC2 / "bin-position.txt")
    np.testing.assert_allclose(bin_pos, [0.9745, 0.1828, -0.22])
    assert ws.contains(bin_pos[None])[0]
    np.testing.assert_allclose((ws.min[:2] + ws.max[:2]) / 2, bin_pos[:2], atol=1e-9)
    size = ws.max - ws.min
    assert size[0] >= 0.62 and size[1] >= 0.43  # the tote's inside, README: about 0.62 x 0.43 m
    assert size[0] < 0.8 and size[1] < 0.6
    assert ws.min[2] < bin_pos[2] < ws.max[2]
    # The box keeps most of what each camera sees of the tote (and not everything).
    for view in arc2.observation.views:
        frac = ws.contains(world_points(view)).mean()
        assert 0.6 < frac < 0.98


def test_arc2017_known_floor_height_inconsistency(arc2):
    """README: the tote floor lies at z = -0.263 m (cam0) and -0.182 m (cam1), about 8 cm apart."""
    ws = arc2.observation.workspace
    floors = []
    for view in arc2.observation.views:
        pts = world_points(view)
        z = pts[ws.contains(pts), 2]
        hist, edges = np.histogram(z, bins=np.arange(-0.35, 0.15, 0.005))
        floors.append(edges[hist.argmax()] + 0.0025)  # most populated height = the floor
    assert floors[0] == pytest.approx(-0.263, abs=0.015)
    assert floors[1] == pytest.approx(-0.182, abs=0.015)
    assert 0.05 < floors[1] - floors[0] < 0.12


# --------------------------------------------------------------------------- arc2017 suction, one camera


def test_arc2017_suction_one_camera(arc1, real_data, caplog):
    obs = arc1.observation
    assert len(obs.views) == 1 and obs.workspace is None
    view = obs.views[0]
    assert view.name == "camera" and arc1.meta["layout"] == "arc2017-suction"
    np.testing.assert_array_equal(view.T_base_cam, np.eye(4))
    assert valid_count(view.depth) == 233_596
    valid = view.depth[view.depth > 0]
    assert valid.min() == pytest.approx(0.126, abs=1e-3) and valid.max() == pytest.approx(0.867, abs=1e-3)
    cam = view.camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == pytest.approx((616.522, 616.522, 311.354, 231.087), abs=1e-3)
    assert_bbox(cam_points(view), [-0.217, -0.281, 0.126], [0.444, 0.268, 0.867], atol=1.5e-3)
    assert view.background_depth is not None and valid_count(view.background_depth) > 100_000
    with caplog.at_level(logging.WARNING, logger="dualgrasp"):
        import_arc2017(real_data / ARC1)
    assert any("no camera pose" in r.getMessage() for r in caplog.records)


# --------------------------------------------------------------------------- apc2016, 15 views


def test_apc2016_views_and_intrinsics(apc, real_data):
    obs = apc.observation
    assert [v.name for v in obs.views] == [f"frame-{i:06d}" for i in range(15)]
    assert apc.meta["frames"] == list(range(15))
    for v in obs.views:
        assert (v.camera.fx, v.camera.fy, v.camera.cx, v.camera.cy) == pytest.approx(
            (615.195, 615.195, 298.443, 247.519), abs=1e-3)
    poses = read_matrices(real_data / APC / "cam.info.txt", "# Camera-to-world extrinsic matrix", 4)
    assert len(poses) == 15
    for v, T in zip(obs.views, poses):
        np.testing.assert_allclose(v.T_base_cam, T, atol=1e-6)  # re-orthonormalised, otherwise the file's pose


def test_apc2016_depth_is_bit_rotated(apc, real_data):
    raw = np.asarray(Image.open(real_data / APC / "frame-000000.depth.png")).astype(np.uint32)
    decoded = (((raw << 13) | (raw >> 3)) & 0xFFFF) / 10000.0
    depth = apc.observation.views[0].depth
    np.testing.assert_allclose(depth, decoded, rtol=0, atol=1e-6)
    valid = depth[depth > 0]
    # README: "view 0: decoded depth 0.09-1.50 m"
    assert valid.min() == pytest.approx(0.09, abs=0.001)
    assert valid.max() == pytest.approx(1.50, abs=0.005)
    assert valid.max() < 1.5
    # Read as plain 1e-4 m units the same PNG would be far outside the shelf (the README's "garbage").
    assert (raw[raw > 0] * 1e-4).max() > 3.0


def test_apc2016_valid_points_per_view(apc):
    """README: "about 77k-89k valid points per view below 1.5 m"."""
    counts = [int(np.count_nonzero((v.depth > 0) & (v.depth < 1.5))) for v in apc.observation.views]
    assert all(77 <= round(n / 1000) <= 89 for n in counts), counts
    assert round(min(counts) / 1000) == 77 and round(max(counts) / 1000) == 89


def test_apc2016_camera_centres(apc):
    """README: centres sweep y = -0.16..+0.14 m at x = 1.14-1.17 m, height 1.155-1.22 m (two rows).

    The y sweep holds. The height and x do not: the cam.info.txt poses put the 15 views in
    *three* rows of five (z = 1.155, 1.218, 1.279 m) and the third row reaches x = 1.192 m. The
    README's height range describes frames 0-9 only.
    """
    c = np.array([v.camera_position for v in apc.observation.views])
    assert c[:, 1].min() == pytest.approx(-0.16, abs=0.005) and c[:, 1].max() == pytest.approx(0.14, abs=0.005)
    # x of frames 0-9 is 1.136-1.177 m: the README's 1.14-1.17 to within its rounding (1 cm).
    assert c[:10, 0].min() == pytest.approx(1.14, abs=0.01) and c[:10, 0].max() == pytest.approx(1.17, abs=0.01)
    assert c[:10, 2].min() == pytest.approx(1.155, abs=0.001) and c[:10, 2].max() == pytest.approx(1.22, abs=0.001)
    rows = c[:, 2].reshape(3, 5)
    assert np.ptp(rows, axis=1).max() < 0.005
    np.testing.assert_allclose(rows.mean(axis=1), [1.156, 1.218, 1.279], atol=0.002)
    assert c[:, 0].max() == pytest.approx(1.19, abs=0.005)


def _apc_fused_subsample(apc, poses=None) -> np.ndarray:
    """README recipe: per view the valid pixels below 1.5 m, every 10th, back-projected to the world."""
    out = []
    for i, v in enumerate(apc.observation.views):
        mask = (v.depth > 0) & (v.depth < 1.5)
        out.append(world_points(v, mask, None if poses is None else poses[i])[::10])
    return np.concatenate(out)


def _apc_refined_poses(apc, real_data) -> list[np.ndarray]:
    """T_world_cam[i] = T_world_cam[7] @ cam.poses.B[i] (upstream loadCalib.m)."""
    rel = read_matrices(real_data / APC / "calibration" / "cam.poses.B.txt", "# Camera-to-camera", 4)
    assert len(rel) == 15
    T7 = apc.observation.views[7].T_base_cam
    return [T7 @ r for r in rel]


def test_apc2016_fused_bbox(apc, real_data):
    """README: 15 views fused (1/10 subsample, 123,386 points) span [1.226,-0.455,0.477]-[2.330,0.434,1.420] m.

    The count is reproduced exactly with "valid and below 1.5 m, every 10th pixel per view".
    That bbox, though, is the one of the *refined* poses (cam.poses.B.txt), reproduced here to
    the mm; with the cam.info.txt poses the importer uses (and the README says to use) it is
    [1.222,-0.464,0.473]-[2.330,0.438,1.418] m, up to 9 mm off in y.
    """
    readme_lo, readme_hi = [1.226, -0.455, 0.477], [2.330, 0.434, 1.420]
    pts = _apc_fused_subsample(apc)
    assert len(pts) == 123_386
    assert_bbox(pts, readme_lo, readme_hi, atol=0.01)
    assert_bbox(pts, [1.222, -0.464, 0.473], [2.330, 0.438, 1.418], atol=1e-3)
    refined = _apc_fused_subsample(apc, _apc_refined_poses(apc, real_data))
    assert len(refined) == 123_386
    assert_bbox(refined, readme_lo, readme_hi, atol=1e-3)


def test_apc2016_views_agree_with_view_7(apc):
    """README: median nearest-neighbour distance from each view to view 7 is 2.0-6.1 mm (cam.info.txt poses).

    With all valid points below 1.5 m (each view subsampled 1/10, against all of view 7) the
    medians come out 2.1-8.3 mm; the README does not say how it filtered, so this checks the
    calibration is consistent to well under a centimetre rather than the exact range.
    """
    views = apc.observation.views
    tree = cKDTree(world_points(views[7], (views[7].depth > 0) & (views[7].depth < 1.5)))
    medians = []
    for i, v in enumerate(views):
        if i == 7:
            continue
        pts = world_points(v, (v.depth > 0) & (v.depth < 1.5))[::10]
        medians.append(np.median(tree.query(pts)[0]))
    medians = np.array(medians)
    assert medians.min() > 0.001 and medians.max() < 0.010, medians
    assert np.median(medians) < 0.006


def test_apc2016_frame_selection(real_data):
    imported = import_apc2016(real_data / APC, frames=[7, 3])
    assert [v.name for v in imported.observation.views] == ["frame-000007", "frame-000003"]
    assert imported.meta["frames"] == [7, 3]


# --------------------------------------------------------------------------- tum


def test_tum_frame(tum):
    obs = tum.observation
    assert len(obs.views) == 1
    view = obs.views[0]
    np.testing.assert_array_equal(view.camera.K, TUM_DEFAULT_K)
    np.testing.assert_array_equal(view.T_base_cam, np.eye(4))
    assert tum.depth_scale == TUM_DEPTH_SCALE == 1 / 5000
    assert valid_count(view.depth) == 248_250
    valid = view.depth[view.depth > 0]
    assert valid.min() == pytest.approx(1.464, abs=1e-3) and valid.max() == pytest.approx(9.331, abs=1e-3)
    pts = cam_points(view)
    assert_bbox(pts, [-5.50, -3.92, 1.46], [4.14, 0.93, 9.33], atol=0.006)
    np.testing.assert_allclose(np.percentile(pts, 2, axis=0), [-1.42, -1.04, 1.59], atol=0.006)
    np.testing.assert_allclose(np.percentile(pts, 98, axis=0), [1.45, 0.87, 3.54], atol=0.006)
    assert "LICENSE.Open3D" in tum.license_files


def test_tum_custom_intrinsics_scale_and_pose(tum, real_data):
    K = np.array([[500.0, 0, 320], [0, 510, 240], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    other = import_tum(real_data / TUM, K=K, depth_scale=1 / 2500, T_base_cam=T).observation.views[0]
    np.testing.assert_array_equal(other.camera.K, K)
    np.testing.assert_array_equal(other.camera_position, [1.0, 2.0, 3.0])
    base = tum.observation.views[0].depth
    np.testing.assert_allclose(other.depth, 2 * base, rtol=1e-6)


def test_tum_explicit_file_names(real_data):
    view = import_tum(real_data / TUM, color="TUM_color.png", depth="TUM_depth.png").observation.views[0]
    assert valid_count(view.depth) == 248_250


# --------------------------------------------------------------------------- imported scenes survive save/load


@pytest.mark.parametrize("which", ["arc2", "arc1", "apc", "tum"])
def test_imported_scene_round_trip(request, tmp_path, which):
    imported = request.getfixturevalue(which)
    out = save_scene(imported.observation, tmp_path / "scene", depth_scale=imported.depth_scale,
                     extra_files=imported.license_files)
    for name in imported.license_files:
        assert (out / name).is_file()
    loaded = load_scene(out)
    assert loaded.meta["importer"] == imported.meta["importer"]
    assert len(loaded.views) == len(imported.observation.views)
    for a, b in zip(imported.observation.views, loaded.views):
        assert a.name == b.name
        np.testing.assert_array_equal(b.color, a.color)
        np.testing.assert_array_equal(b.depth > 0, a.depth > 0)
        np.testing.assert_allclose(b.depth, a.depth, rtol=1e-6, atol=0)  # source units: no quantisation loss
        np.testing.assert_allclose(b.T_base_cam, a.T_base_cam, atol=1e-12)
        assert (a.background_depth is None) == (b.background_depth is None)
    if imported.observation.workspace is not None:
        np.testing.assert_allclose(loaded.workspace.min, imported.observation.workspace.min)


# --------------------------------------------------------------------------- import errors


@pytest.fixture
def arc_copy(tmp_path, real_data) -> Path:
    """A private, editable copy of the two-camera ARC sample."""
    return Path(shutil.copytree(real_data / ARC2, tmp_path / "arc"))


@pytest.fixture
def apc_copy(tmp_path, real_data) -> Path:
    """An editable copy of cam.info.txt with frames 0 and 1 of the APC sample."""
    dst = tmp_path / "apc"
    dst.mkdir()
    shutil.copy(real_data / APC / "cam.info.txt", dst)
    for f in (0, 1):
        for kind in ("color", "depth"):
            shutil.copy(real_data / APC / f"frame-{f:06d}.{kind}.png", dst)
    return dst


def import_error(fn, *args, parts=(), **kwargs) -> InputError:
    with pytest.raises(InputError) as info:
        fn(*args, **kwargs)
    assert isinstance(info.value, DualgraspError)
    msg = str(info.value)
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    return info.value


def test_no_recognised_layout(tmp_path):
    empty = tmp_path / "nothing_here"
    empty.mkdir()
    (empty / "readme.txt").write_text("hello\n")
    import_error(import_arc2017, empty, parts=(str(empty), "no ARC 2017 layout"))
    import_error(import_apc2016, empty, parts=(str(empty / "cam.info.txt"), "not found"))
    import_error(import_tum, empty, parts=(str(empty), "color image", "found 0"))


@pytest.mark.parametrize("fn", [import_arc2017, import_apc2016, import_tum])
def test_source_not_a_directory(tmp_path, fn):
    import_error(fn, tmp_path / "missing", parts=(str(tmp_path / "missing"), "not a directory"))
    (tmp_path / "file").write_text("x")
    import_error(fn, tmp_path / "file", parts=(str(tmp_path / "file"), "not a directory"))


def test_wrong_layout_for_importer(real_data):
    import_error(import_arc2017, real_data / TUM, parts=(str(real_data / TUM), "no ARC 2017 layout"))
    import_error(import_apc2016, real_data / ARC2, parts=("cam.info.txt",))
    import_error(import_tum, real_data / APC, parts=(str(real_data / APC), "exactly one color image", "found 15"))


@pytest.mark.parametrize("text, words", [
    ("619.8 0 314.2\n0 six-hundred 238.9\n0 0 1\n", "cannot parse"),
    ("619.8 0 314.2\n0 619.8 238.9\n", "3x3"),
    pytest.param("", "3x3", marks=pytest.mark.filterwarnings("ignore:loadtxt:UserWarning")),
])
def test_malformed_intrinsics(arc_copy, text, words):
    path = arc_copy / "camera-0.intrinsics.txt"
    path.write_text(text)
    exc = import_error(import_arc2017, arc_copy, parts=(str(path), "K", words))
    assert exc.path == path and exc.field == "K"


def test_invalid_intrinsics_values(arc_copy):
    path = arc_copy / "camera-1.intrinsics.txt"
    path.write_text("-616 0 310\n0 616 247\n0 0 1\n")
    exc = import_error(import_arc2017, arc_copy, parts=("K", "focal"))
    assert isinstance(exc, SceneError)


def test_missing_pose_file(arc_copy):
    path = arc_copy / "camera-1.pose.txt"
    path.unlink()
    exc = import_error(import_arc2017, arc_copy, parts=(str(path), "T_base_cam", "not found"))
    assert exc.path == path


def test_non_rigid_pose_file(arc_copy):
    path = arc_copy / "camera-0.pose.txt"
    T = np.loadtxt(path)
    T[:3, :3] *= 1.05
    np.savetxt(path, T)
    import_error(import_arc2017, arc_copy, parts=(str(path), "T_base_cam", "rigid"))


def test_missing_image_in_arc(arc_copy):
    path = arc_copy / "input-1.depth.png"
    path.unlink()
    import_error(import_arc2017, arc_copy, parts=(str(path), "not found"))


def test_malformed_bin_position(arc_copy):
    path = arc_copy / "bin-position.txt"
    path.write_text("0.97 0.18\n")
    import_error(import_arc2017, arc_copy, parts=(str(path), "bin position"))


def test_apc_frame_without_pose(apc_copy):
    info = apc_copy / "cam.info.txt"
    exc = import_error(import_apc2016, apc_copy, frames=[0, 99], parts=(str(info), "no pose for frame 99"))
    assert exc.path == info
    assert len(import_apc2016(apc_copy, frames=[0, 1]).observation.views) == 2


def test_apc_missing_frame_image(apc_copy):
    # Frame 2 has a pose in cam.info.txt but its images were not copied.
    import_error(import_apc2016, apc_copy, frames=[2], parts=(str(apc_copy / "frame-000002.color.png"), "not found"))


def test_apc_malformed_info(apc_copy):
    info = apc_copy / "cam.info.txt"
    text = info.read_text()
    info.write_text(text.replace("# Color camera intrinsic matrix", "# colour K"))
    import_error(import_apc2016, apc_copy, parts=(str(info), "color K"))
    lines = text.splitlines()
    i = lines.index("# Camera-to-world extrinsic matrix (camera pose) for frame-000001")
    lines[i + 2] = "1.0 two 3.0 4.0"
    info.write_text("\n".join(lines) + "\n")
    import_error(import_apc2016, apc_copy, parts=(str(info), "pose of frame-000001", "4x4"))
    info.write_text("\n".join(line for line in text.splitlines() if "extrinsic matrix (camera pose)" not in line))
    import_error(import_apc2016, apc_copy, parts=(str(info), "poses"))


def test_tum_ambiguous_or_missing_files(tmp_path, real_data):
    src = tmp_path / "tum"
    shutil.copytree(real_data / TUM, src)
    shutil.copy(src / "TUM_color.png", src / "other_color.png")
    import_error(import_tum, src, parts=(str(src), "color image", "found 2"))
    import_error(import_tum, src, color="nope.png", parts=(str(src / "nope.png"), "not found"))
