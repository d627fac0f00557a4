"""Grasp sets, the Panda hand conversions, and the built-in generator on exact geometry."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualgrasp.errors import InputError
from dualgrasp.geometry.primitives import Box, Cylinder, Sphere, sample_surface
from dualgrasp.geometry.transforms import apply, invert, make_transform
from dualgrasp.grasps.generator import GraspConfig, generate_grasps, pads_hold
from dualgrasp.grasps.graspset import GraspSet, load_graspnet_npy
from dualgrasp.grasps.gripper import PANDA

import synthetic

MU = 0.5


def random_grasps(n: int, rng: np.random.Generator) -> GraspSet:
    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    return GraspSet(scores=rng.random(n), widths=rng.uniform(0.01, 0.08, n), heights=np.full(n, 0.02),
                    depths=rng.uniform(0.01, 0.04, n), rotations=R, translations=rng.normal(size=(n, 3)),
                    object_ids=rng.integers(-1, 5, n))


# --------------------------------------------------------------------------- GraspSet and frames


def test_graspnet_array_round_trip(tmp_path):
    g = random_grasps(50, np.random.default_rng(0))
    a = g.to_array()
    assert a.shape == (50, 17)
    # graspnetAPI layout: score, width, height, depth, R row-major, t, object id.
    np.testing.assert_array_equal(a[:, 4:13].reshape(-1, 3, 3), g.rotations)
    np.testing.assert_array_equal(a[:, 13:16], g.translations)
    path = tmp_path / "grasps.npy"
    g.save_npy(path)
    back = load_graspnet_npy(path, max_width=None)
    np.testing.assert_allclose(back.to_array(), a)


def test_transform_to_base_frame_matches_point_transform():
    rng = np.random.default_rng(1)
    g = random_grasps(20, rng)
    T = make_transform(Rotation.random(random_state=3).as_matrix(), [0.3, -0.2, 0.9])
    moved = g.transformed(T)
    np.testing.assert_allclose(moved.translations, apply(T, g.translations))
    np.testing.assert_allclose(moved.fingertip_centers, apply(T, g.fingertip_centers), atol=1e-12)
    np.testing.assert_allclose(moved.transformed(invert(T)).to_array(), g.to_array(), atol=1e-12)


def test_panda_tcp_conversion_worked_example():
    # Approach straight down, closing along base y, grasp point 10 cm above the origin.
    R = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)  # columns: a=-z, b=+y, h=a x b=+x
    assert np.allclose(R[:, 0], [0, 0, -1]) and np.allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2])
    g = GraspSet(np.array([1.0]), np.array([0.05]), np.array([0.018]), np.array([0.02]), R[None],
                 np.array([[0.5, 0.0, 0.10]]), np.array([0]))
    pos, quat = PANDA.tcp_poses(g)
    # Fingertips 2 cm below t; the TCP 8.8 mm above the fingertips; the flange 11.22 cm above them.
    np.testing.assert_allclose(g.fingertip_centers[0], [0.5, 0.0, 0.08])
    np.testing.assert_allclose(pos[0], [0.5, 0.0, 0.08 + 0.0088], atol=1e-12)
    np.testing.assert_allclose(PANDA.flange_positions(g)[0], [0.5, 0.0, 0.08 + 0.1122], atol=1e-12)
    hand = Rotation.from_quat(quat[0]).as_matrix()
    np.testing.assert_allclose(hand[:, 2], [0, 0, -1], atol=1e-12)  # hand z = approach
    np.testing.assert_allclose(hand[:, 1], [0, 1, 0], atol=1e-12)   # hand y = closing
    # Hand x = -height = -x: the hand is the base frame turned 180 deg about y.
    np.testing.assert_allclose(quat[0], [0.0, 1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(PANDA.contact_centers(g)[0], [0.5, 0.0, 0.089], atol=1e-12)


def test_panda_tcp_round_trip():
    g = random_grasps(40, np.random.default_rng(2))
    pos, quat = PANDA.tcp_poses(g)
    back = PANDA.grasps_from_tcp(pos, quat, g.widths, depth=0.02)
    np.testing.assert_allclose(back.fingertip_centers, g.fingertip_centers, atol=1e-12)
    np.testing.assert_allclose(back.rotations, g.rotations, atol=1e-12)
    assert np.allclose(np.linalg.det(PANDA.hand_rotations(g)), 1.0)


def test_nms_removes_near_duplicates_and_keeps_the_best():
    rng = np.random.default_rng(4)
    base = random_grasps(1, rng)
    small = Rotation.from_rotvec([0, 0, np.radians(10)]).as_matrix()
    flip = np.diag([1.0, -1.0, -1.0])  # fingers swapped: the same grasp
    R0 = base.rotations[0]
    rot = np.stack([R0, R0 @ small, R0 @ flip, R0 @ Rotation.from_rotvec([0, 0, 1.2]).as_matrix(), R0])
    t = np.stack([base.translations[0]] * 4 + [base.translations[0] + [0.1, 0, 0]])
    t[1] += 0.01
    g = GraspSet(np.array([0.5, 0.9, 0.7, 0.3, 0.2]), np.full(5, 0.05), np.full(5, 0.02), np.full(5, 0.02), rot,
                 t, np.zeros(5, int))
    kept = g.nms(0.03, 30.0)
    # 0.9 suppresses 0.5 (1 cm, 10 deg) and 0.7 (the finger swap); 0.3 differs by 69 deg; 0.2 is 10 cm away.
    np.testing.assert_allclose(kept.scores, [0.9, 0.3, 0.2])


def test_nms_is_greedy_in_score_order():
    # a (best) suppresses b, b would suppress c, but b is gone, so c survives.
    t = np.array([[0, 0, 0], [0.02, 0, 0], [0.04, 0, 0]], dtype=float)
    g = GraspSet(np.array([1.0, 0.9, 0.8]), np.full(3, 0.05), np.full(3, 0.02), np.full(3, 0.02),
                 np.repeat(np.eye(3)[None], 3, axis=0), t, np.zeros(3, int))
    np.testing.assert_allclose(g.nms(0.025, 30).scores, [1.0, 0.8])


@pytest.mark.parametrize("bad, message", [
    (np.zeros((3, 16)), "(N, 17)"),
    (np.full((2, 17), np.nan), "NaN"),
])
def test_npy_loader_rejects_bad_arrays(tmp_path, bad, message):
    path = tmp_path / "g.npy"
    np.save(path, bad)
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        load_graspnet_npy(path)
    assert str(path) in str(exc.value)


def test_npy_loader_rejects_non_rotations_and_drops_wide_grasps(tmp_path, caplog):
    g = random_grasps(5, np.random.default_rng(5)).to_array()
    bad = g.copy()
    bad[2, 4:13] = (2 * np.eye(3)).ravel()
    np.save(tmp_path / "bad.npy", bad)
    with pytest.raises(InputError, match="row 2"):
        load_graspnet_npy(tmp_path / "bad.npy")
    g[:, 1] = [0.02, 0.05, 0.12, 0.07, 0.09]
    np.save(tmp_path / "wide.npy", g)
    kept = load_graspnet_npy(tmp_path / "wide.npy")
    np.testing.assert_allclose(kept.widths, [0.02, 0.05, 0.07])
    assert "wider than the gripper" in caplog.text


def test_npy_loader_camera_frame_transform(tmp_path):
    g = random_grasps(6, np.random.default_rng(6))
    g = GraspSet(g.scores, np.full(6, 0.05), g.heights, g.depths, g.rotations, g.translations, g.object_ids)
    T_base_cam = make_transform(Rotation.from_euler("x", 120, degrees=True).as_matrix(), [0.1, 0.4, 0.6])
    g.save_npy(tmp_path / "cam.npy")
    loaded = load_graspnet_npy(tmp_path / "cam.npy", T_base_frame=T_base_cam)
    np.testing.assert_allclose(loaded.translations, apply(T_base_cam, g.translations))
    with pytest.raises(InputError, match="not rigid"):
        load_graspnet_npy(tmp_path / "cam.npy", T_base_frame=np.diag([2.0, 1, 1, 1]))


# --------------------------------------------------------------------------- the generator on exact primitives


def hand_boxes_world(g: GraspSet, i: int):
    """(name, T_base_hand, lo, hi) of grasp i's hand boxes at its width."""
    Rh = PANDA.hand_rotations(g[i])[0]
    T = make_transform(Rh, PANDA.flange_positions(g[i])[0])
    return T, PANDA.boxes(float(g.widths[i]))


