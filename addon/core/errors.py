"""The one exception type users see. Every message names the file (and line) and the problem."""
from __future__ import annotations

import os


class CourtsideError(Exception):
    """An expected failure with a message meant for the user (reported, never a traceback)."""

    def __init__(self, problem: str, path: str | os.PathLike | None = None, line: int | None = None):
        self.problem = problem
        self.path = os.fspath(path) if path is not None else None
        self.line = line
        super().__init__(self._format())

    def _format(self) -> str:
        where = self.path or ""
        if self.line is not None:
            where = f"{where}:{self.line}" if where else f"line {self.line}"
        return f"{where}: {self.problem}" if where else self.problem
