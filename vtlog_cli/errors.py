"""How the CLI reports library errors: one line naming the file and what is wrong."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from typing import ParamSpec, TypeVar

import click

from vtlog.errors import VtlogError

P = ParamSpec("P")
R = TypeVar("R")


@contextmanager
def reported_errors() -> Iterator[None]:
    """Turn a VtlogError into a clean `Error: ...` line and exit code 1."""
    try:
        yield
    except VtlogError as err:
        raise click.ClickException(str(err)) from err


def reports_errors(command: Callable[P, R]) -> Callable[P, R]:
    """Decorator form of `reported_errors` for click commands."""

    @wraps(command)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with reported_errors():
            return command(*args, **kwargs)

    return wrapper
