"""`vtlog demo`: the main job, on a built-in simulated sample."""

from __future__ import annotations

import math
from pathlib import Path

import click


def _pct(value: float | None) -> str:
    return "–" if value is None or math.isnan(value) else f"{100 * value:.1f}%"


@click.command()
@click.option(
    "-o",
    "--output",
    "out_dir",
    type=click.Path(path_type=Path, file_okay=False),
    default=Path("vtlog-demo"),
    show_default=True,
    help="Folder for everything the demo writes.",
)
@click.option(
    "--quick",
    is_flag=True,
    help="A smaller run: 36 fruit grasps (the full run: 120), 8 epochs (about 2 minutes on 2 cores); figures are noisier.",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--jobs",
    type=int,
    default=2,
    show_default=True,
    help="Worker processes for simulation, conversion and replay.",
)
@click.option("--force", is_flag=True, help="Replace OUTPUT if it is not empty.")
@click.option(
    "--keep-sources",
    is_flag=True,
    help="Keep the simulated source folders (by default only their truth is kept: the episodes hold every source byte).",
)
@click.option("--no-progress", is_flag=True, help="No progress bars.")
def demo(
    out_dir: Path, quick: bool, seed: int, jobs: int, force: bool, keep_sources: bool, no_progress: bool
) -> None:
    """Simulate, convert, train, replay, test noise, roll out attention, and report."""
    from converters.pipeline import convert_all
    from vtlog.demo.run import run_demo
    from vtlog.replay.report import paired_summary_line, policy_summary_line

    result = run_demo(
        out_dir, convert_all, quick=quick, seed=seed, jobs=jobs, force=force, keep_sources=keep_sources,
        echo=click.echo, progress=not no_progress,
    )  # fmt: skip
    f = result.figures
    click.echo("")
    click.echo(f"report: {result.report}")
    click.echo(
        f"  outcome accuracy: held-out grasps {_pct(f['test_outcome_accuracy'])}, "
        f"unseen {f['unseen_class']} {_pct(f['unseen_outcome_accuracy'])} (chance 33.3%)"
    )
    for group, title in (("held_out_seen", "held-out grasps"), ("unseen", f"unseen {f['unseen_class']}")):
        if group in f.get("policies", {}):
            click.echo(f"  {title}: {policy_summary_line(f['policies'][group])}")
        if group in f.get("paired", {}):
            click.echo(f"    {paired_summary_line(f['paired'][group])}")
    click.echo(f"episodes: {result.episodes_dir}")
    click.echo(f"plots:    {', '.join(str(p) for p in result.plots)}")
    click.echo("open it:")
    if result.recording:
        click.echo(f"  rerun {result.recording}")
    click.echo(
        f"  Foxglove: open the files in {result.out_dir / 'replay' / 'episodes'} and import the layout {result.foxglove_layout}"
    )
    click.echo(f"finished in {f['wall_seconds']} s")
