"""Placement: level a scene on its table and put its objects where the robot can reach them.

A capture often comes without a usable base frame: one RGB-D camera with no extrinsic
calibration (the ``arc2017`` suction and the ``tum`` importers give ``T_base_cam =
identity``: the base frame is the camera frame, z forward and "up" the camera's -y), or
a dataset's world frame that has nothing to do with where our arms stand.
:func:`place_observation` finds the table in the depth and re-expresses every camera in
a new base frame in which the table is the plane z = 0 and the objects stand at the
robot's work spot. Only the cameras' ``T_base_cam`` and the workspace change; images,
depth and intrinsics are kept.

How it works:

1. **Cloud.** Every valid depth pixel of every view is back-projected into the old base
   frame with :func:`~dualgrasp.geometry.fusion.backproject_view` (missing depth and
   flying pixels on depth edges are dropped; the observation's workspace crops, when it
   has one). Background depth images are not used. The table search works on a random
   subsample of ``max_points`` points, each with a surface normal from the smoothed depth
   image around its pixel.

2. **Candidate planes.** ``iterations`` RANSAC hypotheses (half through three random
   points, half through one random point along its surface normal) are refined by least
   squares and taken in turn by sequential RANSAC: the plane explaining most points not
   explained yet (up to 16 planes). A point is a plane's inlier when it lies within
   ``plane_distance`` of it *and* its surface normal is within 30 deg of the plane's. Each
   normal is turned towards the cameras; "above" means on the cameras' side.

3. **Which plane is the table.** A candidate must

   * *face the cameras*: its normal within ``max_plane_angle_deg`` of the direction from
     its inliers' centroid back to the mean camera centre (planes seen edge-on are out);
   * *not be upside down*: its normal must not point down in the images (dot product with
     the cameras' mean image-up direction, their -y axis, at least -0.25). Cameras are
     mounted upright, so a ceiling, or a wall facing a camera that looks down at it, is out;
   * *be a surface*: the mean surface normal of its inliers within 8 deg of its own (a plane
     cutting through clutter, or tilted through a floor and what stands on it, collects
     points in its band that face other ways);
   * *hold objects*: at least ``min_object_points`` points (counted in the whole cloud)
     more than ``min_height`` above it and over its outline (the convex hull of its inlier
     patches that hold at least 10 % of its inliers each);
   * *be solid*: fewer points seen *through* it than stand on it. A point is seen through
     a plane when it lies below it and the ray from its own camera crosses the plane inside
     the outline: the rim of a box (its outline spans the opening), or the higher of two
     copies of one floor that disagreeing cameras see, is not solid.

   Among those, the table has the most inliers weighted by how upright it is,
   ``inliers * max(up, 0.1) ** 2`` with ``up`` that dot product with image-up: a shelf's
   floor beats its back wall even when the wall shows four times the points. Then it may
   move, repeatedly, to another passing plane within 15 deg of parallel with at least a
   quarter of its score, measured under the objects (the median point above the current
   choice):

   * up, to one at least 0.15 m higher: a desk wins over the floor it stands on;
   * else down, to one 2 ``plane_distance`` to 0.15 m lower with less than half as many points below it, and
     either a flatter surface (its inliers' normals agree with it at least as well) or
     less than an eighth as many points below: the table under a layer of object tops or
     clutter, as in a full tote whose floor shows only in gaps. Of those, the one with the
     fewest points below it. It must also lie beneath the current choice, not tilted through it:
     at least 95 % of the current choice's inliers above it. (Without this the APC 2016 bin,
     frames 1 and 8, moved for one rng seed in five from its floor to a plane 2 cm lower under
     the objects but tilted 7-10 deg through the floor, which only 80 % of the floor lies above;
     the floor under a tote's clutter has all of the clutter tops above it.)

4. **Objects.** The points more than ``min_height`` above the table, except those on walls
   (candidate planes within 25 deg of vertical spanning at least 0.3 m along the table and
   upwards), are clustered (``cluster_tolerance``) within 1.0 m of the median of those over
   the table's outline (grown by 5 cm). Clusters with less than 20 % of their points over
   the outline are not objects (chairs in front of a desk, the room behind it); of the
   others, the largest that together hold at least 90 % of their points are the objects,
   so stray points and small far clutter do not move the result.

5. **New frame.** A levelled frame L is built on the table: z the table normal (up), x the
   direction, projected onto the table, from the mean camera centre towards the objects'
   centroid (the robot stands on the cameras' side, looking at the objects, as a head or a
   shoulder camera does), y = z x x, and the origin the centre of the objects' footprint:
   the middle of their axis-aligned box in L, on the table. L is then placed in the new
   base frame at the spot, with the orientation of the robot's rig frame
   (:attr:`~dualgrasp.robot.description.Robot.T_base_rig`), so "x points from the robot
   towards the objects" holds for any mount: ``T_base_L[:3, :3] = T_base_rig[:3, :3]`` and
   ``T_base_L[:3, 3] = spot``. The table becomes the plane z = ``spot[2]`` (0 for
   :meth:`~dualgrasp.robot.description.Robot.work_spot`, the default spot). Every camera
   gets ``T_base_cam_new = T_base_L @ T_L_old @ T_old_cam``. The default spot is 0.55 m in
   front of the rig's origin, pulled nearer when the footprint is so deep (along x) that its
   far side would lie beyond both arms' reach on the centre line (0.74 m for the default
   rig), but never so near that its near side comes within 0.15 m of the arms' bases.

6. **Workspace.** The new observation's workspace is the axis-aligned box (new base frame)
   of the object points grown by 0.15 m on each side in x and y, from 0.02 m below the
   table to 0.15 m above the objects' top: the table around the objects stays (for
   collision checks); far clutter, walls and the floor are cropped.

Deterministic for a given ``rng``; about 0.3-0.6 s per 640x480 view.

Limitations: a camera looking straight down gives no "up" in its image, so there the
table wins on inliers alone (it does when it is the largest surface in view). Two cameras
whose extrinsics disagree give two copies of the table; the lower, solid one is taken and
the other copy stands on it as an "object".
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import cv2
import numpy as np

from dualgrasp.errors import SceneError
from dualgrasp.geometry.fusion import FusionConfig, backproject_view
from dualgrasp.geometry.proposals import cluster_points
from dualgrasp.geometry.transforms import invert
from dualgrasp.robot.description import DEFAULT_ROBOT, HANDS, WORK_DISTANCE, Robot
from dualgrasp.scene import CameraView, Observation, Workspace

__all__ = ["PlacementConfig", "Placement", "place_observation"]

log = logging.getLogger(__name__)

#: Object points are looked for within this many metres of the median above-table point.
_OBJECT_RADIUS = 1.0
#: The objects are the largest clusters holding together this share of those points.
_OBJECT_SHARE = 0.9
#: Walls: planes within _WALL_DEG of vertical spanning _WALL_SIZE metres along the table and upwards.
_WALL_DEG = 25.0
_WALL_SIZE = 0.3
#: Object clusters must have this share of their points over the table's outline grown by
#: _OUTLINE_MARGIN metres (chairs in front of a desk, the room behind it are not objects).
_OVER_SHARE = 0.2
_OUTLINE_MARGIN = 0.05
#: Workspace margins around the objects, metres: sideways and above; below the table.
_WS_MARGIN = 0.15
_WS_BELOW = 0.02
#: A normal pointing further down the images than this (dot product with image-up) is not a table's.
_MIN_UP = -0.25
#: Uprightness below this counts as this in the score (a camera looking straight down).
_UP_FLOOR = 0.1
#: Planes within _PARALLEL_DEG are parallel. A parallel one with _SHARE of the choice's score wins
#: if it is _HIGHER_BY above it (a desk over the floor), or if it is 2 plane_distance to _HIGHER_BY
#: below with less than _BELOW_SHARE as much below it (the table under object tops or clutter).
_PARALLEL_DEG = 15.0
_HIGHER_BY = 0.15
_SHARE = 0.25
_BELOW_SHARE = 0.5
#: ... and only if this share of the choice's inliers lies above it (it is beneath the choice, not
#: tilted through it).
_BENEATH_SHARE = 0.95
#: Distinct planes taken from the RANSAC hypotheses by sequential RANSAC.
_MAX_CANDIDATES = 16
#: Parallel alternatives evaluated per step of the lower / higher search.
_MAX_ALTERNATIVES = 8
#: Points the RANSAC hypotheses are scored on.
_SCORE_POINTS = 8000
#: A point is a plane's inlier only if its surface normal lies within this angle of the plane's
#: (a cut through clutter has points in its band, but they do not face its way).
_NORMAL_COS = float(np.cos(np.radians(30.0)))
#: A surface's inliers face its way on average; a plane cutting through several surfaces (clutter, a
#: tilted cut through a floor and what stands on it) disagrees with their mean normal by more.
_MAX_DISAGREE_DEG = 8.0
#: A refined plane within this angle of an earlier one, through the same points, is a duplicate.
_SAME_COS = float(np.cos(np.radians(3.0)))
#: Pixel normals: lateral baseline of the differences (metres at the view's median depth) and limits.
_NORMAL_BASELINE = 0.015
_NORMAL_STEP = (2, 10)


@dataclass(frozen=True)
class PlacementConfig:
    """Options of :func:`place_observation`.

    Attributes:
        max_points: Random subsample of the cloud the table search works on.
        plane_distance: RANSAC inlier band, metres.
        iterations: RANSAC hypotheses.
        min_height: Points this far above the plane are objects, metres.
        cluster_tolerance: Object points closer than this belong to one cluster, metres.
        min_object_points: A table candidate needs at least this many points above it, and the
            objects at least this many points (counted in the whole cloud).
        max_plane_angle_deg: A table candidate's normal (turned towards the cameras) must lie
            within this angle of the direction from the plane back to the cameras.
    """

    max_points: int = 60000
    plane_distance: float = 0.01
    iterations: int = 500
    min_height: float = 0.01
    cluster_tolerance: float = 0.02
    min_object_points: int = 200
    max_plane_angle_deg: float = 80.0


@dataclass(frozen=True)
class Placement:
    """Result of :func:`place_observation`.

    Attributes:
        observation: The same views, each ``T_base_cam`` replaced, with the new workspace.
        T_new_old: (4, 4) maps old base-frame points into the new base frame.
        tilt_corrected_deg: Angle between the old base z axis and the table normal: how much
            the scene was levelled (about 90-150 deg for a camera-frame scene, whose z is the
            optical axis).
        table_points: Points of the cloud within ``plane_distance`` of the table.
        objects_center: (3,) centre of the objects' footprint on the table, new base frame
            (``spot`` up to rounding).
        objects_extent: (3,) axis-aligned size of the object points in the new frame, metres.
        spot: (3,) the target spot used, new base frame.
        summary: One line for people.
    """

    observation: Observation
    T_new_old: np.ndarray
    tilt_corrected_deg: float
    table_points: int
    objects_center: np.ndarray
    objects_extent: np.ndarray
    spot: np.ndarray
    summary: str


@dataclass(frozen=True)
class _Cloud:
    """The subsample the table search works on."""

    points: np.ndarray      # (n, 3) old base frame
    normals: np.ndarray     # (n, 3) unit surface normals, 0 where unknown (sign arbitrary)
    cameras: np.ndarray     # (n, 3) centre of the camera that saw each point
    cam_mean: np.ndarray    # (3,) mean camera centre
    image_up: np.ndarray    # (3,) mean of the cameras' -y axes, unit
    scale: float            # points in the whole cloud per subsample point


@dataclass(frozen=True)
class _Candidate:
    normal: np.ndarray      # (3,) unit, towards the cameras
    offset: float           # normal . p + offset = height above the plane
    inliers: int            # subsample points within plane_distance, facing its way
    angle_deg: float        # normal vs direction back to the mean camera
    up: float               # normal . mean image-up
    above: int              # subsample points more than min_height above, over its outline
    seen_through: int       # subsample points below, seen through the plane's outline
    members: np.ndarray     # subsample indices of the inliers
    disagree_deg: float     # angle between the normal and the mean surface normal of its inliers
    below: int              # subsample points more than 3 plane_distance below it

    @property
    def score(self) -> float:
        return self.inliers * max(self.up, _UP_FLOOR) ** 2

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset

    def same_plane(self, other: "_Candidate", cloud: _Cloud, band: float) -> bool:
        return (abs(float(self.normal @ other.normal)) > _SAME_COS and len(other.members) > 0
                and float(np.median(np.abs(self.height(cloud.points[other.members])))) < band)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """(3, 2) two unit vectors spanning the plane."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(np.cross(normal, ref))
    return np.stack([e1, np.cross(normal, e1)], axis=1)


