"""Checkpoints: safetensors weights plus a JSON config. Loading never unpickles.

Layout: a directory with `model.safetensors` and `config.json`, or a `NAME.safetensors` file
with `NAME.json` beside it. Both files are written atomically (`vtlog.atomic`), so a crash never leaves a
half-written checkpoint under the final name.

Config keys: format, format_version, model (family, preset, task, modality, visual/tactile
geometry, num_frames), input_sizes ({modality: [W, H]}), frames_per_sequence,
frame_indices, class_names, object_class_names (null without a fruit head), vtlog_version,
training (free-form).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

import vtlog
from vtlog.atomic import atomic_folder, atomic_output, write_text_atomic
from vtlog.models.builders import build_model
from vtlog.models.errors import CheckpointError
from vtlog.models.grasp_model import GraspOutcomeModel
from vtlog.models.presets import (
    PINCH_FRAME_INDICES,
    SLIDE_FRAME_INDICES,
    SLIP_FRAME_OFFSETS,
    ModelSpec,
)
from vtlog.models.slip_model import SlipDetectionModel
from vtlog.runtime import require_device

FORMAT = "vtlog-checkpoint"
FORMAT_VERSION = 2
"""2: transformers centre their input pixels (``*.patch_embed.pixel_mean`` buffers); a version
1 checkpoint loads with those at 0, which is exactly the function it was trained as."""
WEIGHTS_NAME = "model.safetensors"
WEIGHTS_METADATA_KEY = "vtlog"
CONFIG_NAME = "config.json"

Model = GraspOutcomeModel | SlipDetectionModel


@dataclass(frozen=True)
class CheckpointConfig:
    """What a checkpoint's config.json holds besides the weights."""

    spec: ModelSpec
    class_names: tuple[str, ...]
    frame_indices: dict[str, list[int]]
    object_class_names: tuple[str, ...] | None = None
    vtlog_version: str = vtlog.__version__
    training: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    """The version the checkpoint was written in (a new config is always the current one)."""

    def to_json(self) -> dict[str, Any]:
        """The JSON document written as config.json."""
        spec = self.spec
        input_sizes = {}
        if spec.uses_visual:
            input_sizes["visual"] = list(spec.visual.image_size)
        if spec.uses_tactile:
            input_sizes["tactile"] = list(spec.tactile.image_size)
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,  # what save_checkpoint writes now
            "model": spec.to_json(),
            "input_sizes": input_sizes,
            "frames_per_sequence": spec.num_frames,
            "frame_indices": self.frame_indices,
            "class_names": list(self.class_names),
            "object_class_names": None if self.object_class_names is None else list(self.object_class_names),
            "vtlog_version": self.vtlog_version,
            "training": self.training,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> CheckpointConfig:
        """Parse config.json content (raises KeyError/TypeError/ValueError when malformed)."""
        if data.get("format") != FORMAT:
            raise ValueError(f"'format' is {data.get('format')!r}, not {FORMAT!r}")
        if int(data.get("format_version", 1)) > FORMAT_VERSION:
            raise ValueError(
                f"format_version {data.get('format_version')} is newer than this vtlog reads ({FORMAT_VERSION}); "
                "upgrade vtlog"
            )
        objects = data.get("object_class_names")
        return cls(
            spec=ModelSpec.from_json(data["model"]),
            class_names=tuple(data["class_names"]),
            frame_indices={k: [int(i) for i in v] for k, v in data["frame_indices"].items()},
            object_class_names=None if objects is None else tuple(objects),
            vtlog_version=str(data["vtlog_version"]),
            training=dict(data.get("training") or {}),
            format_version=int(data.get("format_version", 1)),
        )


def checkpoint_config(model: Model, training: Mapping[str, Any] | None = None) -> CheckpointConfig:
    """The config of a model with the paper's frame indices and the given training info."""
    if model.spec.task == "grasp":
        indices = {"pinch": list(PINCH_FRAME_INDICES), "slide": list(SLIDE_FRAME_INDICES)}
    else:
        indices = {"slip_from_key_frame": list(SLIP_FRAME_OFFSETS)}
    objects = model.object_classes if isinstance(model, GraspOutcomeModel) and model.object_classes else None
    return CheckpointConfig(
        spec=model.spec,
        class_names=tuple(model.class_names),
        frame_indices=indices,
        object_class_names=objects,
        training=dict(training or {}),
    )


