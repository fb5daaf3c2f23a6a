"""`vtlog bench scale` times convert and replay locally and on Ray at 1 and 2 workers, Ray's own
overhead, and finds every run's outputs identical to the local one-worker run's.

The bench starts a local Ray, so it runs in a process of its own (as tests/executors does): what
Ray's C++ core does when that process's session ends cannot end the whole test run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from itertools import product
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the Ray executor needs the ray extra: pip install 'vtlog[ray]'")

REPO = Path(__file__).resolve().parents[2]
BENCH = "from vtlog_cli.main import cli; cli()"


def test_bench_scale_reports_every_rate_the_overhead_and_identical_outputs(tmp_path: Path) -> None:
    out = tmp_path / "out"
    environment = {**os.environ, "HOME": str(tmp_path), "PYTHONUNBUFFERED": "1"}
    child = subprocess.run(
        [sys.executable, "-c", BENCH, "bench", "scale", "--episodes", "2", "-o", str(out)],
        cwd=REPO, env=environment, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    output = child.stdout + child.stderr
    assert (out / "scale.json").is_file(), output[-6000:]
    report = json.loads((out / "scale.json").read_text())

    rows = {(r["stage"], r["executor"], r["workers"]): r for r in report["rows"]}
    assert set(rows) == set(product(("convert", "replay"), ("local", "ray"), (1, 2)))
    for row in rows.values():
        assert row["episodes"] == 2 and row["seconds"] > 0 and row["episodes_per_s"] > 0
        # The CPU of local runs only: Ray's workers are not the bench's children.
        assert (row["cpu_s"] > 0) if row["executor"] == "local" else row["cpu_s"] is None
    assert min(report["cpu_per_episode_s"].values()) > 0
    assert report["identical"] == {"convert": True, "replay": True}
    ray = report["ray"]
    assert ray["start_s"] > 0 and ray["actor_start_s"] > 0
    assert min(ray["task_ms"], ray["serial_task_ms"], ray["actor_call_ms"]) > 0
    assert report["usable_cpus"] >= 1 and report["cpu_model"]

    assert "episodes/s" in child.stdout and "byte-identical to local x1" in child.stdout, output[-6000:]
    assert child.stdout.startswith("$ vtlog bench scale --episodes 2")
    assert "convert on ray with 2 worker(s)" in child.stderr  # progress goes to stderr
    if child.returncode != 0:
        warnings.warn(
            f"the bench's report is complete but its process exited with {child.returncode} as its Ray "
            f"session ended; its last output:\n{output[-3000:]}",
            stacklevel=1,
        )
