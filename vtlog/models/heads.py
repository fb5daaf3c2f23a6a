"""Prediction heads on top of the sequence embeddings.

The grasp-outcome head follows the paper: the sequence embeddings are concatenated and
projected to a fused embedding of 40; the threshold goes through Linear(1,8) -> LeakyReLU ->
Linear(8,20); their concatenation (60) goes through an MLP 60-30-15-3 with LeakyReLU.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from einops import repeat
from torch import Tensor, nn

from vtlog.models.errors import ModelInputError
from vtlog.models.presets import FUSED_DIM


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


class GraspOutcomeHead(nn.Module):
    """Fusion of sequence embeddings plus the per-threshold outcome MLP (slip / safe / damage)."""

    def __init__(
        self, num_sequences: int, sequence_dim: int, num_classes: int = 3, fused_dim: int = FUSED_DIM
    ) -> None:
        super().__init__()
        self.fusion = nn.Linear(num_sequences * sequence_dim, fused_dim)
        self.threshold = ThresholdEmbedding()
        self.fc1 = nn.Linear(fused_dim + self.threshold.out_features, 30)
        self.fc2 = nn.Linear(30, 15)
        self.out = nn.Linear(15, num_classes)
        self.fused_dim = fused_dim

    def fuse(self, sequence_embeddings: list[Tensor]) -> Tensor:
        """Concatenated (B, S*D) sequence embeddings -> fused embedding (B, fused_dim), in fp32."""
        joint = torch.cat(sequence_embeddings, dim=-1).float()
        # The head is tiny: keep it in fp32 even under autocast, so bf16 rounding stays in the encoders.
        with torch.autocast(device_type=joint.device.type, enabled=False):
            fused: Tensor = self.fusion(joint)
        return fused

    def score(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, F) and thresholds (B, K) or (K,) -> logits (B, K, classes), one batched call."""
        if thresholds.ndim == 1:
            thresholds = repeat(thresholds, "k -> b k", b=fused.shape[0])
        if thresholds.ndim != 2 or thresholds.shape[0] != fused.shape[0]:
            raise ModelInputError(
                f"thresholds must be (K,) or (B, K) with B={fused.shape[0]}, got {tuple(thresholds.shape)}"
            )
        k = thresholds.shape[1]
        with torch.autocast(device_type=fused.device.type, enabled=False):
            act = self.threshold(thresholds.float()[..., None])
            joint = torch.cat([repeat(fused.float(), "b f -> b k f", k=k), act], dim=-1)
            hidden = F.leaky_relu(self.fc2(F.leaky_relu(self.fc1(joint))))
            logits: Tensor = self.out(hidden)
        return logits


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