def readable_checkpoint(path: str | Path) -> Path:
    """The checkpoint a path given by a user means: a checkpoint folder (`config.json` and
    `model.safetensors`), its `model.safetensors` or `config.json`, a training run folder (its
    `best/`, or `last/` where training has written no best yet), or NAME.safetensors / NAME.json."""
    p = Path(path)
    if p.name in (WEIGHTS_NAME, CONFIG_NAME) and (p.parent / CONFIG_NAME).is_file():
        return p.parent
    if p.is_dir() and not (p / CONFIG_NAME).is_file():
        for part in ("best", "last"):
            if (p / part / CONFIG_NAME).is_file():
                return p / part
    return p


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, config) paths for a checkpoint directory, .safetensors or .json path."""
    p = Path(path)
    if p.suffix == ".safetensors":
        return p, p.with_suffix(".json")
    if p.suffix == ".json":
        return p.with_suffix(".safetensors"), p
    return p / WEIGHTS_NAME, p / CONFIG_NAME


def save_checkpoint(
    model: Model,
    config: CheckpointConfig | None,
    path: str | Path,
    *,
    extra: Mapping[str, bytes] | None = None,
) -> tuple[Path, Path]:
    """Write the model's weights (safetensors) and config (JSON); returns both paths.

    `config=None` uses `checkpoint_config(model)`. A config whose spec differs from the
    model's is refused, so a checkpoint always describes its own weights. A checkpoint folder is
    replaced as a whole, with `extra` files (name -> bytes, e.g. a training state) beside the
    weights: a crash never leaves weights, config and extras of different saves together.
    """
    config = config or checkpoint_config(model)
    if config.spec != model.spec:
        raise CheckpointError(f"config describes {config.spec} but the model is {model.spec}", path=path)
    weights_path, config_path = checkpoint_paths(path)
    tensors = {name: t.detach().cpu().contiguous() for name, t in model.state_dict().items()}
    # The spec also rides in the safetensors header, so weights paired with a foreign config are
    # caught; one key, because safetensors writes several in a random order (bytes would differ).
    metadata = {
        WEIGHTS_METADATA_KEY: json.dumps({"format": FORMAT, "model": model.spec.to_json()}, sort_keys=True)
    }
    config_text = json.dumps(config.to_json(), indent=2, sort_keys=True) + "\n"
    if Path(path).suffix in (".safetensors", ".json"):  # the NAME.safetensors + NAME.json layout
        if extra:
            raise CheckpointError("extra files need a checkpoint folder, not NAME.safetensors", path=path)
        weights_path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(weights_path) as temporary:
            save_file(tensors, str(temporary), metadata=metadata)
        write_text_atomic(config_path, config_text)
        return weights_path, config_path
    with atomic_folder(weights_path.parent) as staging:
        save_file(tensors, str(staging / WEIGHTS_NAME), metadata=metadata)
        (staging / CONFIG_NAME).write_text(config_text, encoding="utf-8")
        for name, data in (extra or {}).items():
            (staging / name).write_bytes(data)
    return weights_path, config_path


def read_checkpoint_config(path: str | Path) -> CheckpointConfig:
    """Read and validate only the JSON config of a checkpoint (any path `readable_checkpoint` takes)."""
    _, config_path = checkpoint_paths(readable_checkpoint(path))
    try:
        text = config_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CheckpointError(
            "checkpoint config is missing; was the checkpoint written completely?", path=config_path
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"cannot read checkpoint config: {exc}", path=config_path) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CheckpointError(
            f"checkpoint config is not valid JSON ({exc.msg})", path=config_path, line=exc.lineno
        ) from exc
    try:
        return CheckpointConfig.from_json(data)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint config is malformed: {exc!r}", path=config_path) from exc


def _size(wh: tuple[int, int]) -> str:
    return f"{wh[0]}x{wh[1]}"


def _mismatches(found: ModelSpec, expected: ModelSpec) -> list[str]:
    """Human-readable differences between a checkpoint's spec and the expected one."""
    out = []
    for key in ("family", "task", "modality", "preset", "num_frames"):
        a, b = getattr(found, key), getattr(expected, key)
        if a != b:
            out.append(f"{key.replace('_', ' ')} is {a!r} in the checkpoint but {b!r} is expected")
    for modality, used in (("visual", expected.uses_visual), ("tactile", expected.uses_tactile)):
        a, b = getattr(found, modality), getattr(expected, modality)
        if not used:
            continue
        if a.image_size != b.image_size:
            out.append(
                f"{modality} input size is {_size(a.image_size)} (W x H) in the checkpoint "
                f"but {_size(b.image_size)} is expected"
            )
        if a.patch_size != b.patch_size:
            out.append(
                f"{modality} patch size is {_size(a.patch_size)} in the checkpoint but {_size(b.patch_size)} is expected"
            )
    return out


