"""Exception types.

Every error that bad *input* can cause is a :class:`DualgraspError`. The CLI turns
these into a one-line message and exit code 2; anything else is a bug.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DualgraspError", "InputError", "SceneError", "OutputError"]


class DualgraspError(Exception):
    """Base class for errors caused by the user's input or environment."""


class InputError(DualgraspError):
    """A file or value given by the user is missing, unreadable or invalid.

    Args:
        message: What is wrong and what was expected.
        path: The file the problem is in, if any.
        field: The field inside that file (``cameras[0].K``), if any.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, field: str | None = None):
        self.path = None if path is None else Path(path)
        self.field = field
        self.reason = message
        where = []
        if self.path is not None:
            where.append(str(self.path))
        if field:
            where.append(field)
        super().__init__(f"{': '.join(where)}: {message}" if where else message)


class SceneError(InputError):
    """A scene directory or in-memory observation is invalid."""


class OutputError(DualgraspError):
    """An output location cannot be written (exists, not writable, ...)."""
