"""The report's own inputs, written beside a plan: ``overview/`` and ``scene3d.npz``.

``plan.json``, ``crops/``, ``transcript.jsonl`` and ``candidates.npy`` hold what the planner
decided; the report also wants what it looked at (the camera views with the proposals, the
fused cloud) and which candidates each hand's filters kept. :func:`write_report_data` writes
those from the in-memory :class:`~dualgrasp.planning.plan.Plan`, so the report itself can be
rebuilt later from the directory alone.

Format:

- ``overview/<NN>_<camera>.png``: each camera's colour image with the object proposals
  outlined and named (RGB);
- ``scene3d.npz``: ``points`` (N, 3) float32 base frame, at most ``max_points``; ``colors``
  (N, 3) uint8; ``region_left`` / ``region_right`` (M, 3) float32, the 3-D points of the cells
  chosen for each hand (possibly (0, 3)); ``survivors_left`` / ``survivors_right`` (K,) int64,
  indices into ``candidates.npy`` of the grasps that passed that hand's filters.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dualgrasp.io.atomic import safe_stem, write_bytes
from dualgrasp.io.images import write_color_png

__all__ = ["MAX_POINTS", "OVERVIEW", "SCENE3D", "subsample_indices", "write_report_data"]

SCENE3D = "scene3d.npz"
OVERVIEW = "overview"
#: Cloud points kept for the 3-D view: enough to see shapes, small enough for a 15 MB report.
MAX_POINTS = 60000
#: Region points kept per hand (they are drawn on top of the cloud).
MAX_REGION_POINTS = 20000
HANDS = ("left", "right")


def subsample_indices(n: int, k: int) -> np.ndarray:
    """At most ``k`` indices spread evenly over ``range(n)``.

    Deterministic (no rng): the report of a plan is a pure function of the plan, and an even
    stride over the fused cloud (ordered by voxel) keeps every region of the scene.
    """
    if n <= k:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, k).round().astype(np.int64))


def _region_points(plan, hand: str, k: int) -> np.ndarray:
    parts = []
    for obj in plan.objects:
        cells = obj.cells.get(hand) or []
        if obj.grid is not None and cells:
            parts.append(np.asarray(obj.grid.region(cells), dtype=np.float32).reshape(-1, 3))
    pts = np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.float32)
    return pts[subsample_indices(len(pts), k)]


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` through a temporary file and a rename (never half-written)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes(path, buf.getvalue())


def write_report_data(plan, out_dir: str | Path, *, max_points: int = MAX_POINTS,
                      submit: Callable[..., None] | None = None) -> Path:
    """Write ``overview/<NN>_<camera>.png`` and ``scene3d.npz`` for ``plan`` into ``out_dir``.

    Call it from inside the plan's atomic output directory (``write_plan``), beside
    ``candidates.npy``: the survivor indices (``plan.survivors``) refer to ``plan.candidates``,
    the array written there.

    Args:
        plan: A :class:`~dualgrasp.planning.plan.Plan`.
        out_dir: The plan directory (exists).
        max_points: Cloud points kept (evenly subsampled).
        submit: Runs the image writes, ``submit(fn, *args)``: the plan's
            :func:`~dualgrasp.io.atomic.concurrent_writes`, whose exit waits for them; by
            default each is written before this returns.

    Returns:
        ``out_dir``.
    """
    from dualgrasp.io.fusion_output import draw_proposals

    out_dir = Path(out_dir)
    perception = plan.perception
    overview = out_dir / OVERVIEW
    overview.mkdir(exist_ok=True)
    # Name each proposal by the plan object grounded on it (ids alone mean nothing to a reader).
    labels = {o.proposal: o.name for o in plan.objects}
    proposals = tuple(perception.proposals.objects)
    for i, view in enumerate(perception.observation.views):
        img = draw_proposals(view, proposals, i, labels=labels)
        (submit or _now)(write_color_png, overview / f"{i:02d}_{safe_stem(view.name)}.png", img)

    cloud = perception.cloud
    idx = subsample_indices(len(cloud.points), max_points)
    arrays = {
        "points": np.asarray(cloud.points, dtype=np.float32)[idx].reshape(-1, 3),
        "colors": np.asarray(cloud.colors, dtype=np.uint8)[idx].reshape(-1, 3),
    }
    for hand in HANDS:
        # Regions are drawn over the cloud: no denser than a third of its budget.
        arrays[f"region_{hand}"] = _region_points(plan, hand, min(MAX_REGION_POINTS, max(max_points // 3, 1)))
        arrays[f"survivors_{hand}"] = np.asarray(plan.survivors.get(hand, []), dtype=np.int64).reshape(-1)
    (submit or _now)(_save_npz, out_dir / SCENE3D, **arrays)
    return out_dir


def _now(fn: Callable[..., None], *args, **kwargs) -> None:
    fn(*args, **kwargs)
