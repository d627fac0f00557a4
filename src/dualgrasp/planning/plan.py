"""The planner: observation + task sentence -> a bimanual grasp plan.

    perceive -> generate grasps -> extract/ground objects -> allocate arms (step 1)
    -> gridded crops -> select cells (step 2) -> regions -> filter -> choose -> refine

Every arrow is a plain function; the reasoner (:mod:`dualgrasp.reasoning.base`) is the
only stateful, slow, fallible part, and the planner does not know which one answered.
"""

from __future__ import annotations

import logging
import re
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from dualgrasp.errors import InputError
from dualgrasp.geometry.descriptors import grip_waist, rim_rise, side_handle, size_extent
from dualgrasp.geometry.proposals import SupportPlane
from dualgrasp.grasps.approach import ApproachConfig, ApproachPaths, obstacles
from dualgrasp.grasps.generator import GraspConfig, generate_grasps, on_real_surface, pads_hold, round_sections
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA
from dualgrasp.grasps.load import LoadConfig, estimate_load, load_scores, pair_load_quality, patch_radii, seat_factors, \
    ranking_factor
from dualgrasp.io.fusion_output import draw_proposals
from dualgrasp.perception import Perception, PerceptionConfig, perceive
from dualgrasp.planning.choose import ArmReach, ChoiceConfig, PairSearch, choose_pair, choose_single, clear_of, \
    in_region, pair_search, reachable
from dualgrasp.planning.diagnostics import frame_warnings, out_of_reach, reach_warning
from dualgrasp.reasoning.base import AllocationRequest, CellRequest, GroundingRequest, ObjectSummary, Reasoner, \
    ReasonerError
from dualgrasp.reasoning.grid import ObjectGrid, make_grid
from dualgrasp.reasoning.schemas import CellAnswer
from dualgrasp.robot.collision import ArmPairChecker
from dualgrasp.robot.description import DEFAULT_ROBOT, Robot
from dualgrasp.scene import Observation

__all__ = ["METHODS", "OUTCOMES", "PlanConfig", "ArmPlan", "ObjectPlan", "Plan", "Prepared", "prepare", "plan_task"]

log = logging.getLogger(__name__)

METHODS = ("ours", "geometry-only", "arm-only", "region-only", "part-seg")
OUTCOMES = ("planned", "partial", "no_grasp")
HANDS = ("left", "right")


@dataclass(frozen=True)
class PlanConfig:
    """Options of :func:`plan_task`.

    Attributes:
        method: ``ours`` or a baseline (see docs/planning.md).
        variant: Step-2 prompt variant: ``roles`` (ours) or ``paper``.
        grounding: ``geometric`` (size and shape priors, optimal assignment), ``vlm`` (the
            reasoner reads a set-of-marks image) or ``masks`` (the scene's user-given masks).
        cell_size: Grid cell edge on the object, metres (the gripper's opening).
        wide_object: Geometry-only baseline: objects wider than this get both arms, metres.
        min_region_grasps: With fewer candidates than this in a hand's cells, the generator
            samples those cells densely before widening to the neighbouring cells.
        min_cells: Small objects get at least this many cells along their longest side in the
            crop (cells then smaller than ``cell_size``, see :func:`~dualgrasp.reasoning.grid.cell_edge`).
        cell_grow: A grasp's contact centre shows in a cell if it projects into the cell grown by
            this fraction of a cell on every side (a thin object's axis may run along a border).
        max_reasks: Times the reasoner is asked again, with feedback, when no grasp fits its cells.
        reask_weak: Ask the reasoner again, with feedback, also when the hand's cells hold grasps but
            none whose pads hold the object (``pads_hold``: the generator's pads tests,
            ``GraspConfig.min_engagement``), naming the cells where reachable grasps that hold are;
            its new cells are taken only if they hold such a grasp, else the weak grasp in the first
            cells stays (up to ``max_reasks`` times; method ``ours`` only).
        max_disagreement: Warn when a camera's points lie farther than this (median, metres) from
            the reference camera's (objects would be fused twice): refine, or fix the calibration.
        load: The load-aware ranking inside the chosen regions (:mod:`dualgrasp.grasps.load`:
            grasps nearer the object's centre of mass, with the weight's torque resisted by the
            pads, rank higher; a bimanual pair holding the centre of mass between its hands).
        perception, grasp, choice: Stage options. The cross-view measure (``perception.measure``)
            costs a few hundred milliseconds a plan; the benchmark turns it off (exact simulated
            calibration). ``perception.refine`` refines the extrinsics by ICP first.
        approach: How each grasp's approach line (pre-grasp distance and direction) is chosen and
            checked against the scene (:mod:`dualgrasp.grasps.approach`); None: no check, the
            pre-grasp ``choice.pregrasp_distance`` straight back along the approach.
    """

    method: str = "ours"
    variant: str = "roles"
    grounding: str = "geometric"
    cell_size: float = 0.08
    wide_object: float = 0.25
    min_region_grasps: int = 5
    min_cells: int = 5
    cell_grow: float = 0.1
    max_reasks: int = 3
    reask_weak: bool = True
    max_disagreement: float = 0.02
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    choice: ChoiceConfig = field(default_factory=ChoiceConfig)
    load: LoadConfig = field(default_factory=LoadConfig)
    approach: ApproachConfig | None = field(default_factory=ApproachConfig)


@dataclass(frozen=True)
class ArmPlan:
    """One arm's grasp.

    Attributes:
        object: Name of the object it grasps.
        cells: The grid cells its grasp was chosen in ([] where no region applied).
        grasp: Index of the grasp in the plan's candidates.
        center: (3,) contact centre (between the finger pads), base frame.
        position, quat_xyzw: Panda TCP pose, base frame.
        width: Opening, metres. score: Candidate score.
        pre_position, pre_quat_xyzw: Pre-grasp TCP pose.
        joints, pre_joints: (7,) the arm's joint angles at the grasp and the pre-grasp (radians,
            within Franka's limits; the pre-grasp on the same branch as the grasp).
        pre_distance: The pre-grasp's distance from the grasp, metres (chosen per grasp).
        pre_direction: (3,) unit direction the hand moves in from the pre-grasp to the grasp.
        pre_tilt_deg: Its angle from the grasp's approach axis, about the closing axis (0: straight).
        opening: The fingers' opening on the approach, metres (the planned width: what the
            approach check tested).
    """

    object: str
    cells: list[str]
    grasp: int
    center: np.ndarray
    position: np.ndarray
    quat_xyzw: np.ndarray
    width: float
    score: float
    pre_position: np.ndarray
    pre_quat_xyzw: np.ndarray
    joints: np.ndarray
    pre_joints: np.ndarray
    pre_distance: float = float("nan")
    pre_direction: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    pre_tilt_deg: float = 0.0
    opening: float = float("nan")


@dataclass(frozen=True)
class ObjectPlan:
    """One target object: its proposal, grid and chosen cells."""

    name: str
    proposal: int
    center: np.ndarray
    extent: np.ndarray
    grid: ObjectGrid | None
    cells: dict[str, list[str]]


@dataclass(frozen=True)
class Plan:
    """The output of :func:`plan_task` (``plan.json`` content plus in-memory artifacts).

    ``timings_s``: seconds per stage (``perception``, ``grasps``, ``grounding``, ``allocation``,
    ``cells``, ``checks`` (the frames' warnings: the support plane, the cameras' agreement),
    ``choice``; ``sampling``: of ``choice``, the built-in generator's dense sampling of the chosen
    cells) and ``total``, the wall time of the :func:`plan_task` call (the reasoner's stages run
    beside ``grasps``, so the stages do not add up to it; with ``prepared``, ``perception`` and
    ``grasps`` are the preparation's and ``total`` leaves them out);
    ``candidates``: every grasp considered (whole scene, plus what was sampled inside the cells);
    ``survivors``: per planned hand, the indices into ``candidates`` that passed its filters
    (object, reach by inverse kinematics, region); ``robot``: what it was planned for;
    ``outcome``: one of :data:`OUTCOMES` (``planned``: every allocated hand has its grasp;
    ``partial``: some do; ``no_grasp``: none does; ``dualgrasp plan`` then exits with status 3).
    """

    task: str
    method: str
    reasoner: str
    variant: str
    objects: list[ObjectPlan]
    allocation: dict[str, str]
    mode: str
    arms: dict[str, ArmPlan | None]
    timings_s: dict[str, float]
    warnings: list[str]
    candidates: GraspSet
    perception: Perception
    survivors: dict[str, np.ndarray] = field(default_factory=dict)
    robot: Robot = DEFAULT_ROBOT
    outcome: str = "planned"


def _summary(name: str, prop, T_rig_base: np.ndarray, plane: SupportPlane | None = None, *,
             sizing: bool = False) -> ObjectSummary:
    """What the reasoner is told of a proposal: its box, the centre in the rig frame (so that left
    and right mean the arms' sides whatever the mount, :attr:`Robot.T_base_rig`), and with the
    support ``plane`` its rim rise, side-handle share and grip waist (for grounding). ``sizing``:
    the box is the size box (:func:`dualgrasp.geometry.descriptors.size_extent`: a neighbour's
    few stray points do not stretch it), for a size prior to be checked against."""
    center = T_rig_base[:3, :3] @ np.asarray(prop.center, dtype=float) + T_rig_base[:3, 3]
    extent = size_extent(prop.points, prop.center, prop.axes, prop.extent) if sizing else np.asarray(prop.extent)
    rise = float("nan") if plane is None else rim_rise(prop.points, prop.center, prop.axes, prop.extent,
                                                         plane.normal, plane.offset)
    handle = float("nan") if plane is None else side_handle(prop.points, prop.center, prop.axes, plane.normal,
                                                              plane.offset)
    waist = float("nan") if plane is None else grip_waist(prop.points, prop.center, prop.axes, plane.normal,
                                                            plane.offset)
    return ObjectSummary(name=name, proposal=prop.id, center=center, extent=extent, rim_rise=rise,
                         handle_share=handle, grip_waist=waist)


