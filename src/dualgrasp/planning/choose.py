"""Choosing the final grasps: region filtering, reachability, parallel and coordinated choice.

All functions are plain: candidate grasps and regions in, indices or poses out.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.grasps.objects import nearest_held_point

__all__ = ["ChoiceConfig", "ArmModel", "ARMS", "ArmReach", "in_region", "reachable", "choose_single",
           "choose_pair", "clear_of", "fold_wrist", "pregrasp"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ArmModel:
    """A Panda's base and its reach (a quick bound; :class:`ArmReach` then solves the inverse
    kinematics of what passes it).

    Attributes:
        name: ``left`` or ``right``.
        base: (3,) base position in the base frame (the arm's base is not rotated).
        shoulder_height: Height of joint 2 above the base, metres (0.333 for the Panda).
        reach: Largest shoulder-to-TCP distance accepted, metres (the Panda's is 0.855;
            the margin keeps the wrist out of its singular stretched pose).
    """

    name: str
    base: np.ndarray
    shoulder_height: float = 0.333
    reach: float = 0.80

    @property
    def T_base_robot(self) -> np.ndarray:
        """(4, 4) pose of the arm's base in the base frame."""
        from dualgrasp.planning.kinematics import base_transform

        return base_transform(self.base)


#: The two arms of the default rig (docs/simulation.md): left at +y, right at -y.
ARMS = {"left": ArmModel("left", np.array([0.0, 0.28, 0.0])), "right": ArmModel("right", np.array([0.0, -0.28, 0.0]))}


@dataclass(frozen=True)
class ChoiceConfig:
    """Options of the final choice.

    Attributes:
        region_margin: A grasp is in a region if its contact centre is this close (metres)
            to the region's points, plus half its opening (the fingers straddle the part).
        min_hand_distance: Coordinated mode: the two contact centres at least this far apart.
        hand_clearance: Coordinated mode: the two hands' key points (fingertips, palm,
            wrist) at least this far apart, so the grippers do not collide.
        max_approach_up: Reject approaches whose z component exceeds this (from below the table).
        pregrasp_distance: The pre-grasp TCP is this far back along the approach, metres.
        max_back_approach: Reject approaches pointing back towards the arm's base more than
            this (cosine of the horizontal direction): a Panda cannot reach around.
    """

    region_margin: float = 0.01
    min_hand_distance: float = 0.10
    hand_clearance: float = 0.06
    max_approach_up: float = 0.2
    pregrasp_distance: float = 0.10
    max_back_approach: float = 0.5


def in_region(grasps: GraspSet, region: np.ndarray, margin: float, hand: PandaHand = PANDA) -> np.ndarray:
    """(N,) True for grasps that hold the region: what they hold (see
    :func:`~dualgrasp.grasps.objects.nearest_held_point`) is within ``margin`` + half their opening of it."""
    if len(grasps) == 0 or len(region) == 0:
        return np.zeros(len(grasps), dtype=bool)
    d, _ = nearest_held_point(grasps, cKDTree(region), hand)
    return d <= margin + grasps.widths / 2


def reachable(grasps: GraspSet, arm: ArmModel, config: ChoiceConfig, hand: PandaHand = PANDA) -> np.ndarray:
    """(N,) True for grasps this arm can take: within reach of its shoulder, not from below,
    not approached back towards its own base."""
    if len(grasps) == 0:
        return np.zeros(0, dtype=bool)
    tcp, _ = hand.tcp_poses(grasps)
    shoulder = arm.base + np.array([0.0, 0.0, arm.shoulder_height])
    pre = tcp - config.pregrasp_distance * grasps.approaches
    ok = (np.linalg.norm(tcp - shoulder, axis=1) <= arm.reach) & (np.linalg.norm(pre - shoulder, axis=1) <= arm.reach)
    a = grasps.approaches
    ok &= a[:, 2] <= config.max_approach_up
    out = tcp[:, :2] - arm.base[:2]
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
    ah = a[:, :2] / np.maximum(np.linalg.norm(a[:, :2], axis=1, keepdims=True), 1e-9)
    horizontal = np.linalg.norm(a[:, :2], axis=1) > 0.3
    ok &= ~(horizontal & (np.einsum("ij,ij->i", ah, out) < -config.max_back_approach))
    return ok


def choose_single(grasps: GraspSet, mask: np.ndarray) -> int | None:
    """Index of the best-scoring grasp among ``mask``, or None."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return None
    return int(idx[np.argmax(grasps.scores[idx])])


def _key_points(grasps: GraspSet, hand: PandaHand) -> np.ndarray:
    """(N, 5, 3): both fingertips, the flange, and two points along the wrist."""
    tips = grasps.fingertip_centers
    half = grasps.widths[:, None] / 2
    b, a = grasps.closings, grasps.approaches
    flange = hand.flange_positions(grasps)
    return np.stack([tips + half * b, tips - half * b, flange, flange - 0.06 * a, flange - 0.12 * a], axis=1)


def choose_pair(grasps: GraspSet, left_mask: np.ndarray, right_mask: np.ndarray, config: ChoiceConfig,
                hand: PandaHand = PANDA, max_candidates: int = 200) -> tuple[int, int] | None:
    """Coordinated mode: the (left, right) pair maximising the summed score with the contact
    centres at least ``min_hand_distance`` apart and the hands clear of each other."""
    li, ri = np.flatnonzero(left_mask), np.flatnonzero(right_mask)
    if len(li) == 0 or len(ri) == 0:
        return None
    li = li[np.argsort(-grasps.scores[li])][:max_candidates]
    ri = ri[np.argsort(-grasps.scores[ri])][:max_candidates]
    cl = hand.contact_centers(grasps[li])
    cr = hand.contact_centers(grasps[ri])
    apart = np.linalg.norm(cl[:, None] - cr[None], axis=-1) > config.min_hand_distance
    kl, kr = _key_points(grasps[li], hand), _key_points(grasps[ri], hand)
    gap = np.linalg.norm(kl[:, None, :, None] - kr[None, :, None, :], axis=-1).min(axis=(2, 3))
    ok = apart & (gap > config.hand_clearance)
    if not ok.any():
        return None
    total = grasps.scores[li][:, None] + grasps.scores[ri][None]
    total = np.where(ok, total, -np.inf)
    a, b = np.unravel_index(int(np.argmax(total)), total.shape)
    return int(li[a]), int(ri[b])


def clear_of(grasps: GraspSet, index: int, config: ChoiceConfig, hand: PandaHand = PANDA) -> np.ndarray:
    """(N,) True for grasps another hand can take while grasp ``index`` is held: contact centres
    more than ``min_hand_distance`` apart and the hands' key points ``hand_clearance`` clear."""
    if len(grasps) == 0:
        return np.zeros(0, dtype=bool)
    c = hand.contact_centers(grasps)
    apart = np.linalg.norm(c - c[index], axis=1) > config.min_hand_distance
    k = _key_points(grasps, hand)
    gap = np.linalg.norm(k[:, :, None] - k[index][None, None], axis=-1).min(axis=(1, 2))
    return apart & (gap > config.hand_clearance)


def fold_wrist(rotation_hand: np.ndarray, arm: ArmModel, tcp: np.ndarray) -> np.ndarray:
    """The hand rotation, or the same grasp turned 180 deg about the approach (fingers swapped),
    whichever keeps the hand's x axis pointing away from the arm's base: within about 90 deg of
    the wrist's middle position, far from the Panda's joint-7 limits (+-2.9 rad)."""
    out = tcp[:2] - arm.base[:2]
    if rotation_hand[:2, 0] @ out < 0:
        return rotation_hand @ np.diag([-1.0, -1.0, 1.0])
    return rotation_hand


def pregrasp(tcp: np.ndarray, approach: np.ndarray, distance: float) -> np.ndarray:
    """The pre-grasp TCP position: ``distance`` back along the approach."""
    return tcp - distance * approach


class ArmReach:
    """Which candidate grasps one arm can take, by inverse kinematics (Franka's joint limits).

    A grasp is reachable when its TCP pose and its pre-grasp (same orientation, the pre-grasp
    distance back along the approach) both solve (:func:`dualgrasp.planning.kinematics.reachable_grasps`).
    Each grasp is tried with the wrist folded (:func:`fold_wrist`) and, when that fails, turned
    180 deg about the approach (the same grasp with the fingers swapped). Results are memoised
    by candidate index: the planner only ever appends candidates, so indices stay valid within
    one plan; make one per arm and plan.
    """

    def __init__(self, arm: ArmModel, config: ChoiceConfig, rng: np.random.Generator, hand: PandaHand = PANDA):
        self.arm, self.config, self.hand, self._rng = arm, config, hand, rng
        self._ok: dict[int, bool] = {}
        self._solution: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def filter(self, grasps: GraspSet, mask: np.ndarray) -> np.ndarray:
        """``mask`` (N,) with the grasps this arm cannot reach removed."""
        idx = np.flatnonzero(mask)
        new = np.array([i for i in idx if int(i) not in self._ok], dtype=np.int64)
        if len(new):
            self._solve(grasps, new)
        out = np.zeros(len(grasps), dtype=bool)
        out[[i for i in idx if self._ok[int(i)]]] = True
        return out

    def solution(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(R_hand (3, 3), q_grasp (7,), q_pregrasp (7,))`` of a reachable grasp."""
        return self._solution[int(index)]

    def _solve(self, grasps: GraspSet, idx: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        from dualgrasp.planning.kinematics import reachable_grasps

        g = grasps[idx]
        tcp, _ = self.hand.tcp_poses(g)
        pre = pregrasp(tcp, g.approaches, self.config.pregrasp_distance)
        rotations = self.hand.hand_rotations(g)
        folded = np.stack([fold_wrist(R, self.arm, p) for R, p in zip(rotations, tcp)])
        pending = np.arange(len(idx))
        # The folded wrist first (far from joint 7's limits), then the fingers swapped.
        for R in (folded, folded @ np.diag([-1.0, -1.0, 1.0])):
            if not len(pending):
                break
            ok, res_g, res_p = reachable_grasps(tcp[pending], Rotation.from_matrix(R[pending]).as_quat(),
                                                pre[pending], self.arm.T_base_robot, self._rng)
            for k, j in enumerate(pending):
                if ok[k]:
                    self._ok[int(idx[j])] = True
                    self._solution[int(idx[j])] = (R[j], res_g.q[k], res_p.q[k])
            pending = pending[~ok]
        for j in pending:
            self._ok[int(idx[j])] = False
