"""Torch datasets over episode files: grasp outcome, slip detection and object (fruit) class.

Frames are selected and resized as the paper does (`vtlog.inputs.frames`); the selected uint8 arrays
of each episode are kept in a disk cache (`FrameCache`) keyed by the episode file's identity
(absolute path, size, mtime) and the selection, so epochs after the first read one small
`.npy` bundle per sample instead of decoding 32 images. The cache is safe with DataLoader
worker processes: every write goes to a temporary file that is renamed into place, so a
reader sees either nothing or a whole entry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from vtlog.episode import Episode, contract, find_episode_files, read_manifest
from vtlog.inputs.contact_targets import contact_shares
from vtlog.inputs.frames import SLIP_SIZE, SLIP_WINDOW, load_slip_sequences
from vtlog.inputs.model_inputs import modality_of, read_grasp_inputs
from vtlog.models.input_spec import PAPER_INPUTS, InputSpec
from vtlog.models.presets import (
    PINCH_FRAME_INDICES,
    SLIDE_FRAME_INDICES,
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
)
from vtlog.runtime import forked_map
from vtlog.training.cache import FrameCache
from vtlog.training.errors import DatasetError
from vtlog.training.tasks import TASKS, Task

SLIP_SEQUENCE_NAMES = ("visual", "tactile")


@dataclass(frozen=True)
class EpisodeRecord:
    """One labelled episode of a dataset folder (what splitting and loading need).

    `object_id` names the physical object (a slip-dataset object, or the fruit class when
    the source has no instance ids); splits that keep test objects unseen group by it.
    `outcome` is the grasp class index (0 slip, 1 safe, 2 damage), `slip` 1 for a slip.
    """

    path: Path
    episode_id: str
    kind: str
    object_class: str
    object_id: str
    outcome: int | None = None
    force_threshold: float | None = None
    slip: int | None = None


def _record_from_labels(
    path: Path, kind: str, obj: str, episode_id: str, labels: dict[str, Any]
) -> EpisodeRecord | None:
    if kind == "grasp":
        outcome = labels.get("outcome")
        if outcome not in contract.OUTCOMES:
            return None  # an unlabelled grasp cannot train or score
        cls = str(labels.get("object_class") or obj)
        return EpisodeRecord(
            path,
            episode_id,
            kind,
            cls,
            obj,
            contract.OUTCOMES.index(outcome),
            float(labels["force_threshold"]),
        )
    if kind == "slip":
        return EpisodeRecord(path, episode_id, kind, obj, obj, slip=int(bool(labels["slip"])))
    return None


def _record_from_episode(path: Path) -> EpisodeRecord | None:
    episode = Episode.open(path)
    obj = episode.info.get("object", path.parent.name)
    grasp = episode.grasp_label
    if grasp is not None and grasp.outcome in contract.OUTCOMES:
        return EpisodeRecord(
            path,
            episode.episode_id,
            "grasp",
            grasp.object_class or obj,
            obj,
            grasp.class_index,
            grasp.force_threshold,
        )
    slip = episode.slip_label
    if slip is not None:
        return EpisodeRecord(path, episode.episode_id, "slip", obj, obj, slip=int(slip.slip))
    return None


def list_episodes(data_dir: str | Path) -> list[EpisodeRecord]:
    """The labelled episodes of a converted dataset folder, sorted by path.

    Labels come from `DIR/manifest.jsonl` when there is one (no episode is opened); without a
    manifest every `*.mcap` under the folder is opened for its labels.
    """
    root = Path(data_dir)
    if not root.exists():
        raise DatasetError(
            "dataset folder does not exist; convert a dataset first (vtlog convert SRC -o DIR)", path=root
        )
    if not root.is_dir():
        raise DatasetError("is not a folder; pass the folder vtlog convert wrote", path=root)
    records: list[EpisodeRecord] = []
    entries = read_manifest(root)
    if entries:
        for entry in entries:
            record = _record_from_labels(
                root / entry.path, entry.kind, entry.object, entry.episode_id, entry.labels
            )
            if record is not None:
                records.append(record)
    else:
        for found in find_episode_files([root], empty_ok=True):
            record = _record_from_episode(found.path)
            if record is not None:
                records.append(record)
    return sorted(records, key=lambda r: str(r.path))


def task_records(records: Sequence[EpisodeRecord], task: Task, data_dir: str | Path) -> list[EpisodeRecord]:
    """The records a task uses (grasp and fruit: grasp episodes; slip: slip episodes)."""
    kind = "slip" if task == "slip" else "grasp"
    chosen = [r for r in records if r.kind == kind]
    if not chosen:
        found = sorted({r.kind for r in records}) or ["none"]
        raise DatasetError(
            f"holds no labelled {kind} episodes for task {task!r} (episode kinds found: {', '.join(found)}); "
            "check the folder or convert the right dataset into it",
            path=data_dir,
        )
    return chosen


def _model_layout(sequence: np.ndarray) -> np.ndarray:
    """(T, H, W, 3) -> contiguous (T, 3, H, W) uint8, stored so a cache hit copies nothing."""
    return np.ascontiguousarray(sequence.transpose(0, 3, 1, 2))


def _as_tensor(sequence: np.ndarray) -> torch.Tensor:
    """(T, 3, H, W) uint8 array -> tensor; batches become float in the training step."""
    return torch.from_numpy(sequence)


class _EpisodeDataset(Dataset[dict[str, torch.Tensor]]):
    """Shared machinery: records, the cache and per-sample array loading."""

    task: Task
    class_names: tuple[str, ...]
    label_key: str

    def __init__(self, records: Sequence[EpisodeRecord], cache: FrameCache | str | Path | None) -> None:
        self.records = list(records)
        self.cache = FrameCache(cache) if isinstance(cache, str | Path) else cache
        self.decodes = 0

    def __len__(self) -> int:
        return len(self.records)

    def _selection(self) -> str:
        raise NotImplementedError

    def _decode(self, episode: Episode) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def arrays(self, index: int) -> dict[str, np.ndarray]:
        """The selected, resized uint8 arrays of sample `index`, in model layout (T, 3, H, W)."""
        record = self.records[index]

        def compute() -> dict[str, np.ndarray]:
            self.decodes += 1
            return self._decode(Episode.open(record.path))

        if self.cache is None:
            return compute()
        return self.cache.get_or_compute(record.path, self._selection(), compute)

    def labels(self) -> list[int]:
        """The target class index of every sample, in order (no episode is read)."""
        raise NotImplementedError

    def uncached(self) -> list[int]:
        """The samples the cache has no entry for (all of them without a cache)."""
        if self.cache is None:
            return list(range(len(self)))
        selection = self._selection()
        return [i for i, r in enumerate(self.records) if not self.cache.has(r.path, selection)]


_FILLING: _EpisodeDataset | None = None
"""The dataset a forked cache-filling worker decodes from (inherited, not pickled)."""


def _fill_one(index: int) -> bool:
    assert _FILLING is not None
    try:
        _FILLING.arrays(index)
    except Exception:  # left uncached: the training process decodes it and reports the error
        return False
    return True


def fill_cache(dataset: _EpisodeDataset, jobs: int) -> int:
    """Decode the samples the dataset's disk cache lacks into it, in `jobs` forked processes, so
    the first epoch only reads entries; returns how many were decoded. Frame decoding is one core's
    work per episode (0.3-0.4 s of PNG decoding on a 2-core EPYC), so this halves that wait on 2
    idle cores, where training's own first pass would decode them one after another. A sample that
    fails is left for the training process to decode and report. Nothing is done with fewer than 2
    jobs or 2 samples, without a cache, or where processes cannot be forked."""
    global _FILLING
    missing = dataset.uncached() if dataset.cache is not None else []
    _FILLING = dataset
    try:
        done = forked_map(_fill_one, missing, jobs)
    finally:
        _FILLING = None
    return sum(done) if done else 0


class GraspDataset(_EpisodeDataset):
    """Grasp episodes -> dict(pinch_visual, pinch_tactile, slide_visual, slide_tactile: uint8
    (8, 3, H, W); threshold: float32; outcome: int64 (0 slip, 1 safe, 2 damage);
    object_class: int64 index into `object_classes`, -1 for a class not in it).

    `inputs` is the model's input specification (which frames; a version 2 model also gets the
    no-contact frame as `reference`, (3, H, W) uint8). `touch_targets` (the concept recipe's
    training) adds each sequence's jitter partners (`<name>_partners`, the frame beside each
    selected one) and the contact head's targets (`<tactile name>_contact` and
    `<tactile name>_partners_contact`, (8, gh, gw) float32 per patch of `tactile_grid`)."""

    task: Task = "grasp"
    class_names: tuple[str, ...] = tuple(contract.OUTCOMES)
    label_key = "outcome"

    def __init__(
        self,
        records: Sequence[EpisodeRecord],
        *,
        object_classes: Sequence[str] = (),
        cache: FrameCache | str | Path | None = None,
        visual_size: tuple[int, int] = VISUAL_GEOMETRY.image_size,
        tactile_size: tuple[int, int] = TACTILE_GRASP_GEOMETRY.image_size,
        inputs: InputSpec = PAPER_INPUTS,
        touch_targets: bool = False,
        tactile_grid: tuple[int, int] = TACTILE_GRASP_GEOMETRY.grid,
    ) -> None:
        super().__init__(records, cache)
        self.object_classes = tuple(object_classes)
        self.visual_size = visual_size
        self.tactile_size = tactile_size
        self.inputs = inputs
        self.touch_targets = touch_targets
        self.tactile_grid = tactile_grid

    def _selection(self) -> str:
        if self.inputs == PAPER_INPUTS and not self.touch_targets:  # the key every older cache entry has
            return f"grasp:{list(PINCH_FRAME_INDICES)}:{list(SLIDE_FRAME_INDICES)}:{self.visual_size}:{self.tactile_size}"
        return (
            f"grasp:{self.inputs.to_json()}:{self.visual_size}:{self.tactile_size}:"
            f"touch_targets={self.touch_targets}:{self.tactile_grid}"
        )

    def _decode(self, episode: Episode) -> dict[str, np.ndarray]:
        inputs = read_grasp_inputs(
            episode,
            visual_size=self.visual_size,
            tactile_size=self.tactile_size,
            inputs=self.inputs,
            partners=self.touch_targets,
        )
        arrays = inputs.model_arrays()
        if self.touch_targets:
            if inputs.reference is None:
                raise DatasetError(
                    "contact targets need a model that reads the no-contact frame", path=episode.path
                )
            for name, sequence in inputs.sequences.items():
                if modality_of(name) != "tactile" or sequence.partners is None:
                    continue
                arrays[f"{name}_contact"] = contact_shares(
                    inputs.reference, sequence.frames, self.tactile_grid
                )
                arrays[f"{name}_partners_contact"] = contact_shares(
                    inputs.reference, sequence.partners, self.tactile_grid
                )
        return arrays

    def object_index(self, name: str) -> int:
        """Index of an object class in `object_classes`, -1 when absent."""
        return self.object_classes.index(name) if name in self.object_classes else -1

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        record = self.records[index]
        arrays = self.arrays(index)
        sample = {name: _as_tensor(value) for name, value in arrays.items()}
        assert record.outcome is not None and record.force_threshold is not None
        sample["threshold"] = torch.tensor(record.force_threshold, dtype=torch.float32)
        sample["outcome"] = torch.tensor(record.outcome, dtype=torch.int64)
        sample["object_class"] = torch.tensor(self.object_index(record.object_class), dtype=torch.int64)
        return sample

    def labels(self) -> list[int]:
        return [int(r.outcome or 0) for r in self.records]


class FruitDataset(GraspDataset):
    """Grasp episodes labelled by object class (the fruit classifier's task); the same
    samples as `GraspDataset`, with `object_classes` as the class names."""

    task: Task = "fruit"
    label_key = "object_class"

    def __init__(
        self,
        records: Sequence[EpisodeRecord],
        *,
        object_classes: Sequence[str],
        cache: FrameCache | str | Path | None = None,
        inputs: InputSpec = PAPER_INPUTS,
    ) -> None:
        super().__init__(records, object_classes=object_classes, cache=cache, inputs=inputs)
        self.class_names = self.object_classes

    def labels(self) -> list[int]:
        return [self.object_index(r.object_class) for r in self.records]


class SlipDataset(_EpisodeDataset):
    """Slip episodes -> dict(visual, tactile: uint8 (14, 3, 120, 160); slip: int64, 1 = slip)."""

    task: Task = "slip"
    class_names: tuple[str, ...] = ("no_slip", "slip")
    label_key = "slip"

    def __init__(
        self,
        records: Sequence[EpisodeRecord],
        *,
        cache: FrameCache | str | Path | None = None,
        window: int = SLIP_WINDOW,
        size: tuple[int, int] = SLIP_SIZE,
    ) -> None:
        super().__init__(records, cache)
        self.window = window
        self.size = size

    def _selection(self) -> str:
        return f"slip:{self.window}:{self.size}"

    def _decode(self, episode: Episode) -> dict[str, np.ndarray]:
        sequences = load_slip_sequences(episode, window=self.window, size=self.size)
        return {"visual": _model_layout(sequences.visual), "tactile": _model_layout(sequences.tactile)}

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        record = self.records[index]
        arrays = self.arrays(index)
        sample = {name: _as_tensor(arrays[name]) for name in SLIP_SEQUENCE_NAMES}
        sample["slip"] = torch.tensor(int(record.slip or 0), dtype=torch.int64)
        return sample

    def labels(self) -> list[int]:
        return [int(r.slip or 0) for r in self.records]


def object_classes_of(records: Sequence[EpisodeRecord]) -> tuple[str, ...]:
    """The sorted object classes present in records."""
    return tuple(sorted({r.object_class for r in records}))


def build_dataset(
    task: Task,
    records: Sequence[EpisodeRecord],
    *,
    object_classes: Sequence[str] = (),
    cache: FrameCache | str | Path | None = None,
    inputs: InputSpec = PAPER_INPUTS,
    touch_targets: bool = False,
) -> GraspDataset | SlipDataset:
    """The dataset class of a task over the given records (`inputs`, `touch_targets`: a grasp
    model's input specification and whether its training reads contact targets)."""
    if task == "grasp":
        return GraspDataset(
            records, object_classes=object_classes, cache=cache, inputs=inputs, touch_targets=touch_targets
        )
    if task == "fruit":
        return FruitDataset(records, object_classes=object_classes, cache=cache, inputs=inputs)
    if task == "slip":
        return SlipDataset(records, cache=cache)
    raise DatasetError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")


__all__ = [
    "TASKS",
    "DatasetError",
    "EpisodeRecord",
    "FruitDataset",
    "GraspDataset",
    "SlipDataset",
    "Task",
    "build_dataset",
    "fill_cache",
    "list_episodes",
    "object_classes_of",
    "task_records",
]
