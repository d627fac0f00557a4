"""Arm-arm collision checks with the Panda's own collision geometry.

Two arms that reach across each other (the right hand to a fork on the left side, both
hands on one bottle) can collide although each grasp is reachable on its own. A capsule
model of the links misses the Panda's wide hand and its forearm housing (measured against
pybullet: 2-7 % of the configurations it accepted were in contact), so the check uses the
collision meshes of pybullet_data's ``panda.urdf``, the same files the simulator and the hand
model (:mod:`dualgrasp.grasps.gripper`) read, in a private pybullet client with no physics, with
each arm at its mount (:class:`~dualgrasp.robot.description.Robot`).
"""

from __future__ import annotations

import logging
import weakref

import numpy as np

from scipy.spatial.transform import Rotation

from dualgrasp.robot.description import DEFAULT_ROBOT, Robot

__all__ = ["ArmPairChecker", "load_panda"]

#: Arm links checked against the table: not the base and link 1 (they stand on it), nor the
#: hand and fingers (8-10: the grasp generator keeps them above the support plane).
_TABLE_LINKS = frozenset(range(2, 8))
#: Arm links checked against the scene's objects: the upper arm to the wrist (panda_link3 to
#: panda_link6). Not the hand and the flange just above it (panda_link7): the approach check tests
#: the hand's swept volume against the cloud at the grasp's own object, where these links' test
#: against the same points would refuse grasps deep in a bowl or a pot.
_SCENE_LINKS = tuple(range(2, 6))

log = logging.getLogger(__name__)

_ARM_JOINTS = tuple(range(7))
_FINGER_JOINTS = (9, 10)
_SET_JOINTS = list(_ARM_JOINTS + _FINGER_JOINTS)


def load_panda(p, cid: int, T_base_robot: np.ndarray, *, visual: bool = True) -> int:
    """Load pybullet_data's ``franka_panda/panda.urdf`` with its base (``panda_link0``) at the mount
    ``T_base_robot`` (4, 4), fixed; the body id. ``visual=False``: collision shapes only (10x faster)."""
    T = np.asarray(T_base_robot, dtype=float)
    flags = 0 if visual else p.URDF_IGNORE_VISUAL_SHAPES
    return p.loadURDF("franka_panda/panda.urdf", T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
                      useFixedBase=True, flags=flags, physicsClientId=cid)


