"""`vtlog bench scale`: episodes per second of conversion and replay on this machine's process
pool and on Ray, at each worker count, side by side in one run on the same simulated data, and
what Ray itself costs per task and per actor call.

One local Ray (as many CPUs as the largest worker count) is started once for every Ray timing;
its start-up is reported apart. Every run's outputs are compared with the local one-worker
run's: converted episodes and manifest byte for byte, replayed copies message for message
(each decision without its measured latency, a wall-clock reading that differs in every run).

The conversion pipeline lives in `converters/`; the caller hands it in
(`vtlog.episode.conversion.ConvertOn`), so this module never imports it. Ray runs this
module's `echo` and `Echo` in its workers, so its top level imports nothing heavy.
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vtlog.episode.conversion import ConvertOn
from vtlog.errors import VtlogError
from vtlog.executors.choice import ExecutorChoice

STAGES = ("convert", "replay")
OVERHEAD_TASKS = 200
"""No-op tasks timed for Ray's per-task overhead (and a quarter as many one at a time)."""
OVERHEAD_CALLS = 100
"""Actor round trips timed for Ray's per-call overhead."""


def echo(value: Any) -> Any:
    """A Ray task that does nothing: what is left of its time is Ray's."""
    return value


class Echo:
    """An actor's state whose method does nothing."""

    def echo(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class ScaleRow:
    """One stage run on one executor with one worker count."""

    stage: str
    executor: str
    workers: int
    episodes: int
    seconds: float
    load_1min: float
    """The 1-minute load average when the run ended."""
    cpu_s: float | None
    """CPU seconds of this process and its worker processes (local runs; Ray's workers are not
    this process's children): the work's own cost, whatever else the machine runs."""

    @property
    def episodes_per_s(self) -> float:
        return self.episodes / self.seconds


@dataclass(frozen=True)
class RayOverhead:
    """What Ray adds, timed through vtlog's own `ray_map` and `ray_actor_map`."""

    start_s: float
    """Starting the local Ray (ray.init) for every Ray timing of the run."""
    tasks: int
    task_ms: float
    """Per no-op task, all submitted at once (Ray's cost per task at full throughput)."""
    serial_tasks: int
    serial_task_ms: float
    """Per no-op task, one at a time (a task's round trip: submit, schedule, run, get)."""
    actor_start_s: float
    """Starting one actor and its first call."""
    actor_calls: int
    actor_call_ms: float
    """Per call on a running actor, one at a time."""


@dataclass(frozen=True)
class ScaleBenchResult:
    """Every timing of a run, the check of its outputs and the machine it ran on."""

    episodes: int
    kind: str
    seed: int
    cpu_model: str
    usable_cpus: int
    load_start: float
    load_end: float
    rows: list[ScaleRow]
    ray: RayOverhead
    identical: dict[str, bool]
    """Per stage: every run's outputs equal the local one-worker run's."""
    replay_precision: str
    repeats: int = 1
    command: str = ""

    @property
    def workers(self) -> list[int]:
        return sorted({r.workers for r in self.rows})

    def row(self, stage: str, executor: str, workers: int) -> ScaleRow:
        return next(r for r in self.rows if (r.stage, r.executor, r.workers) == (stage, executor, workers))

    def per_episode_s(self, stage: str) -> float:
        """Seconds of one episode of `stage` on the fewest local workers, times that count."""
        local = self.row(stage, "local", self.workers[0])
        return local.seconds * local.workers / local.episodes

    def cpu_per_episode_s(self, stage: str) -> float:
        """CPU seconds per episode of `stage` on the local pool, the least of its runs."""
        return min(r.cpu_s / r.episodes for r in self.rows if r.stage == stage and r.cpu_s is not None)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        for row, raw in zip(self.rows, data["rows"], strict=True):
            raw["episodes_per_s"] = row.episodes_per_s
        data["cpu_per_episode_s"] = {stage: self.cpu_per_episode_s(stage) for stage in STAGES}
        return data

    def table(self) -> Iterator[str]:
        """The human-readable report, line by line."""
        workers, ways = self.workers, ("local", "ray")
        low, high = workers[0], workers[-1]
        if self.command:
            yield f"$ {self.command}"
        yield (
            f"machine: {self.cpu_model}; {self.usable_cpus} usable CPUs; 1-minute load "
            f"{self.load_start:.2f} at the start, {self.load_end:.2f} at the end"
        )
        yield (
            f"data: {self.episodes} simulated {self.kind} episodes (seed {self.seed}); replay: an untrained "
            f"tiny ViViT, {self.replay_precision}; every run timed whole, best of {self.repeats}"
        )
        yield (
            f"Ray: one local Ray of {high} CPUs, started in {self.ray.start_s:.2f} s (not in the rates); each Ray "
            "run includes its workers' imports (convert) or its actors' start and model load (replay)"
        )
        yield ""
        header = "".join(f"{f'{way} x{w}':>11}" for way in ways for w in workers)
        yield f"{'episodes/s':<10}{header}  outputs"
        for stage in STAGES:
            rates = "".join(
                f"{self.row(stage, way, w).episodes_per_s:>11.2f}" for way in ways for w in workers
            )
            same = (
                f"byte-identical to local x{low}"
                if stage == "convert"
                else f"identical to local x{low} but for each decision's measured latency"
            )
            check = same if self.identical[stage] else f"DIFFER from local x{low}"
            yield f"{stage:<10}{rates}  {check}"
        yield ""
        for stage in STAGES:
            speedups = ", ".join(
                f"{way} {self.row(stage, way, low).seconds / self.row(stage, way, high).seconds:.2f}x"
                for way in ways
            )
            against = self.row(stage, "ray", high).seconds / self.row(stage, "local", high).seconds
            loads = ", ".join(f"{self.row(stage, way, w).load_1min:.2f}" for way in ways for w in workers)
            yield (
                f"{stage}: x{low} -> x{high} speed-up {speedups}; ray x{high} takes {against:.2f}x local's time; "
                f"1-minute load after each run {loads}"
            )
        for stage in STAGES:
            cpu = self.cpu_per_episode_s(stage)
            yield (
                f"{stage}: {cpu:.2f} CPU-s per episode locally (this process and its workers), so at most "
                f"{self.usable_cpus / cpu:.2f} episodes/s on this machine's {self.usable_cpus} CPUs were they idle"
            )
        o = self.ray
        yield (
            f"Ray's own overhead: {o.task_ms:.2f} ms per no-op task ({o.tasks} at once), {o.serial_task_ms:.2f} ms "
            f"one at a time ({o.serial_tasks}), {o.actor_call_ms:.2f} ms per call on a running actor "
            f"({o.actor_calls}); an actor starts (and answers once) in {o.actor_start_s:.2f} s"
        )
        for stage, what, ms in (
            ("convert", "a task", o.serial_task_ms),
            ("replay", "an actor call", o.actor_call_ms),
        ):
            per = self.per_episode_s(stage) * 1000
            yield f"  {what} is {ms / per:.2%} of one {stage} episode on one local worker ({per:.0f} ms)"


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under `root` (vtlog's own lock and staging files left out)."""
    return {
        str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(root.rglob("*"))
        if path.is_file() and not path.name.startswith(".vtlog")
    }


def replayed_content(root: Path) -> dict[str, str]:
    """A digest of every replayed copy under `root`: each message's topic, log time and bytes,
    each decision without its latency (a wall-clock measurement, different in every run)."""
    from mcap.reader import make_reader

    from vtlog.episode import Episode, contract

    digests: dict[str, str] = {}
    for path in sorted(root.rglob("*.mcap")):
        digest = hashlib.sha256()
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                if channel.topic != contract.REPLAY_DECISION:
                    digest.update(f"{channel.topic}\0{message.log_time}\0".encode())
                    digest.update(message.data)
        for decision in Episode.open(path).decisions():
            decision.ClearField("latency_ms")
            digest.update(decision.SerializeToString())
        digests[str(path.relative_to(root))] = digest.hexdigest()
    return digests


def _timed(work: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    value = work()
    return time.perf_counter() - start, value


def _cpu_seconds() -> float:
    """User and system CPU seconds of this process and of its children that have ended."""
    import resource

    return sum(
        usage.ru_utime + usage.ru_stime
        for usage in (resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN))
    )


def measure_ray_overhead(
    start_s: float, tasks: int = OVERHEAD_TASKS, calls: int = OVERHEAD_CALLS
) -> RayOverhead:
    """Ray's own cost, on the Ray session this process holds: no-op tasks at once and one at a
    time, and calls on one running actor (its start timed apart)."""
    from vtlog.executors import ray_actor_map, ray_map

    list(ray_map(echo, [(i,) for i in range(8)]))  # warm-up: worker processes, this module imported there
    batch_s, _ = _timed(lambda: list(ray_map(echo, [(i,) for i in range(tasks)])))
    serial = max(1, tasks // 4)
    serial_s, _ = _timed(lambda: list(ray_map(echo, [(i,) for i in range(serial)], max_in_flight=1)))
    # One actor takes one call at a time: after the first result (the actor's start and its first
    # call) every further result is one round trip on a running actor.
    started = time.perf_counter()
    results = ray_actor_map(Echo, (), "echo", list(range(calls + 1)), actors=1)
    next(results)
    first_s = time.perf_counter() - started
    calls_s, _ = _timed(lambda: list(results))
    return RayOverhead(
        start_s=start_s,
        tasks=tasks,
        task_ms=batch_s / tasks * 1000,
        serial_tasks=serial,
        serial_task_ms=serial_s / serial * 1000,
        actor_start_s=first_s,
        actor_calls=calls,
        actor_call_ms=calls_s / calls * 1000,
    )


def _load() -> float:
    from vtlog.benchmarks.machine import load_average

    return load_average()


@contextmanager
def _work_folder(out: Path | None) -> Iterator[Path]:
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    with tempfile.TemporaryDirectory(prefix="vtlog-bench-scale-") as tmp:
        yield Path(tmp)


def run_scale_bench(
    convert: ConvertOn,
    *,
    episodes: int = 8,
    kind: str = "fruit",
    seed: int = 0,
    workers: Sequence[int] = (1, 2),
    repeats: int = 1,
    out: Path | None = None,
    progress: Callable[[str], None] = lambda _: None,
) -> ScaleBenchResult:
    """Simulate `episodes` grasps of `kind` once, then time `convert` and replay with the local
    pool and with Ray at each worker count, the best of `repeats` (each run the whole call:
    planning, the work, writing and committing the outputs), and Ray's overhead; every run's
    outputs are checked against the local run's with the fewest workers. `out` keeps the data,
    else a temporary folder is used."""
    import numpy as np
    import torch

    from vtlog.executors import ray_session
    from vtlog.models import build_grasp_model, checkpoint_config, save_checkpoint
    from vtlog.models.precision import cpu_model_name
    from vtlog.replay.engine import replay_episodes
    from vtlog.runtime import usable_cpus
    from vtlog.sim import synthesize
    from vtlog.sim.objects import FRUITS

    counts = sorted(set(workers))
    load_start = _load()
    rows: list[ScaleRow] = []
    digests: dict[str, dict[tuple[str, int], dict[str, str]]] = {stage: {} for stage in STAGES}
    precision = "fp32"  # the same arithmetic everywhere; bf16 would add a calibration per run
    with _work_folder(out) as root:
        sim = root / "sim"
        progress(f"synthesizing {episodes} {kind} episodes into {sim}")
        synthesize(kind, sim, episodes=episodes, seed=seed, jobs=max(counts), force=True, progress=False)
        torch.manual_seed(seed)
        model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=FRUITS)
        checkpoint = root / "model"
        save_checkpoint(model, checkpoint_config(model), checkpoint)
        thresholds = np.arange(4.0, 17.0)

        def once(
            stage: str, executor: ExecutorChoice, count: int
        ) -> tuple[float, float, int, dict[str, str]]:
            folder = root / f"{stage}-{executor.kind}-{count}"
            shutil.rmtree(folder, ignore_errors=True)
            cpu = _cpu_seconds()
            if stage == "convert":
                seconds, done = _timed(lambda: convert([sim], folder, jobs=count, executor=executor))
                return seconds, _cpu_seconds() - cpu, done, tree_digest(folder)
            seconds, result = _timed(
                lambda: replay_episodes(
                    [root / f"convert-local-{counts[0]}"], model=str(checkpoint), out_dir=folder,
                    thresholds=thresholds, precision=precision, jobs=count, progress=False, executor=executor,
                )
            )  # fmt: skip
            if result.failures:
                raise VtlogError(f"bench scale: replay failed on {result.failures[0]}")
            cpu = _cpu_seconds() - cpu
            probabilities = {e.episode_id: repr(e.probabilities) for e in result.episodes}
            return seconds, cpu, len(result.episodes), {**replayed_content(folder), **probabilities}

        def run(stage: str, executor: ExecutorChoice, count: int) -> None:
            progress(f"{stage} on {executor.kind} with {count} worker(s)")
            timings = [once(stage, executor, count) for _ in range(repeats)]
            seconds, cpu, done, digest = min(timings, key=lambda t: t[0])
            if any(t[3] != digest for t in timings):
                digest = {}  # a repeat that differs fails the check
            digests[stage][(executor.kind, count)] = digest
            own_cpu = cpu if executor.kind == "local" else None
            rows.append(ScaleRow(stage, executor.kind, count, done, seconds, _load(), own_cpu))

        for stage in STAGES:
            for count in counts:
                run(stage, ExecutorChoice("local"), count)
        progress(f"starting a local Ray of {max(counts)} CPUs")
        started = time.perf_counter()
        with ray_session(num_cpus=max(counts)):
            start_s = time.perf_counter() - started
            progress("timing Ray's overhead")
            overhead = measure_ray_overhead(start_s)
            for stage in STAGES:
                for count in counts:
                    run(stage, ExecutorChoice("ray"), count)
    identical = {
        stage: bool(digests[stage][("local", counts[0])])
        and all(d == digests[stage][("local", counts[0])] for d in digests[stage].values())
        for stage in STAGES
    }
    return ScaleBenchResult(
        episodes=episodes,
        kind=kind,
        seed=seed,
        cpu_model=cpu_model_name(),
        usable_cpus=usable_cpus(),
        load_start=load_start,
        load_end=_load(),
        rows=rows,
        ray=overhead,
        identical=identical,
        replay_precision=precision,
        repeats=repeats,
    )
