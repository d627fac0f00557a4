"""Benchmark: plans on the four real captures in data/real, with their frames made right.

The issue "your robot, your frames" (docs/robot.md): before it, one plan in eight on these
captures produced any grasp, and the first wall was frames (a fixed arm frame, no robot at all in
the one-camera captures, uncorrected calibration). Here each capture is put in front of a robot as
a user would:

- ``arc2017_tote_2cam``: the published calibration, refined by ICP (``--refine --reference
  camera-1``), with an example robot mount beside the tote (examples/robots/arc2017_tote.json);
  also planned as it was before (built-in rig, no refinement), for comparison;
- ``arc2017_tote_suction_1cam``, ``tum_rgbd_desk_1cam``: one camera, no pose: ``place`` (the table to
  z = 0, the objects at the built-in rig's work spot);
- ``apc2016_shelf_15view``: camera poses in a shelf frame, no robot: ``place`` too (the bin floor
  is the table), on frames 0, 7 and 14.

Every plan uses the offline rules reasoner and its own grounding. Per plan it records the outcome
(planned / partial / no_grasp), which arms got a grasp, and whether any warning is a reach warning
(an object out of an arm's reach) or a frame warning (tilted table, cameras disagreeing). It says
nothing about whether the grasp is on the named object (benchmarks/real_tasks.py scores that on the
captures with ground-truth masks); the table lists where each grasp went.

    .venv/bin/python benchmarks/real_frames.py [--json PATH] [--out runs/real_frames]

Writes benchmarks/results/real_frames.md (with --write).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import REPO, git_state, machine_info, make_parser, markdown_head, reproduce_command, start, write_json  # noqa: E402,E501

DATA = REPO / "data" / "real"

#: Plain tasks per capture: what is in the picture (data/real/README.md lists the objects).
TASKS = {
    "arc2017_tote_2cam": ["pick up the flashlight", "pick up the whisk", "pick up the scissors",
                          "pick up the wine glass"],
    "arc2017_tote_suction_1cam": ["pick up the flashlight", "pick up the tape", "pick up the glove",
                                  "pick up the box"],
    "apc2016_shelf_15view": ["pick up the book", "pick up the tissue box"],
    "tum_rgbd_desk_1cam": ["pick up the mug", "pick up the bottle", "pick up the scissors"],
}


def _setups():
    """``[(capture, setup name, observation, robot, plan config)]``: how a user would frame each capture."""
    import numpy as np

    from dualgrasp.placement import place_observation
    from dualgrasp.io.importers import import_apc2016, import_arc2017, import_tum
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import PlanConfig
    from dualgrasp.robot import DEFAULT_ROBOT, load_robot

    def placed(obs):
        return place_observation(obs, robot=DEFAULT_ROBOT, rng=np.random.default_rng(0))

    arc = import_arc2017(DATA / "arc2017_tote_2cam").observation
    out = [
        ("arc2017_tote_2cam", "before: built-in rig, published calibration", arc, DEFAULT_ROBOT, PlanConfig()),
        ("arc2017_tote_2cam", "robot.json beside the tote, --refine", arc,
         load_robot(REPO / "examples" / "robots" / "arc2017_tote.json"),
         PlanConfig(perception=PerceptionConfig(refine=True, reference="camera-1"))),
    ]
    for capture, obs in (
            ("arc2017_tote_suction_1cam", import_arc2017(DATA / "arc2017_tote_suction_1cam").observation),
            ("apc2016_shelf_15view", import_apc2016(DATA / "apc2016_shelf_15view", frames=[0, 7, 14]).observation),
            ("tum_rgbd_desk_1cam", import_tum(DATA / "tum_rgbd_desk_1cam").observation)):
        out.append((capture, "before: built-in rig, as imported", obs, DEFAULT_ROBOT, PlanConfig()))
        p = placed(obs)
        out.append((capture, f"place ({p.summary})", p.observation, DEFAULT_ROBOT, PlanConfig()))
    return out


def _run_plan(obs, task, robot, config, seed):
    import numpy as np

    from dualgrasp.errors import DualgraspError
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.base import ReasonerError
    from dualgrasp.reasoning.rules import RulesReasoner

    t = time.perf_counter()
    try:
        plan = plan_task(obs, task, reasoner=RulesReasoner(), robot=robot, config=config,
                         rng=np.random.default_rng(seed))
    except (DualgraspError, ReasonerError) as exc:
        return {"task": task, "outcome": "error", "error": str(exc), "arms": {}, "reach_warnings": [],
                "frame_warnings": [], "seconds": round(time.perf_counter() - t, 2)}
    props = {p.id: p for p in plan.perception.proposals.objects}
    arms = {}
    for hand, a in plan.arms.items():
        if a is not None:
            ext = props[next(o.proposal for o in plan.objects if o.name == a.object)].extent
            arms[hand] = {"object": a.object, "proposal_extent_cm": [round(100 * float(x), 1) for x in ext],
                          "position": [round(float(x), 3) for x in a.position]}
    reach = [w for w in plan.warnings if "out of the" in w and "reach" in w]
    frames = [w for w in plan.warnings if "T_base_cam" in w and w not in reach]
    grasps = {o.name: int((plan.candidates.object_ids == o.proposal).sum()) for o in plan.objects}
    return {"task": task, "outcome": plan.outcome, "allocation": plan.allocation, "arms": arms,
            "reach_warnings": reach, "frame_warnings": frames, "warnings": plan.warnings, "proposals": len(props),
            "candidates_on_object": grasps, "seconds": round(time.perf_counter() - t, 2)}


def main(argv: list[str] | None = None) -> int:
    p = make_parser(__doc__)
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")
    p.add_argument("--write", action="store_true", help="write benchmarks/results/real_frames.md")
    p.add_argument("--seed", type=int, default=0)
    argv, args = start(argv, p.parse_args)
    import dualgrasp

    rep = {"machine": machine_info({"dualgrasp": dualgrasp.__version__, "git": git_state()}),
           "command": reproduce_command(__file__, argv), "setups": []}
    for capture, setup, obs, robot, config in _setups():
        rows = [_run_plan(obs, task, robot, config, args.seed) for task in TASKS[capture]]
        rep["setups"].append({"capture": capture, "setup": setup, "robot": robot.name, "plans": rows})
        print(f"{capture} [{setup}]")
        for r in rows:
            got = ", ".join(f"{h}: {a['object']}" for h, a in r["arms"].items()) or "-"
            print(f"  {r['task']!r}: {r['outcome']} ({got}); reach warnings {len(r['reach_warnings'])}, "
                  f"frame warnings {len(r['frame_warnings'])}" + (f"; {r['error']}" if r.get("error") else ""))
    md = _markdown(rep)
    if args.write:
        (REPO / "benchmarks" / "results" / "real_frames.md").write_text(md)
        print("wrote benchmarks/results/real_frames.md")
    write_json(args.json, rep)
    return 0


def _markdown(rep: dict) -> str:
    lines = markdown_head(rep, "Plans on the real captures, frames made right (benchmarks/real_frames.py)") + [
             "Rules reasoner, its own grounding, seed 0. *with a grasp*: plans whose outcome is planned or "
             "partial. *failed for reach*: plans with a warning that an object is out of an arm's reach. "
             "Whether a grasp is on the named object is not judged here (benchmarks/real_tasks.py judges it on "
             "the masked captures): the last column says which proposal (its size) each grasp went to.", "",
             "| capture | setup | plans | with a grasp | failed for reach | frame warnings | candidate grasps on the "
             "named object | grasps went to |",
             "|---|---|---|---|---|---|---|---|"]
    for s in rep["setups"]:
        plans = s["plans"]
        got = sum(r["outcome"] in ("planned", "partial") for r in plans)
        reach = sum(bool(r["reach_warnings"]) for r in plans)
        frames = sorted({"camera disagreement" if "disagrees" in w else "tilted table" if "tilted" in w
                         else "scene below the plane" if "below the support plane" in w
                         else "no horizontal plane" if "no horizontal" in w else w.split(":")[0]
                         for r in plans for w in r["frame_warnings"]})
        where = "; ".join(f"{r['task'].removeprefix('pick up the ')}: " + (", ".join(
            f"{h} {a['object']} ({' x '.join(f'{x:g}' for x in a['proposal_extent_cm'])} cm)"
            for h, a in r["arms"].items()) or r["outcome"]) for r in plans)
        cands = ", ".join(f"{n}: {c}" for r in plans for n, c in (r.get("candidates_on_object") or {}).items())
        lines.append(f"| {s['capture']} | {s['setup']} | {len(plans)} | {got} | {reach} | "
                     f"{', '.join(frames) or '-'} | {cands or '-'} | {where} |")
    for label, pick in (("before (as imported, built-in rig)", True), ("frames made right", False)):
        plans = [r for s in rep["setups"] if s["setup"].startswith("before") == pick for r in s["plans"]]
        lines += ["", f"**{label}**: {len(plans)} plans, {sum(r['outcome'] in ('planned', 'partial') for r in plans)} "
                  f"with a grasp, {sum(bool(r['reach_warnings']) for r in plans)} failed for reach, "
                  f"{sum(any('not found' in w for w in r.get('warnings', [])) for r in plans)} with a name not found."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
