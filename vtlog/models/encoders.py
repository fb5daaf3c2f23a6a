"""Pick a sequence encoder by family name."""

from __future__ import annotations

from vtlog.models.attention import SequenceEncoder
from vtlog.models.cnn_lstm import CnnLstmEncoder
from vtlog.models.presets import Family, InputGeometry, ModelSize
from vtlog.models.timesformer import TimeSformerEncoder
from vtlog.models.vivit import ViViTEncoder

ENCODER_CLASSES: dict[Family, type[TimeSformerEncoder | ViViTEncoder | CnnLstmEncoder]] = {
    "timesformer": TimeSformerEncoder,
    "vivit": ViViTEncoder,
    "cnn_lstm": CnnLstmEncoder,
}


def build_encoder(
    family: Family, geometry: InputGeometry, num_frames: int, size: ModelSize
) -> SequenceEncoder:
    """A randomly initialised encoder of one modality: (B, T, 3, H, W) -> (B, D)."""
    return ENCODER_CLASSES[family](geometry, num_frames, size)
