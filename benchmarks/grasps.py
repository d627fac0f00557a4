"""Benchmark: the built-in antipodal grasp generator on the synthetic four-object tabletop.

Input: ``tests/synthetic.py``'s ``four_objects()`` (a table and four objects: box, can,
sphere, tall box) seen by its two cameras (``CAMERA_POSES``), rendered with exact depth
twice: at 640x480 (the main scene: same poses, ``intrinsics_from_fov(640, 480, 60)``) and
at 320x240 (``synthetic.render`` itself, for reference).

Per scene:

* ``fuse(obs)`` + ``propose_objects(cloud, obs, rng=default_rng(0))`` once (timed, reported,
  not part of the grasp time).
* ``generate_grasps(cloud, proposals, rng=default_rng(seed), views=obs)`` with the default
  ``GraspConfig``: warm-up runs, then repeats alternating a fixed seed (0) and a new seed
  per repeat; median and IQR in ms for each series.
* The fixed-seed grasps (and each other seed's) are checked against the exact shapes:
  force closure at mu = 0.5 with the exact normals (close the fingers along the closing
  axis through the grasp point onto the exact shapes) and collisions of the hand boxes
  with the densely sampled exact surfaces, the table and the solids. The checks are copies
  of the ones in tests/test_grasps.py (vectorised, same semantics), so no pytest is needed.
* Grasps are named by object: each proposal goes to the true shape with the nearest centre.
* For reference: survivors of a GraspNet-style NMS at 3 cm / 30 deg.

Peak memory is the peak RSS of a child process (``--child``) that renders the main scene
and runs fusion + proposals + generation. Targets are printed as PASS/FAIL; the script
always exits 0.

Run from the repository root::

    .venv/bin/python benchmarks/grasps.py [--repeats 10] [--warmup 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import scipy
from scipy.spatial import cKDTree

import dualgrasp
from dualgrasp.geometry.camera import intrinsics_from_fov
from dualgrasp.geometry.fusion import SceneCloud, fuse
from dualgrasp.geometry.primitives import Shape, raycast_depth, sample_surface
from dualgrasp.geometry.proposals import SceneProposals, propose_objects
from dualgrasp.grasps.generator import GenerationStats, GraspConfig, generate_grasps
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.scene import Observation, Workspace, make_view

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (REPO, fmt_ms, git_state, kb_to_mb, machine_info, measure_child, module_version,  # noqa: E402
                     parse_timing_args, print_child_memory, print_header, proc_status_kb, reproduce_command, start,
                     summarize_ms, timing_parser, write_json)

TESTS = REPO / "tests"

#: Targets from the issue (main scene, fixed seed, default GraspConfig).
TARGET_VALID_GRASPS = 500  # collision-free force-closure grasps over the four objects
TARGET_MEDIAN_MS = 1000.0  # median generate_grasps time
TARGET_PEAK_MB = 1000.0  # child peak RSS (MB = 10^6 bytes)

#: Friction of the exact force-closure test.
MU = 0.5
#: Spacing of the exact surface samples for the collision test, metres (as in tests/test_grasps.py).
SURFACE_SPACING = 0.0015
#: GraspNet-style NMS for the reference count: metres, degrees.
NMS_REFERENCE = (0.03, 30.0)
#: GPD's published hand search rate (hand orientations evaluated per second on a CPU), not measured here.
GPD_HANDS_PER_SECOND = 14_000.0

FIXED_SEED = 0
#: Names of four_objects()[1:], in order.
OBJECT_NAMES = ("box", "can", "sphere", "tall box")
#: Scene name -> (width, height); None renders with synthetic.render itself.
SCENES: dict[str, tuple[int, int] | None] = {"640x480": (640, 480), "320x240": None}
MAIN_SCENE = "640x480"
#: Vertical field of view of synthetic.render's cameras, degrees.
FOV_Y_DEG = 60.0
#: Image colours per shape index (synthetic.render's palette; colour plays no part in grasping).
PALETTE = np.array([[200, 200, 200], [220, 40, 40], [40, 180, 60], [40, 80, 220], [230, 200, 40]], dtype=np.uint8)
#: Full pipeline runs done by the memory child.
CHILD_RUNS = 2


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    name: str
    shapes: list[Shape]  # table first, then the objects
    obs: Observation

    @property
    def table(self) -> Shape:
        return self.shapes[0]

    @property
    def objects(self) -> list[Shape]:
        return self.shapes[1:]


def import_synthetic() -> ModuleType:
    """``tests/synthetic.py`` (a plain module: no pytest needed)."""
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    import synthetic  # noqa: PLC0415

    return synthetic


def render_views(shapes: list[Shape], poses: dict[str, np.ndarray], width: int, height: int,
                 workspace: Workspace | None) -> Observation:
    """``synthetic.render`` at another image size: exact depth from the same camera poses."""
    K = intrinsics_from_fov(width, height, FOV_Y_DEG)
    views = []
    for name, T in poses.items():
        depth, label = raycast_depth(shapes, K, T, width, height)
        color = PALETTE[np.where(label < 0, 0, label % len(PALETTE))]
        views.append(make_view(name, color=color, depth=depth, K=K, T_base_cam=T))
    return Observation(tuple(views), workspace)


def build_scenes(synthetic: ModuleType, names: list[str]) -> tuple[dict[str, Scene], bool]:
    """The requested scenes, and whether :func:`render_views` reproduces ``synthetic.render``
    exactly at the helper's own size (so the 640x480 scene differs only in resolution)."""
    shapes = synthetic.four_objects()
    if len(shapes) != 1 + len(OBJECT_NAMES):
        raise SystemExit(f"four_objects() returned {len(shapes)} shapes; expected the table and {OBJECT_NAMES}")
    helper = synthetic.render(shapes)
    own = render_views(shapes, synthetic.CAMERA_POSES, helper.views[0].width, helper.views[0].height,
                       helper.workspace)
    same = all(np.array_equal(a.depth, b.depth) and np.allclose(a.camera.K, b.camera.K)
               and np.allclose(a.T_base_cam, b.T_base_cam) for a, b in zip(helper.views, own.views))
    scenes = {}
    for name in names:
        size = SCENES[name]
        obs = helper if size is None else render_views(shapes, synthetic.CAMERA_POSES, *size, helper.workspace)
        scenes[name] = Scene(name, shapes, obs)
    return scenes, same


