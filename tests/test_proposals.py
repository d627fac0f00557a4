"""Support plane and object proposals on synthetic and real scenes."""

from pathlib import Path

import numpy as np
import pytest

from dualgrasp.geometry.fusion import fuse
from dualgrasp.geometry.primitives import Box, Plane
from dualgrasp.geometry.proposals import ProposalConfig, cluster_points, fit_support_plane, oriented_box, \
    ransac_iterations, \
    propose_objects
from dualgrasp.geometry.transforms import make_transform

import synthetic


@pytest.fixture(scope="module")
def tabletop():
    shapes, obs = synthetic.tabletop()
    cloud = fuse(obs)
    return shapes, obs, cloud, propose_objects(cloud, obs, rng=np.random.default_rng(0))


def _match(proposals, objects):
    """Proposal nearest to each true object's centre."""
    out = {}
    for name, shape, extent in objects:
        c = shape.T_base_shape[:3, 3].copy()
        c[2] = extent[2] / 2
        d = [np.linalg.norm(p.center - c) for p in proposals.objects]
        out[name] = (proposals.objects[int(np.argmin(d))], c, extent, min(d))
    return out


def test_plane_and_object_count(tabletop):
    _, _, _, props = tabletop
    assert props.plane is not None
    assert props.plane.tilt_deg < 0.5
    assert abs(props.plane.offset) < 0.002  # the table is z = 0
    assert len(props.objects) == 3


def test_centres_and_extents_recovered(tabletop):
    _, _, _, props = tabletop
    for name, (p, centre, extent, dist) in _match(props, synthetic.tabletop_objects()).items():
        assert dist < 0.01, name
        # Horizontal extents sorted (the box axes are longest-first), height along up.
        got = np.r_[np.sort(p.extent[:2])[::-1], p.extent[2]]
        if name == "ball":
            # Both cameras are in front: the back of a sphere is never seen, so its
            # depth along the viewing direction is short by the hidden cap.
            assert 0.05 < got[1] <= extent[1] + 0.005
            got, extent = got[[0, 2]], extent[[0, 2]]
        np.testing.assert_allclose(got, extent, atol=0.01, err_msg=name)
        np.testing.assert_allclose(p.axes[:, 2], [0, 0, 1], atol=0.01)


def test_box_orientation_recovered(tabletop):
    _, _, _, props = tabletop
    p, *_ = _match(props, synthetic.tabletop_objects())["box"]
    long_axis = p.axes[:, 0]
    true_long = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    assert abs(long_axis @ true_long) > np.cos(np.radians(5))
    assert np.linalg.det(p.axes) == pytest.approx(1.0, abs=1e-6)


def test_masks_match_rendered_labels(tabletop):
    from dualgrasp.geometry.primitives import raycast_depth

    shapes, obs, _, props = tabletop
    matched = _match(props, synthetic.tabletop_objects())
    for vi, view in enumerate(obs.views):
        _, label = raycast_depth(shapes, view.camera.K, view.T_base_cam, view.width, view.height)
        for k, name in enumerate(["box", "can", "ball"]):
            p = matched[name][0]
            truth = label == k + 1
            vm = p.views[vi]
            assert vm is not None
            inter = (vm.mask & truth).sum()
            iou = inter / (vm.mask | truth).sum()
            assert iou > 0.8, (view.name, name, iou)
            rows, cols = np.nonzero(truth)
            u0, v0, u1, v1 = vm.bbox
            assert abs(u0 - cols.min()) <= 3 and abs(u1 - cols.max()) <= 3
            assert abs(v0 - rows.min()) <= 3 and abs(v1 - rows.max()) <= 3


def test_occluded_object_gets_no_mask_where_hidden():
    # A tall box in front of the right camera hides a small one behind it.
    front = Box(make_transform(t=[0.30, -0.22, 0.15]), np.array([0.04, 0.30, 0.30]))
    hidden = Box(make_transform(t=[0.45, -0.28, 0.03]), np.array([0.06, 0.06, 0.06]))
    shapes = [Plane(), front, hidden]
    obs = synthetic.render(shapes)
    from dualgrasp.geometry.primitives import raycast_depth

    cloud = fuse(obs)
    props = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    small = min(props.objects, key=lambda p: np.linalg.norm(p.center[:2] - [0.45, -0.28]))
    assert np.linalg.norm(small.center[:2] - [0.45, -0.28]) < 0.01
    for vi, view in enumerate(obs.views):
        _, label = raycast_depth(shapes, view.camera.K, view.T_base_cam, view.width, view.height)
        visible = label == 2
        vm = small.views[vi]
        got = np.zeros_like(visible) if vm is None else vm.mask
        # Never claims pixels where something else is in front.
        assert (got & (label == 1)).sum() == 0
        assert (got & ~visible).sum() <= 0.15 * max(visible.sum(), 1)
        assert (got & visible).sum() >= 0.8 * visible.sum()
    # Hidden from the right camera entirely, seen by the left one.
    assert small.views[1] is None or small.views[1].num_pixels < 10
    assert small.views[0] is not None


