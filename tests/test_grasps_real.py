"""The built-in generator on one-view and noisy depth: completion of the unseen back, the
opening over thick surfaces, stray points; and on a real capture (issue 13, item 4)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dualgrasp.geometry.camera import look_at
from dualgrasp.geometry.fusion import fuse
from dualgrasp.geometry.primitives import Box, Cylinder, Plane, sample_surface
from dualgrasp.geometry.proposals import propose_objects
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.grasps.completion import complete_boxes
from dualgrasp.grasps.generator import GraspConfig, generate_grasps, pads_hold, round_sections
from dualgrasp.grasps.gripper import PANDA
from dualgrasp.scene import Observation, make_view

import synthetic
from test_grasps import collides_exactly, force_closure_exactly

DATA = Path(__file__).resolve().parent.parent / "data" / "real"

#: The real-depth options off: the generator as it was before them.
OFF = GraspConfig(completion=False, adapt_width=False, collision_min_points=1, stray_neighbours=0, veil_angle_deg=0.0,
                  densify_min_grasps=0)


def one_view(shape):
    """``shape`` on the table seen by one camera from its front and above."""
    obs = synthetic.render([Plane(), shape], {"front": look_at(np.array([0.05, 0.05, 0.45]),
                                                               np.array([0.5, 0.0, 0.1]))})
    cloud = fuse(obs)
    props = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    return shape, obs, cloud, props


def one_view_box():
    """A 6 x 16 x 21 cm box (a cereal box) seen by one camera from its front and above."""
    return one_view(Box(synthetic.yaw(0.2, [0.5, 0.0, 0.105]), np.array([0.06, 0.16, 0.21])))


def colliding(grasps, shapes, spacing=0.0015, at_most: int | None = None) -> list[int]:
    """Indices of grasps whose hand meets the exact shapes (of ``at_most`` spread over the set)."""
    surface = np.concatenate([sample_surface(s, spacing)[0] for s in shapes])
    which = range(len(grasps)) if at_most is None or len(grasps) <= at_most else \
        np.linspace(0, len(grasps) - 1, at_most).astype(int)
    return [int(i) for i in which if collides_exactly(grasps, int(i), surface, shapes)]


def with_flying_pixels(obs: Observation, rng: np.random.Generator, rings: int = 4, prob: float = 0.8) -> Observation:
    """Mixed pixels at depth edges: rings of background pixels next to a foreground edge get
    a depth a little behind their foreground neighbour (0.4-1.2 cm per ring), a smooth veil
    that the fusion's edge filter (3x3 depth span) lets through."""
    views = []
    for v in obs.views:
        d = v.depth.astype(float).copy()
        for _ in range(rings):
            new = d.copy()
            for shift in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                nd = np.roll(d, shift, axis=(0, 1))
                bg = (nd > 0) & ((d == 0) | (nd < d - 0.03)) & (rng.random(d.shape) < prob)
                veil = nd[bg] + rng.uniform(0.004, 0.012, bg.sum())
                new[bg] = np.minimum(np.where(new[bg] > 0, new[bg], np.inf), veil)
            d = new
        views.append(make_view(v.name, color=v.color, depth=d.astype(v.depth.dtype), K=v.camera.K,
                               T_base_cam=v.T_base_cam))
    return Observation(tuple(views), obs.workspace)


def test_one_view_box_gets_grasps_on_its_completed_back():
    box, obs, cloud, props = one_view_box()
    assert len(props.objects) == 1
    # Without completion: no antipodal pair (the back is never seen) and the fingers behind
    # the box are in the camera's shadow.
    before, _ = generate_grasps(cloud, props, OFF, rng=np.random.default_rng(0), views=obs)
    assert len(before) == 0
    grasps, stats = generate_grasps(cloud, props, rng=np.random.default_rng(0), views=obs)
    assert stats.per_object.get(0, 0) >= 20, stats
    # No finger inside the true back of the box, nor anywhere else in it.
    assert colliding(grasps, [box]) == []
    closure = np.mean([force_closure_exactly(grasps, i, [box]) for i in range(len(grasps))])
    assert closure >= 0.85, closure
    # They close across the unseen 6 cm depth, not the 16 cm width.
    assert np.all(grasps.widths <= 0.08)


def test_one_view_can_is_completed_as_a_cylinder():
    can, obs, cloud, props = one_view(Cylinder(synthetic.yaw(0.0, [0.5, 0.0, 0.06]), 0.03, 0.12))
    (cb,) = complete_boxes(props.objects, props.plane, max_width=0.075, spacing=0.005, trim=0.01,
                           seen_distance=1.5 * cloud.voxel_size, pad=0.005, circle_residual=0.003)
    assert abs(cb.radius - 0.0325) < 0.003 and np.linalg.norm(cb.center[:2] - [0.5, 0.0]) < 0.003
    before, _ = generate_grasps(cloud, props, OFF, rng=np.random.default_rng(0), views=obs)
    grasps, _ = generate_grasps(cloud, props, rng=np.random.default_rng(0), views=obs)
    assert len(before) == 0 and len(grasps) >= 20
    assert colliding(grasps, [can], at_most=120) == []
    # Measured 93 % (a box completion gave 33 %: off-centre lines meet the box's flat back).
    closure = np.mean([force_closure_exactly(grasps, i, [can]) for i in range(len(grasps))])
    assert closure >= 0.85, closure


