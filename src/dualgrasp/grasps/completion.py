"""Shape completion for grasping: what one view cannot see of an object.

A camera sees the front and top of an object, never its back. For the grasp generator that
unseen back is a problem twice over: there is no second contact for an antipodal pair, and
every finger that reaches behind the object lies in the camera's shadow, which the shadow
test must treat as a collision (the back may be anywhere in it).

:func:`complete_boxes` fits a gravity-aligned box to the visible points of a proposal (robust
to flying pixels: the box spans quantiles of the points, not their extremes) and samples its
*unseen* faces as virtual surface points with the box's outward normals. The generator
treats these as object points, for contacts (a front point pairs with a virtual back point)
and for collisions (no finger may enter the completed box), and treats the shadow of a
completed object *beyond* its box as free space: the box is the object's assumed back.

Only objects a parallel-jaw hand can hold (the shorter horizontal side fits the opening) are
completed; larger proposals keep the plain shadow test.

:func:`fit_round_sections` finds the objects whose side is an upright round body whatever its
size (a circle fits most of its side points' footprint, robustly: a handle or a spout is left
out), for the grasp tests that need the part's full width where a view saw only its front
(docs/grasps.md, "Round bodies").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.geometry.proposals import ObjectProposal, SupportPlane

__all__ = ["CompletedBox", "RoundSection", "fit_box", "complete_boxes", "fit_round_sections"]


@dataclass(frozen=True)
class CompletedBox:
    """A completed object: its box and the virtual points on the faces no camera saw.

    Attributes:
        object_id: Proposal id.
        center: (3,) box centre, base frame (for a cylinder: on its axis, half way up).
        axes: (3, 3) box axes as columns (longest horizontal, shorter horizontal, up).
        extent: (3,) side lengths along ``axes``, metres.
        points: (M, 3) virtual surface points on the unseen faces.
        normals: (M, 3) their outward unit normals.
        radius: 0 for a box; else the shape is an upright cylinder of this radius (round
            objects: a circle fits the visible points' footprint), inside the box.
    """

    object_id: int
    center: np.ndarray
    axes: np.ndarray
    extent: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    radius: float = 0.0

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) True for points inside the shape grown by ``margin`` on every side."""
        local = (np.asarray(points, dtype=float) - self.center) @ self.axes
        inside = np.all(np.abs(local) <= self.extent / 2 + margin, axis=1)
        if self.radius > 0:
            inside &= np.hypot(local[:, 0], local[:, 1]) <= self.radius + margin
        return inside


def fit_box(points: np.ndarray, axes: np.ndarray, *, trim: float, plane: SupportPlane | None,
            reaches_plane: bool) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and extent (3,) of the box along ``axes`` spanning the ``trim`` .. ``1 - trim``
    quantiles of ``points`` (flying pixels at depth edges stretch the plain extremes), down to
    the support plane when the object stands on it."""
    local = np.asarray(points, dtype=float) @ axes
    lo = np.quantile(local, trim, axis=0)
    hi = np.quantile(local, 1.0 - trim, axis=0)
    # Height: the top is a quantile, the bottom the plane (the object stands on it).
    hi[2] = np.quantile(local[:, 2], 1.0 - trim / 2)
    if reaches_plane and plane is not None and abs(axes[:, 2] @ plane.normal) > 0.999:
        lo[2] = -plane.offset / (axes[:, 2] @ plane.normal)
    return axes @ ((lo + hi) / 2), hi - lo


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares circle (Kasa) through 2-D points: centre (2,), radius, median |residual|."""
    A = np.c_[2 * xy, np.ones(len(xy))]
    sol, *_ = np.linalg.lstsq(A, (xy**2).sum(axis=1), rcond=None)
    centre = sol[:2]
    r = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
    return centre, r, float(np.median(np.abs(np.linalg.norm(xy - centre, axis=1) - r)))


def _cylinder_samples(center: np.ndarray, axes: np.ndarray, radius: float, height: float, spacing: float,
                      skip_bottom: bool) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) and outward normals on an upright cylinder's side, top (and bottom)."""
    na = max(8, int(np.ceil(2 * np.pi * radius / spacing)))
    nh = max(1, int(np.ceil(height / spacing)))
    ang = 2 * np.pi * (np.arange(na) + 0.5) / na
    z = (np.arange(nh) + 0.5) / nh * height - height / 2
    A, Z = np.meshgrid(ang, z, indexing="ij")
    radial = np.c_[np.cos(A.ravel()), np.sin(A.ravel()), np.zeros(A.size)]
    local = [radial * radius + np.c_[np.zeros((A.size, 2)), Z.ravel()]]
    normals = [radial]
    g = (np.arange(-radius, radius, spacing) + spacing / 2)
    X, Y = np.meshgrid(g, g, indexing="ij")
    disk = np.hypot(X, Y) <= radius
    for sign in ((1.0,) if skip_bottom else (1.0, -1.0)):
        local.append(np.c_[X[disk], Y[disk], np.full(disk.sum(), sign * height / 2)])
        normals.append(np.tile([0.0, 0.0, sign], (int(disk.sum()), 1)))
    local, normals = np.concatenate(local), np.concatenate(normals)
    return center + local @ axes.T, normals @ axes.T


