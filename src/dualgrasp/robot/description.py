"""The robot description ``dualgrasp.robot/1`` (``robot.json``): the two arms, where they are
mounted, their hands and joint limits.

The planner, the simulator and execution all read the robot from one :class:`Robot`, so a
user's own mount (arms moved, yawed or tilted) is simulated, planned and executed the same
way. The smallest valid file::

    {"schema": "dualgrasp.robot/1",
     "arms": [{"name": "left", "model": "panda",
               "mount": {"position": [0, 0.28, 0], "quat_xyzw": [0, 0, 0, 1]}},
              {"name": "right", "model": "panda",
               "mount": {"position": [0, -0.28, 0], "quat_xyzw": [0, 0, 0, 1]}}]}

``mount`` is the pose of the arm's ``panda_link0`` in the scene's base frame. Everything else
has defaults; docs/robot.md has the whole format and the frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.spatial.transform import Rotation

from dualgrasp.errors import InputError
from dualgrasp.io.jsonfile import field_path, read_json
from dualgrasp.robot.kinematics import PANDA_ARM, PandaArm

__all__ = ["ROBOT_SCHEMA", "HANDS", "WORK_DISTANCE", "Arm", "Robot", "DEFAULT_ROBOT", "PANDA_REACH", "load_robot",
           "robot_from_dict", "robot_document", "make_robot"]

ROBOT_SCHEMA = "dualgrasp.robot/1"
#: The arm names, in the order plans list them.
HANDS = ("left", "right")
#: Franka's published maximum reach of the Panda, metres (shoulder to flange, arm stretched).
PANDA_REACH = 0.855
_MODELS = ("panda",)
_HAND_MODELS = ("panda_hand",)
_MIN_ARM_SEPARATION = 0.05
#: Where the objects go, in front of the rig's origin, metres: the simulated table's centre for the
#: default rig, 0.70 m from each shoulder (:meth:`Robot.work_spot`, ``dualgrasp place``).
WORK_DISTANCE = 0.55

Finite = Annotated[float, Field(allow_inf_nan=False)]


@dataclass(frozen=True)
class Arm:
    """One arm of the robot.

    Attributes:
        name: ``left`` or ``right``.
        model: The arm model (``panda``).
        T_base_robot: (4, 4) pose of the arm's base (``panda_link0``) in the base frame.
        kinematics: The arm's kinematic model, with this arm's joint limits.
        hand: The hand model (``panda_hand``: TCP 0.1034 m from the flange, docs/grasps.md).
        reach: Largest shoulder-to-TCP distance, metres (a quick bound; inverse kinematics decides).
    """

    name: str
    model: str
    T_base_robot: np.ndarray
    kinematics: PandaArm = PANDA_ARM
    hand: str = "panda_hand"
    reach: float = PANDA_REACH

    @property
    def position(self) -> np.ndarray:
        """(3,) the base's position in the base frame."""
        return self.T_base_robot[:3, 3]

    @property
    def shoulder(self) -> np.ndarray:
        """(3,) the shoulder (joint 2's axis, ``d[0]`` above ``panda_link0``) in the base frame."""
        return self.T_base_robot[:3, :3] @ np.array([0.0, 0.0, self.kinematics.d[0]]) + self.position


