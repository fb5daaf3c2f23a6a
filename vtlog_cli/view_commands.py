"""`vtlog view` (a Rerun recording of episodes, or the Foxglove layout) and `vtlog plot`."""

from __future__ import annotations

from pathlib import Path

import click

from vtlog.errors import VtlogError
from vtlog.replay.rules import RULES


@click.command()
@click.argument("paths", nargs=-1, type=click.Path(path_type=Path))
@click.option(
    "--save",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Write the Rerun recording to this .rrd (no viewer needed).",
)
@click.option("--spawn", is_flag=True, help="Start the Rerun viewer and stream the recording to it.")
@click.option(
    "--web", is_flag=True, help="Serve the recording to a web browser and print the URL (until Ctrl-C)."
)
@click.option(
    "--bind",
    default="127.0.0.1",
    show_default=True,
    help="--web: address the recording is served on; 0.0.0.0 lets other machines connect.",
)
@click.option(
    "--port", "grpc_port", type=click.IntRange(1, 65535), help="--web: gRPC port (default: a free one)."
)
@click.option(
    "--web-port", type=click.IntRange(1, 65535), help="--web: HTTP port of the viewer (default: a free one)."
)
@click.option(
    "--foxglove-layout",
    "foxglove_layout",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Write vtlog's Foxglove layout (import it in Foxglove, then open an episode).",
)
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def view(
    paths: tuple[Path, ...],
    save: Path | None,
    spawn: bool,
    web: bool,
    bind: str,
    grpc_port: int | None,
    web_port: int | None,
    foxglove_layout: Path | None,
    no_progress: bool,
) -> None:
    """Show episodes (files or folders) in Rerun: images by phase, depth, signals, label, decisions.

    With neither --save, --spawn nor --web the recording is saved to ./vtlog-view.rrd. --web serves
    it to a browser (headless machines too) and prints the URL to open.
    """
    if foxglove_layout is not None:
        from vtlog.viz.foxglove_layout import write_foxglove_layout

        write_foxglove_layout(foxglove_layout)
        click.echo(f"wrote Foxglove layout {foxglove_layout} (Foxglove: Layouts > Import from file)")
    if not paths:
        if foxglove_layout is None:
            raise VtlogError("give episode files or folders to view, or --foxglove-layout OUT.json")
        return
    if web:
        if save is not None or spawn:
            raise click.UsageError("--web serves the recording itself; leave out --save and --spawn")
        _serve(paths, bind, grpc_port, web_port, progress=not no_progress)
        return
    if (grpc_port, web_port, bind) != (None, None, "127.0.0.1"):
        raise click.UsageError("--bind, --port and --web-port only apply with --web")
    from vtlog.viz.rerun_recording import write_recording

    result = write_recording(list(paths), save=save, spawn=spawn, progress=not no_progress)
    if result.output is not None:
        click.echo(
            f"wrote {result.output} ({len(result.episodes)} episodes); open it with: rerun {result.output}"
        )
    else:
        click.echo(f"streamed {len(result.episodes)} episodes to the Rerun viewer")


def _serve(
    paths: tuple[Path, ...], bind: str, grpc_port: int | None, web_port: int | None, progress: bool
) -> None:
    import time

    from vtlog.viz.web_viewer import serve_recording

    served = serve_recording(
        list(paths), bind=bind, grpc_port=grpc_port, web_port=web_port, progress=progress
    )
    click.echo(f"serving {len(served.episodes)} episodes; open in a browser:\n  {served.url}")
    click.echo(served.tunnel_hint())
    click.echo("Ctrl-C to stop")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        served.close()
        click.echo("stopped")


@click.group()
def plot() -> None:
    """Plots of replay runs (PNG)."""


@plot.command("thresholds")
@click.argument("replay_out", type=click.Path(path_type=Path, exists=True))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path, dir_okay=False),
    help="PNG to write (default: REPLAY_OUT/thresholds.png).",
)
@click.option(
    "--rule",
    type=click.Choice(RULES),
    help="Which rule's choices to count (default: the rule the run wrote).",
)
def plot_thresholds(replay_out: Path, output: Path | None, rule: str | None) -> None:
    """How often each candidate threshold was chosen per object class in a `vtlog replay` run."""
    from vtlog.viz.threshold_histogram import load_chosen_thresholds, plot_threshold_histogram

    chosen = load_chosen_thresholds(replay_out, rule)
    if output is None:
        output = (replay_out if replay_out.is_dir() else replay_out.parent) / "thresholds.png"
    plot_threshold_histogram(chosen, output)
    click.echo(
        f"wrote {output} ({chosen.episodes} episodes, {len(chosen.by_class)} classes, rule {chosen.rule})"
    )
