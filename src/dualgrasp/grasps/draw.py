"""Draw grasps on camera images."""

from __future__ import annotations

import cv2
import numpy as np

from dualgrasp.geometry.transforms import apply, invert
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.scene import CameraView

__all__ = ["gripper_polylines", "draw_grasps"]


def gripper_polylines(grasps: GraspSet, hand: PandaHand = PANDA) -> np.ndarray:
    """(N, 6, 3) base-frame points of a gripper sketch per grasp:
    left tip, left base, right base, right tip (the U of the fingers), the palm centre and
    a point 5 cm further back (the wrist)."""
    a, b = grasps.approaches, grasps.closings
    tips = grasps.fingertip_centers
    half = grasps.widths[:, None] / 2
    base = tips - hand.finger_length * a
    palm = tips - (hand.fingertip_offset - hand.palm_top_z[1]) * a
    wrist = palm - 0.05 * a
    return np.stack([tips + half * b, base + half * b, base - half * b, tips - half * b, palm, wrist], axis=1)


def _score_color(score: float) -> tuple[int, int, int]:
    """Red (low) to green (high), RGB."""
    s = float(np.clip(score, 0.0, 1.0))
    return int(255 * (1 - s)), int(200 * s + 55), 40


def draw_grasps(view: CameraView, grasps: GraspSet, *, image: np.ndarray | None = None,
                color: tuple[int, int, int] | None = None, thickness: int = 2, hand: PandaHand = PANDA) -> np.ndarray:
    """Draw each grasp as a gripper sketch on the view's image (or ``image``), (H, W, 3) uint8.

    Grasps are drawn worst first so the best ones end on top; colour by score unless
    ``color`` (RGB) is given.
    """
    img = np.ascontiguousarray(view.color.copy() if image is None else image.copy())
    if len(grasps) == 0:
        return img
    pts = gripper_polylines(grasps, hand)
    cam = apply(invert(view.T_base_cam), pts.reshape(-1, 3))
    uv, z = view.camera.project(cam)
    uv = uv.reshape(len(grasps), -1, 2)
    z = z.reshape(len(grasps), -1)
    for i in np.argsort(grasps.scores):
        if np.any(z[i] <= 0) or not np.all(np.isfinite(uv[i])):
            continue
        c = color or _score_color(grasps.scores[i])
        p = np.rint(uv[i]).astype(np.int32)
        cv2.polylines(img, [p[:4]], False, c, thickness, cv2.LINE_AA)
        mid = ((p[1] + p[2]) // 2).astype(np.int32)
        cv2.line(img, tuple(int(x) for x in mid), tuple(int(x) for x in p[5]), c, thickness, cv2.LINE_AA)
    return img
