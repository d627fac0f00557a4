"""Files written by ``dualgrasp plan``: plan.json, crops/, transcript.jsonl, candidates.npy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dualgrasp.io.atomic import atomic_output_dir, safe_stem, write_json
from dualgrasp.io.images import write_color_png
from dualgrasp.planning.plan import ArmPlan, Plan
from dualgrasp.reasoning.grid import mark_cells

__all__ = ["PLAN_SCHEMA", "plan_document", "write_plan"]

PLAN_SCHEMA = "dualgrasp.plan/1"


def _r(x, nd: int = 5):
    return np.round(np.asarray(x, dtype=float), nd).tolist()


def _arm(a: ArmPlan | None) -> dict | None:
    if a is None:
        return None
    return {
        "object": a.object,
        "cells": a.cells,
        "grasp": {"index": a.grasp, "center": _r(a.center), "position": _r(a.position),
                  "quat_xyzw": _r(a.quat_xyzw, 6), "width": round(a.width, 5), "score": round(a.score, 5)},
        "pregrasp": {"position": _r(a.pre_position), "quat_xyzw": _r(a.pre_quat_xyzw, 6)},
        "joints": {"grasp": _r(a.joints, 6), "pregrasp": _r(a.pre_joints, 6)},
    }


def plan_document(plan: Plan) -> dict:
    """The content of ``plan.json`` (docs/plan-format.md)."""
    return {
        "schema": PLAN_SCHEMA,
        "task": plan.task,
        "method": plan.method,
        "reasoner": plan.reasoner,
        "prompt_variant": plan.variant,
        "objects": [
            {"name": o.name, "proposal": o.proposal, "center": _r(o.center), "extent": _r(o.extent),
             "grid": None if o.grid is None else {"rows": o.grid.rows, "cols": o.grid.cols,
                                                   "view": plan.perception.observation.views[o.grid.view].name},
             "cells": {"left": o.cells["left"], "right": o.cells["right"]}}
            for o in plan.objects
        ],
        "allocation": plan.allocation,
        "mode": plan.mode,
        "arms": {"left": _arm(plan.arms["left"]), "right": _arm(plan.arms["right"])},
        "timings_s": {k: round(v, 4) for k, v in plan.timings_s.items()},
        "warnings": plan.warnings,
    }


def write_plan(plan: Plan, out: str | Path, *, transcript: list[dict] | None = None, force: bool = False,
               report: bool = True, cloud_points: int | None = None) -> Path:
    """Write ``plan.json``, ``crops/<object>.png`` (the grid as sent, chosen cells marked:
    left hand blue, right red), ``transcript.jsonl``, ``candidates.npy``, what the report shows
    (``overview/``, ``scene3d.npz`` with at most ``cloud_points`` cloud points, default
    :data:`dualgrasp.report.data.MAX_POINTS`) and, with ``report``, ``report.html``, atomically."""
    from dualgrasp.report.data import MAX_POINTS, write_report_data

    out = Path(out)
    with atomic_output_dir(out, force=force, kind="plan") as tmp:
        write_json(tmp / "plan.json", plan_document(plan))
        (tmp / "crops").mkdir()
        for o in plan.objects:
            if o.grid is not None:
                write_color_png(tmp / "crops" / f"{safe_stem(o.name)}.png", o.grid.image)
                write_color_png(tmp / "crops" / f"{safe_stem(o.name)}.chosen.png",
                                mark_cells(o.grid, o.cells["left"], o.cells["right"]))
        with open(tmp / "transcript.jsonl", "w", encoding="utf-8") as f:
            for entry in transcript or []:
                f.write(json.dumps(entry, default=_json_default) + "\n")
        plan.candidates.save_npy(tmp / "candidates.npy")
        write_report_data(plan, tmp, max_points=MAX_POINTS if cloud_points is None else cloud_points)
        if report:
            from dualgrasp.report.plan_report import write_plan_report

            write_plan_report(tmp)
    return out


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return str(x)
