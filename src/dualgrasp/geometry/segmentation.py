"""Split Euclidean clusters of touching objects along image regions.

Two objects that touch are one Euclidean cluster: no gap of ``cluster_tolerance``
separates them. Their boundary is still visible in each view as a depth jump, a concave
crease between two surfaces, or a colour change. This module finds those boundaries per
view, cuts each view into regions, merges regions of different views that cover the same
3-D points, and splits the clusters along the merged regions.

Steps (see docs/fusion.md, "Separating touching objects"):

1. **Per view edge map**, on the organised depth image (small holes filled) of the pixels
   above the support plane: depth jumps larger than ``depth_jump * depth`` between
   neighbours; concave creases (per-pixel normals ``normal_step`` pixels apart differing by
   more than ``normal_angle_deg`` and folding towards each other: a box against a wall, a
   book leaning on a box; the convex edges of one box are not cut); colour edges (Lab
   gradient of the smoothed image above ``color_gradient``).
2. **Regions**: 4-connected components of the non-edge pixels; regions smaller than
   ``min_region`` of the image are dropped (their points join a neighbour in step 4). A
   region enclosed by a single other region behind colour edges only (a print or a label on
   a box) joins it.
3. **Across views**: every clustered point is projected into every view (kept where the
   measured depth agrees) and reads its region there. Regions (a, r) and (b, s) are one
   segment when the points both views see that carry r mostly carry s, or the other way
   round (share >= ``overlap``; greedy, strongest first; two regions one view separated are
   never joined through another view). A region that covers two regions of another view
   (each a quarter of its points or more) merged what that view separated: it joins nothing,
   and its points use their region in another view.
4. **Split**: each point takes its own view's segment (else another view's); inside each
   Euclidean cluster, points without one take the segment of their nearest labelled point,
   and segments under ``min_points`` points are absorbed the same way. Touching segments that
   no view sees together (two halves of a round object, each seen by one camera) are joined.
   A segment lying inside a larger one's footprint on the plane and not above its top (a mug's
   inside, cut from its outside by the rim) joins it. A segment that neither stands on the
   plane nor rests on another (a handle, a drill's body over its grip) joins the one it
   touches most (:func:`_merge_held`); a segment whose lowest points look like a foot but under
   which cameras saw free space (:func:`_foot_seen_free`: noisy depth reads a handle's lower edge
   low) hangs too.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from dualgrasp.geometry.pointcloud import radius_components
from dualgrasp.scene import CameraView, Observation

__all__ = ["SegmentationConfig", "view_regions", "split_clusters"]


@dataclass(frozen=True)
class SegmentationConfig:
    """Options of the region split (``ProposalConfig(split="regions")``).

    Attributes:
        depth_jump: Neighbouring pixels more than this fraction of their depth apart are
            on different surfaces (0.02: 1 cm at 0.5 m).
        normal_angle_deg: Minimum angle of a concave crease between per-pixel normals.
        normal_step: Pixel offset of the differences behind the normals, and between the
            two normals compared.
        color_gradient: Lab colour gradient (CIE76 units per pixel, after a Gaussian of
            sigma 1.5 px) above which a pixel is a colour edge; 0 disables colour edges.
        min_region: Regions smaller than this fraction of the image are not regions.
        overlap: Two regions of different views are one segment when this share of the
            points of one of them (among the points both views see) carries the other.
        fold_angle_deg: A region made of two planes meeting at a concave fold of at least
            this angle (too shallow for the per-pixel creases: a book leaning on a wall) is
            cut in two; 0 disables.
        fold_share: Each of the two planes must hold this share of the region's pixels
            (and at least twice ``min_region``), and both together ``1 - fold_share`` of them
            (else: a curved surface, or clutter).
        chroma_apart: Two touching segments whose median colours differ by more than this in
            chroma (the CIE a*b* plane, CIE76 units, lightness left out: the sides of one object
            under different light differ mostly in lightness) are different objects even where
            no view sees both (step 5's "no view tells them apart" join); 0 disables.
    """

    depth_jump: float = 0.02
    normal_angle_deg: float = 25.0
    normal_step: int = 3
    color_gradient: float = 6.0
    min_region: float = 0.002
    overlap: float = 0.3
    fold_angle_deg: float = 10.0
    fold_share: float = 0.1
    chroma_apart: float = 15.0


def _camera_xyz(depth: np.ndarray, view: CameraView, u0: int = 0, v0: int = 0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame x, y, z images (float32) of a depth image whose top-left pixel is ``(u0, v0)``."""
    cam = view.camera
    h, w = depth.shape
    u = (np.arange(u0, u0 + w, dtype=np.float32) - np.float32(cam.cx)) / np.float32(cam.fx)
    v = (np.arange(v0, v0 + h, dtype=np.float32) - np.float32(cam.cy)) / np.float32(cam.fy)
    z = depth.astype(np.float32)
    return u[None, :] * z, v[:, None] * z, z


def _filled_depth(depth: np.ndarray) -> np.ndarray:
    """Depth with small holes filled by the mean of the valid pixels of their 5x5 neighbourhood
    (at least 4 of them). Registered depth of a lower-resolution sensor (the APC 2016 F200
    frames) has a grid of holes that would otherwise cut every surface into dots."""
    valid = (depth > 0).astype(np.float32)
    d = np.where(depth > 0, depth, 0).astype(np.float32)
    cnt = cv2.boxFilter(valid, -1, (5, 5), normalize=False)
    tot = cv2.boxFilter(d, -1, (5, 5), normalize=False)
    return np.where(depth > 0, d, np.where(cnt >= 4, tot / np.maximum(cnt, 1), 0)).astype(np.float32)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _edges(view: CameraView, depth: np.ndarray, valid: np.ndarray, config: SegmentationConfig,
           u0: int = 0, v0: int = 0, color: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Edge maps of a window of one view (top-left ``(u0, v0)``): ``(geometric, colour)``,
    (h, w) bool each; geometric = depth jumps and concave creases. ``depth``, ``valid`` and
    ``color`` are the window's."""
    depth = np.where(valid, depth, 0).astype(np.float32)
    # Depth jumps: the 3x3 spread of valid depth against the pixel's depth.
    big = np.float32(1e6)
    k3 = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(depth, k3)
    lo = cv2.erode(np.where(valid, depth, big).astype(np.float32), k3)
    jump = np.float32(config.depth_jump) * depth
    edges = valid & ((hi - depth > jump) | (depth - lo > jump))

    # Per-pixel normals of the smoothed organised cloud (validity-normalised 5x5 box filter).
    s = max(1, int(config.normal_step))
    wgt = cv2.boxFilter(valid.astype(np.float32), -1, (5, 5), normalize=False)
    inv = 1.0 / np.maximum(wgt, 1e-6)
    P = [cv2.boxFilter(c, -1, (5, 5), normalize=False) * inv for c in _camera_xyz(depth, view, u0, v0)]
    du = [np.zeros_like(c) for c in P]
    dv = [np.zeros_like(c) for c in P]
    for c, a, b in zip(P, du, dv):
        a[:, s:-s] = c[:, 2 * s:] - c[:, :-2 * s]
        b[s:-s] = c[2 * s:] - c[:-2 * s]
    n = [dv[1] * du[2] - dv[2] * du[1], dv[2] * du[0] - dv[0] * du[2], dv[0] * du[1] - dv[1] * du[0]]
    norm = np.sqrt(_dot(n, n))
    ok = valid & (wgt >= 12) & (norm > 1e-12)
    scale = np.where(_dot(n, P) > 0, -1.0, 1.0).astype(np.float32) / np.maximum(norm, 1e-12)  # towards the camera
    n = [c * scale for c in n]
    cos_thr = np.float32(np.cos(np.radians(config.normal_angle_deg)))
    crease = np.zeros_like(valid)
    for axis in (0, 1):
        sl_a = (slice(None), slice(None, -s)) if axis == 1 else (slice(None, -s), slice(None))
        sl_b = (slice(None), slice(s, None)) if axis == 1 else (slice(s, None), slice(None))
        n1, n2 = [c[sl_a] for c in n], [c[sl_b] for c in n]
        dp = [c[sl_b] - c[sl_a] for c in P]
        dot = _dot(n1, n2)
        # (n2 - n1) . (p2 - p1) < 0: the two surfaces fold towards each other (concave).
        fold = _dot([b - a for a, b in zip(n1, n2)], dp)
        c = ok[sl_a] & ok[sl_b] & (dot < cos_thr) & (fold < 0)
        crease[sl_a] |= c  # both ends: the crease lies between them
        crease[sl_b] |= c
    edges |= crease & valid

    color_edges = np.zeros_like(valid)
    if config.color_gradient > 0:
        rgb = cv2.GaussianBlur(view.color if color is None else color, (0, 0), 1.5)
        lab = cv2.cvtColor(rgb.astype(np.float32) * np.float32(1 / 255.0), cv2.COLOR_RGB2Lab)
        gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
        grad = np.sqrt((gx * gx + gy * gy).sum(axis=2)) * np.float32(1 / 8.0)
        color_edges = valid & (grad > config.color_gradient)
    return edges, color_edges


def view_regions(view: CameraView, depth: np.ndarray, valid: np.ndarray,
                 config: SegmentationConfig = SegmentationConfig()) -> np.ndarray:
    """(H, W) int32 region labels of one view (0, 1, ...; -1 for edges, small regions, invalid).

    Args:
        view: The view (its colour and intrinsics).
        depth: (H, W) depth to segment (the view's, holes filled: :func:`_filled_depth`).
        valid: (H, W) bool, the pixels to segment (above the support plane).
        config: Options.
    """
    out = np.full(valid.shape, -1, dtype=np.int32)
    rows, cols = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    if len(rows) == 0:
        return out
    m = 8  # margin for the filters
    v0, v1 = max(int(rows[0]) - m, 0), min(int(rows[-1]) + m + 1, valid.shape[0])
    u0, u1 = max(int(cols[0]) - m, 0), min(int(cols[-1]) + m + 1, valid.shape[1])
    win_valid = valid[v0:v1, u0:u1]
    geom, col = _edges(view, depth[v0:v1, u0:u1], win_valid, config, u0, v0, view.color[v0:v1, u0:u1])
    inner = (win_valid & ~geom & ~col).astype(np.uint8)
    num, lab, stats, _ = cv2.connectedComponentsWithStats(inner, connectivity=4, ltype=cv2.CV_32S)
    min_px = max(1, int(config.min_region * view.width * view.height))
    keep = stats[:, cv2.CC_STAT_AREA] >= min_px
    keep[0] = False  # background of connectedComponents
    new = np.arange(num, dtype=np.int32)
    new[~keep] = -1
    _merge_enclosed(lab, new, stats, keep, win_valid, geom)
    lab = np.where(new[lab] >= 0, new[lab], 0).astype(np.int32)  # 0: no region
    if config.fold_angle_deg > 0:
        _split_folds(lab, _camera_xyz(depth[v0:v1, u0:u1], view, u0, v0), min_px, config)
    ids = np.unique(lab[lab > 0])
    compact = np.full(int(lab.max()) + 1, -1, dtype=np.int32)
    compact[ids] = np.arange(len(ids), dtype=np.int32)
    out[v0:v1, u0:u1] = compact[lab]
    return out


def _plane_ransac(P: np.ndarray, band: float, rng: np.random.Generator, iterations: int = 64
                  ) -> tuple[np.ndarray, float, np.ndarray]:
    """Best plane ``(unit normal, offset, inlier mask)`` of points (N, 3) by RANSAC, refit on its inliers."""
    tri = rng.integers(0, len(P), size=(iterations, 3))
    n = np.cross(P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n, a = n[ok] / norm[ok, None], P[tri[ok, 0]]
    d = -np.einsum("ij,ij->i", n, a)
    k = int(np.argmax((np.abs(P @ n.T + d) < band).sum(axis=0)))
    normal, offset = n[k], d[k]
    inl = np.abs(P @ normal + offset) < band
    if inl.sum() >= 3:
        c = P[inl].mean(axis=0)
        normal = np.linalg.svd(P[inl] - c, full_matrices=False)[2][2]
        offset = -float(normal @ c)
        inl = np.abs(P @ normal + offset) < band
    return normal, float(offset), inl


def _split_folds(lab: np.ndarray, xyz: tuple[np.ndarray, np.ndarray, np.ndarray], min_px: int,
                 config: SegmentationConfig) -> None:
    """Cut regions made of two planes meeting at a shallow concave fold, in place.

    The per-pixel crease test needs a large angle (its short-baseline normals are noisy); a
    book leaning on a wall, or a box pushed against another at a slant, meets it at 10-20 deg.
    Fitted to a whole region, two planes show such a fold without the noise: when one plane
    explains most of a region but a second one explains the rest (together all but
    ``fold_share`` of its pixels, each at least that share and twice ``min_px``), their normals (towards the camera) differ by at least
    ``fold_angle_deg`` and they fold towards each other (``(n2 - n1) . (c2 - c1) < 0``, the
    crease test at the scale of the two planes), the region's pixels go to the nearer plane.
    The convex edges of one box fold the other way and stay; a curved surface fits no two
    planes this well. ``lab``: (h, w) int32 region ids, 0 for none; new regions get new ids.
    """
    rng = np.random.default_rng(0)  # per-region RANSAC; fixed so that a view's regions are deterministic
    x, y, z = xyz
    num = int(lab.max()) + 1
    cos_max = np.cos(np.radians(config.fold_angle_deg))
    sizes = np.bincount(lab.ravel(), minlength=num)
    for r in np.flatnonzero(sizes >= 4 * min_px):  # only regions large enough to hold two
        if r == 0:
            continue
        vv, uu = np.nonzero(lab == r)
        P = np.stack([x[vv, uu], y[vv, uu], z[vv, uu]], axis=1).astype(np.float64)
        sub = P if len(P) <= 3000 else P[rng.choice(len(P), 3000, replace=False)]
        band = max(0.004, 0.01 * float(np.median(sub[:, 2])))  # about the sensor's noise: 5 mm at 0.5 m
        n1, _, in1 = _plane_ransac(sub, band, rng)
        if in1.mean() > 1 - config.fold_share or (~in1).sum() < 3:
            continue  # one plane
        n2, _, in2 = _plane_ransac(sub[~in1], band, rng)
        share2 = in2.sum() / len(sub)
        if (share2 < config.fold_share or share2 * len(P) < 2 * min_px
                or in1.mean() + share2 < 1 - config.fold_share):
            continue
        n1 = n1 if n1 @ sub[in1].mean(axis=0) < 0 else -n1  # towards the camera (at the origin)
        rest = sub[~in1][in2]
        n2 = n2 if n2 @ rest.mean(axis=0) < 0 else -n2
        if abs(float(n1 @ n2)) > cos_max or float((n2 - n1) @ (rest.mean(axis=0) - sub[in1].mean(axis=0))) >= 0:
            continue  # too flat a fold, or convex
        # Offsets from the inlier centroids: the normals may have been flipped.
        o1, o2 = -float(n1 @ sub[in1].mean(axis=0)), -float(n2 @ rest.mean(axis=0))
        second = np.abs(P @ n2 + o2) < np.abs(P @ n1 + o1)
        lab[vv[second], uu[second]] = num
        num += 1

def _project(points: np.ndarray, view: CameraView) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixels ``(u, v)`` (N,), camera depth ``z`` (N,) and ``ok`` (N,): in front and in the image."""
    T = np.linalg.inv(view.T_base_cam)
    p = points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    cam = view.camera
    z = p[:, 2]
    ok = z > 1e-6
    zs = np.where(ok, z, 1.0)
    u = np.rint(cam.fx * p[:, 0] / zs + cam.cx).astype(np.int64)
    v = np.rint(cam.fy * p[:, 1] / zs + cam.cy).astype(np.int64)
    ok &= (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    return u, v, z, ok


def _lookup(points: np.ndarray, view: CameraView, depth: np.ndarray, reg: np.ndarray, tol: float) -> np.ndarray:
    """Region (N,) of base-frame points in ``view``: -1 on an unlabelled pixel, -2 where the view does
    not see the point (outside the image, or the measured depth there differs by more than ``tol``)."""
    u, v, z, ok = _project(points, view)
    out = np.full(len(points), -2, dtype=np.int64)
    i = np.flatnonzero(ok)
    d = depth[v[i], u[i]]
    i = i[(d > 0) & (np.abs(d - z[i]) < tol)]
    out[i] = reg[v[i], u[i]]
    return out


def _seen_free(points: np.ndarray, views, depths: list[np.ndarray], tol: float) -> np.ndarray:
    """(N,) bool: some view's ray passes through the point and ends more than ``tol`` beyond it."""
    free = np.zeros(len(points), dtype=bool)
    for view, depth in zip(views, depths):
        u, v, z, ok = _project(points, view)
        i = np.flatnonzero(ok)
        d = depth[v[i], u[i]]
        free[i[(d > 0) & (d > z[i] + tol)]] = True
    return free


def _merge_views(seen: np.ndarray, groups: _Groups, counts: list[int], config: SegmentationConfig) -> np.ndarray:
    """Join regions of different views that cover the same points (in ``groups``).

    ``seen`` (V, N): per view, each point's region there (-1 unlabelled, -2 not seen). Regions
    (a, r) and (b, s) are one segment when the points labelled s in b are at least ``overlap``
    of the points of either that view b sees. A region that covers two regions of another view
    (each a quarter or more of its points seen there) merged what that view separated: it is
    returned as ambiguous (bool per node) and takes part in no join.
    """
    V = len(counts)
    num_nodes = int(groups.offsets[-1])
    ambiguous = np.zeros(num_nodes, dtype=bool)
    cand = []
    for a in range(V):
        for b in range(V):
            if a == b or counts[a] == 0 or counts[b] == 0:
                continue
            both = (seen[a] >= 0) & (seen[b] >= -1)  # labelled in a, seen (labelled or not) in b
            ra, rb = seen[a, both], seen[b, both]
            vis = np.bincount(ra, minlength=counts[a])  # points of each region of a seen by b
            lab = rb >= 0
            if not lab.any():
                continue
            keys, co = np.unique(ra[lab] * counts[b] + rb[lab], return_counts=True)
            r, s_ = keys // counts[b], keys % counts[b]
            strong = (co >= 20) & (co >= 0.25 * vis[r])
            many = np.bincount(r[strong], minlength=counts[a]) >= 2
            ambiguous[groups.offsets[a] + np.flatnonzero(many)] = True
            if a < b:
                # The same pairs from b's side, for the symmetric share.
                both2 = (seen[b] >= 0) & (seen[a] >= -1)
                vis_b = np.bincount(seen[b, both2], minlength=counts[b])
                frac = np.maximum(co / np.maximum(vis[r], 1), co / np.maximum(vis_b[s_], 1))
                for f, x, y in zip(frac.tolist(), (groups.offsets[a] + r).tolist(), (groups.offsets[b] + s_).tolist()):
                    if f >= config.overlap:
                        cand.append((f, x, y))
    for f, x, y in sorted(cand, reverse=True):
        if not (ambiguous[x] or ambiguous[y]):
            groups.join(x, y)
    return ambiguous


def _plane_grid(points: np.ndarray, up: np.ndarray, cell: float) -> tuple[np.ndarray, tuple[int, int]]:
    """(N, 2) int32 cells of ``points`` on the plane with normal ``up`` (``cell`` wide, from the
    lowest corner), and the (rows, cols) shape of the grid holding them."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    flat = np.stack([points @ e1, points @ e2], axis=1)
    cells = np.floor((flat - flat.min(axis=0)) / cell).astype(np.int32)
    return cells, (int(cells[:, 1].max()) + 1, int(cells[:, 0].max()) + 1)


def _footprint(cells: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The filled convex hull of plane ``cells`` (a (rows, cols) uint8 mask), and the hull."""
    hull = cv2.convexHull(cells.astype(np.int32))
    foot = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(foot, hull, 1)
    return foot, hull


#: An object lying flat reaches at most this high above the plane (a fork, a spatula, a sheet):
#: the region pass, which starts at the proposals' ``min_height``, sees little of it.
FLAT_HEIGHT = 0.03


def _regionless(points: np.ndarray, seg: np.ndarray, tol: float, min_points: int,
                heights: np.ndarray | None) -> tuple[np.ndarray, set[int]]:
    """Give the points of a cluster that no view's region holds (``seg`` -1) a segment.

    Most are edge pixels on an object's outline, or a small part whose regions were too small to
    keep (a bottle's neck), next to its own region's points: they join the nearest segment. But an
    object lying flat (a fork, a sheet, a lid) is too low for the region pass and its few pixels
    are mostly edges: none of it is in a region, and joining it to its neighbour merges two
    objects. So the unassigned points farther than ``1.5 tol`` from every region's points,
    connected within ``tol``, at least ``min_points`` of them and lying flat (95 % of them within
    :data:`FLAT_HEIGHT` of the plane, ``heights``; None: no plane, no such segment), become a
    segment of their own; the others then join the nearest segment, these new ones included.

    Returns:
        ``(seg, new)``: every point's segment, and the ids of the new segments (no view's regions
        tell them apart from their neighbours, so :func:`_merge_unseparated` must not join them).
    """
    seg = seg.copy()
    free = seg < 0
    if not free.any():
        return seg, set()
    if free.all():
        return np.zeros_like(seg), set()
    d, _ = cKDTree(points[~free]).query(points[free])
    far = np.flatnonzero(free)[d > 1.5 * tol]
    new: set[int] = set()
    if len(far) >= min_points and heights is not None:
        comp = radius_components(points[far], tol)
        next_id = int(seg.max()) + 1
        for c, n in zip(*np.unique(comp, return_counts=True)):
            if n >= min_points and np.percentile(heights[far[comp == c]], 95) <= FLAT_HEIGHT:
                seg[far[comp == c]] = next_id
                new.add(next_id)
                next_id += 1
    rest = seg < 0
    if rest.any():
        _, j = cKDTree(points[~rest]).query(points[rest])
        seg[rest] = seg[~rest][j]
    return seg, new


def _merge_unseparated(points: np.ndarray, seg: np.ndarray, seen: np.ndarray, contact: float,
                       region_share: float = 0.2, seen_share: float = 0.5, keep: set[int] = frozenset(),
                       chroma: np.ndarray | None = None, chroma_apart: float = 0.0) -> np.ndarray:
    """Join touching segments of a cluster that no view tells apart.

    When two views' regions of one object are not matched (a round object seen from opposite
    sides shares few points between them), each view's points keep their own region and the
    object comes out in two pieces, each seen well by one view only (the other sees the rim of
    its silhouette, mostly edge pixels). A view tells two segments apart when

    - at least ``region_share`` of the points of each lie in regions there (not on edge
      pixels), and their most common regions differ; or
    - it sees at least ``seen_share`` of the points of each, and the region most of one's
      points lie in holds none of the other's (that one is all edges, or a region too small
      to keep: a textured object beside a plain one).

    Two segments within ``contact`` of each other that no view tells apart are joined; the
    segments in ``keep`` (set apart by :func:`_regionless`, where no region speaks) never are,
    nor two whose median ``chroma`` differs by more than ``chroma_apart`` (when that is > 0):
    two objects each seen by one camera only (a bottle in front of a drill's grip, a can
    beside it) look like the two halves of one object to the region test, but the halves of one
    object have one colour.

    Args:
        points: (M, 3) points of one cluster; seg: (M,) their segments.
        seen: (V, M) region of each point in each view (-1: an edge pixel, -2: not seen).
        chroma: (M, 2) CIE a*, b* of each point's pixel in its own view, or None.
    """
    ids = np.unique(seg)
    if len(ids) < 2:
        return seg
    labels = [seen[:, seg == k] for k in ids]

    def main(lab: np.ndarray) -> int:
        r = lab[lab >= 0]
        if not len(r):
            return -1
        vals, n = np.unique(r, return_counts=True)
        return int(vals[np.argmax(n)])

    medians = None if chroma is None or chroma_apart <= 0 else [np.median(chroma[seg == k], axis=0) for k in ids]

    def apart(i: int, j: int) -> bool:
        if medians is not None and float(np.linalg.norm(medians[i] - medians[j])) > chroma_apart:
            return True
        for v in range(seen.shape[0]):
            a, b = labels[i][v], labels[j][v]
            ma, mb = main(a), main(b)
            if (a >= 0).mean() >= region_share and (b >= 0).mean() >= region_share and ma != mb:
                return True
            if (a >= -1).mean() >= seen_share and (b >= -1).mean() >= seen_share and (
                    (ma >= 0 and not np.any(b == ma)) or (mb >= 0 and not np.any(a == mb))):
                return True
        return False

    trees = [cKDTree(points[seg == k]) for k in ids]
    join = np.eye(len(ids), dtype=bool)
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            if ids[i] not in keep and ids[j] not in keep and not apart(i, j):
                d, _ = trees[i].query(points[seg == ids[j]], distance_upper_bound=contact)
                join[i, j] = np.isfinite(d).any()
    _, comp = connected_components(join, directed=False)
    # Each joined group keeps the smallest of its segment ids.
    first = np.full(comp.max() + 1, ids.max() + 1)
    np.minimum.at(first, comp, ids)
    return first[comp][np.searchsorted(ids, seg)]


def _merge_inner(points: np.ndarray, seg: np.ndarray, normal: np.ndarray | None, cell: float,
                 inside: float = 0.8, rise: float = 0.01) -> np.ndarray:
    """Merge segments that lie inside another one of the same cluster, seen from above.

    A mug's or a bowl's inside is cut from its outside by the rim (a depth jump, a crease),
    but in a top view it lies within the outside's footprint and below its top. A segment
    with ``inside`` of its points within the footprint (convex hull on the plane) of a larger
    one (larger footprints first), and whose top rises less than ``rise`` above that one's,
    joins it; an object standing on another one rises above it and stays apart.
    """
    ids, cnt = np.unique(seg, return_counts=True)
    if len(ids) < 2:
        return seg
    up = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, dtype=np.float64)
    p = points.astype(np.float64)
    height = p @ up
    cells, shape = _plane_grid(p, up, cell)
    seg = seg.copy()
    # Larger footprint first (not more points: a tray's flat inside outnumbers its rim).
    area = [cv2.contourArea(cv2.convexHull(cells[seg == k].astype(np.int32))) if c >= 3 else 0.0
            for k, c in zip(ids, cnt)]
    order = ids[np.lexsort((-cnt, -np.asarray(area)))]
    for i, big in enumerate(order):
        mb = seg == big
        if mb.sum() < 3:
            continue
        foot = cv2.erode(_footprint(cells[mb], shape)[0], np.ones((3, 3), np.uint8))
        top = np.percentile(height[mb], 98)
        for small in order[i + 1:]:
            ms = seg == small
            if not ms.any():
                continue
            share = foot[cells[ms, 1], cells[ms, 0]].mean()
            if share >= inside and np.percentile(height[ms], 98) <= top + rise:
                seg[ms] = big
    return seg


def _foot_seen_free(points: np.ndarray, height: np.ndarray, cells: np.ndarray, up: np.ndarray, free,
                    foot: float, margin: float, share: float = 0.5, min_cells: int = 3) -> bool:
    """Whether cameras saw free space under most of the plane cells where a segment reaches
    down to within ``foot`` of the plane (its apparent foot).

    What stands on the table hides the table under its foot from every camera: the space
    below its lowest points is the object itself. Under a part that hangs (a tray's handle,
    read low by noisy depth at its lower edge: flying pixels between it and the table behind)
    a camera's ray passes through and ends on the table beyond. Per plane cell, the test point
    is halfway between the plane and the cell's lowest point; the cell is free when some view's
    ray passes it and ends more than ``margin`` (above the depth noise) beyond it. The answer
    is a share of cells (more than ``share`` of them, at least ``min_cells``), not one pixel:
    the grazing side of a standing object and single noisy pixels read free too.

    Args:
        points: (M, 3) the segment's points; height: (M,) above the plane; cells: (M, 2) their
            plane cells; up: (3,) the plane normal.
        free: ``free(q (K, 3), margin) -> (K,) bool``, seen free (:func:`_seen_free`).
    """
    key = cells[:, 1].astype(np.int64) * (int(cells[:, 0].max()) + 1) + cells[:, 0]
    order = np.lexsort((height, key))
    lowest = order[np.r_[True, key[order][1:] != key[order][:-1]]]  # each cell's lowest point
    low = lowest[height[lowest] <= foot]
    if len(low) < min_cells:
        return False
    q = points[low] - 0.5 * height[low, None] * up
    return bool(free(q, margin).mean() > share)


def _merge_held(points: np.ndarray, seg: np.ndarray, normal: np.ndarray, offset: float, cell: float,
                min_height: float, *, workspace=None, free=None, part: float = 0.25, reach: float = 0.01,
                rest: float = 0.85, cap: float = 0.35, contact: float = 0.01, noise: float = 0.005,
                chroma: np.ndarray | None = None, chroma_apart: float = 0.0) -> np.ndarray:
    """Join each segment that nothing supports to the segment of its cluster it touches most.

    A thing on a table stands on the table or lies on another thing; a part that does neither
    hangs on the object it belongs to: a mug's or a pot's handle, a tray's handles, a drill's
    body over its grip. A segment whose lowest points (2nd percentile) are more than ``reach``
    above ``min_height`` over the plane, or whose apparent foot (its plane cells reaching lower
    than that) has free space seen under most of it (:func:`_foot_seen_free`, rays ending more
    than ``noise`` beyond the test points: noisy depth reads a hanging handle's lower edge low)
    unless it lies flat (95 % within :data:`FLAT_HEIGHT`: what lies flat lies on the table),
    and with less than ``rest`` of its points above another
    segment of the cluster (within the convex hull of that one's plane cells, when it starts lower
    by more than ``contact`` / 2; a part much smaller than that one, a cap or a knob, does not
    count as resting), joins the neighbour with the most of its points within ``contact`` (at
    least twice the fused cell; among those whose median ``chroma`` lies within ``chroma_apart``
    of its own, when it touches several and some do). A lid on its pot, a box on a box, rest on the one below and
    stay apart. A small part (at most ``part`` of the neighbour's points) must not rise above
    the neighbour's top; a larger one joins only where a camera saw free space under the part
    of it beyond the neighbour's footprint (``free``), so an object whose foot another one
    hides, or one leaving the ``workspace`` box (held by a shelf outside it), is not joined.

    Args:
        points: (N, 3) base-frame points of one Euclidean cluster.
        seg: (N,) segment of each point (>= 0).
        normal, offset: The support plane (``normal . p + offset`` is the height above it).
        cell: Fused voxel size (the plane cells are twice it).
        min_height: Points lower than this above the plane were removed with it.
        free: ``free(q (K, 3), margin) -> (K,) bool``: some camera's ray passes each point and
            ends more than ``margin`` beyond it (None: the view's tolerance); None: no views.
        chroma: (N, 2) CIE a*, b* of each point (:func:`_merge_unseparated`), or None.

    Returns:
        (N,) segments, merged.
    """
    seg = seg.copy()
    contact = max(contact, 2.0 * cell)
    p = points.astype(np.float64)
    cut = None
    if workspace is not None:  # points within ``contact`` of a side or the top of the workspace box
        lo, hi = np.asarray(workspace.min, dtype=np.float64), np.asarray(workspace.max, dtype=np.float64)
        cut = np.any(p[:, :2] < lo[:2] + contact, axis=1) | np.any(p > hi - contact, axis=1)
    up = np.asarray(normal, dtype=np.float64)
    height = p @ up + offset
    cells, shape = _plane_grid(p, up, 2.0 * cell)
    for _ in range(4):  # a chain of parts (a drill's body over its grip over its battery)
        ids = np.unique(seg)
        if len(ids) < 2:
            break
        changed = False
        for k in ids:
            mine = seg == k
            if mine.sum() < 3:
                continue
            bottom = np.percentile(height[mine], 2)
            if bottom <= min_height + reach and (
                    free is None or np.percentile(height[mine], 95) <= FLAT_HEIGHT
                    or not _foot_seen_free(p[mine], height[mine], cells[mine], up, free, min_height + reach, noise)):
                continue  # it stands on the table
            if cut is not None and cut[mine].any():
                continue  # it leaves the workspace: what holds it (a shelf, a wall) may lie outside
            others = ~mine
            # Resting on another segment: most of it over that one's footprint (the convex hull
            # of its plane cells), which starts lower. Hulls, not the points under it: the
            # camera rarely sees what a lid or a box on a box covers.
            resting = False
            for t in ids:
                mt = seg == t
                if t == k or mt.sum() < 3 or np.percentile(height[mt], 2) >= bottom - contact / 2:
                    continue
                foot, hull = _footprint(cells[mt], shape)
                if foot[cells[mine, 1], cells[mine, 0]].mean() >= rest:
                    # A part much smaller than what it stands on (a cap, a knob) belongs to it.
                    small = cv2.contourArea(cv2.convexHull(cells[mine].astype(np.int32))) < cap * cv2.contourArea(hull)
                    resting = not small
                    break
            if resting:
                continue
            # Its points' nearest other point within ``contact``: the segments it touches.
            d, j = cKDTree(p[others]).query(p[mine], distance_upper_bound=contact)
            touching = seg[others][j[np.isfinite(d)]]
            if len(touching):
                t, n = np.unique(touching, return_counts=True)
                if chroma is not None and chroma_apart > 0 and len(t) > 1:
                    # Touching several: the parts of one object are of one material (a tray's
                    # handle against a bowl beside it hangs on the tray), when one is.
                    mc = np.median(chroma[mine], axis=0)
                    near = np.array([np.linalg.norm(np.median(chroma[seg == c], axis=0) - mc) <= chroma_apart
                                     for c in t])
                    if near.any():
                        t, n = t[near], n[near]
                target = t[np.argmax(n)]
                small = mine.sum() <= part * (seg == target).sum()
                if small and height[mine].max() > height[seg == target].max() + contact:
                    continue  # a handle hangs on its object's side; a part above it is no handle
                if free is not None and not small:
                    # Not a small part of it: only when nothing is under the part of it beyond
                    # the other's footprint, seen (the space below its lowest points there
                    # crossed by a camera's ray). An object whose foot another one hides is
                    # not floating.
                    foot, _ = _footprint(cells[seg == target], shape)
                    over = mine & (foot[cells[:, 1], cells[:, 0]] == 0)
                    if over.sum() < 3:
                        continue
                    low = over & (height <= height[over].min() + 0.01)
                    drop = min(0.03, 0.5 * (height[low].min() - min_height))
                    if drop <= 0 or free(p[low] - drop * up, None).mean() < 0.5:
                        continue
                seg[mine] = target
                changed = True
        if not changed:
            break
    return seg


def _merge_enclosed(lab: np.ndarray, new: np.ndarray, stats: np.ndarray, keep: np.ndarray, valid: np.ndarray,
                    geom: np.ndarray, ring: int = 4) -> None:
    """Merge (in ``new``, label -> label) each region enclosed by one other region behind colour
    edges only: a print or a label on a surface, not an object (an object in front of another
    is bounded by a depth jump, and one beside it does not lie inside it)."""
    h, w = lab.shape
    k = np.ones((2 * ring + 1, 2 * ring + 1), np.uint8)
    # Smallest first: a print inside a label inside a box folds into the box.
    for r in sorted(np.flatnonzero(keep), key=lambda i: stats[i, cv2.CC_STAT_AREA]):
        x, y, bw, bh = (int(c) for c in stats[r, :4])
        a0, b0 = max(y - ring - 1, 0), max(x - ring - 1, 0)
        a1, b1 = min(y + bh + ring + 1, h), min(x + bw + ring + 1, w)
        sub = lab[a0:a1, b0:b1]
        m = (sub == r).astype(np.uint8)
        band = cv2.dilate(m, k).astype(bool) & ~m.astype(bool)
        if not band.any():
            continue
        if (~valid[a0:a1, b0:b1][band]).mean() > 0.5 or geom[a0:a1, b0:b1][band].mean() > 0.2:
            continue  # on the silhouette, or partly bounded by depth: a surface of its own
        around = new[sub[band]]
        around = around[(around >= 0) & (around != new[r])]
        if len(around) == 0:
            continue
        vals, cnt = np.unique(around, return_counts=True)
        if len(vals) == 1 or cnt.max() >= 0.9 * cnt.sum():
            target = int(vals[np.argmax(cnt)])
            new[new == new[r]] = target


def _above_mask(view: CameraView, depth: np.ndarray, normal: np.ndarray | None, offset: float, min_height: float,
                workspace) -> np.ndarray:
    """(H, W) bool: pixels with depth whose base-frame point lies above the plane (and in the workspace)."""
    valid = depth > 0
    if normal is None and workspace is None:
        return valid
    x, y, z = _camera_xyz(depth, view)
    R, t = view.T_base_cam[:3, :3], view.T_base_cam[:3, 3]

    def along(d: np.ndarray) -> np.ndarray:  # d . (R p + t) per pixel, float32
        r = (R.T @ d).astype(np.float32)
        return r[0] * x + r[1] * y + r[2] * z + np.float32(d @ t)

    if normal is not None:
        valid &= along(np.asarray(normal, dtype=np.float64)) > min_height - offset
    if workspace is not None:
        for k in range(3):
            c = along(np.eye(3)[k])
            valid &= (c >= workspace.min[k]) & (c <= workspace.max[k])
    return valid


class _Groups:
    """Union-find over (view, region) nodes that never joins two regions of one view."""

    def __init__(self, nodes_per_view: list[int]):
        self.offsets = np.concatenate([[0], np.cumsum(nodes_per_view)]).astype(np.int64)
        n = int(self.offsets[-1])
        self.parent = np.arange(n)
        self.views = [{int(v)} for v in np.repeat(np.arange(len(nodes_per_view)), nodes_per_view)]

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = int(self.parent[a])
        return a

    def join(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra == rb or self.views[ra] & self.views[rb]:
            return
        self.parent[rb] = ra
        self.views[ra] |= self.views[rb]


def split_clusters(points: np.ndarray, view_ids: np.ndarray, pixels: np.ndarray, labels: np.ndarray,
                   obs: Observation, plane_normal: np.ndarray | None, plane_offset: float, min_height: float,
                   voxel: float, min_points: int, config: SegmentationConfig = SegmentationConfig()
                   ) -> np.ndarray:
    """Split Euclidean clusters along per-view regions merged across views.

    Args:
        points: (N, 3) base-frame points of the clustered cloud.
        view_ids: (N,) view of each point; pixels: (N, 2) its ``(u, v)`` there.
        labels: (N,) cluster labels (-1: not in a cluster, left alone).
        obs: The observation (per-view depth and colour).
        plane_normal, plane_offset: The support plane (None: no plane), and ``min_height``
            above it for the pixels to segment.
        voxel: Fused voxel size (a point is seen by a view where the view's depth agrees within
            ``max(2 * voxel, 1 cm)``; also the cell of the footprint test).
        min_points: Segments with fewer points in a cluster are absorbed by their neighbours.
        config: Options.

    Returns:
        (N,) new labels: 0, 1, ... (not renumbered by size), -1 where ``labels`` is -1.
    """
    n = len(points)
    out = np.full(n, -1, dtype=np.int64)
    sel = np.flatnonzero(labels >= 0)
    if len(sel) == 0:
        return out
    V = len(obs.views)
    # seen[v]: region label (or -1 on an edge pixel) of each selected point in view v, -2 where
    # view v does not see it (outside the image, occluded, or depth disagrees).
    seen = np.full((V, len(sel)), -2, dtype=np.int64)
    counts = []
    tol = max(2.0 * voxel, 0.01)
    depths = []
    for vi, view in enumerate(obs.views):
        depth = _filled_depth(view.depth)
        depths.append(depth)
        valid = _above_mask(view, depth, plane_normal, plane_offset, min_height, obs.workspace)
        reg = view_regions(view, depth, valid, config)
        counts.append(int(reg.max()) + 1)
        seen[vi] = _lookup(points[sel], view, depth, reg, tol)
        mine = view_ids[sel] == vi  # a point's own pixel is authoritative in its own view
        seen[vi, mine] = reg[pixels[sel[mine], 1], pixels[sel[mine], 0]]
    # Each point's colour (CIE a*, b*) in its own view, for the chroma test of step 5.
    chroma = np.zeros((n, 2), dtype=np.float32)
    if config.chroma_apart > 0:
        for vi, view in enumerate(obs.views):
            mine = sel[view_ids[sel] == vi]
            if len(mine):
                rgb = view.color[pixels[mine, 1], pixels[mine, 0]].astype(np.float32) * np.float32(1 / 255.0)
                chroma[mine] = cv2.cvtColor(rgb[None], cv2.COLOR_RGB2Lab)[0, :, 1:]
    groups = _Groups(counts)
    ambiguous = _merge_views(seen, groups, counts, config) if V > 1 else np.zeros(int(groups.offsets[-1]), bool)
    # Each point takes its own view's region unless that one is ambiguous, else the next view's.
    node_of = np.where(seen >= 0, groups.offsets[:V, None] + seen, -1)
    usable = node_of >= 0
    usable[usable] = ~ambiguous[node_of[usable]]
    own = view_ids[sel].astype(np.int64)
    order = np.concatenate([own[None, :], (own[None, :] + np.arange(1, V)[:, None]) % V]) if V > 1 else own[None]
    chosen = np.full(len(sel), -1, dtype=np.int64)
    for row in order[::-1]:  # the last write wins: own view last
        ok = usable[row, np.arange(len(sel))]
        chosen[ok] = node_of[row, np.arange(len(sel))][ok]
    seg = np.full(n, -1, dtype=np.int64)
    has = chosen >= 0
    roots = np.array([groups.find(i) for i in range(int(groups.offsets[-1]))], dtype=np.int64)
    seg[sel[has]] = roots[chosen[has]]

    row_of = np.full(n, -1, dtype=np.int64)
    row_of[sel] = np.arange(len(sel))
    next_id = 0
    for k in np.unique(labels[sel]):
        members = np.flatnonzero(labels == k)
        s = seg[members]
        for _ in range(2):
            ids, cnt = np.unique(s[s >= 0], return_counts=True)
            small = ids[cnt < min_points]
            if len(small):
                s = np.where(np.isin(s, small), -1, s)
        if not np.any(s >= 0):
            out[members] = next_id
            next_id += 1
            continue
        s, loose = _regionless(points[members], s, tol, min_points,
                               None if plane_normal is None else points[members] @ plane_normal + plane_offset)
        s = _merge_unseparated(points[members], s, seen[:, row_of[members]], tol, keep=loose,
                               chroma=chroma[members], chroma_apart=config.chroma_apart)
        s = _merge_inner(points[members], s, plane_normal, voxel)
        if plane_normal is not None:
            s = _merge_held(points[members], s, plane_normal, plane_offset, voxel, min_height,
                            workspace=obs.workspace,
                            free=lambda q, margin: _seen_free(q, obs.views, depths, tol if margin is None else margin),
                            chroma=chroma[members], chroma_apart=config.chroma_apart)
        ids, inv = np.unique(s, return_inverse=True)
        out[members] = next_id + inv
        next_id += len(ids)
    return out
