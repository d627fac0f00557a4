"""Helpers shared by the benchmark scripts in this folder (not a benchmark itself).

Machine facts, versions, git state, the reproduce line and the header of a report; median/IQR
summaries; /proc memory fields; the peak RSS of a ``--child`` run of a script; options, start-up
and JSON output.

Only the standard library is imported here at module level (numpy on first use): the scripts
measure child processes whose ``ru_maxrss`` on Linux also counts the parent's resident set at
spawn, so importing this module must not make the parent grow.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import resource
import shlex
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Sequence

REPO = Path(__file__).resolve().parent.parent

#: Thread-count environment variables a report records when they are set.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


# --------------------------------------------------------------------------------------------
# Machine, versions, git, reproduce line
# --------------------------------------------------------------------------------------------


def cpu_model(unknown: str | None = None) -> str:
    """The ``model name`` of /proc/cpuinfo; else ``platform.processor()``, else ``unknown``
    (``platform.machine()`` when ``unknown`` is None)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or (platform.machine() if unknown is None else unknown)


def machine_info(versions: dict[str, Any]) -> dict[str, Any]:
    """The machine facts of a report: CPU, cores, platform and Python, then ``versions``
    (package versions and the like, e.g. ``git``, in report order), then the thread
    environment and the load average now."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = None
    return {
        "cpu": cpu_model(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        **versions,
        "thread_env": {k: os.environ[k] for k in THREAD_ENV if k in os.environ},
        "load_average_at_start": list(os.getloadavg()),
    }


def dist_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None."""
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def module_version(module: ModuleType) -> str | None:
    """``module.__version__``, else the installed version of the distribution of that name."""
    return getattr(module, "__version__", None) or dist_version(module.__name__)


