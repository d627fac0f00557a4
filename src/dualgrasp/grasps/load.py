"""Grasps that resist the load: the object's weight about each grasp, against what its pads hold.

A parallel-jaw grasp holds an object's weight ``m g`` at a lever ``r`` (from the contact centre to
the centre of mass). The torque ``tau = r x (-m g z)`` splits into the part about the closing axis
``b`` (normal to the pads), which only friction inside the contact patches resists (the object
turns in the fingers: a hand brush held far out on its handle), and the part about an axis in the
pads' plane, which the pads' normal pressure resists (the object would have to push a pad away).

The bounds (a soft-finger model, two pads of a contact patch of radius ``a`` each, grip force
``F`` per finger, friction ``mu``)::

    tau_b_max = 2 * k * mu * F * a        (torsional friction; k = 2/3 for uniform pressure on a disc)
    tau_p_max = 2 * F * a                 (the centre of pressure shifts at most ``a`` across a pad)

and the grasp's *load ratio* is ``rho = |tau . b| / tau_b_max + |tau - (tau . b) b| / tau_p_max``
(the share of its torque capacity the static load uses, 1 at the limit: a linear, conservative
combination of the two). Its *load quality* is ``q = max(0, 1 - rho)``, the capacity left for
what the model leaves out (accelerations, a misjudged mass or friction).

Two hands on one object (:func:`pair_load_quality`) share the weight: the torque left is the
weight times how far the centre of mass lies (horizontally) from the segment between the two
contact centres; with it between the hands, nothing is left but the split of the weight.

The centre of mass and the mass (:func:`estimate_load`) come from the fused points: a point cloud
samples the surface, one-sided (the cameras' side and the top), and its density follows the
cameras, not the mass. So the points are voxelised (each voxel counts once whatever its number of
points) and each occupied column of voxels over the object's *footprint* (the convex hull of its
points that touch the support plane: the bottom edges the cameras see) is filled down to the plane
(a *height-field completion*: a block seen only on its top and front counts as solid); a column
outside it (an overhang: a cantilevered handle, a pot's handles, a drill's body beyond its battery)
is filled only between its own lowest and highest points. Mass = filled volume x an assumed
effective density; uniform density. Biases, stated: an overhang whose underside no camera sees is
thinner than it is (its seen side faces give its depth, so a bar's is about right); a hollow object
counts as solid where it stands (a pot, a bowl: symmetric, so its centre stays where it is); the
space under a stool's seat, inside the legs' footprint, counts as solid; a part denser than the
rest (a brush's head, a hammer's head) pulls the true centre further towards itself than the
estimate does: on a hammer with a steel head the estimate lies on the handle, 8 cm short of the
true centre (tests/test_load.py), so grasps from the handle's end up to the estimate are ordered
right and those between it and the head are not preferred as they should be.

Everything is vectorised over the grasps; the patch radius is measured from the object's points
between the pads (:func:`patch_radii`).

How the pads seat (:func:`seat_angles`, :func:`seat_quality`, :func:`seat_factors`): a flat pad
closing on a flat face turned from it by ``theta`` touches it on an edge, and the squeeze turns
the object in the fingers by about ``theta`` until the face lies on the pad (beyond the friction
cone the pads slide). The angle is measured from the points under each pad and their normals, and
ranks the grasps as the antipodal quality does (``1 - tan(theta) / mu``), over the pad's patch
instead of at one sampled contact. Normals blended over an edge (:func:`edge_points`) do not
measure a face: a side's face is measured from its points away from edges, and a side on an edge
alone from its points' own angles.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from dualgrasp.geometry.proposals import SupportPlane
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand

__all__ = ["LoadConfig", "ObjectLoad", "estimate_load", "patch_radii", "load_ratios", "load_quality",
           "ranking_factor", "load_scores", "pair_load_quality", "seat_angles", "seat_quality", "seat_factors",
           "edge_points"]

log = logging.getLogger(__name__)

GRAVITY = 9.81


@dataclass(frozen=True)
class LoadConfig:
    """Options of the load-aware ranking.

    Attributes:
        weight: How much the load quality ``q`` (0-1) counts: a grasp's ranking score is
            ``score * (1 - weight + weight * q)``; 0 turns the term off. At 0.8 a grasp that would
            use its whole torque capacity keeps a fifth of its score, so among grasps that all
            exceed it the geometric quality still orders them.
        voxel: Voxel edge of the occupancy the centre of mass is estimated from, metres (a
            column of voxels covers up to one more voxel than the object: the volume is
            overestimated by about ``voxel`` per side, 10-20 % on a hand-sized object at 5 mm).
        density: Assumed effective density of the filled occupancy, kg/m^3 (solid envelopes of
            household objects: 80-1600, docs/simulation.md "Masses"; 500 is their middle, a
            wooden or hollow plastic object).
        friction: Finger-object friction coefficient (rubber pads on plastic, wood, metal: 0.3-1.0).
        grip_force: Grip force per finger, N (the Franka Hand's continuous 70 N).
        torsion_factor: ``k`` of the torsional bound (2/3: uniform pressure over a disc).
        rest_band: Points at most this high above the support plane are where the object rests
            on it (its footprint), metres.
        min_patch: Smallest contact-patch radius, metres (an edge or a point contact still has
            some area: about a voxel of the fused cloud).
        seat_weight: How much the seating quality (0-1, :func:`seat_quality`) counts, as
            ``weight`` does for the load: ``score * (1 - seat_weight + seat_weight * q_seat)``;
            0 turns the term off.
        seat_cone_deg: A measured point under a pad belongs to the face that pad closes on when
            its normal is within this angle of the pad's closing direction (the top face of a
            handle grasped from above, at 90 deg, is not that face).
        seat_min_points: Fewest such points under both pads together for the faces to count as
            measured (a pad-sized patch of a face seen whole holds about 13 points of the 5 mm
            fused cloud); with fewer, nothing measured under its pads says it seats, and it
            ranks as a face at the friction limit does (seating quality 0).
        seat_edge_radius: A measured point is an *edge point* when a point of the object within
            this distance, metres, has a normal turned from its own by more than
            ``seat_edge_turn_deg`` (one voxel of the 5 mm fused cloud: the voxel averaging and the
            pixel normals' differences blend a face's normals with the next face's over about a
            voxel from their edge).
        seat_edge_turn_deg: The turn between neighbouring normals that marks an edge (a face's
            normals agree within the sensor's noise; the two faces of an edge are 60-90 deg apart,
            and a blended normal lies between them).
    """

    weight: float = 0.8
    voxel: float = 0.005
    density: float = 500.0
    friction: float = 0.5
    grip_force: float = 70.0
    torsion_factor: float = 2.0 / 3.0
    rest_band: float = 0.01
    min_patch: float = 0.002
    seat_weight: float = 0.8
    seat_cone_deg: float = 60.0
    seat_min_points: int = 4
    seat_edge_radius: float = 0.005
    seat_edge_turn_deg: float = 40.0


@dataclass(frozen=True)
class ObjectLoad:
    """An object's estimated load.

    Attributes:
        com: (3,) estimated centre of mass, base frame.
        mass: Estimated mass, kg (filled volume x ``LoadConfig.density``).
        volume: Filled volume, m^3.
    """

    com: np.ndarray
    mass: float
    volume: float


def estimate_load(points: np.ndarray, *, plane: SupportPlane | None = None,
                  config: LoadConfig = LoadConfig()) -> ObjectLoad:
    """Centre of mass and mass of an object from its fused points (N, 3), base frame.

    The points are voxelised (``config.voxel``); every occupied column of voxels (along the
    plane's normal, or z without a plane) is filled from its top voxel down to the support plane
    where it stands over the object's footprint on the plane (the convex hull of its points within
    ``config.rest_band`` of the plane), else down to its own lowest voxel; the centre of mass is the mean of the filled
    voxels' centres, the mass their volume times ``config.density``. See the module docstring
    for the biases.

    Raises:
        ValueError: no points.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if not len(pts):
        raise ValueError("estimate_load needs at least one point")
    s = float(config.voxel)
    up = np.array([0.0, 0.0, 1.0]) if plane is None else np.asarray(plane.normal, dtype=float)
    up = up / np.linalg.norm(up)
    # A frame with its third axis up: columns are along it.
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    height = pts @ up if plane is None else plane.height(pts)
    local = np.c_[pts @ e1, pts @ e2]
    ij = np.floor(local / s).astype(np.int64)
    k = np.floor(height / s).astype(np.int64)
    cols, inverse = np.unique(ij, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    top = np.full(len(cols), np.iinfo(np.int64).min)
    np.maximum.at(top, inverse, k)
    bottom = np.full(len(cols), np.iinfo(np.int64).max)
    np.minimum.at(bottom, inverse, k)
    if plane is not None:
        # Columns over the footprint the object rests on go down to the plane; overhangs keep
        # their own lowest point.
        resting = _over_footprint((cols + 0.5) * s, local[height <= config.rest_band], s)
        bottom[resting] = np.minimum(0, top[resting])  # (points below the plane, noise: their own layer)
    counts = (top - bottom + 1).astype(float)
    # Column centres in (e1, e2); heights: the filled voxels' mean, (top + bottom) / 2 + 1/2 voxel.
    centre_local = (cols + 0.5) * s
    centre_h = ((top + bottom) / 2 + 0.5) * s
    w = counts / counts.sum()
    c1, c2, ch = w @ centre_local[:, 0], w @ centre_local[:, 1], w @ centre_h
    if plane is None:
        com = c1 * e1 + c2 * e2 + ch * up
    else:
        # A point at height ch above the plane: the plane's point under (c1, c2) plus ch along up.
        foot = c1 * e1 + c2 * e2
        foot = foot - (plane.height(foot[None])[0]) * up
        com = foot + ch * up
    volume = float(counts.sum()) * s**3
    return ObjectLoad(com=com, mass=volume * config.density, volume=volume)


def _over_footprint(centres: np.ndarray, touching: np.ndarray, voxel: float) -> np.ndarray:
    """(C,) True for column centres (C, 2) within half a voxel of the convex hull of the points
    (M, 2) that touch the plane; all False when fewer than 3 do or they lie on a line."""
    if len(touching) < 3:
        return np.zeros(len(centres), dtype=bool)
    try:
        hull = ConvexHull(touching)
    except QhullError:
        return np.zeros(len(centres), dtype=bool)
    # Facets: n . x + d <= 0 inside (unit normals).
    return np.all(centres @ hull.equations[:, :2].T + hull.equations[:, 2] <= voxel / 2, axis=1)


def patch_radii(grasps: GraspSet, points: np.ndarray, *, hand: PandaHand = PANDA,
                config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) radius of each grasp's contact patch, metres: the object's points between the pads
    (within the pad's length along the approach and the finger's width across, anywhere across
    the opening) span a region of the pads' plane; the patch is the disc of the same area as
    that region's bounding rectangle (at most the whole pad), at least ``config.min_patch``."""
    n = len(grasps)
    out = np.full(n, config.min_patch)
    near = _between_pads(grasps, points, hand, config)
    if near is None:
        return out
    owner, _, local, inside = near
    owner, local = owner[inside], local[inside]
    if not len(owner):
        return out
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    np.minimum.at(lo, owner, local[:, [0, 2]])
    np.maximum.at(hi, owner, local[:, [0, 2]])
    has = np.isfinite(lo[:, 0])
    span = np.clip(hi[has] - lo[has], 0.0, None)
    span = np.minimum(span, [hand.pad_length, hand.finger_width])
    out[has] = np.maximum(np.sqrt(span[:, 0] * span[:, 1] / np.pi), config.min_patch)
    return out


def _between_pads(grasps: GraspSet, points: np.ndarray, hand: PandaHand, config: LoadConfig
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The object's points near each grasp's pads: ``(owner (M,), index (M,), local (M, 3), inside
    (M,))``, per (grasp, point) pair within the box around the pads, the grasp, the point's index
    in ``points`` (N, 3), its position in the grasp frame (approach, closing, height) and whether
    it lies within the pad's length along the approach, the finger's width across and the opening
    (plus half a voxel); None when no point is near any grasp."""
    n = len(grasps)
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if n == 0 or not len(pts):
        return None
    centre = hand.contact_centers(grasps)
    half = np.stack([np.full(n, hand.pad_length / 2), grasps.widths / 2 + config.voxel / 2,
                     np.full(n, hand.finger_width / 2)], axis=1)  # (approach, closing, height)
    lists = cKDTree(pts).query_ball_point(centre, np.linalg.norm(half, axis=1))
    sizes = np.fromiter((len(x) for x in lists), dtype=np.int64, count=n)
    if not sizes.sum():
        return None
    owner = np.repeat(np.arange(n), sizes)
    idx = np.fromiter((i for x in lists for i in x), dtype=np.int64, count=int(sizes.sum()))
    local = np.einsum("mij,mi->mj", grasps.rotations[owner], pts[idx] - centre[owner])  # (M, 3) grasp frame
    return owner, idx, local, np.all(np.abs(local) <= half[owner], axis=1)


def load_ratios(grasps: GraspSet, load: ObjectLoad, patch: np.ndarray, *, hand: PandaHand = PANDA,
                config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) load ratio ``rho`` of each grasp (module docstring): the share of its torque capacity
    the object's weight about its contact centre uses; ``patch`` (N,) the patch radii."""
    if len(grasps) == 0:
        return np.zeros(0)
    r = load.com - hand.contact_centers(grasps)
    tau = np.cross(r, [0.0, 0.0, -load.mass * GRAVITY])  # (N, 3)
    b = grasps.closings
    along = np.einsum("ij,ij->i", tau, b)
    about_b = np.abs(along)
    across = np.linalg.norm(tau - along[:, None] * b, axis=1)
    force = config.grip_force
    tau_b_max = 2 * config.torsion_factor * config.friction * force * patch
    tau_p_max = 2 * force * patch
    return about_b / tau_b_max + across / tau_p_max


def load_quality(rho: np.ndarray) -> np.ndarray:
    """(N,) ``max(0, 1 - rho)``: the share of the torque capacity left over."""
    return np.clip(1.0 - np.asarray(rho, dtype=float), 0.0, 1.0)


def ranking_factor(quality: np.ndarray, config: LoadConfig = LoadConfig()) -> np.ndarray:
    """What a score is multiplied by for a load quality (any shape): ``1 - weight + weight * q``."""
    return 1.0 - config.weight + config.weight * np.asarray(quality, dtype=float)


def load_scores(grasps: GraspSet, objects: dict[int, np.ndarray], *, plane: SupportPlane | None = None,
                mask: np.ndarray | None = None, hand: PandaHand = PANDA, normals: dict[int, np.ndarray] | None = None,
                config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) ranking scores: ``score * (1 - weight + weight * q)`` for the grasps (within ``mask``)
    on an object of ``objects`` (``{proposal id: (M, 3) its points}``), the plain score elsewhere.
    With ``normals`` (``{proposal id: (M, 3) the points' unit normals}``), also times the seating
    factor of :func:`seat_factors`."""
    out = np.array(grasps.scores, dtype=float)
    if len(grasps) == 0:
        return out
    sel = np.ones(len(grasps), dtype=bool) if mask is None else np.asarray(mask, dtype=bool).copy()
    if normals:
        out = out * seat_factors(grasps, objects, normals, mask=sel, hand=hand, config=config)
    if config.weight <= 0:
        return out
    for oid, points in objects.items():
        idx = np.flatnonzero(sel & (grasps.object_ids == oid))
        if not len(idx) or not len(points):
            continue
        load = estimate_load(points, plane=plane, config=config)
        g = grasps[idx]
        rho = load_ratios(g, load, patch_radii(g, points, hand=hand, config=config), hand=hand, config=config)
        out[idx] = out[idx] * ranking_factor(load_quality(rho), config)
        log.debug("object %d: centre of mass %s, %.3f kg; load ratios of %d grasps %.2f-%.2f", oid,
                  np.round(load.com, 3), load.mass, len(idx), float(rho.min()), float(rho.max()))
    return out


def seat_angles(grasps: GraspSet, points: np.ndarray, normals: np.ndarray, *, hand: PandaHand = PANDA,
                config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) how far, in radians, the faces under each grasp's pads are turned from its pads: per
    side of the opening, the mean of the measured unit normals (M, 3) of the object's points
    (M, 3) under that pad (within the pad's length along the approach, the finger's width across,
    inside the opening) whose normals face that pad (within ``config.seat_cone_deg`` of its
    closing direction), its angle to the closing axis; the mean over the two sides weighted by
    their numbers of such points; NaN where both sides together have fewer than
    ``config.seat_min_points``.

    A flat pad closing on a flat face turned by ``theta`` from it touches it only along an
    edge, and the squeeze turns the object in the fingers until the face lies flat on the pad:
    the object's pose in the hand changes by about ``theta`` (and the edge contacts hold it by
    little area). One point's normal (the generator's antipodal test) is noisy on depth-camera
    data; the mean over the pad's patch is what the pad meets. Where a side's points span a
    patch, the angle is the average of that of their mean normal and that of the plane fitted
    to them.

    Normals blended over an edge are not trusted (:func:`edge_points`): where the faces of an
    edge lie on either side of the closing axis (a bowl's flared wall and its rim's top, a
    handle's end and its top), the blended normals turn through the closing direction and
    their mean reads the pad nearly square to a face turned 26-40 deg from it. So a side's
    face is measured from its points away from any edge; a side whose points are all edge
    points presses an edge, and its angle is the mean of its points' own angles (what the
    faces meeting there are turned by, which no longer cancel across the axis)."""
    n = len(grasps)
    out = np.full(n, np.nan)
    near = _between_pads(grasps, points, hand, config)
    if near is None:
        return out
    owner, idx, local, inside = near
    nrm = np.asarray(normals, dtype=float).reshape(-1, 3)
    nl = np.einsum("mij,mi->mj", grasps.rotations[owner], nrm[idx])  # the normals in the grasp frame
    # Only the points under some pad need to be tested (a tray's 13 000 points: 50-90 ms for all).
    under, back = np.unique(idx, return_inverse=True)
    edge = edge_points(points, nrm, radius=config.seat_edge_radius, turn_deg=config.seat_edge_turn_deg,
                       at=under)[back.ravel()]
    cone = np.cos(np.radians(config.seat_cone_deg))
    total = np.zeros(n)
    sides = np.zeros(n)
    for s in (1.0, -1.0):
        # The pad on side s closes towards -s along the closing axis: the face it meets has its
        # outward normal towards +s.
        keep = inside & (s * local[:, 1] > 0) & (s * nl[:, 1] >= cone)
        face = keep & ~edge
        count = np.bincount(owner[keep], minlength=n)
        on_face = np.bincount(owner[face], minlength=n)
        mean = np.zeros((n, 3))
        np.add.at(mean, owner[face], nl[face])
        theta = np.arccos(np.clip(s * mean[:, 1] / np.maximum(np.linalg.norm(mean, axis=1), 1e-12), -1.0, 1.0))
        # The face's plane through the points themselves (the normal of least spread): a second
        # measure, independent of how the normals were estimated. Where a side's face points span
        # a patch (not a line), the two are averaged.
        fit = _plane_normals(owner[face], local[face], n)
        theta_fit = np.arccos(np.clip(np.abs(fit[:, 1]), 0.0, 1.0))
        theta = np.where(np.isfinite(fit[:, 0]), (theta + theta_fit) / 2, theta)
        # A side with edge points only presses the edge: its points' own angles, averaged (their
        # mean normal would cancel where the edge's faces lie on either side of the closing axis).
        rim = keep & edge
        own = np.bincount(owner[rim], weights=np.arccos(np.clip(s * nl[rim, 1], -1.0, 1.0)), minlength=n)
        theta = np.where(on_face > 0, theta, own / np.maximum(count - on_face, 1))
        ok = count > 0
        total[ok] += count[ok] * theta[ok]
        sides += count
    seen = sides >= max(config.seat_min_points, 1)
    out[seen] = total[seen] / sides[seen]
    return out


def edge_points(points: np.ndarray, normals: np.ndarray, *, radius: float, turn_deg: float,
                at: np.ndarray | None = None) -> np.ndarray:
    """Whether an object's points (M, 3) lie at an edge: a point within ``radius`` metres has a unit
    normal (of ``normals`` (M, 3)) turned from its own by more than ``turn_deg`` (and less than
    ``180 - turn_deg``: the other face of a part thinner than ``radius``, a thin wall's or a fork's,
    faces the other way without an edge between). Such a point's normal was estimated over the
    edge and blends its faces'. (M,) for every point, or (K,) for the indices ``at`` (K,) only."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=float).reshape(-1, 3)
    at = np.arange(len(pts)) if at is None else np.asarray(at, dtype=np.int64)
    out = np.zeros(len(at), dtype=bool)
    if len(pts) < 2 or not len(at) or radius <= 0:
        return out
    lists = cKDTree(pts).query_ball_point(pts[at], radius)
    sizes = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(at))
    owner = np.repeat(np.arange(len(at)), sizes)
    other = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(sizes.sum()))
    c = np.einsum("ij,ij->i", nrm[at[owner]], nrm[other])
    limit = np.cos(np.radians(turn_deg))
    turned = (c < limit) & (c > -limit)
    out[np.unique(owner[turned])] = True
    return out


def _plane_normals(owner: np.ndarray, local: np.ndarray, n: int, min_points: int = 6,
                   min_spread: float = 0.003) -> np.ndarray:
    """(n, 3) unit normal of the plane fitted (least squares) to each owner's points (M, 3), NaN
    where it has fewer than ``min_points`` or they lie on a line (second spread under
    ``min_spread`` metres, standard deviation)."""
    out = np.full((n, 3), np.nan)
    count = np.bincount(owner, minlength=n).astype(float)
    ok = count >= min_points
    if not ok.any():
        return out
    s1 = np.zeros((n, 3))
    np.add.at(s1, owner, local)
    s2 = np.zeros((n, 3, 3))
    np.add.at(s2, owner, local[:, :, None] * local[:, None, :])
    c = np.maximum(count[ok], 1.0)
    mean = s1[ok] / c[:, None]
    cov = s2[ok] / c[:, None, None] - mean[:, :, None] * mean[:, None, :]
    w, v = np.linalg.eigh(cov)
    good = np.sqrt(np.clip(w[:, 1], 0.0, None)) >= min_spread
    normal = v[:, :, 0]
    res = np.full((int(ok.sum()), 3), np.nan)
    res[good] = normal[good]
    out[ok] = res
    return out


def seat_quality(theta: np.ndarray, config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) ``max(0, 1 - tan(theta) / friction)`` for face angles ``theta`` (radians; NaN, no
    measured face under the pads: quality 0): the generator's antipodal quality
    ``1 - mu_needed / mu`` with the friction a face turned by ``theta`` needs (``tan theta``),
    measured over the pads' patch. A grasp with no measured face under its pads shows nothing
    it would seat on (its pads over unseen space or past the object), so it ranks as a face at
    the friction limit does, not above every measured one."""
    theta = np.asarray(theta, dtype=float)
    q = 1.0 - np.tan(np.clip(np.nan_to_num(theta, nan=np.pi / 2), 0.0, np.pi / 2 - 1e-6)) / config.friction
    return np.clip(q, 0.0, 1.0)


def seat_factors(grasps: GraspSet, objects: dict[int, np.ndarray], normals: dict[int, np.ndarray], *,
                 mask: np.ndarray | None = None, hand: PandaHand = PANDA,
                 config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(N,) what each grasp's score is multiplied by for how its pads seat
    (``1 - seat_weight + seat_weight * seat_quality``) on its object of ``objects`` / ``normals``
    (``{proposal id: (M, 3)}``, points and unit normals), for the grasps within ``mask``; 1
    elsewhere and with ``config.seat_weight`` 0."""
    out = np.ones(len(grasps))
    if config.seat_weight <= 0 or len(grasps) == 0:
        return out
    sel = np.ones(len(grasps), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    for oid, points in objects.items():
        idx = np.flatnonzero(sel & (grasps.object_ids == oid))
        if not len(idx) or not len(points) or oid not in normals:
            continue
        theta = seat_angles(grasps[idx], points, normals[oid], hand=hand, config=config)
        out[idx] = 1.0 - config.seat_weight + config.seat_weight * seat_quality(theta, config)
        log.debug("object %d: pads' face angles of %d grasps: %d measured, median %.1f deg", oid, len(idx),
                  int(np.isfinite(theta).sum()), float(np.degrees(np.nanmedian(theta))) if np.isfinite(theta).any()
                  else float("nan"))
    return out


def pair_load_quality(left: GraspSet, right: GraspSet, load: ObjectLoad, patch_left: np.ndarray,
                      patch_right: np.ndarray, *, hand: PandaHand = PANDA,
                      config: LoadConfig = LoadConfig()) -> np.ndarray:
    """(L, R) load quality of two hands holding one object: ``max(0, 1 - rho)`` with ``rho`` the
    weight times the horizontal distance of the centre of mass from the segment between the two
    contact centres, over the two grasps' torsional bounds together (the conservative bound: the
    friction alone resists it)."""
    cl = hand.contact_centers(left)[:, None, :2]
    cr = hand.contact_centers(right)[None, :, :2]
    g = load.com[:2]
    seg = cr - cl
    length2 = np.maximum(np.einsum("lrk,lrk->lr", seg, seg), 1e-12)
    t = np.clip(np.einsum("lrk,lrk->lr", g - cl, seg) / length2, 0.0, 1.0)
    d = np.linalg.norm(cl + t[..., None] * seg - g, axis=-1)
    bound = 2 * config.torsion_factor * config.friction * config.grip_force
    capacity = bound * (np.asarray(patch_left)[:, None] + np.asarray(patch_right)[None, :])
    return load_quality(load.mass * GRAVITY * d / capacity)
