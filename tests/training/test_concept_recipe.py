"""The concept recipe on simulated grasps: the contact head learns the frames' own contact masks,
the outcome head is fitted on the training grasps' concepts and saved with its checkpoint,
training stops early on its inner validation grasps, and replay decides with the network's rule."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from converters.pipeline import convert_sources
from vtlog.episode import find_episode_files
from vtlog.models.checkpoint import load_grasp_model, read_checkpoint_config
from vtlog.replay.engine import replay_episodes
from vtlog.replay.rules import parse_thresholds
from vtlog.sim import synthesize
from vtlog.training.cache import FrameCache
from vtlog.training.concepts import grasp_concepts
from vtlog.training.datasets import GraspDataset, list_episodes
from vtlog.training.splits import make_splits
from vtlog.training.train import TrainConfig, train

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("concept")
    synthesize("fruit", root / "src", episodes=24, classes=["apple", "plum"], seed=3, progress=False, jobs=2)
    assert convert_sources([root / "src"], root / "episodes", progress=False, jobs=2).ok
    return root / "episodes"


def _config(episodes: Path, run: Path, **options: object) -> TrainConfig:
    return TrainConfig(
        task="grasp", family="vivit", data_dir=episodes, run_dir=run, preset="tiny", split="ratio:3:1",
        batch_size=8, lr=float(options.pop("lr", 2e-3)), seed=0, cache_dir=episodes.parent / "cache",
        progress=False, register=False, threads=1, **options,  # type: ignore[arg-type]
    )  # fmt: skip


def test_the_contact_head_learns_and_the_outcome_head_is_fitted_on_the_concepts(
    episodes: Path, tmp_path: Path
) -> None:
    result = train(_config(episodes, tmp_path / "run", epochs=6, patience=6), echo=lambda _: None)
    split = result.splits[0]
    history = split.history
    # The concept losses (object class + contact) fall on the training grasps.
    assert history[-1].train_loss < 0.8 * history[0].train_loss, [m.train_loss for m in history]
    config = read_checkpoint_config(split.best)
    assert config.spec.head == "concept" and config.spec.inputs.version == 2
    fitted = config.training["concept_head"]
    assert fitted["fitted_epoch"] == split.best_epoch == config.training["epoch"]
    assert fitted["labels"] == config.training["train_episodes"]
    assert config.training["concept_recipe"]["weight_decay"] == 0.05
    # The head's standardisation is that of the training grasps' concepts under these weights.
    model, _ = load_grasp_model(split.best)
    records = list_episodes(episodes)
    train_part = make_splits(records, "ratio:3:1", 0)[0].train
    dataset = GraspDataset(train_part, object_classes=model.object_classes, cache=FrameCache(tmp_path / "c"),
                           inputs=model.spec.inputs)  # fmt: skip
    concepts, _, _ = grasp_concepts(model, dataset, torch.device("cpu"))
    head = model.head.concepts  # type: ignore[union-attr]
    torch.testing.assert_close(head.concept_mean, concepts.mean(0), rtol=1e-4, atol=1e-4)
    # Replay decides with the network's own rule, and keeps the tactile rule beside it.
    found = [f.path for f in find_episode_files([episodes])]
    replay = replay_episodes(found[:3], model=str(split.best), out_dir=None, thresholds=parse_thresholds("4:16:1"),
                             jobs=1, progress=False, precision="fp32")  # fmt: skip
    assert replay.rule == "interval"
    assert all({"interval", "tactile", "blend"} <= set(r.decisions) for r in replay.episodes)
    assert all(r.predicted_interval is not None for r in replay.episodes)


def test_training_stops_once_the_validation_concept_loss_stops_falling(
    episodes: Path, tmp_path: Path
) -> None:
    lines: list[str] = []
    # At learning rate 0 nothing changes after the first epoch: the second is no better, so patience 1 stops there.
    result = train(_config(episodes, tmp_path / "run", epochs=10, patience=1, lr=0.0), echo=lines.append)
    split = result.splits[0]
    assert split.stopped_early and len(split.history) == 2 and split.best_epoch == 1
    assert any("stopping after epoch 2" in line for line in lines), lines
    last = read_checkpoint_config(split.last).training
    assert last["concept_head"]["fitted_epoch"] == 2  # the final checkpoint is complete too
    # A resumed run of a stopped one trains nothing more.
    again = train(
        _config(episodes, tmp_path / "run", epochs=10, patience=1, lr=0.0, resume=True), echo=lines.append
    )
    assert len(again.splits[0].history) == 2


def test_the_validation_grasps_of_a_two_part_ratio_come_from_the_training_part(episodes: Path) -> None:
    (split,) = make_splits(list_episodes(episodes), "ratio:3:1", 0)
    assert not {r.path for r in split.val} & {r.path for r in split.test}
    assert not {r.path for r in split.val} & {r.path for r in split.train}
    assert len(split.test) == 6 and len(split.val) == 2 and len(split.train) == 16
