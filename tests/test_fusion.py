"""Fusion of exact synthetic depth, cross-view disagreement and ICP refinement."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualgrasp.geometry.fusion import FusionConfig, fuse
from dualgrasp.geometry.primitives import Box, Plane, scene_sdf
from dualgrasp.geometry.registration import align_views
from dualgrasp.geometry.transforms import make_transform

import synthetic


@pytest.fixture(scope="module")
def scene():
    return synthetic.tabletop()


def test_fused_points_lie_on_the_true_surfaces(scene):
    shapes, obs = scene
    cloud = fuse(obs)
    assert len(cloud) > 5000
    err = np.abs(scene_sdf(shapes, cloud.points))
    assert np.percentile(err, 99) < 0.002
    assert err.max() < 0.004  # a voxel straddling a box edge averages two faces
    # Everything lies inside the workspace crop.
    assert np.all(obs.workspace.contains(cloud.points))


def test_normals_point_out_of_the_surface_and_toward_their_camera(scene):
    shapes, obs = scene
    cloud = fuse(obs)
    d = np.stack([s.sdf(cloud.points) for s in shapes])
    nearest = np.argmin(np.abs(d), axis=0)
    true_n = np.empty_like(cloud.points, dtype=float)
    for i, s in enumerate(shapes):
        m = nearest == i
        true_n[m] = s.normal(cloud.points[m])
    cos = np.einsum("ij,ij->i", cloud.normals, true_n)
    # Away from edges, normals agree with the exact ones to a few degrees.
    assert np.median(cos) > np.cos(np.radians(3))
    assert np.mean(cos > np.cos(np.radians(20))) > 0.95
    to_cam = cloud.camera_positions[cloud.view_ids] - cloud.points
    assert np.all(np.einsum("ij,ij->i", cloud.normals, to_cam) >= 0)
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-5)


def test_view_and_pixel_of_each_point_back_project_to_it(scene):
    _, obs = scene
    cloud = fuse(obs)
    for i, view in enumerate(obs.views):
        m = cloud.view_ids == i
        assert m.sum() > 1000
        u, v = cloud.pixels[m, 0], cloud.pixels[m, 1]
        pix_pts = view.camera.backproject_pixels(u, v, view.depth[v, u])
        base = pix_pts @ view.T_base_cam[:3, :3].T + view.T_base_cam[:3, 3]
        # The pixel is a member of the point's voxel: within one voxel diagonal.
        assert np.linalg.norm(base - cloud.points[m], axis=1).max() < np.sqrt(3) * cloud.voxel_size


def test_two_views_of_one_object_do_not_double_it():
    # Top face at z = 0.1025, between voxel boundaries (a face exactly on a boundary
    # splits into two voxel layers by rounding, which is not what this test is about).
    box = Box(make_transform(t=[0.5, 0.0, 0.05125]), np.array([0.12, 0.12, 0.1025]))
    shapes = [Plane(), box]
    obs = synthetic.render(shapes)
    both = fuse(obs)
    def top(c):
        return c.points[(np.abs(c.points[:, 2] - 0.1025) < 0.003) & (np.abs(box.sdf(c.points)) < 0.003)]

    top_both = top(both)
    # The top face is seen by both cameras: one layer, at the voxel spacing, not two interleaved.
    assert np.std(top_both[:, 2]) < 0.001
    singles = [top(fuse(type(obs)((v,), obs.workspace))) for v in obs.views]
    assert len(top_both) < 0.8 * sum(len(s) for s in singles)
    expected = (0.12 / both.voxel_size) ** 2
    assert 0.8 * expected < len(top_both) < 1.3 * expected


def test_workspace_crop_and_empty_workspace_error(scene):
    from dualgrasp.errors import SceneError
    from dualgrasp.scene import Observation, Workspace

    _, obs = scene
    far = Observation(obs.views, Workspace(np.array([5.0, 5.0, 5.0]), np.array([6.0, 6.0, 6.0])))
    with pytest.raises(SceneError, match="workspace"):
        fuse(far)


def test_disagreement_is_measured_and_refinement_removes_it():
    shapes, _ = synthetic.tabletop()
    # Shift the recorded pose of the right camera by 6 cm, mostly down, and tilt it 2 degrees:
    # the kind of error the ARC sample has.
    error = make_transform(Rotation.from_euler("xyz", [0.0, 2.0, 1.0], degrees=True).as_matrix(),
                           [0.02, -0.015, -0.06])
    obs = synthetic.render(shapes, offsets={"front_right": error})
    _, report = align_views(obs, refine=False)
    assert report[0].reference and report[0].disagreement_before_m is None
    assert report[1].disagreement_before_m > 0.02
    refined, report = align_views(obs, refine=True)
    assert report[1].disagreement_after_m < 0.003
    true_T = synthetic.CAMERA_POSES["front_right"]
    got = refined.view("front_right").T_base_cam
    assert np.linalg.norm(got[:3, 3] - true_T[:3, 3]) < 0.005
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ true_T[:3, :3].T).as_rotvec()))
    assert angle < 0.5
    # The reference camera is the anchor: untouched.
    np.testing.assert_array_equal(refined.views[0].T_base_cam, obs.views[0].T_base_cam)


def test_correct_calibration_measures_near_zero():
    _, obs = synthetic.tabletop()
    _, report = align_views(obs, refine=False)
    assert report[1].disagreement_before_m < 0.003


def test_background_depth_marks_static_points():
    from dataclasses import replace

    from dualgrasp.scene import Observation

    shapes, obs = synthetic.tabletop()
    empty = synthetic.render(shapes[:1])
    views = tuple(replace(v, background_depth=e.depth) for v, e in zip(obs.views, empty.views))
    cloud = fuse(Observation(views, obs.workspace), FusionConfig())
    on_table = np.abs(cloud.points[:, 2]) < 0.002
    objects = scene_sdf(shapes[1:], cloud.points) < 0.003
    assert cloud.background[on_table & ~objects].mean() > 0.95
    assert cloud.background[objects & (cloud.points[:, 2] > 0.02)].mean() < 0.02


def test_views_on_threads_give_the_same_cloud(scene):
    _, obs = scene
    one = fuse(obs, FusionConfig(threads=1))
    many = fuse(obs, FusionConfig(threads=None))
    for name in ("points", "colors", "normals", "view_ids", "pixels", "background"):
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name), err_msg=name)


def test_voxel_average_matches_separate_means():
    from dualgrasp.geometry.pointcloud import voxel_average, voxel_downsample

    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.05, 0.05, size=(5000, 3)).astype(np.float32)
    values = rng.uniform(0, 255, size=(5000, 4)).astype(np.float32)
    grid, means = voxel_average(np.concatenate([pts, values], axis=1), 0.01)
    ref = voxel_downsample(pts, 0.01)
    np.testing.assert_array_equal(grid.points, ref.points)
    np.testing.assert_array_equal(grid.inverse, ref.inverse)
    np.testing.assert_array_equal(grid.first, ref.first)
    np.testing.assert_array_equal(means, ref.mean(values))
    # Each voxel's first member is the lowest input index inside it.
    assert np.all(grid.first == np.array([np.flatnonzero(grid.inverse == k)[0] for k in range(len(grid.first))]))


def test_without_pixel_normals_every_voxel_still_gets_one(scene):
    _, obs = scene
    cloud = fuse(obs, FusionConfig(normal_step=0))  # no image normals: PCA or facing the camera
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-5)


def test_free_space_vote_drops_a_phantom_and_keeps_real_surfaces():
    # Three cameras on a table with a box; the first one reads the box 12 % too near (a glossy
    # face: a phantom sheet in the air). The other two see the box behind that sheet, so they saw
    # through it: its points go, and the real surfaces lose almost nothing. With two cameras the
    # vote is off (neither can outvote the other).
    from dataclasses import replace

    from dualgrasp.geometry.camera import look_at

    box = Box(make_transform(t=[0.5, 0.0, synthetic.TABLE_Z + 0.05]), np.array([0.12, 0.12, 0.10]))
    shapes = [Plane(make_transform(t=[0, 0, synthetic.TABLE_Z])), box]
    poses = dict(synthetic.CAMERA_POSES, back=look_at(np.array([0.95, 0.05, 0.6]), np.array([0.5, 0.0, 0.0])))
    obs = synthetic.render(shapes, poses)
    first = obs.views[0]
    on_box = np.abs(scene_sdf([box], _pixels_in_base(first))) < 0.003
    depth = first.depth.copy()
    depth[on_box.reshape(depth.shape)] *= 0.88
    obs = replace(obs, views=(replace(first, depth=depth),) + obs.views[1:])

    def split(cloud):
        d = np.abs(scene_sdf(shapes, cloud.points.astype(np.float64)))
        return int((d > 0.015).sum()), int((d < 0.005).sum())  # phantom, real

    phantom_off, real_off = split(fuse(obs, FusionConfig(free_space_views=0)))
    phantom_on, real_on = split(fuse(obs))
    assert phantom_off > 500 and phantom_on < 0.05 * phantom_off
    assert real_on > 0.98 * real_off
    two = replace(obs, views=obs.views[:2])
    assert len(fuse(two)) == len(fuse(two, FusionConfig(free_space_views=0)))


def _pixels_in_base(view) -> np.ndarray:
    """(H*W, 3) base-frame points of every pixel of ``view`` (missing depth: at the camera)."""
    h, w = view.depth.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    z = view.depth.ravel().astype(np.float64)
    cam = np.c_[(u.ravel() - view.camera.cx) * z / view.camera.fx, (v.ravel() - view.camera.cy) * z / view.camera.fy, z]
    return cam @ view.T_base_cam[:3, :3].T + view.T_base_cam[:3, 3]