def _cell_request(task: str, summary: ObjectSummary, arm: str, grid: ObjectGrid, T_rig_base: np.ndarray,
                  config: PlanConfig, feedback: str | None = None) -> CellRequest:
    """Step 2's request for one object: its gridded crop, with the cells' geometry in the rig frame
    (and, for both hands on it, how far apart the pair choice needs their grasps)."""
    R, t = T_rig_base[:3, :3], T_rig_base[:3, 3]
    cells = tuple(replace(c, center=R @ np.asarray(c.center, dtype=float) + t) for c in grid.cells)
    return CellRequest(task=task, obj=summary, arm=arm, image=grid.image, rows=grid.rows, cols=grid.cols,
                       cells=cells, image_right_in_rig=R @ grid.image_right_in_base, variant=config.variant,
                       feedback=feedback,
                       min_hand_distance=config.choice.min_hand_distance if arm == "bimanual" else None)


def _marks_image(perception: Perception) -> np.ndarray:
    best = max(range(len(perception.observation.views)),
               key=lambda i: sum(p.views[i].num_pixels for p in perception.proposals.objects if p.views[i]))
    return draw_proposals(perception.observation.views[best], perception.proposals.objects, best)


def _notes(where: str, answer) -> list[str]:
    """The plan's warnings for how a reasoner's answer was read (:attr:`notes` of the answer); a
    note that says another reasoner answered (``FALLBACK: ...``) is a warning as it is."""
    return [f"{where}: {n}" if n.startswith("FALLBACK") else f"{where}: the reasoner's answer was read generously: {n}"
            for n in getattr(answer, "notes", ())]


def _ground(task: str, names: list[str], perception: Perception, reasoner: Reasoner, grounding: str,
            marks_image: np.ndarray, T_rig_base: np.ndarray, pins: dict[str, int],
            warnings: list[str]) -> tuple[dict, dict[str, str]]:
    """``({name: proposal}, {name: why no proposal is it})``. Pinned names take their mark; the
    others are grounded among the other marks (by the rules reasoner's size priors, the VLM, or
    the masks), and a name no candidate fits is reported, never guessed. A name the VLM's answer
    leaves out is grounded by the size priors (the default), with a warning."""
    props = {p.id: p for p in perception.proposals.objects}
    if not props:
        raise InputError("no object on the table: the scene has no object proposal", field="scene")
    for name, mark in pins.items():
        if mark not in props:
            raise InputError(f"{name}={mark}: there is no mark {mark}; the marks (the overview image, the report) "
                             f"are {', '.join(map(str, sorted(props)))}", field="--objects")
    ground = {name: props[mark] for name, mark in pins.items()}
    rest = [n for n in names if n not in pins]
    free = {pid: p for pid, p in props.items() if pid not in set(pins.values())}
    if not rest:
        return ground, {}
    if not free:
        return ground, {n: "nothing left: every candidate is pinned to another name" for n in rest}
    if grounding == "masks":
        found, missing = _ground_by_masks(rest, perception)
        ground.update(found)
        return ground, missing
    req = GroundingRequest(task=task, names=tuple(rest), image=marks_image,
                           marks={pid: _summary(f"#{pid}", p, T_rig_base, perception.proposals.plane, sizing=True)
                                  for pid, p in free.items()})
    from dualgrasp.reasoning.rules import RulesReasoner

    def by_priors(request: GroundingRequest) -> list:
        """The size priors' grounding, its exchange kept in the plan's transcript (what was
        weighed, mark by mark), marked as the planner's own."""
        priors = RulesReasoner()
        found = list(priors.ground(request).objects)
        reasoner.transcript.entries.extend({"accepted": e.get("error") is None, **e,
                                            "by": "size priors (geometric grounding)"}
                                           for e in priors.transcript.entries)
        return found

    if grounding == "vlm":
        ans = reasoner.ground(req)
        warnings += _notes("grounding", ans)
        objects = list(ans.objects)
        left_out = [n for n in rest if n not in {o.name for o in objects}]
        taken = {o.mark for o in objects if o.mark is not None}
        spare = {pid: s for pid, s in req.marks.items() if pid not in taken}
        if left_out and spare:
            warnings += [f"{n}: the reasoner's grounding gave it no mark; grounded by the size priors instead "
                         "(the default)" for n in left_out]
            objects += by_priors(replace(req, names=tuple(left_out), marks=spare))
    else:
        objects = by_priors(req)
    missing = {n: "the reasoner's grounding gave it no mark" for n in rest}
    for o in objects:
        missing.pop(o.name, None)
        if o.mark is None:
            missing[o.name] = o.reason or "the reasoner found no candidate that is it"
        else:
            ground[o.name] = props[o.mark]
    return ground, missing


def _find_lids(task: str, names: list[str], ground: dict, perception: Perception, T_rig_base: np.ndarray,
               pins: dict[str, int], warnings: list[str]) -> list[str]:
    """A lid the task lifts (opening a pot) that no name mentions is looked for in the geometry,
    never assumed from the words: a proposal of a lid's size resting on the pot's top is the
    ``"lid"``; else, when a knob stands on the middle of the pot's own proposal (the lid on it, one
    cluster), the lid is the top of that proposal, named ``"lid"`` on it as the shared grounding
    does; else the pot is opened as one object, with a warning."""
    from dualgrasp.reasoning.rules import lid_knob, lid_on, lids_to_find

    out = list(names)
    plane = perception.proposals.plane
    for name in lids_to_find(task, names):
        if name not in ground or "lid" in out:
            continue
        pot = ground[name]
        used = {p.id for p in ground.values()} | set(pins.values())
        free = {p.id: _summary(f"#{p.id}", p, T_rig_base) for p in perception.proposals.objects if p.id not in used}
        mark = lid_on(_summary(name, pot, T_rig_base), free)
        if mark is not None:
            ground["lid"] = next(p for p in perception.proposals.objects if p.id == mark)
            log.info("%s: the lid is mark %d, a lid-sized proposal resting on its top", name, mark)
        else:
            pts = np.asarray(pot.points, dtype=float)
            heights = plane.height(pts) if plane is not None else pts[:, 2] - pts[:, 2].min()
            d = pts - np.asarray(pot.center, dtype=float)
            radial = np.linalg.norm(d @ np.asarray(pot.axes, dtype=float)[:, :2], axis=1)
            if not lid_knob(heights, radial, float(pot.extent[1]) / 2):
                warnings.append(f"{name}: the task lifts its lid, but no lid is seen (no lid-sized proposal on its "
                                "top, no knob standing on it): planned as one object")
                continue
            ground["lid"] = pot
            log.info("%s: a knob stands on its top: the lid is its top part (one proposal)", name)
        out.insert(out.index(name) + 1, "lid")
    return out


def _words(name: str) -> set[str]:
    return {w for w in re.split(r"[^0-9a-z]+", name.lower()) if w}


def _mask_name(name: str, known: list[str]) -> tuple[str | None, str | None]:
    """The mask that is ``name``: the one named so, else the one whose name holds all its words
    ("tissue box" -> ``kleenex_tissue_box``); ``(None, why)`` when none or several do."""
    if name in known:
        return name, None
    hits = [k for k in known if _words(name) <= _words(k)]
    if len(hits) == 1:
        return hits[0], None
    if hits:
        return None, (f"ambiguous: the masks {', '.join(hits)} all match {name!r}; name one "
                      f"(--objects {hits[0]})")
    return None, f"no mask named {name!r} or holding its words (masks: {', '.join(known) or 'none'})"


def _ground_by_masks(names: list[str], perception: Perception) -> tuple[dict, dict[str, str]]:
    """Each name's proposal: the one whose per-view masks overlap the name's masks most
    (intersection over union, summed over the views that have that mask), and the names no mask
    or no proposal fits, with why."""
    views = perception.observation.views
    known = sorted({k for v in views for k in (v.masks or {})})
    out, missing = {}, {}
    for name in names:
        mask_name, why = _mask_name(name, known)
        if mask_name is None:
            missing[name] = why
            continue
        scores = {p.id: 0.0 for p in perception.proposals.objects}
        for vi, view in enumerate(views):
            mask = (view.masks or {}).get(mask_name)
            if mask is None:
                continue
            for p in perception.proposals.objects:
                vm = p.views[vi]
                if vm is not None:
                    union = int((vm.mask | mask).sum())
                    scores[p.id] += int((vm.mask & mask).sum()) / max(union, 1)
        best = max(scores, key=scores.get)
        if scores[best] <= 0:
            missing[name] = f"its mask ({mask_name}) overlaps no object proposal"
            continue
        out[name] = next(p for p in perception.proposals.objects if p.id == best)
    return out, missing


def _neighbours(grid: ObjectGrid, labels: list[str]) -> list[str]:
    out = set()
    for lab in labels:
        r, c = divmod(int(lab) - 1, grid.cols)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < grid.rows and 0 <= cc < grid.cols:
                    out.add(str(rr * grid.cols + cc + 1))
    return sorted(out, key=int)


