"""The benchmark's Ray backend (`bench --backend ray`): the same records, files and resume as the
process backend, on a real local Ray instance started here; Ctrl-C, a key that reaches the
endpoint and no log, and the errors (ray missing, an unreachable cluster, other code on a worker)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("pybullet")
ray = pytest.importorskip("ray")

from chat_server import chat_server  # noqa: E402,F401 - the fixture
from cli_helpers import assert_input_error, call, run  # noqa: E402
from dualgrasp.errors import InputError  # noqa: E402
from dualgrasp.evaluation import ray_backend  # noqa: E402
from dualgrasp.evaluation.bench import BenchConfig, read_results, run_bench  # noqa: E402
from test_bench import table_without_run, verdicts  # noqa: E402
from test_secrets import KEY_ENV, leaks, make_key, vlm_handler  # noqa: E402

#: Two scenes (one fails a method: a plan directory and a scene are kept), exact depth, no distractors.
# geometry-only gives the bottle one arm (it is narrower than 0.25 m), where opening it takes two: a
# failed trial by the method's rule, whose files the backends must keep alike.
CONFIG = BenchConfig(tasks=("open_bottle",), seeds=(0, 1), methods=("geometry-only", "ours"), sensor="exact",
                     clutter=0)
#: A four-scene CLI sweep (one method) for the subprocess tests.
CLI = ["bench", "--tasks", "pour,tray", "--trials", "2", "--methods", "geometry-only", "--sensor", "exact",
       "--clutter", "0"]


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance for this module (run_bench uses a connection it finds)."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def both(local_ray, tmp_path_factory):
    """CONFIG run once with each backend: (process dir, process run, ray dir, ray run)."""
    root = tmp_path_factory.mktemp("backends")
    process = run_bench(CONFIG, root / "process", workers=2)
    on_ray = run_bench(CONFIG, root / "ray", workers=2, backend="ray")
    return root / "process", process, root / "ray", on_ray


def files(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())


def test_ray_gives_the_records_and_files_of_the_process_backend(both):
    p_dir, p_run, r_dir, r_run = both
    assert len(r_run.records) == 4 and r_run.resumed == 0
    assert verdicts(r_run.records) == verdicts(p_run.records)
    key = lambda r: (r["task"], r["seed"], r["method"])  # noqa: E731
    assert sorted(verdicts(read_results(r_dir / "results.jsonl")), key=key) == \
        sorted(verdicts(read_results(p_dir / "results.jsonl")), key=key)
    for a, b in zip(p_run.records, r_run.records):
        assert {k: v for k, v in a.items() if k != "timings_s"} == {k: v for k, v in b.items() if k != "timings_s"}
    assert not all(r["success"] for r in r_run.records), "CONFIG should keep a failed trial's files"
    assert files(r_dir) == files(p_dir)  # plan directories, scenes, reports, plotly.js, no staging left
    assert table_without_run(r_dir) == table_without_run(p_dir)
    assert (r_dir / "bench.json").read_bytes() == (p_dir / "bench.json").read_bytes()  # the backend is no setting


def _cut(src: Path, dst: Path, lines: int) -> bytes:
    """A copy of the run ``src`` as if killed after ``lines`` trials; returns the kept lines."""
    shutil.copytree(src, dst)
    for name in ("table.md", "table.png", "report.html"):
        (dst / name).unlink()
    results = dst / "results.jsonl"
    kept = b"".join(results.read_bytes().splitlines(keepends=True)[:lines])
    results.write_bytes(kept)
    return kept


@pytest.mark.parametrize("first, then", [("ray", "process"), ("process", "ray")])
def test_a_run_resumes_with_the_other_backend(both, tmp_path, first, then):
    p_dir, p_run, r_dir, _ = both
    done = 1 if first == "ray" else 3  # a scene half done / one scene done and one half
    out = tmp_path / "resumed"
    kept = _cut(r_dir if first == "ray" else p_dir, out, done)
    seen = []
    again = run_bench(CONFIG, out, workers=2, backend=then, progress=lambda rec, n, total: seen.append(n))
    assert again.resumed == done and seen == [1, 2, 3, 4]
    assert verdicts(again.records) == verdicts(p_run.records)
    data = (out / "results.jsonl").read_bytes()
    assert data.startswith(kept) and len(read_results(out / "results.jsonl")) == 4  # nothing done twice
    assert files(out) == files(p_dir)


def test_the_cli_runs_on_ray_and_a_finished_run_needs_no_ray(both, capsys):
    _, _, r_dir, _ = both
    args = ["bench", "--tasks", "open_bottle", "--seeds", "0,1", "--methods", "geometry-only,ours", "--sensor", "exact",
            "--clutter", "0", "--backend", "ray", "--out", r_dir]
    before = (r_dir / "results.jsonl").read_bytes()
    code, out, err = run(capsys, args)
    assert code == 0, err
    assert "4 trials (4 resumed)" in out
    assert (r_dir / "results.jsonl").read_bytes() == before


def test_an_error_in_a_task_reaches_the_driver(local_ray, tmp_path, monkeypatch):
    # A trial's own error is recorded as with the process backend (no transcript to replay) ...
    config = BenchConfig(tasks=("tray",), seeds=(0,), methods=("geometry-only",), sensor="exact", clutter=0,
                         reasoner="replay", replay_from=str(tmp_path / "nothing"))
    process = run_bench(config, tmp_path / "p")
    on_ray = run_bench(config, tmp_path / "r", backend="ray")
    assert [r["cause"] for r in on_ray.records] == ["error.input"]
    assert verdicts(on_ray.records) == verdicts(process.records)
    assert [r["error"] for r in on_ray.records] == [r["error"] for r in process.records]
    # ... and what a task raises is raised in the driver, as the process backend does: here the
    # check that the workers run the driver's code (the driver pretends to run other code).
    monkeypatch.setattr(ray_backend, "code_digest", lambda: "0" * 64)
    with pytest.raises(InputError, match="runs other dualgrasp code than the driver"):
        run_bench(CONFIG, tmp_path / "other", backend="ray")
    assert read_results(tmp_path / "other" / "results.jsonl") == []


def test_ray_not_installed_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as where it is not installed
    with pytest.raises(InputError, match=r"pip install 'dualgrasp\[ray\]'"):
        run_bench(CONFIG, tmp_path / "a", backend="ray")
    assert not (tmp_path / "a").exists()
    code, out, err = run(capsys, ["bench", "--tasks", "tray", "--trials", "1", "--backend", "ray",
                                  "--out", tmp_path / "b"])
    assert_input_error(code, out, err, "--backend", "pip install 'dualgrasp[ray]'")
    assert not (tmp_path / "b").exists()
    for argv, names in ((["--backend", "dask"], ("--backend", "unknown backend 'dask'")),
                        (["--address", "auto"], ("--address", "--backend ray")),
                        (["--workers", "65"], ("--workers", "1 to 64"))):
        code, out, err = run(capsys, ["bench", "--tasks", "tray", "--trials", "1", *argv, "--out", tmp_path / "c"])
        assert_input_error(code, out, err, *names)
    assert not (tmp_path / "c").exists()


def _subprocess_env(ray_tmp: str, **extra: str) -> dict[str, str]:
    # RAY_TMPDIR: the instance's session files (logs, sockets) in a directory of this test.
    return {**os.environ, "RAY_TMPDIR": ray_tmp, "COLUMNS": "200", **extra}


@pytest.fixture
def ray_tmp():
    # Short: Ray's Unix sockets live under it (at most 107 bytes to a socket's path).
    path = tempfile.mkdtemp(prefix="dgray-")
    yield path
    shutil.rmtree(path, ignore_errors=True)


def _ray_processes(ray_tmp: str) -> list[str]:
    ps = subprocess.run(["ps", "-ww", "-eo", "pid,args"], capture_output=True, text=True, check=True).stdout
    return [line for line in ps.splitlines() if ray_tmp in line]


def test_an_unreachable_cluster_is_one_line_and_quick(tmp_path, ray_tmp):
    t = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "dualgrasp.cli", *CLI, "--backend", "ray", "--address",
                           "127.0.0.1:1", "--out", str(tmp_path / "a")], env=_subprocess_env(ray_tmp),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error:") and proc.stderr.count("\n") == 1, proc.stderr
    assert "cannot reach a Ray cluster at 127.0.0.1:1" in proc.stderr and "Traceback" not in proc.stderr
    assert time.monotonic() - t < 30
    assert not (tmp_path / "a").exists()  # refused before anything is written
    with pytest.raises(InputError, match="expected 'auto', HOST:PORT or ray://HOST:PORT"):
        run_bench(CONFIG, tmp_path / "b", backend="ray", address="nonsense")
    assert not (tmp_path / "b").exists()


def test_ctrl_c_stops_the_tasks_and_the_local_instance(tmp_path, ray_tmp):
    out = tmp_path / "run"
    # As a shell starts a foreground command: SIGINT delivered and handled by default. A child
    # inherits an ignored or blocked SIGINT, and something earlier in a full test session can leave
    # the test process so (the run then finished untouched by the signal: exit 0, no output).
    here = (signal.getsignal(signal.SIGINT), signal.pthread_sigmask(signal.SIG_BLOCK, []))

    def deliverable_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    proc = subprocess.Popen([sys.executable, "-m", "dualgrasp.cli", *CLI, "--workers", "1", "--backend", "ray",
                             "--out", str(out)], env=_subprocess_env(ray_tmp), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, preexec_fn=deliverable_sigint)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None and not read_results(out / "results.jsonl"):
            time.sleep(0.1)
        assert proc.poll() is None, ("the run ended before it could be interrupted", proc.communicate()[1])
        assert _ray_processes(ray_tmp), "no Ray instance under RAY_TMPDIR"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and b"Traceback" not in err, (err, "SIGINT in the test process:", here)
    deadline = time.monotonic() + 20
    while _ray_processes(ray_tmp) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _ray_processes(ray_tmp) == [], "Ray processes left after Ctrl-C"
    partial = read_results(out / "results.jsonl")
    assert 1 <= len(partial) < 4 and not (out / "table.md").exists(), (partial, err)
    # The rest with the process backend; the trials done on Ray are kept.
    assert call([*CLI, "--workers", "1", "--out", out]) == 0
    records = read_results(out / "results.jsonl")
    assert len(records) == 4 and records[: len(partial)] == partial


def test_the_key_reaches_the_endpoint_through_ray_and_no_file_or_log(tmp_path, ray_tmp, chat_server):
    key = make_key()
    chat_server.handler = vlm_handler(key)
    out, logs = tmp_path / "bench", tmp_path / "logs"
    logs.mkdir()
    args = [sys.executable, "-m", "dualgrasp.cli", "-vv", "bench", "--backend", "ray", "--reasoner", "openai",
            "--model", "m", "--base-url", chat_server.base_url, "--api-key-env", KEY_ENV, "--tasks", "open_bottle",
            "--seeds", "1", "--methods", "ours", "--workers", "1", "--out", str(out)]
    with open(logs / "stdout", "wb") as so, open(logs / "stderr", "wb") as se:
        proc = subprocess.run(args, env=_subprocess_env(ray_tmp, **{KEY_ENV: key}), stdout=so, stderr=se,
                              timeout=300)
    assert proc.returncode == 0, (logs / "stderr").read_text()
    assert chat_server.requests, "the tasks never asked the server"
    assert all(r.headers.get("authorization") == f"Bearer {key}" for r in chat_server.requests)
    assert leaks(tmp_path, key) == []
    assert leaks(Path(ray_tmp), key) == []  # Ray's session: its logs, the workers' output, the GCS's files
    assert _ray_processes(ray_tmp) == []  # the local instance is shut down at the end
