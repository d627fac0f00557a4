"""Benchmark: the planner (``plan_task``) on simulated two-view 640x480 scenes.

Scenes: ``simulate(task, seed)`` for ``pour`` and ``open_bottle``, and a three-object scene
built here (``pour`` plus a drill: a custom :class:`dualgrasp.sim.tasks.Task` passed to
``simulate``; no stored task has three target objects). Scene simulation is not timed.

1. **Rules reasoner** (no reasoner cost): ``plan_task(obs, sentence, reasoner=RulesReasoner(),
   rng=default_rng(r))``; the median of every stage of ``plan.timings_s`` and of the wall time,
   the planning on top of grasp generation = wall - perception - grasps, and beyond all grasp
   generation = that less the dense sampling of the chosen cells (``timings_s["sampling"]``, part
   of the choice). Target: the median beyond grasp generation under 0.5 s per scene kind.
2. **OpenAI-compatible reasoner over loopback HTTP**: ``tests/chat_server.py``'s ``ChatServer``
   started in this process, answering every request after ``--delay`` (1.0 s) through its
   ``handler``; ``OpenAIReasoner(model="bench-vlm", base_url=server.base_url,
   api_key_env="DG_BENCH_KEY")``, ``objects=["bottle", "cup", "drill"]`` given (no extraction
   round trip), geometric grounding (the default: no grounding round trip). Targets: the
   whole plan under 2.5 s (two sequential 1 s round trips plus local work), 1 allocation + 3
   concurrent cell requests per plan, 3 requests in flight at once.
3. **Peak memory**: peak RSS (``ru_maxrss`` from ``os.wait4`` of that very child) of a child
   process running ``python -m dualgrasp.cli plan SCENE --task ... --out DIR`` on scenes written
   by ``simulate`` + ``save_simulated`` (in another child). Target: under 1.5 GB.

The handler's answers: it reads the object names (allocation prompt) or the object name, arm,
grid size and cell count (cell prompt) from the request's text, like the tests do. A valid cell
answer must also name a cell that covers the object, which the text does not tell; so the
answers come from the rules reasoner's own answers for the same scene and rng seed (same
perception, same grids: an untimed rules plan, the one of part 1), checked against the cell
count in the prompt, falling back to the centre cell. Repair turns (an answer the reasoner
rejected) are counted and reported.

Peak memory is measured first, while this process is small: on Linux a child's ``ru_maxrss``
also counts the memory image it had before exec (the parent's resident set at spawn). The
child's ``VmHWM``, polled from /proc while it runs, is reported as a cross-check (a lower bound).

The script reports targets as PASS/FAIL and always exits 0. Run from the repository root::

    .venv/bin/python benchmarks/plan.py [--scenes 3] [--repeats 3] [--vlm-repeats 2] [--delay 1.0] [--json PATH]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if str(Path(__file__).resolve().parent) not in sys.path:  # the shared helpers, however this script is started
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (REPO, add_json_option, dist_version, git_state, kb_to_mb, machine_info,  # noqa: E402
                     make_parser, print_header, proc_status_kb, reproduce_command, start, summarize, write_json)

TESTS = REPO / "tests"

#: Targets from the issue.
TARGET_ON_TOP_S = 0.5  # planning beyond perception and all grasp generation, median, rules reasoner
TARGET_VLM_TOTAL_S = 2.5  # three-object plan with a 1 s-per-answer endpoint, median
TARGET_PEAK_MB = 1500.0  # peak RSS of `dualgrasp plan`, MB = 10^6 bytes

STAGES = ("perception", "grasps", "grounding", "allocation", "cells", "choice", "sampling")

#: The scenes: id -> (sentence, target objects passed to plan_task or None: the reasoner extracts them).
THREE = "pour_and_drill"
THREE_OBJECTS = ["bottle", "cup", "drill"]
SCENES: dict[str, tuple[str | None, list[str] | None]] = {
    "pour": (None, None),  # None: the task's own sentence
    "open_bottle": (None, None),
    THREE: ("Pour from the bottle into the cup and pick up the drill", THREE_OBJECTS),
}

BENCH_KEY_ENV = "DG_BENCH_KEY"
BENCH_MODEL = "bench-vlm"


# --------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------


def make_task(scene_id: str):
    """The Task of a scene id: a stored task, or the three-object one built from ``pour``."""
    from dualgrasp.sim.tasks import Task, load_task  # noqa: PLC0415 - heavy imports after the memory child

    if scene_id != THREE:
        return load_task(scene_id)
    pour = load_task("pour").model_dump()
    drill = {"name": "drill", "kind": "drill", "target": True,
             "place": {"x": [0.42, 0.65], "y": [-0.30, 0.30], "yaw_deg": [-180, 180]}}
    pour.update(
        id=THREE,
        sentence=SCENES[THREE][0],
        objects=list(pour["objects"]) + [drill],
        strategy={"mode": "parallel", "objects": {**pour["strategy"]["objects"],
                                                   "drill": {"arm": "right", "right": {"parts": ["handle"]}}}},
        rationale="Benchmark scene: three target objects for two arms (one of them stays unplanned).",
    )
    return Task.model_validate(pour)


def sentence_of(scene_id: str, task) -> str:
    return SCENES[scene_id][0] or task.sentence


def child_simulate(scene_id: str, seed: int, out: Path) -> None:
    """``--child-simulate``: simulate + save_simulated one scene."""
    from dualgrasp.sim.world import save_simulated, simulate  # noqa: PLC0415

    task = make_task(scene_id)
    save_simulated(simulate(task, seed), out)
    print(json.dumps({"scene": scene_id, "seed": seed, "sentence": sentence_of(scene_id, task)}))


# --------------------------------------------------------------------------------------------
# Statistics and small helpers
# --------------------------------------------------------------------------------------------


def _fmt(s: dict[str, Any], unit: str = "s", scale: float = 1.0, digits: int = 3) -> str:
    f = f"{{:.{digits}f}}"
    return (f"median {f.format(s['median'] * scale)} {unit}  IQR {f.format(s['iqr'] * scale)} "
            f"[p25 {f.format(s['p25'] * scale)}, p75 {f.format(s['p75'] * scale)}]  "
            f"min {f.format(s['min'] * scale)}  max {f.format(s['max'] * scale)}  (n={s['n']})")


def grounding_correct(plan, truth: dict) -> bool:
    """Every planned object's proposal centre is nearest (in x, y) to the truth object of that name."""
    import numpy as np  # noqa: PLC0415

    objs = [(o["name"], np.asarray(o["T_base_object"])[:2, 3]) for o in truth["objects"]]
    for op in plan.objects:
        nearest = min(objs, key=lambda t: float(np.linalg.norm(t[1] - np.asarray(op.center)[:2])))[0]
        if nearest != op.name:
            return False
    return True


