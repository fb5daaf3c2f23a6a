"""`vtlog bench decision`: the reference threshold sweep vs vtlog's embed-once sweep."""

from __future__ import annotations

import os
import shlex
import sys

import click

from vtlog.decision_bench import ALLOCATOR_ENV, allocator_controlled, format_report, run_decision_bench
from vtlog.models.presets import FAMILIES, PRESET_NAMES

_REEXEC_GUARD = "VTLOG_BENCH_REEXEC"


@click.command("decision")
@click.option("--preset", type=click.Choice(PRESET_NAMES), default="paper", show_default=True)
@click.option("--model", "family", type=click.Choice(FAMILIES), default="vivit", show_default=True)
@click.option("--episodes", type=click.IntRange(min=1), default=3, show_default=True, help="Timed episodes.")
@click.option("--repeats", type=click.IntRange(min=1), default=1, show_default=True, help="Timings each.")
@click.option(
    "--agreement-episodes",
    type=click.IntRange(min=1),
    default=100,
    show_default=True,
    help="Episodes for the bf16-vs-fp32 decision agreement (not timed).",
)
@click.option(
    "--dataset-episodes",
    type=click.IntRange(min=0),
    default=8,
    show_default=True,
    help="Simulated episodes for the whole-dataset replay rate (0: skip).",
)
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def decision(
    preset: str,
    family: str,
    episodes: int,
    repeats: int,
    agreement_episodes: int,
    dataset_episodes: int,
    device: str,
    seed: int,
) -> None:
    """Time a 13-candidate threshold decision: the reference way vs vtlog's way (fp32 and bf16)."""
    if not allocator_controlled() and not os.environ.get(_REEXEC_GUARD):
        # glibc reads these only at start-up, so run again with them set.
        env = {**os.environ, **ALLOCATOR_ENV, _REEXEC_GUARD: "1"}
        argv = [sys.executable, "-c", "from vtlog_cli.main import cli; cli()", *sys.argv[1:]]
        sys.stdout.flush()
        os.execve(sys.executable, argv, env)
    command = "vtlog " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    result = run_decision_bench(
        family,  # type: ignore[arg-type]
        preset,
        episodes=episodes,
        repeats=repeats,
        agreement_episodes=agreement_episodes,
        device=device,
        seed=seed,
        progress=lambda msg: click.echo(msg, err=True),
        dataset_episodes=dataset_episodes,
    )
    for line in format_report(result, command):
        click.echo(line)