def fuse_and_propose(obs: Observation) -> tuple[SceneCloud, SceneProposals]:
    cloud = fuse(obs)
    return cloud, propose_objects(cloud, obs, rng=np.random.default_rng(0))


def match_proposals(proposals: SceneProposals, objects: list[Shape]) -> dict[int, tuple[int, float]]:
    """Proposal id -> (index of the true object with the nearest centre, distance in metres)."""
    centres = np.array([s.T_base_shape[:3, 3] for s in objects])
    out = {}
    for p in proposals.objects:
        d = np.linalg.norm(centres - np.asarray(p.center, dtype=float), axis=1)
        out[int(p.id)] = (int(np.argmin(d)), float(d.min()))
    return out


# --------------------------------------------------------------------------------------------
# Exact geometry checks (copies of tests/test_grasps.py's, vectorised)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExactScene:
    """The exact shapes and a dense sample of the objects' surfaces."""

    table: Shape
    objects: list[Shape]
    surface: np.ndarray
    tree: cKDTree

    @classmethod
    def build(cls, scene: Scene, spacing: float = SURFACE_SPACING) -> "ExactScene":
        surface = np.concatenate([sample_surface(s, spacing)[0] for s in scene.objects])
        return cls(scene.table, scene.objects, surface, cKDTree(surface))


