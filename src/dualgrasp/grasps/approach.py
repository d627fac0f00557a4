"""Approach paths: the hand's swept volume from the pre-grasp to the grasp, against the scene.

The grasp generator tests the hand *at* the grasp. The hand gets there on a straight line from its
pre-grasp, fingers open at the planned width, and on the way it must not pass through anything:
a tray's platform beside its handle, a bottle under its cap, the table. For each grasp this module
chooses that line, per grasp, MoveIt-style (its ``pre_grasp_approach``: a desired and a minimum
distance):

- the direction: straight along the grasp's approach axis, else tilted about the closing axis by
  ``tilts_deg`` (either way): the hand keeps the grasp's orientation and slides in the plane of its
  fingers, so whatever ends up between the fingers was between them all the way;
- the distance: the desired ``distance`` when the line is clear that far back, else as far back as
  it is clear, less ``standoff``; a direction clear for less than ``min_distance`` is not taken, and
  a grasp with no such direction is dropped.

The test is exact for the hand's boxes (:meth:`PandaHand.boxes` at the grasp's width: fingers,
finger blocks, hand body, its top, the wrist corridor, inflated by ``finger_margin`` and ``margin``): moving back
along the line, a point's coordinates in the hand frame move along one ray, and each box is entered
and left once (a slab test gives the distance back at which it is entered). The obstacles are the
grasp generator's (:func:`obstacles`): the fused points off the table (the table is the support
plane, tested at the box corners, which move linearly), with the same robustness to flying pixels
(stray points, :func:`dualgrasp.grasps.generator.on_real_surface`, block only ``collision_min_points``
together). A point the hand already holds at the grasp (inside a box there: the generator accepted
it, e.g. a stray) is left to that test: the approach adds what the hand meets on the way in. The
grasped object's points between the fingers are in no box. Unseen space is not tested on the way
(the generator tests it at the grasp); the arm beyond the wrist is the planner's business (its link
meshes against the table and the other arm, :mod:`dualgrasp.robot.collision`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.geometry.fusion import SceneCloud
from dualgrasp.geometry.proposals import SceneProposals, SupportPlane
from dualgrasp.grasps.generator import GraspConfig, on_real_surface, possible_obstacles
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.scene import Observation

__all__ = ["ApproachConfig", "Obstacles", "Approaches", "obstacles", "approach_paths", "ApproachPaths"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ApproachConfig:
    """Options of :func:`approach_paths`.

    Attributes:
        distance: Desired pre-grasp distance back along the approach line, metres.
        min_distance: Shortest accepted one: closer, a line blocked by what is behind the hand
            leaves no room to open and settle before the grasp.
        standoff: The pre-grasp stays this far short of the first obstacle on the line, metres.
        tilts_deg: Alternative lines when the straight one is blocked: the approach axis turned
            about the closing axis by these angles, each way, smallest first.
        margin: The hand body, its top and the wrist corridor are inflated by this, metres: the
            generator's margins plus what the executed path strays from the straight line.
        finger_margin: The fingers and their blocks are inflated by this (the generator's collision
            margin): they slide past the grasped object's own sides, which the planned width clears
            by only ``GraspConfig.clearance`` (8 mm) on each side.
        max_deviation: How far the executed path may stray from the straight line, metres (a
            joint-space interpolation between the two poses: the planner drops or re-solves
            configurations beyond it, :func:`dualgrasp.robot.kinematics.joint_path_deviation`);
            less than the fingers' clearance, so they stay off the object's sides.
    """

    distance: float = 0.10
    min_distance: float = 0.05
    standoff: float = 0.01
    tilts_deg: tuple[float, ...] = (20.0, 40.0)
    margin: float = 0.01
    finger_margin: float = 0.0025
    max_deviation: float = 0.006


@dataclass(frozen=True)
class Obstacles:
    """What an approach must not pass through.

    Attributes:
        points: (M, 3) fused points off the table, base frame.
        real: (M,) True for points on a real surface; stray points (flying pixels) block only
            ``min_points`` together.
        plane: The support plane, or None.
        plane_margin: Every box corner stays this far above the plane, metres.
        min_points: Stray points needed together to block.
    """

    points: np.ndarray
    real: np.ndarray
    plane: SupportPlane | None
    plane_margin: float
    min_points: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tree", cKDTree(self.points) if len(self.points) else None)

    @property
    def tree(self) -> cKDTree | None:
        return self._tree  # type: ignore[attr-defined]


def obstacles(cloud: SceneCloud, proposals: SceneProposals, config: GraspConfig = GraspConfig(), *,
              views: Observation | None = None, real_surface: np.ndarray | None = None) -> Obstacles:
    """The grasp generator's obstacles for approach tests: every fused point but the table's (on no
    object, within ``table_band`` of the plane) and those under the plane margin, which the plane
    test covers; stray points marked as the generator marks them (given the views, veil points too;
    ``real_surface``: that marking, :func:`~dualgrasp.grasps.generator.on_real_surface`, when found
    already)."""
    pts = cloud.points.astype(np.float64)
    labels = proposals.labels
    plane = proposals.plane
    keep = possible_obstacles(pts, plane, labels, config)
    ok = real_surface if real_surface is not None else on_real_surface(
        pts, cloud.normals.astype(np.float64), np.zeros(len(pts), dtype=bool), config, views, cloud.voxel_size, plane,
        labels)
    real = np.ones(len(pts), dtype=bool) if ok is None else ok
    return Obstacles(points=pts[keep], real=real[keep], plane=plane, plane_margin=config.plane_margin,
                     min_points=max(1, config.collision_min_points))


@dataclass(frozen=True)
class Approaches:
    """Per grasp, the approach line chosen by :func:`approach_paths`.

    Attributes:
        ok: (N,) a clear line was found.
        distance: (N,) pre-grasp distance back along it, metres (NaN where not ok).
        direction: (N, 3) unit direction the hand moves in, pre-grasp to grasp, base frame (NaN where
            not ok): the grasp's approach axis, or it turned about the closing axis by ``tilt_deg``.
        tilt_deg: (N,) that angle, degrees (0: straight; NaN where not ok).
        clear: (N,) how far back the straight line is clear, metres (inf: beyond the distance tested).
    """

    ok: np.ndarray
    distance: np.ndarray
    direction: np.ndarray
    tilt_deg: np.ndarray
    clear: np.ndarray

    @property
    def offsets(self) -> np.ndarray:
        """(N, 3) grasp TCP minus pre-grasp TCP: ``distance * direction``."""
        return self.distance[:, None] * self.direction


def _margins(hand: PandaHand, config: ApproachConfig) -> list[float]:
    """The inflation of each of ``hand.boxes``: fingers and their blocks, else the body's."""
    return [config.finger_margin if bx.name.startswith(("finger", "proximal")) else config.margin
            for bx in hand.boxes(hand.max_width)]


