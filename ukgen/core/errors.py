"""Error type for everything a user can get wrong in a spec."""
from __future__ import annotations

import sys
from dataclasses import dataclass


@dataclass
class Location:
    """Where a value sits in a spec file (1-based line and column)."""

    file: str
    line: int | None = None
    col: int | None = None

    def __str__(self) -> str:
        if self.line is None:
            return self.file
        return f"{self.file}:{self.line}:{self.col or 1}"


class UkgenError(Exception):
    """Base class of ukgen's own errors (the CLI prints them without traceback)."""


class SpecError(UkgenError):
    """A problem with a spec, reported as ``file:line:col: key.path: message``."""

    def __init__(self, message: str, location: Location | None = None, path: str = "") -> None:
        self.message = message
        self.location = location
        self.path = path
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.location}: " if self.location is not None else ""
        key = f"{self.path}: " if self.path else ""
        return f"{where}{key}{self.message}"


class ToolchainError(UkgenError):
    """A compiler or emulator the command needs is missing or failed."""


def warn(error: SpecError) -> None:
    """Print a located finding that is not certainly wrong to stderr (``ukgen: warning: ...``)."""
    print(f"ukgen: warning: {error}", file=sys.stderr)
