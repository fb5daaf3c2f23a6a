"""The learned decision beats the single fixed threshold on held-out grasps (issue 16's claim):
the default head (interval, with the auxiliary object-class loss) trained on 36 simulated grasps
of five fruits, scored on the 12 held-out ones, against the fixed threshold and the per-class
table learned from the same 36 training labels. One thread, so the figures are exact.

Measured (vtlog bench learn --seeds 1 --threads 1): see SEED and the margins below; the
spread over seeds is in docs/experiments.md."""

from __future__ import annotations

from pathlib import Path

import pytest

from converters.pipeline import convert_all
from vtlog.benchmarks.learning import LearnSettings, run_learning_bench

pytestmark = pytest.mark.slow

SEED = 1


def test_the_default_head_beats_the_fixed_threshold_on_held_out_grasps(tmp_path: Path) -> None:
    bench = run_learning_bench(
        tmp_path,
        convert_all,
        seeds=[SEED],
        settings=LearnSettings(threads=1),
        echo=lambda _: None,
        progress=False,
    )
    held_out = bench.runs[0].groups["held_out_seen"]
    learned, fixed, table = (held_out[name]["success"] for name in ("interval", "fixed", "per_class"))
    print(f"seed {SEED}: learned {learned:.3f}, fixed {fixed:.3f}, per-class table {table:.3f}")
    assert held_out["interval"]["grasps"] == 12
    assert learned >= fixed + 2 / 12  # two held-out grasps more than the fixed threshold gets right
    assert learned >= table
