"""The replay report scores every policy side by side against the simulator's truth: the
learned rules, the checkpoint's baselines (from its training labels) and the hindsight
ceilings; success counts declined grasps as not made; a checkpoint without baselines (trained
before they were recorded) is scored on the rest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vtlog.episode import contract
from vtlog.policies.baselines import LabelledGrasp, learn_baselines
from vtlog.policies.feature_readout import OUTSIDE_RANGE
from vtlog.policies.scoring import GraspChoice, expected_calibration_error
from vtlog.replay.engine import EpisodeReplay, ReplayResult
from vtlog.replay.report import POLICIES, markdown_report, policy_summary_line, summarize, write_report

CANDIDATES = [float(t) for t in range(4, 17)]
# (class, true interval, interval-rule choice, paper-rule choice, blend-rule choice, tactile-rule choice)
GRASPS = [
    ("plum", (5.0, 7.5), 6.0, 6.0, 6.0, 6.0),
    ("plum", (6.0, 8.0), 7.0, 9.0, 8.5, 7.5),  # the blend rule damaged this one
    ("apple", (9.0, 13.0), 11.0, 8.0, 11.0, 10.0),
    ("apple", (10.0, 14.0), None, 12.0, 12.0, 13.0),  # the interval rule declined this one
]


def replay_of(tmp_path: Path, baselines: dict[str, object] | None) -> ReplayResult:
    source = tmp_path / "source"
    source.mkdir(exist_ok=True)
    records, episodes = {}, []
    for index, (name, interval, chosen, paper, blend, tactile) in enumerate(GRASPS):
        key = f"{name}/sample_{index:04d}"
        records[key] = {"class": name, "safe_interval": list(interval)}
        safe = [1.0 if interval[0] <= t <= interval[1] else 0.0 for t in CANDIDATES]
        episodes.append(
            EpisodeReplay(
                episode=str(tmp_path / f"{index}.mcap"), episode_id=f"e{index}", output=None, object_class=name,
                recorded_threshold=8.0, recorded_outcome="safe", predicted_at_recorded="safe",
                thresholds=CANDIDATES, probabilities=[[(1 - p) / 2, p, (1 - p) / 2] for p in safe],
                decisions={"interval": chosen, "paper": paper, "blend": blend, "tactile": tactile}, decision_reasons={},
                rule="interval",
                predicted_object_class=None, object_class_scores=[], latency_ms=1.0, source=key,
                source_root=str(source), predicted_interval=[interval[0], interval[1], 0.3],
            )
        )  # fmt: skip
    (source / contract.TRUTH_FILE).write_text(json.dumps({"episodes": records}))
    return ReplayResult(
        checkpoint="ckpt", model="vivit", rule="interval", thresholds=CANDIDATES, episodes=episodes, failures=[],
        wall_s=1.0, precision="fp32", device="cpu", head="interval", baselines=baselines,
    )  # fmt: skip


def test_every_policy_side_by_side_and_declining_counts_as_a_grasp_not_made(tmp_path: Path) -> None:
    labels = [LabelledGrasp("plum", t, 0 if t < 6 else 2 if t > 7.5 else 1) for t in np.arange(4, 12, 0.5)]
    labels += [
        LabelledGrasp("apple", t, 0 if t < 9.5 else 2 if t > 13.5 else 1) for t in np.arange(4, 17, 0.5)
    ]
    baselines = learn_baselines(labels, np.asarray(CANDIDATES))
    summary = write_report(replay_of(tmp_path, baselines.to_json()), tmp_path / "out")
    policies = summary.overall["policies"]
    assert list(policies) == list(POLICIES)
    interval = policies["interval"]
    assert (interval["safe"], interval["declined"], interval["grasps"]) == (3, 1, 4)
    assert interval["success"] == 0.75 and interval["coverage"] == 0.75 and interval["success_made"] == 1.0
    assert policies["paper"]["success"] == 0.5 and policies["paper"]["mean_distance"] == 0.5  # 9 vs 8, 8 vs 9
    assert (policies["blend"]["safe"], policies["blend"]["damage"], policies["blend"]["declined"]) == (
        3,
        1,
        0,
    )
    assert interval["ece"] == 0.0  # p(safe) here is the truth itself
    # The per-class table knows each class's interval from its training labels; one fixed threshold cannot.
    assert policies["per_class"]["success"] == 1.0 and policies["fixed"]["success"] < 1.0
    assert summary.per_class["plum"]["policies"]["per_class"]["grasps"] == 2
    report = (tmp_path / "out" / "report.md").read_text()
    for label in POLICIES.values():
        assert label in report
    assert (
        "success over all grasps: tactile rule 100.0%, blend rule 75.0%, interval rule 75.0% (1 declined)"
        in policy_summary_line(policies)
    )
    # The run's rule against each baseline on the same grasps (the tactile rule too, where another
    # rule decided): the table was safe on the grasp the interval rule declined, and on no grasp
    # was only the interval rule safe.
    paired = summary.overall["paired"]
    assert paired["rule"] == "interval" and set(paired["against"]) == {"tactile", "fixed", "per_class"}
    table = paired["against"]["per_class"]
    assert (table["grasps"], table["only_first"], table["only_second"], table["p_value"]) == (4, 0, 1, 1.0)
    for c, baseline in ((paired["against"][b], b) for b in ("tactile", "fixed", "per_class")):
        assert c["only_first"] - c["only_second"] == interval["safe"] - policies[baseline]["safe"]
    assert f"| {POLICIES['per_class']} | 0 | 1 | 1.00 |" in report and "exact sign test" in report
    rows = (tmp_path / "out" / "decisions.csv").read_text().splitlines()
    assert rows[0].endswith(
        "predicted_low,predicted_high,fixed_baseline_threshold,per_class_baseline_threshold"
    )


def test_a_checkpoint_without_baselines_is_scored_on_the_learned_rules_and_the_ceilings(
    tmp_path: Path,
) -> None:
    summary = write_report(replay_of(tmp_path, None), tmp_path / "out")
    assert set(summary.overall["policies"]) == {
        "tactile",
        "blend",
        "interval",
        "paper",
        "hindsight_fixed",
        "hindsight_per_class",
    }
    assert summary.overall["policies"]["hindsight_per_class"]["success"] == 1.0
    # No learned baselines to set the rule against: only the tactile rule, which the checkpoint has.
    assert set(summary.overall["paired"]["against"]) == {"tactile"}


def test_a_report_from_before_the_blend_rule_is_scored_on_the_rules_it_has(tmp_path: Path) -> None:
    result = replay_of(tmp_path, None)
    for replay in result.episodes:
        del replay.decisions["blend"], replay.decisions["tactile"]
    summary = write_report(result, tmp_path / "out")
    assert set(summary.overall["policies"]) == {"interval", "paper", "hindsight_fixed", "hindsight_per_class"}


def test_the_blend_rule_is_calibrated_on_its_own_blended_probability(tmp_path: Path) -> None:
    """With the class probabilities known, the blend's ECE is that of the mean of the model's and
    the table's p(safe), not the model's alone (which is the truth itself here: ECE 0)."""
    labels = [LabelledGrasp("plum", t, 0 if t < 6 else 2 if t > 7.5 else 1) for t in np.arange(4, 12, 0.5)]
    baselines = learn_baselines(labels, np.asarray(CANDIDATES))
    result = replay_of(tmp_path, baselines.to_json())
    result.object_classes = ["apple", "plum"]
    for replay in result.episodes:
        replay.object_class_scores = [0.0, 1.0]
    policies = write_report(result, tmp_path / "out").overall["policies"]
    assert policies["interval"]["ece"] == 0.0
    plum = baselines.fit_for("plum").safe_probability(np.asarray(CANDIDATES))
    expected = expected_calibration_error(
        [
            GraspChoice(r.decisions["blend"], *truth, list((np.asarray(r.probabilities)[:, 1] + plum) / 2))
            for r, (_, truth, *_) in zip(result.episodes, GRASPS, strict=True)
        ],
        CANDIDATES,
    )
    assert policies["blend"]["ece"] == pytest.approx(expected) and expected > 0.0


def test_grasps_the_truth_does_not_know_get_no_scores_and_no_paired_counts(tmp_path: Path) -> None:
    labels = [LabelledGrasp("plum", t, 0 if t < 6 else 2 if t > 7.5 else 1) for t in np.arange(4, 12, 0.5)]
    result = replay_of(tmp_path, learn_baselines(labels, np.asarray(CANDIDATES)).to_json())
    summary = summarize(result, {})  # a real recording: no simulator truth
    assert "policies" not in summary.overall and "paired" not in summary.overall
    assert "exact sign test" not in markdown_report(result, summary)


def test_grasps_of_unknown_objects_do_not_score_the_object_classifier(tmp_path: Path) -> None:
    """A lab bag's grasps split by its signals have no object: the fruit classifier's guess on
    them is shown, not scored as wrong."""
    result = replay_of(tmp_path, None)
    for replay in result.episodes:
        replay.predicted_object_class = "orange"
    result.episodes[0].object_class = result.episodes[1].object_class = contract.UNKNOWN_OBJECT
    summary = summarize(result, {})
    assert summary.per_class["unknown"]["object_class_accuracy"] is None
    assert summary.per_class["apple"]["object_class_accuracy"] == 0.0
    assert summary.overall["object_class_accuracy"] == 0.0  # over the two apples only


def test_the_report_says_where_the_tactile_rule_fell_back_outside_its_readout_range(tmp_path: Path) -> None:
    result = replay_of(tmp_path, None)
    result.episodes[2].decision_reasons["tactile"] = f"{OUTSIDE_RANGE} (pinch peak contact fraction 0.33 ...)"
    text = markdown_report(result, summarize(result, {}))
    assert "The tactile rule took the blend rule's choice on 1 episode(s)" in text and "(e2)" in text
