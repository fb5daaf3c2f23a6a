"""Prediction heads on top of the sequence embeddings.

Two grasp-outcome heads share the fusion (the sequence embeddings concatenated and projected
to a fused embedding of 40) and the interface `fuse` / `score`:

- `GraspOutcomeHead` (`--head paper`) follows the paper: the threshold goes through
  Linear(1,8) -> LeakyReLU -> Linear(8,20); the concatenation (60) goes through an MLP
  60-30-15-3 with LeakyReLU. Nothing ties the outcomes of two thresholds together.
- `IntervalOutcomeHead` (`--head interval`) builds the physics in: the outcome
  at threshold t is ordered, slip below the object's slip limit a, damage above its damage
  limit b, safe between. From the fused embedding it predicts a < b and a sharpness s, and
  p(slip | t) = sigmoid((a - t) / s), p(damage | t) = sigmoid((t - b) / s), p(safe) the rest
  (positive whenever a < b). It returns log-probabilities, so softmax gives the probabilities
  back and cross-entropy is the likelihood of the recorded outcome at the recorded threshold
  (each label is a censored look at the interval).

`ConceptHead` (`--head concept`, the default of new models) is the interval head on what the
network perceives rather than on its whole fused embedding: the touch its tactile encoder's
contact head reads (the pinch's peak and the slide's mean contact area) and the object class
its object head reads (class probabilities). A few dozen censored labels cannot fit a head on a
40-value embedding (it stays at the population's interval or chases noise), but they can fit
one on a handful of named quantities, each learned from labels every recording has (contact
masks computed from the frames, the object's class), a concept bottleneck.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
from einops import repeat
from torch import Tensor, nn

from vtlog.models.errors import ModelInputError
from vtlog.models.presets import FUSED_DIM, THRESHOLD_SPAN


class ThresholdEmbedding(nn.Module):
    """A scalar force threshold -> a 20-d embedding: Linear(1,8) -> LeakyReLU -> Linear(8,20)."""

    def __init__(self, hidden: int = 8, out: int = 20) -> None:
        super().__init__()
        self.fc1 = nn.Linear(1, hidden)
        self.fc2 = nn.Linear(hidden, out)
        self.out_features = out

    def forward(self, thresholds: Tensor) -> Tensor:
        """(..., 1) -> (..., 20)."""
        out: Tensor = self.fc2(F.leaky_relu(self.fc1(thresholds)))
        return out


def per_grasp_thresholds(fused: Tensor, thresholds: Tensor) -> Tensor:
    """Thresholds (K,) shared by every grasp, or (B, K), as (B, K) for fused (B, F)."""
    if thresholds.ndim == 1:
        thresholds = repeat(thresholds, "k -> b k", b=fused.shape[0])
    if thresholds.ndim != 2 or thresholds.shape[0] != fused.shape[0]:
        raise ModelInputError(
            f"thresholds must be (K,) or (B, K) with B={fused.shape[0]}, got {tuple(thresholds.shape)}"
        )
    return thresholds


class FusionHead(nn.Module):
    """What the grasp-outcome heads share: the sequence embeddings fused to `fused_dim`, and with
    `norm` standardised (each grasp's fused values to zero mean and unit spread, a layer norm
    without parameters: the same at training and inference, whatever the batch): the fused
    embedding of a trained model varies little around a large offset, which a head reading it raw
    cannot learn from (docs/experiments.md)."""

    def __init__(
        self, num_sequences: int, sequence_dim: int, fused_dim: int = FUSED_DIM, norm: bool = False
    ) -> None:
        super().__init__()
        self.fusion = nn.Linear(num_sequences * sequence_dim, fused_dim)
        self.fused_dim = fused_dim
        self.norm: nn.LayerNorm | None = nn.LayerNorm(fused_dim, elementwise_affine=False) if norm else None

    def score(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        raise NotImplementedError

    def fuse(self, sequence_embeddings: list[Tensor]) -> Tensor:
        """Concatenated (B, S*D) sequence embeddings -> fused embedding (B, fused_dim), in fp32."""
        joint = torch.cat(sequence_embeddings, dim=-1).float()
        # The head is tiny: keep it in fp32 even under autocast, so bf16 rounding stays in the encoders.
        with torch.autocast(device_type=joint.device.type, enabled=False):
            fused: Tensor = self.fusion(joint)
            if self.norm is not None:
                fused = self.norm(fused)
        return fused


class GraspOutcomeHead(FusionHead):
    """Fusion of sequence embeddings plus the per-threshold outcome MLP (slip / safe / damage)."""

    def __init__(
        self,
        num_sequences: int,
        sequence_dim: int,
        num_classes: int = 3,
        fused_dim: int = FUSED_DIM,
        norm: bool = False,
    ) -> None:
        super().__init__(num_sequences, sequence_dim, fused_dim, norm)
        self.threshold = ThresholdEmbedding()
        self.fc1 = nn.Linear(fused_dim + self.threshold.out_features, 30)
        self.fc2 = nn.Linear(30, 15)
        self.out = nn.Linear(15, num_classes)

    def score(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, F) and thresholds (B, K) or (K,) -> logits (B, K, classes), one batched call."""
        thresholds = per_grasp_thresholds(fused, thresholds)
        k = thresholds.shape[1]
        with torch.autocast(device_type=fused.device.type, enabled=False):
            act = self.threshold(thresholds.float()[..., None])
            joint = torch.cat([repeat(fused.float(), "b f -> b k f", k=k), act], dim=-1)
            hidden = F.leaky_relu(self.fc2(F.leaky_relu(self.fc1(joint))))
            logits: Tensor = self.out(hidden)
        return logits


