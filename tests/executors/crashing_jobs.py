"""Jobs for the Ray executor's fault tests, in a module that imports nothing heavy: a Ray worker
imports a job's module before it runs it, and a restarted worker does so again."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def die_on_first_attempt(marker: str, value: int) -> tuple[int, int]:
    """Kill this worker process the first time it runs (the marker file counts the attempts),
    then return value squared and this process's pid."""
    attempts = Path(marker)
    attempts.write_text(attempts.read_text() + "x" if attempts.exists() else "x")
    if len(attempts.read_text()) == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return value * value, os.getpid()


class Squarer:
    """An actor's state whose method kills its process on a value's first attempt."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def square(self, value: int) -> tuple[int, int]:
        return die_on_first_attempt(f"{self.marker}-{value}", value)


def raise_value_error(text: str) -> None:
    raise ValueError(text)


def record_span(folder: str, index: int, seconds: float) -> int:
    """Sleep `seconds`, writing when this job started and ended to `folder`/<index>; return index."""
    start = time.monotonic()
    time.sleep(seconds)
    Path(folder, str(index)).write_text(f"{start} {time.monotonic()}")
    return index