def exact_collisions(grasps: GraspSet, exact: ExactScene, hand: PandaHand = PANDA) -> list[list[str]]:
    """Per grasp, the hand boxes (at its width) that contain a point of the exact object
    surfaces, reach below the table, or have their centre inside a solid (empty: collision-free).

    Same test as ``collides_exactly`` in tests/test_grasps.py; only the surface points
    within each box's circumscribed sphere are tested, which finds the same points.
    """
    R = hand.hand_rotations(grasps)
    flange = hand.flange_positions(grasps)
    hits: list[list[str]] = []
    for i in range(len(grasps)):
        boxes = hand.boxes(float(grasps.widths[i]))
        lo = np.array([b.lo for b in boxes])
        hi = np.array([b.hi for b in boxes])
        centres = (lo + hi) / 2 @ R[i].T + flange[i]
        radii = np.linalg.norm(hi - lo, axis=1) / 2 + 1e-9
        corners = np.stack([np.where(np.array([x, y, z], dtype=bool), hi, lo)
                            for x in (0, 1) for y in (0, 1) for z in (0, 1)], axis=1)  # (B, 8, 3)
        below = exact.table.sdf((corners @ R[i].T + flange[i]).reshape(-1, 3)).reshape(len(boxes), 8).min(axis=1) < 0
        in_solid = np.min([s.sdf(centres) for s in exact.objects], axis=0) < 0
        near = exact.tree.query_ball_point(centres, radii)
        names = []
        for b, idx in enumerate(near):
            touches = False
            if idx:
                local = (exact.surface[idx] - flange[i]) @ R[i]
                touches = bool(np.any(np.all((local >= lo[b]) & (local <= hi[b]), axis=1)))
            if touches or below[b] or in_solid[b]:
                names.append(boxes[b].name)
        hits.append(names)
    return hits


def exact_force_closure(grasps: GraspSet, objects: list[Shape], mu: float = MU) -> np.ndarray:
    """(N,) bool: closing the fingers along the closing axis through the grasp point onto the
    exact shapes gives two contacts that pass Nguyen's test with the exact normals.

    Same test as ``force_closure_exactly`` in tests/test_grasps.py.
    """
    n = len(grasps)
    if n == 0:
        return np.zeros(0, dtype=bool)
    t, b = grasps.translations, grasps.closings
    half = grasps.widths / 2
    rows = np.arange(n)
    ok = np.ones(n, dtype=bool)
    contacts = []
    for sign in (1.0, -1.0):
        origin = t + sign * half[:, None] * b
        direction = -sign * b
        hits = np.stack([s.raycast(origin, direction) for s in objects])  # (S, N)
        k = np.argmin(hits, axis=0)
        h = hits[k, rows]
        found = np.isfinite(h) & (h <= 2 * half)
        ok &= found
        p = origin + np.where(found, h, 0.0)[:, None] * direction
        normals = np.stack([s.normal(p) for s in objects])  # (S, N, 3)
        contacts.append((p, normals[k, rows]))
    (pa, na), (pb, nb) = contacts
    line = pb - pa
    length = np.linalg.norm(line, axis=1)
    ok &= length >= 1e-6
    line = line / np.maximum(length, 1e-12)[:, None]
    cos_cone = 1 / np.sqrt(1 + mu**2)
    ok &= (-np.einsum("ij,ij->i", na, line) >= cos_cone) & (np.einsum("ij,ij->i", nb, line) >= cos_cone)
    return ok


def exact_masks(grasps: GraspSet, exact: ExactScene) -> dict[str, Any]:
    """Force closure, collision-free and both, per grasp; and which boxes collided how often."""
    hits = exact_collisions(grasps, exact)
    free = np.array([not h for h in hits], dtype=bool)
    closure = exact_force_closure(grasps, exact.objects)
    box_hits: dict[str, int] = {}
    for h in hits:
        for name in h:
            box_hits[name] = box_hits.get(name, 0) + 1
    return {"free": free, "closure": closure, "valid": free & closure, "box_hits": box_hits}


