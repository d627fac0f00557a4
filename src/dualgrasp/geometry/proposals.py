"""Object proposals: remove the support plane, cluster what stands on it.

Each proposal carries its points, a gravity-aligned oriented box (axes: longest
horizontal side, shorter horizontal side, plane normal) and, for every view, a 2-D
mask and box found by projecting its points into that view with an occlusion check.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from dualgrasp.geometry.fusion import SceneCloud
from dualgrasp.geometry.pointcloud import cell_components, radius_components
from dualgrasp.geometry.segmentation import SegmentationConfig, split_clusters
from dualgrasp.geometry.transforms import apply, invert
from dualgrasp.scene import CameraView, Observation

__all__ = [
    "ProposalConfig",
    "SupportPlane",
    "ViewMask",
    "ObjectProposal",
    "SceneProposals",
    "fit_support_plane",
    "ransac_iterations",
    "cluster_points",
    "oriented_box",
    "propose_objects",
]

log = logging.getLogger(__name__)

_UP = np.array([0.0, 0.0, 1.0])

#: m * n * k of a matrix product that OpenBLAS still runs on one thread (measured: 500 x 200 x 3
#: does, 1000 x 200 x 3 does not).
_SINGLE_THREAD_GEMM = 250_000

#: Values of ``ProposalConfig.split``.
SPLIT_METHODS = ("none", "regions")


@dataclass(frozen=True)
class ProposalConfig:
    """Options of :func:`propose_objects`.

    Attributes:
        plane_distance: RANSAC inlier distance of the support plane, metres.
        plane_iterations: RANSAC hypotheses per round (and the fewest drawn).
        plane_confidence: Rounds are drawn until one all-inlier sample of the best plane
            found is drawn with this probability (the bound ``log(1 - p) / log(1 - w^3)``
            for its inlier ratio ``w``).
        plane_max_iterations: At most this many hypotheses: enough for 99.9 % confidence
            down to an inlier ratio of about 9.5 % (a plane holding 9.5 % of the cloud); a
            smaller support is still found, with less confidence.
        plane_refine_top: The best this many distinct hypotheses are re-fitted robustly
            and scored again (local optimisation); the best refined plane wins.
        max_plane_tilt_deg: The support plane's normal must lie within this angle of
            the base frame's +z (REP-103: z up); a wall is not a table.
        min_height: Points closer to the plane than this (or below it) are the plane.
        below_band: A support has nothing just beneath it: a plane hypothesis scores its
            inliers minus the points more than ``plane_distance`` and less than this below
            it, metres (0 disables). A plane tilted through the low parts of objects, or
            lying on the top of flat clutter on the real floor, has such points; the floor
            far below a desk (further than this) does not count.
        cluster_tolerance: Points closer than this belong to one object, metres.
        min_points: Smaller clusters are noise.
        mask_depth_tolerance: A pixel belongs to a projected object if its measured
            depth is within this of the object's surface there, metres.
        split: How clusters of touching objects are split: ``"none"`` (Euclidean
            clusters as they are) or ``"regions"`` (split along per-view regions bounded
            by depth jumps, concave creases and colour edges, merged across views; see
            :mod:`dualgrasp.geometry.segmentation`; the default).
        segmentation: Options of the ``"regions"`` split.
        masks: When views carry object masks (``--masks``, a dataset's own masks), each
            named mask's points become one proposal of their own, cut out of the clusters
            they were in (a segmenter's answer wins over the clustering).
    """

    plane_distance: float = 0.008
    plane_iterations: int = 256
    plane_confidence: float = 0.999
    plane_max_iterations: int = 8192
    plane_refine_top: int = 8
    max_plane_tilt_deg: float = 30.0
    min_height: float = 0.01
    below_band: float = 0.05
    cluster_tolerance: float = 0.012
    min_points: int = 50
    mask_depth_tolerance: float = 0.015
    split: str = "regions"
    masks: bool = True
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)

    def __post_init__(self) -> None:
        if self.split not in SPLIT_METHODS:
            raise ValueError(f"split must be one of {SPLIT_METHODS}, got {self.split!r}")


@dataclass(frozen=True)
class SupportPlane:
    """The plane ``normal . p + offset = 0`` (normal unit, pointing up).

    Attributes:
        normal: (3,) unit normal, z component positive.
        offset: Plane offset, metres.
        num_inliers: Cloud points within the RANSAC distance.
    """

    normal: np.ndarray
    offset: float
    num_inliers: int

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height (N,) of points (N, 3) above the plane, metres."""
        return points @ self.normal + self.offset

    @property
    def tilt_deg(self) -> float:
        """Angle between the plane normal and the base +z axis, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))


@dataclass(frozen=True)
class ViewMask:
    """Where a proposal appears in one view.

    Attributes:
        mask: (H, W) bool, the visible pixels of the object.
        bbox: ``(u_min, v_min, u_max, v_max)`` inclusive pixel bounds of ``mask``.
        num_pixels: Pixels in ``mask``.
    """

    mask: np.ndarray
    bbox: tuple[int, int, int, int]
    num_pixels: int


@dataclass(frozen=True)
class ObjectProposal:
    """One object candidate.

    Attributes:
        id: 0-based proposal number, by decreasing point count.
        indices: (M,) indices of its points in the scene cloud.
        points: (M, 3) its points, base frame.
        center: (3,) centre of its oriented box.
        axes: (3, 3) box axes as columns: longest horizontal, shorter horizontal, up.
        extent: (3,) full box side lengths along ``axes``, metres. An object resting on
            the support plane reaches down to the plane.
        views: Per view (same order as the observation), a :class:`ViewMask` or None
            where the object is not visible.
    """

    id: int
    indices: np.ndarray
    points: np.ndarray
    center: np.ndarray
    axes: np.ndarray
    extent: np.ndarray
    views: tuple[ViewMask | None, ...]

    @property
    def num_points(self) -> int:
        return len(self.indices)

    def best_view(self) -> int | None:
        """Index of the view that sees most of the object, or None."""
        areas = [(-1 if vm is None else vm.num_pixels) for vm in self.views]
        best = int(np.argmax(areas))
        return None if areas[best] <= 0 else best


@dataclass(frozen=True)
class SceneProposals:
    """Output of :func:`propose_objects`.

    Attributes:
        plane: The support plane, or None if none was found.
        objects: The proposals.
        labels: (N,) per cloud point: proposal id, or -1 (plane, below it, background, or noise).
    """

    plane: SupportPlane | None
    objects: tuple[ObjectProposal, ...]
    labels: np.ndarray


def _score_planes(score_pts: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                  config: ProposalConfig) -> tuple[np.ndarray, np.ndarray]:
    """Inlier counts (H,) and scores (H,) (inliers minus the points just beneath) of planes (H, 3), (H,)."""
    inliers = np.zeros(len(normals), dtype=np.int64)
    below = np.zeros(len(normals), dtype=np.int64)
    # In blocks of rows small enough that OpenBLAS runs each product on one thread: its
    # workers spin for ~0.1 s after a threaded call, taking a core from the rest of the
    # pipeline. The blocks also keep the (rows, H) temporaries in cache. Same counts.
    block = max(1, _SINGLE_THREAD_GEMM // (3 * len(normals)))
    for i in range(0, len(score_pts), block):
        signed = score_pts[i:i + block] @ normals.T + offsets  # (rows, H)
        inliers += (np.abs(signed) < config.plane_distance).sum(axis=0)
        if config.below_band > config.plane_distance:
            below += ((signed < -config.plane_distance) & (signed > -config.below_band)).sum(axis=0)
    return inliers, inliers - below


def ransac_iterations(inlier_ratio: float, confidence: float, sample_size: int = 3) -> float:
    """Hypotheses needed to draw one all-inlier sample with probability ``confidence``.

    The standard bound ``N = log(1 - p) / log(1 - w ** s)`` (Fischler and Bolles; Hartley and
    Zisserman, section 4.7) for inlier ratio ``w`` and samples of ``s`` points; ``inf`` when
    ``w`` is 0.
    """
    w_s = float(np.clip(inlier_ratio, 0.0, 1.0)) ** sample_size
    if w_s <= 0.0:
        return float("inf")
    if w_s >= 1.0:
        return 1.0
    return float(np.log1p(-confidence) / np.log1p(-w_s))


def _refine_plane(pts: np.ndarray, normal: np.ndarray, offset: float, config: ProposalConfig,
                  cos_tilt: float) -> tuple[np.ndarray, float]:
    """Robust least-squares re-fit of a plane hypothesis to the points (N, 3) around it.

    Iteratively reweighted least squares with Tukey's biweight of width ``1.5 plane_distance``:
    each point within that distance weighs ``(1 - (r / c)^2)^2`` by its residual ``r``, and the
    plane is the weighted centroid and the weighted covariance's smallest eigenvector. The
    window is wider than the RANSAC inlier band on purpose: a plain least-squares fit to the
    points within the band of a slightly tilted hypothesis keeps its tilt when the measured
    surface is thicker than the band (the band cuts a tilted slice out of a noisy floor, and the
    slice's best plane is that slice), while the biweight over a wider window pulls towards the
    densest layer, the surface's middle. Not much wider: the window also takes in the lowest
    centimetre of the objects' sides, which pulls the plane up and tilts it (docs/fusion.md has
    the measured trade: twice the band doubles that bias). Deterministic; stops when the plane moves less than
    0.01 deg and 0.1 mm, after 20 iterations, or when the fit would leave the tilt limit.
    """
    c = 1.5 * config.plane_distance
    for _ in range(20):
        r = pts @ normal + offset
        sel = np.abs(r) < c
        if sel.sum() < 3:
            break
        w = (1.0 - (r[sel] / c) ** 2) ** 2
        q = pts[sel]
        centroid = (w[:, None] * q).sum(axis=0) / w.sum()
        d = q - centroid
        cov = (w[:, None] * d).T @ d
        _, vecs = np.linalg.eigh(cov)
        cand = vecs[:, 0] * (1.0 if vecs[2, 0] >= 0 else -1.0)
        if cand[2] < cos_tilt:
            break
        cand_offset = -float(cand @ centroid)
        moved = abs(float(cand @ normal))
        done = moved > np.cos(np.radians(0.01)) and abs(cand_offset - offset) < 1e-4
        normal, offset = cand, cand_offset
        if done:
            break
    return normal, float(offset)


def fit_support_plane(points: np.ndarray, config: ProposalConfig, rng: np.random.Generator) -> SupportPlane | None:
    """RANSAC for the best-supported near-horizontal plane, refined robustly.

    Hypotheses whose normal is tilted more than ``max_plane_tilt_deg`` from +z are
    rejected before scoring, so walls and box sides cannot win. A hypothesis scores its
    inliers minus the points in the band ``(plane_distance, below_band)`` beneath it:
    what an object stands on has nothing just under it, so a plane cut at a tilt through
    the bottoms of objects, or through the top of flat clutter lying on a floor that
    shows little depth, loses to the level floor under them even when it has somewhat
    more inliers (on a clean table both scores are the inlier count).

    Hypotheses are drawn in rounds of ``plane_iterations`` until the standard bound
    (:func:`ransac_iterations`) for the best plane's inlier ratio so far and
    ``plane_confidence`` is met, or ``plane_max_iterations`` are drawn: a floor that is a
    small share of the cloud (a bin floor between objects) is still hit. Then the best
    ``plane_refine_top`` hypotheses, each a different plane, are re-fitted by
    :func:`_refine_plane` and scored again; the best refined one wins. Near-copies of one
    surface converge to the same plane, so the answer no longer depends on which noisy
    triple of the surface RANSAC happened to draw.
    """
    n = len(points)
    if n < 3:
        return None
    pts = points.astype(np.float64)
    # Score on a fixed random subset: the ranking of hypotheses is what matters.
    score_idx = rng.choice(n, size=min(n, 4000), replace=False)
    score_pts = pts[score_idx]
    cos_tilt = np.cos(np.radians(config.max_plane_tilt_deg))
    all_normals, all_offsets, all_scores = [], [], []
    drawn, best_inliers = 0, 0
    batch = max(1, config.plane_iterations)
    while True:
        tri = rng.integers(0, n, size=(batch, 3))
        drawn += batch
        a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
        normals = np.cross(b - a, c - a)
        norm = np.linalg.norm(normals, axis=1)
        good = norm > 1e-9
        normals[good] /= norm[good, None]
        normals *= np.where(normals[:, 2] < 0, -1.0, 1.0)[:, None]
        good &= normals[:, 2] >= cos_tilt
        if np.any(good):
            normals, a = normals[good], a[good]
            offsets = -np.einsum("ij,ij->i", normals, a)
            inl, score = _score_planes(score_pts, normals, offsets, config)
            all_normals.append(normals)
            all_offsets.append(offsets)
            all_scores.append(score)
            best_inliers = max(best_inliers, int(inl[np.argmax(score)]))
        need = ransac_iterations(best_inliers / len(score_pts), config.plane_confidence)
        if drawn >= min(need, config.plane_max_iterations):
            break
    if not all_normals:
        return None
    normals, offsets, scores = np.concatenate(all_normals), np.concatenate(all_offsets), np.concatenate(all_scores)
    # The best few distinct planes (a hypothesis within 2 deg and one inlier distance at the
    # score points' centroid of a better one is the same plane), refined and scored again.
    ref = score_pts.mean(axis=0)
    chosen: list[int] = []
    for i in np.argsort(-scores, kind="stable"):
        if len(chosen) >= config.plane_refine_top:
            break
        if all(normals[i] @ normals[j] < np.cos(np.radians(2.0))
               or abs((ref @ normals[i] + offsets[i]) - (ref @ normals[j] + offsets[j])) > config.plane_distance
               for j in chosen):
            chosen.append(int(i))
    # Refined on the score points (the ranking), the winner once more on the whole cloud.
    refined = [_refine_plane(score_pts, normals[i], float(offsets[i]), config, cos_tilt) for i in chosen]
    r_normals = np.array([r[0] for r in refined])
    r_offsets = np.array([r[1] for r in refined])
    _, r_scores = _score_planes(score_pts, r_normals, r_offsets, config)
    best = int(np.argmax(r_scores))
    normal, offset = _refine_plane(pts, r_normals[best], float(r_offsets[best]), config, cos_tilt)
    log.debug("support plane: %d hypotheses drawn (bound %.0f), %d refined, best score %d (raw best %d)",
              drawn, need, len(chosen), int(r_scores[best]), int(scores.max()))
    inliers = int((np.abs(pts @ normal + offset) < config.plane_distance).sum())
    return SupportPlane(normal=normal, offset=offset, num_inliers=inliers)


def cluster_points(points: np.ndarray, tolerance: float, min_points: int) -> np.ndarray:
    """Euclidean clustering: labels (N,) with -1 for clusters smaller than ``min_points``.

    Points are binned on a grid of cell ``tolerance`` and occupied cells joined with
    26-connectivity (two points in touching cells are at most ``2 * sqrt(3) * tolerance``
    apart, and points closer than ``tolerance`` always land in touching cells). A
    k-d tree graph (exact radius links) takes over past 64 million grid cells, where the
    dense grid this replaced stopped; the occupied-cell labelling itself has no such limit.
    """
    n = len(points)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    cell = np.floor((points - points.min(axis=0)) / tolerance).astype(np.int64)
    dims = cell.max(axis=0) + 1
    if np.prod(dims) <= 64_000_000:
        raw = cell_components(cell)
    else:
        raw = radius_components(points, tolerance)
    return _by_size(raw, min_points)


def _by_size(labels: np.ndarray, min_points: int = 1) -> np.ndarray:
    """``labels`` (N,) renumbered 0, 1, ... by decreasing size (ties in label order), for a
    stable, meaningful order; -1 and groups of fewer than ``min_points`` become -1."""
    ids, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
    keep = (ids >= 0) & (counts >= min_points)
    order = np.argsort(-counts[keep], kind="stable")
    new_id = np.full(len(ids), -1, dtype=np.int64)
    new_id[np.flatnonzero(keep)[order]] = np.arange(keep.sum())
    return new_id[inverse]


def oriented_box(points: np.ndarray, up: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented box of points (N, 3) -> ``(center (3,), axes (3, 3) columns, extent (3,))``.

    With ``up`` (the support normal) the box is gravity-aligned: the minimum-area
    rectangle of the points projected on the plane, and the height along ``up``.
    Without it, the principal axes. Axes form a right-handed frame, longest first
    (horizontal ones first when ``up`` is given).
    """
    pts = np.asarray(points, dtype=np.float64)
    if up is None:
        centroid = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centroid, full_matrices=False)
        axes = vt.T
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1
        local = (pts - centroid) @ axes
        lo, hi = local.min(axis=0), local.max(axis=0)
        return centroid + axes @ ((lo + hi) / 2), axes, hi - lo
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, np.cross(ref, up))
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    flat = np.stack([pts @ e1, pts @ e2], axis=1).astype(np.float32)
    if len(flat) >= 3:
        (cu, cv), (w, h), angle = cv2.minAreaRect(flat)
        th = np.radians(angle)
        d1 = np.array([np.cos(th), np.sin(th)])
        d2 = np.array([-np.sin(th), np.cos(th)])
        if h > w:
            d1, d2, w, h = d2, -d1, h, w
    else:
        d1, d2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    a1 = d1[0] * e1 + d1[1] * e2
    a2 = np.cross(up, a1)
    axes = np.stack([a1, a2, up], axis=1)
    local = pts @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    return axes @ ((lo + hi) / 2), axes, hi - lo


