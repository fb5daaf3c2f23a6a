"""Training: grasp outcome, slip detection and the fruit classifier, as the paper trains them.

Adam with cross-entropy; validation every epoch; `RUN/best` (highest validation accuracy; for
the concept recipe the lowest validation concept loss) and `RUN/last` checkpoints whose config carries the training facts (task, split, class
names, test episodes, data folder); `RUN/metrics.csv` and `RUN/metrics.png` with loss,
accuracy and seconds per epoch. K random splits train one model per split under
`RUN/split_k/`. The fruit task trains only the object-class head on the fused embedding of
a trained grasp model, whose encoders are never updated: the embeddings are computed once
per episode and the head trains on them (the same result as a frozen forward pass per
step, at a fraction of the cost).

Default learning rate: 5e-5 for the paper presets (the paper's value); 1e-3 for the small and
tiny presets, which have few layers and learn too slowly at 5e-5 for a short CPU run.

New grasp models have the concept head and train with the concept recipe
(`vtlog.training.concepts`): the encoders learn touch (a contact head on the frames' own contact
masks) and the object's class, with weight decay, augmentation and early stopping on the inner
validation grasps; then the outcome head is fitted on those concepts. `--head interval` or
`--head paper` trains the fused-embedding heads as before.

CPU speed: `train` raises glibc's malloc thresholds (`vtlog.runtime.tune_allocator`) so the
large input batches are not page-faulted in again every step, and runs torch with
`TrainConfig.threads` intra-op threads (default `vtlog.runtime.default_threads()`: no more
than the idle CPUs). The previous thread count is restored on return.
"""

from __future__ import annotations

import csv
import io
import json
import math
import random
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, TensorDataset
from tqdm import tqdm

from vtlog.atomic import remove_stale_outputs, save_figure_atomic, write_text_atomic
from vtlog.episode import contract
from vtlog.episode.reader import Episode
from vtlog.errors import OverwriteError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.models.attention import PIXEL_SCALE
from vtlog.models.checkpoint import (
    Model,
    checkpoint_config,
    load_checkpoint,
    load_weights,
    read_checkpoint_config,
    save_checkpoint,
)
from vtlog.models.errors import CheckpointError
from vtlog.models.grasp_model import GraspOutcomeModel
from vtlog.models.heads import ConceptOutcomeHead, IntervalOutcomeHead
from vtlog.models.input_spec import TOUCH_INPUTS
from vtlog.models.presets import FAMILIES, HEADS, MODALITIES, PRESET_NAMES, ModelSpec, default_spec
from vtlog.models.slip_model import SlipDetectionModel
from vtlog.policies.baselines import Baselines, LabelledGrasp, learn_baselines
from vtlog.policies.feature_readout import FeatureReadout
from vtlog.policies.tactile import MIN_TACTILE_LABELS, fit_tactile_readout, tactile_features
from vtlog.replay.rules import parse_thresholds
from vtlog.runtime import default_threads, forked_map, require_device, torch_threads, tune_allocator
from vtlog.training.cache import FrameCache, default_cache_dir
from vtlog.training.concepts import (
    PATIENCE,
    WEIGHT_DECAY,
    ConceptSettings,
    concept_step,
    fit_concept_head,
    is_concept_model,
    trainable_in_stage_one,
)
from vtlog.training.datasets import (
    EpisodeRecord,
    GraspDataset,
    SlipDataset,
    Task,
    build_dataset,
    fill_cache,
    list_episodes,
    object_classes_of,
    task_records,
)
from vtlog.training.errors import DatasetError, TrainingError
from vtlog.training.evaluate import EvalResult, batch_inputs, evaluate_model, model_logits, scores
from vtlog.training.registry import record_checkpoint
from vtlog.training.resume import STATE_NAME, TrainingState, history_rows, read_resume_point
from vtlog.training.splits import DEFAULT_SPLIT, Split, make_splits, parse_split

OBJECT_LOSS = 1.0
"""Default weight of the auxiliary object-class loss when the interval head trains: with a few
dozen censored outcome labels the encoders learn next to nothing about the object from the
outcome alone, and the head then cannot tell a plum from an apple (docs/experiments.md)."""

PAPER_LR = 5e-5
SMALL_LR = 1e-3
DEFAULT_EPOCHS = 10
CONCEPT_EPOCHS = 40
"""`vtlog train`'s epochs for the concept head, at most: it stops once its validation concept loss
has not fallen for `PATIENCE` epochs (vtlog.training.concepts)."""
DEFAULT_BATCH = {"grasp": 4, "slip": 6, "fruit": 16}  # the paper's batch sizes (fruit: head only)
MODALITY_ALIASES = {
    "both": "visual_tactile",
    "visual_tactile": "visual_tactile",
    "visual": "visual",
    "tactile": "tactile",
}


@dataclass(frozen=True)
class TrainConfig:
    """Everything `train` needs; `None` fields take the documented defaults."""

    task: Task
    family: str
    data_dir: Path
    run_dir: Path
    preset: str | None = None
    modality: str | None = None
    split: str | None = None
    init_from: Path | None = None
    freeze_encoders: bool = False
    epochs: int = DEFAULT_EPOCHS
    batch_size: int | None = None
    lr: float | None = None
    seed: int = 0
    device: str = "cpu"
    workers: int = 0
    threads: int | None = None  # torch intra-op threads; None: default_threads()
    cache_dir: Path | None = None
    progress: bool = True
    force: bool = False
    register: bool = True
    resume: bool = False  # continue each split from its last complete epoch (vtlog.training.resume)
    head: str | None = None  # grasp-outcome head; None: "interval" (a fresh model) or the checkpoint's
    executor: ExecutorChoice = (
        LOCAL  # ray: splits as Ray tasks, or each split on `ray_workers` (vtlog.training.on_ray)
    )
    ray_workers: int = (
        1  # with executor ray: data-parallel Ray Train workers per split (1: one task per split)
    )
    gpus_per_worker: float = 0.0
    object_loss: float | None = (
        None  # grasp task: auxiliary object-class loss weight; None: object_loss_weight
    )
    contact_loss: float | None = None  # concept recipe: the contact head's loss weight (None: 1.0)
    weight_decay: float | None = None  # None: the concept recipe's 0.05 (AdamW), else none (Adam)
    patience: int | None = None  # early stopping; None: the concept recipe's 8, else every epoch runs
    augment: bool = True  # the concept recipe's physics-keeping augmentation (vtlog.training.concepts)


