"""data/real/tasks.json (the real-data benchmark's tasks and truth) is well formed and names
captures and truth objects that exist."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "real"


def test_tasks_name_real_captures_and_truth_objects():
    import sys

    sys.path.insert(0, str(DATA.parents[1] / "benchmarks"))
    from segmentation import APC_NAMES, REAL130_NAMES  # the benchmark's own truth names

    spec = json.loads((DATA / "tasks.json").read_text(encoding="utf-8"))
    assert spec["tolerance_px"] >= 0 and spec["tasks"]
    for t in spec["tasks"]:
        assert (DATA / t["capture"]).is_dir(), t
        assert t["object"] in t["task"] and t["objects"], t
        stem = t["capture"][-3:].rjust(9, "0")
        if t["capture"].startswith("apc2016"):
            assert set(t["objects"]) <= set(APC_NAMES.values()), t
        elif (DATA / t["capture"] / f"{stem}-instances.ours.png").is_file():
            lab = cv2.imread(str(DATA / t["capture"] / f"{stem}-instances.ours.png"), cv2.IMREAD_GRAYSCALE)
            assert {REAL130_NAMES[int(k)] for k in np.unique(lab[lab > 0])} >= set(t["objects"]), t
        elif t["capture"].startswith("cleargrasp"):
            mask = cv2.imread(str(DATA / t["capture"] / f"{stem}-mask.png"), cv2.IMREAD_GRAYSCALE) > 127
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
            big = int((stats[1:, cv2.CC_STAT_AREA] >= 500).sum())
            assert {f"transparent #{k}" for k in range(big)} >= set(t["objects"]), (t, big)
        elif t["capture"] == "arc2017_tote_2cam":  # our part labels (benchmarks/label_arc_whisk.py)
            assert t["objects"] == ["whisk handle"] and t["modes"] == ["own grounding"], t
            for view in (0, 1):
                assert (DATA / t["capture"] / f"whisk-handle-{view}.ours.png").is_file()
        else:
            assert t["objects"] == ["mug"]


def test_whisk_handle_labels_are_what_the_label_script_makes():
    """The stored part masks are reproduced from the colour images by benchmarks/label_arc_whisk.py,
    each one compact piece of a few hundred to a few thousand pixels, none on the pink wires."""
    import sys

    sys.path.insert(0, str(DATA.parents[1] / "benchmarks"))
    from label_arc_whisk import POLYGONS, SRC, handle_mask

    for view, polygon in POLYGONS.items():
        color = cv2.imread(str(SRC / f"input-{view}.color.png"), cv2.IMREAD_COLOR)
        stored = cv2.imread(str(SRC / f"whisk-handle-{view}.ours.png"), cv2.IMREAD_GRAYSCALE) > 0
        made = handle_mask(color, polygon)
        assert np.array_equal(stored, made), view
        assert 500 < made.sum() < 5000, view
        hue = cv2.cvtColor(color, cv2.COLOR_BGR2HSV)[..., 0][made]
        assert np.median(hue) < 40, view  # wood, not the wires' pink (hue about 177)