def _extend_to_plane(points: np.ndarray, center: np.ndarray, axes: np.ndarray, extent: np.ndarray,
                     plane: SupportPlane, config: ProposalConfig) -> tuple[np.ndarray, np.ndarray]:
    """An object standing on the plane reaches down to it, below the ``min_height`` cut."""
    bottom = plane.height(points).min()
    if bottom > config.min_height + config.cluster_tolerance:
        return center, extent  # floating (held, on a shelf we did not see): keep the measured box
    top = center @ axes[:, 2] + extent[2] / 2
    floor = -plane.offset  # the plane in the box's up coordinate (axes[:, 2] is the plane normal)
    new_extent = extent.copy()
    new_extent[2] = top - floor
    new_center = center + axes[:, 2] * ((top + floor) / 2 - center @ axes[:, 2])
    return new_center, new_extent


def _view_masks(objects: list[np.ndarray], view: CameraView, voxel: float, tol: float) -> list[ViewMask | None]:
    """Project each object's points into ``view``; keep the pixels the view's depth confirms.

    A point is visible if it is not behind the depth measured at its pixel (occlusion
    check). Pixels between the projected points (they are a voxel apart) take the depth
    of the nearest projected point within one voxel's footprint, and join the mask if
    the measured depth agrees with it.
    """
    H, W = view.height, view.width
    T_cam_base = invert(view.T_base_cam)
    depth = view.depth
    out: list[ViewMask | None] = []
    for pts in objects:
        cam = apply(T_cam_base, pts.astype(np.float64))
        u, v, inside = view.camera.project_to_pixels(cam)
        z = cam[:, 2]
        d = depth[v, u]
        visible = inside & ((d <= 0) | (z <= d + tol))
        if not np.any(visible):
            out.append(None)
            continue
        u, v, z = u[visible], v[visible], z[visible]
        radius = int(np.ceil(view.camera.fx * voxel / max(float(np.median(z)), 1e-3))) + 1
        # Work in the object's window only: the distance transform is per pixel.
        u0, v0 = max(int(u.min()) - radius, 0), max(int(v.min()) - radius, 0)
        u1, v1 = min(int(u.max()) + radius, W - 1), min(int(v.max()) + radius, H - 1)
        h, w = v1 - v0 + 1, u1 - u0 + 1
        zsplat = np.full((h, w), np.inf, dtype=np.float32)
        np.minimum.at(zsplat, (v - v0, u - u0), z.astype(np.float32))
        seeds = np.isfinite(zsplat)
        dist, lab = cv2.distanceTransformWithLabels((~seeds).astype(np.uint8), cv2.DIST_L2, 5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
        # Labels number the seed pixels in row-major order, starting at 1.
        seed_z = zsplat[seeds]
        znear = seed_z[np.clip(lab - 1, 0, len(seed_z) - 1)]
        win = depth[v0:v1 + 1, u0:u1 + 1]
        local = (dist <= radius) & (win > 0) & (np.abs(win - znear) < tol)
        num = int(local.sum())
        if num == 0:
            out.append(None)
            continue
        mask = np.zeros((H, W), dtype=bool)
        mask[v0:v1 + 1, u0:u1 + 1] = local
        rows = np.flatnonzero(local.any(axis=1))
        cols = np.flatnonzero(local.any(axis=0))
        mask.setflags(write=False)
        out.append(ViewMask(mask=mask, bbox=(u0 + int(cols[0]), v0 + int(rows[0]), u0 + int(cols[-1]),
                                             v0 + int(rows[-1])), num_pixels=num))
    return out


def _split(cloud: SceneCloud, idx: np.ndarray, sub: np.ndarray, obs: Observation, plane: SupportPlane | None,
           config: ProposalConfig) -> np.ndarray:
    """Split the clusters ``sub`` of points ``idx`` along image regions; renumber by decreasing size."""
    split = split_clusters(cloud.points[idx], cloud.view_ids[idx], cloud.pixels[idx], sub, obs,
                           None if plane is None else plane.normal, 0.0 if plane is None else plane.offset,
                           config.min_height, cloud.voxel_size, config.min_points, config.segmentation)
    return _by_size(split, config.min_points)


def _mask_labels(cloud: SceneCloud, idx: np.ndarray, sub: np.ndarray, obs: Observation,
                 config: ProposalConfig) -> np.ndarray:
    """Relabel the points ``idx`` (cluster labels ``sub``) so that each named view mask is one object.

    A point belongs to a mask when it projects into the mask in a view that has it and that
    view's depth confirms it there (within ``mask_depth_tolerance``: the point is the surface
    the pixel saw, not one hidden behind it), and more of the views with that mask see it
    inside the mask than outside. A point in several masks goes to the one most views agree
    on. Each mask's points are clustered again and keep their pieces of at least
    ``min_points`` (an occluder may cut a mask in two); what is left of the clusters they were
    taken from is clustered again too (a mask can cut a merged blob apart). Renumbered by
    decreasing size.
    """
    names = sorted({k for v in obs.views for k in (v.masks or {})})
    pts = cloud.points[idx].astype(np.float64)
    votes = np.zeros((len(idx), len(names)), dtype=np.int32)
    for view in obs.views:
        if not view.masks:
            continue
        cam = apply(invert(view.T_base_cam), pts)
        u, v, inside = view.camera.project_to_pixels(cam)
        d = view.depth[v, u]
        seen = inside & (d > 0) & (np.abs(cam[:, 2] - d) < config.mask_depth_tolerance)
        for k, name in enumerate(names):
            m = view.masks.get(name)
            if m is not None:
                # For, and against: a view with this mask that sees the point outside it (a
                # mask's border pixels catch the wall behind the object in one view, never in all).
                votes[:, k] += np.where(seen & m[v, u], 1, np.where(seen, -1, 0)).astype(np.int32)
    owner = np.where(votes.max(axis=1) > 0, votes.argmax(axis=1), -1)
    out = np.full(len(idx), -1, dtype=np.int64)
    next_id = 0
    for k, name in enumerate(names):
        sel = np.flatnonzero(owner == k)
        pieces = cluster_points(pts[sel], config.cluster_tolerance, config.min_points) if len(sel) else sel
        if len(sel) and pieces.max() >= 0:
            # All the mask's pieces are one object: the user said so.
            out[sel[pieces >= 0]] = next_id
            next_id += 1
        else:
            log.warning("mask %r: fewer than %d points of the cloud lie in it", name, config.min_points)
    rest = np.flatnonzero((owner < 0) & (sub >= 0))
    touched = np.unique(sub[owner >= 0])
    for c in np.unique(sub[rest]):
        sel = rest[sub[rest] == c]
        if c in touched:
            pieces = cluster_points(pts[sel], config.cluster_tolerance, config.min_points)
            for q in range(int(pieces.max()) + 1 if len(pieces) else 0):
                out[sel[pieces == q]] = next_id
                next_id += 1
        else:
            out[sel] = next_id
            next_id += 1
    out = _by_size(out)
    log.info("view masks %s: %d proposals after making each mask one object", names,
             int(out.max()) + 1 if len(out) else 0)
    return out


def propose_objects(
    cloud: SceneCloud,
    obs: Observation,
    config: ProposalConfig = ProposalConfig(),
    *,
    rng: np.random.Generator | None = None,
) -> SceneProposals:
    """Find the support plane and the objects on it.

    Args:
        cloud: The fused scene.
        obs: The observation the cloud came from (for the per-view masks).
        config: Options.
        rng: Randomness of RANSAC (default: ``numpy.random.default_rng(0)``).

    Returns:
        Proposals numbered by decreasing point count.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    plane = fit_support_plane(cloud.points, config, rng)
    if plane is None:
        log.warning("no support plane within %.0f deg of horizontal; clustering the whole cloud",
                    config.max_plane_tilt_deg)
        above = np.ones(len(cloud), dtype=bool)
    else:
        above = plane.height(cloud.points) > config.min_height
        log.info("support plane: %d inliers, tilt %.1f deg", plane.num_inliers, plane.tilt_deg)
    # Static background (from background depth images) can support objects but is never one.
    idx_above = np.flatnonzero(above & ~cloud.background)
    sub = cluster_points(cloud.points[idx_above], config.cluster_tolerance, config.min_points)
    if config.split == "regions" and len(sub) and sub.max() >= 0:
        sub = _split(cloud, idx_above, sub, obs, plane, config)
    if config.masks and any(v.masks for v in obs.views):
        sub = _mask_labels(cloud, idx_above, sub, obs, config)
    labels = np.full(len(cloud), -1, dtype=np.int64)
    labels[idx_above] = sub
    num = int(sub.max()) + 1 if len(sub) else 0
    members = [np.flatnonzero(labels == k) for k in range(num)]
    member_points = [cloud.points[m] for m in members]
    per_view = [_view_masks(member_points, v, cloud.voxel_size, config.mask_depth_tolerance) for v in obs.views]
    objects = []
    for k, (m, pts) in enumerate(zip(members, member_points)):
        center, axes, extent = oriented_box(pts, None if plane is None else plane.normal)
        if plane is not None:
            center, extent = _extend_to_plane(pts, center, axes, extent, plane, config)
        objects.append(ObjectProposal(id=k, indices=m, points=pts, center=center, axes=axes, extent=extent,
                                      views=tuple(pv[k] for pv in per_view)))
    log.info("%d object proposals", len(objects))
    return SceneProposals(plane=plane, objects=tuple(objects), labels=labels)
