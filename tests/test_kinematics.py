"""Panda kinematics (dualgrasp.robot.kinematics) against pybullet's panda.urdf, and its IK."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualgrasp.grasps.gripper import PANDA
from dualgrasp.robot.description import DEFAULT_ROBOT
from dualgrasp.robot.kinematics import (
    FRAME_NAMES,
    PANDA_ARM,
    base_transform,
    forward,
    forward_frames,
    in_workspace,
    jacobian,
    pose_matrices,
    reachable_grasps,
    reachable_poses,
    solve_ik,
)

#: pybullet's panda.urdf link indices (getJointInfo: joint i moves link i).
LINK4, HAND, LEFT_FINGER, RIGHT_FINGER = 3, 8, 9, 10


def random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(PANDA_ARM.q_min, PANDA_ARM.q_max, size=(n, 7))


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(Ra @ np.swapaxes(Rb, -1, -2)).magnitude()


@pytest.fixture(scope="module")
def panda():
    """A pybullet DIRECT client with one panda.urdf at the left arm's base, as build_world loads it:
    ``(p, cid, robot, T_base_robot, link_pose)``; ``link_pose(q, link)`` sets the arm's joints and
    returns that link's frame (4, 4) in the world (= dualgrasp's base) frame."""
    pytest.importorskip("pybullet")
    from dualgrasp.robot.bullet import pybullet_client
    from dualgrasp.robot.collision import load_panda

    T_base_robot = DEFAULT_ROBOT.arms["left"].T_base_robot
    with pybullet_client() as (p, cid):
        robot = load_panda(p, cid, T_base_robot)
        names = [p.getJointInfo(robot, j, physicsClientId=cid)[12].decode() for j in range(11)]
        assert names[LINK4] == "panda_link4" and names[HAND] == "panda_hand"
        assert names[LEFT_FINGER] == "panda_leftfinger" and names[RIGHT_FINGER] == "panda_rightfinger"

        def link_pose(q, link):
            for j in range(7):
                p.resetJointState(robot, j, float(q[j]), physicsClientId=cid)
            s = p.getLinkState(robot, link, computeForwardKinematics=True, physicsClientId=cid)
            return pose_matrices(s[4], s[5])[0]  # the URDF link frame (not the inertial frame)

        yield p, cid, robot, T_base_robot, link_pose


# -- forward kinematics -------------------------------------------------------------------------


def test_default_rig_is_the_one_robot_of_the_planner_and_the_simulator():
    from dualgrasp.sim.world import WorldConfig

    assert WorldConfig().robot is DEFAULT_ROBOT
    for arm, y in (("left", 0.28), ("right", -0.28)):
        np.testing.assert_allclose(DEFAULT_ROBOT.arms[arm].T_base_robot, base_transform(np.array([0.0, y, 0.0])))


def test_forward_kinematics_matches_pybullet(panda):
    """50 random configurations: the TCP, the hand and link 4 within 1e-6 m / 1e-6 rad of pybullet's
    (its link data is single precision: the differences are ~1e-7)."""
    _, _, _, T_base_robot, link_pose = panda
    rng = np.random.default_rng(0)
    hand_tcp = np.eye(4)
    hand_tcp[2, 3] = PANDA.tcp_offset
    frames = T_base_robot @ forward_frames(random_q(rng, 50))
    tcp = T_base_robot @ forward(random_q(np.random.default_rng(0), 50))
    np.testing.assert_allclose(frames[:, FRAME_NAMES.index("tcp")], tcp, atol=1e-12)
    for k, q in enumerate(random_q(np.random.default_rng(0), 50)):
        for link, ours in ((LINK4, frames[k, FRAME_NAMES.index("link4")]), (HAND, frames[k, FRAME_NAMES.index("hand")]),
                           (HAND, tcp[k] @ np.linalg.inv(hand_tcp))):
            T = link_pose(q, link)
            assert np.abs(T[:3, 3] - ours[:3, 3]).max() < 1e-6, (k, link)
            assert rotation_angle(T[:3, :3], ours[:3, :3]) < 1e-6, (k, link)
        T = link_pose(q, HAND) @ hand_tcp
        assert np.abs(T[:3, 3] - tcp[k, :3, 3]).max() < 1e-6 and rotation_angle(T[:3, :3], tcp[k, :3, :3]) < 1e-6


def test_tcp_frame_is_dualgrasps_panda_tcp(panda):
    """Our TCP pose is PandaHand.tcp_poses' (position and quat_xyzw) of the grasp the hand makes there:
    the fingers of pybullet's hand sit on the grasp's closing axis and its flange where the grasp
    says (PandaHand.flange_positions)."""
    p, cid, robot, T_base_robot, link_pose = panda
    rng = np.random.default_rng(1)
    for q in random_q(rng, 10):
        T = T_base_robot @ forward(q)
        quat = Rotation.from_matrix(T[:3, :3]).as_quat()
        grasps = PANDA.grasps_from_tcp(T[None, :3, 3], quat[None], np.array([0.05]))
        pos, quat2 = PANDA.tcp_poses(grasps)
        np.testing.assert_allclose(pos[0], T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(pose_matrices(pos, quat2)[0], T, atol=1e-12)
        hand = link_pose(q, HAND)
        np.testing.assert_allclose(PANDA.flange_positions(grasps)[0], hand[:3, 3], atol=1e-6)
        for j in (9, 10):
            p.resetJointState(robot, j, 0.04, physicsClientId=cid)
        tips = [np.array(p.getLinkState(robot, f, computeForwardKinematics=True, physicsClientId=cid)[4])
                for f in (LEFT_FINGER, RIGHT_FINGER)]
        closing = (tips[0] - tips[1]) / np.linalg.norm(tips[0] - tips[1])
        assert closing @ grasps.closings[0] > 1 - 1e-6  # the left finger opens along +y of the hand


def test_forward_is_vectorised_over_any_batch_shape():
    q = random_q(np.random.default_rng(2), 6)
    T = forward(q.reshape(2, 3, 7))
    assert T.shape == (2, 3, 4, 4)
    np.testing.assert_allclose(T.reshape(6, 4, 4), np.stack([forward(x) for x in q]), atol=1e-12)
    assert forward_frames(q).shape == (6, len(FRAME_NAMES), 4, 4)


def test_jacobian_matches_finite_differences():
    q = random_q(np.random.default_rng(3), 20)
    J = jacobian(q)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Tp, Tm = forward(q + dq), forward(q - dq)
        v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        w = Rotation.from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)).as_rotvec() / (2 * h)
        np.testing.assert_allclose(J[:, :3, i], v, atol=1e-6)
        np.testing.assert_allclose(J[:, 3:, i], w, atol=1e-6)


def test_the_ik_rotation_error_is_the_rotation_vector_near_zero_and_near_pi():
    """The IK's rotation log (its own, cheaper than scipy's per call) against scipy: random
    rotations, tiny ones, and ones within 1e-6 rad of pi about every kind of axis (each branch of
    the largest quaternion component)."""
    from dualgrasp.robot.kinematics import _log_rotation

    rng = np.random.default_rng(7)
    axes = np.r_[np.eye(3), -np.eye(3), rng.normal(size=(30, 3))]
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    axes = np.r_[axes, axes[:6], axes]
    angles = np.r_[rng.uniform(0, np.pi, 36), np.full(6, 1e-9), np.pi - rng.uniform(0, 1e-6, 36)]
    rv = axes * angles[:, None]
    got = _log_rotation(Rotation.from_rotvec(rv).as_matrix())
    want = Rotation.from_rotvec(rv).as_rotvec()  # the same, or its antipode at pi
    near_pi = angles > np.pi - 1e-5
    np.testing.assert_allclose(got[~near_pi], want[~near_pi], atol=1e-9)
    err = np.minimum(np.linalg.norm(got - want, axis=1), np.linalg.norm(got + want, axis=1))
    assert err[near_pi].max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), angles, atol=1e-9)


# -- inverse kinematics -------------------------------------------------------------------------


def test_ik_round_trip_on_reachable_targets():
    rng = np.random.default_rng(4)
    T = forward(random_q(rng, 300))
    res = solve_ik(T, rng=np.random.default_rng(5))
    assert res.q.shape == (300, 7) and res.success.shape == (300,)
    assert res.success.mean() >= 0.98, res.success.mean()
    assert np.all(res.q >= PANDA_ARM.q_min) and np.all(res.q <= PANDA_ARM.q_max)
    got = forward(res.q)
    pos = np.linalg.norm(got[:, :3, 3] - T[:, :3, 3], axis=1)
    rot = rotation_angle(got[:, :3, :3], T[:, :3, :3])
    np.testing.assert_allclose(res.position_error, pos, atol=1e-9)
    np.testing.assert_allclose(res.rotation_error, rot, atol=1e-6)
    s = res.success
    assert np.all(pos[s] <= 0.005) and np.all(rot[s] <= 0.05)
    assert np.median(pos[s]) < 1e-4 and np.median(rot[s]) < 1e-3  # solved targets are solved accurately
    assert np.all(res.attempts[s] >= 1)


def test_unreachable_targets_fail():
    rng = np.random.default_rng(6)
    T = forward(random_q(rng, 100))
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    T[:, :3, 3] = [0.0, 0.0, 0.333] + 1.2 * d  # 1.2 m from the shoulder: the Panda reaches ~0.95
    res = solve_ik(T, rng=rng)
    assert not res.success.any()
    assert np.all(res.position_error > 0.2)
    # Within 0.95 m of the shoulder but not with that orientation: 0.9 m straight above it, approaching
    # down (the flange would be 1.1 m up); and 0.06 m above the base, approaching down (the flange would
    # be at the shoulder).
    T_down = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (2, 1, 1))
    T_down[:, 2, 3] = [0.333 + 0.9, 0.06]
    assert in_workspace(T_down).tolist() == [False, False]
    assert not solve_ik(T_down, rng=rng).success.any()
    # No mixing across a batch: the reachable targets of a mixed batch still solve.
    T_ok = forward(random_q(np.random.default_rng(7), 50))
    res = solve_ik(np.concatenate([T, T_ok]), rng=np.random.default_rng(8))
    assert not res.success[:100].any() and res.success[100:].mean() >= 0.96


def test_ik_is_deterministic_for_a_seed_and_uses_the_given_seed():
    T = forward(random_q(np.random.default_rng(9), 60))
    a = solve_ik(T, rng=np.random.default_rng(10))
    b = solve_ik(T, rng=np.random.default_rng(10))
    for x, y in ((a.q, b.q), (a.position_error, b.position_error), (a.success, b.success),
                 (a.attempts, b.attempts)):
        np.testing.assert_array_equal(x, y)
    # Seeded with its own solution, every solved target converges on the first attempt, where it started.
    c = solve_ik(T[a.success], rng=np.random.default_rng(11), q_seed=a.q[a.success])
    assert np.all(c.attempts == 1) and c.success.all()
    moved = np.abs(c.q - a.q[a.success]).max(axis=1)
    assert np.median(moved) < 1e-3 and moved.max() < 0.25  # a few refine a solution that was just in tolerance


def test_ik_solutions_agree_with_the_simulator(panda):
    """For targets our IK solves, pybullet's panda.urdf at our q puts the TCP on the target."""
    _, _, _, T_base_robot, link_pose = panda
    rng = np.random.default_rng(12)
    T_base_tcp = T_base_robot @ forward(random_q(rng, 40))
    res = solve_ik(np.linalg.inv(T_base_robot) @ T_base_tcp, rng=rng)
    assert res.success.mean() >= 0.95
    hand_tcp = np.eye(4)
    hand_tcp[2, 3] = PANDA.tcp_offset
    for k in np.flatnonzero(res.success):
        T = link_pose(res.q[k], HAND) @ hand_tcp
        assert np.linalg.norm(T[:3, 3] - T_base_tcp[k, :3, 3]) <= 0.005
        assert rotation_angle(T[:3, :3], T_base_tcp[k, :3, :3]) <= 0.05
        ours = T_base_robot @ forward(res.q[k])
        assert np.abs(T[:3, 3] - ours[:3, 3]).max() < 1e-6


