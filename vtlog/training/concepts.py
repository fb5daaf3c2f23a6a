"""The concept recipe: how a grasp model with the concept head (vtlog.models.heads) is trained.

Two stages, each on labels every recording has:

1. The encoders learn the concepts. The tactile encoder's contact head learns where the gel is
   in contact, per patch of every tactile frame, from the contact masks computed from the frames
   themselves (`vtlog.inputs.contact_targets`); the object head, on the standardised fused
   embedding, learns the object's class from the grasp's label. Both losses reach the encoders.
   Augmentation keeps the physics: the tactile change scaled (a sensor's sensitivity) and shifted
   per colour channel (its lighting), each phase's frames moved by one frame (the robot's timing);
   the camera is left as it is (a hue jitter would change the fruit).
2. The outcome head is fitted on the concepts, the encoders frozen: the interval readout of
   `vtlog.policies.feature_readout` (standardised inputs, started at the population's interval,
   strong weight decay, a short deterministic fit) on each training grasp's concepts and its
   recorded threshold and outcome. With a few dozen censored labels this is what generalises: the
   same fit on the model's 40-value fused embedding stays at or below the fixed threshold
   (docs/experiments.md).

Early stopping reads the concept losses on the inner validation grasps (part of the training
objects, never the scored ones).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from vtlog.inputs.model_inputs import SEQUENCE_NAMES, batch_tensor, modality_of
from vtlog.models.grasp_model import GraspOutcomeModel
from vtlog.models.heads import ConceptOutcomeHead
from vtlog.policies.feature_readout import fit_feature_readout
from vtlog.training.errors import TrainingError

CONTACT_LOSS = 1.0
"""Weight of the contact head's loss beside the object-class loss (both about one nat at the start)."""
WEIGHT_DECAY = 0.05
PATIENCE = 8
"""Epochs without a lower validation concept loss before training stops."""
GAIN_RANGE = (0.8, 1.25)
OFFSET_LEVELS = 2.0
"""Standard deviation of the per-channel offset added to the tactile change, in grey levels."""
JITTER_SHARE = 0.5
"""Share of training samples whose phase is read one frame off (each phase decided on its own)."""


@dataclass(frozen=True)
class ConceptSettings:
    """The concept recipe's weights; `augment` False trains on the frames as recorded."""

    contact_loss: float = CONTACT_LOSS
    object_loss: float = 1.0
    augment: bool = True


def is_concept_model(model: torch.nn.Module) -> bool:
    """Whether a model has the concept head (and so trains with this recipe)."""
    return isinstance(getattr(model, "head", None), ConceptOutcomeHead)


def _jittered(batch: dict[str, Tensor], generator: torch.Generator) -> dict[str, Tensor]:
    """Per sample and phase, the frames beside the selected ones instead (with their contact
    targets), for `JITTER_SHARE` of them; camera and GelSight of a phase move together. The
    collated batch is the step's own: the chosen samples are replaced in place."""
    size = next(iter(batch.values())).shape[0]
    for phase in ("pinch", "slide"):
        moved = torch.rand(size, generator=generator) < JITTER_SHARE
        if not bool(moved.any()):
            continue
        for name in (f"{phase}_visual", f"{phase}_tactile", f"{phase}_tactile_contact"):
            partner = f"{phase}_tactile_partners_contact" if name.endswith("_contact") else f"{name}_partners"
            if name in batch and partner in batch:
                batch[name][moved] = batch[partner][moved]
    return batch


def augmented_change(frames: Tensor, reference: Tensor, gain: float, generator: torch.Generator) -> Tensor:
    """The tactile change of frames (B, T, 3, H, W) from their no-contact frames (B, 3, H, W), times
    `gain`, scaled per sample and shifted per sample and colour channel: gain * s * (x - r) + o,
    computed as x * (gain s) + (o - r gain s) in two passes over the frames."""
    size = frames.shape[0]
    low, high = GAIN_RANGE
    scale = (low + (high - low) * torch.rand(size, 1, 1, 1, 1, generator=generator)).to(frames.device) * gain
    offset = (torch.randn(size, 1, 3, 1, 1, generator=generator) * OFFSET_LEVELS * gain).to(frames.device)
    base = offset - reference.to(torch.float32).unsqueeze(1) * scale
    return torch.addcmul(base, frames.to(torch.float32), scale)


def concept_inputs(
    model: GraspOutcomeModel,
    batch: dict[str, Tensor],
    device: torch.device,
    generator: torch.Generator | None = None,
) -> tuple[list[Tensor | None], Tensor | None]:
    """The four model inputs of a batch and the contact targets (2B, T, gh, gw) of its tactile
    frames; augmented when a generator is given (training)."""
    spec = model.spec
    if generator is not None:
        batch = _jittered(batch, generator)
    reference = batch.get("reference")
    inputs: list[Tensor | None] = []
    for name in SEQUENCE_NAMES:
        modality = modality_of(name)
        if not (spec.uses_visual if modality == "visual" else spec.uses_tactile):
            inputs.append(None)
            continue
        frames = batch[name].to(device)
        if (
            generator is not None
            and modality == "tactile"
            and spec.inputs.uses_reference
            and reference is not None
        ):
            inputs.append(augmented_change(frames, reference.to(device), spec.inputs.tactile_gain, generator))
            continue
        inputs.append(
            batch_tensor(frames, modality, spec.inputs, None if reference is None else reference.to(device))
        )
    targets = None
    if "pinch_tactile_contact" in batch and "slide_tactile_contact" in batch:
        targets = torch.cat([batch["pinch_tactile_contact"], batch["slide_tactile_contact"]]).to(device)
    return inputs, targets


