"""Multi-view fusion: calibrated RGB-D views -> one cloud in the robot base frame."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.errors import SceneError
from dualgrasp.geometry.pointcloud import estimate_normals, orient_normals_towards, voxel_downsample
from dualgrasp.scene import CameraView, Observation, Workspace

__all__ = ["FusionConfig", "SceneCloud", "ViewPoints", "backproject_view", "fuse"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FusionConfig:
    """Options of :func:`fuse`.

    Attributes:
        voxel_size: Edge of the averaging voxel, metres.
        normal_step: Pixel offset of the central differences behind each pixel normal.
        normal_neighbours: Neighbours of the PCA normal for voxels without a pixel normal.
        min_depth: Depth below this (metres) is treated as missing.
        max_depth: Depth beyond this (metres) is treated as missing.
        edge_jump: Drop pixels whose 3x3 neighbourhood spans more depth than
            ``edge_jump * depth`` (the "flying pixels" on depth edges that would
            bridge an object with what is behind it). 0 disables the filter.
        background_tolerance: A pixel within this many metres of the view's background
            depth (when the view has one) is static background.
    """

    voxel_size: float = 0.005
    normal_step: int = 2
    normal_neighbours: int = 16
    min_depth: float = 0.05
    max_depth: float = 5.0
    edge_jump: float = 0.04
    background_tolerance: float = 0.015


@dataclass(frozen=True)
class ViewPoints:
    """Valid pixels of one view back-projected into the base frame.

    Attributes:
        points: (N, 3) float32 base-frame points.
        colors: (N, 3) uint8 RGB.
        normals: (N, 3) float32 unit normals towards the camera (0 where unknown).
        colors: (N, 3) uint8 RGB.
        pixels: (N, 2) int32 ``(u, v)``.
        background: (N,) bool, True where the pixel matches the view's background depth.
    """

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray
    background: np.ndarray


@dataclass(frozen=True)
class SceneCloud:
    """The fused scene, in the base frame.

    Attributes:
        points: (N, 3) float32 positions, metres.
        colors: (N, 3) uint8 RGB.
        normals: (N, 3) float32 unit normals, each oriented towards the camera that saw it.
        view_ids: (N,) int16 index of the view a point came from (one member of its voxel).
        pixels: (N, 2) int32 ``(u, v)`` of that member in that view.
        background: (N,) bool, True where most of the voxel matched a background depth image
            (all False when no view has one).
        camera_positions: (V, 3) camera centres in the base frame.
        view_names: V camera names.
        voxel_size: Voxel edge used, metres.
    """

    points: np.ndarray
    colors: np.ndarray
    normals: np.ndarray
    view_ids: np.ndarray
    pixels: np.ndarray
    background: np.ndarray
    camera_positions: np.ndarray
    view_names: tuple[str, ...]
    voxel_size: float

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, mask_or_index: np.ndarray) -> "SceneCloud":
        """A new cloud with the selected points, (N,) bool mask or integer index."""
        s = mask_or_index
        return SceneCloud(self.points[s], self.colors[s], self.normals[s], self.view_ids[s], self.pixels[s],
                          self.background[s], self.camera_positions, self.view_names, self.voxel_size)


def _valid_depth_mask(depth: np.ndarray, config: FusionConfig) -> np.ndarray:
    valid = (depth > config.min_depth) & (depth < config.max_depth)
    if config.edge_jump > 0:
        big = np.float32(1e6)
        kernel = np.ones((3, 3), np.uint8)
        d_hi = cv2.dilate(np.where(valid, depth, 0).astype(np.float32), kernel)
        d_lo = cv2.erode(np.where(valid, depth, big).astype(np.float32), kernel)
        # Only judge against valid neighbours: a hole next to a pixel is not an edge.
        spread = np.where(d_lo < big, d_hi - d_lo, 0)
        valid &= spread <= config.edge_jump * depth
    return valid


def _pixel_normals(points_cam: np.ndarray, valid: np.ndarray, v: np.ndarray, u: np.ndarray,
                   step: int) -> np.ndarray:
    """Normals (N, 3) at pixels ``(v, u)`` of an organised cloud, pointing at the camera.

    Central differences ``step`` pixels away (the per-pixel normal of KinectFusion):
    O(pixels), oriented by construction. Zero where a neighbour is missing.
    """
    h, w = valid.shape
    s = step
    inner = (u >= s) & (u < w - s) & (v >= s) & (v < h - s)
    # Flat indices with np.take: several times faster than 2-D fancy indexing.
    flat = np.clip(v, s, h - 1 - s) * w + np.clip(u, s, w - 1 - s)
    valid_flat = valid.reshape(-1)
    cloud = points_cam.reshape(-1, 3)
    right, left, down, up = flat + s, flat - s, flat + s * w, flat - s * w
    ok = inner & valid_flat.take(right) & valid_flat.take(left) & valid_flat.take(down) & valid_flat.take(up)
    du = cloud.take(right, axis=0) - cloud.take(left, axis=0)
    dv = cloud.take(down, axis=0) - cloud.take(up, axis=0)
    # Camera x right, y down: dv x du points back towards the camera (-z).
    n = np.empty_like(du)
    n[:, 0] = dv[:, 1] * du[:, 2] - dv[:, 2] * du[:, 1]
    n[:, 1] = dv[:, 2] * du[:, 0] - dv[:, 0] * du[:, 2]
    n[:, 2] = dv[:, 0] * du[:, 1] - dv[:, 1] * du[:, 0]
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))
    ok &= norm > 1e-12
    n /= np.where(ok, norm, 1.0)[:, None]
    n[~ok] = 0.0
    return n


def _background_mask(view: CameraView, valid: np.ndarray, config: FusionConfig) -> np.ndarray:
    """(H, W) bool: pixels that match the view's background depth.

    The foreground (pixels that differ) is cleaned with a morphological opening, so
    the speckle of structured-light noise on the empty scene does not become objects.
    """
    bg = view.background_depth
    fg = valid & ((bg <= 0) | (np.abs(view.depth - bg) >= config.background_tolerance))
    k = np.ones((5, 5), np.uint8)
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)
    return valid & ~fg


def backproject_view(view: CameraView, config: FusionConfig = FusionConfig(),
                     workspace: Workspace | None = None) -> ViewPoints:
    """Valid pixels of a view -> base-frame points and normals, cropped to ``workspace``."""
    valid = _valid_depth_mask(view.depth, config)
    points_cam = view.camera.backproject(view.depth)
    v, u = np.nonzero(valid)
    R = view.T_base_cam[:3, :3].astype(np.float32)
    t = view.T_base_cam[:3, 3].astype(np.float32)
    pts = points_cam[v, u] @ R.T + t
    pixels = np.stack([u, v], axis=1).astype(np.int32)
    if workspace is not None:
        keep = workspace.contains(pts)
        pts, pixels, v, u = pts[keep], pixels[keep], v[keep], u[keep]
    normals = _pixel_normals(points_cam, valid, v, u, config.normal_step) @ R.T
    if view.background_depth is None:
        background = np.zeros(len(v), dtype=bool)
    else:
        background = _background_mask(view, valid, config)[v, u]
    return ViewPoints(points=pts, normals=normals, colors=view.color[v, u], pixels=pixels, background=background)


def fuse(obs: Observation, config: FusionConfig = FusionConfig()) -> SceneCloud:
    """Fuse all views of ``obs`` into one voxel-averaged cloud with oriented normals.

    Steps: back-project each view (dropping missing depth and flying pixels) with a
    per-pixel normal, transform with ``T_base_cam``, crop to the workspace, average
    positions, colours and normals per voxel, and orient each normal towards the
    camera that saw its voxel. Voxels with no usable pixel normal (isolated pixels)
    get a PCA normal from their nearest neighbours in the fused cloud.

    Raises:
        SceneError: if no point survives the workspace crop.
    """
    per_view = [backproject_view(v, config, obs.workspace) for v in obs.views]
    for view, vp in zip(obs.views, per_view):
        log.debug("view %s: %d points after crop", view.name, len(vp.points))
    counts = [len(vp.points) for vp in per_view]
    if sum(counts) == 0:
        where = "inside the workspace" if obs.workspace is not None else "with valid depth"
        raise SceneError(f"no point of any camera lies {where}; check the workspace box and T_base_cam",
                         field="workspace" if obs.workspace is not None else "cameras")
    points = np.concatenate([vp.points for vp in per_view])
    grid = voxel_downsample(points, config.voxel_size)
    fused = grid.points.astype(np.float32)
    colors = np.concatenate([vp.colors for vp in per_view])
    fused_colors = np.clip(np.rint(grid.mean(colors)), 0, 255).astype(np.uint8)
    normals = grid.mean(np.concatenate([vp.normals for vp in per_view])).astype(np.float32)
    pixels = np.concatenate([vp.pixels for vp in per_view])
    view_ids = np.repeat(np.arange(len(per_view), dtype=np.int16), counts)
    fused_views = view_ids[grid.first]
    fused_pixels = pixels[grid.first]
    background = grid.mean(np.concatenate([vp.background for vp in per_view])[:, None].astype(np.float32))[:, 0] > 0.5
    cam_pos = np.array([v.camera_position for v in obs.views], dtype=np.float32)

    norm = np.linalg.norm(normals, axis=1)
    missing = norm < 0.3  # no valid member normal, or members that disagree wildly
    normals[~missing] /= norm[~missing, None]
    if np.any(missing):
        tree = cKDTree(fused)
        normals[missing] = estimate_normals(fused, k=config.normal_neighbours, tree=tree, query=missing)
    normals = orient_normals_towards(fused, normals, cam_pos[fused_views])
    log.info("fused %d views: %d points -> %d voxels of %.1f mm (%d PCA normals)", len(obs.views), len(points),
             len(fused), config.voxel_size * 1e3, int(missing.sum()))
    return SceneCloud(points=fused, colors=fused_colors, normals=normals, view_ids=fused_views,
                      pixels=fused_pixels, background=background, camera_positions=cam_pos,
                      view_names=tuple(v.name for v in obs.views), voxel_size=config.voxel_size)