# --------------------------------------------------------------------------------------------
# 3. Peak memory of `dualgrasp plan` (first: while this process is small)
# --------------------------------------------------------------------------------------------


def run_child(cmd: list[str], workdir: Path, label: str) -> dict[str, Any]:
    """Run ``cmd``; its own rusage (``os.wait4``), exit code, wall time and a VmHWM lower bound."""
    out_f, err_f = workdir / f"{label}.stdout", workdir / f"{label}.stderr"
    parent_rss = proc_status_kb("VmRSS")
    t0 = time.perf_counter()
    with open(out_f, "wb") as so, open(err_f, "wb") as se:
        proc = subprocess.Popen(cmd, stdout=so, stderr=se, cwd=REPO, env={**os.environ, "COLUMNS": "200"})
        hwm = None
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            h = proc_status_kb("VmHWM", proc.pid)
            if h is not None:
                hwm = max(hwm or 0, h)
            time.sleep(0.02)
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here; keep Popen consistent
    return {"command": shlex.join(cmd), "returncode": proc.returncode, "seconds": time.perf_counter() - t0,
            "ru_maxrss_mb": kb_to_mb(ru.ru_maxrss), "vmhwm_polled_mb": kb_to_mb(hwm),
            "parent_rss_at_spawn_mb": kb_to_mb(parent_rss),
            "stdout": out_f.read_text(errors="replace"), "stderr": err_f.read_text(errors="replace")}


