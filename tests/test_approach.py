"""Approach paths (dualgrasp.grasps.approach): the hand's swept volume from the pre-grasp to the
grasp against exact point clouds of a tray with a rim and a stock pot with its handle.

Every verdict is checked against a brute-force sampler written here: the hand's boxes stepped
along the chosen line, each step tested against every point."""

from __future__ import annotations

import numpy as np
import pytest

from dualgrasp.geometry.primitives import Box, Cylinder
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.grasps.approach import ApproachConfig, ApproachPaths, approach_paths, obstacles
from dualgrasp.grasps.generator import GraspConfig
from dualgrasp.grasps.graspset import GraspSet
from dualgrasp.grasps.gripper import PANDA
from synthetic import exact_cloud

CONFIG = ApproachConfig()


def _grasp(centres, approaches, closings, widths, depth=0.005) -> GraspSet:
    """Grasps from contact centres, approach and closing directions (orthogonalised) and widths."""
    a = np.asarray(approaches, dtype=float).reshape(-1, 3)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = np.asarray(closings, dtype=float).reshape(-1, 3)
    b = b - np.einsum("ij,ij->i", b, a)[:, None] * a
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    n = len(a)
    return GraspSet(scores=np.ones(n), widths=np.broadcast_to(np.asarray(widths, dtype=float), (n,)).copy(),
                    heights=np.full(n, PANDA.finger_height), depths=np.full(n, depth),
                    rotations=np.stack([a, b, np.cross(a, b)], axis=-1),
                    translations=np.asarray(centres, dtype=float).reshape(-1, 3), object_ids=np.zeros(n, int))


def _inside(points: np.ndarray, g: GraspSet, i: int, back: np.ndarray, margin: float | None) -> np.ndarray:
    """(M,) points inside any of grasp i's hand boxes with the hand moved by ``-back``; the boxes
    inflated by ``margin``, or (None) as the approach check inflates them (fingers and their blocks
    by ``finger_margin``, the rest by ``margin``)."""
    R = PANDA.hand_rotations(g[[i]])[0]
    q = (points - (PANDA.flange_positions(g[[i]])[0] - back)) @ R
    out = np.zeros(len(points), dtype=bool)
    for bx in PANDA.boxes(float(g.widths[i])):
        m = margin if margin is not None else (
            CONFIG.finger_margin if bx.name.startswith(("finger", "proximal")) else CONFIG.margin)
        out |= np.all((q >= bx.lo - m) & (q <= bx.hi + m), axis=1)
    return out


def _met_on_the_way(points, g, i, direction, distance, margin, step=0.002) -> int:
    """Points the hand meets backing away ``distance`` along ``-direction`` (not those it holds at the grasp)."""
    at_grasp = _inside(points, g, i, np.zeros(3), margin)
    met = np.zeros(len(points), dtype=bool)
    for s in np.arange(step, distance + 1e-9, step):
        met |= _inside(points, g, i, s * np.asarray(direction), margin)
    return int((met & ~at_grasp).sum())


def _tray_with_bottle():
    """A large tray (0.40 x 0.70 m plate, 4 cm rim, 8 mm thick) with a bottle standing in it."""
    W, L, tp, rh, rt = 0.40, 0.70, 0.015, 0.04, 0.008
    x0 = 0.5
    tray = [Box(make_transform(t=[x0, 0, tp / 2]), np.array([W, L, tp]))]
    for s in (-1, 1):
        tray.append(Box(make_transform(t=[x0, s * (L / 2 - rt / 2), tp + rh / 2]), np.array([W, rt, rh])))
        tray.append(Box(make_transform(t=[x0 + s * (W / 2 - rt / 2), 0, tp + rh / 2]), np.array([rt, L - 2 * rt, rh])))
    bottle = [Cylinder(make_transform(t=[x0, -0.05, tp + 0.10]), 0.03, 0.20)]
    cloud, props = exact_cloud([tray, bottle], spacing=0.004)
    return obstacles(cloud, props, GraspConfig()), x0


