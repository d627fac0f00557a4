"""Outputs that are complete or absent.

Library functions that write a directory build it under a temporary name next to
the target and rename it into place at the end, so an interrupted or failed run
never leaves a half-written result behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from dualgrasp.errors import OutputError

__all__ = ["MARKER", "atomic_output_dir", "check_output_dir", "concurrent_writes", "write_bytes", "write_json",
           "write_text", "safe_stem"]

#: Marker file that identifies a directory written by dualgrasp (safe to replace with --force).
MARKER = ".dualgrasp"


def check_output_dir(out: Path, *, force: bool) -> None:
    """Refuse to write over something that is not ours, or ours without ``force``.

    Call before doing any expensive work, so the user learns about it at once.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).exists():
            raise OutputError(
                f"{out}: directory exists, is not empty and was not written by dualgrasp; "
                "choose another --out"
            )
        if not force:
            raise OutputError(f"{out}: output already exists; pass --force to replace it")


@contextlib.contextmanager
def atomic_output_dir(out: str | Path, *, force: bool = False, kind: str = "output") -> Iterator[Path]:
    """Context manager yielding a temporary directory that becomes ``out`` on success.

    On an exception the temporary directory is removed and ``out`` is untouched.

    Args:
        out: The final directory.
        force: Replace an existing dualgrasp output at ``out``.
        kind: Written into the marker file (``scene``, ``fusion``, ...).
    """
    out = Path(out)
    check_output_dir(out, force=force)
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output directory ({exc.strerror})") from exc
    try:
        yield tmp
        (tmp / MARKER).write_text(json.dumps({"kind": kind}) + "\n")
        old = None
        if out.exists():
            old = parent / f".{out.name}.old-{os.getpid()}"
            os.replace(out, old)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def concurrent_writes(workers: int = 2) -> Iterator[Callable[..., None]]:
    """Context manager yielding ``submit(fn, *args, **kwargs)``, which runs a write on one of
    ``workers`` threads; on exit every submitted write has finished.

    For writes whose time is spent in C code that releases the GIL (PNG and zlib encoding): a
    plan's images take about half the time on two threads. The first write that failed raises
    its exception on exit, after the others have finished; an exception in the ``with`` body
    also waits for them (none writes into a directory being removed) and wins.
    """
    futures: list[Future] = []
    with ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="dualgrasp-write") as pool:
        def submit(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
            futures.append(pool.submit(fn, *args, **kwargs))

        yield submit
    # Leaving the executor's block waited for every write.
    for f in futures:
        exc = f.exception()
        if exc is not None:
            raise exc


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: the file is complete
    or absent."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` as UTF-8 (whatever the locale), atomically (:func:`write_bytes`)."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=2) + "\n")


def safe_stem(name: str) -> str:
    """A file-name-safe version of a camera or object name."""
    return "".join(c if (c.isalnum() or c in "-_.") else "_" for c in name).lstrip(".") or "unnamed"
