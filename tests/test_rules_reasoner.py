"""The rules reasoner: extraction, allocation, cell selection and grounding (no simulator).

Cell geometry comes from an exact ray cast of the simulator's own part-labelled objects
(:mod:`dualgrasp.sim.objects`, no pybullet) seen from the two simulated cameras, gridded like the
planner's crops; each cell keeps the part labels of its pixels, so a test can check which part a
chosen cell covers. A few hand-made grids pin the rules down exactly.
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from dualgrasp.geometry.camera import intrinsics_from_fov, look_at
from dualgrasp.geometry.primitives import sample_surface
from dualgrasp.geometry.proposals import oriented_box
from dualgrasp.reasoning.base import (
    AllocationRequest,
    CellGeometry,
    CellRequest,
    GroundingRequest,
    ObjectSummary,
    Reasoner,
    ReasonerError,
)
from dualgrasp.reasoning.rules import KINDS, RulesReasoner, kind_of, lid_knob, lid_on, lids_to_find
from dualgrasp.reasoning.validate import check_allocation, check_cells, check_grounding
from dualgrasp.sim.objects import _box, _cyl, build_object
from dualgrasp.sim.parts import ObjectSpec, PartSpec
from dualgrasp.sim.tasks import load_task, task_ids

# ----------------------------------------------------------------------------------------------
# Helpers

#: (longest horizontal, shorter horizontal, height), metres, for kinds outside the simulator.
EXTENTS = {
    "jar": (0.09, 0.09, 0.12), "kettle": (0.22, 0.15, 0.20), "box": (0.40, 0.30, 0.25), "book": (0.24, 0.17, 0.03),
    "knife": (0.22, 0.02, 0.015), "spoon": (0.18, 0.04, 0.02), "sponge": (0.10, 0.07, 0.03),
    "plate": (0.26, 0.26, 0.025), "pan": (0.45, 0.26, 0.05), "can": (0.066, 0.066, 0.12),
    "small box": (0.10, 0.08, 0.06), "watermelon": (0.26, 0.22, 0.22), "screwdriver": (0.18, 0.03, 0.03),
    "hammer": (0.30, 0.10, 0.03), "basket": (0.35, 0.25, 0.20), "chair": (0.45, 0.42, 0.50),
}


def extent_of(kind: str) -> np.ndarray:
    if kind in EXTENTS:
        return np.array(EXTENTS[kind], dtype=float)
    e = build_object(kind, np.random.default_rng(0), randomize=False).meta["extent"]
    return np.array([max(e[0], e[1]), min(e[0], e[1]), e[2]])


def summary(name: str, kind: str | None = None, x: float = 0.5, y: float = 0.0, proposal: int = 0,
            extent=None, z0: float = 0.0) -> ObjectSummary:
    ext = np.asarray(extent if extent is not None else extent_of(kind or name), dtype=float)
    return ObjectSummary(name=name, proposal=proposal, center=np.array([x, y, z0 + ext[2] / 2]), extent=ext)


def allocate(task: str, objects: list[ObjectSummary]) -> dict[str, str]:
    r = RulesReasoner()
    req = AllocationRequest(task=task, objects=tuple(objects))
    ans = r.allocate(req)
    assert check_allocation(req, ans) is None
    return ans.as_dict()


# Exact renderer of sim objects: the two cameras of docs/simulation.md.
W, H = 640, 480
K = intrinsics_from_fov(W, H, 55.0)
CAMERAS = {"front_left": look_at(np.array([0.30, 0.62, 0.62]), np.array([0.55, 0.0, 0.03])),
           "front_right": look_at(np.array([0.30, -0.62, 0.62]), np.array([0.55, 0.0, 0.03]))}


def place(kind: str, x: float, y: float, yaw_deg: float, z: float = 0.0, seed: int | None = None, **overrides):
    """A sim object at (x, y) turned by ``yaw_deg``: nominal sizes, or randomized ones with ``seed``."""
    spec = build_object(kind, np.random.default_rng(seed or 0), randomize=seed is not None,
                        overrides=overrides or None)
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x, y, z]
    return spec, T


def cell_request(task: str, arm: str, objects, target=(0,), camera: str = "front_left", cell: float = 0.045,
                 name: str | None = None, variant: str = "roles", feedback: str | None = None, pad: float = 0.0):
    """Ray-cast ``objects`` (all occlude) from ``camera``, grid the ``target`` objects' pixels into
    cells of about ``cell`` metres, and return the CellRequest and the part labels per cell.

    ``camera="best"`` takes the view that sees most of the target. As in
    :func:`dualgrasp.reasoning.grid.make_grid`, the grid has ``ceil(size / cell - 0.25)`` cells per
    axis (1 to 8) and spans the mask's box widened by ``pad`` of its size on each side.
    """
    if camera == "best":
        views = [cell_request(task, arm, objects, target, cam, cell, name, variant, feedback, pad) for cam in CAMERAS]
        return max(views, key=lambda v: sum(sum(c.values()) for c in v[1].values()))
    T_cam = CAMERAS[camera]
    shapes, labels = [], []
    for k, (spec, T) in enumerate(objects):
        for part, prims in spec.primitives(T).items():
            for s in prims:
                shapes.append(s)
                labels.append((k, part))
    surface = np.concatenate([sample_surface(s, 0.004)[0] for s, (k, _) in zip(shapes, labels) if k in target])
    center, axes, extent = oriented_box(surface, up=np.array([0.0, 0.0, 1.0]))
    R, t = T_cam[:3, :3], T_cam[:3, 3]
    pc = (surface - t) @ R
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    u0, u1 = int(max(0, np.floor(u.min()) - 3)), int(min(W - 1, np.ceil(u.max()) + 3))
    v0, v1 = int(max(0, np.floor(v.min()) - 3)), int(min(H - 1, np.ceil(v.max()) + 3))
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1, dtype=float), np.arange(v0, v1 + 1, dtype=float))
    d = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], -1).reshape(-1, 3) @ R.T
    ts = np.stack([s.raycast(np.broadcast_to(t, d.shape), d) for s in shapes])
    idx = np.argmin(ts, axis=0)
    depth = ts[idx, np.arange(len(idx))]
    obj_of = np.array([k for k, _ in labels])
    part_of = np.array([p for _, p in labels])
    on = np.isfinite(depth) & np.isin(obj_of[idx], target)
    pts = t + d[on] * depth[on][:, None]
    parts = part_of[idx[on]]
    pu, pv = uu.ravel()[on], vv.ravel()[on]
    cu0, cu1, cv0, cv1 = pu.min(), pu.max() + 1, pv.min(), pv.max() + 1
    z = float(np.median(depth[on]))
    rows = int(np.clip(np.ceil((cv1 - cv0) * z / K[1, 1] / cell - 0.25), 1, 8))
    cols = int(np.clip(np.ceil((cu1 - cu0) * z / K[0, 0] / cell - 0.25), 1, 8))
    du, dv = (max(6, int(pad * (cu1 - cu0))), max(6, int(pad * (cv1 - cv0)))) if pad else (0, 0)
    cu0, cu1, cv0, cv1 = cu0 - du, cu1 + du, cv0 - dv, cv1 + dv
    r = np.minimum(((pv - cv0) * rows / (cv1 - cv0)).astype(int), rows - 1)
    c = np.minimum(((pu - cu0) * cols / (cu1 - cu0)).astype(int), cols - 1)
    cells, cell_parts = [], {}
    for i in range(rows):
        for j in range(cols):
            m = (r == i) & (c == j)
            label = str(i * cols + j + 1)
            names, counts = np.unique(parts[m], return_counts=True)
            cell_parts[label] = Counter(dict(zip(names.tolist(), counts.tolist())))
            if not m.any():
                cells.append(CellGeometry(label, i, j, 0, np.full(3, np.nan), np.nan, np.nan, np.nan, np.nan))
                continue
            p = pts[m]
            ctr = p.mean(axis=0)
            s = p @ axes[:, 1]
            cells.append(CellGeometry(label, i, j, int(m.sum()), ctr, float(p[:, 2].max()), float(p[:, 2].min()),
                                      float(np.linalg.norm(ctr[:2] - center[:2])), float(s.max() - s.min())))
    obj = ObjectSummary(name or objects[target[0]][0].kind, 0, center, extent)
    req = CellRequest(task=task, obj=obj, arm=arm, image=np.zeros((4, 4, 3), np.uint8), rows=rows, cols=cols,
                      cells=tuple(cells), image_right_in_rig=R[:, 0], variant=variant, feedback=feedback)
    return req, cell_parts


def select(req: CellRequest, reasoner: RulesReasoner | None = None):
    r = reasoner or RulesReasoner()
    ans = r.select_cells([req])[0]
    assert check_cells(req, ans) is None, check_cells(req, ans)
    return ans


def dominant(parts: dict[str, Counter], label: str) -> str:
    return parts[label].most_common(1)[0][0]


def cell_y(req: CellRequest, label: str) -> float:
    return float(req.cells[req.labels.index(label)].center[1])


def grid(rows: int, cols: int, spec: dict[tuple[int, int], dict], obj: ObjectSummary) -> tuple[CellGeometry, ...]:
    """A hand-made grid: ``spec[(row, col)]`` gives n, y, top, bottom, radial, thickness and optionally
    across (x = obj's)."""
    cells = []
    for i in range(rows):
        for j in range(cols):
            label = str(i * cols + j + 1)
            s = spec.get((i, j))
            if s is None:
                cells.append(CellGeometry(label, i, j, 0, np.full(3, np.nan), np.nan, np.nan, np.nan, np.nan))
                continue
            ctr = np.array([s.get("x", obj.center[0]), s["y"], (s["top"] + s["bottom"]) / 2])
            cells.append(CellGeometry(label, i, j, s["n"], ctr, s["top"], s["bottom"], s["radial"], s["thick"],
                                      s.get("across", np.nan)))
    return tuple(cells)


def hand_request(task, arm, obj, rows, cols, spec, variant="roles", feedback=None) -> CellRequest:
    return CellRequest(task=task, obj=obj, arm=arm, image=np.zeros((4, 4, 3), np.uint8), rows=rows, cols=cols,
                       cells=grid(rows, cols, spec, obj), image_right_in_rig=np.array([0.0, -1.0, 0.0]),
                       variant=variant, feedback=feedback)


# ----------------------------------------------------------------------------------------------
# Protocol, vocabulary


def test_is_a_reasoner_with_a_transcript():
    r = RulesReasoner()
    assert isinstance(r, Reasoner)
    assert r.name == "rules"
    assert r.transcript.entries == []


def test_kind_of_maps_synonyms_and_phrases():
    assert kind_of("water bottle") == "bottle"
    assert kind_of("flask") == "bottle"
    assert kind_of("Mug") == "cup"
    assert kind_of("glasses") == "cup"
    assert kind_of("saucepan") == "pot"
    assert kind_of("hand broom") == "broom"
    assert kind_of("cordless drill") == "drill"
    assert kind_of("platter") == "tray"
    assert kind_of("chair") == "stool"
    assert kind_of("red mug") == "cup"
    assert kind_of("cover") == "lid"
    assert kind_of("gizmo") is None
    names = [s for k in KINDS for s in k.synonyms]
    assert len(names) == len(set(names)), "a synonym names two kinds"


# ----------------------------------------------------------------------------------------------
# Extraction

EXTRACTION = [
    ("Stir the vegetables in the bowl with the fork", ["bowl", "fork"]),
    ("Pick up the pot", ["pot"]),
    ("Open the pot", ["pot"]),  # the lid comes from the geometry (lids_to_find, lid_on, lid_knob)
    ("Open the bottle", ["bottle"]),
    ("Pour from the bottle into the cup", ["bottle", "cup"]),
    ("Sweep the table with the hand broom", ["hand broom"]),
    ("Pick up the drill", ["drill"]),
    ("Hand the tray over to the person", ["tray"]),
    ("Hand the stool over to the person", ["stool"]),
    ("Use the fork to stir the bowl", ["fork", "bowl"]),
    ("With the hand broom, sweep the table", ["hand broom"]),
    ("Grab the cordless drill", ["cordless drill"]),
    ("Lift the saucepan", ["saucepan"]),
    ("Uncover the casserole", ["casserole"]),
    ("Unscrew the cap of the water bottle", ["water bottle"]),
    ("Carry the platter to the person", ["platter"]),
    ("Fill the mug from the bottle", ["mug", "bottle"]),
    ("Take the lid off the pot", ["lid", "pot"]),
    ("Pour the soup from the saucepan into the bowls", ["saucepan", "bowl"]),
    ("Brush the crumbs off the table with the brush", ["brush"]),
    ("Can you open the can?", ["can"]),
    ("Drill a hole in the box with the drill", ["box", "drill"]),
    ("Hand me the glass of water", ["glass"]),
    ("Put the forks and knives in the dish", ["fork", "knife", "dish"]),
    ("Give the robot's flask to the person", ["flask"]),
    ("Pick up the red apple", ["apple"]),
    ("Pour water into the kettle, then hold the mug", ["kettle", "mug"]),
    ("Cover the pot with the lid", ["pot", "lid"]),
]


@pytest.mark.parametrize("sentence,expected", EXTRACTION, ids=[s for s, _ in EXTRACTION])
def test_extract_objects(sentence, expected):
    r = RulesReasoner()
    assert r.extract_objects(sentence).objects == expected
    entry = r.transcript.entries[-1]
    assert entry["step"] == "extract" and entry["parsed"] == {"objects": expected} and entry["response"]


def test_extract_nothing_graspable_raises():
    r = RulesReasoner()
    with pytest.raises(ReasonerError):
        r.extract_objects("Wave to the person")
    assert r.transcript.entries[-1]["error"]


# ----------------------------------------------------------------------------------------------
# Allocation: the nine benchmark tasks


def _task_objects(task_id: str, side: int) -> list[ObjectSummary]:
    """The task's target objects at plausible places; ``side`` mirrors the layout (+1 / -1) and,
    for two objects, swaps which one is on the robot's left."""
    task = load_task(task_id)
    targets = [o for o in task.objects if o.target]
    out, centres = [], {}
    for k, o in enumerate(targets):
        if o.on is not None:  # the lid on its pot: same xy, resting on the pot's top
            base = centres[o.on]
            out.append(summary(o.name, o.kind, base[0], base[1], proposal=k, z0=0.12))
            continue
        lo, hi = o.place.y
        if len(targets) == 1 or any(t.on for t in targets):
            y = hi * 0.8 if side > 0 else lo * 0.8
        else:
            y = (hi if (k == 0) == (side > 0) else lo) * 0.7
        x = float(np.mean(o.place.x))
        centres[o.name] = (x, y)
        out.append(summary(o.name, o.kind, x, y, proposal=k))
    return out


@pytest.mark.parametrize("side", [1, -1], ids=["mirror+", "mirror-"])
@pytest.mark.parametrize("task_id", task_ids())
def test_benchmark_allocation_matches_ground_truth(task_id, side):
    task = load_task(task_id)
    objects = _task_objects(task_id, side)
    truth = {name: t.arm for name, t in task.strategy.objects.items()}
    assert allocate(task.sentence, objects) == truth


@pytest.mark.parametrize("task_id", task_ids())
def test_benchmark_pipeline_names_from_extraction(task_id):
    """Extracted names (e.g. 'hand broom') allocate like the task file's names, kind by kind."""
    task = load_task(task_id)
    r = RulesReasoner()
    names = r.extract_objects(task.sentence).objects
    for n in lids_to_find(task.sentence, names):  # the planner adds the lid it finds in the geometry
        names.insert(names.index(n) + 1, "lid")
    truth = {kind_of(name): t.arm for name, t in task.strategy.objects.items()}
    assert sorted(kind_of(n) for n in names) == sorted(truth)
    objects = [summary(n, kind_of(n), 0.5, 0.1 * (-1) ** k, proposal=k) for k, n in enumerate(names)]
    got = allocate(task.sentence, objects)
    assert {kind_of(n): a for n, a in got.items()} == truth


# ----------------------------------------------------------------------------------------------
# Allocation: other phrasings, synonyms, objects

L, R = +0.15, -0.15  # object positions on the robot's left / right

PHRASINGS = [
    ("Use the fork to stir the bowl", [("fork", "fork", L), ("bowl", "bowl", R)], {"fork": "right", "bowl": "left"}),
    ("With the hand broom, sweep the table", [("hand broom", "broom", L)], {"hand broom": "right"}),
    ("Grab the cordless drill", [("cordless drill", "drill", L)], {"cordless drill": "right"}),
    ("Lift the saucepan", [("saucepan", "pot", L)], {"saucepan": "bimanual"}),
    ("Unscrew the cap of the water bottle", [("water bottle", "bottle", R)], {"water bottle": "bimanual"}),
    ("Carry the platter to the person", [("platter", "tray", L)], {"platter": "bimanual"}),
    ("Fill the mug from the bottle", [("mug", "cup", R), ("bottle", "bottle", L)], {"mug": "left", "bottle": "right"}),
    ("Pour water from the kettle into the glass", [("kettle", "kettle", L), ("glass", "cup", R)],
     {"kettle": "right", "glass": "left"}),
    ("Stir the soup in the saucepan with the spoon", [("saucepan", "pot", R), ("spoon", "spoon", L)],
     {"saucepan": "left", "spoon": "right"}),
    ("Hold the cup while I pour from the bottle", [("cup", "cup", R), ("bottle", "bottle", L)],
     {"cup": "left", "bottle": "right"}),
    ("Take the lid off the saucepan", [("lid", "lid", L), ("saucepan", "pot", L)], {"lid": "right", "saucepan": "left"}),
    ("Put the lid on the pot", [("lid", "lid", L), ("pot", "pot", R)], {"lid": "right", "pot": "left"}),
    ("Open the jar", [("jar", "jar", L)], {"jar": "bimanual"}),
    ("Twist the cap off the flask", [("flask", "bottle", L)], {"flask": "bimanual"}),
    ("Cut the bread with the knife", [("knife", "knife", L)], {"knife": "right"}),
    ("Wipe the plate with the sponge", [("plate", "plate", R), ("sponge", "sponge", L)],
     {"plate": "left", "sponge": "right"}),
    ("Drill a hole in the box with the drill", [("box", "box", R), ("drill", "drill", L)],
     {"box": "left", "drill": "right"}),
    ("Put the fork in the bowl", [("fork", "fork", L), ("bowl", "bowl", R)], {"fork": "right", "bowl": "left"}),
    ("Pick up the box", [("box", "box", L)], {"box": "bimanual"}),
    ("Pick up the small box", [("small box", "small box", L)], {"small box": "left"}),
    ("Pick up the mug", [("mug", "cup", L)], {"mug": "left"}),
    ("Pick up the mug", [("mug", "cup", R)], {"mug": "right"}),
    ("Pick up the book", [("book", "book", L)], {"book": "left"}),
    ("Pick up the watermelon", [("watermelon", "watermelon", L)], {"watermelon": "bimanual"}),
    ("Pick up the cup and the bottle", [("cup", "cup", L), ("bottle", "bottle", R)], {"cup": "left", "bottle": "right"}),
    ("Pick up the cup and the bottle", [("cup", "cup", R), ("bottle", "bottle", L)], {"cup": "right", "bottle": "left"}),
    ("Hold the bottle", [("bottle", "bottle", R)], {"bottle": "left"}),
    ("Steady the pot", [("pot", "pot", R)], {"pot": "left"}),
    ("Hand me the mug", [("mug", "cup", L)], {"mug": "right"}),
    ("Pick up the fork", [("fork", "fork", L)], {"fork": "right"}),
    ("Move the chair", [("chair", "chair", R)], {"chair": "bimanual"}),
    ("Pick up the frying pan", [("frying pan", "pan", L)], {"frying pan": "left"}),
    ("Scrub the pan with the brush", [("pan", "pan", R), ("brush", "broom", L)], {"pan": "left", "brush": "right"}),
    ("Scoop rice from the pot with the ladle", [("pot", "pot", R), ("ladle", "spoon", L)],
     {"pot": "left", "ladle": "right"}),
    ("Pick up the mug with your left hand", [("mug", "cup", R)], {"mug": "left"}),
    ("Lift the bottle with both hands", [("bottle", "bottle", R)], {"bottle": "bimanual"}),
    ("Pick up the box with one hand", [("box", "box", R)], {"box": "right"}),
    ("Hold the cup with the right hand and the bottle with the left hand",
     [("cup", "cup", L), ("bottle", "bottle", R)], {"cup": "right", "bottle": "left"}),
    ("Open the pot", [("pot", "pot", L)], {"pot": "bimanual"}),  # no separate lid: one holds, one lifts
    ("Give the stool to the person", [("stool", "stool", L)], {"stool": "bimanual"}),
    ("Pick up the screwdriver", [("screwdriver", "screwdriver", L)], {"screwdriver": "right"}),
    ("Pick up the bottle by its cap", [("bottle", "bottle", L)], {"bottle": "left"}),  # holding, not opening
    ("Cover the pot with the lid", [("pot", "pot", L), ("lid", "lid", R)], {"pot": "left", "lid": "right"}),
    ("Remove the cork from the wine bottle", [("wine bottle", "bottle", R)], {"wine bottle": "bimanual"}),
]


@pytest.mark.parametrize("sentence,objects,expected", PHRASINGS, ids=[f"{s} {o[0][2]:+.2f}" for s, o, _ in PHRASINGS])
def test_allocation_generalises(sentence, objects, expected):
    summaries = [summary(n, k, 0.5, y, proposal=i) for i, (n, k, y) in enumerate(objects)]
    assert allocate(sentence, summaries) == expected


def test_allocation_transcript_names_the_rules():
    r = RulesReasoner()
    req = AllocationRequest("Pour from the bottle into the cup", (summary("bottle", y=L), summary("cup", y=R, proposal=1)))
    ans = r.allocate(req)
    assert ans.as_dict() == {"bottle": "right", "cup": "left"}
    e = r.transcript.entries[-1]
    assert e["step"] == "allocate" and e["error"] is None
    assert "poured from" in e["response"] and "receives" in e["response"]
    assert e["parsed"] == ans.model_dump()


def test_allocation_is_deterministic():
    req = AllocationRequest("Stir the vegetables in the bowl with the fork",
                            (summary("bowl", y=-0.1), summary("fork", y=0.2, proposal=1)))
    assert RulesReasoner().allocate(req) == RulesReasoner().allocate(req)


# ----------------------------------------------------------------------------------------------
# Cells on rendered objects

BOTH = ["front_left", "front_right"]


@pytest.mark.parametrize("cell", [0.045, 0.08, 0.03])
@pytest.mark.parametrize("camera", BOTH)
def test_cells_open_bottle_body_and_cap(camera, cell):
    req, parts = cell_request("Open the bottle", "bimanual", [place("bottle", 0.5, 0.1, 30)], camera=camera, cell=cell)
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert parts[right]["cap"] >= 0.5 * max(p["cap"] for p in parts.values()) > 0  # two top cells may share it
    assert dominant(parts, left) == "body" and parts[left]["cap"] == 0


@pytest.mark.parametrize("camera", BOTH)
def test_cells_for_both_hands_keep_the_distance_the_planner_needs(camera):
    """On a coarse grid the bottle's fullest body cell is next to the cap's: two hands there are
    closer than the pair choice allows (``min_hand_distance``), and the plan gets no pair. Told the
    distance, the rules keep the body hand that far from the cap hand, still on the body."""
    from dataclasses import replace

    req, parts = cell_request("Open the bottle", "bimanual", [place("bottle", 0.5, 0.1, 30)], camera=camera, cell=0.08)
    centre = {c.label: c.center for c in req.cells}

    def apart(ans) -> float:
        return float(np.linalg.norm(centre[ans.cell_robot_left[0]] - centre[ans.cell_robot_right[0]]))

    assert apart(select(req)) < 0.10  # not told: the cells are too close (not vacuous)
    ans = select(replace(req, min_hand_distance=0.10))
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert apart(ans) >= 0.10
    assert dominant(parts, left) == "body" and parts[left]["cap"] == 0 and parts[right]["cap"] > 0


@pytest.mark.parametrize("camera", BOTH)
def test_cells_paper_variant_balances_a_bottle_and_misses_the_cap(camera):
    """The paper's rule: two cells on opposite sides for balance. For opening it is wrong: no cap."""
    objs = [place("bottle", 0.5, 0.1, 30)]
    req, parts = cell_request("Open the bottle", "bimanual", objs, camera=camera, cell=0.035, variant="paper")
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert cell_y(req, left) >= cell_y(req, right)
    assert parts[left]["cap"] == 0 and parts[right]["cap"] == 0
    a, b = (req.cells[req.labels.index(x)] for x in (left, right))
    assert a.col != b.col  # opposite sides of the bottle
    roles, _ = cell_request("Open the bottle", "bimanual", objs, camera=camera, cell=0.035)
    ans2 = select(roles)
    assert parts[ans2.cell_robot_right[0]]["cap"] > 0


@pytest.mark.parametrize("cell", [0.045, 0.08])
@pytest.mark.parametrize("camera", BOTH)
def test_cells_pour_holds_the_bottle_body(camera, cell):
    req, parts = cell_request("Pour from the bottle into the cup", "right", [place("bottle", 0.5, -0.1, 30)],
                              camera=camera, cell=cell)
    ans = select(req)
    (right,) = ans.cell_robot_right
    assert ans.cell_robot_left == []
    assert dominant(parts, right) == "body" and parts[right]["cap"] == 0


@pytest.mark.parametrize("yaw", [60, 180])
@pytest.mark.parametrize("camera", BOTH)
def test_cells_cup_is_held_by_body_or_handle(camera, yaw):
    req, parts = cell_request("Pour from the bottle into the cup", "left", [place("cup", 0.5, 0.1, yaw)], camera=camera)
    (left,) = select(req).cell_robot_left
    assert dominant(parts, left) in ("body", "handle")


def test_cells_cup_takes_a_visible_handle():
    cup = summary("cup", y=0.1)
    body = dict(n=600, radial=0.025, thick=0.06)
    spec = {(r, c): dict(body, y=0.08 + 0.02 * c, top=0.1 - 0.05 * r, bottom=0.05 - 0.05 * r + 0.0)
            for r in range(2) for c in range(2)}
    spec[(0, 2)] = dict(n=300, y=0.16, top=0.085, bottom=0.05, radial=0.055, thick=0.012)  # the handle
    spec[(1, 2)] = dict(n=60, y=0.16, top=0.05, bottom=0.015, radial=0.05, thick=0.012)
    req = hand_request("Pour from the bottle into the cup", "left", cup, 2, 3, spec)
    r = RulesReasoner()
    assert select(req, r).cell_robot_left == ["3"]
    assert "handle" in r.transcript.entries[-1]["response"]


@pytest.mark.parametrize("cell", [0.045, 0.08])
@pytest.mark.parametrize("yaw", [20, 200, 90, -90])
@pytest.mark.parametrize("camera", BOTH)
def test_cells_fork_handle_end(camera, yaw, cell):
    req, parts = cell_request("Stir the vegetables in the bowl with the fork", "right",
                              [place("fork", 0.5, -0.1, yaw)], camera=camera, cell=cell)
    (right,) = select(req).cell_robot_right
    assert dominant(parts, right) == "handle"
    if sum(c.num_points > 0 for c in req.cells) > 1:  # foreshortened along the view, a fork may fill one cell
        assert parts[right]["tines"] <= 0.15 * sum(parts[right].values())  # coarse cells mix a little


@pytest.mark.parametrize("flip", [False, True])
def test_cells_fork_handle_end_beside_a_merged_neighbour(flip):
    """Issue 14 (development stir 51): the fork's proposal held the side of a cup standing by its
    tines (end tops 6.1 cm against 2.1), so that end read the higher one, the handle's by the
    flat-head rule, and the hand took the cup's handle. Cells taller than any fork (its size
    prior's height, 3.5 cm) are a neighbour's, not the fork's: its handle end is found among the
    others. A fork lying along y, its handle at one end (1.8 cm high, 1.2 cm thick), its flat tines
    at the other (0.6-0.8 cm high, 2.5 cm across), a cup's side (6.1 cm high) beyond the tines."""
    fork = summary("fork", extent=(0.18, 0.05, 0.061))
    cols = [dict(n=150, top=0.018, bottom=0.002, thick=0.012)] * 3 \
        + [dict(n=200, top=0.008, bottom=0.0, thick=0.025), dict(n=220, top=0.006, bottom=0.0, thick=0.027),
           dict(n=180, top=0.061, bottom=0.0, thick=0.035)]  # the last: the cup's side
    if flip:
        cols = cols[::-1]
    spec = {(0, c): dict(cols[c], y=-0.075 + 0.03 * c, radial=abs(-0.075 + 0.03 * c)) for c in range(6)}
    req = hand_request("Stir the vegetables in the bowl with the fork", "right", fork, 1, 6, spec)
    r = RulesReasoner()
    (right,) = select(req, r).cell_robot_right
    handle = {"5", "6"} if flip else {"1", "2"}
    assert right in handle, (right, r.transcript.entries[-1]["response"])
    assert "tool handle end" in r.transcript.entries[-1]["response"]


@pytest.mark.parametrize("cell", [0.045, 0.08])
@pytest.mark.parametrize("yaw", [0, 180, 90, -135])
@pytest.mark.parametrize("camera", BOTH)
def test_cells_broom_handle_end(camera, yaw, cell):
    req, parts = cell_request("Sweep the table with the hand broom", "right", [place("broom", 0.5, 0.0, yaw)],
                              camera=camera, cell=cell, name="hand broom")
    (right,) = select(req).cell_robot_right
    assert dominant(parts, right) == "handle"
    if sum(c.num_points > 0 for c in req.cells) > 1:
        assert parts[right]["brush"] <= 0.15 * sum(parts[right].values())  # coarse cells mix a little


@pytest.mark.parametrize("camera,yaw", [("front_left", 0), ("front_left", -60), ("front_right", 0),
                                        ("front_right", 120), ("front_right", -60)])
def test_cells_drill_grip(camera, yaw):
    req, parts = cell_request("Pick up the drill", "right", [place("drill", 0.5, 0.1 if yaw >= 0 else -0.1, yaw)],
                              camera=camera)
    (right,) = select(req).cell_robot_right
    assert dominant(parts, right) == "handle"


@pytest.mark.parametrize("camera", BOTH)
@pytest.mark.parametrize("kind,task", [("pot", "Pick up the pot"), ("tray", "Hand the tray over to the person")])
@pytest.mark.parametrize("yaw", [10, 190])
def test_cells_bimanual_handles_each_hand_on_its_side(kind, task, yaw, camera):
    """Left hand on the +y handle, right hand on the -y one, whatever the part is called: at 190 deg
    the object's 'left_handle' is on the -y side and belongs to the right hand."""
    req, parts = cell_request(task, "bimanual", [place(kind, 0.52, 0.0, yaw)], camera=camera)
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    yc = float(req.obj.center[1])
    assert cell_y(req, left) > yc > cell_y(req, right)
    plus_y, minus_y = ("left_handle", "right_handle") if yaw == 10 else ("right_handle", "left_handle")
    # The camera on the robot's left sees the +y handle whole, the one on its right the -y handle.
    if camera == "front_left":
        assert dominant(parts, left) == plus_y
        assert parts[right][minus_y] > 0 or dominant(parts, right) in ("body", "platform")
    else:
        assert dominant(parts, right) == minus_y
        assert parts[left][plus_y] > 0 or dominant(parts, left) in ("body", "platform")
    assert parts[left][minus_y] == 0 and parts[right][plus_y] == 0


@pytest.mark.parametrize("cell", [0.045, 0.08])
@pytest.mark.parametrize("camera", BOTH)
@pytest.mark.parametrize("yaw", [10, -20, 90])
def test_cells_stool_seat_sides(camera, yaw, cell):
    req, parts = cell_request("Hand the stool over to the person", "bimanual", [place("stool", 0.55, 0.0, yaw)],
                              camera=camera, cell=cell)
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert dominant(parts, left) == "seat" and dominant(parts, right) == "seat"
    yc = float(req.obj.center[1])
    assert cell_y(req, left) > yc + 0.05 and cell_y(req, right) < yc - 0.05


def _pot_and_lid():
    return [place("pot", 0.52, 0.0, 10), place("lid", 0.52, 0.0, 10, z=0.12)]


@pytest.mark.parametrize("camera", BOTH)
@pytest.mark.parametrize("merged", [False, True], ids=["separate", "one-proposal"])
def test_cells_open_pot_left_holds_pot_right_takes_knob(camera, merged):
    target_pot = (0, 1) if merged else (0,)
    target_lid = (0, 1) if merged else (1,)
    req, parts = cell_request("Open the pot", "left", _pot_and_lid(), target=target_pot, camera=camera, name="pot")
    (left,) = select(req).cell_robot_left
    assert dominant(parts, left) in ("left_handle", "right_handle", "body")  # never the lid
    if camera == "front_left":  # the camera that sees the pot's +y side: the left hand's own handle
        assert parts[left]["left_handle"] > 0 and cell_y(req, left) > 0
    req, parts = cell_request("Open the pot", "right", _pot_and_lid(), target=target_lid, camera=camera, name="lid")
    (right,) = select(req).cell_robot_right
    assert parts[right]["knob"] == max(p["knob"] for p in parts.values()) > 0


def test_cells_open_pot_as_one_bimanual_object():
    """Only 'pot' named (the lid is part of its proposal): the left hand on the pot, the right on the knob."""
    req, parts = cell_request("Open the pot", "bimanual", _pot_and_lid(), target=(0, 1), name="pot")
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert parts[right]["knob"] > 0
    assert dominant(parts, left) in ("left_handle", "body") and cell_y(req, left) > 0


@pytest.mark.parametrize("camera", BOTH)
def test_cells_bowl_held_by_its_wall(camera):
    req, parts = cell_request("Stir the vegetables in the bowl with the fork", "left", [place("bowl", 0.5, 0.1, 0)],
                              camera=camera)
    (left,) = select(req).cell_robot_left
    assert dominant(parts, left) in ("wall", "base")
    assert cell_y(req, left) > float(req.obj.center[1])


def test_a_bowls_wall_is_its_outer_ring_not_what_lies_inside():
    """Vegetables in a bowl reach its rim's height: a high cell near the axis is not the wall. Asked
    again with the cells on the hand's side excluded (the arms would meet there) and a middle cell
    and a rim cell on the far side offered, the hand takes the rim (found on a development stir
    scene: the hand closed on a vegetable)."""
    bowl = ObjectSummary("bowl", 0, np.array([0.5, 0.0, 0.03]), np.array([0.18, 0.18, 0.06]))
    ring = {"n": 400, "top": 0.058, "bottom": 0.03, "radial": 0.085, "thick": 0.01}
    spec = {(r, c): {**ring, "y": 0.06 - 0.06 * c, "x": 0.56 - 0.06 * r} for r in range(3) for c in range(3)}
    spec[1, 1] = {"n": 900, "y": 0.0, "top": 0.059, "bottom": 0.006, "radial": 0.01, "thick": 0.05}
    feedback = ("the left hand's grasps in cell(s) ['1', '4', '7'] leave the two arms no pair clear of each "
                "other (the arms would meet); choose other cells; reachable grasps exist in cell(s) ['5', '6'] "
                "for the left hand that clear the other arm")
    req = hand_request("Stir the vegetables in the bowl with the fork", "left", bowl, 3, 3, spec, feedback=feedback)
    assert select(req).cell_robot_left == ["6"]
    # Without the feedback, the rim cell on the hand's side (+y), as before.
    assert select(hand_request("Stir the vegetables in the bowl with the fork", "left", bowl, 3, 3,
                               spec)).cell_robot_left in (["1"], ["4"], ["7"])


@pytest.mark.parametrize("seed", range(6))
def test_cells_randomized_objects(seed):
    """Randomized dimensions (the simulator's +-12 %), yaws and positions, alternating cameras and grids."""
    rng = np.random.default_rng(100 + seed)
    cam = BOTH[seed % 2]
    cell = (0.045, 0.06, 0.08)[seed % 3]
    yaw, y = float(rng.uniform(-180, 180)), float(rng.uniform(-0.2, 0.2))
    req, parts = cell_request("Open the bottle", "bimanual", [place("bottle", 0.5, y, yaw, seed=seed)],
                              camera=cam, cell=cell)
    ans = select(req)
    assert parts[ans.cell_robot_right[0]]["cap"] > 0 and dominant(parts, ans.cell_robot_left[0]) == "body"
    for kind in ("fork", "broom"):
        req, parts = cell_request("Use it", "right", [place(kind, 0.5, y, yaw, seed=seed)], camera=cam, cell=cell)
        assert dominant(parts, select(req).cell_robot_right[0]) == "handle"
    for kind, task in (("pot", "Pick up the pot"), ("tray", "Hand the tray over"), ("stool", "Hand the stool over")):
        yw = float(rng.uniform(-25, 25)) + (180 if seed % 2 and kind != "stool" else 0)
        req, parts = cell_request(task, "bimanual", [place(kind, 0.53, float(rng.uniform(-0.1, 0.1)), yw, seed=seed)],
                                  camera=cam, cell=cell)
        ans = select(req)
        assert cell_y(req, ans.cell_robot_left[0]) > float(req.obj.center[1]) > cell_y(req, ans.cell_robot_right[0])


def _planner_grid_outcomes(trials: int, seed: int) -> dict[str, list[bool]]:
    """Random benchmark objects gridded as the planner does (best view, 0.08 m cells, 12 % padding)."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[bool]] = {}

    def rec(key, ok):
        out.setdefault(key, []).append(bool(ok))

    def req(task, arm, objs, target=(0,), name=None):
        return cell_request(task, arm, objs, target=target, camera="best", cell=0.08, name=name, pad=0.12)

    for _ in range(trials):
        s = int(rng.integers(1000))
        yaw, x, y = float(rng.uniform(-180, 180)), float(rng.uniform(0.42, 0.6)), float(rng.uniform(-0.22, 0.22))
        q, parts = req("Open the bottle", "bimanual", [place("bottle", x, y, yaw, seed=s)])
        a = select(q)
        rec("open bottle: cap / body", parts[a.cell_robot_right[0]]["cap"] > 0
            and dominant(parts, a.cell_robot_left[0]) == "body")
        q, parts = req("Pour from the bottle into the cup", "right", [place("bottle", x, y, yaw, seed=s)])
        c = select(q).cell_robot_right[0]
        rec("pour: bottle body", dominant(parts, c) == "body" and parts[c]["cap"] == 0)
        q, parts = req("Pour from the bottle into the cup", "left", [place("cup", x, y, yaw, seed=s)])
        rec("pour: cup", dominant(parts, select(q).cell_robot_left[0]) in ("body", "handle"))
        for kind in ("fork", "broom"):
            q, parts = req("Use it", "right", [place(kind, x, y, yaw, seed=s)])
            rec(f"{kind}: handle", dominant(parts, select(q).cell_robot_right[0]) == "handle")
        q, parts = req("Pick up the drill", "right", [place("drill", x, y, yaw, seed=s)])
        rec("drill: contains the grip", parts[select(q).cell_robot_right[0]]["handle"] > 0)
        for kind, task in (("pot", "Pick up the pot"), ("tray", "Hand the tray over to the person")):
            flip = bool(rng.integers(2))
            q, parts = req(task, "bimanual", [place(kind, 0.53, float(rng.uniform(-0.1, 0.1)),
                                                    float(rng.uniform(-25, 25)) + 180 * flip, seed=s)])
            a = select(q)
            left, right = a.cell_robot_left[0], a.cell_robot_right[0]
            rec(f"{kind}: each hand on its side", cell_y(q, left) > float(q.obj.center[1]) > cell_y(q, right))
            near, name = (left, "right_handle" if flip else "left_handle") if q.image_right_in_rig[0] < 0 else \
                (right, "left_handle" if flip else "right_handle")
            rec(f"{kind}: near hand on its handle", parts[near][name] > 0)
        q, parts = req("Hand the stool over to the person", "bimanual",
                       [place("stool", 0.55, float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-20, 20)), seed=s)])
        a = select(q)
        rec("stool: seat sides", dominant(parts, a.cell_robot_left[0]) == dominant(parts, a.cell_robot_right[0])
            == "seat" and cell_y(q, a.cell_robot_left[0]) > cell_y(q, a.cell_robot_right[0]))
        pot = place("pot", 0.52, y / 2, float(rng.uniform(-25, 25)), seed=s)
        lid = place("lid", 0.52, y / 2, 0.0, z=pot[0].meta["body_height"], seed=s,
                    disc_radius=pot[0].meta["body_radius"])
        q, parts = req("Open the pot", "right", [pot, lid], target=(0, 1), name="lid")
        rec("open pot: knob", parts[select(q).cell_robot_right[0]]["knob"] > 0)
        q, parts = req("Open the pot", "left", [pot, lid], target=(0, 1), name="pot")
        rec("open pot: left hand on the pot, not the lid",
            dominant(parts, select(q).cell_robot_left[0]) in ("body", "left_handle", "right_handle"))
    return out


#: Measured on 2 x 40 random configurations: every rate 1.0 except the drill's (0.93-1.0: from some
#: views the grip hides under the body and no cell shows it).
PLANNER_GRID_FLOOR = {"drill: contains the grip": 0.8}


def test_cells_in_the_planners_grid():
    outcomes = _planner_grid_outcomes(trials=8, seed=5)
    rates = {k: float(np.mean(v)) for k, v in outcomes.items()}
    low = {k: r for k, r in rates.items() if r < PLANNER_GRID_FLOOR.get(k, 1.0)}
    assert not low, f"below the floor: {low} (all: {rates})"


def test_cells_every_answer_passes_the_checks_and_is_recorded():
    r = RulesReasoner()
    reqs = []
    for task, arm, objs, name in [
        ("Open the bottle", "bimanual", [place("bottle", 0.5, 0.1, 0)], None),
        ("Pick up the drill", "right", [place("drill", 0.5, 0.1, 0)], None),
        ("Pick up the pot", "bimanual", [place("pot", 0.52, 0.0, 0)], None),
        ("Pick up the gizmo", "left", [place("cup", 0.5, 0.1, 0)], "gizmo"),  # unknown kind: centre rule
        ("Pick up the gizmo", "bimanual", [place("stool", 0.5, 0.0, 0)], "gizmo"),
    ]:
        for variant in ("roles", "paper"):
            reqs.append(cell_request(task, arm, objs, name=name, variant=variant)[0])
    answers = r.select_cells(reqs)
    assert len(answers) == len(reqs)
    for q, a in zip(reqs, answers):
        assert check_cells(q, a) is None
    cells = [e for e in r.transcript.entries if e["step"] == "cells"]
    assert [e["object"] for e in cells] == [q.obj.name for q in reqs]
    assert all(e["response"] and e["parsed"]["objects"] == [e["object"]] for e in cells)
    r.extract_objects("Open the pot")
    r.allocate(AllocationRequest("Open the pot", (summary("pot"), summary("lid", proposal=1))))
    r.ground(GroundingRequest("Open the pot", ("pot", "lid"), np.zeros((4, 4, 3), np.uint8), {0: mark("pot")}))
    json.loads(json.dumps(r.transcript.entries))  # transcript.jsonl material: plain JSON, no arrays
    assert {e["step"] for e in r.transcript.entries} == {"cells", "extract", "allocate", "ground"}


def _planner_feedback(hand: str, cells: list[str]) -> str:
    """The planner's wording when no grasp fits a hand's cells (dualgrasp.planning.plan)."""
    return f"no reachable grasp for the {hand} hand fits cell(s) {cells} or the cells around them; choose other cells"


def test_cells_feedback_excludes_the_named_cell():
    req, parts = cell_request("Pour from the bottle into the cup", "right", [place("bottle", 0.5, -0.1, 30)])
    first = select(req).cell_robot_right
    for feedback in (_planner_feedback("right", first), f"no grasp fits in cell {first[0]}"):
        r = RulesReasoner()
        second = select(CellRequest(**{**req.__dict__, "feedback": feedback}), r).cell_robot_right
        assert second != first and dominant(parts, second[0]) == "body"
        assert "feedback" in r.transcript.entries[-1]["response"]


def test_cells_feedback_moves_only_the_named_hand():
    req, parts = cell_request("Pick up the pot", "bimanual", [place("pot", 0.52, 0.0, 10)])
    first = select(req)
    again = select(CellRequest(**{**req.__dict__, "feedback": _planner_feedback("left", first.cell_robot_left)}))
    assert again.cell_robot_right == first.cell_robot_right
    assert again.cell_robot_left != first.cell_robot_left
    assert cell_y(req, again.cell_robot_left[0]) > float(req.obj.center[1])  # still on its own side


def test_cells_feedback_offers_the_cells_with_grasps():
    # The planner's re-ask names where the generator found reachable grasps: the reasoner keeps to
    # its rule among those cells.
    req, parts = cell_request("Pour from the bottle into the cup", "right", [place("bottle", 0.5, -0.1, 30)])
    (first,) = select(req).cell_robot_right
    body = [lab for lab in parts if lab != first and dominant(parts, lab) == "body"]
    other = body[-1]
    fb = (_planner_feedback("right", [first]) + f"; reachable grasps exist in cell(s) ['{other}', '{first}'] "
          "for the right hand")
    r = RulesReasoner()
    assert select(CellRequest(**{**req.__dict__, "feedback": fb}), r).cell_robot_right == [other]
    assert "grasps in cell(s)" in r.transcript.entries[-1]["response"]


def test_cells_a_handle_filling_a_small_cell_partly_is_a_handle():
    # Small cells on a pot: its own-side handle fills a cell only partly (8 % of the fullest cell's
    # points); it is still the left hand's handle, not the body's +y extreme.
    obj = ObjectSummary("pot", 0, np.array([0.5, 0.0, 0.06]), np.array([0.32, 0.22, 0.12]))
    body = dict(n=1000, top=0.12, bottom=0.0, radial=0.10, thick=0.10)
    spec = {(0, 0): {**body, "y": 0.09}, (0, 1): {**body, "y": 0.0}, (1, 0): {**body, "y": -0.05},
            (1, 1): {"n": 80, "y": 0.08, "top": 0.10, "bottom": 0.08, "radial": 0.17, "thick": 0.02}}
    ans = select(hand_request("Hold the pot", "left", obj, 2, 2, spec))
    assert ans.cell_robot_left == ["4"]


def test_cells_without_points_raise():
    obj = summary("bottle")
    empty = hand_request("Open the bottle", "right", obj, 1, 2, {})
    r = RulesReasoner()
    with pytest.raises(ReasonerError):
        r.select_cells([empty])
    one = hand_request("Open the bottle", "bimanual", obj, 1, 2,
                       {(0, 0): dict(n=10, y=0.0, top=0.2, bottom=0.0, radial=0.0, thick=0.05)})
    with pytest.raises(ReasonerError):
        r.select_cells([one])
    assert r.transcript.entries[-1]["error"]


def test_cells_handmade_tool_orientations():
    """A handle end told from a tines end by width and height, the tool lying either way along x."""
    fork = summary("fork", x=0.5, y=0.0)
    tines = dict(n=200, top=0.004, bottom=0.0, thick=0.025)
    handle = dict(n=280, top=0.018, bottom=0.0, thick=0.019)
    for flip in (False, True):
        xs = [0.44, 0.48, 0.52, 0.56]
        kinds = [tines, handle, handle, handle]
        if flip:
            kinds = kinds[::-1]
        spec = {(0, c): dict(kinds[c], x=xs[c], y=0.0, radial=abs(xs[c] - 0.5)) for c in range(4)}
        req = hand_request("Stir with the fork", "right", fork, 1, 4, spec)
        (right,) = select(req).cell_robot_right
        assert right == ("1" if flip else "4")



def test_cells_whisk_handle_not_its_balloon():
    """A whisk's balloon of wires lies wider and taller than its handle (unlike a spatula's flat
    head, which is lower): the hand takes the handle end, the tool lying either way along x, and
    with the balloon seen as sparsely as real depth sees wires (few points per cell)."""
    whisk = summary("whisk", extent=(0.30, 0.06, 0.055))
    for balloon_n in (250, 40):
        balloon = dict(n=balloon_n, top=0.055, bottom=0.0, thick=0.05)
        handle = dict(n=200, top=0.026, bottom=0.0, thick=0.028)
        for flip in (False, True):
            xs = [0.38, 0.44, 0.50, 0.56, 0.62]
            kinds = [balloon, balloon, handle, handle, handle]
            if flip:
                kinds = kinds[::-1]
            spec = {(0, c): dict(kinds[c], x=xs[c], y=0.0, radial=abs(xs[c] - 0.5)) for c in range(5)}
            req = hand_request("Pick up the whisk", "right", whisk, 1, 5, spec)
            (right,) = select(req).cell_robot_right
            assert right in (("1", "2") if flip else ("4", "5")), (balloon_n, flip, right)


# ----------------------------------------------------------------------------------------------
# Grounding


def mark(kind_or_extent, x=0.5, y=0.0, z0=0.0, proposal=0) -> ObjectSummary:
    ext = extent_of(kind_or_extent) if isinstance(kind_or_extent, str) else np.asarray(kind_or_extent, float)
    return summary("?", extent=ext, x=x, y=y, z0=z0, proposal=proposal)


def ground(task, names, marks: dict[int, ObjectSummary]) -> dict[str, int]:
    r = RulesReasoner()
    req = GroundingRequest(task=task, names=tuple(names), image=np.zeros((4, 4, 3), np.uint8), marks=marks)
    ans = r.ground(req)
    assert check_grounding(req, ans) is None
    assert r.transcript.entries[-1]["step"] == "ground"
    return {o.name: o.mark for o in ans.objects}


def test_ground_pour():
    marks = {1: mark("cup", y=0.1), 2: mark("bottle", y=-0.1), 3: mark((0.035, 0.035, 0.035), x=0.6)}
    assert ground("Pour from the bottle into the cup", ["bottle", "cup"], marks) == {"bottle": 2, "cup": 1}


def test_ground_stir_ignores_the_vegetable():
    marks = {0: mark("fork"), 1: mark("bowl"), 2: mark((0.06, 0.02, 0.02)), 3: mark((0.035, 0.035, 0.035))}
    assert ground("Stir the vegetables in the bowl with the fork", ["bowl", "fork"], marks) == {"bowl": 1, "fork": 0}


def test_ground_pot_and_lid_touching_share_one_mark():
    merged = mark((0.31, 0.22, 0.155))
    marks = {4: merged, 5: mark((0.035, 0.035, 0.035), x=0.7)}
    assert ground("Open the pot", ["pot", "lid"], marks) == {"pot": 4, "lid": 4}
    assert ground("Open the pot", ["pot", "lid"], {4: merged}) == {"pot": 4, "lid": 4}


def test_ground_separate_lid_gets_its_own_mark():
    marks = {0: mark((0.31, 0.22, 0.12)), 1: mark((0.22, 0.22, 0.035), z0=0.12)}
    assert ground("Open the pot", ["pot", "lid"], marks) == {"pot": 0, "lid": 1}


def test_ground_large_objects_and_synonyms():
    marks = {0: mark("stool"), 1: mark("tray", x=0.7), 2: mark("drill", y=0.2)}
    assert ground("Hand the tray over", ["tray"], marks) == {"tray": 1}
    assert ground("Carry the chair", ["chair"], marks) == {"chair": 0}
    assert ground("Grab the cordless drill", ["cordless drill"], marks) == {"cordless drill": 2}


def _reasons(task, names, marks) -> dict:
    r = RulesReasoner()
    req = GroundingRequest(task=task, names=tuple(names), image=np.zeros((4, 4, 3), np.uint8), marks=marks)
    return {o.name: o.reason for o in r.ground(req).objects}


def test_ground_fewer_marks_and_unknown_names():
    """Honest grounding: a name whose fitting marks are taken is not found (never shares a mark it does
    not fit); an unknown name takes the one mark left over, and only then."""
    marks = {7: mark("bottle")}
    assert ground("Pour from the bottle into the cup", ["bottle", "cup"], marks) == {"bottle": 7, "cup": None}
    assert "nothing left" in _reasons("Pour from the bottle into the cup", ["bottle", "cup"], marks)["cup"]
    marks = {0: mark("cup"), 1: mark("bottle")}
    assert ground("Put the gizmo by the bottle", ["gizmo", "bottle"], marks) == {"gizmo": 0, "bottle": 1}
    marks = {0: mark("cup"), 1: mark("bottle"), 2: mark("fork")}
    assert ground("Put the gizmo by the bottle", ["gizmo", "bottle"], marks) == {"gizmo": None, "bottle": 1}
    why = _reasons("Put the gizmo by the bottle", ["gizmo", "bottle"], marks)["gizmo"]
    assert "not in the rules reasoner's vocabulary" in why and "--objects 'gizmo=MARK'" in why


def test_ground_never_assigns_beyond_the_size_margin():
    """No name is assigned to a mark off its kind's prior by more than the margin (a factor of 2): a
    tote-sized blob is no flashlight, a 2 cm die is no towel. (Sizes cannot tell a 38 cm whisk from a
    long flashlight: alone, it fits; beside a 9 cm flashlight, the 9 cm one fits better.)"""
    from dualgrasp.reasoning.rules import GROUNDING_MARGIN, KINDS

    blob = mark((0.62, 0.40, 0.20))
    assert ground("pick up the flashlight", ["flashlight"], {0: blob}) == {"flashlight": None}
    why = _reasons("pick up the flashlight", ["flashlight"], {0: blob})["flashlight"]
    assert "mark 0 (62 x 40 x 20 cm)" in why and "flashlight" in why and "factor" in why
    whisk = mark((0.38, 0.07, 0.05))
    assert ground("hand me the towel", ["towel"], {0: mark((0.02, 0.02, 0.02))}) == {"towel": None}
    assert ground("pick up the flashlight", ["flashlight"], {0: mark((0.093, 0.034, 0.036)), 1: whisk}) == \
        {"flashlight": 0}
    assert ground("pick up the flashlight", ["flashlight"], {1: whisk}) == {"flashlight": 1}
    # The margin, on every kind: a box 1.9 times too long on its longest side (and nothing else off)
    # passes, 2.2 times is refused. (A lid alone on the table pays 0.3 more: it is not in this loop.)
    for kind in (k for k in KINDS if not k.cover):
        (l0, l1), (s0, s1), (h0, h1) = kind.prior
        inside = (l1, (s0 + s1) / 2, (h0 + h1) / 2)
        ok = ground("x", [kind.synonyms[0]], {0: mark((1.9 * inside[0], inside[1], inside[2]))})
        off = ground("x", [kind.synonyms[0]], {0: mark((2.2 * inside[0], inside[1], inside[2]))})
        assert ok == {kind.synonyms[0]: 0} and off == {kind.synonyms[0]: None}, kind.name
    assert abs(GROUNDING_MARGIN - np.log(2.0)) < 1e-12


def test_the_documented_vocabulary_is_the_reasoners():
    """docs/planning.md lists every kind with its synonyms and size prior, as KINDS has them."""
    from pathlib import Path

    from dualgrasp.reasoning.rules import KINDS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "planning.md").read_text(encoding="utf-8")
    rows = {line.split("|")[1].strip(): line.split("|") for line in doc.splitlines()
            if line.startswith("| ") and line.count("|") == 5}
    for k in KINDS:
        assert k.name in rows, k.name
        row = rows[k.name]
        assert [x.strip() for x in row[2].split(",")] == list(k.synonyms), k.name
        assert row[3].strip() == " x ".join(f"{100 * lo:g}-{100 * hi:g}" for lo, hi in k.prior), k.name
    assert len([r for r in rows if r not in ("kind", "---")]) == len(KINDS)


def test_unknown_words():
    from dualgrasp.reasoning.rules import unknown_words

    assert unknown_words("dance a little jig") == ["dance", "little", "jig"]
    assert unknown_words("Pour from the bottle into the cup") == []
    assert unknown_words("Pick up the red mug carefully with your left hand") == ["red"]
    assert unknown_words("Open the bottles, then brush the table") == []


def test_size_prior_check_for_groundings_the_priors_did_not_make():
    from dualgrasp.reasoning.rules import size_prior_check

    assert size_prior_check("flashlight", mark((0.10, 0.03, 0.03))) is None
    assert size_prior_check("gizmo", mark((2.0, 2.0, 2.0))) is None  # unknown: nothing to check
    why = size_prior_check("flashlight", mark((0.62, 0.40, 0.20)))
    assert "62 x 40 x 20 cm" in why and "flashlight" in why and "factor" in why


# ----------------------------------------------------------------------------------------------
# Objects the simulator does not make: the rules are stated in terms any object of the kind
# satisfies, not in the simulated objects' proportions (issue 14).

#: Drills of other proportions (the simulated one has its grip centre at 0.42 of its height).
OTHER_DRILLS = {
    "low grip (centre 0.31 H), tall body": dict(battery_height=0.02, grip_height=0.07, body_height=0.09),
    "high grip (centre 0.57 H), tall battery": dict(battery_height=0.06, grip_height=0.12, body_height=0.03,
                                                    body_width=0.045, grip_width=0.028),
    "short fat grip, long body": dict(grip_height=0.05, grip_length=0.055, grip_width=0.04, body_length=0.26,
                                      body_width=0.06, body_height=0.07),
    "no battery": dict(battery_height=0.004, battery_length=0.045, battery_width=0.032),
}


@pytest.mark.parametrize("variant", list(OTHER_DRILLS))
def test_cells_drill_grip_of_other_proportions(variant):
    ov = OTHER_DRILLS[variant]
    got = []
    for camera in BOTH:
        for yaw in (-150, -90, -30, 0, 30, 90, 150, 180):
            y = 0.1 if camera == "front_left" else -0.1
            req, parts = cell_request("Pick up the drill", "right", [place("drill", 0.5, y, yaw, **ov)], camera=camera,
                                      cell=0.04, pad=0.12)
            (right,) = select(req).cell_robot_right
            got.append(parts[right]["handle"] > 0)
    # Measured: 16 of 16 views (15 for the high grip); the fitted rule (grip centre at 0.42 H)
    # missed the low grip in 4 of them.
    assert sum(got) >= 15, f"{sum(got)}/{len(got)}"


def test_cells_drill_low_grip_is_the_dominant_part():
    """A grip centred at 0.31 of the height: the fitted rule (0.42 H) took the body in 14 of 16 views."""
    ov = OTHER_DRILLS["low grip (centre 0.31 H), tall body"]
    dom = 0
    for camera in BOTH:
        for yaw in (-150, -90, -30, 0, 30, 90, 150, 180):
            y = 0.1 if camera == "front_left" else -0.1
            req, parts = cell_request("Pick up the drill", "right", [place("drill", 0.5, y, yaw, **ov)], camera=camera,
                                      cell=0.04, pad=0.12)
            dom += dominant(parts, select(req).cell_robot_right[0]) == "handle"
    assert dom >= 10  # measured 12 of 16


def _chair(seat_top=0.25, back_top=0.45, seat=(0.40, 0.38, 0.03), leg_r=0.015, inset=0.03):
    """A chair: a seat at ``seat_top`` on four legs and a backrest up to ``back_top`` at its +x edge."""
    sx, sy, st = seat
    grey = (0.5, 0.5, 0.5, 1.0)
    legs = tuple(_cyl(leg_r, seat_top - st, (a * (sx / 2 - inset), b * (sy / 2 - inset), (seat_top - st) / 2))
                 for a in (-1, 1) for b in (-1, 1))
    parts = [PartSpec("seat", (_box((sx, sy, st), (0, 0, seat_top - st / 2)),), grey, 1.0),
             PartSpec("legs", legs, grey, 0.5)]
    if back_top > seat_top:
        parts.append(PartSpec("back", (_box((0.03, sy, back_top - seat_top), (sx / 2 - 0.015, 0, (seat_top + back_top) / 2)),),
                              grey, 0.5))
    return ObjectSpec("stool", tuple(parts))


def _at(spec, x, y, yaw_deg):
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x, y, 0.0]
    return spec, T


_CHAIR_MISS = pytest.mark.xfail(strict=True, reason="known miss: the left hand's +y extreme is a cell the back shares")


@pytest.mark.parametrize("camera,yaw,cell", [
    pytest.param("front_left", -10, 0.045, marks=_CHAIR_MISS), ("front_left", -10, 0.08), ("front_left", 15, 0.045),
    ("front_left", 15, 0.08), ("front_right", -10, 0.045), ("front_right", -10, 0.08), ("front_right", 15, 0.045),
    ("front_right", 15, 0.08)])
def test_cells_chair_seat_below_its_back(camera, yaw, cell):
    """A chair's seat at 0.56 of its height, a backrest above: both hands on the seat's sides (the
    old rule, cells reaching 0.75 H, had only the backrest to choose from)."""
    req, parts = cell_request("Hand the chair over to the person", "bimanual", [_at(_chair(), 0.6, 0.0, yaw)],
                              camera=camera, cell=cell)
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert dominant(parts, left) == "seat" and dominant(parts, right) == "seat"
    assert cell_y(req, left) > float(req.obj.center[1]) > cell_y(req, right)


@pytest.mark.parametrize("camera", BOTH)
@pytest.mark.parametrize("seat_height", [0.12, 0.40])
def test_cells_stool_seat_low_and_bar_stool(camera, seat_height):
    """A footstool (seat 12 cm up) and a counter stool (40 cm; the cameras see no higher): the seat's sides."""
    req, parts = cell_request("Hand the stool over to the person", "bimanual",
                              [place("stool", 0.58, 0.0, 10, seat_height=seat_height)], camera=camera, cell=0.08)
    ans = select(req)
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert dominant(parts, left) == "seat" and dominant(parts, right) == "seat"
    assert cell_y(req, left) > float(req.obj.center[1]) > cell_y(req, right)


