"""Shape descriptors of an object proposal, for reasoners that read geometry instead of pixels.

A box says how big an object is, not what it is: a bowl, a pot lid and a drill can share one.
The descriptor here is measured on the fused points and asks one question whose answer holds for
any object of a kind, whatever the simulator or the lab:

Rim rise (:func:`rim_rise`)
    How far the outer ring of the object's top surface stands above its inside, as a fraction of
    the object's height. The top surface is the highest point in each cell of a grid over the
    object's footprint (cells an eighth of the box's shorter side, at least 5 mm). The inside is the
    cells within 0.4 of the footprint's half-extents from the box centre, the ring those beyond 0.7
    (an ellipse in the box's axes). An empty open container (a bowl, a cup seen from above) shows
    its inside well below its rim: the rim rise approaches the wall depth over the height. A closed
    or flat top (a lid, a box, a can) gives about 0; a domed or necked top (a bottle, a lid with its
    knob) gives less than 0. Where a camera did not see the inside, or the footprint has too few
    cells, it is NaN: nothing is claimed.

Failure modes: a container full to the brim reads closed; a lying tool's height is so small that
sensor noise dominates (its rim rise is near 0 and means nothing either way); a proposal that merged
an object with its neighbour mixes their tops.

Side handle (:func:`side_handle`)
    Whether an upright round body carries a side handle (a mug's, a kettle's): the share of the
    body's side points that stand out beyond its round outline by more than :data:`HANDLE_GAP`. The
    side points are those between a tenth of the height and the top band (a solid or closed top
    projects inside the outline); a circle is fitted to their horizontal positions by least squares,
    refitted on the three quarters nearest it (a handle is a minority of the side, and a partial
    view of a cylinder still lies on its circle). A handle one can hold leaves a finger's room
    between itself and the body, so its outer bar and sides lie more than 1.5 cm out; a can's or a
    glass's side lies on the circle within the sensor's noise. NaN when the body is not round (the
    fit's median distance from the circle over 5 % of its radius, :data:`ROUND_RESIDUAL`: a drill,
    a brush, a box; or a circle wider than 1.25 times the side points' extent: a flat side fits a
    huge circle closely) or when too few side points were seen: nothing is claimed.

    Failure modes: a handle behind the body from every camera reads as none; a neighbour merged
    into the proposal reads as a handle; a body that is not round (a square mug) gives NaN.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rim_rise", "side_handle", "HANDLE_GAP", "ROUND_RESIDUAL"]

#: Normalised radius (1 = the box's half-extent) below which a cell is the inside, beyond which the rim.
INSIDE_RADIUS = 0.4
RIM_RADIUS = 0.7
#: Cells on each side needed to say anything.
MIN_CELLS = 3
#: How far beyond the round body's outline a side point must lie to be a handle's, metres: the
#: finger's room a handle one can hold leaves between itself and the body (about a finger's thickness).
HANDLE_GAP = 0.015
#: The body is round when the median distance of the fitted side points from their circle is at most
#: this share of its radius.
ROUND_RESIDUAL = 0.05
#: Side points needed for the circle fit.
MIN_SIDE_POINTS = 30


def rim_rise(points: np.ndarray, center: np.ndarray, axes: np.ndarray, extent: np.ndarray,
             plane_normal: np.ndarray, plane_offset: float) -> float:
    """The rim rise of a proposal (see the module docstring), or NaN.

    Args:
        points: (M, 3) the object's points, base frame.
        center: (3,) its box centre; ``axes`` (3, 3) the box axes as columns (longest horizontal,
            shorter horizontal, up); ``extent`` (3,) the box's side lengths, metres.
        plane_normal, plane_offset: The support plane ``n . p + offset = 0``, normal up.

    Returns:
        (rim height - inside height) / object height: > 0 open at the top, about 0 flat, < 0 domed.
    """
    pts = np.asarray(points, dtype=float)
    extent = np.asarray(extent, dtype=float)
    if len(pts) < 2 * MIN_CELLS or extent[1] <= 0 or extent[0] <= 0:
        return float("nan")
    h = pts @ np.asarray(plane_normal, dtype=float) + float(plane_offset)
    height = float(h.max())
    if height <= 1e-3:
        return float("nan")
    uv = (pts - np.asarray(center, dtype=float)) @ np.asarray(axes, dtype=float)[:, :2]
    cell = max(0.005, float(extent[1]) / 8.0)
    ij = np.floor(uv / cell).astype(np.int64)
    keys, inverse = np.unique(ij, axis=0, return_inverse=True)
    top = np.full(len(keys), -np.inf)
    np.maximum.at(top, inverse.ravel(), h)
    centre_uv = (keys + 0.5) * cell
    r = np.hypot(centre_uv[:, 0] / (extent[0] / 2), centre_uv[:, 1] / (extent[1] / 2))
    inside, rim = top[r < INSIDE_RADIUS], top[r > RIM_RADIUS]
    if len(inside) < MIN_CELLS or len(rim) < MIN_CELLS:
        return float("nan")
    # The rim: its high cells (a rim is thin, the ring also holds the wall's lower outside); the
    # inside: its median cell (a spoon or a knob in it is not the inside).
    return float((np.percentile(rim, 90) - np.median(inside)) / height)


def _circle(xy: np.ndarray, keep: float = 0.75, iters: int = 5) -> tuple[np.ndarray, float, float]:
    """Centre (2,), radius and median residual of a least-squares circle through ``xy`` (M, 2),
    refitted ``iters`` times on the share ``keep`` of the points nearest the last fit."""
    idx = np.arange(len(xy))
    c, r, res = np.zeros(2), 0.0, np.zeros(len(xy))
    for _ in range(iters):
        # Kasa's algebraic fit: |p|^2 = 2 c . p + (r^2 - |c|^2), linear in (c, r^2 - |c|^2).
        A = np.c_[2.0 * xy[idx], np.ones(len(idx))]
        sol, *_ = np.linalg.lstsq(A, (xy[idx] ** 2).sum(axis=1), rcond=None)
        c = sol[:2]
        r = float(np.sqrt(max(float(sol[2] + c @ c), 1e-12)))
        res = np.abs(np.linalg.norm(xy - c, axis=1) - r)
        idx = np.argsort(res)[: max(3, int(keep * len(xy)))]
    return c, r, float(np.median(res[idx]))


def side_handle(points: np.ndarray, center: np.ndarray, axes: np.ndarray, plane_normal: np.ndarray,
                plane_offset: float) -> float:
    """The side-handle share of a proposal (see the module docstring), or NaN.

    Args:
        points: (M, 3) the object's points, base frame.
        center: (3,) its box centre; ``axes`` (3, 3) the box axes as columns (longest horizontal,
            shorter horizontal, up).
        plane_normal, plane_offset: The support plane ``n . p + offset = 0``, normal up.

    Returns:
        The share (0-1) of the side points more than :data:`HANDLE_GAP` outside the body's circle;
        NaN when the body is not round or too little of its side was seen.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < MIN_SIDE_POINTS:
        return float("nan")
    h = pts @ np.asarray(plane_normal, dtype=float) + float(plane_offset)
    height = float(h.max())
    side = (h > 0.1 * height) & (h < height - max(0.01, 0.1 * height))
    if int(side.sum()) < MIN_SIDE_POINTS:
        return float("nan")
    xy = (pts[side] - np.asarray(center, dtype=float)) @ np.asarray(axes, dtype=float)[:, :2]
    c, r, residual = _circle(xy)
    # A flat side fits a huge circle closely: the circle must be one the points' box can hold.
    if residual > ROUND_RESIDUAL * r or 2.0 * r > 1.25 * float(np.ptp(xy, axis=0).max()):
        return float("nan")
    return float(np.mean(np.linalg.norm(xy - c, axis=1) - r > HANDLE_GAP))
