"""The grasp-outcome model: per-modality encoders, fused embedding, threshold head, fruit head.

The encoders are shared by pinch and slide. `embed` computes the fused embedding once per
episode; `score_thresholds` then scores any number of candidate thresholds in one batched
call of the small head, which is what makes a 13-candidate decision cheap.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from vtlog.models.attention import BlockAttention, SequenceEncoder
from vtlog.models.encoders import build_encoder
from vtlog.models.errors import ModelInputError
from vtlog.models.heads import FusionHead, GraspOutcomeHead, IntervalOutcomeHead, ObjectClassHead
from vtlog.models.presets import (
    GRASP_CLASS_NAMES,
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
    Family,
    Head,
    InputGeometry,
    Modality,
    ModelSpec,
)


def pinch_and_slide(modality: str, name: str, pinch: Tensor | None, slide: Tensor | None) -> Tensor:
    """Pinch and slide frames of one modality stacked on the batch axis: both share the
    modality's encoder, so one call on the larger batch embeds the two."""
    if pinch is None or slide is None:
        raise ModelInputError(f"a {modality} model needs the pinch and slide {name} sequences")
    if pinch.shape != slide.shape:
        raise ModelInputError(
            f"pinch and slide {name} sequences differ in shape: {tuple(pinch.shape)} vs {tuple(slide.shape)}"
        )
    return torch.cat([pinch, slide], dim=0)


class GraspOutcomeModel(nn.Module):
    """Four image sequences and a force threshold -> logits over (slip, safe, damage)."""

    class_names: tuple[str, ...] = GRASP_CLASS_NAMES

    def __init__(self, spec: ModelSpec, object_classes: Sequence[str] | None = None) -> None:
        super().__init__()
        if spec.task != "grasp":
            raise ModelInputError(f"GraspOutcomeModel needs a grasp spec, got task {spec.task!r}")
        self.spec = spec
        size = spec.size
        self.visual_encoder: SequenceEncoder | None = None
        self.tactile_encoder: SequenceEncoder | None = None
        if spec.uses_visual:
            self.visual_encoder = build_encoder(spec.family, spec.visual, spec.num_frames, size)
        if spec.uses_tactile:
            self.tactile_encoder = build_encoder(spec.family, spec.tactile, spec.num_frames, size)
        encoders = [e for e in (self.visual_encoder, self.tactile_encoder) if e is not None]
        # Two sequences (pinch, slide) per modality in use.
        self.head: FusionHead = (
            IntervalOutcomeHead(2 * len(encoders), encoders[0].embed_dim)
            if spec.head == "interval"
            else GraspOutcomeHead(2 * len(encoders), encoders[0].embed_dim, len(self.class_names))
        )
        self.object_classes: tuple[str, ...] = tuple(object_classes or ())
        self.object_head: ObjectClassHead | None = (
            ObjectClassHead(len(self.object_classes), self.head.fused_dim) if self.object_classes else None
        )

    def _sequence_embeddings(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
        return_attention: bool,
    ) -> tuple[list[Tensor], dict[str, list[BlockAttention]]]:
        """Embeddings in the order pinch visual, pinch tactile, slide visual, slide tactile."""
        pinch: list[Tensor] = []
        slide: list[Tensor] = []
        attention: dict[str, list[BlockAttention]] = {}
        for name, encoder, p, s in (
            ("visual", self.visual_encoder, pinch_visual, slide_visual),
            ("tactile", self.tactile_encoder, pinch_tactile, slide_tactile),
        ):
            if encoder is None:
                continue
            both = pinch_and_slide(self.spec.modality, name, p, s)
            b = both.shape[0] // 2
            if return_attention:
                emb, maps = encoder.forward_with_attention(both)
                attention[f"pinch_{name}"] = [_split_attention(m, 0, b) for m in maps]
                attention[f"slide_{name}"] = [_split_attention(m, b, 2 * b) for m in maps]
            else:
                emb = encoder(both)
            pinch.append(emb[:b])
            slide.append(emb[b:])
        return pinch + slide, attention

    def embed(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
    ) -> Tensor:
        """Frames (B, T, 3, H, W) per sequence (None for an unused modality) -> fused (B, 40)."""
        sequences, _ = self._sequence_embeddings(
            pinch_visual, pinch_tactile, slide_visual, slide_tactile, False
        )
        return self.head.fuse(sequences)

    def embed_with_attention(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
    ) -> tuple[Tensor, dict[str, list[BlockAttention]]]:
        """Like `embed`, computed with explicit attention, plus per-sequence per-block weights.

        The dict is keyed "pinch_visual", "pinch_tactile", "slide_visual", "slide_tactile"
        (those of the model's modality); each value lists one BlockAttention per block.
        """
        sequences, attention = self._sequence_embeddings(
            pinch_visual, pinch_tactile, slide_visual, slide_tactile, True
        )
        return self.head.fuse(sequences), attention

    def score_thresholds(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, 40) and thresholds (B, K) or (K,) -> logits (B, K, 3) in one head call
        (for the interval head, log-probabilities: softmax gives the same probabilities)."""
        return self.head.score(fused, thresholds)

    def safe_interval(self, fused: Tensor) -> Tensor | None:
        """Fused (B, 40) -> (B, 3) predicted slip limit, damage limit and sharpness, or None
        for the paper's head (it predicts no interval)."""
        if isinstance(self.head, IntervalOutcomeHead):
            return self.head.interval(fused)
        return None

    def forward(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
        thresholds: Tensor,
        with_object_logits: bool = False,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Training entry point: one threshold per sample, (B,) or (B, 1) -> logits (B, 3); with
        `with_object_logits`, also the object-class logits of the fused embedding, gradients
        flowing into the encoders (an auxiliary loss that teaches them what the object is)."""
        fused = self.embed(pinch_visual, pinch_tactile, slide_visual, slide_tactile)
        logits = self.score_thresholds(fused, thresholds.reshape(fused.shape[0], 1))[:, 0]
        if not with_object_logits:
            return logits
        if self.object_head is None:
            raise ModelInputError("this model was built without object classes; pass object_classes=...")
        return logits, self.object_head(fused)

    def classify_object(self, fused: Tensor) -> Tensor:
        """Object-class logits (B, classes) from the fused embedding; gradients stop at `fused`."""
        if self.object_head is None:
            raise ModelInputError("this model was built without object classes; pass object_classes=...")
        # The paper trains the fruit classifier on frozen encoders: never backpropagate into them.
        logits: Tensor = self.object_head(fused.detach())
        return logits


def _split_attention(maps: BlockAttention, start: int, stop: int) -> BlockAttention:
    """The batch slice [start, stop) of a block's attention maps."""
    return BlockAttention(spatial=maps.spatial[start:stop], temporal=maps.temporal[start:stop])


def build_grasp_model(
    family: Family = "vivit",
    preset: str = "small",
    modality: Modality = "visual_tactile",
    *,
    object_classes: Sequence[str] | None = None,
    visual: InputGeometry = VISUAL_GEOMETRY,
    tactile: InputGeometry = TACTILE_GRASP_GEOMETRY,
    num_frames: int = 8,
    head: Head = "paper",
) -> GraspOutcomeModel:
    """A randomly initialised grasp-outcome model; defaults are the paper's inputs (8 frames)
    and head (training defaults to the interval head: vtlog.training.train.TrainConfig)."""
    spec = ModelSpec(family, preset, "grasp", modality, visual, tactile, num_frames, head)
    return GraspOutcomeModel(spec, object_classes)