def test_completed_box_is_close_to_the_true_box():
    box, _, cloud, props = one_view_box()
    (cb,) = complete_boxes(props.objects, props.plane, max_width=0.075, spacing=0.005, trim=0.01,
                           seen_distance=1.5 * cloud.voxel_size, pad=0.005, circle_residual=0.003)
    assert cb.radius == 0  # a box is not taken for a cylinder
    assert np.allclose(np.sort(cb.extent), [0.06, 0.16, 0.21], atol=0.012), cb.extent
    assert np.linalg.norm(cb.center - box.T_base_shape[:3, 3]) < 0.01
    # The virtual points are on the unseen faces only: none near a seen one.
    assert len(cb.points) > 100 and np.allclose(np.linalg.norm(cb.normals, axis=1), 1.0)


def test_flying_pixels_at_depth_edges_do_not_kill_the_grasps():
    shapes = synthetic.four_objects()
    clean_obs = synthetic.render(shapes)
    noisy = with_flying_pixels(clean_obs, np.random.default_rng(1))
    cloud = fuse(noisy)
    props = propose_objects(cloud, noisy, rng=np.random.default_rng(0))
    assert len(props.objects) == 4
    clean_cloud = fuse(clean_obs)
    clean_props = propose_objects(clean_cloud, clean_obs, rng=np.random.default_rng(0))
    clean, _ = generate_grasps(clean_cloud, clean_props, rng=np.random.default_rng(0), views=clean_obs)
    # The opening over thick surfaces is what a veil needs (off by default: docs/grasps.md).
    wide = replace(GraspConfig(), adapt_width=True)
    grasps, stats = generate_grasps(cloud, props, wide, rng=np.random.default_rng(0), views=noisy)
    default, _ = generate_grasps(cloud, props, rng=np.random.default_rng(0), views=noisy)
    old, old_stats = generate_grasps(cloud, props, OFF, rng=np.random.default_rng(0), views=noisy)
    # Measured: 423 clean; with the veil 302 with adapt_width, 156 with the defaults (255 and 104
    # before the denser search of objects short of 20), 93 with the real-depth options off.
    assert len(grasps) >= 0.5 * len(clean), (len(grasps), len(clean))
    assert len(grasps) >= 2 * len(old) and len(default) >= len(old)
    assert min(stats.per_object.values()) >= 15, stats.per_object
    bad = colliding(grasps, shapes[1:], at_most=120)
    assert len(bad) <= 2, f"{len(bad)} of 120 grasps collide with the exact shapes"


@pytest.mark.skipif(not (DATA / "tum_rgbd_desk_1cam").is_dir(), reason="real data not in the checkout")
def test_real_one_camera_capture_gets_grasps_on_holdable_proposals():
    import dualgrasp
    from dualgrasp.io.importers import import_tum
    from dualgrasp.placement import place_observation

    obs = place_observation(import_tum(DATA / "tum_rgbd_desk_1cam").observation, rng=np.random.default_rng(0))
    perception = dualgrasp.perceive(obs.observation)
    holdable = [p.id for p in perception.proposals.objects if p.extent[1] <= 0.08]
    assert len(holdable) >= 3
    _, stats = generate_grasps(perception.cloud, perception.proposals, rng=np.random.default_rng(0),
                               views=perception.observation)
    _, old = generate_grasps(perception.cloud, perception.proposals, OFF, rng=np.random.default_rng(0),
                             views=perception.observation)
    counts = sorted((stats.per_object.get(i, 0) for i in holdable), reverse=True)
    old_counts = [old.per_object.get(i, 0) for i in holdable]
    # Measured (seed 0): 25, 8, 5, 0 with the defaults (the denser search adds none: 60-350 points
    # per object at 2-3 m); 0, 3, 15, 4 (22 in all) with the options off.
    assert counts[0] >= 12 and counts[1] >= 6, counts
    assert sum(counts) >= 1.5 * sum(old_counts), (counts, old_counts)


def test_real_depth_options_are_config_fields():
    cfg = GraspConfig()
    assert cfg.completion and not cfg.adapt_width and cfg.collision_min_points >= 1
    assert replace(cfg, completion=False).completion is False


