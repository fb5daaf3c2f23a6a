"""How the CLI reports failures: one form for every command.

A `VtlogError` raised anywhere below a command becomes one `Error: ...` line naming the file and
what is wrong, exit code 1 (the group does this, `vtlog_cli.main.VtlogGroup`). A command whose
work partly failed (some episodes did not convert, some files are invalid) says what it did and
ends with `CommandFailed`: one `Error:` line saying how much failed.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator

import click


class CommandFailed(click.ClickException):
    """Part of a command's work failed: the message says how much; the exit code is 1 unless the
    command documents its own."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code  # type: ignore[misc]  # click reads it from the instance


@contextlib.contextmanager
def echo_warnings(*categories: type[Warning]) -> Iterator[None]:
    """Warnings of `categories` raised in the block become `warning: ...` lines on stderr, said
    when the block ends (before the command's summary); other warnings are shown as Python
    shows them."""
    recorded: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            recorded = caught
            for category in categories:
                warnings.simplefilter("always", category)
            yield
    finally:
        # Outside the recording block: inside it, showwarning appends to the very list being
        # read, so one foreign warning grew it without end (a paper-size bench ran out of memory).
        for item in recorded:
            if issubclass(item.category, categories):
                click.echo(f"warning: {item.message}", err=True)
            else:  # not ours to reformat: shown as Python would
                warnings.showwarning(item.message, item.category, item.filename, item.lineno)
