"""Degenerate scenes (issue 8, item 5), shared by tests/test_degenerate.py and
benchmarks/robustness.py: each builder returns an :class:`~dualgrasp.scene.Observation`
(or raises the ``DualgraspError`` that building it gives); :func:`run_case` plans it with the
rules reasoner and classifies the outcome.
"""

from __future__ import annotations

import traceback
from functools import cache
from pathlib import Path

import numpy as np
import synthetic

from dualgrasp.errors import DualgraspError
from dualgrasp.geometry.primitives import Box, Cylinder, Plane, raycast_depth
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.scene import Observation, make_view


@cache
def sim(task: str = "open_bottle", seed: int = 0):
    from dualgrasp.sim.sensor import EXACT
    from dualgrasp.sim.world import CameraRig, WorldConfig, simulate

    # Exact depth: each case takes one thing away from a clean scene (and benchmarks/robustness.py
    # records what the planner does then); sensor noise would be a second change.
    return simulate(task, seed, WorldConfig(rig=CameraRig(sensor=EXACT)))


def _with_view(obs: Observation, i: int, **changes) -> Observation:
    v = obs.views[i]
    args = dict(color=v.color, depth=v.depth, K=v.camera.K, T_base_cam=v.T_base_cam,
                background_depth=v.background_depth, masks=v.masks)
    args.update(changes)
    views = list(obs.views)
    views[i] = make_view(v.name, **args)
    return Observation(tuple(views), obs.workspace, obs.meta)


def _render(shapes, *, hide_in: dict[str, int] | None = None, workspace: bool = False) -> Observation:
    """Exact renders from the two synthetic cameras; ``hide_in``: {camera: shape index} whose
    pixels get no depth in that camera (an object only the other camera sees)."""
    palette = np.array([[200, 200, 200], [220, 40, 40], [40, 180, 60], [40, 80, 220]], dtype=np.uint8)
    views = []
    for name, T in synthetic.CAMERA_POSES.items():
        depth, label = raycast_depth(shapes, synthetic.K, T, synthetic.WIDTH, synthetic.HEIGHT)
        if hide_in and name in hide_in:
            depth = np.where(label == hide_in[name], 0.0, depth).astype(np.float32)
        color = palette[np.where(label < 0, 0, label % len(palette))]
        views.append(make_view(name, color=color, depth=depth, K=synthetic.K, T_base_cam=T))
    return Observation(tuple(views))


def _bottle(x: float, y: float) -> Cylinder:
    return Cylinder(synthetic.yaw(0.0, [x, y, 0.08]), 0.035, 0.16)


def no_objects() -> Observation:
    return _render([Plane()])


def out_of_reach() -> Observation:
    """A bottle at x = 1.0 m: beyond both arms (about 1.0 m from either shoulder; a Panda reaches 0.855 m)."""
    return _render([Plane(), _bottle(1.0, 0.0)])


def touching() -> Observation:
    """A bottle and a cup touching side by side."""
    cup = Cylinder(synthetic.yaw(0.0, [0.5, 0.075, 0.05]), 0.04, 0.10)
    return _render([Plane(), _bottle(0.5, 0.0), cup])


def one_camera_sees_it() -> Observation:
    """The bottle has no depth in front_right (occluded or dark to it): only front_left sees it."""
    return _render([Plane(), _bottle(0.5, 0.0)], hide_in={"front_right": 1})


def depth_90pct_missing() -> Observation:
    obs = sim().observation
    d = obs.views[0].depth.copy()
    d[np.random.default_rng(0).random(d.shape) < 0.9] = 0.0
    return _with_view(obs, 0, depth=d)


def heavily_miscalibrated() -> Observation:
    """The second camera's recorded T_base_cam rotated 10 deg about the base z and shifted 5 cm."""
    from scipy.spatial.transform import Rotation

    obs = sim().observation
    delta = make_transform(Rotation.from_euler("z", 10, degrees=True).as_matrix(), np.array([0.05, 0.0, 0.0]))
    return _with_view(obs, 1, T_base_cam=delta @ obs.views[1].T_base_cam)


