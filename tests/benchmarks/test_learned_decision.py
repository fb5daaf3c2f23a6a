"""The learned decisions beat the single fixed threshold on held-out grasps (issue 16's claim):
the default model (the concept head) trained on 32 simulated grasps of five fruits (4 more are its
validation grasps), scored on the 12 held-out ones, against the fixed threshold and the per-class
table learned from the same training labels. One thread, so the figures are exact.

Measured (vtlog bench learn --seeds 1 --threads 1, 2-core AMD EPYC Zen 5, 2026-12-25): the tactile
rule (the readout of the pinch's GelSight contact patch, fitted to the same training labels) 10
of 12, the blend rule 9, the network's interval rule (replay's default for this model) 7, the
per-class table 7, the fixed threshold 6; on the 8 kiwi grasps tactile 8, blend 7, fixed 3. At
this size the network's rule is one grasp above the fixed threshold and three below the tactile
rule: it reads touch through a contact head and the class through an object head, each learned
from these 32 grasps; with 131 training grasps it is above the tactile rule (`vtlog bench learn
--episodes 200`, docs/experiments.md). The asserts leave one grasp of room for another CPU's
rounding.

The blend rule is not held to the fixed threshold on kiwi: it reads the table through the
object head's probabilities of classes kiwi is not one of, and over the fresh seeds 3-5 it was
below the fixed threshold there on average (33.3% against 41.7%, docs/experiments.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from converters.pipeline import convert_all
from vtlog.benchmarks.learning import LearnSettings, run_learning_bench
from vtlog.replay.rules import DEFAULT_RULE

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
    tactile = held_out["tactile"]["success"]
    unseen = bench.runs[0].groups["unseen"]
    print(
        f"seed {SEED}: tactile {tactile:.3f}, blend {blend:.3f}, interval {interval:.3f}, fixed {fixed:.3f}, "
        f"table {table:.3f}; kiwi tactile {unseen['tactile']['success']:.3f}, blend {unseen['blend']['success']:.3f}, "
        f"fixed {unseen['fixed']['success']:.3f}"
    )
    assert held_out["blend"]["grasps"] == 12 and DEFAULT_RULE == "auto" and bench.runs[0].rule == "interval"
    assert tactile >= fixed + 3 / 12  # measured: four held-out grasps more than the fixed threshold
    assert tactile >= table + 2 / 12  # measured: three more than the per-class table
    assert unseen["tactile"]["success"] >= unseen["fixed"]["success"] + 4 / 8  # measured: 8 against 3 of 8
    assert blend >= fixed + 2 / 12  # measured: three held-out grasps more than the fixed threshold
    assert blend >= table + 1 / 12  # measured: two more than the per-class table
    assert interval >= fixed  # the network's own rule: measured one grasp more