@dataclass(frozen=True)
class DataParallel:
    """This process's place in a data-parallel training whose process group is set up already
    (by Ray Train): rank 0 writes the run folder, every rank trains on its share of the batches."""

    rank: int
    world_size: int

    @property
    def writes(self) -> bool:
        return self.rank == 0

    def sum(self, values: list[float]) -> list[float]:
        """`values` summed over every rank (each rank gets the sums)."""
        totals = torch.tensor(values, dtype=torch.float64)
        torch.distributed.all_reduce(totals)
        return [float(v) for v in totals]


@dataclass
class EpochMetrics:
    """One row of metrics.csv."""

    epoch: int
    train_loss: float
    train_accuracy: float
    val_loss: float
    val_accuracy: float
    seconds: float


@dataclass
class SplitResult:
    """What training on one split produced."""

    name: str
    run_dir: Path
    best: Path
    last: Path
    history: list[EpochMetrics] = field(default_factory=list)
    best_epoch: int = 0
    best_val_accuracy: float = 0.0
    test: EvalResult | None = None
    best_score: float | None = None  # the concept recipe: minus the best validation concept loss
    stopped_early: bool = False


@dataclass
class TrainResult:
    """All splits of a training run."""

    run_dir: Path
    task: str
    family: str
    splits: list[SplitResult]

    @property
    def test_accuracies(self) -> list[float]:
        """Test accuracy of each split's best checkpoint."""
        return [s.test.accuracy for s in self.splits if s.test is not None]


def default_lr(preset: str) -> float:
    """5e-5 (the paper) for paper presets; 1e-3 for small and tiny."""
    return PAPER_LR if preset.startswith("paper") else SMALL_LR


def normalise_modality(modality: str) -> str:
    """'both' -> 'visual_tactile'; TrainingError for an unknown name."""
    if modality not in MODALITY_ALIASES:
        raise TrainingError(f"unknown modality {modality!r}; choose visual, tactile or both")
    return MODALITY_ALIASES[modality]


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _check(config: TrainConfig) -> None:
    if config.family not in FAMILIES:
        raise TrainingError(f"unknown model {config.family!r}; choose one of {', '.join(FAMILIES)}")
    if config.head is not None and config.head not in HEADS:
        raise TrainingError(f"unknown head {config.head!r}; choose one of {', '.join(HEADS)}")
    if config.head is not None and config.task == "slip":
        raise TrainingError("--head chooses the grasp-outcome head; the slip task has none")
    if config.preset is not None and config.preset not in PRESET_NAMES:
        raise TrainingError(f"unknown preset {config.preset!r}; choose one of {', '.join(PRESET_NAMES)}")
    if config.epochs < 1:
        raise TrainingError(f"epochs must be at least 1, got {config.epochs}")
    if config.patience is not None and config.patience < 1:
        raise TrainingError(f"--patience must be at least 1 epoch, got {config.patience}")
    if config.weight_decay is not None and not 0 <= config.weight_decay < 10:
        raise TrainingError(f"--weight-decay must be in [0, 10), got {config.weight_decay}")
    if config.contact_loss is not None and config.contact_loss < 0:
        raise TrainingError(f"--contact-loss is a non-negative weight, got {config.contact_loss}")
    if config.threads is not None and config.threads < 1:
        raise TrainingError(f"threads must be at least 1, got {config.threads}")
    if config.task == "fruit" and config.init_from is None:
        raise TrainingError(
            "--task fruit trains the object-class head of a grasp model: pass --init-from CKPT"
        )
    if config.task == "fruit" and config.modality is not None:
        raise TrainingError(
            "--task fruit takes its modality from the --init-from checkpoint; drop --modality"
        )
    if config.split is not None:
        parse_split(config.split)
    require_device(config.device)
    if config.object_loss is not None and (config.object_loss < 0 or config.task != "grasp"):
        raise TrainingError(
            f"--object-loss is a non-negative weight for the grasp task, got {config.object_loss} for {config.task}"
        )
    if config.ray_workers < 1 or config.gpus_per_worker < 0:
        raise TrainingError(
            f"--workers must be at least 1 and --gpus-per-worker at least 0 on Ray, got "
            f"{config.ray_workers} and {config.gpus_per_worker}"
        )
    if not config.executor.is_ray and (config.ray_workers > 1 or config.gpus_per_worker > 0):
        raise TrainingError("Ray Train workers and --gpus-per-worker only apply with --executor ray")
    if config.executor.is_ray and config.ray_workers > 1 and config.task == "fruit":
        raise TrainingError(
            "--task fruit trains a small head on embeddings computed once; it does not run data-parallel: "
            "drop --workers (its splits still run as Ray tasks)"
        )
    config.executor.check_available()
    if config.resume and config.force:
        raise TrainingError(
            "--resume continues the run in the folder and --force replaces it: pass one of them"
        )
    best = config.run_dir / "best"
    if best.exists() and not config.force and not config.resume:
        raise OverwriteError(
            "run folder already holds a trained model; choose another -o, pass --resume to continue it "
            "or --force to replace it",
            path=config.run_dir,
        )


def set_input_centres(
    model: Model, dataset: Dataset[dict[str, Tensor]], generator: torch.Generator, samples: int = 64
) -> dict[str, list[float]]:
    """Set each transformer encoder's input centring to the per-channel mean (0..1) of its
    modality's frames over up to `samples` training episodes; returns the means by modality.
    (CNN+LSTM encoders normalise with their batch norms and are left alone.)"""
    count = len(dataset)  # type: ignore[arg-type]
    picks = torch.randperm(count, generator=generator)[: min(samples, count)].tolist()
    sums: dict[str, Tensor] = {}
    frames: dict[str, int] = {}
    for index in picks:
        for name, value in dataset[index].items():
            modality = name.rsplit("_", 1)[-1]
            if modality not in ("visual", "tactile") or value.ndim != 4:
                continue
            # (T, C, H, W) 0..255 -> per-channel sum of the frame means.
            per_frame = value.float().mean(dim=(2, 3)) * PIXEL_SCALE
            sums[modality] = sums.get(modality, torch.zeros(per_frame.shape[1])) + per_frame.sum(dim=0)
            frames[modality] = frames.get(modality, 0) + per_frame.shape[0]
    means: dict[str, list[float]] = {}
    for modality, encoder in (("visual", model.visual_encoder), ("tactile", model.tactile_encoder)):
        patch_embed = getattr(encoder, "patch_embed", None)
        if patch_embed is None or modality not in sums:
            continue
        mean = sums[modality] / frames[modality]
        patch_embed.set_pixel_mean(mean)
        means[modality] = [round(float(v), 4) for v in mean]
    return means


