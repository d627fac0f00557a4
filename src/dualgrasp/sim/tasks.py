"""The nine benchmark tasks of the seed paper, as data files (``sim/tasks/*.json``).

Each task has a sentence, its objects with a placement distribution, and the ground-truth
strategy: per target object the arm (``left``, ``right`` or ``bimanual``) and, per hand,
the parts it should hold (and, for bimanual carrying, the side of the object it should be
on). Convention (a right-handed robot): the right arm is dominant for tools and active
roles, the left arm stabilises, and on a symmetric bimanual object each hand takes the
side nearest to it (the left hand the +y side).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from dualgrasp.errors import InputError

__all__ = ["Task", "TaskObject", "HandTruth", "ObjectTruth", "Strategy", "Placement", "load_task", "task_ids"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Placement(_Strict):
    """Uniform ranges of the object's position (metres, base frame) and yaw (degrees)."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw_deg: tuple[float, float]


class TaskObject(_Strict):
    """An object of a task: a ``kind`` from ``dualgrasp.sim.objects`` placed by ``place``,
    or ``inside`` / ``on`` another object (contents, a lid)."""

    name: str
    kind: str
    target: bool
    place: Placement | None = None
    count: int = Field(default=1, ge=1)
    inside: str | None = None
    on: str | None = None


class HandTruth(_Strict):
    """What one hand should hold: any of ``parts``, on the object's ``side`` if given."""

    parts: tuple[str, ...]
    side: Literal["+y", "-y"] | None = None


class ObjectTruth(_Strict):
    arm: Literal["left", "right", "bimanual"]
    left: HandTruth | None = None
    right: HandTruth | None = None


class Strategy(_Strict):
    mode: Literal["single", "parallel", "coordinated"]
    objects: dict[str, ObjectTruth]


class Task(_Strict):
    id: str
    sentence: str
    group: Literal["parallel", "affordance", "large"]
    objects: tuple[TaskObject, ...]
    strategy: Strategy
    rationale: str


@lru_cache(maxsize=None)
def _all_tasks() -> dict[str, Task]:
    tasks = {}
    for entry in sorted(resources.files("dualgrasp.sim").joinpath("tasks").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".json"):
            task = Task.model_validate(json.loads(entry.read_text(encoding="utf-8")))
            tasks[task.id] = task
    return tasks


#: Task ids in the seed paper's table order.
ORDER = ("stir", "pick_pot", "open_pot", "open_bottle", "pour", "sweep", "drill", "tray", "stool")


def task_ids() -> tuple[str, ...]:
    """The known task ids, in the paper's order."""
    known = _all_tasks()
    return tuple(t for t in ORDER if t in known) + tuple(sorted(set(known) - set(ORDER)))


def load_task(task_id: str) -> Task:
    """The task with this id.

    Raises:
        InputError: unknown id (the message lists the known ones).
    """
    tasks = _all_tasks()
    if task_id not in tasks:
        raise InputError(f"unknown task {task_id!r}; known tasks: {', '.join(task_ids())}", field="TASK")
    return tasks[task_id]
