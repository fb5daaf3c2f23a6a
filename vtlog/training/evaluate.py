"""Scoring trained checkpoints: accuracy, per-class accuracy and confusion matrix, per split,
and the mean and spread over K splits laid out as the paper's Table I (rows modality,
columns model family)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torch.utils.data import DataLoader

from vtlog.atomic import write_text_atomic
from vtlog.errors import VtlogError
from vtlog.inputs.model_inputs import batch_tensor, modality_of
from vtlog.models.checkpoint import CONFIG_NAME, Model, load_checkpoint, read_checkpoint_config
from vtlog.models.errors import CheckpointError
from vtlog.models.grasp_model import GraspOutcomeModel
from vtlog.runtime import default_threads
from vtlog.training.cache import FrameCache, default_cache_dir
from vtlog.training.datasets import (
    GraspDataset,
    SlipDataset,
    Task,
    build_dataset,
    fill_cache,
    list_episodes,
    task_records,
)
from vtlog.training.splits import make_splits


@dataclass(frozen=True)
class EvalResult:
    """Scores of one model on one set of episodes."""

    task: str
    family: str
    modality: str
    class_names: list[str]
    samples: int
    accuracy: float
    per_class_accuracy: dict[str, float | None]
    confusion: list[list[int]]  # rows: true class, columns: predicted class
    checkpoint: str = ""
    split: str = ""
    loss: float = math.nan

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)

    def table(self) -> str:
        """Accuracy, per-class accuracy and the confusion matrix as aligned text."""
        width = max(8, *(len(n) for n in self.class_names)) + 1
        lines = [
            f"{self.family} {self.modality} {self.task} ({self.split or 'all'}): "
            f"accuracy {100 * self.accuracy:.1f}% over {self.samples} samples",
            "per class: "
            + ", ".join(
                f"{name} {'-' if acc is None else f'{100 * acc:.1f}%'}"
                for name, acc in self.per_class_accuracy.items()
            ),
            "confusion (rows true, columns predicted):",
            " " * width + "".join(n.rjust(width) for n in self.class_names),
        ]
        for name, row in zip(self.class_names, self.confusion, strict=True):
            lines.append(name.rjust(width) + "".join(str(v).rjust(width) for v in row))
        return "\n".join(lines)


def scores(
    predictions: Sequence[int], targets: Sequence[int], class_names: Sequence[str]
) -> tuple[float, dict[str, float | None], list[list[int]]]:
    """(accuracy, per-class accuracy (None for a class with no samples), confusion matrix)."""
    n = len(class_names)
    confusion = [[0] * n for _ in range(n)]
    for p, t in zip(predictions, targets, strict=True):
        confusion[t][p] += 1
    total = len(targets)
    correct = sum(confusion[i][i] for i in range(n))
    per_class = {
        name: (confusion[i][i] / sum(confusion[i]) if sum(confusion[i]) else None)
        for i, name in enumerate(class_names)
    }
    return (correct / total if total else 0.0), per_class, confusion


def batch_inputs(model: Model, batch: dict[str, Tensor], device: torch.device) -> list[Tensor | None]:
    """The float inputs a model takes from a collated batch (None for an unused modality): raw
    pixels, or the tactile change from the batch's no-contact frames (`reference`) for a model
    that reads one (`vtlog.inputs.model_inputs.batch_tensor`)."""
    spec = model.spec
    reference = batch.get("reference")

    def seq(name: str, used: bool) -> Tensor | None:
        if not used:
            return None
        frames = batch[name].to(device, non_blocking=True)
        if spec.task != "grasp":
            return frames.float()
        base = None if reference is None else reference.to(device, non_blocking=True)
        return batch_tensor(frames, modality_of(name), spec.inputs, base)

    if spec.task == "grasp":
        return [
            seq("pinch_visual", spec.uses_visual),
            seq("pinch_tactile", spec.uses_tactile),
            seq("slide_visual", spec.uses_visual),
            seq("slide_tactile", spec.uses_tactile),
        ]
    return [seq("visual", spec.uses_visual), seq("tactile", spec.uses_tactile)]


def model_logits(
    model: Model,
    task: Task,
    batch: dict[str, Tensor],
    device: torch.device,
    forward: Callable[..., Tensor] | None = None,
) -> Tensor:
    """Logits of a batch for a task: grasp outcome, slip, or object class (fruit). `forward`:
    what runs the model's forward pass (default the model; a data-parallel wrapper of it)."""
    inputs = batch_inputs(model, batch, device)
    run = forward or model
    if isinstance(model, GraspOutcomeModel):
        if task == "fruit":
            return model.classify_object(model.embed(*inputs))
        grasp_logits: Tensor = run(*inputs, batch["threshold"].to(device))
        return grasp_logits
    slip_logits: Tensor = run(*inputs)
    return slip_logits


