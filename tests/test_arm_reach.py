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