def _hand_pool(candidates: GraspSet, obj: ObjectPlan, hand: str, cells: list[str] | None, config: PlanConfig,
               reach: dict[str, ArmReach], strict: bool = True, among: np.ndarray | None = None) -> np.ndarray:
    """(N,) candidates on the object, reachable by the hand and, with ``cells``, holding their
    points. ``strict``: only those whose contact centre also shows in the cells (what the
    reasoner pointed at: a cap, not the neck just under it), when there are any. ``among``
    (N,): only these candidates (before the inverse kinematics, which is the costly test)."""
    mask = candidates.object_ids == obj.proposal
    if among is not None:
        mask &= among
    mask &= reachable(candidates, reach[hand].arm, config.choice)
    if cells is not None and obj.grid is not None:
        mask &= in_region(candidates, obj.grid.region(cells), config.choice.region_margin)
    # Inverse kinematics last: the most expensive test, on the fewest grasps (memoised).
    mask = reach[hand].filter(candidates, mask)
    if cells is not None and obj.grid is not None and strict and mask.any():
        shown = mask & obj.grid.in_cells(PANDA.contact_centers(candidates), cells, config.cell_grow)
        if shown.any():
            return shown
    return mask


def _cells_with_grasps(candidates: GraspSet, obj: ObjectPlan, hand: str, config: PlanConfig,
                       reach: dict[str, ArmReach], among: np.ndarray | None = None) -> list[str]:
    """Labels of the cells where the hand's reachable candidates on the object (``among`` them,
    when given) show their contact centre, the most candidates first (what the planner tells the
    reasoner when re-asking)."""
    mask = _hand_pool(candidates, obj, hand, None, config, reach, among=among)
    if obj.grid is None or not mask.any():
        return []
    labels = obj.grid.cells_of(PANDA.contact_centers(candidates[np.flatnonzero(mask)]))
    names, counts = np.unique(labels[labels != ""], return_counts=True)
    return [str(n) for n in names[np.argsort(-counts, kind="stable")]]


#: Where, between the pre-grasps (0) and the grasps (1), the two arms are checked clear of each other.
_APPROACH_STEPS = (0.25, 0.5, 0.75)


def _straight_enough(robot: Robot, approach: ApproachConfig | None):
    """``straight(hand, q_grasp, q_pre)``: the joint interpolation from the pre-grasp to the grasp
    (what the executor drives) keeps every corner of the hand within ``approach.max_deviation`` of
    where the straight line the approach check tested has it. Always True without an approach check."""
    if approach is None:
        return lambda hand, q_grasp, q_pre: True
    from dualgrasp.robot.kinematics import joint_path_deviation

    corners = np.array([[x, y, z] for bx in PANDA.boxes(PANDA.max_width) for x in (bx.lo[0], bx.hi[0])
                        for y in (bx.lo[1], bx.hi[1]) for z in (bx.lo[2], bx.hi[2])])
    corners_tcp = corners - [0.0, 0.0, PANDA.tcp_offset]  # hand frame (flange origin) -> TCP frame

    def straight(hand: str, q_grasp: np.ndarray, q_pre: np.ndarray) -> bool:
        return joint_path_deviation(q_pre, q_grasp, corners_tcp,
                                    model=robot.arms[hand].kinematics) <= approach.max_deviation

    return straight


def _arm_plan(candidates: GraspSet, i: int, obj: str, cells: list[str], hand: str, config: PlanConfig,
              reach: dict[str, ArmReach]) -> ArmPlan:
    from scipy.spatial.transform import Rotation

    g = candidates[i]
    pos, _ = PANDA.tcp_poses(g)
    # The orientation the IK solved (wrist folded, or the fingers swapped) and its joints.
    R, q_grasp, q_pre = reach[hand].solution(i)
    q = Rotation.from_matrix(R).as_quat()
    pre = reach[hand].pregrasp_position(i)
    offset = pos[0] - pre
    distance = float(np.linalg.norm(offset))
    direction = offset / max(distance, 1e-12)
    tilt = float(np.degrees(np.arccos(np.clip(direction @ g.approaches[0], -1.0, 1.0))))
    return ArmPlan(object=obj, cells=list(cells), grasp=int(i), center=PANDA.contact_centers(g)[0], position=pos[0],
                   quat_xyzw=q, width=float(g.widths[0]), score=float(g.scores[0]), pre_position=pre, pre_quat_xyzw=q,
                   joints=q_grasp, pre_joints=q_pre, pre_distance=distance, pre_direction=direction,
                   pre_tilt_deg=tilt, opening=float(g.widths[0]))


@dataclass(frozen=True)
class Prepared:
    """What plans of one observation share, whatever the method: perception and candidates.

    Attributes:
        perception: Fused cloud and object proposals.
        candidates: Grasp candidates, base frame, attached to proposals.
        builtin: The candidates come from the built-in generator (the planner may then sample
            more inside the chosen cells).
        timings_s: Seconds per stage (``perception``, ``grasps``).
        real_surface: (N,) which cloud points are real surface for the grasp tests
            (:func:`~dualgrasp.grasps.generator.on_real_surface`), found once for every plan; None:
            found by the plan.
        round_sections: The upright round bodies among the proposals
            (:func:`~dualgrasp.grasps.generator.round_sections`), fitted once for every plan; None:
            fitted by the plan.
    """

    perception: Perception
    candidates: GraspSet
    builtin: bool
    timings_s: dict[str, float]
    real_surface: np.ndarray | None = None
    round_sections: dict | None = None


def prepare(obs: Observation, *, config: PlanConfig = PlanConfig(), rng: np.random.Generator,
            grasps: GraspSet | None = None) -> Prepared:
    """Perceive ``obs`` and generate (or attach) the grasp candidates, once for many plans.

    The benchmark plans every method on one :class:`Prepared` per scene, as the seed's
    protocol compares methods on the same candidates.
    """
    t = time.perf_counter()
    perception = perceive(obs, config.perception, rng=rng)
    t_perception = time.perf_counter() - t
    t = time.perf_counter()
    real = _real_surface(perception, config)
    sections = _round_sections(perception, config)
    candidates = _candidates(perception, config, rng, grasps, real, sections)
    return Prepared(perception, candidates, grasps is None,
                    {"perception": t_perception, "grasps": time.perf_counter() - t}, real, sections)


#: ``sampler(object ids, focus (M, 3) or None) -> GraspSet``: more built-in candidates on those objects
#: (in the focus region, when given), as the plan samples the reasoner's cells densely.
Sampler = Callable[[list[int], "np.ndarray | None"], GraspSet]


def _sampler(perception: Perception, config: PlanConfig, rng: np.random.Generator,
             real_surface: np.ndarray | None, sections: dict) -> Sampler:
    """The plan's dense sampling with the built-in generator, sharing the cloud's real-surface marks
    and round bodies."""
    def sample(objects: list[int], focus: np.ndarray | None) -> GraspSet:
        grasps, _ = generate_grasps(perception.cloud, perception.proposals, config.grasp, rng=rng, objects=objects,
                                    views=perception.observation, focus=focus, real_surface=real_surface,
                                    round_sections=sections)
        return grasps

    return sample


def _timed(sample: Sampler, timings: dict[str, float]) -> Sampler:
    """``sample``, adding the seconds it takes to ``timings["sampling"]`` (grasp generation inside
    the choice: the part of a plan's time that is the generator's, not the planner's)."""
    timings["sampling"] = 0.0

    def timed(objects: list[int], focus: np.ndarray | None) -> GraspSet:
        t = time.perf_counter()
        try:
            return sample(objects, focus)
        finally:
            timings["sampling"] += time.perf_counter() - t

    return timed


#: ``holds(grasps) -> (N,) bool``: whose pads hold their object (:func:`~dualgrasp.grasps.generator.pads_hold`
#: against the fused points).
PadsTest = Callable[[GraspSet], np.ndarray]


class PadsVerdicts:
    """A plan's pads test (``holds``) of its candidates, memoised by candidate index.

    The region pool and every re-ask of a hand ask which candidates on an object hold it, over
    the same candidates again and again (a few hundred, each a neighbourhood search): each is
    tested once. Indices stay valid within one plan (the planner only ever appends candidates,
    as :class:`~dualgrasp.planning.choose.ArmReach` relies on too), and a grasp's verdict
    depends on its own pose, depth and width only (:func:`~dualgrasp.grasps.generator.pads_hold`),
    so testing it alone or with others gives the same answer. Make one per plan.
    """

    def __init__(self, holds: PadsTest):
        self._holds = holds
        self._known = np.zeros(0, dtype=bool)  # (N,) tested already
        self._held = np.zeros(0, dtype=bool)  # (N,) its verdict, where known
        self._poses = np.zeros((0, 12))  # (N, 12) the candidates' rotations and translations, to check the indices

    def holding(self, candidates: GraspSet, proposal: int) -> np.ndarray:
        """(N,) the candidates on ``proposal`` whose pads hold it; False elsewhere.

        Raises ValueError when ``candidates`` is not the set asked about before, or that set with
        candidates appended: the memoised verdicts are by index and would belong to other grasps.
        """
        n, seen = len(candidates), len(self._poses)
        if n < seen or not np.array_equal(_pose_rows(candidates[:seen]), self._poses):
            raise ValueError(f"PadsVerdicts: asked about {n} candidates that do not extend the {seen} it "
                             "tested (make one PadsVerdicts per candidate set; append, never reorder)")
        if seen < n:  # candidates appended since (dense sampling): not tested yet
            grow = np.zeros(n - seen, dtype=bool)
            self._known, self._held = np.r_[self._known, grow], np.r_[self._held, grow]
            self._poses = _pose_rows(candidates)
        on = candidates.object_ids == proposal
        new = np.flatnonzero(on & ~self._known[:n])
        if len(new):
            self._held[new] = self._holds(candidates[new])
            self._known[new] = True
        return on & self._held[:n]