_BIG = dict(knob_radius=0.035, knob_height=0.04)
_TINY = dict(knob_radius=0.008, knob_height=0.01)


@pytest.mark.parametrize("camera,knob", [
    ("front_left", _BIG), ("front_left", _TINY), ("front_right", _TINY),
    pytest.param("front_right", _BIG, marks=pytest.mark.xfail(
        strict=True, reason="known miss: the left hand takes a cell of the lid's disc (the right hand does take the knob)"))],
    ids=["front_left-big knob", "front_left-tiny knob", "front_right-tiny knob", "front_right-big knob"])
def test_cells_open_pot_with_a_big_or_tiny_knob(camera, knob):
    pot = place("pot", 0.52, 0.0, 10)
    lid = place("lid", 0.52, 0.0, 10, z=pot[0].meta["body_height"], disc_radius=pot[0].meta["body_radius"], **knob)
    req, parts = cell_request("Open the pot", "right", [pot, lid], target=(0, 1), camera=camera, name="lid")
    (right,) = select(req).cell_robot_right
    assert parts[right]["knob"] > 0
    req, parts = cell_request("Open the pot", "left", [pot, lid], target=(0, 1), camera=camera, name="pot")
    (left,) = select(req).cell_robot_left
    assert dominant(parts, left) in ("left_handle", "right_handle", "body")


