"""The one small interface every reasoner implements, and the requests it answers.

The planner builds requests (with images for a VLM and geometry for the rules reasoner)
and never knows whether a VLM, the rules reasoner or a replayed transcript answered.
Every reasoner returns validated answers (:mod:`dualgrasp.reasoning.schemas`) and records
each exchange in its :class:`Transcript`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dualgrasp.reasoning.schemas import AllocationAnswer, CellAnswer, GroundingAnswer, ObjectsAnswer

__all__ = ["ObjectSummary", "CellGeometry", "AllocationRequest", "CellRequest", "GroundingRequest",
           "Reasoner", "Transcript", "ReasonerError"]


class ReasonerError(Exception):
    """The reasoner could not give a valid answer (after its retries and repairs)."""


@dataclass(frozen=True)
class ObjectSummary:
    """What the reasoner knows of one target object.

    Attributes:
        name: The object's name in the task ("bottle").
        proposal: Its proposal id in the scene.
        center: (3,) box centre in the rig frame (x forward, y towards the left arm, z up; origin
            midway between the arms' bases: the base frame for the default rig; docs/robot.md), metres.
        extent: (3,) box side lengths: longest horizontal, shorter horizontal, height, metres.
        rim_rise: How far the rim of its top stands above its inside, over its height (> 0 open
            at the top, about 0 flat, < 0 domed; :func:`dualgrasp.geometry.descriptors.rim_rise`);
            NaN where it was not measured or cannot be.
        handle_share: The share of its round body's side points that stand out beyond the body's
            outline by a finger's room (a side handle, :func:`dualgrasp.geometry.descriptors.side_handle`);
            NaN where the body is not round or was not measured.
        grip_waist: Its side profile's narrowest level under the longest of its upper half, over
            that one's length (about 1 for a prism, well under 1 for a body over a pistol grip,
            :func:`dualgrasp.geometry.descriptors.grip_waist`); NaN where it was not measured.
    """

    name: str
    proposal: int
    center: np.ndarray
    extent: np.ndarray
    rim_rise: float = float("nan")
    handle_share: float = float("nan")
    grip_waist: float = float("nan")


@dataclass(frozen=True)
class CellGeometry:
    """Geometry of one grid cell, for reasoners that read geometry instead of pixels.

    Attributes:
        label: The number drawn in the cell ("1" top-left, row-major).
        row, col: Grid position (row 0 at the top of the crop).
        num_points: Object points whose pixel falls in the cell (0: the cell is off the object).
        center: (3,) mean of those points, rig frame (as :class:`ObjectSummary`; NaN if none).
        top_height: Highest of those points above the support plane, metres.
        bottom_height: Lowest of them above the plane, metres.
        radial: Horizontal distance of ``center`` from the object's vertical axis, metres.
        thickness: Horizontal spread of the points across the object's shorter side, metres
            (small for thin protrusions such as handles).
        across: Horizontal distance of ``center`` from the object's long axis (the line through
            its box centre along its longest horizontal side), metres: a handle sticks out at an
            end of that axis, a corner of a rectangular body lies off it. NaN if unknown.
    """

    label: str
    row: int
    col: int
    num_points: int
    center: np.ndarray
    top_height: float
    bottom_height: float
    radial: float
    thickness: float
    across: float = float("nan")


@dataclass(frozen=True)
class AllocationRequest:
    """Step 1: which arm for each object.

    Attributes:
        task: The task sentence.
        objects: The target objects.
        image: Optional (H, W, 3) overview image with the objects marked.
    """

    task: str
    objects: tuple[ObjectSummary, ...]
    image: np.ndarray | None = None


@dataclass(frozen=True)
class CellRequest:
    """Step 2: which cells of one object's gridded crop each hand should grasp.

    Attributes:
        task: The task sentence.
        obj: The object.
        arm: Its allocation (``left``, ``right`` or ``bimanual``).
        image: (H, W, 3) crop with the numbered grid drawn.
        rows, cols: Grid size; cells are numbered "1".."rows*cols" row-major from the top left.
        cells: Geometry per cell (same order as the numbers).
        image_right_in_rig: (3,) the rig-frame direction that points to the right in the crop
            (lets a reasoner tell the robot's left side from the image's).
        variant: The prompt variant (``paper`` or ``roles``).
        feedback: Why an earlier answer could not be used (re-asking after no grasp fit).
        min_hand_distance: Both hands on this object (``arm`` bimanual): how far apart, metres, the
            planner needs their grasps (two Panda hands side by side); the two cells' centres should
            be at least this far apart. None: no such need stated.
    """

    task: str
    obj: ObjectSummary
    arm: str
    image: np.ndarray
    rows: int
    cols: int
    cells: tuple[CellGeometry, ...]
    image_right_in_rig: np.ndarray
    variant: str = "roles"
    feedback: str | None = None
    min_hand_distance: float | None = None

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.cells]


@dataclass(frozen=True)
class GroundingRequest:
    """Which numbered mark is each named object.

    Attributes:
        task: The task sentence.
        names: The object names to find.
        image: (H, W, 3) image with numbered boxes (set of marks).
        marks: The proposals behind the marks, ``{mark: ObjectSummary}``.
    """

    task: str
    names: tuple[str, ...]
    image: np.ndarray
    marks: dict[int, ObjectSummary]


@dataclass
class Transcript:
    """Every exchange with a reasoner, in order (written as transcript.jsonl).

    Entries are plain JSON-able dicts: ``step``, ``object``, ``request`` (text and image
    digests, never image bytes or keys), ``response`` (the raw answer text), ``parsed``,
    ``attempt``, ``seconds``, ``error``.
    """

    entries: list[dict[str, Any]] = field(default_factory=list)

    def add(self, **entry: Any) -> None:
        entry.setdefault("time", time.time())
        self.entries.append(entry)


@runtime_checkable
class Reasoner(Protocol):
    """A reasoner: answers the planner's four kinds of question.

    Attributes:
        name: ``rules``, ``openai`` or ``replay``.
        transcript: The record of every exchange.
    """

    name: str
    transcript: Transcript

    def extract_objects(self, task: str) -> ObjectsAnswer:
        """The target objects the task sentence names."""
        ...

    def ground(self, request: GroundingRequest) -> GroundingAnswer:
        """Which mark each named object is."""
        ...

    def allocate(self, request: AllocationRequest) -> AllocationAnswer:
        """Step 1: left, right or bimanual per object."""
        ...

    def select_cells(self, requests: list[CellRequest]) -> list[CellAnswer]:
        """Step 2 for several objects (a VLM asks them concurrently); answers in request order."""
        ...
