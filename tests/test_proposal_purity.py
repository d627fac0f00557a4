"""The benchmark's measure of how pure the proposals are (dualgrasp.evaluation.segmentation)."""

from __future__ import annotations

import numpy as np

from dualgrasp.evaluation.segmentation import label_points, match_proposals
from dualgrasp.evaluation.table import proposals_markdown
from dualgrasp.geometry.primitives import Box
from dualgrasp.geometry.proposals import ObjectProposal
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.sim.tasks import Strategy
from dualgrasp.sim.truth import Truth, TruthObject, TruthPart


def _box_object(name: str, centre, size, *, target: bool) -> TruthObject:
    shape = Box(make_transform(t=centre), np.asarray(size, dtype=float))
    return TruthObject(name=name, kind="box", target=target, T_base_object=make_transform(t=[centre[0], centre[1], 0]),
                       parts=(TruthPart(name, "body", (shape,)),), distractor=not target)


def _truth() -> Truth:
    # Two boxes 2 cm apart on the table: a task object and a distractor.
    a = _box_object("tin", [0.40, 0.00, 0.05], [0.06, 0.06, 0.10], target=True)
    b = _box_object("carton", [0.40, 0.08, 0.05], [0.06, 0.06, 0.10], target=False)
    return Truth(task="t", sentence="pick up the tin", seed=0, group="parallel", objects=(a, b),
                 strategy=Strategy(mode="single", objects={}), clutter=1)


def _surface(centre, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points on the box's +x face (the side a camera in front sees)."""
    y = rng.uniform(-0.03, 0.03, n)
    z = rng.uniform(0.0, 0.10, n)
    return np.stack([np.full(n, centre[0] - 0.03), centre[1] + y, z], axis=1)


def _proposal(i: int, points: np.ndarray) -> ObjectProposal:
    return ObjectProposal(id=i, indices=np.arange(len(points)), points=points, center=points.mean(axis=0),
                          axes=np.eye(3), extent=np.ptp(points, axis=0), views=())


def test_points_take_the_nearest_object_within_the_tolerance():
    truth = _truth()
    pts = np.array([[0.37, 0.00, 0.05],    # on the tin's face
                    [0.40, 0.00, 0.05],    # inside the tin
                    [0.365, 0.08, 0.05],   # 5 mm in front of the carton
                    [0.40, 0.036, 0.05],   # in the 2 cm gap: nearer the tin
                    [0.30, 0.00, 0.05],    # 7 cm in front of both: a flying pixel
                    [0.40, 0.00, 0.20]])   # 10 cm above the tin
    labels = label_points(truth, pts)
    assert labels.tolist() == [0, 0, 1, 0, -1, -1]


def test_a_proposal_holding_two_objects_is_merged_and_a_split_object_has_its_share():
    rng = np.random.default_rng(0)
    truth = _truth()
    tin, carton = _surface([0.40, 0.0], 300, rng), _surface([0.40, 0.08], 100, rng)
    more_carton = _surface([0.40, 0.08], 200, rng)
    stray = np.array([[0.30, 0.0, 0.05]] * 20)  # flying pixels: labelled nothing, count against purity
    merged = _proposal(0, np.concatenate([tin, carton, stray]))
    rest = _proposal(1, more_carton)
    m = match_proposals(truth, [merged, rest])
    assert m["tin"].mark == 0 and m["tin"].points == 300
    assert m["tin"].share == 1.0
    assert abs(m["tin"].purity - 300 / 420) < 1e-9
    assert m["tin"].merged_with == ("carton",)
    # The carton's best proposal is its own (200 of its 300 points): pure, but split.
    assert m["carton"].mark == 1 and abs(m["carton"].share - 200 / 300) < 1e-9
    assert m["carton"].purity == 1.0 and m["carton"].merged_with == ()
    # Apart, nothing is merged.
    apart = match_proposals(truth, [_proposal(0, tin), _proposal(1, np.concatenate([carton, more_carton]))])
    assert apart["tin"].merged_with == () and apart["tin"].purity == 1.0
    # An object no proposal holds is not found.
    alone = match_proposals(truth, [_proposal(0, tin)])
    assert alone["carton"].mark is None and alone["carton"].share == 0.0


def test_the_table_counts_scenes_once_and_only_task_objects():
    merged = {"tin": {"mark": 0, "points": 300, "share": 1.0, "purity": 0.7, "merged_with": ["carton"], "target": True},
              "carton": {"mark": 1, "points": 200, "share": 0.4, "purity": 1.0, "merged_with": [], "target": False}}
    clean = {"tin": {"mark": 0, "points": 300, "share": 0.45, "purity": 0.9, "merged_with": [], "target": True},
             "carton": {"mark": None, "points": 0, "share": 0.0, "purity": 0.0, "merged_with": [], "target": False}}
    records = [{"task": "pour", "seed": 0, "method": m, "proposals": merged} for m in ("ours", "arm-only")]
    records += [{"task": "pour", "seed": 1, "method": "ours", "proposals": clean}]
    lines = proposals_markdown(records, ["pour"])
    # 2 scenes, 2 task objects; one merged with a distractor, one split; purity median of 0.7 and 0.9.
    assert "| Pour | 2 | 2 | 0 | 1 | 1 | 0 | 0.80 |" in lines
    assert proposals_markdown([{"task": "pour", "seed": 0, "method": "ours"}], ["pour"]) == []
