"""The Ray executor's cases (tests/executors/ray_cases.py) in a pytest process of their own.

A local Ray session ends when its process does; on a loaded CI machine that ending once took
the whole test run with it, silently, after every Ray case had passed, and once a child died
in the middle of a case without a word (no failure, no traceback: Ray's C++ core leaving
through _exit, or the kernel's kill). Run apart:
- a case that fails still fails this test, with the child's output;
- a child that dies on its way out after its cases passed is reported as a warning with Ray's
  last words, not as a lost run;
- a child that dies between cases (no case failed) is diagnosed (exit status or signal, the
  tails of that Ray session's logs) and the cases it had not reported run once more in a fresh
  child; they must all pass there, and the first child's death is reported as a warning.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the Ray executor needs the ray extra: pip install 'vtlog[ray]'")

REPO = Path(__file__).resolve().parents[2]
CASES = Path(__file__).with_name("ray_cases.py")
EXPECTED_CASES = 11
RAY_LOGS = ("raylet.out", "raylet.err", "gcs_server.out", "gcs_server.err", "python-core-driver-*.log")
LOG_TAIL_LINES = 15
CHILD_TIMEOUT_S = 800


@dataclass(frozen=True)
class ChildRun:
    returncode: int
    output: str
    statuses: dict[str, str]
    ray_logs: str

    @property
    def how_it_ended(self) -> str:
        if self.returncode < 0:
            return f"killed by {signal.Signals(-self.returncode).name}"
        return f"exit status {self.returncode}"


def ray_log_tails(ray_temp: Path) -> str:
    """The last lines of the Ray session's own logs under `ray_temp` (where the child's Ray
    wrote them, RAY_TMPDIR), which say why a raylet, GCS or driver went away."""
    parts = []
    for pattern in RAY_LOGS:
        for log in sorted(ray_temp.glob(f"ray/session_*/logs/{pattern}")):
            lines = log.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:]
            if lines:
                parts.append(f"--- {log.name}:\n" + "\n".join(lines))
    return "\n".join(parts) or "(Ray left no logs)"


def run_cases(deselect: list[str]) -> ChildRun:
    """The cases, less `deselect`, in a fresh pytest process with a Ray temp folder of its own."""
    # a short path: Ray's unix sockets live below it and a socket path has at most 107 bytes
    ray_temp = Path(tempfile.mkdtemp(prefix="vtray"))
    try:
        environment = {**os.environ, "PYTHONUNBUFFERED": "1", "RAY_TMPDIR": str(ray_temp)}
        case_file = str(CASES.relative_to(REPO))
        command = [sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", case_file]
        for name in deselect:
            command += ["--deselect", f"{case_file}::{name}"]
        child = subprocess.run(
            command, cwd=REPO, env=environment, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S
        )
        statuses = dict(re.findall(r"ray_cases\.py::(\w+) (PASSED|FAILED|ERROR|SKIPPED)", child.stdout))
        return ChildRun(child.returncode, child.stdout + child.stderr, statuses, ray_log_tails(ray_temp))
    finally:
        shutil.rmtree(ray_temp, ignore_errors=True)


def describe(run: ChildRun) -> str:
    return f"the child ended with {run.how_it_ended}; its last output:\n{run.output[-5000:]}\nRay's logs:\n{run.ray_logs}"


@pytest.mark.timeout(2 * CHILD_TIMEOUT_S + 60)  # a second child may be needed
def test_the_ray_cases_pass_in_a_process_of_their_own() -> None:
    first = run_cases(deselect=[])
    failed = {name: status for name, status in first.statuses.items() if status != "PASSED"}
    assert not failed, f"Ray cases did not pass: {failed}\n{describe(first)}"
    statuses = dict(first.statuses)
    if len(statuses) < EXPECTED_CASES:
        assert first.returncode != 0, f"the child exited cleanly with cases unreported\n{describe(first)}"
        second = run_cases(deselect=list(statuses))
        statuses.update(second.statuses)
        assert len(statuses) == EXPECTED_CASES and set(statuses.values()) == {"PASSED"}, (
            f"after the first child died ({first.how_it_ended}) the rest were run again and did not all "
            f"pass: {second.statuses}\nfirst child: {describe(first)}\nsecond child: {describe(second)}"
        )
        warnings.warn(
            f"the first child died between Ray cases ({describe(first)}); the {len(second.statuses)} it had "
            "not reported passed in a second child",
            stacklevel=1,
        )
    elif first.returncode != 0:
        warnings.warn(
            f"every Ray case passed but their process ended with {first.how_it_ended} as its Ray session "
            f"ended; {describe(first)}",
            stacklevel=1,
        )
