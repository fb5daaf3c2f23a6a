"""The slip-detection model: 14 frames of camera and/or GelSight -> slip / no slip."""

from __future__ import annotations

from torch import Tensor, nn

from vtlog.models.attention import BlockAttention, SequenceEncoder
from vtlog.models.encoders import build_encoder
from vtlog.models.errors import ModelInputError
from vtlog.models.heads import SlipHead
from vtlog.models.presets import (
    SLIP_CLASS_NAMES,
    SLIP_FRAME_OFFSETS,
    TACTILE_SLIP_GEOMETRY,
    VISUAL_GEOMETRY,
    Family,
    InputGeometry,
    Modality,
    ModelSpec,
)


class SlipDetectionModel(nn.Module):
    """One camera and/or one GelSight sequence -> logits over (no_slip, slip)."""

    class_names: tuple[str, ...] = SLIP_CLASS_NAMES

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        if spec.task != "slip":
            raise ModelInputError(f"SlipDetectionModel needs a slip spec, got task {spec.task!r}")
        self.spec = spec
        self.visual_encoder: SequenceEncoder | None = None
        self.tactile_encoder: SequenceEncoder | None = None
        if spec.uses_visual:
            self.visual_encoder = build_encoder(spec.family, spec.visual, spec.num_frames, spec.size)
        if spec.uses_tactile:
            self.tactile_encoder = build_encoder(spec.family, spec.tactile, spec.num_frames, spec.size)
        encoders = [e for e in (self.visual_encoder, self.tactile_encoder) if e is not None]
        self.head = SlipHead(len(encoders), encoders[0].embed_dim, len(self.class_names))

    def _embeddings(
        self, visual: Tensor | None, tactile: Tensor | None, return_attention: bool
    ) -> tuple[list[Tensor], dict[str, list[BlockAttention]]]:
        embeddings: list[Tensor] = []
        attention: dict[str, list[BlockAttention]] = {}
        for name, encoder, frames in (
            ("visual", self.visual_encoder, visual),
            ("tactile", self.tactile_encoder, tactile),
        ):
            if encoder is None:
                continue
            if frames is None:
                raise ModelInputError(f"a {self.spec.modality} slip model needs the {name} sequence")
            if return_attention:
                emb, attention[name] = encoder.forward_with_attention(frames)
            else:
                emb = encoder(frames)
            embeddings.append(emb)
        return embeddings, attention

    def forward(self, visual: Tensor | None, tactile: Tensor | None) -> Tensor:
        """Frames (B, T, 3, H, W) per modality (None if unused) -> logits (B, 2)."""
        embeddings, _ = self._embeddings(visual, tactile, False)
        logits: Tensor = self.head(embeddings)
        return logits

    def forward_with_attention(
        self, visual: Tensor | None, tactile: Tensor | None
    ) -> tuple[Tensor, dict[str, list[BlockAttention]]]:
        """Logits computed with explicit attention, plus weights keyed "visual" / "tactile"."""
        embeddings, attention = self._embeddings(visual, tactile, True)
        return self.head(embeddings), attention


def build_slip_model(
    family: Family = "vivit",
    preset: str = "small",
    modality: Modality = "visual_tactile",
    *,
    visual: InputGeometry = VISUAL_GEOMETRY,
    tactile: InputGeometry = TACTILE_SLIP_GEOMETRY,
    num_frames: int = len(SLIP_FRAME_OFFSETS),
) -> SlipDetectionModel:
    """A randomly initialised slip-detection model; defaults are the paper's inputs (14 frames)."""
    return SlipDetectionModel(ModelSpec(family, preset, "slip", modality, visual, tactile, num_frames))
