"""One episode's model inputs, read once: the selected frames of each sequence decoded and resized
to the model's input sizes, with the capture time and stream position of every selected frame
and the size the sensor recorded it at. Training (through its frame cache), replay, eval, noise,
attention and the benchmarks all build their inputs here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vtlog.episode import Episode, contract
from vtlog.episode.errors import EpisodeFileError
from vtlog.inputs.frames import decode_stack, nearest_frames, select_frames, to_model_array
from vtlog.models.errors import CheckpointError
from vtlog.models.presets import (
    PINCH_FRAME_INDICES,
    SLIDE_FRAME_INDICES,
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
    ModelSpec,
)

SEQUENCE_NAMES = ("pinch_visual", "pinch_tactile", "slide_visual", "slide_tactile")
"""The four sequences of a grasp, in the order `GraspOutcomeModel.embed` takes them."""
MODALITY_SENSORS = {"visual": "camera", "tactile": "gelsight"}  # modality -> Episode.frames sensor
CAMERA_SCALES = (1, 2, 4)
"""Camera frames a model reads: recorded at its input size or 2x or 4x it (the RealSense's 640x480
-> 160x120 is the reference's 0.25 resize); whole multiples, so INTER_AREA is a box average."""
EmbedArguments = tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]


def sensor_topic(modality: str) -> str:
    """The image topic of a modality ('/realsense/color/image' or '/gelsight/image')."""
    return contract.SENSOR_TOPICS[MODALITY_SENSORS[modality]]


def modality_of(sequence: str) -> str:
    """'visual' or 'tactile' of a sequence name such as 'pinch_tactile'."""
    return sequence.rsplit("_", 1)[1]


@dataclass(frozen=True)
class SelectedSequence:
    """One sequence of a grasp: the selected frames as uint8 RGB (T, H, W, 3) at the model's
    input size, their positions in their phase's stream, capture times and recorded size."""

    name: str
    frames: np.ndarray
    frame_indices: tuple[int, ...]
    capture_ns: tuple[int, ...]
    recorded_size: tuple[int, int]  # (W, H) as the sensor recorded them


@dataclass(frozen=True)
class GraspInputs:
    """The sequences of one grasp episode that a model reads (only its modalities)."""

    sequences: dict[str, SelectedSequence]
    # The largest capture-time distance between a tactile frame and the camera frame paired with
    # it (nearest in capture time); None when the model reads one modality only.
    pairing_error_ns: int | None = None

    @property
    def frames(self) -> dict[str, np.ndarray]:
        """uint8 (T, H, W, 3) frames per sequence name."""
        return {name: sequence.frames for name, sequence in self.sequences.items()}

    def model_arrays(self) -> dict[str, np.ndarray]:
        """Contiguous uint8 (T, 3, H, W) arrays per sequence (the training cache's layout)."""
        return {
            name: np.ascontiguousarray(s.frames.transpose(0, 3, 1, 2)) for name, s in self.sequences.items()
        }

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor | None]:
        """Model tensors (1, T, 3, H, W) of raw 0..255 floats per sequence name; None where the
        model reads no such sequence."""
        return {
            name: (torch.from_numpy(to_model_array(self.sequences[name].frames))[None].to(device)
                   if name in self.sequences else None)
            for name in SEQUENCE_NAMES
        }  # fmt: skip

    def embed_arguments(self, device: str = "cpu") -> EmbedArguments:
        """The four tensors in `embed`'s order (pinch visual, pinch tactile, slide visual, slide tactile)."""
        tensors = self.tensors(device)
        pinch_visual, pinch_tactile, slide_visual, slide_tactile = (tensors[name] for name in SEQUENCE_NAMES)
        return pinch_visual, pinch_tactile, slide_visual, slide_tactile


