"""The auxiliary object-class loss: on by default for the interval head only, refused where it
cannot apply, and it trains the encoders (the object head's loss reaches them)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vtlog.models import build_grasp_model
from vtlog.models.slip_model import build_slip_model
from vtlog.training.errors import TrainingError
from vtlog.training.train import OBJECT_LOSS, TrainConfig, object_loss_weight, train

FRUITS = ["apple", "plum"]


def config(**options: object) -> TrainConfig:
    settings: dict[str, object] = {
        "task": "grasp",
        "family": "vivit",
        "data_dir": Path("d"),
        "run_dir": Path("r"),
    }
    return TrainConfig(**{**settings, **options})  # type: ignore[arg-type]


def test_the_default_weight_follows_the_head() -> None:
    interval = build_grasp_model("vivit", "tiny", object_classes=FRUITS, head="interval")
    paper = build_grasp_model("vivit", "tiny", object_classes=FRUITS, head="paper")
    assert object_loss_weight(config(), interval) == OBJECT_LOSS > 0
    assert object_loss_weight(config(), paper) == 0.0
    assert object_loss_weight(config(object_loss=0.5), paper) == 0.5
    assert (
        object_loss_weight(config(), build_grasp_model("vivit", "tiny", head="interval")) == 0.0
    )  # no classes
    slip = TrainConfig(task="slip", family="vivit", data_dir=Path("d"), run_dir=Path("r"))  # type: ignore[arg-type]
    assert object_loss_weight(slip, build_slip_model("vivit", "tiny")) == 0.0


def test_a_bad_weight_or_task_is_refused(tmp_path: Path) -> None:
    for bad in (config(object_loss=-1.0, run_dir=tmp_path / "a"),
                TrainConfig(task="slip", family="vivit", data_dir=tmp_path, run_dir=tmp_path / "b", object_loss=1.0)):  # type: ignore[arg-type]  # fmt: skip
        with pytest.raises(TrainingError, match="--object-loss"):
            train(bad, echo=lambda _: None)


def test_the_object_logits_carry_gradients_into_the_encoders() -> None:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", object_classes=FRUITS, head="interval")
    frames = [torch.rand(2, 8, 3, *size) * 255 for size in ((120, 160), (150, 200), (120, 160), (150, 200))]
    logits, objects = model(*frames, torch.tensor([5.0, 9.0]), with_object_logits=True)
    assert logits.shape == (2, 3) and objects.shape == (2, 2)
    torch.nn.functional.cross_entropy(objects, torch.tensor([0, 1])).backward()
    grads = [p.grad for name, p in model.named_parameters() if name.startswith("visual_encoder.")]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
