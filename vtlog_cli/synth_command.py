"""`vtlog synth`: write a simulated dataset in a source format, with its ground truth."""

from __future__ import annotations

import click

from vtlog.sim.writer import BAG_FORMATS, CAMERA_REDUCTIONS, KINDS, STORAGES, TACTILE_RENDERERS, TAXIM_SENSORS
from vtlog_cli.executor_options import executor_choice, executor_options


@click.command("synth")
@click.option("--kind", type=click.Choice(KINDS), required=True, help="Layout to write.")
@click.option(
    "-o", "--output", "out_dir", type=click.Path(file_okay=False), required=True, help="Output folder."
)
@click.option(
    "--episodes", default=12, show_default=True, type=click.IntRange(min=1), help="Number of grasps."
)
@click.option("--classes", multiple=True, help="Object classes (repeat or comma-separate); default per kind.")
@click.option("--seed", default=0, show_default=True, help="Random seed (same seed, same bytes).")
@click.option(
    "--jobs", default=1, show_default=True, type=click.IntRange(min=1),
    help="Worker processes; with --executor ray, Ray tasks (default: two per CPU of the cluster).",
)  # fmt: skip
@click.option(
    "--storage", type=click.Choice(STORAGES), default="sqlite3", show_default=True,
    help="ROS 2 bag storage (rosbag kind).",
)  # fmt: skip
@click.option(
    "--bag-format", type=click.Choice(BAG_FORMATS), default="both", show_default=True,
    help="rosbag kind: a ROS 1 and a ROS 2 bag of the same messages per recording, or only one.",
)  # fmt: skip
@click.option(
    "--tactile-renderer", type=click.Choice(TACTILE_RENDERERS), default="vtlog", show_default=True,
    help="GelSight frames from vtlog's shading (fast) or taxim's calibrated optics (the taxim extra).",
)  # fmt: skip
@click.option(
    "--taxim-sensor", type=click.Choice(TAXIM_SENSORS), default="gelsight", show_default=True,
    help="taxim's calibration: its GelSight (domed gel) or GelSight Mini.",
)  # fmt: skip
@click.option(
    "--camera-reduction", type=click.Choice([str(n) for n in CAMERA_REDUCTIONS]), default="1", show_default=True,
    help="fruit kind: RealSense frames at 1/N of 640x480 (2: 320x240, 4: 160x120, the models' input); less to encode and store.",
)  # fmt: skip
@click.option("--force", is_flag=True, help="Replace a non-empty output folder.")
@executor_options
def synth(
    kind: str, out_dir: str, episodes: int, classes: tuple[str, ...], seed: int, jobs: int, storage: str, bag_format: str,
    tactile_renderer: str, taxim_sensor: str, camera_reduction: str, force: bool, executor: str,
    ray_address: str | None,
) -> None:  # fmt: skip
    """Simulate grasps and write them as a fruit, slip or rosbag dataset (+ vtlog_truth.json)."""
    from vtlog.sim import synthesize
    from vtlog.sim.writer import TactileOptions

    names = [name.strip() for item in classes for name in item.split(",") if name.strip()]
    report = synthesize(
        kind, out_dir, episodes=episodes, classes=names or None, seed=seed, jobs=jobs, force=force,
        storage=storage, bag_format=bag_format, tactile=TactileOptions(tactile_renderer, taxim_sensor),
        executor=executor_choice(executor, ray_address), camera_reduction=int(camera_reduction),
    )  # fmt: skip
    click.echo(
        f"wrote {report.episodes} {kind} episodes ({report.files} files, {report.bytes / 1e6:.1f} MB) "
        f"to {report.out_dir} in {report.seconds:.1f} s; truth: {report.truth_path}"
    )
