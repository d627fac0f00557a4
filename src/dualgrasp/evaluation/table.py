"""The benchmark's tables: rates per task, per group and mean, beside the seed's Table I.

Rates are percentages of successful trials per task; a group's rate and the mean are the
means of its tasks' rates (as in the seed paper, where every task has the same number of
trials).
"""

from __future__ import annotations

import io
import platform
from collections import Counter
from statistics import median
from pathlib import Path

from dualgrasp.io.atomic import write_bytes, write_text

__all__ = ["PAPER_TABLE", "PAPER_ROW", "TASK_TITLES", "GROUPS", "describe_sensor", "rates", "table_markdown",
           "friction_key", "physics_markdown", "physics_outcome", "write_tables", "write_chart"]

#: Column titles of the seed's table.
TASK_TITLES = {"stir": "Stir", "pick_pot": "Pick Pot", "open_pot": "Open Pot", "open_bottle": "Open Bottle",
               "pour": "Pour", "sweep": "Sweep", "drill": "Drill", "tray": "Tray", "stool": "Stool"}

#: The seed's task groups.
GROUPS = {"parallel": ("Parallel/Coordination", ("stir", "pick_pot", "open_pot")),
          "affordance": ("Affordance-Sensitive", ("open_bottle", "pour", "sweep", "drill")),
          "large": ("Large Object", ("tray", "stool"))}

#: The seed's Table I (real robot, 10 positions per task), strategy alignment in %.
PAPER_TABLE = {
    "Geometry-Only": {"stir": 10, "pick_pot": 20, "open_pot": 0, "open_bottle": 0, "pour": 0, "sweep": 10,
                      "drill": 0, "tray": 10, "stool": 30},
    "Arm Only": {"stir": 20, "pick_pot": 80, "open_pot": 20, "open_bottle": 20, "pour": 10, "sweep": 80,
                 "drill": 70, "tray": 30, "stool": 80},
    "Region Only": {"stir": 80, "pick_pot": 20, "open_pot": 80, "open_bottle": 80, "pour": 80, "sweep": 20,
                    "drill": 30, "tray": 80, "stool": 30},
    "VLPart": {"stir": 60, "pick_pot": 50, "open_pot": 60, "open_bottle": 50, "pour": 60, "sweep": 50,
               "drill": 50, "tray": 60, "stool": 60},
    "Ours (GPT-5)": {"stir": 100, "pick_pot": 80, "open_pot": 90, "open_bottle": 90, "pour": 80, "sweep": 100,
                     "drill": 70, "tray": 90, "stool": 100},
}

#: Our methods and the seed's row each corresponds to.
PAPER_ROW = {"geometry-only": "Geometry-Only", "arm-only": "Arm Only", "region-only": "Region Only",
             "part-seg": "VLPart", "ours": "Ours (GPT-5)"}

_CRITERIA = ("arms", "hands", "regions")


def _mean(xs) -> float:
    xs = list(xs)
    return sum(xs) / len(xs) if xs else float("nan")


def describe_seeds(seeds: list[int]) -> str:
    """``seeds 0-9`` or ``seeds 3, 5, 100-104``: runs of consecutive seeds joined."""
    runs: list[list[int]] = []
    for s in seeds:
        if runs and s == runs[-1][-1] + 1:
            runs[-1].append(s)
        else:
            runs.append([s])
    parts = [f"{r[0]}-{r[-1]}" if len(r) > 2 else ", ".join(map(str, r)) for r in runs]
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(parts)


def describe_sensor(cfg) -> str:
    """``kinect-v1 (Kinect v1 structured light, ...)``: the run's sensor model, for the table's description."""
    from dualgrasp.sim.sensor import sensor_model

    name = cfg.sensor
    return f"{name} ({sensor_model(name).description})"


def _clutter(cfg) -> str:
    k = getattr(cfg, "clutter", 0)
    return "no distractors" if k == 0 else f"{k} distractor{'s' if k > 1 else ''} per scene"


def rates(records: list[dict], methods, tasks) -> dict[str, dict[str, float]]:
    """``{method: {task: %, group: %, "mean": %}}`` of successful trials (a task without trials is
    NaN, and so are its group and the mean)."""
    return {m: _rate_row(records, m, tasks, lambda r: bool(r["success"]), skip_missing=False) for m in methods}


def _fmt(x: float) -> str:
    return "-" if x != x else f"{x:.1f}" if x != int(x) else f"{int(x)}"