def collides_exactly(g: GraspSet, i: int, surface: np.ndarray, shapes) -> list[str]:
    """Hand boxes of grasp i that contain a point of the exact surfaces, reach below the
    table, or sit inside a solid."""
    T, boxes = hand_boxes_world(g, i)
    local = apply(invert(T), surface)
    hits = []
    for bx in boxes:
        inside = np.all((local >= bx.lo) & (local <= bx.hi), axis=1)
        corners = np.array([[x, y, z] for x in (bx.lo[0], bx.hi[0]) for y in (bx.lo[1], bx.hi[1])
                            for z in (bx.lo[2], bx.hi[2])])
        centre = apply(T, ((bx.lo + bx.hi) / 2)[None])
        if inside.any() or apply(T, corners)[:, 2].min() < 0 or min(s.sdf(centre)[0] for s in shapes) < 0:
            hits.append(bx.name)
    return hits


def force_closure_exactly(g: GraspSet, i: int, shapes, mu: float = MU) -> bool:
    """Close the fingers along the closing axis through the grasp point onto the exact
    shapes and apply Nguyen's test with the exact normals."""
    t, b = g.translations[i], g.closings[i]
    half = g.widths[i] / 2
    contacts = []
    for sign in (1.0, -1.0):
        origin = (t + sign * half * b)[None]
        direction = (-sign * b)[None]
        hits = np.array([s.raycast(origin, direction)[0] for s in shapes])
        k = int(np.argmin(hits))
        if not np.isfinite(hits[k]) or hits[k] > 2 * half:
            return False
        p = origin[0] + hits[k] * direction[0]
        contacts.append((p, shapes[k].normal(p[None])[0]))
    (pa, na), (pb, nb) = contacts
    line = pb - pa
    if np.linalg.norm(line) < 1e-6:
        return False
    line /= np.linalg.norm(line)
    cos_cone = 1 / np.sqrt(1 + mu**2)
    return bool(-na @ line >= cos_cone and nb @ line >= cos_cone)