# --------------------------------------------------------------------------------------------
# Measurement
# --------------------------------------------------------------------------------------------


def timed_generation(cloud: SceneCloud, proposals: SceneProposals, obs: Observation,
                     seed: int) -> tuple[float, GraspSet, GenerationStats]:
    """One ``generate_grasps`` call with the default config: (ms, grasps, stats). GC before, untimed."""
    gc.collect()
    t0 = time.perf_counter()
    grasps, stats = generate_grasps(cloud, proposals, rng=np.random.default_rng(seed), views=obs)
    return (time.perf_counter() - t0) * 1e3, grasps, stats


def stats_dict(stats: GenerationStats) -> dict[str, Any]:
    return {"hypotheses": stats.hypotheses, "pairs": stats.pairs, "collision_free": stats.collision_free,
            "returned": stats.returned, "per_proposal": {str(k): v for k, v in stats.per_object.items()}}


def per_object_counts(grasps: GraspSet, masks: dict[str, Any] | None, match: dict[int, tuple[int, float]]
                      ) -> dict[str, dict[str, int]]:
    """Counts per true object name (grasps on unmatched proposals under "unmatched")."""
    names = np.array([OBJECT_NAMES[match[int(o)][0]] if int(o) in match else "unmatched"
                      for o in grasps.object_ids], dtype=object)
    out = {}
    for name in [*OBJECT_NAMES, "unmatched"]:
        sel = names == name
        if name == "unmatched" and not sel.any():
            continue
        row = {"returned": int(sel.sum())}
        if masks is not None:
            row.update({k: int((masks[k] & sel).sum()) for k in ("closure", "free", "valid")})
        out[name] = row
    return out


def evaluate(grasps: GraspSet, exact: ExactScene, match: dict[int, tuple[int, float]]) -> dict[str, Any]:
    """Exact-geometry quality of a grasp set, in total and per object, and after reference NMS."""
    t0 = time.perf_counter()
    masks = exact_masks(grasps, exact)
    nms = grasps.nms(*NMS_REFERENCE)
    nms_masks = exact_masks(nms, exact)
    n = len(grasps)
    return {
        "returned": n,
        "force_closure": int(masks["closure"].sum()),
        "collision_free": int(masks["free"].sum()),
        "valid": int(masks["valid"].sum()),
        "force_closure_share": float(masks["closure"].mean()) if n else None,
        "collision_free_share": float(masks["free"].mean()) if n else None,
        "valid_share": float(masks["valid"].mean()) if n else None,
        "colliding_boxes": masks["box_hits"],
        "per_object": per_object_counts(grasps, masks, match),
        "nms": {"translation_m": NMS_REFERENCE[0], "rotation_deg": NMS_REFERENCE[1], "kept": len(nms),
                "valid": int(nms_masks["valid"].sum()), "per_object": per_object_counts(nms, nms_masks, match)},
        "check_seconds": time.perf_counter() - t0,
    }


