"""Orchestration of `vtlog synth`: plan episodes, render them in a process pool, write atomically.

Each kind is a writer module with ``plan(classes, episodes, seed) -> jobs``,
``run(job, root) -> JobResult`` (renders and writes one job's files) and
``finish(results, root)`` (index files). Every job seeds its own RNG from (seed, its
indices), and results are collected in plan order, so the output is byte-identical for a
seed whatever ``jobs`` is. The dataset is written into a hidden temporary folder beside
``out_dir`` and renamed into place at the end.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vtlog.atomic import is_stale, staging_path_for
from vtlog.episode.contract import TRUTH_FILE
from vtlog.errors import OverwriteError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.runtime import single_threaded_opencv
from vtlog.sim import fruit_writer, rosbag_writer, slip_writer
from vtlog.sim.common import JobResult
from vtlog.sim.errors import SimulatorError
from vtlog.sim.lanes import map_in_lanes
from vtlog.sim.objects import FRUITS, RIGID, object_class
from vtlog.sim.taxim_render import calibration_folder
from vtlog.sim.truth import write_truth
from vtlog.sim.writer import (
    CAMERA_REDUCTIONS,
    DEFAULT_TACTILE,
    KINDS,
    TACTILE_RENDERERS,
    DatasetWriter,
    TactileOptions,
    WriterOptions,
    camera_size_for,
)

DEFAULT_CLASSES: dict[str, tuple[str, ...]] = {"fruit": FRUITS, "slip": RIGID, "rosbag": FRUITS}
WRITERS: dict[str, DatasetWriter] = {"fruit": fruit_writer, "slip": slip_writer, "rosbag": rosbag_writer}


@dataclass(frozen=True)
class SynthReport:
    """What `synthesize` wrote."""

    kind: str
    out_dir: Path
    episodes: int
    classes: tuple[str, ...]
    seed: int
    truth_path: Path
    files: int
    bytes: int
    seconds: float


def _run_job(kind: str, root: Path, job: Any) -> JobResult:
    return WRITERS[kind].run(job, root)


def _run_job_on_ray(kind: str, root: Path, job: Any) -> JobResult:
    """A job in a Ray worker, which owns one CPU: OpenCV's own thread pool would oversubscribe it."""
    import cv2

    cv2.setNumThreads(1)
    return _run_job(kind, root, job)


def check_tactile(tactile: TactileOptions) -> None:
    """A known renderer and calibration; for taxim, its extra installed (before anything is written)."""
    if tactile.renderer not in TACTILE_RENDERERS:
        raise SimulatorError(
            f"unknown tactile renderer {tactile.renderer!r}; choose one of {', '.join(TACTILE_RENDERERS)}"
        )
    if tactile.renderer == "taxim":
        calibration_folder(tactile.sensor)