def measure_memory(seed: int) -> dict[str, Any]:
    """Simulate + save (child 1), then ``python -m dualgrasp.cli plan`` (child 2, measured), per scene."""
    work = Path(tempfile.mkdtemp(prefix="dg-plan-bench-"))
    out: dict[str, Any] = {"seed": seed, "runs": {}}
    try:
        for scene_id in ("pour", THREE):
            scene_dir = work / f"scene_{scene_id}"
            sim = run_child([sys.executable, str(Path(__file__).resolve()), "--child-simulate", scene_id,
                             "--seed", str(seed), "--out", str(scene_dir)], work, f"sim_{scene_id}")
            if sim["returncode"] != 0:
                out["runs"][scene_id] = {"error": f"simulate child exited {sim['returncode']}: "
                                                  f"{sim['stderr'].strip()[-1500:]}"}
                continue
            info = json.loads(sim["stdout"].strip().splitlines()[-1])
            cmd = [sys.executable, "-m", "dualgrasp.cli", "plan", str(scene_dir), "--task", info["sentence"],
                   "--out", str(work / f"plan_{scene_id}"), "--seed", "0"]
            objects = SCENES[scene_id][1]
            if objects:
                cmd += ["--objects", ",".join(objects)]
            res = run_child(cmd, work, f"plan_{scene_id}")
            res["plan_json_written"] = (work / f"plan_{scene_id}" / "plan.json").is_file()
            res["command"] = res["command"].replace(str(work), "$TMP")
            if res["returncode"] != 0:
                res["error"] = f"plan child exited {res['returncode']}: {res['stderr'].strip()[-1500:]}"
            res.pop("stderr")
            res["stdout"] = res["stdout"].strip().splitlines()
            out["runs"][scene_id] = res
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


# --------------------------------------------------------------------------------------------
# 1. Rules reasoner
# --------------------------------------------------------------------------------------------


def timed_plan(obs, sentence: str, reasoner, objects: list[str] | None, rng_seed: int):
    import numpy as np  # noqa: PLC0415

    from dualgrasp.planning.plan import plan_task  # noqa: PLC0415

    gc.collect()
    t0 = time.perf_counter()
    plan = plan_task(obs, sentence, reasoner=reasoner, objects=objects, rng=np.random.default_rng(rng_seed))
    return time.perf_counter() - t0, plan


def bench_rules(scenes: dict, repeats: int, warmup: int) -> tuple[dict[str, Any], dict]:
    """Alternate the scene kinds within each repeat. Returns (results, oracle answers per run)."""
    from dualgrasp.reasoning.rules import RulesReasoner  # noqa: PLC0415

    runs: dict[str, list[dict[str, Any]]] = {sid: [] for sid in SCENES}
    oracle: dict[tuple[str, int, int], dict[str, Any]] = {}
    for sid in SCENES:  # warm-up: imports, caches (one scene of each kind, untimed)
        for _ in range(warmup):
            seed0 = min(scenes[sid])
            timed_plan(scenes[sid][seed0].observation, sentence_of(sid, scenes[sid][seed0].task), RulesReasoner(),
                       SCENES[sid][1], 0)
    for r in range(repeats):
        for seed in sorted(next(iter(scenes.values()))):
            for sid in SCENES:
                sc = scenes[sid][seed]
                wall, plan = timed_plan(sc.observation, sentence_of(sid, sc.task), RulesReasoner(), SCENES[sid][1], r)
                t = plan.timings_s
                runs[sid].append({
                    "scene_seed": seed, "rng_seed": r, "wall": wall, **{k: t.get(k, 0.0) for k in STAGES},
                    "on_top": wall - t["perception"] - t["grasps"],
                    "beyond": wall - t["perception"] - t["grasps"] - t.get("sampling", 0.0),
                    "candidates": len(plan.candidates), "proposals": len(plan.perception.proposals.objects),
                    "arm_allocation": plan.allocation, "mode": plan.mode,
                    "arms_planned": sum(a is not None for a in plan.arms.values()),
                    "warnings": list(plan.warnings), "grounding_correct": grounding_correct(plan, sc.truth),
                })
                oracle[(sid, seed, r)] = {"allocation": dict(plan.allocation),
                                          "cells": {o.name: {h: list(c) for h, c in o.cells.items()}
                                                    for o in plan.objects}}
    out = {}
    for sid, rs in runs.items():
        out[sid] = {
            "sentence": sentence_of(sid, scenes[sid][min(scenes[sid])].task),
            "objects": SCENES[sid][1],
            "stages": {k: summarize([x[k] for x in rs]) for k in (*STAGES, "wall", "on_top", "beyond")},
            "candidates": summarize([x["candidates"] for x in rs]),
            "grounding_correct": sum(x["grounding_correct"] for x in rs),
            "arms_planned": summarize([x["arms_planned"] for x in rs]),
            "runs_with_warnings": sum(bool(x["warnings"]) for x in rs),
            "allocations": sorted({json.dumps(x["arm_allocation"]) for x in rs}),
            "runs": rs,
        }
    return out, oracle


