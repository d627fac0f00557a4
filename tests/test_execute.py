"""Physics execution: the failure causes from what the execution measures, a lift that holds in
pybullet, the same plan slipping when the friction is scaled down, and the task-success table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualgrasp.evaluation.bench import BenchConfig, BenchRun, _execution_fields
from dualgrasp.evaluation.table import physics_outcome, table_markdown
from dualgrasp.sim.execute import CAUSES, HoldCriteria, classify_arm, classify_trial

#: Measurements of an arm that lifted its object and held it.
HELD = dict(reached=True, approach_error_m=0.002, contact_closed=True, hand_rise_m=0.099, lift_m=0.095,
            held_m=0.094, contact_held=True, tilt_deg=3.0)


def measured(**changes) -> dict:
    return {**HELD, **changes}


@pytest.mark.parametrize("changes,cause", [
    ({}, None),
    # A blocked approach whose grasp still holds is not a failure (it is counted apart).
    ({"approach_error_m": 0.03}, None),
    ({"reached": False, "lift_m": 0.0, "held_m": 0.0}, "unreached"),
    ({"approach_error_m": 0.03, "lift_m": 0.0, "held_m": 0.0}, "approach_blocked"),
    ({"approach_error_m": math.nan, "lift_m": 0.0, "held_m": 0.0}, "approach_blocked"),
    ({"hand_rise_m": 0.01, "lift_m": 0.01, "held_m": 0.01}, "lift_blocked"),
    ({"lift_m": 0.004, "held_m": 0.0, "contact_held": False}, "slipped"),
    ({"contact_closed": False, "lift_m": 0.0, "held_m": 0.0}, "slipped"),
    # Up at the end of the lift (rising with the hand), then lost during the hold.
    ({"held_m": 0.01, "contact_held": False}, "dropped"),
    ({"held_m": 0.09, "contact_held": False}, "dropped"),  # resting on something else, not in the fingers
    ({"tilt_deg": 55.0}, "tilted"),
    ({"tilt_deg": 29.0}, None),
])
def test_cause_from_measurements(changes, cause):
    assert classify_arm(**measured(**changes)) == cause


def test_thresholds_are_the_criteria():
    strict = HoldCriteria(lift_m=0.097, tilt_deg=2.0)
    assert classify_arm(**HELD) is None
    assert classify_arm(**HELD, criteria=strict) == "slipped"  # rose 9.5 cm < 9.7
    assert classify_arm(**measured(lift_m=0.099, held_m=0.099), criteria=strict) == "tilted"


def test_trial_cause_is_the_most_upstream_arm_cause():
    assert classify_trial({}) == "no_arms"
    assert classify_trial({"left": {"cause": None}, "right": {"cause": None}}) is None
    assert classify_trial({"left": {"cause": "tilted"}, "right": {"cause": "approach_blocked"}}) == "approach_blocked"
    assert classify_trial({"left": {"cause": "dropped"}, "right": {"cause": "slipped"}}) == "slipped"
    assert list(CAUSES) == ["unreached", "approach_blocked", "lift_blocked", "slipped", "dropped", "tilted"]


# ----------------------------------------------------------------------------------------------
# In pybullet


@pytest.fixture(scope="module")
def pour_plan():
    """Our plan for pour at seed 0 (exact depth, no distractors): a bottle and a cup, one per hand."""
    pytest.importorskip("pybullet")
    from dualgrasp.planning.document import plan_document
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.rules import RulesReasoner
    from dualgrasp.sim.sensor import EXACT
    from dualgrasp.sim.world import CameraRig, WorldConfig, simulate

    sc = simulate("pour", 0, WorldConfig(rig=CameraRig(sensor=EXACT)))
    plan = plan_task(sc.observation, sc.task.sentence, reasoner=RulesReasoner(), rng=np.random.default_rng(0))
    return plan_document(plan)


def test_a_grasp_lifts_and_holds_at_the_documented_friction(pour_plan):
    from dualgrasp.sim.execute import execute_plan

    outcome = execute_plan("pour", 0, pour_plan)
    assert set(outcome) == {"left", "right"}
    for hand, o in outcome.items():
        assert o.lifted and o.cause is None, (hand, o)
        assert o.contact_closed and o.contact_held, (hand, o)
        assert o.hand_rise_m > 0.09 and o.lift_m >= 0.05 and o.held_m >= 0.05, (hand, o)
        assert o.tilt_deg <= 30.0, (hand, o)


def test_one_arm_per_object_is_not_a_coordinated_lift_but_reports_tilt_and_contact(pour_plan):
    from dualgrasp.sim.execute import execute_plan

    for hand, o in execute_plan("pour", 0, pour_plan).items():
        assert not o.coordinated and o.rise_gap_m == 0.0, (hand, o)
        assert o.contact_kept and o.max_tilt_deg >= o.tilt_deg, (hand, o)


@pytest.fixture(scope="module")
def stool_plan():
    """Our plan for the stool at seed 0 (exact depth, no distractors): both hands under its seat."""
    pytest.importorskip("pybullet")
    from dualgrasp.planning.document import plan_document
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.rules import RulesReasoner
    from dualgrasp.sim.sensor import EXACT
    from dualgrasp.sim.world import CameraRig, WorldConfig, simulate

    world = WorldConfig(rig=CameraRig(sensor=EXACT), clutter=0)
    sc = simulate("stool", 0, world)
    plan = plan_task(sc.observation, sc.task.sentence, reasoner=RulesReasoner(), rng=np.random.default_rng(0))
    assert plan.mode == "coordinated"
    return plan_document(plan), world


def test_a_bimanual_plan_lifts_its_object_level_in_lockstep(stool_plan):
    """Both hands on the stool close, then rise together: the hands' rises never differ by more than
    a few millimetres, the stool comes up level (a few degrees at most, 30 is the tilt limit) and
    both hands touch it from closing to the end of the hold."""
    from dualgrasp.sim.execute import execute_plan

    doc, world = stool_plan
    outcome = execute_plan("stool", 0, doc, config=world)
    assert set(outcome) == {"left", "right"}
    for hand, o in outcome.items():
        assert o.sim_object == "stool" and o.coordinated, (hand, o)
        assert o.lifted and o.contact_kept, (hand, o)
        assert o.rise_gap_m < 0.005 and o.max_tilt_deg < 5.0, (hand, o)
        assert o.hand_rise_m > 0.09 and o.held_m > 0.08, (hand, o)
    # One object, one motion: both arms measure the same object, and rose by the same height.
    left, right = outcome["left"], outcome["right"]
    assert left.max_tilt_deg == right.max_tilt_deg and left.rise_gap_m == right.rise_gap_m
    assert abs(left.hand_rise_m - right.hand_rise_m) < 0.005


def test_the_object_measured_is_the_one_at_the_grasp_whatever_the_plan_calls_it(pour_plan):
    """The plan's names are the reasoner's words: a "water bottle" and a "mug" are still the world's
    bottle and cup (before, a name that did not match, the sweep's "hand broom", was never lifted)."""
    import copy

    from dualgrasp.sim.execute import execute_plan

    doc = copy.deepcopy(pour_plan)
    renamed = {"bottle": "water bottle", "cup": "mug"}
    for a in doc["arms"].values():
        if a is not None:
            a["object"] = renamed[a["object"]]
    outcome = execute_plan("pour", 0, doc)
    assert {o.object: o.sim_object for o in outcome.values()} == {"water bottle": "bottle", "mug": "cup"}
    assert all(o.lifted for o in outcome.values()), outcome


def test_the_executor_drives_the_plans_joints_and_its_approach_opening(pour_plan):
    """The plan's joints are what runs (another IK solution may put the elbows into each other):
    joints that miss the plan's poses are reported unreached; without joints the IK solves them."""
    import copy

    from dualgrasp.sim.execute import execute_plan

    hand = "left"
    doc = copy.deepcopy(pour_plan)
    for h in doc["arms"]:
        if h != hand:
            doc["arms"][h] = None
    off = copy.deepcopy(doc)
    off["arms"][hand]["joints"]["grasp"][0] += 0.2  # the shoulder turned: the TCP lands elsewhere
    o = execute_plan("pour", 0, off)[hand]
    assert not o.reached and o.ik_error_m > 0.05 and o.cause == "unreached"
    del off["arms"][hand]["joints"]
    o = execute_plan("pour", 0, off)[hand]
    assert o.reached and o.ik_error_m < 0.01
    # The fingers open to the plan's opening on the approach: not opened, they cannot take the cup.
    shut = copy.deepcopy(doc)
    shut["arms"][hand]["pregrasp"]["opening"] = 0.0
    assert not execute_plan("pour", 0, shut)[hand].lifted
    assert execute_plan("pour", 0, doc)[hand].lifted


def test_the_same_plan_slips_when_the_friction_is_scaled_down(pour_plan):
    """At 2 % of the friction (finger-object coefficient 0.01) 70 N per finger hold 1.4 N: less than
    the weight of the bottle (~0.45 kg), held by friction alone: the hand rises, the bottle stays.
    (The cup's hand closes around its handle, the load-aware choice's grasp: the handle hangs in the
    fingers whatever the friction, so it is not asserted here.)"""
    from dualgrasp.sim.execute import execute_plan

    assert pour_plan["arms"]["right"]["object"] == "bottle"
    assert execute_plan("pour", 0, pour_plan)["right"].lifted
    o = execute_plan("pour", 0, pour_plan, friction_scale=0.02)["right"]
    assert not o.lifted and o.cause == "slipped", o
    assert o.hand_rise_m > 0.09 and o.lift_m < 0.05, o
    with pytest.raises(ValueError, match="friction_scale"):
        execute_plan("pour", 0, pour_plan, friction_scale=0.0)


def test_bench_fields_run_the_same_plan_at_every_friction(pour_plan):
    from dualgrasp.sim.world import WorldConfig

    fields = _execution_fields("pour", 0, pour_plan, WorldConfig(), (0.02, 1.0), aligned=True)
    assert fields["aligned"] and fields["lifted"] and fields["task_success"]
    ex = fields["execution"]
    assert ex["success"] is True and ex["cause"] is None and set(ex["arms"]) == {"left", "right"}
    assert ex["friction"]["1"] == {"lifted": True, "task_success": True, "cause": None}
    low = ex["friction"]["0.02"]
    assert low["lifted"] is False and low["task_success"] is False and low["cause"] == "slipped"
    assert low["arms"]["right"]["cause"] == "slipped"  # the bottle, held by friction alone
    none = _execution_fields("pour", 0, None, WorldConfig(), (1.0,), aligned=False)
    assert none["lifted"] is False and none["execution"]["cause"] == "no_plan"


# ----------------------------------------------------------------------------------------------
# table.md


def _record(task, seed, *, aligned, by_friction, old=False):
    """A results.jsonl line with physics: by_friction {"0.7": (lifted, cause), "1": ..., "1.3": ...}."""
    rec = {"task": task, "seed": seed, "method": "ours", "group": "affordance", "success": aligned,
           "criteria": {"arms": True, "hands": True, "regions": aligned}, "cause": None if aligned else "regions.part"}
    lifted, cause = by_friction["1"]
    arms = {"right": {"object": "x", "approach_error_m": 0.03 if cause == "approach_blocked" else 0.001}}
    if old:  # before task success: only execution.success
        rec["execution"] = {"success": lifted, "arms": arms}
        return rec
    rec.update(aligned=aligned, lifted=lifted, task_success=aligned and lifted)
    rec["execution"] = {"success": lifted, "cause": cause, "arms": arms,
                        "friction": {f: {"lifted": li, "task_success": aligned and li, "cause": c}
                                     for f, (li, c) in by_friction.items()}}
    return rec


def _run(records, tasks=("pour", "sweep")):
    cfg = BenchConfig(tasks=tasks, trials=2, methods=("ours",), execute=True).resolved()
    return BenchRun(out=None, config=cfg, records=records, resumed=0, seconds=1.0)


def _table_rows(md: str, heading: str) -> list[str]:
    """The table rows after ``heading``'s line, up to the first blank line after them."""
    lines = md.split("\n")
    i = next(k for k, line in enumerate(lines) if line.startswith(heading))
    rows = []
    for line in lines[i + 1:]:
        if line.startswith("|"):
            rows.append(line)
        elif rows:
            break
    return rows


def test_table_puts_task_success_first_with_alignment_lifted_and_causes():
    ok, slip, drop = (True, None), (False, "slipped"), (False, "dropped")
    records = [
        _record("pour", 0, aligned=True, by_friction={"0.7": slip, "1": ok, "1.3": ok}),
        _record("pour", 1, aligned=False, by_friction={"0.7": ok, "1": ok, "1.3": ok}),
        _record("sweep", 0, aligned=True, by_friction={"0.7": drop, "1": (False, "approach_blocked"), "1.3": ok}),
        _record("sweep", 1, aligned=True, by_friction={"0.7": ok, "1": ok, "1.3": ok}),
    ]
    md = table_markdown(_run(records))
    assert md.startswith("# Task success in physics (%)")
    assert md.index("# Task success") < md.index("# Strategy alignment (%)")
    success = _table_rows(md, "# Task success in physics")
    # pour: 1 of 2 (the other is not aligned); sweep: 1 of 2 (the other not lifted); mean 50.
    assert success[2] == "| ours | 50 | 50 | 50 | **50** |"
    beside = {r.split("|")[1].strip(): r for r in _table_rows(md, "Beside it")[2:]}
    assert beside["ours: aligned"].endswith("| 50 | 100 | 75 | **75** |")
    assert beside["ours: lifted"].endswith("| 100 | 50 | 75 | **75** |")
    assert beside["ours: lifted (friction x0.7)"].endswith("| 50 | 50 | 50 | **50** |")
    assert beside["ours: task success (friction x0.7)"].endswith("| 0 | 50 | 25 | **25** |")
    assert beside["ours: task success (friction x1.3)"].endswith("| 50 | 100 | 75 | **75** |")
    causes = _table_rows(md, "## Physics failures by cause")
    assert causes[0] == "| method | friction | executed | not lifted | `approach_blocked` | `slipped` | `dropped` " \
                        "| approaches short |"
    assert causes[2:] == ["| ours | x0.7 | 4 | 2 | 0 | 1 | 1 | - |", "| ours | x1 | 4 | 1 | 1 | 0 | 0 | 1 |",
                          "| ours | x1.3 | 4 | 0 | 0 | 0 | 0 | - |"]


def test_table_reports_two_handed_lifts_and_steadying_arms():
    """The coordinated lifts (both kept contact, tilt, rise gap) and the arms that kept hold of an
    object that did not rise; records without these measures leave the section out."""
    ok = (True, None)
    coord = _record("stool", 0, aligned=True, by_friction={"0.7": ok, "1": ok, "1.3": ok})
    arm = dict(object="stool", approach_error_m=0.001, lift_m=0.09, coordinated=True, contact_kept=True,
               rise_gap_m=0.002)
    coord["execution"]["arms"] = {"left": {**arm, "max_tilt_deg": 1.0}, "right": {**arm, "max_tilt_deg": 1.0}}
    tilted = _record("stool", 1, aligned=True, by_friction={"0.7": ok, "1": ok, "1.3": ok})
    tilted["execution"]["arms"] = {"left": {**arm, "max_tilt_deg": 12.0, "contact_kept": False},
                                   "right": {**arm, "max_tilt_deg": 12.0, "rise_gap_m": 0.004}}
    pot = _record("open_pot", 0, aligned=True, by_friction={"0.7": ok, "1": (False, "slipped"), "1.3": ok})
    pot["execution"]["arms"] = {"left": dict(object="pot", lift_m=0.0, coordinated=False, contact_kept=True,
                                             max_tilt_deg=0.5, rise_gap_m=0.0),
                                "right": dict(object="lid", lift_m=0.09, coordinated=False, contact_kept=True,
                                              max_tilt_deg=2.0, rise_gap_m=0.0)}
    md = table_markdown(_run([coord, tilted, pot], tasks=("stool", "open_pot")))
    rows = _table_rows(md, "## Two hands")
    assert rows[2:] == ["| ours | 2 | 2 | 1 | 6.5 / 12.0 | 4.0 | 1 |"]
    old = _record("stool", 0, aligned=True, by_friction={"1": ok})
    assert "## Two hands" not in table_markdown(_run([old], tasks=("stool",)))


def test_old_records_without_task_success_still_read():
    old = [_record("pour", 0, aligned=True, by_friction={"1": (True, None)}, old=True),
           _record("pour", 1, aligned=False, by_friction={"1": (True, None)}, old=True),
           _record("sweep", 0, aligned=True, by_friction={"1": (False, None)}, old=True)]
    assert physics_outcome(old[0]) == {"lifted": True, "task_success": True, "cause": None}
    assert physics_outcome(old[1])["task_success"] is False
    assert physics_outcome(old[0], "0.7") is None
    md = table_markdown(_run(old))
    assert _table_rows(md, "# Task success in physics")[2] == "| ours | 50 | 0 | 25 | **25** |"
    beside = {r.split("|")[1].strip(): r for r in _table_rows(md, "Beside it")[2:]}
    assert beside["ours: lifted (friction x0.7)"].endswith("| - | - | - | **-** |")


def test_without_execute_the_table_is_the_alignment_table():
    cfg = BenchConfig(tasks=("pour",), trials=1, methods=("ours",)).resolved()
    rec = {"task": "pour", "seed": 0, "method": "ours", "success": True, "cause": None,
           "criteria": {"arms": True, "hands": True, "regions": True}, "execution": None}
    md = table_markdown(BenchRun(out=None, config=cfg, records=[rec], resumed=0, seconds=1.0))
    assert md.startswith("# Strategy alignment (%)") and "Task success" not in md
    assert "frictions" not in cfg.settings()
    assert BenchConfig(tasks=("pour",), execute=True).resolved().settings()["frictions"] == [0.7, 1.0, 1.3]


def test_bench_execute_records_task_success_and_resumes(tmp_path):
    """One trial through run_bench with --execute at two frictions: the fields are in the line and in
    table.md, and a rerun resumes it instead of running it again."""
    pytest.importorskip("pybullet")
    from dualgrasp.evaluation.bench import read_results, run_bench

    cfg = BenchConfig(tasks=("drill",), trials=1, methods=("ours",), execute=True, frictions=(0.7, 1.0))
    run = run_bench(cfg, tmp_path / "b")
    (rec,) = read_results(tmp_path / "b" / "results.jsonl")
    assert rec["aligned"] == rec["success"] and rec["task_success"] == (rec["aligned"] and rec["lifted"])
    assert set(rec["execution"]["friction"]) == {"0.7", "1"} and "execute" in rec["timings_s"]
    assert (tmp_path / "b" / "table.md").read_text().startswith("# Task success in physics (%)")
    again = run_bench(cfg, tmp_path / "b")
    assert again.resumed == 1 and again.records == run.records


def test_a_lift_stops_where_the_ik_would_jump_branches():
    """Lift waypoints solved one from the next: a reachable straight rise follows the arm's own
    branch in small steps; a waypoint out of reach (or on another branch only) stops the hand there,
    every later waypoint keeping the last joints, instead of a swing through the workspace."""
    from dualgrasp.robot.kinematics import PANDA_ARM, forward
    from dualgrasp.sim.execute import MAX_LIFT_STEP_RAD, lift_path

    q0 = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785])
    T0 = forward(q0, PANDA_ARM)
    ups = np.repeat(T0[None], 10, axis=0)
    ups[:, 2, 3] += np.arange(1, 11) * 0.01
    path = lift_path(ups, q0, model=PANDA_ARM, rng=np.random.default_rng(0))
    steps = np.abs(np.diff(np.vstack([q0, path]), axis=0)).max(axis=1)
    assert np.all(steps <= MAX_LIFT_STEP_RAD) and np.all(steps > 0)
    assert np.allclose([forward(q, PANDA_ARM)[2, 3] for q in path], ups[:, 2, 3], atol=1e-3)
    far = ups.copy()
    far[5:, :3, 3] += np.array([2.0, 0.0, 0.0])  # out of reach from the sixth waypoint on
    path = lift_path(far, q0, model=PANDA_ARM, rng=np.random.default_rng(0))
    assert np.allclose(path[5:], path[4])
    assert np.isclose(forward(path[4], PANDA_ARM)[2, 3], ups[4, 2, 3], atol=1e-3)
