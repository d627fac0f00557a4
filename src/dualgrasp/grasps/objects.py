"""Attach external grasps to object proposals."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.geometry.fusion import SceneCloud
from dualgrasp.geometry.proposals import SceneProposals
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA, PandaHand

__all__ = ["assign_objects", "nearest_held_point"]


def nearest_held_point(grasps: GraspSet, tree: cKDTree, hand: PandaHand = PANDA) -> tuple[np.ndarray, np.ndarray]:
    """Distance (N,) and index (N,) of the point in ``tree`` nearest to what each grasp holds.

    A grasp holds what is near the point between its finger pads or near its grasp point,
    whichever is nearer (deep grasps reach past thin parts); the surface of a held object is
    at most half the opening from there.
    """
    d1, i1 = tree.query(hand.contact_centers(grasps), k=1)
    d2, i2 = tree.query(grasps.translations, k=1)
    use2 = d2 < d1
    return np.where(use2, d2, d1), np.where(use2, i2, i1)


def assign_objects(grasps: GraspSet, cloud: SceneCloud, proposals: SceneProposals, *, max_distance: float = 0.02,
                   hand: PandaHand = PANDA) -> GraspSet:
    """Set each grasp's ``object_id`` to the proposal it holds.

    External generators (AnyGrasp, graspnet-baseline) do not know our proposals. The held
    object is the one with the point nearest to the grasp point or to the point between the
    finger pads (deep grasps reach past thin parts); it must lie within half the opening plus
    ``max_distance`` (the surface of a held object is at most half the opening from the
    middle of the fingers). Otherwise the grasp gets -1.
    """
    if len(grasps) == 0:
        return grasps
    on_object = proposals.labels >= 0
    if not np.any(on_object):
        ids = np.full(len(grasps), -1)
    else:
        labels = proposals.labels[on_object]
        d, idx = nearest_held_point(grasps, cKDTree(cloud.points[on_object]), hand)
        ids = np.where(d <= max_distance + grasps.widths / 2, labels[idx], -1)
    return GraspSet(grasps.scores, grasps.widths, grasps.heights, grasps.depths, grasps.rotations,
                    grasps.translations, ids.astype(np.int64))
