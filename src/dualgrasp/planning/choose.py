"""Choosing the final grasps: region filtering, reachability, parallel and coordinated choice.

All functions are plain: candidate grasps and regions in, indices or poses out.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.grasps.approach import ApproachPaths
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.grasps.objects import nearest_held_point
from dualgrasp.robot.description import Arm

__all__ = ["ChoiceConfig", "ArmReach", "PairSearch", "in_region", "reachable", "choose_single",
           "choose_pair", "pair_search", "clear_of", "fold_wrist", "pregrasp"]

log = logging.getLogger(__name__)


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
        pregrasp_distance: The pre-grasp TCP is this far back along the approach, metres, without an
            approach check (``PlanConfig.approach`` None; with one, its ``distance``, and the quick
            reach bound of :func:`reachable`).
        max_back_approach: Reject approaches pointing back towards the arm's base more than
            this (cosine of the horizontal direction): a Panda cannot reach around.
        arm_clearance: The two arms, at their grasps and at their pre-grasps, keep their
            links (collision meshes, fingers included) at least this far apart, metres
            (:class:`dualgrasp.robot.collision.ArmPairChecker`).
    """

    region_margin: float = 0.01
    min_hand_distance: float = 0.10
    hand_clearance: float = 0.06
    max_approach_up: float = 0.2
    pregrasp_distance: float = 0.10
    max_back_approach: float = 0.5
    arm_clearance: float = 0.01


def in_region(grasps: GraspSet, region: np.ndarray, margin: float, hand: PandaHand = PANDA) -> np.ndarray:
    """(N,) True for grasps that hold the region: what they hold (see
    :func:`~dualgrasp.grasps.objects.nearest_held_point`) is within ``margin`` + half their opening of it."""
    if len(grasps) == 0 or len(region) == 0:
        return np.zeros(len(grasps), dtype=bool)
    d, _ = nearest_held_point(grasps, cKDTree(region), hand)
    return d <= margin + grasps.widths / 2


def reachable(grasps: GraspSet, arm: Arm, config: ChoiceConfig, hand: PandaHand = PANDA) -> np.ndarray:
    """(N,) True for grasps this arm can take: within reach of its shoulder, not from below,
    not approached back towards its own base (a quick test; :class:`ArmReach` then solves the IK)."""
    if len(grasps) == 0:
        return np.zeros(0, dtype=bool)
    tcp, _ = hand.tcp_poses(grasps)
    shoulder = arm.shoulder
    pre = tcp - config.pregrasp_distance * grasps.approaches
    ok = (np.linalg.norm(tcp - shoulder, axis=1) <= arm.reach) & (np.linalg.norm(pre - shoulder, axis=1) <= arm.reach)
    a = grasps.approaches
    ok &= a[:, 2] <= config.max_approach_up
    out = tcp[:, :2] - arm.position[:2]
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
    ah = a[:, :2] / np.maximum(np.linalg.norm(a[:, :2], axis=1, keepdims=True), 1e-9)
    horizontal = np.linalg.norm(a[:, :2], axis=1) > 0.3
    ok &= ~(horizontal & (np.einsum("ij,ij->i", ah, out) < -config.max_back_approach))
    return ok