def _surface(objects):
    pts = []
    for spec, T in objects:
        for prims in spec.primitives(T).values():
            pts += [sample_surface(s, 0.004)[0] for s in prims]
    return np.concatenate(pts)


def _knob_seen(objects, radius):
    p = _surface(objects)
    c = np.median(p[:, :2], axis=0)
    return lid_knob(p[:, 2], np.linalg.norm(p[:, :2] - c, axis=1), radius)


@pytest.mark.parametrize("knob", [dict(), dict(knob_radius=0.035, knob_height=0.04),
                                  dict(knob_radius=0.008, knob_height=0.008)], ids=["sim knob", "big", "tiny"])
@pytest.mark.parametrize("pot_size", [dict(), dict(body_radius=0.16, body_height=0.09)], ids=["sim pot", "wide low pot"])
def test_lid_knob_seen_on_a_pot_of_any_size(knob, pot_size):
    pot = place("pot", 0.5, 0.0, 0, **pot_size)
    R = pot[0].meta["body_radius"]
    lid = place("lid", 0.5, 0.0, 0, z=pot[0].meta["body_height"], disc_radius=R, **knob)
    assert _knob_seen([pot, lid], R)
    assert not _knob_seen([pot], R)  # a pot with a flat top and nothing on it


def test_lid_knob_not_seen_in_an_open_pot():
    """A hollow pot (a wall and a floor, no lid): its middle is its floor, low."""
    ang = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    z = np.linspace(0, 0.14, 30)
    wall = np.stack([0.12 * np.cos(ang)[None].repeat(30, 0), 0.12 * np.sin(ang)[None].repeat(30, 0),
                     z[:, None].repeat(180, 1)], -1).reshape(-1, 3)
    rr, aa = np.meshgrid(np.linspace(0, 0.12, 20), ang)
    floor = np.stack([rr * np.cos(aa), rr * np.sin(aa), np.full_like(rr, 0.005)], -1).reshape(-1, 3)
    p = np.concatenate([wall, floor])
    assert not lid_knob(p[:, 2], np.linalg.norm(p[:, :2], axis=1), 0.12)