def test_completed_back_never_lies_where_a_camera_saw_through():
    """A mug's box holds its handle and the free space beside it. The virtual faces of the
    completed box are carved by the measurements (generator: a virtual point where some camera
    measured a surface behind it is dropped): the faces beside the handle, which the cameras
    see through, go; the back, which no camera sees, stays."""
    from dualgrasp.grasps.generator import _in_shadow, _seen_free

    shapes = [Plane()] + synthetic.mug(0.5, 0.0, yaw_angle=np.pi)  # handle towards the cameras
    obs = synthetic.render(shapes)
    cloud = fuse(obs)
    props = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    assert len(props.objects) == 1
    (cb,) = complete_boxes(props.objects, props.plane, max_width=0.2, spacing=0.005, trim=0.01,
                           seen_distance=1.5 * cloud.voxel_size, pad=0.005)
    free = _seen_free(cb.points, obs, 0.01)
    kept = cb.points[~free]
    body = shapes[1]
    # Beside the handle (outside the body, in front of it, where the cameras look through): carved.
    beside = (body.sdf(cb.points) > 0.015) & (cb.points[:, 0] < 0.5)
    assert beside.sum() > 20 and free[beside].mean() > 0.9, free[beside].mean()
    # Right behind the body (away from both cameras, which look from the front left and right):
    # kept, and every kept point is in the shadow.
    behind = (cb.points[:, 0] > 0.5 + 0.03) & (np.abs(cb.points[:, 1]) < 0.02)
    assert behind.sum() > 20 and (~free[behind]).mean() > 0.6, (~free[behind]).mean()  # measured 0.78
    in_view = _in_shadow(kept, obs, 0.01) | ~_seen_free(kept, obs, 0.01)
    assert in_view.all()


def _real130_cups(crop=(30, 630, 600, 1280)):
    """The ClearGrasp real130 opaque capture (four cups, our hand-labelled instances as the
    segmenter's masks), cropped to the cups (rows, cols: the intrinsics follow the crop),
    placed in front of the robot: (perception, {cup name: proposal id})."""
    import sys

    import cv2

    import dualgrasp
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.placement import place_observation

    sys.path.insert(0, str(DATA.parents[1] / "benchmarks"))
    from segmentation import REAL130_NAMES, read_exr_zip_half

    d = DATA / "cleargrasp_real130"
    r0, r1, c0, c1 = crop
    color = cv2.cvtColor(cv2.imread(str(d / "000000130-opaque-rgb-img.jpg")), cv2.COLOR_BGR2RGB)[r0:r1, c0:c1]
    depth = read_exr_zip_half(d / "000000130-opaque-depth-img.exr")[r0:r1, c0:c1]
    depth = np.where(np.isfinite(depth), depth, 0).astype(np.float32)
    lab = cv2.imread(str(d / "000000130-instances.ours.png"), cv2.IMREAD_GRAYSCALE)[r0:r1, c0:c1]
    K = np.array([[921.0, 0, 642.0 - c0], [0, 921.0, 359.0 - r0], [0, 0, 1]])
    masks = {REAL130_NAMES[int(k)]: lab == k for k in np.unique(lab[lab > 0])}
    view = make_view("camera", color=color, depth=depth, K=K, T_base_cam=np.eye(4), masks=masks)
    obs = place_observation(Observation((view,)), rng=np.random.default_rng(0)).observation
    perception = dualgrasp.perceive(obs, PerceptionConfig(measure=False))
    from dualgrasp.planning.plan import _ground_by_masks

    grounded, _ = _ground_by_masks(sorted(masks), perception)
    return perception, {n: p.id for n, p in grounded.items()}


@pytest.mark.skipif(not (DATA / "cleargrasp_real130").is_dir(), reason="real data not in the checkout")
def test_real_cups_get_20_grasps_each_with_the_denser_search():
    perception, cups = _real130_cups()
    assert len(cups) == 4
    run = {}
    for label, cfg in (("default", GraspConfig()), ("sparse", replace(GraspConfig(), densify_min_grasps=0))):
        _, stats = generate_grasps(perception.cloud, perception.proposals, cfg, rng=np.random.default_rng(0),
                                   views=perception.observation)
        run[label] = {n: stats.per_object.get(i, 0) for n, i in cups.items()}
        # Every hand pose searched is either returned collision-free or rejected by one test.
        assert sum(stats.rejected.values()) + stats.collision_free == stats.hypotheses // len(cfg.insertions)
    assert min(run["default"].values()) >= 20, run
    # Only the cups short of 20 are searched again; none loses grasps.
    for n, k in run["sparse"].items():
        assert run["default"][n] >= k
        assert k >= 20 or run["default"][n] > k, (n, run)


def test_rejections_are_counted_by_the_test_that_made_them():
    box, obs, cloud, props = one_view_box()
    # Without completion the box has no antipodal pair; its box-fallback poses clear the
    # points (measured 51 of 75) and then reach behind the box, into the camera's shadow.
    _, seen = generate_grasps(cloud, props, OFF, rng=np.random.default_rng(0), views=obs)
    _, blind = generate_grasps(cloud, props, OFF, rng=np.random.default_rng(0))
    assert seen.returned == 0 and seen.rejected["shadow"] > 0
    assert blind.rejected["shadow"] == 0 and blind.collision_free == seen.rejected["shadow"]
    assert blind.rejected["fingers"] == seen.rejected["fingers"] > 0
    for st in (seen, blind):
        assert set(st.rejected) == {"fingers", "pads", "plane", "body", "shadow"}
        assert st.rejected["pads"] == 0  # by default the pads test ranks, it rejects nothing
        assert sum(st.rejected.values()) + st.collision_free == st.hypotheses // len(OFF.insertions)