def benchmark_scene(scene: Scene, warmup: int, repeats: int) -> dict[str, Any]:
    """Fuse + propose once, then time generation (fixed and varying seeds) and check the grasps."""
    gc.collect()
    t0 = time.perf_counter()
    cloud, proposals = fuse_and_propose(scene.obs)
    fp_ms = (time.perf_counter() - t0) * 1e3
    match = match_proposals(proposals, scene.objects)
    exact = ExactScene.build(scene)

    for _ in range(warmup):
        timed_generation(cloud, proposals, scene.obs, FIXED_SEED)
    fixed_ms, varying_ms, varying = [], [], []
    fixed_grasps, fixed_stats = GraspSet.empty(), GenerationStats()
    for i in range(repeats):  # alternate so machine noise hits both series alike
        ms, fixed_grasps, fixed_stats = timed_generation(cloud, proposals, scene.obs, FIXED_SEED)
        fixed_ms.append(ms)
        seed = FIXED_SEED + 1 + i
        ms, grasps, stats = timed_generation(cloud, proposals, scene.obs, seed)
        varying_ms.append(ms)
        varying.append((seed, ms, grasps, stats))

    fixed = {"seed": FIXED_SEED, **summarize_ms(fixed_ms), "stats": stats_dict(fixed_stats)}
    fixed["hypotheses_per_s"] = fixed_stats.hypotheses / (fixed["median_ms"] / 1e3)
    fixed["exact"] = evaluate(fixed_grasps, exact, match)

    runs = []
    for seed, ms, grasps, stats in varying:
        masks = exact_masks(grasps, exact)
        per_obj = per_object_counts(grasps, masks, match)
        runs.append({"seed": seed, "ms": ms, **stats_dict(stats), "hypotheses_per_s": stats.hypotheses / (ms / 1e3),
                     "valid": int(masks["valid"].sum()),
                     "min_valid_per_object": min(per_obj[n]["valid"] for n in OBJECT_NAMES)})
    seeds = {"seeds": [r["seed"] for r in runs], **summarize_ms(varying_ms), "runs": runs}
    for key in ("hypotheses", "pairs", "collision_free", "returned", "valid", "min_valid_per_object",
                "hypotheses_per_s"):
        vals = np.array([r[key] for r in runs], dtype=float)
        seeds[key] = {"median": float(np.median(vals)), "min": float(vals.min()), "max": float(vals.max())}

    v0 = scene.obs.views[0]
    return {
        "size": f"{v0.width}x{v0.height}",
        "views": len(scene.obs.views),
        "fx": float(v0.camera.fx),
        "fuse_propose_ms": fp_ms,
        "fused_points": len(cloud),
        "proposals": [{"id": int(p.id), "points": int(p.num_points), "object": OBJECT_NAMES[match[int(p.id)][0]],
                       "centre_error_m": match[int(p.id)][1]} for p in proposals.objects],
        "objects_without_proposal": [n for k, n in enumerate(OBJECT_NAMES)
                                     if k not in {m[0] for m in match.values()}],
        "exact_surface_points": len(exact.surface),
        "fixed_seed": fixed,
        "varying_seeds": seeds,
    }


# --------------------------------------------------------------------------------------------
# Memory child
# --------------------------------------------------------------------------------------------


def child_main(scene_name: str) -> int:
    """``--child``: render the scene, run fusion + proposals + generation, print memory facts as JSON.
    Returns the exit status, 0."""
    scenes, _ = build_scenes(import_synthetic(), [scene_name])
    scene = scenes[scene_name]
    hwm_rendered = proc_status_kb("VmHWM")
    returned = 0
    for _ in range(CHILD_RUNS):
        cloud, proposals = fuse_and_propose(scene.obs)
        grasps, _ = generate_grasps(cloud, proposals, rng=np.random.default_rng(FIXED_SEED), views=scene.obs)
        returned = len(grasps)
    print(json.dumps({"vmhwm_after_render_kb": hwm_rendered, "vmhwm_kb": proc_status_kb("VmHWM"),
                      "runs": CHILD_RUNS, "returned": returned}))
    return 0


def measure_child_memory(scene_name: str) -> dict[str, Any]:
    """Peak RSS of a child that renders ``scene_name`` and runs the whole pipeline (see
    ``_common.measure_child``: call this before the parent grows; the child's own ``VmHWM`` is
    reported as a cross-check)."""
    out, child = measure_child(__file__, ["--child", "--scene", scene_name], head={"scene": scene_name})
    if child is not None:
        out.update({"child_vmhwm_mb": kb_to_mb(child["vmhwm_kb"]),
                    "child_vmhwm_after_render_mb": kb_to_mb(child["vmhwm_after_render_kb"]),
                    "child_runs": child["runs"], "child_returned": child["returned"]})
    return out


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def grasps_machine_info() -> dict[str, Any]:
    return machine_info({"numpy": np.__version__, "scipy": scipy.__version__, "dualgrasp": module_version(dualgrasp),
                         "git": git_state()})  # untracked files do not count as changes