def test_lids_to_find_comes_from_the_words_but_never_adds_a_name():
    r = RulesReasoner()
    assert r.extract_objects("Open the pot").objects == ["pot"]
    assert lids_to_find("Open the pot", ["pot"]) == ["pot"]
    assert lids_to_find("Uncover the casserole", ["casserole"]) == ["casserole"]
    assert lids_to_find("Take the lid off the pot", ["lid", "pot"]) == []  # named: grounded as any name
    assert lids_to_find("Pick up the pot", ["pot"]) == []
    assert lids_to_find("Open the jar", ["jar"]) == []  # a jar's lid is a part of it (the top part rule)
    assert lids_to_find("Open the bottle", ["bottle"]) == []


def test_lid_on_finds_a_separate_lid_resting_on_the_pot():
    pot = mark("pot", proposal=0)
    top = float(pot.center[2] + pot.extent[2] / 2)
    on_top = mark(np.array([0.24, 0.24, 0.035]), z0=top - 0.005, proposal=1)
    beside = mark(np.array([0.24, 0.24, 0.035]), y=0.3, proposal=2)
    cup = mark("bottle", z0=top - 0.005, proposal=3)  # on the pot, but not lid-shaped
    assert lid_on(pot, {1: on_top, 2: beside, 3: cup}) == 1
    assert lid_on(pot, {2: beside, 3: cup}) is None  # a lid on the table beside it: the pot is open