# --------------------------------------------------------------------------------------------
# 2. OpenAI-compatible reasoner against the loopback server
# --------------------------------------------------------------------------------------------

_NAME_RE = re.compile(r"a crop of the (.+?) \(")
_GRID_RE = re.compile(r"with a (\d+) x (\d+) grid")
_COUNT_RE = re.compile(r"numbered 1 to (\d+)")
_ARM_RE = re.compile(r"\('(left|right|bimanual)'\)")
_ALLOC_LINE_RE = re.compile(r"^- (.+?): \d", re.M)


class ScriptedVLM:
    """The server's handler: a valid answer to every request, after ``delay`` seconds."""

    def __init__(self, delay: float):
        self.delay = delay
        self.oracle: dict[str, Any] = {"allocation": {}, "cells": {}}
        self.kinds: list[str] = []
        self.fallbacks = 0

    def __call__(self, rec):
        from chat_server import answer, status  # noqa: PLC0415 - tests/ is on sys.path

        text = rec.text(1)  # the first user turn (repairs come after it)
        if "Decide for each object which arm" in text:
            self.kinds.append("allocate")
            names = _ALLOC_LINE_RE.findall(text)
            alloc = self.oracle["allocation"]
            return answer({"objects": [{"name": n, "arm": alloc.get(n, "right")} for n in names]},
                          delay=self.delay)
        if "grid drawn over it" in text:
            self.kinds.append("cells")
            name = _NAME_RE.search(text).group(1)
            rows, cols = map(int, _GRID_RE.search(text).groups())
            n = int(_COUNT_RE.search(text).group(1))
            arm = _ARM_RE.search(text).group(1)
            known = self.oracle["cells"].get(name, {})
            valid = {str(i) for i in range(1, n + 1)}
            centre = str((rows // 2) * cols + cols // 2 + 1)
            other = str(int(centre) - 1) if int(centre) > 1 else str(min(n, 2))

            def pick(hand: str, default: str) -> list[str]:
                got = [c for c in known.get(hand, []) if c in valid][:1]
                if not got:
                    self.fallbacks += 1
                    return [default]
                return got

            if arm == "bimanual":
                left, right = pick("left", centre), pick("right", other)
                return answer({"objects": [name], "num_hands_robot": 2, "cell_robot_left": left,
                               "cell_robot_right": right}, delay=self.delay)
            cells = pick(arm, centre)
            return answer({"objects": [name], "num_hands_robot": 1,
                           "cell_robot_left": cells if arm == "left" else [],
                           "cell_robot_right": cells if arm == "right" else []}, delay=self.delay)
        self.kinds.append("other")
        if '"objects": ["<obj>", ...]' in text:  # extraction (not expected: objects are given)
            return answer({"objects": THREE_OBJECTS}, delay=self.delay)
        return status(500, "the benchmark did not expect this question")


def bench_vlm(scenes: dict, oracle: dict, vlm_repeats: int, warmup: int, delay: float) -> dict[str, Any]:
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    from chat_server import ChatServer  # noqa: PLC0415

    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner  # noqa: PLC0415
    from dualgrasp.reasoning.rules import RulesReasoner  # noqa: PLC0415

    os.environ[BENCH_KEY_ENV] = "sk-bench-loopback-only"  # a dummy: the server is ours, on 127.0.0.1
    handler = ScriptedVLM(delay)
    sc_by_seed = scenes[THREE]
    runs: list[dict[str, Any]] = []
    with ChatServer() as server:
        server.handler = handler
        schedule = [(min(sc_by_seed), 0, False)] * warmup + [
            (seed, r, True) for r in range(vlm_repeats) for seed in sorted(sc_by_seed)]
        for seed, r, keep in schedule:
            sc = sc_by_seed[seed]
            sentence = sentence_of(THREE, sc.task)
            key = (THREE, seed, r)
            if key not in oracle:  # not run in part 1: an untimed rules plan gives the answers
                _, p = timed_plan(sc.observation, sentence, RulesReasoner(), THREE_OBJECTS, r)
                oracle[key] = {"allocation": dict(p.allocation),
                               "cells": {o.name: {h: list(c) for h, c in o.cells.items()} for o in p.objects}}
            handler.oracle = oracle[key]
            handler.kinds.clear()
            fallbacks0 = handler.fallbacks
            n0 = len(server.requests)
            server.max_in_flight = 0
            reasoner = OpenAIReasoner(model=BENCH_MODEL, base_url=server.base_url, api_key_env=BENCH_KEY_ENV)
            try:
                wall, plan = timed_plan(sc.observation, sentence, reasoner, THREE_OBJECTS, r)
            finally:
                reasoner.close()
            if not keep:
                continue
            recs = server.requests[n0:]
            cells = [x for x, k in zip(recs, handler.kinds) if k == "cells"]
            alloc = [x for x, k in zip(recs, handler.kinds) if k == "allocate"]
            t = plan.timings_s
            same = (plan.allocation == oracle[key]["allocation"]
                    and {o.name: o.cells for o in plan.objects} == oracle[key]["cells"])
            runs.append({
                "scene_seed": seed, "rng_seed": r, "wall": wall, **{k: t.get(k, 0.0) for k in STAGES},
                "reasoner": t["allocation"] + t["cells"],
                "reasoner_bound": wall - t["perception"] - t["grasps"],
                "requests": len(recs), "kinds": list(handler.kinds),
                "repairs": sum(len(x.messages) > 2 for x in recs),
                "handler_fallbacks": handler.fallbacks - fallbacks0,
                "max_in_flight": server.max_in_flight,
                "cells_overlapped": bool(cells) and max(x.start for x in cells) < min(x.end for x in cells),
                "server_allocation_s": (alloc[0].end - alloc[0].start) if alloc else None,
                "server_cells_span_s": (max(x.end for x in cells) - min(x.start for x in cells)) if cells else None,
                "arm_allocation": plan.allocation, "mode": plan.mode,
                "arms_planned": sum(a is not None for a in plan.arms.values()),
                "warnings": list(plan.warnings), "same_as_rules_plan": same,
                "grounding_correct": grounding_correct(plan, sc.truth),
                "transcript_entries": len(reasoner.transcript.entries),
                "key_in_transcript": os.environ[BENCH_KEY_ENV] in json.dumps(reasoner.transcript.entries,
                                                                              default=str),
            })
    return {
        "delay_s": delay,
        "objects": THREE_OBJECTS,
        "stages": {k: summarize([x[k] for x in runs])
                   for k in (*STAGES, "wall", "reasoner", "reasoner_bound")},
        "server_allocation_s": summarize([x["server_allocation_s"] for x in runs if x["server_allocation_s"]]),
        "server_cells_span_s": summarize([x["server_cells_span_s"] for x in runs if x["server_cells_span_s"]]),
        "requests_per_plan": sorted({x["requests"] for x in runs}),
        "kinds_per_plan": sorted({",".join(sorted(x["kinds"])) for x in runs}),
        "max_in_flight": sorted({x["max_in_flight"] for x in runs}),
        "all_cells_overlapped": all(x["cells_overlapped"] for x in runs),
        "repairs": sum(x["repairs"] for x in runs),
        "handler_fallbacks": sum(x["handler_fallbacks"] for x in runs),
        "same_as_rules_plan": sum(x["same_as_rules_plan"] for x in runs),
        "grounding_correct": sum(x["grounding_correct"] for x in runs),
        "key_in_transcript": any(x["key_in_transcript"] for x in runs),
        "runs": runs,
    }


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def plan_machine_info() -> dict[str, Any]:
    import numpy as np  # noqa: PLC0415
    import openai  # noqa: PLC0415
    import scipy  # noqa: PLC0415

    try:
        import pybullet  # noqa: PLC0415, F401

        pyb = dist_version("pybullet")
    except ImportError:
        pyb = None
    return machine_info({"numpy": np.__version__, "scipy": scipy.__version__, "openai": openai.__version__,
                         "pybullet": pyb, "dualgrasp": dist_version("dualgrasp"),
                         "git": git_state(untracked=True)})


def versions_line(m: dict[str, Any]) -> str:
    return (f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, openai {m['openai']}, "
            f"pybullet {m['pybullet'] or '-'}, dualgrasp {m['dualgrasp']} (git {m['git'] or '-'})")


def check_targets(rep: dict[str, Any]) -> list[dict[str, Any]]:
    targets = []
    for sid, res in rep["rules"].items():
        v = res["stages"]["beyond"]["median"]
        targets.append({"target": f"rules, {sid}: planning beyond grasp generation < {TARGET_ON_TOP_S:g} s (median)",
                        "value": v, "unit": "s", "status": "PASS" if v < TARGET_ON_TOP_S else "FAIL"})
    vlm = rep["vlm"]
    v = vlm["stages"]["wall"]["median"]
    targets.append({"target": f"openai, 3 objects: whole plan < {TARGET_VLM_TOTAL_S:g} s (median)", "value": v,
                    "unit": "s", "status": "PASS" if v < TARGET_VLM_TOTAL_S else "FAIL"})
    v = vlm["stages"]["reasoner_bound"]["median"]
    targets.append({"target": f"openai, 3 objects: plan minus perception+grasps < {TARGET_VLM_TOTAL_S:g} s",
                    "value": v, "unit": "s", "status": "PASS" if v < TARGET_VLM_TOTAL_S else "FAIL"})
    reqs = vlm["requests_per_plan"]
    targets.append({"target": "openai: 4 HTTP requests per plan (1 allocation + 3 cells)",
                    "value": max(reqs), "unit": "", "status": "PASS" if reqs == [4] and
                    vlm["kinds_per_plan"] == ["allocate,cells,cells,cells"] else "FAIL"})
    mif = vlm["max_in_flight"]
    targets.append({"target": "openai: 3 cell requests in flight at once", "value": min(mif), "unit": "",
                    "status": "PASS" if min(mif) >= 3 and vlm["all_cells_overlapped"] else "FAIL"})
    for sid, m in rep["memory"]["runs"].items():
        peak = m.get("ru_maxrss_mb") if m.get("returncode") == 0 and m.get("plan_json_written") else None
        targets.append({"target": f"`dualgrasp plan` ({sid}) peak RSS < {TARGET_PEAK_MB:g} MB", "value": peak,
                        "unit": "MB",
                        "status": "SKIP" if peak is None else ("PASS" if peak < TARGET_PEAK_MB else "FAIL")})
    return targets


def print_report(rep: dict[str, Any]) -> None:
    print_header(rep, "dualgrasp benchmark: plan_task on simulated two-view 640x480 scenes", 96,
                 versions_line(rep["machine"]))
    print(f"scenes    : simulate(task, seed) for seeds {rep['scene_seeds']} (not timed): "
          + "; ".join(f"{sid} {rep['rules'][sid]['sentence']!r}" + (f" objects={SCENES[sid][1]}" if SCENES[sid][1]
                                                                    else "") for sid in SCENES))
    print(f"            {THREE}: custom Task = pour + a drill (x 0.42..0.65, y -0.30..0.30), passed to simulate()")
    print(f"protocol  : {rep['warmup']} warm-up plan(s) per scene kind, then {rep['repeats']} repeat(s) x "
          f"{len(rep['scene_seeds'])} scene(s), scene kinds alternating; rng = default_rng(repeat); GC before "
          "each run, untimed; wall = perf_counter around plan_task")
    print()
    print("1. rules reasoner (no reasoner cost)")
    for sid, res in rep["rules"].items():
        s = res["stages"]
        print(f"  {sid}  ({res['candidates']['median']:.0f} candidate grasps median; grounding matches truth in "
              f"{res['grounding_correct']}/{s['wall']['n']} runs; arms planned median "
              f"{res['arms_planned']['median']:.0f}; runs with warnings {res['runs_with_warnings']}/{s['wall']['n']})")
        for k in STAGES:
            print(f"    {k:12} {_fmt(s[k])}")
        print(f"    {'wall total':12} {_fmt(s['wall'])}")
        print(f"    {'on top':12} {_fmt(s['on_top'])}   (wall - perception - grasps)")
        print(f"    {'beyond':12} {_fmt(s['beyond'])}   (on top - sampling: beyond all grasp generation)")
        print(f"    allocations: {', '.join(res['allocations'])}")
    print()
    v = rep["vlm"]
    s = v["stages"]
    print(f"2. OpenAIReasoner(model={BENCH_MODEL!r}) -> loopback ChatServer, {v['delay_s']:g} s per answer, "
          f"{THREE}, objects={v['objects']}, geometric grounding")
    for k in STAGES:
        print(f"    {k:12} {_fmt(s[k])}")
    print(f"    {'wall total':12} {_fmt(s['wall'])}")
    print(f"    {'reasoner':12} {_fmt(s['reasoner'])}   (allocation + cells stages)")
    print(f"    {'on top':12} {_fmt(s['reasoner_bound'])}   (wall - perception - grasps)")
    print(f"    server side : allocation request {_fmt(v['server_allocation_s'])}")
    print(f"                  cell requests, first start to last end {_fmt(v['server_cells_span_s'])}")
    print(f"    requests per plan: {v['requests_per_plan']} (kinds {v['kinds_per_plan']}); max_in_flight per plan: "
          f"{v['max_in_flight']}; all cell requests overlapped: {v['all_cells_overlapped']}")
    print(f"    repair turns: {v['repairs']}; handler fallbacks to the centre cell: {v['handler_fallbacks']}; "
          f"plan = the rules plan's allocation and cells in {v['same_as_rules_plan']}/{s['wall']['n']} runs; "
          f"grounding matches truth in {v['grounding_correct']}/{s['wall']['n']}; key in transcript: "
          f"{v['key_in_transcript']}")
    warn = sorted({w for x in v["runs"] for w in x["warnings"] if "already used" in w})
    if warn:
        print(f"    note: two arms, three single-arm objects: {warn[0]!r} (in every run: "
              f"{all(any('already used' in w for w in x['warnings']) for x in v['runs'])})")
    print()
    print("3. peak memory of `python -m dualgrasp.cli plan` (rules reasoner), child process")
    for sid, mm in rep["memory"]["runs"].items():
        if "error" in mm:
            print(f"  {sid}: FAILED: {mm['error']}")
            continue
        print(f"  {sid}: peak RSS {mm['ru_maxrss_mb']:.1f} MB (os.wait4 ru_maxrss of the child); polled VmHWM "
              f">= {mm['vmhwm_polled_mb'] or 0:.1f} MB; parent RSS at spawn {mm['parent_rss_at_spawn_mb']:.1f} MB; "
              f"{mm['seconds']:.1f} s; exit {mm['returncode']}; plan.json written: {mm['plan_json_written']}")
        print(f"      $ {mm['command']}")
        for line in mm["stdout"]:
            print(f"      | {line}")
    print()
    print("notes:")
    for note in rep["notes"]:
        print(f"  - {note}")
    print()
    print("targets:")
    for t in rep["targets"]:
        val = "-" if t["value"] is None else (f"{t['value']:.3f} {t['unit']}" if t["unit"] == "s" else
                                              f"{t['value']:.1f} {t['unit']}" if t["unit"] else f"{t['value']}")
        print(f"  [{t['status']}] {t['target']:66} measured {val}")


def notes(rep: dict[str, Any]) -> list[str]:
    v = rep["vlm"]["stages"]
    out = [
        "'on top' = wall time of plan_task minus its perception and grasps stages: grounding, "
        "allocation, cells (grid crops + the reasoner), choice (which may re-sample grasps densely in a chosen "
        "region) and the untimed glue between stages.",
        f"plan_task asks the reasoner (grounding, allocation, cells: two sequential round trips with the 1 s "
        f"endpoint) in a thread while it generates grasps, so the whole plan is about perception + the longer of "
        f"grasp generation ({v['grasps']['median']:.2f} s median here) and the reasoner "
        f"({v['allocation']['median'] + v['cells']['median']:.2f} s) + the choice; 'on top' then no longer "
        f"contains the reasoner's wait.",
        "The scripted answers are the rules reasoner's answers for the same scene and rng seed, served over "
        "HTTP (the prompt text gives the object, arm and cell count, not which cells cover the object); "
        "'plan = the rules plan' confirms the HTTP path delivered them intact.",
        "Three single-arm objects, two arms: one object stays unplanned (a planner warning), by design.",
        "Peak RSS counts the whole child: interpreter, imports (typer, scipy, cv2, openai), scene loading, "
        "perception, grasps, the plan and its output files. MB = 10^6 bytes.",
    ]
    return out


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = make_parser(__doc__)
    p.add_argument("--scenes", type=int, default=3, help="scene seeds 0..N-1 per scene kind (default 3)")
    p.add_argument("--repeats", type=int, default=3, help="rules-reasoner plans per scene (default 3)")
    p.add_argument("--vlm-repeats", type=int, default=2,
                   help="OpenAI-reasoner plans per three-object scene (default 2)")
    p.add_argument("--warmup", type=int, default=1, help="untimed warm-up plans per scene kind (default 1)")
    p.add_argument("--delay", type=float, default=1.0, help="loopback server answer delay, s (default 1.0)")
    add_json_option(p)
    p.add_argument("--skip-memory", action="store_true", help="do not run the memory children")
    p.add_argument("--child-simulate", metavar="SCENE", help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.scenes < 1 or args.repeats < 1 or args.vlm_repeats < 1 or args.warmup < 0 or args.delay < 0:
        p.error("--scenes, --repeats and --vlm-repeats must be >= 1, --warmup and --delay >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    argv, args = start(argv, parse_args)
    if args.child_simulate:
        child_simulate(args.child_simulate, args.seed, args.out)
        return 0

    # First, while this process is still small (see the module docstring).
    memory = {"runs": {}} if args.skip_memory else measure_memory(seed=0)

    machine = plan_machine_info()
    from dualgrasp.sim.world import simulate  # noqa: PLC0415

    seeds = list(range(args.scenes))
    scenes = {sid: {seed: simulate(make_task(sid), seed) for seed in seeds} for sid in SCENES}
    rules, oracle = bench_rules(scenes, args.repeats, args.warmup)
    vlm = bench_vlm(scenes, oracle, args.vlm_repeats, args.warmup, args.delay)

    report: dict[str, Any] = {
        "machine": machine,
        "command": reproduce_command(__file__, argv),
        "scene_seeds": seeds,
        "repeats": args.repeats,
        "vlm_repeats": args.vlm_repeats,
        "warmup": args.warmup,
        "rules": rules,
        "vlm": vlm,
        "memory": memory,
        "load_average_at_end": list(os.getloadavg()),
    }
    report["notes"] = notes(report)
    report["targets"] = check_targets(report)
    print_report(report)
    write_json(args.json, report, default=str)
    return 0  # a benchmark reports; it does not fail CI


if __name__ == "__main__":
    sys.exit(main())