def _pose_rows(grasps: GraspSet) -> np.ndarray:
    """(N, 12) each grasp's rotation and translation in a row."""
    return np.c_[grasps.rotations.reshape(len(grasps), 9), grasps.translations].astype(np.float64)


def _pads_test(perception: Perception, config: PlanConfig, sections: dict) -> PadsTest:
    """The plan's pads test, sharing the cloud's round bodies."""
    def holds(grasps: GraspSet) -> np.ndarray:
        return pads_hold(grasps, perception.cloud.points, perception.proposals.labels, config.grasp,
                         plane=perception.proposals.plane, round_sections=sections,
                         voxel=perception.cloud.voxel_size)

    return holds


def _round_sections(perception: Perception, config: PlanConfig) -> dict:
    """The round bodies among the proposals, as the generator's and the pads' tests fit them (each
    object's fit depends only on its own points: one fit serves every test of a plan)."""
    return round_sections(perception.cloud.points, perception.proposals.labels, config.grasp,
                          plane=perception.proposals.plane)


def _real_surface(perception: Perception, config: PlanConfig) -> np.ndarray | None:
    """The generator's real-surface marks of the cloud (what every grasp test of a plan shares)."""
    cloud = perception.cloud
    if len(cloud) == 0:
        return None
    return on_real_surface(cloud.points.astype(np.float64), cloud.normals.astype(np.float64),
                           np.zeros(len(cloud), dtype=bool), config.grasp, perception.observation, cloud.voxel_size,
                           perception.proposals.plane, perception.proposals.labels)


def _candidates(perception: Perception, config: PlanConfig, rng: np.random.Generator,
                grasps: GraspSet | None, real_surface: np.ndarray | None, sections: dict) -> GraspSet:
    if grasps is None:
        candidates, _ = generate_grasps(perception.cloud, perception.proposals, config.grasp, rng=rng,
                                        views=perception.observation, real_surface=real_surface,
                                        round_sections=sections)
        return candidates
    from dualgrasp.grasps.objects import assign_objects

    return assign_objects(grasps, perception.cloud, perception.proposals)


def _check_config(config: PlanConfig) -> None:
    if config.method not in METHODS:
        raise InputError(f"unknown method {config.method!r}; methods: {', '.join(METHODS)}", field="--method")
    if config.variant not in ("paper", "roles"):
        raise InputError(f"unknown prompt variant {config.variant!r}; variants: paper, roles", field="--prompt-variant")
    if config.grounding not in ("geometric", "vlm", "masks"):
        raise InputError(f"unknown grounding {config.grounding!r}; choose geometric, vlm or masks", field="--grounding")


