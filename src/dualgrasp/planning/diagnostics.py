"""What a plan says about the frames it was given: objects out of the arms' reach, a tilted or
upside-down table, cameras that disagree.

A wrong ``T_base_cam`` or ``robot.json`` shows up in the planner as "no grasp fits the cells";
these checks name the likely cause in metres and degrees instead, before any cell is chosen.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dualgrasp.geometry.fusion import FusionConfig, backproject_view
from dualgrasp.geometry.registration import RegistrationConfig, measure_disagreement
from dualgrasp.perception import Perception
from dualgrasp.robot.description import HANDS, Robot

__all__ = ["MAX_TABLE_TILT_DEG", "frame_warnings", "object_disagreement", "out_of_reach", "reach_warning",
           "shoulder_distances"]

#: A support plane tilted more than this from the base frame's xy plane gets a warning, degrees.
MAX_TABLE_TILT_DEG = 5.0
#: Points this far from the support plane count as above or below it, metres.
_SIDE_BAND = 0.02
#: Fewest overlapping object points for an object-based disagreement.
_MIN_OBJECT_OVERLAP = 50
#: A surface counts as facing the reference camera within 60 deg of its normal.
_FACING_COS = 0.5


def shoulder_distances(points: np.ndarray, robot: Robot) -> dict[str, float]:
    """``{arm: metres}``: how far the object's nearest point (``points`` (N, 3), base frame) lies
    from each arm's shoulder."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return {h: float(np.linalg.norm(pts - robot.arms[h].shoulder, axis=1).min()) for h in HANDS}


def out_of_reach(points: np.ndarray, robot: Robot) -> set[str]:
    """The arms that reach no point of the object: its nearest point lies beyond the arm's reach
    from its shoulder (the same bound the candidates' quick reach test uses)."""
    d = shoulder_distances(points, robot)
    return {h for h in HANDS if d[h] > robot.arms[h].reach}


def reach_warning(name: str, hand: str, points: np.ndarray, robot: Robot) -> str:
    """One line, in metres, naming the object, the arm and what to check."""
    d = shoulder_distances(points, robot)
    other = "right" if hand == "left" else "left"
    return (f"{name}: out of the {hand} arm's reach: it is {d[hand]:.2f} m from the {hand} shoulder and "
            f"{d[other]:.2f} m from the {other}; a Panda reaches {robot.arms[hand].reach:.3f} m: "
            "check T_base_cam (or run dualgrasp place) and robot.json")


def object_disagreement(perception: Perception, reference: int | str = 0,
                        config: RegistrationConfig = RegistrationConfig()) -> dict[str, tuple[float, int]]:
    """``{camera: (median metres, points)}``: how far each non-reference camera's points *above the
    support plane* lie from the reference camera's, where the reference sees them at about their depth.

    The whole-view measure (:func:`dualgrasp.geometry.registration.measure_disagreement`, run by
    fusion) is dominated by the table, and a camera turned about the table's normal or shifted along
    it slides the table onto itself: 10 deg of yaw and 5 cm of shift measure under a millimetre there,
    while every object is fused twice, centimetres apart. The objects' own points show it."""
    obs = perception.observation
    plane = perception.proposals.plane
    if plane is None or len(obs.views) < 2:
        return {}
    names = [v.name for v in obs.views]
    ref_index = names.index(reference) if isinstance(reference, str) else int(reference)
    fusion = FusionConfig()

    ref = obs.views[ref_index]
    ref_centre = ref.T_base_cam[:3, 3]

    def above(view, facing_reference: bool) -> np.ndarray:
        vp = backproject_view(view, fusion, obs.workspace)
        keep = (plane.height(vp.points) > _SIDE_BAND) & ~vp.background
        if facing_reference:
            # Only surfaces the reference camera faces too: a bottle's side that only this camera
            # sees would be matched to the reference's view of its front, centimetres away.
            to_ref = ref_centre - vp.points
            to_ref /= np.maximum(np.linalg.norm(to_ref, axis=1, keepdims=True), 1e-9)
            keep &= np.einsum("ij,ij->i", vp.normals, to_ref) > _FACING_COS
        return vp.points[keep]

    ref_points = above(ref, False)
    if len(ref_points) < _MIN_OBJECT_OVERLAP:
        return {}
    tree = cKDTree(ref_points)
    out = {}
    for i, view in enumerate(obs.views):
        if i == ref_index:
            continue
        d, n = measure_disagreement(above(view, True), ref, tree, config.overlap_band, _MIN_OBJECT_OVERLAP)
        if d is not None:
            out[view.name] = (d, n)
    return out


def frame_warnings(perception: Perception, max_disagreement: float, *, refined: bool, measured: bool = True,
                   reference: int | str = 0) -> list[str]:
    """Warnings about the scene's frames: a support plane tilted in the base frame, objects
    below the table (the base frame upside down), no horizontal plane at all, and cameras whose
    points disagree by more than ``max_disagreement`` metres, on the whole view or on the objects
    (:func:`object_disagreement`), unless they were refined or not ``measured`` (the perception's
    :attr:`~dualgrasp.perception.PerceptionConfig.measure` off: a caller whose calibration is
    exact, such as the simulator's, skips both measures)."""
    out = []
    plane = perception.proposals.plane
    cloud = perception.cloud
    if plane is None:
        out.append("no horizontal support plane in the base frame (within 30 deg of z up): check T_base_cam, "
                   "or run dualgrasp place to put the table at z = 0")
    else:
        if plane.tilt_deg > MAX_TABLE_TILT_DEG:
            out.append(f"the support plane is tilted {plane.tilt_deg:.1f} deg from the base frame's z up: "
                       "check T_base_cam, or run dualgrasp place to level it")
        h = plane.height(cloud.points[~cloud.background]) if len(cloud.points) else np.zeros(0)
        above, below = int((h > _SIDE_BAND).sum()), int((h < -_SIDE_BAND).sum())
        if below > above:
            out.append(f"most scene points lie below the support plane ({below} below, {above} above): the base "
                       "frame's z may point down; check T_base_cam")
    if refined or not measured or len(perception.observation.views) < 2:
        return out
    worst: dict[str, tuple[float, int, str]] = {}
    for a in perception.alignment:
        if a.disagreement_before_m is not None:
            worst[a.name] = (a.disagreement_before_m, a.overlap_points, "the whole view")
    for name, (d, n) in object_disagreement(perception, reference).items():
        if name not in worst or d > worst[name][0]:
            worst[name] = (d, n, "the objects")
    for name, (d, n, where) in worst.items():
        if d > max_disagreement:
            out.append(f"camera {name} disagrees with the reference camera by {100 * d:.1f} cm (median over "
                       f"{n} points of {where}): objects are fused twice; plan with --refine "
                       "(PerceptionConfig(refine=True)) or fix its T_base_cam")
    return out