def test_empty_table_gives_no_proposals():
    _, obs = synthetic.tabletop(with_objects=False)
    cloud = fuse(obs)
    props = propose_objects(cloud, obs)
    assert props.plane is not None and len(props.objects) == 0


def test_ransac_ignores_walls_and_is_seeded():
    rng = np.random.default_rng(3)
    floor = np.c_[rng.uniform(0, 1, 3000), rng.uniform(0, 1, 3000), rng.normal(0, 0.001, 3000)]
    wall = np.c_[rng.normal(0, 0.001, 6000), rng.uniform(0, 1, 6000), rng.uniform(0, 1, 6000)]
    pts = np.r_[floor, wall]
    a = fit_support_plane(pts, ProposalConfig(), np.random.default_rng(0))
    b = fit_support_plane(pts, ProposalConfig(), np.random.default_rng(0))
    assert a.tilt_deg < 1 and abs(a.offset) < 0.002  # the bigger wall is not a table
    np.testing.assert_array_equal(a.normal, b.normal)


def test_cluster_points_tolerance():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 0.05, (200, 3))
    b = rng.uniform(0, 0.05, (200, 3)) + [0.08, 0, 0]  # 3 cm gap
    c = rng.uniform(0, 0.005, (5, 3)) + [0.5, 0.5, 0.5]  # noise
    labels = cluster_points(np.r_[a, b, c], tolerance=0.01, min_points=20)
    assert len(set(labels[:200])) == 1 and len(set(labels[200:400])) == 1
    assert labels[0] != labels[200]
    assert np.all(labels[400:] == -1)


def test_oriented_box_of_rotated_cuboid():
    rng = np.random.default_rng(0)
    local = rng.uniform(-0.5, 0.5, (5000, 3)) * [0.2, 0.1, 0.05]
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    pts = local @ R.T + [1.0, 2.0, 0.3]
    center, axes, extent = oriented_box(pts, up=np.array([0, 0, 1.0]))
    np.testing.assert_allclose(center, [1.0, 2.0, 0.3], atol=0.003)
    np.testing.assert_allclose(extent, [0.2, 0.1, 0.05], atol=0.003)
    assert abs(axes[:, 0] @ R[:, 0]) > 0.999


def test_support_plane_is_not_the_top_of_flat_clutter():
    # A floor that shows little depth (shiny steel, as in the APC 2016 shelf bin) around a
    # flat layer of clutter 2 cm thick: the layer's top holds more points, but the floor shows
    # just beneath it all around, so the floor is the support.
    rng = np.random.default_rng(5)
    floor = np.c_[rng.uniform(0, 0.6, 6000), rng.uniform(0, 0.6, 6000), rng.normal(0, 0.001, 6000)]
    inner = np.all((floor[:, :2] > 0.1) & (floor[:, :2] < 0.5), axis=1)
    floor = floor[~inner][:1200]  # a sparse ring of floor
    layer = np.c_[rng.uniform(0.1, 0.5, 2000), rng.uniform(0.1, 0.5, 2000), 0.02 + rng.normal(0, 0.001, 2000)]
    pts = np.r_[floor, layer]
    plane = fit_support_plane(pts, ProposalConfig(), np.random.default_rng(0))
    assert plane.tilt_deg < 1 and abs(plane.offset) < 0.003
    # Without the rule the layer's top wins on inliers alone.
    old = fit_support_plane(pts, ProposalConfig(below_band=0.0), np.random.default_rng(0))
    assert abs(old.offset + 0.02) < 0.003


def test_floor_far_below_a_desk_does_not_count():
    # Points more than below_band under a plane (the floor under a desk) do not count against it.
    rng = np.random.default_rng(6)
    desk = np.c_[rng.uniform(0, 0.6, 3000), rng.uniform(0, 0.6, 3000), rng.normal(0, 0.001, 3000)]
    floor = np.c_[rng.uniform(-0.5, 1.0, 2000), rng.uniform(-0.5, 1.0, 2000), -0.7 + rng.normal(0, 0.001, 2000)]
    plane = fit_support_plane(np.r_[desk, floor], ProposalConfig(), np.random.default_rng(0))
    assert abs(plane.offset) < 0.003