def _view_normals(view: CameraView, pixels: np.ndarray) -> np.ndarray:
    """(N, 3) unit surface normals, base frame, at ``pixels`` (N, 2) ``(u, v)``; 0 where unknown.

    Differences of the box-smoothed organised cloud, with a pixel step that spans about
    ``_NORMAL_BASELINE`` at the view's median depth (the fusion's 2-pixel normals are noise at 3 m).
    """
    depth = view.depth
    valid = depth > 0
    if len(pixels) == 0 or not valid.any():
        return np.zeros((len(pixels), 3))
    cam = view.camera
    med = float(np.median(depth[::4, ::4][valid[::4, ::4]])) if valid[::4, ::4].any() else 1.0
    step = int(np.clip(round(_NORMAL_BASELINE * cam.fx / max(med, 1e-3)), *_NORMAL_STEP))
    h, w = depth.shape
    u = (np.arange(w, dtype=np.float32) - np.float32(cam.cx)) / np.float32(cam.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(cam.cy)) / np.float32(cam.fy)
    z = np.where(valid, depth, 0).astype(np.float32)
    wgt = valid.astype(np.float32)
    k = (step | 1, step | 1)
    ws = cv2.boxFilter(wgt, -1, k, normalize=False)
    zs = cv2.boxFilter(z, -1, k, normalize=False)
    xs = cv2.boxFilter(z * u[None, :], -1, k, normalize=False)
    ys = cv2.boxFilter(z * v[:, None], -1, k, normalize=False)
    ok = ws > 0.5
    inv = np.where(ok, 1.0 / np.maximum(ws, 1e-6), 0).astype(np.float32)
    P = np.stack([xs * inv, ys * inv, zs * inv], axis=-1)  # (H, W, 3) smoothed points
    pu, pv = pixels[:, 0], pixels[:, 1]
    ua, ub = np.minimum(pu + step, w - 1), np.maximum(pu - step, 0)
    va, vb = np.minimum(pv + step, h - 1), np.maximum(pv - step, 0)
    tu = P[pv, ua] - P[pv, ub]
    tv = P[va, pu] - P[vb, pu]
    n = np.cross(tv, tu)
    good = ok[pv, ua] & ok[pv, ub] & ok[va, pu] & ok[vb, pu]
    norm = np.linalg.norm(n, axis=1)
    good &= norm > 1e-12
    n = n / np.where(good, norm, 1.0)[:, None]
    n[~good] = 0.0
    return n @ view.T_base_cam[:3, :3].T


