"""Decision rules: from per-candidate class probabilities to a force threshold, or none.

- `paper`: the average of the candidates predicted safe (argmax = safe), as the paper's robot
  does. Where the safe candidates are not contiguous, that average can land on a threshold
  predicted to slip or damage.
- `interval` (vtlog's): the longest contiguous run of candidates predicted safe, its centre
  weighted by the safe probability; no decision when no candidate is safe or the run's mean
  safe probability is below `margin` (the robot should explore again rather than grasp
  blind). The chosen value is re-scored by the caller and replaced by the run's most
  confident candidate if it would be predicted unsafe, so it never picks an unsafe threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

SAFE = 1
Rule = Literal["paper", "interval"]
RULES: tuple[Rule, ...] = ("paper", "interval")
DEFAULT_MARGIN = 0.5


@dataclass(frozen=True)
class Decision:
    """A rule's choice: a threshold, or None when the rule declines to grasp."""

    threshold: float | None
    rule: str
    reason: str  # one line a user can read: why this threshold, or why none

    @property
    def decided(self) -> bool:
        return self.threshold is not None


def parse_thresholds(text: str) -> np.ndarray:
    """`4:16:1` (start:stop:step, inclusive) or `4,5,6.5` -> candidate thresholds."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3 or parts[2] <= 0 or parts[1] < parts[0]:
                raise ValueError
            start, stop, step = parts
            count = round((stop - start) / step) + 1
            return np.round(start + step * np.arange(count), 6)
        values = np.array([float(p) for p in text.split(",") if p.strip()])
        if values.size == 0:
            raise ValueError
        return values
    except ValueError as err:
        raise ValueError(
            f"thresholds {text!r}: use start:stop:step (e.g. 4:16:1) or a list (4,5,6.5)"
        ) from err


def safe_mask(probabilities: np.ndarray) -> np.ndarray:
    """Candidates whose most probable class is safe; probabilities is (K, 3)."""
    return np.asarray(np.argmax(probabilities, axis=1) == SAFE)


def paper_rule(thresholds: np.ndarray, probabilities: np.ndarray) -> Decision:
    """The average of the candidates predicted safe (the paper's online rule)."""
    safe = safe_mask(probabilities)
    if not safe.any():
        return Decision(None, "paper", "no candidate predicted safe")
    chosen = float(np.mean(thresholds[safe]))
    return Decision(chosen, "paper", f"mean of {int(safe.sum())} safe candidates")


def safe_runs(safe: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of True as (first, last) index pairs."""
    runs: list[tuple[int, int]] = []
    start: int | None = None
    for index, flag in enumerate(safe):
        if flag and start is None:
            start = index
        if not flag and start is not None:
            runs.append((start, index - 1))
            start = None
    if start is not None:
        runs.append((start, len(safe) - 1))
    return runs


def interval_rule(
    thresholds: np.ndarray, probabilities: np.ndarray, margin: float = DEFAULT_MARGIN
) -> Decision:
    """The safe-probability-weighted centre of the longest contiguous run of safe candidates."""
    safe = safe_mask(probabilities)
    runs = safe_runs(safe)
    if not runs:
        return Decision(None, "interval", "no candidate predicted safe")
    p_safe = probabilities[:, SAFE]
    # Longest run first; among equals the more confident one.
    first, last = max(runs, key=lambda run: (run[1] - run[0], float(p_safe[run[0] : run[1] + 1].mean())))
    weights = p_safe[first : last + 1]
    confidence = float(weights.mean())
    if confidence < margin:
        return Decision(
            None,
            "interval",
            f"safe run {thresholds[first]:g}..{thresholds[last]:g} has p(safe) {confidence:.2f} < margin {margin:g}",
        )
    centre = float(np.sum(thresholds[first : last + 1] * weights) / np.sum(weights))
    centre = min(
        max(centre, float(thresholds[first])), float(thresholds[last])
    )  # rounding must not leave the run
    return Decision(
        centre,
        "interval",
        f"centre of safe run {thresholds[first]:g}..{thresholds[last]:g} (p(safe) {confidence:.2f})",
    )


def most_confident_safe(thresholds: np.ndarray, probabilities: np.ndarray, decision: Decision) -> Decision:
    """The fallback when a rule's value re-scores as unsafe: the safest candidate of its run."""
    safe = safe_mask(probabilities)
    runs = [
        run
        for run in safe_runs(safe)
        if decision.threshold is not None and thresholds[run[0]] <= decision.threshold <= thresholds[run[1]]
    ]
    first, last = runs[0] if runs else (0, len(thresholds) - 1)
    window = np.where(safe[first : last + 1], probabilities[first : last + 1, SAFE], -1.0)
    best = first + int(np.argmax(window))
    return Decision(
        float(thresholds[best]),
        decision.rule,
        decision.reason + f"; centre re-scored unsafe, took {thresholds[best]:g}",
    )


def decide(
    rule: str, thresholds: np.ndarray, probabilities: np.ndarray, margin: float = DEFAULT_MARGIN
) -> Decision:
    """Apply a rule by name."""
    if rule == "paper":
        return paper_rule(thresholds, probabilities)
    if rule == "interval":
        return interval_rule(thresholds, probabilities, margin)
    raise ValueError(f"unknown decision rule {rule!r}; use one of {', '.join(RULES)}")


def trigger_frame(max_depth: np.ndarray, threshold: float, consecutive: int = 3) -> int | None:
    """Index of the frame at which the robot's trigger fires: max depth above the threshold
    for `consecutive` frames in a row (the last of them), or None if it never does."""
    run = 0
    for index, depth in enumerate(max_depth):
        run = run + 1 if depth > threshold else 0
        if run >= consecutive:
            return index
    return None