class IntervalOutcomeHead(FusionHead):
    """Fusion plus a per-grasp safe interval (a < b) and sharpness s; see the module docstring.

    `span` is the threshold range the interval is parametrised in (its centre and half-width
    scale the raw outputs, so the initial interval covers the middle of the candidates).
    """

    MIN_SHARPNESS = 0.05
    """In units of the span's half-width: keeps p(safe) from becoming a step (overconfidence
    on a few labels) without hiding a sharp limit."""

    def __init__(
        self,
        num_sequences: int,
        sequence_dim: int,
        fused_dim: int = FUSED_DIM,
        span: tuple[float, float] = THRESHOLD_SPAN,
        hidden: int = 30,
        norm: bool = False,
    ) -> None:
        super().__init__(num_sequences, sequence_dim, fused_dim, norm)
        self.fc1 = nn.Linear(fused_dim, hidden)
        self.out = nn.Linear(hidden, 3)  # lower limit, log-gap, sharpness (raw)
        self.centre = (span[0] + span[1]) / 2
        self.half_width = (span[1] - span[0]) / 2
        with torch.no_grad():  # start at the middle third of the span, a moderate sharpness
            self.out.bias.copy_(torch.tensor([-1.0 / 3.0, math.log(math.expm1(2.0 / 3.0)), -1.0]))

    def start_at(self, lower: float, upper: float, sharpness: float) -> None:
        """Predict (lower, upper, sharpness) for every grasp before training: the output layer's
        weights zeroed, its bias set to that interval. Training from the interval the labels
        alone support (the population's), the model only has to learn how a grasp differs."""
        half = self.half_width
        gap = max(upper - lower, 1e-3) / half
        share = max(sharpness / half - self.MIN_SHARPNESS, 1e-3)
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.bias.copy_(
                torch.tensor([(lower - self.centre) / half, _inverse_softplus(gap), _inverse_softplus(share)])
            )

    def interval(self, fused: Tensor) -> Tensor:
        """Fused (B, F) -> (B, 3): slip limit a, damage limit b (> a), sharpness s, in threshold units."""
        with torch.autocast(device_type=fused.device.type, enabled=False):
            raw = self.out(F.leaky_relu(self.fc1(fused.float())))
            lower = self.centre + self.half_width * raw[:, 0]
            upper = lower + self.half_width * F.softplus(raw[:, 1])
            sharpness = self.half_width * (self.MIN_SHARPNESS + F.softplus(raw[:, 2]))
        return torch.stack([lower, upper, sharpness], dim=-1)

    def score(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, F) and thresholds (B, K) or (K,) -> log-probabilities (B, K, 3)."""
        return interval_log_probabilities(
            self.interval(fused), per_grasp_thresholds(fused, thresholds).float()
        )


def interval_log_probabilities(limits: Tensor, thresholds: Tensor) -> Tensor:
    """(B, 3) limits (a, b, s) and (B, K) thresholds -> log p(slip, safe, damage) (B, K, 3).

    p(safe) = 1 - sigmoid(x) - sigmoid(y), x = (a - t)/s, y = (t - b)/s, equals both
    sigmoid(-x) - sigmoid(y) and sigmoid(-y) - sigmoid(x); each log is taken in the form whose
    subtracted term is the smaller (below / above the interval's middle), so log p(safe) stays
    accurate, and its gradient alive, for thresholds far outside the interval."""
    lower, upper, sharpness = (limits[:, i : i + 1] for i in range(3))
    x = (lower - thresholds) / sharpness
    y = (thresholds - upper) / sharpness
    log_slip = F.logsigmoid(x)
    log_damage = F.logsigmoid(y)
    below_middle = _log_difference(F.logsigmoid(-x), log_damage)
    above_middle = _log_difference(F.logsigmoid(-y), log_slip)
    log_safe = torch.where(thresholds <= (lower + upper) / 2, below_middle, above_middle)
    return torch.stack([log_slip, log_safe, log_damage], dim=-1)


def _inverse_softplus(value: float) -> float:
    """y with softplus(y) = value (> 0)."""
    return value + math.log(-math.expm1(-value))


def _log_difference(log_big: Tensor, log_small: Tensor) -> Tensor:
    """log(exp(log_big) - exp(log_small)) for log_small < log_big; the clamp keeps it finite
    where float32 rounds the two together."""
    return log_big + torch.log1p(-torch.exp(torch.clamp(log_small - log_big, max=-1e-7)))


class ConceptHead(nn.Module):
    """The interval head on the concepts a grasp model perceives (module docstring): the concept
    vector is standardised by the training grasps' mean and spread (buffers set when the head is
    fitted, `vtlog.training.concepts`) and read by a small interval head."""

    WIDTH = 16

    def __init__(self, num_concepts: int) -> None:
        super().__init__()
        self.num_concepts = num_concepts
        self.readout = IntervalOutcomeHead(1, num_concepts, fused_dim=self.WIDTH, hidden=self.WIDTH)
        self.register_buffer("concept_mean", torch.zeros(num_concepts))
        self.register_buffer("concept_scale", torch.ones(num_concepts))

    concept_mean: Tensor
    concept_scale: Tensor

    def standardised(self, concepts: Tensor) -> Tensor:
        """(B, K) concepts -> (B, K) in training spreads from the training mean."""
        if concepts.shape[-1] != self.num_concepts:
            raise ModelInputError(
                f"the concept head reads {self.num_concepts} concepts, got {concepts.shape[-1]}"
            )
        return (concepts.float() - self.concept_mean) / self.concept_scale

    def interval(self, concepts: Tensor) -> Tensor:
        """(B, K) concepts -> (B, 3) slip limit, damage limit, sharpness."""
        with torch.autocast(device_type=concepts.device.type, enabled=False):
            return self.readout.interval(self.readout.fuse([self.standardised(concepts)]))

    def score(self, concepts: Tensor, thresholds: Tensor) -> Tensor:
        """(B, K) concepts and thresholds (B, K') or (K',) -> log-probabilities (B, K', 3)."""
        return interval_log_probabilities(
            self.interval(concepts), per_grasp_thresholds(concepts, thresholds).float()
        )


class ConceptOutcomeHead(FusionHead):
    """The fusion (standardised) for the object head, and the outcome read from the concepts: a
    grasp's embedding is the fused embedding followed by its concepts (`GraspOutcomeModel.embed`),
    and `score` / `interval` read the concepts alone."""

    def __init__(
        self, num_sequences: int, sequence_dim: int, num_concepts: int, fused_dim: int = FUSED_DIM
    ) -> None:
        super().__init__(num_sequences, sequence_dim, fused_dim, norm=True)
        self.concepts = ConceptHead(num_concepts)

    def concept_part(self, embedding: Tensor) -> Tensor:
        """The concepts of a grasp embedding (B, fused_dim + K) -> (B, K)."""
        if embedding.shape[-1] != self.fused_dim + self.concepts.num_concepts:
            raise ModelInputError(
                f"a concept model's grasp embedding has {self.fused_dim + self.concepts.num_concepts} values "
                f"(fused, then concepts), got {embedding.shape[-1]}"
            )
        return embedding[..., self.fused_dim :]

    def interval(self, embedding: Tensor) -> Tensor:
        """(B, fused_dim + K) -> (B, 3): slip limit, damage limit, sharpness."""
        return self.concepts.interval(self.concept_part(embedding))

    def score(self, embedding: Tensor, thresholds: Tensor) -> Tensor:
        """(B, fused_dim + K) and thresholds (B, K') or (K',) -> log-probabilities (B, K', 3)."""
        return self.concepts.score(self.concept_part(embedding), thresholds)


class SlipHead(nn.Module):
    """Concatenated sequence embeddings -> slip / no-slip logits."""

    def __init__(self, num_sequences: int, sequence_dim: int, num_classes: int = 2) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(num_sequences * sequence_dim)
        self.out = nn.Linear(num_sequences * sequence_dim, num_classes)

    def forward(self, sequence_embeddings: list[Tensor]) -> Tensor:
        """list of (B, D) -> (B, classes)."""
        logits: Tensor = self.out(self.norm(torch.cat(sequence_embeddings, dim=-1)))
        return logits


class ObjectClassHead(nn.Module):
    """An MLP on the fused embedding (trained with the encoders frozen) -> object-class logits."""

    def __init__(self, num_classes: int, fused_dim: int = FUSED_DIM, hidden: int = 32) -> None:
        super().__init__()
        self.fc1 = nn.Linear(fused_dim, hidden)
        self.out = nn.Linear(hidden, num_classes)
        self.num_classes = num_classes

    def forward(self, fused: Tensor) -> Tensor:
        """(B, fused_dim) -> (B, classes)."""
        logits: Tensor = self.out(F.leaky_relu(self.fc1(fused)))
        return logits
