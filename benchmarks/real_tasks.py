"""Benchmark: plain tasks on the masked real captures, scored against their ground-truth masks.

The tasks and their truth are in data/real/tasks.json, beside the data: which ground-truth objects
count as "the tissue box" or "the bottle". Each capture is loaded as benchmarks/segmentation.py loads
it (one-camera captures put in front of the built-in rig with ``place``) and every task is planned
twice with the offline rules reasoner:

- **masks given**: the named object's ground-truth mask (its first truth object's) is attached to
  the views under the task's noun and the plan grounds by masks (``--grounding masks``), as a user
  with an external segmenter would;
- **own grounding**: the rules reasoner's size priors on the proposals.

A plan is *right* when it has at least one grasp and every planned hand's grasp centre projects into
one of the truth objects' masks (dilated by ``tolerance_px``) in a view that has that mask. It says
whether the hands are on the right objects, not whether the grasps hold.

Part-level truth we labelled ourselves: the ARC 2017 two-camera tote, whose whisk must be held by
its wooden handle (masks from benchmarks/label_arc_whisk.py, "whisk handle"; the wire balloon does
not count). It is framed as benchmarks/real_frames.py frames it (the example robot mount beside the
tote, the published calibration refined by ICP onto camera-1) and planned with own grounding only
(there is no mask of the whole whisk to give).

    .venv/bin/python benchmarks/real_tasks.py [--write] [--json PATH] [--split none]

Writes benchmarks/results/real.md with --write.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, git_state, machine_info, make_parser, markdown_head, reproduce_command, start, write_json  # noqa: E402,E501

TASKS = REPO / "data" / "real" / "tasks.json"
RESULTS = REPO / "benchmarks" / "results" / "real.md"


def _on_truth(plan, gt: dict, names: list[str], tol: int) -> tuple[bool, list[str]]:
    """Whether every planned hand's contact centre projects into a truth mask; per hand, what it hit."""
    import cv2
    import numpy as np

    from dualgrasp.geometry.transforms import apply, invert

    hands = {h: a for h, a in plan.arms.items() if a is not None}
    if not hands:
        return False, []
    kernel = np.ones((2 * tol + 1, 2 * tol + 1), np.uint8)
    views = plan.perception.observation.views
    hits = []
    for hand, a in hands.items():
        hit = None
        for vi, objs in gt.items():
            v = views[vi]
            uv, z = v.camera.project(apply(invert(v.T_base_cam), np.asarray(a.center, dtype=float)[None]))
            if z[0] <= 0:
                continue
            u, w = int(round(uv[0, 0])), int(round(uv[0, 1]))
            if not (0 <= u < v.width and 0 <= w < v.height):
                continue
            for name, mask in objs:
                if name in names and cv2.dilate(mask.astype(np.uint8), kernel)[w, u]:
                    hit = name
        hits.append(f"{hand}: {hit or 'off the object'}")
        if hit is None:
            return False, hits
    return True, hits


def _labelled_by_us() -> dict:
    """``{capture: (observation, {view: [(name, mask)]}, robot, refine onto)}``: the captures whose
    truth is our own part labels beside the data (benchmarks/label_arc_whisk.py)."""
    import cv2

    from dualgrasp.io.importers import import_arc2017
    from dualgrasp.robot import load_robot

    arc = REPO / "data" / "real" / "arc2017_tote_2cam"
    gt = {}
    for view in (0, 1):
        path = arc / f"whisk-handle-{view}.ours.png"
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise SystemExit(f"{path}: missing; run benchmarks/label_arc_whisk.py")
        gt[view] = [("whisk handle", mask > 0)]
    robot = load_robot(REPO / "examples" / "robots" / "arc2017_tote.json")
    return {"arc2017_tote_2cam": (import_arc2017(arc).observation, gt, robot, "camera-1")}


