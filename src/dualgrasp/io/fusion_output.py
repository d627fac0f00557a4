"""Files written by ``dualgrasp fuse``: cloud.ply, proposals.json, fusion.json, overview images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dualgrasp.geometry.proposals import ObjectProposal
from dualgrasp.io.atomic import atomic_output_dir, safe_stem, write_json
from dualgrasp.io.images import write_color_png
from dualgrasp.io.ply import write_ply
from dualgrasp.perception import Perception
from dualgrasp.scene import CameraView

__all__ = ["write_fusion", "proposals_document", "fusion_document", "draw_proposals", "PALETTE"]

#: Distinct RGB colours for numbered overlays.
PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [220, 190, 255],
     [170, 110, 40], [255, 250, 200], [128, 0, 0], [170, 255, 195]], dtype=np.uint8)


def _r(x, nd: int = 5):
    return np.round(np.asarray(x, dtype=float), nd).tolist()


def proposals_document(result: Perception) -> dict:
    """The content of ``proposals.json``."""
    plane = result.proposals.plane
    names = [v.name for v in result.observation.views]
    return {
        "schema": "dualgrasp.proposals/1",
        "frame": "base",
        "support_plane": None if plane is None else {
            "normal": _r(plane.normal, 6), "offset": round(plane.offset, 6), "num_inliers": plane.num_inliers,
            "tilt_deg": round(plane.tilt_deg, 3)},
        "proposals": [
            {
                "id": p.id,
                "center": _r(p.center),
                "extent": _r(p.extent),
                "axes": _r(p.axes, 6),
                "num_points": p.num_points,
                "views": {
                    name: (None if vm is None else {"bbox": list(vm.bbox), "num_pixels": vm.num_pixels})
                    for name, vm in zip(names, p.views)
                },
            }
            for p in result.proposals.objects
        ],
    }


def fusion_document(result: Perception, *, refine: bool) -> dict:
    """The content of ``fusion.json``."""
    cloud = result.cloud
    kept = np.bincount(cloud.view_ids.astype(np.int64), minlength=len(cloud.view_names))
    cameras = []
    for a, n in zip(result.alignment, kept):
        cameras.append({
            "name": a.name,
            "reference": a.reference,
            "points_kept": int(n),
            "overlap_points": a.overlap_points,
            "disagreement_m": {
                "before": None if a.disagreement_before_m is None else round(a.disagreement_before_m, 6),
                "after": None if a.disagreement_after_m is None else round(a.disagreement_after_m, 6),
            },
            "refinement": {"translation_m": round(a.correction_translation_m, 6),
                           "rotation_deg": round(a.correction_rotation_deg, 4)},
            "T_base_cam": _r(a.T_base_cam, 8),
        })
    return {
        "schema": "dualgrasp.fusion/1",
        "refined": refine,
        "num_points": len(cloud),
        "voxel_size_m": cloud.voxel_size,
        "num_background_points": int(cloud.background.sum()),
        "cameras": cameras,
        "timings_s": {k: round(v, 4) for k, v in result.timings_s.items()},
    }


def draw_proposals(view: CameraView, proposals: tuple[ObjectProposal, ...], view_index: int,
                   labels: dict[int, str] | None = None) -> np.ndarray:
    """The view's colour image with each proposal's mask outlined, boxed and numbered, (H, W, 3) uint8."""
    img = np.ascontiguousarray(view.color.copy())
    scale = max(view.width, view.height) / 640.0
    for p in proposals:
        vm = p.views[view_index]
        if vm is None:
            continue
        color = tuple(int(c) for c in PALETTE[p.id % len(PALETTE)])
        contours, _ = cv2.findContours(vm.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, color, max(1, int(round(2 * scale))))
        u0, v0, u1, v1 = vm.bbox
        cv2.rectangle(img, (u0, v0), (u1, v1), color, max(1, int(round(scale))))
        text = str(p.id) if labels is None else f"{p.id} {labels.get(p.id, '')}".strip()
        fs = 0.6 * scale
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, fs, 2)
        org = (u0, max(th + 2, v0 - 3))
        cv2.rectangle(img, (org[0], org[1] - th - 2), (org[0] + tw + 2, org[1] + base), color, -1)
        cv2.putText(img, text, (org[0] + 1, org[1]), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 2, cv2.LINE_AA)
    return img


def write_fusion(result: Perception, out: str | Path, *, refine: bool, force: bool = False) -> Path:
    """Write ``cloud.ply``, ``proposals.json``, ``fusion.json`` and ``overview/<camera>.png``, atomically."""
    out = Path(out)
    with atomic_output_dir(out, force=force, kind="fusion") as tmp:
        cloud = result.cloud
        write_ply(tmp / "cloud.ply", cloud.points, normals=cloud.normals, colors=cloud.colors,
                  view=cloud.view_ids.astype(np.uint8), **{"u,v": cloud.pixels.astype(np.uint16)},
                  proposal=result.proposals.labels.astype(np.int32))
        write_json(tmp / "proposals.json", proposals_document(result))
        write_json(tmp / "fusion.json", fusion_document(result, refine=refine))
        (tmp / "overview").mkdir()
        for i, view in enumerate(result.observation.views):
            img = draw_proposals(view, result.proposals.objects, i)
            write_color_png(tmp / "overview" / f"{i:02d}_{safe_stem(view.name)}.png", img)
    return out

