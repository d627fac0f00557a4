"""Helpers for running the CLI in-process in tests (shared by the CLI test modules)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from dualgrasp.cli import main


@pytest.fixture(autouse=True)
def _restore_root_logger():
    """The CLI reconfigures the root logger (basicConfig(force=True)); undo that after each test."""
    root = logging.getLogger()
    ours = logging.getLogger("dualgrasp")
    handlers, level, our_level = root.handlers[:], root.level, ours.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    ours.setLevel(our_level)


def call(argv: list[str]) -> int:
    """Run the CLI in-process; return its exit code (0 when it returns normally)."""
    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
        return 0 if code is None else code if isinstance(code, int) else 1
    return 0


def run(capsys, argv) -> tuple[int, str, str]:
    capsys.readouterr()
    code = call(argv)
    out, err = capsys.readouterr()
    return code, out, err


def squeeze(text: str) -> str:
    """The text without any whitespace (rich wraps long lines, even inside a path)."""
    return "".join(text.split())


def assert_input_error(code: int, out: str, err: str, *names: str) -> None:
    """Exit 2, stderr is an ``error:`` message naming every one of ``names``, no traceback."""
    assert code == 2, (code, out, err)
    assert err.startswith("error:"), err
    assert err.count("error:") == 1, err
    assert "Traceback" not in err + out
    assert "internal error" not in err
    flat = squeeze(err)
    for name in names:
        assert squeeze(str(name)) in flat, f"{name!r} not named in {err!r}"


def assert_nothing_written(out_dir: Path) -> None:
    assert not out_dir.exists(), f"{out_dir} was created"
    leftovers = [p.name for p in out_dir.parent.iterdir() if p.name.startswith(f".{out_dir.name}.")]
    assert not leftovers, leftovers
