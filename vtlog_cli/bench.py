"""`vtlog bench ...`: side-by-side benchmarks; each subcommand lives in its own module."""

from __future__ import annotations

import click


@click.group()
def bench() -> None:
    """Benchmarks that measure vtlog against a baseline in the same run."""
