"""Two objects, each on the other arm's side: the arms must cross, and the reasoner is asked again
for cells whose grasps let them (``planning.plan._clash_feedback``)."""

from __future__ import annotations

import numpy as np
import pytest

from dualgrasp.geometry.proposals import ProposalConfig
from dualgrasp.perception import PerceptionConfig
from dualgrasp.planning.plan import PlanConfig, plan_task, prepare
from dualgrasp.reasoning.base import CellGeometry, CellRequest, ObjectSummary
from dualgrasp.reasoning.rules import RulesReasoner, _feedback_cells, _optional_hands, _weak_hands
from dualgrasp.robot.collision import ArmPairChecker
from dualgrasp.sim.sensor import sensor_model
from dualgrasp.sim.world import CameraRig, WorldConfig, simulate

# A development seed (benchmark reports use 100 and up) where the bowl lies on the right, the fork
# on the left, and the task wants the left hand on the bowl, the right on the fork.
SEED = 45


@pytest.fixture(scope="module")
def crossed():
    scene = simulate("stir", SEED, WorldConfig(clutter=2, rig=CameraRig(sensor=sensor_model("kinect-v1"))))
    config = PlanConfig(perception=PerceptionConfig(measure=False, proposals=ProposalConfig(split="regions")))
    prepared = prepare(scene.observation, config=config, rng=np.random.default_rng(SEED))
    plan = plan_task(None, scene.task.sentence, reasoner=RulesReasoner(), config=config,
                     rng=np.random.default_rng(SEED), prepared=prepared)
    return scene, plan


def test_crossing_arms_get_cells_whose_grasps_clear_each_other(crossed):
    scene, plan = crossed
    centres = {o.name: o.center for o in plan.objects}
    # The case: each object on the other arm's side of the centre line (left arm at +y).
    assert centres["bowl"][1] < 0 < centres["fork"][1]
    assert plan.allocation == {"bowl": "left", "fork": "right"}
    asked = [w for w in plan.warnings if "leave the two arms no pair" in w]
    assert len(asked) == 1 and "the reasoner chose" in asked[0], plan.warnings
    assert plan.outcome == "planned" and all(plan.arms[h] is not None for h in ("left", "right"))
    # The hand asked again took a grasp in its new cells, and the two arms' joints clear each other
    # at the grasps and the pre-grasps (what the pair search checked).
    name = asked[0].split(":")[0]
    hand = plan.allocation[name]
    assert plan.arms[hand].cells == next(o for o in plan.objects if o.name == name).cells[hand]
    left, right = plan.arms["left"], plan.arms["right"]
    with ArmPairChecker(margin=0.01) as checker:
        assert checker.clear(left.joints, right.joints, left.width, right.width)
        assert checker.clear(left.pre_joints, right.pre_joints)


def _bowl_cell_request(feedback: str) -> CellRequest:
    """A left-hand cell request on a 4 x 5 grid over a bowl, with the planner's ``feedback``."""
    cells = tuple(CellGeometry(str(i * 5 + j + 1), i, j, 0, np.full(3, np.nan), np.nan, np.nan, np.nan, np.nan)
                  for i in range(4) for j in range(5))
    return CellRequest(task="stir", obj=ObjectSummary("bowl", 0, np.zeros(3), np.full(3, 0.18)), arm="left",
                       image=np.zeros((4, 4, 3), np.uint8), rows=4, cols=5, cells=cells,
                       image_right_in_rig=np.array([0.0, -1.0, 0.0]), feedback=feedback)


def test_the_rules_reasoner_reads_the_clash_feedback():
    """The feedback excludes the hand's present cells and offers the ones that clear the other arm."""
    req = _bowl_cell_request("the left hand's grasps in cell(s) ['2'] leave the two arms no pair clear of each other "
                             "(the arms would meet); choose other cells; reachable grasps exist in cell(s) ['12', '6'] "
                             "for the left hand that clear the other arm")
    excluded, offered = _feedback_cells(req)
    assert "2" in excluded["left"] and offered["left"] == {"12", "6"}
    assert "12" not in excluded["left"] and not offered["right"] and not excluded["right"]


def test_the_rules_reasoner_reads_the_feedback_for_grasps_that_hold_and_clear_the_other_arm():
    """The feedback of the holding re-ask (docs/planning.md, "Arms that clash at the grasps that
    hold") excludes the hand's present cells, offers the named ones and asks to move only if the task
    allows (it must not read as "do not hold", the re-ask for a region whose grasps all fail)."""
    req = _bowl_cell_request("the left hand's grasps in cell(s) ['18'] leave the two arms no pair clear of each other "
                             "in which both grasps hold their objects (the arms would meet); choose other cells if the "
                             "task allows; reachable grasps exist in cell(s) ['3', '6'] for the left hand that hold the "
                             "bowl and clear the other arm")
    excluded, offered = _feedback_cells(req)
    assert excluded["left"] == {"18"} and offered["left"] == {"3", "6"}
    assert not offered["right"] and not excluded["right"] and not _weak_hands(req)
    assert "left" in _optional_hands(req)
