"""Replay the rules reasoner's grounding on a benchmark run's recorded grounding requests.

    .venv/bin/python benchmarks/grounding_replay.py RUN_DIR [RUN_DIR ...]

For every trial of method ``ours`` in ``RUN_DIR/results.jsonl`` whose transcript
(``RUN_DIR/trials/TASK-SEED/ours/transcript.jsonl``) holds a ``ground`` step, the recorded marks (the
size box and the descriptors as the plan measured them) are grounded again with this checkout's
rules, and every grounding that differs from the recorded one is printed with the truth objects
each mark holds (``results.jsonl``'s proposals: object, purity). A grounding rule's change is then
seen on hundreds of trials in seconds, without simulating or perceiving again; what the plans and
physics then do needs ``bench`` on the changed trials. Seeds 100 and up (the reported seeds) are
skipped: no rule is looked at or tuned on them. Marks carry only what the transcript records, so a
rule that needs something new of the proposals cannot be replayed this way.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: The benchmark's reported seeds start here; they are never replayed.
REPORTED_SEEDS = 100


def recorded_groundings(run: Path):
    """Yield ``(result, request, response)`` for each development trial of ``ours`` in ``run``
    whose transcript has a ``ground`` step: the results.jsonl line, the step's request and its
    response text."""
    for line in (run / "results.jsonl").read_text(encoding="utf-8").splitlines():
        result = json.loads(line)
        if result.get("method") != "ours" or int(result["seed"]) >= REPORTED_SEEDS:
            continue
        path = run / "trials" / f"{result['task']}-{result['seed']}" / "ours" / "transcript.jsonl"
        if not path.is_file():
            continue
        for entry in path.read_text(encoding="utf-8").splitlines():
            entry = json.loads(entry)
            if entry.get("step") == "ground" and entry.get("error") is None:
                yield result, entry["request"], entry["response"]
                break


def parse_response(response: str) -> dict[str, int | None]:
    """``{name: mark or None}`` from a rules grounding's response text
    (``"...: bottle -> mark 2 (...); cup -> not found (...)"``)."""
    out: dict[str, int | None] = {}
    for part in response.split(": ", 1)[1].split("; "):
        name, rest = part.split(" -> ", 1)
        out[name] = int(rest.split()[1]) if rest.startswith("mark ") else None
    return out


def reground(request: dict) -> dict[str, int | None]:
    """The current rules reasoner's grounding of a recorded request, ``{name: mark or None}``."""
    from dualgrasp.reasoning.base import GroundingRequest, ObjectSummary
    from dualgrasp.reasoning.rules import RulesReasoner

    nan = float("nan")
    marks = {int(m): ObjectSummary(name=s["name"], proposal=int(s["proposal"]), center=np.asarray(s["center"], float),
                                   extent=np.asarray(s["extent"], float), rim_rise=s.get("rim_rise", nan),
                                   handle_share=s.get("handle_share", nan), grip_waist=s.get("grip_waist", nan))
             for m, s in request["marks"].items()}
    answer = RulesReasoner().ground(GroundingRequest(task=request["task"], names=tuple(request["names"]),
                                                     image=np.zeros((2, 2, 3), np.uint8), marks=marks))
    return {o.name: o.mark for o in answer.objects}


def changes(runs: list[Path]) -> tuple[list[dict], int]:
    """The groundings that differ from the record, each ``{"run", "task", "seed", "aligned",
    "cause", "names": {name: (old mark, old holds, new mark, new holds)}}`` (holds: the truth
    objects whose main proposal the mark is, with their purity), and how many were replayed."""
    found, total = [], 0
    for run in runs:
        for result, request, response in recorded_groundings(run):
            total += 1
            old, new = parse_response(response), reground(request)
            if old == new:
                continue
            holds: dict[int, list[str]] = {}
            for obj, p in (result.get("proposals") or {}).items():
                holds.setdefault(int(p["mark"]), []).append(f"{obj} ({p['purity']:.2f})")
            found.append({"run": str(run), "task": result["task"], "seed": int(result["seed"]),
                          "aligned": bool(result.get("aligned", result.get("success"))), "cause": result.get("cause"),
                          "names": {n: (old.get(n), holds.get(old.get(n), []), new[n], holds.get(new[n], []))
                                    for n in new if new[n] != old.get(n)}})
    return found, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="bench output directories (results.jsonl, trials/)")
    args = ap.parse_args(argv)
    found, total = changes(args.runs)
    for c in found:
        print(f"{c['run']}: {c['task']} {c['seed']} ({'aligned' if c['aligned'] else c['cause']})")
        for name, (om, oh, nm, nh) in c["names"].items():
            print(f"    {name}: mark {om} {oh} -> mark {nm} {nh}")
    print(f"{len(found)} of {total} recorded groundings change")
    return 0


if __name__ == "__main__":
    sys.exit(main())
