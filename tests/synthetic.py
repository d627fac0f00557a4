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


def exact_cloud(objects: list[list[Shape]], spacing: float = 0.004, table: bool = True):
    """A SceneCloud and SceneProposals sampled exactly from primitives (no cameras).

    ``objects`` is a list of objects, each a list of shapes (their union). Points of a
    shape that lie inside another shape of the same object are dropped. The table is the
    plane z = 0, sampled on a 0.6 x 0.6 m patch under the objects.
    """
    from dualgrasp.geometry.fusion import SceneCloud
    from dualgrasp.geometry.primitives import sample_surface
    from dualgrasp.geometry.proposals import ObjectProposal, SceneProposals, SupportPlane, oriented_box

    pts, nrm, lab = [], [], []
    for k, shapes in enumerate(objects):
        for s in shapes:
            p, n = sample_surface(s, spacing)
            others = [o for o in shapes if o is not s]
            keep = np.ones(len(p), dtype=bool)
            for o in others:
                keep &= o.sdf(p) > 1e-9
            keep &= p[:, 2] > 1e-9  # nothing below the table
            pts.append(p[keep])
            nrm.append(n[keep])
            lab.append(np.full(keep.sum(), k))
    if table:
        centre = np.mean(np.concatenate(pts), axis=0)
        g = np.arange(-0.3, 0.3, spacing)
        gx, gy = np.meshgrid(g + centre[0], g + centre[1])
        tp = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
        inside = np.zeros(len(tp), dtype=bool)
        for shapes in objects:
            for s in shapes:
                inside |= s.sdf(tp) < 0
        tp = tp[~inside]
        pts.append(tp)
        nrm.append(np.tile([0.0, 0.0, 1.0], (len(tp), 1)))
        lab.append(np.full(len(tp), -1))
    points = np.concatenate(pts).astype(np.float32)
    normals = np.concatenate(nrm).astype(np.float32)
    labels = np.concatenate(lab)
    n = len(points)
    cloud = SceneCloud(points=points, colors=np.zeros((n, 3), np.uint8), normals=normals,
                       view_ids=np.zeros(n, np.int16), pixels=np.zeros((n, 2), np.int32),
                       background=np.zeros(n, bool), camera_positions=np.array([[0.0, 0.0, 1.0]], np.float32),
                       view_names=("exact",), voxel_size=spacing)
    plane = SupportPlane(normal=np.array([0.0, 0.0, 1.0]), offset=0.0, num_inliers=int((labels == -1).sum()))
    props = []
    for k in range(len(objects)):
        idx = np.flatnonzero(labels == k)
        c, a, e = oriented_box(points[idx], up=plane.normal)
        props.append(ObjectProposal(id=k, indices=idx, points=points[idx], center=c, axes=a, extent=e, views=(None,)))
    return cloud, SceneProposals(plane=plane, objects=tuple(props), labels=labels)


def mug(x: float, y: float, yaw_angle: float = 0.0) -> list[Shape]:
    """A mug: a solid body (r 4 cm, h 10 cm) and a C-shaped handle of 1.2 cm bars on its +x side."""
    T = yaw(yaw_angle, [x, y, 0.0])
    body = Cylinder(T @ make_transform(t=[0, 0, 0.05]), 0.04, 0.10)
    bar = 0.012
    top = Box(T @ make_transform(t=[0.04 + 0.015, 0, 0.08]), np.array([0.036, bar, bar]))
    bottom = Box(T @ make_transform(t=[0.04 + 0.015, 0, 0.025]), np.array([0.036, bar, bar]))
    side = Box(T @ make_transform(t=[0.04 + 0.03, 0, 0.0525]), np.array([bar, bar, 0.067]))
    return [body, top, bottom, side]


def four_objects() -> list[Shape]:
    """The table and four graspable objects spread in front of both cameras (grasp tests, benchmark)."""
    return [
        Plane(),
        Box(yaw(0.5, [0.45, 0.13, 0.025]), np.array([0.12, 0.05, 0.05])),
        Cylinder(yaw(0.0, [0.58, -0.12, 0.06]), 0.03, 0.12),
        Sphere(yaw(0.0, [0.38, -0.08, 0.03]), 0.03),
        Box(yaw(0.15, [0.62, 0.08, 0.04]), np.array([0.045, 0.045, 0.08])),
    ]
