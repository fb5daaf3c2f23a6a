"""The Ray executor's cases (tests/executors/ray_cases.py) in a pytest process of their own.

A local Ray session ends when its process does; on a loaded CI machine that ending once took
the whole test run with it, silently, after every Ray case had passed. Run apart, a case that
fails still fails this test (with the child's output), and a child that dies on its way out
after its cases passed is reported as a warning with Ray's last words, not as a lost run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the Ray executor needs the ray extra: pip install 'vtlog[ray]'")

REPO = Path(__file__).resolve().parents[2]
CASES = Path(__file__).with_name("ray_cases.py")
EXPECTED_CASES = 11


def test_the_ray_cases_pass_in_a_process_of_their_own() -> None:
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    child = subprocess.run(
        [sys.executable, "-m", "pytest", "-v", "-p", "no:cacheprovider", str(CASES.relative_to(REPO))],
        cwd=REPO, env=environment, capture_output=True, text=True, timeout=800,
    )  # fmt: skip
    output = child.stdout + child.stderr
    statuses = dict(re.findall(r"ray_cases\.py::(\w+) (PASSED|FAILED|ERROR|SKIPPED)", child.stdout))
    assert len(statuses) == EXPECTED_CASES and set(statuses.values()) == {"PASSED"}, output[-6000:]
    if child.returncode != 0:
        warnings.warn(
            f"every Ray case passed but their process exited with {child.returncode} as its Ray session "
            f"ended; its last output:\n{output[-3000:]}",
            stacklevel=1,
        )