def exact_rates(grasps: GraspSet, shapes, spacing=0.0015) -> tuple[float, float]:
    """Shares of grasps that are collision-free and in force closure on the exact shapes."""
    surface = np.concatenate([sample_surface(s, spacing)[0] for s in shapes])
    free = np.array([not collides_exactly(grasps, i, surface, shapes) for i in range(len(grasps))])
    closure = np.array([force_closure_exactly(grasps, i, shapes) for i in range(len(grasps))])
    return float(free.mean()), float(closure.mean())


def check_all(grasps: GraspSet, shapes, *, min_free: float = 1.0, min_closure: float = 1.0):
    assert len(grasps) > 0
    assert np.all(grasps.widths <= PANDA.max_width + 1e-12)
    assert np.all(grasps.widths > 0)
    free, closure = exact_rates(grasps, shapes)
    assert free >= min_free, f"{1 - free:.1%} of {len(grasps)} grasps collide with the exact shapes"
    assert closure >= min_closure, f"{1 - closure:.1%} of {len(grasps)} fail force closure at mu={MU}"


OBJECTS = {
    "box": [Box(synthetic.yaw(0.5, [0.5, 0.0, 0.03]), np.array([0.10, 0.05, 0.06]))],
    "cylinder": [Cylinder(make_transform(t=[0.5, 0.0, 0.06]), 0.03, 0.12)],
    "sphere": [Sphere(make_transform(t=[0.5, 0.0, 0.03]), 0.03)],
    "mug": synthetic.mug(0.5, 0.0, 0.3),
}


@pytest.mark.parametrize("name", list(OBJECTS))
def test_generator_on_exact_primitives(name):
    shapes = OBJECTS[name]
    cloud, props = synthetic.exact_cloud([shapes])
    grasps, stats = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    assert stats.returned == len(grasps) >= 10, stats
    assert np.all(grasps.object_ids == 0)
    assert np.all(np.diff(grasps.scores) <= 0)
    check_all(grasps, shapes)


def test_mug_handle_is_grasped():
    shapes = synthetic.mug(0.5, 0.0, 0.3)
    cloud, props = synthetic.exact_cloud([shapes])
    grasps, _ = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    handle = shapes[1:]
    on_handle = np.min([s.sdf(grasps.translations) for s in handle], axis=0) < 0.01
    # The body is 8 cm wide (more than the opening allows with clearance): the handle is where
    # the antipodal pairs are.
    assert on_handle.sum() >= 5


