"""The benchmark's Ray backend: scenes as Ray tasks, on a local instance or a cluster.

The unit of work is the process backend's: one scene (simulate, prepare, every method still to
run), a pure function of (task, seed, methods, settings). A task runs it into a temporary
directory on whichever node it lands on and returns the records with that scene's trial files
packed as a tar; the driver (:func:`run_scenes`) unpacks them into the benchmark directory and
then the benchmark appends the records to ``results.jsonl``, so the directory is written only on the driver's
machine (a cluster needs no shared file system), in the same order as the process backend
writes it: a trial's files, then its line. Resuming and the settings in ``bench.json`` do not
depend on the backend: a run started with one resumes with the other.

``ray`` is an optional dependency (``pip install 'dualgrasp[ray]'``), imported only here and
only when the backend is used. Every node must run the same dualgrasp code as the driver (each
task checks and fails with a clear error otherwise). The VLM key, when the ``openai`` reasoner
has one in the driver's environment, reaches the tasks through the runtime environment's
``env_vars``; it is never logged.
"""

from __future__ import annotations

import functools
import hashlib
import io
import logging
import os
import shutil
import socket
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from dualgrasp.errors import DualgraspError, InputError
from dualgrasp.io.trials import TRIALS

__all__ = ["RAY_MISSING", "check_address", "import_ray", "run_scenes"]

log = logging.getLogger(__name__)

RAY_MISSING = "the ray backend needs the ray package: pip install 'dualgrasp[ray]'"
#: Seconds to wait for a cluster's address to accept a connection before calling it unreachable
#: (Ray itself waits minutes for a GCS that is not there).
CONNECT_TIMEOUT_S = 5.0


def import_ray():
    """The ``ray`` module, or an InputError naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise InputError(RAY_MISSING, field="--backend") from None
    return ray


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """A digest of this dualgrasp's code (its .py and .json files): what makes two processes
    compute the same results, whatever their version string says."""
    import dualgrasp

    root = Path(dualgrasp.__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".json") and "__pycache__" not in p.parts):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def _scene_task(run_scene: Callable, task_id: str, seed: int, methods: list[str], config, digest: str) -> dict:
    """Runs on a Ray worker: one scene into a temporary directory; its records and files."""
    import dualgrasp
    from dualgrasp.io.trials import scene_directory

    if code_digest() != digest:
        raise InputError(f"the Ray worker on {socket.gethostname()} runs other dualgrasp code than the driver "
                         f"(dualgrasp {dualgrasp.__version__} at {Path(dualgrasp.__file__).parent}); install the "
                         "same dualgrasp on every node", field="--backend ray")
    with tempfile.TemporaryDirectory(prefix="dualgrasp-ray-") as stage:
        records = run_scene(task_id, seed, methods, config, Path(stage), append=False)
        buf = io.BytesIO()
        scene_dir = scene_directory(stage, task_id, seed)
        with tarfile.open(fileobj=buf, mode="w") as tar:
            tar.add(scene_dir, arcname=scene_dir.relative_to(stage).as_posix())
    return {"records": records, "files": buf.getvalue()}


def _unpack(data: bytes, out: Path, methods: list[str]) -> bool:
    """Move a task's trial files into ``out`` as the process backend leaves them.

    Each file is renamed into place (a kill leaves no half-written file); a method's directory
    replaces the one of an earlier, unrecorded attempt; the scene is kept if one is already there
    (trials recorded earlier link to it). Returns whether a trial's plan report came with it.
    """
    with tempfile.TemporaryDirectory(dir=out, prefix=".incoming-") as tmp:
        tmp_path = Path(tmp)
        with tarfile.open(fileobj=io.BytesIO(data)) as tar:
            if hasattr(tarfile, "data_filter"):
                tar.extractall(tmp_path, filter="data")
            else:  # pragma: no cover - Python < 3.10.12 / 3.11.4: the names are still checked
                for member in tar.getmembers():
                    if member.name.startswith("/") or ".." in Path(member.name).parts or not (
                            member.isfile() or member.isdir()):
                        raise DualgraspError(f"a Ray task returned an unsafe file name {member.name!r}")
                tar.extractall(tmp_path)  # noqa: S202 - checked above
        reports = any(tmp_path.glob(f"{TRIALS}/*/*/plan/report.html"))
        for scene in (tmp_path / TRIALS).iterdir():
            target = out / TRIALS / scene.name
            target.mkdir(parents=True, exist_ok=True)
            for item in sorted(scene.iterdir()):
                dest = target / item.name
                if item.is_file():
                    os.replace(item, dest)
                elif item.name == "scene":
                    if not dest.exists():
                        os.replace(item, dest)
                elif item.name in methods:
                    if dest.exists():
                        old = tmp_path / f".old-{item.name}"
                        os.replace(dest, old)
                        os.replace(item, dest)
                        shutil.rmtree(old)
                    else:
                        os.replace(item, dest)
    return reports


def check_address(address: str | None) -> None:
    """A one-line InputError when ``address`` is malformed, or is ``host:port`` (or
    ``ray://host:port``) where nothing takes a connection (None and ``auto`` pass)."""
    if address is None or address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise InputError(f"expected 'auto', HOST:PORT or ray://HOST:PORT, got {address!r}", field="--address")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise InputError(f"cannot reach a Ray cluster at {address} ({exc.strerror or exc}); start one with "
                         "`ray start --head`, or check the address", field="--address") from None


def _connect(ray, address: str | None, workers: int, env_vars: dict[str, str]) -> bool:
    """Connect (or start a local instance); True when this call started Ray (and must shut it down)."""
    if ray.is_initialized():
        # The caller's connection (the Python API): theirs to configure and to shut down.
        if address is not None:
            log.warning("ray is already initialized in this process; --address %s is not used", address)
        return False
    quiet = logging.INFO if logging.getLogger("dualgrasp").isEnabledFor(logging.INFO) else logging.WARNING
    if address is None:
        import dualgrasp

        # The workers of a local instance import the driver's dualgrasp, wherever it comes from.
        src = str(Path(dualgrasp.__file__).resolve().parent.parent)
        path = os.pathsep.join([src, *([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])])
        ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level=quiet,
                 runtime_env={"env_vars": {**env_vars, "PYTHONPATH": path}})
        log.info("ray: started a local instance with %d CPUs", workers)
        return True
    check_address(address)
    try:
        ray.init(address=address, logging_level=quiet, runtime_env={"env_vars": env_vars} if env_vars else None)
    except (ConnectionError, ValueError, TimeoutError) as exc:
        text = " ".join(str(exc).split())
        if "ray[client]" in text:
            text = "ray:// addresses need Ray Client: pip install 'ray[client]'"
        raise InputError(f"cannot connect to the Ray cluster at {address}: {text}", field="--address") from None
    resources = ray.cluster_resources()
    log.info("ray: connected to %s (%d nodes, %g CPUs)", address, len(ray.nodes()), resources.get("CPU", 0))
    return True