def _row(title: str, row: dict, tasks, groups) -> str:
    cells = [title] + [_fmt(row.get(t, float("nan"))) for t in tasks] + [_fmt(row.get(g, float("nan")))
                                                                          for g in groups]
    mean = _fmt(row["mean"]) if "mean" in row else _fmt(_mean(row[t] for t in tasks))
    return "| " + " | ".join(cells + [f"**{mean}**"]) + " |"


def _nominal(r: dict) -> dict | None:
    """The trial's physics outcome at friction 1: ``{"lifted", "task_success", "cause"}``, None if
    it was not executed. Records from before task success (only ``execution.success``) still read."""
    ex = r.get("execution")
    if not ex:
        return None
    lifted = bool(r.get("lifted", ex.get("success", False)))
    return {"lifted": lifted, "task_success": bool(r.get("task_success", r["success"] and lifted)),
            "cause": ex.get("cause")}


def physics_outcome(r: dict, friction: str = "1") -> dict | None:
    """``{"lifted", "task_success", "cause"}`` of a trial at a friction scale (``"0.7"``, ``"1"``,
    ``"1.3"``: :func:`friction_key`), None if not run at it."""
    if friction == "1":
        return _nominal(r)
    ex = r.get("execution") or {}
    return (ex.get("friction") or {}).get(friction)


def _rate_row(records, method, tasks, value, *, skip_missing: bool = True) -> dict[str, float]:
    """``{task: %, group: %, "mean": %}`` of ``value(record)`` (True/False, None: not counted). A task
    without a counted trial is NaN; ``skip_missing`` leaves it out of its group and the mean, else
    they are NaN too."""
    row = {}
    for t in tasks:
        vs = [v for r in records if r["method"] == method and r["task"] == t
              for v in [value(r)] if v is not None]
        row[t] = 100.0 * _mean(vs) if vs else float("nan")

    def counted(t: str) -> bool:
        return not skip_missing or row[t] == row[t]

    for g, (_, members) in GROUPS.items():
        present = [row[t] for t in members if t in row and counted(t)]
        if present:
            row[g] = _mean(present)
    row["mean"] = _mean(row[t] for t in tasks if counted(t))
    return row


def friction_key(scale: float) -> str:
    """How a friction scale is written in a record (``"0.7"``, ``"1"``, ``"1.3"``)."""
    return f"{scale:g}"


def _frictions(cfg) -> list[str]:
    return [friction_key(f) for f in sorted(getattr(cfg, "frictions", (1.0,)))]


