"""`vtlog bench convert`: conversion time against the floor of reading and decode-checking
every source image, side by side on the same data in one run."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import click

from vtlog.conversion import convert_sources, read_and_check_sources
from vtlog.errors import VtlogError
from vtlog_cli.errors import reported_errors


def _synthesize(dest: Path, episodes: int) -> Path:
    try:
        from vtlog.sim import synthesize
    except ImportError as err:
        raise VtlogError("the simulator (vtlog.sim) is unavailable; pass a dataset PATH") from err
    try:
        synthesize("fruit", dest, episodes=episodes, seed=0, progress=False)
    except VtlogError:
        raise
    except Exception as err:  # the simulator is another team's code: report, don't crash
        raise VtlogError(
            f"simulating the bench dataset failed ({type(err).__name__}: {err}); pass a dataset PATH"
        ) from err
    return dest


@click.command("convert")
@click.argument("source", required=False, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--jobs", "-j", type=click.IntRange(min=1), default=2, show_default=True, help="Processes for both runs."
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=12,
    show_default=True,
    help="Fruit grasps to simulate when no SOURCE is given.",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["li2018-slip", "gtlidar-fruit"]),
    help="Source format (default: detect).",
)
def bench_convert(source: Path | None, jobs: int, episodes: int, fmt: str | None) -> None:
    """Time `vtlog convert` against reading + decode-checking every source image.

    Both use JOBS processes, one episode per task. The source is read once untimed first,
    so both timed runs see a warm page cache. Without SOURCE a fruit dataset is simulated.
    """
    with reported_errors(), tempfile.TemporaryDirectory(prefix="vtlog-bench-") as tmp:
        src = source if source is not None else _synthesize(Path(tmp) / "fruit", episodes)
        read_and_check_sources([src], fmt, jobs=jobs)  # warm-up: page cache, imports in workers
        start = time.perf_counter()
        images = read_and_check_sources([src], fmt, jobs=jobs)
        floor = time.perf_counter() - start
        out = Path(tmp) / "out"
        start = time.perf_counter()
        summary = convert_sources([src], out, fmt, jobs=jobs, force=True, progress=False)
        convert = time.perf_counter() - start
        size = sum(p.stat().st_size for p in out.rglob("*.mcap"))
        shutil.rmtree(out, ignore_errors=True)
    if not summary.ok:
        raise click.ClickException(f"conversion failed: {summary.describe()}")
    click.echo(f"source: {src}  ({len(summary.converted)} episodes, {images} images, jobs={jobs})")
    click.echo(f"floor (read + decode-check every image): {floor:8.3f} s")
    click.echo(
        f"vtlog convert (plan, check, write MCAP, manifest): {convert:8.3f} s  ({size / 1e6:.1f} MB written)"
    )
    click.echo(f"ratio convert / floor: {convert / floor:.2f}x  (target <= 1.30x)")
