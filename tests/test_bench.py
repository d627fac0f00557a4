"""The benchmark end to end: a small sweep, resuming, refusing other settings, kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from cli_helpers import assert_input_error, call, run
from dualgrasp.errors import InputError, OutputError
from dualgrasp.evaluation.bench import BenchConfig, read_results, run_bench
from dualgrasp.evaluation.score import load_plan_document, score_plan
from dualgrasp.sim.truth import load_truth

VERDICT = ("task", "seed", "method", "success", "criteria", "cause", "reasons", "allocation", "grasps")


def verdicts(records) -> list[dict]:
    """Everything but the timings."""
    return [{k: r.get(k) for k in VERDICT} for r in records]


def table_without_run(out: Path) -> str:
    """table.md up to its "Run" section (timings and resumed counts differ between runs)."""
    return (out / "table.md").read_text().split("## Run")[0]


#: 2 tasks x 2 seeds x 2 methods through the CLI, with 2 worker processes.
SWEEP = ["bench", "--tasks", "pour,tray", "--trials", "2", "--methods", "ours,geometry-only", "--workers", "2"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The :data:`SWEEP` run, uninterrupted."""
    out = tmp_path_factory.mktemp("bench") / "run"
    code = call(SWEEP + ["--out", out])
    assert code == 0
    return out


