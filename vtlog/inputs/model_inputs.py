"""One episode's model inputs, read once: the selected frames of each sequence decoded and resized
to the model's input sizes, with the capture time and stream position of every selected frame
and the size the sensor recorded it at, and (for a model that reads touch as the change from the
no-contact frame) that frame. Training (through its frame cache), replay, eval, noise, attention
and the benchmarks all build their inputs here, and turn frames into model tensors through
`sequence_tensor` alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vtlog.episode import Episode, Frame, contract
from vtlog.episode.errors import EpisodeFileError
from vtlog.inputs.frames import decode_stack, nearest_frames, resize_frame, select_frames
from vtlog.models.errors import CheckpointError, ModelInputError
from vtlog.models.input_spec import PAPER_INPUTS, InputSpec
from vtlog.models.presets import TACTILE_GRASP_GEOMETRY, VISUAL_GEOMETRY, ModelSpec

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
    input size, their positions in their phase's stream, capture times and recorded size.
    `partners` (training's one-frame jitter): the frame next to each selected one, the following
    frame or, for the phase's last, the one before."""

    name: str
    frames: np.ndarray
    frame_indices: tuple[int, ...]
    capture_ns: tuple[int, ...]
    recorded_size: tuple[int, int]  # (W, H) as the sensor recorded them
    partners: np.ndarray | None = None


def sequence_tensor(
    frames: np.ndarray | torch.Tensor,
    modality: str,
    inputs: InputSpec,
    reference: np.ndarray | torch.Tensor | None = None,
) -> torch.Tensor:
    """What a model reads of one sequence: frames (..., T, H, W, 3), uint8 or float pixel values,
    -> float32 (..., T, 3, H, W). Raw pixels, or for the tactile sequences of a model that reads
    touch as a change, `tactile_gain` x (frame - the no-contact `reference` (H, W, 3))."""
    values = torch.as_tensor(frames).to(torch.float32)
    if modality == "tactile" and inputs.uses_reference:
        if reference is None:
            raise ModelInputError("this model reads touch as the change from the no-contact frame: pass it")
        base = torch.as_tensor(reference).to(torch.float32)
        values = (values - base.unsqueeze(-4)) * inputs.tactile_gain
    return values.movedim(-1, -3).contiguous()


def batch_tensor(
    frames: torch.Tensor, modality: str, inputs: InputSpec, reference: torch.Tensor | None = None
) -> torch.Tensor:
    """`sequence_tensor` for frames already in the model's layout, (B, T, 3, H, W) with the
    no-contact frames (B, 3, H, W): the training cache's and a batch's layout."""
    values = frames.to(torch.float32)
    if modality == "tactile" and inputs.uses_reference:
        if reference is None:
            raise ModelInputError("this model reads touch as the change from the no-contact frame: pass it")
        values = (values - reference.to(torch.float32).unsqueeze(1)) * inputs.tactile_gain
    return values


@dataclass(frozen=True)
class GraspInputs:
    """The sequences of one grasp episode that a model reads (only its modalities)."""

    sequences: dict[str, SelectedSequence]
    # The largest capture-time distance between a tactile frame and the camera frame paired with
    # it (nearest in capture time); None when the model reads one modality only.
    pairing_error_ns: int | None = None
    inputs: InputSpec = PAPER_INPUTS
    reference: np.ndarray | None = None
    """The no-contact GelSight frame (H, W, 3) uint8 at the model's size, where the model reads one."""

    @property
    def frames(self) -> dict[str, np.ndarray]:
        """uint8 (T, H, W, 3) frames per sequence name."""
        return {name: sequence.frames for name, sequence in self.sequences.items()}

    def model_arrays(self) -> dict[str, np.ndarray]:
        """Contiguous uint8 arrays (the training cache's layout): (T, 3, H, W) per sequence, its
        jitter partners as `<name>_partners`, and the no-contact frame (3, H, W) as `reference`."""
        arrays = {
            name: np.ascontiguousarray(s.frames.transpose(0, 3, 1, 2)) for name, s in self.sequences.items()
        }
        for name, s in self.sequences.items():
            if s.partners is not None:
                arrays[f"{name}_partners"] = np.ascontiguousarray(s.partners.transpose(0, 3, 1, 2))
        if self.reference is not None:
            arrays["reference"] = np.ascontiguousarray(self.reference.transpose(2, 0, 1))
        return arrays

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor | None]:
        """Model tensors (1, T, 3, H, W) per sequence name (`sequence_tensor`); None where the
        model reads no such sequence."""
        return {
            name: (sequence_tensor(self.sequences[name].frames, modality_of(name), self.inputs, self.reference)
                   [None].to(device) if name in self.sequences else None)
            for name in SEQUENCE_NAMES
        }  # fmt: skip

    def embed_arguments(self, device: str = "cpu") -> EmbedArguments:
        """The four tensors in `embed`'s order (pinch visual, pinch tactile, slide visual, slide tactile)."""
        tensors = self.tensors(device)
        pinch_visual, pinch_tactile, slide_visual, slide_tactile = (tensors[name] for name in SEQUENCE_NAMES)
        return pinch_visual, pinch_tactile, slide_visual, slide_tactile