def _hypotheses(cloud: _Cloud, iterations: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Plane hypotheses ``(normals (H, 3), offsets (H,))``: half from three random points, half
    from one random point and its surface normal."""
    pts = cloud.points
    n = len(pts)
    n_local = iterations // 2
    tri = rng.integers(0, n, size=(iterations - n_local, 3))
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    seeds = rng.integers(0, n, size=n_local)
    N = np.concatenate([np.cross(b - a, c - a), cloud.normals[seeds]])
    P = np.concatenate([a, pts[seeds]])
    norm = np.linalg.norm(N, axis=1)
    ok = norm > 1e-12
    N, P = N[ok] / norm[ok, None], P[ok]
    return N, -np.einsum("ij,ij->i", N, P)


def _support(X: np.ndarray, Xn: np.ndarray, N: np.ndarray, d: np.ndarray, band: float) -> np.ndarray:
    """(S, H) bool: point s lies within ``band`` of plane h and faces its way."""
    Nt = N.T.astype(np.float32)
    return ((np.abs(X.astype(np.float32) @ Nt + d.astype(np.float32)) < band)
            & (np.abs(Xn.astype(np.float32) @ Nt) > np.float32(_NORMAL_COS)))


def _refine_all(X: np.ndarray, Xn: np.ndarray, N: np.ndarray, d: np.ndarray, band: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares refit of every hypothesis on its inliers among X (all at once), a wide band first."""
    XX = (X[:, :, None] * X[:, None, :]).reshape(len(X), 9)
    for b in (2 * band, band):
        M = _support(X, Xn, N, d, b).astype(np.float64)
        cnt = M.sum(axis=0)
        ok = cnt >= 3
        mu = (M.T @ X) / np.maximum(cnt, 1)[:, None]
        C = (M.T @ XX).reshape(-1, 3, 3) / np.maximum(cnt, 1)[:, None, None] - mu[:, :, None] * mu[:, None, :]
        _, V = np.linalg.eigh(C)
        n_new = V[:, :, 0]
        n_new *= np.where(np.einsum("ij,ij->i", n_new, N) < 0, -1.0, 1.0)[:, None]
        N = np.where(ok[:, None], n_new, N)
        d = np.where(ok, -np.einsum("ij,ij->i", N, mu), d)
    return N, d


def _refine(cloud: _Cloud, normal: np.ndarray, offset: float, band: float, wide: bool = True
            ) -> tuple[np.ndarray, float]:
    """Least-squares refit on the subsample's inliers, a wide band first (if ``wide``)."""
    pts = cloud.points
    for b in ((2 * band, band) if wide else (band, band)):
        inl = (np.abs(pts @ normal + offset) < b) & (np.abs(cloud.normals @ normal) > _NORMAL_COS)
        if inl.sum() < 3:
            break
        q = pts[inl]
        centroid = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - centroid, full_matrices=False)
        cand = vt[2] if vt[2] @ normal >= 0 else -vt[2]
        normal, offset = cand, -float(cand @ centroid)
    return normal, offset


