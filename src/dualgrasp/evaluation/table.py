"""The benchmark's tables: rates per task, per group and mean, beside the seed's Table I.

Rates are percentages of successful trials per task; a group's rate and the mean are the
means of its tasks' rates (as in the seed paper, where every task has the same number of
trials).
"""

from __future__ import annotations

import io
import platform
from collections import Counter
from pathlib import Path

from dualgrasp.io.atomic import write_bytes, write_text

__all__ = ["PAPER_TABLE", "PAPER_ROW", "TASK_TITLES", "GROUPS", "describe_sensor", "rates", "table_markdown",
           "write_tables", "write_chart"]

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
    """``{method: {task: %, group: %, "mean": %}}`` of successful trials."""
    out = {}
    for m in methods:
        row = {}
        for t in tasks:
            rs = [r for r in records if r["method"] == m and r["task"] == t]
            row[t] = 100.0 * _mean(r["success"] for r in rs) if rs else float("nan")
        for g, (_, members) in GROUPS.items():
            present = [row[t] for t in members if t in row]
            if present:
                row[g] = _mean(present)
        row["mean"] = _mean(row[t] for t in tasks)
        out[m] = row
    return out


def _fmt(x: float) -> str:
    return "-" if x != x else f"{x:.1f}" if x != int(x) else f"{int(x)}"


def _row(title: str, row: dict, tasks, groups) -> str:
    cells = [title] + [_fmt(row.get(t, float("nan"))) for t in tasks] + [_fmt(row.get(g, float("nan")))
                                                                          for g in groups]
    mean = _fmt(row["mean"]) if "mean" in row else _fmt(_mean(row[t] for t in tasks))
    return "| " + " | ".join(cells + [f"**{mean}**"]) + " |"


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
    lines += ["", "Criteria met (% of trials):", "", "| method | " + " | ".join(_CRITERIA) + " |",
              "|" + "---|" * (len(_CRITERIA) + 1)]
    for m in cfg.methods:
        rs = [r for r in run.records if r["method"] == m]
        lines.append(f"| {m} | " + " | ".join(_fmt(100.0 * _mean(r["criteria"][c] for r in rs)) for c in _CRITERIA)
                     + " |")
    if cfg.execute:
        lines += ["", "## Grasp success in physics (all planned arms lift their object 5 cm or more)", "",
                  header, sep]
        for m in cfg.methods:
            row = {}
            for t in tasks:
                rs = [r for r in run.records if r["method"] == m and r["task"] == t and r.get("execution")]
                row[t] = 100.0 * _mean(r["execution"]["success"] for r in rs) if rs else float("nan")
            for g, (_, members) in GROUPS.items():
                row[g] = _mean(row[t] for t in members if t in tasks and row[t] == row[t])
            row["mean"] = _mean(row[t] for t in tasks if row[t] == row[t])
            lines.append(_row(m, row, tasks, groups))
    timings = [r["timings_s"] for r in run.records if "timings_s" in r]
    if timings:
        def med(key):
            xs = sorted(t[key] for t in timings if key in t)
            return xs[len(xs) // 2] if xs else float("nan")

        lines += ["", "## Run", "",
                  f"- {len(run.records)} trials ({run.resumed} resumed from an earlier run); this run "
                  f"took {run.seconds:.0f} s.",
                  f"- Median per scene: simulate {med('simulate'):.2f} s, perception and grasp candidates "
                  f"{med('prepare'):.2f} s; median per trial: plan {med('plan'):.2f} s"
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
