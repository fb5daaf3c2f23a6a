"""`vtlog bench io`: episode write/read throughput against raw mcap, side by side."""

from __future__ import annotations

import click

from vtlog.benchmarks.episode_io import run_io_benchmark


@click.command("io")
@click.option("--episodes", default=20, show_default=True, help="Episodes written and read per pass.")
@click.option("--frames", default=60, show_default=True, help="Frames per camera per episode.")
@click.option("--frame-kib", default=64, show_default=True, help="Size of each image payload (KiB).")
@click.option("--repeats", default=5, show_default=True, help="Passes per way; the median is reported.")
def bench_io(episodes: int, frames: int, frame_kib: int, repeats: int) -> None:
    """Write and read episodes with vtlog and with the raw mcap library; print MB/s and overhead."""
    click.echo("vtlog bench io: the same payloads written and read by raw mcap and by vtlog's episode layer")
    result = run_io_benchmark(episodes=episodes, frames=frames, frame_kib=frame_kib, repeats=repeats)
    click.echo(result.table())
    click.echo("both ways fsync each file; vtlog also writes to a temporary file and renames it into place")
    click.echo("target: vtlog's layer costs at most 20% over raw mcap")