def start_interval_head(model: Model, training_info: dict[str, Any]) -> None:
    """A fresh interval head (or a concept head's readout, until it is fitted) starts at the
    interval fitted to the training labels without frames (the fixed baseline's, in
    `training_info["baselines"]`); other heads are left alone."""
    head = getattr(model, "head", None)
    if "baselines" not in training_info:
        return
    fit = training_info["baselines"]["fixed_fit"]
    if isinstance(head, IntervalOutcomeHead):
        head.start_at(fit["lower"], fit["upper"], fit["sharpness"])
    elif isinstance(head, ConceptOutcomeHead):
        head.concepts.readout.start_at(fit["lower"], fit["upper"], fit["sharpness"])


def _build_model(config: TrainConfig, object_classes: tuple[str, ...]) -> tuple[Model, dict[str, Any]]:
    """A fresh or initialised model; returns it and facts about its origin."""
    if config.init_from is not None:
        model, ckpt = load_checkpoint(config.init_from)
        spec = ckpt.spec
        if spec.family != config.family:
            raise CheckpointError(
                f"--init-from is a {spec.family} checkpoint but --model is {config.family}; they must match",
                path=config.init_from,
            )
        want_task = "slip" if config.task == "slip" else "grasp"
        if spec.task != want_task:
            raise CheckpointError(
                f"--init-from is a {spec.task} checkpoint; --task {config.task} needs a {want_task} one",
                path=config.init_from,
            )
        if config.modality is not None and normalise_modality(config.modality) != spec.modality:
            raise CheckpointError(
                f"--init-from is a {spec.modality} model but --modality {config.modality} was asked for",
                path=config.init_from,
            )
        if config.head is not None and config.head != spec.head:
            raise CheckpointError(
                f"--init-from has the {spec.head} head but --head {config.head} was asked for",
                path=config.init_from,
            )
        if config.task == "fruit":
            assert isinstance(model, GraspOutcomeModel)
            fruit_model = GraspOutcomeModel(spec, object_classes)
            state = {k: v for k, v in model.state_dict().items() if not k.startswith("object_head.")}
            missing, _ = fruit_model.load_state_dict(state, strict=False)
            assert all(k.startswith("object_head.") for k in missing)
            model = fruit_model
        return model, {"init_from": str(config.init_from), "preset": spec.preset}
    preset = config.preset or "small"
    spec = fresh_spec(config)
    model = GraspOutcomeModel(spec, object_classes) if spec.task == "grasp" else SlipDetectionModel(spec)
    return model, {"init_from": None, "preset": preset}


def fresh_spec(config: TrainConfig) -> ModelSpec:
    """The spec of the model a run trains from scratch: the concept head (touch inputs, a contact
    head, a standardised fused embedding) for a grasp model that reads the GelSight, unless
    `--head` asks for another; the interval head for a camera-only one."""
    modality = normalise_modality(config.modality or "visual_tactile")
    task = "slip" if config.task == "slip" else "grasp"
    spec = default_spec(config.family, config.preset or "small", task, modality)  # type: ignore[arg-type]
    if task != "grasp":
        return spec
    head = config.head or (HEADS[0] if spec.uses_tactile else "interval")
    if head == "concept":
        if not spec.uses_tactile:
            raise TrainingError(
                "the concept head reads touch: train --modality both or tactile, or pass --head interval"
            )
        return replace(spec, head="concept", inputs=TOUCH_INPUTS, contact_head=True, fused_norm=True)
    return replace(spec, head=head)  # type: ignore[arg-type]


def planned_spec(config: TrainConfig) -> ModelSpec:
    """The spec of the model a run trains: its --init-from checkpoint's, or `fresh_spec`."""
    if config.init_from is not None:
        return read_checkpoint_config(config.init_from).spec
    return fresh_spec(config)


# metrics.png is redrawn at most this often while training (a plot costs about a second, more
# than an epoch of a tiny model) and always after the last epoch; metrics.csv every epoch.
PLOT_EVERY_S = 30.0


def _write_metrics(run_dir: Path, history: Sequence[EpochMetrics], plot: bool = True) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(asdict(history[0])))
    writer.writeheader()
    for row in history:
        writer.writerow(asdict(row))
    write_text_atomic(run_dir / "metrics.csv", buffer.getvalue())
    if plot:
        plot_metrics(history, run_dir / "metrics.png")


