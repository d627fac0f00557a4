"""Degenerate scenes give a plan with warnings or a clear error, never a crash (issue 8, item 5).

Each case builds an observation (the simulated dual-arm world, modified, or exact synthetic
renders) and plans it with the rules reasoner. ``OUTCOMES`` records what each gives (the
table in docs/robustness.md); the tests assert it, so a change of behaviour shows.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")

import degenerate_cases as dc
from cli_helpers import _restore_root_logger, run  # noqa: F401

from dualgrasp.errors import DualgraspError
from dualgrasp.scene import Observation, make_view


@pytest.fixture(scope="module")
def results():
    """Every case planned once: ``{case: (kind, detail, plan or None)}``."""
    return {name: dc.run_case(name) for name in dc.CASES}


@pytest.mark.parametrize("name", list(dc.CASES))
def test_degenerate_scene_outcome(results, name):
    kind, detail, plan = results[name]
    assert kind != "crash", detail
    expected = dc.EXPECTED[name]
    assert kind == expected, (name, kind, detail)
    if kind == "plan":
        assert plan is not None
        for hand, arm in plan.arms.items():
            assert arm is None or np.all(np.isfinite(arm.position))
        if name in dc.NEEDS_WARNING or all(a is None for a in plan.arms.values()):
            assert plan.warnings, (name, "a plan where an arm found nothing says why")
        if name in dc.NO_ARMS:
            assert all(a is None for a in plan.arms.values()), plan.arms


def test_all_zero_depth_is_refused_by_make_view():
    sc = dc.sim()
    v = sc.observation.views[0]
    with pytest.raises(DualgraspError, match="no valid pixel"):
        make_view(v.name, color=v.color, depth=np.zeros_like(v.depth), K=v.camera.K, T_base_cam=v.T_base_cam)


@pytest.mark.parametrize("name", ["no_objects", "out_of_reach", "miscalibrated", "all_zero_depth_file"])
def test_cli_plan_on_degenerate_scenes(tmp_path, capsys, name):
    scene = dc.save_case(name, tmp_path / "scene")
    out = tmp_path / "plan"
    code, stdout, err = run(capsys, ["plan", scene, "--task", dc.TASKS.get(name, "Open the bottle"), "--out", out])
    assert "Traceback" not in stdout + err and "internal error" not in err, err
    if dc.EXPECTED_CLI[name] in (0, 3):
        assert code == dc.EXPECTED_CLI[name], err
        doc = json.loads((out / "plan.json").read_text())
        assert (doc["outcome"] == "no_grasp") == (code == 3)
        if name == "out_of_reach":
            assert any("out of the" in w and "a Panda reaches 0.855 m" in w for w in doc["warnings"]), doc["warnings"]
        if name == "miscalibrated":
            # 10 deg of yaw slides the table onto itself; the objects' own points show the error.
            assert any("camera front_right disagrees" in w and "--refine" in w for w in doc["warnings"]), doc["warnings"]
    else:
        # The progress log (INFO) may come first; the error is one line, the last.
        lines = err.strip().splitlines()
        assert code == 2 and lines[-1].startswith("error:") and err.count("error:") == 1, err
        assert not out.exists()


def test_observation_helpers_keep_validation():
    """The modified views still pass make_view (the cases are real inputs, not broken objects)."""
    obs = dc.build("heavily_miscalibrated")
    assert isinstance(obs, Observation) and len(obs.views) == 2
    assert replace(obs.views[0]).name == obs.views[0].name