def test_a_side_grasp_whose_wrist_would_pass_through_the_tray_rim_comes_in_over_it():
    scene, x0 = _tray_with_bottle()
    # Side grasps of the bottle, closing across it (along x), 9 cm up: approached horizontally
    # along +y, the wrist, backing away, meets the rim 30 cm behind the fingertips (beyond the
    # corridor the grasp-time test covers); approached along -y (from the open side), nothing.
    g = _grasp([[x0, -0.05, 0.09], [x0, -0.05, 0.09]], [[0, 1, 0], [0, -1, 0]], [[1, 0, 0], [1, 0, 0]], 0.076)
    for i in range(2):
        assert _inside(scene.points, g, i, np.zeros(3), 0.0025).sum() == 0  # the grasp itself is clear
    a = approach_paths(g, scene, CONFIG)
    assert a.ok.all()
    # Through the rim: the straight line is blocked within the minimum distance ...
    assert a.clear[0] < CONFIG.min_distance + CONFIG.standoff
    assert _met_on_the_way(scene.points, g, 0, g.approaches[0], CONFIG.distance, None) > 0
    # ... so the approach is turned about the closing axis to come down over the rim (from above:
    # turned the other way it would come up through the plate), and that line is clear.
    assert a.tilt_deg[0] != 0 and a.direction[0, 2] < -0.3
    assert np.isclose(np.degrees(np.arccos(a.direction[0] @ g.approaches[0])), abs(a.tilt_deg[0]))
    assert abs(a.direction[0] @ g.closings[0]) < 1e-9  # in the plane of the fingers
    assert a.distance[0] >= CONFIG.min_distance
    assert _met_on_the_way(scene.points, g, 0, a.direction[0], a.distance[0], None) == 0
    # The open side: straight, at the desired distance.
    assert a.tilt_deg[1] == 0 and a.distance[1] == pytest.approx(CONFIG.distance)
    np.testing.assert_allclose(a.direction[1], g.approaches[1])
    assert _met_on_the_way(scene.points, g, 1, a.direction[1], a.distance[1], None) == 0


def test_without_room_to_turn_the_grasp_is_dropped():
    scene, x0 = _tray_with_bottle()
    g = _grasp([[x0, -0.05, 0.09]], [[0, 1, 0]], [[1, 0, 0]], 0.076)
    # Only the straight line allowed: blocked by the rim, so no approach.
    a = approach_paths(g, scene, ApproachConfig(tilts_deg=()))
    assert not a.ok[0] and np.isnan(a.distance[0])
    paths = ApproachPaths(scene, ApproachConfig(tilts_deg=()))
    assert not paths.filter(g, np.ones(1, dtype=bool))[0]
    with pytest.raises(KeyError):
        paths.line(0)


def _stock_pot_and_box():
    """A stock pot (r 0.11, 0.32 m tall) with a handle 24 cm up, and a box on the table beside it."""
    pot = [Cylinder(make_transform(t=[0.5, 0.0, 0.16]), 0.11, 0.32),
           Box(make_transform(t=[0.5, 0.11 + 0.035 - 0.003, 0.24]), np.array([0.025, 0.076, 0.015]))]
    box = [Box(make_transform(t=[0.5, 0.24, 0.03]), np.array([0.05, 0.05, 0.06]))]
    cloud, props = exact_cloud([pot, box], spacing=0.004)
    return obstacles(cloud, props, GraspConfig())


def test_a_top_grasp_whose_hand_would_sweep_through_a_pot_handle_is_turned_past_it():
    scene = _stock_pot_and_box()
    # Top grasps of the box beside the pot. Closing along y (towards the pot), the hand's 21 cm wide
    # body reaches under the pot's handle: clear at the grasp (the handle is above it), but coming
    # down from 10 cm up the hand passes through the handle. Closing along x, the hand is clear of it.
    g = _grasp([[0.5, 0.24, 0.04], [0.5, 0.24, 0.04]], [[0, 0, -1], [0, 0, -1]], [[0, 1, 0], [1, 0, 0]], 0.066)
    for i in range(2):
        assert _inside(scene.points, g, i, np.zeros(3), 0.0025).sum() == 0
    assert _met_on_the_way(scene.points, g, 0, g.approaches[0], CONFIG.distance, None) > 0
    a = approach_paths(g, scene, CONFIG)
    assert a.clear[0] < CONFIG.min_distance + CONFIG.standoff
    # Turned about the closing axis, the line swings sideways and the hand's end passes beside the
    # handle (20 deg is not enough: the brute-force check below agrees).
    assert a.ok[0] and abs(a.tilt_deg[0]) == 40.0 and a.distance[0] >= CONFIG.min_distance
    assert _met_on_the_way(scene.points, g, 0, a.direction[0], a.distance[0], None) == 0
    assert a.ok[1] and a.tilt_deg[1] == 0 and a.distance[1] == pytest.approx(CONFIG.distance)
    assert _met_on_the_way(scene.points, g, 1, a.direction[1], a.distance[1], None) == 0
    # Whatever it chose, a brute-force search over the same lines agrees on which are clear.
    for i in range(2):
        for tilt in (0.0, 20.0, -20.0, 40.0, -40.0):
            t = np.radians(tilt)
            R = PANDA.hand_rotations(g[[i]])[0]
            u = R @ np.array([np.sin(t), 0.0, np.cos(t)])
            clear = _met_on_the_way(scene.points, g, i, u, CONFIG.min_distance + CONFIG.standoff, None) == 0
            if tilt == 0.0:
                assert clear == (a.clear[i] >= CONFIG.min_distance + CONFIG.standoff)
            if a.ok[i] and tilt == a.tilt_deg[i]:
                assert clear