def _check_out_dir(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise OverwriteError("exists and is not a folder; choose another output", path=out)
    if out.is_dir() and any(out.iterdir()) and not force:
        raise OverwriteError("folder is not empty; pass --force (force=True) to replace it", path=out)


def _check_camera_reduction(kind: str, reduction: int) -> None:
    if reduction not in CAMERA_REDUCTIONS:
        choices = ", ".join(f"{n} ({w}x{h})" for n in CAMERA_REDUCTIONS for w, h in [camera_size_for(n)])
        raise SimulatorError(f"camera reduction must be one of {choices}, got {reduction}")
    if reduction != 1 and kind != "fruit":
        raise SimulatorError(
            f"only the fruit layout can write smaller camera frames; the {kind} layout's are 640x480"
        )


def synthesize(
    kind: str,
    out_dir: str | Path,
    *,
    episodes: int = 12,
    classes: Sequence[str] | None = None,
    seed: int = 0,
    jobs: int = 1,
    force: bool = False,
    progress: bool = True,
    storage: str = "sqlite3",
    bag_format: str = "both",
    tactile: TactileOptions = DEFAULT_TACTILE,
    executor: ExecutorChoice = LOCAL,
    camera_reduction: int = 1,
) -> SynthReport:
    """Synthesize a dataset of ``kind`` ('fruit', 'slip' or 'rosbag') into ``out_dir``.

    ``episodes`` is the number of grasps (fruit samples, slip grasps, rosbag grasps);
    ``classes`` defaults to the six fruits (fruit, rosbag) or the rigid objects (slip);
    ``storage`` (rosbag only): the ROS 2 bag's storage, "sqlite3" or "mcap"; ``bag_format``
    (rosbag only): "both" (a ROS 1 bag beside the ROS 2 one), "ros1" or "ros2" alone;
    ``tactile``: the GelSight renderer, vtlog's (default, fast) or taxim's with a real sensor's
    calibration (the `taxim` extra; same grasps, other GelSight pixels); ``camera_reduction``
    (fruit only): the RealSense frames written at 1/N of 640x480 (N = 1, 2 or 4; same grasps,
    a quarter of the PNG work at 2). Byte-identical for the same arguments whatever ``jobs`` and ``executor`` are.
    With ``executor`` ray the plan runs as Ray tasks, one per contiguous batch of jobs (``jobs``
    batches, or two per CPU of the cluster where ``jobs`` is 1), writing into the hidden staging
    folder beside ``out_dir``, which must be on a file system every node sees.
    The ground truth goes
    to ``<out_dir>/vtlog_truth.json`` (+ ``vtlog_truth/``). ``episodes=4`` takes seconds.
    """
    if kind not in WRITERS:
        raise SimulatorError(f"unknown kind {kind!r}; choose one of {', '.join(KINDS)}")
    if episodes < 1:
        raise SimulatorError(f"episodes must be at least 1, got {episodes}")
    if jobs < 1:
        raise SimulatorError(f"jobs must be at least 1, got {jobs}")
    chosen = tuple(classes) if classes else DEFAULT_CLASSES[kind]
    for name in chosen:
        object_class(name)
    check_tactile(tactile)
    _check_camera_reduction(kind, camera_reduction)
    executor.check_available()
    out = Path(out_dir)
    _check_out_dir(out, force)
    started = time.perf_counter()
    writer = WRITERS[kind]
    plan = list(
        writer.plan(
            list(chosen),
            episodes,
            seed,
            WriterOptions(
                storage=storage, bag_format=bag_format, tactile=tactile, camera_reduction=camera_reduction
            ),
        )
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.iterdir():  # what killed runs left beside the output
        if stale.name.startswith(".") and is_stale(stale):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = staging_path_for(out.parent, f"synth-{out.name}")
    tmp.mkdir()
    try:
        if executor.is_ray:
            results = _map_on_ray(partial(_run_job_on_ray, kind, tmp), plan, jobs, progress, kind, executor)
        else:
            results = _map(partial(_run_job, kind, tmp), plan, jobs, progress, kind)
        writer.finish(results, tmp)
        truth: dict[str, dict[str, Any]] = {}
        for result in results:
            truth.update(result.truth)
        truth_path = write_truth(tmp, kind, seed, truth)
        files, size = _count(tmp)
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SynthReport(
        kind=kind,
        out_dir=out,
        episodes=episodes,
        classes=chosen,
        seed=seed,
        truth_path=out / truth_path.name,
        files=files,
        bytes=size,
        seconds=time.perf_counter() - started,
    )


def _map(
    worker: Callable[[Any], JobResult], plan: list[Any], jobs: int, progress: bool, kind: str
) -> list[JobResult]:
    with (
        single_threaded_opencv(),
        tqdm(total=len(plan), disable=not progress, unit="job", desc=f"synth {kind}") as bar,
    ):
        # Forked workers inherit the imported renderers; each takes a contiguous lane of the
        # plan (whole objects), so an object's setup is built by one worker, not by all.
        return map_in_lanes(worker, plan, jobs, on_result=lambda: bar.update())


def _map_on_ray(
    worker: Callable[[Any], JobResult], plan: list[Any], jobs: int, progress: bool, kind: str,
    executor: ExecutorChoice,
) -> list[JobResult]:  # fmt: skip
    from vtlog.executors import ray_map_batches, ray_session
    from vtlog.executors.ray_backend import cluster_cpus

    results: list[JobResult] = []
    with (
        ray_session(executor.ray_address),
        tqdm(total=len(plan), disable=not progress, unit="job", desc=f"synth {kind} on ray") as bar,
    ):
        # Contiguous batches keep an object's grasps (and its setup) on one worker, as the lanes do.
        batches = jobs if jobs > 1 else 2 * cluster_cpus()
        for batch in ray_map_batches(worker, plan, batches=batches):
            results.extend(batch)
            bar.update(len(batch))
    return results


def _count(root: Path) -> tuple[int, int]:
    files = 0
    size = 0
    for folder, _, names in os.walk(root):
        for name in names:
            files += 1
            size += os.stat(os.path.join(folder, name)).st_size  # noqa: PTH116, PTH118 - 10x cheaper than pathlib
    return files, size


def _replace(tmp: Path, out: Path) -> None:
    """Rename the finished temporary folder onto ``out`` (an old ``out`` is removed after)."""
    if out.exists():
        old = staging_path_for(out.parent, f"replaced-{out.name}")
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)


__all__ = ["DEFAULT_CLASSES", "KINDS", "TRUTH_FILE", "SynthReport", "synthesize"]