def _phase_indices(
    inputs: InputSpec, phase: str, count: int, num_frames: int, what: str, episode: Episode
) -> tuple[int, ...]:
    try:
        return inputs.indices(phase, count, num_frames)
    except ModelInputError as err:
        raise EpisodeFileError(f"{what} has {count} frames: {err}", path=episode.path) from None


def partner_indices(indices: Sequence[int], count: int) -> tuple[int, ...]:
    """The frame beside each selected one (training's one-frame jitter): the next, or for a
    phase's last frame the one before."""
    return tuple(i + 1 if i + 1 < count else max(i - 1, 0) for i in indices)


def reference_frame(episode: Episode, size: tuple[int, int]) -> np.ndarray:
    """The episode's no-contact GelSight frame (its earliest: a dataset's pinch starts before the
    fingers touch, a converted recording keeps a pre-roll), uint8 RGB resized to (W, H)."""
    recorded = episode.frames("gelsight")
    if not recorded:
        raise EpisodeFileError(f"has no {contract.SENSOR_TOPICS['gelsight']} frame", path=episode.path)
    return resize_frame(recorded[0].image(), size)


def read_grasp_inputs(
    episode: Episode,
    *,
    visual_size: tuple[int, int] = VISUAL_GEOMETRY.image_size,
    tactile_size: tuple[int, int] = TACTILE_GRASP_GEOMETRY.image_size,
    modalities: Sequence[str] = ("visual", "tactile"),
    accepted_sizes: Mapping[str, Sequence[tuple[int, int]]] | None = None,
    inputs: InputSpec = PAPER_INPUTS,
    num_frames: int = 8,
    partners: bool = False,
) -> GraspInputs:
    """Select, decode and resize the sequences of `modalities` of a pinch-and-slide episode: the
    GelSight frames `inputs` names (the paper's 0,3,...,21 of the pinch and 8,11,...,29 of the
    slide, or `num_frames` spread over each phase), each with the camera frame nearest it in
    capture time (the same indices where only the camera is read, or where both sensors share
    their capture times), and the no-contact frame where the tactile input is a change.
    `accepted_sizes` (per modality, (W, H)) refuses frames recorded at any other size, naming
    both. `partners` also decodes each selected frame's neighbour (training's jitter)."""
    sequences: dict[str, SelectedSequence] = {}
    pairing_error: int | None = None
    for phase in ("pinch", "slide"):
        tactile_ns: tuple[int, ...] | None = None
        partner_ns: tuple[int, ...] | None = None
        # Tactile first: camera frames are paired with the chosen tactile frames by nearest capture
        # time (the episode keeps every frame as recorded, at each sensor's own rate).
        for modality, size in (("tactile", tactile_size), ("visual", visual_size)):
            if modality not in modalities:
                continue
            sensor = MODALITY_SENSORS[modality]
            stream = episode.frames(sensor, phase=phase)
            what = f"the {phase} {contract.SENSOR_TOPICS[sensor]} stream"
            neighbours: list[Frame] | None = None
            if modality == "visual" and tactile_ns is not None:
                chosen_indices = nearest_frames(stream, tactile_ns, what, episode)
                chosen = [stream[i] for i in chosen_indices]
                error = max(abs(f.capture_ns - t) for f, t in zip(chosen, tactile_ns, strict=True))
                pairing_error = error if pairing_error is None else max(pairing_error, error)
                if partner_ns is not None:
                    neighbours = [stream[i] for i in nearest_frames(stream, partner_ns, what, episode)]
            else:
                chosen_indices = _phase_indices(inputs, phase, len(stream), num_frames, what, episode)
                chosen = select_frames(stream, chosen_indices, what, episode)
                if partners:
                    neighbours = [stream[i] for i in partner_indices(chosen_indices, len(stream))]
            if modality == "tactile":
                tactile_ns = tuple(frame.capture_ns for frame in chosen)
                partner_ns = None if neighbours is None else tuple(f.capture_ns for f in neighbours)
            decoded = [frame.image() for frame in chosen]
            recorded = _recorded_size(decoded, episode, sensor, accepted_sizes, modality)
            sequences[f"{phase}_{modality}"] = SelectedSequence(
                f"{phase}_{modality}",
                decode_stack(decoded, size),
                chosen_indices,
                tuple(frame.capture_ns for frame in chosen),
                recorded,
                None if neighbours is None else decode_stack([f.image() for f in neighbours], size),
            )
    reference = (
        reference_frame(episode, tactile_size) if inputs.uses_reference and "tactile" in modalities else None
    )
    return GraspInputs(
        dict(sorted(sequences.items(), key=lambda item: SEQUENCE_NAMES.index(item[0]))),
        pairing_error,
        inputs,
        reference,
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
        inputs=spec.inputs,
        num_frames=spec.num_frames,
    )


__all__ = [
    "CAMERA_SCALES",
    "MODALITY_SENSORS",
    "SEQUENCE_NAMES",
    "GraspInputs",
    "SelectedSequence",
    "batch_tensor",
    "inputs_for_model",
    "modality_of",
    "model_modalities",
    "partner_indices",
    "read_grasp_inputs",
    "reference_frame",
    "sensor_topic",
    "sequence_tensor",
]
