"""benchmarks/grounding_replay.py re-grounds a bench run's recorded requests with the current rules
and reports the groundings that differ, skipping the reported seeds."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from dualgrasp.reasoning.base import GroundingRequest, ObjectSummary
from dualgrasp.reasoning.rules import RulesReasoner

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from grounding_replay import changes, parse_response  # noqa: E402


def _mark(ext, y):
    ext = np.asarray(ext, dtype=float)
    return ObjectSummary(name="#", proposal=0, center=np.array([0.5, y, ext[2] / 2]), extent=ext)


def _trial(run: Path, task: str, seed: int, response_edit=None) -> str:
    """Write one trial of ``ours`` whose transcript holds the rules reasoner's own grounding of a
    bottle, a cup and a small box (the response optionally edited), and its results.jsonl line."""
    marks = {0: _mark((0.07, 0.07, 0.24), -0.1), 1: _mark((0.10, 0.08, 0.10), 0.1), 2: _mark((0.035, 0.035, 0.035), 0.3)}
    r = RulesReasoner()
    r.ground(GroundingRequest(task="Pour from the bottle into the cup", names=("bottle", "cup"),
                              image=np.zeros((2, 2, 3), np.uint8), marks=marks))
    entry = dict(r.transcript.entries[-1])
    if response_edit:
        entry["response"] = response_edit(entry["response"])
    d = run / "trials" / f"{task}-{seed}" / "ours"
    d.mkdir(parents=True)
    (d / "transcript.jsonl").write_text(json.dumps(entry) + "\n", encoding="utf-8")
    proposals = {"bottle": {"mark": 0, "purity": 0.98}, "cup": {"mark": 1, "purity": 1.0}, "can": {"mark": 2, "purity": 1.0}}
    return json.dumps({"task": task, "seed": seed, "method": "ours", "aligned": True, "cause": None,
                       "proposals": proposals})


def test_replay_reports_only_groundings_that_differ(tmp_path):
    lines = [_trial(tmp_path, "pour", 3),
             # A record the rules no longer give ("cup" was the can): reported, with what each mark holds.
             _trial(tmp_path, "pour", 4, lambda s: s.replace("cup -> mark 1", "cup -> mark 2")),
             # The reported seeds are never replayed, whatever their record says.
             _trial(tmp_path, "pour", 104, lambda s: s.replace("cup -> mark 1", "cup -> mark 2"))]
    (tmp_path / "results.jsonl").write_text("\n".join(lines) + "\n", encoding="utf-8")
    found, total = changes([tmp_path])
    assert total == 2
    assert [(c["task"], c["seed"]) for c in found] == [("pour", 4)]
    assert found[0]["names"] == {"cup": (2, ["can (1.00)"], 1, ["cup (1.00)"])}


def test_parse_response_reads_found_and_missing_names():
    text = ("size priors + optimal assignment: bottle -> mark 2 (7 x 7 x 24 cm, prior of a bottle, cost 0.00, "
            "optimal assignment); fork -> not found (no candidate fits the size of a fork (12-26 x 1-5 x 0-4 cm): "
            "the closest, mark 3 (16 x 9 x 7 cm), is off by a factor 3.5 (at most 2.0))")
    assert parse_response(text) == {"bottle": 2, "fork": None}
