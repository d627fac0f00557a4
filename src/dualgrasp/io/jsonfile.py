"""Reading the JSON documents dualgrasp writes (plan.json, truth.json, ...) with clear errors."""

from __future__ import annotations

import json
from pathlib import Path

from dualgrasp.errors import InputError

__all__ = ["field_path", "read_json"]


def read_json(path: str | Path, *, default_name: str, missing: str) -> tuple[object, Path]:
    """The parsed content of a JSON file, and its path.

    Args:
        path: The file, or a directory holding ``default_name``.
        default_name: The file name inside a directory (``plan.json``).
        missing: What to say when the file does not exist (where it is usually found).

    Raises:
        InputError: missing, unreadable, or not JSON (names the file).
    """
    path = Path(path)
    try:
        if path.is_dir():
            path = path / default_name
        return json.loads(path.read_text(encoding="utf-8")), path
    except FileNotFoundError as exc:
        raise InputError(f"file not found ({missing})", path=path) from exc
    # ValueError: JSONDecodeError, and integers over 4300 digits; RecursionError: arrays nested too deep.
    except (OSError, ValueError, RecursionError) as exc:
        raise InputError(f"cannot read it as JSON ({exc})", path=path) from exc


def field_path(loc: tuple) -> str:
    """A pydantic error location as the field name our messages use: ``cameras[0].K``,
    ``arms[1].mount.position`` (the ``schema_`` alias shown as ``schema``)."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + str(part)
    return out.replace("schema_", "schema")
