"""vtlog.sim.lanes: the synth pool keeps neighbouring jobs together and loses nothing."""

from __future__ import annotations

import os
import time

import pytest

from vtlog.sim.lanes import lane_bounds, map_in_lanes
from vtlog.sim.objects import SimulatorError


def _square(value: int) -> int:
    return value * value


def _pid_after(delay_s: float) -> int:
    time.sleep(delay_s)
    return os.getpid()


def _fail_on_three(value: int) -> int:
    if value == 3:
        raise KeyError(f"job {value} is broken")
    return value


def _die_on_two(value: int) -> int:
    if value == 2:
        os._exit(3)
    return value


def _quit_on_one(value: int) -> int:
    if value == 1:
        os._exit(0)
    return value


def _unpicklable(value: int) -> object:
    return lambda: value


def test_lane_bounds_are_contiguous_and_even() -> None:
    assert lane_bounds(7, 2) == [(0, 4), (4, 7)]
    assert lane_bounds(66, 2) == [(0, 33), (33, 66)]
    assert lane_bounds(2, 3) == [(0, 1), (1, 2), (2, 2)]


@pytest.mark.parametrize("workers", [1, 2, 3])
@pytest.mark.parametrize("count", [0, 1, 2, 9])
def test_results_in_plan_order(workers: int, count: int) -> None:
    calls: list[None] = []
    results = map_in_lanes(_square, list(range(count)), workers, on_result=lambda: calls.append(None))
    assert results == [i * i for i in range(count)]
    assert len(calls) == count


def test_neighbours_stay_together_and_a_free_worker_steals() -> None:
    # Lane 0 (jobs 0-5) is slow, lane 1 (jobs 6-11) quick: lane 1's worker finishes its own
    # jobs, then takes lane 0's from the back, so lane 0's first job stays with lane 0.
    delays = [0.15] * 6 + [0.0] * 6
    pids = map_in_lanes(_pid_after, delays, 2)
    slow, quick = pids[0], pids[6]
    assert slow != quick
    assert set(pids[6:]) == {quick}
    assert pids[5] == quick
    assert pids.count(slow) < 6


def test_a_job_error_is_raised_with_its_type() -> None:
    with pytest.raises(KeyError, match="job 3 is broken") as raised:
        map_in_lanes(_fail_on_three, list(range(8)), 2)
    assert any("in the worker process" in note for note in getattr(raised.value, "__notes__", []))


def test_a_dead_worker_is_reported() -> None:
    with pytest.raises(SimulatorError, match="died"):
        map_in_lanes(_die_on_two, list(range(6)), 2)


def test_a_worker_that_quits_quietly_is_reported() -> None:
    with pytest.raises(SimulatorError, match="of 4 jobs unreported"):
        map_in_lanes(_quit_on_one, list(range(4)), 2)


def test_a_result_that_cannot_be_sent_back_is_an_error() -> None:
    with pytest.raises(Exception, match=r"[Pp]ickle"):
        map_in_lanes(_unpicklable, list(range(4)), 2)