class ArmPairChecker:
    """Whether the left and right arms, at given joints and finger openings, keep clear of each
    other (:meth:`clear`) and of the table plane (:meth:`clear_of_table`).

    Opens a pybullet DIRECT client with the two arms at their mounts on first use; close it
    with :meth:`close` (or use the checker as a context manager).

    Args:
        margin: Required distance between any two links of the two arms, metres.
        robot: The arms and their mounts (default: :data:`dualgrasp.robot.description.DEFAULT_ROBOT`).
        table_height: z of the table plane in the base frame; None: no table check.
        obstacles: (M, 3) points of the scene's objects in the base frame (the fused cloud less the
            table), for :meth:`clear_of_scene`; None: no scene check. Each ``obstacle_voxel``
            cube that holds at least ``obstacle_min_points`` of them is solid (a few stray depth
            points do not stop an arm).
    """

    def __init__(self, *, margin: float = 0.01, robot: Robot = DEFAULT_ROBOT,
                 table_height: float | None = None, obstacles: np.ndarray | None = None,
                 obstacle_voxel: float = 0.01, obstacle_min_points: int = 2):
        self.margin = margin
        self.robot = robot
        self.table_height = table_height
        self.obstacles = None if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.obstacle_voxel = obstacle_voxel
        self.obstacle_min_points = obstacle_min_points
        self._stack = None
        self._p = None

    def _open(self) -> None:
        from contextlib import ExitStack

        from dualgrasp.robot.bullet import pybullet_client

        self._stack = ExitStack()
        self._p, self._cid = self._stack.enter_context(pybullet_client())
        # Disconnected by close(), or when the checker is collected (a plan that raised).
        self._finalizer = weakref.finalize(self, self._stack.close)
        # Collision shapes only: the visual meshes would take 10x longer to load.
        self._robots = {h: load_panda(self._p, self._cid, a.T_base_robot, visual=False)
                        for h, a in self.robot.arms.items()}
        self._table = None
        if self.table_height is not None:
            shape = self._p.createCollisionShape(self._p.GEOM_PLANE, physicsClientId=self._cid)
            self._table = self._p.createMultiBody(0, shape, basePosition=[0, 0, float(self.table_height)],
                                                  physicsClientId=self._cid)
        self._scene = self._scene_body()

    def _scene_body(self) -> frozenset[int]:
        """Static boxes, one per voxel where the obstacle points are: their body ids (one body per
        voxel: pybullet's compound shapes hold at most 16 children, and the broadphase then finds
        the few near a link)."""
        if self.obstacles is None or not len(self.obstacles):
            return frozenset()
        keys, counts = np.unique(np.floor(self.obstacles / self.obstacle_voxel).astype(np.int64), axis=0,
                                 return_counts=True)
        centres = (keys[counts >= self.obstacle_min_points] + 0.5) * self.obstacle_voxel
        if not len(centres):
            return frozenset()
        box = self._p.createCollisionShape(self._p.GEOM_BOX, halfExtents=[self.obstacle_voxel / 2] * 3,
                                           physicsClientId=self._cid)
        ids = self._p.createMultiBody(0, box, batchPositions=centres.tolist(), physicsClientId=self._cid)
        return frozenset(ids if isinstance(ids, (tuple, list)) else [ids])

    def _set(self, hand: str, q: np.ndarray, width: float) -> None:
        # One call for the arm and the fingers (the same state as a resetJointState per joint, in a
        # fifth of the time: the planner's table checks run this a few hundred times a plan).
        self._p.resetJointStatesMultiDof(self._robots[hand], _SET_JOINTS,
                                         [[float(qj)] for qj in q] + [[float(width) / 2]] * len(_FINGER_JOINTS),
                                         physicsClientId=self._cid)

    def clear(self, q_left: np.ndarray, q_right: np.ndarray, width_left: float = 0.08,
              width_right: float = 0.08) -> bool:
        """The arms at joints ``q_left``, ``q_right`` (7,) with the fingers open at the widths
        (metres) are at least ``margin`` apart."""
        if self._p is None:
            self._open()
        self._set("left", q_left, width_left)
        self._set("right", q_right, width_right)
        near = self._p.getClosestPoints(self._robots["left"], self._robots["right"], self.margin,
                                        physicsClientId=self._cid)
        return not near

    def clear_of_table(self, hand: str, q: np.ndarray, width: float = 0.08) -> bool:
        """The arm's links (not its base, not the hand) are at least ``margin`` above the table
        plane: an IK solution may put the elbow under the table. True without a table."""
        if self.table_height is None:
            return True
        self._pose(hand, q, width)
        return self._over_table(hand)

    def clear_of_scene(self, hand: str, q: np.ndarray, width: float = 0.08) -> bool:
        """The arm's upper arm, elbow and wrist (panda_link3 to panda_link6) at joints ``q`` are at
        least ``margin`` from the solid voxels of the obstacle points: an arm reaching across the
        table must not sweep a bottle standing in its way. True without obstacles."""
        if self.obstacles is None:
            return True
        self._pose(hand, q, width)
        return self._off_objects(hand)

    def clear_of_surroundings(self, hand: str, q: np.ndarray, width: float = 0.08) -> bool:
        """:meth:`clear_of_table` and :meth:`clear_of_scene` at once, the arm posed once (the
        planner tests every IK configuration it takes, and the poses between, against both)."""
        if self.table_height is None and self.obstacles is None:
            return True
        self._pose(hand, q, width)
        return (self.table_height is None or self._over_table(hand)) and \
            (self.obstacles is None or self._off_objects(hand))

    def _pose(self, hand: str, q: np.ndarray, width: float) -> None:
        if self._p is None:
            self._open()
        self._set(hand, q, width)

    def _over_table(self, hand: str) -> bool:
        """The posed arm's links (:data:`_TABLE_LINKS`) at least ``margin`` from the table."""
        near = self._p.getClosestPoints(self._robots[hand], self._table, self.margin, physicsClientId=self._cid)
        return not any(c[3] in _TABLE_LINKS for c in near)

    def _off_objects(self, hand: str) -> bool:
        """The posed arm's links (:data:`_SCENE_LINKS`) at least ``margin`` from the obstacle voxels."""
        robot = self._robots[hand]
        for link in _SCENE_LINKS:
            lo, hi = self._p.getAABB(robot, link, physicsClientId=self._cid)
            near = self._p.getOverlappingObjects(np.subtract(lo, self.margin).tolist(),
                                                 np.add(hi, self.margin).tolist(), physicsClientId=self._cid)
            for body, _ in near or ():
                if body in self._scene and self._p.getClosestPoints(robot, body, self.margin, linkIndexA=link,
                                                                    physicsClientId=self._cid):
                    return False
        return True

    def close(self) -> None:
        """Disconnect the pybullet client (a later check opens a new one)."""
        if self._stack is not None:
            self._finalizer()
            self._stack = self._p = None

    def __enter__(self) -> ArmPairChecker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
