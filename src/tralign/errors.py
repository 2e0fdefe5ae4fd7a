"""Errors that name the file and line at fault, so a user can fix their data."""

from __future__ import annotations

from pathlib import Path


class TralignError(Exception):
    """Base class of tralign's own errors."""


class DataError(TralignError):
    """Bad input data: a missing or corrupt image, a malformed ground-truth line..."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.message = message
        self.path = Path(path) if path is not None else None
        self.line = line
        super().__init__(str(self))

    @property
    def is_warning(self) -> bool:
        """A problem that left nothing out (e.g. extra values on a line, the first ones used)."""
        return self.message.startswith("warning")

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = f"{self.path}:{self.line}: " if self.line is not None else f"{self.path}: "
        return f"{where}{self.message}"


class ConfigError(TralignError):
    """An unknown method/dataset name or a bad parameter."""