@dataclass(frozen=True)
class Robot:
    """The dual-arm robot: a left and a right arm.

    Attributes:
        arms: ``{"left": Arm, "right": Arm}``.
        name: A free-form name (recorded in plan.json).
        source: The file it was read from, if any.
    """

    arms: dict[str, Arm]
    name: str = "dualgrasp default rig"
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if sorted(self.arms) != sorted(HANDS):
            raise InputError(f"expected exactly the arms 'left' and 'right', got {sorted(self.arms)}", field="arms")

    def arm(self, name: str) -> Arm:
        return self.arms[name]

    @property
    def T_base_rig(self) -> np.ndarray:
        """(4, 4) the rig frame in the base frame: origin midway between the two arms' bases, z along
        the base frame's z (up), y horizontal from the right arm's base towards the left arm's,
        x = y x z (forward, away from the robot for arms that face their work).

        The reasoners see positions in this frame, so "left" and "right" mean the arms' sides
        whatever the mount (docs/robot.md). For the default rig it is the base frame itself."""
        left, right = self.arms["left"].position, self.arms["right"].position
        y = left - right
        y = np.array([y[0], y[1], 0.0])
        y /= np.linalg.norm(y)
        z = np.array([0.0, 0.0, 1.0])
        T = np.eye(4)
        T[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
        T[:3, 3] = (left + right) / 2
        return T

    def work_spot(self, distance: float = WORK_DISTANCE) -> np.ndarray:
        """(3,) where ``dualgrasp place`` puts the objects: ``distance`` metres along the rig
        frame's x from its origin, on the plane z = 0 of the base frame (the table). For the
        default rig: (0.55, 0, 0), the simulated table's centre, within both arms' reach."""
        T = self.T_base_rig
        p = T[:3, 3] + distance * T[:3, 0]
        return np.array([p[0], p[1], 0.0])


def _mount(position, quat_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def make_robot(mounts: dict[str, np.ndarray], *, name: str = "custom rig",
               joint_limits: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> Robot:
    """A robot of two Pandas from their mounts ``{"left": T_base_robot (4, 4), "right": ...}``,
    for code that builds the robot in memory (a ROS node reading its URDF's mount transforms).

    Args:
        mounts: Each arm's ``panda_link0`` pose in the base frame.
        name: Recorded in plan.json.
        joint_limits: Optional tighter limits per arm, ``(lower (7,), upper (7,))`` radians.
    """
    arms = {}
    for hand in HANDS:
        if hand not in mounts:
            raise InputError(f"no mount for the {hand} arm", field="arms")
        T = np.asarray(mounts[hand], dtype=float)
        kin = PANDA_ARM
        if joint_limits and hand in joint_limits:
            kin = _limited(PANDA_ARM, *joint_limits[hand], field=f"arms[{hand}].joint_limits")
        T = T.copy()
        T.setflags(write=False)
        arms[hand] = Arm(hand, "panda", T, kin)
    robot = Robot(arms, name=name)
    _check_apart(robot)
    return robot


def _limited(model: PandaArm, lower, upper, *, field: str, path=None) -> PandaArm:
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lo.shape != (7,) or hi.shape != (7,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise InputError("expected 'lower' and 'upper' as 7 finite numbers each (radians)", path=path, field=field)
    for name, q, ok in (("lower", lo, lo >= model.q_min - 1e-9), ("upper", hi, hi <= model.q_max + 1e-9)):
        if not ok.all():
            j = int(np.flatnonzero(~ok)[0])
            raise InputError(f"{name}[{j}] = {q[j]:g} rad lies outside the Panda's own limits "
                             f"[{model.q_min[j]:g}, {model.q_max[j]:g}] (joint limits may only be tighter)",
                             path=path, field=field)
    if np.any(hi <= lo):
        j = int(np.flatnonzero(hi <= lo)[0])
        raise InputError(f"upper[{j}] = {hi[j]:g} must exceed lower[{j}] = {lo[j]:g}", path=path, field=field)
    nominal = np.clip(model.q_nominal, lo, hi)
    lo.setflags(write=False)
    hi.setflags(write=False)
    nominal.setflags(write=False)
    return replace(model, q_min=lo, q_max=hi, q_nominal=nominal)


def _check_apart(robot: Robot, path=None) -> None:
    d = robot.arms["left"].position - robot.arms["right"].position
    if np.hypot(d[0], d[1]) < _MIN_ARM_SEPARATION:
        raise InputError(f"the two arms' bases are {100 * np.hypot(d[0], d[1]):.1f} cm apart horizontally; "
                         "expected two separate mounts", path=path, field="arms")


#: Today's rig (docs/simulation.md): both arms unrotated, facing +x, left at +y.
DEFAULT_ROBOT = make_robot({"left": _mount([0.0, 0.28, 0.0], [0, 0, 0, 1]),
                            "right": _mount([0.0, -0.28, 0.0], [0, 0, 0, 1])}, name="dualgrasp default rig")


# ------------------------------------------------------------------------------------------------
# robot.json
# ------------------------------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _MountSpec(_Strict):
    position: list[Finite] = Field(min_length=3, max_length=3)
    quat_xyzw: list[Finite] = Field(min_length=4, max_length=4)


class _HandSpec(_Strict):
    model: str = "panda_hand"


class _LimitsSpec(_Strict):
    lower: list[Finite] = Field(min_length=7, max_length=7)
    upper: list[Finite] = Field(min_length=7, max_length=7)


class _ArmSpec(_Strict):
    name: str
    model: str
    mount: _MountSpec
    hand: _HandSpec = Field(default_factory=_HandSpec)
    joint_limits: _LimitsSpec | None = None


class _RobotFile(_Strict):
    schema_: str = Field(alias="schema")
    name: str = "custom rig"
    arms: list[_ArmSpec] = Field(min_length=2, max_length=2)
    #: Free-form notes (calibration date, source); never read.
    meta: dict[str, Any] = Field(default_factory=dict)


def robot_from_dict(raw: Any, *, path: str | Path | None = None) -> Robot:
    """Validate a parsed ``robot.json`` and build the :class:`Robot`.

    Raises:
        InputError: one line naming the file and the field that is wrong.
    """
    if not isinstance(raw, dict):
        raise InputError("expected a JSON object at the top level", path=path)
    if raw.get("schema") != ROBOT_SCHEMA:
        raise InputError(f"expected {ROBOT_SCHEMA!r}, got {raw.get('schema')!r}", path=path, field="schema")
    try:
        spec = _RobotFile.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown field (check the spelling; see docs/robot.md)"
        raise InputError(msg, path=path, field=field_path(err["loc"])) from exc
    arms = {}
    for i, a in enumerate(spec.arms):
        where = f"arms[{i}]"
        if a.name not in HANDS:
            raise InputError(f"expected 'left' or 'right', got {a.name!r}", path=path, field=f"{where}.name")
        if a.name in arms:
            raise InputError(f"the {a.name} arm is listed twice", path=path, field=f"{where}.name")
        if a.model not in _MODELS:
            raise InputError(f"unknown arm model {a.model!r}; this version supports {', '.join(_MODELS)}",
                             path=path, field=f"{where}.model")
        if a.hand.model not in _HAND_MODELS:
            raise InputError(f"unknown hand model {a.hand.model!r}; this version supports {', '.join(_HAND_MODELS)}",
                             path=path, field=f"{where}.hand.model")
        q = np.asarray(a.mount.quat_xyzw, dtype=float)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-3:
            raise InputError(f"expected a unit quaternion (x, y, z, w), got norm {norm:.4g}", path=path,
                             field=f"{where}.mount.quat_xyzw")
        T = _mount(a.mount.position, q / norm)
        T.setflags(write=False)
        kin = PANDA_ARM
        if a.joint_limits is not None:
            kin = _limited(PANDA_ARM, a.joint_limits.lower, a.joint_limits.upper, path=path,
                           field=f"{where}.joint_limits")
        arms[a.name] = Arm(a.name, a.model, T, kin, hand=a.hand.model)
    robot = Robot(arms, name=spec.name, source=None if path is None else str(path))
    _check_apart(robot, path)
    return robot


def load_robot(path: str | Path) -> Robot:
    """Read and validate ``robot.json`` (:data:`ROBOT_SCHEMA`); a directory means its ``robot.json``.

    Raises:
        InputError: missing or unreadable file, or a field that is wrong (named in the message).
    """
    raw, path = read_json(path, default_name="robot.json", missing="expected a robot description, docs/robot.md")
    return robot_from_dict(raw, path=path)


def _r(x, nd: int = 6) -> list:
    return np.round(np.asarray(x, dtype=float), nd).tolist()


def robot_document(robot: Robot) -> dict:
    """The ``robot.json`` content of ``robot`` (what plan.json records under ``robot``)."""
    arms = []
    for hand in HANDS:
        a = robot.arms[hand]
        entry = {"name": a.name, "model": a.model,
                 "mount": {"position": _r(a.position), "quat_xyzw": _r(Rotation.from_matrix(a.T_base_robot[:3, :3])
                                                                         .as_quat())},
                 "hand": {"model": a.hand}}
        if a.kinematics is not PANDA_ARM:
            entry["joint_limits"] = {"lower": _r(a.kinematics.q_min), "upper": _r(a.kinematics.q_max)}
        arms.append(entry)
    return {"schema": ROBOT_SCHEMA, "name": robot.name, "arms": arms}
