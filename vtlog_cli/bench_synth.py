"""`vtlog bench synth`: rendering cost against the image-encoding floor, side by side."""

from __future__ import annotations

import click

from vtlog.errors import VtlogError
from vtlog.sim.bench import run_synth_benchmark


@click.command("synth")
@click.option("--kind", type=click.Choice(["fruit", "slip"]), default="fruit", show_default=True)
@click.option("--episodes", default=12, show_default=True, type=click.IntRange(min=1))
@click.option("--jobs", default=2, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True)
@click.option("--repeats", default=3, show_default=True, type=click.IntRange(min=1), help="Interleaved runs.")
def bench_synth(kind: str, episodes: int, jobs: int, seed: int, repeats: int) -> None:
    """Time encoding pre-rendered frames and depth maps vs the full synth; print both and the ratio."""
    click.echo(
        "vtlog bench synth: (a) encode+write pre-rendered frames and depth maps, (b) full synth, same pool"
    )
    try:
        result = run_synth_benchmark(kind=kind, episodes=episodes, jobs=jobs, seed=seed, repeats=repeats)
    except VtlogError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(result.table())
