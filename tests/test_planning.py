"""The planner end to end on simulated scenes of all nine tasks, and the plan CLI."""

from __future__ import annotations


import json
import time

import numpy as np
import pytest

pytest.importorskip("pybullet")

from chat_server import answer, chat_server  # noqa: E402,F401  (the fixture)
from cli_helpers import _restore_root_logger, assert_input_error, assert_nothing_written, run  # noqa: E402,F401
from dualgrasp.planning.document import PLAN_SCHEMA, plan_document  # noqa: E402
from dualgrasp.planning.choose import in_region  # noqa: E402
from dualgrasp.planning.plan import PlanConfig, plan_task  # noqa: E402
from dualgrasp.reasoning.rules import RulesReasoner  # noqa: E402
from dualgrasp.sim.tasks import load_task, task_ids  # noqa: E402
from dualgrasp.sim.world import save_simulated, simulate  # noqa: E402
from test_sim_world import EXACT_WORLD, truth_parts  # noqa: E402


@pytest.fixture(scope="module")
def plans():
    out = {}
    for t in task_ids():
        # Exact depth: these pin the planner's behaviour; what the sensor model costs is the
        # benchmark's to measure (benchmarks/results/alignment_sensor.md).
        sc = simulate(t, 5, EXACT_WORLD)
        start = time.perf_counter()
        out[t] = (sc, plan_task(sc.observation, sc.task.sentence, reasoner=RulesReasoner(),
                                rng=np.random.default_rng(0)))
        WALL_S[t] = time.perf_counter() - start
    return out


WALL_S: dict[str, float] = {}  # plan_task's wall time per task, filled by the fixture


def test_the_plans_total_time_holds_its_sequential_stages(plans):
    # What `dualgrasp plan` reports as its pipeline (benchmarks/cli_speed.py): `total` is
    # plan_task's wall time; perception, grasps, checks and choice are disjoint spans of it, one
    # after the other (the reasoner's stages run beside grasps), and sampling is part of choice.
    for task, (_, plan) in plans.items():
        t = plan.timings_s
        assert {"perception", "grasps", "grounding", "allocation", "cells", "checks", "choice", "sampling",
                "total"} <= set(t)
        assert 0 <= t["sampling"] <= t["choice"]
        assert t["perception"] + t["grasps"] + t["checks"] + t["choice"] <= t["total"] <= WALL_S[task], (task, t)
        assert max(t["grounding"], t["allocation"], t["cells"]) <= t["total"]


@pytest.mark.parametrize("task", list(task_ids()))
def test_plans_every_task_with_the_right_arms(plans, task):
    sc, plan = plans[task]
    truth = load_task(task).strategy.objects
    # The rules reasoner's names may differ from the task file's ("hand broom"): match by kind.
    assert len(plan.allocation) == len(truth)
    assert sorted(plan.allocation.values()) == sorted(t.arm for t in truth.values())
    doc = plan_document(plan)
    assert doc["schema"] == PLAN_SCHEMA
    used = {h for h in ("left", "right") if plan.arms[h] is not None}
    wanted = {h for t in truth.values() for h in (("left", "right") if t.arm == "bimanual" else (t.arm,))}
    assert used <= wanted
    # A hand left idle is always explained.
    for hand in wanted - used:
        assert any(hand in w for w in plan.warnings), plan.warnings
    parts = truth_parts(sc.truth)
    for hand in used:
        arm = plan.arms[hand]
        # The grasp lies on the object it claims, and inside its chosen cells.
        obj = next(o for o in plan.objects if o.name == arm.object)
        g = plan.candidates[[arm.grasp]]
        assert g.object_ids[0] == obj.proposal
        assert in_region(g, obj.grid.region(arm.cells), 0.01)[0]
        shapes = [s for (name, _), ss in parts.items() for s in ss
                  if any(o["name"] == name and o["target"] for o in sc.truth["objects"])]
        assert min(s.sdf(arm.center[None])[0] for s in shapes) < 0.03
        # The pre-grasp: chosen per grasp, 5-10 cm back on a line in the plane of the fingers, turned
        # at most 40 deg from the approach (docs/planning.md, "Approach paths").
        assert np.linalg.norm(arm.position - arm.pre_position) == pytest.approx(arm.pre_distance)
        assert 0.05 - 1e-9 <= arm.pre_distance <= 0.10 + 1e-9
        np.testing.assert_allclose(arm.pre_position + arm.pre_distance * arm.pre_direction, arm.position, atol=1e-9)
        assert abs(arm.pre_direction @ g.closings[0]) < 1e-6 and arm.pre_tilt_deg <= 40.0 + 1e-6
        assert arm.opening == pytest.approx(float(g.widths[0]))
        assert abs(np.linalg.norm(arm.quat_xyzw) - 1) < 1e-9
        assert g.approaches[0][2] <= 0.2  # never from below
    if plan.mode == "coordinated":
        assert plan.arms["left"].center[1] >= plan.arms["right"].center[1] - 0.01 or task == "open_bottle"
        assert np.linalg.norm(plan.arms["left"].center - plan.arms["right"].center) > 0.10


def test_almost_every_task_gets_all_its_hands(plans):
    # Thin handles seen from one side still get few grasp candidates (docs/grasps.md); the
    # benchmark measures the rate. Here: measured 8 of 9 tasks at seed 5 (open_pot's pot has none
    # in the chosen cell).
    complete = 0
    for task, (_, plan) in plans.items():
        wanted = {h for t in load_task(task).strategy.objects.values()
                  for h in (("left", "right") if t.arm == "bimanual" else (t.arm,))}
        complete += wanted == {h for h in ("left", "right") if plan.arms[h] is not None}
    assert complete >= 8


def test_no_grasp_in_the_cells_re_asks_the_reasoner_with_feedback(plans):
    """Grasps from another generator that hold none in the cells the reasoner chose, nor in the cells
    around them (the planner widens to those first), but some elsewhere on the drill: the reasoner
    is asked again, told which cells failed and where grasps are."""
    from dualgrasp.grasps.gripper import PANDA
    from dualgrasp.planning.choose import in_region
    from dualgrasp.planning.plan import _neighbours

    sc, first = plans["drill"]
    drill = next(o for o in first.objects if first.allocation[o.name] == "right")
    wider = _neighbours(drill.grid, drill.cells["right"])
    c = first.candidates
    there = (c.object_ids == drill.proposal) & (drill.grid.in_cells(PANDA.contact_centers(c), wider, 0.5)
                                                 | in_region(c, drill.grid.region(wider), 0.02))
    assert there.any() and (~there & (c.object_ids == drill.proposal)).any()
    reasoner = RulesReasoner()
    plan = plan_task(sc.observation, sc.task.sentence, reasoner=reasoner, rng=np.random.default_rng(0),
                     grasps=c[np.flatnonzero(~there)])
    cells = [e for e in reasoner.transcript.entries if e["step"] == "cells"]
    assert 2 <= len(cells) <= 1 + PlanConfig().max_reasks  # asked again, at most max_reasks times
    answers = [tuple(e["parsed"]["cell_robot_right"]) for e in cells]
    assert answers[1] != answers[0]
    # Each feedback names every cell tried so far.
    assert all(f"'{a[0]}'" in cells[-1]["request"]["feedback"] for a in answers[:-1])
    assert "reachable grasps exist in cell(s)" in cells[1]["request"]["feedback"]
    assert any("choose other cells" in w and "instead" in w for w in plan.warnings), plan.warnings


