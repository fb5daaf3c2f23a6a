"""The grasp-outcome model: per-modality encoders, fused embedding, threshold head, fruit head.

The encoders are shared by pinch and slide. `embed` computes the grasp embedding once per
episode; `score_thresholds` then scores any number of candidate thresholds in one batched
call of the small head, which is what makes a 13-candidate decision cheap.

A model with the concept head (vtlog.models.heads.ConceptOutcomeHead, the default of new models)
also has a contact head on its tactile encoder: per patch of every tactile frame, the logit that
the gel is in contact there, trained on the contact masks computed from the frames themselves.
Its grasp embedding is the fused embedding followed by the concepts the outcome is read from:
the log of the pinch's peak and the slide's mean predicted contact area, and the object head's
class probabilities.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from vtlog.models.attention import BlockAttention, SequenceEncoder
from vtlog.models.encoders import build_encoder
from vtlog.models.errors import ModelInputError
from vtlog.models.heads import (
    ConceptOutcomeHead,
    FusionHead,
    GraspOutcomeHead,
    IntervalOutcomeHead,
    ObjectClassHead,
)
from vtlog.models.input_spec import PAPER_INPUTS, TOUCH_INPUTS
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

TOUCH_CONCEPTS = ("log_pinch_peak_contact", "log_slide_mean_contact")
"""The touch the concept head reads, from the contact head's per-patch contact probabilities."""
CONTACT_FLOOR = 1e-3
"""The smallest contact area (share of the frame) the touch concepts' logarithm takes."""


