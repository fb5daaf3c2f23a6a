"""The one error family of vtlog: every user-facing failure is a VtlogError with a message
that says what was wrong, where, and what to do."""

from __future__ import annotations

from pathlib import Path


class VtlogError(Exception):
    """Base of every error vtlog reports to a user (tracebacks are for bugs)."""

    def __init__(self, message: str, *, path: str | Path | None = None, line: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        where = ""
        if self.path is not None:
            where = self.path if line is None else f"{self.path}:{line}"
            where += ": "
        super().__init__(f"{where}{message}")
        self.reason = message


class EpisodeFileError(VtlogError):
    """An episode MCAP file is damaged, truncated, not MCAP, or breaks the contract."""


class OverwriteError(VtlogError):
    """An output exists and overwriting was not asked for."""


class SourceFormatError(VtlogError):
    """A source dataset or recording cannot be read as its format says."""


class MissingExtraError(VtlogError):
    """An optional dependency (an extra such as `viz`) is not installed."""

    def __init__(self, module: str, extra: str) -> None:
        super().__init__(f"{module} is not installed; install it with: pip install 'vtlog[{extra}]'")


class CheckpointError(VtlogError):
    """A model checkpoint is missing, damaged or does not fit the model or input."""
