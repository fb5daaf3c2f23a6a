"""Process-level settings that make model work fast and repeatable on CPU."""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import TypeVar

from vtlog.errors import DeviceUnavailableError

_Item = TypeVar("_Item")
_Result = TypeVar("_Result")

# glibc mallopt parameters: keep freed activation buffers instead of returning them to the OS,
# so a forward pass does not page-fault its buffers in again every time (docs/performance.md).
_PR_SET_PDEATHSIG = 1  # Linux prctl option
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 2**31 - 1  # mallopt takes a C int


@cache
def tune_allocator() -> bool:
    """Raise glibc's mmap and trim thresholds in this process; False where that is not glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )


def usable_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_threads(idle: float | None = None) -> int:
    """Intra-op threads for torch work: torch's default, but no more than the idle CPUs.

    Idle CPUs: those idle over the last 0.25 s (`idle_cpus_now`), else, without /proc/stat, the
    usable CPU count less the 1-minute load average; rounded, at least 1. OpenMP threads spin at
    barriers while a peer is descheduled, so on busy CPUs one thread beats two. The load average
    lags by about a minute both ways: right after the demo's own simulation and conversion on 2
    cores it read 1.5-2, so training ran on one thread of an idle machine. `idle`: the idle CPU
    count to use instead of measuring.
    """
    import torch  # not at module level: conversion workers use this module without any model

    current = torch.get_num_threads()
    cpus = usable_cpus()
    if idle is None:
        idle = idle_cpus_now()
    if idle is None:
        try:
            idle = cpus - os.getloadavg()[0]
        except OSError:
            return current
    return max(1, min(current, cpus, round(idle)))


def die_with_parent(parent_pid: int) -> None:
    """In a worker process started by `parent_pid`: be killed when that process dies (Linux), so
    a run killed with SIGKILL leaves no workers behind. Elsewhere a no-op."""
    name = ctypes.util.find_library("c")
    try:
        prctl = ctypes.CDLL(name).prctl if name else None
    except (OSError, AttributeError):
        prctl = None
    if prctl is not None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)


def idle_cpus_now(sample_s: float = 0.25, stat: Path = Path("/proc/stat")) -> float | None:
    """How many of this machine's CPUs were idle over the last `sample_s` seconds (from the idle
    and iowait time in /proc/stat), or None where there is no /proc/stat. Unlike the 1-minute
    load average this sees a competitor that started a second ago."""

    def times() -> tuple[int, int] | None:
        try:
            first = stat.read_text().splitlines()[0].split()
        except (OSError, IndexError):
            return None
        if not first or first[0] != "cpu" or len(first) < 6:
            return None
        values = [int(v) for v in first[1:]]
        return sum(values[:8]), values[3] + values[4]  # total (without guest, counted twice), idle+iowait

    before = times()
    if before is None:
        return None
    time.sleep(sample_s)
    after = times()
    if after is None or after[0] <= before[0]:
        return None
    idle_share = (after[1] - before[1]) / (after[0] - before[0])
    return idle_share * (os.cpu_count() or 1)


def contiguous_ranges(count: int, parts: int) -> list[tuple[int, int]]:
    """`parts` contiguous [start, stop) ranges that split `count` items as evenly as possible
    (the first `count % parts` one longer; empty ranges where `parts` exceeds `count`)."""
    ranges = []
    start = 0
    for part in range(parts):
        size = count // parts + (1 if part < count % parts else 0)
        ranges.append((start, start + size))
        start += size
    return ranges


@contextmanager
def torch_threads(threads: int | None = None) -> Iterator[None]:
    """torch's intra-op threads set to `threads` (None: `default_threads()`, the idle CPUs) for
    the block, and the previous count restored after. On a shared machine OpenMP threads beyond
    the idle CPUs spin at barriers while a peer is descheduled, so fewer threads finish sooner."""
    import torch  # not at module level: conversion workers use this module without any model

    previous = torch.get_num_threads()
    torch.set_num_threads(threads or default_threads())
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def single_threaded_opencv() -> Iterator[None]:
    """OpenCV single-threaded while a pool of worker processes runs: each worker already owns a
    core, and OpenCV's own thread pool on top oversubscribes them. Set in the parent before the
    fork: calling cv2.setNumThreads in a forked child whose parent had used the pool deadlocks."""
    import cv2  # not at module level: most users of this module decode nothing

    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


def forked_map(
    function: Callable[[_Item], _Result], items: Sequence[_Item], jobs: int
) -> list[_Result] | None:
    """`function` (a module-level one) over `items` in `jobs` forked processes, results in order;
    OpenCV single-threaded across the fork. None where that cannot help (fewer than 2 jobs or 2
    items) or cannot be done (no fork on this platform): the caller then does the work itself.
    Forked workers inherit the caller's state, so `function` may read module globals set before
    the call; it should catch its own errors (an exception raised in a worker loses its type)."""
    if jobs < 2 or len(items) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return None
    # OpenCV's thread pool off across the fork: a forked child using its parent's pool deadlocks.
    with (
        single_threaded_opencv(),
        ProcessPoolExecutor(min(jobs, len(items)), mp_context=multiprocessing.get_context("fork")) as pool,
    ):
        return list(pool.map(function, items))


def decision_threads(idle: float | None = None) -> int:
    """Intra-op threads for a latency-bound decision: `default_threads`, no more than the CPUs
    idle right now (at least 1). A thread more than the idle CPUs makes every OpenMP barrier wait
    for a descheduled peer: measured on a 2-core Xeon with one busy competitor, a paper-size
    decision took 1.6x as long on 2 threads as on 1 (docs/performance.md). `idle`: the idle CPU
    count to use (default: `idle_cpus_now()`, else the load average)."""
    return default_threads(idle)


def require_device(device: str) -> None:
    """Refuse a CUDA device torch cannot use here, before any work starts (DeviceUnavailableError)."""
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise DeviceUnavailableError(
                f"--device {device}: torch sees no CUDA device here (no GPU, or a CPU-only build of torch, "
                f"{torch.__version__}); use --device cpu"
            )
