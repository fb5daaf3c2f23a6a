"""`vtlog inspect`: what a conversion would make of a source, before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import click

from converters.topic_map import SPLITS


@click.command()
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--topic-map",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="YAML topic map for rosbag sources.",
)
@click.option(
    "--split", type=click.Choice(SPLITS), default=None, help="How bags are cut into grasps (default auto)."
)
@click.option("--salvage", is_flag=True, help="Read bags cut short for their complete messages.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per source instead of text.")
def inspect(
    sources: tuple[Path, ...], topic_map: Path | None, split: str | None, salvage: bool, as_json: bool
) -> None:
    """Show, for datasets or bags (SOURCES), the format, the topics with their types, rates, jitter,
    gaps and header-stamp to bag-time offsets, which topic fills which role, the grasps a conversion
    would make and why, and every problem found. Nothing is written. Exits 1 when a source, or a
    grasp of it, would not convert."""
    from converters.source_report import inspect_sources

    failing = 0
    for source in sources:
        for report in inspect_sources(source, topic_map=topic_map, split=split, salvage=salvage):
            failing += bool(report.failing)
            if as_json:
                click.echo(json.dumps(report.as_dict(), sort_keys=True))
            else:
                click.echo("\n".join(report.lines()))
    if failing:  # a script can stop before converting what would not convert
        raise click.ClickException(f"{failing} source(s) would not convert as they are (see their problems)")