def versions_line(m: dict[str, Any]) -> str:
    return (f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, dualgrasp {m['dualgrasp']} "
            f"(git {m['git'] or '-'})")


def check_targets(main: dict[str, Any], mem: dict[str, Any]) -> list[dict[str, Any]]:
    fixed = main["fixed_seed"]
    ex = fixed["exact"]
    per = ex["per_object"]
    min_valid = min(per[n]["valid"] for n in OBJECT_NAMES)
    min_returned = min(per[n]["returned"] for n in OBJECT_NAMES)
    peak = mem.get("peak_rss_mb")
    if peak is not None and peak > mem["child_vmhwm_mb"] + 1.0:
        peak = mem["child_vmhwm_mb"]  # ru_maxrss counted the parent's image at spawn (see print_report)
    return [
        {"target": f">= {TARGET_VALID_GRASPS} collision-free force-closure grasps (4 objects, seed {FIXED_SEED})",
         "value": ex["valid"], "status": "PASS" if ex["valid"] >= TARGET_VALID_GRASPS else "FAIL"},
        {"target": f"median generate_grasps < {TARGET_MEDIAN_MS:g} ms", "value": fixed["median_ms"],
         "status": "PASS" if fixed["median_ms"] < TARGET_MEDIAN_MS else "FAIL"},
        {"target": "every object gets grasps (>= 1 collision-free force-closure)", "value": min_valid,
         "detail": f"fewest per object: {min_valid} valid, {min_returned} returned",
         "status": "PASS" if min_valid >= 1 else "FAIL"},
        {"target": f"peak RSS < {TARGET_PEAK_MB:g} MB (child: fusion + proposals + generation)", "value": peak,
         "status": "SKIP" if peak is None else ("PASS" if peak < TARGET_PEAK_MB else "FAIL")},
    ]


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _range(r: dict[str, float], fmt: str = ".0f") -> str:
    return f"{r['median']:{fmt}} [{r['min']:{fmt}} .. {r['max']:{fmt}}]"