@dataclass(frozen=True)
class TrainingOutputs:
    """What a training step reads of one batch: the fused embedding (B, F), the object-class
    logits (None without an object head) and the contact logits (2B, T, gh, gw) of the pinch's
    then the slide's tactile frames (None without a contact head)."""

    fused: Tensor
    object_logits: Tensor | None
    contact_logits: Tensor | None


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
        if spec.inputs.version >= 2:
            for encoder in encoders:
                patch_embed = getattr(encoder, "patch_embed", None)
                if patch_embed is not None:
                    patch_embed.fold_scaling = True
        self.object_classes: tuple[str, ...] = tuple(object_classes or ())
        # Two sequences (pinch, slide) per modality in use.
        sequences, width = 2 * len(encoders), encoders[0].embed_dim
        self.head: FusionHead
        if spec.head == "concept":
            self.head = ConceptOutcomeHead(sequences, width, len(TOUCH_CONCEPTS) + len(self.object_classes))
        elif spec.head == "interval":
            self.head = IntervalOutcomeHead(sequences, width, norm=spec.fused_norm)
        else:
            self.head = GraspOutcomeHead(sequences, width, len(self.class_names), norm=spec.fused_norm)
        self.object_head: ObjectClassHead | None = (
            ObjectClassHead(len(self.object_classes), self.head.fused_dim) if self.object_classes else None
        )
        self.contact_head: nn.Linear | None = None
        if spec.contact_head:
            assert self.tactile_encoder is not None  # the spec checks it
            self.contact_head = nn.Linear(token_width(self.tactile_encoder), 1)

    def _sequence_embeddings(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
        return_attention: bool,
    ) -> tuple[list[Tensor], dict[str, list[BlockAttention]], Tensor | None]:
        """Embeddings in the order pinch visual, pinch tactile, slide visual, slide tactile, and
        (with a contact head) the contact logits (2B, T, gh, gw) of the tactile frames."""
        pinch: list[Tensor] = []
        slide: list[Tensor] = []
        attention: dict[str, list[BlockAttention]] = {}
        contact: Tensor | None = None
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
                if name == "tactile" and self.contact_head is not None:
                    contact = self.contact_logits(encoder.encode_tokens(both)[1])
            elif name == "tactile" and self.contact_head is not None:
                emb, tokens = encoder.encode_tokens(both)
                contact = self.contact_logits(tokens)
            else:
                emb = encoder(both)
            pinch.append(emb[:b])
            slide.append(emb[b:])
        return pinch + slide, attention, contact

    def contact_logits(self, tokens: Tensor) -> Tensor:
        """The contact head on tactile tokens (N, T, gh, gw, C) -> logits (N, T, gh, gw), fp32."""
        if self.contact_head is None:
            raise ModelInputError("this model has no contact head")
        with torch.autocast(device_type=tokens.device.type, enabled=False):
            logits: Tensor = self.contact_head(tokens.float()).squeeze(-1)
        return logits

    def grasp_embedding(self, fused: Tensor, contact_logits: Tensor | None) -> Tensor:
        """The embedding `score_thresholds` reads: the fused embedding, then for the concept head
        its concepts (the touch of `contact_logits`, pinch then slide, and the class probabilities)."""
        if not isinstance(self.head, ConceptOutcomeHead):
            return fused
        if contact_logits is None:
            raise ModelInputError("the concept head needs the tactile frames' contact logits")
        b = fused.shape[0]
        area = torch.sigmoid(contact_logits.float()).mean(dim=(2, 3))  # (2B, T): share of each frame
        touch = torch.stack([area[:b].amax(dim=1), area[b:].mean(dim=1)], dim=-1)
        parts = [fused, torch.log(torch.clamp(touch, min=CONTACT_FLOOR))]
        if self.object_head is not None:
            parts.append(torch.softmax(self.object_head(fused).float(), dim=-1))
        return torch.cat(parts, dim=-1)

    def fused_part(self, embedding: Tensor) -> Tensor:
        """The fused embedding (B, 40) of a grasp embedding (`embed`'s output)."""
        return embedding[..., : self.head.fused_dim]

    def concepts(self, embedding: Tensor) -> Tensor | None:
        """The concepts (B, K) of a concept model's grasp embedding; None for the other heads."""
        if isinstance(self.head, ConceptOutcomeHead):
            return self.head.concept_part(embedding)
        return None

    def concept_names(self) -> tuple[str, ...]:
        """Names of the concepts a concept head reads (empty for the other heads)."""
        if not isinstance(self.head, ConceptOutcomeHead):
            return ()
        return (*TOUCH_CONCEPTS, *(f"p_{name}" for name in self.object_classes))

    def embed(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
    ) -> Tensor:
        """Frames (B, T, 3, H, W) per sequence (None for an unused modality) -> the grasp embedding:
        fused (B, 40), followed for the concept head by its concepts (`grasp_embedding`)."""
        sequences, _, contact = self._sequence_embeddings(
            pinch_visual, pinch_tactile, slide_visual, slide_tactile, False
        )
        return self.grasp_embedding(self.head.fuse(sequences), contact)

    def training_outputs(
        self,
        pinch_visual: Tensor | None,
        pinch_tactile: Tensor | None,
        slide_visual: Tensor | None,
        slide_tactile: Tensor | None,
    ) -> TrainingOutputs:
        """The fused embedding, object-class logits and contact logits of a batch, gradients flowing
        into the encoders (what the concept recipe trains on)."""
        sequences, _, contact = self._sequence_embeddings(
            pinch_visual, pinch_tactile, slide_visual, slide_tactile, False
        )
        fused = self.head.fuse(sequences)
        objects = self.object_head(fused) if self.object_head is not None else None
        return TrainingOutputs(fused, objects, contact)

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
        sequences, attention, contact = self._sequence_embeddings(
            pinch_visual, pinch_tactile, slide_visual, slide_tactile, True
        )
        return self.grasp_embedding(self.head.fuse(sequences), contact), attention

    def score_thresholds(self, fused: Tensor, thresholds: Tensor) -> Tensor:
        """Fused (B, 40) and thresholds (B, K) or (K,) -> logits (B, K, 3) in one head call
        (for the interval head, log-probabilities: softmax gives the same probabilities)."""
        return self.head.score(fused, thresholds)

    def safe_interval(self, fused: Tensor) -> Tensor | None:
        """Grasp embedding (`embed`) -> (B, 3) predicted slip limit, damage limit and sharpness, or
        None for the paper's head (it predicts no interval)."""
        if isinstance(self.head, IntervalOutcomeHead | ConceptOutcomeHead):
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
        return logits, self.object_head(self.fused_part(fused))

    def classify_object(self, fused: Tensor) -> Tensor:
        """Object-class logits (B, classes) from the fused embedding; gradients stop at `fused`."""
        if self.object_head is None:
            raise ModelInputError("this model was built without object classes; pass object_classes=...")
        # The paper trains the fruit classifier on frozen encoders: never backpropagate into them.
        logits: Tensor = self.object_head(self.fused_part(fused).detach())
        return logits


def token_width(encoder: SequenceEncoder) -> int:
    """Channels of an encoder's per-place features (`encode_tokens`): a transformer's embedding
    size, a CNN+LSTM's last feature map."""
    cnn = getattr(encoder, "cnn", None)
    return int(cnn.out_features) if cnn is not None else int(encoder.embed_dim)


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
    touch: bool = False,
) -> GraspOutcomeModel:
    """A randomly initialised grasp-outcome model; defaults are the paper's inputs (8 frames)
    and head (training defaults to the concept head: vtlog.training.train.TrainConfig). `touch`:
    the touch inputs (version 2), a contact head and a standardised fused embedding, as the
    concept head needs (and implies)."""
    touch = touch or head == "concept"
    spec = ModelSpec(
        family, preset, "grasp", modality, visual, tactile, num_frames, head,
        inputs=TOUCH_INPUTS if touch else PAPER_INPUTS, contact_head=touch, fused_norm=touch,
    )  # fmt: skip
    return GraspOutcomeModel(spec, object_classes)