def _outline_mask(points2d: np.ndarray, cell: float, min_share: float = 0.1
                  ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Raster ``(mask, origin, cell)`` of the convex hull of the plane's major inlier patches
    (connected patches holding at least ``min_share`` of its inliers each)."""
    if len(points2d) < 3:
        return None
    lo = points2d.min(axis=0)
    span = points2d.max(axis=0) - lo
    cell = max(cell, float(np.sqrt(span[0] * span[1] / 4e6)) if span.all() else cell)
    ij = np.floor((points2d - lo) / cell).astype(np.int64)
    dims = ij.max(axis=0) + 1
    occ = np.zeros(tuple(dims), dtype=np.uint8)
    occ[ij[:, 0], ij[:, 1]] = 1
    num, lab = cv2.connectedComponents(occ, connectivity=8)
    pl = lab[ij[:, 0], ij[:, 1]]
    sizes = np.bincount(pl, minlength=num)
    big = sizes >= min_share * len(points2d)
    big[0] = False
    if not big.any():
        big[int(np.argmax(sizes[1:])) + 1] = True
    hull = cv2.convexHull(ij[big[pl]][:, ::-1].astype(np.int32))
    mask = np.zeros(tuple(dims), dtype=np.uint8)
    cv2.fillConvexPoly(mask, hull, 1)
    return mask.astype(bool), lo, cell


def _evaluate(cloud: _Cloud, normal: np.ndarray, offset: float, config: PlacementConfig) -> _Candidate:
    if normal @ cloud.cam_mean + offset < 0:
        normal, offset = -normal, -offset
    pts = cloud.points
    h = pts @ normal + offset
    inl = (np.abs(h) < config.plane_distance) & (np.abs(cloud.normals @ normal) > _NORMAL_COS)
    members = np.flatnonzero(inl)
    centroid = pts[members].mean(axis=0) if len(members) else pts.mean(axis=0)
    back = _unit(cloud.cam_mean - centroid)
    angle = float(np.degrees(np.arccos(np.clip(normal @ back, -1.0, 1.0))))
    above = seen = 0
    if len(members) >= 3:
        B = _plane_basis(normal)
        outline = _outline_mask(pts[members] @ B, max(config.cluster_tolerance, 0.01))
        if outline is not None:
            mask, lo, cell = outline

            def inside(q2: np.ndarray) -> np.ndarray:
                ij = np.floor((q2 - lo) / cell).astype(np.int64)
                ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < mask.shape[0]) & (ij[:, 1] < mask.shape[1])
                out = np.zeros(len(q2), dtype=bool)
                out[ok] = mask[ij[ok, 0], ij[ok, 1]]
                return out

            up_pts = h > config.min_height
            above = int(inside(pts[up_pts] @ B).sum())  # standing on it
            below = np.flatnonzero(h < -3 * config.plane_distance)
            c = cloud.cameras[below]
            hc = c @ normal + offset
            ok = hc > 0
            t = hc[ok] / (hc[ok] - h[below][ok])
            seen = int(inside((c[ok] + t[:, None] * (pts[below][ok] - c[ok])) @ B).sum())  # rays crossing it
    disagree = 90.0
    if len(members):
        pn = cloud.normals[members]
        mean = (pn * np.where(pn @ normal < 0, -1.0, 1.0)[:, None]).sum(axis=0)
        disagree = float(np.degrees(np.arccos(np.clip(_unit(mean) @ normal, -1.0, 1.0))))
    return _Candidate(normal=normal, offset=float(offset), inliers=len(members), angle_deg=angle,
                      up=float(normal @ cloud.image_up), above=above, seen_through=seen, members=members,
                      disagree_deg=disagree, below=int((h < -3 * config.plane_distance).sum()))


def _passes(c: _Candidate, config: PlacementConfig, cloud: _Cloud) -> bool:
    """Faces the cameras, not upside down, a surface, holds objects, hides more than is seen through it."""
    return (c.angle_deg <= config.max_plane_angle_deg and c.up >= _MIN_UP and c.disagree_deg <= _MAX_DISAGREE_DEG
            and c.above * cloud.scale >= config.min_object_points and c.seen_through < c.above)


@dataclass(frozen=True)
class _Pool:
    """All refined RANSAC hypotheses and their support among the scoring points."""

    X: np.ndarray
    Xn: np.ndarray
    N: np.ndarray
    d: np.ndarray
    masks: np.ndarray   # (S, H) bool
    counts: np.ndarray  # (H,)


def _candidates(cloud: _Cloud, config: PlacementConfig, rng: np.random.Generator
                ) -> tuple[list[_Candidate], _Pool]:
    """Distinct planes by sequential RANSAC, evaluated, and the hypothesis pool."""
    N, d = _hypotheses(cloud, config.iterations, rng)
    pick = rng.choice(len(cloud.points), size=min(len(cloud.points), _SCORE_POINTS), replace=False)
    X, Xn = cloud.points[pick], cloud.normals[pick]
    N, d = _refine_all(X, Xn, N, d, config.plane_distance)
    masks = _support(X, Xn, N, d, config.plane_distance)
    support = masks.astype(np.float32)
    pool = _Pool(X=X, Xn=Xn, N=N, d=d, masks=masks, counts=masks.sum(axis=0))
    # Take the hypothesis with most support among the points no chosen plane explains yet,
    # refine it, remove what it explains, repeat. A plane that cuts through several surfaces
    # explains nothing: it and the hypotheses through the same points are dropped, its points kept.
    alive = np.ones(len(X), dtype=bool)
    dropped = np.zeros(len(N), dtype=bool)
    min_count = max(10, int(0.003 * len(X)))
    cands: list[_Candidate] = []
    for _ in range(3 * _MAX_CANDIDATES):
        if len(cands) >= _MAX_CANDIDATES:
            break
        counts = np.where(dropped, -1.0, alive.astype(np.float32) @ support)
        j = int(np.argmax(counts))
        if counts[j] < min_count:
            break
        n, o = _refine(cloud, N[j], float(d[j]), config.plane_distance)
        c = _evaluate(cloud, n, o, config)
        if c.disagree_deg > _MAX_DISAGREE_DEG:
            mine = masks[:, j] & alive
            dropped |= (np.abs(N @ N[j]) > _SAME_COS) & ((support[mine].sum(axis=0)) > 0.5 * mine.sum())
            dropped[j] = True
            log.debug("plane n=%s cuts through several surfaces (%.1f deg off its inliers' normals): skipped",
                      np.round(c.normal, 3), c.disagree_deg)
            continue
        alive &= ~(masks[:, j] | _support(X, Xn, n[None], np.array([o]), config.plane_distance)[:, 0])
        if c.inliers >= 3 and not any(k.same_plane(c, cloud, config.plane_distance) for k in cands):
            cands.append(c)
    return cands, pool


def _objects_median(cloud: _Cloud, plane: _Candidate, config: PlacementConfig) -> np.ndarray:
    """(3,) median of the subsample points above ``plane``: where its objects are."""
    above = cloud.points[plane.height(cloud.points) > config.min_height]
    return np.median(above, axis=0) if len(above) else cloud.points[plane.members].mean(axis=0)


def _alternatives(cloud: _Cloud, best: _Candidate, known: list[_Candidate], pool: _Pool,
                  config: PlacementConfig) -> list[_Candidate]:
    """Pool hypotheses parallel to ``best`` but lower or higher under its objects, refined and evaluated."""
    cos_par = np.cos(np.radians(_PARALLEL_DEG))
    m = _objects_median(cloud, best, config)
    base = int(_support(pool.X, pool.Xn, best.normal[None], np.array([best.offset]), config.plane_distance).sum())
    sign = np.where(pool.N @ cloud.cam_mean + pool.d < 0, -1.0, 1.0)
    dh = best.height(m) - sign * (pool.N @ m + pool.d)  # how much higher than best, under the objects
    lower_by = 2 * config.plane_distance
    cand = np.flatnonzero((np.abs(pool.N @ best.normal) > cos_par) & (pool.counts >= _SHARE * base)
                          & ((dh >= _HIGHER_BY) | ((dh > -_HIGHER_BY) & (dh <= -lower_by))))
    picked: list[int] = []  # the best supported of each distinct level and tilt
    for j in cand[np.argsort(-pool.counts[cand], kind="stable")]:
        if not any(abs(dh[j] - dh[i]) < config.plane_distance and abs(pool.N[j] @ pool.N[i]) > _SAME_COS
                   for i in picked):
            picked.append(int(j))
        if len(picked) >= _MAX_ALTERNATIVES:
            break
    out: list[_Candidate] = []
    for j in picked:
        n, o = _refine(cloud, pool.N[j], float(pool.d[j]), config.plane_distance, wide=False)
        c = _evaluate(cloud, n, o, config)
        if c.inliers >= 3 and not any(k.same_plane(c, cloud, config.plane_distance) for k in known + out):
            out.append(c)
    return out


def _beneath(cloud: _Cloud, lower: _Candidate, upper: _Candidate) -> bool:
    """Whether at least ``_BENEATH_SHARE`` of ``upper``'s inliers lie above ``lower``."""
    h = lower.height(cloud.points[upper.members])
    share = float(np.mean(h > 0)) if len(h) else 0.0
    log.debug("plane n=%s: %.0f %% of the table's inliers above it", np.round(lower.normal, 3), 100 * share)
    return share >= _BENEATH_SHARE


def _choose(cloud: _Cloud, cands: list[_Candidate], pool: _Pool, config: PlacementConfig) -> _Candidate | None:
    """The table among the candidates (rules in the module documentation)."""
    ok = [c for c in cands if _passes(c, config, cloud)]
    if not ok:
        return None
    best = max(ok, key=lambda c: c.score)
    cos_par = np.cos(np.radians(_PARALLEL_DEG))
    lower_by = 2 * config.plane_distance
    visited = {id(best)}
    for _ in range(8):
        alts = _alternatives(cloud, best, cands, pool, config)
        cands = cands + alts
        ok += [c for c in alts if _passes(c, config, cloud)]
        m = _objects_median(cloud, best, config)
        rel = [(c, float(best.height(m) - c.height(m))) for c in ok
               if id(c) not in visited and abs(c.normal @ best.normal) > cos_par and c.score >= _SHARE * best.score]
        higher = [c for c, dh in rel if dh >= _HIGHER_BY]
        # Lower: less than half as much below it, and a flatter surface or far less below it; and
        # under the whole current choice, not tilted through it: a plane that crosses the current
        # table inside its outline is "lower" only where it was measured, not beneath what stands there.
        lower = [(c, dh) for c, dh in rel if -_HIGHER_BY < dh <= -lower_by and c.below < _BELOW_SHARE * best.below
                 and (c.disagree_deg <= best.disagree_deg or c.below < _BELOW_SHARE ** 3 * best.below)
                 and _beneath(cloud, c, best)]
        moved_up = bool(higher)
        if higher:  # a desk above the floor it stands on
            new = max(higher, key=lambda c: c.score)
        elif lower:
            # the table under a layer of object tops or clutter: the one with least below it
            new = min(lower, key=lambda cd: cd[0].below)[0]
        else:
            break
        log.debug("table moved %.2f m %s: n=%s score %.0f -> %.0f", abs(dict((id(c), dh) for c, dh in rel)[id(new)]),
                  "up" if moved_up else "down", np.round(new.normal, 3), best.score, new.score)
        best = new
        visited.add(id(best))
    return best


def _walls(cloud: _Cloud, normal: np.ndarray, offset: float, cands: list[_Candidate], config: PlacementConfig
           ) -> list[tuple[np.ndarray, float, np.ndarray, float, float]]:
    """Walls standing on or behind the table: candidate planes within _WALL_DEG of vertical whose
    inliers above the table span at least _WALL_SIZE both along the table and upwards.

    Returns ``(normal, offset, along, lo, hi)`` per wall, ``along`` its horizontal direction and
    ``[lo, hi]`` the range its inliers span along it.
    """
    out = []
    for c in cands:
        if (abs(float(c.normal @ normal)) > np.sin(np.radians(_WALL_DEG)) or len(c.members) < 50
                or c.disagree_deg > _MAX_DISAGREE_DEG):
            continue
        q = cloud.points[c.members]
        hq = q @ normal + offset
        q = q[hq > config.min_height]
        if len(q) < 50:
            continue
        along = _unit(np.cross(normal, c.normal))
        s_lo, s_hi = np.percentile(q @ along, [2, 98])
        top = float(np.percentile(q @ normal + offset, 98))
        if s_hi - s_lo >= _WALL_SIZE and top >= _WALL_SIZE:
            out.append((c.normal, c.offset, along, float(s_lo), float(s_hi)))
    return out


def _table_outline(cloud: _Cloud, normal: np.ndarray, offset: float, config: PlacementConfig
                   ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray] | None:
    """The table's outline ``(mask, origin, cell, basis)``: convex hull of its inlier patches holding
    at least 1 % of its inliers each, grown by _OUTLINE_MARGIN."""
    inl = (np.abs(cloud.points @ normal + offset) < config.plane_distance) & (np.abs(cloud.normals @ normal)
                                                                            > _NORMAL_COS)
    B = _plane_basis(normal)
    outline = _outline_mask(cloud.points[inl] @ B, 0.01, min_share=0.01)
    if outline is None:
        return None
    mask, lo, cell = outline
    r = max(1, int(round(_OUTLINE_MARGIN / cell)))
    pad = np.pad(mask.astype(np.uint8), r)
    grown = cv2.dilate(pad, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)
    return grown, lo - r * cell, cell, B


def _over(outline: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None, points: np.ndarray) -> np.ndarray:
    """(N,) True where the points lie over the table's outline."""
    if outline is None:
        return np.ones(len(points), dtype=bool)
    mask, lo, cell, B = outline
    ij = np.floor((points @ B - lo) / cell).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < mask.shape[0]) & (ij[:, 1] < mask.shape[1])
    out = np.zeros(len(points), dtype=bool)
    out[inside] = mask[ij[inside, 0], ij[inside, 1]]
    return out