def git_state(untracked: bool = False) -> str | None:
    """Short HEAD commit, plus `` + uncommitted changes`` when the working tree differs from it
    (the benchmark measures the tree); ``untracked``: untracked files count as changes. None
    without git."""
    status = ["git", "status", "--porcelain"] + ([] if untracked else ["--untracked-files=no"])
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(status, cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + (" + uncommitted changes" if dirty else "")


def reproduce_command(script: str | Path, argv: Sequence[str]) -> str:
    """A shell line that runs ``script`` (a file in this repository, e.g. ``__file__``) with
    ``argv`` again from the repository root, with this interpreter."""
    exe = Path(sys.executable)
    try:
        exe_s = str(exe.relative_to(REPO))
    except ValueError:
        exe_s = str(exe)
    rel = Path(script).resolve().relative_to(REPO).as_posix()
    return f"cd {shlex.quote(str(REPO))} && {shlex.join([exe_s, rel, *argv])}"


def print_header(rep: dict[str, Any], title: str, width: int, versions: str) -> None:
    """The head of a printed report: ``title``, a rule ``width`` wide, then the ``machine``,
    ``versions`` (``versions`` is the text after ``versions  : ``), ``load avg`` and
    ``reproduce`` lines, from the report's ``machine`` (:func:`machine_info`),
    ``load_average_at_end`` and ``command``."""
    m = rep["machine"]
    print(title)
    print("=" * width)
    print(f"machine   : {m['cpu']}, {m['logical_cores']} logical cores ({m['usable_cores']} usable), {m['platform']}")
    print(f"versions  : {versions}")
    print(f"load avg  : start {', '.join(f'{x:.2f}' for x in m['load_average_at_start'])}; "
          f"end {', '.join(f'{x:.2f}' for x in rep['load_average_at_end'])}"
          + (f"; thread env {m['thread_env']}" if m["thread_env"] else ""))
    print(f"reproduce : {rep['command']}")


def markdown_head(rep: dict[str, Any], title: str, extra: str = "") -> list[str]:
    """The first lines of a Markdown report: ``# title``, the machine and version line (from the
    report's ``machine``, :func:`machine_info` with ``dualgrasp`` and ``git``), ``extra`` after it,
    and the reproduce command."""
    m = rep["machine"]
    return [f"# {title}", "",
            f"Machine: {m['cpu']}, {m['logical_cores']} logical cores; Python {m['python']}; dualgrasp "
            f"{m.get('dualgrasp')} ({m.get('git')}).{' ' + extra if extra else ''}", "",
            f"Reproduce: `{rep['command']}`", ""]


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def summarize(values: Sequence[float], suffix: str = "", values_key: str | None = None) -> dict[str, Any]:
    """Median, quartiles, IQR, min, max and count of ``values``; ``suffix`` is appended to
    every key but ``n`` (e.g. ``_ms``); ``values_key``: also the values, rounded to 3 decimals."""
    import numpy as np  # noqa: PLC0415 - kept out of the parent until it is needed (see above)

    a = np.asarray(values, dtype=float)
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    out: dict[str, Any] = {f"median{suffix}": float(med), f"p25{suffix}": float(q1), f"p75{suffix}": float(q3),
                           f"iqr{suffix}": float(q3 - q1), f"min{suffix}": float(a.min()),
                           f"max{suffix}": float(a.max()), "n": int(len(a))}
    if values_key is not None:
        out[values_key] = [round(float(t), 3) for t in a]
    return out


def summarize_ms(times_ms: Sequence[float]) -> dict[str, Any]:
    """:func:`summarize` of times in milliseconds: ``median_ms`` ... ``n``, ``times_ms``."""
    return summarize(times_ms, suffix="_ms", values_key="times_ms")


def fmt_ms(s: dict[str, Any], width: int = 8) -> str:
    """One line of a :func:`summarize_ms` summary; ``width``: of the median field."""
    return (f"median {s['median_ms']:{width}.1f} ms   IQR {s['iqr_ms']:6.1f} ms "
            f"[p25 {s['p25_ms']:.1f}, p75 {s['p75_ms']:.1f}]   min {s['min_ms']:.1f}  max {s['max_ms']:.1f}  "
            f"(n={s['n']})")


# --------------------------------------------------------------------------------------------
# Memory
# --------------------------------------------------------------------------------------------


def proc_status_kb(field: str, pid: int | str = "self") -> int | None:
    """A ``kB`` field of /proc/PID/status (Linux), e.g. VmHWM, VmRSS; None where there is none."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def kb_to_mb(kb: int | None) -> float | None:
    """kB (KiB, as /proc and ``ru_maxrss`` count) to MB (10^6 bytes)."""
    return None if kb is None else kb * 1024 / 1e6


def measure_child(script: str | Path, child_args: Sequence[str], head: dict[str, Any] | None = None,
                  report_children_before: bool = False) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Run ``script`` in a child process with ``child_args`` (its memory-child mode, which
    prints its facts as a JSON object on its last stdout line) and take the child's peak RSS.

    Call this before the parent grows: on Linux a child's ``ru_maxrss`` also counts the memory
    image it had between fork and exec (the parent's resident set at spawn); the child's own
    ``VmHWM`` (which exec resets), if it reports it, is the cross-check.

    Returns ``(out, facts)``: ``out`` is ``head``, then ``command`` and
    ``parent_rss_at_spawn_mb``, then either ``error`` (``facts`` is None) or ``peak_rss_mb``
    (``RUSAGE_CHILDREN`` ``ru_maxrss``) and, with ``report_children_before``,
    ``children_ru_maxrss_before_kb``; ``facts`` is the child's JSON.
    """
    parent_rss_kb = proc_status_kb("VmRSS")
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    cmd = [sys.executable, str(Path(script).resolve()), *child_args]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    ru_maxrss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out: dict[str, Any] = {**(head or {}), "command": shlex.join(cmd),
                           "parent_rss_at_spawn_mb": kb_to_mb(parent_rss_kb)}
    if proc.returncode != 0:
        out["error"] = f"child exited with {proc.returncode}: {proc.stderr.strip()[-2000:]}"
        return out, None
    facts = json.loads(proc.stdout.strip().splitlines()[-1])
    out["peak_rss_mb"] = kb_to_mb(ru_maxrss_kb)
    if report_children_before:
        out["children_ru_maxrss_before_kb"] = before
    return out, facts


def print_child_memory(mem: dict[str, Any], child: str, work: str, loaded_key: str, warning_end: str) -> None:
    """The ``memory`` lines of a report from :func:`measure_child`'s ``out`` (plus the child's
    ``child_vmhwm_mb``, ``loaded_key`` and ``child_runs``): ``child`` names it, ``work`` (formatted
    with ``mem``'s fields) says what it did after its imports, ``warning_end`` ends the warning
    printed when ``ru_maxrss`` exceeds the child's VmHWM."""
    if "error" in mem:
        print(f"memory    : child failed: {mem['error']}")
        return
    print(f"memory    : {child} peak RSS {mem['peak_rss_mb']:.1f} MB (RUSAGE_CHILDREN ru_maxrss; "
          f"imports + {work.format(**mem)})")
    print(f"            cross-check: child VmHWM {mem['child_vmhwm_mb']:.1f} MB, of which "
          f"{mem[loaded_key]:.1f} MB before the first run; parent RSS at spawn "
          f"{mem['parent_rss_at_spawn_mb']:.1f} MB")
    if mem["peak_rss_mb"] > mem["child_vmhwm_mb"] + 1.0:
        print("            WARNING: ru_maxrss exceeds the child's own VmHWM: it includes the parent's "
              f"footprint at spawn{warning_end}")


# --------------------------------------------------------------------------------------------
# Options, start-up, output
# --------------------------------------------------------------------------------------------


def make_parser(doc: str) -> argparse.ArgumentParser:
    """An options parser described by the first paragraph of ``doc`` (the script's docstring)."""
    return argparse.ArgumentParser(description=doc.split("\n\n")[0],
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def add_json_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON to PATH")


def timing_parser(doc: str, repeats: tuple[int, str], warmup: tuple[int, str]) -> argparse.ArgumentParser:
    """:func:`make_parser` with ``--repeats``, ``--warmup`` (each a ``(default, help)``) and
    ``--json``; parse with :func:`parse_timing_args`."""
    p = make_parser(doc)
    p.add_argument("--repeats", type=int, default=repeats[0], help=f"{repeats[1]} (default {repeats[0]})")
    p.add_argument("--warmup", type=int, default=warmup[0], help=f"{warmup[1]} (default {warmup[0]})")
    add_json_option(p)
    return p


def parse_timing_args(p: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.Namespace:
    """Parse ``argv`` with a :func:`timing_parser`: ``--repeats`` at least 1, ``--warmup`` at least 0."""
    args = p.parse_args(argv)
    if args.repeats < 1 or args.warmup < 0:
        p.error("--repeats must be >= 1 and --warmup >= 0")
    return args


def start(argv: list[str] | None, parse_args: Callable[[list[str]], argparse.Namespace]
          ) -> tuple[list[str], argparse.Namespace]:
    """``(argv, options)`` of a script's ``main`` (``argv`` None: the command line), with warnings logged."""
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return argv, args


def write_json(path: Path | None, report: dict[str, Any], default: Callable[[Any], Any] | None = None) -> None:
    """With a ``path`` (``--json``): write ``report`` there and say so."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, default=default) + "\n")
    print(f"\nwrote {path}")
