"""Decision rules: from per-candidate class probabilities to a force threshold, or none.

- `paper`: the average of the candidates predicted safe (argmax = safe), as the paper's robot
  does. Where the safe candidates are not contiguous, that average can land on a threshold
  predicted to slip or damage.
- `interval` (vtlog's): the contiguous run of candidates predicted safe, its centre weighted
  by the safe probability; no decision when no candidate is safe or the run's mean safe
  probability is below `margin` (the robot should explore again rather than grasp blind).
  The candidates are labelled jointly, not one by one: physically the outcome goes slip ->
  safe -> damage as the force threshold rises, so the rule takes the most probable labelling
  of that shape (slip below a, safe from a to b, damage above b). Independent per-candidate
  errors then cannot split the safe region or add stray safe candidates far from it, which
  is what pulls the paper's average onto unsafe thresholds. The chosen value is re-scored
  by the caller and replaced by the run's most confident candidate if it would be predicted
  unsafe, so it never picks an unsafe threshold.
  With the interval head (vtlog.models.heads) the model predicts the interval itself: the rule
  reads it directly, taking its centre (where p(safe) peaks), kept within the candidates'
  range, and declining when p(safe) there is below `margin`.
- `blend`: the model's p(safe) at each candidate averaged with the per-class
  table's, the table read through the object head's class probabilities (from the frames, never
  the recorded class), and the candidate where that mean peaks. The table is the checkpoint's,
  fitted to its training labels (vtlog.policies.baselines). With a few dozen censored labels the
  head's interval stays near the population's while the object head already names the class
  (measured in docs/experiments.md: above the fixed threshold and level with or above the table
  on the seen fruits at 48, 70 and 96 grasps, where the interval rule alone was not). It needs an
  object head and the table; a checkpoint without them gets the interval rule's choice.
- `tactile` (the default for checkpoints without the concept head): the candidate where the
  tactile readout's p(safe) peaks. The readout
  (vtlog.policies.tactile) is the interval fitted at training time to the training labels as a
  function of the largest GelSight contact patch of the pinch, which grows with the object's
  stiffness and size, so it tells apart instances of one class (ripeness) and needs no class (an
  unseen fruit). With the few dozen labels the model is trained on, the Transformer's own
  interval does not learn that from pixels (docs/experiments.md). An episode without a pinch
  with GelSight frames, or a checkpoint without the readout, gets the blend rule's choice, and
  the reason says so.

`auto`, what replay uses unless asked: the network's own rule, `interval`, for a checkpoint with
the concept head (the network reads touch and the object itself, and its interval beat the tactile
rule in `vtlog bench learn`, docs/experiments.md), and `tactile` for every other checkpoint (their
decisions as before). Every report keeps the tactile rule, the fixed threshold and the per-class
table beside the rule that decided.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vtlog.replay.errors import ReplayError

SAFE = 1
Rule = Literal["paper", "interval", "blend", "tactile"]
RULES: tuple[Rule, ...] = ("paper", "interval", "blend", "tactile")
FRAME_RULES: tuple[Rule, ...] = ("paper", "interval")
"""The rules that need nothing but the per-candidate probabilities (`decide`)."""
AUTO = "auto"
RULE_REQUESTS: tuple[str, ...] = (AUTO, *RULES)
"""What --rule takes: a rule, or `auto` (`resolve_rule`)."""
DEFAULT_RULE = AUTO
NETWORK_RULE: Rule = "interval"
"""The rule `auto` picks for a checkpoint whose network reads touch (the concept head)."""
FALLBACK_RULE: Rule = "tactile"
"""The rule `auto` picks for every other checkpoint (the default before the concept head)."""


def resolve_rule(rule: str, head: str) -> Rule:
    """The rule a request means for a checkpoint with grasp-outcome head `head` (`auto`: the
    network's interval for the concept head, else the tactile rule)."""
    if rule == AUTO:
        return NETWORK_RULE if head == "concept" else FALLBACK_RULE
    if rule not in RULES:
        raise ReplayError(f"unknown decision rule {rule!r}; use one of {', '.join(RULE_REQUESTS)}")
    return rule  # type: ignore[return-value]


DEFAULT_MARGIN = 0.5
"""The interval rule on per-candidate probabilities (the paper's head) declines a safe run
whose mean p(safe) is below this."""
LEARNED_MARGIN = 0.1
"""The interval head's rule declines only when p(safe) at its best threshold is below this: its
p(safe) is the likelihood-trained probability of success (its calibration is reported), and
success is counted over every grasp, so declining a grasp that would succeed one time in three
would only lose grasps."""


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
        raise ReplayError(
            f"thresholds {text!r}: use start:stop:step (e.g. 4:16:1) or a list (4,5,6.5)"
        ) from err


def same_decision(a: float | None, b: float | None) -> bool:
    """Two decisions agree: both declined, or the same candidate threshold."""
    return (a is None and b is None) or (a is not None and b is not None and abs(a - b) < 1e-9)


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


def monotone_labelling(probabilities: np.ndarray) -> tuple[int, int]:
    """The most probable labelling of the form slip [0, a), safe [a, b), damage [b, K):
    returns (a, b); the safe run is empty when a == b."""
    log_p = np.log(np.clip(probabilities, 1e-12, 1.0))
    prefix = np.vstack([np.zeros(3), np.cumsum(log_p, axis=0)])
    count = len(probabilities)
    best, best_ab = -np.inf, (0, 0)
    for a in range(count + 1):
        slip = prefix[a, 0]
        # safe [a, b) + damage [b, K) for every b >= a at once
        b = np.arange(a, count + 1)
        totals = slip + (prefix[b, SAFE] - prefix[a, SAFE]) + (prefix[count, 2] - prefix[b, 2])
        index = int(np.argmax(totals))
        if totals[index] > best:
            best, best_ab = float(totals[index]), (a, int(b[index]))
    return best_ab


def interval_rule(
    thresholds: np.ndarray, probabilities: np.ndarray, margin: float = DEFAULT_MARGIN
) -> Decision:
    """The safe-probability-weighted centre of the run of candidates labelled safe under the
    slip -> safe -> damage ordering (see the module docstring)."""
    first, stop = monotone_labelling(probabilities)
    if stop <= first:
        return Decision(None, "interval", "no candidate predicted safe")
    last = stop - 1
    weights = probabilities[first:stop, SAFE]
    confidence = float(weights.mean())
    if confidence < margin:
        return Decision(
            None,
            "interval",
            f"safe run {thresholds[first]:g}..{thresholds[last]:g} has p(safe) {confidence:.2f} < margin {margin:g}",
        )
    centre = float(np.sum(thresholds[first:stop] * weights) / np.sum(weights))
    centre = min(
        max(centre, float(thresholds[first])), float(thresholds[last])
    )  # rounding must not leave the run
    return Decision(
        centre,
        "interval",
        f"centre of safe run {thresholds[first]:g}..{thresholds[last]:g} (p(safe) {confidence:.2f})",
    )


def learned_interval_rule(
    thresholds: np.ndarray, lower: float, upper: float, safe_probability_at: Callable[[float], float],
    margin: float = LEARNED_MARGIN,
) -> Decision:  # fmt: skip
    """The interval head's decision: the centre of its predicted safe interval [lower, upper],
    kept within the candidates' range; declined when p(safe) there (`safe_probability_at`,
    the model's own score) is below `margin`."""
    centre = min(max((lower + upper) / 2, float(np.min(thresholds))), float(np.max(thresholds)))
    confidence = safe_probability_at(centre)
    predicted = f"predicted safe interval {lower:.2f}..{upper:.2f}"
    if confidence < margin:
        return Decision(
            None, "interval", f"{predicted}: p(safe) {confidence:.2f} < margin {margin:g} at its centre"
        )
    return Decision(centre, "interval", f"centre of the {predicted} (p(safe) {confidence:.2f})")


def blended_safe_probability(model_safe: np.ndarray, table_safe: np.ndarray) -> np.ndarray:
    """The blend rule's p(safe) at each candidate: the mean of the model's and the table's."""
    return (np.asarray(model_safe, dtype=np.float64) + np.asarray(table_safe, dtype=np.float64)) / 2


def _peak_decision(
    rule: str, thresholds: np.ndarray, safe: np.ndarray, margin: float, figures: str
) -> Decision:
    """The candidate where `safe` peaks (the first of ties: the gentler grasp), declined when the
    peak is below `margin`; `figures` (what was read at the peak) goes into the reason."""
    best = int(np.argmax(safe))
    if safe[best] < margin:
        return Decision(None, rule, f"best {figures} < margin {margin:g} at {thresholds[best]:g}")
    return Decision(float(thresholds[best]), rule, f"highest {figures}")


def blended_rule(
    thresholds: np.ndarray, model_safe: np.ndarray, table_safe: np.ndarray, margin: float = LEARNED_MARGIN,
    table_note: str = "",
) -> Decision:  # fmt: skip
    """The blend rule: the candidate where the mean of the model's and the table's p(safe) peaks;
    declined when that mean is below `margin`. `table_note` says which class the table was read
    as, for the reason."""
    blended = blended_safe_probability(model_safe, table_safe)
    best = int(np.argmax(blended))
    figures = (
        f"mean p(safe) {blended[best]:.2f} (model {float(model_safe[best]):.2f}, table "
        f"{float(table_safe[best]):.2f}{'; ' + table_note if table_note else ''})"
    )
    return _peak_decision("blend", thresholds, blended, margin, figures)


def tactile_rule(
    thresholds: np.ndarray, readout_safe: np.ndarray, margin: float = LEARNED_MARGIN, feature_note: str = ""
) -> Decision:
    """The tactile rule: the candidate where the tactile readout's p(safe) peaks; declined when it
    is below `margin`. `feature_note` names the feature's value, for the reason."""
    best = int(np.argmax(readout_safe))
    note = f" ({feature_note})" if feature_note else ""
    return _peak_decision(
        "tactile",
        thresholds,
        readout_safe,
        margin,
        f"tactile readout p(safe) {float(readout_safe[best]):.2f}{note}",
    )


def most_confident_safe(thresholds: np.ndarray, probabilities: np.ndarray, decision: Decision) -> Decision:
    """The fallback when a rule's value re-scores as unsafe: the candidate of its run that is
    itself predicted safe with the highest p(safe); no decision when the run has none."""
    first, stop = monotone_labelling(probabilities)
    safe = safe_mask(probabilities)
    inside = [i for i in range(first, stop) if safe[i]]
    if not inside:
        return Decision(None, decision.rule, decision.reason + "; no candidate of the run re-scores safe")
    best = max(inside, key=lambda i: float(probabilities[i, SAFE]))
    return Decision(
        float(thresholds[best]),
        decision.rule,
        decision.reason + f"; centre re-scored unsafe, took {thresholds[best]:g}",
    )


def decide(
    rule: str, thresholds: np.ndarray, probabilities: np.ndarray, margin: float = DEFAULT_MARGIN
) -> Decision:
    """Apply a rule of `FRAME_RULES` by name (the blend and tactile rules also need what the
    checkpoint learned from its training labels: `vtlog.replay.engine.Replayer` makes them)."""
    if rule in ("blend", "tactile"):
        raise ReplayError(
            f"the {rule} rule needs the checkpoint's per-class table or tactile readout: replay with a checkpoint"
        )
    if rule == "paper":
        return paper_rule(thresholds, probabilities)
    if rule == "interval":
        return interval_rule(thresholds, probabilities, margin)
    raise ReplayError(f"unknown decision rule {rule!r}; use one of {', '.join(RULES)}")


def trigger_frame(max_depth: np.ndarray, threshold: float, consecutive: int = 3) -> int | None:
    """Index of the frame at which the robot's trigger fires: max depth above the threshold
    for `consecutive` frames in a row (the last of them), or None if it never does."""
    run = 0
    for index, depth in enumerate(max_depth):
        run = run + 1 if depth > threshold else 0
        if run >= consecutive:
            return index
    return None