def test_ground_prefers_the_top_its_kind_has():
    """Of two marks that both fit a bowl's size, the one whose top reads open (its inside below its
    rim) is the bowl, in either order. An unmeasured
    top (NaN) says nothing: it beats a top that contradicts the kind."""
    from dataclasses import replace

    open_top = replace(mark((0.17, 0.16, 0.05)), rim_rise=0.5)
    closed_top = replace(mark((0.17, 0.16, 0.05)), rim_rise=-0.02)
    assert ground("stir the bowl", ["bowl"], {0: closed_top, 1: open_top}) == {"bowl": 1}
    assert ground("stir the bowl", ["bowl"], {0: open_top, 1: closed_top}) == {"bowl": 0}
    # Not the reverse: a closed kind is not kept off a mark that reads open (closed objects seen
    # from one side can read open); the size decides, here the first of equals.
    assert ground("take the lid", ["lid"], {0: replace(mark((0.2, 0.2, 0.04)), rim_rise=0.6),
                                            1: replace(mark((0.2, 0.2, 0.04)), rim_rise=0.0)}) == {"lid": 0}
    # The evidence never makes a fitting mark unfit: alone, a closed-looking bowl is still the bowl.
    assert ground("stir the bowl", ["bowl"], {3: closed_top}) == {"bowl": 3}
    unmeasured = mark((0.17, 0.16, 0.05))
    assert np.isnan(unmeasured.rim_rise)
    assert ground("stir the bowl", ["bowl"], {0: closed_top, 1: unmeasured}) == {"bowl": 1}


