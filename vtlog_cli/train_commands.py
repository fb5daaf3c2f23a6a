"""`vtlog train` and `vtlog eval`: parse options and call vtlog.training.train / vtlog.training.evaluate."""

from __future__ import annotations

from pathlib import Path

import click

from vtlog.models.presets import FAMILIES, HEADS, PRESET_NAMES
from vtlog.training.tasks import TASKS
from vtlog_cli.executor_options import executor_choice, executor_options


@click.command("train")
@click.option("--task", type=click.Choice(TASKS), required=True, help="What to learn.")
@click.option("--model", "family", type=click.Choice(list(FAMILIES)), required=True, help="Model family.")
@click.option(
    "--data", "data_dir", type=click.Path(path_type=Path), required=True, help="Converted dataset folder."
)
@click.option("-o", "--output", "run_dir", type=click.Path(path_type=Path), required=True, help="Run folder.")
@click.option("--preset", type=click.Choice(list(PRESET_NAMES)), default=None, help="Model size [small].")
@click.option(
    "--modality", type=click.Choice(["visual", "tactile", "both"]), default=None, help="Inputs [both]."
)
@click.option(
    "--head", type=click.Choice(list(HEADS)), default=None,
    help="Grasp-outcome head: concept (the safe interval read from the touch the network's contact head sees "
    "and the class its object head sees; the default where the model reads the GelSight), interval (a "
    "per-grasp safe interval from the fused embedding) or paper (the paper's MLP).",
)  # fmt: skip
@click.option(
    "--object-loss", type=click.FloatRange(min=0), default=None,
    help="Grasp task: weight of an auxiliary object-class loss on the fused embedding "
    "[1.0 with the concept and interval heads, 0 with the paper head].",
)  # fmt: skip
@click.option(
    "--contact-loss", type=click.FloatRange(min=0), default=None,
    help="Concept head: weight of the contact head's loss (per-patch contact from the frames' own masks) [1.0].",
)  # fmt: skip
@click.option(
    "--weight-decay", type=click.FloatRange(min=0, max=10, max_open=True), default=None,
    help="AdamW weight decay [0.05 with the concept head; none (Adam) with the others].",
)  # fmt: skip
@click.option(
    "--patience", type=click.IntRange(min=1), default=None,
    help="Stop after this many epochs without a better validation score [8 with the concept head; "
    "the others run every epoch].",
)  # fmt: skip
@click.option(
    "--no-augment",
    is_flag=True,
    help="Concept head: train on the frames as recorded (no tactile gain/offset, no one-frame jitter).",
)
@click.option("--split", default=None, help="holdout:CLASS, random:K or ratio:A:B[:C] [ratio:8:1:1].")
@click.option(
    "--init-from", type=click.Path(path_type=Path), default=None, help="Start from this checkpoint."
)
@click.option("--freeze-encoders", is_flag=True, help="Train only the heads.")
@click.option("--epochs", type=click.IntRange(min=1), default=None,
              help="Epochs at most [40 with the concept head, which stops early on its validation grasps; "
              "10 with the others].")  # fmt: skip
