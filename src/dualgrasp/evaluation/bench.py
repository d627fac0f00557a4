"""The strategy-alignment benchmark: the nine tasks x seeds x methods, in simulation.

One *trial* is (task, seed, method). Trials of one (task, seed) share the simulated scene,
its perception and its grasp candidates (:func:`dualgrasp.planning.plan.prepare`): only the
reasoning and the choice differ between methods, as in the seed paper's protocol.

Output directory::

    bench.json       settings (a rerun with other settings refuses the directory)
    results.jsonl    one line per finished trial, appended and flushed as it finishes
    table.md         rates per task, per group and mean, beside the seed's Table I
    table.png        the same as a grouped bar chart
    trials/<task>-<seed>/truth.json, <method>/plan.json, <method>/transcript.jsonl
                     and, for failed trials, the whole plan directory and the scene

A killed run loses only the trials in flight: rerunning with the same ``--out`` skips every
trial that has a line. Everything is a pure function of (task, seed, method, settings), so
a resumed run ends with the same table as an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from dualgrasp.errors import DualgraspError, InputError, OutputError
from dualgrasp.evaluation.score import ScoreConfig, score_plan
from dualgrasp.io.atomic import MARKER, write_json
from dualgrasp.io.trials import TrialKey, scene_directory
from dualgrasp.sim.sensor import DEFAULT_SENSOR, sensor_model

__all__ = ["BACKENDS", "BENCH_SCHEMA", "BenchConfig", "TrialKey", "BenchRun", "run_bench", "check_backend",
           "check_bench_dir", "read_results", "trial_keys"]

log = logging.getLogger(__name__)

BENCH_SCHEMA = "dualgrasp.bench/1"
RESULTS = "results.jsonl"
#: Cloud points in a failed trial's plan directory (and so in its report's 3-D view).
TRIAL_CLOUD_POINTS = 6000
SETTINGS = "bench.json"
#: Where scenes run (:func:`run_bench`'s ``backend``).
BACKENDS = ("process", "ray")
#: Most worker processes on one machine, and most concurrent Ray tasks (a cluster).
MAX_WORKERS = 64
MAX_RAY_WORKERS = 1024
#: Most distractors per scene (``--clutter``); more do not fit beside the large tasks' objects.
MAX_CLUTTER = 6


@dataclass(frozen=True)
class BenchConfig:
    """What a benchmark run measures.

    Attributes:
        tasks: Task ids (default: the nine, in the paper's order).
        trials: Seeds per task: 0 .. trials - 1 (the paper: 10 object positions), unless
            ``seeds`` is given.
        seeds: The seeds to run, in order (``--seeds 100-109`` or a list); overrides ``trials``.
        methods: Methods (``dualgrasp.planning.plan.METHODS``).
        reasoner: ``rules``, ``openai`` or ``replay``.
        model, base_url, api_key_env: The ``openai`` reasoner's endpoint (the key itself is
            read from the environment, never stored; ``api_key_env`` None: ``OPENAI_API_KEY``,
            which a local server may do without).
        replay_from: ``replay``: a previous benchmark directory whose per-trial transcripts
            answer again.
        variant: Step-2 prompt variant (``roles`` or ``paper``).
        grounding: ``geometric`` or ``vlm``.
        execute: Also run each plan in the physics simulation and report grasp success.
        robot: The robot (``robot.json`` content, :func:`dualgrasp.robot.robot_document`) the world is
            simulated with and the plans are planned for; None: the built-in rig.
        sensor: The depth sensor model the cameras see through (a preset of
            :data:`dualgrasp.sim.sensor.SENSORS`; ``exact``: the renderer's depth).
        score: Tolerances of the metric.
        clutter: Distractors per scene (objects the task does not name, :mod:`dualgrasp.sim.layout`).
        split: How the proposals split touching objects (``ProposalConfig.split``: ``none`` or
            ``regions``, docs/fusion.md).
        frictions: With ``execute``: the friction scales every plan runs at (the same plan, in a
            world rebuilt per scale; :func:`dualgrasp.sim.execute.execute_plan`'s ``friction_scale``).
            1.0 is the headline and must be among them.
    """

    tasks: tuple[str, ...] = ()
    trials: int = 10
    seeds: tuple[int, ...] = ()
    methods: tuple[str, ...] = ()
    reasoner: str = "rules"
    model: str | None = None
    base_url: str | None = None
    api_key_env: str | None = None
    replay_from: str | None = None
    variant: str = "roles"
    grounding: str = "geometric"
    execute: bool = False
    robot: dict | None = None
    sensor: str = DEFAULT_SENSOR
    score: ScoreConfig = field(default_factory=ScoreConfig)
    clutter: int = 2
    split: str = "regions"
    frictions: tuple[float, ...] = (0.7, 1.0, 1.3)

    def robot_model(self):
        """The :class:`~dualgrasp.robot.Robot` of ``robot`` (validated)."""
        from dualgrasp.robot.description import DEFAULT_ROBOT, robot_from_dict

        return DEFAULT_ROBOT if self.robot is None else robot_from_dict(self.robot, path="bench robot")

    def resolved(self) -> BenchConfig:
        """With defaults filled in and every option checked (raises InputError)."""
        from dualgrasp.planning.plan import METHODS
        from dualgrasp.reasoning.factory import REASONERS
        from dualgrasp.sim.tasks import load_task, task_ids

        tasks = self.tasks or task_ids()
        for t in tasks:
            load_task(t)
        methods = self.methods or METHODS
        for m in methods:
            if m not in METHODS:
                raise InputError(f"unknown method {m!r}; methods: {', '.join(METHODS)}", field="--methods")
        if len(set(tasks)) != len(tasks) or len(set(methods)) != len(methods):
            raise InputError("a task or method is listed twice", field="--tasks/--methods")
        if not 1 <= self.trials <= 1000:
            raise InputError(f"expected 1 to 1000 trials per task, got {self.trials}", field="--trials")
        if len(set(self.seeds)) != len(self.seeds):
            raise InputError("a seed is listed twice", field="--seeds")
        if any(not 0 <= s < 2**32 for s in self.seeds):
            raise InputError("seeds must be integers from 0 to 2^32 - 1", field="--seeds")
        if self.reasoner not in REASONERS:
            raise InputError(f"unknown reasoner {self.reasoner!r}; reasoners: {', '.join(REASONERS)}",
                             field="--reasoner")
        if self.reasoner == "openai" and not self.model:
            raise InputError("the openai reasoner needs --model", field="--model")
        if self.reasoner == "replay" and not self.replay_from:
            raise InputError("the replay reasoner needs --transcripts DIR (a previous benchmark directory)",
                             field="--transcripts")
        if self.variant not in ("roles", "paper"):
            raise InputError(f"unknown prompt variant {self.variant!r}; variants: paper, roles",
                             field="--prompt-variant")
        if not 0 <= self.clutter <= MAX_CLUTTER:
            raise InputError(f"expected 0 to {MAX_CLUTTER} distractors, got {self.clutter}", field="--clutter")
        if self.grounding not in ("geometric", "vlm"):
            raise InputError(f"unknown grounding {self.grounding!r}; choose geometric or vlm", field="--grounding")
        from dualgrasp.geometry.proposals import SPLIT_METHODS

        if self.split not in SPLIT_METHODS:
            raise InputError(f"unknown split {self.split!r}; choose {' or '.join(SPLIT_METHODS)}", field="--split")
        frictions = tuple(float(f) for f in self.frictions)
        if self.execute and (1.0 not in frictions or any(not 0 < f <= 10 for f in frictions)
                             or len(set(frictions)) != len(frictions)):
            raise InputError(f"friction scales must be distinct, in (0, 10] and include 1.0, got {self.frictions}",
                             field="frictions")
        replay = None if self.replay_from is None else str(Path(self.replay_from).resolve())
        self.robot_model()  # raises on a bad description
        sensor_model(self.sensor)  # raises on an unknown name
        seeds = tuple(int(s) for s in self.seeds)
        return replace(self, tasks=tuple(tasks), methods=tuple(methods), replay_from=replay, seeds=seeds,
                       trials=len(seeds) if seeds else self.trials, frictions=frictions)

    def seed_list(self) -> list[int]:
        """The seeds each task runs: ``seeds``, or 0 .. ``trials`` - 1."""
        return list(self.seeds) if self.seeds else list(range(self.trials))

    def settings(self) -> dict:
        """The settings recorded in ``bench.json`` (what makes two runs comparable)."""
        from dualgrasp import __version__

        d = asdict(self)
        d["tasks"], d["methods"] = list(self.tasks), list(self.methods)
        if not self.seeds:
            del d["seeds"]  # a run without --seeds keeps the settings (and resumes) it had before
        else:
            d["seeds"] = list(self.seeds)
        if self.sensor == "exact":
            # Runs before the sensor model saw exact depth and recorded no sensor: they still resume.
            del d["sensor"]
        if self.split == "none":
            del d["split"]  # runs from before the option resume
        if self.execute:
            d["frictions"] = list(self.frictions)
        else:
            del d["frictions"]  # only executed runs depend on it
        d["version"] = __version__
        return d


def trial_keys(config: BenchConfig) -> list[TrialKey]:
    """Every trial of a (resolved) config, tasks in order, then seeds, then methods."""
    return [TrialKey(t, s, m) for t in config.tasks for s in config.seed_list() for m in config.methods]


@dataclass(frozen=True)
class BenchRun:
    """A finished (or resumed) run: ``records`` are the results.jsonl lines of this
    config's trials, in trial order; ``resumed`` of them were already on disk."""

    out: Path
    config: BenchConfig
    records: list[dict]
    resumed: int
    seconds: float


def read_results(path: str | Path, *, repair: bool = False) -> list[dict]:
    """The records of a ``results.jsonl``.

    A run killed while writing can leave a partial last line; with ``repair`` it is cut
    off (the trial is simply run again), otherwise it is ignored.

    Raises:
        OutputError: a line other than the last is not a record.
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline, else a partly written line
    records, good_end = [], 0
    for i, line in enumerate(lines):
        if line.strip():
            try:
                rec = json.loads(line)
                if not isinstance(rec, dict) or not {"task", "seed", "method", "success"} <= rec.keys():
                    raise ValueError("not a trial record")
            except ValueError as exc:
                raise OutputError(f"{path}: line {i + 1} is not a trial record ({exc}); "
                                  "pass --force to start the benchmark again") from exc
            records.append(rec)
        good_end += len(line) + 1
    if tail:
        log.warning("%s: dropping a partly written last line (its trial runs again)", path)
        if repair:
            with open(path, "r+b") as f:
                f.truncate(good_end)
    return records


def _append_line(path: Path, record: dict) -> None:
    # One write() on an O_APPEND descriptor: lines of parallel workers never interleave,
    # and a kill leaves at most one partial last line (which read_results drops).
    line = (json.dumps(record, ensure_ascii=False) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def _settings_document(config: BenchConfig) -> dict:
    return {"schema": BENCH_SCHEMA, "settings": config.settings()}


def check_bench_dir(out: str | Path, config: BenchConfig, *, force: bool = False) -> None:
    """Refuse ``out`` if it is not ours, or holds a run with other settings (without ``force``).

    ``config`` must be resolved (:meth:`BenchConfig.resolved`).

    Raises:
        OutputError: what is in the way, and what to do about it.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if not (out.is_dir() and any(out.iterdir())):
        return
    if not (out / MARKER).exists():
        raise OutputError(f"{out}: directory exists, is not empty and was not written by dualgrasp; "
                          "choose another --out")
    if force:
        return
    try:
        previous = json.loads((out / SETTINGS).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise OutputError(f"{out}: not a benchmark directory ({SETTINGS} unreadable); pass --force to "
                          "replace it") from exc
    settings = _settings_document(config)
    if previous != settings:
        old, new = previous.get("settings", {}), settings["settings"]
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise OutputError(f"{out}: holds a benchmark run with other settings (differs in: "
                          f"{', '.join(diff) or 'schema'}); pass --force to start again, or choose "
                          "another --out")


def _prepare_out(out: Path, config: BenchConfig, force: bool) -> None:
    check_bench_dir(out, config, force=force)
    if force and out.is_dir():
        import shutil

        for child in out.iterdir():
            if child.is_dir():
                shutil.rmtree(child)
            else:
                child.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / MARKER).write_text(json.dumps({"kind": "bench"}) + "\n")
        write_json(out / SETTINGS, _settings_document(config))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the benchmark directory ({exc.strerror})") from exc


def _make_reasoner(config: BenchConfig, out: Path, key: TrialKey):
    from dualgrasp.reasoning.factory import make_reasoner

    transcript = None
    if config.reasoner == "replay":
        transcript = key.directory(config.replay_from) / "transcript.jsonl"
        if not transcript.exists():
            raise InputError("no transcript for this trial in the replayed benchmark", path=transcript)
    return make_reasoner(config.reasoner, model=config.model, base_url=config.base_url,
                         api_key_env=config.api_key_env, transcript=transcript)


def _run_scene(task_id: str, seed: int, methods: list[str], config: BenchConfig, out: Path, *,
               append: bool = True) -> list[dict]:
    """Simulate (task, seed), prepare once, and run and record the given methods (each trial's
    files, then, with ``append``, its line in ``out/results.jsonl``)."""
    from dualgrasp.planning.document import plan_document
    from dualgrasp.plan_directory import write_plan
    from dualgrasp.planning.plan import PlanConfig, plan_task, prepare
    from dualgrasp.reasoning.base import ReasonerError
    from dualgrasp.reasoning.replay import write_transcript
    from dualgrasp.sim.truth import parse_truth
    from dualgrasp.evaluation.segmentation import match_proposals
    from dualgrasp.geometry.proposals import ProposalConfig
    from dualgrasp.perception import PerceptionConfig
    from dualgrasp.sim.world import CameraRig, WorldConfig, save_simulated, simulate

    scene_dir = scene_directory(out, task_id, seed)
    scene_dir.mkdir(parents=True, exist_ok=True)
    robot = config.robot_model()
    t = time.perf_counter()
    world = WorldConfig(robot=robot, clutter=config.clutter, rig=CameraRig(sensor=sensor_model(config.sensor)))
    scene = simulate(task_id, seed, world)
    t_sim = time.perf_counter() - t
    write_json(scene_dir / "truth.json", scene.truth)
    truth = parse_truth(scene.truth)
    # The simulated cameras' calibration is exact: the cross-view measure would only cost time.
    base = PlanConfig(variant=config.variant, grounding=config.grounding, perception=PerceptionConfig(
        measure=False, proposals=ProposalConfig(split=config.split)))
    t = time.perf_counter()
    prepared = prepare(scene.observation, config=base, rng=np.random.default_rng(seed))
    t_prepare = time.perf_counter() - t
    # How pure the proposals are, beside the plans' alignment (the same for every method).
    proposals = {name: {**m.to_json(), "target": truth.object(name).target}
                 for name, m in match_proposals(truth, prepared.perception.proposals.objects).items()}
    records = []
    for method in methods:
        key = TrialKey(task_id, seed, method)
        trial_dir = key.directory(out)
        record = {"task": task_id, "seed": seed, "method": method, "group": scene.task.group,
                  "reasoner": config.reasoner, "success": False,
                  "criteria": {"arms": False, "hands": False, "regions": False}, "cause": None, "reasons": [],
                  "allocation": {}, "mode": None, "outcome": None, "warnings": [], "execution": None, "error": None,
                  "proposals": proposals}
        t = time.perf_counter()
        reasoner = None
        try:
            reasoner = _make_reasoner(config, out, key)
            plan = plan_task(None, scene.task.sentence, reasoner=reasoner, robot=robot,
                             config=replace(base, method=method), rng=np.random.default_rng(seed), prepared=prepared)
        except (DualgraspError, ReasonerError) as exc:
            plan = None
            record["error"] = str(exc)
            record["cause"] = "error.reasoner" if isinstance(exc, ReasonerError) else "error.input"
            record["reasons"] = [str(exc)]
        except Exception as exc:  # noqa: BLE001 - a bug in one trial is recorded, not fatal to the run
            log.exception("%s seed %d %s: internal error", task_id, seed, method)
            plan = None
            record["error"] = f"{type(exc).__name__}: {exc}"
            record["cause"] = "error.internal"
            record["reasons"] = [record["error"]]
        t_plan = time.perf_counter() - t
        trial_dir.mkdir(exist_ok=True)
        if reasoner is not None:
            write_transcript(reasoner.transcript, trial_dir / "transcript.jsonl")
        execution_s = None
        if plan is not None:
            doc = plan_document(plan)
            score = score_plan(truth, doc, config.score)
            record.update(success=score.success, criteria=score.criteria, cause=score.cause, reasons=score.reasons,
                          causes=score.causes, allocation=doc["allocation"], mode=doc["mode"],
                          outcome=doc["outcome"], warnings=doc["warnings"], matches=score.matches,
                          grasps=score.to_json()["grasps"])
            write_json(trial_dir / "plan.json", doc)
            if not score.success:
                # Failed trials keep what the report needs: the whole plan directory and the scene.
                from dualgrasp.report.plan_report import PLOTLY_FILE, write_plan_report

                # Fewer cloud points than a standalone plan: a full run keeps hundreds of these.
                write_plan(plan, trial_dir / "plan", transcript=reasoner.transcript.entries, force=True,
                           report=False, cloud_points=TRIAL_CLOUD_POINTS)
                # The page loads one shared plotly.js (bench dir), not 4.5 MB of it per trial.
                write_plan_report(trial_dir / "plan", embed_plotly=False, plotly_js=out / PLOTLY_FILE)
                if not (scene_dir / "scene").exists():
                    save_simulated(scene, scene_dir / "scene", force=True)
            if config.execute:
                t = time.perf_counter()
                record.update(_execution_fields(task_id, seed, doc, world, config.frictions, aligned=score.success))
                execution_s = time.perf_counter() - t
        elif config.execute:
            record.update(_execution_fields(task_id, seed, None, world, config.frictions, aligned=False))
        record["timings_s"] = {"simulate": round(t_sim, 4), "prepare": round(t_prepare, 4),
                               "plan": round(t_plan, 4)}
        if plan is not None and "sampling" in plan.timings_s:
            # Of the plan's time, the grasp generation inside the chosen cells (the rest is the planner's).
            record["timings_s"]["plan_sampling"] = round(plan.timings_s["sampling"], 4)
        if execution_s is not None:
            record["timings_s"]["execute"] = round(execution_s, 4)
        if append:
            _append_line(out / RESULTS, record)
        records.append(record)
    return records


def _execution_fields(task_id: str, seed: int, doc: dict | None, world, frictions: tuple[float, ...], *,
                      aligned: bool) -> dict:
    """A trial's physics fields: ``aligned``, ``lifted``, ``task_success`` (aligned and lifted, at
    friction 1) and ``execution`` (the arms at friction 1, and per friction scale the same plan run
    again, ``execution["friction"]``). ``doc`` None (no plan): nothing lifted, cause ``no_plan``."""
    from dualgrasp.evaluation.table import friction_key
    from dualgrasp.sim.execute import classify_trial, execute_plan

    runs = {}
    for scale in frictions:
        outcome = {} if doc is None else execute_plan(task_id, seed, doc, config=world, friction_scale=scale)
        lifted = bool(outcome) and all(o.lifted for o in outcome.values())
        runs[friction_key(scale)] = {"lifted": lifted, "task_success": aligned and lifted,
                                     "cause": "no_plan" if doc is None else classify_trial(outcome),
                                     "arms": {h: asdict(o) for h, o in outcome.items()}}
    nominal = runs[friction_key(1.0)]  # resolved() keeps 1.0 among the frictions
    # "success" (= lifted) is the key records had before task success; tables of old runs read it.
    execution = {"success": nominal["lifted"], "cause": nominal["cause"], "arms": nominal["arms"],
                 "friction": {k: {x: v for x, v in r.items() if x != "arms" or k != friction_key(1.0)}
                              for k, r in runs.items()}}
    return {"aligned": aligned, "lifted": nominal["lifted"], "task_success": nominal["task_success"],
            "execution": execution}


def check_backend(backend: str, *, workers: int, address: str | None) -> None:
    """Refuse a backend, worker count or address :func:`run_bench` cannot use (before anything is
    written): an unknown backend, ``address`` without ``ray``, ``ray`` not installed, a cluster
    address that is malformed or where nothing listens.

    Raises:
        InputError: what is wrong (for ``ray`` missing: the extra to install).
    """
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; backends: {', '.join(BACKENDS)}", field="--backend")
    most = MAX_RAY_WORKERS if backend == "ray" else MAX_WORKERS
    if not 1 <= workers <= most:
        raise InputError(f"expected 1 to {most} workers with the {backend} backend, got {workers}", field="--workers")
    if address is not None and backend != "ray":
        raise InputError("the address of a Ray cluster needs --backend ray", field="--address")
    if backend == "ray":
        from dualgrasp.evaluation.ray_backend import check_address, import_ray

        import_ray()
        check_address(address)


def run_bench(config: BenchConfig, out: str | Path, *, workers: int = 1, backend: str = "process",
              address: str | None = None, force: bool = False,
              progress: Callable[[dict, int, int], None] | None = None) -> BenchRun:
    """Run (or resume) the benchmark into ``out`` and write its tables.

    Args:
        config: What to run (resolved here).
        out: The benchmark directory (created; resumed if it holds a run with the same settings).
        workers: Scenes run at the same time: worker processes, or concurrent Ray tasks.
        backend: Where scenes run: ``process`` (worker processes on this machine) or ``ray``
            (Ray tasks, :mod:`dualgrasp.evaluation.ray_backend`; needs ``dualgrasp[ray]``). The
            backend is not a setting: the results are the same, and a run started with one
            resumes with the other.
        address: ``ray``: the cluster (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``); None starts
            a local Ray instance for the run and shuts it down after.
        force: Replace a run with other settings (or start a finished one again).
        progress: Called with ``(record, done, total)`` after every trial (resumed ones too).

    Raises:
        InputError: a bad option, ray missing or unreachable. OutputError: ``out`` holds something else.
    """
    from dualgrasp.evaluation.table import write_tables

    config = config.resolved()
    check_backend(backend, workers=workers, address=address)
    out = Path(out)
    _prepare_out(out, config, force)
    keys = trial_keys(config)
    wanted = {(k.task, k.seed, k.method) for k in keys}
    done: dict[tuple, dict] = {}
    for rec in read_results(out / RESULTS, repair=True):
        k = (rec["task"], rec["seed"], rec["method"])
        if k in wanted:
            done[k] = rec
    resumed = len(done)
    total = len(keys)
    count = 0
    for k in keys:
        rec = done.get((k.task, k.seed, k.method))
        if rec is not None:
            count += 1
            if progress:
                progress(rec, count, total)
    todo: dict[tuple[str, int], list[str]] = {}
    for k in keys:
        if (k.task, k.seed, k.method) not in done:
            todo.setdefault((k.task, k.seed), []).append(k.method)
    if resumed:
        log.info("%s: %d of %d trials already done; running the other %d", out, resumed, total, total - resumed)
    t0 = time.perf_counter()

    def finished(records: Iterable[dict]) -> None:
        nonlocal count
        for rec in records:
            done[(rec["task"], rec["seed"], rec["method"])] = rec
            count += 1
            if progress:
                progress(rec, count, total)

    if backend == "ray":
        if todo:
            from dualgrasp.evaluation.ray_backend import run_scenes

            def recorded(records: list[dict]) -> None:
                # The task wrote its files on its node; the driver records the lines, files first.
                for rec in records:
                    _append_line(out / RESULTS, rec)
                finished(records)

            run_scenes(todo, config, out, workers=workers, address=address, run_scene=_run_scene, finished=recorded)
    elif workers == 1 or len(todo) <= 1:
        for (task_id, seed), methods in todo.items():
            finished(_run_scene(task_id, seed, methods, config, out))
    else:
        # spawn: workers start clean (no inherited pybullet or thread state).
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_run_scene, t, s, m, config, out) for (t, s), m in todo.items()]
            try:
                for fut in as_completed(futures):
                    finished(fut.result())
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    records = [done[(k.task, k.seed, k.method)] for k in keys]
    run = BenchRun(out=out, config=config, records=records, resumed=resumed, seconds=time.perf_counter() - t0)
    write_tables(run)
    from dualgrasp.report.bench_report import write_bench_report

    write_bench_report(out)
    return run
