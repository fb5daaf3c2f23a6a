"""Per-episode work on Ray (the `ray` extra): tasks for stateless work (conversion), actors for
work that loads something once (a model for replay), results in the order of the jobs.

Ray is imported only here and only when `--executor ray` is asked for. Outputs stay atomic
because the functions Ray runs are the local path's: they write into the run's hidden staging
folder (which must be on a file system every node sees) and the driver commits. A worker killed
during a job is retried (`RETRIES` times); a job that raises gives back its own exception.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Generator, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from vtlog.errors import MissingExtraError, VtlogError
from vtlog.runtime import contiguous_ranges

R = TypeVar("R")

RETRIES = 3
"""How often a job whose worker died (killed, out of memory, node lost) is run again."""

# Ray's defaults that do not suit a command-line tool: usage reports sent home, an auth token
# written under $HOME, the dashboard started with every local cluster.
_RAY_ENVIRONMENT = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}


class RayRunError(VtlogError):
    """A Ray job could not be completed (its worker died more often than it is retried, or the
    cluster went away)."""


def import_ray() -> Any:
    """The ray module, or MissingExtraError naming the `ray` extra."""
    for name, value in _RAY_ENVIRONMENT.items():
        os.environ.setdefault(name, value)
    try:
        import ray
    except ImportError as err:
        raise MissingExtraError("ray", "ray") from err
    return ray


def quiet_without_dashboard() -> None:  # pragma: no cover - runs in every Ray worker process
    """Ray Train's placement-group cleaner asks the dashboard's state API, every second, whether
    the training controller is alive; a local Ray started without the dashboard has none, and the
    cleaner says so each time (it only matters when the controller dies ungracefully)."""
    import logging

    logging.getLogger("ray.train.v2._internal.execution.controller.placement_group_cleaner").setLevel(
        logging.ERROR
    )


@contextmanager
def ray_session(address: str | None = None, *, num_cpus: int | None = None) -> Iterator[Any]:
    """Connect to the Ray cluster at `address` for the length of the block, or start a local
    one (`address` None; `num_cpus` caps it, default every CPU of this machine). A Ray session
    the caller started already is used as it is and left running."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = {
        "include_dashboard": False,
        "logging_level": "WARNING",
        "log_to_driver": True,
        "runtime_env": {"worker_process_setup_hook": quiet_without_dashboard},
    }
    if address is None:
        options.update(address="local", num_cpus=num_cpus)
    else:
        options["address"] = address
    try:
        ray.init(**options)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise RayRunError(
            f"could not start or reach Ray at {address or 'a new local cluster'}: {err}"
        ) from err
    try:
        yield ray
    finally:
        ray.shutdown()


def cluster_cpus() -> int:
    """The CPUs of the Ray cluster this process is connected to."""
    ray = import_ray()
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def _raise_from(ray: Any, err: Exception, job: int) -> None:
    """A job's own exception as itself (as the local path raises it), else a RayRunError."""
    if isinstance(err, ray.exceptions.RayTaskError) and isinstance(err.cause, Exception):
        raise err.cause from None
    raise RayRunError(f"job {job + 1} could not be run on Ray ({type(err).__name__}): {err}") from err


def ray_map(
    function: Callable[..., R],
    jobs: Sequence[tuple[Any, ...]],
    *,
    cpus_per_job: float = 1,
    max_in_flight: int | None = None,
) -> Generator[R, None, None]:
    """`function(*job)` for every job as a Ray task, yielded in job order; at most
    `max_in_flight` tasks submitted and unfinished at once (None: every job at once). Closing
    the iterator early cancels the jobs not yet finished (a run that stops at its first failure)."""
    ray = import_ray()
    remote = ray.remote(max_retries=RETRIES, num_cpus=cpus_per_job)(function)
    limit = len(jobs) if max_in_flight is None else max(1, max_in_flight)
    refs: list[Any] = []
    running: set[Any] = set()

    def top_up() -> None:
        while len(refs) < len(jobs) and len(running) < limit:
            ref = remote.remote(*jobs[len(refs)])
            refs.append(ref)
            running.add(ref)

    done = 0
    try:
        top_up()
        for index in range(len(jobs)):
            # A later job that finishes first frees its slot for the next one at once.
            while refs[index] in running:
                ready, _ = ray.wait(list(running), num_returns=1)
                running.difference_update(ready)
                top_up()
            try:
                result: R = ray.get(refs[index])
            except ray.exceptions.RayError as err:
                _raise_from(ray, err, index)
            done += 1
            yield result
    finally:
        for ref in refs[done:]:
            # force: a cancelled job's worker is killed, not interrupted (an interrupt inside
            # Ray's C++ core aborts the process noisily); its staged output is the driver's to remove
            ray.cancel(ref, force=True)


def _run_batch(function: Callable[[Any], R], items: Sequence[Any]) -> list[R]:
    """One Ray task's share of `ray_map_batches`: its items in order."""
    return [function(item) for item in items]


def contiguous_batches(count: int, batches: int) -> list[tuple[int, int]]:
    """[start, stop) ranges that cut `count` items into `batches` contiguous runs, as even as can be."""
    return contiguous_ranges(count, max(1, min(batches, count)))


def ray_map_batches(
    function: Callable[[Any], R], items: Sequence[Any], *, batches: int, cpus_per_job: float = 1
) -> Generator[list[R], None, None]:
    """`[function(item) for item in batch]` as one Ray task per contiguous batch of `items`,
    yielded batch by batch in order: neighbouring items (one object's grasps) share a worker and
    whatever it caches, and the per-task overhead is paid once per batch."""
    jobs = [(function, items[start:stop]) for start, stop in contiguous_batches(len(items), batches)]
    yield from ray_map(_run_batch, jobs, cpus_per_job=cpus_per_job)


def ray_actor_map(
    factory: Callable[..., Any],
    factory_args: tuple[Any, ...],
    method: str,
    jobs: Sequence[Any],
    *,
    actors: int,
    cpus_per_actor: float = 1,
) -> Iterator[Any]:
    """`factory(*factory_args).<method>(job)` for every job on `actors` Ray actors, each of
    which builds its state once (a model loaded once per actor); yielded in job order. An
    actor whose process dies is restarted and its job run again."""
    ray = import_ray()
    from ray.util import ActorPool

    @ray.remote(num_cpus=cpus_per_actor, max_restarts=RETRIES, max_task_retries=RETRIES)
    class _Worker:  # pragma: no cover - runs in the actor's process
        def __init__(self) -> None:
            self.state = factory(*factory_args)

        def run(self, job: Any) -> Any:
            return getattr(self.state, method)(job)

    workers = [_Worker.remote() for _ in range(max(1, min(actors, len(jobs))))]  # type: ignore[attr-defined]
    results = ActorPool(workers).map(lambda actor, job: actor.run.remote(job), list(jobs))
    index = 0
    try:
        while True:
            try:
                result = next(results)
            except StopIteration:
                return
            except ray.exceptions.RayError as err:
                _raise_from(ray, err, index)
            index += 1
            yield result
    finally:
        for worker in workers:
            # Ended here rather than when the handles are collected: an actor left to exit by
            # itself after torch has run can abort in Ray's core on the way out.
            ray.kill(worker)


__all__ = [
    "RETRIES",
    "RayRunError",
    "cluster_cpus",
    "contiguous_batches",
    "import_ray",
    "ray_actor_map",
    "ray_map",
    "ray_map_batches",
    "ray_session",
]
