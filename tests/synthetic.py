"""Synthetic tabletop scenes rendered exactly from primitives (test helper)."""

from __future__ import annotations

import numpy as np

from dualgrasp.geometry.camera import intrinsics_from_fov, look_at
from dualgrasp.geometry.primitives import Box, Cylinder, Plane, Shape, Sphere, raycast_depth
from dualgrasp.geometry.transforms import make_transform
from dualgrasp.scene import Observation, Workspace, make_view

WIDTH, HEIGHT = 320, 240
K = intrinsics_from_fov(WIDTH, HEIGHT, 60.0)
TABLE_Z = 0.0

#: Two cameras in front of the table, left (+y) and right (-y), looking down at it.
CAMERA_POSES = {
    "front_left": look_at(np.array([0.05, 0.45, 0.55]), np.array([0.5, 0.0, 0.0])),
    "front_right": look_at(np.array([0.05, -0.45, 0.55]), np.array([0.5, 0.0, 0.0])),
}


def yaw(angle: float, t) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return make_transform(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.asarray(t, dtype=float))


def tabletop_objects() -> list[tuple[str, Shape, np.ndarray]]:
    """Three objects standing on the table: (name, shape, true extent along box axes sorted)."""
    return [
        ("box", Box(yaw(0.4, [0.45, 0.12, 0.02]), np.array([0.10, 0.06, 0.04])), np.array([0.10, 0.06, 0.04])),
        ("can", Cylinder(yaw(0.0, [0.55, -0.10, 0.06]), 0.03, 0.12), np.array([0.06, 0.06, 0.12])),
        ("ball", Sphere(yaw(0.0, [0.40, -0.02, 0.04]), 0.04), np.array([0.08, 0.08, 0.08])),
    ]


def render(shapes: list[Shape], poses: dict[str, np.ndarray] = CAMERA_POSES, *, workspace: bool = True,
           offsets: dict[str, np.ndarray] | None = None) -> Observation:
    """Render each camera's exact depth; ``offsets`` perturb the *recorded* T_base_cam."""
    palette = np.array([[200, 200, 200], [220, 40, 40], [40, 180, 60], [40, 80, 220], [230, 200, 40]],
                       dtype=np.uint8)
    views = []
    for name, T in poses.items():
        depth, label = raycast_depth(shapes, K, T, WIDTH, HEIGHT)
        color = palette[np.where(label < 0, 0, label % len(palette))]
        recorded = T if offsets is None or name not in offsets else offsets[name] @ T
        views.append(make_view(name, color=color, depth=depth, K=K, T_base_cam=recorded))
    ws = Workspace(np.array([0.15, -0.35, -0.05]), np.array([0.85, 0.35, 0.4])) if workspace else None
    return Observation(tuple(views), ws)


def tabletop(with_objects: bool = True) -> tuple[list[Shape], Observation]:
    shapes: list[Shape] = [Plane(make_transform(t=[0, 0, TABLE_Z]))]
    if with_objects:
        shapes += [s for _, s, _ in tabletop_objects()]
    return shapes, render(shapes)
