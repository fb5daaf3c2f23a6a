"""How well a way of choosing thresholds does against the true safe intervals.

Declining a grasp cannot raise a score that matters: `success` counts over every grasp (a
declined grasp is a grasp not made), `coverage` says how many were made, and `success_made`
(over the grasps made) is shown beside them, never alone. `mean_distance` is how far the
chosen thresholds lie outside the true interval (0 inside), and `ece` the expected calibration
error of the policy's p(safe) over every candidate of every grasp. `compare_paired` sets two
policies side by side on the same grasps, where a few dozen grasps leave most of a difference
in success to chance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

ECE_BINS = 10


@dataclass(frozen=True)
class GraspChoice:
    """One grasp: the chosen threshold (None: declined), its true safe interval [low, high]
    (high inf: cannot be damaged) and, where the policy has one, p(safe) at each candidate."""

    chosen: float | None
    low: float
    high: float
    safe_probabilities: Sequence[float] | None = None

    def outcome(self) -> str:
        if self.chosen is None:
            return "none"
        if self.chosen < self.low:
            return "slip"
        return "damage" if self.chosen > self.high else "safe"

    def distance(self) -> float:
        """How far the chosen threshold lies outside [low, high] (0 inside; NaN if declined)."""
        if self.chosen is None:
            return math.nan
        return max(self.low - self.chosen, self.chosen - self.high, 0.0)


@dataclass(frozen=True)
class PolicyScore:
    """The figures of one policy on one group of grasps."""

    grasps: int
    safe: int
    slip: int
    damage: int
    declined: int
    success: float  # safe / grasps
    coverage: float  # made / grasps
    success_made: float  # safe / made (NaN when none was made)
    mean_distance: float  # over the grasps made, in threshold units (px)
    ece: float | None  # calibration of p(safe); None for a policy without probabilities

    def to_json(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def score_policy(choices: Sequence[GraspChoice], candidates: Sequence[float]) -> PolicyScore:
    """Score a policy's choices (one per grasp)."""
    counts = {"safe": 0, "slip": 0, "damage": 0, "none": 0}
    for choice in choices:
        counts[choice.outcome()] += 1
    grasps = len(choices)
    made = grasps - counts["none"]
    distances = [c.distance() for c in choices if c.chosen is not None]
    with_probabilities = [c for c in choices if c.safe_probabilities is not None]
    ece = (
        expected_calibration_error(with_probabilities, candidates)
        if with_probabilities and len(with_probabilities) == grasps
        else None
    )
    return PolicyScore(
        grasps=grasps,
        safe=counts["safe"],
        slip=counts["slip"],
        damage=counts["damage"],
        declined=counts["none"],
        success=counts["safe"] / grasps if grasps else math.nan,
        coverage=made / grasps if grasps else math.nan,
        success_made=counts["safe"] / made if made else math.nan,
        mean_distance=float(np.mean(distances)) if distances else math.nan,
        ece=ece,
    )


@dataclass(frozen=True)
class PairedComparison:
    """Two policies on the same grasps, counted where exactly one of them chose a safe
    threshold. `p_value` is the two-sided exact sign test on those grasps (McNemar's exact
    test): how often chance alone would split them at least this unevenly."""

    grasps: int
    only_first: int  # safe under the first policy, not under the second
    only_second: int
    p_value: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def compare_paired(first: Sequence[GraspChoice], second: Sequence[GraspChoice]) -> PairedComparison:
    """Compare two policies' choices on the same grasps (same order)."""
    if len(first) != len(second):
        raise ValueError(
            f"paired comparison needs the same grasps: {len(first)} choices against {len(second)}"
        )
    safe_first = [c.outcome() == "safe" for c in first]
    safe_second = [c.outcome() == "safe" for c in second]
    only_first = sum(a and not b for a, b in zip(safe_first, safe_second, strict=True))
    only_second = sum(b and not a for a, b in zip(safe_first, safe_second, strict=True))
    return PairedComparison(len(first), only_first, only_second, sign_test_p_value(only_first, only_second))


def sign_test_p_value(wins: int, losses: int) -> float:
    """Two-sided exact sign test: the chance of a split at least as uneven as wins:losses
    when each disagreement is a fair coin (1.0 when there is none)."""
    trials = wins + losses
    if trials == 0:
        return 1.0
    tail = sum(math.comb(trials, k) for k in range(min(wins, losses) + 1)) / 2**trials
    return min(1.0, 2 * tail)


def expected_calibration_error(choices: Sequence[GraspChoice], candidates: Sequence[float]) -> float:
    """ECE of p(safe): the candidates of every grasp binned by predicted p(safe) (10 equal
    bins); the mean |predicted - observed safe rate| weighted by the bins' sizes."""
    grid = np.asarray(candidates, dtype=np.float64)
    predicted = np.concatenate([np.asarray(c.safe_probabilities, dtype=np.float64) for c in choices])
    observed = np.concatenate([((grid >= c.low) & (grid <= c.high)).astype(np.float64) for c in choices])
    bins = np.minimum((predicted * ECE_BINS).astype(int), ECE_BINS - 1)
    error = 0.0
    for index in range(ECE_BINS):
        members = bins == index
        if members.any():
            error += members.sum() * abs(predicted[members].mean() - observed[members].mean())
    return float(error / len(predicted))
