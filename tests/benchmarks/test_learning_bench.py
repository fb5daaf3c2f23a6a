"""`vtlog bench learn` end to end on a tiny split: every policy is scored on the held-out seen
grasps and on the unseen fruit, the table prints each seed, and learn.json agrees with it.
(Whether learning beats the baselines is measured at its default size: docs/experiments.md.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from vtlog.benchmarks.learning import SHOWN, VISIBLE_FEATURES, visible_features
from vtlog.sim.camera import RIPE_BLOTCH_ONSET
from vtlog.sim.objects import draw_instance, object_class
from vtlog_cli.main import cli


def _record(**changes: float) -> dict[str, object]:
    instance = draw_instance(object_class("plum"), np.random.default_rng(4)).to_json()
    instance.update(changes)
    return {"class": "plum", "instance": instance}


def test_visible_features_leave_out_what_no_frame_shows() -> None:
    """The frames-visible ceiling reads what the simulator renders: the bruise depth, the mass at
    a given size and the ripeness below the blotches' onset change no feature; the stiffness
    ratio, the friction and a ripeness that shows do."""
    unripe = RIPE_BLOTCH_ONSET - 0.2
    features = visible_features(_record(ripeness=unripe))
    assert len(features) == len(VISIBLE_FEATURES)
    for hidden in ({"damage_mm": 0.1}, {"mass_kg": 5.0}, {"ripeness": RIPE_BLOTCH_ONSET - 0.5}):
        assert visible_features(_record(**{"ripeness": unripe, **hidden})) == features, hidden
    for shown in ({"stiffness_ratio": 3.0}, {"friction": 0.9}, {"ripeness": RIPE_BLOTCH_ONSET + 0.3}):
        assert visible_features(_record(**{"ripeness": unripe, **shown})) != features, shown
    assert features[VISIBLE_FEATURES.index("is_plum")] == 1.0


@pytest.mark.slow
def test_bench_learn_scores_every_policy_per_seed(tmp_path: Path) -> None:
    out = tmp_path / "learn"
    result = CliRunner().invoke(
        cli,
        [
            "bench",
            "learn",
            "--seeds",
            "3",
            "--episodes",
            "10",
            "--unseen",
            "2",
            "--epochs",
            "1",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    document = json.loads((out / "learn.json").read_text())
    (run,) = document["runs"]
    assert run["seed"] == 3 and document["settings"]["head"] == "concept" and run["rule"] == "interval"
    for group, grasps in (("held_out_seen", None), ("unseen", 2)):
        policies = run["groups"][group]
        assert set(policies) == set(SHOWN), group
        for name, p in policies.items():
            assert p["safe"] + p["slip"] + p["damage"] + p["declined"] == p["grasps"], (group, name)
            assert grasps is None or p["grasps"] == grasps
            assert f"{100 * p['success']:.1f}%" in result.output
        # The default rule against each baseline grasp by grasp; one seed pooled is that seed's counts.
        paired = run["paired"][group]["against"]
        for baseline in ("tactile", "fixed", "per_class"):
            c = paired[baseline]
            assert (
                c["only_first"] - c["only_second"] == policies["interval"]["safe"] - policies[baseline]["safe"]
            )
            assert (
                f"{baseline} {c['only_first']}:{c['only_second']} (p = {c['p_value']:.3g})" in result.output
            )
        assert "outcome acc. network" in result.output
    assert "pooled over the seeds" in result.output
    assert (
        "truth_readout" in result.output and "visible_readout" in result.output and "seed 3" in result.output
    )
    assert (out / "seed-3" / "training" / "last" / "config.json").is_file()
    sources = out / "seed-3" / "sources" / "fruit"  # pruned to the truth once converted
    assert (sources / "vtlog_truth.json").is_file() and not any(sources.rglob("*.png"))
    bad = CliRunner().invoke(cli, ["bench", "learn", "--seeds", "a,b"])
    assert bad.exit_code != 0 and "comma-separated integers" in bad.output