def plan_task(obs: Observation | None, task: str, *, reasoner: Reasoner, objects: list[str] | None = None,
              pins: dict[str, int] | None = None, robot: Robot = DEFAULT_ROBOT, config: PlanConfig = PlanConfig(), rng: np.random.Generator,
              grasps: GraspSet | None = None, prepared: Prepared | None = None) -> Plan:
    """Plan which arm grasps which object, where, with which grasp.

    Args:
        obs: The calibrated views (e.g. ``dualgrasp.load_scene(...)`` or live images); None
            when ``prepared`` is given.
        task: The task sentence.
        reasoner: A :class:`~dualgrasp.reasoning.base.Reasoner` (rules, openai, replay).
        objects: Target object names; default: the reasoner extracts them from the task.
        pins: ``{name: mark}``: names pinned to proposal marks (the numbers of the overview image and
            the report), not grounded by the reasoner; a pinned name not in ``objects`` is added.
        robot: The arms and their mounts in the scene's base frame (``dualgrasp.robot.load_robot``;
            default: the built-in rig, docs/robot.md).
        config: Options.
        rng: Randomness (RANSAC, grasp sampling).
        grasps: Candidate grasps from another generator (base frame); default: the built-in one.
        prepared: Perception and candidates from :func:`prepare` (``obs`` and ``grasps`` are
            then not used): plan several methods on one scene without repeating them.

    Raises:
        InputError: bad options, or nothing to plan on (no object, a task naming nothing).
        ReasonerError: the reasoner gave no usable answer.
    """
    start = time.perf_counter()
    _check_config(config)
    pins = dict(pins or {})
    warnings: list[str] = []
    T_rig_base = np.linalg.inv(robot.T_base_rig)
    if prepared is not None:
        perception, candidates, builtin = prepared.perception, prepared.candidates, prepared.builtin
        timings = dict(prepared.timings_s)
        real = prepared.real_surface if prepared.real_surface is not None else _real_surface(perception, config)
        sections = prepared.round_sections if prepared.round_sections is not None \
            else _round_sections(perception, config)
        answers = _ask_reasoner(task, objects, perception, reasoner, config, T_rig_base, pins)
    else:
        if obs is None:
            raise InputError("plan_task needs an observation or a prepared scene", field="obs")
        timings = {}
        builtin = grasps is None
        # A remote reasoner's connection is checked while perception runs (``check_connection``,
        # optional on a reasoner): a server that is not there fails the plan now, not after the
        # grasp generation.
        check = getattr(reasoner, "check_connection", None)
        with ThreadPoolExecutor(max_workers=1) as pool:
            checked = pool.submit(check) if callable(check) else None
            t = time.perf_counter()
            perception = perceive(obs, config.perception, rng=rng)
            timings["perception"] = time.perf_counter() - t
            if checked is not None:
                checked.result()
            # The reasoner's questions (objects, grounding, allocation, cells) need only the
            # proposals: they run in a thread while the grasps are generated, so a VLM's two round
            # trips overlap with the heaviest local step.
            step1 = pool.submit(_ask_reasoner, task, objects, perception, reasoner, config, T_rig_base, pins)
            t = time.perf_counter()
            real = _real_surface(perception, config)
            sections = _round_sections(perception, config)
            candidates = _candidates(perception, config, rng, grasps, real, sections)
            timings["grasps"] = time.perf_counter() - t
            answers = step1.result()
    timings.update(answers.timings)
    names, ground, allocation, plans = answers.names, answers.ground, answers.allocation, answers.plans
    warnings += answers.warnings
    use_regions = config.method in ("ours", "region-only", "part-seg")
    t = time.perf_counter()
    warnings += frame_warnings(perception, config.max_disagreement, refined=config.perception.refine,
                               measured=config.perception.measure,
                               reference=config.perception.reference)
    timings["checks"] = time.perf_counter() - t
    if len(candidates) == 0:
        warnings.append("no grasp candidate on any object")

    # Choice.
    t = time.perf_counter()
    arms: dict[str, ArmPlan | None] = {"left": None, "right": None}
    bimanual = [n for n in names if allocation[n] == "bimanual"]
    mode = "coordinated" if bimanual else ("parallel" if len({allocation[n] for n in names}) > 1 else "single")
    pools: dict[tuple[str, str], np.ndarray] = {}  # (object, hand) -> candidate mask
    # Inverse kinematics per arm, memoised over the candidates (its own random stream, so the
    # grasp sampling below draws the same numbers whatever the IK needed).
    ik_seed = int(rng.integers(2**63))
    # The arms' own collision geometry: against each other (pairs) and the table (the support plane).
    plane = perception.proposals.plane
    table = None if plane is None or plane.tilt_deg > 5 else float(-plane.offset / plane.normal[2])
    scene = obstacles(perception.cloud, perception.proposals, config.grasp, views=perception.observation,
                      real_surface=real)
    # The arms against each other, the table and the objects (their real points: an elbow is not
    # stopped by a veil of flying pixels).
    checker = ArmPairChecker(margin=config.choice.arm_clearance, robot=robot, table_height=table,
                             obstacles=scene.points[scene.real])
    # Each grasp's approach line, checked against the scene (shared by both arms: it is the hand's).
    paths = None if config.approach is None else ApproachPaths(scene, config.approach)
    straight = _straight_enough(robot, config.approach)
    # Dense sampling of the reasoner's cells, with the built-in generator only (grasps given from
    # another generator are the user's choice).
    sampler = _timed(_sampler(perception, config, rng, real, sections), timings) if builtin else None
    holds = PadsVerdicts(_pads_test(perception, config, sections))  # each candidate tested once
    # The arm clear of the table at the grasp, the pre-grasp and on the way between (an elbow can
    # dip into it between two configurations that each clear it), and its upper arm and wrist clear
    # of the objects there too (an arm reaching across must pass over them).
    reach = {h: ArmReach(robot.arms[h], config.choice, np.random.default_rng([ik_seed, k]),
                         valid=lambda qg, qp, w, h=h: checker.clear_of_surroundings(h, qg, w) and
                         checker.clear_of_surroundings(h, qp, 0.08) and straight(h, qg, qp) and
                         all(checker.clear_of_surroundings(h, qp + t * (qg - qp), w) for t in _APPROACH_STEPS),
                         approach=paths)
             for k, h in enumerate(HANDS)}
    planned: list[str] = []
    used: set[str] = set()
    unreachable: set[tuple[str, str]] = set()  # (object, hand): said once, in metres
    for name in names:
        obj = plans[name]
        hands = list(HANDS) if allocation[name] == "bimanual" else [allocation[name]]
        if used & set(hands):
            warnings.append(f"{name}: its arm is already used by another object; not planned")
            continue
        used |= set(hands)
        planned.append(name)
        far = out_of_reach(ground[name].points, robot)
        unreachable |= {(name, h) for h in far}
        for hand in hands:
            if hand in far:
                # No cell can help: say where the object is, in metres, and what to check.
                warnings.append(reach_warning(name, hand, ground[name].points, robot))
                pools[name, hand] = np.zeros(len(candidates), dtype=bool)
                continue
            candidates, pools[name, hand], why = _hand_region(candidates, pools, obj, hand, use_regions, task,
                                                              ground[name], allocation[name], reasoner, holds,
                                                              config, warnings, sampler, reach, T_rig_base)
            if why is not None:
                warnings.append(why)
                unreachable.add((name, hand))
    # Both hands are chosen together (the best-scoring pair clear of each other) whether they
    # hold one object or two: two objects may be close, or share one cluster (a lid on its pot).
    by_hand = {h: n for n in planned for h in (HANDS if allocation[n] == "bimanual" else [allocation[n]])}
    def compatible(i_left: int, i_right: int) -> bool:
        """The two arms clear of each other at their grasps and at their pre-grasps (they
        approach together): in their IK solutions or, failing that, in other configurations of
        the arms for the same poses (which then become the plan's joints)."""
        wl, wr = float(candidates.widths[i_left]), float(candidates.widths[i_right])

        def clear(left, right) -> bool:
            # The arms approach together, interpolating their joints in step (as the executor does):
            # clear at the grasps, the pre-grasps, and on the way between.
            return checker.clear(left[0], right[0], wl, wr) and checker.clear(left[1], right[1], 0.08, 0.08) \
                and all(checker.clear(left[1] + t * (left[0] - left[1]), right[1] + t * (right[0] - right[1]), wl, wr)
                        for t in _APPROACH_STEPS)

        if clear(reach["left"].solution(i_left)[1:], reach["right"].solution(i_right)[1:]):
            return True
        for a, left in enumerate(reach["left"].configurations(i_left)):
            for b, right in enumerate(reach["right"].configurations(i_right)):
                if (a or b) and clear(left, right):  # (0, 0): the solutions, checked above
                    reach["left"].select(i_left, *left)
                    reach["right"].select(i_right, *right)
                    return True
        return False

    # The load-aware ranking: only a re-ranking of the grasps already in the hands' regions (one
    # object in both hands: the pair's own term below).
    cloud_normals = perception.cloud.normals

    def rank() -> np.ndarray:
        """(N,) the load-aware ranking of the grasps in the hands' pools (as they are now)."""
        in_pools = np.logical_or.reduce([m for m in pools.values()] or [np.zeros(len(candidates), bool)])
        return load_scores(candidates, {plans[n].proposal: ground[n].points for n in planned
                                        if allocation[n] != "bimanual"}, plane=plane, mask=in_pools,
                           normals={plans[n].proposal: cloud_normals[ground[n].indices] for n in planned
                                    if allocation[n] != "bimanual"}, config=config.load)

    ranking = rank()
    if len(by_hand) == 2:
        # Two objects: each must hold in its own hand, so the pair is ranked by the product of the
        # hands' rankings (a sum let the hand with the larger scores decide alone: a pot's handle
        # grasps, their ranking a tenth of the lid knob's, were given up down to one that does not
        # hold to keep the knob's best grasp). One object in both hands: the sum, with its pair term.
        two = by_hand["left"] != by_hand["right"]
        pair_factor = None

        def rank_pairs() -> None:
            """The pair search's ranking for the candidates and pools as they are now."""
            nonlocal ranking, pair_factor
            if two:
                ranking = rank()
                return
            # One object in both hands: the pair shares its weight (the plain scores, each times
            # how its pads seat, and the pair's times how well it holds the centre of mass
            # between its hands).
            name = by_hand["left"]
            in_pools = pools[name, "left"] | pools[name, "right"]
            ranking = candidates.scores * seat_factors(
                candidates, {plans[name].proposal: ground[name].points},
                {plans[name].proposal: cloud_normals[ground[name].indices]}, mask=in_pools, config=config.load)
            pair_factor = _pair_load(candidates, ground[name].points, plane, config.load)

        def best_pair() -> tuple[int, int] | None:
            return choose_pair(candidates, pools[by_hand["left"], "left"], pools[by_hand["right"], "right"],
                               config.choice, compatible=compatible, scores=ranking, pair_factor=pair_factor,
                               joint="product" if two else "sum",
                               holds=_pool_holds(candidates, pools, by_hand, plans, holds) if two else None)

        def ask_again(hand: str, feedback: str | None,
                      better: Callable[[tuple[int, int]], bool]) -> tuple[int, int] | None:
            """Step 2 again for ``hand`` with ``feedback``: the pair its new cells give, when
            ``better(pair)``; else None, and the hand's first cells and pool are back. The region
            still wins: the reasoner's new cells are kept only where they help."""
            nonlocal candidates
            name = by_hand[hand]
            obj = plans[name]
            if feedback is None:
                return None
            first, first_pool = list(obj.cells[hand]), pools[name, hand]
            new = _reask(reasoner, task, obj, ground[name], allocation[name], hand, config, T_rig_base,
                         feedback, warnings)
            if not new or set(new) == set(first):
                return None
            obj.cells[hand] = new
            candidates, pools[name, hand] = _region_pool(candidates, pools, obj, hand, use_regions, config,
                                                         warnings, reach, sampler, holds)
            rank_pairs()
            again = best_pair()
            if again is not None and better(again):
                warnings.append(f"{name}: {feedback}; the reasoner chose {new} instead")
                return again
            obj.cells[hand] = first
            pools[name, hand] = _extended(first_pool, len(candidates))
            rank_pairs()
            return None

        rank_pairs()
        pair = best_pair()
        retry = use_regions and config.method == "ours" and not any((n, h) in unreachable for h, n in by_hand.items())
        if pair is None and two and retry:
            # Two objects, and the arms meet at every pair of their grasps (each object lies on
            # the other arm's side, so the arms cross over the table): ask the reasoner again for
            # one hand, naming the cells whose grasps clear the other arm's best grasps; its new
            # cells are kept only if they give a pair. (One object whose hands' grasps are too
            # close together: on the development seeds the grasps that would be far enough apart
            # are blocked by a neighbour, docs/benchmark.md; no cell offers any.)
            for hand in HANDS:
                other = "right" if hand == "left" else "left"
                pair = ask_again(hand, _clash_feedback(candidates, plans[by_hand[hand]], hand,
                                                       pools[by_hand[other], other], ranking, compatible, config,
                                                       reach),
                                 lambda p: True)
                if pair is not None:
                    break
        if pair is not None and two and retry and config.grasp.min_engagement > 0:
            # Two objects, and the arms' clash refused every pair that kept a hand's grasps that
            # hold: the pair found has a grasp whose pads do not hold while its hand's pool has
            # some that do (the other hand's grasps clear none of them). Ask the reasoner again as
            # for arms that cross, naming the cells where a reachable grasp that holds clears the
            # other arm's best grasps that hold; the new cells are kept only if the pair search
            # then finds a pair with more grasps that hold, else the first pair stays.
            held = _pool_holds(candidates, pools, by_hand, plans, holds)
            weak = [h for h, i in zip(HANDS, pair) if not held[i] and (pools[by_hand[h], h] & held).any()]
            first_held = int(held[list(pair)].sum())

            def holds_more(p: tuple[int, int]) -> bool:
                return int(_pool_holds(candidates, pools, by_hand, plans, holds)[list(p)].sum()) > first_held

            for hand in HANDS if weak else ():
                other = "right" if hand == "left" else "left"
                obj = plans[by_hand[hand]]
                theirs = pools[by_hand[other], other]
                again = ask_again(hand, _clash_feedback(candidates, obj, hand,
                                                        theirs & held if (theirs & held).any() else theirs,
                                                        ranking, compatible, config, reach,
                                                        among=_holding(candidates, obj, holds), holding=True),
                                  holds_more)
                if again is not None:
                    pair = again
                    break
                held = _pool_holds(candidates, pools, by_hand, plans, holds)
        if pair is not None:
            for hand, i in zip(HANDS, pair):
                arms[hand] = _arm_plan(candidates, i, by_hand[hand], plans[by_hand[hand]].cells[hand], hand, config,
                                       reach)
        elif any((n, h) in unreachable for h, n in by_hand.items()):
            pass  # the reach warning says why
        elif by_hand["left"] == by_hand["right"]:
            # Say which filter left no pair, in counts and metres (the same candidates and
            # filters as the search): the fix differs (other cells, other grasps, the arms).
            name = by_hand["left"]
            search = pair_search(candidates, pools[name, "left"], pools[name, "right"], config.choice,
                                 scores=ranking)
            warnings.append(f"{name}: no collision-free left/right grasp pair in the chosen regions: "
                            f"{_no_pair_reason(search, plans[name], config.choice)}")
        else:
            warnings.append("no collision-free left/right pair: each arm takes its best grasp alone, in turn")
    for hand, name in by_hand.items():
        if arms[hand] is not None or (len(by_hand) == 2 and by_hand["left"] == by_hand["right"]):
            continue
        pool = pools[name, hand]
        others = [a for a in arms.values() if a is not None]
        for other in others:
            pool = pool & clear_of(candidates, other.grasp, config.choice)
        i = choose_single(candidates, pool, scores=ranking)
        while i is not None and others and not all(
                compatible(*((i, o.grasp) if hand == "left" else (o.grasp, i))) for o in others):
            pool[i] = False  # its arm would hit the other arm: the next best
            i = choose_single(candidates, pool, scores=ranking)
        if i is None:
            if (name, hand) not in unreachable:
                warnings.append(f"{name}: no reachable grasp for the {hand} hand in the chosen region")
            continue
        arms[hand] = _arm_plan(candidates, i, name, plans[name].cells[hand], hand, config, reach)
    checker.close()
    timings["choice"] = time.perf_counter() - t
    survivors = {h: np.flatnonzero(pools[n, h]) for h, n in by_hand.items() if (n, h) in pools}
    wanted = set(by_hand)
    got = {h for h, a in arms.items() if a is not None}
    outcome = "planned" if wanted and got == wanted else ("partial" if got else "no_grasp")
    timings["total"] = time.perf_counter() - start
    return Plan(task=task, method=config.method, reasoner=reasoner.name, variant=config.variant,
                objects=[plans[n] for n in names], allocation=allocation, mode=mode, arms=arms, timings_s=timings,
                warnings=warnings, candidates=candidates, perception=perception, survivors=survivors,
                robot=robot, outcome=outcome)


