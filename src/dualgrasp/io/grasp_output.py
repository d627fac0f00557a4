"""Files written by ``dualgrasp grasps``: grasps.npy, grasps.json, overview images."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from dualgrasp.grasps.draw import draw_grasps
from dualgrasp.grasps.generator import GenerationStats
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA
from dualgrasp.io.atomic import atomic_output_dir, safe_stem, write_json
from dualgrasp.io.fusion_output import draw_proposals
from dualgrasp.io.images import write_color_png
from dualgrasp.perception import Perception

__all__ = ["grasps_document", "write_grasps"]


def grasps_document(grasps: GraspSet, *, source: str, stats: GenerationStats | None, config: dict | None,
                    top: int = 20) -> dict:
    """The content of ``grasps.json``: a summary and the best ``top`` grasps as Panda TCP poses."""
    best = grasps.top(top)
    pos, quat = PANDA.tcp_poses(best)
    centres = PANDA.contact_centers(best)
    ids, counts = np.unique(grasps.object_ids, return_counts=True)
    return {
        "schema": "dualgrasp.grasps/1",
        "frame": "base",
        "source": source,
        "num_grasps": len(grasps),
        "per_object": {str(int(i)): int(c) for i, c in zip(ids, counts)},
        "stats": None if stats is None else {k: v for k, v in asdict(stats).items() if k != "per_object"},
        "config": config,
        "top": [
            {"score": round(float(best.scores[i]), 5), "object": int(best.object_ids[i]),
             "width": round(float(best.widths[i]), 5), "depth": round(float(best.depths[i]), 5),
             "tcp": {"position": np.round(pos[i], 5).tolist(), "quat_xyzw": np.round(quat[i], 6).tolist()},
             "contact_center": np.round(centres[i], 5).tolist()}
            for i in range(len(best))
        ],
    }


def write_grasps(result: Perception, grasps: GraspSet, out: str | Path, *, source: str,
                 stats: GenerationStats | None = None, config: dict | None = None, draw_top: int = 30,
                 force: bool = False) -> Path:
    """Write ``grasps.npy`` (graspnet format, base frame), ``grasps.json`` and
    ``overview/<camera>.png`` (proposals and the ``draw_top`` best grasps), atomically."""
    out = Path(out)
    with atomic_output_dir(out, force=force, kind="grasps") as tmp:
        grasps.save_npy(tmp / "grasps.npy")
        write_json(tmp / "grasps.json", grasps_document(grasps, source=source, stats=stats, config=config))
        (tmp / "overview").mkdir()
        best = grasps.top(draw_top)
        for i, view in enumerate(result.observation.views):
            img = draw_proposals(view, result.proposals.objects, i)
            img = draw_grasps(view, best, image=img)
            write_color_png(tmp / "overview" / f"{i:02d}_{safe_stem(view.name)}.png", img)
    return out