def test_no_grasp_on_the_object_at_all_is_said_without_re_asking(plans):
    """Another generator that found nothing: no choice of cells can help, so the reasoner is asked
    once and the plan says why (it used to ask three more times)."""
    from dualgrasp.grasps.graspset import GraspSet

    sc, _ = plans["drill"]
    reasoner = RulesReasoner()
    plan = plan_task(sc.observation, sc.task.sentence, reasoner=reasoner, rng=np.random.default_rng(0),
                     grasps=GraspSet.empty())
    assert plan.arms["right"] is None and plan.outcome == "no_grasp"
    assert len([e for e in reasoner.transcript.entries if e["step"] == "cells"]) == 1
    assert any("the grasps given hold none on it" in w and "no choice of cells" in w for w in plan.warnings), \
        plan.warnings
    assert not any("choose other cells" in w for w in plan.warnings), plan.warnings


def test_small_objects_get_cells_smaller_than_the_gripper(plans):
    from dualgrasp.reasoning.grid import cell_edge

    assert cell_edge(0.07, 0.22) == pytest.approx(0.044)  # a bottle: 1/5 of its height
    assert cell_edge(0.45, 0.20) == 0.08  # a tray: the gripper's opening
    assert cell_edge(0.03, 0.05) == 0.025  # never under a finger pad
    _, plan = plans["open_bottle"]
    grid = plan.objects[0].grid
    assert grid.rows >= 4  # cap, neck, body get cells of their own


def test_cells_of_maps_the_cells_points_back_to_their_cells(plans):
    _, plan = plans["pour"]
    grid = plan.objects[0].grid
    for label, pts in grid.cell_points.items():
        if len(pts):
            got = grid.cells_of(pts)
            assert np.mean(got == label) > 0.95
            assert grid.in_cells(pts, [label], 0.0).mean() > 0.85  # continuous: a border pixel row may fall out
    assert grid.cells_of(np.array([[5.0, 5.0, -5.0]]))[0] == ""


@pytest.mark.parametrize("task", ["open_bottle", "drill"])  # drill seed 5 was a strict xfail before the grip rule
def test_the_grasp_shows_in_the_chosen_cells(plans, task):
    # The contact centre projects into the hand's cells (the cap's cell, not the neck's below).
    from dualgrasp.grasps.gripper import PANDA

    _, plan = plans[task]
    for hand, arm in plan.arms.items():
        if arm is not None and not any("widened" in w for w in plan.warnings):
            grid = next(o for o in plan.objects if o.name == arm.object).grid
            g = plan.candidates[[arm.grasp]]
            assert grid.in_cells(PANDA.contact_centers(g), arm.cells, PlanConfig().cell_grow)[0], (task, hand)


def test_two_objects_on_one_cluster_never_share_a_grasp(plans):
    # Open the pot: pot and lid are one proposal (the lid touches the pot); the two hands are
    # chosen together, apart and clear of each other.
    _, plan = plans["open_pot"]
    left, right = plan.arms["left"], plan.arms["right"]
    assert left is not None and right is not None
    assert left.object == "pot" and right.object == "lid"
    assert np.linalg.norm(left.center - right.center) > PlanConfig().choice.min_hand_distance


def _plan_pads_test(plan):
    """The pads test ``plan_task`` ran for ``plan`` (with the cloud's round bodies, as it fits
    them): ``holds(grasps) -> (N,) bool``."""
    from dualgrasp.planning import plan as planning

    config = PlanConfig()
    return planning._pads_test(plan.perception, config, planning._round_sections(plan.perception, config))


def test_pads_verdicts_test_each_candidate_once_and_agree_with_the_pads_test(plans):
    """The plan's memoised pads test (the region pool and every re-ask ask it about the same
    candidates): each candidate is tested once, also after candidates are appended (dense
    re-sampling), and its verdicts are those of ``pads_hold`` on all the object's candidates at once."""
    from dualgrasp.grasps.graspset import GraspSet
    from dualgrasp.planning.plan import PadsVerdicts

    _, plan = plans["pour"]
    pads = _plan_pads_test(plan)

    tested = []
    verdicts = PadsVerdicts(lambda grasps: tested.append(len(grasps)) or pads(grasps))
    cands = plan.candidates
    for obj in plan.objects:
        on = np.flatnonzero(cands.object_ids == obj.proposal)
        expected = np.zeros(len(cands), dtype=bool)
        expected[on] = pads(cands[on])
        assert expected.any() and not expected.all()  # a real test: some hold, some do not
        before = sum(tested)
        assert np.array_equal(verdicts.holding(cands, obj.proposal), expected)
        assert sum(tested) - before == len(on)
        assert np.array_equal(verdicts.holding(cands, obj.proposal), expected)  # asked again: not tested
        assert sum(tested) - before == len(on)
    # Appended candidates (copies of the first object's): only they are tested, with the same verdicts.
    first = plan.objects[0].proposal
    on = np.flatnonzero(cands.object_ids == first)[:7]
    more = GraspSet.concatenate([cands, cands[on]])
    before = sum(tested)
    held = verdicts.holding(more, first)
    assert sum(tested) - before == len(on)
    assert np.array_equal(held[len(cands):], held[on])
    # Verdicts are by index: a set that does not extend the one tested (shorter, or reordered) is refused.
    with pytest.raises(ValueError, match="do not extend"):
        verdicts.holding(cands, first)
    with pytest.raises(ValueError, match="do not extend"):
        verdicts.holding(more[::-1], first)


def test_clear_of():
    from dualgrasp.grasps.graspset import GraspSet
    from dualgrasp.planning.choose import ChoiceConfig, clear_of

    R = np.tile(np.eye(3), (3, 1, 1))
    t = np.array([[0.5, 0.0, 0.1], [0.52, 0.0, 0.1], [0.5, 0.4, 0.1]])
    g = GraspSet(np.ones(3), np.full(3, 0.04), np.full(3, 0.02), np.full(3, 0.02), R, t, np.zeros(3, dtype=np.int64))
    assert clear_of(g, 0, ChoiceConfig()).tolist() == [False, False, True]


def test_baselines_run_and_differ(plans):
    from dualgrasp.planning.plan import prepare

    sc, ours = plans["pour"]
    # Perception and grasps once, as the benchmark does: the methods differ only after them.
    prepared = prepare(sc.observation, config=PlanConfig(), rng=np.random.default_rng(0))
    done = {}
    for method in ("geometry-only", "arm-only", "region-only", "part-seg"):
        p = done[method] = plan_task(None, sc.task.sentence, reasoner=RulesReasoner(), rng=np.random.default_rng(0),
                                     config=PlanConfig(method=method), prepared=prepared)
        assert p.method == method
        assert any(p.arms[h] is not None for h in ("left", "right"))
    geo = done["geometry-only"]
    # Geometry-only gives each object the arm on its side, whatever the task says.
    for name, arm in geo.allocation.items():
        obj = next(o for o in geo.objects if o.name == name)
        assert arm == ("left" if obj.center[1] > 0 else "right")