def physics_markdown(records: list[dict], cfg, tasks, groups, header: str, sep: str) -> list[str]:
    """The task-success sections of ``table.md`` (``bench --execute``): task success per method and
    task, alignment and lifted beside it, the same at every friction scale, physics failures by cause."""
    from dualgrasp.sim.execute import CAUSES, HoldCriteria

    crit = HoldCriteria()
    frictions = _frictions(cfg)
    executed = [r for r in records if r.get("execution")]

    def at(f, key):
        return lambda r: None if (o := physics_outcome(r, f)) is None else o[key]

    lines = ["# Task success in physics (%)", "",
             "A trial succeeds when its plan is aligned (the strategy-alignment criteria below) and, run in "
             "pybullet, every planned arm lifted its object: it is at least "
             f"{100 * crit.lift_m:g} cm up when the hand has risen 10 cm and still after a {crit.hold_s:g} s hold, "
             f"in the fingers, tilted at most {crit.tilt_deg:g} deg (docs/simulation.md, \"Physics execution\"). "
             "Friction as documented (scale 1).", "", header, sep]
    lines += [_row(m, _rate_row(records, m, tasks, at("1", "task_success")), tasks, groups) for m in cfg.methods]
    lines += ["", "Beside it: aligned (the strategy, whatever the physics), lifted (whatever the strategy), and "
              "task success and lifted with every object's friction scaled (the same plan, run again).", "",
              header, sep]
    for m in cfg.methods:
        lines.append(_row(f"{m}: aligned", _rate_row(records, m, tasks, lambda r: bool(r["success"])), tasks, groups))
        for f in frictions:
            tag = "" if f == "1" else f" (friction x{f})"
            lines.append(_row(f"{m}: lifted{tag}", _rate_row(records, m, tasks, at(f, "lifted")), tasks, groups))
        for f in frictions:
            if f != "1":
                lines.append(_row(f"{m}: task success (friction x{f})",
                                  _rate_row(records, m, tasks, at(f, "task_success")), tasks, groups))
    lines += ["", "## Physics failures by cause", "",
              "Trials whose plan did not lift every object, by the first failure of their arms (in this order): "
              "`unreached` (IK did not reach the pre-grasp or the grasp within 1 cm), `approach_blocked` (the hand "
              f"stopped more than {100 * crit.approach_m:g} cm short of its grasp on the approach, and the grasp failed), "
              "`lift_blocked` (the hand itself did not rise 5 cm), `slipped` (no finger contact after closing, or the "
              f"object rose less than {100 * crit.lift_m:g} cm with the hand), `dropped` (lifted, then lost during the hold), "
              f"`tilted` (held but turned more than {crit.tilt_deg:g} deg), `no_arms`/`no_plan` (nothing to execute). "
              "Last column: planned arms whose approach stopped short, lifted or not.", ""]
    names = [c for c in (*CAUSES, "no_arms", "no_plan")
             if any((o := physics_outcome(r, f)) and o["cause"] == c for r in executed for f in frictions)]
    lines.append("| method | friction | executed | not lifted | " + " | ".join(f"`{c}`" for c in names)
                 + " | approaches short |")
    lines.append("|" + "---|" * (len(names) + 5))
    for m in cfg.methods:
        for f in frictions:
            outs = [o for r in executed if r["method"] == m for o in [physics_outcome(r, f)] if o is not None]
            tally = Counter(o["cause"] for o in outs if not o["lifted"])
            short = "-"
            if f == "1":
                arms = [a for r in executed if r["method"] == m for a in r["execution"].get("arms", {}).values()]
                short = str(sum(1 for a in arms if not a.get("approach_error_m", 0.0) <= crit.approach_m))
            lines.append(f"| {m} | x{f} | {len(outs)} | {sum(not o['lifted'] for o in outs)} | "
                         + " | ".join(str(tally.get(c, 0)) for c in names) + f" | {short} |")
    return lines + _two_hands_markdown(executed, cfg.methods, crit)


def _two_hands_markdown(executed: list[dict], methods, crit) -> list[str]:
    """``## Two hands`` (friction 1): the coordinated lifts (both hands on one object, lifted as one
    motion) with whether both hands kept contact, the object's largest tilt and the hands' largest
    rise difference; and the arms that kept hold of an object that did not rise (a hand that
    steadies: the pot under a lid being lifted; scored as not lifted). Records from before these
    measures (no ``contact_kept``) are left out; nothing when none has them."""
    rows = []
    for m in methods:
        arms = [(r, a) for r in executed if r["method"] == m for a in r["execution"].get("arms", {}).values()
                if "contact_kept" in a]
        if not arms:
            continue
        coord = [r for r in executed if r["method"] == m and (a := r["execution"].get("arms", {}))
                 and len(a) == 2 and all(x.get("coordinated") for x in a.values())]
        tilts = [max(x["max_tilt_deg"] for x in r["execution"]["arms"].values()) for r in coord]
        kept = sum(all(x["contact_kept"] for x in r["execution"]["arms"].values()) for r in coord)
        gaps = [max(x.get("rise_gap_m", 0.0) for x in r["execution"]["arms"].values()) for r in coord]
        steady = sum(1 for _, a in arms if a["contact_kept"] and a.get("lift_m", 0.0) < crit.lift_m
                     and not a.get("coordinated"))
        fmt = (lambda v: f"{median(v):.1f} / {max(v):.1f}") if tilts else (lambda v: "-")
        rows.append(f"| {m} | {len(coord)} | {sum(bool(r.get('lifted')) for r in coord)} | {kept} | {fmt(tilts)} | "
                    + (f"{1000 * max(gaps):.1f}" if gaps else "-") + f" | {steady} |")
    if not rows:
        return []
    return ["", "## Two hands", "",
            "Coordinated lifts (friction x1): both hands on one object, closed, then lifted together in lockstep "
            "(docs/simulation.md, \"Physics execution\"). Both kept contact: the fingers of both hands touched the "
            "object at every 0.1 s sample from closing to the end of the hold. Tilt: the object's largest tilt in "
            "that time (median / max over the trials). Rise gap: the largest difference between the two hands' "
            "rises during the lift. Steadying: arms, on their own object, that kept hold of it throughout while it "
            "did not rise (the pot held while the other hand lifts its lid; counted as not lifted).", "",
            "| method | coordinated lifts | lifted | both kept contact | tilt, deg | rise gap, mm | steadying arms |",
            "|---|---|---|---|---|---|---|", *rows]