def test_unseen_space_over_seen_free_space_is_free_only_where_nothing_can_stand():
    """The space behind a raised bar (a handle 8 cm over the table) is unseen, but the camera
    sees the table and the space under it: nothing standing on the table can be there. The
    space behind a standing box is unseen down to the table: something could stand there."""
    from dualgrasp.geometry.proposals import SupportPlane
    from dualgrasp.grasps.generator import _in_shadow, _over_seen_free

    bar = Box(synthetic.yaw(np.pi / 2, [0.5, 0.0, 0.08]), np.array([0.2, 0.015, 0.015]))
    box = Box(synthetic.yaw(np.pi / 2, [0.5, 0.0, 0.05]), np.array([0.2, 0.03, 0.10]))
    plane = SupportPlane(np.array([0.0, 0.0, 1.0]), 0.0, num_inliers=1)
    camera = {"front": look_at(np.array([0.05, 0.0, 0.45]), np.array([0.5, 0.0, 0.05]))}
    # Just behind each, away from the camera (+x), at mid height: both in the shadow.
    for shape, probe, expect in ((bar, [0.52, 0.0, 0.07], True), (box, [0.54, 0.0, 0.05], False)):
        obs = synthetic.render([Plane(), shape], camera)
        p = np.array([probe, [probe[0], 0.05, probe[2]]])
        assert _in_shadow(p, obs, 0.01).all()
        assert (_over_seen_free(p, obs, plane, 0.01, (0.01, 0.02, 0.04)) == expect).all()


def test_grasps_on_a_raised_bar_are_not_refused_for_its_shadow():
    """A bar held over the table and seen from one side: poses whose fingers reach into the
    space behind it (which no camera sees) are kept once that space is known to hold nothing
    standing, so the fingers go deeper; none of them meets the bar. (Completion off: it would
    box the bar down to the table. Near the bar's ends some grasps close obliquely and catch
    its unseen corner with or without the rule: they are left out here.)"""
    bar = Box(synthetic.yaw(np.pi / 2, [0.5, 0.0, 0.08]), np.array([0.2, 0.02, 0.02]))
    shape, obs, cloud, props = one_view(bar)
    base = replace(GraspConfig(), completion=False)
    deep = {}
    for drops in ((), base.shadow_support_drops):
        g, st = generate_grasps(cloud, props, replace(base, shadow_support_drops=drops),
                                rng=np.random.default_rng(0), views=obs)
        mid = np.flatnonzero(np.abs(g.translations[:, 1]) < 0.07)
        hits = len(set(colliding(g, [shape])) & set(mid.tolist()))
        deep[drops] = (int((g.depths[mid] >= 0.018).sum()), st.rejected["shadow"], hits)
    (deep_strict, shadow_strict, hits_strict), (deep_rule, shadow_rule, hits_rule) = deep.values()
    # No pose loses every insertion to the shadow with the rule (measured 0). Strict, none does
    # either since the enclosure grasps open a voxel more at the bar's silhouette (7 before, and
    # those fingers met its back edge): strict refuses the deep insertions, which the depth shows.
    assert shadow_rule == 0 and shadow_rule <= shadow_strict
    assert deep_rule > 2 * deep_strict  # measured 30 and 5
    # Measured 0 with the rule and 0 without (before the silhouette margin, 1 without: an
    # enclosure grasp centred on the seen half of the bar, at 9 mm, its far finger on the unseen
    # back face; and 3 with either once the faces had to be peaks of the shared-normal count).
    assert hits_rule <= hits_strict and hits_rule == 0


@pytest.mark.parametrize("height", [0.01, 0.08])
def test_the_measured_part_ends_at_a_depth_edge_only_where_the_camera_saw_past_it(height):
    """A 2 cm bar lying on the table (centre 1 cm up) and the same bar held 8 cm over it, seen
    from the front and above. Where the fused top face ends at the back, the camera saw past the
    bar (the table behind, a depth jump whose pixels the fusion drops): a silhouette, there the
    enclosure grasps open a voxel more. Below the front face the lying bar meets the table, the
    depth runs on without a jump: no silhouette, and no wider finger into the table; under the
    raised bar the camera saw the table far behind: a silhouette. Along the top, and over the
    front edge between two seen faces: none."""
    from dualgrasp.geometry.fusion import FusionConfig, depth_edges
    from dualgrasp.grasps.generator import _at_depth_edge

    bar = Box(synthetic.yaw(np.pi / 2, [0.5, 0.0, height]), np.array([0.2, 0.02, 0.02]))
    _, obs, cloud, props = one_view(bar)
    pts, nrm = np.asarray(cloud.points, float), np.asarray(cloud.normals, float)
    on = (props.labels == props.objects[0].id) & (np.abs(pts[:, 1]) < 0.05)
    top, front = np.flatnonzero(on & (nrm[:, 2] > 0.8)), np.flatnonzero(on & (nrm[:, 0] < -0.8))
    edges = [depth_edges(v.depth, FusionConfig().edge_jump) for v in obs.views]

    def at_edge(idx, direction):
        return _at_depth_edge(pts[idx], np.tile(direction, (len(idx), 1)), cloud.voxel_size, obs, edges,
                              GraspConfig().shadow_tolerance)

    back = top[np.argsort(-pts[top, 0])[:8]]      # the last top points, at the back
    bottom = front[np.argsort(pts[front, 2])[:8]]  # the lowest front points
    assert at_edge(back, [1.0, 0.0, 0.0]).all()
    below = at_edge(bottom, [0.0, 0.0, -1.0])
    assert below.all() if height > 0.05 else not below.any()
    mid = top[np.abs(pts[top, 0] - 0.5) < 0.003][:8]
    assert len(mid) and not at_edge(mid, [0.0, 1.0, 0.0]).any()
    assert not at_edge(top[np.argsort(pts[top, 0])[:8]], [-1.0, 0.0, 0.0]).any()