def choose_single(grasps: GraspSet, mask: np.ndarray, *, scores: np.ndarray | None = None) -> int | None:
    """Index of the best-scoring grasp among ``mask``, or None; ``scores`` (N,) rank instead of the
    grasps' own (e.g. :func:`dualgrasp.grasps.load.load_scores`)."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return None
    s = grasps.scores if scores is None else np.asarray(scores)
    return int(idx[np.argmax(s[idx])])


def _key_points(grasps: GraspSet, hand: PandaHand) -> np.ndarray:
    """(N, 5, 3): both fingertips, the flange, and two points along the wrist."""
    tips = grasps.fingertip_centers
    half = grasps.widths[:, None] / 2
    b, a = grasps.closings, grasps.approaches
    flange = hand.flange_positions(grasps)
    return np.stack([tips + half * b, tips - half * b, flange, flange - 0.06 * a, flange - 0.12 * a], axis=1)


def _pair_table(grasps: GraspSet, left_mask: np.ndarray, right_mask: np.ndarray, config: ChoiceConfig,
                hand: PandaHand, max_candidates: int, s: np.ndarray):
    """The pairs :func:`choose_pair` ranks: the hands' best ``max_candidates`` grasps by ``s``
    (indices ``li`` (L,), ``ri`` (R,)), their contact-centre distances (L, R), and which pairs
    are far enough apart (L, R) and, of those, have the hands clear of each other (L, R)."""
    li, ri = np.flatnonzero(left_mask), np.flatnonzero(right_mask)
    li = li[np.argsort(-s[li])][:max_candidates]
    ri = ri[np.argsort(-s[ri])][:max_candidates]
    if len(li) == 0 or len(ri) == 0:
        empty = np.zeros((len(li), len(ri)))
        return li, ri, empty, empty.astype(bool), empty.astype(bool)
    cl = hand.contact_centers(grasps[li])
    cr = hand.contact_centers(grasps[ri])
    dist = np.linalg.norm(cl[:, None] - cr[None], axis=-1)
    apart = dist > config.min_hand_distance
    kl, kr = _key_points(grasps[li], hand), _key_points(grasps[ri], hand)
    gap = np.linalg.norm(kl[:, None, :, None] - kr[None, :, None, :], axis=-1).min(axis=(2, 3))
    return li, ri, dist, apart, apart & (gap > config.hand_clearance)


def choose_pair(grasps: GraspSet, left_mask: np.ndarray, right_mask: np.ndarray, config: ChoiceConfig,
                hand: PandaHand = PANDA, max_candidates: int = 200,
                compatible: Callable[[int, int], bool] | None = None, max_checks: int = 400,
                scores: np.ndarray | None = None,
                pair_factor: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                joint: str = "sum", holds: np.ndarray | None = None) -> tuple[int, int] | None:
    """The (left, right) pair maximising the joint score with the contact centres at least
    ``min_hand_distance`` apart and the hands clear of each other; with ``compatible``
    (e.g. the arms clear of each other), the best pair it accepts, tried in
    score order (at most ``max_checks`` pairs). ``scores`` (N,) rank instead of the grasps' own;
    ``pair_factor(left indices (L,), right indices (R,))`` -> (L, R) multiplies the joint score
    (e.g. how well the pair holds one object's weight, :func:`dualgrasp.grasps.load.pair_load_quality`).
    ``joint``: ``"sum"`` (the two scores added: one object in both hands, whose pair term weighs
    them together) or ``"product"`` (multiplied, ties broken by the sum: two objects, each of which
    must hold in its own hand, so a pair is worth what both its grasps are worth together and one
    hand's grasp is never given up for a slightly better one of the other's; the order of the pairs
    then does not depend on how the two hands' scores compare in scale). ``holds`` (N,) bool: which
    grasps' pads hold their object; the pairs whose two grasps both hold are tried first.
    :func:`pair_search` says, in counts, why there is none."""
    if joint not in ("sum", "product"):
        raise ValueError(f"joint must be 'sum' or 'product', got {joint!r}")
    s = grasps.scores if scores is None else np.asarray(scores)
    li, ri, _, _, ok = _pair_table(grasps, left_mask, right_mask, config, hand, max_candidates, s)
    if not ok.any():
        return None
    total = s[li][:, None] + s[ri][None]
    if joint == "product":
        summed = total
        total = np.clip(s[li], 0.0, None)[:, None] * np.clip(s[ri], 0.0, None)[None]
    if pair_factor is not None:
        total = total * pair_factor(li, ri)
    total = np.where(ok, total, -np.inf)
    # Keys, most significant last: the sum (ties of the product: a hand's scores all 0), the joint
    # score, with ``holds`` whether both grasps hold, and whether the pair passes the filters (only
    # those are ever tried).
    keys = [-total.ravel()]
    if joint == "product":
        keys.insert(0, -np.where(ok, summed, -np.inf).ravel())
    if holds is not None:
        h = np.asarray(holds, dtype=bool)
        keys.append(~(h[li][:, None] & h[ri][None]).ravel())
    keys.append(~ok.ravel())
    flat_order = np.lexsort(keys)
    if compatible is None:
        a, b = np.unravel_index(int(flat_order[0]), total.shape)
        return int(li[a]), int(ri[b])
    order = flat_order[:min(max_checks, int(ok.sum()))]
    for flat in order:
        a, b = np.unravel_index(int(flat), total.shape)
        if compatible(int(li[a]), int(ri[b])):
            return int(li[a]), int(ri[b])
    return None


@dataclass(frozen=True)
class PairSearch:
    """What :func:`choose_pair` had to choose from, in counts (to say why it found no pair).

    Attributes:
        left, right: The grasps of each hand it ranked (its best ``max_candidates``).
        farthest: The largest contact-centre distance between a left and a right grasp, metres
            (nan when a hand has none).
        apart: Pairs whose contact centres are more than ``min_hand_distance`` apart.
        clear: Of those, the pairs whose hands' key points are ``hand_clearance`` apart.
        checked: Of those, how many ``compatible`` was asked about (at most ``max_checks``).
    """

    left: int
    right: int
    farthest: float
    apart: int
    clear: int
    checked: int


def pair_search(grasps: GraspSet, left_mask: np.ndarray, right_mask: np.ndarray, config: ChoiceConfig,
                hand: PandaHand = PANDA, max_candidates: int = 200, max_checks: int = 400,
                scores: np.ndarray | None = None) -> PairSearch:
    """The counts of :class:`PairSearch` for :func:`choose_pair` with the same arguments (the
    same candidates and filters: the pairs it ranks are these)."""
    s = grasps.scores if scores is None else np.asarray(scores)
    li, ri, dist, apart, ok = _pair_table(grasps, left_mask, right_mask, config, hand, max_candidates, s)
    return PairSearch(left=len(li), right=len(ri), farthest=float(dist.max()) if dist.size else float("nan"),
                      apart=int(apart.sum()), clear=int(ok.sum()), checked=min(max_checks, int(ok.sum())))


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


def fold_wrist(rotation_hand: np.ndarray, arm: Arm, tcp: np.ndarray) -> np.ndarray:
    """The hand rotation, or the same grasp turned 180 deg about the approach (fingers swapped),
    whichever keeps the hand's x axis pointing away from the arm's base: within about 90 deg of
    the wrist's middle position, far from the Panda's joint-7 limits (+-2.9 rad)."""
    out = tcp[:2] - arm.position[:2]
    if rotation_hand[:2, 0] @ out < 0:
        return rotation_hand @ np.diag([-1.0, -1.0, 1.0])
    return rotation_hand


def pregrasp(tcp: np.ndarray, approach: np.ndarray, distance: float) -> np.ndarray:
    """The pre-grasp TCP position: ``distance`` back along the approach."""
    return tcp - distance * approach


class ArmReach:
    """Which candidate grasps one arm can take, by inverse kinematics (Franka's joint limits).

    A grasp is reachable when its TCP pose and its pre-grasp (same orientation, the pre-grasp
    distance back along the approach) both solve (:func:`dualgrasp.robot.kinematics.reachable_grasps`,
    with the arm's mount and joint limits). With ``approach``, only grasps whose approach line is
    clear are tried, and the pre-grasp is the one that line gives (its distance and direction, per
    grasp: :mod:`dualgrasp.grasps.approach`).
    Each grasp is tried with the wrist folded (:func:`fold_wrist`) and, when that fails, turned
    180 deg about the approach (the same grasp with the fingers swapped). Results are memoised
    by candidate index: the planner only ever appends candidates, so indices stay valid within
    one plan; make one per arm and plan.
    """

    def __init__(self, arm: Arm, config: ChoiceConfig, rng: np.random.Generator, hand: PandaHand = PANDA,
                 valid: Callable[[np.ndarray, np.ndarray, float], bool] | None = None,
                 approach: ApproachPaths | None = None):
        self.arm, self.config, self.hand, self._rng = arm, config, hand, rng
        self._approach = approach
        # valid(q_grasp, q_pregrasp, width): e.g. the arm clear of the table in both.
        self._valid = valid
        self._ok: dict[int, bool] = {}
        self._solution: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._tcp: dict[int, np.ndarray] = {}
        self._pre: dict[int, np.ndarray] = {}
        self._width: dict[int, float] = {}
        self._alternatives: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    def filter(self, grasps: GraspSet, mask: np.ndarray) -> np.ndarray:
        """``mask`` (N,) with the grasps this arm cannot reach removed."""
        if self._approach is not None:
            mask = self._approach.filter(grasps, mask)
        idx = np.flatnonzero(mask)
        new = np.array([i for i in idx if int(i) not in self._ok], dtype=np.int64)
        if len(new):
            self._solve(grasps, new)
        out = np.zeros(len(grasps), dtype=bool)
        out[[i for i in idx if self._ok[int(i)]]] = True
        return out

    def pregrasp_position(self, index: int) -> np.ndarray:
        """(3,) the pre-grasp TCP position of a reachable grasp, base frame."""
        return self._pre[int(index)]

    def solution(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(R_hand (3, 3), q_grasp (7,), q_pregrasp (7,))`` of a reachable grasp."""
        return self._solution[int(index)]

    def configurations(self, index: int, extra: int = 16) -> list[tuple[np.ndarray, np.ndarray]]:
        """``[(q_grasp, q_pregrasp), ...]``: the solution of a reachable grasp, then up to
        ``extra`` other arm configurations for the same poses (IK from random seeds: the Panda
        is redundant, and another elbow may clear the other arm). The other configurations pass
        ``valid`` as the solution did (the pair search takes them as they are: an elbow that
        clears the other arm may go under the table). Memoised."""
        index = int(index)
        if index not in self._alternatives:
            self._find_alternatives([index], extra)
        return self._alternatives[index].all(self._solve_seeds)

    def _find_alternatives(self, indices: list[int], extra: int = 16, first: int | None = None) -> None:
        """Start :meth:`configurations` of the grasps ``indices``: their ``extra`` seeds each, drawn
        now in the order of ``indices``; the first ``first`` of them (all by default) solved in one
        batched IK for all the grasps (the targets are solved independently, so the configurations
        are those found one grasp at a time, at a fraction of the cost; the rest are solved when
        asked for)."""
        model = self.arm.kinematics
        seeds = self._rng.uniform(model.q_min, model.q_max, size=(len(indices) * extra, 7))
        for a, index in enumerate(indices):
            _, q_grasp, q_pre = self._solution[index]
            self._alternatives[index] = _Configurations((q_grasp, q_pre), index, seeds[a * extra:(a + 1) * extra],
                                                        self._valid, self._width[index])
        self._solve_seeds([self._alternatives[i] for i in indices], extra if first is None else first)

    def _solve_seeds(self, states: list["_Configurations"], upto: int) -> None:
        """Solve the seeds of ``states`` up to ``upto`` each, in one batched IK."""
        from scipy.spatial.transform import Rotation

        from dualgrasp.robot.kinematics import pose_matrices, solve_ik

        todo = [(st, np.arange(st.solved, min(upto, len(st.seeds)))) for st in states]
        todo = [(st, k) for st, k in todo if len(k)]
        if not todo:
            return
        counts = [len(k) for _, k in todo]
        R = np.stack([self._solution[st.index][0] for st, _ in todo])
        quat = np.repeat(Rotation.from_matrix(R).as_quat(), counts, 0)
        inv = np.linalg.inv(self.arm.T_base_robot)
        T_grasp = inv @ pose_matrices(np.repeat(np.stack([self._tcp[st.index] for st, _ in todo]), counts, 0), quat)
        T_pre = inv @ pose_matrices(np.repeat(np.stack([self._pre[st.index] for st, _ in todo]), counts, 0), quat)
        model = self.arm.kinematics
        seeds = np.concatenate([st.seeds[k] for st, k in todo])
        g = solve_ik(T_grasp, rng=self._rng, q_seed=seeds, restarts=0, model=model)
        # The pre-grasps of the grasps that solved only: a seed whose grasp failed gives no
        # configuration whatever its pre-grasp does (and those, from an unsolved start, are the
        # slowest to give up). Each target of a batch iterates on its own, and without restarts
        # solve_ik draws nothing, so the others solve as they would in the full batch.
        solved = np.flatnonzero(g.success)
        both = np.zeros(len(seeds), dtype=bool)
        q_pre = np.zeros_like(g.q)
        if len(solved):
            pr = solve_ik(T_pre[solved], rng=self._rng, q_seed=g.q[solved], restarts=0, model=model,
                          refine_seed=True)
            both[solved], q_pre[solved] = pr.success, pr.q
        at = 0
        for (st, k), n in zip(todo, counts):
            ok = np.flatnonzero(both[at:at + n])
            st.queue += [(g.q[at + j], q_pre[at + j]) for j in ok]
            st.solved = int(k[-1]) + 1
            at += n

    def _usable(self, indices: list[int]) -> dict[int, bool]:
        """Per grasp of ``indices``, whether its solution passes ``valid`` (at its planned width); if
        not, the first other configuration that does becomes its solution (those of all the
        failing grasps found in batches: a quarter of the seeds first, the rest for the grasps
        still without one)."""
        if self._valid is None:
            return {i: True for i in indices}
        out = {i: True for i in indices}
        failing = [i for i in indices if not self._valid(self._solution[i][1], self._solution[i][2], self._width[i])]
        todo = [i for i in failing if i not in self._alternatives]
        if todo:
            self._find_alternatives(todo, first=_FIRST_SEEDS)
        short = [self._alternatives[i] for i in failing if not self._alternatives[i].has(2)]
        if short:
            self._solve_seeds(short, len(short[0].seeds))
        for i in failing:
            configs = self._alternatives[i]
            if not configs.has(2):  # no other configuration passes valid
                self._alternatives.pop(i, None)
                out[i] = False
                continue
            # The first other becomes the solution, and the list starts with it (the pair search
            # treats the first configuration as the solution it has checked already).
            self.select(i, *configs.found[1])
            configs.drop_first = True
        return out

    def select(self, index: int, q_grasp: np.ndarray, q_pre: np.ndarray) -> None:
        """Make ``(q_grasp, q_pre)`` (one of :meth:`configurations`) the grasp's solution."""
        R, _, _ = self._solution[int(index)]
        self._solution[int(index)] = (R, q_grasp, q_pre)

    def _solve(self, grasps: GraspSet, idx: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        from dualgrasp.robot.kinematics import reachable_grasps

        g = grasps[idx]
        tcp, _ = self.hand.tcp_poses(g)
        pre = pregrasp(tcp, g.approaches, self.config.pregrasp_distance) if self._approach is None \
            else tcp - self._approach.offsets(idx)
        rotations = self.hand.hand_rotations(g)
        folded = np.stack([fold_wrist(R, self.arm, p) for R, p in zip(rotations, tcp)])
        pending = np.arange(len(idx))
        # The folded wrist first (far from joint 7's limits), then the fingers swapped.
        for R in (folded, folded @ np.diag([-1.0, -1.0, 1.0])):
            if not len(pending):
                break
            ok, res_g, res_p = reachable_grasps(tcp[pending], Rotation.from_matrix(R[pending]).as_quat(),
                                                pre[pending], self.arm.T_base_robot, self._rng,
                                                model=self.arm.kinematics)
            solved = [(k, int(idx[j])) for k, j in enumerate(pending) if ok[k]]
            for k, i in solved:
                j = pending[k]
                self._solution[i] = (R[j], res_g.q[k], res_p.q[k])
                self._tcp[i], self._pre[i] = tcp[j], pre[j]
                self._width[i] = float(g.widths[j])
            usable = self._usable([i for _, i in solved])
            for k, i in solved:
                self._ok[i] = usable[i]
                if not usable[i]:
                    ok[k] = False  # try the other orientation
            pending = pending[~ok]
        for j in pending:
            self._ok[int(idx[j])] = False


#: The seeds of a failing grasp's other configurations tried first (of 16): most grasps find one there.
_FIRST_SEEDS = 4


class _Configurations:
    """One grasp's arm configurations, found lazily in the order of its seeds: ``found`` holds its
    solution, then the other solved configurations that differ from every earlier one (some joint
    by more than 0.2 rad) and pass ``valid``; ``queue`` the solved ones not yet checked (the
    checks are the costly part: each is a collision query). Checking them in order gives the
    list that checking all at once would."""

    def __init__(self, solution: tuple[np.ndarray, np.ndarray], index: int, seeds: np.ndarray,
                 valid: Callable[[np.ndarray, np.ndarray, float], bool] | None, width: float):
        self.index, self.seeds, self.solved = index, seeds, 0
        self.found: list[tuple[np.ndarray, np.ndarray]] = [solution]
        self.queue: list[tuple[np.ndarray, np.ndarray]] = []
        self.drop_first = False  # the solution failed valid: the list starts at the next one
        self._valid, self._width = valid, width

    def has(self, count: int) -> bool:
        """Whether ``found`` holds ``count`` configurations, checking queued ones as needed."""
        while len(self.found) < count and self.queue:
            q_grasp, q_pre = self.queue.pop(0)
            if min(np.abs(q_grasp - q).max() for q, _ in self.found) > 0.2 and \
                    (self._valid is None or self._valid(q_grasp, q_pre, self._width)):  # another, usable
                self.found.append((q_grasp, q_pre))
        return len(self.found) >= count

    def all(self, solve: Callable[[list["_Configurations"], int], None]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every configuration: the remaining seeds solved (``solve(states, upto)``) and checked."""
        solve([self], len(self.seeds))
        self.has(len(self.seeds) + 1)
        return self.found[1:] if self.drop_first else self.found
