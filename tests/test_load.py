"""The load-aware choice (grasps/load.py): the centre of mass from one-sided fused points, the
weight's torque about a grasp against its pads, a brush and a hammer held at their handles as near
their centres of mass as the handles allow, and a bimanual pair holding the centre between its hands."""

from __future__ import annotations

import numpy as np
import pytest

import synthetic
from dualgrasp.geometry.primitives import Box
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.grasps.generator import generate_grasps
from dualgrasp.grasps.gripper import PANDA
from dualgrasp.grasps.load import LoadConfig, estimate_load, load_ratios, load_scores, pair_load_quality, \
    patch_radii
from dualgrasp.planning.choose import choose_single


def _one_sided(cloud, props):
    """The object's points a camera in front (x < 0, above) sees: faces turned away from it dropped
    (a fused cloud is a one-sided sample of the surface)."""
    p = props.objects[0]
    n = np.asarray(cloud.normals, dtype=float)[p.indices]
    return np.asarray(p.points, dtype=float)[n[:, 0] < 0.3]


def _true_com(parts: list[tuple[Box, float]]) -> np.ndarray:
    """Centre of mass of boxes (disjoint) with densities."""
    masses = np.array([np.prod(b.size) * rho for b, rho in parts])
    centres = np.array([b.T_base_shape[:3, 3] for b, _ in parts])
    return masses @ centres / masses.sum()


# A hand brush lying on its bristles: a heavy head at +x and a long light handle cantilevered out to
# -x, its top flush with the head's (proportions the simulator's broom does not have: a longer,
# thinner handle and a taller head).
BRUSH_HEAD = Box(make_transform(t=[0.595, 0.0, 0.025]), np.array([0.09, 0.07, 0.05]))
BRUSH_HANDLE = Box(make_transform(t=[0.45, 0.0, 0.039]), np.array([0.20, 0.022, 0.02]))
# A claw hammer lying flat: a steel head across the end of a wooden handle that rests on the table.
HAMMER_HEAD = Box(make_transform(t=[0.62, 0.0, 0.016]), np.array([0.032, 0.12, 0.032]))
HAMMER_HANDLE = Box(make_transform(t=[0.465, 0.0, 0.014]), np.array([0.278, 0.028, 0.022]))

SHAPES = {
    # (parts with densities kg/m^3, the handle's x range)
    "brush": ([(BRUSH_HEAD, 600.0), (BRUSH_HANDLE, 300.0)], (0.35, 0.55)),
    "hammer": ([(HAMMER_HEAD, 7900.0), (HAMMER_HANDLE, 700.0)], (0.326, 0.604)),
}


@pytest.fixture(scope="module", params=sorted(SHAPES))
def shape(request):
    parts, handle = SHAPES[request.param]
    cloud, props = synthetic.exact_cloud([[b for b, _ in parts]], spacing=0.004)
    grasps, _ = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    return request.param, parts, handle, cloud, props, grasps


def test_centre_of_mass_from_one_sided_points_lies_over_the_heavy_end(shape):
    """The estimate (uniform density over a height-field completion of one-sided points) is the
    uniform-density centre within 1.5 cm, and nearer the true centre than the points' own centroid
    (which the handle's long surface pulls out). Its stated bias: a head denser than the handle
    (the hammer's steel) pulls the true centre further out than any estimate from the shape can."""
    name, parts, (x0, x1), cloud, props, _ = shape
    points = _one_sided(cloud, props)
    load = estimate_load(points, plane=props.plane)
    true = _true_com(parts)
    uniform = _true_com([(b, 1.0) for b, _ in parts])
    assert abs(load.com[1] - true[1]) < 0.005, (name, load.com, true)
    assert abs(load.com[0] - uniform[0]) < 0.015, (name, load.com, uniform)
    assert abs(load.com[0] - true[0]) < abs(points[:, 0].mean() - true[0]), (name, load.com, points.mean(0))
    # Filling every column down to the table instead (no footprint) would pull it towards the
    # cantilevered brush handle; the points' centroid pulls it further still.
    assert load.com[0] > points[:, 0].mean() + 0.01, (name, load.com, points.mean(0))
    # The mass: the filled volume at the assumed density, within a factor of 2 of the solid volume's.
    solid = sum(np.prod(b.size) for b, _ in parts) * LoadConfig().density
    assert 0.5 * solid < load.mass < 2.0 * solid, (name, load.mass, solid)