def test_ground_prefers_the_typical_size_among_fitting_marks():
    """Both marks fit a cup's prior; the one nearer a cup's typical size is the cup, and a bowl-sized
    one is the bowl when both are named."""
    small, big = mark((0.09, 0.065, 0.10)), mark((0.155, 0.115, 0.11))
    assert ground("fill the cup", ["cup"], {0: big, 1: small}) == {"cup": 1}
    assert ground("fill the cup", ["cup"], {0: small, 1: big}) == {"cup": 0}


def test_ground_stool_seat_apart_from_its_legs():
    """A stool's seat split from its legs is a raised, thin mark; a pot-sized box on the table also
    fits a stool's size. The raised seat is the stool (a seat is raised by its legs); a raised cup is
    still less likely a cup than one on the table."""
    seat = mark((0.345, 0.266, 0.043), z0=0.158)
    legs = {i: mark((0.04, 0.03, 0.14), x=0.4 + 0.1 * i, proposal=i) for i in (3, 4)}
    pot = mark((0.32, 0.21, 0.126), x=0.7)
    assert ground("carry the stool", ["stool"], {0: seat, 1: pot, **legs}) == {"stool": 0}
    assert ground("fill the cup", ["cup"], {0: mark("cup", z0=0.1), 1: mark("cup", x=0.7)}) == {"cup": 1}