@click.option("--batch-size", type=int, default=None, help="[4 grasp, 6 slip, 16 fruit]")
@click.option(
    "--lr", type=float, default=None, help="Adam learning rate [5e-5 paper presets, 1e-3 small/tiny]."
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda.")
@click.option(
    "--workers", type=click.IntRange(min=0), default=None,
    help="Locally: DataLoader worker processes [0]. With --executor ray: Ray Train workers per split "
    "(data-parallel, --batch-size per worker) [1: each split one Ray task, splits side by side].",
)  # fmt: skip
@click.option(
    "--gpus-per-worker", type=click.FloatRange(min=0), default=0.0, show_default=True,
    help="With --executor ray: GPUs per Ray Train worker (NCCL; use with --device cuda).",
)  # fmt: skip
@click.option(
    "--threads", type=click.IntRange(min=1), default=None,
    help="Torch threads per process [locally: the idle CPUs; on Ray: 1 per task or worker].",
)  # fmt: skip
@click.option(
    "--cache-dir", type=click.Path(path_type=Path), default=None, help="Frame cache [~/.cache/vtlog]."
)
@click.option("--force", is_flag=True, help="Overwrite a run folder that already holds a model.")
@click.option(
    "--resume", is_flag=True,
    help="Continue a run that stopped (crash, kill): each split from its last complete epoch, as if uninterrupted.",
)  # fmt: skip
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@executor_options
def train_command(
    task: str,
    family: str,
    data_dir: Path,
    run_dir: Path,
    preset: str | None,
    modality: str | None,
    head: str | None,
    object_loss: float | None,
    contact_loss: float | None,
    weight_decay: float | None,
    patience: int | None,
    no_augment: bool,
    split: str | None,
    init_from: Path | None,
    freeze_encoders: bool,
    epochs: int | None,
    batch_size: int | None,
    lr: float | None,
    seed: int,
    device: str,
    workers: int | None,
    gpus_per_worker: float,
    threads: int | None,
    cache_dir: Path | None,
    force: bool,
    resume: bool,
    no_progress: bool,
    executor: str,
    ray_address: str | None,
) -> None:
    """Train a grasp-outcome, slip-detection or fruit-class model on the episodes in --data."""
    from dataclasses import replace

    from vtlog.training.train import CONCEPT_EPOCHS, DEFAULT_EPOCHS, TrainConfig, planned_spec, train

    choice = executor_choice(executor, ray_address)
    if gpus_per_worker > 0 and not choice.is_ray:
        raise click.UsageError("--gpus-per-worker only applies with --executor ray")
    ray_workers = max(1, workers or 1) if choice.is_ray else 1
    loader_workers = 0 if choice.is_ray else (workers or 0)

    config = TrainConfig(
        task=task,  # type: ignore[arg-type]
        family=family,
        data_dir=data_dir,
        run_dir=run_dir,
        preset=preset,
        modality=modality,
        head=head,
        object_loss=object_loss,
        contact_loss=contact_loss,
        weight_decay=weight_decay,
        patience=patience,
        augment=not no_augment,
        split=split,
        init_from=init_from,
        freeze_encoders=freeze_encoders,
        epochs=epochs or DEFAULT_EPOCHS,
        batch_size=batch_size,
        lr=lr,
        seed=seed,
        device=device,
        workers=loader_workers,
        threads=threads,
        cache_dir=cache_dir,
        progress=not no_progress,
        force=force,
        resume=resume,
        executor=choice,
        ray_workers=ray_workers,
        gpus_per_worker=gpus_per_worker,
    )
    if epochs is None and task == "grasp" and planned_spec(config).head == "concept":
        config = replace(config, epochs=CONCEPT_EPOCHS)
    result = train(config, echo=click.echo)
    for split_result in result.splits:
        stopped = f", stopped after epoch {len(split_result.history)}" if split_result.stopped_early else ""
        click.echo(
            f"best: {split_result.best} (epoch {split_result.best_epoch}{stopped}); last: {split_result.last}"
        )


@click.command("eval")
@click.argument("checkpoints", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--data", "data_dir", type=click.Path(path_type=Path), required=True, help="Converted dataset folder."
)
@click.option(
    "--split", default=None, help="Score this split's test part ('all': every episode) [the run's own]."
)
@click.option(
    "--json", "json_out", type=click.Path(path_type=Path), default=None, help="Also write the scores here."
)
@click.option("--device", default="cpu", show_default=True)
@click.option("--workers", type=int, default=0, show_default=True)
@click.option("--batch-size", type=int, default=8, show_default=True)
def eval_command(
    checkpoints: tuple[Path, ...],
    data_dir: Path,
    split: str | None,
    json_out: Path | None,
    device: str,
    workers: int,
    batch_size: int,
) -> None:
    """Score checkpoints or run folders (RUN, RUN/best, RUN with split_k/) on the episodes in --data."""
    from vtlog.training.evaluate import evaluate_runs, table_one, write_json

    summaries = evaluate_runs(
        checkpoints, data_dir, split=split, device=device, workers=workers, batch_size=batch_size
    )
    for summary in summaries:
        for result in summary.splits:
            click.echo(result.table())
            click.echo("")
        if len(summary.splits) > 1:
            click.echo(
                f"{summary.run}: mean {100 * summary.mean:.1f}% ± {100 * summary.std:.1f} over {len(summary.splits)} splits"
            )
    click.echo(table_one(summaries))
    if json_out is not None:
        write_json(json_out, summaries)
        click.echo(f"wrote {json_out}")


__all__ = ["eval_command", "train_command"]