def test_the_load_aware_choice_holds_the_handle_nearest_the_centre_of_mass(shape):
    """Among the handle's grasps (the region), the plain score picks anywhere along it (the scores
    of a clean box handle are all about equal); the load-aware ranking picks one nearer the true
    centre of mass, as near the estimated centre as the handle allows, and never leaves the handle
    for the head (the region wins)."""
    name, parts, (x0, x1), cloud, props, grasps = shape
    points = _one_sided(cloud, props)
    true = _true_com(parts)
    c = PANDA.contact_centers(grasps)
    on_handle = (c[:, 0] > x0) & (c[:, 0] < x1 - 0.01) & (np.abs(c[:, 1]) < 0.02)
    assert on_handle.sum() >= 10, name
    ranking = load_scores(grasps, {0: points}, plane=props.plane)
    plain = choose_single(grasps, on_handle)
    chosen = choose_single(grasps, on_handle, scores=ranking)
    assert on_handle[chosen]
    lever = np.abs(c[:, 0] - true[0])
    assert lever[chosen] < lever[plain], (name, c[chosen], c[plain])
    assert lever[chosen] < np.median(lever[on_handle]), (name, c[chosen])
    # As near as the handle allows: within 2 cm of the handle grasp nearest the estimated centre.
    est = np.abs(c[:, 0] - estimate_load(points, plane=props.plane).com[0])
    assert est[chosen] <= est[on_handle].min() + 0.02, (name, c[chosen], est[on_handle].min())
    # The term off: the plain choice again.
    assert choose_single(grasps, on_handle, scores=load_scores(grasps, {0: points}, plane=props.plane,
                                                                 config=LoadConfig(weight=0.0))) == plain
    # Only a re-ranking: a grasp's score is scaled down by its load, never up.
    assert np.all(ranking <= grasps.scores + 1e-12) and np.all(ranking >= (1 - LoadConfig().weight) * grasps.scores)