def read_grasp_inputs(
    episode: Episode,
    *,
    visual_size: tuple[int, int] = VISUAL_GEOMETRY.image_size,
    tactile_size: tuple[int, int] = TACTILE_GRASP_GEOMETRY.image_size,
    modalities: Sequence[str] = ("visual", "tactile"),
    accepted_sizes: Mapping[str, Sequence[tuple[int, int]]] | None = None,
    pinch_indices: Sequence[int] = PINCH_FRAME_INDICES,
    slide_indices: Sequence[int] = SLIDE_FRAME_INDICES,
) -> GraspInputs:
    """Select, decode and resize the sequences of `modalities` of a pinch-and-slide episode: the
    paper's GelSight frames 0,3,...,21 of the pinch and 8,11,...,29 of the slide, each with the
    camera frame nearest it in capture time (the same indices where only the camera is read, or
    where both sensors share their capture times). `accepted_sizes`
    (per modality, (W, H)) refuses frames recorded at any other size, naming both."""
    sequences: dict[str, SelectedSequence] = {}
    pairing_error: int | None = None
    for phase, indices in (("pinch", pinch_indices), ("slide", slide_indices)):
        tactile_ns: tuple[int, ...] | None = None
        # Tactile first: camera frames are paired with the chosen tactile frames by nearest capture
        # time (the episode keeps every frame as recorded, at each sensor's own rate).
        for modality, size in (("tactile", tactile_size), ("visual", visual_size)):
            if modality not in modalities:
                continue
            sensor = MODALITY_SENSORS[modality]
            stream = episode.frames(sensor, phase=phase)
            what = f"the {phase} {contract.SENSOR_TOPICS[sensor]} stream"
            if modality == "visual" and tactile_ns is not None:
                chosen_indices = nearest_frames(stream, tactile_ns, what, episode)
                chosen = [stream[i] for i in chosen_indices]
                error = max(abs(f.capture_ns - t) for f, t in zip(chosen, tactile_ns, strict=True))
                pairing_error = error if pairing_error is None else max(pairing_error, error)
            else:
                chosen_indices = tuple(indices)
                chosen = select_frames(stream, indices, what, episode)
            if modality == "tactile":
                tactile_ns = tuple(frame.capture_ns for frame in chosen)
            decoded = [frame.image() for frame in chosen]
            recorded = _recorded_size(decoded, episode, sensor, accepted_sizes, modality)
            sequences[f"{phase}_{modality}"] = SelectedSequence(
                f"{phase}_{modality}",
                decode_stack(decoded, size),
                chosen_indices,
                tuple(frame.capture_ns for frame in chosen),
                recorded,
            )
    return GraspInputs(
        dict(sorted(sequences.items(), key=lambda item: SEQUENCE_NAMES.index(item[0]))), pairing_error
    )


def _recorded_size(
    images: Sequence[np.ndarray],
    episode: Episode,
    sensor: str,
    accepted: Mapping[str, Sequence[tuple[int, int]]] | None,
    modality: str,
) -> tuple[int, int]:
    sizes = {(image.shape[1], image.shape[0]) for image in images}
    if len(sizes) > 1:
        found = ", ".join(f"{w}x{h}" for w, h in sorted(sizes))
        raise EpisodeFileError(f"{sensor} frames of one phase differ in size ({found})", path=episode.path)
    (size,) = sizes
    if accepted is not None and size not in accepted[modality]:
        wanted = " or ".join(f"{w}x{h}" for w, h in accepted[modality])
        raise CheckpointError(
            f"episode {episode.path}: {sensor} frames are {size[0]}x{size[1]} but the checkpoint takes "
            f"{wanted} (W x H); use a checkpoint trained on this sensor's frame size"
        )
    return size


def model_modalities(spec: ModelSpec) -> tuple[str, ...]:
    """The modalities a model reads."""
    return tuple(m for m, used in (("visual", spec.uses_visual), ("tactile", spec.uses_tactile)) if used)


def inputs_for_model(episode: Episode, spec: ModelSpec) -> GraspInputs:
    """The sequences a grasp model of `spec` reads from an episode, at its input sizes. Camera
    frames may be recorded at the input size or 2x or 4x it (the RealSense's 640x480 for 160x120)."""
    visual, tactile = spec.visual.image_size, spec.tactile.image_size
    accepted = {
        "visual": [(visual[0] * s, visual[1] * s) for s in CAMERA_SCALES],
        "tactile": [tactile],
    }
    return read_grasp_inputs(
        episode,
        visual_size=visual,
        tactile_size=tactile,
        modalities=model_modalities(spec),
        accepted_sizes=accepted,
    )


__all__ = [
    "CAMERA_SCALES",
    "MODALITY_SENSORS",
    "SEQUENCE_NAMES",
    "GraspInputs",
    "SelectedSequence",
    "inputs_for_model",
    "modality_of",
    "model_modalities",
    "read_grasp_inputs",
    "sensor_topic",
]
