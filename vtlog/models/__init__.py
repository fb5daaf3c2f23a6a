"""vtlog's model library: TimeSformer, ViViT and CNN+LSTM encoders, grasp and slip models.

Models take frames as (B, T, C, H, W) float tensors of raw 0..255 pixels and never read
files; checkpoints (safetensors + JSON) are the only I/O, in `vtlog.models.checkpoint`.
"""

from __future__ import annotations

from vtlog.models.attention import BlockAttention, SequenceEncoder
from vtlog.models.checkpoint import (
    CheckpointConfig,
    checkpoint_config,
    load_checkpoint,
    load_weights,
    read_checkpoint_config,
    save_checkpoint,
)
from vtlog.models.cnn_lstm import CnnLstmEncoder
from vtlog.models.encoders import build_encoder
from vtlog.models.errors import ModelInputError
from vtlog.models.grasp_model import GraspOutcomeModel, build_grasp_model
from vtlog.models.presets import (
    FAMILIES,
    FRUIT_CLASS_NAMES,
    GRASP_CLASS_NAMES,
    MODALITIES,
    PINCH_FRAME_INDICES,
    PRESET_NAMES,
    PRESETS,
    SLIDE_FRAME_INDICES,
    SLIP_CLASS_NAMES,
    SLIP_FRAME_OFFSETS,
    TACTILE_GRASP_GEOMETRY,
    TACTILE_SLIP_GEOMETRY,
    VISUAL_GEOMETRY,
    InputGeometry,
    ModelSize,
    ModelSpec,
    default_spec,
)
from vtlog.models.slip_model import SlipDetectionModel, build_slip_model
from vtlog.models.timesformer import TimeSformerEncoder
from vtlog.models.vivit import ViViTEncoder

__all__ = [
    "FAMILIES",
    "FRUIT_CLASS_NAMES",
    "GRASP_CLASS_NAMES",
    "MODALITIES",
    "PINCH_FRAME_INDICES",
    "PRESETS",
    "PRESET_NAMES",
    "SLIDE_FRAME_INDICES",
    "SLIP_CLASS_NAMES",
    "SLIP_FRAME_OFFSETS",
    "TACTILE_GRASP_GEOMETRY",
    "TACTILE_SLIP_GEOMETRY",
    "VISUAL_GEOMETRY",
    "BlockAttention",
    "CheckpointConfig",
    "CnnLstmEncoder",
    "GraspOutcomeModel",
    "InputGeometry",
    "ModelInputError",
    "ModelSize",
    "ModelSpec",
    "SequenceEncoder",
    "SlipDetectionModel",
    "TimeSformerEncoder",
    "ViViTEncoder",
    "build_encoder",
    "build_grasp_model",
    "build_model",
    "build_slip_model",
    "checkpoint_config",
    "default_spec",
    "load_checkpoint",
    "load_weights",
    "read_checkpoint_config",
    "save_checkpoint",
]


def build_model(
    spec: ModelSpec, object_classes: tuple[str, ...] | None = None
) -> GraspOutcomeModel | SlipDetectionModel:
    """The randomly initialised model a spec describes (grasp or slip task)."""
    if spec.task == "grasp":
        return GraspOutcomeModel(spec, object_classes)
    return SlipDetectionModel(spec)
