"""Frame diagnostics of a plan (dualgrasp.planning.diagnostics): camera disagreement measured on the
objects, a tilted table, a base frame upside down, reach in metres."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("pybullet")

from dualgrasp.geometry.transforms import make_transform  # noqa: E402
from dualgrasp.perception import PerceptionConfig, perceive  # noqa: E402
from dualgrasp.planning.diagnostics import frame_warnings, object_disagreement, out_of_reach, reach_warning  # noqa: E402
from dualgrasp.robot.description import DEFAULT_ROBOT  # noqa: E402
from dualgrasp.scene import Observation  # noqa: E402


@pytest.fixture(scope="module")
def obs():
    from dualgrasp.sim.world import simulate

    return simulate("drill", 13).observation


def _moved(obs: Observation, index: int, delta: np.ndarray, workspace=True) -> Observation:
    views = list(obs.views)
    v = views[index]
    T = delta @ v.T_base_cam
    T.setflags(write=False)
    views[index] = replace(v, T_base_cam=T)
    return Observation(tuple(views), obs.workspace if workspace else None, obs.meta)


def test_exact_calibration_agrees_on_the_objects(obs):
    p = perceive(obs, PerceptionConfig())
    d = object_disagreement(p)
    assert set(d) == {"front_right"} and d["front_right"][0] < 0.005, d
    assert frame_warnings(p, 0.02, refined=False) == []


def test_a_yawed_camera_is_caught_on_the_objects_not_on_the_table(obs):
    """8 deg about the base's vertical axis (7 cm at the objects): the table slides onto itself. (The
    nearest-point median sees a shift along a surface only in part: 5 deg, 4.6 cm, measures 1.9 cm.)"""
    delta = make_transform(Rotation.from_euler("z", 8, degrees=True).as_matrix())
    p = perceive(_moved(obs, 1, delta), PerceptionConfig())
    whole = next(a for a in p.alignment if a.name == "front_right").disagreement_before_m
    objects = object_disagreement(p)["front_right"][0]
    assert whole < 0.005 < 0.02 < objects, (whole, objects)
    assert any("camera front_right disagrees" in w and "of the objects" in w for w in frame_warnings(p, 0.02, refined=False))
    assert not any("disagrees" in w for w in frame_warnings(p, 0.02, refined=True))
    # Not measured (PerceptionConfig(measure=False), as the benchmark's exact cameras): no measure,
    # no warning, whatever the frames.
    unmeasured = perceive(_moved(obs, 1, delta), PerceptionConfig(measure=False))
    assert not any("disagrees" in w for w in frame_warnings(unmeasured, 0.02, refined=False, measured=False))


def test_a_tilted_base_frame_and_an_upside_down_one(obs):
    tilt = make_transform(Rotation.from_euler("x", 12, degrees=True).as_matrix())
    tilted = Observation(tuple(replace(v, T_base_cam=tilt @ v.T_base_cam) for v in obs.views), None, obs.meta)
    w = frame_warnings(perceive(tilted, PerceptionConfig()), 0.02, refined=False)
    assert any("tilted 12.0 deg" in x and "T_base_cam" in x for x in w), w
    flip = make_transform(Rotation.from_euler("x", 180, degrees=True).as_matrix())
    flipped = Observation(tuple(replace(v, T_base_cam=flip @ v.T_base_cam) for v in obs.views), None, obs.meta)
    w = frame_warnings(perceive(flipped, PerceptionConfig(measure=False)), 0.02, refined=False)
    # The table's normal points down in this frame: no horizontal plane faces up, or the scene is below it.
    assert any("no horizontal support plane" in x or "below the support plane" in x for x in w), w


def test_reach_in_metres():
    near = np.array([[0.5, 0.0, 0.05]])
    far = np.array([[1.3, 0.0, 0.05], [1.35, 0.02, 0.1]])
    assert out_of_reach(near, DEFAULT_ROBOT) == set()
    assert out_of_reach(far, DEFAULT_ROBOT) == {"left", "right"}
    d = float(np.linalg.norm(far[0] - DEFAULT_ROBOT.arms["left"].shoulder))
    msg = reach_warning("flashlight", "left", far, DEFAULT_ROBOT)
    assert f"{d:.2f} m from the left shoulder" in msg and f"{d:.2f} m from the right" in msg
    assert "a Panda reaches 0.855 m" in msg and "T_base_cam" in msg and "robot.json" in msg


def test_an_arm_that_can_take_no_grasp_on_the_object_says_why_in_numbers():
    """The can is within the right arm's reach, but the arm's base joint is limited to turn away
    from the table (a rig's own limits): no candidate on the can solves by inverse kinematics. The
    plan says so in one line with the counts (it used to say only "no reachable grasp ... in the
    chosen region", as if other cells could have helped)."""
    from synthetic import tabletop

    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.rules import RulesReasoner
    from dualgrasp.robot.description import make_robot

    kin = DEFAULT_ROBOT.arms["right"].kinematics
    lo, hi = kin.q_min.copy(), kin.q_max.copy()
    lo[0], hi[0] = -2.8, -2.2  # the base joint turned to the back ...
    lo[1], hi[1] = 0.3, 1.7  # ... and the shoulder leaning forward: the arm works behind itself
    robot = make_robot({h: DEFAULT_ROBOT.arms[h].T_base_robot for h in ("left", "right")},
                       joint_limits={"right": (lo, hi)}, name="right arm turned away")
    reasoner = RulesReasoner()
    plan = plan_task(tabletop()[1], "pick up the can", reasoner=reasoner, robot=robot, rng=np.random.default_rng(0))
    assert plan.allocation == {"can": "right"} and plan.outcome == "no_grasp"
    can = next(p for p in plan.perception.proposals.objects if p.id == plan.objects[0].proposal)
    assert not out_of_reach(can.points, robot)  # within reach: the shoulder-distance test passes
    why = [w for w in plan.warnings if "the right arm can take none of its" in w]
    assert len(why) == 1 and "pass the quick reach test" in why[0] and "inverse kinematics" in why[0], plan.warnings
    on = int((plan.candidates.object_ids == can.id).sum())
    assert f"none of its {on} candidate grasps" in why[0] and on > 0, (on, why)
    assert not any("in the chosen region" in w for w in plan.warnings), plan.warnings
    # Asked again all the same: the dense sampling of new cells can find grasps (none here).
    assert len([e for e in reasoner.transcript.entries if e["step"] == "cells"]) > 1
