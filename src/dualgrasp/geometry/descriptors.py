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
"""

from __future__ import annotations

import numpy as np

__all__ = ["rim_rise"]

#: Normalised radius (1 = the box's half-extent) below which a cell is the inside, beyond which the rim.
INSIDE_RADIUS = 0.4
RIM_RADIUS = 0.7
#: Cells on each side needed to say anything.
MIN_CELLS = 3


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