def _seen_only(cloud, props, normals, keep):
    """The cloud with only its ``keep`` points (as a camera on one side would have measured them),
    the given ``normals`` (N, 3) as its normals, and its one proposal relabelled to match."""
    from dataclasses import replace

    labels = props.labels[keep]
    cloud = replace(cloud, points=cloud.points[keep], normals=normals[keep].astype(np.float32),
                    colors=cloud.colors[keep], view_ids=cloud.view_ids[keep], pixels=cloud.pixels[keep],
                    background=cloud.background[keep])
    idx = np.flatnonzero(labels == 0)
    p = props.objects[0]
    return cloud, replace(props, labels=labels, objects=(replace(p, indices=idx, points=np.asarray(cloud.points)[idx]),))


def _block_with_handle(width: float, height: float):
    """A 14 x 14 x 10 cm block with an 8 cm bar of ``width`` x ``height`` out of its -x side, as an
    exact cloud: ``(handle box, cloud, proposals, a copy of the normals to edit, the points in the
    handle's frame, which points are the handle's)``."""
    body = Box(synthetic.yaw(0.0, [0.55, 0.0, 0.05]), np.array([0.14, 0.14, 0.10]))
    handle = Box(synthetic.yaw(0.0, [0.44, 0.0, 0.07]), np.array([0.08, width, height]))
    cloud, props = synthetic.exact_cloud([[body, handle]], spacing=0.003)
    pts, nrm = np.asarray(cloud.points, float), np.asarray(cloud.normals, float).copy()
    local = pts - handle.T_base_shape[:3, 3]
    on_handle = (props.labels == 0) & np.all(np.abs(local) <= handle.size / 2 + 1e-6, axis=1)
    return handle, cloud, props, nrm, local, on_handle


def test_enclosure_grasps_close_squared_to_a_handle_whose_edges_have_blended_normals():
    """A flat handle (2.4 x 1.4 cm section, 8 cm out of a block's side) seen from above and one
    side only (its bottom and far side unseen: the enclosure grasps' case), with the normals a
    fused cloud estimates at its edges (the mean of the two faces'): the fingers close across the
    handle's axis along one of its faces (horizontal across its width, or vertical), never along
    an edge's blended normal, 45 deg between them, which pinches the bar by two opposite edges."""
    handle, cloud, props, nrm, local, on_handle = _block_with_handle(0.024, 0.014)
    half = handle.size / 2
    # Unseen: the handle's bottom face and its -y side.
    unseen = on_handle & ((nrm[:, 2] < -0.5) | (nrm[:, 1] < -0.5))
    # The edge between the two seen faces: within 6 mm of it, an estimated normal turns from the
    # face's towards the other face's, 45 deg at the edge (an estimate over a neighbourhood
    # that reaches over the edge).
    seen = on_handle & ~unseen
    to_side = half[1] - local[:, 1]  # from the +y side face, on the top face
    to_top = half[2] - local[:, 2]   # from the top face, on the side face
    band = 0.006
    top = seen & (nrm[:, 2] > 0.5) & (to_side < band)
    side = seen & (nrm[:, 1] > 0.5) & (to_top < band)
    t_top = np.radians(45.0) * (1 - to_side[top] / band)
    nrm[top] = np.c_[np.zeros(top.sum()), np.sin(t_top), np.cos(t_top)]
    t_side = np.radians(45.0) * (1 - to_top[side] / band)
    nrm[side] = np.c_[np.zeros(side.sum()), np.cos(t_side), np.sin(t_side)]
    cloud, props = _seen_only(cloud, props, nrm, ~unseen)
    # Enough enclosure samples that the handle, a few per cent of the object's surface, gets some.
    grasps, _ = generate_grasps(cloud, props, GraspConfig(enclosure_samples=1000), rng=np.random.default_rng(0))
    c = PANDA.contact_centers(grasps) - handle.T_base_shape[:3, 3]
    # Along the handle, clear of its outer end (x = -4 cm; there the neighbourhood is as wide as
    # it is long and its axis estimate goes astray: docs/grasps.md, the known limit) and of the body.
    held = np.all(np.abs(c) <= half + 0.004, axis=1) & (c[:, 0] > -half[0] + 0.015) & (c[:, 0] < half[0] - 0.01)
    # Measured: 0 here with the sampled point's own normal (all 12 handle grasps at the outer
    # end, closing 25-35 deg off the handle's cross-section, or 1.5 cm from it), 6 now.
    assert held.sum() >= 5
    b = np.abs(grasps.closings[held])
    # Squared: along y (across the width) or z (vertical), within 20 deg.
    squared = np.maximum(b[:, 1], b[:, 2]) >= np.cos(np.radians(20))
    assert squared.all(), np.round(grasps.closings[held][~squared], 2)