def test_small_sweep_writes_every_output(sweep):
    records = read_results(sweep / "results.jsonl")
    assert len(records) == 8
    assert {(r["task"], r["seed"], r["method"]) for r in records} == {
        (t, s, m) for t in ("pour", "tray") for s in (0, 1) for m in ("ours", "geometry-only")}
    for r in records:
        assert set(r["criteria"]) == {"arms", "hands", "regions"}
        assert r["success"] == all(r["criteria"].values())
        assert r["error"] is None
        assert r["timings_s"]["plan"] > 0 and r["timings_s"]["prepare"] > 0
        # The grasp generation inside the plan (the cells sampled densely) is part of its time.
        assert 0 <= r["timings_s"]["plan_sampling"] <= r["timings_s"]["plan"]
        trial = sweep / "trials" / f"{r['task']}-{r['seed']}"
        # The recorded verdict is the one `dualgrasp score` gives on the saved files.
        again = score_plan(load_truth(trial), load_plan_document(trial / r["method"]))
        assert again.success == r["success"] and again.reasons == r["reasons"]
        assert (trial / r["method"] / "transcript.jsonl").exists()
        if not r["success"]:
            assert (trial / r["method"] / "plan" / "plan.json").exists()
            assert (trial / "scene" / "scene.json").exists()
    table = (sweep / "table.md").read_text()
    assert "| method | Pour | Tray | Affordance-Sensitive | Large Object | Mean |" in table
    assert "| ours |" in table and "| geometry-only |" in table
    assert "| Ours (GPT-5) (seed) | 80 | 90 |" in table
    assert "## Failures by cause" in table
    assert "s beyond the grasp generation in the chosen cells)" in table
    assert (sweep / "table.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The default: 2 distractors per scene, recorded, said in the table, listed only in truth.json.
    import json

    assert json.loads((sweep / "bench.json").read_text())["settings"]["clutter"] == 2
    assert "2 distractors per scene" in table
    for r in records:
        trial = sweep / "trials" / f"{r['task']}-{r['seed']}"
        assert len(load_truth(trial).distractors) == 2
        if (trial / "scene" / "scene.json").exists():
            meta = json.loads((trial / "scene" / "scene.json").read_text()).get("meta", {})
            assert "task" not in meta and "seed" not in meta
    ours = [r["success"] for r in records if r["method"] == "ours"]
    geometry = [r["success"] for r in records if r["method"] == "geometry-only"]
    assert sum(ours) >= sum(geometry)
    # Every trial records how its scene's proposals hold each simulated object (the same for both
    # methods of a scene), and the table counts them per task.
    for r in records:
        truth = load_truth(sweep / "trials" / f"{r['task']}-{r['seed']}")
        assert set(r["proposals"]) == {o.name for o in truth.objects}
        assert {n for n, m in r["proposals"].items() if m["target"]} == {o.name for o in truth.objects if o.target}
        for m in r["proposals"].values():
            assert 0.0 <= m["purity"] <= 1.0 and 0.0 <= m["share"] <= 1.0
    by_scene = {}
    for r in records:
        assert by_scene.setdefault((r["task"], r["seed"]), r["proposals"]) == r["proposals"]
    assert "## Proposals" in table and "| Pour | 2 | 4 |" in table and "| **all** | 4 |" in table


def test_rerun_skips_finished_trials(sweep, capsys):
    before = (sweep / "results.jsonl").read_bytes()
    code, out, err = run(capsys, SWEEP + ["--out", sweep])
    assert code == 0, err
    assert "8 trials (8 resumed)" in out
    assert (sweep / "results.jsonl").read_bytes() == before


def test_other_settings_are_refused(sweep, capsys, tmp_path):
    code, out, err = run(capsys, ["bench", "--tasks", "pour,tray", "--trials", "2", "--methods",
                                  "ours,geometry-only", "--prompt-variant", "paper", "--out", sweep])
    assert_input_error(code, out, err, str(sweep), "other settings", "variant", "--force")
    code, out, err = run(capsys, ["bench", "--tasks", "pour,tray", "--trials", "2", "--methods",
                                  "ours,geometry-only", "--clutter", "0", "--out", sweep])
    assert_input_error(code, out, err, str(sweep), "other settings", "clutter", "--force")
    code, out, err = run(capsys, ["bench", "--clutter", "7", "--out", tmp_path / "x"])
    assert code == 2 and "--clutter" in err
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    code, out, err = run(capsys, ["bench", "--tasks", "pour", "--trials", "1", "--out", tmp_path / "mine", "--force"])
    assert_input_error(code, out, err, "not written by dualgrasp")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    code, out, err = run(capsys, ["bench", "--tasks", "pour,nope", "--out", tmp_path / "x"])
    assert_input_error(code, out, err, "unknown task 'nope'")
    code, out, err = run(capsys, ["bench", "--methods", "ours,magic", "--out", tmp_path / "x"])
    assert_input_error(code, out, err, "--methods", "unknown method 'magic'")
    assert not (tmp_path / "x").exists()


def test_resume_after_a_partial_line_gives_the_same_results(tmp_path):
    config = BenchConfig(tasks=("pour",), trials=2, methods=("ours", "part-seg"))
    first = run_bench(config, tmp_path / "a")
    results = tmp_path / "a" / "results.jsonl"
    lines = results.read_bytes().splitlines(keepends=True)
    # As if killed while writing the third line: two complete lines and half of one.
    results.write_bytes(b"".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    seen = []
    again = run_bench(config, tmp_path / "a", progress=lambda rec, done, total: seen.append((done, total)))
    assert again.resumed == 2
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert verdicts(again.records) == verdicts(first.records)
    assert len(read_results(results)) == 4
    # --force starts again from nothing (one seed of the two is enough to show it).
    forced = run_bench(replace(config, trials=1), tmp_path / "a", force=True)
    assert forced.resumed == 0 and len(read_results(results)) == 2
    assert verdicts(forced.records) == [v for v in verdicts(first.records) if v["seed"] == 0]


def test_a_corrupt_line_in_the_middle_is_refused(tmp_path):
    config = BenchConfig(tasks=("tray",), trials=1, methods=("geometry-only",))
    run_bench(config, tmp_path / "a")
    results = tmp_path / "a" / "results.jsonl"
    results.write_bytes(b"not json\n" + results.read_bytes())
    with pytest.raises(OutputError, match="line 1 is not a trial record"):
        run_bench(config, tmp_path / "a")
    with pytest.raises(InputError, match="trials"):
        run_bench(BenchConfig(trials=0), tmp_path / "b")


def test_kill_minus_9_then_resume_matches_an_uninterrupted_run(sweep, tmp_path):
    args, reference = SWEEP, sweep  # the same settings, run without interruption
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "dualgrasp.cli", *args, "--out", str(killed)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(read_results(killed / "results.jsonl")) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its workers
        proc.wait()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    partial = read_results(killed / "results.jsonl")
    assert 3 <= len(partial) < 8
    assert not (killed / "table.md").exists()
    assert call(args + ["--out", killed]) == 0
    assert verdicts(read_results(killed / "results.jsonl"))  # every line parses
    key = lambda r: (r["task"], r["seed"], r["method"])  # noqa: E731
    assert sorted(verdicts(read_results(killed / "results.jsonl")), key=key) == \
        sorted(verdicts(read_results(reference / "results.jsonl")), key=key)
    assert table_without_run(killed) == table_without_run(reference)


def test_seeds_option_runs_exactly_those_seeds(tmp_path, capsys):
    from dualgrasp.cli import _seeds
    from dualgrasp.evaluation.bench import trial_keys
    from dualgrasp.evaluation.table import describe_seeds

    assert _seeds("100-102,7") == (100, 101, 102, 7)
    assert _seeds(None) == ()
    for bad in ("x", "5-3", "1-"):
        with pytest.raises(InputError, match="seed"):
            _seeds(bad)
    config = BenchConfig(tasks=("tray",), seeds=(100, 101), methods=("geometry-only",)).resolved()
    assert [k.seed for k in trial_keys(config)] == [100, 101] and config.trials == 2
    with pytest.raises(InputError, match="twice"):
        BenchConfig(tasks=("tray",), seeds=(3, 3)).resolved()
    done = run_bench(config, tmp_path / "b")
    assert sorted(r["seed"] for r in done.records) == [100, 101]
    assert "seeds 100, 101" in (tmp_path / "b" / "table.md").read_text()
    assert describe_seeds(list(range(100, 110))) == "seeds 100-109"
    # A run without --seeds records the settings it always did (old directories resume).
    assert "seeds" not in BenchConfig(tasks=("tray",), trials=2).resolved().settings()
    assert_input_error(*run(capsys, ["bench", "--seeds", "9-1", "--out", tmp_path / "c"]), "--seeds")