def _objects(points: np.ndarray, over: np.ndarray, config: PlacementConfig) -> np.ndarray:
    """Indices into ``points`` (the above-table points; ``over``: those over the table) of the objects."""
    if not over.any():
        return np.zeros(0, dtype=np.int64)
    med = np.median(points[over], axis=0)
    near = np.flatnonzero(np.linalg.norm(points - med, axis=1) <= _OBJECT_RADIUS)
    labels = cluster_points(points[near], config.cluster_tolerance, 1)
    num = int(labels.max()) + 1
    counts = np.bincount(labels, minlength=num)
    on = np.bincount(labels, weights=over[near].astype(float), minlength=num)
    standing = on >= _OVER_SHARE * counts  # clusters standing over the table
    for k in np.argsort(-counts)[:8]:
        log.debug("cluster %d: %d points, %.0f%% over the table", k, counts[k], 100 * on[k] / counts[k])
    counts = np.where(standing, counts, 0)
    order = np.argsort(-counts, kind="stable")
    n_take = int(np.searchsorted(np.cumsum(counts[order]), _OBJECT_SHARE * counts.sum()) + 1)
    chosen = np.zeros(num, dtype=bool)
    chosen[order[:n_take]] = True
    chosen &= standing
    return near[chosen[labels]]


#: The objects' near side stays at least this far in front of the rig's origin (the arms' bases), metres.
_NEAR = 0.15


