"""Checks of a parsed answer against its request: what a repair turn tells the model.

Each function returns None for a usable answer, or one sentence saying what is wrong.
"""

from __future__ import annotations

import json
import re

from pydantic import BaseModel, ValidationError

from dualgrasp.reasoning.base import AllocationRequest, CellRequest, GroundingRequest
from dualgrasp.reasoning.schemas import AllocationAnswer, CellAnswer, GroundingAnswer

__all__ = ["parse_json_answer", "check_allocation", "check_cells", "check_grounding"]

_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.S)


def parse_json_answer(text: str | None, model: type[BaseModel]) -> tuple[BaseModel | None, str | None]:
    """Parse a model's raw answer into ``model``: ``(answer, None)`` or ``(None, problem)``.

    Accepts a bare JSON object, one in a code fence, or one embedded in prose (the first
    ``{...}`` block that parses).
    """
    if text is None or not text.strip():
        return None, "the answer was empty"
    data = _first_object(text)
    if data is None:
        return None, "it was not a JSON object"
    try:
        return model.model_validate(data), None
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        return None, f"field {where!r}: {err['msg']}"


def _first_object(text: str):
    """The first JSON object in ``text``: the whole text, else a fenced block, else the first
    ``{...}`` that parses, scanning left to right."""
    decoder = json.JSONDecoder()
    for candidate in [text.strip()] + [m.strip() for m in _FENCE.findall(text)]:
        try:
            data = json.loads(candidate)
        except json.JSONDecodeError:
            continue
        if isinstance(data, dict):
            return data
    for i, ch in enumerate(text):
        if ch == "{":
            try:
                data, _ = decoder.raw_decode(text, i)
            except json.JSONDecodeError:
                continue
            if isinstance(data, dict):
                return data
    return None


def check_allocation(req: AllocationRequest, ans: AllocationAnswer) -> str | None:
    names = [o.name for o in req.objects]
    got = [o.name for o in ans.objects]
    unknown = [n for n in got if n not in names]
    if unknown:
        return f"unknown object {unknown[0]!r} (the objects are: {', '.join(names)})"
    missing = [n for n in names if n not in got]
    if missing:
        return f"no arm for {missing[0]!r} (give one for each of: {', '.join(names)})"
    dup = [n for i, n in enumerate(got) if n in got[:i]]
    if dup:
        return f"{dup[0]!r} is listed twice"
    return None


def check_cells(req: CellRequest, ans: CellAnswer) -> str | None:
    valid = set(req.labels)
    if req.obj.name not in ans.objects:
        return f"the answer is about {ans.objects}, not {req.obj.name!r}"
    need = 2 if req.arm == "bimanual" else 1
    if ans.num_hands_robot != need:
        return f"num_hands_robot is {ans.num_hands_robot} but the {req.obj.name} is grasped with '{req.arm}' ({need})"
    left, right = list(ans.cell_robot_left), list(ans.cell_robot_right)
    for hand, cells in (("left", left), ("right", right)):
        bad = [c for c in cells if str(c) not in valid]
        if bad:
            return f"cell {bad[0]!r} for the {hand} hand does not exist (cells are 1 to {req.rows * req.cols})"
        if len(set(cells)) != len(cells):
            return f"the {hand} hand lists a cell twice"
        if len(cells) > 1:
            return f"give one cell for the {hand} hand, not {len(cells)}"
    wanted = {"left": (1, 0), "right": (0, 1), "bimanual": (1, 1)}[req.arm]
    if (len(left), len(right)) != wanted:
        return (f"with '{req.arm}' the left hand needs {wanted[0]} cell(s) and the right hand {wanted[1]}, "
                f"got {len(left)} and {len(right)}")
    if req.arm == "bimanual" and left == right:
        return "the two hands need two different cells"
    empty = [c for c in left + right if req.cells[req.labels.index(str(c))].num_points == 0]
    if empty:
        return f"cell {empty[0]!r} does not cover the {req.obj.name}"
    return None


def check_grounding(req: GroundingRequest, ans: GroundingAnswer) -> str | None:
    got = {o.name: o.mark for o in ans.objects}
    extra = [n for n in got if n not in req.names]
    if extra:
        return f"{extra[0]!r} was not asked for (the objects are: {', '.join(req.names)})"
    missing = [n for n in req.names if n not in got]
    if missing:
        return f"no mark for {missing[0]!r}"
    bad = [m for m in got.values() if m is not None and m not in req.marks]
    if bad:
        return f"mark {bad[0]} does not exist (marks: {sorted(req.marks)})"
    return None
