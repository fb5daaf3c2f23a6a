"""The `vtlog` command group. Commands only parse arguments and call library functions."""

from __future__ import annotations

import click

from vtlog import __version__
from vtlog_cli.analysis_commands import attention, noise
from vtlog_cli.bench import bench
from vtlog_cli.bench_convert import bench_convert
from vtlog_cli.bench_decision import decision as bench_decision
from vtlog_cli.bench_io import bench_io
from vtlog_cli.bench_load import bench_load
from vtlog_cli.bench_synth import bench_synth
from vtlog_cli.convert_commands import convert, export
from vtlog_cli.demo_command import demo
from vtlog_cli.episode_commands import info, recover, validate
from vtlog_cli.replay_command import replay
from vtlog_cli.synth_command import synth
from vtlog_cli.train_commands import eval_command, train_command
from vtlog_cli.view_commands import plot, view


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="vtlog")
def cli() -> None:
    """vtlog: vision-tactile grasping logs as MCAP episodes (convert, validate, replay, view)."""


cli.add_command(bench)
bench.add_command(bench_io)
cli.add_command(info)
cli.add_command(validate)
cli.add_command(recover)
cli.add_command(convert)
cli.add_command(export)
bench.add_command(bench_convert)
cli.add_command(synth)
bench.add_command(bench_synth)
bench.add_command(bench_decision)
cli.add_command(replay)
cli.add_command(train_command)
cli.add_command(eval_command)
bench.add_command(bench_load)
cli.add_command(view)
cli.add_command(plot)
cli.add_command(noise)
cli.add_command(attention)
cli.add_command(demo)