def evaluate_model(
    model: Model,
    dataset: GraspDataset | SlipDataset,
    *,
    batch_size: int = 8,
    device: str = "cpu",
    workers: int = 0,
) -> tuple[list[int], list[int], float]:
    """(predictions, targets, mean cross-entropy) of a model over a dataset."""
    target_device = torch.device(device)
    model.to(target_device).eval()
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers)
    predictions: list[int] = []
    targets: list[int] = []
    loss_sum = 0.0
    with torch.no_grad():
        for batch in loader:
            logits = model_logits(model, dataset.task, batch, target_device)
            target = batch[dataset.label_key].to(target_device)
            loss_sum += float(torch.nn.functional.cross_entropy(logits, target, reduction="sum"))
            predictions.extend(int(p) for p in logits.argmax(dim=1).cpu())
            targets.extend(int(t) for t in target.cpu())
    return predictions, targets, loss_sum / max(1, len(targets))


def _test_records(
    config_training: dict[str, Any], data_dir: Path, task: Task, split: str | None
) -> tuple[list[Any], str]:
    records = task_records(list_episodes(data_dir), task, data_dir)
    if split is None and config_training.get("test_episodes"):
        # The checkpoint names its own test episodes: score exactly those.
        wanted = set(config_training["test_episodes"])
        chosen = [r for r in records if r.path.relative_to(data_dir).as_posix() in wanted]
        if not chosen:
            raise VtlogError(
                "none of the checkpoint's test episodes are in this folder; pass --split to choose a split",
                path=data_dir,
            )
        return chosen, str(config_training.get("split_name") or config_training.get("split") or "")
    if split is None:
        return records, "all"
    splits = make_splits(records, split, int(config_training.get("seed", 0)))
    index = int(config_training.get("split_index", 0))
    return splits[min(index, len(splits) - 1)].test, split


def evaluate_checkpoint(
    checkpoint: str | Path,
    data_dir: str | Path,
    *,
    split: str | None = None,
    batch_size: int = 8,
    device: str = "cpu",
    workers: int = 0,
    cache_dir: str | Path | None = None,
) -> EvalResult:
    """Score a checkpoint on a dataset folder: on the test episodes its training recorded, or
    on the test part of `split` (or on every episode with split "all")."""
    data = Path(data_dir)
    config = read_checkpoint_config(checkpoint)
    training = config.training
    task: Task = training.get("task") or config.spec.task
    model, _ = load_checkpoint(checkpoint)
    if split == "all":
        records, split_name = task_records(list_episodes(data), task, data), "all"
    else:
        records, split_name = _test_records(training, data, task, split)
    object_classes = tuple(training.get("object_classes") or config.object_class_names or ())
    cache = FrameCache(cache_dir or default_cache_dir())
    dataset = build_dataset(
        task, records, object_classes=object_classes, cache=cache, inputs=config.spec.inputs
    )
    if task == "fruit":
        # Object classes the head never saw cannot be scored as a classification.
        dataset.records = [r for r in dataset.records if r.object_class in object_classes]
        if not dataset.records:
            raise VtlogError(f"no episodes of the classes {', '.join(object_classes)} to score", path=data)
    fill_cache(dataset, default_threads())
    predictions, targets, loss = evaluate_model(
        model, dataset, batch_size=batch_size, device=device, workers=workers
    )
    class_names = list(dataset.class_names)
    accuracy, per_class, confusion = scores(predictions, targets, class_names)
    return EvalResult(
        task=task,
        family=config.spec.family,
        modality=config.spec.modality,
        class_names=class_names,
        samples=len(targets),
        accuracy=accuracy,
        per_class_accuracy=per_class,
        confusion=confusion,
        checkpoint=str(checkpoint),
        split=split_name,
        loss=loss,
    )