def plot_metrics(history: Sequence[EpochMetrics], path: Path) -> None:
    """Loss and accuracy per epoch (train and validation) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")  # no display: write files only
    import matplotlib.pyplot as plt

    epochs = [m.epoch for m in history]
    figure, (loss_ax, acc_ax) = plt.subplots(1, 2, figsize=(10, 4))
    loss_ax.plot(epochs, [m.train_loss for m in history], marker="o", label="train")
    loss_ax.plot(epochs, [m.val_loss for m in history], marker="o", label="validation")
    loss_ax.set(xlabel="epoch", ylabel="cross-entropy", title="loss")
    acc_ax.plot(epochs, [m.train_accuracy for m in history], marker="o", label="train")
    acc_ax.plot(epochs, [m.val_accuracy for m in history], marker="o", label="validation")
    acc_ax.set(xlabel="epoch", ylabel="accuracy", title="accuracy", ylim=(0, 1))
    for ax in (loss_ax, acc_ax):
        ax.legend()
        ax.grid(alpha=0.3)
    figure.tight_layout()
    save_figure_atomic(figure, path, dpi=100)
    plt.close(figure)


def _embedding_set(
    model: GraspOutcomeModel, dataset: GraspDataset, device: torch.device, workers: int
) -> TensorDataset:
    """Fused embeddings and object-class targets of every sample (encoders run once)."""
    model.eval()
    loader = DataLoader(dataset, batch_size=8, shuffle=False, num_workers=workers)
    embeddings: list[Tensor] = []
    targets: list[Tensor] = []
    with torch.no_grad():
        for batch in loader:
            embeddings.append(model.fused_part(model.embed(*batch_inputs(model, batch, device))).cpu())
            targets.append(batch["object_class"])
    return TensorDataset(torch.cat(embeddings), torch.cat(targets))


def _standardisation(embeddings: Tensor) -> tuple[Tensor, Tensor]:
    """Per-dimension mean and scale (std, floored) of training embeddings (N, F)."""
    mean = embeddings.mean(dim=0)
    scale = embeddings.std(dim=0, correction=0) if embeddings.shape[0] > 1 else torch.ones_like(mean)
    return mean, scale.clamp_min(1e-6)


@contextmanager
def _folded_standardisation(model: Model, standardised: tuple[Tensor, Tensor] | None) -> Iterator[None]:
    """While open, the object head's first layer takes raw embeddings: W' = W / scale, b' = b - W' mean.

    The head trains on (x - mean) / scale; a saved checkpoint must classify raw fused embeddings.
    """
    head = getattr(model, "object_head", None)
    if standardised is None or head is None:
        yield
        return
    mean, scale = standardised
    layer: nn.Linear = head.fc1
    weight, bias = layer.weight.detach().clone(), layer.bias.detach().clone()
    with torch.no_grad():
        layer.weight.div_(scale)
        layer.bias.sub_(layer.weight @ mean)
    try:
        yield
    finally:
        with torch.no_grad():
            layer.weight.copy_(weight.to(layer.weight.device))
            layer.bias.copy_(bias.to(layer.bias.device))


Step = Callable[[dict[str, Tensor] | list[Tensor]], tuple[Tensor, ...]]
"""A batch -> (logits, targets[, an auxiliary loss added to the training loss])."""


@dataclass(frozen=True)
class EpochPass:
    """One pass over a loader: the task's mean loss and accuracy, and the auxiliary losses' mean."""

    loss: float
    accuracy: float
    auxiliary: float = 0.0


def _run_epoch(
    loader: DataLoader[Any],
    step: Step,
    optimiser: torch.optim.Optimizer | None,
    description: str,
    progress: bool,
    total: Callable[[list[float]], list[float]] | None = None,
    loss_weight: float = 1.0,
) -> EpochPass:
    """One pass; trains when an optimiser is given. `total`: sums (loss, correct, seen, auxiliary)
    over the ranks of a data-parallel run, each of which saw a share. `loss_weight` scales the
    task's loss in what is trained (the concept recipe's object-class weight)."""
    loss_sum, correct, seen, auxiliary_sum = 0.0, 0, 0, 0.0
    bar = tqdm(loader, desc=description, disable=not progress, leave=False, unit="batch")
    for batch in bar:
        with torch.set_grad_enabled(optimiser is not None):
            logits, target, *auxiliary = step(batch)
            # A batch may hold no sample of the task (the concept recipe's unknown object classes).
            loss = nn.functional.cross_entropy(logits, target) if target.shape[0] else logits.sum() * 0.0
            extra = sum(auxiliary)
        if optimiser is not None:
            optimiser.zero_grad(set_to_none=True)
            (loss_weight * loss + extra).backward()  # the metrics report the task's own loss
            optimiser.step()
        n = int(target.shape[0])
        loss_sum += float(loss.detach()) * n
        auxiliary_sum += float(extra.detach() if isinstance(extra, Tensor) else extra) * n
        correct += int((logits.argmax(dim=1) == target).sum())
        seen += n
        bar.set_postfix(loss=f"{loss_sum / max(seen, 1):.3f}", acc=f"{correct / max(seen, 1):.3f}")
    if total is not None:
        loss_sum, correct_sum, seen_sum, auxiliary_sum = total(
            [loss_sum, float(correct), float(seen), auxiliary_sum]
        )
        count = max(1.0, seen_sum)
        return EpochPass(loss_sum / count, correct_sum / count, auxiliary_sum / count)
    return EpochPass(loss_sum / max(1, seen), correct / max(1, seen), auxiliary_sum / max(1, seen))


def _relative(record: EpisodeRecord, data_dir: Path) -> str:
    return record.path.relative_to(data_dir).as_posix()


@dataclass
class _Learner:
    """What one split trains: its data loaders, the step that maps a batch to (logits, targets),
    the optimiser over the trainable parameters, and the embedding standardisation the fruit
    head trains on (folded into the head whenever it is saved)."""

    train_loader: DataLoader[Any]
    val_loader: DataLoader[Any]
    step: Step
    optimiser: torch.optim.Optimizer
    standardised: tuple[Tensor, Tensor] | None = None
    sampler: DistributedSampler[Any] | None = None  # a data-parallel rank's share, reshuffled every epoch
    loss_weight: float = 1.0  # the task loss's weight in what is trained (the concept recipe's object loss)
    augmentation: torch.Generator | None = (
        None  # the concept recipe's augmentation draws (saved for a resume)
    )


def _split_datasets(
    config: TrainConfig, split: Split, object_classes: tuple[str, ...], cache: FrameCache, spec: ModelSpec
) -> tuple[Split, dict[str, GraspDataset | SlipDataset]]:
    """The split's train/val/test datasets (the fruit task keeps only the classes its head knows),
    reading the frames the model `spec` reads (and the concept recipe's training targets)."""
    if config.task == "fruit":
        parts = [
            [r for r in part if r.object_class in object_classes]
            for part in (split.train, split.val, split.test)
        ]
        split = Split(split.name, parts[0], parts[1], parts[2])
    datasets = {
        name: _dataset(config, records, object_classes, cache, spec)
        for name, records in (("train", split.train), ("val", split.val), ("test", split.test))
    }
    if not split.train or not split.val:
        raise DatasetError(
            f"split {split.name} leaves {len(split.train)} training and {len(split.val)} validation episodes; "
            "add episodes or choose another --split",
            path=config.data_dir,
        )
    return split, datasets


def _dataset(
    config: TrainConfig, records: Sequence[EpisodeRecord], object_classes: tuple[str, ...], cache: FrameCache,
    spec: ModelSpec,
) -> GraspDataset | SlipDataset:  # fmt: skip
    """A dataset of `records` as the run's model reads them (one cache selection for all parts)."""
    return build_dataset(
        config.task, records, object_classes=object_classes, cache=cache,
        inputs=spec.inputs, touch_targets=spec.contact_head and config.task == "grasp",
    )  # fmt: skip


def _fruit_head_learner(
    config: TrainConfig,
    model: GraspOutcomeModel,
    datasets: dict[str, GraspDataset | SlipDataset],
    device: torch.device,
    batch_size: int,
    lr: float,
    generator: torch.Generator,
) -> _Learner:
    """The fruit task: only the object-class head trains, on fused embeddings computed once."""
    assert model.object_head is not None
    for parameter in model.parameters():
        parameter.requires_grad_(False)
    for parameter in model.object_head.parameters():
        parameter.requires_grad_(True)
    train_set = _embedding_set(model, datasets["train"], device, config.workers)  # type: ignore[arg-type]
    val_set = _embedding_set(model, datasets["val"], device, config.workers)  # type: ignore[arg-type]
    # An outcome-trained model's fused embedding varies little around a large offset, too little
    # for the head to learn from: it trains on standardised embeddings (docs/experiments.md).
    mean, scale = _standardisation(train_set.tensors[0])
    train_set = TensorDataset((train_set.tensors[0] - mean) / scale, train_set.tensors[1])
    val_set = TensorDataset((val_set.tensors[0] - mean) / scale, val_set.tensors[1])
    head = model.object_head

    def step(batch: Any) -> tuple[Tensor, Tensor]:
        embedding, target = batch
        logits: Tensor = head(embedding.to(device))
        return logits, target.to(device)

    return _Learner(
        DataLoader(train_set, batch_size=batch_size, shuffle=True, generator=generator),
        DataLoader(val_set, batch_size=batch_size),
        step,
        torch.optim.Adam(list(head.parameters()), lr=lr),
        (mean.to(device), scale.to(device)),
    )


def _model_learner(
    config: TrainConfig,
    model: Model,
    datasets: dict[str, GraspDataset | SlipDataset],
    device: torch.device,
    batch_size: int,
    lr: float,
    generator: torch.Generator,
    parallel: DataParallel | None = None,
) -> _Learner:
    """The grasp and slip tasks: the whole model (or its heads with --freeze-encoders) trains on
    frames. Data-parallel (`parallel`): each rank trains on its share of every epoch's shuffled
    episodes, `batch_size` per rank, and DistributedDataParallel averages the gradients."""
    options: dict[str, Any] = {
        "num_workers": config.workers,
        "persistent_workers": config.workers > 0,
        "pin_memory": device.type == "cuda",
    }
    if config.freeze_encoders:
        for name, parameter in model.named_parameters():
            if name.startswith(("visual_encoder.", "tactile_encoder.")):
                parameter.requires_grad_(False)
    sampler: DistributedSampler[Any] | None = None
    forward: nn.Module = model
    if parallel is None:
        train_loader = DataLoader(
            datasets["train"], batch_size=batch_size, shuffle=True, generator=generator, **options
        )
    else:
        seed = int(torch.randint(2**31 - 1, (1,), generator=generator))  # the same on every rank
        sampler = DistributedSampler(
            datasets["train"], num_replicas=parallel.world_size, rank=parallel.rank, shuffle=True, seed=seed
        )
        train_loader = DataLoader(datasets["train"], batch_size=batch_size, sampler=sampler, **options)
        # Unused parameters: the object-class head is not on the outcome's path.
        forward = nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    val_loader = DataLoader(datasets["val"], batch_size=batch_size, **options)
    task, label_key = config.task, datasets["train"].label_key

    object_weight = object_loss_weight(config, model)
    if isinstance(model, GraspOutcomeModel) and is_concept_model(model) and task == "grasp":
        return _concept_learner(
            config, model, train_loader, val_loader, device, lr, generator, sampler, forward
        )

    def step(batch: Any) -> tuple[Tensor, ...]:
        target = batch[label_key].to(device)
        if object_weight > 0 and torch.is_grad_enabled():
            inputs = batch_inputs(model, batch, device)
            logits, object_logits = forward(*inputs, batch["threshold"].to(device), with_object_logits=True)
            objects = nn.functional.cross_entropy(
                object_logits, batch["object_class"].to(device), ignore_index=-1
            )
            return logits, target, object_weight * objects
        return model_logits(model, task, batch, device, forward=forward), target

    trainable = [p for p in model.parameters() if p.requires_grad]
    decay = config.weight_decay or 0.0
    optimiser: torch.optim.Optimizer = (
        torch.optim.AdamW(trainable, lr=lr, weight_decay=decay)
        if decay
        else torch.optim.Adam(trainable, lr=lr)
    )
    return _Learner(train_loader, val_loader, step, optimiser, sampler=sampler)


def _concept_learner(
    config: TrainConfig,
    model: GraspOutcomeModel,
    train_loader: DataLoader[Any],
    val_loader: DataLoader[Any],
    device: torch.device,
    lr: float,
    generator: torch.Generator,
    sampler: DistributedSampler[Any] | None,
    forward: nn.Module,
) -> _Learner:
    """Stage 1 of the concept recipe (vtlog.training.concepts): the object-class logits and targets
    as the task the metrics report, the contact loss as the auxiliary one; AdamW."""
    settings = ConceptSettings(
        contact_loss=1.0 if config.contact_loss is None else config.contact_loss,
        object_loss=1.0 if config.object_loss is None else config.object_loss,
        augment=config.augment,
    )
    # Its own stream of augmentation draws, so the data order does not depend on them.
    augmentation = torch.Generator().manual_seed(int(torch.randint(2**31 - 1, (1,), generator=generator)))

    def step(batch: Any) -> tuple[Tensor, ...]:
        training = torch.is_grad_enabled()
        return concept_step(
            model, batch, device, settings, augmentation if training and settings.augment else None
        )

    decay = WEIGHT_DECAY if config.weight_decay is None else config.weight_decay
    trainable = [p for p in trainable_in_stage_one(model) if p.requires_grad]
    optimiser = torch.optim.AdamW(trainable, lr=lr, weight_decay=decay)
    del forward  # data-parallel training of the concept recipe runs the model's own forward per rank
    return _Learner(
        train_loader, val_loader, step, optimiser, sampler=sampler, loss_weight=settings.object_loss,
        augmentation=augmentation,
    )  # fmt: skip


def object_loss_weight(config: TrainConfig, model: Model) -> float:
    """The weight of the auxiliary object-class loss: as given, else OBJECT_LOSS for the interval
    head and 0 for the paper's head (the paper trains without it); 0 for other tasks and for a
    model without object classes."""
    if config.task != "grasp" or getattr(model, "object_head", None) is None:
        return 0.0
    if config.object_loss is not None:
        return config.object_loss
    return (
        OBJECT_LOSS
        if isinstance(getattr(model, "head", None), IntervalOutcomeHead | ConceptOutcomeHead)
        else 0.0
    )


def _training_info(
    config: TrainConfig,
    split: Split,
    split_index: int,
    datasets: dict[str, GraspDataset | SlipDataset],
    object_classes: tuple[str, ...],
    origin: dict[str, Any],
    lr: float,
    batch_size: int,
    pixel_means: dict[str, list[float]] | None,
) -> dict[str, Any]:
    """The training facts every checkpoint's config carries."""
    return {
        "task": config.task,
        "split": config.split or DEFAULT_SPLIT,
        "split_name": split.name,
        "split_index": split_index,
        "seed": config.seed,
        "class_names": list(datasets["train"].class_names),
        "object_classes": list(object_classes),
        "epochs": config.epochs,
        "data_dir": str(config.data_dir.resolve()),
        "lr": lr,
        "batch_size": batch_size,
        "freeze_encoders": config.freeze_encoders or config.task == "fruit",
        "init_from": origin["init_from"],
        "pixel_mean": pixel_means,
        "train_episodes": len(split.train),
        "val_episodes": len(split.val),
        "test_episodes": [_relative(r, config.data_dir) for r in split.test],
        # On Ray the split runs in a Ray worker, which must not fork: its features are read in it.
        **(
            _learned_from_labels(
                split.train, config.progress, 1 if config.executor.is_ray else default_threads()
            )
            if config.task == "grasp"
            else {}
        ),
    }


def _learned_from_labels(
    records: Sequence[EpisodeRecord], progress: bool = False, jobs: int = 1
) -> dict[str, Any]:
    """What a grasp checkpoint keeps beside its weights for replay: the baselines, and the
    tactile readout where enough training grasps have GelSight frames in a pinch."""
    readout = training_tactile_readout(records, progress, jobs)
    return {
        "baselines": training_baselines(records).to_json(),
        **({"tactile_readout": readout.to_json()} if readout is not None else {}),
    }


def training_baselines(records: Sequence[EpisodeRecord]) -> Baselines:
    """The fixed-threshold baselines learned from a split's training labels (vtlog.policies.baselines),
    over the default candidates; the checkpoint keeps them for replay to compare against."""
    labels = [
        LabelledGrasp(r.object_class, float(r.force_threshold), int(r.outcome))
        for r in records
        if r.force_threshold is not None and r.outcome is not None
    ]
    return learn_baselines(labels, parse_thresholds(contract.DEFAULT_THRESHOLDS))


_FAILED = "failed"
"""What a worker hands back for a grasp whose features it could not read."""


def _tactile_features_or_failure(path: Path) -> list[float] | str | None:
    try:
        return tactile_features(Episode.open(path))
    except Exception:  # read again in the training process, which reports it naming the file
        return _FAILED


def training_tactile_readout(
    records: Sequence[EpisodeRecord], progress: bool = False, jobs: int = 1
) -> FeatureReadout | None:
    """The tactile readout (vtlog.policies.tactile) fitted to a split's training labels; None when
    too few of them have the feature. Reads each grasp's pinch frames (about 0.1 s a grasp), in
    `jobs` forked processes."""
    labelled = [r for r in records if r.force_threshold is not None and r.outcome is not None]
    # The grasps' GelSight frames decoded on the idle cores at once; any that failed there (and
    # all of them where processes cannot be forked) are read here, where an error names its file.
    found = forked_map(_tactile_features_or_failure, [r.path for r in labelled], jobs)
    features: list[list[float] | None] = []
    for index, record in enumerate(
        tqdm(labelled, desc="tactile readout", disable=not progress, leave=False, unit="grasp")
    ):
        result = found[index] if found is not None else _FAILED
        features.append(tactile_features(Episode.open(record.path)) if isinstance(result, str) else result)
    return fit_tactile_readout(
        features,
        [float(r.force_threshold or 0.0) for r in labelled],
        [int(r.outcome or 0) for r in labelled],
    )


def _train_mode(model: Model, config: TrainConfig) -> None:
    model.train()
    if config.task == "fruit" or config.freeze_encoders:
        model.eval()  # frozen parts keep inference behaviour (no dropout)
        if config.task == "fruit":
            model.object_head.train()  # type: ignore[union-attr]


def _training_state(
    result: SplitResult, learner: _Learner, generator: torch.Generator, model: Model, epoch: int
) -> TrainingState:
    head = getattr(model, "object_head", None)
    trains_head_only = learner.standardised is not None and head is not None
    return TrainingState(
        epoch=epoch,
        best_epoch=result.best_epoch,
        best_val_accuracy=result.best_val_accuracy,
        history=history_rows(result.history),
        optimizer=learner.optimiser.state_dict(),
        generator=generator.get_state(),
        head=dict(head.state_dict()) if trains_head_only and head is not None else {},
        best_score=result.best_score,
        stopped=result.stopped_early,
        augmentation=None if learner.augmentation is None else learner.augmentation.get_state(),
    )


def _train_epochs(
    config: TrainConfig,
    model: Model,
    learner: _Learner,
    training_info: dict[str, Any],
    result: SplitResult,
    device: torch.device,
    echo: Callable[[str], None],
    generator: torch.Generator,
    first_epoch: int = 1,
    parallel: DataParallel | None = None,
) -> None:
    """Train and validate every epoch from `first_epoch`; save `best` (highest validation
    accuracy; the concept recipe: lowest validation concept loss, its outcome head fitted then)
    and `last` with the training state a resumed run continues from. With a patience, stop once
    that many epochs brought no better `best` (the concept recipe's default). Data-parallel,
    every rank validates on the whole validation set and only rank 0 writes."""
    name = result.name
    writes = parallel is None or parallel.writes
    concept = is_concept_model(model) and config.task == "grasp"
    patience = config.patience if config.patience is not None else (PATIENCE if concept else None)
    best_accuracy = result.best_val_accuracy if first_epoch > 1 else -1.0
    plotted = time.monotonic()
    if result.stopped_early:
        return
    for epoch in range(first_epoch, config.epochs + 1):
        started = time.perf_counter()
        _train_mode(model, config)
        if learner.sampler is not None:
            learner.sampler.set_epoch(epoch)
        trained = _run_epoch(
            learner.train_loader, learner.step, learner.optimiser, f"{name} epoch {epoch}/{config.epochs}",
            config.progress and writes, None if parallel is None else parallel.sum, learner.loss_weight,
        )  # fmt: skip
        model.eval()
        validated = _run_epoch(
            learner.val_loader, learner.step, None, "validation", config.progress and writes
        )
        seconds = time.perf_counter() - started
        train_loss, train_acc, val_loss, val_acc = (
            trained.loss,
            trained.accuracy,
            validated.loss,
            validated.accuracy,
        )
        if concept:  # the concept losses together; the accuracy is the object head's
            train_loss = learner.loss_weight * trained.loss + trained.auxiliary
            val_loss = learner.loss_weight * validated.loss + validated.auxiliary
        result.history.append(EpochMetrics(epoch, train_loss, train_acc, val_loss, val_acc, seconds))
        echo(
            f"{name} epoch {epoch}/{config.epochs}: train loss {train_loss:.4f} acc {train_acc:.3f} | "
            f"val loss {val_loss:.4f} acc {val_acc:.3f} | {seconds:.1f} s"
        )
        info = {**training_info, "epoch": epoch, "val_accuracy": val_acc, "val_loss": val_loss}
        improved = (-val_loss > (result.best_score if result.best_score is not None else -math.inf)) if concept \
            else val_acc > best_accuracy  # fmt: skip
        if improved:
            best_accuracy = val_acc
            result.best_epoch, result.best_val_accuracy = epoch, val_acc
            result.best_score = -val_loss if concept else None
        if patience is not None and epoch - result.best_epoch >= patience and epoch < config.epochs:
            result.stopped_early = True
            echo(f"{name}: stopping after epoch {epoch}: no better validation for {patience} epochs")
        final = epoch == config.epochs or result.stopped_early
        if writes:
            _save_epoch(model, learner, info, result, device, generator, epoch)
            plot = final or time.monotonic() - plotted >= PLOT_EVERY_S
            _write_metrics(result.run_dir, result.history, plot)
            plotted = time.monotonic() if plot else plotted
        if result.stopped_early:
            break


def _save_epoch(
    model: Model, learner: _Learner, info: dict[str, Any], result: SplitResult, device: torch.device,
    generator: torch.Generator, epoch: int,
) -> None:  # fmt: skip
    """Write this epoch's `best` (when it is the best so far) and `last`, with the training state a
    resumed run continues from."""
    state = _training_state(result, learner, generator, model, epoch).to_bytes()  # before folding
    with _folded_standardisation(model, learner.standardised):
        model.cpu()
        if result.best_epoch == epoch:
            save_checkpoint(model, checkpoint_config(model, info), result.best)
        save_checkpoint(model, checkpoint_config(model, info), result.last, extra={STATE_NAME: state})
        model.to(device)


def _fit_concept_checkpoints(result: SplitResult, train_set: Any, device: torch.device) -> None:
    """Stage 2 of the concept recipe, once training has ended: the outcome head of `best` and of
    `last`, each fitted on the concepts of its own weights over the training grasps, saved back (a
    checkpoint already fitted at its own epoch, after a resumed run, is left as it is). Until then
    a checkpoint's outcome head is the population's interval and its config has no `concept_head`."""
    for folder in (result.best, result.last):
        config = read_checkpoint_config(folder)
        fitted = config.training.get("concept_head", {}).get("fitted_epoch")
        if fitted is not None and fitted == config.training.get("epoch"):
            continue
        model, _ = load_checkpoint(folder)
        assert isinstance(model, GraspOutcomeModel)
        fit = fit_concept_head(model.to(device), train_set, device)
        training = {
            **config.training,
            "concept_head": {**fit.to_json(), "fitted_epoch": config.training.get("epoch")},
        }
        state = folder / STATE_NAME
        extra = {STATE_NAME: state.read_bytes()} if state.is_file() else None
        save_checkpoint(model.cpu(), checkpoint_config(model, training), folder, extra=extra)


def _score_test(
    config: TrainConfig, test_set: GraspDataset | SlipDataset, result: SplitResult, batch_size: int,
    echo: Callable[[str], None],
) -> None:  # fmt: skip
    """Score the best checkpoint on the split's test episodes; writes test.json."""
    best_model, _ = load_checkpoint(result.best)
    predictions, targets, loss = evaluate_model(
        best_model, test_set, batch_size=batch_size, device=config.device, workers=config.workers
    )
    accuracy, per_class, confusion = scores(predictions, targets, list(test_set.class_names))
    result.test = EvalResult(
        config.task, best_model.spec.family, best_model.spec.modality, list(test_set.class_names),
        len(targets), accuracy, per_class, confusion, str(result.best), result.name, loss,
    )  # fmt: skip
    write_text_atomic(result.run_dir / "test.json", json.dumps(result.test.to_json(), indent=2) + "\n")
    echo(
        f"{result.name} test accuracy (best epoch {result.best_epoch}): {100 * accuracy:.1f}% of {len(targets)}"
    )


def _resume(
    model: Model, learner: _Learner, generator: torch.Generator, state: TrainingState, result: SplitResult
) -> None:
    """Put a split's optimiser, data order, fruit head and history back where its last complete
    epoch left them (the model's weights are loaded from `last` already)."""
    head = getattr(model, "object_head", None)
    if state.head and head is not None:
        head.load_state_dict(state.head)  # the head as it trains, not with the standardisation folded in
    learner.optimiser.load_state_dict(state.optimizer)
    generator.set_state(state.generator)
    if learner.augmentation is not None and state.augmentation is not None:
        learner.augmentation.set_state(state.augmentation)
    result.history = [EpochMetrics(**row) for row in state.history]
    result.best_epoch, result.best_val_accuracy = state.best_epoch, state.best_val_accuracy
    result.best_score, result.stopped_early = state.best_score, state.stopped


def train_split(
    config: TrainConfig,
    split: Split,
    split_index: int,
    run_dir: Path,
    object_classes: tuple[str, ...],
    cache: FrameCache,
    echo: Callable[[str], None] = print,
    parallel: DataParallel | None = None,
) -> SplitResult:
    """Train one model on one split; writes best/, last/, metrics.csv, metrics.png, test.json.
    With `config.resume` a split continues from its last complete epoch (a finished one is only
    scored again). `parallel`: this process is one rank of a data-parallel training (rank 0
    writes and reports; the SplitResult of the other ranks has no test score)."""
    seed_everything(config.seed + split_index)
    device = torch.device(config.device)
    run_dir.mkdir(parents=True, exist_ok=True)
    writes = parallel is None or parallel.writes
    if writes:
        remove_stale_outputs(run_dir)  # what a killed run left
    else:
        echo = _silent
    model, origin = _build_model(config, object_classes)
    model.to(device)
    lr = config.lr if config.lr is not None else default_lr(origin["preset"])
    batch_size = config.batch_size or DEFAULT_BATCH[config.task]
    split, datasets = _split_datasets(config, split, object_classes, cache, model.spec)
    generator = torch.Generator().manual_seed(config.seed + split_index)
    result = SplitResult(split.name, run_dir, run_dir / "best", run_dir / "last")
    plain = _training_info(config, split, split_index, datasets, object_classes, origin, lr, batch_size, None)
    if parallel is not None:
        plain["data_parallel_workers"] = parallel.world_size  # batch_size is per worker
    if config.task == "grasp":
        plain["object_loss"] = object_loss_weight(config, model)
        if is_concept_model(model):
            plain["concept_recipe"] = {
                "contact_loss": 1.0 if config.contact_loss is None else config.contact_loss,
                "weight_decay": WEIGHT_DECAY if config.weight_decay is None else config.weight_decay,
                "patience": PATIENCE if config.patience is None else config.patience,
                "augment": config.augment,
            }
        readout = plain.get("tactile_readout")
        echo(
            f"{split.name}: tactile readout fitted on {readout['labels']} training grasps (the tactile rule reads it)"
            if readout
            else f"{split.name}: no tactile readout: fewer than {MIN_TACTILE_LABELS} training grasps have GelSight "
            "frames in a pinch, so the tactile rule will take the blend rule's choice"
        )
    resumed = read_resume_point(result.last, plain) if config.resume else None
    if resumed is not None:
        pixel_means = resumed[1].get("pixel_mean")
        load_weights(model, result.last)  # before the learner: the fruit head's embeddings come from it
    elif config.init_from is None:
        pixel_means = set_input_centres(model, datasets["train"], generator)
        start_interval_head(model, plain)
    else:
        pixel_means = None
    if config.task == "fruit":
        assert isinstance(model, GraspOutcomeModel)
        learner = _fruit_head_learner(config, model, datasets, device, batch_size, lr, generator)
    else:
        learner = _model_learner(config, model, datasets, device, batch_size, lr, generator, parallel)
    first_epoch = 1
    if resumed is not None:
        _resume(model, learner, generator, resumed[0], result)
        first_epoch = resumed[0].epoch + 1
        echo(f"{split.name}: resuming after epoch {resumed[0].epoch} of {config.epochs}")
    info = {**plain, "pixel_mean": pixel_means}
    _train_epochs(config, model, learner, info, result, device, echo, generator, first_epoch, parallel)
    if writes and is_concept_model(model) and config.task == "grasp":
        _fit_concept_checkpoints(result, learner.train_loader.dataset, device)
    if split.test and writes:
        _score_test(config, datasets["test"], result, batch_size, echo)
    return result


def _silent(_: str) -> None:
    """The echo of a data-parallel rank other than 0 (rank 0 speaks for the run)."""


def train(config: TrainConfig, echo: Callable[[str], None] = print) -> TrainResult:
    """Train on every split of `config.split`; records the best checkpoint in the registry.

    Runs with `config.threads` torch threads (default `default_threads()`), restored on return.
    """
    _check(config)
    tune_allocator()
    with torch_threads(config.threads):
        return _train(config, echo)


def _train(config: TrainConfig, echo: Callable[[str], None]) -> TrainResult:
    if config.executor.is_ray:
        from vtlog.training.on_ray import absolute_paths

        config = absolute_paths(config)
    records = task_records(list_episodes(config.data_dir), config.task, config.data_dir)
    splits = make_splits(records, config.split or DEFAULT_SPLIT, config.seed)
    if config.task == "fruit":
        assert config.init_from is not None
        known = load_checkpoint(config.init_from)[1].training.get("object_classes") or []
        # The head classifies the classes it trains on: those of the training part of the split.
        object_classes = object_classes_of(splits[0].train) if not known else tuple(known)
        object_classes = tuple(c for c in object_classes if any(r.object_class == c for r in splits[0].train))
    else:
        object_classes = object_classes_of(splits[0].train)
    cache = FrameCache(config.cache_dir or default_cache_dir())
    config.run_dir.mkdir(parents=True, exist_ok=True)
    folders = [
        config.run_dir / f"split_{i}" if len(splits) > 1 else config.run_dir for i in range(len(splits))
    ]
    if config.executor.is_ray:
        from vtlog.training.on_ray import train_splits_on_ray

        results = train_splits_on_ray(config, splits, object_classes, folders, echo)
    else:
        # Every episode decoded once, on the idle cores at once (the first epoch then only reads).
        decode_jobs = config.threads or default_threads()
        fill_cache(_dataset(config, records, object_classes, cache, planned_spec(config)), decode_jobs)
        results = [
            train_split(config, split, index, folder, object_classes, cache, echo)
            for index, (split, folder) in enumerate(zip(splits, folders, strict=True))
        ]
    result = TrainResult(config.run_dir, config.task, config.family, results)
    if len(results) > 1 and result.test_accuracies:
        accuracies = result.test_accuracies
        mean = sum(accuracies) / len(accuracies)
        std = float(np.std(accuracies))
        summary = {"splits": [s.name for s in results], "test_accuracy": accuracies, "mean": mean, "std": std}
        write_text_atomic(config.run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
        echo(f"test accuracy over {len(accuracies)} splits: {100 * mean:.1f}% ± {100 * std:.1f}")
    if config.register:
        record_checkpoint(config.family, results[-1].best, task=config.task, run_dir=config.run_dir)
    return result


__all__ = [
    "DEFAULT_BATCH",
    "MODALITIES",
    "DataParallel",
    "EpochMetrics",
    "SplitResult",
    "TrainConfig",
    "TrainResult",
    "TrainingError",
    "default_lr",
    "normalise_modality",
    "plot_metrics",
    "seed_everything",
    "train",
    "train_split",
]