def test_plan_cli_writes_plan_crops_and_transcript(tmp_path, capsys):
    scene = save_simulated(simulate("open_bottle", 1), tmp_path / "scene")
    out = tmp_path / "plan"
    code, stdout, err = run(capsys, ["plan", scene, "--task", "Open the bottle", "--out", out])
    assert code == 0, err
    doc = json.loads((out / "plan.json").read_text())
    assert doc["allocation"] == {"bottle": "bimanual"} and doc["mode"] == "coordinated"
    for hand in ("left", "right"):
        g = doc["arms"][hand]["grasp"]
        assert len(g["position"]) == 3 and len(g["quat_xyzw"]) == 4 and 0 < g["width"] <= 0.08
    assert sorted(p.name for p in (out / "crops").iterdir()) == ["bottle.chosen.png", "bottle.png"]
    lines = (out / "transcript.jsonl").read_text().splitlines()
    assert {json.loads(line)["step"] for line in lines} >= {"extract", "allocate", "cells"}
    assert "left arm: grasps the bottle" in stdout


def test_plan_cli_with_an_openai_compatible_server(tmp_path, capsys, chat_server, monkeypatch):
    monkeypatch.setenv("DG_TEST_KEY", "sk-test-planning-1234")
    scene = save_simulated(simulate("sweep", 2), tmp_path / "scene")

    def handler(received):
        text = received.text()
        if '"arm"' in text and "Decide for each object" in text:
            return answer({"objects": [{"name": "broom", "arm": "right"}]})
        n = text.split("numbered 1 to ")[1].split(",")[0]
        return answer({"objects": ["broom"], "num_hands_robot": 1, "cell_robot_right": [n], "cell_robot_left": []})

    chat_server.handler = handler
    out = tmp_path / "plan"
    code, stdout, err = run(capsys, ["plan", scene, "--task", "Sweep the table with the hand broom",
                                     "--objects", "broom", "--reasoner", "openai", "--model", "test-vlm",
                                     "--base-url", chat_server.base_url, "--api-key-env", "DG_TEST_KEY", "--out", out])
    assert code == 0, err
    doc = json.loads((out / "plan.json").read_text())
    assert doc["reasoner"] == "openai" and doc["allocation"] == {"broom": "right"}
    assert doc["arms"]["right"] is not None and doc["arms"]["left"] is None
    # Two round trips: allocation, then the cells; the crop went as an image.
    assert len(chat_server.requests) == 2
    assert chat_server.requests[1].image_urls()[0].startswith("data:image/png;base64,")
    for path in out.rglob("*"):
        if path.is_file():
            assert b"sk-test-planning-1234" not in path.read_bytes(), path



def test_a_reasoner_server_that_is_not_there_fails_the_plan_before_the_grasp_generation(plans, caplog):
    from chat_server import free_port
    from dualgrasp.reasoning.base import ReasonerError
    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner

    sc, _ = plans["pour"]
    port = free_port()
    reasoner = OpenAIReasoner(model="m", base_url=f"http://127.0.0.1:{port}/v1", max_retries=4, backoff_s=5.0)
    with caplog.at_level("INFO", logger="dualgrasp"), \
            pytest.raises(ReasonerError, match=r"connection refused.*connection check"):
        plan_task(sc.observation, sc.task.sentence, reasoner=reasoner, rng=np.random.default_rng(0))
    assert any(r.name == "dualgrasp.perception" or r.name.startswith("dualgrasp.geometry") for r in caplog.records)
    # The generator logs one INFO line per call ("grasps: ... returned in ... s"): none ran.
    assert not [r for r in caplog.records if r.name == "dualgrasp.grasps.generator" and "returned" in r.getMessage()]


def test_plan_cli_bad_input(tmp_path, capsys):
    scene = save_simulated(simulate("drill", 0), tmp_path / "scene")
    out = tmp_path / "plan"
    for argv, names in (
        (["--method", "magic"], ["--method", "magic"]),
        (["--reasoner", "openai"], ["--model"]),
        (["--reasoner", "replay"], ["--transcript"]),
        (["--prompt-variant", "poetry"], ["--prompt-variant"]),
    ):
        code, stdout, err = run(capsys, ["plan", scene, "--task", "Pick up the drill", "--out", out, *argv])
        assert_input_error(code, stdout, err, *names)
        assert_nothing_written(out)


def test_grounding_by_user_masks_and_their_scene_round_trip(tmp_path):
    from dataclasses import replace

    from dualgrasp.io.scene_format import load_scene, save_scene
    from dualgrasp.scene import Observation

    sc = simulate("pour", 4)
    legend = {int(k): v for k, v in sc.truth["labels"].items()}
    views = []
    for v in sc.observation.views:
        labels = sc.part_labels[v.name]
        # A segmenter's masks, named as the user names the objects.
        masks = {user: np.isin(labels, [k for k, e in legend.items() if e["object"] == obj])
                 for user, obj in (("water bottle", "bottle"), ("mug", "cup"))}
        views.append(replace(v, masks=masks))
    obs = Observation(tuple(views), sc.observation.workspace)
    path = save_scene(obs, tmp_path / "scene")
    loaded = load_scene(path)
    assert sorted(loaded.views[0].masks) == ["mug", "water bottle"]
    np.testing.assert_array_equal(loaded.views[1].masks["mug"], views[1].masks["mug"])
    plan = plan_task(loaded, "Pour from the water bottle into the mug", reasoner=RulesReasoner(),
                     objects=["water bottle", "mug"], rng=np.random.default_rng(0),
                     config=PlanConfig(grounding="masks"))
    truth = {o["name"]: np.array(o["T_base_object"])[:3, 3] for o in sc.truth["objects"]}
    for name, obj in (("water bottle", "bottle"), ("mug", "cup")):
        o = next(x for x in plan.objects if x.name == name)
        assert np.linalg.norm(o.center[:2] - truth[obj][:2]) < 0.03, name
    # A name with no mask is not found (no arm, a warning), never guessed; a name matches the mask
    # holding all its words ("bottle" -> "water bottle").
    none = plan_task(loaded, "Lift the kettle", reasoner=RulesReasoner(), objects=["kettle"],
                     rng=np.random.default_rng(0), config=PlanConfig(grounding="masks"))
    assert none.outcome == "no_grasp" and none.allocation == {}
    assert any(w.startswith("kettle: not found") and "no mask named 'kettle'" in w and "mug, water bottle" in w
               for w in none.warnings), none.warnings
    short = plan_task(loaded, "Lift the bottle", reasoner=RulesReasoner(), objects=["bottle"],
                      rng=np.random.default_rng(0), config=PlanConfig(grounding="masks"))
    assert np.linalg.norm(short.objects[0].center[:2] - truth["bottle"][:2]) < 0.03