def test_generator_is_seeded():
    cloud, props = synthetic.exact_cloud([OBJECTS["box"]])
    a, _ = generate_grasps(cloud, props, rng=np.random.default_rng(7))
    b, _ = generate_grasps(cloud, props, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.to_array(), b.to_array())


def test_objects_too_wide_for_the_hand_get_no_grasp():
    cloud, props = synthetic.exact_cloud([[Sphere(make_transform(t=[0.5, 0.0, 0.06]), 0.06)]])
    grasps, stats = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    assert len(grasps) == 0 and stats.returned == 0


def test_neighbouring_object_blocks_grasps_through_it():
    # Two boxes 3 cm apart: no finger may go into the gap's far box.
    a = [Box(make_transform(t=[0.5, 0.0, 0.04]), np.array([0.04, 0.04, 0.08]))]
    b = [Box(make_transform(t=[0.5, 0.07, 0.04]), np.array([0.04, 0.06, 0.08]))]
    cloud, props = synthetic.exact_cloud([a, b])
    grasps, stats = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    assert set(stats.per_object) == {0, 1}
    check_all(grasps, a + b)


def test_cluttered_rendered_scene_gets_grasps_on_every_object():
    shapes = synthetic.four_objects()
    obs = synthetic.render(shapes)
    from dualgrasp.geometry.fusion import fuse
    from dualgrasp.geometry.proposals import propose_objects

    cloud = fuse(obs)
    props = propose_objects(cloud, obs, rng=np.random.default_rng(0))
    assert len(props.objects) == 4
    grasps, stats = generate_grasps(cloud, props, rng=np.random.default_rng(0), views=obs)
    assert set(stats.per_object) == {p.id for p in props.objects}
    assert min(stats.per_object.values()) >= 5
    # Against the exact shapes, of which the cameras saw only the front and top: a few
    # grasps clip an edge that no camera saw (measured on these 320x240 views: 2.5 % meet a
    # surface at least 8 mm from every fused point), and normals estimated from the coarse
    # depth are a few degrees off (about 90 % hold at mu = 0.5 on the exact normals; at
    # 640x480 benchmarks/grasps.py measures 100 % and 98.7 %).
    check_all(grasps, shapes[1:], min_free=0.95, min_closure=0.85)


def test_empty_input_gives_empty_set(caplog):
    cloud, props = synthetic.exact_cloud([OBJECTS["box"]])
    from dataclasses import replace

    empty = replace(props, objects=())
    grasps, stats = generate_grasps(cloud, empty, rng=np.random.default_rng(0))
    assert len(grasps) == 0 and "no object" in caplog.text


# --------------------------------------------------------------------------- the pads on the object


def pad_profile(g: GraspSet, i: int, shapes, step: float = 0.0005) -> np.ndarray:
    """(K,) per depth behind the fingertips inside the pads (0 .. pad_length, ``step`` apart): the
    exact objects' half extent across the closing axis between the fingers (anywhere across the
    finger's width) on the grasp's two sides, the smaller of the two (NaN where the object is not
    between the pads at that depth)."""
    a, b = g.approaches[i], g.closings[i]
    x = np.cross(b, a)
    tips = g.fingertip_centers[i]
    half = g.widths[i] / 2
    ys = np.linspace(-half, half, 161)
    xs = np.linspace(-PANDA.finger_width / 2, PANDA.finger_width / 2, 7)
    out = []
    for u in np.arange(0.0, PANDA.pad_length + 1e-9, step):
        grid = (tips - u * a)[None, None] + ys[:, None, None] * b + xs[None, :, None] * x
        inside = (np.min([s.sdf(grid.reshape(-1, 3)) for s in shapes], axis=0) < 0).reshape(len(ys), len(xs))
        y_in = ys[inside.any(axis=1)]
        out.append(min(y_in.max(), -y_in.min()) if len(y_in) else np.nan)
    return np.array(out)


BAR = [Box(synthetic.yaw(0.3, [0.5, 0.0, 0.0085]), np.array([0.13, 0.022, 0.017]))]  # a fork's handle, lying


