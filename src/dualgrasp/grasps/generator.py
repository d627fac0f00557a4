"""The built-in 6-DoF antipodal grasp generator for the Panda hand (CPU, numpy/scipy).

For every object proposal:

1. **Antipodal pairs.** Sample contact points on the object; pair each with the object
   points within the gripper's reach that pass Nguyen's test: both contact normals
   within ``arctan(mu)`` of the line between the contacts. The pair's antipodal quality
   is GraspNet's: ``mu_needed = tan(max angle)``, the smallest friction that still closes.
2. **Hand poses.** The closing axis is the line between the contacts; the approach
   turns around it in ``orientations`` steps; for each, the hand is pushed in along the
   approach through ``insertions`` (how far the fingertips pass the contacts) and the
   deepest collision-free one is kept (GPD's hand search does the same).
3. **Collisions** against the whole scene cloud, background and other objects included:
   the fingers and the top of the hand (exact point-in-box tests on the fused points,
   boxes inflated by ``collision_margin``), the rest of the hand body and the approach
   corridor behind it (covering spheres against the exact nearest point: conservative),
   the support plane (every box corner must stay above it), and, given the views, the
   space no camera has seen: a point of the fingers or the top of the hand that lies
   behind the measured surface in every view that covers it is in an object's shadow,
   where the unseen back of that object may be, and counts as a collision.
4. **Score** = antipodal quality x (0.5 + 0.5 x how full the space between the fingers
   is, from the number of object points there).
5. **Real depth** (one view, noise): objects with almost no visible antipodal pair are
   completed with a box whose unseen faces become virtual object points
   (:mod:`dualgrasp.grasps.completion`; beyond that box, the object's shadow is free); the
   hand opens over the object's own points near the contact line (thick, noisy surfaces);
   isolated and veil points (flying pixels) block the fingers only several together.
6. **Sparse objects**: an object left with some but fewer than ``densify_min_grasps`` grasps is
   searched again with more contacts and approach directions (the same tests); both searches are kept.

Grasps carry the id of their proposal. Everything is vectorised over all hypotheses.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.geometry.fusion import SceneCloud, depth_edges
from dualgrasp.geometry.proposals import SceneProposals, SupportPlane
from dualgrasp.grasps.completion import CompletedBox, RoundSection, complete_boxes, fit_round_sections
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand
from dualgrasp.geometry.transforms import invert
from dualgrasp.scene import Observation

__all__ = ["GraspConfig", "GenerationStats", "REJECTION_STAGES", "generate_grasps", "antipodal_pairs",
           "on_real_surface", "possible_obstacles", "pads_hold", "round_bodies_hold",
           "round_sections"]

log = logging.getLogger(__name__)

#: The hand-search tests in the order their rejections are counted (:attr:`GenerationStats.rejected`; the plane,
#: which needs no point, first, though the search applies it after the point-in-box tests).
REJECTION_STAGES = ("plane", "fingers", "pads", "body", "shadow")
#: The statistics of a search with nothing to search: (hypotheses, collision-free, pairs, rejected per stage).
_NO_STATS = (0, 0, 0, np.zeros(len(REJECTION_STAGES), dtype=np.int64))


@dataclass(frozen=True)
class GraspConfig:
    """Options of :func:`generate_grasps`.

    Attributes:
        friction: Friction coefficient ``mu`` of the antipodal test.
        samples_per_object: Contact points sampled per object, spread over space (one per
            ``sample_cell`` cell first, so thin parts get their share).
        sample_cell: Cell edge of that spatial spread, metres.
        partners_per_sample: Best antipodal partners kept per sampled contact.
        orientations: Approach directions around each closing axis (over 360 deg).
        insertions: How far the fingertips pass the contacts, metres, shallow to deep.
        clearance: Opening beyond the contact distance on each side, metres.
        min_width: Contacts closer than this are not a grasp, metres.
        collision_margin: Finger boxes are inflated by this, metres (half a voxel covers
            the surface between the fused points).
        palm_margin: The top of the hand body is inflated by this, metres: the hand is
            wide, and an object edge it meets is often just out of view of the cameras.
        plane_margin: Every hand box corner must stay this far above the support plane.
        plane_insertion: A hand pose approaching the support plane also tries the deepest
            insertion the plane allows (its hand boxes ``plane_margin`` above it), in place of
            the first insertion of ``insertions`` that goes beyond it: on an object lying on the
            table (a fork's grip, 18 mm high) the contacts sit near its top edge, the fixed
            steps stop the fingertips 9-15 mm up and the pads hold a few millimetres of it.
        table_band: Points on no object closer than this to the plane are the table,
            left to the plane test (real depth spreads a table over several millimetres).
        nms_translation: NMS distance, metres (0 disables NMS).
        nms_rotation_deg: NMS angle, degrees.
        max_grasps: Keep at most this many grasps (best first); None keeps all.
        box_fallback: Objects on which no antipodal grasp survives (thin or dark objects
            whose sides the cameras barely saw, so their normals cannot be trusted) get
            grasps from their oriented box instead: closing across the box's shorter
            horizontal side, approach from above (tilted up to 30 deg), the same collision
            checks, scored ``box_quality`` x fill.
        box_quality: Quality given to those box grasps (antipodal grasps score 0-1).
        box_grasp_depth: Box grasps on objects taller than twice this hold them this far
            below their top (the fingers are 5.4 cm long; deeper, the hand meets the top).
        enclosure_samples: Points per object for GPD-style enclosure grasps, which straddle
            the points between the fingers without needing the opposite contact's normal
            (handles and rims whose far side no camera sees); 0 disables them.
        enclosure_quality: Quality given to enclosure grasps.
        enclosure_elongation: The neighbourhood must spread this many times more (variance)
            along the part's axis than across it.
        enclosure_radius: Radius of that neighbourhood, metres (also bounds what the
            fingers straddle).
        silhouette_jump: A depth edge, as the fusion's edge filter finds it (keep it equal to
            the :class:`~dualgrasp.geometry.fusion.FusionConfig` ``edge_jump`` the cloud was
            fused with): a pixel whose 3x3 neighbourhood spans more than this times its
            depth. Where an enclosure grasp's measured points end, on a side no face is
            seen, at such an edge in some view (the camera saw past the part there, and the
            fusion dropped the pixels next to the jump), its fingers open one voxel more on
            each side (0: never).
        shadow_tolerance: A point is in a view's shadow when it is this far (metres)
            behind the depth measured at its pixel.
        shadow_spacing: Spacing of the test points inside the hand boxes for the shadow test.
        shadow_support_drops: A shadow test point counts as free when some view saw through
            the space these distances (metres) directly below it, or saw the support plane
            right under it: an object standing on the table there would fill that column, so
            only an overhang can hide there (the unseen side of a handle, the space under a
            lid's rim). Empty: all unseen space is a collision.
        completion: Complete the unseen back of objects on which the visible points give
            fewer than ``completion_min_pairs`` antipodal pairs (one view sees only a front):
            a robust gravity-aligned box is fitted to the visible points and its unseen
            faces become virtual object points (contacts and collisions); the camera shadow
            of a completed object beyond its box counts as free. See
            :mod:`dualgrasp.grasps.completion`.
        completion_min_pairs: Objects with fewer visible antipodal pairs are completed.
        completion_spacing: Spacing of the virtual points, metres.
        completion_trim: Quantile trimmed off each side of the box fit (flying pixels).
        completion_pad: The completed box is grown by this on every side but the bottom
            (the visible points fall short of the true faces).
        completion_circle_residual: Objects whose footprint a circle fits this well (median
            residual, metres) are completed as upright cylinders instead of boxes (0: boxes
            only). The same bound finds the upright round bodies (any size, robust to a handle)
            on which :func:`round_bodies_hold` runs the pads tests on the fitted circle; 0 turns
            that off too.
        completion_quality: Factor on the quality for each virtual contact of a pair.
        completion_cone_deg: The contact line must be within this of a virtual contact's
            normal (the completed face is an assumption: no grazing contact on it).
        completion_min_grasps: A completed object left with fewer grasps also gets the box
            grasps of its completed box (across its shorter side, from above).
        collision_min_points: Stray points (fewer than ``stray_neighbours`` neighbours within
            ``stray_radius``, or veil points, see ``veil_angle_deg``: flying pixels, edge
            noise) block the fingers / top of the hand only when at least this many of them
            lie there, and are left out of the hand-body test; any other point blocks on its
            own. 1 disables the stray tests.
        adapt_width: Open the hand over the object's own points within a finger's width of
            the contact line (noise and mixed pixels make real surfaces thick), up to the
            maximum opening, re-centred along the closing axis; the line stays the same.
        adapt_width_max: ... by at most this beyond each contact (a surface thickened by noise
            and the mixed pixels behind depth edges, about a centimetre at 0.5-1 m from
            structured-light and stereo sensors); object points farther out along the line
            belong to another surface and stay obstacles.
        stray_radius: Neighbourhood radius of that stray-point test, metres.
        stray_neighbours: Fewer neighbours than this make a point stray (0 disables it).
        veil_angle_deg: Points whose surface, in every view that measured them, is seen at
            more than this angle from its normal (nearly along the ray: the veil of mixed
            pixels behind depth edges) are stray too (0 disables it; needs the views).
        densify_min_grasps: Objects with some grasps but fewer than this (after NMS) get a
            second, denser search (0 disables it; not for a ``focus`` call; an object with none
            is boxed in, not under-sampled): ``densify_factor`` times the contact
            samples, enclosure samples and approach orientations, the same tests; the
            grasps of both searches are kept (NMS merges the repeats).
        densify_factor: How much denser that search is.
        min_engagement: The grasped object's measured points between the fingers must span at
            least this far along the approach inside the pads (the last ``pad_length`` of the
            fingers, the only part of a Panda finger that is flat on its inner side), metres.
            Half the 18 mm pad: a grasp that holds the object only with its fingertips' last
            few millimetres, or whose insertion took the object past the pads onto the part
            of the finger that slopes away, is lost to a few millimetres of depth error or
            squeezed out on closing. 0 disables it and the slope test.
        pad_slope: Closing pads touch the object first where it is widest inside them; on
            each side, the object's extent across the closing axis (its measured points) in the
            pads' tip half must not exceed that in their back half by more than ``friction``
            times the half pad: a surface that widens towards the fingertips more steeply than
            the friction cone (a pair on the near half of a round body) is squeezed out of the
            fingers on closing. Needs ``min_engagement`` > 0.
        shallow_factor: What failing those tests costs: a hand pose whose collision-free
            insertions all fail them keeps its deepest at this factor of its score, so the
            grasps that pass rank first (0: it is rejected, stage ``pads``). A grasp that fails
            them on a round body's fitted circle (:func:`round_bodies_hold`) pays the same
            factor again after NMS (0: it is dropped). A preference: as
            a rejection the tests left regions without a grasp (docs/grasps.md, "The pads on
            the object").
    """

    friction: float = 0.5
    samples_per_object: int = 300
    sample_cell: float = 0.015
    partners_per_sample: int = 2
    orientations: int = 8
    insertions: tuple[float, ...] = (0.003, 0.009, 0.018, 0.027)
    clearance: float = 0.008
    min_width: float = 0.004
    collision_margin: float = 0.0025
    palm_margin: float = 0.005
    plane_margin: float = 0.005
    plane_insertion: bool = True
    table_band: float = 0.01
    nms_translation: float = 0.005
    nms_rotation_deg: float = 10.0
    max_grasps: int | None = None
    box_fallback: bool = True
    enclosure_samples: int = 100
    enclosure_quality: float = 0.5
    enclosure_elongation: float = 3.0
    enclosure_radius: float = 0.03
    silhouette_jump: float = 0.04
    box_quality: float = 0.25
    box_grasp_depth: float = 0.025
    shadow_tolerance: float = 0.01
    shadow_spacing: float = 0.008
    shadow_support_drops: tuple[float, ...] = (0.01, 0.02, 0.04)
    completion: bool = True
    completion_min_pairs: int = 40
    completion_spacing: float = 0.005
    completion_trim: float = 0.01
    completion_pad: float = 0.005
    completion_circle_residual: float = 0.003
    completion_quality: float = 0.8
    completion_cone_deg: float = 10.0
    completion_min_grasps: int = 20
    completed_box_grasps: bool = True
    collision_min_points: int = 3
    stray_radius: float = 0.0125
    stray_neighbours: int = 4
    veil_angle_deg: float = 75.0
    adapt_width: bool = False
    adapt_width_max: float = 0.01
    densify_min_grasps: int = 20
    densify_factor: int = 2
    min_engagement: float = 0.009
    pad_slope: bool = True
    shallow_factor: float = 0.25


@dataclass(frozen=True)
class GenerationStats:
    """What :func:`generate_grasps` did (for logs and benchmarks).

    Attributes:
        hypotheses: Hand poses evaluated (pairs x orientations x insertions).
        pairs: Contact pairs searched (antipodal pairs, plus box-fallback pairs).
        collision_free: Hand poses (pair x orientation) with a collision-free insertion.
        returned: Grasps returned after NMS and the cap.
        per_object: Returned grasps per proposal id.
        rejected: Hand poses (pair x orientation) left with no free insertion, per test, by
            the first test that left them none, in this order: ``plane`` (a box corner below
            the support plane: needs no point, so it is counted first), ``fingers`` (the
            fingers and the top of the hand against the cloud and completed points), ``pads``
            (only with ``shallow_factor`` 0), ``body`` (hand body and approach corridor),
            ``shadow`` (space no camera has seen); keys :data:`REJECTION_STAGES`.
        seconds: Wall time.
    """

    hypotheses: int = 0
    pairs: int = 0
    collision_free: int = 0
    returned: int = 0
    per_object: dict[int, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def _near(points: np.ndarray, focus: np.ndarray | None, radius: float = 0.01) -> np.ndarray | None:
    """Indices of ``points`` within ``radius`` of any focus point (None: no focus)."""
    if focus is None:
        return None
    if len(focus) == 0:
        return np.zeros(0, dtype=np.int64)
    d, _ = cKDTree(focus).query(points, k=1, distance_upper_bound=radius)
    return np.flatnonzero(np.isfinite(d))


def _stratified_samples(points: np.ndarray, n: int, cell: float, rng: np.random.Generator,
                        allowed: np.ndarray | None = None) -> np.ndarray:
    """Up to ``n`` point indices spread over space: one random point per occupied cell of
    edge ``cell`` (in random cell order), then random extra points if cells are fewer.
    ``allowed`` restricts the choice to those indices.

    Uniform sampling over points starves thin parts (a pot's handles are a few per cent of
    its points but a good share of where it can be grasped); over space they get their share.
    """
    if allowed is not None:
        if len(allowed) == 0:
            return np.zeros(0, dtype=np.int64)
        return allowed[_stratified_samples(points[allowed], n, cell, rng)]
    m = len(points)
    if m <= n:
        return np.arange(m)
    keys = np.floor(points / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    order = rng.permutation(m)
    # The first point of each cell in a random order of points is a random member of that cell.
    _, first = np.unique(inverse[order], return_index=True)
    picks = order[first]
    picks = picks[rng.permutation(len(picks))]
    if len(picks) >= n:
        return np.sort(picks[:n])
    rest = np.setdiff1d(np.arange(m), picks)
    extra = rng.choice(rest, size=n - len(picks), replace=False)
    return np.sort(np.concatenate([picks, extra]))


def antipodal_pairs(points: np.ndarray, normals: np.ndarray, samples: np.ndarray, tree: cKDTree, *,
                    max_distance: float, min_distance: float, friction: float, partners: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Antipodal contact pairs from sampled contacts.

    Args:
        points, normals: (N, 3) object points and outward unit normals.
        samples: (S,) indices of the sampled first contacts.
        tree: k-d tree of ``points``.
        max_distance, min_distance: Range of the contact distance.
        friction: ``mu``; both normals must lie within ``arctan(mu)`` of the contact line.
        partners: Best partners kept per sample (lowest ``mu_needed``).

    Returns:
        ``(i, j, mu_needed)``: first and second contact indices into ``points`` and the
        smallest friction coefficient for which the pair is in force closure.
    """
    if len(samples) == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.zeros(0)
    sample_tree = cKDTree(points[samples])
    sdm = sample_tree.sparse_distance_matrix(tree, max_distance, output_type="ndarray")
    si, j, d = sdm["i"], sdm["j"], sdm["v"]
    keep = d >= min_distance
    si, j, d = si[keep], j[keep], d[keep]
    i = samples[si]
    line = (points[j] - points[i]) / d[:, None]
    # The first finger pushes along -n_i, the second along -n_j: -n_i and +line, +n_j and
    # +line must each be within the friction cone.
    cos_i = -np.einsum("ij,ij->i", normals[i], line)
    cos_j = np.einsum("ij,ij->i", normals[j], line)
    cos_min = np.minimum(cos_i, cos_j)
    ok = cos_min >= 1.0 / np.sqrt(1.0 + friction**2)
    i, j, si, cos_min = i[ok], j[ok], si[ok], cos_min[ok]
    mu_needed = np.sqrt(np.maximum(1.0 - cos_min**2, 0.0)) / np.maximum(cos_min, 1e-9)
    # Best partners per sample: sort by (sample, mu) and keep the first few of each run.
    order = np.lexsort((mu_needed, si))
    si, i, j, mu_needed = si[order], i[order], j[order], mu_needed[order]
    starts = np.r_[0, np.flatnonzero(np.diff(si)) + 1]
    rank = np.arange(len(si)) - np.repeat(starts, np.diff(np.r_[starts, len(si)]))
    best = rank < partners
    return i[best], j[best], mu_needed[best]


def _perpendicular_basis(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (N, 3) e1, e2 with (b, e1, e2) right-handed; e1 as close to +z as possible.

    Approach k = 0 then points along -e1... see :func:`_approach`: starting near "from above"
    makes the orientation set symmetric about the vertical.
    """
    up = np.array([0.0, 0.0, 1.0])
    e1 = up - (b @ up)[:, None] * b
    small = np.linalg.norm(e1, axis=1) < 1e-6
    e1[small] = np.cross(b[small], [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(b, e1)
    return e1, e2


def _enclosure_grasps(pts, normals, labels, cloud, proposals: SceneProposals, ids: list[int], config: GraspConfig,
                      hand: PandaHand, views: Observation | None, rng: np.random.Generator,
                      focus: np.ndarray | None = None, *, casters=None, obstacle_ok=None):
    """GPD-style grasps around thin parts: no opposite contact normal needed.

    At a sampled surface point, the part's local axis is the direction along which its
    neighbourhood spreads most across the surface (along a handle); the fingers close
    across that axis and straddle the points that lie between them, approaching against
    the normal. This finds the handles and rims whose far side no camera sees, where the
    antipodal test has no second contact.
    """
    p1s, p2s, owners = [], [], []
    reach = hand.max_width - 2 * config.clearance
    k_max = 160
    edges = None if views is None or config.silhouette_jump <= 0 else \
        [depth_edges(view.depth, config.silhouette_jump) for view in views.views]
    for oid in ids:
        members = np.flatnonzero(labels == oid)
        if len(members) < 10:
            continue
        obj = pts[members]
        nrm = normals[members]
        tree = cKDTree(obj)
        samples = _stratified_samples(obj, config.enclosure_samples, config.sample_cell, rng,
                                      allowed=_near(obj, focus))
        # Vectorised over samples: up to k_max neighbours each, padded where fewer.
        dist, nb = tree.query(obj[samples], k=min(k_max, len(obj)), distance_upper_bound=config.enclosure_radius)
        present = np.isfinite(dist)
        nb = np.where(present, nb, 0)
        q = obj[nb] - obj[samples][:, None, :]                     # (S, k, 3)
        n = nrm[samples]                                            # (S, 3)
        flat = q - np.einsum("skd,sd->sk", q, n)[..., None] * n[:, None, :]
        flat *= present[..., None]
        cov = np.einsum("ski,skj->sij", flat, flat)
        w, v = np.linalg.eigh(cov)
        axis = v[:, :, 2]
        # The fingers close squared to the part's faces: across the axis and along a face the
        # neighbourhood's normals share, not the sampled point's own normal where that lies
        # between faces. On a thin bar with a square section a sample near an edge has a normal
        # blended between two faces, and closing along it pinches the bar by its opposite edges,
        # whose normals lie up to 45 deg off the closing axis, outside the friction cone: the
        # squeeze pushes it out of the fingers.
        nn = nrm[nb] * present[..., None]
        nn = nn - np.einsum("skd,sd->sk", nn, axis)[..., None] * axis[:, None, :]
        nn /= np.maximum(np.linalg.norm(nn, axis=2, keepdims=True), 1e-12)
        # A face: a direction where the neighbourhood's normals concentrate, a neighbour's
        # normal that others share (within 15 deg) at least as often as any normal within 15
        # deg of it is shared (a peak of that count), and at least half as often as the most
        # shared one; the sample takes the face nearest its own normal (a point on a face keeps
        # its face, one near an edge takes the nearer of the two), refined as the mean of the
        # normals that share it. Without the peak, normals blended over an edge, which turn
        # continuously from one face to the other, passed as faces wherever enough of them
        # lay within 15 deg of one another, and an edge sample took one of those (a fork's
        # handle lying on the table, a tray's handle: closings 15-25 deg off its faces).
        agree = (nn @ nn.transpose(0, 2, 1) >= np.cos(np.radians(15.0))) & present[:, None, :]
        support = np.where(present, agree.sum(axis=2), -1).astype(np.int16)  # at most k_max
        peak = support >= np.where(agree, support[:, None, :], np.int16(-1)).max(axis=2)
        faces = peak & (support >= 0.5 * support.max(axis=1, keepdims=True))
        n_perp = n - np.einsum("sd,sd->s", n, axis)[:, None] * axis
        best = np.argmax(np.where(faces, np.einsum("skd,sd->sk", nn, n_perp), -np.inf), axis=1)
        share = agree[np.arange(len(best)), best]
        face = np.einsum("sk,skd->sd", share.astype(float), nn)
        face /= np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-12)
        face *= np.where(np.einsum("sd,sd->s", face, n) < 0, -1.0, 1.0)[:, None]
        n = np.where(np.linalg.norm(face, axis=1, keepdims=True) > 0.5, face, n)
        b = np.cross(axis, -n)
        bn = np.linalg.norm(b, axis=1)
        # Only along elongated parts (bars, handles, rims, edges): a blob has no axis to
        # close across, and its unseen side may reach beyond what the fingers straddle.
        ok = (present.sum(axis=1) >= 6) & (w[:, 2] >= config.enclosure_elongation * np.maximum(w[:, 1], 1e-12)) \
            & (bn > 1e-6)
        b = b / np.maximum(bn, 1e-12)[:, None]
        # Points under the fingers: within half a finger width of the sample along the axis
        # and within the finger length along the approach (-n).
        along = np.einsum("skd,sd->sk", q, axis)
        depth = -np.einsum("skd,sd->sk", q, n)
        slab = present & (np.abs(along) <= hand.finger_width / 2) & (depth >= -0.005) & (depth <= hand.finger_length)
        across = np.einsum("skd,sd->sk", q, b)
        lo = np.where(slab, across, np.inf).min(axis=1)
        hi = np.where(slab, across, -np.inf).max(axis=1)
        span = hi - lo
        ok &= (slab.sum(axis=1) >= 3) & (span <= reach) & (span >= config.min_width)
        # Also where both sides face the fingers in view: closing squared to the faces, the
        # grasp presses the two faces the neighbourhood's normals share (quality 0.5, above the
        # antipodal grasps of lower quality). Left to the antipodal test, small handles (a
        # cup's 1.3 cm bar, a pot's) were left with no grasp the reasoner's cells could reach.
        # On a side no face is seen, the part may reach up to a voxel beyond its last measured
        # point where that point lies at a silhouette: the fusion's edge filter drops the
        # pixels on both sides of a depth jump, so where a camera saw past the part's edge the
        # cloud ends short of it (a raised bar's top, seen from its front, ends one 5 mm voxel
        # short of its back edge, where the far finger met it). There the fingers open one
        # voxel more on each side, as the clearance is added: a margin for what was not
        # measured, not a new estimate of the part, so the closing stays centred on the
        # measured points (and on the cell the reasoner chose them in). Only there: where the
        # depth does not jump (a bar's underside against the table, a side hidden by the part
        # itself) the cloud holds what the cameras measured up to the edge, and wider fingers
        # would only meet the table or a neighbour.
        facing = slab & (np.abs(np.einsum("skd,sd->sk", nrm[nb], b)) > 0.5)
        seen_lo = np.any(facing & (across < lo[:, None] + 0.005), axis=1)
        seen_hi = np.any(facing & (across > hi[:, None] - 0.005), axis=1)
        if edges is not None:
            grow = np.zeros(len(samples), dtype=bool)
            for seen, sign in ((seen_lo, -1.0), (seen_hi, 1.0)):
                pick = np.flatnonzero(ok & ~seen & ~grow)
                if not len(pick):
                    continue
                # The last measured point on that side (the slab's extreme across the part).
                last = np.where(slab[pick], sign * across[pick], -np.inf).argmax(axis=1)
                grow[pick] = _at_depth_edge(obj[nb[pick, last]], sign * b[pick], cloud.voxel_size, views, edges,
                                            config.shadow_tolerance)
            lo = np.where(grow, lo - cloud.voxel_size, lo)
            hi = np.where(grow, hi + cloud.voxel_size, hi)
            ok &= hi - lo <= reach
        centre = obj[samples] + (0.5 * (lo + hi))[:, None] * b
        half = (0.5 * (hi - lo))[:, None] * b
        p1s.append((centre - half)[ok])
        p2s.append((centre + half)[ok])
        owners.append(np.full(int(ok.sum()), oid))
    p1s = [x for x in p1s if len(x)]
    p2s = [x for x in p2s if len(x)]
    if not p1s:
        return GraspSet.empty(), _NO_STATS
    p1, p2 = np.concatenate(p1s), np.concatenate(p2s)
    grasps, stats = _hand_search(pts, cloud, proposals.plane, labels, np.concatenate(owners), p1, p2,
                                 np.full(len(p1), config.enclosure_quality), config, hand, views, casters=casters,
                                 obstacle_ok=obstacle_ok)
    log.debug("enclosure grasps: %d hand poses from %d sampled points", len(grasps), len(p1))
    return grasps, stats


def _box_grasps(pts, cloud, plane: SupportPlane | None, labels, boxes: list, config: GraspConfig, hand: PandaHand,
                views: Observation | None, *, casters=None, obstacle_ok=None):
    """Grasps across the shorter horizontal side of each object's box, from above.

    ``boxes``: ``[(object id, centre (3,), axes (3, 3), extent (3,), padded)]``; ``padded``: a
    completed box, already grown by ``completion_pad`` around the measured points, which then
    needs only the collision margin on each side; a proposal's raw box the full clearance.
    """
    p1s, p2s, owners = [], [], []
    for oid, center, axes, extent, padded in boxes:
        minor = axes[:, 1]
        side = config.collision_margin if padded else config.clearance
        if extent[1] + 2 * side > hand.max_width:
            continue
        major = axes[:, 0]
        n = max(1, int(extent[0] / 0.01))
        along = (np.arange(n) + 0.5) / n * extent[0] - extent[0] / 2
        # Hold it at half its height, or, on a tall object, high enough that the top of the
        # hand stays clear of the object's top (contacts ``box_grasp_depth`` below it).
        up = axes[:, 2]
        top = center @ up + extent[2] / 2
        lift = max(0.0, (top - config.box_grasp_depth) - center @ up)
        centre = center + lift * up + along[:, None] * major
        half = extent[1] / 2
        p1s.append(centre - half * minor)
        p2s.append(centre + half * minor)
        owners.append(np.full(n, oid))
    if not p1s:
        return GraspSet.empty(), _NO_STATS
    p1, p2, oid = np.concatenate(p1s), np.concatenate(p2s), np.concatenate(owners)
    # Orientations about the closing axis near "from above": the approach basis starts
    # at e1 (closest to +z), so pi is straight down.
    tilt = np.radians([-30.0, -15.0, 0.0, 15.0, 30.0])
    grasps, stats = _hand_search(pts, cloud, plane, labels, oid, p1, p2,
                                 np.full(len(p1), config.box_quality), config, hand, views,
                                 orientations=np.pi + tilt, casters=casters, obstacle_ok=obstacle_ok)
    log.info("box grasps for %d objects: %d", len(boxes), len(grasps))
    return grasps, stats


def _shadow_probes(hand: PandaHand, spacing: float) -> np.ndarray:
    """Test points (Q, 4) inside the fingers and the top of the hand: x, y, z in the hand
    frame at max width, and 1 for finger points (which move with the opening) else 0."""
    out = []
    for bx in hand.boxes(hand.max_width):
        if bx.name.startswith(("finger", "proximal", "palm_top")):
            # The wide top of the hand gets half the density: it is 20 cm long.
            step = 2 * spacing if bx.name == "palm_top" else spacing
            n = np.maximum(1, np.ceil((bx.hi - bx.lo) / step).astype(int))
            axes = [bx.lo[k] + (bx.hi[k] - bx.lo[k]) * (np.arange(n[k]) + 0.5) / n[k] for k in range(3)]
            g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            moves = 0.0 if bx.name == "palm_top" else 1.0
            out.append(np.c_[g, np.full(len(g), moves)])
    return np.concatenate(out)


def _in_shadow(points: np.ndarray, views: Observation, tolerance: float, casters: "_Casters | None" = None
               ) -> np.ndarray:
    """(N,) True where every view that sees a point's pixel measured a surface in front of it.

    Pixels outside an image or without depth say nothing (out of view, out of range, or a
    transparent surface): only a measured surface in front of the point is evidence.
    """
    seen_free, behind_any = _view_evidence(points, views, tolerance, casters)
    return behind_any & ~seen_free


def _at_depth_edge(points: np.ndarray, outward: np.ndarray, step: float, views: Observation,
                   edges: list[np.ndarray], tolerance: float) -> np.ndarray:
    """(N,) True where, between each point (N, 3) and ``step`` metres beyond it along
    ``outward`` (N, 3, unit), some view's pixel lies on a depth edge (``edges``: per view, (H, W)
    bool, :func:`~dualgrasp.geometry.fusion.depth_edges`) and that view measured no surface more
    than ``tolerance`` in front of the probe: the camera saw the surface up to there and past it.

    A view to which the segment is hidden (behind the part's own body, a neighbour) says
    nothing of it, even where its pixel falls on the occluder's own edge. The segment is probed
    every millimetre or so (a 5 mm voxel is 4-6 pixels at 0.6 m, the edge band one pixel either
    side of the jump)."""
    out = np.zeros(len(points), dtype=bool)
    if not len(points):
        return out
    ts = np.linspace(0.0, step, max(2, int(np.ceil(step / 0.001)) + 1))
    probes = (points[:, None, :] + ts[None, :, None] * outward[:, None, :]).reshape(-1, 3)
    for view, edge in zip(views.views, edges):
        z, d, valid, u, v = _measured_depth(probes, view)
        hit = valid & edge[v, u] & (d >= z - tolerance)  # an edge pixel always has a measurement
        out |= hit.reshape(len(points), len(ts)).any(axis=1)
    return out


def _measured_depth(points: np.ndarray, view) -> tuple[np.ndarray, ...]:
    """Each point (N, 3) in one view: (its depth along the camera's z (N,), the depth measured
    at its pixel (N,), valid (N,): inside the image with a measurement, its pixel u (N,), v (N,))."""
    T = invert(view.T_base_cam)
    cam = points @ T[:3, :3].T + T[:3, 3]
    u, v, inside = view.camera.project_to_pixels(cam)
    d = view.depth[v, u]
    return cam[:, 2], d, inside & (d > 0), u, v


def _over_seen_free(points: np.ndarray, views: Observation, plane: SupportPlane, tolerance: float,
                    drops: tuple[float, ...]) -> np.ndarray:
    """(N,) True where some view saw through the space directly below a point: a ray passed
    more than ``tolerance`` in front of its measured surface at one of ``drops`` (metres) below
    the point, or reached the support plane right under it (the table seen there).

    Objects stand on the table: a standing object that filled an unseen point would fill the
    column under it too, so unseen space over seen free space holds no hidden object. Only an
    overhanging part can hide there (the unseen back of a handle, a lid's rim): a risk this
    accepts, as every test on measured points does.
    """
    h = plane.height(points)
    out = np.zeros(len(points), dtype=bool)
    for drop in (*drops, None):
        sel = np.flatnonzero(~out & ((h - drop > tolerance) if drop is not None else (h > tolerance)))
        if not len(sel):
            continue
        q = points[sel] - np.outer(h[sel] if drop is None else np.full(len(sel), drop), plane.normal)
        for view in views.views:
            z, d, valid, _, _ = _measured_depth(q, view)
            # Below: a ray passed in front of the measured surface; on the plane: it hit it there.
            seen = valid & ((z < d - tolerance) if drop is not None else (np.abs(z - d) <= tolerance))
            out[sel[seen]] = True
            sel = sel[~seen]
            q = q[~seen]
            if not len(sel):
                break
    return out


def _seen_free(points: np.ndarray, views: Observation, tolerance: float) -> np.ndarray:
    """(N,) True where some view measured a surface behind the point: a ray passed through it."""
    return _view_evidence(points, views, tolerance, None)[0]


def _view_evidence(points: np.ndarray, views: Observation, tolerance: float, casters: "_Casters | None"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(seen free (N,), behind a measured surface in some view (N,)); see :func:`_in_shadow`."""
    seen_free = np.zeros(len(points), dtype=bool)
    behind_any = np.zeros(len(points), dtype=bool)
    for vi, view in enumerate(views.views):
        z, d, valid, u, v = _measured_depth(points, view)
        behind = valid & (z > d + tolerance)
        seen_free |= valid & ~behind
        if casters is not None and np.any(behind):
            # Behind a completed object but outside its box: the box is its back, and the
            # space beyond it is taken as free.
            sel = np.flatnonzero(behind)
            behind[sel[casters.beyond(vi, points[sel], u[sel], v[sel])]] = False
        behind_any |= behind
    return seen_free, behind_any


def _body_spheres(hand: PandaHand) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (S, 3) in the hand frame, radii (S,)) covering the hand body and corridor."""
    cen, rad = [], []
    for bx in hand.boxes(hand.max_width):
        spacing = {"palm": 0.03, "corridor": 0.045}.get(bx.name)
        if spacing is not None:
            c, r = _sphere_cover(bx.lo, bx.hi, spacing)
            cen.append(c)
            rad.append(np.full(len(c), r))
    return np.concatenate(cen), np.concatenate(rad)


def _sphere_cover(lo: np.ndarray, hi: np.ndarray, spacing: float) -> tuple[np.ndarray, float]:
    """Centres (K, 3) and radius of spheres that cover the box [lo, hi]."""
    size = hi - lo
    n = np.maximum(1, np.ceil(size / spacing).astype(int))
    step = size / n
    axes = [lo[k] + step[k] * (np.arange(n[k]) + 0.5) for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, float(np.linalg.norm(step) / 2)


def _pairs(oid, members, pts, normals, config: GraspConfig, max_reach, rng, focus):
    """(oid, first contacts, second contacts, mu_needed) of one object's antipodal pairs (indices into pts)."""
    obj_pts = pts[members]
    tree = cKDTree(obj_pts)
    samples = _stratified_samples(obj_pts, config.samples_per_object, config.sample_cell, rng,
                                  allowed=_near(obj_pts, focus))
    i, j, mu = antipodal_pairs(obj_pts, normals[members], samples, tree, max_distance=max_reach,
                               min_distance=config.min_width, friction=config.friction,
                               partners=config.partners_per_sample)
    return oid, members[i], members[j], mu


def possible_obstacles(pts: np.ndarray, plane: SupportPlane | None, labels: np.ndarray,
                       config: GraspConfig) -> np.ndarray:
    """(N,) True for the points (N, 3) a hand can collide with, beyond the analytic plane test: not
    within the plane margin (less the collision margin), and not the table (on no object,
    ``labels`` -1, and within ``table_band`` of the plane: depth noise spreads a real table over
    several millimetres). All of them without a plane."""
    if plane is None:
        return np.ones(len(pts), dtype=bool)
    h = plane.height(pts)
    return (h >= config.plane_margin - config.collision_margin) & ~((labels < 0) & (h < config.table_band))


def on_real_surface(pts: np.ndarray, normals: np.ndarray, virtual: np.ndarray, config: GraspConfig,
                    views: Observation | None, voxel: float, plane: SupportPlane | None = None,
                    labels: np.ndarray | None = None) -> np.ndarray | None:
    """(N,) True for points on a real surface; None when every point counts.

    Stray: fewer than ``stray_neighbours`` neighbours (isolated flying pixels), or a veil
    point: in every view that measured it, its surface runs within ``90 - veil_angle_deg``
    degrees of parallel to the viewing ray (the mixed pixels that depth edges smear
    along the ray, behind a foreground edge).
    """
    if config.collision_min_points <= 1 or (config.stray_neighbours <= 0 and
                                             (config.veil_angle_deg <= 0 or views is None)):
        return None
    candidate = ~virtual
    if plane is not None and labels is not None:
        # The table is left to the plane test: only the points that can be obstacles.
        candidate &= possible_obstacles(pts, plane, labels, config)
    real = np.flatnonzero(candidate)
    ok = np.ones(len(pts), dtype=bool)
    if config.stray_neighbours > 0:
        counts = cKDTree(pts[~virtual]).query_ball_point(pts[real], config.stray_radius, return_length=True)
        ok[real] &= counts > config.stray_neighbours  # the point itself is counted
    if config.veil_angle_deg > 0 and views is not None:
        p, n = pts[real], normals[real]
        measured = np.zeros(len(p), dtype=bool)
        square = np.zeros(len(p), dtype=bool)
        cos_max = np.cos(np.radians(config.veil_angle_deg))
        for view in views.views:
            z, d, valid, _, _ = _measured_depth(p, view)
            here = valid & (np.abs(z - d) <= max(2 * voxel, 0.01))
            ray = p - view.T_base_cam[:3, 3]
            ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
            facing = np.abs(np.einsum("ij,ij->i", ray, n)) >= cos_max
            measured |= here
            square |= here & facing
        ok[real] &= ~measured | square
    return ok


@dataclass
class _Casters:
    """Who casts each pixel's shadow (per view, the proposal id or -1) and the completed boxes."""

    images: list[np.ndarray]
    boxes: dict[int, CompletedBox]
    margin: float

    @classmethod
    def build(cls, proposals: SceneProposals, views: Observation | None, completed: list[CompletedBox],
              margin: float) -> "_Casters | None":
        if views is None:
            return None
        images = []
        for i, view in enumerate(views.views):
            img = np.full(view.depth.shape[:2], -1, dtype=np.int64)
            for p in proposals.objects:
                vm = p.views[i] if i < len(p.views) else None
                if vm is not None and vm.mask.shape == img.shape:
                    img[vm.mask] = p.id
            images.append(img)
        return cls(images=images, boxes={cb.object_id: cb for cb in completed}, margin=margin)

    def beyond(self, view_index: int, points: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(N,) True where the pixel's object is completed and the point lies outside its box."""
        owner = self.images[view_index][v, u]
        out = np.zeros(len(points), dtype=bool)
        for oid, cb in self.boxes.items():
            sel = np.flatnonzero(owner == oid)
            if len(sel):
                out[sel] = ~cb.contains(points[sel], self.margin)
        return out


def generate_grasps(
    cloud: SceneCloud,
    proposals: SceneProposals,
    config: GraspConfig = GraspConfig(),
    *,
    rng: np.random.Generator,
    hand: PandaHand = PANDA,
    objects: list[int] | None = None,
    views: Observation | None = None,
    focus: np.ndarray | None = None,
    real_surface: np.ndarray | None = None,
    round_sections: dict[int, RoundSection] | None = None,
) -> tuple[GraspSet, GenerationStats]:
    """Antipodal grasps on every (or the given) proposal, collision-checked against the scene.

    Args:
        cloud: Fused scene cloud (normals required).
        proposals: Its object proposals and support plane.
        config: Options.
        rng: Randomness of the contact sampling.
        hand: Gripper geometry.
        objects: Proposal ids to generate for (default: all).
        views: The observation the cloud came from. With it, hand poses that reach into
            space no camera has seen (the shadow behind objects) are rejected.
        focus: Optional (M, 3) points (a grasp region): contacts are sampled only on object
            points within 1 cm of them, so a small region gets the full sample budget.
        real_surface: (N,) :func:`on_real_surface` of the cloud's points with these ``config``,
            ``views`` and ``proposals``, when already found (several calls on one cloud, as a plan
            makes); default: found here.
        round_sections: :func:`round_sections` of the cloud's points and these ``proposals`` and
            ``config``, when already fitted (as for ``real_surface``); default: fitted here.

    Returns:
        Grasps in the base frame (best first) and statistics.
    """
    t0 = time.perf_counter()
    ids = [p.id for p in proposals.objects] if objects is None else list(objects)
    if len(cloud) == 0 or not ids:
        log.warning("no object points: no grasp candidates")
        return GraspSet.empty(), GenerationStats(seconds=time.perf_counter() - t0)
    normals = cloud.normals.astype(np.float64)
    if not np.all(np.isfinite(normals)) or np.any(np.abs(np.linalg.norm(normals, axis=1) - 1) > 1e-3):
        raise ValueError("generate_grasps needs unit normals on every cloud point")
    # Which measured points are real surface (not stray, not veil) depends only on the cloud and
    # the views, not on a pass's samples or completed backs: found once for all passes (each took
    # 0.1-0.2 s on a real two-camera capture, up to eight passes).
    if real_surface is not None:
        real_ok = np.asarray(real_surface, dtype=bool)
        if real_ok.shape != (len(cloud),):
            raise ValueError(f"real_surface has shape {real_ok.shape}; expected ({len(cloud)},), one per cloud point")
    else:
        real_ok = on_real_surface(cloud.points.astype(np.float64), normals, np.zeros(len(cloud), dtype=bool), config,
                                  views, cloud.voxel_size, proposals.plane, proposals.labels)
    grasps, stats, done = _generate(cloud, normals, proposals, ids, config, rng, hand, views, focus, set(), real_ok)
    if config.completion and config.completion_min_grasps > 0 and focus is None:
        # (Not for a focused call: a small region holds few grasps whatever the object's back.)
        # Objects still short of grasps (enough visible pairs, but their hand poses reach into
        # the unseen back): a second pass completes them too, and keeps what gives more.
        have = dict(zip(*np.unique(grasps.object_ids, return_counts=True)))
        retry = [o for o in ids if o not in done and have.get(o, 0) < config.completion_min_grasps]
        if retry:
            extra, extra_stats, again = _generate(cloud, normals, proposals, retry, config, rng, hand, views, focus,
                                                  set(retry), real_ok)
            more = dict(zip(*np.unique(extra.object_ids, return_counts=True)))
            better = [o for o in again if more.get(o, 0) > have.get(o, 0)]
            if better:
                keep = ~np.isin(grasps.object_ids, better)
                grasps = GraspSet.concatenate([grasps[np.flatnonzero(keep)],
                                               extra[np.flatnonzero(np.isin(extra.object_ids, better))]])
                done = done | set(better)
            stats = tuple(x + y for x, y in zip(stats, extra_stats))
    grasps = _nms(grasps, config)
    if config.densify_min_grasps > 0 and config.densify_factor > 1 and focus is None:
        # Objects with some grasps but fewer than asked after NMS (small, cluttered or seen from
        # one side: few sampled contacts have a free hand pose) get a denser search: more
        # contacts and more approach directions about each closing axis, with the same tests;
        # the kept variant of completion (``done``) is kept. Its grasps join the first pass's
        # before the NMS. An object with no free pose at all is boxed in by its surroundings
        # (a shelf's walls and ceiling) or too large, not under-sampled: on the real captures
        # the denser search gave 5 of 27 such proposals 1-6 grasps (of the 16 holdable ones, one
        # got a single grasp), at about four times the hand poses.
        have = dict(zip(*np.unique(grasps.object_ids, return_counts=True)))
        short = [o for o in ids if 0 < have.get(o, 0) < config.densify_min_grasps]
        if short:
            f = config.densify_factor
            dense = replace(config, samples_per_object=f * config.samples_per_object,
                            enclosure_samples=f * config.enclosure_samples, orientations=f * config.orientations)
            extra, extra_stats, _ = _generate(cloud, normals, proposals, short, dense, rng, hand, views, focus,
                                              done & set(short), real_ok)
            log.info("denser search on %d objects short of %d grasps: %d more hand poses", len(short),
                     config.densify_min_grasps, len(extra))
            grasps = _nms(GraspSet.concatenate([grasps, extra]), config)
            stats = tuple(x + y for x, y in zip(stats, extra_stats))
    if len(grasps):
        # Round bodies: the pads tests and the fingers' clearance on the circle the body's side
        # fits, not only on its measured front (round_bodies_hold); a failure costs what the pads
        # tests' does (after NMS: the grasps are the same, only their order moves).
        weak = ~round_bodies_hold(grasps, cloud.points, proposals.labels, config, plane=proposals.plane, hand=hand,
                                  sections=round_sections)
        if weak.any():
            log.debug("round bodies: %d of %d grasps do not hold them", int(weak.sum()), len(grasps))
            if config.shallow_factor > 0:
                grasps = replace(grasps, scores=np.where(weak, config.shallow_factor * grasps.scores, grasps.scores))
            else:
                grasps = grasps[np.flatnonzero(~weak)]
    grasps = grasps.sorted()
    if config.max_grasps is not None:
        grasps = grasps[: config.max_grasps]
    per_object = {int(o): int(c) for o, c in zip(*np.unique(grasps.object_ids, return_counts=True))}
    stats = GenerationStats(hypotheses=stats[0], pairs=stats[2], collision_free=stats[1], returned=len(grasps),
                            rejected=dict(zip(REJECTION_STAGES, (int(x) for x in stats[3]))),
                            per_object=per_object, seconds=time.perf_counter() - t0)
    log.info("grasps: %d pairs, %d hand poses, %d collision-free, %d returned in %.2f s", stats.pairs,
             stats.hypotheses, stats.collision_free, stats.returned, stats.seconds)
    return grasps, stats


def _nms(grasps: GraspSet, config: GraspConfig) -> GraspSet:
    """Per-object NMS (config.nms_translation 0: unchanged)."""
    if config.nms_translation <= 0 or not len(grasps):
        return grasps
    return GraspSet.concatenate([grasps.for_object(o).nms(config.nms_translation, config.nms_rotation_deg)
                                 for o in np.unique(grasps.object_ids)])


def _generate(cloud: SceneCloud, normals: np.ndarray, proposals: SceneProposals, ids: list[int], config: GraspConfig,
              rng: np.random.Generator, hand: PandaHand, views: Observation | None, focus: np.ndarray | None,
              force: set[int], real_ok: np.ndarray | None):
    """One generation pass over ``ids`` (``force``: complete these whatever their visible pairs;
    ``real_ok``: :func:`on_real_surface` of the cloud's points, None when every point counts).

    Returns the grasps before NMS, the statistics ``(hypotheses, collision-free, pairs)``, and
    the ids of the completed objects.
    """
    pts = cloud.points.astype(np.float64)
    labels = proposals.labels
    max_reach = hand.max_width - 2 * config.clearance
    groups = []
    for oid in ids:
        members = np.flatnonzero(labels == oid)
        if len(members) < 10:
            log.debug("proposal %d: %d points, too few to grasp", oid, len(members))
            continue
        groups.append(_pairs(oid, members, pts, normals, config, max_reach, rng, focus))

    # --- completion: the unseen back of objects with (almost) no visible antipodal pair ---
    completed: list[CompletedBox] = []
    if config.completion:
        if focus is None:
            visible = {g[0]: len(g[1]) for g in groups}
        else:
            # Whether an object needs its back completed is a property of the whole object,
            # not of the region being sampled: count its visible pairs without the focus.
            visible = {g[0]: len(_pairs(g[0], np.flatnonzero(labels == g[0]), pts, normals, config, max_reach,
                                        rng, None)[1]) for g in groups}
        few = {o for o, n in visible.items() if n < config.completion_min_pairs or o in force}
        log.debug("visible antipodal pairs per object: %s (force %s)", visible, sorted(force))
        props = [p for p in proposals.objects if p.id in few]
        completed = complete_boxes(props, proposals.plane, max_width=hand.max_width - 2 * config.collision_margin,
                                   spacing=config.completion_spacing, trim=config.completion_trim,
                                   seen_distance=1.5 * cloud.voxel_size, pad=config.completion_pad,
                                   circle_residual=config.completion_circle_residual)
        if views is not None:
            # A completed face where a camera ray passed (it measured a surface behind it) is
            # contradicted by the measurement: the back is only ever placed in unseen space.
            # (A mug's handle or a bottle's neck lies inside its box, and so does free space.)
            completed = [replace(cb, points=cb.points[keep], normals=cb.normals[keep]) for cb in completed
                         for keep in [~_seen_free(cb.points, views, config.shadow_tolerance)]]
        completed = [cb for cb in completed if len(cb.points)]
    if completed:
        n_real = len(pts)
        pts = np.concatenate([pts] + [cb.points for cb in completed])
        normals = np.concatenate([normals] + [cb.normals for cb in completed])
        labels = np.concatenate([labels] + [np.full(len(cb.points), cb.object_id) for cb in completed])
        done = {cb.object_id for cb in completed}
        groups = [g for g in groups if g[0] not in done]
        virtual = np.arange(len(pts)) >= n_real
        cos_cone = np.cos(np.radians(config.completion_cone_deg))
        for cb in completed:
            members = np.flatnonzero(labels == cb.object_id)
            o, i, j, mu_ = _pairs(cb.object_id, members, pts, normals, config, max_reach, rng, focus)
            # A virtual contact is an assumed face: the closing line must meet it nearly square.
            line = pts[j] - pts[i]
            line /= np.linalg.norm(line, axis=1, keepdims=True)
            # And one contact at least is measured: a grasp on two assumed faces may hold nothing.
            ok = (~virtual[i] | (-np.einsum("ij,ij->i", normals[i], line) >= cos_cone)) \
                & (~virtual[j] | (np.einsum("ij,ij->i", normals[j], line) >= cos_cone)) & ~(virtual[i] & virtual[j])
            groups.append((o, i[ok], j[ok], mu_[ok]))
        log.info("completed %d objects with boxes: %d virtual points", len(completed), int(virtual.sum()))
        log.debug("completed: %s", [(cb.object_id, np.round(cb.extent, 3).tolist(), round(cb.radius, 3)) for cb in completed])
    else:
        virtual = np.zeros(len(pts), dtype=bool)
    casters = _Casters.build(proposals, views, completed, config.collision_margin) if completed else None
    # A completed back's virtual points are never stray or veil points.
    obstacle_ok = None if real_ok is None else np.concatenate([real_ok, np.ones(len(pts) - len(real_ok), dtype=bool)])

    if not groups or sum(len(g[1]) for g in groups) == 0:
        log.info("no antipodal contact pair at mu=%.2f on any object", config.friction)
    empty = np.zeros(0, dtype=np.int64)
    oid = np.concatenate([np.full(len(g[1]), g[0]) for g in groups] + [empty])
    ci = np.concatenate([g[1] for g in groups] + [empty])
    cj = np.concatenate([g[2] for g in groups] + [empty])
    mu = np.concatenate([g[3] for g in groups] + [np.zeros(0)])
    quality = (1.0 - mu / config.friction) * config.completion_quality ** (virtual[ci].astype(int)
                                                                            + virtual[cj].astype(int))
    grasps, stats = _hand_search(pts, cloud, proposals.plane, labels, oid, pts[ci], pts[cj], quality, config, hand,
                                 views, casters=casters, obstacle_ok=obstacle_ok)
    if config.enclosure_samples > 0:
        extra, extra_stats = _enclosure_grasps(pts, normals, labels, cloud, proposals, ids, config, hand, views, rng,
                                               focus, casters=casters, obstacle_ok=obstacle_ok)
        grasps = GraspSet.concatenate([grasps, extra])
        stats = tuple(a + b for a, b in zip(stats, extra_stats))
    if config.box_fallback:
        have = dict(zip(*np.unique(grasps.object_ids, return_counts=True)))
        boxes = {p.id: (p.center, p.axes, p.extent, False) for p in proposals.objects}
        boxes.update({cb.object_id: (cb.center, cb.axes, cb.extent, True) for cb in completed})
        done = {cb.object_id for cb in completed}
        missing = sorted(o for o in ids if o in boxes and (have.get(o, 0) == 0 or (
            config.completed_box_grasps and o in done and have.get(o, 0) < config.completion_min_grasps)))
        if missing:
            extra, extra_stats = _box_grasps(pts, cloud, proposals.plane, labels, [(o, *boxes[o]) for o in missing],
                                             config, hand, views, casters=casters, obstacle_ok=obstacle_ok)
            grasps = GraspSet.concatenate([grasps, extra])
            stats = tuple(a + b for a, b in zip(stats, extra_stats))
    return grasps, stats, {cb.object_id for cb in completed}


def _hand_search(pts, cloud, plane: SupportPlane | None, labels, oid, p1, p2, quality, config: GraspConfig,
                 hand: PandaHand, views: Observation | None, orientations: np.ndarray | None = None, *,
                 casters: "_Casters | None" = None, obstacle_ok: np.ndarray | None = None):
    """Collision-free deepest insertion per (pair, orientation) -> GraspSet, (hypotheses, free).

    ``p1``, ``p2`` (P, 3) are the contacts, ``quality`` (P,) their grasp quality in [0, 1];
    ``orientations`` (K,) approach angles about the closing axis (default: a full turn).
    """
    d = np.linalg.norm(p2 - p1, axis=1)
    b = (p2 - p1) / d[:, None]
    c = (p1 + p2) / 2
    width = np.minimum(d + 2 * config.clearance, hand.max_width)
    e1, e2 = _perpendicular_basis(b)
    theta = 2 * np.pi * np.arange(config.orientations) / config.orientations if orientations is None \
        else np.asarray(orientations, dtype=float)
    K = len(theta)
    ins = np.asarray(config.insertions, dtype=float)
    D = len(ins)
    P = len(c)
    m = config.collision_margin
    tip = hand.fingertip_offset

    # The support plane is tested analytically (box corners), so points on it or within
    # the plane margin need not be tested again: that removes the table from the search.
    # Table points (on no object, within ``table_band`` of the plane: depth noise spreads
    # a real table over several millimetres) are left to the analytic plane test too.
    obstacle_idx = np.flatnonzero(possible_obstacles(pts, plane, labels, config))
    # Stray points (flying pixels, edge noise: few neighbours) block a pose only when at
    # least ``collision_min_points`` of them meet the fingers / the top of the hand.
    stray = np.zeros(len(obstacle_idx), dtype=bool) if obstacle_ok is None else ~obstacle_ok[obstacle_idx]
    obstacles = pts[obstacle_idx]

    # --- open around the object's own surface near the contact line ---------------------
    # Real depth is thick (noise, mixed pixels at edges): the object's points near the
    # contact line often reach past the contacts. The hand opens (up to its maximum) and
    # re-centres along the closing axis over the object's points in a finger-wide cylinder
    # about the line; the line, and so the contacts and the force closure, stay the same.
    if config.adapt_width and P and len(obstacles):
        own = labels[obstacle_idx] >= 0
        if np.any(own):
            own_idx = np.flatnonzero(own)
            near = cKDTree(c).sparse_distance_matrix(cKDTree(obstacles[own_idx]), hand.max_width / 2,
                                                     output_type="ndarray")
            o, q = near["i"].astype(np.int64), own_idx[near["j"]]
            same = labels[obstacle_idx[q]] == oid[o]
            o, q = o[same], q[same]
            rel = obstacles[q] - c[o]
            y = np.einsum("ij,ij->i", rel, b[o])
            r2 = np.einsum("ij,ij->i", rel, rel) - y**2
            rc = hand.finger_width / 2 + m
            # Only the surface's own thickness just beyond each contact: the object's points
            # farther out along the line (a pot's wall behind its handle) are other surfaces,
            # which the fingers must not be opened over.
            half = d[o] / 2
            inside = (r2 <= rc**2) & (np.abs(y) <= half + config.adapt_width_max)
            lo = (-d / 2).copy()
            hi = (d / 2).copy()
            np.minimum.at(lo, o[inside], y[inside])
            np.maximum.at(hi, o[inside], y[inside])
            span = hi - lo
            fits = span + 2 * m <= hand.max_width
            shift = np.where(fits, (lo + hi) / 2, 0.0)
            c = c + shift[:, None] * b
            width = np.where(fits, np.minimum(span + 2 * config.clearance, hand.max_width), width)

    # --- fingers and the top of the hand: exact point-in-box tests ----------------------
    # In a pair's frame (y along the closing axis b, the approach at angle theta in the
    # plane of e1, e2), a point at approach coordinate z lies inside a box spanning
    # [z0, z1] behind the fingertips exactly for insertions s in [z + z0, z + z1]: each
    # point blocks a range of insertions, gathered with a difference array.
    half_w = width / 2
    dist_len = hand.finger_length - hand.proximal_length
    mp = config.palm_margin
    boxes = [  # (name, |x| bound, insertion range offsets from a point's z, margin)
        ("distal", hand.finger_width / 2, (-m, dist_len + m), m),
        ("proximal", hand.proximal_width / 2, (dist_len - m, hand.finger_length + m), m),
        ("palm_top", hand.palm_top_half_x, (tip - hand.palm_top_z[1] - mp, tip - hand.palm_top_z[0] + mp), mp),
    ]
    radius = _search_radius(hand, config, float(ins.max()))
    blocked = np.zeros((P, K, D), dtype=bool)
    shallow = np.zeros((P, K, D), dtype=bool)  # the pads do not hold enough of the object
    fill = np.zeros((P, K, D), dtype=np.int64)
    # The support plane, per (pair, orientation): every hand box corner moves by s * a with the
    # insertion s, so the lowest corner's height is affine in s, h(s) = h0 + s * down with
    # down = a . n: computed once here, for the plane's insertion and the plane test below.
    if plane is not None:
        h0 = np.empty((P, K))
        down = np.empty((P, K))
        for k in range(K):
            a = np.cos(theta[k]) * e1 + np.sin(theta[k]) * e2
            h0[:, k] = _lowest_corner(plane, c - tip * a, np.cross(b, a), b, a, width, hand)
            down[:, k] = a @ plane.normal
    # Insertions per pose: the grid, except that a pose approaching the support plane has the
    # first grid insertion beyond the plane's limit replaced by that limit (its lowest hand box
    # corner ``plane_margin`` above the plane). Still sorted per pose; the deeper grid insertions
    # stay, and the plane test blocks them.
    S = np.broadcast_to(ins, (P, K, D)).copy()
    moved = np.full((P, K), -1, dtype=np.int64)  # the grid index replaced, -1: none
    if plane is not None and config.plane_insertion and P:
        towards = down < -1e-3
        limit = np.where(towards, (h0 - config.plane_margin) / np.where(towards, -down, 1.0), -np.inf) - 1e-6
        j = np.searchsorted(ins, limit, side="right")  # the first grid insertion beyond it
        before = ins[np.maximum(j - 1, 0)] * (j > 0)
        use = towards & (j < D) & (limit > before)
        pu, ku = np.nonzero(use)
        S[pu, ku, j[use]] = limit[use]
        moved[use] = j[use]
    if len(obstacles):
        tree = cKDTree(obstacles)
        # All (pair, nearby point) index pairs at once, in C: no Python list per pair.
        near = cKDTree(c).sparse_distance_matrix(tree, float(radius), output_type="ndarray")
        owner, flat = near["i"].astype(np.int64), near["j"].astype(np.int64)
        rel = obstacles[flat] - c[owner]
        yb = np.einsum("ij,ij->i", rel, b[owner])  # signed, along the closing axis
        ay = np.abs(yb)
        u1 = np.einsum("ij,ij->i", rel, e1[owner])
        u2 = np.einsum("ij,ij->i", rel, e2[owner])
        hw = half_w[owner]
        ft = hand.finger_thickness
        py0, py1 = hand.proximal_y
        y_ok = {
            "distal": (ay >= hw - m) & (ay <= hw + ft + m),
            "proximal": (ay >= hw + py0 - m) & (ay <= hw + py1 + m),
            "palm_top": ay <= hand.palm_half[1] + mp,
        }
        # Points of the grasped object inside the opening: how well the fingers are filled.
        between = np.flatnonzero((ay < hw - m) & (labels[obstacle_idx[flat]] == oid[owner]))
        need = max(1, config.collision_min_points)
        weight = np.where(stray[flat], 1, need).astype(np.int64)
        # Per box, only the points it can hold at some orientation: those in its range along the
        # closing axis and no farther from that axis than the box's farthest corner at any
        # insertion (a point at z along the approach blocks insertions in [z + s0, z + s1], so
        # |z| <= max(|S_min - s1|, |S_max - s0|), and |x| <= the box's half width). The rotation
        # about the closing axis keeps that distance, so the loop over orientations looks at
        # these points only: about half of those the search sphere gathers, for the same result.
        r2 = u1**2 + u2**2
        s_min, s_max = (float(S.min()), float(S.max())) if P else (0.0, 0.0)
        box_points = []
        for name, xmax, (s0, s1), margin in boxes:
            zfar = max(abs(s_min - s1), abs(s_max - s0))
            sub = np.flatnonzero(y_ok[name] & (r2 <= zfar**2 + (xmax + margin) ** 2 + 1e-9))
            box_points.append((u1[sub], u2[sub], owner[sub], weight[sub], xmax + margin, s0, s1))
        gu1, gu2, og, yg = u1[between], u2[between], owner[between], yb[between]
        for k in range(K):
            ct, st = np.cos(theta[k]), np.sin(theta[k])
            diff = np.zeros((P, D + 1), dtype=np.int64)
            in_box = []
            for bu1, bu2, bo, bw, xm, s0, s1 in box_points:
                z = bu1 * ct + bu2 * st  # along the approach, from the contact centre
                sel = np.abs(-bu1 * st + bu2 * ct) <= xm  # along the hand x axis
                zs, os_, ws = z[sel], bo[sel], bw[sel]
                in_box.append((zs, os_, ws, s0, s1))
                if not len(zs):
                    continue
                lo = np.searchsorted(ins, zs + s0, side="left")
                hi = np.searchsorted(ins, zs + s1, side="right")
                hit = hi > lo
                o = os_[hit]
                wt = ws[hit]
                np.add.at(diff, (o, lo[hit]), wt)
                np.add.at(diff, (o, hi[hit]), -wt)
            blocked[:, k, :] = np.cumsum(diff, axis=1)[:, :D] >= need
            mp_ = np.flatnonzero(moved[:, k] >= 0)
            if len(mp_):
                # The replaced insertions are off the grid: the same point-in-box ranges, tested
                # directly (NaN for the other poses compares false).
                sv = np.full(P, np.nan)
                sv[mp_] = S[mp_, k, moved[mp_, k]]
                count = np.zeros(P, dtype=np.int64)
                for zs, os_, ws, s0, s1 in in_box:
                    so = sv[os_]
                    hit = (zs + s0 <= so) & (so <= zs + s1)
                    np.add.at(count, os_[hit], ws[hit])
                blocked[mp_, k, moved[mp_, k]] = count[mp_] >= need
            # The grasped object's points inside the closing region, as indices: the tests
            # below look at these few, not at every nearby point.
            gi = np.flatnonzero(np.abs(-gu1 * st + gu2 * ct) <= hand.finger_width / 2)
            zg, ogk = gu1[gi] * ct + gu2[gi] * st, og[gi]
            for di in range(D):
                sg = S[ogk, k, di]
                inside = (zg >= sg - hand.finger_length) & (zg <= sg)
                if np.any(inside):
                    fill[:, k, di] = np.bincount(ogk[inside], minlength=P)
            if config.min_engagement > 0:
                shallow[:, k, :] = _pads_fail(zg, yg[gi], ogk, S[:, k, :], P, config, hand, cloud.voxel_size)

    log.debug("hand search: %d poses, %d blocked by the fingers and the top of the hand", blocked.size,
              int(blocked.sum()))
    # --- the support plane: every box corner above it ----------------------------------
    # (pair, orientation) poses left after each stage, in the order of REJECTION_STAGES. The support
    # plane is counted first although it is applied after the point tests: it needs no point, so a
    # pose it forbids is the plane's whatever points also lie in the hand. Counted after the finger
    # test, a lying handle's poses were nearly all "fingers" (the ARC whisk's: 832 of 928, while
    # the plane alone forbids 750; docs/grasps.md, "A handle lying beside a wall").
    # The grasps do not depend on this order.
    below = (h0[:, :, None] + S * down[:, :, None] < config.plane_margin) if plane is not None \
        else np.zeros_like(blocked)
    alive = [int((~below).any(axis=2).sum())]
    blocked |= below
    alive.append(int((~blocked).any(axis=2).sum()))

    # --- the pads on the object: enough of it between them (``min_engagement``) ---------
    # A rejection only with ``shallow_factor`` 0; otherwise a preference, applied below.
    if config.shallow_factor <= 0:
        blocked |= shallow
    log.debug("hand search: %d blocked after the plane and the pad engagement tests", int(blocked.sum()))
    alive.append(int((~blocked).any(axis=2).sum()))

    # --- hand body and approach corridor: covering spheres, exact nearest-point distance --
    # Only for the poses that survived the cheaper tests; a sphere is free if the nearest
    # obstacle point is farther than its radius (plus the margin).
    pk = np.argwhere(~blocked)
    if len(pk) and len(obstacles):
        cen, rad = _body_spheres(hand)
        p_, k_, d_ = pk[:, 0], pk[:, 1], pk[:, 2]
        a = np.cos(theta[k_])[:, None] * e1[p_] + np.sin(theta[k_])[:, None] * e2[p_]
        xh = np.cross(b[p_], a)
        flange = c[p_] + (S[p_, k_, d_] - tip)[:, None] * a
        w = (flange[:, None, :] + cen[None, :, 0, None] * xh[:, None, :] + cen[None, :, 1, None] * b[p_][:, None, :]
             + cen[None, :, 2, None] * a[:, None, :])
        body_tree = tree if not stray.any() else cKDTree(obstacles[~stray])
        dist, _ = body_tree.query(w.reshape(-1, 3), k=1, distance_upper_bound=float(rad.max() + m), workers=-1)
        hit = (dist.reshape(len(pk), -1) < rad[None, :] + m).any(axis=1)
        blocked[p_[hit], k_[hit], d_[hit]] = True

    log.debug("hand search: %d blocked after the hand body test", int(blocked.sum()))
    alive.append(int((~blocked).any(axis=2).sum()))

    # --- space no camera has seen --------------------------------------------------------
    # Tested deepest insertion first, per (pair, orientation): a pose that passes there needs
    # no test at shallower insertions, since the deepest free insertion is what is kept.
    if views is not None:
        local = _shadow_probes(hand, config.shadow_spacing)  # (Q, 4) at max width, hand frame
        resolved = np.zeros((P, K), dtype=bool)
        for di in range(D - 1, -1, -1):
            pk = np.argwhere(~blocked[:, :, di] & ~resolved)
            if not len(pk):
                continue
            p_, k_ = pk[:, 0], pk[:, 1]
            a = np.cos(theta[k_])[:, None] * e1[p_] + np.sin(theta[k_])[:, None] * e2[p_]
            xh = np.cross(b[p_], a)
            flange = c[p_] + (S[p_, k_, di] - tip)[:, None] * a
            ly = local[None, :, 1] + np.sign(local[None, :, 1]) * ((width[p_] - hand.max_width) / 2)[:, None] \
                * local[None, :, 3]
            w = (flange[:, None, :] + local[None, :, 0, None] * xh[:, None, :] + ly[..., None] * b[p_][:, None, :]
                 + local[None, :, 2, None] * a[:, None, :])
            probes = w.reshape(-1, 3)
            shadow = _in_shadow(probes, views, config.shadow_tolerance, casters)
            if plane is not None and config.shadow_support_drops and shadow.any():
                sel = np.flatnonzero(shadow)
                shadow[sel[_over_seen_free(probes[sel], views, plane, config.shadow_tolerance,
                                           config.shadow_support_drops)]] = False
            shadow = shadow.reshape(len(pk), -1).any(axis=1)
            blocked[p_[shadow], k_[shadow], di] = True
            resolved[p_[~shadow], k_[~shadow]] = True

    log.debug("hand search: %d blocked after the shadow test", int(blocked.sum()))
    alive.append(int((~blocked).any(axis=2).sum()))

    # --- the deepest collision-free insertion per (pair, orientation) -------------------
    # Among the free insertions, the deepest whose pads hold the object if there is one (the
    # pads test as a preference: a pose whose free insertions all fail it keeps its deepest,
    # at ``shallow_factor`` of its score). The shadow test stopped at the deepest free
    # insertion; a shallower one kept here puts the fingers and the top of the hand where the
    # deeper pose's approach passes anyway, so it is not tested again.
    free = ~blocked
    has = free.any(axis=2)
    held = free & ~shallow
    pick = np.where(held.any(axis=2, keepdims=True), held, free)
    deepest = D - 1 - np.argmax(pick[:, :, ::-1], axis=2)
    pi, ki = np.nonzero(has)
    di = deepest[pi, ki]
    engaged = ~shallow[pi, ki, di]
    a = np.cos(theta[ki])[:, None] * e1[pi] + np.sin(theta[ki])[:, None] * e2[pi]
    bb = b[pi]
    R = np.stack([a, bb, np.cross(a, bb)], axis=-1)
    quality = quality[pi]
    # Object points inside the closing region, against what a fully covered finger would see.
    n_ref = max(1.0, hand.finger_width * hand.finger_length / cloud.voxel_size**2 / 4)
    same = fill[pi, ki, di]
    score = quality * (0.5 + 0.5 * np.minimum(1.0, same / n_ref)) * np.where(engaged, 1.0, config.shallow_factor)
    grasps = GraspSet(scores=score, widths=width[pi], heights=np.full(len(pi), hand.finger_height),
                      depths=S[pi, ki, di], rotations=R, translations=c[pi], object_ids=oid[pi])
    return grasps, (P * K * D, len(pi), P, -np.diff(np.r_[P * K, alive]))


def _search_radius(hand: PandaHand, config: GraspConfig, deepest: float) -> float:
    """Distance from a contact centre within which the hand search looks at points: the top of the
    hand at the deepest insertion, with its margin."""
    reach = hand.fingertip_offset - hand.palm_top_z[0] + deepest + config.palm_margin
    return float(np.sqrt(reach**2 + (hand.palm_half[1] + config.palm_margin) ** 2
                         + (hand.palm_half[0] + config.collision_margin) ** 2))


def _pads_fail(zg: np.ndarray, yg: np.ndarray, og: np.ndarray, ins: np.ndarray, P: int, config: GraspConfig,
               hand: PandaHand, voxel: float) -> np.ndarray:
    """(P, D) True where the pads do not hold the object (docs/grasps.md, "The pads on the object").

    ``zg``, ``yg`` (M,) are the grasped object's measured points inside the closing region (between
    the fingers, within a finger's width), along the approach from the contact centre and along
    the closing axis; ``og`` (M,) the pose (0..P-1) each belongs to; ``ins`` (P, D) each pose's
    insertions (the fingertips at ``z = s``); ``voxel`` the fused cloud's voxel size, metres.
    All False with ``min_engagement`` 0.
    """
    D = ins.shape[1]
    shallow = np.zeros((P, D), dtype=bool)
    if config.min_engagement <= 0:
        return shallow
    # Where along the approach the object lies between the fingers: the pads, the last
    # ``pad_length`` up to the fingertips at z = s, must overlap that extent by ``min_engagement``.
    # The extent is the object's surface, not the span from its lowest to its highest point: the
    # points between the fingers, sorted along the approach, form runs where consecutive points
    # lie at most a voxel diagonal apart (the largest gap between adjacent voxels of one measured
    # surface); a gap wider than that has no measured surface in it, and the pads hold nothing
    # there. Before, a point behind the pads and the object's points beyond the fingertips passed
    # as 18 mm of engagement with nothing between the pads (pour, development seed 3), and the
    # verdict depended on how far the neighbourhood reached (the deepest grasp of a batch).
    order = np.lexsort((zg, og))
    zs, os_ = zg[order], og[order]
    start = np.ones(len(zs), dtype=bool)
    start[1:] = (os_[1:] != os_[:-1]) | (np.diff(zs) > np.sqrt(3.0) * voxel)
    first = np.flatnonzero(start)
    run_lo = zs[first]
    run_hi = np.maximum.reduceat(zs, first) if len(first) else zs[:0]
    run_owner = os_[first]
    best = np.full((P, D), -np.inf)
    if len(first):
        ri = ins[run_owner]
        per_run = np.minimum(ri, run_hi[:, None]) - np.maximum(ri - hand.pad_length, run_lo[:, None])
        np.maximum.at(best, run_owner, per_run)
    shallow |= best < config.min_engagement
    if config.pad_slope:
        # Closing parallel pads touch the object first where it is widest across the
        # closing axis inside them, not at the sampled contacts. Where the object keeps
        # widening towards the fingertips (a pair on the near half of a round body),
        # its surface there slopes along the approach more steeply than the friction
        # cone, and the squeeze pushes the object out of the fingers. Per side, the
        # object's extent across the closing axis in the pads' tip half must not exceed
        # that in their back half by more than ``friction`` times the half pad.
        half_pad = hand.pad_length / 2
        sides = ((1.0, yg > 0), (-1.0, yg < 0))
        for di in range(D):
            s = ins[og, di]
            back = (zg >= s - hand.pad_length) & (zg < s - half_pad)
            front = (zg >= s - half_pad) & (zg <= s)
            for sign, on_side in sides:
                ext = []
                for sel in (back & on_side, front & on_side):
                    e = np.full(P, -np.inf)
                    np.maximum.at(e, og[sel], sign * yg[sel])
                    ext.append(e)
                both = np.isfinite(ext[0]) & np.isfinite(ext[1])
                rise = np.where(both, ext[1] - np.where(both, ext[0], 0.0), 0.0)
                shallow[:, di] |= rise > config.friction * half_pad
    return shallow


def pads_hold(grasps: GraspSet, points: np.ndarray, labels: np.ndarray, config: GraspConfig = GraspConfig(), *,
              plane: SupportPlane | None = None, hand: PandaHand = PANDA,
              round_sections: dict[int, RoundSection] | None = None, voxel: float | None = None) -> np.ndarray:
    """(N,) True for the grasps whose pads hold their object: the hand search's pads tests
    (``min_engagement`` and ``pad_slope``, docs/grasps.md "The pads on the object") on each
    grasp as it is, at its own depth and width, against the measured points (M, 3) of its
    object (``labels`` (M,), the proposal id per point; the table band left out as in the
    search).

    The built-in generator ranks a grasp that fails them at ``shallow_factor`` of its score;
    this tells which they are afterwards, for the generator's grasps (the same points give the
    same answer, except on objects it completed: their assumed back is not among the measured
    points) and for another generator's. All True with ``min_engagement`` 0; a grasp on no
    object (``object_id`` -1) holds nothing. ``round_sections``: :func:`round_sections` of these
    points, when already fitted. ``voxel``: the points' voxel size, metres (what the engagement
    test takes as the largest gap within one measured surface); None: the voxel whose half
    ``collision_margin`` is. A grasp's verdict depends only on its own pose, depth and width, not
    on the other grasps tested with it.
    """
    n = len(grasps)
    if config.min_engagement <= 0 or not n:
        return np.ones(n, dtype=bool)
    all_pts = pts = np.asarray(points, dtype=np.float64)
    all_labels = labels = np.asarray(labels)
    keep = possible_obstacles(pts, plane, labels, config) & (labels >= 0)
    pts, labels = pts[keep], labels[keep]
    held = np.zeros(n, dtype=bool)
    if not len(pts):
        return held
    c, a, b = grasps.translations, grasps.approaches, grasps.rotations[:, :, 1]
    xh = np.cross(b, a)
    hw = grasps.widths / 2
    m = config.collision_margin
    tree = cKDTree(pts)
    # The search's neighbourhood. The batch's deepest grasp sets its radius, but a verdict does
    # not depend on it: the tests look at the points between the pads and the runs of surface
    # through them, which lie well within any grasp's own neighbourhood.
    radius = _search_radius(hand, config, float(np.max(grasps.depths)))
    near = cKDTree(c).sparse_distance_matrix(tree, radius, output_type="ndarray")
    owner, flat = near["i"].astype(np.int64), near["j"].astype(np.int64)
    rel = pts[flat] - c[owner]
    y = np.einsum("ij,ij->i", rel, b[owner])
    z = np.einsum("ij,ij->i", rel, a[owner])
    x = np.einsum("ij,ij->i", rel, xh[owner])
    # The same selection as the search: the grasped object's points inside the closing region.
    inside = (np.abs(y) < hw[owner] - m) & (np.abs(x) <= hand.finger_width / 2) \
        & (labels[flat] == grasps.object_ids[owner])
    voxel = 2 * config.collision_margin if voxel is None else float(voxel)
    fail = _pads_fail(z[inside], y[inside], owner[inside], grasps.depths[:, None], n, config, hand, voxel)
    held = ~fail[:, 0]
    held &= grasps.object_ids >= 0
    # And on an upright round body, the same tests on the circle its side fits (the generator
    # ranks those that fail at ``shallow_factor`` too).
    held &= round_bodies_hold(grasps, all_pts, all_labels, config, plane=plane, hand=hand, sections=round_sections)
    return held


def _up(plane: SupportPlane | None) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) if plane is None else np.asarray(plane.normal, dtype=float)


def round_sections(points: np.ndarray, labels: np.ndarray, config: GraspConfig = GraspConfig(), *,
                   plane: SupportPlane | None = None, ids=None) -> dict[int, RoundSection]:
    """The upright round bodies among the proposals ``ids`` (default: every labelled one) as
    :func:`round_bodies_hold` fits them (:func:`~dualgrasp.grasps.completion.fit_round_sections`
    with ``config``'s circle residual, upright on ``plane``): fitted once, the same sections serve
    every call on one cloud (a plan's dense sampling and pads tests; each object's fit depends
    only on its own points). Empty when the round-body test is off."""
    labels = np.asarray(labels)
    if config.min_engagement <= 0 or config.completion_circle_residual <= 0:
        return {}
    if ids is None:
        ids = [int(o) for o in np.unique(labels) if o >= 0]
    return fit_round_sections(np.asarray(points, dtype=float), labels, ids, up=_up(plane),
                              residual=config.completion_circle_residual)


def round_bodies_hold(grasps: GraspSet, points: np.ndarray, labels: np.ndarray, config: GraspConfig = GraspConfig(),
                      *, plane: SupportPlane | None = None, hand: PandaHand = PANDA,
                      sections: dict[int, RoundSection] | None = None) -> np.ndarray:
    """(N,) False for the grasps that do not hold the upright round body between their fingers
    (docs/grasps.md, "Round bodies"): the pads tests and the fingers' clearance, run on the
    circle the body's visible side fits instead of on its measured points.

    One view sees a round body's front, so the measured points between the fingers end at its
    silhouette: a pair on the body's near half looks held, and a body wider than the opening
    looks narrower than it is. Where the grasped object's side fits a circle
    (:func:`~dualgrasp.grasps.completion.fit_round_sections`, ``sections`` if already fitted),
    its horizontal section is that circle at every height it spans. Along each finger (sampled
    every millimetre, over its width), the section's chord on the finger's closing line is what
    the fingers straddle there. A grasp fails when

    - a finger, its box grown by the fit's median residual (the points' scatter about the circle:
      where the surface may be), meets a chord: the fingers would land on the body (its unseen
      side is wider than the measured points, or the fingertips pass a diameter the opening does
      not clear with that margin on each side);
    - the chords between the pads engage them over less than ``min_engagement`` along the approach;
    - the chord in the pads' tip half is wider, per side, than in their back half by more than
      ``friction`` times the half pad (the pads' slope test): closing pads touch the body where it
      is widest between them, and a body that widens towards the fingertips (a chord of its near
      half) has its surface normal there outside the friction cone and is squeezed out.
    - the pads press the side outside the friction cone: a flat pad first touches the chord
      nearest the axis it covers (offset ``o``), whose normal is ``asin(o / R)`` off the closing
      axis; beyond ``arctan(friction)`` (``o`` less the fit's residual over ``R sin(arctan(friction))``)
      the squeeze pushes the body out sideways (from above, the chord is the same at every height
      and the slope test cannot see it).

    Only grasps whose closing axis lies within 30 deg of horizontal are tested (the section across
    a steeper closing is not the circle), and only where a chord lies between the fingers (a
    handle's grasp beside the body holds the handle). All True with ``min_engagement`` 0; a grasp
    on no round body passes.
    """
    n = len(grasps)
    ok = np.ones(n, dtype=bool)
    if config.min_engagement <= 0 or not n or config.completion_circle_residual <= 0:
        return ok
    if sections is None:
        sections = round_sections(points, labels, config, plane=plane,
                                  ids=[int(o) for o in np.unique(grasps.object_ids) if o >= 0])
    if not sections:
        return ok
    half_pad = hand.pad_length / 2
    s = np.linspace(-hand.finger_length, 0.0, int(round(hand.finger_length / 0.001)) + 1)  # (S,) from the tips back
    xs = np.array([-hand.finger_width / 2, 0.0, hand.finger_width / 2])
    pads = s >= -hand.pad_length - 1e-9
    front = s >= -half_pad - 1e-9
    for oid, sec in sections.items():
        gi = np.flatnonzero(grasps.object_ids == oid)
        if not len(gi):
            continue
        g = grasps[gi]
        # The circle is a surface, not voxel centres (the half voxel of ``collision_margin`` covers
        # the gaps between those): its uncertainty is the points' scatter about it.
        m = sec.residual
        a, b = g.approaches, g.closings
        bu = b @ sec.up
        tested = np.abs(bu) <= np.sin(np.radians(30.0))
        bh = b - bu[:, None] * sec.up
        bh_len = np.linalg.norm(bh, axis=1)
        bh = bh / np.maximum(bh_len, 1e-9)[:, None]
        u = np.cross(sec.up, bh)  # horizontal, across the closing line
        xh = np.cross(b, a)
        tips = g.translations + g.depths[:, None] * a
        # Sample points on the closing line: (G, S, X, 3).
        q = tips[:, None, None, :] + s[None, :, None, None] * a[:, None, None, :] \
            + xs[None, None, :, None] * xh[:, None, None, :]
        hq = q @ sec.up
        rel = sec.center - q  # the axis (its point at height 0) from the sample: horizontal part below
        o = np.einsum("gsxk,gk->gsx", rel, u)
        yf = np.einsum("gsxk,gk->gsx", rel, bh)  # the chord's middle along the closing axis
        w = np.sqrt(np.clip(sec.radius**2 - o**2, 0.0, None))
        present = (np.abs(o) < sec.radius) & (hq >= sec.bottom) & (hq <= sec.top)
        lo, hi = yf - w, yf + w  # the chord on the closing axis, from the grasp's centre line
        hw = (g.widths / 2 * bh_len)[:, None, None]
        ft = hand.finger_thickness * bh_len[:, None, None]
        between = present & (hi > -hw) & (lo < hw)
        # A finger meets the chord (grown by the margin): the left finger spans (hw, hw + ft).
        hits = present & (((lo - m < hw + ft) & (hi + m > hw)) | ((lo - m < -hw) & (hi + m > -hw - ft)))
        collide = hits.any(axis=(1, 2))
        # Engagement: how far along the approach the chords between the pads reach.
        eng_s = np.where((between & pads[None, :, None]).any(axis=2), s[None, :], np.nan)
        held_any = np.isfinite(eng_s).any(axis=1)
        span = np.zeros(len(gi))
        if held_any.any():
            span[held_any] = np.nanmax(eng_s[held_any], axis=1) - np.nanmin(eng_s[held_any], axis=1)
        shallow = held_any & (span + 0.001 < config.min_engagement)  # + one sample's spacing
        # Slope: per side, the chord's reach in the pads' tip half against their back half.
        slope = np.zeros(len(gi), dtype=bool)
        if config.pad_slope:
            for ext in (np.minimum(hi, hw), np.minimum(-lo, hw)):
                e = np.where(between, ext, -np.inf)
                ef = e[:, front & pads].max(axis=(1, 2))
                eb = e[:, pads & ~front].max(axis=(1, 2))
                both = np.isfinite(ef) & np.isfinite(eb)
                slope |= both & (ef - np.where(both, eb, 0.0) > config.friction * half_pad)
        # Friction cone across the pads: a flat pad closing on the round side touches it first where
        # the side is widest between them, at the chord nearest the axis that the pad covers (its
        # offset o from the axis, across the closing line, over the pad's length and width); the
        # surface normal there is asin(o / R) off the closing axis, and beyond the friction cone
        # the squeeze pushes the body out sideways. The slope test above sees this only where the
        # chord changes along the approach (a pair on the near half, taken from the side); from
        # above the chord is the same at every height, and a closing line near the rim passed it
        # (pour, development seed 61: 3.3 cm from the axis of a 3.5 cm cup, fingers closed on
        # nothing).
        on_pads = present & pads[None, :, None]
        o_lo = np.where(on_pads, o, np.inf).min(axis=2)
        o_hi = np.where(on_pads, o, -np.inf).max(axis=2)
        nearest = np.where((o_lo <= 0.0) & (o_hi >= 0.0), 0.0, np.minimum(np.abs(o_lo), np.abs(o_hi)))
        nearest = np.where(on_pads.any(axis=2), nearest, np.inf).min(axis=1)  # over the pads' length
        off_cone = held_any & (nearest - m > sec.radius * np.sin(np.arctan(config.friction)))
        fail = tested & (collide & held_any | shallow | slope | off_cone)
        ok[gi] = ~fail
    return ok


def _lowest_corner(plane: SupportPlane, flange, xh, b, a, width, hand: PandaHand) -> np.ndarray:
    """(P,) lowest height above the plane of any corner of any hand box."""
    lowest = np.full(len(flange), np.inf)
    shift = (width - hand.max_width) / 2  # finger boxes are built at max_width
    for bx in hand.boxes(hand.max_width):
        side = {"left": 1.0, "right": -1.0}.get(bx.name.rsplit("_", 1)[-1], 0.0)
        for cx in (bx.lo[0], bx.hi[0]):
            for cy in (bx.lo[1], bx.hi[1]):
                for cz in (bx.lo[2], bx.hi[2]):
                    y = cy + side * shift  # (P,)
                    corner = flange + cx * xh + y[:, None] * b + cz * a
                    lowest = np.minimum(lowest, plane.height(corner))
    return lowest
