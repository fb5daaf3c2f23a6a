"""`vtlog replay`: the robot's safe-force decision reproduced offline on recorded episodes."""

from __future__ import annotations

from pathlib import Path

import click

from vtlog.episode.contract import DEFAULT_THRESHOLDS
from vtlog.errors import VtlogError
from vtlog.replay.rules import DEFAULT_MARGIN, DEFAULT_RULE, LEARNED_MARGIN, RULE_REQUESTS
from vtlog_cli.errors import CommandFailed, echo_warnings
from vtlog_cli.executor_options import executor_choice, executor_options


@click.command()
@click.argument("data", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--model",
    "model",
    required=True,
    help="Model family (vivit, timesformer, cnn_lstm: the most recent checkpoint vtlog trained) or a checkpoint path.",
)
@click.option(
    "--checkpoint", type=click.Path(path_type=Path), help="Checkpoint to use (overrides the family's latest)."
)
@click.option(
    "-o",
    "--output",
    "out_dir",
    type=click.Path(path_type=Path, file_okay=False),
    default=Path("replay-out"),
    show_default=True,
    help="Folder for the replayed episode copies and the report.",
)
@click.option(
    "--thresholds",
    default=DEFAULT_THRESHOLDS,
    show_default=True,
    help="Candidate thresholds: start:stop:step (inclusive) or a list 4,5,6.5.",
)
@click.option(
    "--rule",
    type=click.Choice(RULE_REQUESTS),
    default=DEFAULT_RULE,
    show_default=True,
    help="Decision rule written to /replay/decision (the report compares them all); auto: the network's "
    "interval for a checkpoint whose network reads touch (the concept head), the tactile rule for others.",
)
@click.option(
    "--margin",
    type=click.FloatRange(0.0, 1.0),
    default=None,
    help=f"interval, blend and tactile rules: no decision when p(safe) is below this (at the interval head's "
    f"centre, or the blend's or the tactile readout's best candidate [{LEARNED_MARGIN}]; the paper head's safe run's mean "
    f"[{DEFAULT_MARGIN}]).",
)
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option(
    "--precision", type=click.Choice(["auto", "fp32", "bf16"]), default="auto", show_default=True,
    help="auto: bf16 where the device computes it natively (CPU with AMX or AVX512-BF16, CUDA with "
    "bf16), else fp32; the report says which and why. bf16: encoders in bf16 (slower than fp32 where "
    "emulated: a warning says by how much); a ViViT's weights are first rounded with error feedback "
    "calibrated on the run's first 4 episodes (named in the report).",
)  # fmt: skip
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes (each loads the model; default 1); with --executor ray, Ray actors (default: one "
    "per CPU of the cluster).",
)
@click.option(
    "--truth",
    type=click.Path(path_type=Path, dir_okay=False),
    help="A simulator truth sidecar (vtlog_truth.json) to score decisions against; found automatically through the conversion manifest.",
)
@click.option("--force", is_flag=True, help="Replace replayed copies that already exist in OUTPUT.")
@executor_options
def replay(
    data: tuple[Path, ...], model: str, checkpoint: Path | None, out_dir: Path, thresholds: str, rule: str,
    margin: float | None, device: str, precision: str, jobs: int | None, truth: Path | None, force: bool, executor: str,
    ray_address: str | None,
) -> None:  # fmt: skip
    """Replay episodes through a trained grasp model: decisions, report, annotated copies."""
    from vtlog.models.precision import Bf16EmulatedWarning
    from vtlog.replay.engine import replay_episodes
    from vtlog.replay.report import policy_summary_line, write_report
    from vtlog.replay.rules import parse_thresholds

    with echo_warnings(Bf16EmulatedWarning):
        result = replay_episodes(
            list(data), model=model, checkpoint=str(checkpoint) if checkpoint else None, out_dir=out_dir,
            thresholds=parse_thresholds(thresholds), rule=rule, margin=margin, device=device,
            precision=precision, jobs=jobs, overwrite=force, executor=executor_choice(executor, ray_address),
        )  # fmt: skip
    if not result.episodes and not result.failures:
        raise VtlogError("no episodes to replay")
    summary = write_report(result, out_dir, truth)
    overall = summary.overall
    click.echo(
        f"replayed {len(result.episodes)} episodes with {Path(result.checkpoint)} ({result.model}, {rule} rule)"
    )
    click.echo(
        f"  precision: {result.precision} (asked: {result.precision_requested}; {result.precision_reason})"
    )
    if overall.get("outcome_accuracy") is not None:
        click.echo(f"  outcome accuracy at the recorded threshold: {100 * overall['outcome_accuracy']:.1f}%")
    if "policies" in overall:
        click.echo(f"  {policy_summary_line(overall['policies'])}")
    click.echo(
        f"  median decision latency {overall['median_latency_ms']:.1f} ms"
        if overall.get("median_latency_ms")
        else ""
    )
    click.echo(
        f"  report: {out_dir / 'report.md'}  (also decisions.csv, report.json); episodes: {out_dir / 'episodes'}"
    )
    for failure in result.failures:
        click.echo(f"skipped {failure.episode}: {failure.reason}", err=True)
    if result.failures:
        raise CommandFailed(
            f"{len(result.failures)} of {len(result.failures) + len(result.episodes)} episodes skipped"
        )
