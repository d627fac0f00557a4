"""How well a scene's proposals separate the simulated objects: purity beside alignment.

Alignment says whether a plan's strategy was right; it does not say whether the perception that
fed it kept each object apart. A change to segmentation can make proposals purer and still move
alignment either way (the plan is sensitive to a proposal's box), so the benchmark measures the
proposals themselves too (docs/benchmark.md, "Proposals").

Each proposal point is labelled with the simulated object whose exact surface is nearest, when
that surface lies within :data:`LABEL_TOLERANCE` (signed distance: inside counts as near); points
farther from every object (the table, flying pixels at depth edges) stay unlabelled. Then, per
object, the proposal holding most of its labelled points is its match:

- ``share``: the fraction of the object's labelled points (over all proposals) in that proposal:
  below 1 the object is split over several proposals (or partly in others);
- ``purity``: the fraction of the match's points that are the object's (unlabelled points count
  against it);
- ``merged_with``: the other objects that make up at least :data:`MERGE_SHARE` of the match's
  points: one proposal holds them together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dualgrasp.geometry.proposals import ObjectProposal
from dualgrasp.sim.truth import Truth

__all__ = ["LABEL_TOLERANCE", "MERGE_SHARE", "ProposalMatch", "label_points", "match_proposals"]

#: A point belongs to an object when its exact surface is at most this far (metres). Wider than
#: the sensor model's noise at the table's distance (a few millimetres), narrower than the gap a
#: flying pixel at a depth edge spans.
LABEL_TOLERANCE = 0.01

#: Another object is merged into a proposal when it makes up at least this share of its points.
MERGE_SHARE = 0.10


@dataclass(frozen=True)
class ProposalMatch:
    """One simulated object's best proposal.

    Attributes:
        object: The truth object's name.
        mark: The proposal's id, or None when no proposal holds any point of the object.
        points: The object's labelled points in that proposal.
        share: ``points`` over the object's labelled points in all proposals (0 when none).
        purity: ``points`` over the proposal's points (0 when none).
        merged_with: Other objects with at least :data:`MERGE_SHARE` of the proposal's points.
    """

    object: str
    mark: int | None
    points: int
    share: float
    purity: float
    merged_with: tuple[str, ...]

    def to_json(self) -> dict:
        return {"mark": self.mark, "points": self.points, "share": round(self.share, 4),
                "purity": round(self.purity, 4), "merged_with": list(self.merged_with)}


def label_points(truth: Truth, points: np.ndarray, *, tolerance: float = LABEL_TOLERANCE) -> np.ndarray:
    """(N,) index into ``truth.objects`` of the object nearest each base-frame point (N, 3), or
    -1 where no object's surface is within ``tolerance``."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or not truth.objects:
        return np.full(len(points), -1, dtype=int)
    d = np.stack([o.sdf(points) for o in truth.objects])  # (objects, N)
    nearest = np.argmin(d, axis=0)
    return np.where(d[nearest, np.arange(len(points))] <= tolerance, nearest, -1)


def match_proposals(truth: Truth, proposals: Sequence[ObjectProposal], *, tolerance: float = LABEL_TOLERANCE,
                    merge_share: float = MERGE_SHARE) -> dict[str, ProposalMatch]:
    """Every truth object's best proposal (module docstring), by object name."""
    names = [o.name for o in truth.objects]
    counts = np.zeros((len(proposals), len(names)), dtype=int)  # points of object j in proposal i
    sizes = np.array([len(p.points) for p in proposals], dtype=int)
    for i, p in enumerate(proposals):
        labels = label_points(truth, p.points, tolerance=tolerance)
        counts[i] = np.bincount(labels[labels >= 0], minlength=len(names))[: len(names)]
    out = {}
    for j, name in enumerate(names):
        total = int(counts[:, j].sum()) if len(proposals) else 0
        if total == 0:
            out[name] = ProposalMatch(name, None, 0, 0.0, 0.0, ())
            continue
        i = int(np.argmax(counts[:, j]))
        others = tuple(names[k] for k in range(len(names))
                       if k != j and counts[i, k] >= merge_share * sizes[i])
        out[name] = ProposalMatch(name, int(proposals[i].id), int(counts[i, j]), counts[i, j] / total,
                                  counts[i, j] / sizes[i], others)
    return out
