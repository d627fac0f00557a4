"""Franka Panda arm kinematics in numpy: forward kinematics, Jacobian, batched inverse kinematics.

The planner checks every candidate grasp (and its pre-grasp) against the arm's real kinematics,
not a reach sphere, and must do so for a few hundred candidates per arm in a fraction of a
second and without a simulator. Everything here is vectorised over a batch of poses.

The model (:data:`PANDA_ARM`) is Franka's published modified (Craig) DH table with the joint
limits of Franka's datasheet, the flange 0.107 m along joint 7's axis, the hand turned
-pi/4 about the flange's z, and the TCP 0.1034 m along the hand's z: the pose that
:meth:`dualgrasp.grasps.gripper.PandaHand.tcp_poses` returns for a grasp (same position, same
``quat_xyzw``). It equals pybullet_data's ``franka_panda/panda.urdf`` (links ``panda_link1`` ..
``panda_link7``, ``panda_link8`` = flange, ``panda_hand``): tests/test_kinematics.py finds them
within 3e-7 m / 3e-7 rad, the precision of pybullet's single-precision link data. The URDF's joint
limits are slightly wider than Franka's; we use Franka's, so every solution here is also valid in
the simulator.

Frames: ``robot`` is the arm's own base (``panda_link0``); ``base`` is dualgrasp's base frame
(docs/conventions.md). ``T_base_robot`` places an arm: its mount in the robot description
(:mod:`dualgrasp.robot.description`; for the default rig a pure translation to (0, +-0.28, 0)).

Inverse kinematics (:func:`solve_ik`) is first the closed form of He & Liu (2021) for joints 1-6
given joint 7 (:func:`analytic_ik`), swept over joint 7, the in-limit configuration nearest the seed
kept; then, only where that finds nothing but came near, Levenberg-Marquardt on the 6-D pose error
with the analytic geometric Jacobian, per-target adaptive damping, joint limits handled by projection
with an active set (a joint pushed against its limit is frozen for that step, so the others
do the work instead of the step being cut off), and restarts from random in-limit seeds for
the targets that did not converge. All targets of a batch iterate together.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["FRAME_NAMES", "PANDA_ARM", "IKResult", "PandaArm", "analytic_ik", "analytic_supported", "base_transform",
           "forward", "forward_frames",
           "in_workspace", "jacobian", "joint_path_deviation", "pose_matrices", "reachable_grasps", "reachable_poses",
           "solve_ik"]

log = logging.getLogger(__name__)


def _arr(*values: float) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PandaArm:
    """Kinematic parameters of a Franka Panda with its hand (defaults: Franka's documentation).

    Modified DH (Craig): joint ``i``'s frame is its parent's frame times
    ``RotX(alpha[i]) TransX(a[i]) RotZ(q[i]) TransZ(d[i])``.

    Attributes:
        a, d, alpha: (7,) DH parameters, metres and radians.
        flange: Flange (``panda_link8``) offset along joint 7's z, metres.
        hand_yaw: Rotation of the hand (``panda_hand``) about the flange z, radians.
        tcp_offset: TCP along the hand's z, metres (dualgrasp's TCP, docs/grasps.md).
        q_min, q_max: (7,) joint limits, radians.
        q_nominal: (7,) the first seed of inverse kinematics when none is given, and the
            simulator's home pose: a mid-workspace configuration well inside the limits.
    """

    a: np.ndarray = field(default_factory=lambda: _arr(0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088))
    d: np.ndarray = field(default_factory=lambda: _arr(0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0))
    alpha: np.ndarray = field(default_factory=lambda: _arr(0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2,
                                                           np.pi / 2, np.pi / 2))
    flange: float = 0.107
    hand_yaw: float = -np.pi / 4
    tcp_offset: float = 0.1034
    q_min: np.ndarray = field(default_factory=lambda: _arr(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175,
                                                           -2.8973))
    q_max: np.ndarray = field(default_factory=lambda: _arr(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525,
                                                           2.8973))
    q_nominal: np.ndarray = field(default_factory=lambda: _arr(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785))

    def joint_constants(self) -> np.ndarray:
        """(7, 4, 4) ``RotX(alpha) TransX(a) TransZ(d)`` per joint: the joint's frame is its parent's
        times this times ``RotZ(q)`` (RotZ and TransZ commute, so ``d`` can go before the joint's rotation)."""
        out = np.zeros((7, 4, 4))
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        out[:, 0, 0] = 1.0
        out[:, 0, 3] = self.a
        out[:, 1, 1], out[:, 1, 2], out[:, 1, 3] = ca, -sa, -sa * self.d
        out[:, 2, 1], out[:, 2, 2], out[:, 2, 3] = sa, ca, ca * self.d
        out[:, 3, 3] = 1.0
        return out

    def T_link7_flange(self) -> np.ndarray:
        """(4, 4) the flange (``panda_link8``) in joint 7's frame."""
        T = np.eye(4)
        T[2, 3] = self.flange
        return T

    def T_flange_hand(self) -> np.ndarray:
        """(4, 4) the hand (``panda_hand``) in the flange frame."""
        T = np.eye(4)
        c, s = np.cos(self.hand_yaw), np.sin(self.hand_yaw)
        T[:2, :2] = [[c, -s], [s, c]]
        return T

    def T_hand_tcp(self) -> np.ndarray:
        """(4, 4) dualgrasp's TCP in the hand frame (not pybullet's ``panda_grasptarget``, 0.105 m)."""
        T = np.eye(4)
        T[2, 3] = self.tcp_offset
        return T

    def T_link7_tcp(self) -> np.ndarray:
        """(4, 4) the TCP in joint 7's frame."""
        return self.T_link7_flange() @ self.T_flange_hand() @ self.T_hand_tcp()


#: The Panda of the default rig (pybullet_data's panda.urdf, Franka's limits).
PANDA_ARM = PandaArm()

#: Names of the frames :func:`forward_frames` returns, in order.
FRAME_NAMES = ("link1", "link2", "link3", "link4", "link5", "link6", "link7", "flange", "hand", "tcp")


@dataclass(frozen=True)
class _Consts:
    """Per-model constants, computed once (the model is frozen)."""

    joints: np.ndarray  # (7, 4, 4)
    link7_flange: np.ndarray
    flange_hand: np.ndarray
    hand_tcp: np.ndarray
    link7_tcp: np.ndarray


_CONSTS: dict[int, tuple[PandaArm, _Consts]] = {}


def _consts(model: PandaArm) -> _Consts:
    hit = _CONSTS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    c = _Consts(model.joint_constants(), model.T_link7_flange(), model.T_flange_hand(), model.T_hand_tcp(),
                model.T_link7_tcp())
    _CONSTS[id(model)] = (model, c)  # keeps the model alive, so its id stays unique
    return c


def _joint_frames(q: np.ndarray, c: _Consts) -> list[np.ndarray]:
    """The seven joint frames (each (..., 4, 4)) for joint angles ``q`` (..., 7), robot frame."""
    cq, sq = np.cos(q), np.sin(q)
    frames = []
    T = None
    for i in range(7):
        # parent @ constant, then RotZ(q_i) on the right: only columns 0 and 1 change.
        M = np.broadcast_to(c.joints[i], q.shape[:-1] + (4, 4)) if T is None else T @ c.joints[i]
        ci, si = cq[..., i, None], sq[..., i, None]
        x, y = M[..., :, 0], M[..., :, 1]
        new_x, new_y = ci * x + si * y, ci * y - si * x
        T = M.copy() if T is None else M
        T[..., :, 0] = new_x
        T[..., :, 1] = new_y
        frames.append(T)
    return frames


def forward_frames(q: np.ndarray, model: PandaArm = PANDA_ARM) -> np.ndarray:
    """All frames of the arm for joint angles ``q`` (..., 7): (..., 10, 4, 4) in the robot frame,
    in the order of :data:`FRAME_NAMES` (``link1`` .. ``link7``, ``flange``, ``hand``, ``tcp``)."""
    q = np.asarray(q, dtype=float)
    c = _consts(model)
    frames = _joint_frames(q, c)
    flange = frames[-1] @ c.link7_flange
    hand = flange @ c.flange_hand
    frames += [flange, hand, hand @ c.hand_tcp]
    return np.stack(frames, axis=-3)


def forward(q: np.ndarray, model: PandaArm = PANDA_ARM) -> np.ndarray:
    """TCP poses ``T_robot_tcp`` (..., 4, 4) for joint angles ``q`` (..., 7)."""
    q = np.asarray(q, dtype=float)
    c = _consts(model)
    return _joint_frames(q, c)[-1] @ c.link7_tcp


def _jacobian_from_frames(frames: list[np.ndarray], p: np.ndarray) -> np.ndarray:
    """(..., 6, 7) geometric Jacobian at point ``p`` (..., 3): rows (linear; angular), robot frame.

    A revolute joint turning about axis ``z_i`` through ``o_i`` moves ``p`` at ``z_i x (p - o_i)``
    and turns the hand at ``z_i``."""
    zo = np.stack([T[..., :3, 2:] for T in frames], axis=-1)  # (..., 3, 2, 7): the axes z_i, origins o_i
    z, o = zo[..., 0, :], zo[..., 1, :]  # (..., 3, 7)
    r = p[..., :, None] - o
    # z x r, its three rows at once: (z1 r2 - z2 r1, z2 r0 - z0 r2, z0 r1 - z1 r0)
    lin = z[..., _NEXT, :] * r[..., _AFTER, :] - z[..., _AFTER, :] * r[..., _NEXT, :]
    return np.concatenate([lin, z], axis=-2)


#: Row indices of a cross product's terms: (1, 2, 0) and (2, 0, 1).
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])


