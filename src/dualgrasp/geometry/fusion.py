"""Multi-view fusion: calibrated RGB-D views -> one cloud in the robot base frame."""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from dualgrasp.errors import SceneError
from dualgrasp.geometry.pointcloud import grid_normals, orient_normals_towards, voxel_average
from dualgrasp.geometry.transforms import invert
from dualgrasp.scene import CameraView, Observation, Workspace

__all__ = ["FusionConfig", "SceneCloud", "ViewPoints", "backproject_view", "free_space_vote", "fuse", "pixel_stride"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FusionConfig:
    """Options of :func:`fuse`.

    Attributes:
        voxel_size: Edge of the averaging voxel, metres.
        normal_step: Pixel offset of the central differences behind each pixel normal.
        pixel_stride: Use every n-th pixel in each direction (1: all). ``None`` picks,
            per view, the largest stride that still samples a voxel edge twice at the
            view's median depth: about twice as fast on 640x480 views at 0.7 m, but
            surfaces seen at grazing angles and thin objects lose voxels (7-20 % of an
            object's points on the ARC sample), so it is not the default.
        min_depth: Depth below this (metres) is treated as missing.
        max_depth: Depth beyond this (metres) is treated as missing.
        edge_jump: Drop pixels whose 3x3 neighbourhood spans more depth than
            ``edge_jump * depth`` (the "flying pixels" on depth edges that would
            bridge an object with what is behind it). 0 disables the filter.
        background_tolerance: A pixel within this many metres of the view's background
            depth (when the view has one) is static background.
        threads: Views back-projected at once, each on its own thread (1: one after the
            other in the calling thread; None: one per view, at most the usable cores). The
            result does not depend on it. numpy and OpenCV release the GIL in their loops, so
            views can overlap on idle cores; on a busy machine the threads queue for the GIL
            and it is slower (ARC sample, 2 cores at load ~7: 165 ms with 2 threads against
            116 ms with 1), hence the default.
        free_space_views: With at least this many views (0: never), a fused point is dropped
            when more of the other cameras saw *through* it than agree with it
            (:func:`free_space_vote`): a phantom surface one camera measured in front of a
            glossy face that the others see behind it. Two cameras cannot outvote each other.
        free_space_tolerance: A camera sees through a point when every valid depth in the
            5 x 5 pixels around the point's projection is more than this beyond the point, and
            agrees with it when the depth at the projection is within this, metres.
    """

    voxel_size: float = 0.005
    normal_step: int = 2
    pixel_stride: int | None = 1
    min_depth: float = 0.05
    max_depth: float = 5.0
    edge_jump: float = 0.04
    background_tolerance: float = 0.015
    threads: int | None = 1
    free_space_views: int = 3
    free_space_tolerance: float = 0.02


@dataclass(frozen=True)
class ViewPoints:
    """Valid pixels of one view back-projected into the base frame.

    Attributes:
        points: (N, 3) float32 base-frame points.
        colors: (N, 3) uint8 RGB.
        normals: (N, 3) float32 unit normals towards the camera (0 where unknown).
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


def depth_edges(depth: np.ndarray, edge_jump: float, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) True at the pixels whose 3x3 neighbourhood spans more depth than ``edge_jump *
    depth``: the depth edges, where :func:`fuse` drops the pixels on both sides of the jump.

    ``valid`` (H, W): the pixels with a measurement (default: depth > 0); only valid neighbours
    are judged, a hole next to a pixel is not an edge.
    """
    if valid is None:
        valid = depth > 0
    big = np.float32(1e6)
    kernel = np.ones((3, 3), np.uint8)
    d_hi = cv2.dilate(np.where(valid, depth, 0).astype(np.float32, copy=False), kernel)
    d_lo = cv2.erode(np.where(valid, depth, big).astype(np.float32, copy=False), kernel)
    spread = np.where(d_lo < big, d_hi - d_lo, 0)
    return valid & (spread > edge_jump * depth)


def _valid_depth_mask(depth: np.ndarray, config: FusionConfig) -> np.ndarray:
    valid = (depth > config.min_depth) & (depth < config.max_depth)
    if config.edge_jump > 0:
        valid &= ~depth_edges(depth, config.edge_jump, valid)
    return valid


def _pixel_normals(depth: np.ndarray, valid: np.ndarray, camera, step: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unnormalised camera-frame normals of every pixel of an organised depth image.

    Differences of the organised cloud ``step`` pixels away along each image axis (the
    per-pixel normal of KinectFusion): O(pixels) and oriented by construction (camera x
    right, y down: dv x du points back towards the camera). Central differences where both
    neighbours have depth, one-sided ones next to a hole or a depth edge; no normal where an
    axis has no neighbour at all. The neighbours' 3-D points are formed from their depth, so
    no (H, W, 3) image is built.

    Whole-image slices rather than gathers at the kept pixels: the neighbours of a pixel are
    contiguous in memory that way, several times cheaper than indexed reads even though
    pixels outside the workspace are computed too.

    Args:
        depth: (H, W) depth, metres.
        valid: (H, W) bool, pixels with usable depth.

    Returns:
        ``(nx, ny, nz, ok)``: (H, W) components of the cross product and (H, W) bool where
        both axes had a neighbour (the caller normalises, and drops the zero-length ones).
    """
    h, w = depth.shape
    s = int(step)
    if s < 1:  # a pixel's difference with itself: no normal anywhere
        zero = np.zeros((h, w), dtype=np.float32)
        return zero, zero, zero, np.zeros((h, w), dtype=bool)
    fx, fy, cx, cy = (np.float32(c) for c in (camera.fx, camera.fy, camera.cx, camera.cy))
    xu = ((np.arange(w, dtype=np.float32) - cx) / fx)[None, :]  # (1, W) ray x per column
    yv = ((np.arange(h, dtype=np.float32) - cy) / fy)[:, None]  # (H, 1) ray y per row

    def axis(ray_step: np.float32, along_x: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dz, p, ok)`` of one image axis: the difference of the two neighbours' depths
        (za - zb), the ray step weighted by them (sa * za + sb * zb) and where it exists."""
        # za / zb: the depth of the neighbour after / before the pixel, or the pixel's own
        # depth where that neighbour is missing (outside the image, no depth, or cut by the
        # flying-pixel filter), whose ray step sa / sb is then 0: a one-sided difference.
        after = (slice(None), slice(s, None)) if along_x else (slice(s, None), slice(None))
        before = (slice(None), slice(None, -s)) if along_x else (slice(None, -s), slice(None))
        ok_a = np.zeros((h, w), dtype=bool)
        ok_b = np.zeros((h, w), dtype=bool)
        ok_a[before] = valid[after]
        ok_b[after] = valid[before]
        za = depth.copy()
        zb = depth.copy()
        np.copyto(za[before], depth[after], where=ok_a[before])
        np.copyto(zb[after], depth[before], where=ok_b[after])
        p = za * ok_a
        p += zb * ok_b
        p *= ray_step
        za -= zb
        return za, p, ok_a | ok_b

    # The neighbours' points along u are ((xu + sa) za, yv za, za) and ((xu - sb) zb, yv zb, zb),
    # so du = (xu dz_u + p_u, yv dz_u, dz_u); likewise dv = (xu dz_v, yv dz_v + p_v, dz_v).
    # n = dv x du, expanded: the xu / yv terms cancel in two components, which saves most
    # of the products and the cancellation in the differences.
    dz_u, p_u, ok_u = axis(np.float32(s) / fx, True)
    dz_v, p_v, ok_v = axis(np.float32(s) / fy, False)
    nx = dz_u * p_v
    ny = dz_v * p_u
    nz = yv * dz_v
    nz += p_v
    nz *= p_u
    nz += xu * nx
    np.negative(nz, out=nz)
    return nx, ny, nz, ok_u & ok_v


def _base_normals(image_normals: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], flat: np.ndarray,
                  R: np.ndarray, out: np.ndarray) -> None:
    """Write unit base-frame normals at flat pixel indices (0 where a pixel has none) into
    ``out`` (N, 3) float32, from :func:`_pixel_normals` and the camera-to-base rotation ``R``
    (3, 3) float32."""
    nx, ny, nz, ok = (a.reshape(-1).take(flat) for a in image_normals)
    norm = np.sqrt(nx ** 2 + ny ** 2 + nz ** 2)
    ok &= norm > 1e-12
    norm[~ok] = np.inf  # no normal: 0 after the division
    nx /= norm
    ny /= norm
    nz /= norm
    # Component-wise, not `n @ R.T`: a matmul this tall runs multi-threaded in OpenBLAS,
    # whose workers then spin for ~0.1 s after the call and take a core from the rest of
    # the pipeline (2-3x slower on a 2-core machine with other work on it).
    for i in range(3):
        c = R[i, 0] * nx
        c += R[i, 1] * ny
        c += R[i, 2] * nz
        out[:, i] = c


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


def pixel_stride(view: CameraView, config: FusionConfig) -> int:
    """Pixel stride used for ``view`` (see ``FusionConfig.pixel_stride``)."""
    if config.pixel_stride is not None:
        return max(1, int(config.pixel_stride))
    sample = view.depth[::8, ::8]
    sample = sample[sample > 0]
    if len(sample) == 0:
        return 1
    footprint = float(np.median(sample)) / view.camera.fx  # metres per pixel at the median depth
    return max(1, int(config.voxel_size / 2 / footprint))


#: Columns of the per-view block :func:`_backproject` returns: base-frame position, RGB
#: (0..255), unit base-frame normal (0 where none), background flag (0 or 1).
_POS, _RGB, _NRM, _BG = slice(0, 3), slice(3, 6), slice(6, 9), 9
_BLOCK_COLUMNS = 10


def _backproject(view: CameraView, config: FusionConfig, workspace: Workspace | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Valid pixels of a view -> ``(block (N, 10) float32, pixels (N, 2) int32 (u, v))``.

    The columns of ``block`` are laid out as ``_POS | _RGB | _NRM | _BG``: one row per
    point, the layout :func:`fuse` averages per voxel in one sparse product, so each
    attribute is written once, straight into its place.

    The points and the crop are computed on the whole (strided) image, then gathered at
    the pixels that are kept: contiguous image arithmetic and one gather per attribute cost
    less than compacting the valid pixels first and every array again after the crop.
    """
    cam = view.camera
    depth = np.asarray(view.depth, dtype=np.float32)
    valid = _valid_depth_mask(depth, config)
    stride = pixel_stride(view, config)
    z = depth[::stride, ::stride] if stride > 1 else depth
    sub_valid = valid[::stride, ::stride] if stride > 1 else valid
    cols = np.arange(0, cam.width, stride, dtype=np.float32)
    rows = np.arange(0, cam.height, stride, dtype=np.float32)
    # The same float32 expressions, in the same order, as per point.
    x = (cols - np.float32(cam.cx))[None, :] * (z / np.float32(cam.fx))
    y = (rows - np.float32(cam.cy))[:, None] * (z / np.float32(cam.fy))
    R = view.T_base_cam[:3, :3].astype(np.float32)
    t = view.T_base_cam[:3, 3].astype(np.float32)
    pos = []
    for i in range(3):  # R[i, 0] * x + R[i, 1] * y + R[i, 2] * z + t[i], with fewer temporaries
        p = R[i, 0] * x
        p += R[i, 1] * y
        p += R[i, 2] * z
        p += t[i]
        pos.append(p)
    keep = sub_valid
    if workspace is not None:
        lo, hi = workspace.min, workspace.max
        keep = keep.copy()
        for i in range(3):
            keep &= pos[i] >= lo[i]
            keep &= pos[i] <= hi[i]
    sel = np.flatnonzero(keep)
    v, u = np.divmod(sel, z.shape[1])
    if stride > 1:
        u *= stride
        v *= stride
    flat = sel if stride == 1 else v * cam.width + u
    n = len(sel)
    block = np.empty((n, _BLOCK_COLUMNS), dtype=np.float32)
    for i in range(3):
        block[:, i] = pos[i].reshape(-1).take(sel)
    _base_normals(_pixel_normals(depth, valid, cam, config.normal_step), flat, R, out=block[:, _NRM])
    block[:, _RGB] = view.color.reshape(-1, 3).take(flat, axis=0)
    if view.background_depth is None:
        block[:, _BG] = 0.0
    else:
        block[:, _BG] = _background_mask(view, valid, config).reshape(-1).take(flat)
    pixels = np.empty((n, 2), dtype=np.int32)
    pixels[:, 0] = u
    pixels[:, 1] = v
    return block, pixels


def backproject_view(view: CameraView, config: FusionConfig = FusionConfig(),
                     workspace: Workspace | None = None) -> ViewPoints:
    """Valid pixels of a view -> base-frame points and normals, cropped to ``workspace``."""
    block, pixels = _backproject(view, config, workspace)
    return ViewPoints(points=np.ascontiguousarray(block[:, _POS]), normals=np.ascontiguousarray(block[:, _NRM]),
                      colors=block[:, _RGB].astype(np.uint8), pixels=pixels, background=block[:, _BG] > 0.5)


def depth_scale_hint(view: CameraView, workspace: Workspace, *, max_pixels: int = 20000) -> str | None:
    """Why a view's points may miss the workspace: its depth in the wrong unit.

    The share of the view's valid pixels that lands inside ``workspace``, at its depth and at
    its depth times each power of ten from 1e-3 to 1e3; a sentence naming depth_scale, the
    median depth and the likely factor when another factor puts at least a fifth of the pixels
    inside and five times as many as now, else None.
    """
    v, u = np.nonzero(view.depth > 0)
    if not len(v):
        return None
    step = max(1, len(v) // max_pixels)
    v, u = v[::step], u[::step]
    cam = view.camera
    z = view.depth[v, u].astype(np.float64)
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(len(u))], axis=1) * z[:, None]
    R, t = view.T_base_cam[:3, :3], view.T_base_cam[:3, 3]

    def share(factor: float) -> float:
        pts = (factor * rays) @ R.T + t
        return float(np.mean(np.all((pts >= workspace.min) & (pts <= workspace.max), axis=1)))

    now = share(1.0)
    best = max((10.0 ** k for k in (-3, -2, -1, 1, 2, 3)), key=share)
    if share(best) < 0.2 or share(best) < 5 * now:
        return None
    return (f"camera {view.name}: {100 * now:.0f}% of its points lie inside the workspace, {100 * share(best):.0f}% "
            f"would with depth {best:g} times as deep (median depth {float(np.median(z)):.3g} m now): check its "
            f"depth_scale (the likely one is {best:g} times the one used)")


def _usable_cores() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def fuse(obs: Observation, config: FusionConfig = FusionConfig()) -> SceneCloud:
    """Fuse all views of ``obs`` into one voxel-averaged cloud with oriented normals.

    Steps: back-project each view (dropping missing depth and flying pixels) with a
    per-pixel normal, transform with ``T_base_cam``, crop to the workspace, average
    positions, colours and normals per voxel, and orient each normal towards the
    camera that saw its voxel. Voxels with no usable pixel normal (isolated pixels)
    get a PCA normal from the occupied voxels around them; isolated voxels (fewer than
    three neighbours) face their camera.

    Raises:
        SceneError: if no point survives the workspace crop.
    """
    threads = len(obs.views) if config.threads is None else config.threads
    threads = max(1, min(threads, len(obs.views), _usable_cores()))
    if threads > 1:
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="dualgrasp-fuse") as pool:
            per_view = list(pool.map(lambda v: _backproject(v, config, obs.workspace), obs.views))
    else:
        per_view = [_backproject(v, config, obs.workspace) for v in obs.views]
    for view, (block, _) in zip(obs.views, per_view):
        log.debug("view %s: %d points after crop", view.name, len(block))
    counts = [len(block) for block, _ in per_view]
    # A camera whose points mostly miss the workspace: say so when its depth unit may be why.
    hints = []
    if obs.workspace is not None:
        for view, n in zip(obs.views, counts):
            stride = pixel_stride(view, config)
            seen = int(np.count_nonzero(view.depth[::stride, ::stride] > 0))
            if seen and n < 0.2 * seen:
                hint = depth_scale_hint(view, obs.workspace)
                if hint is not None:
                    hints.append(hint)
    if sum(counts) == 0:
        where = "inside the workspace" if obs.workspace is not None else "with valid depth"
        raise SceneError(f"no point of any camera lies {where}; check the workspace box and T_base_cam"
                         + "".join(f"; {h}" for h in hints),
                         field="workspace" if obs.workspace is not None else "cameras")
    for hint in hints:
        log.warning("%s", hint)
    # Positions | colours | normals | background flag of every point, averaged per voxel by a
    # single sparse product (see voxel_average).
    block = np.concatenate([b for b, _ in per_view]) if len(per_view) > 1 else per_view[0][0]
    bounds = None if obs.workspace is None else (obs.workspace.min, obs.workspace.max)
    grid, means = voxel_average(block, config.voxel_size, bounds=bounds)
    fused = grid.points.astype(np.float32)
    # means has the block's columns after the position: colour, normal, flag.
    fused_colors = np.clip(np.rint(means[:, _RGB.start - 3:_RGB.stop - 3]), 0, 255).astype(np.uint8)
    normals = np.ascontiguousarray(means[:, _NRM.start - 3:_NRM.stop - 3])
    background = means[:, _BG - 3] > 0.5
    view_ids = np.repeat(np.arange(len(per_view), dtype=np.int16), counts)
    fused_views = view_ids[grid.first]
    fused_pixels = np.concatenate([p for _, p in per_view])[grid.first]
    cam_pos = np.array([v.camera_position for v in obs.views], dtype=np.float32)

    norm = np.linalg.norm(normals, axis=1)
    missing = norm < 0.3  # no valid member normal, or members that disagree wildly
    normals[~missing] /= norm[~missing, None]
    if np.any(missing):
        normals[missing] = grid_normals(grid, missing)
    to_cam = cam_pos[fused_views] - fused
    isolated = ~np.any(normals != 0, axis=1)
    if np.any(isolated):
        # Fewer than 3 occupied voxels around and no pixel normal: noise, facing its camera.
        normals[isolated] = to_cam[isolated] / np.linalg.norm(to_cam[isolated], axis=1, keepdims=True)
    normals = orient_normals_towards(fused, normals, cam_pos[fused_views])
    log.info("fused %d views: %d points -> %d voxels of %.1f mm (%d PCA normals)", len(obs.views), len(block),
             len(fused), config.voxel_size * 1e3, int(missing.sum()))
    cloud = SceneCloud(points=fused, colors=fused_colors, normals=normals, view_ids=fused_views,
                       pixels=fused_pixels, background=background, camera_positions=cam_pos,
                       view_names=tuple(v.name for v in obs.views), voxel_size=config.voxel_size)
    if config.free_space_views and len(obs.views) >= config.free_space_views:
        keep = free_space_vote(cloud, obs, config.free_space_tolerance)
        if not np.all(keep):
            log.info("free-space vote: %d of %d points seen through by most other cameras, dropped",
                     int((~keep).sum()), len(keep))
            cloud = cloud.subset(keep)
    return cloud


def free_space_vote(cloud: SceneCloud, obs: Observation, tolerance: float, window: int = 5) -> np.ndarray:
    """(N,) bool: the points of ``cloud`` that fewer other cameras saw through than agree with.

    For each point and each view but the one that gave the point (``cloud.view_ids``), the
    point is projected into the view. The view *sees through* it when the point is in front of
    what the view measured along that ray, by more than ``tolerance`` everywhere in the
    ``window`` x ``window`` pixels around the projection (the smallest valid depth there: a
    point near an object's edge that a slightly misregistered view projects just past the edge
    is not seen through); it *agrees* when the measured depth at the projection is within
    ``tolerance`` of the point's. Behind the measurement (occluded), outside the image, or with
    no depth there, the view has no vote. Only the point's own view is left out: a voxel holds
    pixels of several views, one of which is recorded.

    Space a camera measured as empty cannot hold a surface, so a phantom (a glossy face read
    too near by one camera) is dropped where the others saw the real face behind it, while a
    surface only one camera sees (the others occluded) keeps every point. Failure modes: with
    poor extrinsics (a centimetre-scale disagreement) the cameras see through each other's
    real surfaces and thin objects lose points; a transparent or dark surface that the other
    cameras see through (depth of what is behind it) is dropped, as it would be in a TSDF.
    """
    n = len(cloud)
    through = np.zeros(n, dtype=np.int32)
    agree = np.zeros(n, dtype=np.int32)
    pts = cloud.points.astype(np.float64)
    kernel = np.ones((window, window), np.uint8)
    for j, view in enumerate(obs.views):
        depth = np.asarray(view.depth, dtype=np.float32)
        valid = depth > 0
        near = cv2.erode(np.where(valid, depth, np.float32(np.inf)).astype(np.float32), kernel,
                         borderType=cv2.BORDER_REPLICATE)  # smallest valid depth around each pixel
        T = invert(view.T_base_cam)
        cam = pts @ T[:3, :3].T + T[:3, 3]
        cols, rows, inside = view.camera.project_to_pixels(cam)
        inside &= cloud.view_ids != j
        idx = np.flatnonzero(inside)
        z = cam[idx, 2]
        d = depth[rows[idx], cols[idx]]
        m = near[rows[idx], cols[idx]]
        through[idx] += (np.isfinite(m) & (m > z + tolerance)).astype(np.int32)
        agree[idx] += (d > 0) & (np.abs(d - z) <= tolerance)
    return through <= agree