def test_enclosure_grasps_hold_a_small_handle_seen_from_both_sides():
    """A 1.3 cm square handle seen from above and from both sides (only its bottom unseen), its
    top edges' normals blended as a fused cloud's are: the enclosure step alone (no antipodal
    sampling) still closes across it, squared to its side faces. Before, a sample whose two
    sides both faced the fingers in view was left to the antipodal test, and on the simulated
    cups' and pots' handles that test left no grasp the planner could reach (docs/grasps.md, "A
    pot held by one handle")."""
    handle, cloud, props, nrm, local, on_handle = _block_with_handle(0.013, 0.013)
    half = handle.size / 2
    unseen = on_handle & (nrm[:, 2] < -0.5)
    band = 0.005  # within 5 mm of a top edge the normal turns towards the other face, 45 deg at it
    for sign in (1.0, -1.0):
        to_side = half[1] - sign * local[:, 1]
        to_top = half[2] - local[:, 2]
        top = on_handle & ~unseen & (nrm[:, 2] > 0.5) & (to_side < band)
        side = on_handle & ~unseen & (sign * nrm[:, 1] > 0.5) & (to_top < band)
        t = np.radians(45.0) * (1 - to_side[top] / band)
        nrm[top] = np.c_[np.zeros(top.sum()), sign * np.sin(t), np.cos(t)]
        t = np.radians(45.0) * (1 - to_top[side] / band)
        nrm[side] = np.c_[np.zeros(side.sum()), sign * np.cos(t), np.sin(t)]
    cloud, props = _seen_only(cloud, props, nrm, ~unseen)
    config = GraspConfig(enclosure_samples=1000, samples_per_object=0, completion=False)
    grasps, _ = generate_grasps(cloud, props, config, rng=np.random.default_rng(0))
    c = PANDA.contact_centers(grasps) - handle.T_base_shape[:3, 3]
    held = np.all(np.abs(c) <= half + 0.004, axis=1) & (c[:, 0] > -half[0] + 0.015) & (c[:, 0] < half[0] - 0.01)
    # Measured: 37 now, 0 when both sides in view left the sample to the antipodal test.
    assert held.sum() >= 10
    across = np.abs(grasps.closings[held][:, 1]) >= np.cos(np.radians(20))
    assert across.all()


def _mug_with_body(radius: float, yaw_angle: float):
    """``synthetic.mug`` with a body of the given radius (the C handle of 1.2 cm bars on its +x side)."""
    T = synthetic.yaw(yaw_angle, [0.5, 0.0, 0.0])
    bar = 0.012
    return [Cylinder(T @ make_transform(t=[0, 0, 0.05]), radius, 0.10),
            Box(T @ make_transform(t=[radius + 0.015, 0, 0.08]), np.array([0.036, bar, bar])),
            Box(T @ make_transform(t=[radius + 0.015, 0, 0.025]), np.array([0.036, bar, bar])),
            Box(T @ make_transform(t=[radius + 0.03, 0, 0.0525]), np.array([bar, bar, 0.067]))]


