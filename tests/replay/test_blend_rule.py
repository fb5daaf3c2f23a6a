"""The blend rule: the model's p(safe) averaged with the per-class table's, the table read through
the object head's class probabilities from the frames (never the recorded class)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.episode_factory import write_test_episode
from vtlog.models import build_grasp_model
from vtlog.models.checkpoint import checkpoint_config, save_checkpoint
from vtlog.policies.baselines import LabelledGrasp, learn_baselines
from vtlog.replay.engine import Replayer, ReplaySettings
from vtlog.replay.rules import SAFE, blended_rule

CANDIDATES = np.arange(4.0, 17.0)
OBJECTS = ["apple", "lemon", "orange", "plum", "tomato"]


def _labels() -> list[LabelledGrasp]:
    """Plums safe from 5 to 7, apples from 10 to 13 (lemons too few for a row of their own)."""
    plums = [LabelledGrasp("plum", t, 0 if t < 5 else 2 if t > 7 else 1) for t in np.arange(4, 12, 0.5)]
    apples = [LabelledGrasp("apple", t, 0 if t < 10 else 2 if t > 13 else 1) for t in np.arange(4, 17, 0.5)]
    return plums + apples + [LabelledGrasp("lemon", 8.0, 1)]


def test_the_table_is_read_through_the_class_probabilities() -> None:
    baselines = learn_baselines(_labels(), CANDIDATES)
    plum = baselines.safe_probability_given({"plum": 1.0, "apple": 0.0}, CANDIDATES)
    np.testing.assert_allclose(plum, baselines.class_fits["plum"].safe_probability(CANDIDATES))
    half = baselines.safe_probability_given({"plum": 0.25, "apple": 0.25}, CANDIDATES)  # normalised
    expected = (plum + baselines.class_fits["apple"].safe_probability(CANDIDATES)) / 2
    np.testing.assert_allclose(half, expected)
    lemon = baselines.safe_probability_given({"lemon": 1.0}, CANDIDATES)  # no row: the fixed fit
    np.testing.assert_allclose(lemon, baselines.fixed_fit.safe_probability(CANDIDATES))
    assert 5 <= baselines.per_class["plum"] <= 7 and 10 <= baselines.per_class["apple"] <= 13


def test_blend_takes_the_peak_of_the_mean_and_declines_below_the_margin() -> None:
    model = np.array([0.1, 0.9, 0.8, 0.2])
    table = np.array([0.2, 0.1, 0.9, 0.3])
    decision = blended_rule(np.array([4.0, 5.0, 6.0, 7.0]), model, table, table_note="read as plum 0.97")
    assert decision.threshold == 6.0 and decision.rule == "blend"  # mean 0.85 beats 0.5 at 5
    assert "model 0.80, table 0.90; read as plum 0.97" in decision.reason
    declined = blended_rule(np.array([4.0, 5.0]), np.array([0.05, 0.1]), np.array([0.05, 0.0]), margin=0.1)
    assert declined.threshold is None and "< margin 0.1" in declined.reason


@pytest.fixture(scope="module")
def checkpoint_with_table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=OBJECTS)
    path = tmp_path_factory.mktemp("ckpt") / "vivit_tiny"
    training = {"baselines": learn_baselines(_labels(), CANDIDATES).to_json()}
    save_checkpoint(model, checkpoint_config(model, training), path)
    return path


def test_replay_blends_the_model_with_the_table_of_the_class_it_reads(
    checkpoint_with_table: Path, tmp_path: Path
) -> None:
    write_test_episode(tmp_path / "ep.mcap", frames_per_phase=30, seed=1, with_depth=False)
    replayer = Replayer(checkpoint_with_table, ReplaySettings(CANDIDATES))
    replay = replayer.replay(tmp_path / "ep.mcap", None)
    assert replayer.baselines is not None
    scores = dict(zip(OBJECTS, replay.object_class_scores, strict=True))
    table = replayer.baselines.safe_probability_given(scores, CANDIDATES)
    named = replay.predicted_object_class
    assert named is not None
    note = f"read as {named} {scores[named]:.2f}"
    expected = blended_rule(CANDIDATES, np.asarray(replay.probabilities)[:, SAFE], table, table_note=note)
    assert (replay.decisions["blend"], replay.decision_reasons["blend"]) == (
        expected.threshold,
        expected.reason,
    )