def test_vlm_grounding_on_a_set_of_marks_image(chat_server, monkeypatch):
    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner

    monkeypatch.setenv("DG_TEST_KEY", "sk-test-grounding")
    sc = simulate("drill", 6)

    def handler(received):
        text = received.text()
        if "give the number of the mark" in text:
            return answer({"objects": [{"name": "drill", "mark": 0}]})
        if "Decide for each object" in text:
            return answer({"objects": [{"name": "drill", "arm": "right"}]})
        n = int(text.split("numbered 1 to ")[1].split(",")[0])
        middle = str(n // 2 + 1)  # a cell on the object (the grid spans the object's crop)
        return answer({"objects": ["drill"], "num_hands_robot": 1, "cell_robot_right": [middle],
                       "cell_robot_left": []})

    chat_server.handler = handler
    reasoner = OpenAIReasoner(model="test-vlm", base_url=chat_server.base_url, api_key_env="DG_TEST_KEY",
                              backoff_s=0.05)
    plan = plan_task(sc.observation, "Pick up the drill", reasoner=reasoner, objects=["drill"],
                     rng=np.random.default_rng(0), config=PlanConfig(grounding="vlm"))
    grounding = chat_server.requests[0]
    assert "give the number of the mark" in grounding.text() and "0:" in grounding.text()
    assert grounding.image_urls()[0].startswith("data:image/png;base64,")  # the set-of-marks image
    assert plan.objects[0].proposal == 0 and plan.allocation == {"drill": "right"}
    assert [e["step"] for e in reasoner.transcript.entries][:2] == ["ground", "allocate"]
    assert "null when none of the marks is that object" in grounding.text()
    # A VLM that finds no such object says null: the name is reported, no arm, no guess.
    chat_server.handler = lambda received: answer({"objects": [{"name": "hammer", "mark": None}]})
    none = plan_task(sc.observation, "Pick up the hammer", reasoner=reasoner, objects=["hammer"],
                     rng=np.random.default_rng(0), config=PlanConfig(grounding="vlm"))
    assert none.outcome == "no_grasp" and none.allocation == {}
    assert any(w.startswith("hammer: not found") for w in none.warnings), none.warnings


def _drifting_vlm(received):
    """A VLM that drifts from the format: step 1 names only the bottle ("Bottle", "Right arm"), step 2
    gives several cells for its hand and a num_hands_robot of 2, the cells as numbers."""
    text = received.text()
    if "Decide for each object" in text:
        return answer({"objects": [{"name": "Bottle", "arm": "Right arm"}], "comment": "the cup is obvious"})
    n = int(text.split("numbered 1 to ")[1].split(",")[0])
    hand = "left" if "('left')" in text else "right"
    middle = n // 2 + 1
    return answer({"objects": ["whatever"], "num_hands_robot": 2, f"cell_robot_{hand}": [middle - 1, middle, middle + 1]})


def test_plan_reads_a_drifting_vlm_generously(chat_server, monkeypatch):
    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner

    monkeypatch.setenv("DG_TEST_KEY", "sk-test-drift")
    sc = simulate("pour", 0)
    chat_server.handler = _drifting_vlm
    reasoner = OpenAIReasoner(model="test-vlm", base_url=chat_server.base_url, api_key_env="DG_TEST_KEY",
                              backoff_s=0.05)
    plan = plan_task(sc.observation, "Pour from the bottle into the cup", reasoner=reasoner,
                     objects=["bottle", "cup"], rng=np.random.default_rng(0))
    # Nothing was asked twice: one allocation, one cells question per object.
    steps = [e["step"] for e in reasoner.transcript.entries]
    assert steps.count("allocate") == 1 and steps.count("cells") >= 2
    assert all(e["accepted"] for e in reasoner.transcript.entries)
    assert plan.allocation["bottle"] == "right" and plan.allocation["cup"] in ("left", "right", "bimanual")
    assert plan.outcome != "no_grasp", plan.warnings
    w = "\n".join(plan.warnings)
    assert "cup: the reasoner's allocation gave it no arm; the default gives it" in w
    assert "read generously" in w and "their union" in w and "num_hands_robot 2 disagrees" in w
    bottle = next(o for o in plan.objects if o.name == "bottle")
    assert len(bottle.cells["right"]) >= 2 and bottle.cells["left"] == []
    # The notes are in the transcript too, with the answers as used.
    cells = [e for e in reasoner.transcript.entries if e["step"] == "cells" and e["object"] == "bottle"]
    assert any("their union" in n for n in cells[0]["notes"]) and cells[0]["parsed"]["num_hands_robot"] == 1


def test_vlm_grounding_that_leaves_a_name_out_falls_back_to_the_size_priors(chat_server, monkeypatch):
    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner

    monkeypatch.setenv("DG_TEST_KEY", "sk-test-grounding")
    sc = simulate("pour", 0)

    def handler(received):
        text = received.text()
        if "give the number of the mark" in text:
            return answer({"objects": [{"name": "kettle", "mark": 0}]})  # neither name: nothing usable...
        return _drifting_vlm(received)

    chat_server.handler = handler
    reasoner = OpenAIReasoner(model="test-vlm", base_url=chat_server.base_url, api_key_env="DG_TEST_KEY",
                              backoff_s=0.05, max_repairs=0)
    from dualgrasp.reasoning.base import ReasonerError

    with pytest.raises(ReasonerError, match="'kettle' was not asked for"):  # ...so it is asked again
        plan_task(sc.observation, "Pour", reasoner=reasoner, objects=["bottle", "cup"],
                  rng=np.random.default_rng(0), config=PlanConfig(grounding="vlm"))
    geometric = plan_task(sc.observation, "Pour", reasoner=RulesReasoner(), objects=["bottle", "cup"],
                          rng=np.random.default_rng(0))
    bottle_mark = next(o.proposal for o in geometric.objects if o.name == "bottle")
    chat_server.handler = lambda r: (answer({"objects": [{"name": "BOTTLE", "mark": str(bottle_mark)}]})
                                     if "give the number of the mark" in r.text() else _drifting_vlm(r))
    plan = plan_task(sc.observation, "Pour", reasoner=reasoner, objects=["bottle", "cup"],
                     rng=np.random.default_rng(0), config=PlanConfig(grounding="vlm"))
    assert {o.name: o.proposal for o in plan.objects} == {o.name: o.proposal for o in geometric.objects}
    assert any(w.startswith("cup: the reasoner's grounding gave it no mark; grounded by the size priors")
               for w in plan.warnings), plan.warnings


# The part-seg baseline's generic-part detector, on hand-made grids (top views; x forward, y left).

def _cell_request(points: dict, arm: str, rows: int, cols: int, pitch: float, height: float = 0.05):
    """A CellRequest whose populated cells are ``points``: ``{(row, col): num_points}``, each
    cell's centre on a ``pitch`` grid (row 0 the farthest in x, column 0 the most +y)."""
    from dualgrasp.reasoning.base import CellGeometry, CellRequest, ObjectSummary

    cells = []
    for r in range(rows):
        for c in range(cols):
            label, n = str(r * cols + c + 1), points.get((r, c), 0)
            if n:
                centre = np.array([0.5 + ((rows - 1) / 2 - r) * pitch, ((cols - 1) / 2 - c) * pitch, height])
                cells.append(CellGeometry(label, r, c, n, centre, height + 0.01, height - 0.01,
                                          float(np.linalg.norm(centre[:2] - [0.5, 0.0])), 0.8 * pitch))
            else:
                cells.append(CellGeometry(label, r, c, 0, np.full(3, np.nan), *[float("nan")] * 4))
    obj = ObjectSummary("object", 0, np.array([0.5, 0.0, height]), np.array([cols * pitch, rows * pitch, 0.1]))
    return CellRequest(task="", obj=obj, arm=arm, image=np.zeros((8, 8, 3), np.uint8), rows=rows, cols=cols,
                       cells=tuple(cells), image_right_in_rig=np.array([0.0, -1.0, 0.0]))


def _label(rows_cols: tuple[int, int], cols: int) -> str:
    return str(rows_cols[0] * cols + rows_cols[1] + 1)


def test_part_seg_finds_both_handles_of_a_pot():
    from dualgrasp.planning.plan import _generic_part_cells

    # A round body (5 x 5 cells of 0.045 m, corners off, its rim cells half full) and one handle
    # cell sticking out on each side in y, at the middle row; the handles hold fewer points.
    body = {(r, c): 1000 for r in range(5) for c in range(1, 6)}
    for corner in ((0, 1), (0, 5), (4, 1), (4, 5)):
        del body[corner]
    for rim in ((0, 2), (0, 4), (4, 2), (4, 4), (1, 1), (3, 1), (1, 5), (3, 5)):
        body[rim] = 500
    req = _cell_request({**body, (2, 0): 250, (2, 6): 250}, "bimanual", rows=5, cols=7, pitch=0.045)
    ans = _generic_part_cells(req)
    assert ans.num_hands_robot == 2
    assert {*ans.cell_robot_left, *ans.cell_robot_right} == {_label((2, 0), 7), _label((2, 6), 7)}


def test_part_seg_finds_the_end_handles_of_a_tray():
    from dualgrasp.planning.plan import _generic_part_cells

    # A 4 x 6 cell plate (0.07 m cells, long along y) with a two-cell handle bar beyond each end,
    # centred across the plate. The handles are as thick as the plate's edge cells: only where
    # they are tells them apart.
    plate = {(r, c): 2500 for r in range(4) for c in range(1, 7)}
    handles = {(1, 0): 800, (2, 0): 800, (1, 7): 800, (2, 7): 800}
    req = _cell_request({**plate, **handles}, "bimanual", rows=4, cols=8, pitch=0.07)
    ans = _generic_part_cells(req)
    left, right = ans.cell_robot_left[0], ans.cell_robot_right[0]
    assert {left, right} <= {_label(rc, 8) for rc in handles}
    # One on each handle (columns 0 and 7), not two cells of one handle.
    assert {int(left) % 8, int(right) % 8} == {1, 0}


def test_part_seg_takes_the_body_of_an_upright_bottle():
    from dataclasses import replace

    from dualgrasp.planning.plan import _generic_part_cells
    from dualgrasp.reasoning.base import CellGeometry

    # Side view of a bottle: 5 rows (cap on top) x 2 columns, the centres within 2 cm of the axis.
    req = _cell_request({}, "right", rows=5, cols=2, pitch=0.03)
    rng = np.random.default_rng(0)
    counts = [(150, 200), (500, 550), (700, 650), (680, 720), (260, 240)]  # cap, shoulder, body x2, base
    cells = []
    for r in range(5):
        for c in range(2):
            xy = np.array([0.5, 0.0]) + rng.uniform(-0.015, 0.015, 2)
            z = 0.2 - 0.045 * r
            cells.append(CellGeometry(str(r * 2 + c + 1), r, c, counts[r][c], np.array([*xy, z]), z + 0.02,
                                      z - 0.02, float(np.linalg.norm(xy - [0.5, 0.0])), 0.03))
    ans = _generic_part_cells(replace(req, cells=tuple(cells)))
    assert ans.num_hands_robot == 1 and ans.cell_robot_left == []
    assert ans.cell_robot_right == ["8"]  # the most populated cell: the body, not the cap


def test_part_seg_takes_a_cups_handle_and_a_stools_seat_by_side():
    from dualgrasp.planning.plan import _generic_part_cells

    # Cup from above: a 3 x 3 body and a one-cell handle off its +x side (row 0 is farthest in x).
    cup = {(r, c): 900 for r in range(1, 4) for c in range(3)}
    ans = _generic_part_cells(_cell_request({**cup, (0, 1): 200}, "left", rows=4, cols=3, pitch=0.03))
    assert ans.cell_robot_left == [_label((0, 1), 3)] and ans.cell_robot_right == []
    # A stool's seat has no handle: two well-populated seat cells, the most +y and the most -y.
    seat = {(r, c): 2400 for r in range(4) for c in range(5)}
    ans = _generic_part_cells(_cell_request(seat, "bimanual", rows=4, cols=5, pitch=0.065, height=0.22))
    cols = {int(ans.cell_robot_left[0]) % 5, int(ans.cell_robot_right[0]) % 5}
    assert cols == {1, 0}  # columns 0 (+y) and 4 (-y)


def test_names_no_candidate_fits_are_reported_and_pins_win(tmp_path, capsys):
    """Honest grounding through the CLI: "the towel" on a table holding a bottle is not found (a
    warning naming it and the size prior, no arm, exit 3); an unknown noun is not guessed; a pin
    (--objects NAME=MARK) takes its mark; a bad pin is one line."""
    import json

    from cli_helpers import run
    from dualgrasp.io.scene_format import save_scene
    from dualgrasp.sim.world import simulate

    save_scene(simulate("open_bottle", 14).observation, tmp_path / "scene")
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "hand me the towel", "--out", tmp_path / "a"])
    doc = json.loads((tmp_path / "a" / "plan.json").read_text())
    assert code == 3 and doc["outcome"] == "no_grasp" and doc["allocation"] == {}, out + err
    assert any(w.startswith("towel: not found") and "size of a sponge" in w for w in doc["warnings"]), doc["warnings"]
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "dance a little jig", "--out", tmp_path / "b",
                                  "--objects", "jig,bottle"])
    assert "does not know: dance, little, jig" in out
    doc = json.loads((tmp_path / "b" / "plan.json").read_text())
    assert list(doc["allocation"]) == ["bottle"]
    assert any(w.startswith("jig: not found") and "vocabulary" in w for w in doc["warnings"]), doc["warnings"]
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the gizmo", "--out", tmp_path / "c",
                                  "--objects", "gizmo=0"])
    doc = json.loads((tmp_path / "c" / "plan.json").read_text())
    assert code == 0 and doc["objects"][0]["name"] == "gizmo" and doc["objects"][0]["proposal"] == 0, out + err
    # A pin is obeyed, but a pin off the name's size prior is said.
    code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the flashlight", "--out",
                                  tmp_path / "e", "--objects", "flashlight=0"])
    doc = json.loads((tmp_path / "e" / "plan.json").read_text())
    assert doc["objects"][0]["proposal"] == 0
    assert any(w.startswith("flashlight: grounded on mark 0, but") and "factor" in w for w in doc["warnings"])
    for bad, words in (("gizmo=9", "there is no mark 9"), ("gizmo=x", "proposal number"), ("a,a", "listed twice"),
                       (" , ", "names no object"), ("", "names no object"), ("Cup, cup", "'cup' is listed twice"),
                       ("cup=0, the  CUP", "listed twice (as 'cup')"), ("=3", "expected NAME or NAME=MARK")):
        code, out, err = run(capsys, ["plan", tmp_path / "scene", "--task", "pick up the gizmo",
                                      "--out", tmp_path / "d", "--objects", bad])
        # The progress log (INFO) may come first; the error is one line, the last.
        lines = err.strip().splitlines()
        assert code == 2 and words in lines[-1] and lines[-1].startswith("error:") and err.count("error:") == 1, err
        assert not (tmp_path / "d").exists()


