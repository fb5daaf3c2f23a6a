"""The thresholds a lab would use without a model, learned from the training labels only.

- the single fixed threshold: the candidate with the highest p(safe) under the interval fitted
  to every training grasp's label (vtlog.policies.interval_fit);
- the per-class table: the same, fitted to each object class's training grasps; a class with
  fewer than `MIN_CLASS_LABELS` training grasps, or one never trained on, falls back to the
  single fixed threshold.

They are learned at training time and stored in the checkpoint's config, so a replay compares
the model with baselines from the same labels, never with thresholds chosen on the grasps it
is scored on (those stay in the reports as a labelled hindsight ceiling).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from vtlog.policies.interval_fit import IntervalFit, fit_interval

MIN_CLASS_LABELS = 3
"""Fewer training grasps than this do not make a row of the per-class table."""


@dataclass(frozen=True)
class LabelledGrasp:
    """One training label: the object's class, the recorded threshold and outcome index."""

    object_class: str
    threshold: float
    outcome: int


@dataclass(frozen=True)
class Baselines:
    """The learned fixed threshold and per-class table, with the fits behind them."""

    fixed_threshold: float
    per_class: dict[str, float]
    fixed_fit: IntervalFit
    class_fits: dict[str, IntervalFit] = field(default_factory=dict)

    def threshold_for(self, object_class: str | None) -> float:
        """The per-class table's threshold for a class (the fixed one for a class it lacks)."""
        return self.per_class.get(object_class or "", self.fixed_threshold)

    def fit_for(self, object_class: str | None) -> IntervalFit:
        return self.class_fits.get(object_class or "", self.fixed_fit)

    def safe_probability_given(self, class_scores: Mapping[str, float], candidates: np.ndarray) -> np.ndarray:
        """p(safe) at each candidate under the table, for a grasp whose class is only known as
        probabilities (the object head's, read from the frames): each class's row weighted by
        its probability, a class without a row counting as the single fixed threshold's fit."""
        total = sum(class_scores.values())
        if total <= 0:
            return self.fixed_fit.safe_probability(candidates)
        return np.asarray(
            sum(
                (score / total) * self.fit_for(name).safe_probability(candidates)
                for name, score in class_scores.items()
            ),
            dtype=np.float64,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "fixed_threshold": self.fixed_threshold,
            "per_class": self.per_class,
            "fixed_fit": asdict(self.fixed_fit),
            "class_fits": {name: asdict(fit) for name, fit in self.class_fits.items()},
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Baselines:
        return cls(
            fixed_threshold=float(data["fixed_threshold"]),
            per_class={str(k): float(v) for k, v in data["per_class"].items()},
            fixed_fit=IntervalFit(**data["fixed_fit"]),
            class_fits={str(k): IntervalFit(**v) for k, v in data.get("class_fits", {}).items()},
        )


def learn_baselines(labels: Sequence[LabelledGrasp], candidates: np.ndarray) -> Baselines:
    """Both baselines from training labels; `candidates` are the thresholds they may pick."""
    if not labels:
        raise ValueError("no training labels to learn the baselines from")
    fixed_fit = fit_interval([g.threshold for g in labels], [g.outcome for g in labels])
    by_class: dict[str, list[LabelledGrasp]] = defaultdict(list)
    for grasp in labels:
        by_class[grasp.object_class].append(grasp)
    class_fits = {
        name: fit_interval([g.threshold for g in grasps], [g.outcome for g in grasps])
        for name, grasps in sorted(by_class.items())
        if len(grasps) >= MIN_CLASS_LABELS
    }
    return Baselines(
        fixed_threshold=fixed_fit.best_threshold(candidates),
        per_class={name: fit.best_threshold(candidates) for name, fit in class_fits.items()},
        fixed_fit=fixed_fit,
        class_fits=class_fits,
    )