# -- planner helpers ----------------------------------------------------------------------------


def test_reachable_poses_and_grasps_in_the_base_frame():
    """Grasps of the right arm, given as Panda TCP poses in the base frame: those FK generated are reachable
    (with their pre-grasps 0.10 m back, solved on the same branch), the same poses moved 1 m away are not."""
    T_base_robot = DEFAULT_ROBOT.arms["right"].T_base_robot
    rng = np.random.default_rng(13)
    q = random_q(rng, 80)
    q[:, 3] = np.clip(q[:, 3], -2.6, -0.6)  # elbow bent: the pre-grasp 0.10 m back stays in reach
    T = T_base_robot @ forward(q)
    pos = T[:, :3, 3]
    quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    pre = pos - 0.10 * T[:, :3, 2]
    ok = reachable_poses(T, T_base_robot, rng=np.random.default_rng(14))
    assert ok.mean() >= 0.97
    out = pos - (T_base_robot[:3, 3] + [0.0, 0.0, 0.333])
    far = pos + 1.0 * out / np.linalg.norm(out, axis=1, keepdims=True)  # 1 m further from the shoulder
    both, grasp, pregrasp = reachable_grasps(np.concatenate([pos, far]), np.concatenate([quat, quat]),
                                             np.concatenate([pre, far - 0.10 * T[:, :3, 2]]), T_base_robot,
                                             np.random.default_rng(15))
    assert both.shape == (160,) and not both[80:].any() and not grasp.success[80:].any()
    assert both[:80].mean() >= 0.85
    np.testing.assert_array_equal(both, grasp.success & pregrasp.success)
    # The pre-grasp is solved from the grasp's solution: mostly the same branch, a small joint motion.
    moved = np.abs(pregrasp.q[both] - grasp.q[both]).max(axis=1)
    assert np.median(moved) < 0.6 and np.mean(pregrasp.attempts[both] == 1) >= 0.9
    got = T_base_robot @ forward(pregrasp.q[both])
    assert np.linalg.norm(got[:, :3, 3] - np.concatenate([pre, far])[both], axis=1).max() <= 0.005


