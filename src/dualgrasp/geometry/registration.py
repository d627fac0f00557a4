"""Cross-view consistency: measure how far views disagree, and refine extrinsics by ICP.

Real rigs drift: the ARC 2017 two-camera sample's published poses disagree by about
9 cm. :func:`measure_disagreement` puts a number on it and :func:`align_views`
moves every non-reference camera onto the reference with robust point-to-plane ICP.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from dualgrasp.geometry.fusion import FusionConfig, ViewPoints, backproject_view
from dualgrasp.geometry.pointcloud import voxel_downsample
from dualgrasp.geometry.transforms import apply, invert, rotation_angle
from dualgrasp.scene import CameraView, Observation, Workspace

__all__ = ["RegistrationConfig", "ViewAlignment", "measure_disagreement", "align_views"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RegistrationConfig:
    """Options of :func:`align_views`.

    Attributes:
        voxel_size: Downsampling of both clouds for ICP, metres.
        max_distances: Correspondence cut-off per coarse-to-fine level, metres. The
            first level must exceed the expected calibration error.
        iterations: ICP iterations per level.
        overlap_band: A point counts as inside the reference's view if its depth along
            the reference ray is within this many metres of what the reference measured
            there (farther means occluded, or not the same surface).
        workspace_margin: Measure and ICP use the workspace grown by this much, metres.
        min_overlap: Fewest overlapping points for a disagreement or a refinement.
    """

    voxel_size: float = 0.01
    max_distances: tuple[float, ...] = (0.20, 0.10, 0.05, 0.03, 0.02, 0.01)
    iterations: int = 20
    overlap_band: float = 0.2
    workspace_margin: float = 0.1
    min_overlap: int = 200


@dataclass(frozen=True)
class ViewAlignment:
    """What fusion measured and changed for one camera.

    Attributes:
        name: Camera name.
        reference: True for the view the others are aligned to.
        overlap_points: Points of this view inside the reference's view.
        disagreement_before_m: Median distance to the reference's nearest points in the
            overlap with the given calibration (None for the reference, or no overlap).
        disagreement_after_m: The same after refinement (None if not refined).
        T_base_cam: The calibration used after this step, (4, 4).
        correction_translation_m: How far the refinement moved the camera centre, metres.
        correction_rotation_deg: Angle of the rotation the refinement applied, degrees.
    """

    name: str
    reference: bool
    overlap_points: int
    disagreement_before_m: float | None
    disagreement_after_m: float | None
    T_base_cam: np.ndarray
    correction_translation_m: float = 0.0
    correction_rotation_deg: float = 0.0


def _overlap(points_base: np.ndarray, ref: CameraView, band: float) -> np.ndarray:
    """Mask of base-frame points that the reference camera sees at about their depth."""
    cam_pts = apply(invert(ref.T_base_cam), points_base)
    u, v, inside = ref.camera.project_to_pixels(cam_pts)
    d = ref.depth[v, u]
    return inside & (d > 0) & (np.abs(cam_pts[:, 2] - d) < band)


def measure_disagreement(
    points_base: np.ndarray, ref: CameraView, ref_tree: cKDTree, band: float, min_overlap: int
) -> tuple[float | None, int]:
    """Median nearest-neighbour distance of ``points_base`` to the reference's points.

    Only points inside the reference view (see ``RegistrationConfig.overlap_band``) count.

    Returns:
        The median in metres (None if fewer than ``min_overlap`` points overlap) and the overlap count.
    """
    mask = _overlap(points_base, ref, band)
    n = int(mask.sum())
    if n < min_overlap:
        return None, n
    dist, _ = ref_tree.query(points_base[mask], k=1, workers=-1)
    return float(np.median(dist)), n


def _point_to_plane_icp(
    source: np.ndarray, target: np.ndarray, target_normals: np.ndarray, config: RegistrationConfig
) -> np.ndarray:
    """Rigid (4, 4) correction that moves ``source`` onto ``target`` (both base frame)."""
    tree = cKDTree(target)
    T = np.eye(4)
    src = source.astype(np.float64)
    for max_d in config.max_distances:
        for _ in range(config.iterations):
            moved = apply(T, src)
            dist, idx = tree.query(moved, k=1, distance_upper_bound=max_d, workers=-1)
            ok = np.isfinite(dist)
            if ok.sum() < 6:
                break
            p, q, n = moved[ok], target[idx[ok]], target_normals[idx[ok]]
            r = np.einsum("ij,ij->i", p - q, n)
            # Huber weights keep the last outliers from pulling the solution.
            delta = max_d / 3.0
            w = np.where(np.abs(r) <= delta, 1.0, delta / np.maximum(np.abs(r), 1e-12))
            A = np.hstack([np.cross(p, n), n])
            H = (A * w[:, None]).T @ A
            g = (A * w[:, None]).T @ r
            try:
                x = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
            except np.linalg.LinAlgError:
                break
            step = np.eye(4)
            step[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
            step[:3, 3] = x[3:]
            T = step @ T
            if np.linalg.norm(x[:3]) < 1e-5 and np.linalg.norm(x[3:]) < 1e-5:
                break
    return T


def _grow(ws: Workspace | None, margin: float) -> Workspace | None:
    return None if ws is None else Workspace(ws.min - margin, ws.max + margin)


def _voxel_view(vp: ViewPoints, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    grid = voxel_downsample(vp.points, voxel)
    normals = grid.mean(vp.normals)
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 0.3
    return grid.points[good], normals[good] / norm[good, None]


def align_views(
    obs: Observation,
    *,
    refine: bool = False,
    reference: int | str = 0,
    fusion: FusionConfig = FusionConfig(),
    config: RegistrationConfig = RegistrationConfig(),
) -> tuple[Observation, list[ViewAlignment]]:
    """Measure cross-view disagreement and, with ``refine``, correct it by ICP.

    Every non-reference camera is compared with (and, refining, moved onto) the
    reference camera, whose calibration is kept as the anchor of the base frame.

    Args:
        obs: The observation.
        refine: Run ICP and return an observation with corrected ``T_base_cam``.
        reference: Index or name of the reference view.
        fusion: Fusion options (the voxel size of the disagreement measure).
        config: Registration options.

    Returns:
        The (possibly refined) observation and one :class:`ViewAlignment` per view.
    """
    ref_idx = reference if isinstance(reference, int) else [v.name for v in obs.views].index(reference)
    if not 0 <= ref_idx < len(obs.views):
        raise ValueError(f"reference view {reference} out of range")
    ws = _grow(obs.workspace, config.workspace_margin)
    ref = obs.views[ref_idx]
    # Both the measure and ICP use the workspace grown by a margin: a miscalibrated camera
    # can push its own view of the table out of the tight box.
    ref_pts = backproject_view(ref, fusion, ws)
    ref_grid = voxel_downsample(ref_pts.points, fusion.voxel_size).points
    ref_tree = cKDTree(ref_grid)
    ref_icp_pts, ref_icp_normals = _voxel_view(backproject_view(ref, fusion, ws), config.voxel_size)

    views = list(obs.views)
    report: list[ViewAlignment] = []
    for i, view in enumerate(obs.views):
        if i == ref_idx:
            report.append(ViewAlignment(view.name, True, len(ref_grid), None, None, view.T_base_cam))
            continue
        vp = backproject_view(view, fusion, ws)
        pts = voxel_downsample(vp.points, fusion.voxel_size).points
        before, n_before = measure_disagreement(pts, ref, ref_tree, config.overlap_band, config.min_overlap)
        if not refine:
            report.append(ViewAlignment(view.name, False, n_before, before, None, view.T_base_cam))
            continue
        src, _ = _voxel_view(backproject_view(view, fusion, ws), config.voxel_size)
        if n_before < config.min_overlap or len(src) < config.min_overlap:
            log.warning("camera %s: too little overlap with %s (%d points); calibration kept", view.name,
                        ref.name, n_before)
            report.append(ViewAlignment(view.name, False, n_before, before, before, view.T_base_cam))
            continue
        correction = _point_to_plane_icp(src, ref_icp_pts, ref_icp_normals, config)
        T_new = correction @ view.T_base_cam
        after, n_after = measure_disagreement(apply(correction, pts), ref, ref_tree, config.overlap_band,
                                              config.min_overlap)
        if after is None or (before is not None and after > before):
            log.warning("camera %s: ICP did not improve agreement (%.1f -> %s mm); calibration kept", view.name,
                        1e3 * (before or 0), "n/a" if after is None else f"{1e3 * after:.1f}")
            report.append(ViewAlignment(view.name, False, n_before, before, before, view.T_base_cam))
            continue
        angle = float(np.degrees(rotation_angle(correction[:3, :3])))
        shift = float(np.linalg.norm(T_new[:3, 3] - view.T_base_cam[:3, 3]))
        log.info("camera %s: disagreement %.1f -> %.1f mm (moved %.1f mm, %.2f deg)", view.name,
                 1e3 * (before or 0), 1e3 * after, 1e3 * shift, angle)
        T_new.setflags(write=False)
        views[i] = replace(view, T_base_cam=T_new)
        report.append(ViewAlignment(view.name, False, n_after, before, after, T_new, shift, angle))
    return Observation(tuple(views), obs.workspace, obs.meta), report

