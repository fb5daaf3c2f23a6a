"""Training on Ray (the `ray` extra, `vtlog train --executor ray`).

- One worker per split (`--workers 1`, the default): every split of a sweep (`--split random:5`)
  is one Ray task running the local path's `train_split`, so the splits train side by side,
  each on `TrainConfig.threads` CPUs (default 1). Same code, same thread count: the same
  weights and summary.json as the local loop.
- Data-parallel (`--workers N`, N > 1): each split trains through Ray Train's TorchTrainer on N
  workers (gloo on CPUs, NCCL with `--gpus-per-worker`). Every worker runs `train_split` as one
  rank of a DistributedDataParallel model: its share of every epoch's shuffled episodes,
  `--batch-size` per worker (the effective batch is N times that), gradients averaged. Rank 0
  writes the run folder exactly as a local run does (best/, last/ in vtlog's safetensors format,
  metrics.csv, test.json), so the rest of vtlog (replay, eval, --resume) reads it unchanged.
  With a fixed seed and N, the weights are reproducible; they differ from a 1-worker run's
  (other batches).

Paths are made absolute before they travel: a Ray worker does not start in the driver's folder.
The data, the run folder and the frame cache must be on a file system every node sees.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from vtlog.atomic import staging_path_for
from vtlog.runtime import tune_allocator
from vtlog.training.cache import FrameCache, default_cache_dir
from vtlog.training.errors import TrainingError
from vtlog.training.resume import read_resume_point
from vtlog.training.splits import Split
from vtlog.training.train import DataParallel, EpochMetrics, SplitResult, TrainConfig, train_split


def absolute_paths(config: TrainConfig) -> TrainConfig:
    """The config with every path absolute, as the driver sees it: a Ray worker does not start in
    the driver's folder. The driver lists the episodes from it too, so the splits' episode paths
    are absolute as well."""
    return replace(
        config,
        data_dir=config.data_dir.resolve(),
        run_dir=config.run_dir.resolve(),
        init_from=None if config.init_from is None else config.init_from.resolve(),
        cache_dir=(config.cache_dir or default_cache_dir()).resolve(),
    )


def _threads(config: TrainConfig) -> int:
    return config.threads or 1


def _train_split_task(
    config: TrainConfig, split: Split, index: int, folder: Path, object_classes: tuple[str, ...]
) -> SplitResult:
    """One split as a Ray task: the local path's train_split on the task's CPUs."""
    import torch

    tune_allocator()
    torch.set_num_threads(_threads(config))
    assert config.cache_dir is not None
    return train_split(config, split, index, folder, object_classes, FrameCache(config.cache_dir), print)


def _rank_loop(arguments: dict[str, Any]) -> None:  # pragma: no cover - runs in Ray Train's workers
    """Ray Train's loop on every worker: one rank of the split's data-parallel training."""
    import ray.train
    import torch

    config: TrainConfig = arguments["config"]
    context = ray.train.get_context()
    tune_allocator()
    torch.set_num_threads(_threads(config))
    parallel = DataParallel(context.get_world_rank(), context.get_world_size())
    if config.device.startswith("cuda"):
        config = replace(config, device=f"cuda:{context.get_local_rank()}")
    assert config.cache_dir is not None
    train_split(
        config, arguments["split"], arguments["index"], arguments["folder"], arguments["object_classes"],
        FrameCache(config.cache_dir), _write_line, parallel,
    )  # fmt: skip


def _write_line(line: str) -> None:  # pragma: no cover - runs in Ray Train's workers
    """A line to the worker's stdout, which Ray forwards to the driver. Not print: Ray Train
    patches print in its workers to log and also write each line, so every line came twice."""
    import sys

    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _data_parallel_split(
    config: TrainConfig, split: Split, index: int, folder: Path, object_classes: tuple[str, ...],
    echo: Callable[[str], None],
) -> SplitResult:  # fmt: skip
    """One split trained by TorchTrainer on `config.ray_workers` workers; read back from the run
    folder rank 0 wrote."""
    from ray.train import FailureConfig, RunConfig, ScalingConfig
    from ray.train.torch import TorchConfig, TorchTrainer

    use_gpu = config.gpus_per_worker > 0
    resources: dict[str, float] = {"CPU": float(_threads(config))}
    if use_gpu:
        resources["GPU"] = config.gpus_per_worker
    folder.mkdir(parents=True, exist_ok=True)
    storage = staging_path_for(folder, "ray-train")  # Ray Train's own records, removed after
    echo(f"{split.name}: training on {config.ray_workers} Ray Train workers")
    trainer = TorchTrainer(
        _rank_loop,
        train_loop_config={
            "config": config, "split": split, "index": index, "folder": folder, "object_classes": object_classes,
        },
        torch_config=TorchConfig(backend="nccl" if use_gpu else "gloo"),
        scaling_config=ScalingConfig(
            num_workers=config.ray_workers, use_gpu=use_gpu, resources_per_worker=resources
        ),
        run_config=RunConfig(
            name=f"vtlog-{split.name}", storage_path=str(storage), failure_config=FailureConfig(max_failures=0)
        ),
    )  # fmt: skip
    try:
        result = trainer.fit()
    except Exception as err:  # Ray Train wraps a worker's error; give back its message
        raise TrainingError(f"split {split.name}: data-parallel training on Ray failed: {err}") from err
    finally:
        shutil.rmtree(storage, ignore_errors=True)
    if getattr(result, "error", None) is not None:
        raise TrainingError(f"split {split.name}: data-parallel training on Ray failed: {result.error}")
    return split_result_from_folder(split.name, folder)


def split_result_from_folder(name: str, folder: Path) -> SplitResult:
    """A finished split's SplitResult from what it wrote: the history and best epoch from the
    training state in last/, the test score from test.json."""
    import json

    from vtlog.models.checkpoint import read_checkpoint_config
    from vtlog.training.evaluate import EvalResult

    last = folder / "last"
    resumed = read_resume_point(last, read_checkpoint_config(last).training)
    if resumed is None:
        raise TrainingError(f"split {name}: the workers wrote no complete last checkpoint", path=folder)
    state = resumed[0]
    result = SplitResult(name, folder, folder / "best", last, [EpochMetrics(**row) for row in state.history],
                         state.best_epoch, state.best_val_accuracy)  # fmt: skip
    test = folder / "test.json"
    if test.is_file():
        result.test = EvalResult(**json.loads(test.read_text()))
    return result


def train_splits_on_ray(
    config: TrainConfig,
    splits: Sequence[Split],
    object_classes: tuple[str, ...],
    folders: Sequence[Path],
    echo: Callable[[str], None],
) -> list[SplitResult]:
    """Every split of the run on Ray, results in split order (see the module)."""
    from vtlog.executors import ray_map, ray_session

    # No progress bars in the workers: they would interleave in the driver's log.
    config = replace(absolute_paths(config), progress=False)
    folders = [folder.resolve() for folder in folders]
    with ray_session(config.executor.ray_address):
        if config.ray_workers > 1:
            return [
                _data_parallel_split(config, split, index, folder, object_classes, echo)
                for index, (split, folder) in enumerate(zip(splits, folders, strict=True))
            ]
        echo(f"training {len(splits)} split(s) as Ray tasks, {_threads(config)} CPU(s) each")
        jobs = [(config, split, index, folder, object_classes) for index, (split, folder) in
                enumerate(zip(splits, folders, strict=True))]  # fmt: skip
        results = []
        for result in ray_map(_train_split_task, jobs, cpus_per_job=_threads(config)):
            echo(
                f"{result.name}: done (best epoch {result.best_epoch}, val accuracy {result.best_val_accuracy:.3f})"
            )
            results.append(result)
        return results


__all__ = ["absolute_paths", "split_result_from_folder", "train_splits_on_ray"]