# -- analytic inverse kinematics ----------------------------------------------------------------


def _fk_errors(q: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    got = forward(q)
    return np.linalg.norm(got[..., :3, 3] - T[..., :3, 3], axis=-1), rotation_angle(got[..., :3, :3], T[..., :3, :3])


def test_analytic_ik_reproduces_the_pose_and_finds_the_configuration():
    """He & Liu's closed form, at the joint 7 angle of a random in-limit configuration: every branch it
    returns puts the TCP on the pose (our FK, to rounding), and one of them is the configuration itself,
    wherever the elbow is bent the closed form's way (joint 4 below -0.5) and joint 2 is off the vertical."""
    from dualgrasp.robot.kinematics import analytic_ik, analytic_supported

    assert analytic_supported(PANDA_ARM)
    rng = np.random.default_rng(20)
    q = random_q(rng, 400)
    T = forward(q)
    sol = analytic_ik(T, q[:, 6:7])[:, 0]  # (N, 4, 7): each target at its own joint 7
    assert sol.shape == (400, 4, 7)
    finite = np.isfinite(sol[..., 0])
    assert finite.any(axis=1).all()
    pos, rot = _fk_errors(np.where(finite[..., None], sol, 0.0), T[:, None])
    assert pos[finite].max() < 1e-9 and rot[finite].max() < 1e-7
    found = np.nan_to_num(np.abs(sol - q[:, None]), nan=9.0).max(axis=2).min(axis=1) < 1e-7
    regular = (q[:, 3] < -0.5) & (np.abs(q[:, 1]) > 0.1)
    assert regular.sum() > 250 and found[regular].all()


def test_analytic_ik_has_nothing_out_of_reach():
    from dualgrasp.robot.kinematics import analytic_ik

    rng = np.random.default_rng(21)
    T = forward(random_q(rng, 50))
    d = rng.normal(size=(50, 3))
    T[:, :3, 3] = [0.0, 0.0, 0.333] + 1.1 * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert np.isnan(analytic_ik(T, np.linspace(-2.8, 2.8, 40))).all()


def _fk_sets(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Reachable targets: FK of uniform configurations; of configurations with each joint within 0.05 rad
    of a limit with probability 0.4; of configurations with the elbow nearly straight (joint 4 above
    -0.47, the other elbow branch of the closed form)."""
    q = random_q(rng, 300)
    edge = random_q(rng, 300)
    at = rng.random((300, 7)) < 0.4
    low = rng.random((300, 7)) < 0.5
    edge = np.where(at & low, PANDA_ARM.q_min + rng.uniform(0, 0.05, (300, 7)), edge)
    edge = np.where(at & ~low, PANDA_ARM.q_max - rng.uniform(0, 0.05, (300, 7)), edge)
    straight = random_q(rng, 300)
    straight[:, 3] = rng.uniform(-0.467, PANDA_ARM.q_max[3], 300)
    return {"uniform": forward(q), "near limits": forward(edge), "straight elbow": forward(straight)}


def test_analytic_solve_ik_solves_what_the_numerical_one_does():
    """solve_ik with the closed form (the default) against the numerical solver alone (analytic=False),
    same targets, same generator: at least as many solved on each set, all within Franka's limits and
    the tolerances by our FK, most on the first attempt; targets 1.2 m out still fail."""
    sets = _fk_sets(np.random.default_rng(22))
    for name, T in sets.items():
        new = solve_ik(T, rng=np.random.default_rng(23))
        old = solve_ik(T, rng=np.random.default_rng(23), analytic=False)
        assert new.success.sum() >= old.success.sum(), name
        assert new.success.mean() >= 0.98, (name, new.success.mean())
        s = new.success
        assert np.all(new.q >= PANDA_ARM.q_min) and np.all(new.q <= PANDA_ARM.q_max)
        pos, rot = _fk_errors(new.q, T)
        assert np.all(pos[s] <= 0.005) and np.all(rot[s] <= 0.05), name
        np.testing.assert_allclose(new.position_error, pos, atol=1e-9)
        assert np.mean(new.attempts[s] == 1) >= 0.95, name
    T = forward(random_q(np.random.default_rng(24), 60))
    d = np.random.default_rng(25).normal(size=(60, 3))
    T[:, :3, 3] = [0.0, 0.0, 0.333] + 1.2 * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert not solve_ik(T, rng=np.random.default_rng(26)).success.any()


def test_analytic_solution_is_the_one_nearest_the_seed():
    """Unseeded, the solution is near the rest pose (the nominal configuration), closer than the
    numerical solver's from it; seeded with a configuration that solves its pose, it returns it (or
    one as near: the sweep of joint 7 is discrete)."""
    rng = np.random.default_rng(27)
    q = random_q(rng, 200)
    q[:, 3] = np.clip(q[:, 3], -2.6, -0.6)
    T = forward(q)
    new = solve_ik(T, rng=np.random.default_rng(28))
    old = solve_ik(T, rng=np.random.default_rng(28), analytic=False)
    both = new.success & old.success
    dist_new = np.linalg.norm(new.q[both] - PANDA_ARM.q_nominal, axis=1)
    dist_old = np.linalg.norm(old.q[both] - PANDA_ARM.q_nominal, axis=1)
    assert np.median(dist_new) <= np.median(dist_old)
    seeded = solve_ik(T, rng=np.random.default_rng(29), q_seed=q)
    assert seeded.success.all()
    assert np.median(np.abs(seeded.q - q).max(axis=1)) < 0.1


def test_analytic_ik_keeps_an_arms_own_limits_and_falls_back_for_other_models():
    """A tighter joint box (a robot description's limits) is kept; a model whose structure the closed
    form does not cover (another offset) is solved by the numerical solver alone, still correctly."""
    from dataclasses import replace

    from dualgrasp.robot.kinematics import analytic_supported

    tight = replace(PANDA_ARM, q_min=PANDA_ARM.q_min + 0.4, q_max=PANDA_ARM.q_max - 0.4)
    rng = np.random.default_rng(30)
    q = rng.uniform(tight.q_min, tight.q_max, size=(150, 7))
    T = forward(q, tight)
    res = solve_ik(T, rng=np.random.default_rng(31), model=tight)
    assert res.success.mean() >= 0.97
    assert np.all(res.q >= tight.q_min) and np.all(res.q <= tight.q_max)
    other = replace(PANDA_ARM, a=np.array([0.0, 0.02, 0.0, 0.0825, -0.0825, 0.0, 0.088]))
    assert not analytic_supported(other)
    T = forward(random_q(np.random.default_rng(32), 60), other)
    res = solve_ik(T, rng=np.random.default_rng(33), model=other)
    assert res.success.mean() >= 0.9
    got = forward(res.q[res.success], other)
    assert np.linalg.norm(got[:, :3, 3] - T[res.success, :3, 3], axis=1).max() <= 0.005


def test_analytic_ik_through_a_turned_and_tilted_mount(panda):
    """Grasp poses in the base frame for an arm mounted yawed 0.7 rad and tilted 0.2 rad: reachable_poses
    solves them through the mount, and the simulator's panda.urdf (placed with the same mount) puts
    its TCP on them at the returned joints."""
    p, cid, _, _, _ = panda
    from dualgrasp.robot.collision import load_panda

    T_mount = base_transform(np.array([0.1, -0.3, 0.05]), yaw=0.7)
    T_mount[:3, :3] = T_mount[:3, :3] @ Rotation.from_rotvec([0.2, 0.0, 0.0]).as_matrix()
    rng = np.random.default_rng(34)
    T_base_tcp = T_mount @ forward(random_q(rng, 30))
    res = solve_ik(np.linalg.inv(T_mount) @ T_base_tcp, rng=rng)
    assert res.success.all()
    np.testing.assert_array_equal(reachable_poses(T_base_tcp, T_mount, rng=np.random.default_rng(35)), res.success)
    robot = load_panda(p, cid, T_mount)
    hand_tcp = np.eye(4)
    hand_tcp[2, 3] = PANDA.tcp_offset
    for k in range(30):
        for j in range(7):
            p.resetJointState(robot, j, float(res.q[k, j]), physicsClientId=cid)
        s = p.getLinkState(robot, HAND, computeForwardKinematics=True, physicsClientId=cid)
        T = pose_matrices(s[4], s[5])[0] @ hand_tcp
        assert np.linalg.norm(T[:3, 3] - T_base_tcp[k, :3, 3]) < 1e-5
        assert rotation_angle(T[:3, :3], T_base_tcp[k, :3, :3]) < 1e-5
    p.removeBody(robot, physicsClientId=cid)
