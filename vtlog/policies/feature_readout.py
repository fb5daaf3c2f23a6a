"""An interval readout: the interval head on a few measured numbers per grasp, fitted to
censored outcome labels.

The same fit serves two readouts: the tactile readout (`vtlog.policies.tactile`: the contact
patch the GelSight shows during the pinch), which the decision rule `tactile`
reads, and the benchmark's truth readout (the simulator's latent parameters, a ceiling). With
a few dozen labels an unregularised fit chases noise, so the fit is short and strongly
regularised, and it starts at the interval every training label supports together (the single
fixed threshold's), so the features only have to say how a grasp differs from the population.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812

from vtlog.models.heads import IntervalOutcomeHead
from vtlog.policies.interval_fit import fit_interval

READOUT_STEPS = 300
READOUT_LR = 1e-2
READOUT_WEIGHT_DECAY = 0.1
"""Strong weight decay and a short fit: with a few dozen censored labels an unregularised
readout fits noise and does worse than the fixed threshold it starts from (measured: 42% vs
55% held-out success with 36 labels; 59% regularised; 82% with 150 labels)."""
READOUT_WIDTH = 16
# A feature this many training spreads from the training mean is outside what the readout knows:
# its p(safe) there is an extrapolation (a real sensor's contact patch read by a simulator's fit).
READOUT_RANGE_SD = 4.0
OUTSIDE_RANGE = "outside the tactile readout's training range"  # how a decision's reason says so
SAFE = 1


@dataclass
class FeatureReadout:
    """The fitted head and the standardisation of its inputs (training mean and spread)."""

    head: IntervalOutcomeHead
    mean: torch.Tensor
    scale: torch.Tensor
    feature_names: tuple[str, ...]
    labels: int

    def _fused(self, features: Sequence[float]) -> torch.Tensor:
        inputs = (torch.tensor([list(features)], dtype=torch.float32) - self.mean) / self.scale
        return self.head.fuse([inputs])

    def outside_range(self, features: Sequence[float]) -> str | None:
        """What lies further than READOUT_RANGE_SD training spreads from the training mean, said;
        None when every feature is within the range the readout was fitted on."""
        scores = (
            torch.tensor(list(features), dtype=torch.float32) - self.mean.flatten()
        ) / self.scale.flatten()
        far = [
            f"{name.replace('_', ' ')} {value:.4g} is {abs(float(z)):.1f} spreads from its training mean "
            f"{float(m):.4g}"
            for name, value, z, m in zip(
                self.feature_names, features, scores, self.mean.flatten(), strict=True
            )
            if abs(float(z)) > READOUT_RANGE_SD
        ]
        return "; ".join(far) or None

    def interval(self, features: Sequence[float]) -> tuple[float, float, float]:
        """(slip limit, damage limit, sharpness) for one grasp's features."""
        with torch.no_grad():
            lower, upper, sharpness = (float(v) for v in self.head.interval(self._fused(features))[0])
        return lower, upper, sharpness

    def probabilities(self, features: Sequence[float], thresholds: np.ndarray) -> np.ndarray:
        """p(slip, safe, damage) (K, 3) at each threshold for one grasp's features."""
        with torch.no_grad():
            log_p = self.head.score(
                self._fused(features), torch.as_tensor(thresholds, dtype=torch.float32)[None]
            )
        return np.asarray(log_p[0].exp().numpy(), dtype=np.float64)

    def safe_probability(self, features: Sequence[float], thresholds: np.ndarray) -> np.ndarray:
        """p(safe) at each threshold for one grasp's features."""
        return np.asarray(self.probabilities(features, thresholds)[:, SAFE], dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON (a checkpoint's config keeps it): the weights as lists of floats, which
        round-trip float32 exactly."""
        return {
            "features": list(self.feature_names),
            "labels": self.labels,
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "weights": {name: value.tolist() for name, value in self.head.state_dict().items()},
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> FeatureReadout:
        names = tuple(str(n) for n in data["features"])
        head = IntervalOutcomeHead(1, len(names), fused_dim=READOUT_WIDTH, hidden=READOUT_WIDTH)
        head.load_state_dict({name: torch.tensor(value) for name, value in data["weights"].items()})
        return cls(
            head.eval(),
            torch.tensor(data["mean"], dtype=torch.float32),
            torch.tensor(data["scale"], dtype=torch.float32),
            names,
            int(data["labels"]),
        )


def fit_feature_readout(
    features: Sequence[Sequence[float]], thresholds: Sequence[float], outcomes: Sequence[int],
    feature_names: Sequence[str],
) -> FeatureReadout:  # fmt: skip
    """Fit the readout to one feature row, recorded threshold and outcome index (0 slip, 1 safe,
    2 damage) per training grasp; deterministic (seeded, single fit)."""
    if not (len(features) == len(thresholds) == len(outcomes)) or not features:
        raise ValueError("fit_feature_readout needs one feature row, threshold and outcome per grasp")
    table = torch.tensor([list(row) for row in features], dtype=torch.float32)
    # One grasp has no spread: a unit scale (its std would be NaN, and a NaN readout decides nothing).
    spread = table.std(0) if table.shape[0] > 1 else torch.ones(table.shape[1])
    mean, scale = table.mean(0), spread.clamp(min=1e-3)
    recorded = torch.tensor([[float(t)] for t in thresholds])
    labels = torch.tensor(list(outcomes))
    # Seeded without touching the caller's random state: training fits this before its first epoch.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        head = IntervalOutcomeHead(1, table.shape[1], fused_dim=READOUT_WIDTH, hidden=READOUT_WIDTH)
    population = fit_interval([float(t) for t in thresholds], list(outcomes))
    head.start_at(population.lower, population.upper, population.sharpness)
    optimiser = torch.optim.Adam(head.parameters(), lr=READOUT_LR, weight_decay=READOUT_WEIGHT_DECAY)
    inputs = (table - mean) / scale
    for _ in range(READOUT_STEPS):
        optimiser.zero_grad()
        log_p = head.score(head.fuse([inputs]), recorded)[:, 0]
        loss = F.nll_loss(log_p, labels)
        loss.backward()  # type: ignore[no-untyped-call]
        optimiser.step()
    return FeatureReadout(head.eval(), mean, scale, tuple(feature_names), len(outcomes))
