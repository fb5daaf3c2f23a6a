"""The root of vtlog's one error family: every user-facing failure is a VtlogError whose message
says what was wrong, where, and what to do. Each sub-package defines its own subclasses in its
`errors` module (`vtlog.episode.errors`, `vtlog.models.errors`, ...); this module holds the root
and the few errors every sub-package may raise."""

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


class OverwriteError(VtlogError):
    """An output exists and overwriting was not asked for."""


class MissingExtraError(VtlogError):
    """An optional dependency (an extra such as `viz`) is not installed."""

    def __init__(self, module: str, extra: str) -> None:
        super().__init__(f"{module} is not installed; install it with: pip install 'vtlog[{extra}]'")


class DeviceUnavailableError(VtlogError):
    """A device was asked for (`--device cuda`) that torch cannot use here."""