def test_a_region_whose_grasps_do_not_hold_re_asks_the_reasoner():
    """Pour, seed 0, as the benchmark sees it (Kinect v1 depth, two distractors): the rules
    reasoner sees no handle and points the cup's hand at the body, whose 7.6 cm the 8 cm opening
    cannot pass with its margins; the only grasps there sit on its near half (the pads fail: the
    body widens towards the fingertips beyond the friction cone) and slipped in physics. The
    planner now says so and where grasps that hold are; the reasoner moves the hand to the handle,
    and the grasp there holds (its pads on the true handle). Before, the weak body grasp was kept."""
    from dataclasses import replace

    from dualgrasp.evaluation.bench import sensor_model
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.grasps.generator import pads_hold
    from dualgrasp.grasps.gripper import PANDA
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import prepare
    from dualgrasp.sim.world import CameraRig, WorldConfig

    sc = simulate("pour", 0, WorldConfig(clutter=2, rig=CameraRig(sensor=sensor_model("kinect-v1"))))
    base = PlanConfig(perception=PerceptionConfig(measure=False, proposals=ProposalConfig(split="regions")))
    prepared = prepare(sc.observation, config=base, rng=np.random.default_rng(0))
    reasoner = RulesReasoner()
    plan = plan_task(None, sc.task.sentence, reasoner=reasoner, config=base, rng=np.random.default_rng(0),
                     prepared=prepared)
    cup = plan.arms["left"]
    assert cup is not None and cup.object == "cup"
    per = plan.perception
    g = plan.candidates[cup.grasp]
    assert pads_hold(g, per.cloud.points, per.proposals.labels, base.grasp, plane=per.proposals.plane).all()
    assert any("do not hold" in w and "instead" in w for w in plan.warnings), plan.warnings
    asked = [e for e in reasoner.transcript.entries if e["step"] == "cells" and e["object"] == "cup"]
    assert len(asked) == 2 and "do not hold" in asked[-1]["request"]["feedback"]
    # The pads on the true handle, not on the body.
    parts = truth_parts(sc.truth)
    centre = PANDA.contact_centers(g)
    near = {part: min(float(s.sdf(centre)[0]) for s in shapes) for (obj, part), shapes in parts.items() if obj == "cup"}
    assert near["handle"] < 0.002 < near["body"], near
    # Off, the weak grasp on the body stays (what the benchmark lost in physics).
    off = plan_task(None, sc.task.sentence, reasoner=RulesReasoner(), config=replace(base, reask_weak=False),
                    rng=np.random.default_rng(0), prepared=prepared)
    g_off = off.candidates[off.arms["left"].grasp]
    assert not pads_hold(g_off, per.cloud.points, per.proposals.labels, base.grasp, plane=per.proposals.plane).any()