def _seen_from_above(shapes):
    """The exact cloud of one object as one camera above the robot's base (0, 0, 0.8) measures it:
    only the surface that faces the camera within 75 deg (the fusion drops grazing pixels), with
    normals 0.15 rad noisy per component (a fused cloud's estimated normals)."""
    cloud, props = synthetic.exact_cloud([shapes], spacing=0.003)
    pts, nrm = np.asarray(cloud.points, float), np.asarray(cloud.normals, float)
    ray = pts - np.array([0.0, 0.0, 0.8])
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    keep = (props.labels < 0) | (-(nrm * ray).sum(axis=1) > np.cos(np.radians(75.0)))
    noisy = nrm + np.random.default_rng(0).normal(scale=0.15, size=nrm.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    return _seen_only(cloud, props, noisy, keep)


def test_grasps_on_a_round_body_wider_than_the_opening_do_not_hold_and_rank_below_its_handle():
    """A mug whose body (8.2 cm) is wider than the Panda's 8 cm opening, seen from above on one
    side (docs/grasps.md, "Round bodies"): its side's footprint gives the full circle (the handle's
    points left out), and every grasp on the body fails ``pads_hold`` (near-half chords the pads'
    slope test on the circle rejects, fingers that would land on its unseen side), so the handle's
    grasps rank first. Before, seven body grasps passed ``pads_hold`` on the measured points and
    one, an enclosure grasp across the near arc at quality 0.5, ranked second."""
    from dualgrasp.grasps.completion import fit_round_sections

    shapes = _mug_with_body(0.041, np.pi / 4)
    cloud, props = _seen_from_above(shapes)
    pts = np.asarray(cloud.points, float)
    sections = fit_round_sections(pts, props.labels, [0], up=props.plane.normal, residual=0.003)
    sec = sections[0]
    assert abs(sec.radius - 0.041) < 1e-3
    assert np.linalg.norm(sec.center[:2] - [0.5, 0.0]) < 1e-3
    assert sec.inliers < 0.9 * sec.side  # the handle is not the body
    assert sec.span_deg < 200  # one side seen
    grasps, _ = generate_grasps(cloud, props, GraspConfig(), rng=np.random.default_rng(0))
    cc = PANDA.contact_centers(grasps)
    on_body = shapes[0].sdf(cc) < np.min([s.sdf(cc) for s in shapes[1:]], axis=0)
    held = pads_hold(grasps, cloud.points, props.labels, GraspConfig(), plane=props.plane)
    assert on_body.sum() >= 3 and (held & ~on_body).sum() >= 10
    assert not held[on_body].any()
    assert grasps.scores[on_body].max() < grasps.scores[held & ~on_body].max()
    assert not on_body[:5].any()
    # Fitted once (as a plan does, for every proposal), the sections give the same grasps and verdicts.
    fitted = round_sections(cloud.points, props.labels, GraspConfig(), plane=props.plane)
    assert set(fitted) == {0} and fitted[0].radius == sec.radius
    again, _ = generate_grasps(cloud, props, GraspConfig(), rng=np.random.default_rng(0), round_sections=fitted)
    assert np.array_equal(again.translations, grasps.translations) and np.array_equal(again.scores, grasps.scores)
    assert np.array_equal(pads_hold(grasps, cloud.points, props.labels, GraspConfig(), plane=props.plane,
                                    round_sections=fitted), held)
    # A box is no round body (its footprint's corners are centimetres off any circle).
    c, p = _seen_from_above([Box(synthetic.yaw(0.3, [0.5, 0.0, 0.05]), np.array([0.07, 0.05, 0.10]))])
    assert fit_round_sections(np.asarray(c.points, float), p.labels, [0], up=p.plane.normal, residual=0.003) == {}


def test_a_round_body_taken_from_above_holds_only_near_its_axis():
    """A 7 cm round body taken from above, the fingers closing horizontally: the pads touch its
    side where it is widest between them, at the chord nearest the axis the pad covers, whose
    normal is asin(offset / R) off the closing axis; beyond the friction cone (0.447 R at mu 0.5)
    the squeeze pushes the body out sideways (simulated pour, development seed 61: a closing line
    3.3 cm from the axis of a 3.5 cm cup, the fingers closed on nothing). The chord is the same at
    every height, so the slope test along the approach passed such a grasp."""
    from scipy.spatial.transform import Rotation

    shapes = _mug_with_body(0.035, np.pi / 2)  # the handle on +y, away from these grasps
    cloud, props = _seen_from_above(shapes)
    top = 0.10
    # Approach straight down, the fingers closing along x, towards the camera: the hand frame's
    # columns (x, y = closing, z = approach), docs/grasps.md.
    hand = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    quat = np.repeat(Rotation.from_matrix(hand).as_quat()[None], 3, axis=0)
    offsets = np.array([0.0, 0.010, 0.030])  # the closing line's distance from the axis, away from the handle
    widths = np.array([0.078, 0.078, 0.064])  # each clears the widest chord under its pads
    tips = np.stack([np.full(3, 0.5), -offsets, np.full(3, top - 0.02)], axis=1)
    grasps = PANDA.grasps_from_tcp(tips + [0.0, 0.0, 0.0088], quat, widths, object_ids=np.zeros(3, dtype=int))
    held = pads_hold(grasps, cloud.points, props.labels, GraspConfig(), plane=props.plane)
    assert held.tolist() == [True, True, False]
    # The measured points alone hold all three (the pads' runs and slope): it is the circle's cone.
    flat = pads_hold(grasps, cloud.points, props.labels, replace(GraspConfig(), completion_circle_residual=0.0),
                     plane=props.plane)
    assert flat.all()


def test_a_round_body_the_hand_straddles_keeps_its_grasps():
    """The same mug with a 6 cm body (a bottle's): the fingers pass its diameter with a centimetre
    each side, and the round-body tests leave its grasps held and ranked first. Those closing
    near its rim (the box grasps from above, their closing line 2.5-2.9 cm from the axis) press
    it where its normal is outside the friction cone, and do not hold (the test above)."""
    shapes = _mug_with_body(0.03, np.pi / 2)
    cloud, props = _seen_from_above(shapes)
    grasps, _ = generate_grasps(cloud, props, GraspConfig(), rng=np.random.default_rng(0))
    cc = PANDA.contact_centers(grasps)
    on_body = shapes[0].sdf(cc) < np.min([s.sdf(cc) for s in shapes[1:]], axis=0)
    held = pads_hold(grasps, cloud.points, props.labels, GraspConfig(), plane=props.plane)
    # The closing line's distance from the body's axis (horizontal).
    b = grasps.closings * [1.0, 1.0, 0.0]
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    d = (cc - [0.5, 0.0, 0.0]) * [1.0, 1.0, 0.0]
    off = np.linalg.norm(d - np.einsum("ij,ij->i", d, b)[:, None] * b, axis=1)
    near = on_body & (off < 0.02)  # the pads' edge (9 mm out) within 0.37 R of the axis: 22 deg
    assert near.sum() >= 10 and held[near].mean() >= 0.9
    assert not held[on_body & (off > 0.027)].any()  # the pads' nearest edge 0.6 R out: 37 deg
    assert on_body[:5].all()


def _arc_whisk_handle():
    """The ARC 2017 two-camera tote fused as benchmarks/real_frames.py fuses it (refined onto
    camera-1), the proposal holding the whisk, and its points on our hand label of the handle."""
    import cv2

    from dualgrasp.geometry.transforms import apply, invert
    from dualgrasp.io.importers import import_arc2017
    from dualgrasp.perception import PerceptionConfig, perceive

    arc = DATA / "arc2017_tote_2cam"
    perception = perceive(import_arc2017(arc).observation,
                          PerceptionConfig(refine=True, reference="camera-1", measure=False))
    pts = perception.cloud.points.astype(float)
    view = perception.observation.views[1]
    mask = cv2.imread(str(arc / "whisk-handle-1.ours.png"), cv2.IMREAD_GRAYSCALE) > 0
    uv, z = view.camera.project(apply(invert(view.T_base_cam), pts))
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok = (z > 0) & (u >= 0) & (u < mask.shape[1]) & (v >= 0) & (v < mask.shape[0])
    on = np.zeros(len(pts), dtype=bool)
    on[ok] = mask[v[ok], u[ok]]
    labels = perception.proposals.labels
    whisk = int(np.bincount(labels[on & (labels >= 0)]).argmax())
    return perception, whisk, on & (labels == whisk)


@pytest.mark.skipif(not (DATA / "arc2017_tote_2cam" / "whisk-handle-1.ours.png").is_file(),
                    reason="real data not in the checkout")
def test_a_lying_handle_loses_its_poses_to_the_floor_first_and_then_to_the_tote_wall():
    """The ARC whisk's wooden handle (3 cm thick, lying on the tote floor, the tote's side wall
    5-10 cm beside it; docs/grasps.md, "A handle lying beside a wall"). The support plane's
    verdict needs no point, so it is counted first (``rejected["plane"]``): it is the same with
    every other point of the scene taken away. Counted after the finger test (before), the
    floor's poses were the fingers' (832 of 928 poses, plane 93; now plane 750, fingers 175). Of what the floor leaves,
    the top of the hand (20.8 cm along the closing axis) meets the wall: moved away, the
    handle's free poses rise several times over."""
    import dataclasses

    perception, whisk, handle = _arc_whisk_handle()
    cloud, props = perception.cloud, perception.proposals
    pts = cloud.points.astype(float)
    labels = props.labels

    def run(points):
        c = dataclasses.replace(cloud, points=points.astype(np.float32))
        return generate_grasps(c, props, rng=np.random.default_rng(0), objects=[whisk],
                               views=perception.observation, focus=pts[handle])

    # The wall: points on no object more than 4 cm beside the handle's axis and over the floor, on
    # the side where such points stand higher than the handle (4 cm; the floor is flat).
    centre = pts[handle].mean(axis=0)
    up = props.plane.normal
    flat = pts[handle] - centre
    flat -= np.outer(flat @ up, up)
    axis = np.linalg.svd(flat, full_matrices=False)[2][0]
    lateral = (pts - centre) @ np.cross(up, axis)
    height = props.plane.height(pts)
    tall = (labels < 0) & (height > 0.04) & (np.abs(lateral) > 0.04) & (np.abs(lateral) < 0.15) \
        & (np.abs((pts - centre) @ axis) < 0.1)
    sign = np.sign(np.median(lateral[tall]))
    wall = (labels < 0) & (height > 0.01) & (sign * lateral > 0.04)
    assert handle.sum() >= 100 and wall.sum() >= 1000, (handle.sum(), wall.sum())  # measured 148 and 2809

    _, st = run(pts)
    poses = st.collision_free + sum(st.rejected.values())
    # Measured: 750 of 928 poses below the floor, 175 by the fingers / the top of the hand, 3 free.
    assert st.rejected["plane"] > 0.75 * poses
    assert st.collision_free <= 10

    alone = pts.copy()
    alone[labels != whisk] += np.array([0.0, 0.0, 5.0])  # everything but the whisk 5 m up
    _, st_alone = run(alone)
    assert st_alone.rejected["plane"] == st.rejected["plane"]

    no_wall = pts.copy()
    no_wall[wall] += np.array([0.0, 0.0, 5.0])
    _, st_wall = run(no_wall)
    assert st_wall.rejected["plane"] == st.rejected["plane"]
    # Measured 3 -> 50 free poses (27 grasps); the whisk alone, 61.
    assert st_wall.collision_free >= 3 * max(1, st.collision_free), (st.collision_free, st_wall.collision_free)
