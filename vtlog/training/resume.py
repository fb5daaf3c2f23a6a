"""What a training run needs to continue after a crash exactly as if it had not stopped: saved
with every `last` checkpoint (in the same folder, replaced as a whole), read by `train --resume`.

The state holds the optimizer's moments, the data-order generator, the best validation accuracy
so far, the metrics history and, for the fruit task, the object head as it trains (the saved
checkpoint has the embedding standardisation folded into it).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load, save
from torch import Tensor

from vtlog.models.checkpoint import read_checkpoint_config
from vtlog.training.errors import TrainingError

STATE_NAME = "training_state.safetensors"
STATE_FORMAT = "vtlog-training-state"
# The facts a resumed run must share with the one it continues.
RESUME_KEYS = (
    "task",
    "split",
    "split_name",
    "split_index",
    "seed",
    "data_dir",
    "lr",
    "batch_size",
    "init_from",
    "data_parallel_workers",  # another worker count trains on other batches
)


@dataclass
class TrainingState:
    """Where a split's training stood after its last complete epoch."""

    epoch: int
    best_epoch: int
    best_val_accuracy: float
    history: list[dict[str, Any]]
    optimizer: dict[str, Any]
    generator: Tensor
    head: dict[str, Tensor]
    best_score: float | None = None
    """What chose `best` where it is not the validation accuracy (the concept recipe: minus its
    validation concept loss)."""
    stopped: bool = False
    """Training stopped early after this epoch (no better validation for the patience)."""
    augmentation: Tensor | None = None
    """The concept recipe's augmentation generator (vtlog.training.concepts), where it has one."""

    def to_bytes(self) -> bytes:
        tensors: dict[str, Tensor] = {"generator": self.generator.clone()}
        if self.augmentation is not None:
            tensors["augmentation"] = self.augmentation.clone()
        groups = self.optimizer["param_groups"]
        for index, values in self.optimizer["state"].items():
            for name, value in values.items():
                tensors[f"optimizer.{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
        for name, value in self.head.items():
            tensors[f"head.{name}"] = value.detach().cpu().contiguous()
        facts = {
            "format": STATE_FORMAT,
            "epoch": self.epoch,
            "best_epoch": self.best_epoch,
            "best_val_accuracy": self.best_val_accuracy,
            "history": self.history,
            "param_groups": groups,
        }
        if self.best_score is not None:
            facts["best_score"] = self.best_score
        if self.stopped:
            facts["stopped"] = True
        return save(tensors, metadata={"vtlog": json.dumps(facts, sort_keys=True)})

    @classmethod
    def from_bytes(cls, data: bytes) -> TrainingState:
        """Parse a saved state; ValueError/KeyError when it is not one."""
        # safetensors' load does not give the metadata: read the header's JSON directly.
        header = json.loads(data[8 : 8 + int.from_bytes(data[:8], "little")])
        facts = json.loads(header["__metadata__"]["vtlog"])
        if facts.get("format") != STATE_FORMAT:
            raise ValueError(f"format is {facts.get('format')!r}, not {STATE_FORMAT!r}")
        tensors = load(data)
        state: dict[int, dict[str, Tensor]] = {}
        head: dict[str, Tensor] = {}
        for key, value in tensors.items():
            kind, _, rest = key.partition(".")
            if kind == "optimizer":
                index, _, name = rest.partition(".")
                state.setdefault(int(index), {})[name] = value
            elif kind == "head":
                head[rest] = value
        return cls(
            epoch=int(facts["epoch"]),
            best_epoch=int(facts["best_epoch"]),
            best_val_accuracy=float(facts["best_val_accuracy"]),
            history=list(facts["history"]),
            optimizer={"state": state, "param_groups": facts["param_groups"]},
            generator=tensors["generator"],
            head=head,
            best_score=None if facts.get("best_score") is None else float(facts["best_score"]),
            augmentation=tensors.get("augmentation"),
            stopped=bool(facts.get("stopped", False)),
        )


def read_resume_point(
    last: Path, training_info: dict[str, Any]
) -> tuple[TrainingState, dict[str, Any]] | None:
    """The state to continue a split from, and its last checkpoint's training facts; None when
    the split has no complete `last` checkpoint yet (it starts afresh). A checkpoint of another
    run (other task, split, seed, data...) is refused, naming what differs."""
    if not (last / STATE_NAME).is_file():
        return None
    saved = read_checkpoint_config(last).training
    differs = [
        f"{key} {saved.get(key)!r} (now {training_info.get(key)!r})"
        for key in RESUME_KEYS
        if saved.get(key) != training_info.get(key)
    ]
    if differs:
        raise TrainingError(
            f"--resume: {last} belongs to another run ({'; '.join(differs)}); "
            "resume with the same options, or pass --force to train afresh",
            path=last,
        )
    try:
        state = TrainingState.from_bytes((last / STATE_NAME).read_bytes())
    except (OSError, ValueError, KeyError) as err:
        raise TrainingError(
            f"--resume: the training state is unreadable ({err}); pass --force", path=last
        ) from err
    if state.epoch != saved.get("epoch"):
        raise TrainingError(
            "--resume: the training state and the checkpoint disagree; pass --force", path=last
        )
    return state, saved


def history_rows(metrics: list[Any]) -> list[dict[str, Any]]:
    """EpochMetrics as the JSON rows the state keeps."""
    return [asdict(m) for m in metrics]


__all__ = ["STATE_NAME", "TrainingState", "history_rows", "read_resume_point"]