def test_pads_hold_the_object():
    """Every grasp has the object between its pads over at least ``min_engagement`` along the
    approach, and it does not widen towards the fingertips more steeply than the friction cone
    (the squeeze would push it out); without the tests some grasps do not (so they can fail).
    On a lying bar (a fork's handle) the fingertips' last 3 mm on its top edge were a grasp."""
    shapes = BAR
    cloud, props = synthetic.exact_cloud([shapes])
    step = 0.0005
    half_pad = PANDA.pad_length / 2

    def bad(grasps: GraspSet) -> int:
        n = 0
        for i in range(len(grasps)):
            prof = pad_profile(grasps, i, shapes, step)
            engaged = np.isfinite(prof).sum() * step
            tip, back = prof[: len(prof) // 2], prof[len(prof) // 2:]
            rise = np.nanmax(tip) - np.nanmax(back) if np.isfinite(tip).any() and np.isfinite(back).any() else 0.0
            # 1.5 mm of slack: the test works on points sampled 4 mm apart
            n += engaged < cfg.min_engagement - 0.0015 or rise > cfg.friction * half_pad + 0.0015
        return n

    # With the fixed insertion steps only (``plane_insertion`` off): the poses that go as deep as
    # the table allows hold the bar, and the test below is about the others.
    cfg = GraspConfig(min_engagement=0.009, shallow_factor=0.0, plane_insertion=False)  # a rejection
    on, _ = generate_grasps(cloud, props, cfg, rng=np.random.default_rng(0))
    off, _ = generate_grasps(cloud, props, GraspConfig(min_engagement=0.0, plane_insertion=False),
                             rng=np.random.default_rng(0))
    assert len(on) >= 5
    assert bad(on) == 0
    assert bad(off) > 0
    # The default makes it a preference: the grasps that fail it stay, each at a quarter of the
    # score it would have, so every one that passes ranks first on a part where both exist.
    pref, _ = generate_grasps(cloud, props, GraspConfig(plane_insertion=False), rng=np.random.default_rng(0))
    failing = np.array([bad(pref[i]) > 0 for i in range(len(pref))])
    assert failing.any() and (~failing).sum() >= 5
    assert pref.scores[failing].max() <= GraspConfig().shallow_factor * 1.0 + 1e-9
    assert pref.scores[failing].max() < np.median(pref.scores[~failing])


def test_a_pose_approaching_the_table_goes_as_deep_as_the_table_allows():
    """On a bar lying on the table (a fork's handle, 17 mm high) the contacts sit near its top;
    the fixed insertion steps (3, 9 mm...) stopped the fingertips where the next step would put
    the hand within ``plane_margin`` of the table, and most poses' pads held only its top edge.
    ``plane_insertion`` tries the deepest insertion the table allows: more grasps hold the bar,
    and no hand box corner comes closer to the table than the margin."""
    from dataclasses import replace

    from dualgrasp.grasps.generator import _lowest_corner

    cloud, props = synthetic.exact_cloud([BAR])
    fixed, _ = generate_grasps(cloud, props, replace(GraspConfig(), plane_insertion=False),
                               rng=np.random.default_rng(0))
    deep, _ = generate_grasps(cloud, props, GraspConfig(), rng=np.random.default_rng(0))
    held = lambda g: int((g.scores > GraspConfig().shallow_factor + 1e-9).sum())  # noqa: E731
    assert held(deep) >= 1.5 * held(fixed) and held(deep) >= 50
    a, b = deep.approaches, deep.closings
    flange = deep.translations + (deep.depths - PANDA.fingertip_offset)[:, None] * a
    lowest = _lowest_corner(props.plane, flange, np.cross(b, a), b, a, deep.widths, PANDA)
    assert lowest.min() >= GraspConfig().plane_margin - 1e-6
    # Some insertions are off the grid now: between its steps, where the table stopped them.
    grid = np.asarray(GraspConfig().insertions)
    off = np.abs(deep.depths[:, None] - grid[None]).min(axis=1) > 1e-4
    assert off.any()


def _grasps_from_above(x: float, fingertips_z: list[float], width: float = 0.06) -> GraspSet:
    """Grasps straight down at (x, 0), closing along x, their fingertips at the given heights."""
    n = len(fingertips_z)
    a, b = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])
    R = np.repeat(np.stack([a, b, np.cross(a, b)], axis=1)[None], n, axis=0)
    depth = 0.009
    t = np.array([[x, 0.0, z + depth] for z in fingertips_z])
    return GraspSet(np.ones(n), np.full(n, width), np.full(n, 0.02), np.full(n, depth), R, t, np.zeros(n, int))