def proposals_markdown(records: list[dict], tasks) -> list[str]:
    """The "Proposals" section: per task, how the scenes' proposals hold the task's objects
    (:mod:`dualgrasp.evaluation.segmentation`; one count per scene, not per method). Empty when
    no record has the measure (runs from before it)."""
    scenes: dict[tuple[str, int], dict] = {}
    for r in records:
        if r.get("proposals"):
            scenes.setdefault((r["task"], r["seed"]), r["proposals"])
    if not scenes:
        return []
    lines = ["", "## Proposals", "",
             "How the scenes' proposals hold the task's objects, whatever the plans did (one count per scene): "
             "an object's match is the proposal with most of its points (points within 1 cm of its exact "
             "surface); *merged* when another object makes up at least 10 % of that proposal (with a distractor "
             "or another task object), *split* when the match holds under half of the object's points in "
             "proposals; purity: the share of the match's points that are the object's (docs/benchmark.md).", "",
             "| task | scenes | task objects | not found | split | merged with a distractor | "
             "merged with a task object | purity, median |", "|---|---|---|---|---|---|---|---|"]
    total = Counter()
    purities_all = []
    for t in tasks + ["all"]:
        if t == "all":
            c, purities = total, purities_all
        else:
            c, purities = Counter(), []
            for (task, _), objs in scenes.items():
                if task != t:
                    continue
                c["scenes"] += 1
                for name, m in objs.items():
                    if not m.get("target"):
                        continue
                    c["objects"] += 1
                    if m["mark"] is None:
                        c["missing"] += 1
                        continue
                    purities.append(m["purity"])
                    c["split"] += m["share"] < 0.5
                    merged = [objs[o] for o in m["merged_with"] if o in objs]
                    c["distractor"] += any(not o.get("target") for o in merged)
                    c["target"] += any(o.get("target") for o in merged)
            if not c["scenes"]:
                continue
            total.update(c)
            purities_all += purities
        mid = median(purities) if purities else float("nan")
        lines.append(f"| {'**all**' if t == 'all' else TASK_TITLES.get(t, t)} | {c['scenes']} | {c['objects']} | "
                     f"{c['missing']} | {c['split']} | {c['distractor']} | {c['target']} | {mid:.2f} |")
    return lines


