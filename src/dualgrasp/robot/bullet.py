"""A private pybullet client (DIRECT mode, no display), shared by the arms' collision model and
the simulator: pybullet is imported here, lazily, and its C banner kept off the terminal."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

__all__ = ["pybullet_client"]


@contextmanager
def _quiet_fd(fd: int) -> Iterator[None]:
    """Point a file descriptor at /dev/null for a while (pybullet's C code writes a build
    banner to stderr when it connects)."""
    import os

    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@contextmanager
def pybullet_client() -> Iterator[tuple[object, int]]:
    """A fresh DIRECT-mode pybullet client ``(module, client id)``, disconnected on exit."""
    import sys

    import pybullet_data

    sys.stdout.flush()
    sys.stderr.flush()
    with _quiet_fd(1), _quiet_fd(2):
        import pybullet as p

        cid = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        yield p, cid
    finally:
        p.disconnect(physicsClientId=cid)