def run_scenes(todo: dict[tuple[str, int], list[str]], config, out: Path, *, workers: int, address: str | None,
               run_scene: Callable[..., list[dict]], finished: Callable[[list[dict]], None]) -> None:
    """Run the scenes of ``todo`` as Ray tasks, at most ``workers`` at a time.

    Args:
        todo: (task, seed) -> the methods still to run, in trial order.
        config: The resolved :class:`~dualgrasp.evaluation.bench.BenchConfig`.
        out: The benchmark directory (prepared).
        workers: Concurrent tasks (one CPU each). A local instance started here gets this many CPUs.
        address: None: start a local instance (and shut it down at the end); ``auto``, ``HOST:PORT``
            or ``ray://HOST:PORT``: connect to that cluster. A process where Ray is already
            initialized uses its connection.
        run_scene: What a task runs: ``run_scene(task, seed, methods, config, directory, append=False)``
            writes the scene's trial files into ``directory`` and returns their records
            (:func:`dualgrasp.evaluation.bench._run_scene`, passed in by the benchmark, which
            this module does not import).
        finished: Called with a scene's records once its files are in ``out`` (it records them).

    Raises:
        InputError: ray is not installed, the cluster is unreachable, or its workers run other code.
        Whatever a task raised (as the process backend does), re-raised in the driver.
    """
    from dualgrasp.report.plan_report import PLOTLY_FILE, ensure_plotly_js

    ray = import_ray()
    env_vars = {}
    if config.reasoner == "openai":
        name = config.api_key_env or "OPENAI_API_KEY"
        if os.environ.get(name):
            env_vars[name] = os.environ[name]  # never logged: only the name is
            log.debug("ray: forwarding %s to the tasks", name)
    started = _connect(ray, address, workers, env_vars)
    try:
        from ray.exceptions import RayTaskError

        remote = ray.remote(num_cpus=1)(_scene_task)
        if not started and env_vars:
            remote = remote.options(runtime_env={"env_vars": env_vars})
        digest = code_digest()
        queue = list(todo.items())
        pending: dict = {}
        t0 = time.perf_counter()
        try:
            while queue or pending:
                while queue and len(pending) < workers:
                    (task_id, seed), methods = queue.pop(0)
                    ref = remote.remote(run_scene, task_id, seed, methods, config, digest)
                    pending[ref] = (task_id, seed, methods)
                ready, _ = ray.wait(list(pending), num_returns=1)
                task_id, seed, methods = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from None
                    raise
                if _unpack(result["files"], out, methods):
                    ensure_plotly_js(out / PLOTLY_FILE)
                finished(result["records"])
        except BaseException:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - a task that already ended cannot be cancelled
                    pass
            raise
        log.info("ray: %d scenes in %.1f s", len(todo), time.perf_counter() - t0)
    except ray.exceptions.RayError as exc:
        # A worker or node lost (not the task's own error): the trials done so far are on disk.
        raise DualgraspError(f"ray: {' '.join(str(exc).split())[:300]} (rerun with the same --out to "
                             "resume)") from None
    finally:
        if started:
            ray.shutdown()