def print_scene(name: str, sc: dict[str, Any], is_main: bool) -> None:
    fixed, seeds = sc["fixed_seed"], sc["varying_seeds"]
    st, ex = fixed["stats"], fixed["exact"]
    print(f"--- scene {name}{' (main)' if is_main else ' (reference)'}: {sc['views']} views {sc['size']}, "
          f"fx {sc['fx']:.1f} px " + "-" * 20)
    props = ", ".join(f"#{p['id']} {p['object']} ({p['points']} pts, centre off {1e3 * p['centre_error_m']:.0f} mm)"
                      for p in sc["proposals"])
    print(f"fuse + propose (once, not in the grasp time): {sc['fuse_propose_ms']:.1f} ms; "
          f"{sc['fused_points']} fused points; {len(sc['proposals'])} proposals")
    print(f"  proposals: {props}")
    if sc["objects_without_proposal"]:
        print(f"  WARNING: no proposal for {', '.join(sc['objects_without_proposal'])}")
    print(f"generate_grasps, seed {fixed['seed']}      : {fmt_ms(fixed, width=7)}")
    print(f"generate_grasps, seed per run: {fmt_ms(seeds, width=7)}")
    print(f"  seed {fixed['seed']}: {st['hypotheses']} hypotheses evaluated ({fixed['hypotheses_per_s']:,.0f} /s at "
          f"the median), {st['pairs']} antipodal pairs, {st['collision_free']} collision-free hand poses, "
          f"{st['returned']} grasps returned")
    print(f"  seeds {seeds['seeds'][0]}..{seeds['seeds'][-1]} (median [min .. max]): hypotheses "
          f"{_range(seeds['hypotheses'])}, pairs {_range(seeds['pairs'])}, collision-free "
          f"{_range(seeds['collision_free'])}, returned {_range(seeds['returned'])}, "
          f"valid {_range(seeds['valid'])}, fewest valid per object {_range(seeds['min_valid_per_object'])}")
    print(f"  against the exact shapes (seed {fixed['seed']}, {ex['returned']} grasps, surface sampled every "
          f"{1e3 * SURFACE_SPACING:g} mm, {sc['exact_surface_points']} points):")
    print(f"    force closure at mu={MU:g} (exact normals): {ex['force_closure']:5d}  {_pct(ex['force_closure_share'])}")
    print(f"    collision-free (exact shapes)        : {ex['collision_free']:5d}  {_pct(ex['collision_free_share'])}")
    print(f"    collision-free force-closure grasps  : {ex['valid']:5d}  {_pct(ex['valid_share'])}")
    if ex["colliding_boxes"]:
        print(f"    colliding hand boxes: {ex['colliding_boxes']}")
    nms = ex["nms"]
    nms_label = f"NMS {100 * nms['translation_m']:g}cm/{nms['rotation_deg']:g}deg"
    print(f"  {'per object':14}{'returned':>9}{'closure':>9}{'free':>7}{'valid':>7}{nms_label:>18}{'NMS valid':>11}")
    for obj, row in ex["per_object"].items():
        nrow = nms["per_object"].get(obj, {"returned": 0, "valid": 0})
        print(f"    {obj:12}{row['returned']:9d}{row['closure']:9d}{row['free']:7d}{row['valid']:7d}"
              f"{nrow['returned']:18d}{nrow['valid']:11d}")
    print(f"    {'total':12}{ex['returned']:9d}{ex['force_closure']:9d}{ex['collision_free']:7d}{ex['valid']:7d}"
          f"{nms['kept']:18d}{nms['valid']:11d}")


def print_report(rep: dict[str, Any]) -> None:
    title = "dualgrasp benchmark: antipodal grasp generation (synthetic four-object tabletop, two views)"
    print_header(rep, title, 96, versions_line(rep["machine"]))
    print(f"scene     : tests/synthetic.py four_objects() (box, can, sphere, tall box on a table), exact depth from "
          f"its two CAMERA_POSES; 640x480 rendered here with intrinsics_from_fov(640, 480, {FOV_Y_DEG:g}) "
          f"(this renderer reproduces synthetic.render at 320x240 exactly: "
          f"{'yes' if rep['renderer_matches_helper'] else 'NO'})")
    print(f"protocol  : {rep['warmup']} warm-up + {rep['repeats']} timed runs per series, alternating seed "
          f"{FIXED_SEED} / a new seed; views given (shadow test on); GC before each run, untimed")
    cfg = rep["grasp_config"]
    print("config    : default GraspConfig: " + ", ".join(f"{k}={v}" for k, v in cfg.items()))
    print()
    for name, sc in rep["scenes"].items():
        print_scene(name, sc, name == rep["main_scene"])
        print()
    main = rep["scenes"][rep["main_scene"]]
    ours = main["fixed_seed"]["hypotheses_per_s"]
    print(f"peer      : GPD hand search ~{GPD_HANDS_PER_SECOND:,.0f} hand orientations/s on a CPU (published figure, "
          f"NOT measured here)")
    print(f"            dualgrasp {ours:,.0f} hypotheses/s ({rep['main_scene']}, seed {FIXED_SEED}, median) = "
          f"{ours / GPD_HANDS_PER_SECOND:.2f}x GPD's figure; indicative only: the hypotheses differ (ours: "
          f"antipodal pair x orientation x insertion, tested against fingers, hand top, body/corridor spheres, "
          f"the table plane and the camera shadows; GPD: a hand orientation at a sampled point), and so do the "
          f"machines")
    print()
    print_child_memory(rep["memory"], "child",
                       "rendering the {scene} scene + {child_runs} x fusion, proposals, generation",
                       "child_vmhwm_after_render_mb", "; the target uses VmHWM")
    print()
    print("notes:")
    for note in rep["notes"]:
        print(f"  - {note}")
    print()
    print(f"targets ({rep['main_scene']} scene):")
    for t in rep["targets"]:
        val = "-" if t["value"] is None else f"{t['value']:.1f}"
        extra = f"  ({t['detail']})" if "detail" in t else ""
        print(f"  [{t['status']}] {t['target']:72} measured {val}{extra}")
    valid = rep["targets"][0]
    if valid["status"] == "FAIL":
        print(f"         short of {TARGET_VALID_GRASPS} by {TARGET_VALID_GRASPS - valid['value']} "
              f"({100 * (TARGET_VALID_GRASPS - valid['value']) / TARGET_VALID_GRASPS:.0f} %)")