def main(argv: list[str] | None = None) -> int:
    p = make_parser(__doc__)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument("--write", action="store_true", help=f"write {RESULTS.relative_to(REPO)}")
    p.add_argument("--split", default="regions", help="proposal split: regions (the default of ProposalConfig) or none (docs/fusion.md)")
    argv, args = start(argv, p.parse_args)
    import numpy as np

    import dualgrasp
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import PlanConfig, plan_task
    from dualgrasp.reasoning.rules import RulesReasoner
    from dualgrasp.robot import DEFAULT_ROBOT
    from dualgrasp.scene import Observation
    from segmentation import captures

    spec = json.loads(TASKS.read_text(encoding="utf-8"))
    tol = int(spec["tolerance_px"])
    loaded = {name: (obs, gt, DEFAULT_ROBOT, None) for name, obs, gt, _ in captures()}
    loaded.update(_labelled_by_us())
    rep = {"machine": machine_info({"dualgrasp": dualgrasp.__version__, "git": git_state()}),
           "command": reproduce_command(__file__, argv), "split": args.split, "rows": []}
    for t in spec["tasks"]:
        obs, gt, robot, reference = loaded[t["capture"]]
        perception = PerceptionConfig(measure=False, proposals=ProposalConfig(split=args.split),
                                      refine=reference is not None, reference=reference or 0)
        known = {n for objs in gt.values() for n, _ in objs}
        if not set(t["objects"]) <= known:  # the truth must name what the capture's labels hold
            raise SystemExit(f"{TASKS}: {t['capture']!r} has no ground-truth object "
                             f"{sorted(set(t['objects']) - known)}; it has {sorted(known)}")
        for mode in t.get("modes", ("masks given", "own grounding")):
            use = obs
            grounding = "geometric"
            if mode == "masks given":
                first = t["objects"][0]
                views = []
                for vi, v in enumerate(obs.views):
                    m = next((mk for n, mk in gt.get(vi, []) if n == first), None)
                    views.append(v if m is None else replace(v, masks={t["object"]: m}))
                use, grounding = Observation(tuple(views), obs.workspace, obs.meta), "masks"
            plan = plan_task(use, t["task"], reasoner=RulesReasoner(), objects=[t["object"]], robot=robot,
                             config=PlanConfig(grounding=grounding, perception=perception), rng=np.random.default_rng(0))
            right, hits = _on_truth(plan, gt, t["objects"], tol)
            row = {"capture": t["capture"], "task": t["task"], "mode": mode, "outcome": plan.outcome, "right": right,
                   "hands": hits, "warnings": plan.warnings,
                   "candidates_on_object": int(sum((plan.candidates.object_ids == o.proposal).sum()
                                                   for o in plan.objects))}
            rep["rows"].append(row)
            print(f"{t['capture']}: {t['task']!r} [{mode}]: {plan.outcome}, {'RIGHT' if right else 'not right'} "
                  f"({', '.join(hits) or 'no hand'}); {row['candidates_on_object']} candidates on the object")
    lines = _markdown(rep)
    print("\n".join(lines[-3:]))
    if args.write:
        RESULTS.write_text("\n".join(lines) + "\n")
        print(f"wrote {RESULTS.relative_to(REPO)}")
    write_json(args.json, rep)
    return 0


def _markdown(rep: dict) -> list[str]:
    lines = markdown_head(rep, "Plain tasks on the masked real captures (benchmarks/real_tasks.py)",
                          f"Proposal split: `{rep['split']}`.") + [
             "Tasks and truth: data/real/tasks.json. Rules reasoner. *right*: a grasp, and every planned hand's "
             "grasp centre inside a truth object's mask. Captures loaded as benchmarks/segmentation.py loads them "
             "(one camera: `place`).", "",
             "| capture | task | mode | outcome | right | hands | candidates on the object |", "|---|---|---|---|---|---|---|"]
    for r in rep["rows"]:
        lines.append(f"| {r['capture']} | {r['task']} | {r['mode']} | {r['outcome']} | {'yes' if r['right'] else 'no'} "
                     f"| {'; '.join(r['hands']) or '-'} | {r['candidates_on_object']} |")
    lines.append("")
    for mode, target in (("masks given", 0.8), ("own grounding", 0.6)):
        rows = [r for r in rep["rows"] if r["mode"] == mode]
        n = sum(r["right"] for r in rows)
        lines.append(f"- {mode}: {n}/{len(rows)} plans put every hand on the right object (target {target:.0%}): "
                     f"{'met' if n >= target * len(rows) else 'NOT met'}")
    return lines


if __name__ == "__main__":
    sys.exit(main())
