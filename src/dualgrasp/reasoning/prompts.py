"""The reasoner prompts, in our words, with the seed paper's content and JSON keys.

Step 2 has two variants:

- ``paper``: faithful to the paper: with ``bimanual``, two distinct cells on opposite
  sides of the object, for balance.
- ``roles``: ours: each hand's cell must serve that hand's role in the task (for opening
  a bottle one hand holds the body and the other turns the cap; for carrying a tray each
  hand takes the side nearest to it). The paper's balance rule is wrong for such tasks.
"""

from __future__ import annotations

from dualgrasp.reasoning.base import AllocationRequest, CellRequest, GroundingRequest

__all__ = ["VARIANTS", "SYSTEM", "extraction_prompt", "grounding_prompt", "allocation_prompt", "cells_prompt",
           "repair_prompt", "expected_format"]

VARIANTS = ("paper", "roles")

SYSTEM = (
    "You are the planner of a bimanual robot: two Franka Panda arms, 'left' and 'right', at a table, "
    "the left arm on the robot's left (+y), the right arm on its right (-y). The right arm is the "
    "dominant one. Each hand is a parallel-jaw gripper that opens to 8 cm. Answer with one JSON object "
    "and nothing else: no prose, no code fences."
)


def _fmt_m(x) -> str:
    return " x ".join(f"{100 * float(v):.0f}" for v in x) + " cm"


def _side(y: float) -> str:
    if abs(y) < 0.01:
        return "on the robot's centre line"
    return f"{'left' if y > 0 else 'right'} of the robot's centre line"


def extraction_prompt(task: str) -> str:
    return (
        f"Task: {task!r}\n"
        "List the physical objects the robot must grasp or manipulate to do this task (not the person, "
        "not the table, not contents such as liquids). Use short lowercase names as they appear in the "
        'task. Answer: {"objects": ["<obj>", ...]}'
    )


def grounding_prompt(req: GroundingRequest) -> str:
    marks = ", ".join(f"{m}: {_fmt_m(s.extent)} at x={s.center[0]:.2f} y={s.center[1]:.2f} m"
                      for m, s in sorted(req.marks.items()))
    return (
        f"Task: {req.task!r}\n"
        f"The image shows the table with every object candidate boxed and numbered. Candidates (mark: size "
        f"at position): {marks}.\n"
        f"For each of these objects: {', '.join(req.names)}, give the number of the mark that is that object, "
        'or null when none of the marks is that object (do not guess). '
        'Answer: {"objects": [{"name": "<obj>", "mark": <n or null>}, ...]}'
    )


def allocation_prompt(req: AllocationRequest) -> str:
    lines = [f"- {o.name}: {_fmt_m(o.extent)}, at x={o.center[0]:.2f} m, y={o.center[1]:.2f} m "
             f"({_side(o.center[1])})" for o in req.objects]
    return (
        f"Task: {req.task!r}\n"
        "Objects (size: longest x shorter horizontal x height):\n" + "\n".join(lines) + "\n"
        "Decide for each object which arm grasps it: 'left', 'right' or 'bimanual' (both hands on that one "
        "object). Use 'bimanual' when a single object is heavy, wide or must stay level, or when the task "
        "needs two hands on it (for example to unscrew or open it). Otherwise give each object one arm, so that "
        "the two arms can work on two objects at the same time: the dominant right arm takes the tool or "
        "the active role (pouring, stirring, sweeping, drilling, lifting a lid), the left arm holds or "
        "steadies. "
        'Answer: {"objects": [{"name": "<obj>", "arm": "left|right|bimanual"}, ...]}'
    )


def cells_prompt(req: CellRequest) -> str:
    n = req.rows * req.cols
    hands = {"left": "the left hand only", "right": "the right hand only", "bimanual": "both hands"}[req.arm]
    common = (
        f"Task: {req.task!r}\n"
        f"The image is a crop of the {req.obj.name} ({_fmt_m(req.obj.extent)}) with a {req.rows} x {req.cols} "
        f"grid drawn over it; the cells are numbered 1 to {n}, row by row from the top left. One cell is at most "
        f"the size of the gripper (smaller on a small object, so that its parts get cells of their own). The robot grasps the {req.obj.name} with {hands} ('{req.arm}').\n"
    )
    if req.arm == "bimanual":
        if req.variant == "paper":
            rule = ("Choose two different cells, one for each hand, on opposite sides of the object so that it "
                    "stays balanced. ")
        else:
            rule = ("Choose two different cells, one for each hand, each where that hand can do its part of the "
                    "task: a hand that holds or steadies takes the part meant to be held (a body, a handle), a "
                    "hand that acts takes the part it acts on (a cap to turn, a knob, a lid); when both hands "
                    "carry the object, each takes the side nearest to it (the left hand on the robot's left). ")
            if req.min_hand_distance:
                rule += (f"The two hands need room: choose cells whose centres are at least "
                         f"{100 * req.min_hand_distance:.0f} cm apart on the object. ")
        ex = '{"objects": ["<obj>"], "num_hands_robot": 2, "cell_robot_right": ["<cell>"], "cell_robot_left": ["<cell>"]}'
    else:
        if req.variant == "paper":
            rule = f"Choose one cell where the {req.arm} hand should grasp the object for this task. "
        else:
            rule = (f"Choose one cell where the {req.arm} hand should grasp the object so that it can do the "
                    "task: the functional grasp (a handle or grip for a tool, the body rather than a cap or "
                    "spout for pouring), not merely the easiest place to hold. ")
        key = "cell_robot_right" if req.arm == "right" else "cell_robot_left"
        other = "cell_robot_left" if req.arm == "right" else "cell_robot_right"
        ex = f'{{"objects": ["<obj>"], "num_hands_robot": 1, "{key}": ["<cell>"], "{other}": []}}'
    feedback = f"Note: {req.feedback}\n" if req.feedback else ""
    return common + rule + "Use only cells that cover the object. An arm that is not used gets []. " + feedback + \
        "Answer: " + ex


def repair_prompt(problem: str, expected: str) -> str:
    """The follow-up turn after an answer that could not be used: says exactly what was wrong."""
    return (f"Your answer could not be used: {problem}. Answer again with only the JSON object, in this "
            f"format: {expected}")


def expected_format(step: str) -> str:
    return {
        "extract": '{"objects": ["<obj>", ...]}',
        "ground": '{"objects": [{"name": "<obj>", "mark": <n>}, ...]}',
        "allocate": '{"objects": [{"name": "<obj>", "arm": "left|right|bimanual"}, ...]}',
        "cells": '{"objects": ["<obj>"], "num_hands_robot": <1|2>, "cell_robot_right": [...], "cell_robot_left": [...]}',
    }[step]