def test_apc_bin_floor_is_level():
    # The APC 2016 bin (frames 0, 7, 14, levelled with place): the plane is the floor the
    # objects stand on, not one tilted 4-5 deg through the chenille stems lying on it.
    from dualgrasp.io.importers import import_apc2016
    from dualgrasp.perception import PerceptionConfig, perceive
    from dualgrasp.placement import place_observation

    src = Path(__file__).resolve().parent.parent / "data" / "real" / "apc2016_shelf_15view"
    obs = place_observation(import_apc2016(src, frames=[0, 7, 14]).observation,
                            rng=np.random.default_rng(0)).observation
    plane = perceive(obs, PerceptionConfig(measure=False)).proposals.plane
    assert plane.tilt_deg < 2.0  # measured 0.6 (1.2 before the RANSAC bound and re-fit, 4.7 before the rule)


def test_ransac_iterations_is_the_standard_bound():
    # N = log(1 - p) / log(1 - w^3): w = 0.5, p = 0.99 gives 34.5 (Hartley and Zisserman, table 4.3: 35).
    assert abs(ransac_iterations(0.5, 0.99) - 34.5) < 0.1
    assert ransac_iterations(0.0, 0.99) == float("inf") and ransac_iterations(1.0, 0.99) == 1.0
    assert ransac_iterations(0.1, 0.999) > 6000  # a floor showing 10 % between objects


def _sparse_floor_scene(rng: np.random.Generator) -> np.ndarray:
    """A level floor (z = 0) that shows only between the objects on it: 10 % of the points, with
    4 mm noise (several cameras that disagree by millimetres); eight upright cylinders (side and
    top disc, 1 mm noise) and a back wall."""
    parts = [np.c_[rng.uniform(0, 0.4, 1000), rng.uniform(0, 0.3, 1000), rng.normal(0, 0.004, 1000)]]
    for _ in range(8):
        c, r, h = rng.uniform([0.05, 0.05], [0.35, 0.25]), rng.uniform(0.02, 0.05), rng.uniform(0.05, 0.2)
        a = rng.uniform(0, 2 * np.pi, 800)
        side = np.c_[c + r * np.c_[np.cos(a), np.sin(a)], rng.uniform(0, h, 800)]
        rr, b = r * np.sqrt(rng.uniform(0, 1, 200)), rng.uniform(0, 2 * np.pi, 200)
        top = np.c_[c + rr[:, None] * np.c_[np.cos(b), np.sin(b)], np.full(200, h)]
        parts.append(np.r_[side, top] + rng.normal(0, 0.001, (1000, 3)))
    parts.append(np.c_[rng.normal(0.42, 0.002, 1500), rng.uniform(0, 0.3, 1500), rng.uniform(0, 0.25, 1500)])
    return np.concatenate(parts)


def test_a_sparse_noisy_floor_is_found_for_every_seed():
    # 256 hypotheses hit a 10 % floor with three points only 23 % of the time; the bound
    # (ransac_iterations) draws until one is likely, and the robust re-fit of the best few
    # levels the noisy triple. Measured: tilt <= 0.94 deg and |height| <= 5.3 mm over these
    # seeds (0.07-28 deg and up to 11 cm with a fixed 256 draws and no re-fit).
    worst_tilt, worst_h = 0.0, 0.0
    for seed in range(1000, 1010):
        pts = _sparse_floor_scene(np.random.default_rng(seed))
        plane = fit_support_plane(pts, ProposalConfig(), np.random.default_rng(seed))
        worst_tilt = max(worst_tilt, plane.tilt_deg)
        worst_h = max(worst_h, abs(plane.offset / plane.normal[2]))
    assert worst_tilt < 1.5 and worst_h < 0.008


def test_apc_bin_floor_is_level_for_any_seed():
    # The same bin, other rng seeds of place and of perception, and other frame sets: before the
    # iteration bound, the robust re-fit and place's "beneath" rule the tilt ranged 0.1-29 deg
    # over seeds 0-29 ([1, 8]: place itself levelled on a plane tilted 7 deg through the floor for
    # seeds 1002 and 1005). Measured after: 0.5-1.5 deg.
    from dualgrasp.io.importers import import_apc2016
    from dualgrasp.perception import PerceptionConfig, perceive
    from dualgrasp.placement import place_observation

    src = Path(__file__).resolve().parent.parent / "data" / "real" / "apc2016_shelf_15view"
    for frames, seeds in (([0, 7, 14], (1000, 1001)), ([1, 8], (1002, 1005))):
        imported = import_apc2016(src, frames=frames, masks=False).observation
        for seed in seeds:
            obs = place_observation(imported, rng=np.random.default_rng(seed)).observation
            per = perceive(obs, PerceptionConfig(measure=False), rng=np.random.default_rng(seed))
            assert per.proposals.plane.tilt_deg < 2.0, (frames, seed)
    # The fit alone on the last cloud, over more seeds: one plane, not a spread.
    tilts = [fit_support_plane(per.cloud.points, ProposalConfig(), np.random.default_rng(s)).tilt_deg
             for s in range(1010, 1020)]
    assert max(tilts) < 2.0 and max(tilts) - min(tilts) < 1.0
