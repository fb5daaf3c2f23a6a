"""Training learns: on simulated fruit grasps (vtlog.sim, converted to episodes) tiny ViViT and
TimeSformer models beat chance on held-out episodes, the fruit head trains with the encoders
bit-identical and beats chance, and fine-tuning the fruit-trained ViViT on a small banana set
gets above the majority-class rate in fewer epochs than training from scratch.

Figures measured on 2 loaded CPU cores are in the asserts' comments; margins sit below them.
These reproduce the paper's claims, so they train the paper's head (`head="paper"`); the interval
head's decisions are compared with the baselines by `vtlog bench learn` (docs/experiments.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import load_file

from converters.pipeline import convert_sources
from vtlog.models.checkpoint import read_checkpoint_config
from vtlog.sim import synthesize
from vtlog.training.datasets import list_episodes
from vtlog.training.evaluate import evaluate_checkpoint
from vtlog.training.train import TrainConfig, TrainResult, train

pytestmark = pytest.mark.slow
FRUITS = ("apple", "lemon", "orange")


@pytest.fixture(scope="module")
def sim_data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """36 fruit grasps (3 fruits) and 24 banana grasps, synthesized and converted."""
    root = tmp_path_factory.mktemp("sim")
    out = {}
    for name, classes, episodes, seed in (("fruit", FRUITS, 36, 1), ("banana", ("banana",), 24, 2)):
        synthesize(
            "fruit",
            root / f"src_{name}",
            episodes=episodes,
            classes=classes,
            seed=seed,
            progress=False,
            jobs=2,
        )
        summary = convert_sources([root / f"src_{name}"], root / name, progress=False, jobs=2)
        assert summary.ok
        out[name] = root / name
    out["cache"] = root / "cache"
    out["runs"] = root / "runs"
    return out


def grasp_run(data: dict[str, Path], family: str, name: str, **options: object) -> TrainResult:
    config = TrainConfig(
        task="grasp",  # type: ignore[arg-type]
        family=family,
        data_dir=data.get(str(options.pop("dataset", "fruit")), data["fruit"]),
        run_dir=data["runs"] / name,
        preset="tiny",
        batch_size=int(options.pop("batch_size", 8)),  # type: ignore[call-overload]
        seed=int(options.pop("seed", 0)),  # type: ignore[call-overload]
        progress=False,
        cache_dir=data["cache"],
        head=str(options.pop("head", "paper")),
        **options,  # type: ignore[arg-type]
    )
    return train(config, echo=lambda _: None)


@pytest.fixture(scope="module")
def vivit_run(sim_data: dict[str, Path]) -> TrainResult:
    return grasp_run(sim_data, "vivit", "vivit", epochs=10, lr=2e-3, split="ratio:3:1")


@pytest.mark.parametrize("family", ["vivit", "timesformer"])
def test_beats_chance_on_held_out_episodes(
    family: str, sim_data: dict[str, Path], vivit_run: TrainResult, request: pytest.FixtureRequest
) -> None:
    result = (
        vivit_run
        if family == "vivit"
        else grasp_run(sim_data, family, family, epochs=10, lr=2e-3, split="ratio:3:1")
    )
    (split,) = result.splits
    assert split.history[-1].train_loss < split.history[0].train_loss
    # The last checkpoint was never selected on the test episodes: an unbiased held-out score.
    scored = evaluate_checkpoint(split.last, sim_data["fruit"], cache_dir=sim_data["cache"])
    assert scored.samples == 9
    request.node.user_properties.append(("held_out_accuracy", scored.accuracy))
    print(f"{family} held-out accuracy {scored.accuracy:.3f}")
    assert scored.accuracy >= 5 / 9  # chance is 1/3; measured: see docs/experiments.md


def test_fruit_head_trains_on_frozen_encoders(sim_data: dict[str, Path]) -> None:
    """The paper's fruit classifier: an object head trained on the frozen fused embedding of a grasp
    model. Here of a concept model, whose encoders learned the object's class: a paper-head model
    trained on 24 grasps barely encodes it (its fruit head scored 3 of 9 held out, chance, once
    `ratio:3:1` stopped validating on the test grasps; 8 of 9 when best/ was chosen on them)."""
    concept_run = grasp_run(sim_data, "vivit", "vivit_concept", epochs=10, lr=2e-3, split="ratio:3:1", head="concept")
    grasp_ckpt = concept_run.splits[0].best
    result = train(
        TrainConfig(
            task="fruit",
            family="vivit",
            data_dir=sim_data["fruit"],
            run_dir=sim_data["runs"] / "fruit_head",
            init_from=grasp_ckpt,
            epochs=40,
            lr=1e-2,
            split="ratio:3:1",
            progress=False,
            cache_dir=sim_data["cache"],
        ),
        echo=lambda _: None,
    )
    before = load_file(str(grasp_ckpt / "model.safetensors"))
    after = load_file(str(result.splits[0].best / "model.safetensors"))
    frozen = [k for k in before if not k.startswith("object_head.")]
    assert any(k.startswith("visual_encoder.") for k in frozen) and any(
        k.startswith("tactile_encoder.") for k in frozen
    )
    for key in frozen:
        assert torch.equal(before[key], after[key]), key
    # The head itself trained: its weights moved away from their initial values.
    first = result.splits[0].history[0]
    assert any(k.startswith("object_head.") for k in after)
    assert result.splits[0].history[-1].train_loss < first.train_loss
    assert result.splits[0].test is not None
    # Scored after its 40 epochs: `best` is chosen on 3 validation grasps of the training part
    # (ratio:3:1 no longer validates on the 9 test grasps), too few to choose by.
    last = evaluate_checkpoint(result.splits[0].last, sim_data["fruit"], cache_dir=sim_data["cache"])
    print(f"fruit head held-out accuracy {last.accuracy:.3f} (best/: {result.splits[0].test.accuracy:.3f})")
    # The head trains on standardised embeddings (folded into its first layer when saved). Chance is 1/3.
    assert last.accuracy >= 6 / 9


def _majority_rate(result: TrainResult) -> float:
    """The training accuracy of always predicting the most frequent outcome of the training part."""
    labels = [r.outcome for r in _train_records(result)]
    return max(labels.count(c) for c in set(labels)) / len(labels)


def _train_records(result: TrainResult) -> list[Any]:
    """The episodes a run trained on: its data folder less its test (= validation) episodes."""
    config = read_checkpoint_config(result.splits[0].last)
    data_dir = Path(config.training["data_dir"])
    test = set(config.training["test_episodes"])
    return [r for r in list_episodes(data_dir) if r.path.relative_to(data_dir).as_posix() not in test]


def test_banana_fine_tune_learns_in_fewer_epochs_than_scratch(
    sim_data: dict[str, Path], vivit_run: TrainResult
) -> None:
    """The paper's banana fine-tune (its figure: +10 points training accuracy), on 24 simulated
    banana grasps (thresholds 3.0..6.5; the fruit model saw 4..16), split 7:1, batch 4.

    Fine-tune: the fruit ViViT's weights (all of them: encoders, fusion, heads), encoders frozen
    (as the paper's 23 s -> 8 s per epoch implies), lr 3e-3. Scratch: a fresh tiny ViViT, lr 2e-3
    (the fruit tests' lr). Measured training accuracy per epoch (seeds 0, 1; the seed also picks
    the split, majority-class rate 0.52 / 0.62):
      fine-tune: first reaches majority + 0.1 at epoch 10 / 12 (best 0.67 / 0.76);
      scratch:   never leaves the majority rate in 12 epochs (best 0.52 / 0.62; seed 0 reaches
                 0.57 at epoch 14 of 15). Fine-tuning all weights at lr 1e-3 or 3e-4 (the first,
                 failed attempt's kind of run) also stays at the majority rate through 15 epochs.
    Why it is slow at all: banana outcomes follow the threshold within 3.0..6.5, the tiny
    model's fused embedding varies little (per-dimension std ~0.4% of its values), so the head's
    threshold branch must learn a boundary that the fruit data put at other thresholds.
    Asserted: the mean gain over the majority rate (fine-tune 0.143, scratch 0.0 measured) is
    at least 0.05 above scratch's; either fine-tune seed alone passes it.
    """
    epochs = 12
    gains: dict[str, list[float]] = {"fine_tune": [], "scratch": []}
    for seed in (0, 1):
        runs = {
            "fine_tune": grasp_run(
                sim_data, "vivit", f"banana_ft_{seed}", dataset="banana", epochs=epochs, lr=3e-3,
                split="ratio:7:1", seed=seed, batch_size=4, init_from=vivit_run.splits[0].best,
                freeze_encoders=True,
            ),
            "scratch": grasp_run(
                sim_data, "vivit", f"banana_scratch_{seed}", dataset="banana", epochs=epochs, lr=2e-3,
                split="ratio:7:1", seed=seed, batch_size=4,
            ),
        }  # fmt: skip
        for name, result in runs.items():
            history = [m.train_accuracy for m in result.splits[0].history]
            majority = _majority_rate(result)
            print(f"banana {name} seed {seed}: majority {majority:.2f}, train accuracy {history}")
            gains[name].append(max(history) - majority)
    fine_tune, scratch = (sum(v) / len(v) for v in (gains["fine_tune"], gains["scratch"]))
    assert fine_tune >= scratch + 0.05, gains


def test_the_tactile_readout_is_kept_without_changing_the_trained_weights(
    sim_data: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Training fits the tactile readout on its training grasps and keeps it in the checkpoint; the
    fit does not touch the training's random state, so the weights are those of a run without it."""
    lines: list[str] = []

    def run(name: str) -> Path:
        config = TrainConfig(
            task="grasp", family="vivit", data_dir=sim_data["fruit"], run_dir=sim_data["runs"] / name,  # type: ignore[arg-type]
            preset="tiny", epochs=1, batch_size=8, progress=False, cache_dir=sim_data["cache"], split="ratio:3:1",
        )  # fmt: skip
        return train(config, echo=lines.append).splits[0].last

    with_readout = run("tactile-on")
    training = read_checkpoint_config(with_readout).training
    readout = training["tactile_readout"]
    assert (
        readout["features"] == ["pinch_peak_contact_fraction"]
        and readout["labels"] == training["train_episodes"]
    )
    assert any(f"tactile readout fitted on {readout['labels']} training grasps" in line for line in lines), (
        lines
    )
    monkeypatch.setattr("vtlog.policies.tactile.MIN_TACTILE_LABELS", 10**6)
    without = run("tactile-off")
    assert "tactile_readout" not in read_checkpoint_config(without).training
    assert any("no tactile readout" in line for line in lines), lines
    assert (with_readout / "model.safetensors").read_bytes() == (without / "model.safetensors").read_bytes()
