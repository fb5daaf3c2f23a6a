"""`vtlog bench load`: training-loader samples/s, vtlog's cached dataset vs the reference loader."""

from __future__ import annotations

from pathlib import Path

import click

from vtlog.benchmarks.loading import run_load_benchmark
from vtlog_cli.errors import reports_errors


@click.command("load")
@click.argument("source", required=False, type=click.Path(path_type=Path, exists=True, file_okay=False))
@click.option(
    "--episodes-dir",
    type=click.Path(path_type=Path, exists=True, file_okay=False),
    default=None,
    help="SOURCE already converted (else it is converted into a temporary folder).",
)
@click.option(
    "--episodes", default=12, show_default=True, help="Grasps to synthesize when no SOURCE is given."
)
@click.option("--epochs", default=3, show_default=True, help="Epochs per loader.")
@click.option("--workers", default=0, show_default=True, help="DataLoader worker processes.")
@click.option("--batch-size", default=4, show_default=True)
@reports_errors
def bench_load(
    source: Path | None, episodes_dir: Path | None, episodes: int, epochs: int, workers: int, batch_size: int
) -> None:
    """Samples/s of a fruit dataset (SOURCE, gtlidar-fruit layout; synthesized if omitted): the
    reference's cv2.imread-per-sample loader and vtlog's episode dataset with its frame cache."""
    click.echo(
        "vtlog bench load: reference loader (cv2.imread of 32 PNGs per sample) vs vtlog (episodes + frame cache)"
    )
    result = run_load_benchmark(
        source, episodes_dir, episodes=episodes, epochs=epochs, workers=workers, batch_size=batch_size
    )
    click.echo(result.table())