def test_the_pregrasp_distance_is_chosen_per_grasp():
    scene = _stock_pot_and_box()
    # Straight down onto the pot's handle (closing across it): the handle is held, nothing above it,
    # so the full 10 cm. Onto the box, closing along x, under a board 36 cm above the table: the hand
    # backs up only until it would meet the board, less the standoff.
    board = Box(make_transform(t=[0.5, 0.24, 0.362]), np.array([0.06, 0.06, 0.01]))
    pot = [Cylinder(make_transform(t=[0.5, 0.0, 0.16]), 0.11, 0.32),
           Box(make_transform(t=[0.5, 0.11 + 0.035 - 0.003, 0.24]), np.array([0.025, 0.076, 0.015]))]
    box = [Box(make_transform(t=[0.5, 0.24, 0.03]), np.array([0.05, 0.05, 0.06]))]
    cloud, props = exact_cloud([pot, box, [board]], spacing=0.004)
    scene = obstacles(cloud, props, GraspConfig())
    g = _grasp([[0.5, 0.16, 0.24], [0.5, 0.24, 0.04]], [[0, 0, -1], [0, 0, -1]], [[1, 0, 0], [1, 0, 0]],
               [0.041, 0.066])
    for i in range(2):
        assert _inside(scene.points, g, i, np.zeros(3), 0.0025).sum() == 0
    a = approach_paths(g, scene, CONFIG)
    assert a.ok.all() and (a.tilt_deg == 0).all()
    assert a.distance[0] == pytest.approx(CONFIG.distance)
    # The board's underside (0.357 m) against the top of the hand when it backs up: the wrist
    # corridor, 0.1122 + 0.12 m above the fingertips (0.035 m), inflated by the margin.
    top = 0.035 + PANDA.fingertip_offset + PANDA.corridor_length + CONFIG.margin
    expected = (0.357 - top) - CONFIG.standoff
    assert CONFIG.min_distance <= a.distance[1] < CONFIG.distance
    assert a.distance[1] == pytest.approx(expected, abs=0.005)
    assert _met_on_the_way(scene.points, g, 1, a.direction[1], a.distance[1], None) == 0
    assert _met_on_the_way(scene.points, g, 1, a.direction[1], a.distance[1] + CONFIG.standoff + 0.005,
                           None) > 0
    np.testing.assert_allclose(a.offsets, a.distance[:, None] * a.direction)


def test_stray_points_block_only_several_together():
    scene, x0 = _tray_with_bottle()
    g = _grasp([[x0, -0.05, 0.09]], [[0, -1, 0]], [[1, 0, 0]], 0.076)  # the open side: clear
    # Flying pixels behind the hand body's wide end (5 cm along the closing axis, 7.4-6.6 cm behind
    # its back face): backing away, the body meets them after 5.6-6.4 cm (less the margin).
    R = PANDA.hand_rotations(g)[0]
    flange = PANDA.flange_positions(g)[0]
    on_line = flange + R @ np.array([0.0, 0.05, -0.10])
    from dualgrasp.grasps.approach import Obstacles

    def with_points(k: int, real: bool) -> Obstacles:
        pts = np.vstack([scene.points, on_line + 0.004 * np.arange(k)[:, None] * R[:, 2]])
        ok = np.r_[scene.real, np.full(k, real)]
        return Obstacles(points=pts, real=ok, plane=scene.plane, plane_margin=scene.plane_margin,
                         min_points=scene.min_points)

    back = 0.10 - (-PANDA.palm_z[0]) - CONFIG.margin  # where the farthest point is met
    assert approach_paths(g, with_points(scene.min_points - 1, False), CONFIG).distance[0] == pytest.approx(0.10)
    # min_points of them: the last one met stops the line (the pre-grasp a standoff short of it).
    a = approach_paths(g, with_points(scene.min_points, False), CONFIG)
    assert a.tilt_deg[0] == 0 and a.distance[0] == pytest.approx(back - CONFIG.standoff)
    # One point on a real surface stops it on its own.
    a = approach_paths(g, with_points(1, True), CONFIG)
    assert a.tilt_deg[0] == 0 and a.distance[0] == pytest.approx(back - CONFIG.standoff)
