"""Physics execution of a plan in the simulated world (pybullet).

The world is rebuilt from the scene's task, seed and clutter exactly as ``simulate`` built it. For
each planned arm: the plan's joint angles at the pre-grasp and the grasp (the configurations the
planner checked against the other arm and the table; inverse kinematics, :mod:`dualgrasp.robot.kinematics`,
within Franka's joint limits, for a plan without them), the arm placed at the pre-grasp with the
fingers open to the plan's approach opening (the planned width, whose approach the planner
checked), the approach to the grasp under position control, the fingers close, both arms lift 10
cm together and hold the object there for 2 s. When both arms hold one object the lift is one
motion: both hands closed first, then the same rise for both at every waypoint, in lockstep
(:func:`_lift_together`). Reported per arm: whether the IK reached the poses, where the approach
stopped, whether the fingers touch the object after closing and after the hold, how far the hand
and the object rose, the object's tilt, and whether the arm *lifted* its object (it is at least
5 cm up at the end of the lift and after the hold, in the fingers, tilted at most 30 degrees); an
arm that did not is given the first physics failure that explains it (:func:`classify_arm`).
Through the lift and the hold: the object's largest tilt, whether the fingers kept contact
throughout, and for a coordinated lift the largest difference between the two hands' rises.

The physics parameters (docs/simulation.md, "Physics parameters"): pybullet's 240 Hz step and 50
solver iterations, objects' lateral friction :data:`OBJECT_FRICTION` times ``friction_scale`` (so
``friction_scale`` scales every contact of an object: with the fingers, the table, other objects),
the Panda's finger pads as its URDF has them (friction 1.0, spinning friction 0.1, contact
stiffness 3e4 N/m and damping 1e3), no restitution and no rolling friction.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from dualgrasp.geometry.primitives import scene_sdf
from dualgrasp.robot.kinematics import PandaArm, pose_matrices, reachable_grasps, solve_ik
from dualgrasp.sim.objects import get_object_pose
from dualgrasp.sim.tasks import load_task
from dualgrasp.sim.world import WorldConfig, build_world, place_objects, pybullet_client

__all__ = ["ArmOutcome", "CAUSES", "HoldCriteria", "classify_arm", "classify_trial", "execute_plan", "lift_path",
           "OBJECT_FRICTION"]

log = logging.getLogger(__name__)

#: pybullet's panda.urdf: link 11 (panda_grasptarget) is 0.105 m from the hand, the TCP 0.1034 m.
GRASP_LINK = 11
GRASP_LINK_OFFSET = 0.105 - 0.1034
FINGER_JOINTS = (9, 10)
#: Each finger's travel (the Panda hand opens 0.08 m).
FINGER_OPEN = 0.04
ARM_JOINTS = tuple(range(7))
#: pybullet's physics step (its default, set explicitly).
TIME_STEP = 1.0 / 240.0

#: Physics failures of an arm that did not lift its object, most upstream first (a trial's cause is
#: the first of its arms' causes in this order): the IK did not reach the pre-grasp or the grasp;
#: the approach stopped short of the grasp (the hand met the object, the table or the other arm) and
#: the grasp then failed; the hand itself did not rise; the object did not come up with the hand
#: (no finger contact after closing, or it rose less than the minimum); it came up and was lost
#: during the hold; it was held but turned more than the tilt limit. ``no_arms``: the plan has no arm.
CAUSES = ("unreached", "approach_blocked", "lift_blocked", "slipped", "dropped", "tilted")


@dataclass(frozen=True)
class HoldCriteria:
    """When an arm has lifted its object (the thresholds of :func:`classify_arm`).

    Attributes:
        lift_m: The object must be at least this far above where it rested at the end of the lift
            and at the end of the hold (the hand rises ``execute_plan``'s ``lift``, 10 cm).
        hold_s: How long the lifted object is held, seconds.
        tilt_deg: Largest tilt of the object (its z axis against its z axis at rest) after the hold.
        approach_m: An approach that ends farther than this from the grasp stopped short.
    """

    lift_m: float = 0.05
    hold_s: float = 2.0
    tilt_deg: float = 30.0
    approach_m: float = 0.01


@dataclass(frozen=True)
class ArmOutcome:
    """What happened to one arm.

    Attributes:
        object: The object the plan had it grasp (the plan's name for it).
        sim_object: The world's object at the planned grasp: the one whose surface is nearest to
            the grasp's contact centre, at rest (the plan's names are the reasoner's words, "hand
            broom" for the broom). The measurements are of this object.
        reached: IK put the TCP within ``ik_tolerance`` of the pre-grasp and the grasp.
        ik_error_m: Largest TCP position error at the pre-grasp and the grasp, metres.
        approach_error_m: TCP distance from the grasp at the end of the approach, before closing
            (large when the hand was stopped on the way: by the object, the table or the other arm).
        lifted: The object was at least ``HoldCriteria.lift_m`` up at the end of the lift and after
            the hold, the fingers touch it, and it is tilted at most ``HoldCriteria.tilt_deg``.
        lift_m: How far the object rose by the end of the lift, metres.
        touched_parts: Parts of any object the fingers touch after the hold.
        contact_closed: The fingers touch the object after closing.
        hand_rise_m: How far the TCP rose during the lift, metres.
        held_m: How far above its rest the object is after the hold, metres.
        contact_held: The fingers touch the object after the hold.
        tilt_deg: The object's tilt after the hold, degrees.
        cause: Why it was not lifted (one of :data:`CAUSES`), None when it was.
        max_tilt_deg: The object's largest tilt from the end of the closing to the end of the hold
            (sampled every 0.1 s), degrees.
        contact_kept: The fingers touched the object at every sample from the end of the closing to
            the end of the hold (a hand that only steadies its object, the pot held while the other
            hand lifts its lid, shows here whether it kept hold).
        coordinated: Both arms held this object and lifted it as one motion (:func:`execute_plan`).
        rise_gap_m: Coordinated lifts: the largest difference between the two hands' rise during
            the lift, metres (0 for one arm).
    """

    object: str
    sim_object: str | None = None
    reached: bool = False
    ik_error_m: float = float("nan")
    approach_error_m: float = float("nan")
    lifted: bool = False
    lift_m: float = 0.0
    touched_parts: list[str] = field(default_factory=list)
    contact_closed: bool = False
    hand_rise_m: float = 0.0
    held_m: float = 0.0
    contact_held: bool = False
    tilt_deg: float = 0.0
    cause: str | None = None
    max_tilt_deg: float = 0.0
    contact_kept: bool = False
    coordinated: bool = False
    rise_gap_m: float = 0.0


def classify_arm(*, reached: bool, approach_error_m: float, contact_closed: bool, hand_rise_m: float,
                 lift_m: float, held_m: float, contact_held: bool, tilt_deg: float,
                 criteria: HoldCriteria = HoldCriteria()) -> str | None:
    """The physics failure of one arm from what the execution measured (:data:`CAUSES`), or None
    when it lifted its object and held it (a blocked approach that still held is not a failure)."""
    held = (contact_closed and lift_m >= criteria.lift_m and held_m >= criteria.lift_m and contact_held
            and tilt_deg <= criteria.tilt_deg)
    if held:
        return None
    if not reached:
        return "unreached"
    if not approach_error_m <= criteria.approach_m:  # NaN (never measured) counts as short
        return "approach_blocked"
    if hand_rise_m < criteria.lift_m:
        return "lift_blocked"
    if not contact_closed or lift_m < criteria.lift_m:
        return "slipped"
    if held_m < criteria.lift_m or not contact_held:
        return "dropped"
    return "tilted"


def classify_trial(arms: dict) -> str | None:
    """A trial's physics failure: the first of its arms' causes in :data:`CAUSES` order (arms as
    :class:`ArmOutcome` or their dicts), ``no_arms`` for a plan without arms, None if every arm lifted."""
    if not arms:
        return "no_arms"
    causes = {(a["cause"] if isinstance(a, dict) else a.cause) for a in arms.values()} - {None}
    return next((c for c in CAUSES if c in causes), None)


@dataclass(frozen=True)
class _Arm:
    """One planned arm in the world: its body, joints at the pre-grasp and the grasp, base, the
    grasp's TCP orientation and position (base frame), the object there, and the fingers' opening
    on the approach (metres)."""

    robot: int
    q_pre: np.ndarray
    q_grasp: np.ndarray
    T_base_robot: np.ndarray
    kinematics: PandaArm
    quat: np.ndarray
    grasp_tcp: np.ndarray
    object: str | None
    opening: float


def _tcp_position(p, cid, arm: _Arm) -> np.ndarray:
    """Where pybullet has the arm's TCP: its grasp link, moved back to the TCP along the hand's z."""
    link = np.array(p.getLinkState(arm.robot, GRASP_LINK, computeForwardKinematics=True, physicsClientId=cid)[4])
    return link - GRASP_LINK_OFFSET * Rotation.from_quat(arm.quat).as_matrix()[:, 2]


def _set_joints(p, cid, robot, q: np.ndarray) -> None:
    for j, qj in zip(ARM_JOINTS, q):
        p.resetJointState(robot, j, float(qj), physicsClientId=cid)


#: Franka Hand: 70 N continuous grasp force (140 N peak); its fingertips are rubber-like.
GRIP_FORCE = 70.0
FINGER_FRICTION = 1.0
#: Every object link's lateral friction at ``friction_scale`` 1 (pybullet's default, set explicitly).
#: pybullet multiplies the two bodies' coefficients: 0.5 with the fingers, 0.25 with the table.
OBJECT_FRICTION = 0.5


def _drive(p, cid, robot, q: np.ndarray, fingers: float) -> None:
    p.setJointMotorControlArray(robot, list(ARM_JOINTS), p.POSITION_CONTROL, targetPositions=list(q),
                                forces=[87.0] * 4 + [12.0] * 3, physicsClientId=cid)
    p.setJointMotorControlArray(robot, list(FINGER_JOINTS), p.POSITION_CONTROL, targetPositions=[fingers] * 2,
                                forces=[GRIP_FORCE, GRIP_FORCE], physicsClientId=cid)


def _touching(p, cid, robot: int, part_names: dict) -> set[str]:
    """Parts (``object.part``) the robot's fingers touch."""
    touched = set()
    for link in FINGER_JOINTS:
        for c in p.getContactPoints(bodyA=robot, linkIndexA=link, physicsClientId=cid):
            name = part_names.get((c[2], c[4]))
            if name:
                touched.add(name)
    return touched


def _object_at(bodies, rest: dict, point: np.ndarray):
    """The placed object whose exact surface (at rest) is nearest to ``point`` (base frame)."""
    def distance(o) -> float:
        shapes = [sh for part in o.spec.primitives(rest[o.body]).values() for sh in part]
        return float(scene_sdf(shapes, point[None])[0])

    return min(bodies, key=distance) if bodies else None


def _tilt_deg(T0: np.ndarray, T: np.ndarray) -> float:
    """Angle between an object's z axis now and at rest, degrees."""
    return float(math.degrees(math.acos(float(np.clip(T0[:3, 2] @ T[:3, 2], -1.0, 1.0)))))


#: Sampling period of the tilt and the contacts during the lift and the hold, steps (0.1 s).
SAMPLE_STEPS = 24
#: A coordinated plan waits at most this many steps (1 s) beyond the 0.75 s closing for both hands
#: to stop closing.
CLOSE_WAIT_STEPS = 240
#: Coordinated lift: waypoints (1 cm each for the 10 cm lift) and steps per waypoint (2 s in all, half
#: the single arms' speed), and how far a hand may trail the common height before the other waits.
LIFT_WAYPOINTS = 20
LIFT_STEPS = 24
LOCKSTEP_TOLERANCE = 0.003
LOCKSTEP_WAIT_STEPS = 48


def _fingers_still(p, cid, arm: _Arm, speed: float = 1e-3) -> bool:
    """Whether both fingers of the arm have stopped moving (m/s)."""
    return all(abs(p.getJointState(arm.robot, j, physicsClientId=cid)[1]) < speed for j in FINGER_JOINTS)


#: Largest joint change (radians, any joint) between two lift waypoints a centimetre or so apart:
#: more is the IK landing on another branch of the arm, which position control would reach by
#: swinging the arm through the workspace.
MAX_LIFT_STEP_RAD = 0.35


def lift_path(T_robot_tcp: np.ndarray, q_start: np.ndarray, *, model, rng: np.random.Generator) -> np.ndarray:
    """(K, 7) joints for K lift waypoints (K, 4, 4) (robot frame), each solved from the one before
    (the first from ``q_start``). From the first waypoint the IK misses, or reaches only on another
    branch (a joint moves more than :data:`MAX_LIFT_STEP_RAD`), the arm keeps its last joints: the
    hand stops rising, it does not swing (the lift's measures then say it did not rise)."""
    q_prev = np.asarray(q_start, dtype=float)
    out = np.empty((len(T_robot_tcp), len(q_prev)))
    stuck = False
    for k, T in enumerate(T_robot_tcp):
        if not stuck:
            r = solve_ik(T[None], rng=rng, q_seed=q_prev[None], model=model, refine_seed=True)
            q = r.q[0]
            if bool(r.success[0]) and float(np.max(np.abs(q - q_prev))) <= MAX_LIFT_STEP_RAD:
                q_prev = q
            else:
                stuck = True
                log.debug("lift waypoint %d: no IK solution near the previous joints; the hand stops", k)
        out[k] = q_prev
    return out


def _lift_joints(arm: _Arm, start: np.ndarray, rises: np.ndarray, q_start: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """(K, 7) the arm's joints for its TCP at ``start`` (3,) plus each of the K ``rises`` (metres,
    straight up), the grasp's orientation kept (:func:`lift_path`, from ``q_start``)."""
    ups = np.asarray(start, dtype=float) + np.outer(rises, [0.0, 0.0, 1.0])
    T_up = np.linalg.inv(arm.T_base_robot) @ pose_matrices(ups, np.repeat(arm.quat[None], len(rises), axis=0))
    return lift_path(T_up, q_start, model=arm.kinematics, rng=rng)


def _lift_together(p, cid, targets: dict[str, _Arm], tcp_closed: dict[str, np.ndarray], lift: float,
                   rng: np.random.Generator, sample, m: dict[str, dict]) -> None:
    """Both hands lift one object as one motion: at every waypoint both TCPs are commanded to the
    same rise above where they closed (their orientations kept), solved by IK from the arms'
    joints after closing; the next waypoint waits (up to :data:`LOCKSTEP_WAIT_STEPS`) until neither
    hand trails the common height by more than :data:`LOCKSTEP_TOLERANCE`, so the object stays
    level. ``sample()`` measures after every waypoint; the largest difference between the hands'
    rises goes to ``m[hand]["rise_gap_m"]``."""
    rises = np.arange(1, LIFT_WAYPOINTS + 1) / LIFT_WAYPOINTS * lift
    lifts = {}
    for hand, arm in targets.items():
        q_now = np.array([p.getJointState(arm.robot, j, physicsClientId=cid)[0] for j in ARM_JOINTS])
        lifts[hand] = _lift_joints(arm, tcp_closed[hand], rises, q_now, rng)
    gap = 0.0

    def risen() -> dict[str, float]:
        return {h: float(_tcp_position(p, cid, a)[2] - tcp_closed[h][2]) for h, a in targets.items()}

    for k, target in enumerate(rises):
        for hand, arm in targets.items():
            _drive(p, cid, arm.robot, lifts[hand][k], 0.0)
        for _ in range(LIFT_STEPS):
            p.stepSimulation(physicsClientId=cid)
        up = risen()
        waited = 0
        while min(up.values()) < target - LOCKSTEP_TOLERANCE and waited < LOCKSTEP_WAIT_STEPS:
            for _ in range(4):
                p.stepSimulation(physicsClientId=cid)
            waited += 4
            up = risen()
        gap = max(gap, max(up.values()) - min(up.values()))
        sample()
    for hand in targets:
        m[hand]["rise_gap_m"] = gap


def execute_plan(task_id: str, seed: int, plan: dict, *, config: WorldConfig = WorldConfig(), lift: float = 0.10,
                 ik_tolerance: float = 0.01, friction_scale: float = 1.0,
                 criteria: HoldCriteria = HoldCriteria()) -> dict[str, ArmOutcome]:
    """Run a plan (``plan.json`` content) in the world of ``task_id`` at ``seed``.

    Args:
        lift: How far the hands rise, metres.
        ik_tolerance: Largest TCP error at the pre-grasp and the grasp for ``reached``.
        friction_scale: Every object's lateral friction is :data:`OBJECT_FRICTION` times this
            (``bench --execute`` runs 0.7, 1.0 and 1.3).
        criteria: When an arm has lifted its object (and how long it holds it).

    Returns:
        ``{arm: ArmOutcome}`` for every arm the plan uses.

    Raises:
        ValueError: ``friction_scale`` not positive.
    """
    if not friction_scale > 0:
        raise ValueError(f"friction_scale must be positive, got {friction_scale}")
    task = load_task(task_id)
    rng = np.random.default_rng(seed)
    placed = place_objects(task, rng, seed=seed, randomize=config.randomize, clutter=config.clutter,
                           robot=config.robot)
    arms = {h: a for h, a in plan["arms"].items() if a is not None}
    m: dict[str, dict] = {}
    with pybullet_client() as (p, cid):
        p.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, numSolverIterations=50, physicsClientId=cid)
        bodies, robots = build_world(p, cid, config, placed)
        for robot in robots.values():
            for j in FINGER_JOINTS:
                p.changeDynamics(robot, j, lateralFriction=FINGER_FRICTION, physicsClientId=cid)
        for o in bodies:
            for link in range(-1, len(o.spec.parts) - 1):
                p.changeDynamics(o.body, link, lateralFriction=OBJECT_FRICTION * friction_scale,
                                 physicsClientId=cid)
        for _ in range(config.settle_steps):
            p.stepSimulation(physicsClientId=cid)
        rest = {o.body: get_object_pose(cid, o.body) for o in bodies}
        part_names = {(o.body, i - 1): f"{o.name}.{part.name}" for o in bodies for i, part in enumerate(o.spec.parts)}
        targets: dict[str, _Arm] = {}
        ik_rng = np.random.default_rng(seed)
        for hand, a in arms.items():
            robot = robots[hand]
            mount = config.robot.arms[hand]
            grasp_tcp = np.array(a["grasp"]["position"], dtype=float)
            pre_tcp = np.array(a["pregrasp"]["position"], dtype=float)
            quat = np.array(a["grasp"]["quat_xyzw"], dtype=float)
            # The plan's joints: the Panda is redundant, and another IK solution for the same poses
            # may put the elbows into each other (the planner checked these configurations). A plan
            # without joints gets our own Panda IK (joint limits respected; pre-grasp on the grasp's
            # branch). Either is checked in pybullet: the error is where pybullet puts the TCP.
            joints = a.get("joints")
            if joints:
                q_pre, q_grasp = np.array(joints["pregrasp"], dtype=float), np.array(joints["grasp"], dtype=float)
            else:
                _, g, pre = reachable_grasps(grasp_tcp[None], quat[None], pre_tcp[None], mount.T_base_robot, ik_rng,
                                             model=mount.kinematics)
                q_pre, q_grasp = pre.q[0], g.q[0]
            held = _object_at(bodies, rest, grasp_tcp)
            # The fingers open to the planned width, not wider: the planner checked the hand at that
            # opening on the way in (fully open, a finger meets a tray's platform beside its handle).
            opening = min(float(a["pregrasp"].get("opening", a["grasp"]["width"])), 2 * FINGER_OPEN)
            arm = _Arm(robot, q_pre, q_grasp, mount.T_base_robot, mount.kinematics, quat, grasp_tcp,
                       None if held is None else held.name, opening)
            _set_joints(p, cid, robot, arm.q_grasp)
            err_grasp = float(np.linalg.norm(_tcp_position(p, cid, arm) - grasp_tcp))
            _set_joints(p, cid, robot, arm.q_pre)
            err_pre = float(np.linalg.norm(_tcp_position(p, cid, arm) - pre_tcp))
            for j in FINGER_JOINTS:
                p.resetJointState(robot, j, arm.opening / 2, physicsClientId=cid)
            _drive(p, cid, robot, arm.q_pre, arm.opening / 2)
            targets[hand] = arm
            m[hand] = {"object": a["object"], "sim_object": arm.object, "ik_error_m": max(err_pre, err_grasp),
                       "reached": bool(max(err_pre, err_grasp) <= ik_tolerance)}
        # Approach, both arms together: pre-grasp and grasp are on one branch of the arm, 5-10 cm
        # apart, so interpolating the joints moves the hand along (nearly: the planner bounds how
        # far) the straight line.
        for k in range(1, 11):
            for arm in targets.values():
                _drive(p, cid, arm.robot, arm.q_pre + (arm.q_grasp - arm.q_pre) * k / 10, arm.opening / 2)
            for _ in range(24):
                p.stepSimulation(physicsClientId=cid)
        for hand, arm in targets.items():
            m[hand]["approach_error_m"] = float(np.linalg.norm(_tcp_position(p, cid, arm) - arm.grasp_tcp))
            contacts = sorted({f"{part_names.get((c[2], c[4])) or p.getBodyInfo(c[2], physicsClientId=cid)[1].decode()}"
                               f"(link {c[4]}, by link {c[3]})"
                               for c in p.getContactPoints(bodyA=arm.robot, physicsClientId=cid) if c[2] != arm.robot})
            log.debug("%s hand after the approach: TCP %.1f mm from the grasp; touching %s", hand,
                      1000 * m[hand]["approach_error_m"], ", ".join(contacts) or "nothing")
        # Close. A coordinated plan (both hands on one object) waits until both hands have closed
        # before anything rises: a hand still closing while the other lifts tilts the object.
        by_name = {o.name: o.body for o in bodies}
        held = {t.object for t in targets.values()}
        coordinated = len(targets) == 2 and len(held) == 1 and None not in held
        for arm in targets.values():
            q = [p.getJointState(arm.robot, j, physicsClientId=cid)[0] for j in ARM_JOINTS]
            _drive(p, cid, arm.robot, np.array(q), 0.0)
        for _ in range(180):
            p.stepSimulation(physicsClientId=cid)
        if coordinated:
            for _ in range(CLOSE_WAIT_STEPS):
                if all(_fingers_still(p, cid, arm) for arm in targets.values()):
                    break
                p.stepSimulation(physicsClientId=cid)
        tcp_closed = {}
        for hand, arm in targets.items():
            opening = sum(p.getJointState(arm.robot, j, physicsClientId=cid)[0] for j in FINGER_JOINTS)
            tcp_closed[hand] = _tcp_position(p, cid, arm)
            m[hand]["contact_closed"] = any(t.startswith(f"{arm.object}.")
                                            for t in _touching(p, cid, arm.robot, part_names))
            m[hand].update(max_tilt_deg=0.0, contact_kept=m[hand]["contact_closed"], coordinated=coordinated,
                           rise_gap_m=0.0)
            log.debug("%s hand closed: fingers %.1f mm apart, TCP %.1f mm from the grasp", hand, 1000 * opening,
                      1000 * np.linalg.norm(tcp_closed[hand] - arm.grasp_tcp))

        def sample() -> None:
            """The objects' tilt and the fingers' contact now, into the running measures."""
            for hand, arm in targets.items():
                body = by_name.get(arm.object)
                if body is not None:
                    tilt = _tilt_deg(rest[body], get_object_pose(cid, body))
                    m[hand]["max_tilt_deg"] = max(m[hand]["max_tilt_deg"], tilt)
                touching = any(t.startswith(f"{arm.object}.") for t in _touching(p, cid, arm.robot, part_names))
                m[hand]["contact_kept"] = m[hand]["contact_kept"] and touching

        sample()
        if coordinated:
            _lift_together(p, cid, targets, tcp_closed, lift, ik_rng, sample, m)
        else:
            # Each arm on its own object: the lift's waypoints solved from the grasp's configuration.
            rises = np.arange(1, 11) / 10 * lift
            lifts = {hand: _lift_joints(arm, arm.grasp_tcp, rises, arm.q_grasp, ik_rng)
                     for hand, arm in targets.items()}
            for k in range(10):
                for hand, arm in targets.items():
                    _drive(p, cid, arm.robot, lifts[hand][k], 0.0)
                for _ in range(24):
                    p.stepSimulation(physicsClientId=cid)
                sample()

        def rise(body: int | None) -> float:
            return 0.0 if body is None else float(get_object_pose(cid, body)[2, 3] - rest[body][2, 3])

        for hand, arm in targets.items():
            m[hand]["hand_rise_m"] = float(_tcp_position(p, cid, arm)[2] - tcp_closed[hand][2])
            m[hand]["lift_m"] = rise(by_name.get(arm.object))
        # Hold: the hands stay at the top of the lift.
        for step in range(1, int(round(criteria.hold_s / TIME_STEP)) + 1):
            p.stepSimulation(physicsClientId=cid)
            if step % SAMPLE_STEPS == 0:
                sample()
        for hand, arm in targets.items():
            body = by_name.get(arm.object)
            touched = _touching(p, cid, arm.robot, part_names)
            m[hand]["touched_parts"] = sorted(touched)
            m[hand]["contact_held"] = any(t.startswith(f"{arm.object}.") for t in touched)
            m[hand]["held_m"] = rise(body)
            m[hand]["tilt_deg"] = 0.0 if body is None else _tilt_deg(rest[body], get_object_pose(cid, body))
            m[hand]["max_tilt_deg"] = max(m[hand]["max_tilt_deg"], m[hand]["tilt_deg"])
            m[hand]["contact_kept"] = m[hand]["contact_kept"] and m[hand]["contact_held"]
    out = {}
    for hand, d in m.items():
        cause = classify_arm(reached=d["reached"], approach_error_m=d["approach_error_m"],
                             contact_closed=d["contact_closed"], hand_rise_m=d["hand_rise_m"], lift_m=d["lift_m"],
                             held_m=d["held_m"], contact_held=d["contact_held"], tilt_deg=d["tilt_deg"],
                             criteria=criteria)
        out[hand] = ArmOutcome(**d, lifted=cause is None, cause=cause)
    return out
