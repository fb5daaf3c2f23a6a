"""The frame-free interval fit recovers a population's interval from censored labels; the
baselines are learned from training labels only (unknown classes fall back to the fixed
threshold); the scores cannot be raised by declining; ECE is 0 for calibrated p(safe)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vtlog.policies.baselines import Baselines, LabelledGrasp, learn_baselines
from vtlog.policies.interval_fit import fit_interval
from vtlog.policies.scoring import (
    GraspChoice,
    compare_paired,
    expected_calibration_error,
    score_policy,
    sign_test_p_value,
)

CANDIDATES = np.arange(4.0, 17.0)


def censored_labels(
    rng: np.random.Generator, name: str, low: float, high: float, n: int
) -> list[LabelledGrasp]:
    """Grasps of instances whose limits scatter around (low, high), each seen at one random threshold."""
    labels = []
    for _ in range(n):
        a, b, t = rng.normal(low, 0.5), rng.normal(high, 0.5), rng.uniform(4.0, 16.0)
        labels.append(LabelledGrasp(name, float(t), 0 if t < a else 2 if t > b else 1))
    return labels


def test_the_fit_recovers_the_interval_from_censored_labels() -> None:
    labels = censored_labels(np.random.default_rng(1), "apple", 7.0, 11.0, 200)
    fit = fit_interval([g.threshold for g in labels], [g.outcome for g in labels])
    assert fit.lower == pytest.approx(7.0, abs=0.5) and fit.upper == pytest.approx(11.0, abs=0.5)
    assert fit.best_threshold(CANDIDATES) == 9.0


def test_baselines_per_class_with_a_fallback_and_a_json_round_trip() -> None:
    rng = np.random.default_rng(2)
    labels = censored_labels(rng, "plum", 5.0, 7.5, 80) + censored_labels(rng, "apple", 10.0, 14.0, 80)
    labels += censored_labels(rng, "rare", 12.0, 15.0, 2)  # too few for a row of the table
    baselines = learn_baselines(labels, CANDIDATES)
    assert baselines.per_class["plum"] in (6.0, 7.0) and baselines.per_class["apple"] in (11.0, 12.0, 13.0)
    assert "rare" not in baselines.per_class and baselines.threshold_for("rare") == baselines.fixed_threshold
    assert baselines.threshold_for("kiwi") == baselines.fixed_threshold  # a class never trained on
    assert Baselines.from_json(baselines.to_json()) == baselines


def test_declining_lowers_success_over_all_grasps_not_just_coverage() -> None:
    grasps = [(6.0, 8.0), (9.0, 11.0), (5.0, 6.0), (12.0, math.inf)]
    made_all = [GraspChoice(7.0, *g) for g in grasps]  # safe, slip, damage, slip
    declined = [GraspChoice(7.0, *grasps[0])] + [GraspChoice(None, *g) for g in grasps[1:]]
    everything = score_policy(made_all, CANDIDATES)
    cautious = score_policy(declined, CANDIDATES)
    assert everything.success == cautious.success == 0.25
    assert cautious.success_made == 1.0 and cautious.coverage == 0.25 and everything.coverage == 1.0
    assert (everything.slip, everything.damage, cautious.declined) == (2, 1, 3)
    assert everything.mean_distance == pytest.approx((0 + 2 + 1 + 5) / 4)


def test_ece_is_zero_when_p_safe_matches_the_truth_and_large_when_it_is_inverted() -> None:
    truth = [(6.0, 9.0), (10.0, 12.0)]
    exact = [
        GraspChoice(None, lo, hi, ((lo <= CANDIDATES) & (hi >= CANDIDATES)).astype(float)) for lo, hi in truth
    ]
    inverted = [
        GraspChoice(None, lo, hi, ((lo > CANDIDATES) | (hi < CANDIDATES)).astype(float)) for lo, hi in truth
    ]
    assert expected_calibration_error(exact, CANDIDATES) == 0.0
    assert expected_calibration_error(inverted, CANDIDATES) == 1.0


def test_the_sign_test_matches_the_binomial_tails() -> None:
    assert sign_test_p_value(0, 0) == 1.0  # no grasp where they disagree: nothing to tell them apart
    assert sign_test_p_value(3, 3) == 1.0
    assert sign_test_p_value(5, 0) == pytest.approx(2 / 32)  # all five disagreements one way
    assert sign_test_p_value(1, 6) == pytest.approx(2 * (1 + 7) / 128)  # P(X <= 1), X ~ B(7, 1/2), both tails
    assert sign_test_p_value(10, 0) < 0.01 < sign_test_p_value(8, 2)


def test_a_paired_comparison_counts_only_the_grasps_where_one_policy_is_safe() -> None:
    intervals = [(5.0, 7.0), (5.0, 7.0), (9.0, 12.0), (9.0, 12.0), (4.0, 5.0)]
    first = [
        GraspChoice(c, low, high)
        for c, (low, high) in zip([6.0, 6.0, 10.0, 8.0, None], intervals, strict=True)
    ]
    second = [
        GraspChoice(c, low, high) for c, (low, high) in zip([6.0, 8.0, 8.0, 8.0, 4.5], intervals, strict=True)
    ]
    # both safe; only the first; only the first; neither; only the second (the first declined it)
    comparison = compare_paired(first, second)
    assert (comparison.grasps, comparison.only_first, comparison.only_second) == (5, 2, 1)
    assert comparison.p_value == pytest.approx(sign_test_p_value(2, 1)) == 1.0
    with pytest.raises(ValueError, match="same grasps"):
        compare_paired(first, second[:4])