def test_handles_stick_out_on_the_long_axis_corners_do_not():
    """A 50 x 33 cm tray turned on the table: its corner cells are as far from the centre and as thin
    as its handles' cells, but off the long axis; only the handles are protrusions, and the carrying
    rule's message names the handle on each side."""
    from dualgrasp.reasoning.rules import _Cells

    tray = summary("tray", extent=(0.50, 0.33, 0.06), y=0.0)
    body = {"n": 2900, "top": 0.045, "bottom": 0.0, "radial": 0.10, "thick": 0.11, "across": 0.05}
    spec = {(r, c): {**body, "y": 0.12 * (c - 2)} for r in range(3) for c in range(1, 4)}
    for r in (0, 2):
        for c in (0, 4):  # corners: far, thin, off the axis
            spec[r, c] = {"n": 300, "y": 0.15 * (c - 2) / 2 + 0.01 * (r - 1), "top": 0.05, "bottom": 0.0,
                          "radial": 0.25, "thick": 0.03, "across": 0.14}
    for c in (0, 4):  # handles: far, thin, on the axis, raised
        spec[1, c] = {"n": 350, "y": 0.24 * (c - 2) / 2, "top": 0.05, "bottom": 0.025, "radial": 0.24,
                      "thick": 0.025, "across": 0.01}
    req = hand_request("Hand the tray over to the person", "bimanual", tray, 3, 5, spec)
    cs = _Cells(req)
    prot = {lab for lab, p in zip(cs.labels, cs.protrusions()) if p}
    assert prot == {"6", "10"}
    # Unknown `across` (a reasoner's own geometry): the corners are not excluded on it.
    blind = {k: {kk: vv for kk, vv in v.items() if kk != "across"} for k, v in spec.items()}
    cs_blind = _Cells(hand_request("Hand the tray over to the person", "bimanual", tray, 3, 5, blind))
    assert {"1", "5", "6", "10", "11", "15"} <= {lab for lab, p in zip(cs_blind.labels, cs_blind.protrusions()) if p}


@pytest.mark.parametrize("camera", BOTH)
def test_cells_feedback_never_gives_the_pot_hand_the_knob(camera):
    """Opening a pot: when the planner's feedback says reachable grasps exist only in the knob's
    cell (the one the other hand lifts), the hand that holds the pot still keeps off the lid's top:
    grasps there would lift the lid, not hold the pot."""
    req, parts = cell_request("Open the pot", "left", _pot_and_lid(), target=(0, 1), camera=camera, name="pot")
    (first,) = select(req).cell_robot_left
    knob = max(parts, key=lambda lab: parts[lab]["knob"])
    assert parts[knob]["knob"] > 0 and knob != first
    fb = _planner_feedback("left", [first]) + f"; reachable grasps exist in cell(s) ['{knob}'] for the left hand"
    (again,) = select(CellRequest(**{**req.__dict__, "feedback": fb})).cell_robot_left
    assert again != knob and again != first
    assert parts[again]["knob"] == 0


def _weak_feedback(hand: str, cells: list[str], offered: list[str]) -> str:
    """The planner's wording when the hand's cells hold grasps but none whose pads hold the object."""
    return (f"the grasps for the {hand} hand in cell(s) {cells} do not hold the cup between the finger pads "
            f"(it is wider than the hand's opening there, or only the fingertips reach it); choose other cells "
            f"if the task allows; reachable grasps exist in cell(s) {offered} for the {hand} hand whose pads hold it")


def test_cells_weak_feedback_moves_a_cup_hand_to_its_handle_not_another_body_cell():
    """A cup whose handle the protrusion test misses (as thick as the body's silhouette strips) is
    held by its body; told that the body's grasps do not hold, the hand goes to the farthest,
    thinnest cell offered (the handle), never to a cell that is only the cup's top (its opening).
    Before, the offer was read as for a cell with no grasp: another body cell, which slips alike."""
    cup = summary("cup", y=0.1)
    rows = {0: (0.1, 0.066), 1: (0.066, 0.033), 2: (0.033, 0.0)}
    spec = {(r, c): dict(n=600, y=0.08 + 0.02 * c, top=rows[r][0], bottom=rows[r][1], radial=0.025, thick=0.06)
            for r in range(3) for c in range(2)}
    for r in (0, 1):  # the handle: far from the axis, seen as wide as the body's strips
        spec[(r, 2)] = dict(n=300, y=0.16, top=rows[r][0], bottom=rows[r][1], radial=0.055, thick=0.05)
    req = hand_request("Pour from the bottle into the cup", "left", cup, 3, 3, spec)
    r = RulesReasoner()
    (first,) = select(req, r).cell_robot_left
    assert first in ("4", "5") and "no handle visible" in r.transcript.entries[-1]["response"]
    body = "5" if first == "4" else "4"
    fb = _weak_feedback("left", [first], [body, "6", "3", "1"])  # 3 and 1: the top row only
    again = select(CellRequest(**{**req.__dict__, "feedback": fb}), r).cell_robot_left
    assert again == ["6"], again
    assert "do not hold" in r.transcript.entries[-1]["response"]
    # Offered only the cup's top: nothing the task allows; the same cell again (the planner keeps it).
    fb = _weak_feedback("left", [first], ["1", "3"])
    assert select(CellRequest(**{**req.__dict__, "feedback": fb})).cell_robot_left == [first]


def test_cells_weak_feedback_never_moves_a_hand_off_the_part_the_task_needs():
    """Opening a bottle: told the cap's grasps do not hold, the right hand stays on the cap (grasps
    on the body would not open it); before, the offered body cells took it."""
    req, parts = cell_request("Open the bottle", "bimanual", [place("bottle", 0.5, 0.0, 30)])
    first = select(req)
    (cap,) = first.cell_robot_right
    assert parts[cap]["cap"] > 0
    body = [lab for lab in parts if lab not in (cap, *first.cell_robot_left) and parts[lab]
            and dominant(parts, lab) == "body"]
    assert body
    fb = _weak_feedback("right", [cap], body)
    again = select(CellRequest(**{**req.__dict__, "feedback": fb}))
    assert again.cell_robot_right == [cap] and again.cell_robot_left == first.cell_robot_left


@pytest.mark.parametrize("shape", [(1, 1), (1, 5), (3, 7), (4, 4), (6, 2)])
def test_grounding_assignment_is_least_cost(shape):
    """The grounding's matching finds an assignment as cheap as scipy.optimize's, one column per
    row (or one row per column when names outnumber marks), rows ascending."""
    from scipy.optimize import linear_sum_assignment

    from dualgrasp.reasoning.rules import _assign

    rng = np.random.default_rng(sum(shape))
    for _ in range(20):
        cost = rng.uniform(0, 3, size=shape)
        cost[rng.random(shape) < 0.3] = 1e3  # the grounding's "beyond the margin"
        rows, cols = _assign(cost)
        ref_rows, ref_cols = linear_sum_assignment(cost)
        assert len(rows) == min(shape) and len(set(cols.tolist())) == len(cols)
        assert np.all(np.diff(rows) > 0)
        assert cost[rows, cols].sum() == pytest.approx(cost[ref_rows, ref_cols].sum())


def test_ground_prefers_a_side_handle_for_a_handled_kind():
    """A can and a mug can have one size (both fit a cup); only the mug shows a side handle. The
    mug is the cup, in either order and even when the can's size is the more typical; an
    unmeasured body (NaN: not round) says nothing; a glass is a cup without a handle, so for
    "glass" the handle is no evidence; alone, a can is still grounded as the cup."""
    from dataclasses import replace

    can = replace(mark((0.07, 0.066, 0.11)), handle_share=0.0)
    mug = replace(mark((0.125, 0.09, 0.10)), handle_share=0.12)
    assert ground("fill the cup", ["cup"], {0: can, 1: mug}) == {"cup": 1}
    assert ground("fill the cup", ["cup"], {0: mug, 1: can}) == {"cup": 0}
    assert ground("pour into the mug", ["mug"], {0: can, 1: mug}) == {"mug": 1}
    unmeasured = mark((0.125, 0.09, 0.10))
    assert ground("fill the cup", ["cup"], {0: can, 1: unmeasured}) == {"cup": 1}
    # Without the handle evidence the typical size decides: the can, the mark a glass is.
    assert ground("fill the glass", ["glass"], {0: can, 1: mug}) == {"glass": 0}
    assert ground("fill the cup", ["cup"], {3: can}) == {"cup": 3}
    # Not a handled kind: a bottle ignores it.
    bottle_a = replace(mark("bottle"), handle_share=0.0)
    bottle_b = replace(mark("bottle"), handle_share=0.2)
    assert ground("open the bottle", ["bottle"], {0: bottle_a, 1: bottle_b}) == {"bottle": 0}


def test_ground_weighs_the_height_over_the_horizontal_sides():
    """Issue 14 (open bottle, seed 13 of the development seeds): the bottle's proposal (23.7 cm tall)
    held a few points of the can it touched, so its box read 10.5 x 7.2 cm across instead of 7 x 7;
    the can (7 x 5 x 12 cm) fits a bottle's prior too, and with every side weighed alike its more
    typical width won "bottle". The height is measured about twice as well as the horizontal sides
    (docs/planning.md), and counts twice: the tall one is the bottle, in either order."""
    bottle = mark((0.1054, 0.0718, 0.2365))
    can = mark((0.0709, 0.0529, 0.1224))
    assert ground("open the bottle", ["bottle"], {0: bottle, 2: can}) == {"bottle": 0}
    assert ground("open the bottle", ["bottle"], {0: can, 2: bottle}) == {"bottle": 2}
    from dualgrasp.reasoning.rules import TYPICAL_SIDE_WEIGHTS

    assert TYPICAL_SIDE_WEIGHTS[2] > TYPICAL_SIDE_WEIGHTS[0] == TYPICAL_SIDE_WEIGHTS[1]
    # Where the sides agree the typical one still wins: a 16 cm bowl over an 11 cm cup, for "bowl".
    assert ground("stir the bowl", ["bowl"], {0: mark((0.11, 0.10, 0.09)), 1: mark((0.16, 0.16, 0.07))}) \
        == {"bowl": 1}