def contact_loss(logits: Tensor, targets: Tensor) -> Tensor:
    """Binary cross-entropy of the contact logits (N, T, gh, gw) against the per-patch contact
    shares (N, T, gh', gw'); targets on another grid (a CNN's feature map) are area-averaged to it."""
    if targets.shape[-2:] != logits.shape[-2:]:
        n, t = targets.shape[:2]
        pooled = F.adaptive_avg_pool2d(
            targets.reshape(n * t, 1, *targets.shape[-2:]), (int(logits.shape[-2]), int(logits.shape[-1]))
        )
        targets = pooled.reshape(n, t, *logits.shape[-2:])
    return F.binary_cross_entropy_with_logits(logits.float(), targets.float())


def concept_step(
    model: GraspOutcomeModel,
    batch: dict[str, Tensor],
    device: torch.device,
    settings: ConceptSettings,
    generator: torch.Generator | None,
) -> tuple[Tensor, Tensor, Tensor]:
    """One batch of stage 1: (object-class logits, object-class targets, the weighted contact
    loss); the caller adds the object-class cross-entropy, times `settings.object_loss`."""
    inputs, targets = concept_inputs(model, batch, device, generator)
    if targets is None:
        raise TrainingError("the concept recipe needs contact targets in the batch (touch_targets=True)")
    outputs = model.training_outputs(*inputs)
    if outputs.object_logits is None or outputs.contact_logits is None:
        raise TrainingError("the concept recipe needs an object head and a contact head")
    contact = contact_loss(outputs.contact_logits, targets)
    classes = batch["object_class"].to(device)
    known = classes >= 0  # a validation grasp of a class no training grasp has teaches no class
    return outputs.object_logits[known], classes[known], settings.contact_loss * contact


@dataclass(frozen=True)
class ConceptFit:
    """What stage 2 fitted: on how many training grasps, and the concepts' names."""

    labels: int
    concepts: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"labels": self.labels, "concepts": list(self.concepts)}


def grasp_concepts(
    model: GraspOutcomeModel, dataset: Dataset[dict[str, Tensor]], device: torch.device, batch_size: int = 16
) -> tuple[Tensor, Tensor, Tensor]:
    """(concepts (N, K), recorded thresholds (N,), outcomes (N,)) of a dataset's grasps, the model
    in eval mode (no augmentation)."""
    model.eval()
    rows: list[Tensor] = []
    thresholds: list[Tensor] = []
    outcomes: list[Tensor] = []
    with torch.no_grad():
        for batch in DataLoader(dataset, batch_size=batch_size, shuffle=False):
            inputs, _ = concept_inputs(model, batch, device)
            concepts = model.concepts(model.embed(*inputs))
            assert concepts is not None
            rows.append(concepts.cpu())
            thresholds.append(batch["threshold"])
            outcomes.append(batch["outcome"])
    return torch.cat(rows), torch.cat(thresholds), torch.cat(outcomes)


def fit_concept_head(
    model: GraspOutcomeModel, dataset: Dataset[dict[str, Tensor]], device: torch.device
) -> ConceptFit:
    """Stage 2: fit the concept head's interval readout to the training grasps' concepts (the
    encoders untouched), deterministically; the model is left in eval mode."""
    head = model.head
    if not isinstance(head, ConceptOutcomeHead):
        raise TrainingError("only a concept model has a concept head to fit")
    concepts, thresholds, outcomes = grasp_concepts(model, dataset, device)
    if not torch.isfinite(concepts).all():
        raise TrainingError("the model's concepts are not finite on the training grasps: training diverged")
    names = model.concept_names()
    readout = fit_feature_readout(
        concepts.tolist(), [float(t) for t in thresholds], [int(o) for o in outcomes], names
    )
    target = head.concepts
    with torch.no_grad():
        target.readout.load_state_dict(readout.head.state_dict())
        target.concept_mean.copy_(readout.mean.flatten().to(target.concept_mean.device))
        target.concept_scale.copy_(readout.scale.flatten().to(target.concept_scale.device))
    return ConceptFit(len(outcomes), names)


def trainable_in_stage_one(model: GraspOutcomeModel) -> Sequence[torch.nn.Parameter]:
    """The parameters stage 1 trains: all but the concept head's readout (fitted in stage 2)."""
    head = model.head
    fitted = {id(p) for p in head.concepts.parameters()} if isinstance(head, ConceptOutcomeHead) else set()
    return [p for p in model.parameters() if p.requires_grad and id(p) not in fitted]


__all__ = [
    "CONTACT_LOSS",
    "PATIENCE",
    "WEIGHT_DECAY",
    "ConceptFit",
    "ConceptSettings",
    "concept_inputs",
    "concept_step",
    "contact_loss",
    "fit_concept_head",
    "grasp_concepts",
    "is_concept_model",
    "trainable_in_stage_one",
]