@dataclass(frozen=True)
class RunSummary:
    """Scores of one run: one EvalResult per split, and their mean and spread."""

    run: str
    family: str
    modality: str
    splits: list[EvalResult] = field(default_factory=list)

    @property
    def mean(self) -> float:
        """Mean accuracy over the splits."""
        return sum(s.accuracy for s in self.splits) / len(self.splits)

    @property
    def std(self) -> float:
        """Population standard deviation of the accuracy over the splits."""
        m = self.mean
        return math.sqrt(sum((s.accuracy - m) ** 2 for s in self.splits) / len(self.splits))

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict with the per-split results."""
        return {
            "run": self.run,
            "family": self.family,
            "modality": self.modality,
            "mean_accuracy": self.mean,
            "std_accuracy": self.std,
            "splits": [s.to_json() for s in self.splits],
        }


def run_checkpoints(path: str | Path) -> list[Path]:
    """The checkpoints to score for a path: a checkpoint itself, RUN/best, or RUN/split_k/best."""
    p = Path(path)
    if not p.exists():
        raise CheckpointError("does not exist; pass a checkpoint or a training run folder", path=p)
    if (p / CONFIG_NAME).is_file() or p.suffix in (".safetensors", ".json"):
        return [p]
    splits = sorted(
        (d for d in p.glob("split_*") if (d / "best" / CONFIG_NAME).is_file()),
        key=lambda d: int(d.name.split("_")[1]) if d.name.split("_")[1].isdigit() else 0,
    )
    if splits:
        return [d / "best" for d in splits]
    if (p / "best" / CONFIG_NAME).is_file():
        return [p / "best"]
    raise CheckpointError(
        "holds no checkpoint (config.json), best/ or split_k/best/; is this a training run?", path=p
    )


def evaluate_runs(
    paths: Sequence[str | Path],
    data_dir: str | Path,
    *,
    split: str | None = None,
    batch_size: int = 8,
    device: str = "cpu",
    workers: int = 0,
    cache_dir: str | Path | None = None,
) -> list[RunSummary]:
    """Score every checkpoint of every run (K-split runs give K results per run)."""
    summaries = []
    for path in paths:
        results = [
            evaluate_checkpoint(
                ckpt,
                data_dir,
                split=split,
                batch_size=batch_size,
                device=device,
                workers=workers,
                cache_dir=cache_dir,
            )
            for ckpt in run_checkpoints(path)
        ]
        summaries.append(RunSummary(str(path), results[0].family, results[0].modality, results))
    return summaries


MODALITY_ROWS = {"visual": "vision only", "tactile": "tactile only", "visual_tactile": "vision + tactile"}
FAMILY_COLUMNS = {"cnn_lstm": "CNN+LSTM", "timesformer": "TimeSformer", "vivit": "ViViT"}


def table_one(summaries: Sequence[RunSummary]) -> str:
    """Mean ± spread accuracy per (modality, family), as the paper's Table I (markdown)."""
    families = [f for f in FAMILY_COLUMNS if any(s.family == f for s in summaries)]
    modalities = [m for m in MODALITY_ROWS if any(s.modality == m for s in summaries)]
    lines = [
        "| modality | " + " | ".join(FAMILY_COLUMNS[f] for f in families) + " |",
        "|---|" + "---|" * len(families),
    ]
    for modality in modalities:
        cells = []
        for family in families:
            found = [s for s in summaries if s.family == family and s.modality == modality]
            if not found:
                cells.append("-")
                continue
            s = found[-1]
            spread = f" ± {100 * s.std:.1f}" if len(s.splits) > 1 else ""
            cells.append(f"{100 * s.mean:.1f}%{spread} (n={len(s.splits)})")
        lines.append(f"| {MODALITY_ROWS[modality]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_json(path: str | Path, summaries: Sequence[RunSummary]) -> Path:
    """Write the summaries as JSON."""
    return write_text_atomic(path, json.dumps([s.to_json() for s in summaries], indent=2) + "\n")


__all__ = [
    "EvalResult",
    "RunSummary",
    "evaluate_checkpoint",
    "evaluate_model",
    "evaluate_runs",
    "model_logits",
    "run_checkpoints",
    "scores",
    "table_one",
    "write_json",
]