def table_markdown(run) -> str:
    """The content of ``table.md`` for a :class:`~dualgrasp.evaluation.bench.BenchRun`."""
    cfg = run.config
    tasks = list(cfg.tasks)
    groups = [g for g, (_, members) in GROUPS.items() if any(t in tasks for t in members)]
    header = ("| method | " + " | ".join(TASK_TITLES.get(t, t) for t in tasks) + " | " +
              " | ".join(GROUPS[g][0] for g in groups) + " | Mean |")
    sep = "|" + "---|" * (len(tasks) + len(groups) + 2)
    r = rates(run.records, cfg.methods, tasks)
    reasoner = cfg.reasoner + (f" ({cfg.model})" if cfg.model else "")
    lines = [
        "# Strategy alignment (%)",
        "",
        f"Simulated dual-arm world (pybullet), {cfg.trials} seeds per task ({describe_seeds(cfg.seed_list())}; "
        "seed = object placement and "
        f"dimensions; sides balanced), {_clutter(cfg)}, depth sensor: {describe_sensor(cfg)}, reasoner: {reasoner}, "
        f"step-2 prompt: {cfg.variant}, grounding: {cfg.grounding}, split of touching objects: {getattr(cfg, 'split', 'none')}. "
        "A trial succeeds when the arm configuration per object, the number of hands and every hand's "
        "grasp region (functional part; for bimanual carrying, each hand on its own side) are all right.",
        "",
        header,
        sep,
    ]
    lines += [_row(m, r[m], tasks, groups) for m in cfg.methods]
    if cfg.execute:
        lines = physics_markdown(run.records, cfg, tasks, groups, header, sep) + [""] + lines
    lines += ["", "The seed paper's Table I, for reference: a real robot, GPT-5 as the reasoner, 10 positions "
              "per task (its VLPart row is our part-seg).", "", header, sep]
    for m in cfg.methods:
        title = PAPER_ROW.get(m)
        if title:
            row = dict(PAPER_TABLE[title])
            for g, (_, members) in GROUPS.items():
                row[g] = _mean(row[t] for t in members if t in tasks)
            row["mean"] = _mean(row[t] for t in tasks)
            lines.append(_row(title + " (seed)", row, tasks, groups))
    depth = ("rendered RGB-D with exact depth" if cfg.sensor == "exact"
             else f"rendered RGB-D, depth through the {cfg.sensor} sensor model (docs/simulation.md)")
    lines += ["", f"What differs from the seed: the world is simulated (exact part labels, {depth}, "
              "procedural objects) instead of a real robot; "
              + ("the offline rules reasoner stands in for GPT-5; " if cfg.reasoner == "rules" else "")
              + "the baselines are our re-implementations (docs/planning.md)."]
    lines += ["", "## Failures by cause", "",
              "The first failed check of each failed trial: `objects.distractor` (a plan object or a grasp on a "
              "distractor) if any, else in the order arms, hands, regions.", ""]
    causes = sorted({r.get("cause") or "none" for r in run.records if not r["success"]})
    if causes:
        lines.append("| method | failed | " + " | ".join(f"`{c}`" for c in causes) + " |")
        lines.append("|" + "---|" * (len(causes) + 2))
        for m in cfg.methods:
            fails = [r for r in run.records if r["method"] == m and not r["success"]]
            tally = Counter(r.get("cause") or "none" for r in fails)
            lines.append(f"| {m} | {len(fails)} | " + " | ".join(str(tally.get(c, 0)) for c in causes) + " |")
    else:
        lines.append("No trial failed.")
    lines += proposals_markdown(run.records, tasks)
    lines += ["", "Criteria met (% of trials):", "", "| method | " + " | ".join(_CRITERIA) + " |",
              "|" + "---|" * (len(_CRITERIA) + 1)]
    for m in cfg.methods:
        rs = [r for r in run.records if r["method"] == m]
        lines.append(f"| {m} | " + " | ".join(_fmt(100.0 * _mean(r["criteria"][c] for r in rs)) for c in _CRITERIA)
                     + " |")
    timings = [r["timings_s"] for r in run.records if "timings_s" in r]
    if timings:
        # The planner's own time: the plan's less the grasp generation in the chosen cells.
        timings = [dict(t, plan_beyond=t["plan"] - t.get("plan_sampling", 0.0)) if "plan" in t else t
                   for t in timings]

        def med(key):
            xs = sorted(t[key] for t in timings if key in t)
            return xs[len(xs) // 2] if xs else float("nan")

        lines += ["", "## Run", "",
                  f"- {len(run.records)} trials ({run.resumed} resumed from an earlier run); this run "
                  f"took {run.seconds:.0f} s.",
                  f"- Median per scene: simulate {med('simulate'):.2f} s, perception and grasp candidates "
                  f"{med('prepare'):.2f} s; median per trial: plan {med('plan'):.2f} s "
                  f"({med('plan_beyond'):.2f} s beyond the grasp generation in the chosen cells)"
                  + (f", execute {med('execute'):.2f} s" if cfg.execute else "") + ".",
                  f"- Machine: {platform.machine()}, {_cpus()} CPUs, Python {platform.python_version()}, "
                  f"{platform.system()} {platform.release()}."]
    return "\n".join(lines) + "\n"


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def write_chart(run, path: Path) -> None:
    """A grouped bar chart of the rates per task and the mean (``table.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cfg = run.config
    tasks = list(cfg.tasks)
    r = rates(run.records, cfg.methods, tasks)
    cols = tasks + ["mean"]
    x = np.arange(len(cols))
    width = 0.8 / max(len(cfg.methods), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(cols) + 2), 4.2), dpi=120)
    for k, m in enumerate(cfg.methods):
        vals = [r[m][c] for c in cols]
        ax.bar(x - 0.4 + width * (k + 0.5), vals, width, label=m)
    ax.set_xticks(x, [TASK_TITLES.get(c, c.title()) for c in cols], rotation=30, ha="right")
    ax.set_ylabel("strategy alignment (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{describe_seeds(cfg.seed_list())}, {_clutter(cfg)}, sensor: {cfg.sensor}, "
                 f"reasoner: {cfg.reasoner}")
    ax.legend(fontsize=8, ncols=min(len(cfg.methods), 5), loc="upper center", bbox_to_anchor=(0.5, -0.28))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def write_tables(run) -> None:
    """Write ``table.md`` and ``table.png`` into the run's directory (each atomically)."""
    out = Path(run.out)
    write_text(out / "table.md", table_markdown(run))
    write_chart(run, out / "table.png")