def _hand_boxes(widths: np.ndarray, hand: PandaHand, margin: float | list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Inflated hand boxes per grasp: ``lo``, ``hi`` (N, B, 3) in the hand frame at each width
    (``margin``: one for all boxes, or one per box)."""
    shift = (np.asarray(widths, dtype=float) - hand.max_width) / 2  # finger boxes move with the opening
    boxes = hand.boxes(hand.max_width)
    margins = margin if isinstance(margin, list) else [margin] * len(boxes)
    lo, hi = [], []
    for bx, m in zip(boxes, margins):
        side = {"left": 1.0, "right": -1.0}.get(bx.name.rsplit("_", 1)[-1], 0.0)
        d = np.zeros((len(shift), 3))
        d[:, 1] = side * shift
        lo.append(bx.lo[None] + d - m)
        hi.append(bx.hi[None] + d + m)
    return np.stack(lo, axis=1), np.stack(hi, axis=1)


def _first_entry(q: np.ndarray, owner: np.ndarray, widths: np.ndarray, u_h: np.ndarray, hand: PandaHand,
                 margins: list[float], reach: float) -> np.ndarray:
    """(M,) distance back along the line at which each point first enters a hand box (inf: none
    within ``(0, reach]``; a box the point is already in at the grasp does not count).

    ``q`` (M, 3): the points in the hand frame at the grasp of their grasp ``owner`` (M,), whose
    opening is ``widths[owner]``; backing away by ``s``, a point is at ``q + s u_h`` (``u_h`` in the
    x-z plane of the hand, ``u_h[2] > 0``). A slab test per box, vectorised over the points.
    """
    sx, sz = float(u_h[0]), float(u_h[2])
    shift = ((np.asarray(widths, dtype=float) - hand.max_width) / 2)[owner]
    qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
    first = np.full(len(q), np.inf)
    for bx, margin in zip(hand.boxes(hand.max_width), margins):
        lo, hi = bx.lo - margin, bx.hi + margin
        side = {"left": 1.0, "right": -1.0}.get(bx.name.rsplit("_", 1)[-1], 0.0)
        y = qy - side * shift if side else qy  # finger boxes move with the opening
        enter = (lo[2] - qz) / sz
        leave = (hi[2] - qz) / sz
        ok = (y >= lo[1]) & (y <= hi[1])
        if abs(sx) < 1e-12:
            ok &= (qx >= lo[0]) & (qx <= hi[0])
        else:
            t1, t2 = (lo[0] - qx) / sx, (hi[0] - qx) / sx
            enter = np.maximum(enter, np.minimum(t1, t2))
            leave = np.minimum(leave, np.maximum(t1, t2))
        hit = ok & (enter <= leave) & (enter > 0.0) & (enter <= reach) & (enter < first)
        first[hit] = enter[hit]
    return first


def _clear_lengths(grasps: GraspSet, tilt: float, scene: Obstacles, config: ApproachConfig, hand: PandaHand,
                   reach: float) -> np.ndarray:
    """(N,) how far back the line at ``tilt`` (radians about the closing axis) is clear, metres;
    inf when clear beyond ``reach``."""
    n = len(grasps)
    R = hand.hand_rotations(grasps)                      # columns: hand x, y (closing), z (approach)
    flange = hand.flange_positions(grasps)
    u_h = np.array([np.sin(tilt), 0.0, np.cos(tilt)])     # the hand's motion, hand frame
    u = R @ u_h                                          # (N, 3) base frame
    margins = _margins(hand, config)
    lo, hi = _hand_boxes(grasps.widths, hand, margins)
    out = np.full(n, np.inf)
    # The support plane: the box corners move linearly, so the lowest one is the lowest at the
    # pre-grasp end; backing away along -u changes its height by -s (n . u).
    if scene.plane is not None:
        corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)
        raw_lo, raw_hi = _hand_boxes(grasps.widths, hand, 0.0)  # the generator's boxes, as it tested them
        c = np.where(corners[None, None] == 0, raw_lo[:, :, None], raw_hi[:, :, None]).reshape(n, -1, 3)
        world = flange[:, None] + np.einsum("nij,nkj->nki", R, c)
        lowest = scene.plane.height(world.reshape(-1, 3)).reshape(n, -1).min(axis=1)
        rate = u @ scene.plane.normal  # > 0: moving back lowers the hand
        with np.errstate(divide="ignore", invalid="ignore"):
            s_plane = np.where(rate > 1e-9, np.maximum(lowest - scene.plane_margin, 0.0) / rate, np.inf)
        out = np.minimum(out, s_plane)
    if scene.tree is None or not n:
        return out
    # Points near the swept volume: a ball around the hand's bounding box midway along the line;
    # of those, only the points in the box that bounds every box swept back (reach along -u_h: the
    # hand backs away along -u, so in its frame the points move along +u_h) can be met.
    box_lo, box_hi = lo.min(axis=(0, 1)), hi.max(axis=(0, 1))
    mid_h = (box_lo + box_hi) / 2 - (reach / 2) * u_h
    centres = flange + R @ mid_h
    radius = float(np.linalg.norm(box_hi - box_lo) / 2 + reach / 2)
    sweep_lo = box_lo - reach * np.maximum(u_h, 0.0)
    sweep_hi = box_hi - reach * np.minimum(u_h, 0.0)
    gs, ks, qs = [], [], []
    for i, near in enumerate(scene.tree.query_ball_point(centres, radius, return_sorted=False)):
        if not near:
            continue
        near = np.asarray(near, dtype=np.int64)
        qi = (scene.points[near] - flange[i]) @ R[i]  # hand frame at the grasp
        keep = np.all((qi >= sweep_lo) & (qi <= sweep_hi), axis=1)
        if keep.any():
            gs.append(np.full(int(keep.sum()), i))
            ks.append(near[keep])
            qs.append(qi[keep])
    if not gs:
        return out
    g, k, q = np.concatenate(gs), np.concatenate(ks), np.concatenate(qs)
    first = _first_entry(q, g, grasps.widths, u_h, hand, margins, reach)
    hit = np.isfinite(first)
    g, k, first = g[hit], k[hit], first[hit]
    real = scene.real[k]
    np.minimum.at(out, g[real], first[real])
    stray = ~real
    if stray.any():
        # The min_points-th stray point met along the line, per grasp.
        gs, fs = g[stray], first[stray]
        order = np.lexsort((fs, gs))
        gs, fs = gs[order], fs[order]
        starts = np.r_[0, np.flatnonzero(np.diff(gs)) + 1]
        rank = np.arange(len(gs)) - np.repeat(starts, np.diff(np.r_[starts, len(gs)]))
        at = rank == scene.min_points - 1
        np.minimum.at(out, gs[at], fs[at])
    return out


def approach_paths(grasps: GraspSet, scene: Obstacles, config: ApproachConfig = ApproachConfig(),
                   hand: PandaHand = PANDA) -> Approaches:
    """Each grasp's approach line: direction and pre-grasp distance (see the module docstring).

    Vectorised over the grasps; the tilted lines are tested only for the grasps whose straight
    line is blocked.
    """
    n = len(grasps)
    reach = config.distance + config.standoff
    ok = np.zeros(n, dtype=bool)
    distance = np.full(n, np.nan)
    direction = np.full((n, 3), np.nan)
    tilt_deg = np.full(n, np.nan)
    clear = np.full(n, np.inf)
    if not n:
        return Approaches(ok, distance, direction, tilt_deg, clear)
    tilts = [0.0] + [s * t for t in sorted(config.tilts_deg) for s in (1.0, -1.0)]
    pending = np.arange(n)
    for tilt in tilts:
        if not len(pending):
            break
        sub = grasps[pending]
        length = _clear_lengths(sub, np.radians(tilt), scene, config, hand, reach)
        if tilt == 0.0:
            clear[:] = length
        d = np.minimum(config.distance, length - config.standoff)
        good = d >= min(config.min_distance, config.distance)
        idx = pending[good]
        ok[idx] = True
        distance[idx] = d[good]
        R = hand.hand_rotations(sub[np.flatnonzero(good)])
        direction[idx] = R @ np.array([np.sin(np.radians(tilt)), 0.0, np.cos(np.radians(tilt))])
        tilt_deg[idx] = tilt
        pending = pending[~good]
    log.debug("approach paths: %d of %d clear (%d straight, %d tilted)", int(ok.sum()), n,
              int((tilt_deg == 0).sum()), int((ok & (tilt_deg != 0)).sum()))
    return Approaches(ok, distance, direction, tilt_deg, clear)


class ApproachPaths:
    """:func:`approach_paths` memoised by candidate index, over one plan's candidates (the planner
    only ever appends candidates, so indices stay valid within one plan)."""

    def __init__(self, scene: Obstacles, config: ApproachConfig = ApproachConfig(), hand: PandaHand = PANDA):
        self.scene, self.config, self.hand = scene, config, hand
        self._memo: dict[int, tuple[bool, float, np.ndarray, float]] = {}

    def filter(self, grasps: GraspSet, mask: np.ndarray) -> np.ndarray:
        """``mask`` (N,) with the grasps whose approach is blocked removed."""
        idx = np.flatnonzero(mask)
        new = np.array([i for i in idx if int(i) not in self._memo], dtype=np.int64)
        if len(new):
            a = approach_paths(grasps[new], self.scene, self.config, self.hand)
            for j, i in enumerate(new):
                self._memo[int(i)] = (bool(a.ok[j]), float(a.distance[j]), a.direction[j], float(a.tilt_deg[j]))
        out = np.zeros(len(grasps), dtype=bool)
        out[[i for i in idx if self._memo[int(i)][0]]] = True
        return out

    def line(self, index: int) -> tuple[float, np.ndarray, float]:
        """``(distance, direction (3,), tilt_deg)`` of a grasp that passed :meth:`filter`."""
        ok, d, u, tilt = self._memo[int(index)]
        if not ok:
            raise KeyError(f"grasp {index}: its approach is blocked")
        return d, u, tilt

    def offsets(self, indices: np.ndarray) -> np.ndarray:
        """(n, 3) grasp TCP minus pre-grasp TCP of grasps that passed :meth:`filter`."""
        return np.array([d * u for d, u, _ in (self.line(i) for i in indices)]).reshape(-1, 3)
