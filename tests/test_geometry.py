"""Camera model, transforms and exact primitives."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualgrasp.geometry.camera import PinholeCamera, intrinsics_from_fov, look_at
from dualgrasp.geometry.primitives import Box, Cylinder, Plane, Sphere, raycast_depth
from dualgrasp.geometry.transforms import apply, invert, is_rigid, make_transform, rigidity_error


@pytest.fixture
def camera():
    K = np.array([[525.0, 0, 319.5], [0, 520.0, 239.5], [0, 0, 1]])
    return PinholeCamera(K=K, width=640, height=480)


def test_project_backproject_round_trip(camera):
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 639, 500)
    v = rng.uniform(0, 479, 500)
    z = rng.uniform(0.2, 5.0, 500)
    pts = camera.backproject_pixels(u, v, z)
    uv, depth = camera.project(pts)
    np.testing.assert_allclose(uv[:, 0], u, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], v, atol=1e-9)
    np.testing.assert_allclose(depth, z)


def test_backproject_image_matches_pixel_formula(camera):
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    pts = camera.backproject(depth)
    # Pixel (u=0, v=0) lies up-left of the principal point: x < 0, y < 0 (OpenCV: y down).
    np.testing.assert_allclose(pts[0, 0], [(0 - 319.5) * 2 / 525, (0 - 239.5) * 2 / 520, 2.0], rtol=1e-6)
    np.testing.assert_allclose(pts[240, 320], [0.5 * 2 / 525, 0.5 * 2 / 520, 2.0], rtol=1e-5)


def test_points_behind_camera_are_outside(camera):
    u, v, inside = camera.project_to_pixels(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [10.0, 0.0, 1.0]]))
    assert inside.tolist() == [False, True, False]
    assert (u[1], v[1]) == (320, 240)  # rint(319.5) = 320 (round half to even)


def test_look_at_is_opencv_and_rigid():
    T = look_at(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]))
    assert is_rigid(T)
    R = T[:3, :3]
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)  # optical axis forward (+x)
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)  # image right is robot right (-y)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # image down is down
    cam = PinholeCamera(intrinsics_from_fov(640, 480, 60), 640, 480)
    u, v, inside = cam.project_to_pixels(apply(invert(T), np.array([[2.0, 0.0, 1.0]])))
    assert inside[0] and abs(u[0] - 319.5) <= 0.5 and abs(v[0] - 239.5) <= 0.5


def test_intrinsics_from_fov():
    K = intrinsics_from_fov(640, 480, 90.0)
    assert K[0, 0] == pytest.approx(240.0) and K[1, 1] == pytest.approx(240.0)


def test_rigidity():
    R = Rotation.from_euler("xyz", [0.1, -0.4, 2.0]).as_matrix()
    T = make_transform(R, [1, 2, 3])
    assert is_rigid(T)
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)
    assert not is_rigid(make_transform(R * 1.01))
    assert not is_rigid(make_transform(np.diag([1.0, 1.0, -1.0])))
    assert rigidity_error(np.full((4, 4), np.nan)) == np.inf


@pytest.mark.parametrize("shape", [
    Box(make_transform(Rotation.from_euler("z", 0.5).as_matrix(), [0.5, 0, 0.1]), np.array([0.2, 0.1, 0.05])),
    Sphere(make_transform(t=[0.5, 0.1, 0.2]), 0.07),
    Cylinder(make_transform(Rotation.from_euler("x", 1.2).as_matrix(), [0.4, -0.1, 0.1]), 0.03, 0.15),
])
def test_primitive_raycast_lands_on_surface_and_normals_are_outward(shape):
    rng = np.random.default_rng(1)
    centre = shape.T_base_shape[:3, 3]
    origins = centre + rng.normal(size=(3000, 3)) * 0.5
    dirs = centre - origins + rng.normal(size=(3000, 3)) * 0.05
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t = shape.raycast(origins, dirs)
    hit = np.isfinite(t)
    assert hit.sum() > 1000
    p = origins[hit] + t[hit, None] * dirs[hit]
    assert np.abs(shape.sdf(p)).max() < 1e-9
    n = shape.normal(p)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    # A ray that hits from outside meets the surface against its outward normal.
    outside = shape.sdf(origins[hit]) > 0
    assert np.all(np.einsum("ij,ij->i", n[outside], dirs[hit][outside]) < 1e-6)


def test_raycast_depth_of_a_plane():
    K = intrinsics_from_fov(64, 48, 60)
    T = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), up=np.array([0.0, 1.0, 0.0]))
    depth, label = raycast_depth([Plane()], K, T, 64, 48)
    assert np.all(label == 0)
    np.testing.assert_allclose(depth, 1.0, rtol=1e-5)


@pytest.mark.parametrize("seed", range(6))
def test_cell_components_labels_as_ndimage_does(seed):
    """26-connected components of occupied cells: the same labels, in the same order, as
    scipy.ndimage.label on the dense grid (what cluster_points used before)."""
    from scipy import ndimage

    from dualgrasp.geometry.pointcloud import cell_components

    rng = np.random.default_rng(seed)
    span = rng.integers(2, 30, size=3)
    cells = rng.integers(0, span, size=(int(rng.integers(1, 2000)), 3)) + rng.integers(-50, 50, size=3)
    c = cells - cells.min(axis=0)
    grid = np.zeros(tuple(c.max(axis=0) + 1), dtype=bool)
    grid[tuple(c.T)] = True
    lab, count = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    got = cell_components(cells)
    np.testing.assert_array_equal(got, lab[tuple(c.T)] - 1)
    assert got.max() + 1 == count


def test_cell_components_diagonal_touch_and_gap():
    from dualgrasp.geometry.pointcloud import cell_components

    cells = np.array([[0, 0, 0], [1, 1, 1], [3, 1, 1], [0, 0, 0]])  # corner touch; a one-cell gap; a repeat
    np.testing.assert_array_equal(cell_components(cells), [0, 0, 1, 0])
    assert cell_components(np.zeros((0, 3), dtype=int)).shape == (0,)