def _clash_feedback(candidates: GraspSet, obj: ObjectPlan, hand: str, theirs: np.ndarray, ranking: np.ndarray,
                    compatible: Callable[[int, int], bool], config: PlanConfig, reach: dict[str, ArmReach],
                    max_tests: int = 36, per_cell: int = 3, partners: int = 3, among: np.ndarray | None = None,
                    holding: bool = False) -> str | None:
    """The feedback for re-asking ``hand``'s cells on ``obj`` when no pair of the two hands' grasps
    (each hand on its own object) has the arms clear of each other: the cells outside its present
    ones where a reachable grasp of this hand clears the other arm at one of its ``partners`` best
    grasps (``theirs``, (N,) the other hand's pool), or None when there is no such cell. At most ``max_tests`` grasps are tried,
    the best first and ``per_cell`` per cell (each try solves the arm's inverse kinematics and
    checks the two arms against each other: costly). ``among`` (N,): only these of the hand's grasps
    are tried (e.g. those whose pads hold the object); ``holding``: the feedback says the pair the
    arms left has a grasp that does not hold, and offers the cells where grasps that hold clear the
    other arm."""
    if obj.grid is None or not theirs.any():
        return None
    centres = PANDA.contact_centers(candidates)
    mine = _hand_pool(candidates, obj, hand, None, config, reach, among=among)
    mine &= ~obj.grid.in_cells(centres, obj.cells[hand], config.cell_grow)
    idx = np.flatnonzero(mine)
    if not len(idx):
        return None
    best = np.flatnonzero(theirs)
    best = best[np.argsort(-ranking[best], kind="stable")][:partners]
    labels = obj.grid.cells_of(centres[idx])
    tried: dict[str, int] = {}
    clear: dict[str, int] = {}  # cell -> grasps there that clear the other arm
    for k in np.argsort(-candidates.scores[idx], kind="stable"):
        cell = str(labels[k])
        if not cell or tried.get(cell, 0) >= per_cell or sum(tried.values()) >= max_tests:
            continue
        tried[cell] = tried.get(cell, 0) + 1
        i = int(idx[k])
        if any(compatible(i, int(o)) if hand == "left" else compatible(int(o), i) for o in best):
            clear[cell] = clear.get(cell, 0) + 1
    if not clear:
        return None
    cells = sorted(clear, key=lambda c: -clear[c])
    # Each clause names one hand only: the reasoner reads a clause's cells as that hand's. (Not
    # "do not hold": to the rules reasoner that asks for another cell of the same part only.)
    if holding:
        return (f"the {hand} hand's grasps in cell(s) {list(obj.cells[hand])} leave the two arms no pair clear of "
                f"each other in which both grasps hold their objects (the arms would meet); choose other cells if the "
                f"task allows; reachable grasps exist in cell(s) {cells} for the {hand} hand that hold the {obj.name} and "
                f"clear the other arm")
    return (f"the {hand} hand's grasps in cell(s) {list(obj.cells[hand])} leave the two arms no pair clear of "
            f"each other (the arms would meet); choose other cells; reachable grasps exist in cell(s) {cells} "
            f"for the {hand} hand that clear the other arm")


def _pool_holds(candidates: GraspSet, pools: dict, by_hand: dict[str, str], plans: dict[str, ObjectPlan],
                holds: PadsVerdicts) -> np.ndarray:
    """(N,) which grasps in the hands' pools have pads that hold their object (``holds``); False
    elsewhere. The pair search tries pairs whose two grasps hold first: a grasp whose pads do not
    hold is no grasp for its hand while the other hand can take another."""
    out = np.zeros(len(candidates), dtype=bool)
    for hand, name in by_hand.items():
        out |= pools[name, hand] & _holding(candidates, plans[name], holds)
    return out


def _no_pair_reason(search: PairSearch, obj: ObjectPlan, config: ChoiceConfig) -> str:
    """Why the pair search on one object held by both hands found nothing, in counts and metres:
    a hand without a grasp in its cells, the hands' grasps all too close together, the hands
    meeting, or the arms meeting in every pair tried."""
    if not search.left or not search.right:
        if not search.left and not search.right:
            return (f"neither hand has a reachable grasp in its cells (left {obj.cells['left']}, "
                    f"right {obj.cells['right']})")
        hand, other, n = ("left", "right", search.right) if not search.left else ("right", "left", search.left)
        return f"the {hand} hand has no reachable grasp in its cells {obj.cells[hand]} (the {other} hand has {n})"
    grasps = (f"the left hand's {search.left} grasp{'s' * (search.left != 1)} and the right hand's "
              f"{search.right}")
    if not search.apart:
        return (f"{grasps} are at most {search.farthest:.3f} m apart (contact centres), and the hands need more "
                f"than {config.min_hand_distance:.2f} m")
    if not search.clear:
        return (f"{search.apart} pairs of {grasps} are more than {config.min_hand_distance:.2f} m apart, and in each "
                f"the hands come within {config.hand_clearance:.2f} m of each other (fingertips, flange, wrist)")
    tried = f"the best {search.checked}" if search.checked < search.clear else f"all {search.checked}"
    return (f"{search.clear} pairs of {grasps} are more than {config.min_hand_distance:.2f} m apart with the hands "
            f"clear, and in {tried} the arms come within {config.arm_clearance:.2f} m of each other (at the grasps, "
            f"the pre-grasps or on the way between) in every configuration found")


def _pair_load(candidates: GraspSet, points: np.ndarray, plane, config: LoadConfig):
    """``pair_factor`` for :func:`choose_pair` on one object held by both hands (None when the
    load term is off): :func:`~dualgrasp.grasps.load.pair_load_quality` as a ranking factor."""
    if config.weight <= 0 or not len(points):
        return None
    load = estimate_load(points, plane=plane, config=config)

    def factor(li: np.ndarray, ri: np.ndarray) -> np.ndarray:
        left, right = candidates[li], candidates[ri]
        q = pair_load_quality(left, right, load, patch_radii(left, points, config=config),
                              patch_radii(right, points, config=config), config=config)
        return ranking_factor(q, config)

    return factor


def _hand_region(candidates: GraspSet, pools: dict, obj: ObjectPlan, hand: str, use_regions: bool, task: str,
                 prop, arm: str, reasoner: Reasoner, holds: PadsVerdicts, config: PlanConfig,
                 warnings: list[str], sampler: "Sampler | None", reach: dict[str, ArmReach],
                 T_rig_base: np.ndarray) -> tuple[GraspSet, np.ndarray, str | None]:
    """The hand's candidate mask on ``obj`` (see :func:`_region_pool`); when nothing fits its
    cells (method ``ours``), the reasoner is asked again, up to ``max_reasks`` times, told which
    cells failed and in which cells the generator found grasps this hand can reach. The third
    value: why nothing on the whole object can be taken by this arm, when so (with grasps from
    another generator the reasoner is then not asked again), or None."""
    candidates, pool = _region_pool(candidates, pools, obj, hand, use_regions, config, warnings, reach, sampler,
                                    holds)
    if not (use_regions and obj.grid is not None and config.method == "ours"):
        return candidates, pool, None
    if not pool.any() and sampler is not None and not _hand_pool(candidates, obj, hand, None, config, reach).any():
        # The whole-scene generator left this object without a grasp the hand can reach (thin
        # handles and knobs on a large cluster get few samples): sample the object alone, so the
        # feedback below can say where grasps are.
        extra = sampler([obj.proposal], None)
        candidates = _append(candidates, extra, pools)
    # Grasps from another generator, none on the object that this arm can take: no choice of cells
    # can give one (new cells are not sampled), so the reasoner is not asked again. (With the
    # built-in generator it is: the dense sampling of its new cells may find grasps that the
    # sampling of the whole object missed, on a large pot for one.)
    hopeless = sampler is None and not pool.any() and not _hand_pool(candidates, obj, hand, None, config, reach).any()
    tried: list[str] = []
    for _ in range(0 if hopeless else config.max_reasks):
        if pool.any():
            break
        tried += [c for c in obj.cells[hand] if c not in tried]
        feedback = f"no reachable grasp for the {hand} hand fits cell(s) {tried} or the cells around them; choose other cells"
        usable = [c for c in _cells_with_grasps(candidates, obj, hand, config, reach) if c not in tried]
        if usable:
            feedback += f"; reachable grasps exist in cell(s) {usable} for the {hand} hand"
        new = _reask(reasoner, task, obj, prop, arm, hand, config, T_rig_base, feedback, warnings)
        if not new or new == obj.cells[hand]:
            break
        warnings.append(f"{obj.name}: {feedback}; the reasoner chose {new} instead")
        obj.cells[hand] = new
        candidates, pool = _region_pool(candidates, pools, obj, hand, use_regions, config, warnings, reach,
                                        sampler, holds)
    if pool.any() and config.reask_weak and config.grasp.min_engagement > 0:
        candidates, pool = _reask_weak(candidates, pools, pool, obj, hand, use_regions, task, prop, arm, reasoner,
                                       holds, config, warnings, sampler, reach, T_rig_base)
    if not pool.any() and not _hand_pool(candidates, obj, hand, None, config, reach).any():
        # Nothing on the whole object is one this arm can take: say why in numbers, not "in the
        # chosen region".
        return candidates, pool, _arm_cannot_take(candidates, obj, hand, config, reach, sampler is not None)
    return candidates, pool, None