def _farthest_reach(robot: Robot) -> float:
    """How far along the rig frame's x, on the table (z = 0) and on the rig's centre line, both arms
    still reach (their shoulders within reach), metres; 0 if they do not meet there."""
    s = np.linspace(0.0, 2.0, 2001)
    T = robot.T_base_rig
    pts = T[:3, 3] + s[:, None] * T[:3, 0]
    pts[:, 2] = 0.0
    ok = np.ones(len(s), dtype=bool)
    for hand in HANDS:
        arm = robot.arms[hand]
        ok &= np.linalg.norm(pts - arm.shoulder, axis=1) <= arm.reach
    return float(s[ok].max()) if ok.any() else 0.0


def _spot_distance(robot: Robot, depth: float) -> float:
    """Where the centre of an object footprint ``depth`` metres deep (along the rig's x) goes: the work
    distance (0.55 m), pulled in when its far side would lie beyond both arms' reach on the centre line
    (:func:`_farthest_reach`), but never so far that its near side comes within :data:`_NEAR` of the
    arms' bases. A footprint deeper than that span is as near as it can be; its far part stays out of reach."""
    lo = _NEAR + depth / 2
    hi = max(lo, _farthest_reach(robot) - depth / 2)
    return float(np.clip(WORK_DISTANCE, lo, hi))


