"""`vtlog_cli.errors.echo_warnings`: vtlog's warnings as `warning:` lines, every other warning shown
once as Python shows it, and the block always ends."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from vtlog.models.precision import Bf16EmulatedWarning
from vtlog_cli.errors import echo_warnings


def test_own_warnings_become_warning_lines(capsys: pytest.CaptureFixture[str]) -> None:
    import warnings

    with echo_warnings(Bf16EmulatedWarning):
        warnings.warn("bf16 is emulated here", Bf16EmulatedWarning, stacklevel=1)
        warnings.warn("bf16 is emulated here", Bf16EmulatedWarning, stacklevel=1)  # "always": both said
    assert capsys.readouterr().err.count("warning: bf16 is emulated here") == 2


def test_a_foreign_warning_is_shown_once_and_the_block_ends() -> None:
    # In a child with a time limit: the old code appended to the list it was reading, forever.
    script = textwrap.dedent(
        """
        import warnings
        from vtlog.models.precision import Bf16EmulatedWarning
        from vtlog_cli.errors import echo_warnings
        with echo_warnings(Bf16EmulatedWarning):
            warnings.warn("a library's own deprecation note", UserWarning, stacklevel=1)
        print("ended")
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ended"
    assert done.stderr.count("a library's own deprecation note") == 1
    assert "UserWarning" in done.stderr
