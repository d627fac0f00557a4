"""Make data/real/arc2017_tote_2cam/whisk-handle-{0,1}.ours.png: the whisk's wooden handle (ours).

The ARC 2017 sample has no masks. To judge whether a plan for "pick up the whisk" holds the whisk
by its handle and not by its wire balloon (benchmarks/real_tasks.py), we label the handle in both
views: a loose polygon drawn by hand around the handle (read off the colour image zoomed 4x with a
10-pixel grid; it holds the handle and the tote floor beside it, no wire), and inside it the
pixels of the handle's wood colour (HSV hue 12-35 of 180, saturation over 50, value over 90: the
red tote floor has hue about 7, the pink wires about 177), closed by a 3x3 kernel, the largest
component with its holes filled. The dark end cap of the handle falls outside; the benchmark's
tolerance (``tolerance_px`` in data/real/tasks.json) covers it.

    .venv/bin/python benchmarks/label_arc_whisk.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

SRC = Path(__file__).resolve().parent.parent / "data" / "real" / "arc2017_tote_2cam"

#: Per view (input-N.color.png), the hand-drawn polygon around the handle, (u, v) pixels.
POLYGONS = {
    0: [(360, 214), (382, 208), (428, 290), (420, 302), (398, 300)],
    1: [(198, 222), (212, 212), (228, 214), (252, 276), (242, 292), (222, 290)],
}


def handle_mask(color_bgr: np.ndarray, polygon: list[tuple[int, int]]) -> np.ndarray:
    """``(H, W)`` bool: the wood-coloured pixels inside ``polygon``, as the docstring says."""
    region = np.zeros(color_bgr.shape[:2], np.uint8)
    cv2.fillPoly(region, [np.array(polygon, np.int32)], 1)
    hsv = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2HSV).astype(int)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    m = (region > 0) & (h >= 12) & (h <= 35) & (s > 50) & (v > 90)
    m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
    lab, n = ndimage.label(m)
    if n == 0:
        raise SystemExit("no handle-coloured pixel inside the polygon")
    sizes = ndimage.sum(m, lab, range(1, n + 1))
    return ndimage.binary_fill_holes(lab == 1 + int(np.argmax(sizes)))


def main() -> None:
    for view, polygon in POLYGONS.items():
        color = cv2.imread(str(SRC / f"input-{view}.color.png"), cv2.IMREAD_COLOR)
        mask = handle_mask(color, polygon)
        out = SRC / f"whisk-handle-{view}.ours.png"
        cv2.imwrite(str(out), (255 * mask).astype(np.uint8))
        print(f"wrote {out.relative_to(SRC.parent.parent.parent)}: {int(mask.sum())} pixels")


if __name__ == "__main__":
    main()
