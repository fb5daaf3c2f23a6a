"""`forked_map`: results in order from forked workers that see the caller's module state, and
None (the caller works alone) where it cannot help."""

from __future__ import annotations

import os

from vtlog import runtime

_OFFSET = 0


def _shifted_with_pid(value: int) -> tuple[int, int]:
    return value + _OFFSET, os.getpid()


def test_results_come_back_in_order_from_other_processes() -> None:
    global _OFFSET
    _OFFSET = 100  # set before the fork: workers inherit it, nothing is pickled
    try:
        results = runtime.forked_map(_shifted_with_pid, list(range(12)), jobs=2)
    finally:
        _OFFSET = 0
    assert results is not None
    assert [value for value, _ in results] == list(range(100, 112))
    assert os.getpid() not in {pid for _, pid in results}


def test_nothing_to_gain_leaves_the_work_to_the_caller() -> None:
    assert runtime.forked_map(_shifted_with_pid, [1, 2, 3], jobs=1) is None
    assert runtime.forked_map(_shifted_with_pid, [1], jobs=2) is None