def _weights_spec(weights_path: Path) -> dict[str, Any] | None:
    """The model spec a safetensors file was saved for (vtlog writes it in the header), or None."""
    with safe_open(str(weights_path), framework="pt") as handle:
        metadata = handle.metadata() or {}
    if WEIGHTS_METADATA_KEY in metadata:
        spec: dict[str, Any] = json.loads(metadata[WEIGHTS_METADATA_KEY])["model"]
        return spec
    return json.loads(metadata["model"]) if "model" in metadata else None  # checkpoints before 0.2


def _load_tensors(model: Model, weights_path: Path, config: CheckpointConfig) -> None:
    try:
        tensors = load_file(str(weights_path))
        saved_for = _weights_spec(weights_path)
    except FileNotFoundError:
        raise CheckpointError("checkpoint weights are missing", path=weights_path) from None
    except Exception as exc:  # safetensors raises several types for a damaged header or data
        raise CheckpointError(
            f"checkpoint weights are damaged or not safetensors: {exc}", path=weights_path
        ) from exc
    if saved_for is not None and ModelSpec.from_json(saved_for) != config.spec:
        raise CheckpointError(
            "these weights were saved for another model than config.json describes "
            f"(weights: {saved_for['family']} {saved_for['preset']} {saved_for['task']} {saved_for['modality']}); "
            "keep each checkpoint's weights and config together",
            path=weights_path,
        )
    if config.format_version < 2:
        # Version 1 models fed uncentred pixels: a zero centre keeps their function.
        for name, buffer in model.state_dict().items():
            if name.endswith("patch_embed.pixel_mean") and name not in tensors:
                tensors[name] = torch.zeros_like(buffer)
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"weights do not fit the {config.spec.family} {config.spec.preset} model their config describes: {exc}",
            path=weights_path,
        ) from exc


def load_weights(model: Model, path: str | Path) -> CheckpointConfig:
    """Load a checkpoint into an existing model after checking it was saved for the same spec."""
    path = readable_checkpoint(path)
    weights_path, config_path = checkpoint_paths(path)
    config = read_checkpoint_config(path)
    problems = _mismatches(config.spec, model.spec)
    if problems:
        raise CheckpointError("checkpoint does not fit this model: " + "; ".join(problems), path=config_path)
    _load_tensors(model, weights_path, config)
    return config


def load_checkpoint(
    path: str | Path,
    *,
    family: str | None = None,
    task: str | None = None,
    modality: str | None = None,
    input_sizes: Mapping[str, tuple[int, int]] | None = None,
) -> tuple[Model, CheckpointConfig]:
    """Build the model a checkpoint describes and load its weights; returns (model, config).

    Each given expectation (family, task, modality, input sizes per modality as (W, H)) is
    checked first; a mismatch raises CheckpointError naming the checkpoint's and the
    expected value. The model is returned in eval mode. `path`: any path `readable_checkpoint` takes.
    """
    path = readable_checkpoint(path)
    weights_path, config_path = checkpoint_paths(path)
    config = read_checkpoint_config(path)
    spec = config.spec
    problems = []
    for key, want in (("family", family), ("task", task), ("modality", modality)):
        if want is not None and getattr(spec, key) != want:
            problems.append(f"{key} is {getattr(spec, key)!r} in the checkpoint but {want!r} is expected")
    for name, want_size in (input_sizes or {}).items():
        geometry = getattr(spec, name, None)
        if geometry is None:
            raise CheckpointError(f"unknown modality {name!r} in input_sizes; use 'visual' or 'tactile'")
        if tuple(geometry.image_size) != tuple(want_size):
            problems.append(
                f"{name} input size is {_size(geometry.image_size)} (W x H) in the checkpoint "
                f"but {_size((want_size[0], want_size[1]))} is expected"
            )
    if problems:
        raise CheckpointError("checkpoint does not fit: " + "; ".join(problems), path=config_path)
    model = build_model(spec, config.object_class_names)
    _load_tensors(model, weights_path, config)
    model.eval()
    return model, config


def load_grasp_model(path: str | Path, device: str = "cpu") -> tuple[GraspOutcomeModel, CheckpointConfig]:
    """A grasp checkpoint's model on `device`, in eval mode, for replay and the analyses."""
    require_device(device)
    model, config = load_checkpoint(path, task="grasp")
    assert isinstance(model, GraspOutcomeModel)
    return model.to(device), config
