"""The pair search's joint ranking (``choose.choose_pair``) on grasps placed by hand."""

from __future__ import annotations

import numpy as np

from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.planning.choose import ChoiceConfig, choose_pair


def _grasps(ys: list[float], scores: list[float]) -> GraspSet:
    """Grasps from above (approach -z, closing along x) at x 0.5, z 0.1 and the given y."""
    n = len(ys)
    rot = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # columns: approach, closing, height
    return GraspSet(scores=np.asarray(scores, dtype=float), widths=np.full(n, 0.04), heights=np.full(n, 0.02),
                    depths=np.full(n, 0.02), rotations=np.repeat(rot[None], n, axis=0),
                    translations=np.array([[0.5, y, 0.1] for y in ys]), object_ids=np.arange(n) % 2)


def test_two_objects_rank_pairs_by_the_product_and_grasps_that_hold_first():
    """Left hand (grasps 0, 1 at y 0.3) on one object, right (2, 3 at y -0.3) on another; the
    left's scores are a tenth of the right's. Summed, the best pair the arms allow keeps the
    right's best and gives up the left's best for a grasp a twelfth as good; by the product the
    left keeps its best. With which grasps hold, a pair whose two grasps hold comes first, also
    before a better product."""
    g = _grasps([0.3, 0.32, -0.3, -0.32], [0.06, 0.005, 0.4, 0.2])
    left, right = np.array([1, 1, 0, 0], bool), np.array([0, 0, 1, 1], bool)
    arms_meet = lambda i, j: (i, j) != (0, 2)  # noqa: E731 - the two best grasps' arms collide
    config = ChoiceConfig()
    assert choose_pair(g, left, right, config, compatible=arms_meet) == (1, 2)
    assert choose_pair(g, left, right, config, compatible=arms_meet, joint="product") == (0, 3)
    holds = np.array([True, True, False, True])
    assert choose_pair(g, left, right, config, joint="product") == (0, 2)
    assert choose_pair(g, left, right, config, joint="product", holds=holds) == (0, 3)
    # No pair whose two grasps hold: the best product among the rest.
    assert choose_pair(g, left, right, config, joint="product", holds=np.array([True, True, False, False])) == (0, 2)