def jacobian(q: np.ndarray, model: PandaArm = PANDA_ARM) -> np.ndarray:
    """(..., 6, 7) geometric Jacobian of the TCP for ``q`` (..., 7), robot frame: the TCP's linear
    velocity (rows 0-2) and angular velocity (rows 3-5) per unit joint velocity."""
    q = np.asarray(q, dtype=float)
    c = _consts(model)
    frames = _joint_frames(q, c)
    tcp = frames[-1] @ c.link7_tcp
    return _jacobian_from_frames(frames, tcp[..., :3, 3])


# ------------------------------------------------------------------------------------------------
# Inverse kinematics
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IKResult:
    """Inverse kinematics of N targets.

    Attributes:
        q: (N, 7) joint angles, within the model's limits: the solution where ``success``, else
            the best configuration found (smallest weighted pose error).
        position_error: (N,) TCP position error at ``q``, metres.
        rotation_error: (N,) TCP rotation error at ``q``, radians (angle of the residual rotation).
        success: (N,) both errors within the tolerances.
        attempts: (N,) seeds tried (1 = the first seed converged; 0 = rejected without iterating:
            outside :func:`in_workspace`).
    """

    q: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    success: np.ndarray
    attempts: np.ndarray


def _pose_error(T_target: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(M, 6) error (position; rotation vector) taking ``T`` to ``T_target``, both (M, 4, 4), expressed
    in the robot frame, so that ``e = J dq`` to first order (rotation: ``R_target = exp(e_rot) R``)."""
    ep = T_target[:, :3, 3] - T[:, :3, 3]
    R_err = T_target[:, :3, :3] @ np.swapaxes(T[:, :3, :3], -1, -2)
    return np.concatenate([ep, _log_rotation(R_err)], axis=1)


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """(M, 3) rotation vectors of rotation matrices (M, 3, 3), exact up to an angle of pi.

    Through the quaternion (Shepperd's method: from the largest of w, x, y, z, which is never
    small), so it stays accurate near 0 and near pi; scipy's ``Rotation`` does the same but costs
    several times more per call on small batches, and this runs twice per iteration."""
    m = len(R)
    diag = R[:, _DIAG, _DIAG]  # (M, 3): r00, r11, r22
    tr = diag[:, 0] + diag[:, 1] + diag[:, 2]
    lower, upper = R[:, _LOWER_I, _LOWER_J], R[:, _LOWER_J, _LOWER_I]  # (r21, r02, r10), (r12, r20, r01)
    # The symmetric 4 x 4 matrix whose k-th column is the quaternion (w, x, y, z) times 4 * its
    # k-th component: [[1 + tr, d21, d02, d10], [d21, 1 + 2 r00 - tr, s10, s02], [d02, s10,
    # 1 + 2 r11 - tr, s21], [d10, s02, s21, 1 + 2 r22 - tr]] (d: differences, s: sums of the
    # off-diagonal pairs); the column of the largest of w, x, y, z (never small) is taken.
    K = np.empty((m, 4, 4))
    K[:, 0, 0] = 1.0 + tr
    K[:, 0, 1:] = K[:, 1:, 0] = lower - upper  # d21, d02, d10
    K[:, _OFF_I, _OFF_J] = K[:, _OFF_J, _OFF_I] = lower + upper  # s21 at (2, 3), s02 at (1, 3), s10 at (1, 2)
    K[:, _DIAG + 1, _DIAG + 1] = 1.0 + 2 * diag - tr[:, None]
    k = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    quat = K[np.arange(m), :, k]  # (M, 4): (w, x, y, z), times 4 * the chosen component
    quat *= np.where(quat[:, :1] < 0, -1.0, 1.0)  # w >= 0: the angle in [0, pi]
    v = quat[:, 1:]
    vn = np.sqrt(np.add.reduce(v * v, axis=1))  # = np.linalg.norm(v, axis=1), without its overhead
    angle = 2.0 * np.arctan2(vn, quat[:, 0])
    return v * (angle / np.maximum(vn, 1e-300))[:, None]


#: Index arrays of :func:`_log_rotation`: the diagonal; the lower off-diagonal entries (2, 1), (0, 2),
#: (1, 0) (their transposes the upper ones); where the sums s21, s02, s10 go in its 4 x 4 matrix.
_DIAG = np.array([0, 1, 2])
_LOWER_I, _LOWER_J = np.array([2, 0, 1]), np.array([1, 2, 0])
_OFF_I, _OFF_J = np.array([2, 1, 1]), np.array([3, 3, 2])

_REACH: dict[int, tuple[PandaArm, tuple[float, float]]] = {}


def _wrist_axis_range(model: PandaArm) -> tuple[float, float]:
    """Bounds of the distance from the shoulder (joint 2's origin) to the point where the flange axis
    meets joint 7's frame (``link7``'s origin), over all configurations within the limits, metres.

    The shoulder-to-wrist (joint 5/6 origin) distance depends on joint 4 only (joints 1-3 turn about
    axes through the shoulder), and ``link7``'s origin is ``a[6]`` from the wrist, so the range is
    that of the wrist distance over joint 4's range, widened by ``a[6]`` either way (sampled
    densely, plus a millimetre: a sound bound). For a TCP target, that origin is known exactly (it
    lies ``flange + tcp_offset`` behind the TCP on its z axis), so targets outside need no iterating.
    """
    hit = _REACH.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    q = np.zeros((4001, 7))
    q[:, 3] = np.linspace(model.q_min[3], model.q_max[3], len(q))
    F = forward_frames(q, model)
    d = np.linalg.norm(F[:, 4, :3, 3] - F[:, 1, :3, 3], axis=1)
    out = (max(0.0, float(d.min()) - abs(model.a[6]) - 1e-3), float(d.max()) + abs(model.a[6]) + 1e-3)
    _REACH[id(model)] = (model, out)
    return out


def in_workspace(T_target: np.ndarray, model: PandaArm = PANDA_ARM, margin: float = 0.0) -> np.ndarray:
    """(N,) False for TCP targets (N, 4, 4), robot frame, that no configuration reaches (a necessary
    condition only: True does not mean reachable). ``margin``: metres of slack (a tolerance)."""
    T_target = np.asarray(T_target, dtype=float).reshape(-1, 4, 4)
    lo, hi = _wrist_axis_range(model)
    link7 = T_target[:, :3, 3] - (model.flange + model.tcp_offset) * T_target[:, :3, 2]
    r = np.linalg.norm(link7 - np.array([0.0, 0.0, model.d[0]]), axis=1)
    return (r >= lo - margin) & (r <= hi + margin)


def solve_ik(T_target: np.ndarray, *, rng: np.random.Generator, q_seed: np.ndarray | None = None,
             restarts: int = 8, iterations: int = 40, tol_pos: float = 0.005, tol_rot: float = 0.05,
             rotation_weight: float = 0.3, model: PandaArm = PANDA_ARM, analytic: bool = True,
             q7_samples: int = 32, fallback_restarts: int = 2, refine_seed: bool = False) -> IKResult:
    """Joint angles placing the TCP at each target pose, all targets at once.

    First the closed form (:func:`analytic_ik`, with ``analytic`` and a model it covers): joint 7 swept
    over ``q7_samples`` angles inside its limits, the in-limit configuration nearest the first seed
    (``q_seed``, else the model's nominal pose) kept, checked by forward kinematics. With
    ``refine_seed`` (a seed next to a solution: a pre-grasp from its grasp's solution, the next lift
    waypoint from the last), the numerical solver runs from the seed first and the sweep also samples
    finely around the seed's joint 7, so the solution is the one next to the seed. Then the numerical
    solver below, only for the targets whose sweep found nothing in the limits but came near one (a
    configuration at most 0.5 rad outside the limits, an elbow near straight, whose other branch the
    closed form does not give, or the wrist centre within 3 cm of the elbow's reach): from ``q_seed``
    (when given and not tried yet), the sweep's nearest miss clipped to the limits, then
    ``fallback_restarts`` of the random seeds. Targets the sweep found nowhere near a solution are out
    of reach (``attempts`` 1). ``analytic=False``: the numerical solver alone, from the first seed then
    all ``restarts``.

    The numerical solver: Levenberg-Marquardt on ``|W e|^2`` (``e`` the 6-D pose error, position and
    rotation vector, robot frame; ``W`` = 1 on position, ``rotation_weight`` metres per radian on
    rotation: a radian of wrist error counts like that many metres of TCP error). Each target keeps its
    own damping ``lambda``: an accepted step (smaller error) divides it by 3, a rejected one multiplies
    it by 4, so far from a solution the step is a short gradient step and close to it a Gauss-Newton
    step (quadratic convergence). Joints that sit at a limit and would be pushed through it are frozen
    for that step (active set) and the rest re-solved, then the step is projected onto the limits.

    A target is solved when both errors are within the tolerances; it keeps iterating (a step or two,
    the convergence is quadratic there) until they are 20 times smaller, so solutions are accurate,
    not just inside the tolerance. An attempt ends there, after ``iterations`` iterations, or when it
    stalls: damping above 1e6, or less than 10 % cost decrease over 6 iterations while not yet solved
    (a local minimum: a joint limit, or a target out of reach). Unsolved targets restart from the next
    seed: ``q_seed`` (or the model's nominal pose) first, then configurations drawn uniformly within
    the limits from ``rng``. All seeds are drawn up front, so the result depends only on the inputs and
    the generator's state. Targets that fail :func:`in_workspace` are rejected without iterating.

    Args:
        T_target: (N, 4, 4) TCP target poses in the robot frame (``T_robot_tcp``).
        rng: Source of the restart seeds.
        q_seed: (7,) or (N, 7) first seed; default ``model.q_nominal``. Clipped to the limits.
        restarts: Random seeds tried after the first one, at most.
        iterations: Iterations per attempt, at most.
        tol_pos: Success tolerance on the TCP position, metres.
        tol_rot: Success tolerance on the TCP rotation, radians.
        rotation_weight: Metres per radian weighting the rotation error against the position error.
        model: The arm.
        analytic: The closed form first (when :func:`analytic_supported`); False: numerical only.
        q7_samples: Joint 7 angles of the closed form's sweep.
        fallback_restarts: Random seeds of the numerical fallback after the closed form, at most
            ``restarts``.
        refine_seed: ``q_seed`` lies next to a solution: the numerical solver from it first, and the
            sweep fine around its joint 7.

    Returns:
        :class:`IKResult` with N rows.
    """
    T_target = np.asarray(T_target, dtype=float).reshape(-1, 4, 4)
    n = len(T_target)
    c = _consts(model)
    lo, hi = model.q_min, model.q_max
    seeds = rng.uniform(lo, hi, size=(restarts, n, 7))  # drawn whatever converges: reproducible
    first = model.q_nominal if q_seed is None else np.asarray(q_seed, dtype=float)
    first = np.clip(np.broadcast_to(first, (n, 7)), lo, hi)

    w = np.array([1.0, 1.0, 1.0, rotation_weight, rotation_weight, rotation_weight])
    eye = np.eye(7)
    tol = np.array([tol_pos, tol_rot])
    best_q = first.copy()
    best_cost = np.full(n, np.inf)
    best_err = np.zeros((n, 2))  # position, rotation error of best_q
    success = np.zeros(n, dtype=bool)
    attempts = np.zeros(n, dtype=int)

    def evaluate(q, Tt):
        frames = _joint_frames(q, c)
        T = frames[-1] @ c.link7_tcp
        e = _pose_error(Tt, T) * w
        return frames, T, e, np.einsum("ij,ij->i", e, e)

    def record(idx, q, err, cost):
        """Keep each target's best configuration; return (solved, accurate) masks."""
        # np.linalg.norm(..., axis=1), without its overhead (twice per iteration)
        sq = err * err
        e = np.stack([np.sqrt(np.add.reduce(sq[:, :3], axis=1)),
                      np.sqrt(np.add.reduce(sq[:, 3:], axis=1)) / rotation_weight], 1)
        solved = (e <= tol).all(axis=1)
        # A solved state beats any unsolved one (a lower weighted cost may hide a position error over
        # the tolerance); within each kind the lower cost wins.
        was = success[idx]
        better = (solved & ~was) | ((solved == was) & (cost < best_cost[idx]))
        best_cost[idx[better]], best_q[idx[better]], best_err[idx[better]] = cost[better], q[better], e[better]
        success[idx[solved]] = True
        return solved, (e <= tol / 20).all(axis=1)

    def iterate(todo, starts):
        """Levenberg-Marquardt for the targets ``todo``, from each of ``starts`` ((n, 7) each) in turn
        until solved."""
        for start in starts:
            if len(todo) == 0:
                break
            idx = todo  # batch indices of the targets iterating in this attempt
            q = start[idx].copy()
            attempts[idx] += 1
            Tt = T_target[idx]
            frames, T, err, cost = evaluate(q, Tt)
            J = _jacobian_from_frames(frames, T[:, :3, 3]) * w[:, None]
            lam = np.full(len(idx), 1e-2)
            checkpoint = cost.copy()
            for it in range(iterations + 1):
                solved, accurate = record(idx, q, err, cost)
                if it == iterations:
                    break
                stalled = lam >= 1e6
                if it % 6 == 5:
                    stalled |= ~solved & (cost > 0.9 * checkpoint)
                    checkpoint = cost.copy()
                keep = ~accurate & ~stalled
                if not keep.all():
                    idx, Tt, q, err, cost, J, lam, checkpoint = (x[keep] for x in (idx, Tt, q, err, cost, J, lam,
                                                                                    checkpoint))
                    if len(idx) == 0:
                        break
                # LM step: (J^T J + lambda I) dq = J^T e.
                g = np.einsum("mji,mj->mi", J, err)
                A = np.swapaxes(J, 1, 2) @ J + lam[:, None, None] * eye
                dq = np.linalg.solve(A, g[..., None])[..., 0]
                # Active set: a joint at its limit pushed outwards is frozen (huge diagonal), the rest re-solved.
                blocked = ((q <= lo + 1e-9) & (dq < 0)) | ((q >= hi - 1e-9) & (dq > 0))
                rows = np.flatnonzero(blocked.any(axis=1))
                if len(rows):
                    Ab = A[rows]
                    bi, bj = np.nonzero(blocked[rows])
                    Ab[bi, bj, bj] += 1e9
                    dq[rows] = np.linalg.solve(Ab, g[rows][..., None])[..., 0]
                # At most half a radian per joint and step: the trust region of the linearisation.
                dq *= np.minimum(1.0, 0.5 / np.maximum(np.abs(dq).max(axis=1), 1e-12))[:, None]
                q_new = np.clip(q + dq, lo, hi)
                frames, T_new, err_new, cost_new = evaluate(q_new, Tt)
                acc = cost_new < cost
                if acc.all():  # (most steps: no copies of the accepted rows needed)
                    J = _jacobian_from_frames(frames, T_new[:, :3, 3]) * w[:, None]
                    q, err, cost = q_new, err_new, cost_new
                elif acc.any():
                    J[acc] = _jacobian_from_frames([f[acc] for f in frames], T_new[acc, :3, 3]) * w[:, None]
                    q[acc], err[acc], cost[acc] = q_new[acc], err_new[acc], cost_new[acc]
                lam = np.where(acc, np.maximum(lam / 3.0, 1e-6), lam * 4.0)
            todo = todo[~success[todo]]

    todo = np.flatnonzero(in_workspace(T_target, model, margin=tol_pos))
    if not (analytic and analytic_supported(model)):
        iterate(todo, [first, *seeds])
    else:
        if refine_seed:  # the seed next to a solution: the numerical solver from it first
            iterate(todo, [first])
            todo = todo[~success[todo]]
        hit, q_a, near, q_near = _analytic_nearest(T_target[todo], first[todo], q7_samples, model,
                                                        fine=refine_seed) if len(todo) \
            else (np.zeros(0, bool), np.zeros((0, 7)), np.zeros(0, bool), np.zeros((0, 7)))
        attempts[todo] += 1
        if hit.any():
            sel = todo[hit]
            e = _pose_error(T_target[sel], forward(q_a[hit], model))
            err = np.stack([np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)], 1)
            good = (err <= tol).all(axis=1)  # exact up to rounding: the check guards the closed form
            sel, q_a, err = sel[good], q_a[hit][good], err[good]
            best_q[sel], best_err[sel], success[sel] = q_a, err, True
            best_cost[sel] = 0.0
        # The numerical solver where the closed form may have missed a solution: from the caller's
        # seed if there is one and it has not been tried (a pre-grasp from its grasp's solution: the
        # same branch), from the closed form's nearest miss (clipped to the limits), then a few
        # random seeds only: the sweep has explored the self-motion already.
        fallback = todo[near | (hit & ~success[todo])]
        near_full = first.copy()
        near_full[todo] = q_near
        starts = [first] if q_seed is not None and not refine_seed else []
        iterate(fallback, [*starts, near_full, *seeds[:fallback_restarts]])

    # Targets rejected before iterating: report the first seed's error.
    never = np.flatnonzero(attempts == 0)
    if len(never):
        e = _pose_error(T_target[never], forward(best_q[never], model))
        best_err[never] = np.stack([np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)], 1)
    return IKResult(q=best_q, position_error=best_err[:, 0], rotation_error=best_err[:, 1], success=success,
                    attempts=attempts)


# ------------------------------------------------------------------------------------------------
# Analytic inverse kinematics (He & Liu 2021)
# ------------------------------------------------------------------------------------------------


def analytic_supported(model: PandaArm) -> bool:
    """Whether ``model`` has the Panda's structure that :func:`analytic_ik` assumes: Franka's twists,
    no offsets but ``a[3]``, ``a[4] = -a[3]`` and ``a[6]``, lengths only ``d[0]``, ``d[2]``, ``d[4]``
    (its lengths, flange, hand yaw, TCP and joint limits may differ: they are read from the model)."""
    ref = PANDA_ARM
    return bool(np.allclose(model.alpha, ref.alpha) and np.allclose(model.a[[0, 1, 2, 5]], 0.0)
                and np.isclose(model.a[4], -model.a[3]) and np.allclose(model.d[[1, 3, 5, 6]], 0.0)
                and model.a[3] > 0 and model.d[2] > 0 and model.d[4] > 0)


def _joint6(T_target: np.ndarray, q7: np.ndarray, model: PandaArm) -> tuple[np.ndarray, np.ndarray]:
    """Joint 6's x axis and origin (both (N, K, 3), robot frame) for TCP poses (N, 4, 4) and joint 7
    angles (N, K): joint 7's frame is the TCP's turned back by the hand yaw, ``flange + tcp_offset``
    behind it, and x6 is its x turned by -q7 (RotZ(q7) follows RotX(alpha7), which keeps x); the
    origin lies ``a[6]`` back along x6."""
    R = T_target[:, None, :3, :3]  # (N, 1, 3, 3)
    p7 = T_target[:, None, :3, 3] - (model.flange + model.tcp_offset) * R[..., 2]
    phi = -model.hand_yaw - q7  # (N, K)
    x6 = R[..., 0] * np.cos(phi)[..., None] + R[..., 1] * np.sin(phi)[..., None]
    return x6, p7 - model.a[6] * x6


def analytic_ik(T_target: np.ndarray, q7: np.ndarray, model: PandaArm = PANDA_ARM) -> np.ndarray:
    """All arm configurations placing the TCP at each target with joint 7 at each given angle.

    The closed form of He & Liu (2021, "Analytical Inverse Kinematics for Franka Emika Panda - a
    Geometrical Solver for 7-DOF Manipulators with Unconventional Design"), vectorised. With ``q7``
    fixed the TCP pose gives joint 6's frame (its origin ``a[6]`` off the flange axis, ``flange +
    tcp_offset`` behind the TCP); the shoulder (joint 2's origin) to that origin distance gives
    joint 4 (the elbow triangle has fixed sides ``sqrt(a4^2 + d3^2)`` and ``sqrt(a4^2 + d5^2)``);
    joint 6 from the direction of the shoulder in joint 6's frame (two branches); joints 1 and 2
    from the direction of joint 3's axis (two branches: the shoulder flipped), joint 3 and joint 5
    from the elbow's frame. Up to 4 configurations per (target, q7).

    Args:
        T_target: (N, 4, 4) TCP poses, robot frame.
        q7: (K,) joint 7 angles tried for every target, or (N, K) per target.
        model: The arm (:func:`analytic_supported` must hold).

    Returns:
        (N, K, 4, 7) configurations, NaN where a branch has none (out of reach, a singular shoulder);
        joint limits are not applied (callers test them).
    """
    T_target = np.asarray(T_target, dtype=float).reshape(-1, 4, 4)
    n = len(T_target)
    q7 = np.broadcast_to(np.asarray(q7, dtype=float), (n, np.shape(q7)[-1]))
    k = q7.shape[1]
    d1, d3, d5, a4, a7 = model.d[0], model.d[2], model.d[4], model.a[3], model.a[6]
    ll24, ll46 = a4 * a4 + d3 * d3, a4 * a4 + d5 * d5
    l24, l46 = np.sqrt(ll24), np.sqrt(ll46)
    th_h46, th_342, th_46h = np.arctan2(d5, a4), np.arctan2(d3, a4), np.arctan2(a4, d5)
    z_ee = T_target[:, None, :3, 2]
    x6, p6 = _joint6(T_target, q7, model)
    v26 = p6 - np.array([0.0, 0.0, d1])
    ll26 = np.einsum("nki,nki->nk", v26, v26)
    l26 = np.sqrt(ll26)
    with np.errstate(invalid="ignore", divide="ignore"):
        reach = (l26 <= l24 + l46) & (l26 >= abs(l24 - l46))
        th246 = np.arccos(np.clip((ll24 + ll46 - ll26) / (2 * l24 * l46), -1.0, 1.0))
        q4 = th246 + th_h46 + th_342 - 2 * np.pi
        th462 = np.arccos(np.clip((ll26 + ll46 - ll24) / (2 * l26 * l46), -1.0, 1.0))
        th26h = th_46h + th462
        d26 = -l26 * np.cos(th26h)
        # Joint 6's frame: x6; y6 = -z of joint 7 (= the TCP's z); z6 = z_ee x x6.
        z6 = np.cross(np.broadcast_to(z_ee, x6.shape), x6)
        y6 = -np.broadcast_to(z_ee, x6.shape)
        R6 = np.stack([x6, y6, z6], axis=-1)  # (N, K, 3, 3)
        v62 = np.einsum("nkji,nkj->nki", R6, -v26)  # the shoulder seen from joint 6
        phi6 = np.arctan2(v62[..., 1], v62[..., 0])
        rho = np.hypot(v62[..., 0], v62[..., 1])
        s = d26 / rho
        reach &= (np.abs(s) <= 1.0) & (rho > 1e-10)
        th6 = np.arcsin(np.clip(s, -1.0, 1.0))
        q6 = np.stack([np.pi - th6 - phi6, th6 - phi6], axis=-1)  # (N, K, 2)
        lo6, hi6 = model.q_min[5], model.q_max[5]
        q6 = np.where(q6 <= lo6, q6 + 2 * np.pi, np.where(q6 >= hi6, q6 - 2 * np.pi, q6))
        th_p26 = 3 * np.pi / 2 - th462 - th246 - th_342
        th_p = np.pi - th_p26 - th26h
        lp6 = l26 * np.sin(th_p26) / np.sin(th_p)  # (N, K)
        c6, s6 = np.cos(q6), np.sin(q6)
        # z5 = R6 (sin q6, cos q6, 0); the point P on joint 3's axis (the line through the shoulder).
        z5 = R6[..., None, :, 0] * s6[..., None] + R6[..., None, :, 1] * c6[..., None]  # (N, K, 2, 3)
        v2p = p6[..., None, :] - lp6[..., None, None] * z5 - np.array([0.0, 0.0, d1])
        l2p = np.linalg.norm(v2p, axis=-1)
        z3 = v2p / l2p[..., None]
        reach = reach[..., None] & (np.abs(z3[..., 2]) <= 0.999)  # joint 1 undefined on the vertical
        q1a = np.arctan2(v2p[..., 1], v2p[..., 0])
        q2a = np.arccos(np.clip(z3[..., 2], -1.0, 1.0))
        q1 = np.stack([q1a, np.where(q1a < 0, q1a + np.pi, q1a - np.pi)], axis=-1)  # (N, K, 2, 2)
        q2 = np.stack([q2a, -q2a], axis=-1)
        y3 = -np.cross(np.broadcast_to(v26[..., None, :], v2p.shape), v2p)
        y3 /= np.linalg.norm(y3, axis=-1, keepdims=True)
        x3 = np.cross(y3, z3)
        # Joint 3: x3 in joint 2's frame, R2 = RotZ(q1) [[c2, -s2, 0], [0, 0, 1], [-s2, -c2, 0]].
        c1, s1, c2, s2 = np.cos(q1), np.sin(q1), np.cos(q2), np.sin(q2)
        x3x, x3y, x3z = (x3[..., i, None] for i in range(3))
        u = c1 * x3x + s1 * x3y  # x3 in joint 1's frame: (u, w, x3z); in joint 2's: (c2 u - s2 x3z, ., w)
        w = c1 * x3y - s1 * x3x
        q3 = np.arctan2(w, c2 * u - s2 * x3z)
        # Joint 5: the elbow's point H seen from joint 5's frame, R5 = R6 R56^T.
        vh4 = d3 * z3 + a4 * x3 + d5 * z5 + np.array([0.0, 0.0, d1]) - p6[..., None, :]  # (N, K, 2, 3)
        R56t = np.zeros(q6.shape + (3, 3))
        R56t[..., 0, 0], R56t[..., 0, 2], R56t[..., 1, 0] = c6, s6, -s6
        R56t[..., 1, 2], R56t[..., 2, 1] = c6, -1.0
        R5 = np.einsum("nkij,nkqjl->nkqil", R6, R56t)
        v5 = np.einsum("nkqji,nkqj->nkqi", R5, vh4)
        q5 = -np.arctan2(v5[..., 1], v5[..., 0])
    out = np.empty((n, k, 2, 2, 7))
    out[..., 0], out[..., 1], out[..., 2] = q1, q2, q3
    out[..., 3] = q4[..., None, None]
    out[..., 4] = q5[..., None]
    out[..., 5] = q6[..., None]
    out[..., 6] = q7[:, :, None, None]
    out[~reach] = np.nan
    return out.reshape(n, k, 4, 7)


def _analytic_nearest(T_target: np.ndarray, q_ref: np.ndarray, samples: int, model: PandaArm, *,
                      fine: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each target (M, 4, 4), the in-limit closed-form configuration nearest ``q_ref`` (M, 7).

    Joint 7 sweeps ``samples`` angles evenly over its range (the self-motion of the redundant arm),
    once per distinct pose (a batch may hold a pose several times with different seeds: a grasp's
    other configurations). Nearest: the smallest squared joint distance. With ``fine`` (a seed next
    to a solution, e.g. a pre-grasp from its grasp's: the configuration next to it is wanted, not
    one of a 0.17 rad grid), also the reference's own joint 7 and 8 angles around it, a spacing
    either way (where the joint limits leave a narrow window), then twice 8 angles a quarter of the
    last spacing apart around the nearest so far.

    Returns ``(hit, q, near, q_near)``: ``hit`` (M,) an in-limit configuration found, ``q`` (M, 7) it
    (``q_ref`` where none); ``near`` (M,) none found but the numerical solver may find one (see
    below), ``q_near`` (M, 7) its start: the configuration least outside the limits, clipped."""
    lo, hi = model.q_min, model.q_max
    m = len(T_target)
    grid = np.linspace(lo[6], hi[6], samples + 2)[1:-1]  # not on the limits themselves
    step = grid[1] - grid[0] if samples > 1 else hi[6] - lo[6]
    uniq, inv = np.unique(T_target.reshape(m, 16), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    T_u = uniq.reshape(-1, 4, 4)
    cand = analytic_ik(T_u, grid[None], model).reshape(len(T_u), -1, 7)[inv]  # (M, 4 K, 7)
    if fine:
        # The reference's own wrist angle, and around it.
        local = np.clip(q_ref[:, 6:7] + step * np.r_[0.0, _FINE], lo[6], hi[6])
        cand = np.concatenate([cand, analytic_ik(T_target, local, model).reshape(m, -1, 7)], axis=1)
    dist, q = _nearest(cand, q_ref, model)
    hit = np.isfinite(dist)
    sel = np.flatnonzero(hit)
    for _ in range(2 if fine and len(sel) else 0):
        around = np.clip(q[sel, 6:7] + step * _FINE, lo[6], hi[6])  # (S, 8)
        d2, q2 = _nearest(analytic_ik(T_target[sel], around, model).reshape(len(sel), -1, 7), q_ref[sel], model)
        better = d2 < dist[sel]
        dist[sel[better]], q[sel[better]] = d2[better], q2[better]
        step *= 0.25
    # Where the sweep may have missed a solution: a configuration just outside the limits (an
    # in-limit one may lie between two joint 7 samples), or an elbow close to straight (the
    # closed form has the elbow bent one way only: the other way, q4 above -0.47, is the
    # numerical solver's).
    rows = np.arange(m)
    with np.errstate(invalid="ignore"):
        over = np.nan_to_num(np.maximum(lo - cand, cand - hi).max(axis=2), nan=np.inf)  # (M, C)
        near = (over <= _NEAR_LIMITS).any(axis=1)
        near |= (cand[..., 3] > _STRAIGHT_ELBOW).any(axis=1)
    least = np.argmin(over, axis=1)
    q_near = np.where(np.isfinite(over[rows, least])[:, None], np.clip(cand[rows, least], lo, hi), q_ref)
    # Or the wrist centre, for some sample, within a few centimetres of the elbow's reach (the
    # target may be in reach only for joint 7 between two samples, or just out of reach but
    # within the tolerances): the closed form has nothing there, the numerical solver may.
    _, p6 = _joint6(T_u, grid[None], model)
    l26 = np.linalg.norm(p6 - np.array([0.0, 0.0, model.d[0]]), axis=2)
    l24, l46 = np.hypot(model.a[3], model.d[2]), np.hypot(model.a[3], model.d[4])
    near |= ((l26 > l24 + l46 - _NEAR_REACH) | (l26 < abs(l24 - l46) + _NEAR_REACH)).any(axis=1)[inv]
    return hit, q, near & ~hit, q_near


#: Joint 7 offsets of a refinement pass of :func:`_analytic_nearest`, in units of the last spacing.
_FINE = np.array([-1.0, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0])


def _nearest(cand: np.ndarray, q_ref: np.ndarray, model: PandaArm) -> tuple[np.ndarray, np.ndarray]:
    """Of the configurations ``cand`` (M, C, 7) (NaN: none), per row the in-limit one nearest
    ``q_ref`` (M, 7): ``(squared distance (M,), inf where none; q (M, 7), q_ref where none)``."""
    with np.errstate(invalid="ignore"):
        inside = ((cand >= model.q_min) & (cand <= model.q_max)).all(axis=2)  # NaN rows fail
    diff = np.where(inside[..., None], cand - q_ref[:, None], 0.0)
    d = np.where(inside, np.einsum("mcj,mcj->mc", diff, diff), np.inf)
    best = np.argmin(d, axis=1)
    rows = np.arange(len(d))
    dist = d[rows, best]
    return dist, np.where(np.isfinite(dist)[:, None], cand[rows, best], q_ref)


#: Metres from the elbow's reach (its longest and shortest shoulder-to-wrist distance) within
#: which a closed-form miss is handed to the numerical solver.
_NEAR_REACH = 0.03
#: Radians outside the joint limits within which a closed-form miss is handed to the numerical solver.
_NEAR_LIMITS = 0.5
#: Elbow angle (joint 4, rad) above which the other elbow branch may exist (He & Liu's has the
#: elbow triangle's angle under pi: joint 4 below -0.47 rad), with a margin.
_STRAIGHT_ELBOW = -0.9


# ------------------------------------------------------------------------------------------------
# Planner helpers
# ------------------------------------------------------------------------------------------------


def base_transform(position: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """``T_base_robot`` (4, 4) of an arm whose base sits at ``position`` (3,) of the base frame, turned
    ``yaw`` radians about z (0 for the default rig: both URDFs are loaded unrotated)."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = position
    return T


def pose_matrices(positions: np.ndarray, quats_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses from positions (N, 3) and ``quat_xyzw`` (N, 4)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    T = np.tile(np.eye(4), (len(positions), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(np.asarray(quats_xyzw, dtype=float).reshape(-1, 4)).as_matrix()
    T[:, :3, 3] = positions
    return T


def _to_robot(T_base_tcp: np.ndarray, T_base_robot: np.ndarray) -> np.ndarray:
    return np.linalg.inv(np.asarray(T_base_robot, dtype=float)) @ np.asarray(T_base_tcp, dtype=float).reshape(-1, 4, 4)


def reachable_poses(T_base_tcp: np.ndarray, T_base_robot: np.ndarray, *, rng: np.random.Generator,
                    q_seed: np.ndarray | None = None, model: PandaArm = PANDA_ARM, **ik) -> np.ndarray:
    """(N,) True where the arm at ``T_base_robot`` (4, 4) reaches the TCP pose ``T_base_tcp`` (N, 4, 4)
    (base frame) within the tolerances of :func:`solve_ik` (``**ik``: its options)."""
    return solve_ik(_to_robot(T_base_tcp, T_base_robot), rng=rng, q_seed=q_seed, model=model, **ik).success


def reachable_grasps(positions: np.ndarray, quats_xyzw: np.ndarray, pre_positions: np.ndarray,
                     T_base_robot: np.ndarray, rng: np.random.Generator, *, model: PandaArm = PANDA_ARM,
                     **ik) -> tuple[np.ndarray, IKResult, IKResult]:
    """Which grasps this arm can take: the TCP pose and the pre-grasp (same orientation) both solve.

    The grasp is solved first; each pre-grasp is then seeded with its grasp's solution
    (``refine_seed``: the numerical solver from it, then the configuration of the closed form
    nearest it), so the two lie on the same branch of the arm (the approach between them is short
    and straight), and falls back to random seeds only when that fails. Pre-grasps of unreachable grasps are not solved.

    Args:
        positions: (N, 3) Panda TCP positions, base frame (``PandaHand.tcp_poses``).
        quats_xyzw: (N, 4) their orientations.
        pre_positions: (N, 3) pre-grasp TCP positions, base frame.
        T_base_robot: (4, 4) the arm's base (:func:`base_transform`).
        rng: Source of the restart seeds.
        **ik: Options of :func:`solve_ik` (tolerances, restarts, iterations).

    Returns:
        ``(ok, grasp, pre)``: ``ok`` (N,) bool; the :class:`IKResult` of the grasps (N rows) and of
        the pre-grasps (N rows; rows of unreachable grasps hold the grasp's result, ``success`` False).
    """
    T_grasp = _to_robot(pose_matrices(positions, quats_xyzw), T_base_robot)
    T_pre = T_grasp.copy()
    T_pre[:, :3, 3] = _to_robot(pose_matrices(pre_positions, quats_xyzw), T_base_robot)[:, :3, 3]
    # The numerical solver's one attempt from the rest pose first (refine_seed), the closed form for
    # the rest: most grasps keep the configuration they had before the closed form (fewer plans
    # change: bench --execute seeds 0-9, 40 of 90 plans with other joints against 87 without it).
    grasp = solve_ik(T_grasp, rng=rng, model=model, **{"refine_seed": True, **ik})
    sel = np.flatnonzero(grasp.success)
    pre_q, pre_p, pre_r = grasp.q.copy(), grasp.position_error.copy(), grasp.rotation_error.copy()
    pre_ok = np.zeros(len(T_grasp), dtype=bool)
    pre_att = np.zeros(len(T_grasp), dtype=int)
    if len(sel):
        sub = solve_ik(T_pre[sel], rng=rng, q_seed=grasp.q[sel], model=model, **{"refine_seed": True, **ik})
        pre_q[sel], pre_p[sel], pre_r[sel] = sub.q, sub.position_error, sub.rotation_error
        pre_ok[sel], pre_att[sel] = sub.success, sub.attempts
    pre = IKResult(q=pre_q, position_error=pre_p, rotation_error=pre_r, success=pre_ok, attempts=pre_att)
    return grasp.success & pre_ok, grasp, pre


def joint_path_deviation(q_from: np.ndarray, q_to: np.ndarray, points_tcp: np.ndarray, *, steps: int = 10,
                         model: PandaArm = PANDA_ARM) -> float:
    """How far the joint-space line from ``q_from`` to ``q_to`` (7,) strays from the Cartesian one.

    At ``steps`` points of the joint interpolation ``q_from + t (q_to - q_from)``, the TCP frame is
    compared with the straight-line frame: its origin moved linearly from the end poses' origins,
    its orientation the end pose's. Returns the largest distance, metres, between where the two
    put any of ``points_tcp`` (K, 3) (e.g. the corners of the hand's boxes, in the TCP frame).
    """
    t = np.linspace(0.0, 1.0, steps + 1)[:, None]
    q = np.asarray(q_from, dtype=float) + t * (np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    T = forward(q, model)                                         # (S, 4, 4)
    origin = T[0, :3, 3] + t * (T[-1, :3, 3] - T[0, :3, 3])        # the straight line
    pts = np.asarray(points_tcp, dtype=float).reshape(-1, 3)
    actual = np.einsum("sij,kj->ski", T[:, :3, :3], pts) + T[:, None, :3, 3]
    ideal = (pts @ T[-1, :3, :3].T)[None] + origin[:, None]
    return float(np.linalg.norm(actual - ideal, axis=-1).max())