def notes() -> list[str]:
    return [
        "'valid' = collision-free force-closure grasp: passes both exact checks (copies of tests/test_grasps.py's "
        "collides_exactly and force_closure_exactly). The cameras see only the front and top of each object, so "
        "grasps may clip unseen back edges, and estimated normals are a few degrees off the exact ones.",
        "Objects are matched to proposals by the nearest true centre; grasps carry their proposal id.",
        "generate_grasps already applies its own per-object NMS (GraspConfig.nms_translation / nms_rotation_deg); "
        f"the {100 * NMS_REFERENCE[0]:g} cm / {NMS_REFERENCE[1]:g} deg NMS column is a GraspNet-style reference "
        "count over all returned grasps, not part of the pipeline.",
        "Hypotheses = antipodal pairs x orientations x insertions (GenerationStats.hypotheses); "
        "collision-free hand poses = (pair, orientation) with a collision-free insertion.",
        "Peak RSS counts the whole child process: interpreter, imports and the rendered scene included.",
    ]


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = timing_parser(__doc__, repeats=(10, "timed runs per series"), warmup=(2, "untimed warm-up runs per scene"))
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # memory-measurement child
    p.add_argument("--scene", choices=list(SCENES), default=MAIN_SCENE, help=argparse.SUPPRESS)
    return parse_timing_args(p, argv)


def main(argv: list[str] | None = None) -> int:
    argv, args = start(argv, parse_args)
    if args.child:
        return child_main(args.scene)

    # First, while this process is still small (see measure_child_memory).
    memory = measure_child_memory(MAIN_SCENE)
    machine = grasps_machine_info()
    scenes, renderer_ok = build_scenes(import_synthetic(), list(SCENES))
    results = {name: benchmark_scene(scene, args.warmup, args.repeats) for name, scene in scenes.items()}

    report: dict[str, Any] = {
        "machine": machine,
        "command": reproduce_command(__file__, argv),
        "main_scene": MAIN_SCENE,
        "renderer_matches_helper": renderer_ok,
        "warmup": args.warmup,
        "repeats": args.repeats,
        "grasp_config": dataclasses.asdict(GraspConfig()),
        "exact_check": {"mu": MU, "surface_spacing_m": SURFACE_SPACING},
        "peer": {"name": "GPD hand search", "hand_orientations_per_s": GPD_HANDS_PER_SECOND,
                 "source": "published figure, not measured here"},
        "scenes": results,
        "memory": memory,
        "notes": notes(),
        "load_average_at_end": list(os.getloadavg()),
    }
    report["targets"] = check_targets(results[MAIN_SCENE], memory)
    print_report(report)
    write_json(args.json, report, default=str)
    return 0  # a benchmark reports; it does not fail CI


if __name__ == "__main__":
    sys.exit(main())