def test_a_region_whose_grasps_do_not_hold_is_sampled_densely():
    """Stir, seed 3, as the benchmark sees it: the rules reasoner puts the fork's hand on the
    handle's end, and of the whole-scene candidates there (7) none has its pads on the lying
    handle (the fingertips stop on or above its top edge). The dense re-sampling of a region ran
    only when fewer than 5 candidates showed there, so the weak grasp was taken and the fork
    slipped; now only grasps that hold count, the cells are sampled densely, and the grasp taken
    there holds, its pads on the true handle (it lifts the fork in physics). The region stays."""
    from dataclasses import replace

    from dualgrasp.evaluation.bench import BenchConfig, sensor_model
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.grasps.generator import pads_hold
    from dualgrasp.grasps.gripper import PANDA
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import prepare
    from dualgrasp.sim.world import CameraRig, WorldConfig

    cfg = BenchConfig()
    sc = simulate("stir", 3, WorldConfig(clutter=cfg.clutter, rig=CameraRig(sensor=sensor_model(cfg.sensor))))
    base = PlanConfig(variant=cfg.variant, grounding=cfg.grounding, perception=PerceptionConfig(
        measure=False, proposals=ProposalConfig(split=cfg.split)))
    prepared = prepare(sc.observation, config=base, rng=np.random.default_rng(3))
    plan = plan_task(None, sc.task.sentence, reasoner=RulesReasoner(), config=replace(base, method="ours"),
                     rng=np.random.default_rng(3), prepared=prepared)
    fork = plan.arms["right"]
    assert fork is not None and fork.object == "fork" and fork.cells == ["7"]
    per = plan.perception
    g = plan.candidates[fork.grasp]
    assert pads_hold(g, per.cloud.points, per.proposals.labels, base.grasp, plane=per.proposals.plane,
                     voxel=per.cloud.voxel_size).all()
    # Of the whole-scene candidates in those cells, none held (what was taken before).
    assert fork.grasp >= len(prepared.candidates)
    # The true handle between the pads, along the approach through the grasp (before: nowhere,
    # the fingertips stopped 0.5 mm above it).
    handle = truth_parts(sc.truth)["fork", "handle"]
    step = 0.0005
    z = np.arange(g.depths[0] - PANDA.pad_length, g.depths[0] + step / 2, step)
    line = g.translations[0] + z[:, None] * g.approaches[0]
    inside = np.min([shape.sdf(line) for shape in handle], axis=0) < 0
    assert inside.any()


def _bench_marks(task: str, seed: int, names: tuple[str, ...]):
    """The benchmark's scene of ``task`` at ``seed`` (sensor model, two distractors), its
    proposals' summaries as the plan's grounding makes them (the size box) and the rules reasoner's
    grounding of ``names`` on them:
    ``(truth, perception, marks, {name: mark})``."""
    from dualgrasp.evaluation.bench import BenchConfig, sensor_model
    from dualgrasp.perception import PerceptionConfig, perceive
    from dualgrasp.planning.plan import _summary
    from dualgrasp.reasoning.base import GroundingRequest
    from dualgrasp.sim.truth import parse_truth
    from dualgrasp.sim.world import CameraRig, WorldConfig

    sc = simulate(task, seed, WorldConfig(clutter=2, rig=CameraRig(sensor=sensor_model(BenchConfig().sensor))))
    p = perceive(sc.observation, PerceptionConfig(measure=False), rng=np.random.default_rng(seed))
    marks = {o.id: _summary(f"#{o.id}", o, np.eye(4), p.proposals.plane, sizing=True) for o in p.proposals.objects}
    ans = RulesReasoner().ground(GroundingRequest(task=sc.task.sentence, names=names,
                                                  image=np.zeros((4, 4, 3), np.uint8), marks=marks))
    return parse_truth(sc.truth), p, marks, {o.name: o.mark for o in ans.objects}


