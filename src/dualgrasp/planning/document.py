"""A plan as a document: the content of ``plan.json`` (schema ``dualgrasp.plan/1``, docs/planning.md).

The plan knows how to become a document; writing it, with its crops and report, into a plan
directory is :mod:`dualgrasp.plan_directory`'s job, one floor up.
"""

from __future__ import annotations

import numpy as np

from dualgrasp.planning.plan import ArmPlan, Plan
from dualgrasp.robot.description import robot_document

__all__ = ["PLAN_SCHEMA", "plan_document"]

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
        "pregrasp": {"position": _r(a.pre_position), "quat_xyzw": _r(a.pre_quat_xyzw, 6),
                     "distance": round(a.pre_distance, 5), "direction": _r(a.pre_direction, 6),
                     "tilt_deg": round(a.pre_tilt_deg, 2), "opening": round(a.opening, 5)},
        "joints": {"grasp": _r(a.joints, 6), "pregrasp": _r(a.pre_joints, 6)},
    }


def plan_document(plan: Plan) -> dict:
    """The content of ``plan.json`` (docs/planning.md)."""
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
        "outcome": plan.outcome,
        "robot": robot_document(plan.robot),
    }
