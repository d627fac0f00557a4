"""How quick the command line is (issue 16, item 7; and item 3's refused connection).

1. **Start-up**: wall time of ``dualgrasp --help`` and ``dualgrasp plan --help`` (a fresh Python
   each time, as the console script runs: ``dualgrasp.cli.console_main()``), median of
   ``--repeats`` runs after one warm-up. Target: under 0.5 s (it was 1.6 s when issue 16 was filed).
2. **Refused connection**: the OpenAI-compatible reasoner with its default retry settings
   pointed at a port on 127.0.0.1 where nothing listens: seconds until its one-line error; with
   ``--plan`` also the whole ``dualgrasp plan`` command on the real capture below (median of
   ``--plan-repeats``). Target: under 3 s (it was 19.7 s), a loose bound on a shared machine.
3. **The plan command's overhead** (``--plan``): ``dualgrasp plan`` on the real two-camera
   capture (data/real/arc2017_tote_2cam, imported and placed first) with and without
   ``--no-report``; wall time of the command against the pipeline time it reports in
   plan.json (``timings_s.total``, plan_task's wall time; checkouts before it: the sum of the
   stages, which left the frames' checks, ~0.1 s here, untimed) and against
   the same plan from Python with everything imported (``load_scene`` + ``plan_task``).
   Target: at most the pipeline plus one second. ``--against OTHER/src`` adds a side-by-side
   run: ``plan --no-report`` of this tree and of another checkout (e.g. ``git worktree add
   /tmp/old <commit>``), alternating, so that a change is measured under the same load.

Bytecode: Python caches the compiled modules (pip compiles a wheel's modules when it installs
them; an editable install writes the cache at the first import), so the timed processes run with
a cache in the temporary directory, even where PYTHONDONTWRITEBYTECODE is set (as on the machine
these results come from). ``plan --no-report`` is also timed without any cache, which compiles
dualgrasp's modules from source at every start.

Run from the repository root::

    .venv/bin/python benchmarks/cli_speed.py [--repeats 7] [--plan [--against /tmp/old/src]] [--write]

``--write`` stores the report in benchmarks/results/cli_speed.txt.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# The console script's entry (checkouts before it had one run ``main``).
ENTRY = "import dualgrasp.cli as c; getattr(c, 'console_main', c.main)()"


# Where the timed processes keep their bytecode. Python caches compiled modules by default, and
# pip compiles a wheel's modules when it installs them, so that is how a user's `dualgrasp` starts;
# some machines (this VM among them) set PYTHONDONTWRITEBYTECODE, which makes every start compile
# dualgrasp's ~100 modules from source again (about 0.5 s here). The timings below keep the cache
# (outside the source tree), and the plan overhead is also measured without it (``cached=False``).
PYCACHE = Path(tempfile.gettempdir()) / "dualgrasp-cli-speed-pycache"


def _env(src: Path | None = None, *, cached: bool = True) -> dict[str, str]:
    env = dict(os.environ)
    src = REPO / "src" if src is None else src
    env["PYTHONPATH"] = str(src) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("COLUMNS", None)
    if cached:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(PYCACHE)
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env.pop("PYTHONPYCACHEPREFIX", None)
    return env


def run_cli(args: list[str], *, check: bool = True, src: Path | None = None, cached: bool = True
            ) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", ENTRY, *args], capture_output=True, text=True,
                          env=_env(src, cached=cached), cwd=REPO)
    seconds = time.perf_counter() - t0
    if check and proc.returncode not in (0, 3):
        raise SystemExit(f"dualgrasp {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return seconds, proc


def startup(repeats: int) -> dict[str, float]:
    out = {}
    for args in (["--help"], ["plan", "--help"]):
        run_cli(args)  # warm-up (file cache)
        times = [run_cli(args)[0] for _ in range(repeats)]
        out["dualgrasp " + " ".join(args)] = statistics.median(times)
    return out


def refused_connection() -> float:
    sys.path.insert(0, str(REPO / "src"))
    import socket

    from dualgrasp.reasoning.base import ReasonerError
    from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = OpenAIReasoner(model="m", base_url=f"http://127.0.0.1:{port}/v1")  # default retry settings
    t0 = time.perf_counter()
    try:
        r.extract_objects("pick up the cup")
    except ReasonerError as exc:
        print(f"  error: {exc}")
    return time.perf_counter() - t0


def _import_scene(tmp: str) -> Path:
    """The ARC two-camera capture imported (and placed) into ``tmp``: the scene every timing plans on."""
    scene = Path(tmp) / "scene"
    run_cli(["import", "arc2017", "data/real/arc2017_tote_2cam", str(scene), "--place"])
    return scene


def _timed_plan(scene: Path, out: Path, extra: list[str], src: Path | None = None, cached: bool = True
                ) -> tuple[float, subprocess.CompletedProcess, float | None]:
    """``dualgrasp plan`` of the box task: (wall seconds, the process, the pipeline seconds that
    plan.json reports in ``timings_s``, None when the command failed)."""
    seconds, proc = run_cli(["plan", str(scene), "--task", "pick up the box", "--out", str(out), *extra],
                            check=False, src=src, cached=cached)
    if proc.returncode not in (0, 3):
        return seconds, proc, None
    doc = json.loads((out / "plan.json").read_text())
    t = doc["timings_s"]
    # ``total``: plan_task's wall time; checkouts before it: the sum of the stages (``sampling`` is
    # part of ``choice``; the rules reasoner's stages, which overlap ``grasps``, take milliseconds).
    return seconds, proc, t["total"] if "total" in t else sum(v for k, v in t.items() if k != "sampling")


def refused_plan(scene: Path, out: Path) -> tuple[float, subprocess.CompletedProcess]:
    """``dualgrasp plan`` with the OpenAI-compatible reasoner pointed at a port on 127.0.0.1 where
    nothing listens (default retry settings): wall seconds of the whole command until its one-line
    error (start-up, the scene, perception: the connection is checked beside it)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return run_cli(["plan", str(scene), "--task", "pick up the box", "--out", str(out), "--reasoner", "openai",
                    "--model", "m", "--base-url", f"http://127.0.0.1:{port}/v1"], check=False)


