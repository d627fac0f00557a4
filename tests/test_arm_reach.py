"""The planner's per-arm inverse kinematics (``planning.choose.ArmReach``): what it offers the pair search."""

from __future__ import annotations

import numpy as np

from dualgrasp.grasps.gripper import PANDA
from dualgrasp.planning.choose import ArmReach, ChoiceConfig
from dualgrasp.robot.collision import ArmPairChecker
from dualgrasp.robot.description import DEFAULT_ROBOT


def _low_side_grasps():
    """Horizontal grasps of an upright 8 cm body 5-7 cm above the table, in front of the left arm,
    approached along +x: the arm must bring its elbow low, and many of its IK configurations for
    these poses put the forearm under the table."""
    z = np.array([0.055, 0.06, 0.065, 0.07])
    y = np.array([-0.02, 0.0, 0.02])
    tcp = np.array([[0.52, yy, zz] for yy in y for zz in z])
    n = len(tcp)
    quat = np.repeat([[-0.039279, 0.706015, 0.031553, 0.706402]], n, 0)  # as a real plan had it
    return PANDA.grasps_from_tcp(tcp, quat, np.full(n, 0.078))


def test_other_configurations_offered_to_the_pair_search_clear_the_table():
    """The pair search takes ``configurations()`` as they are when an elbow clears the other arm.
    Each one must pass the same test as the solution (here: the arm's links clear of the table),
    or a plan the planner called feasible drives the forearm into the table (found on a coordinated
    bottle plan: links 12 cm under the table, the approach stopped 12.5 cm short)."""
    arm = DEFAULT_ROBOT.arms["left"]
    grasps = _low_side_grasps()
    everything = np.ones(len(grasps), dtype=bool)
    with ArmPairChecker(margin=0.01, table_height=0.0) as checker:
        def valid(q_grasp, q_pre, width):
            return checker.clear_of_table("left", q_grasp, width) and checker.clear_of_table("left", q_pre, 0.08)

        free = ArmReach(arm, ChoiceConfig(), np.random.default_rng(3))
        ok_free = free.filter(grasps, everything)
        offered_free = [c for i in np.flatnonzero(ok_free) for c in free.configurations(i)]
        # Not vacuous: without the test, some configurations of these poses go under the table.
        assert any(not valid(qg, qp, 0.078) for qg, qp in offered_free)

        checked = ArmReach(arm, ChoiceConfig(), np.random.default_rng(3), valid=valid)
        ok = checked.filter(grasps, everything)
        assert ok.any()
        for i in np.flatnonzero(ok):
            configurations = checked.configurations(i)
            _, q_grasp, q_pre = checked.solution(i)
            # The first is the solution itself, and every one passes the test.
            assert np.array_equal(configurations[0][0], q_grasp) and np.array_equal(configurations[0][1], q_pre)
            assert all(valid(qg, qp, 0.078) for qg, qp in configurations)