def test_grounding_tells_the_cup_from_a_can_of_its_size():
    """Issue 14: in the benchmark's pour scene at seed 10 (sensor model, two distractors) a can
    stands beside the cup, both within a cup's size prior, and the can's size is the more typical
    one: the size priors alone grounded "cup" on the can. The cup's side handle decides."""
    truth, p, _, got = _bench_marks("pour", 10, ("bottle", "cup"))
    assert {o.kind for o in truth.distractors} >= {"can"}
    for name in ("bottle", "cup"):
        pts = p.proposals.objects[got[name]].points
        on = np.mean(np.abs(truth.object(name).sdf(pts)) < 0.01)
        assert on > 0.8, (name, got, on)


def test_grounding_tells_the_drill_from_a_box_of_its_size():
    """Issue 14: in the benchmark's drill scene at development seed 4 (sensor model, two
    distractors) the drill's proposal took a few of a vegetable's points (12.5 cm across, a little
    more than a drill's 10), while a distractor box fits a drill's size prior: the size priors
    alone grounded "drill" on the box. The drill's side profile narrows to its grip under the body,
    the box's does not: the measured grip waist decides."""
    from dualgrasp.reasoning.rules import GRIP_WAIST

    truth, p, marks, grounded = _bench_marks("drill", 4, ("drill",))
    assert {o.kind for o in truth.distractors} >= {"box"}
    got = grounded["drill"]
    pts = p.proposals.objects[got].points
    assert np.mean(np.abs(truth.object("drill").sdf(pts)) < 0.01) > 0.8
    assert marks[got].grip_waist < GRIP_WAIST
    box = truth.object("box")
    others = [m for m, o in enumerate(p.proposals.objects) if np.mean(np.abs(box.sdf(o.points)) < 0.01) > 0.8]
    assert others and all(marks[m].grip_waist > GRIP_WAIST for m in others)


def test_grounding_checks_a_size_on_the_size_box_not_a_neighbours_stray_points():
    """Issue 14, sixteenth session: in the benchmark's pour scene at development seed 58 (sensor
    model, two distractors) 23 of a bowl's edge points joined the bottle's own proposal and
    stretched its box from the bottle's 6.3 cm to 13.4 cm, beyond a bottle's 12 cm, while a
    distractor box (10.8 x 8.3 x 15.7 cm) fits a bottle's prior: "bottle" went to the box. The size
    box leaves those few points out: "bottle" is the bottle's proposal."""
    from dualgrasp.reasoning.rules import KINDS

    truth, p, marks, got = _bench_marks("pour", 58, ("bottle", "cup"))
    assert {o.kind for o in truth.distractors} >= {"box"}
    for name in ("bottle", "cup"):
        prop = p.proposals.objects[got[name]]
        assert np.mean(np.abs(truth.object(name).sdf(prop.points)) < 0.01) > 0.9, (name, got)
    bottle = p.proposals.objects[got["bottle"]]
    longest = next(k for k in KINDS if k.name == "bottle").prior[0][1]
    assert bottle.extent[0] > longest  # the full box is off a bottle's prior ...
    assert marks[got["bottle"]].extent[0] < longest  # ... the size box is not


def test_the_cap_hand_holds_the_cap_not_the_neck_under_the_cap_cells_border():
    """Open the bottle, development seed 1, as the benchmark plans it (sensor model, distractors).
    The cap's cell is only the cap; its border, grown by a tenth of a cell, took in grasps centred
    on the neck 1.2 cm under the cap's lowest point (the contact centre lies inside the bottle,
    behind the surface the crop shows, and the camera looks down: it projects higher in the crop
    than the surface at its height), and the pair choice took one. A point in a cell's border
    counts only if it is not under the cell's lowest point: the cap hand now holds the cap."""
    from dataclasses import replace

    from dualgrasp.evaluation.bench import BenchConfig, sensor_model
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.grasps.gripper import PANDA
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import prepare
    from dualgrasp.sim.truth import parse_truth
    from dualgrasp.sim.world import CameraRig, WorldConfig

    cfg = BenchConfig()
    robot = cfg.robot_model()
    sc = simulate("open_bottle", 1, WorldConfig(robot=robot, clutter=cfg.clutter,
                                                rig=CameraRig(sensor=sensor_model(cfg.sensor))))
    truth = parse_truth(sc.truth)
    config = PlanConfig(variant=cfg.variant, perception=PerceptionConfig(
        measure=False, proposals=ProposalConfig(split=cfg.split)))
    prepared = prepare(sc.observation, config=config, rng=np.random.default_rng(1))
    plan = plan_task(None, sc.task.sentence, reasoner=RulesReasoner(), robot=robot,
                     config=replace(config, method="ours"), rng=np.random.default_rng(1), prepared=prepared)
    cap = plan.arms["right"]
    assert cap is not None and cap.object == "bottle"
    centres = PANDA.contact_centers(plan.candidates)
    hit = truth.part_at(centres[cap.grasp])
    assert (hit.object, hit.part) == ("bottle", "cap"), hit
    # The mechanism: grasps whose contact centre projects into the cap cell's grown border and lies
    # under the cell's lowest point exist (the old border took them), and none of them counts.
    grid = plan.objects[0].grid
    (label,) = cap.cells
    cell = grid.cells[int(label) - 1]
    assert cell.num_points and cell.bottom_height > 0.15  # the cap's cell: only the top of the bottle
    r, c = divmod(int(label) - 1, grid.cols)
    cr = grid.grid_coords(centres)
    g = PlanConfig().cell_grow
    grown = (cr[:, 0] >= c - g) & (cr[:, 0] < c + 1 + g) & (cr[:, 1] >= r - g) & (cr[:, 1] < r + 1 + g)
    inside = (cr[:, 0] >= c) & (cr[:, 0] < c + 1) & (cr[:, 1] >= r) & (cr[:, 1] < r + 1)
    under = (grown & ~inside & (grid.plane.height(centres) < cell.bottom_height)
             & (plan.candidates.object_ids == grid.proposal))
    assert under.any()
    assert not grid.in_cells(centres[under], [label], g).any()


def _bench_plan(task: str, seed: int):
    """``task`` at ``seed`` planned as the benchmark plans it (sensor model, distractors, rules)."""
    from dataclasses import replace

    from dualgrasp.evaluation.bench import BenchConfig, sensor_model
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.planning.plan import prepare
    from dualgrasp.sim.world import CameraRig, WorldConfig

    cfg = BenchConfig()
    robot = cfg.robot_model()
    sc = simulate(task, seed, WorldConfig(robot=robot, clutter=cfg.clutter,
                                          rig=CameraRig(sensor=sensor_model(cfg.sensor))))
    config = PlanConfig(variant=cfg.variant, perception=PerceptionConfig(
        measure=False, proposals=ProposalConfig(split=cfg.split)))
    prepared = prepare(sc.observation, config=config, rng=np.random.default_rng(seed))
    return sc, plan_task(None, sc.task.sentence, reasoner=RulesReasoner(), robot=robot,
                         config=replace(config, method="ours"), rng=np.random.default_rng(seed), prepared=prepared)


