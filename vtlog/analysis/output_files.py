"""Writing analysis outputs atomically (temporary sibling, then rename) and model inputs shared
by the analyses (the checkpoint's four sequences of an episode, as arrays and tensors)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from vtlog import contract
from vtlog.episode import Episode
from vtlog.errors import VtlogError
from vtlog.frames import SEQUENCE_NAMES, load_grasp_sequences, to_model_array
from vtlog.models import PINCH_FRAME_INDICES, SLIDE_FRAME_INDICES, GraspOutcomeModel

if TYPE_CHECKING:
    from matplotlib.figure import Figure

SENSORS = {"visual": "camera", "tactile": "gelsight"}  # modality -> Episode.frames sensor name


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.partial")


def write_text_atomic(path: Path, text: str) -> None:
    """Write a text file through a temporary sibling, so a crash never leaves half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = _temporary(path)
    try:
        temporary.write_text(text, encoding="utf-8")
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)


def save_figure_atomic(figure: Figure, path: Path, dpi: int = 110) -> None:
    """Save a matplotlib figure as PNG through a temporary sibling."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = _temporary(path)
    try:
        figure.savefig(temporary, dpi=dpi, format="png")
        temporary.replace(path)
    finally:
        temporary.unlink(missing_ok=True)


@dataclass(frozen=True)
class ModelInputs:
    """The sequences a model takes from one episode: uint8 (T, H, W, 3) frames per sequence
    name (only the model's modalities), with the capture time of every selected frame."""

    frames: dict[str, np.ndarray]
    capture_ns: dict[str, list[int]]
    frame_indices: dict[str, tuple[int, ...]]

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor | None]:
        """Model tensors (1, T, 3, H, W) of raw 0..255 floats; None for sequences not used."""
        return {
            name: (torch.from_numpy(to_model_array(self.frames[name]))[None].to(device)
                   if name in self.frames else None)
            for name in SEQUENCE_NAMES
        }  # fmt: skip


def uses(model: GraspOutcomeModel, modality: str) -> bool:
    """Whether the model reads the 'visual' or 'tactile' sequences."""
    return model.spec.uses_visual if modality == "visual" else model.spec.uses_tactile


def model_inputs(episode: Episode, model: GraspOutcomeModel) -> ModelInputs:
    """The episode's sequences at the checkpoint's input sizes, with their capture times."""
    spec = model.spec
    sequences = load_grasp_sequences(
        episode, visual_size=spec.visual.image_size, tactile_size=spec.tactile.image_size
    ).as_dict()
    frames: dict[str, np.ndarray] = {}
    capture: dict[str, list[int]] = {}
    indices: dict[str, tuple[int, ...]] = {}
    for name in SEQUENCE_NAMES:
        phase, modality = name.split("_")
        if not uses(model, modality):
            continue
        chosen = tuple(PINCH_FRAME_INDICES if phase == "pinch" else SLIDE_FRAME_INDICES)
        stream = episode.frames(SENSORS[modality], phase=phase)
        frames[name] = sequences[name]
        capture[name] = [stream[i].capture_ns for i in chosen]
        indices[name] = chosen
    return ModelInputs(frames, capture, indices)


def sensor_topic(modality: str) -> str:
    """The raw image topic of a modality ('/gelsight/image' or '/realsense/color/image')."""
    return contract.SENSOR_TOPICS[SENSORS[modality]]


def object_class_of(episode: Episode) -> str:
    """The episode's object class from its label, else its metadata, else 'unknown'."""
    label = episode.grasp_label
    if label is not None and label.object_class:
        return label.object_class
    return episode.info.get("object_class", episode.info.get("object", "")) or "unknown"


def select_episodes(found: Iterable[tuple[Path, Path]], wanted: Iterable[str]) -> list[tuple[Path, Path]]:
    """The (file, base) pairs whose stem, relative path or episode id is in `wanted` (all if empty)."""
    found = list(found)
    names = [w for w in wanted if w]
    if not names:
        return found
    chosen = []
    for path, base in found:
        keys = {path.stem, path.name, str(path.relative_to(base)), str(path)}
        if keys & set(names):
            chosen.append((path, base))
    missing = [
        n for n in names if not any(n in {p.stem, p.name, str(p.relative_to(b)), str(p)} for p, b in found)
    ]
    if missing:
        raise VtlogError(f"no episode named {', '.join(missing)} under the data given (use file stems)")
    return chosen