def _arm_cannot_take(candidates: GraspSet, obj: ObjectPlan, hand: str, config: PlanConfig,
                     reach: dict[str, ArmReach], builtin: bool = True) -> str:
    """One line: why no candidate on ``obj`` is one the ``hand`` arm can take, in counts and metres
    (the candidates on it, those passing the quick reach test, the nearest one's distance from the
    shoulder, and how many the other arm's quick test passes; its inverse kinematics is not run
    here, so its random stream stays the plan's)."""
    on = candidates.object_ids == obj.proposal
    if not on.any():
        what = "the grasp generator found no grasp on it, also in the cells it sampled densely (see `dualgrasp " \
            "grasps`)" if builtin else "the grasps given hold none on it, and no choice of cells can give one"
        return f"{obj.name}: {what}; the {hand} hand has no grasp"
    arm = reach[hand].arm
    quick = reachable(candidates, arm, config.choice) & on
    tcp, _ = PANDA.tcp_poses(candidates[np.flatnonzero(on)])
    nearest = float(np.linalg.norm(tcp - arm.shoulder, axis=1).min())
    other = "right" if hand == "left" else "left"
    theirs = int((reachable(candidates, reach[other].arm, config.choice) & on).sum())
    return (f"{obj.name}: the {hand} arm can take none of its {int(on.sum())} candidate grasps: "
            f"{int(quick.sum())} pass the quick reach test (grasp and pre-grasp within {arm.reach:.3f} m of the "
            f"shoulder, not from below or back towards the base; the nearest grasp is {nearest:.2f} m from the "
            f"{hand} shoulder) and none of those solves by inverse kinematics with a clear approach and the arm "
            f"clear of the table (the {other} arm's quick test passes {theirs})")


def _reask(reasoner: Reasoner, task: str, obj: ObjectPlan, prop, arm: str, hand: str, config: PlanConfig,
           T_rig_base: np.ndarray, feedback: str, warnings: list[str]) -> list[str] | None:
    """Step 2 again for one object with ``feedback``: the cells the reasoner now gives ``hand``
    (None when asking failed, said in ``warnings``; how its answer was read goes there too)."""
    req = _cell_request(task, _summary(obj.name, prop, T_rig_base), arm, obj.grid, T_rig_base, config, feedback)
    try:
        again = reasoner.select_cells([req])[0]
    except ReasonerError as exc:
        warnings.append(f"{obj.name}: re-asking the reasoner failed: {exc}")
        return None
    warnings += _notes(obj.name, again)
    return [str(c) for c in (again.cell_robot_left if hand == "left" else again.cell_robot_right)]


def _holding(candidates: GraspSet, obj: ObjectPlan, holds: "PadsVerdicts") -> np.ndarray:
    """(N,) the candidates on ``obj`` whose pads hold it (``holds``); False elsewhere."""
    return holds.holding(candidates, obj.proposal)


def _reask_weak(candidates: GraspSet, pools: dict, pool: np.ndarray, obj: ObjectPlan, hand: str, use_regions: bool,
                task: str, prop, arm: str, reasoner: Reasoner, holds: PadsVerdicts, config: PlanConfig,
                warnings: list[str], sampler: "Sampler | None", reach: dict[str, ArmReach],
                T_rig_base: np.ndarray) -> tuple[GraspSet, np.ndarray]:
    """The hand's cells hold grasps, but none whose pads hold the object (a round body at the
    opening's limit, taken on its near half; the fingertips on a handle's edge): ask the reasoner
    again, naming the cells where reachable grasps that hold are. The region still wins over the
    score: grasps outside the cells the reasoner names are never taken; its new cells are kept only
    if a grasp there holds, else the first cells and their weak grasps stay."""
    held = _holding(candidates, obj, holds)
    if (pool & held).any():
        return candidates, pool
    first, first_pool = list(obj.cells[hand]), pool
    tried = list(first)
    for _ in range(config.max_reasks):
        usable = [c for c in _cells_with_grasps(candidates, obj, hand, config, reach, among=held) if c not in tried]
        if not usable:
            break
        feedback = (f"the grasps for the {hand} hand in cell(s) {tried} do not hold the {obj.name} between the "
                    f"finger pads (it is wider than the hand's opening there, or only the fingertips reach it); "
                    f"choose other cells if the task allows; reachable grasps exist in cell(s) {usable} "
                    f"for the {hand} hand whose pads hold it")
        new = _reask(reasoner, task, obj, prop, arm, hand, config, T_rig_base, feedback, warnings)
        if not new or all(c in tried for c in new):
            break
        obj.cells[hand] = new
        candidates, pool = _region_pool(candidates, pools, obj, hand, use_regions, config, warnings, reach,
                                        sampler, holds)
        first_pool = _extended(first_pool, len(candidates))
        held = _holding(candidates, obj, holds)
        if (pool & held).any():
            warnings.append(f"{obj.name}: {feedback}; the reasoner chose {new} instead")
            return candidates, pool
        tried += [c for c in new if c not in tried]
    if obj.cells[hand] != first:
        warnings.append(f"{obj.name}: no grasp that holds in the cells the reasoner chose again for the {hand} "
                        f"hand; kept {first}")
    obj.cells[hand] = first
    return candidates, first_pool


def _extended(mask: np.ndarray, n: int) -> np.ndarray:
    """(n,) a candidate mask (N,) extended to candidates appended since: they are not in it."""
    return np.r_[mask, np.zeros(n - len(mask), dtype=bool)]


def _append(candidates: GraspSet, extra: GraspSet, pools: dict) -> GraspSet:
    """``candidates`` with ``extra`` appended; the masks in ``pools`` are extended in place."""
    if not len(extra):
        return candidates
    n = len(candidates) + len(extra)
    for k in list(pools):
        pools[k] = _extended(pools[k], n)
    return GraspSet.concatenate([candidates, extra])


def _region_pool(candidates: GraspSet, pools: dict, obj: ObjectPlan, hand: str, use_regions: bool,
                 config: PlanConfig, warnings: list[str], reach: dict[str, ArmReach],
                 sampler: "Sampler | None", holds: "PadsVerdicts | None" = None) -> tuple[GraspSet, np.ndarray]:
    """The hand's candidate mask in its cells: sampled densely there when few fit (with ``holds``,
    few whose pads hold the object), widened to the neighbouring cells (with a warning) when none
    does. ``pools`` of other hands are extended in place when candidates are added."""
    cells = obj.cells[hand] if use_regions else None
    pool = _hand_pool(candidates, obj, hand, cells, config, reach)
    shown = pool & obj.grid.in_cells(PANDA.contact_centers(candidates), cells, config.cell_grow) \
        if use_regions and obj.grid is not None and cells else pool
    if holds is not None and config.grasp.min_engagement > 0 and shown.any():
        # Grasps whose pads do not hold the object are no grasps for the hand (a fork's handle
        # whose every grasp stops its fingertips on the top edge): only those that hold count
        # towards enough, so a region full of weak ones is sampled densely too.
        shown = shown & _holding(candidates, obj, holds)
    if sampler is not None and use_regions and obj.grid is not None and cells and \
            shown.sum() < config.min_region_grasps:
        # Few candidates in the chosen cells: sample the region itself densely (with the built-in
        # generator only: grasps given from another generator are the user's choice).
        extra = sampler([obj.proposal], obj.grid.region(cells))
        if len(extra):
            candidates = _append(candidates, extra, pools)
            pool = _hand_pool(candidates, obj, hand, cells, config, reach)
    if use_regions and not pool.any() and obj.grid is not None and cells:
        wider = _neighbours(obj.grid, cells)
        pool = _hand_pool(candidates, obj, hand, wider, config, reach)
        if pool.any():
            warnings.append(f"{obj.name}: no grasp in cells {cells} for the {hand} hand; widened to {wider}")
    return candidates, pool


@dataclass(frozen=True)
class _Answers:
    """What the reasoner (or a baseline) decided before any grasp is chosen."""

    names: list[str]
    ground: dict
    allocation: dict[str, str]
    plans: dict[str, ObjectPlan]
    timings: dict[str, float]
    warnings: list[str]