def _face_samples(center: np.ndarray, axes: np.ndarray, extent: np.ndarray, spacing: float,
                  skip_bottom: bool) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) and outward normals (M, 3) on the box faces, about ``spacing`` apart."""
    pts, nrm = [], []
    for k in range(3):
        for sign in (-1.0, 1.0):
            if k == 2 and sign < 0 and skip_bottom:
                continue
            u, v = [a for a in range(3) if a != k]
            nu = max(1, int(np.ceil(extent[u] / spacing)))
            nv = max(1, int(np.ceil(extent[v] / spacing)))
            gu = (np.arange(nu) + 0.5) / nu * extent[u] - extent[u] / 2
            gv = (np.arange(nv) + 0.5) / nv * extent[v] - extent[v] / 2
            U, V = np.meshgrid(gu, gv, indexing="ij")
            local = np.zeros((U.size, 3))
            local[:, u], local[:, v], local[:, k] = U.ravel(), V.ravel(), sign * extent[k] / 2
            pts.append(center + local @ axes.T)
            nrm.append(np.tile(sign * axes[:, k], (U.size, 1)))
    return np.concatenate(pts), np.concatenate(nrm)


def complete_boxes(proposals: list[ObjectProposal], plane: SupportPlane | None, *, max_width: float,
                   spacing: float, trim: float, seen_distance: float, pad: float = 0.0,
                   min_points: int = 10, circle_residual: float = 0.0) -> list[CompletedBox]:
    """Completed boxes of the proposals a hand of opening ``max_width`` can hold.

    Args:
        proposals: The objects to complete (their points and gravity-aligned box axes).
        plane: The support plane (the box reaches down to it), or None.
        max_width: Objects whose robust shorter horizontal side exceeds this are skipped.
        spacing: Spacing of the virtual points on the unseen faces, metres.
        trim: Quantile cut on each side of the fit (robustness to flying pixels).
        seen_distance: A face sample within this of a visible object point is on a seen
            face and is dropped (the real points are there).
        pad: The box is grown by this on every side but the bottom: fused points are voxel
            centres, and the far edge of a face seen at a grazing angle is sampled sparsely,
            so the visible points fall short of the true faces.
        min_points: Fewer visible points than this: nothing to fit.
        circle_residual: With a positive value, an object whose footprint a circle fits
            (median residual below this, the circle inside the box grown by a centimetre)
            is completed as an upright cylinder instead (its unseen back is the far side of
            that circle; the radius is grown by ``pad / 2``). 0: boxes only.
    """
    out = []
    for prop in proposals:
        if prop.num_points < min_points:
            continue
        reaches = plane is not None and abs(prop.axes[:, 2] @ plane.normal) > 0.999 \
            and (prop.center @ prop.axes[:, 2] - prop.extent[2] / 2) <= -plane.offset + 1e-6
        center, extent = fit_box(prop.points, prop.axes, trim=trim, plane=plane, reaches_plane=reaches)
        if extent[1] > max_width or np.any(extent <= 0):
            continue
        grow = np.array([2 * pad, 2 * pad, pad if reaches else 2 * pad])
        center = center + prop.axes[:, 2] * (pad / 2 if reaches else 0.0)
        extent = extent + grow
        radius = 0.0
        if circle_residual > 0:
            local = (prop.points - center) @ prop.axes
            # The side only: the top face (seen from above) fills the circle's inside.
            side = local[:, 2] <= extent[2] / 2 - pad - 0.01
            c2, r, res = fit_circle(local[side, :2]) if side.sum() >= min_points else (None, np.inf, np.inf)
            if res <= circle_residual and 2 * r <= max_width and np.all(np.abs(c2) + r <= extent[:2] / 2 + 0.01):
                radius = r + pad / 2
                center = center + prop.axes[:, :2] @ c2
                extent = np.array([2 * radius, 2 * radius, extent[2]])
        if radius > 0:
            pts, nrm = _cylinder_samples(center, prop.axes, radius, extent[2], spacing, skip_bottom=reaches)
        else:
            pts, nrm = _face_samples(center, prop.axes, extent, spacing, skip_bottom=reaches)
        d, _ = cKDTree(prop.points).query(pts, k=1, distance_upper_bound=seen_distance)
        unseen = ~np.isfinite(d)
        out.append(CompletedBox(object_id=prop.id, center=center, axes=prop.axes.copy(), extent=extent,
                                points=pts[unseen], normals=nrm[unseen], radius=radius))
    return out


@dataclass(frozen=True)
class RoundSection:
    """An object whose side is an upright round body (the footprint of most of its side points is
    a circle), as :func:`fit_round_sections` found it.

    Attributes:
        object_id: Proposal id.
        center: (3,) a point on the body's axis, base frame (along ``up`` it is at height 0).
        up: (3,) the axis (the support plane's normal).
        radius: The circle's radius, metres.
        bottom, top: Heights (along ``up``, base frame: ``p @ up``) the round side spans.
        inliers: Side points within the band of the circle, and ``side`` how many side points
            were fitted.
        span_deg: The angle about the axis the inliers cover (one view sees at most 180 deg).
        residual: The inliers' median distance to the circle, metres (the points' noise about it).
    """

    object_id: int
    center: np.ndarray
    up: np.ndarray
    radius: float
    bottom: float
    top: float
    inliers: int
    side: int
    span_deg: float
    residual: float = 0.0


def _circle3(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circles (K,) through point triples ``xy`` (K, 3, 2): centres (K, 2), radii (K,) (inf where
    the three are collinear)."""
    a, b, c = xy[:, 0], xy[:, 1], xy[:, 2]
    d = 2 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    sa, sb, sc = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
        uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centre = np.c_[ux, uy]
    r = np.linalg.norm(a - centre, axis=1)
    bad = ~np.isfinite(r)
    centre[bad], r[bad] = 0.0, np.inf
    return centre, r