def plan_overhead(repeats: int) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="dg-cli-speed-") as tmp:
        scene = _import_scene(tmp)
        runs = [refused_plan(scene, Path(tmp) / f"refused-{i}") for i in range(repeats)]
        rows.append({"options": "refused", "wall_s": statistics.median(w for w, _ in runs),
                     "returncode": runs[0][1].returncode, "stderr": runs[0][1].stderr.strip()})
        for extra, cached in (([], True), (["--no-report"], True), (["--no-report"], False)):
            options = (" ".join(extra) or "(default)") + ("" if cached else ", no bytecode cache")
            runs = []
            for i in range(repeats):
                out = Path(tmp) / f"plan{''.join(extra)}{'' if cached else '-uncached'}-{i}"
                seconds, proc, pipeline = _timed_plan(scene, out, extra, cached=cached)
                if pipeline is None:
                    runs = [{"options": options, "error": proc.stderr.strip()[-300:]}]
                    break
                size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
                runs.append({"options": options, "wall_s": seconds, "pipeline_s": pipeline,
                             "overhead_s": seconds - pipeline, "written_mb": size / 1e6})
            # The run with the median overhead (wall and pipeline times of one run, not mixed).
            rows.append(sorted(runs, key=lambda r: r.get("overhead_s", 0.0))[len(runs) // 2])
        rows.append({"options": "api", "api_s": _api_seconds(scene)})
    return rows


def side_by_side(against: Path, repeats: int) -> dict[str, list[float]]:
    """``plan --no-report`` overhead (wall minus plan.json timings) of this tree and of another
    checkout's ``src`` (``--against``), alternating run by run on the same imported scene, so that
    the load of a shared machine falls on both alike."""
    out: dict[str, list[float]] = {"this": [], "against": []}
    with tempfile.TemporaryDirectory(prefix="dg-cli-speed-") as tmp:
        scene = _import_scene(tmp)
        for i in range(repeats):
            for key, src in (("against", against), ("this", None)):
                seconds, proc, pipeline = _timed_plan(scene, Path(tmp) / f"plan-{key}-{i}", ["--no-report"], src)
                if pipeline is None:
                    raise SystemExit(f"plan ({key}) failed ({proc.returncode}):\n{proc.stderr[-500:]}")
                out[key].append(seconds - pipeline)
    return out


def _api_seconds(scene: Path) -> float:
    """The same plan from Python with everything imported already: load_scene + plan_task, wall."""
    sys.path.insert(0, str(REPO / "src"))
    import numpy as np

    from dualgrasp.io.scene_format import load_scene
    from dualgrasp.planning.plan import plan_task
    from dualgrasp.reasoning.rules import RulesReasoner

    best = float("inf")
    for _ in range(2):  # the first run pays for the imports inside the pipeline
        t0 = time.perf_counter()
        plan_task(load_scene(scene), "pick up the box", reasoner=RulesReasoner(), rng=np.random.default_rng(0))
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--plan", action="store_true", help="also time `dualgrasp plan` on a real capture")
    p.add_argument("--plan-repeats", type=int, default=3, help="with --plan: runs of each plan variant")
    p.add_argument("--against", type=Path, help="with --plan: also time `plan --no-report` of another checkout's "
                   "src directory, alternating with this one (the overhead of both, side by side)")
    p.add_argument("--write", action="store_true", help="write benchmarks/results/cli_speed.txt")
    a = p.parse_args(argv)
    lines = [f"# cli_speed ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python {sys.version.split()[0]})",
             f"# reproduce: python benchmarks/cli_speed.py {' '.join(argv or sys.argv[1:])}".rstrip()]
    lines.append(f"start-up, median of {a.repeats} (target < 0.5 s; 1.6 s when issue 16 was filed):")
    for cmd, s in startup(a.repeats).items():
        lines.append(f"  {cmd:28s} {s:6.2f} s  {'ok' if s < 0.5 else 'SLOW'}")
        print(lines[-1], flush=True)
    s = refused_connection()
    lines.append(f"refused connection, default retries: {s:.2f} s  {'ok' if s < 3.0 else 'SLOW'} "
                 "(target < 3 s; 19.7 s before)")
    print(lines[-1], flush=True)
    if a.plan:
        lines.append(f"dualgrasp plan on arc2017_tote_2cam, the run with the median overhead of {a.plan_repeats} "
                     "(target: overhead <= 1 s):")
        rows = plan_overhead(a.plan_repeats)
        api = rows.pop()["api_s"]
        refused = rows.pop(0)
        lines.append(f"  refused connection, the whole `plan --reasoner openai` command: {refused['wall_s']:.2f} s "
                     f"{'ok' if refused['wall_s'] < 3.0 and refused['returncode'] == 2 else 'SLOW'} (target < 3 s; "
                     f"exit {refused['returncode']}: {refused['stderr'][:90]}...)")
        print(lines[-1], flush=True)
        for row in rows:
            row["over_api_s"] = row.get("wall_s", api) - api
            if "error" in row:
                lines.append(f"  {row['options']:34s} error: {row['error']}")
            else:
                lines.append(f"  {row['options']:34s} wall {row['wall_s']:5.2f} s, pipeline {row['pipeline_s']:5.2f} s "
                             f"(plan.json timings), overhead {row['overhead_s']:5.2f} s; {row['over_api_s']:5.2f} s over "
                             f"the same plan from Python ({api:.2f} s); {row['written_mb']:.1f} MB written")
            print(lines[-1], flush=True)
    if a.plan and a.against is not None:
        both = side_by_side(a.against.resolve(), a.repeats)
        this, other = statistics.median(both["this"]), statistics.median(both["against"])
        lines.append(f"side by side, `plan --no-report` overhead (wall minus plan.json timings), median of {a.repeats} "
                     f"alternating runs: this tree {this:.2f} s, {a.against} {other:.2f} s ({this - other:+.2f} s)")
        lines.append("  this:    " + " ".join(f"{x:.2f}" for x in both["this"]))
        lines.append("  against: " + " ".join(f"{x:.2f}" for x in both["against"]))
        for line in lines[-3:]:
            print(line, flush=True)
    if a.write:
        path = REPO / "benchmarks" / "results" / "cli_speed.txt"
        path.write_text("\n".join(lines) + "\n")
        print(f"-> {path}")


if __name__ == "__main__":
    main()