def _ask_reasoner(task: str, objects: list[str] | None, perception: Perception, reasoner: Reasoner,
                  config: PlanConfig, T_rig_base: np.ndarray, pins: dict[str, int]) -> _Answers:
    """Target names, their proposals (names no proposal fits are dropped, with a warning), step 1
    (the reasoner's allocation, or the geometric baselines') and step 2 (cells on the gridded crops)."""
    timings = {}
    t = time.perf_counter()
    warnings: list[str] = []
    if objects:
        names = list(objects)
    else:
        extracted = reasoner.extract_objects(task)
        warnings += _notes("objects", extracted)
        names = list(extracted.objects)
    names += [n for n in pins if n not in names]
    if not names:
        raise InputError(f"the task {task!r} names no object to grasp", field="--task")
    marks_image = _marks_image(perception)  # the set-of-marks overview, for grounding and allocation
    ground, missing = _ground(task, names, perception, reasoner, config.grounding, marks_image, T_rig_base, pins,
                              warnings)
    warnings += [f"{n}: not found, so no arm takes it: {why}" for n, why in missing.items()]
    if config.grounding != "geometric" or pins:
        # Groundings the size priors did not make (a VLM's, masks, pins) are kept, but never unsaid
        # when they fail the name's prior beyond the margin.
        from dualgrasp.reasoning.rules import size_prior_check

        for n, prop in ground.items():
            if config.grounding != "geometric" or n in pins:
                why = size_prior_check(n, _summary(n, prop, T_rig_base, sizing=True))
                if why:
                    warnings.append(f"{n}: grounded on mark {prop.id}, but {why}")
    if not objects:
        names = _find_lids(task, names, ground, perception, T_rig_base, pins, warnings)
    names = [n for n in names if n in ground]
    timings["grounding"] = time.perf_counter() - t
    if not names:
        return _Answers([], {}, {}, {}, timings, warnings)
    summaries = tuple(_summary(n, ground[n], T_rig_base) for n in names)
    t = time.perf_counter()
    def nearest(s: ObjectSummary) -> str:
        """Nearest arm; both arms for a wide object (the geometric baselines, and the default of
        an object a reasoner's allocation leaves out)."""
        return "bimanual" if s.extent[0] > config.wide_object else "left" if s.center[1] > 0 else "right"

    if config.method in ("geometry-only", "region-only", "part-seg"):
        # (region-only and part-seg: arms by proximity)
        allocation = {s.name: nearest(s) for s in summaries}
    else:
        given = reasoner.allocate(AllocationRequest(task=task, objects=summaries, image=marks_image))
        warnings += _notes("allocation", given)
        allocation = given.as_dict()
        for s in summaries:
            if s.name not in allocation:
                allocation[s.name] = nearest(s)
                warnings.append(f"{s.name}: the reasoner's allocation gave it no arm; the default gives it "
                                f"'{allocation[s.name]}' (the nearest arm, both when wider than "
                                f"{100 * config.wide_object:.0f} cm)")
        allocation = {s.name: allocation[s.name] for s in summaries}
    timings["allocation"] = time.perf_counter() - t
    # Step 2: cells on gridded crops.
    t = time.perf_counter()
    grids = {n: make_grid(n, ground[n], perception.observation, perception.proposals.plane,
                          cell_size=config.cell_size, min_cells=config.min_cells) for n in names}
    plans = {n: ObjectPlan(n, ground[n].id, np.asarray(ground[n].center), np.asarray(ground[n].extent), grids[n],
                           {"left": [], "right": []}) for n in names}
    use_regions = config.method in ("ours", "region-only", "part-seg")
    if use_regions:
        requests = [_cell_request(task, s, allocation[s.name], grids[s.name], T_rig_base, config)
                    for s in summaries if grids[s.name] is not None]
        if config.method == "part-seg":
            answers = [_generic_part_cells(r) for r in requests]
        else:
            answers = reasoner.select_cells(requests)
        for req, ans in zip(requests, answers):
            warnings += _notes(req.obj.name, ans)
            plans[req.obj.name].cells["left"] = [str(c) for c in ans.cell_robot_left]
            plans[req.obj.name].cells["right"] = [str(c) for c in ans.cell_robot_right]
        if config.method in ("region-only", "part-seg"):
            for name in names:
                plans[name].cells.update(_cells_by_proximity(plans[name], allocation[name], T_rig_base))
    timings["cells"] = time.perf_counter() - t
    return _Answers(names, ground, allocation, plans, timings, warnings)


def _cells_by_proximity(obj: ObjectPlan, arm: str, T_rig_base: np.ndarray) -> dict[str, list[str]]:
    """Give the chosen cells to the arms by where they are: the cell most to the left arm's side
    (largest rig-frame y) to the left hand."""
    chosen = obj.cells["left"] + obj.cells["right"]
    if obj.grid is None or not chosen:
        return obj.cells
    ys = {c: float(T_rig_base[1, :3] @ obj.grid.cells[int(c) - 1].center + T_rig_base[1, 3]) for c in chosen}
    if arm == "bimanual" and len(chosen) >= 2:
        order = sorted(chosen, key=lambda c: -ys[c])
        return {"left": [order[0]], "right": [order[-1]]}
    return {"left": chosen if arm == "left" else [], "right": chosen if arm == "right" else []}


#: The least protrusion that counts as a handle, metres: a finger pad (the grid's smallest cell).
_FINGER_PAD = 0.025


def _part_frame(cells: list) -> tuple[np.ndarray, np.ndarray, float]:
    """``(u, v, pitch)`` of populated cells: their centres along the object's main horizontal
    axis and across it (principal axes of the centres weighted by point count, from their
    weighted mean), and the grid's pitch (median 3-D distance from a centre to the nearest other)."""
    n = np.array([c.num_points for c in cells], dtype=float)
    centres = np.array([c.center for c in cells], dtype=float)
    xy = centres[:, :2] - (n[:, None] * centres[:, :2]).sum(axis=0) / n.sum()
    _, vecs = np.linalg.eigh(np.cov(xy.T, aweights=n))
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    np.fill_diagonal(dist, np.inf)
    return xy @ vecs[:, 1], xy @ vecs[:, 0], float(np.median(dist.min(axis=1)))


def _generic_part_cells(req: CellRequest) -> CellAnswer:
    """Part-seg baseline (the seed's VLPart, found geometrically from the cells' geometry): the
    object's generic part, its handle where it has one, else its body; no task reasoning.

    A handle is a narrow protrusion off the main body: pot and tray handles, a cup's handle, a
    broom's stick stick out along the object's main horizontal axis, beyond its broad body and
    near its centre line. So, in the principal frame of the cell centres (``u`` along the main
    axis, ``v`` across): the *tip* of each end is its cell farthest out along ``u`` and nearest
    the centre line (max ``±u - |v|``); the *broad body* is the cells at least half as far off
    the centre line as the widest one; an end's protrusion is how far its tip lies beyond the
    broad body along ``u``. The object has handles when the two protrusions add up to more than
    half a grid pitch and more than a finger pad (:data:`_FINGER_PAD`): a bowl, a stool's seat or
    an upright bottle protrude no more than their rounded or square outline and the scatter of
    the cell centres give. Absolute thickness is not used: a cell holds a handle and some body,
    and a tray's handle runs across the axis, so its cells are no thinner than the plate's edge.

    One hand: the handle end with the larger protrusion (its tip and the cells there that lie at
    least half as far beyond the broad body), else the most populated cell (the body). Two hands:
    one tip per end (the two handles of a pot or a tray), else the body's cells nearest each arm
    (the most +y and the most -y of the well-populated ones); :func:`_cells_by_proximity` then
    gives them to the arms. Slivers (under 5 % of the fullest cell's points) are ignored.

    Not found: a handle that is not a horizontal protrusion (a drill's grip, upright under its
    body: the chuck sticks out instead), or one hidden behind the body in the crop's view.
    """
    populated = [c for c in req.cells if c.num_points > 0]
    fullest = max(c.num_points for c in populated)
    cells = [c for c in populated if c.num_points >= 0.05 * fullest]
    key = "cell_robot_left" if req.arm == "left" else "cell_robot_right"
    body = max(cells, key=lambda c: c.num_points)
    if len(cells) < 3:
        if req.arm == "bimanual":
            other = min(cells, key=lambda c: c.center[1]) if len(cells) > 1 else body
            far = max(cells, key=lambda c: c.center[1])
            return CellAnswer(objects=[req.obj.name], num_hands_robot=2, cell_robot_left=[far.label],
                              cell_robot_right=[other.label])
        return CellAnswer(objects=[req.obj.name], num_hands_robot=1, **{key: [body.label]})
    u, v, pitch = _part_frame(cells)
    broad = np.abs(v) >= 0.5 * np.abs(v).max()
    ends = []  # (protrusion, tip index, sign) per end of the main axis
    for s in (1.0, -1.0):
        tip = int(np.argmax(s * u - np.abs(v)))
        ends.append((float(s * u[tip] - (s * u[broad]).max()), tip, s))
    has_handle = ends[0][0] + ends[1][0] > max(0.5 * pitch, _FINGER_PAD)
    if req.arm == "bimanual":
        if has_handle:
            first, second = cells[ends[0][1]].label, cells[ends[1][1]].label
        else:
            well = [c for c in cells if c.num_points >= 0.5 * fullest]
            first = max(well, key=lambda c: c.center[1]).label
            second = min(well, key=lambda c: c.center[1]).label
        return CellAnswer(objects=[req.obj.name], num_hands_robot=2, cell_robot_left=[first],
                          cell_robot_right=[second])
    if has_handle:
        protrusion, tip, s = max(ends)
        beyond = s * u - (s * u[broad]).max() >= 0.5 * protrusion
        chosen = [cells[tip].label] + [c.label for c, b in zip(cells, beyond) if b and c.label != cells[tip].label]
    else:
        chosen = [body.label]
    return CellAnswer(objects=[req.obj.name], num_hands_robot=1, **{key: chosen})
