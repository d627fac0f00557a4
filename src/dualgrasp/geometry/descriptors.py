"""Shape descriptors of an object proposal, for reasoners that read geometry instead of pixels.

A box says how big an object is, not what it is: a bowl, a pot lid and a drill can share one.
Each descriptor here is measured on the fused points and asks one question whose answer holds for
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

Grip waist (:func:`grip_waist`)
    Whether an upright object is a body held over a pistol grip (a drill, a glue gun, a spray
    bottle's trigger head): its side profile along its longest horizontal axis. The height is cut
    into :data:`WAIST_LEVELS` levels; at each, the profile's length is how much of the axis its
    points cover (the sorted positions' steps of at most :data:`WAIST_GAP`: a gap beyond it, such as
    between the grip and a neighbour merged beside it, is not covered), counting only the points of
    its sides: a face seen from above (a top, a bottle's shoulder; the points within
    :data:`WAIST_GAP` of the highest in their column of the footprint) is left out, since the
    cameras see it whole while they see only the near half of a round body's side. The body is the
    longest level in the upper half; the waist the shortest level between :data:`WAIST_BASE` of
    the height (above a base: a battery, a foot, and the band the support plane's removal thins)
    and the body. The grip waist is the waist's length over the body's. A prism seen from any side (a box, a can, a
    cup, whose handle only lengthens its middle) reads about 1; a pistol grip is a hand's breadth
    (3-6 cm fore and aft) under a body that reaches out ahead of the hand to the chuck or nozzle,
    so it reads well under 1 (at most about a half for a body twice the grip's length). NaN when
    too few points or levels were seen: nothing is claimed.

    Failure modes: a neighbour merged into the proposal that stands beside the grip fills the
    waist (one standing beyond the body's ends lengthens the body as well, and leaves it); a grip
    hidden behind a neighbour from both cameras reads as a gap, thinner than it is; a drill's body
    alone in its proposal (its grip in another) reads 0, nothing under it; a goblet or a bowl on a
    narrow foot reads as a waist too.

Size box (:func:`size_extent`)
    The box sides a size prior is checked against. The proposal's own box is the rectangle around
    all of its points (min to max), so a few points of a touching neighbour's edge band that joined
    the proposal, or flying pixels at a depth edge, stretch it: 23 of a bowl's points (1.3 % of the
    proposal) made a 6.3 cm bottle 13.4 cm long. The size box's horizontal sides span the points
    between their :data:`SIZE_TRIM` and ``1 - SIZE_TRIM`` quantiles along each box axis; the height
    (from the support plane to the top both cameras see from above) is kept. A part at an end of the
    object that holds a share ``s`` of its points loses ``SIZE_TRIM / s`` of its length: a pan's
    4 cm handle of 4 % of its points a centimetre, a quarter of it, while a neighbour's stray band
    of 1 % goes whole.

    Failure modes: a neighbour merged into the proposal with more than that share of its points
    on one side still stretches the box; an object whose extreme part is under that share of its
    points (a thin wire handle seen by one camera) reads shorter by it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rim_rise", "side_handle", "grip_waist", "size_extent", "HANDLE_GAP", "ROUND_RESIDUAL", "SIZE_TRIM"]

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
#: Levels of the height in the grip waist's side profile: a twelfth of a 12-30 cm drill is 1-2.5
#: cm, finer than any grip.
WAIST_LEVELS = 12
#: Points along the axis closer than this, metres, are one stretch of the profile: two of the
#: fused cloud's 5 mm voxels, so a missing voxel does not cut a face in two, while the space
#: between a grip and a neighbour merged beside it does.
WAIST_GAP = 0.01
#: The waist is looked for above this share of the height: a base (a drill's battery, a foot) and the
#: lowest band, which the support plane's removal thins, are not the waist.
WAIST_BASE = 0.15
#: The share of a proposal's points left out at each end of each horizontal box axis in its size box
#: (:func:`size_extent`): stray points of a neighbour or of a depth edge, not a part of the object.
SIZE_TRIM = 0.01


def size_extent(points: np.ndarray, center: np.ndarray, axes: np.ndarray, extent: np.ndarray,
                trim: float = SIZE_TRIM) -> np.ndarray:
    """(3,) the size box of a proposal (see the module docstring): the horizontal sides between the
    ``trim`` and ``1 - trim`` quantiles of the points along the box's two horizontal axes, the height
    ``extent[2]`` as measured.

    Args:
        points: (M, 3) the object's points, base frame.
        center: (3,) its box centre; ``axes`` (3, 3) the box axes as columns (longest horizontal,
            shorter horizontal, up); ``extent`` (3,) the box's side lengths along them.
        trim: The share of the points left out at each end of each horizontal axis.

    Returns:
        (3,) the sides, never longer than ``extent``'s, longest horizontal first (the two
        horizontal sides swap when trimming makes the longer one the shorter).
    """
    ext = np.asarray(extent, dtype=float)
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2 or trim <= 0:
        return ext.copy()
    local = (pts - np.asarray(center, dtype=float)) @ np.asarray(axes, dtype=float)[:, :2]
    lo, hi = np.quantile(local, [trim, 1.0 - trim], axis=0)
    sides = np.minimum(hi - lo, ext[:2])
    return np.array([sides.max(), sides.min(), ext[2]])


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


def grip_waist(points: np.ndarray, center: np.ndarray, axes: np.ndarray, plane_normal: np.ndarray,
               plane_offset: float) -> float:
    """The grip waist of a proposal (see the module docstring), or NaN.

    Args:
        points: (M, 3) the object's points, base frame.
        center: (3,) its box centre; ``axes`` (3, 3) the box axes as columns (longest horizontal,
            shorter horizontal, up).
        plane_normal, plane_offset: The support plane ``n . p + offset = 0``, normal up.

    Returns:
        The shortest level's profile length between :data:`WAIST_BASE` of the height and the
        longest level of the upper half, over that longest level's: about 1 for a prism, well
        under 1 for a body over a pistol grip; NaN when too little was seen.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < MIN_SIDE_POINTS:
        return float("nan")
    h = pts @ np.asarray(plane_normal, dtype=float) + float(plane_offset)
    height = float(h.max())
    if height <= WAIST_LEVELS * 1e-3:
        return float("nan")
    uv = (pts - np.asarray(center, dtype=float)) @ np.asarray(axes, dtype=float)[:, :2]
    # The sides only: a face seen from above (a top, a shoulder) is seen whole, while of a round
    # body's side the cameras see only the near half, so a can's top would be longer than its side.
    # A point within WAIST_GAP of the highest point of its column (a WAIST_GAP cell of the
    # footprint) is on such a face.
    ij = np.floor(uv / WAIST_GAP).astype(np.int64)
    _, column = np.unique(ij, axis=0, return_inverse=True)
    column = column.ravel()
    top = np.full(int(column.max()) + 1, -np.inf)
    np.maximum.at(top, column, h)
    side = h < top[column] - WAIST_GAP
    level = np.clip(np.floor(h / height * WAIST_LEVELS).astype(np.int64), 0, WAIST_LEVELS - 1)
    length = np.zeros(WAIST_LEVELS)
    for k in range(WAIST_LEVELS):
        step = np.diff(np.sort(uv[side & (level == k), 0]))
        length[k] = float(step[step <= WAIST_GAP].sum())
    upper = np.arange(WAIST_LEVELS // 2, WAIST_LEVELS)
    body = int(upper[np.argmax(length[upper])])
    below = np.arange(int(np.ceil(WAIST_BASE * WAIST_LEVELS)), body)
    if not len(below) or length[body] <= 0:
        return float("nan")
    return float(length[below].min() / length[body])