def place_observation(obs: Observation, *, robot: Robot = DEFAULT_ROBOT, spot: np.ndarray | None = None,
                      config: PlacementConfig = PlacementConfig(), rng: np.random.Generator) -> Placement:
    """Level ``obs`` on its table and move its objects to the robot's work spot.

    The rules are in the module documentation.

    Args:
        obs: The observation, in any base frame (the camera frame is fine).
        robot: Orients the result (its rig frame's x points from the robot to the objects)
            and gives the default spot.
        spot: (3,) where the centre of the objects' footprint goes, new base frame; the table
            becomes the plane z = ``spot[2]``. Default: ``robot.work_spot()`` (0.55 m in front of the
            rig's origin, z = 0), pulled towards the robot when the footprint is so deep that its far
            side would be out of both arms' reach (:func:`_spot_distance`).
        config: Options.
        rng: Randomness of the subsample and RANSAC.

    Raises:
        SceneError: no valid depth, no plane that can be the table, or nothing on it.
    """
    default_spot = spot is None
    spot = robot.work_spot() if spot is None else np.asarray(spot, dtype=float).reshape(-1)
    if spot.shape != (3,) or not np.all(np.isfinite(spot)):
        raise SceneError(f"expected three finite numbers, got {spot.tolist()}", field="spot")
    per_view = [backproject_view(v, FusionConfig(), obs.workspace) for v in obs.views]
    counts = [len(vp.points) for vp in per_view]
    total = int(sum(counts))
    if total < 3:
        where = "inside the workspace" if obs.workspace is not None else "with valid depth"
        raise SceneError(f"no point of any camera lies {where}; check the depth and the workspace box",
                         field="workspace" if obs.workspace is not None else "cameras")
    points = np.concatenate([vp.points for vp in per_view]).astype(np.float64)
    cam_pos = np.array([v.camera_position for v in obs.views], dtype=np.float64)
    view_of = np.repeat(np.arange(len(obs.views)), counts)

    idx = np.sort(rng.choice(total, size=config.max_points, replace=False)) if total > config.max_points \
        else np.arange(total)
    sub_view = view_of[idx]
    normals = np.zeros((len(idx), 3))
    starts = np.concatenate([[0], np.cumsum(counts)])
    for i, (v, vp) in enumerate(zip(obs.views, per_view)):
        sel = np.flatnonzero(sub_view == i)
        normals[sel] = _view_normals(v, vp.pixels[idx[sel] - starts[i]])
    cloud = _Cloud(points=points[idx], normals=normals, cameras=cam_pos[sub_view], cam_mean=cam_pos.mean(axis=0),
                   image_up=_unit(-np.sum([v.T_base_cam[:3, 1] for v in obs.views], axis=0)),
                   scale=total / len(idx))

    cands, pool = _candidates(cloud, config, rng)
    table = _choose(cloud, cands, pool, config)
    for c in cands:
        log.debug("plane n=%s inliers=%d angle=%.0f up=%.2f above=%d seen=%d disagree=%.1f score=%.0f%s%s",
                  np.round(c.normal, 3), c.inliers, c.angle_deg, c.up, c.above, c.seen_through, c.disagree_deg,
                  c.score,
                  "" if _passes(c, config, cloud) else " (rejected)", " <- table" if c is table else "")
    if table is not None:
        log.debug("table: n=%s inliers=%d up=%.2f disagree=%.1f score=%.0f", np.round(table.normal, 3),
                  table.inliers, table.up, table.disagree_deg, table.score)
    if table is None:
        facing = [c for c in cands if c.angle_deg <= config.max_plane_angle_deg and c.up >= _MIN_UP]
        if not facing:
            raise SceneError(f"no table plane facing the cameras found among {total:,} points; is the depth in "
                             "metres (depth_scale), and are the cameras upright?", field="cameras")
        raise SceneError(f"found {len(facing)} plane(s) facing the cameras but none with at least "
                         f"{config.min_object_points} points on it; is there an object on the table, and does "
                         "the workspace keep it?", field="cameras")

    # Final least-squares fit on the whole cloud.
    normal, offset = table.normal, table.offset
    inl = np.abs(points @ normal + offset) < config.plane_distance
    q = points[inl][:: max(1, int(inl.sum()) // 100_000)]
    centroid = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - centroid, full_matrices=False)
    if abs(vt[2] @ normal) > np.cos(np.radians(5.0)):  # a plane that kept its identity
        normal = vt[2] if vt[2] @ normal >= 0 else -vt[2]
        offset = -float(normal @ centroid)
    h = points @ normal + offset
    table_points = int((np.abs(h) < config.plane_distance).sum())

    on_table = h > config.min_height
    walls = _walls(cloud, normal, offset, cands, config)
    for wn, wo, along, s_lo, s_hi in walls:
        s_w = points @ along
        on_table &= ~((np.abs(points @ wn + wo) < 1.5 * config.plane_distance) & (s_w >= s_lo) & (s_w <= s_hi))
    if walls:
        log.debug("%d wall(s) around the objects left out", len(walls))
    above = np.flatnonzero(on_table)
    outline = _table_outline(cloud, normal, offset, config)
    obj = above[_objects(points[above], _over(outline, points[above]), config)]
    if len(obj) < config.min_object_points:
        raise SceneError(f"only {len(obj)} object points found on the table (fewer than "
                         f"{config.min_object_points}); is there an object on it, and does the workspace keep it?",
                         field="cameras")
    obj_pts = points[obj]

    # The levelled table frame L in the old base frame: z up, x from the cameras towards the objects.
    z = normal
    toward = obj_pts.mean(axis=0) - cloud.cam_mean
    x = toward - (toward @ z) * z
    if np.linalg.norm(x) < 1e-3:  # a camera right above the objects: the robot is at the bottom of the image
        x = cloud.image_up - (cloud.image_up @ z) * z
    x = _unit(x) if np.linalg.norm(x) > 1e-9 else _plane_basis(z)[:, 0]
    R_old_L = np.stack([x, np.cross(z, x), z], axis=1)
    p0 = -offset * z  # the table point nearest the old origin
    local = (obj_pts - p0) @ R_old_L
    lo, hi = local.min(axis=0), local.max(axis=0)
    foot_old = p0 + R_old_L @ np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
    T_old_L = np.eye(4)
    T_old_L[:3, :3] = R_old_L
    T_old_L[:3, 3] = foot_old
    if default_spot:
        spot = robot.work_spot(_spot_distance(robot, float(hi[0] - lo[0])))
    T_base_L = np.eye(4)
    T_base_L[:3, :3] = robot.T_base_rig[:3, :3]
    T_base_L[:3, 3] = spot
    T_new_old = T_base_L @ invert(T_old_L)
    T_new_old[3] = [0.0, 0.0, 0.0, 1.0]

    views = []
    for v in obs.views:
        T = T_new_old @ v.T_base_cam
        T[3] = [0.0, 0.0, 0.0, 1.0]
        T.setflags(write=False)
        views.append(replace(v, T_base_cam=T))
    new_obj = obj_pts @ T_new_old[:3, :3].T + T_new_old[:3, 3]
    olo, ohi = new_obj.min(axis=0), new_obj.max(axis=0)
    ws = Workspace(np.array([olo[0] - _WS_MARGIN, olo[1] - _WS_MARGIN, spot[2] - _WS_BELOW]),
                   np.array([ohi[0] + _WS_MARGIN, ohi[1] + _WS_MARGIN, ohi[2] + _WS_MARGIN]))
    new_obs = Observation(tuple(views), ws, dict(obs.meta))

    center = T_new_old[:3, :3] @ foot_old + T_new_old[:3, 3]
    extent = ohi - olo
    tilt = float(np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0))))
    dist = [float(np.linalg.norm(center - robot.arms[hand].shoulder)) for hand in HANDS]
    cx, cy, cz = (0.0 if abs(c) < 0.005 else float(c) for c in center)  # no "-0.00"
    summary = (f"levelled the table (tilt {tilt:.1f} deg corrected, {table_points:,} table points); objects "
               f"({extent[0]:.2f} x {extent[1]:.2f} x {extent[2]:.2f} m) centred at ({cx:.2f}, {cy:.2f}, {cz:.2f}) m, "
               f"{dist[0]:.2f}/{dist[1]:.2f} m from the left/right shoulders")
    log.info("%s", summary)
    T_new_old.setflags(write=False)
    return Placement(observation=new_obs, T_new_old=T_new_old, tilt_corrected_deg=tilt, table_points=table_points,
                     objects_center=center, objects_extent=extent, spot=spot.copy(), summary=summary)