def _geometric_circle(xy: np.ndarray, centre: np.ndarray, r: float, iterations: int = 10
                      ) -> tuple[np.ndarray, float]:
    """Gauss-Newton on the points' distances to the circle (the geometric fit), from ``centre``, ``r``.
    The algebraic (Kasa) fit is biased towards a smaller circle on an arc of half a turn or less:
    what one view sees of a round body."""
    c = np.asarray(centre, dtype=float).copy()
    for _ in range(iterations):
        d = xy - c
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        J = np.c_[-d / dist[:, None], -np.ones(len(xy))]  # d(dist - r) / d(cx, cy, r)
        step, *_ = np.linalg.lstsq(J, -(dist - r), rcond=None)
        c, r = c + step[:2], r + step[2]
        if np.abs(step).max() < 1e-6:
            break
    return c, float(r)


def fit_round_sections(points: np.ndarray, labels: np.ndarray, ids, *, up: np.ndarray, residual: float,
                       min_points: int = 20, min_share: float = 0.5, min_span_deg: float = 90.0,
                       top_band: float = 0.01, hypotheses: int = 200) -> dict[int, RoundSection]:
    """The objects among ``ids`` whose side is an upright round body, by a robust circle fit.

    Per object: its points (``labels == id``) more than ``top_band`` below its top (seen from
    above, the top face fills the circle's inside) are projected along ``up``; a circle is fitted
    by MSAC (``hypotheses`` triples, a fixed seed: the same cloud gives the same circle; the
    inliers within ``residual`` of it), refined by geometric least squares on its inliers, the cut
    tightened to three times their median residual. Accepted when the
    inliers are at least ``min_share`` of the side points and ``min_points``, their median residual
    is at most ``residual`` and they cover ``min_span_deg`` about the centre (less is a nearly flat
    face, whose radius the fit cannot tell). A cup's handle or a jug's spout is left out of the fit
    (the outliers); a box, whose footprint is a polygon, is not a round body. Known limit: nothing
    checks that the radius is the same at every height, and a sphere seen from above can pass
    as a cylinder of about its radius (its band near the equator fits one circle).

    Args:
        points: (M, 3) the measured points, base frame. labels: (M,) their proposal ids.
        ids: The proposal ids to fit.
        up: (3,) unit vertical (the support plane's normal).
        residual: Accepted median residual, metres (the completion's ``circle_residual``).

    Returns:
        ``{object_id: RoundSection}`` for the round ones.
    """
    up = np.asarray(up, dtype=float)
    up = up / np.linalg.norm(up)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    band = residual
    out = {}
    for oid in ids:
        pts = np.asarray(points[labels == oid], dtype=float)
        if len(pts) < min_points:
            continue
        h = pts @ up
        top = float(np.quantile(h, 0.99))
        side = h <= top - top_band
        if side.sum() < min_points:
            continue
        xy = np.c_[pts[side] @ e1, pts[side] @ e2]
        hs = h[side]
        rng = np.random.default_rng(0)
        tri = xy[np.array([rng.choice(len(xy), 3, replace=False) for _ in range(hypotheses)])]
        centres, radii = _circle3(tri)
        ok = np.isfinite(radii)
        if not ok.any():
            continue
        centres, radii = centres[ok], radii[ok]
        # MSAC: each side point costs its squared residual, capped at the band's (a point off
        # the circle, on a handle, costs the same however far it is).
        cost = np.array([np.minimum((np.linalg.norm(xy - c, axis=1) - r) ** 2, band**2).sum()
                         for c, r in zip(centres, radii)])
        best = int(np.argmin(cost))
        c2, r = centres[best], radii[best]
        cut = band
        for _ in range(4):  # least squares on the inliers, then their set again
            res = np.abs(np.linalg.norm(xy - c2, axis=1) - r)
            inl = res <= cut
            if inl.sum() < 3:
                break
            c2, r = _geometric_circle(xy[inl], c2, r)
            # Tighten the cut to three times the inliers' median residual: points where a
            # handle meets the body lie within the band and pull a least-squares circle.
            res = np.abs(np.linalg.norm(xy[inl] - c2, axis=1) - r)
            cut = float(np.clip(3 * np.median(res), 0.1 * band, band))
        res = np.abs(np.linalg.norm(xy - c2, axis=1) - r)
        inl = res <= band
        n_in = int(inl.sum())
        med = float(np.median(res[inl])) if n_in else np.inf
        if n_in < max(min_points, min_share * len(xy)) or med > residual:
            continue
        ang = np.sort(np.arctan2(*(xy[inl] - c2).T[::-1]))
        gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
        span = float(np.degrees(2 * np.pi - gaps.max()))
        if span < min_span_deg:
            continue
        # The round side reaches the object's top when its inliers reach the band left out
        # (a cup's wall up to its rim); else it ends where they do (a bottle's shoulder).
        hi = float(np.quantile(hs[inl], 0.99))
        out[int(oid)] = RoundSection(object_id=int(oid), center=c2[0] * e1 + c2[1] * e2, up=up, radius=float(r),
                                     bottom=float(np.min(hs[inl])),
                                     top=top if hi >= top - top_band - residual else hi,
                                     inliers=n_in, side=int(len(xy)), span_deg=span, residual=med)
    return out