def test_pads_hold_nothing_across_a_gap_in_the_measured_surface():
    """The engagement is the measured surface between the pads, not the span from the object's
    lowest to its highest point between the fingers: a flying pixel of the object behind the pads
    and its top face beyond the fingertips are nothing to hold (pour, development seed 3: the cup's
    hand closed on air, its grasp 1.8 cm outside the body, and passed). A verdict does not depend
    on the other grasps tested with it."""
    box = [Box(make_transform(t=[0.5, 0.0, 0.02]), np.array([0.04, 0.04, 0.04]))]
    cloud, props = synthetic.exact_cloud([box])
    cfg = GraspConfig()
    # Fingertips 5 mm above the top face (nothing between the pads), and 12 mm below it.
    above, into = 0.045, 0.028
    g = _grasps_from_above(0.5, [above, into])
    assert pads_hold(g, cloud.points, props.labels, cfg, plane=props.plane).tolist() == [False, True]
    # One flying pixel of the box between the fingers, level with the back of the pads.
    stray = np.array([[0.5, 0.0, above + PANDA.pad_length]])
    pts = np.concatenate([cloud.points, stray])
    labels = np.concatenate([props.labels, [0]])
    assert pads_hold(g, pts, labels, cfg, plane=props.plane).tolist() == [False, True]
    # Measured surface through the pads (its points a voxel apart, down to the top face): held.
    side = np.array([[0.5, 0.0, above + PANDA.pad_length - k * cloud.voxel_size] for k in range(1, 6)])
    bridged = pads_hold(g, np.concatenate([pts, side]), np.concatenate([labels, np.zeros(5, int)]), cfg,
                        plane=props.plane)
    assert bridged.tolist() == [True, True]
    # Alone or beside a deep grasp elsewhere (a wider neighbourhood): the same verdicts.
    deep = GraspSet(np.ones(1), np.full(1, 0.06), np.full(1, 0.02), np.full(1, 0.027), g.rotations[:1],
                    np.array([[0.3, 0.2, 0.1]]), np.zeros(1, int))
    for i in range(len(g)):
        alone = pads_hold(g[i:i + 1], pts, labels, cfg, plane=props.plane)[0]
        beside = pads_hold(GraspSet.concatenate([g[i:i + 1], deep]), pts, labels, cfg, plane=props.plane)[0]
        assert alone == beside


@pytest.mark.parametrize("shapes", [BAR, synthetic.mug(0.5, 0.0, 0.3)], ids=["bar", "mug"])
def test_pads_hold_tells_which_grasps_the_generator_ranked_down(shapes):
    """``pads_hold`` on the generator's own grasps, afterwards, is the hand search's pads tests:
    exactly the grasps it kept at ``shallow_factor`` of their score fail it (the planner asks for
    another region when a hand's region holds only those: docs/planning.md, "Grasps that do not
    hold")."""
    cloud, props = synthetic.exact_cloud([shapes])
    cfg = GraspConfig(nms_translation=0.0)  # the same grasps in both runs, whatever their scores
    ranked, _ = generate_grasps(cloud, props, cfg, rng=np.random.default_rng(0))
    plain, _ = generate_grasps(cloud, props, GraspConfig(nms_translation=0.0, shallow_factor=1.0),
                               rng=np.random.default_rng(0))
    assert len(ranked) == len(plain) >= 10

    def key(g):
        return [tuple(np.round(np.r_[g.translations[i], g.rotations[i].ravel(), g.depths[i]], 9))
                for i in range(len(g))]

    where = {k: i for i, k in enumerate(key(plain))}
    order = np.array([where[k] for k in key(ranked)])
    ranked_down = ranked.scores < plain.scores[order] - 1e-12
    np.testing.assert_allclose(ranked.scores[ranked_down], cfg.shallow_factor * plain.scores[order][ranked_down])
    held = pads_hold(ranked, cloud.points, props.labels, cfg, plane=props.plane)
    assert ranked_down.any() and (~ranked_down).any()
    np.testing.assert_array_equal(held, ~ranked_down)
    # Off, every grasp holds; a grasp on no object holds nothing.
    assert pads_hold(ranked, cloud.points, props.labels, GraspConfig(min_engagement=0.0)).all()
    nowhere = GraspSet(ranked.scores, ranked.widths, ranked.heights, ranked.depths, ranked.rotations,
                       ranked.translations, np.full(len(ranked), -1))
    assert not pads_hold(nowhere, cloud.points, props.labels, cfg, plane=props.plane).any()
