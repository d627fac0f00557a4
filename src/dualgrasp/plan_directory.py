"""A plan's directory, as ``dualgrasp plan`` writes it: plan.json, crops/, transcript.jsonl,
candidates.npy, the report's data and report.html.

This stands above planning (the plan and its document), io (atomic directories, images) and
report (the page): none of those floors imports it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dualgrasp.io.atomic import atomic_output_dir, concurrent_writes, safe_stem, write_json
from dualgrasp.io.images import write_color_png
from dualgrasp.planning.document import plan_document
from dualgrasp.planning.plan import Plan
from dualgrasp.reasoning.grid import mark_cells
from dualgrasp.report.data import MAX_POINTS, write_report_data

__all__ = ["write_plan"]


def write_plan(plan: Plan, out: str | Path, *, transcript: list[dict] | None = None, force: bool = False,
               report: bool = True, cloud_points: int | None = None) -> Path:
    """Write ``plan.json``, ``crops/<object>.png`` (the grid as sent, chosen cells marked:
    left hand blue, right red), ``transcript.jsonl``, ``candidates.npy``, what the report shows
    (``overview/``, ``scene3d.npz`` with at most ``cloud_points`` cloud points, default
    :data:`dualgrasp.report.data.MAX_POINTS`) and, with ``report``, ``report.html``, atomically."""
    out = Path(out)
    with atomic_output_dir(out, force=force, kind="plan") as tmp:
        # The images are encoded on two threads while the rest is written (the user waits for
        # this before the summary; issue 16).
        with concurrent_writes() as submit:
            (tmp / "crops").mkdir()
            for o in plan.objects:
                if o.grid is not None:
                    submit(write_color_png, tmp / "crops" / f"{safe_stem(o.name)}.png", o.grid.image)
                    submit(write_color_png, tmp / "crops" / f"{safe_stem(o.name)}.chosen.png",
                           mark_cells(o.grid, o.cells["left"], o.cells["right"]))
            write_report_data(plan, tmp, max_points=MAX_POINTS if cloud_points is None else cloud_points,
                              submit=submit)
            write_json(tmp / "plan.json", plan_document(plan))
            with open(tmp / "transcript.jsonl", "w", encoding="utf-8") as f:
                for entry in transcript or []:
                    f.write(json.dumps(entry, default=_json_default) + "\n")
            plan.candidates.save_npy(tmp / "candidates.npy")
        if report:
            from dualgrasp.report.plan_report import write_plan_report

            write_plan_report(tmp, directory=out)  # the page names where it ends up, not tmp
    return out


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return str(x)
