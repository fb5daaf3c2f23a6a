"""Outputs appear whole or not at all: written to a hidden temporary next to the target,
then renamed over it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vtlog.errors import VtlogError


@contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces `path`, on error it is removed."""
    if path.is_dir():
        raise VtlogError("is a folder; give a file name for the output", path=path)
    if not path.parent.exists():
        raise VtlogError(f"the folder {path.parent} does not exist", path=path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield temporary
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)
