"""A process pool that keeps neighbouring jobs on the same worker.

The writers' plans list jobs grouped by object (or session), and each worker caches what
an object costs to set up (backdrop, sprite, sensor noise, textures: ~25 ms an object). A
plain pool hands job i to whichever worker is free, so every worker ends up setting up
every object. Here the plan is cut into one contiguous lane per worker; a worker takes its
lane from the front, and when it runs dry it takes jobs from the back of the fullest other
lane (at most a few, so the load stays even to within one job).

Workers are forked, so they inherit the function, the plan and the caches already built.
Results come back in plan order; a job's exception is raised in the caller, and a worker
that dies is reported.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import queue
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.process import BaseProcess
from typing import Any, TypeVar

from vtlog.runtime import contiguous_ranges, die_with_parent
from vtlog.sim.errors import SimulatorError

Item = TypeVar("Item")
Result = TypeVar("Result")

_POLL_S = 0.2


def lane_bounds(count: int, lanes: int) -> list[tuple[int, int]]:
    """Contiguous [start, stop) ranges that split ``count`` jobs as evenly as possible."""
    return contiguous_ranges(count, lanes)


def map_in_lanes(
    function: Callable[[Item], Result],
    items: Sequence[Item],
    workers: int,
    on_result: Callable[[], object] | None = None,
) -> list[Result]:
    """``[function(item) for item in items]`` on ``workers`` forked processes (see module).

    ``on_result`` is called once per finished job (a progress bar).
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if workers == 1 or len(items) <= 1:
        serial = []
        for item in items:
            serial.append(function(item))
            if on_result is not None:
                on_result()
        return serial
    lanes = min(workers, len(items))
    context = multiprocessing.get_context("fork")
    # (front, back) per lane, shared: the owner takes the front, others steal from the back.
    flat = [edge for bounds in lane_bounds(len(items), lanes) for edge in bounds]
    shared = context.Array("l", flat, lock=True)
    done: Any = context.Queue()
    processes = [
        context.Process(target=_work, args=(lane, function, items, shared, done, os.getpid()), daemon=True)
        for lane in range(lanes)
    ]
    for process in processes:
        process.start()
    results: list[Any] = [None] * len(items)
    received = 0
    quiet_after_exit = 0
    try:
        while received < len(items):
            try:
                index, ok, value = done.get(timeout=_POLL_S)
            except queue.Empty:
                _check_alive(processes)
                # All workers gone and still nothing after one more wait: results were lost.
                quiet_after_exit = (
                    quiet_after_exit + 1 if all(p.exitcode is not None for p in processes) else 0
                )
                if quiet_after_exit > 1:
                    raise SimulatorError(
                        f"the worker processes stopped with {len(items) - received} of {len(items)} jobs unreported"
                    ) from None
                continue
            if not ok:
                error, remote_traceback = value
                error.add_note(f"in the worker process:\n{remote_traceback}")
                raise error
            results[index] = pickle.loads(value)
            received += 1
            if on_result is not None:
                on_result()
    finally:
        for process in processes:
            if process.is_alive() and received < len(items):
                process.terminate()
        for process in processes:
            process.join()
    return results


def _check_alive(processes: Sequence[BaseProcess]) -> None:
    for lane, process in enumerate(processes):
        if process.exitcode not in (None, 0):
            raise SimulatorError(f"worker process {lane} died (exit code {process.exitcode})")


def _next_index(lane: int, shared: Any) -> int | None:
    with shared.get_lock():
        front, back = shared[2 * lane], shared[2 * lane + 1]
        if front < back:
            shared[2 * lane] = front + 1
            return int(front)
        # Steal from the back of the lane with the most jobs left.
        lanes = len(shared) // 2
        fullest = max(range(lanes), key=lambda other: shared[2 * other + 1] - shared[2 * other])
        front, back = shared[2 * fullest], shared[2 * fullest + 1]
        if front >= back:
            return None
        shared[2 * fullest + 1] = back - 1
        return int(back - 1)


def _work(
    lane: int, function: Callable[[Any], Any], items: Sequence[Any], shared: Any, done: Any, parent: int
) -> None:
    die_with_parent(parent)
    while (index := _next_index(lane, shared)) is not None:
        try:
            # Pickled here, so a result that cannot be is this job's error, not a lost message.
            done.put((index, True, pickle.dumps(function(items[index]))))
        except Exception as error:
            done.put((index, False, (_picklable(error), traceback.format_exc())))
            return


def _picklable(error: Exception) -> Exception:
    try:
        pickle.dumps(error)
    except Exception:
        return SimulatorError(f"{type(error).__name__}: {error}")
    return error
