"""data/real/tasks.json (the real-data benchmark's tasks and truth) is well formed and names
captures and truth objects that exist."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "real"


def test_tasks_name_real_captures_and_truth_objects():
    spec = json.loads((DATA / "tasks.json").read_text(encoding="utf-8"))
    assert spec["tolerance_px"] >= 0 and spec["tasks"]
    apc_names = {"chenille stems", "bunny book", "kleenex box", "joke book"}
    for t in spec["tasks"]:
        assert (DATA / t["capture"]).is_dir(), t
        assert t["object"] in t["task"] and t["objects"], t
        if t["capture"].startswith("apc2016"):
            assert set(t["objects"]) <= apc_names, t
        elif t["capture"].startswith("cleargrasp"):
            stem = t["capture"][-3:].rjust(9, "0")
            mask = cv2.imread(str(DATA / t["capture"] / f"{stem}-mask.png"), cv2.IMREAD_GRAYSCALE) > 127
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
            big = int((stats[1:, cv2.CC_STAT_AREA] >= 500).sum())
            assert {f"transparent #{k}" for k in range(big)} >= set(t["objects"]), (t, big)
        else:
            assert t["objects"] == ["mug"]