def test_lazily_found_configurations_are_those_all_seeds_give():
    """The other configurations are solved and tested lazily (a quarter of the seeds first, the rest
    when the pair search asks); in order, the list must be the one solving every seed of a grasp at
    once and testing each in turn gives, and a filter alone must test fewer of them."""
    from dualgrasp.robot.kinematics import pose_matrices, solve_ik
    from scipy.spatial.transform import Rotation

    arm = DEFAULT_ROBOT.arms["left"]
    grasps = _low_side_grasps()
    everything = np.ones(len(grasps), dtype=bool)
    with ArmPairChecker(margin=0.01, table_height=0.0) as checker:
        calls = []

        def clear(q_grasp, q_pre, width):
            return checker.clear_of_table("left", q_grasp, width) and checker.clear_of_table("left", q_pre, 0.08)

        def valid(q_grasp, q_pre, width):
            calls.append(1)
            return clear(q_grasp, q_pre, width)

        reach = ArmReach(arm, ChoiceConfig(), np.random.default_rng(3), valid=valid)
        ok = reach.filter(grasps, everything)
        lazy = {int(i): reach._alternatives[int(i)] for i in np.flatnonzero(ok) if int(i) in reach._alternatives}
        assert lazy, "no grasp whose first solution failed the test: the case tests nothing"
        after_filter = len(calls)
        got = {i: reach.configurations(i) for i in lazy}
        assert len(calls) > after_filter  # the filter alone left configurations untested
        for i, state in lazy.items():
            # All seeds at once, then the same rule in order: differ from every earlier one, and pass.
            n = len(state.seeds)
            quat = np.repeat(Rotation.from_matrix(reach.solution(i)[0]).as_quat()[None], n, 0)
            inv = np.linalg.inv(arm.T_base_robot)
            T = inv @ pose_matrices(np.repeat(reach._tcp[i][None], n, 0), quat)
            T_pre = inv @ pose_matrices(np.repeat(reach._pre[i][None], n, 0), quat)
            g = solve_ik(T, rng=np.random.default_rng(0), q_seed=state.seeds, restarts=0, model=arm.kinematics)
            p = solve_ik(T_pre, rng=np.random.default_rng(0), q_seed=g.q, restarts=0, model=arm.kinematics,
                         refine_seed=True)
            found = [state.found[0]]
            for k in np.flatnonzero(g.success & p.success):
                if min(np.abs(g.q[k] - q).max() for q, _ in found) > 0.2 and clear(g.q[k], p.q[k], reach._width[i]):
                    found.append((g.q[k], p.q[k]))
            want = found[1:] if state.drop_first else found
            assert len(got[i]) == len(want)
            for (a, b), (c, d) in zip(got[i], want):
                assert np.allclose(a, c, atol=1e-12) and np.allclose(b, d, atol=1e-12)


def _link_origins(q: np.ndarray, hand: str = "left") -> np.ndarray:
    """(11, 3) the world positions of the Panda's links at joints ``q``, from pybullet itself."""
    from dualgrasp.robot.bullet import pybullet_client
    from dualgrasp.robot.collision import load_panda

    with pybullet_client() as (p, cid):
        body = load_panda(p, cid, DEFAULT_ROBOT.arms[hand].T_base_robot, visual=False)
        for j, qj in enumerate(q):
            p.resetJointState(body, j, float(qj), physicsClientId=cid)
        return np.array([p.getLinkState(body, k, physicsClientId=cid)[4] for k in range(11)])


def test_the_arm_is_checked_against_the_objects_it_passes_over():
    """An arm reaching across the table must not sweep an object standing in its way (found in
    physics: a left forearm, reaching for a bowl on the right, stopped 11 mm short on a bottle's cap
    the hand's own approach test never looked at). The upper arm to the wrist is checked against the
    solid voxels of the scene's points; a lone stray point is no obstacle; without points, nothing is."""
    q = np.array([0.4, 0.3, 0.0, -1.9, 0.0, 2.2, 0.8])
    links = _link_origins(q)
    rng = np.random.default_rng(5)
    elbow = links[3]  # panda_link4, between the upper arm and the forearm
    column = elbow + rng.uniform(-0.015, 0.015, size=(40, 3))
    far = column + [0.0, 0.0, 0.6]  # the same column well above the arm
    # Other objects low on the table, far under both arms: hundreds of voxels, many before the
    # column's in their order (more than a pybullet compound shape holds: the column must count).
    table = rng.uniform([0.0, -0.1, 0.0], [0.7, 0.1, 0.08], size=(3000, 3))
    with ArmPairChecker(margin=0.01, obstacles=np.r_[table, column]) as checker:
        assert not checker.clear_of_scene("left", q)
        assert checker.clear_of_scene("right", q)  # the other arm, at its own mount, is nowhere near
    with ArmPairChecker(margin=0.01, obstacles=np.r_[table, far]) as checker:
        assert checker.clear_of_scene("left", q)
    with ArmPairChecker(margin=0.01, obstacles=elbow[None]) as checker:  # one stray point
        assert checker.clear_of_scene("left", q)
    with ArmPairChecker(margin=0.01) as checker:
        assert checker.clear_of_scene("left", q)
    # The hand is not the scene check's (the approach test covers it): points at the hand only pass.
    hand = links[8] + rng.uniform(-0.01, 0.01, size=(40, 3))
    with ArmPairChecker(margin=0.01, obstacles=hand) as checker:
        assert checker.clear_of_scene("left", q)
