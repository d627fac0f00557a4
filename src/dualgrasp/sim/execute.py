"""Physics execution of a plan in the simulated world (pybullet).

The world is rebuilt from the scene's task and seed exactly as ``simulate`` built it. For
each planned arm: inverse kinematics to the pre-grasp (the arm is placed there), a straight
approach to the grasp under position control, the fingers close, and both arms lift 10 cm
together. Reported per arm: whether the IK reached the poses, whether the object came up
with the hand, and which parts the fingers touch.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from dualgrasp.sim.objects import get_object_pose
from dualgrasp.sim.tasks import load_task
from dualgrasp.sim.world import WorldConfig, build_world, place_objects, pybullet_client

__all__ = ["ArmOutcome", "execute_plan"]

log = logging.getLogger(__name__)

#: pybullet's panda.urdf: link 11 (panda_grasptarget) is 0.105 m from the hand, the TCP 0.1034 m.
GRASP_LINK = 11
GRASP_LINK_OFFSET = 0.105 - 0.1034
FINGER_JOINTS = (9, 10)
ARM_JOINTS = tuple(range(7))


@dataclass
class ArmOutcome:
    """What happened to one arm.

    Attributes:
        object: The object the plan had it grasp.
        reached: IK put the TCP within ``ik_tolerance`` of the pre-grasp and the grasp.
        ik_error_m: Largest TCP position error at the pre-grasp and the grasp, metres.
        lifted: The object rose at least half the lift with the hand and the fingers touch it.
        lift_m: How far the object rose, metres.
        touched_parts: Parts of any object the fingers touch after lifting.
    """

    object: str
    reached: bool = False
    ik_error_m: float = float("nan")
    lifted: bool = False
    lift_m: float = 0.0
    touched_parts: list[str] = field(default_factory=list)


def _ik(p, cid, robot, pos, quat_xyzw, iterations: int = 8) -> np.ndarray:
    """Joint angles (7,) placing the grasp link at ``pos``/``quat_xyzw`` (iterated IK)."""
    q = None
    for _ in range(iterations):
        q = p.calculateInverseKinematics(robot, GRASP_LINK, list(pos), list(quat_xyzw), maxNumIterations=200,
                                         residualThreshold=1e-5, physicsClientId=cid)
        for j in ARM_JOINTS:
            p.resetJointState(robot, j, q[j], physicsClientId=cid)
    return np.array(q[:7])


def _link_pos(p, cid, robot) -> np.ndarray:
    return np.array(p.getLinkState(robot, GRASP_LINK, computeForwardKinematics=True, physicsClientId=cid)[4])


def _drive(p, cid, robot, q: np.ndarray, fingers: float, steps: int) -> None:
    p.setJointMotorControlArray(robot, list(ARM_JOINTS), p.POSITION_CONTROL, targetPositions=list(q),
                                forces=[87.0] * 4 + [12.0] * 3, physicsClientId=cid)
    p.setJointMotorControlArray(robot, list(FINGER_JOINTS), p.POSITION_CONTROL, targetPositions=[fingers] * 2,
                                forces=[40.0, 40.0], physicsClientId=cid)


def execute_plan(task_id: str, seed: int, plan: dict, *, config: WorldConfig = WorldConfig(), lift: float = 0.10,
                 ik_tolerance: float = 0.01) -> dict[str, ArmOutcome]:
    """Run a plan (``plan.json`` content) in the world of ``task_id`` at ``seed``.

    Returns:
        ``{arm: ArmOutcome}`` for every arm the plan uses.
    """
    task = load_task(task_id)
    rng = np.random.default_rng(seed)
    placed = place_objects(task, rng, randomize=config.randomize)
    arms = {h: a for h, a in plan["arms"].items() if a is not None}
    out: dict[str, ArmOutcome] = {}
    with pybullet_client() as (p, cid):
        bodies, robots = build_world(p, cid, config, placed)
        for _ in range(config.settle_steps):
            p.stepSimulation(physicsClientId=cid)
        start_z = {o.body: get_object_pose(cid, o.body)[2, 3] for o in bodies}
        part_names = {(o.body, i - 1): f"{o.name}.{part.name}" for o in bodies for i, part in enumerate(o.spec.parts)}
        targets = {}
        for hand, a in arms.items():
            robot = robots[hand]
            R = Rotation.from_quat(a["grasp"]["quat_xyzw"]).as_matrix()
            z = R[:, 2]
            grasp_pos = np.array(a["grasp"]["position"]) + GRASP_LINK_OFFSET * z
            pre_pos = np.array(a["pregrasp"]["position"]) + GRASP_LINK_OFFSET * z
            quat = a["grasp"]["quat_xyzw"]
            q_pre = _ik(p, cid, robot, pre_pos, quat)
            err_pre = float(np.linalg.norm(_link_pos(p, cid, robot) - pre_pos))
            for j in FINGER_JOINTS:
                p.resetJointState(robot, j, 0.04, physicsClientId=cid)
            _drive(p, cid, robot, q_pre, 0.04, 0)
            targets[hand] = (robot, pre_pos, grasp_pos, quat, err_pre, a["object"])
            out[hand] = ArmOutcome(object=a["object"])
        # Approach along a straight line, both arms together.
        for k in range(1, 11):
            for hand, (robot, pre, grasp, quat, _, _) in targets.items():
                q = np.array(p.calculateInverseKinematics(robot, GRASP_LINK, list(pre + (grasp - pre) * k / 10),
                                                          list(quat), maxNumIterations=100, physicsClientId=cid)[:7])
                _drive(p, cid, robot, q, 0.04, 0)
            for _ in range(24):
                p.stepSimulation(physicsClientId=cid)
        for hand, (robot, pre, grasp, quat, err_pre, _) in targets.items():
            err = max(err_pre, float(np.linalg.norm(_link_pos(p, cid, robot) - grasp)))
            out[hand].ik_error_m = err
            out[hand].reached = err <= ik_tolerance
        # Close, then lift together.
        for hand, (robot, pre, grasp, quat, _, _) in targets.items():
            q = [p.getJointState(robot, j, physicsClientId=cid)[0] for j in ARM_JOINTS]
            _drive(p, cid, robot, np.array(q), 0.0, 0)
        for _ in range(180):
            p.stepSimulation(physicsClientId=cid)
        for k in range(1, 11):
            for hand, (robot, pre, grasp, quat, _, _) in targets.items():
                up = grasp + np.array([0.0, 0.0, lift * k / 10])
                q = np.array(p.calculateInverseKinematics(robot, GRASP_LINK, list(up), list(quat),
                                                          maxNumIterations=100, physicsClientId=cid)[:7])
                _drive(p, cid, robot, q, 0.0, 0)
            for _ in range(24):
                p.stepSimulation(physicsClientId=cid)
        by_name = {o.name: o.body for o in bodies}
        for hand, (robot, *_rest, obj_name) in targets.items():
            body = by_name.get(obj_name)
            touched = set()
            for link in FINGER_JOINTS:
                for c in p.getContactPoints(bodyA=robot, linkIndexA=link, physicsClientId=cid):
                    name = part_names.get((c[2], c[4]))
                    if name:
                        touched.add(name)
            out[hand].touched_parts = sorted(touched)
            if body is not None:
                rise = float(get_object_pose(cid, body)[2, 3] - start_z[body])
                out[hand].lift_m = rise
                out[hand].lifted = rise >= lift / 2 and any(t.startswith(f"{obj_name}.") for t in touched)
    return out