def single_camera() -> Observation:
    obs = sim().observation
    return Observation(obs.views[:1], obs.workspace, obs.meta)


def all_zero_depth() -> Observation:
    """make_view refuses a view with no valid depth pixel (a clear SceneError)."""
    obs = sim().observation
    return _with_view(obs, 0, depth=np.zeros_like(obs.views[0].depth))


def tiny_object() -> Observation:
    """A 1 cm cube: fewer points than a proposal needs."""
    return _render([Plane(), Box(synthetic.yaw(0.0, [0.5, 0.0, 0.005]), np.array([0.01, 0.01, 0.01]))])


CASES = {
    "no_objects": no_objects,
    "out_of_reach": out_of_reach,
    "touching": touching,
    "one_camera_sees_it": one_camera_sees_it,
    "depth_90pct_missing": depth_90pct_missing,
    "heavily_miscalibrated": heavily_miscalibrated,
    "single_camera": single_camera,
    "all_zero_depth": all_zero_depth,
    "tiny_object": tiny_object,
}

TASKS = {"touching": "Pour from the bottle into the cup", "out_of_reach": "Pick up the bottle",
         "tiny_object": "Pick up the bottle"}

#: What each case gives (asserted by tests/test_degenerate.py): "plan" (with warnings where
#: nothing works, arms None) or "error" (a DualgraspError).
EXPECTED = {
    "no_objects": "error",
    "out_of_reach": "plan",
    "touching": "plan",
    "one_camera_sees_it": "plan",
    "depth_90pct_missing": "plan",
    "heavily_miscalibrated": "plan",
    "single_camera": "plan",
    "all_zero_depth": "error",
    "tiny_object": "error",
}
#: Cases whose plan must carry a warning, and cases where no arm can do anything.
NEEDS_WARNING = {"out_of_reach"}
NO_ARMS = {"out_of_reach"}


def build(name: str) -> Observation:
    return CASES[name]()


def run_case(name: str, seed: int = 0):
    """``(kind, detail, plan)``: kind ``plan``, ``error`` (DualgraspError) or ``crash``."""
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.rules import RulesReasoner

    try:
        obs = build(name)
        plan = plan_task(obs, TASKS.get(name, "Open the bottle"), reasoner=RulesReasoner(),
                         rng=np.random.default_rng(seed))
    except DualgraspError as exc:
        return "error", f"{type(exc).__name__}: {exc}", None
    except Exception:  # noqa: BLE001 - what we are looking for
        return "crash", traceback.format_exc(limit=6), None
    arms = {h: (None if a is None else a.object) for h, a in plan.arms.items()}
    return "plan", f"allocation {plan.allocation}, arms {arms}, warnings {list(plan.warnings)}", plan


#: Exit codes of ``dualgrasp plan`` on the saved scenes of some cases.
#: Exit status of ``dualgrasp plan``: 0 a plan, 3 a plan where no arm has a grasp, 2 an input error.
#: The miscalibrated bottle (its second camera 3.7 cm off on the objects) gets a pair of grasps since
#: both hands' cells keep the pair choice's 10 cm apart (the body cell used to sit next to the cap:
#: exit 3); either way the plan says which camera disagrees (asserted by the test).
EXPECTED_CLI = {"no_objects": 2, "out_of_reach": 3, "miscalibrated": 0, "all_zero_depth_file": 2}


def save_case(name: str, out: Path) -> Path:
    """The case as a scene directory (``all_zero_depth_file``: a saved scene whose first depth PNG is all 0)."""
    from dualgrasp.io.images import write_depth_png
    from dualgrasp.io.scene_format import load_scene, save_scene

    if name == "all_zero_depth_file":
        save_scene(sim().observation, out)
        doc_path = out / "scene.json"
        import json

        cam = json.loads(doc_path.read_text())["cameras"][0]
        write_depth_png(out / cam["depth"], np.zeros((cam["height"], cam["width"])), cam["depth_scale"])
        return out
    obs = build("heavily_miscalibrated" if name == "miscalibrated" else name)
    save_scene(obs, out)
    load_scene(out)
    return out