def test_the_torque_about_the_closing_axis_is_the_one_friction_alone_resists():
    """A bar held 10 cm from its centre of mass from above, closing across it: the weight's torque is
    about the closing axis, bounded by torsional friction (2 k mu F a); pinched top and bottom
    (closing vertical), the same torque lies in the pads' plane, bounded by the pads' pressure
    (2 F a), 1 / (k mu) = 3 times larger. A grasp at the centre carries no torque."""
    from dualgrasp.grasps.graspset import GraspSet
    from dualgrasp.grasps.load import ObjectLoad

    depth = 0.02
    centre = np.array([[0.4, 0.0, 0.05], [0.4, 0.0, 0.05], [0.5, 0.0, 0.05]])
    a = np.array([[0, 0, -1.0], [0, 1.0, 0], [0, 0, -1.0]])
    b = np.array([[0, 1.0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    R = np.stack([a, b, np.cross(a, b)], axis=-1)
    t = centre - (depth - PANDA.pad_length / 2) * a  # contact centre = t + (depth - pad / 2) a
    grasps = GraspSet(scores=np.ones(3), widths=np.full(3, 0.03), heights=np.full(3, 0.018),
                      depths=np.full(3, depth), rotations=R, translations=t, object_ids=np.zeros(3, int))
    assert np.allclose(PANDA.contact_centers(grasps), centre)
    cfg = LoadConfig()
    load = ObjectLoad(com=np.array([0.5, 0.0, 0.05]), mass=0.2, volume=0.0)
    patch = np.full(3, 0.008)
    rho = load_ratios(grasps, load, patch, config=cfg)
    torque = 0.1 * 0.2 * 9.81
    assert rho[0] == pytest.approx(torque / (2 * cfg.torsion_factor * cfg.friction * cfg.grip_force * 0.008))
    assert rho[1] == pytest.approx(torque / (2 * cfg.grip_force * 0.008))
    assert rho[0] / rho[1] == pytest.approx(1 / (cfg.torsion_factor * cfg.friction))
    assert rho[2] == pytest.approx(0.0, abs=1e-12)


def test_patch_radius_follows_what_lies_between_the_pads():
    """From above, closing across a 3 cm bar 4 cm tall, the pads lie wholly on its sides; across a
    4 mm plate of the same width, on a strip as thick as the plate: the torsional bound, and with
    it the load quality, drops."""
    from dualgrasp.grasps.graspset import GraspSet

    out = []
    for height in (0.04, 0.004):
        shape = Box(make_transform(t=[0.5, 0.0, 0.02]), np.array([0.2, 0.03, height]))
        cloud, props = synthetic.exact_cloud([[shape]], spacing=0.002, table=False)
        a, b = np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0])
        R = np.stack([a, b, np.cross(a, b)], axis=-1)[None]
        centre = np.array([[0.5, 0.0, 0.02]])
        t = centre - (0.02 - PANDA.pad_length / 2) * a
        g = GraspSet(scores=np.ones(1), widths=np.array([0.034]), heights=np.full(1, 0.018),
                     depths=np.full(1, 0.02), rotations=R, translations=t, object_ids=np.zeros(1, int))
        out.append(patch_radii(g, props.objects[0].points)[0])
    full = np.sqrt(PANDA.pad_length * PANDA.finger_width / np.pi)  # the whole pad
    assert out[0] == pytest.approx(full, rel=0.25)
    strip = np.sqrt(0.004 * PANDA.finger_width / np.pi)
    assert out[1] == pytest.approx(strip, rel=0.3)
    assert out[1] < 0.6 * out[0]


def test_a_pair_holding_the_centre_of_mass_between_its_hands_is_better():
    """A tray-like bar held by two hands: with the centre of mass between them nothing is left to
    resist but the split weight (quality 1); both hands on one side of it leave a lever."""
    from dualgrasp.grasps.graspset import GraspSet
    from dualgrasp.grasps.load import ObjectLoad

    def at(xs):
        n = len(xs)
        a = np.tile([0.0, 0.0, -1.0], (n, 1))
        b = np.tile([1.0, 0.0, 0.0], (n, 1))
        R = np.stack([a, b, np.cross(a, b)], axis=-1)
        centre = np.c_[np.zeros(n) + 0.5, xs, np.full(n, 0.05)]
        t = centre - (0.02 - PANDA.pad_length / 2) * a
        return GraspSet(scores=np.ones(n), widths=np.full(n, 0.03), heights=np.full(n, 0.018),
                        depths=np.full(n, 0.02), rotations=R, translations=t, object_ids=np.zeros(n, int))

    load = ObjectLoad(com=np.array([0.5, 0.0, 0.05]), mass=1.0, volume=0.0)
    left, right = at([0.2, 0.05]), at([-0.2, 0.12])
    q = pair_load_quality(left, right, load, np.full(2, 0.008), np.full(2, 0.008))
    assert q.shape == (2, 2)
    assert q[0, 0] == pytest.approx(1.0)  # +0.2 / -0.2: the centre between them
    assert q[1, 0] == pytest.approx(1.0)  # +0.05 / -0.2: still between
    assert q[0, 1] < 0.5 and q[1, 1] < q[0, 0]  # +0.2 / +0.12: both on one side, 12 cm out


def test_the_planner_holds_the_hand_broom_nearer_its_centre_of_mass():
    """The sweep task (exact depth, no distractors): the planner's choice among the handle's grasps
    (the reasoner's cells, the same for both) moves towards the broom's estimated centre of mass
    with the load term, against the plain-score choice (``LoadConfig(weight=0)``); the seating term
    (``seat_weight``) is off in both, so that only the load's lever decides."""
    from dataclasses import replace

    from dualgrasp.planning.plan import PlanConfig, plan_task
    from dualgrasp.reasoning.rules import RulesReasoner
    from dualgrasp.sim.sensor import EXACT
    from dualgrasp.sim.world import CameraRig, WorldConfig, simulate

    sc = simulate("sweep", 0, WorldConfig(rig=CameraRig(sensor=EXACT), clutter=0))
    plans = {w: plan_task(sc.observation, sc.task.sentence, reasoner=RulesReasoner(), rng=np.random.default_rng(0),
                          config=replace(PlanConfig(), load=LoadConfig(weight=w, seat_weight=0.0)))
             for w in (0.0, LoadConfig().weight)}
    arms = {w: [a for a in p.arms.values() if a is not None] for w, p in plans.items()}
    assert all(len(a) == 1 for a in arms.values())
    plain, loaded = arms[0.0][0], arms[LoadConfig().weight][0]
    assert plain.cells == loaded.cells and plain.object == loaded.object
    p = plans[LoadConfig().weight]
    prop = next(o for o in p.perception.proposals.objects if o.id == p.objects[0].proposal)
    com = estimate_load(prop.points, plane=p.perception.proposals.plane).com

    def lever(arm):
        return float(np.linalg.norm((arm.center - com)[:2]))

    assert lever(loaded) < lever(plain), (loaded.center, plain.center, com)
    # As near as the hand's region allows: within 2 cm of its survivor nearest the centre.
    hand = next(h for h, a in p.arms.items() if a is not None)
    survivors = PANDA.contact_centers(p.candidates[p.survivors[hand]])
    assert lever(loaded) <= np.linalg.norm((survivors - com)[:, :2], axis=1).min() + 0.02



def test_a_heavy_object_held_by_a_side_handle_keeps_its_grasps_geometric_order():
    """A heavy casserole (a 16 x 16 x 9 cm block, over 1 kg at the assumed density) with one 11 cm
    flat handle out of its side: the weight's torque exceeds every handle grasp's bound (``rho >
    1``: no parallel-jaw grasp of the handle holds it statically, docs/grasps.md "A pot held by
    one handle"). There the load term has no say: every handle grasp keeps the same fifth of its
    score, so the choice is the geometric one, never a lower-quality grasp preferred for what the
    model says of its closing axis beyond the bound (ranking by ``1 / rho`` there chose, on the
    simulated pots, grasps closing along the handle, whose pads press no two opposite faces)."""
    body = Box(make_transform(t=[0.55, 0.0, 0.045]), np.array([0.16, 0.16, 0.09]))
    handle = Box(make_transform(t=[0.415, 0.0, 0.06]), np.array([0.11, 0.024, 0.014]))
    cloud, props = synthetic.exact_cloud([[body, handle]], spacing=0.004)
    grasps, _ = generate_grasps(cloud, props, rng=np.random.default_rng(0))
    points = _one_sided(cloud, props)
    load = estimate_load(points, plane=props.plane)
    assert load.mass > 1.0  # heavy: the block counts solid where it stands
    c = PANDA.contact_centers(grasps)
    on_handle = (c[:, 0] < 0.47 - 0.005) & (c[:, 0] > 0.36) & (np.abs(c[:, 1]) < 0.02) & (c[:, 2] > 0.04)
    assert on_handle.sum() >= 10
    idx = np.flatnonzero(on_handle)
    rho = load_ratios(grasps[idx], load, patch_radii(grasps[idx], points))
    assert rho.min() > 1.0, rho.min()  # beyond every grasp's bound
    ranking = load_scores(grasps, {0: points}, plane=props.plane)
    assert np.allclose(ranking[idx], (1 - LoadConfig().weight) * grasps.scores[idx])
    chosen = choose_single(grasps, on_handle, scores=ranking)
    assert chosen == choose_single(grasps, on_handle)
    # The weight is what exceeds the bounds: the same grasps on a light object (50 kg/m^3) are within.
    light = estimate_load(points, plane=props.plane, config=LoadConfig(density=50.0))
    assert load_ratios(grasps[idx], light, patch_radii(grasps[idx], points)).min() < 1.0


def _bar_grasps(yaws_deg, scores, centre, depth=0.02, width=0.06):
    """Grasps from above at ``centre`` (their contact centre), closing across a bar that lies along
    x, the closing axis turned about the vertical by each yaw from the bar's face normal (+y)."""
    from dualgrasp.grasps.graspset import GraspSet

    n = len(yaws_deg)
    yaw = np.radians(np.asarray(yaws_deg, dtype=float))
    a = np.tile([0.0, 0.0, -1.0], (n, 1))
    b = np.c_[-np.sin(yaw), np.cos(yaw), np.zeros(n)]
    R = np.stack([a, b, np.cross(a, b)], axis=-1)
    t = np.asarray(centre, dtype=float) - (depth - PANDA.pad_length / 2) * a
    return GraspSet(scores=np.asarray(scores, dtype=float), widths=np.full(n, width), heights=np.full(n, 0.018),
                    depths=np.full(n, depth), rotations=R, translations=t, object_ids=np.zeros(n, int))


def test_a_face_turned_from_the_pads_is_measured_and_its_grasp_ranked_down():
    """A lying bar (3.6 x 3.0 cm in section, proportions no simulated handle has) grasped from above
    at one place, the closing axis turned 0-35 deg about the vertical from its side faces' normal.
    Flat pads meet a face turned by theta on an edge, and the squeeze turns the object in the fingers
    by about theta (in physics a hand brush's handle turned by the angle its closing axis was off
    its faces, docs/planning.md "Pads that seat"). The angle is measured from the points under the
    pads and their normals: within 2 deg on exact points, within 6 deg with 1.5 mm of depth-like
    noise on the points and noisy normals. The ranking then prefers the grasp square to the faces
    over a turned one the generator scored higher (as noisy single-point normals let it); without
    the normals, or with ``seat_weight`` 0, the turned one stays first, as before."""
    from dualgrasp.grasps.load import seat_angles, seat_factors, seat_quality

    bar = Box(make_transform(t=[0.5, 0.0, 0.03]), np.array([0.24, 0.036, 0.030]))
    cloud, props = synthetic.exact_cloud([[bar]], spacing=0.003, table=False)
    points = np.asarray(props.objects[0].points, dtype=float)
    normals = np.asarray(cloud.normals, dtype=float)[props.objects[0].indices]
    yaws = [0.0, 10.0, 20.0, 35.0]
    grasps = _bar_grasps(yaws, np.ones(4), [0.5, 0.0, 0.03])
    exact = np.degrees(seat_angles(grasps, points, normals))
    assert np.allclose(exact, yaws, atol=2.0), exact

    rng = np.random.default_rng(3)
    noisy_points = points + rng.normal(0.0, 0.0015, points.shape)
    noisy_normals = normals + rng.normal(0.0, 0.15, normals.shape)
    noisy_normals /= np.linalg.norm(noisy_normals, axis=1, keepdims=True)
    noisy = np.degrees(seat_angles(grasps, noisy_points, noisy_normals))
    assert np.allclose(noisy, yaws, atol=6.0), noisy
    assert np.all(np.diff(noisy) > 0), noisy

    # The quality is the antipodal one: 1 - tan(theta) / mu; 0 where no face was measured.
    cfg = LoadConfig()
    q = seat_quality(np.radians([0.0, 20.0, 40.0, np.nan]), cfg)
    assert q[0] == pytest.approx(1.0) and q[1] == pytest.approx(1 - np.tan(np.radians(20)) / cfg.friction)
    assert q[2] == 0.0 and q[3] == 0.0

    # Square (score 0.7) against turned by 20 deg (score 0.8), at the same place (the same load).
    pair = _bar_grasps([0.0, 20.0], [0.7, 0.8], [0.5, 0.0, 0.03])
    everything = np.ones(2, dtype=bool)
    plain = load_scores(pair, {0: noisy_points})
    assert choose_single(pair, everything, scores=plain) == 1
    seated = load_scores(pair, {0: noisy_points}, normals={0: noisy_normals})
    assert choose_single(pair, everything, scores=seated) == 0
    off = load_scores(pair, {0: noisy_points}, normals={0: noisy_normals}, config=LoadConfig(seat_weight=0.0))
    assert choose_single(pair, everything, scores=off) == 1
    # Only a re-ranking, never a raise. A grasp with nothing measured under its pads (above the bar,
    # its pads past its top) ranks as a face at the friction limit: below the square grasp on the
    # bar even with a higher score, not above every measured one.
    factors = seat_factors(pair, {0: noisy_points}, {0: noisy_normals})
    assert np.all(factors <= 1.0) and np.all(factors >= 1 - cfg.seat_weight)
    above = _bar_grasps([0.0, 0.0], [0.7, 0.8], [[0.5, 0.0, 0.03], [0.5, 0.0, 0.075]])
    f = seat_factors(above, {0: noisy_points}, {0: noisy_normals})
    assert f[1] == pytest.approx(1 - cfg.seat_weight) and f[0] > 0.95
    assert choose_single(above, everything, scores=load_scores(above, {0: noisy_points},
                                                                normals={0: noisy_normals})) == 0


def _flared_wall(tilt_deg: float):
    """A thin wall (6 mm, 12 x 6 cm) standing on the table along y, its top leaning towards +x by
    ``tilt_deg`` from the vertical (a flared bowl's wall, a tray's rim), sampled at 1 mm and
    averaged into 5 mm voxels as the fusion averages its pixels' normals: the voxels over the rim
    hold both the rim's top and a face, and their normals blend the two. Returns the points, their
    unit normals and the middle of the rim's top (3,)."""
    from dualgrasp.geometry.pointcloud import voxel_average
    from dualgrasp.geometry.primitives import sample_surface

    t = np.radians(tilt_deg)
    R = np.array([[np.cos(t), 0.0, np.sin(t)], [0.0, 1.0, 0.0], [-np.sin(t), 0.0, np.cos(t)]])
    height = 0.06
    centre = np.array([0.5, 0.0, 0.0]) + R @ [0.0, 0.0, height / 2]
    wall = Box(make_transform(R, centre), np.array([0.006, 0.12, height]))
    p, n = sample_surface(wall, 0.001)
    above = p[:, 2] > 0.0005  # not the face on the table
    grid, means = voxel_average(np.c_[p[above], n[above]].astype(np.float32), 0.005)
    normals = means.astype(float) / np.linalg.norm(means, axis=1, keepdims=True)
    return grid.points, normals, centre + R @ [0.0, 0.0, height / 2]


def _across_rim(top, depths):
    """Grasps from above closing along x (horizontally, across the wall), their fingertips
    ``depths`` (K,) below the rim's top."""
    from dualgrasp.grasps.graspset import GraspSet

    depths = np.asarray(depths, dtype=float)
    k = len(depths)
    a, b = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])
    R = np.tile(np.stack([a, b, np.cross(a, b)], axis=-1), (k, 1, 1))
    # At translation t the fingertips reach ``depth`` past t along the approach: t on the rim's top.
    t = np.tile(np.asarray(top, dtype=float), (k, 1))
    return GraspSet(scores=np.ones(k), widths=np.full(k, 0.03), heights=np.full(k, 0.018), depths=depths,
                    rotations=R, translations=t, object_ids=np.zeros(k, int))


