"""The learned decision beats the single fixed threshold on held-out grasps (issue 16's claim):
the default head (interval, with the auxiliary object-class loss) trained on 36 simulated grasps
of five fruits, scored on the 12 held-out ones, against the fixed threshold and the per-class
table learned from the same 36 training labels. One thread, so the figures are exact.

Measured (vtlog bench learn --seeds 1 --threads 1, 2-core AMD EPYC, AVX2): the blend rule (the
default decision) 9 of 12, the interval rule alone 8, the per-class table 7, the fixed threshold
6; on the 8 kiwi grasps blend 4, fixed 3. The asserts leave one grasp of room for another CPU's
float rounding; the spread over seeds is in docs/experiments.md."""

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
    blend, interval, fixed, table = (
        held_out[name]["success"] for name in ("blend", "interval", "fixed", "per_class")
    )
    print(f"seed {SEED}: blend {blend:.3f}, interval {interval:.3f}, fixed {fixed:.3f}, table {table:.3f}")
    assert held_out["blend"]["grasps"] == 12
    assert blend >= fixed + 2 / 12  # measured: three held-out grasps more than the fixed threshold
    assert blend >= table + 1 / 12  # measured: two more than the per-class table
    assert interval >= fixed + 1 / 12  # the model alone, without the table: measured two more
    unseen = bench.runs[0].groups["unseen"]
    assert unseen["blend"]["success"] >= unseen["fixed"]["success"]  # measured: 4 against 3 of 8