def test_no_pair_on_one_object_says_which_filter_left_none():
    """Open the bottle, development seed 11, as the benchmark plans it: the bottle stands on the
    right, a can touching it on the left arm's side (its body lower down is behind the can), so the
    left hand's only reachable body grasp is high on the body, within 10 cm of every cap grasp. The
    plan has no grasp, and its warning says why in metres (it said only "no collision-free left/right
    grasp pair"), with the distance measured on the hands' own grasps."""
    from dualgrasp.grasps.gripper import PANDA

    _, plan = _bench_plan("open_bottle", 11)
    assert plan.outcome == "no_grasp"
    (why,) = [w for w in plan.warnings if "left/right grasp pair" in w]
    assert "the hands need more than 0.10 m" in why, why
    centres = PANDA.contact_centers(plan.candidates)
    left, right = centres[plan.survivors["left"]], centres[plan.survivors["right"]]
    farthest = np.linalg.norm(left[:, None] - right[None], axis=-1).max()
    assert farthest <= PlanConfig().choice.min_hand_distance
    assert f"are at most {farthest:.3f} m apart" in why, (why, farthest)
    assert f"the left hand's {len(left)} grasp" in why and f"the right hand's {len(right)} are" in why, why


def test_a_pair_on_two_objects_takes_grasps_that_both_hold():
    """Open the pot, development seed 15, as the benchmark plans it: the left hand holds the pot
    by a handle, the right lifts the lid by its knob (two objects on one cluster). The pot's
    grasps rank about a tenth of the knob's (its weight's torque on a handle), and the best pot
    grasps are not clear of the knob's best grasp. Summed, the pair search kept the knob's best
    grasp and went down the pot's list to one whose pads do not hold the handle (it slipped in
    physics); ranked by the product, pairs whose two grasps hold first, both hands' grasps hold
    and the pot's is the best of its region (the knob's second best beside it)."""
    from dualgrasp.grasps.load import load_scores

    _, plan = _bench_plan("open_pot", 15)
    assert plan.outcome == "planned" and plan.allocation == {"pot": "left", "lid": "right"}
    per = plan.perception
    chosen = np.array([plan.arms["left"].grasp, plan.arms["right"].grasp])
    held = _plan_pads_test(plan)(plan.candidates[chosen])
    assert held.all(), held
    # The pot hand's grasp is the best its region offers by the plan's own ranking.
    pot = next(o for o in plan.objects if o.name == "pot")
    prop = next(p for p in per.proposals.objects if p.id == pot.proposal)
    pool = np.zeros(len(plan.candidates), dtype=bool)
    pool[plan.survivors["left"]] = True
    ranking = load_scores(plan.candidates, {prop.id: prop.points}, plane=per.proposals.plane, mask=pool,
                          normals={prop.id: per.cloud.normals[prop.indices]})
    assert plan.arms["left"].grasp == plan.survivors["left"][np.argmax(ranking[plan.survivors["left"]])]


def test_arms_that_clash_ask_for_cells_where_both_grasps_hold():
    """Stir, development seed 53, as the benchmark plans it: the bowl hand's one grasp in its cell
    does not hold the bowl (the rules reasoner, told so, keeps the cell: no other cell serves the
    task), and its arm clashes with the fork arm at every fork grasp that holds, so the pair search
    took a fork grasp 8 mm above the handle (the fork slipped in physics). Now the bowl hand is asked
    again for cells where a reachable grasp that holds clears the other arm, and the new pair's two
    grasps hold (before: neither did)."""
    from dualgrasp.evaluation.score import score_plan
    from dualgrasp.sim.truth import parse_truth

    sc, plan = _bench_plan("stir", 53)
    assert plan.outcome == "planned" and plan.allocation == {"bowl": "left", "fork": "right"}
    asked = [w for w in plan.warnings if "in which both grasps hold" in w]
    assert len(asked) == 1 and asked[0].startswith("bowl:") and "the reasoner chose" in asked[0], plan.warnings
    chosen = np.array([plan.arms["left"].grasp, plan.arms["right"].grasp])
    assert _plan_pads_test(plan)(plan.candidates[chosen]).all()
    score = score_plan(parse_truth(sc.truth), plan_document(plan)).to_json()["grasps"]
    assert (score["left"]["object"], score["right"]["object"]) == ("bowl", "fork"), score


def test_a_hand_offered_only_cells_its_rule_does_not_allow_keeps_its_cell():
    """Pour, development seed 54, as the benchmark plans it: the bottle hand's grasp does not hold
    by the pads test (it lifted the bottle in physics) and the arms clash at its grasps that do; the
    cells offered where grasps that hold clear the other arm are the bottle's neck. The pair the
    arms left is kept: the rules reasoner moves a hand only to an offered cell its own rule allows
    (it took the neck, and the bottle slipped)."""
    from dualgrasp.evaluation.score import score_plan
    from dualgrasp.sim.truth import parse_truth

    sc, plan = _bench_plan("pour", 54)
    assert plan.outcome == "planned" and plan.allocation == {"cup": "left", "bottle": "right"}
    assert not [w for w in plan.warnings if "in which both grasps hold" in w], plan.warnings
    score = score_plan(parse_truth(sc.truth), plan_document(plan)).to_json()["grasps"]
    assert (score["right"]["object"], score["right"]["part"]) == ("bottle", "body"), score


@pytest.mark.parametrize("seed", [17, 19])
def test_a_pot_held_under_its_lid_moves_off_a_side_cell_that_does_not_hold(seed):
    """Open the pot, development seeds 17 and 19, as the benchmark plans them: no handle is seen
    in the crop, so the rules reasoner's hand holding the pot takes the cell at the pot's extreme on
    its side, the body's edge, whose grasps do not hold it (the pot slipped out of the hand in
    physics). Told so, with the cells where reachable grasps that hold are, it kept its cell ("no
    other cell serves the task"): the handle on its side shares its cell with the lid's rim seen
    beyond the pot, and the cell read as lid. Any offered cell but the lid's middle holds the pot:
    now the hand moves to its own side's handle, and its pads hold it."""
    from dualgrasp.evaluation.score import score_plan
    from dualgrasp.sim.truth import parse_truth

    sc, plan = _bench_plan("open_pot", seed)
    assert plan.outcome == "planned" and plan.allocation == {"pot": "left", "lid": "right"}
    moved = [w for w in plan.warnings
             if w.startswith("pot: the grasps for the left hand") and "the reasoner chose" in w]
    assert moved, plan.warnings
    score = score_plan(parse_truth(sc.truth), plan_document(plan)).to_json()["grasps"]
    assert (score["left"]["object"], score["left"]["part"]) == ("pot", "left_handle"), score
    assert (score["right"]["object"], score["right"]["part"]) == ("lid", "knob"), score
    pot = plan.candidates[np.array([plan.arms["left"].grasp])]
    assert _plan_pads_test(plan)(pot).all()