def test_a_flared_wall_taken_across_its_rim_reads_its_true_angle():
    """A bowl's flared 6 mm wall, taken from above and closing horizontally across it, is turned
    from the pads by its flare (27 deg here: beyond the friction angle, 26.6 deg at mu 0.5; in
    physics such grasps tilted the bowl 38-42 deg or slipped, docs/planning.md "Pads that seat").
    Its fused normals blend the rim's top with the faces over a voxel from the rim (the points are
    voxel-averaged as the fusion does), and on the outer face the blend turns through the closing
    axis: the mean normal under that pad read the pad nearly square (20-21 deg over both pads
    before this rule). Points with a neighbour's normal turned more than 40 deg from their own are
    edge points, and a side's face is measured away from them: the angle reads the flare. A
    vertical wall still reads square."""
    from dualgrasp.grasps.load import seat_angles, seat_quality

    cfg = LoadConfig()
    points, normals, top = _flared_wall(27.0)
    grasps = _across_rim(top, [0.008, 0.014])  # the fingertips 8 and 14 mm down the wall
    theta = np.degrees(seat_angles(grasps, points, normals))
    assert np.allclose(theta, 27.0, atol=3.0), theta
    assert np.all(seat_quality(np.radians(theta), cfg) < 0.05)  # at the friction limit, not 0.25-0.3

    from dualgrasp.grasps.load import edge_points

    edge = edge_points(points, normals, radius=cfg.seat_edge_radius, turn_deg=cfg.seat_edge_turn_deg)
    # The rim's voxels are edge points; the faces' voxels away from the rim and the wall's ends are not.
    middle = np.abs(points[:, 1]) < 0.05
    assert edge[middle & (points[:, 2] > top[2] - 0.003)].mean() > 0.9
    assert not edge[middle & (points[:, 2] > 0.015) & (points[:, 2] < top[2] - 0.015)].any()

    square_points, square_normals, square_top = _flared_wall(0.0)
    square = np.degrees(seat_angles(_across_rim(square_top, [0.008, 0.014]), square_points, square_normals))
    assert np.all(square < 2.0), square