def test_ground_prefers_a_measured_handle_over_an_unmeasured_body():
    """Issue 14 (pour, seed 22 of the development seeds): the cup's proposal (12 x 8 x 12 cm, a side
    handle measured) lost to a drill's grip and battery, a distractor (8 x 7.5 x 13 cm: not round, so
    no handle can be measured), whose size is the more typical for a cup. An unmeasured handle is
    even odds, a measured one is evidence: the mug is the cup, in either order. Against a round body
    without a handle the unmeasured one still wins, and alone it is still the cup."""
    from dataclasses import replace

    mug = replace(mark((0.117, 0.084, 0.116)), handle_share=0.086)
    grip = mark((0.076, 0.075, 0.132))  # handle_share NaN
    assert np.isnan(grip.handle_share)
    assert ground("pour into the cup", ["cup"], {0: mug, 1: grip}) == {"cup": 0}
    assert ground("pour into the cup", ["cup"], {0: grip, 1: mug}) == {"cup": 1}
    can = replace(mark((0.07, 0.066, 0.11)), handle_share=0.0)
    assert ground("pour into the cup", ["cup"], {0: can, 1: grip}) == {"cup": 1}
    assert ground("pour into the cup", ["cup"], {4: grip}) == {"cup": 4}
    from dualgrasp.reasoning.rules import HANDLE_MISSING_COST, HANDLE_UNMEASURED_COST

    assert 0 < HANDLE_UNMEASURED_COST < HANDLE_MISSING_COST
    # A handleless name: the handle, measured or not, changes nothing (the typical size decides).
    plain = replace(mug, handle_share=float("nan"))
    assert ground("fill the glass", ["glass"], {0: mug, 1: grip}) == ground("fill the glass", ["glass"],
                                                                             {0: plain, 1: grip})


def test_ground_prefers_a_pistol_grip_for_a_drill():
    """Issue 14 (drill, seeds 4 and 6 of the development seeds): the drill's proposal was widened by a
    neighbour's points (a vegetable's: 18 x 12.5 x 21 cm; a bottle's: 20 x 14 x 21 cm), a little off a
    drill's prior across, while a distractor box (12 x 9 x 14 cm) or a cup (12 x 9 x 9 cm) fit it as
    well or better, and took "drill". A drill's side profile narrows under its body to the grip
    (grip waist 0.2-0.3), a box's or a cup's does not (about 0.9-1): the drill wins in either order.
    An unmeasured profile says nothing, alone the box is still the drill (the shape never makes a
    name found or not found), and a kind without a grip ignores it."""
    from dataclasses import replace

    widened = replace(mark((0.180, 0.125, 0.207)), grip_waist=0.24)
    box = replace(mark((0.123, 0.091, 0.137)), grip_waist=0.96)
    assert ground("pick up the drill", ["drill"], {0: widened, 1: box}) == {"drill": 0}
    assert ground("pick up the drill", ["drill"], {0: box, 1: widened}) == {"drill": 1}
    merged = replace(mark((0.197, 0.141, 0.210)), grip_waist=0.29)
    cup = replace(mark((0.122, 0.086, 0.094)), grip_waist=0.89, handle_share=0.033)
    assert ground("pick up the power drill", ["power drill"], {0: merged, 1: cup}) == {"power drill": 0}
    # Unmeasured: the sizes decide, as before.
    assert ground("pick up the drill", ["drill"], {0: replace(widened, grip_waist=float("nan")),
                                                   1: replace(box, grip_waist=float("nan"))}) == {"drill": 1}
    assert ground("pick up the drill", ["drill"], {5: box}) == {"drill": 5}
    # A bowl's name: the waist is no evidence either way (a bowl may stand on a narrow foot).
    bowl = mark((0.16, 0.15, 0.07))
    assert ground("stir the bowl", ["bowl"], {0: replace(bowl, grip_waist=0.2), 1: replace(bowl, grip_waist=1.0)}) \
        == {"bowl": 0}
    from dualgrasp.reasoning.rules import GRIP_MISSING_COST, GRIP_WAIST, _kind

    assert _kind("drill").grip and 0 < GRIP_WAIST < 1 and GRIP_MISSING_COST > 0


def test_ground_an_upright_kind_is_not_a_pistol_grip():
    """Issue 14 (pour, development seed 11): "bottle" went to a drill (19 x 7 x 19 cm, its profile
    narrowing to a grip: waist 0.17) over the bottle's own proposal, whose box a few of the drill's
    points had widened to 19 x 7 x 22 cm (waist 0.52), by 0.015 of size cost. A bottle, a jar, a
    can, a box stand on their whole base: a profile that narrows under the body to a grip is not
    theirs, in either order. A contoured bottle (waist 0.75) is still a bottle, an unmeasured
    profile says nothing, alone the drill-shaped mark is still grounded, and "drill" is unaffected."""
    from dataclasses import replace

    drill = replace(mark((0.188, 0.069, 0.192)), grip_waist=0.17)
    bottle = replace(mark((0.191, 0.069, 0.222)), grip_waist=0.52)
    assert ground("pour from the bottle", ["bottle"], {1: drill, 2: bottle}) == {"bottle": 2}
    assert ground("pour from the bottle", ["bottle"], {1: bottle, 2: drill}) == {"bottle": 1}
    contoured = replace(mark((0.08, 0.08, 0.25)), grip_waist=0.75)
    assert ground("open the bottle", ["bottle"], {0: replace(drill, extent=np.array([0.08, 0.07, 0.22])),
                                                  1: contoured}) == {"bottle": 1}
    assert ground("pour from the bottle", ["bottle"], {1: replace(drill, grip_waist=float("nan")),
                                                       2: replace(bottle, grip_waist=float("nan"))}) == {"bottle": 1}
    assert ground("pour from the bottle", ["bottle"], {3: drill}) == {"bottle": 3}
    for name, size in (("jar", (0.09, 0.09, 0.12)), ("can", (0.066, 0.066, 0.12)), ("box", (0.30, 0.20, 0.15)),
                       ("tissue box", (0.24, 0.12, 0.10))):
        assert ground(f"open the {name}", [name], {0: replace(mark(size), grip_waist=0.2),
                                                   1: replace(mark(size), grip_waist=0.9)}) == {name: 1}
    assert ground("pick up the drill", ["drill"], {0: bottle, 1: drill}) == {"drill": 1}
    from dualgrasp.reasoning.rules import GRIP_SHOWN, GRIP_SHOWN_COST, GRIP_WAIST, _kind

    assert 0 < GRIP_SHOWN < GRIP_WAIST and GRIP_SHOWN_COST > 0
    assert not _kind("drill").upright and not _kind("cup").upright  # a goblet narrows to its stem


# The cells of development stool seed 17 (sensor model, 2 distractors) as the planner measured them:
# label: (n, x, y, top, bottom, radial, thickness). A bottle stands against the seat's -y side, one
# proposal with the stool; cells 17, 18 and 23 are its body (all under the seat's top at 0.21-0.22 m).
_STOOL_17 = {2: (75, 0.475, 0.095, 0.218, 0.209, 0.135, 0.023), 3: (1118, 0.56, 0.09, 0.219, 0.203, 0.134, 0.102),
             4: (995, 0.638, 0.065, 0.219, 0.208, 0.161, 0.142), 6: (1031, 0.34, 0.022, 0.218, 0.186, 0.181, 0.135),
             7: (3596, 0.41, 0.003, 0.218, 0.205, 0.109, 0.189), 8: (3902, 0.504, -0.027, 0.217, 0.208, 0.010, 0.209),
             9: (3713, 0.6, -0.06, 0.218, 0.181, 0.092, 0.155), 10: (851, 0.674, -0.079, 0.217, 0.185, 0.168, 0.080),
             11: (66, 0.34, -0.045, 0.215, 0.190, 0.173, 0.045), 12: (2680, 0.383, -0.121, 0.240, 0.176, 0.156, 0.145),
             13: (2523, 0.449, -0.151, 0.240, 0.166, 0.132, 0.104), 14: (292, 0.538, -0.126, 0.214, 0.183, 0.095, 0.009),
             17: (308, 0.394, -0.181, 0.182, 0.052, 0.189, 0.027), 18: (2200, 0.419, -0.197, 0.186, 0.051, 0.187, 0.036),
             22: (27, 0.388, -0.171, 0.063, -0.002, 0.184, 0.024), 23: (1029, 0.415, -0.197, 0.075, -0.003, 0.189, 0.046)}


def test_cells_stool_seat_not_a_bottle_standing_against_it():
    """Issue 14 (stool, development seed 17): a bottle standing against the stool's side was one
    proposal with it; its body's cell 18 (points 5-19 cm up) reached within the seat band's H/8 of
    the seat's height (21 cm) and was the seat's -y extreme, and the right hand held the bottle. A
    seat is taken by its edge, which runs down from its top by the board's thickness: the right
    hand's cell reaches the seat's top, on its -y side."""
    obj = ObjectSummary("stool", 0, np.array([0.506, -0.034, 0.12]), np.array([0.346, 0.295, 0.24]))
    spec = {divmod(k - 1, 5): {"n": n, "x": x, "y": y, "top": top, "bottom": bottom, "radial": rad, "thick": thick}
            for k, (n, x, y, top, bottom, rad, thick) in _STOOL_17.items()}
    ans = select(hand_request("Hand the stool over to the person", "bimanual", obj, 5, 5, spec))
    (left,), (right,) = ans.cell_robot_left, ans.cell_robot_right
    assert right not in {"17", "18", "22", "23"}
    assert _STOOL_17[int(right)][3] >= 0.21 and _STOOL_17[int(right)][2] < -0.1
    assert _STOOL_17[int(left)][2] > 0.05
    from dualgrasp.reasoning.rules import SEAT_THICKNESS

    assert 0 < SEAT_THICKNESS <= 0.04


def test_cells_a_handle_is_at_the_rim_not_at_the_table():
    """Issue 14 (open pot, development seed 16): a drill's battery standing against the pot, one
    proposal with it, was the farthest thin cell on the left hand's side, at 0-6 cm on a 16 cm pot,
    and the hand held the battery. A side handle is fixed at or near the rim: the hand takes the
    handle in the pot's upper half."""
    obj = ObjectSummary("pot", 0, np.array([0.5, 0.0, 0.08]), np.array([0.36, 0.30, 0.16]))
    body = dict(n=1000, top=0.16, bottom=0.0, radial=0.10, thick=0.10)
    low = {"n": 300, "y": 0.17, "top": 0.06, "bottom": 0.0, "radial": 0.19, "thick": 0.02}
    handle = {"n": 200, "y": 0.15, "top": 0.13, "bottom": 0.11, "radial": 0.16, "thick": 0.03}
    spec = {(0, 0): {**body, "y": 0.06}, (0, 1): {**body, "y": 0.0}, (1, 0): {**body, "y": -0.06},
            (1, 1): handle, (1, 2): low}
    assert select(hand_request("Hold the pot", "left", obj, 2, 3, spec)).cell_robot_left == ["5"]
    from dualgrasp.reasoning.rules import HANDLE_TOP_FRACTION

    assert 0 < HANDLE_TOP_FRACTION < 1
