"""The tactile rule: the candidate where the checkpoint's tactile readout (the interval as a
function of the pinch's largest GelSight contact patch) peaks; the blend rule's choice where the
checkpoint or the episode lacks what it needs, with the reason saying so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.episode_factory import write_test_episode
from tests.replay.test_blend_rule import CANDIDATES, OBJECTS, _labels
from vtlog.episode.reader import Episode
from vtlog.models import build_grasp_model
from vtlog.models.checkpoint import checkpoint_config, save_checkpoint
from vtlog.policies.baselines import learn_baselines
from vtlog.policies.scoring import GraspChoice, score_policy
from vtlog.policies.tactile import fit_tactile_readout, tactile_features
from vtlog.replay.engine import Replayer, ReplayResult, ReplaySettings
from vtlog.replay.report import SafeInterval, policy_scores
from vtlog.replay.rules import tactile_rule


def test_the_rule_takes_the_readout_peak_and_declines_below_the_margin() -> None:
    decision = tactile_rule(np.array([4.0, 5.0, 6.0]), np.array([0.2, 0.7, 0.6]), feature_note="pinch 3.1 px")
    assert decision.threshold == 5.0 and decision.rule == "tactile"
    assert decision.reason == "highest tactile readout p(safe) 0.70 (pinch 3.1 px)"
    declined = tactile_rule(np.array([4.0, 5.0]), np.array([0.05, 0.08]), margin=0.1)
    assert declined.threshold is None and "< margin 0.1 at 5" in declined.reason


def _checkpoint(root: Path, *, with_readout: bool) -> Path:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=OBJECTS)
    training = {"baselines": learn_baselines(_labels(), CANDIDATES).to_json()}
    if with_readout:
        patch = np.linspace(0.0, 1.0, 12)  # a larger patch, a firmer grip: safe from 4 + 6p to 7 + 6p
        thresholds = np.tile([4.0, 7.0, 10.0, 13.0], 3)
        outcomes = [
            0 if t < 4 + 6 * p else 2 if t > 7 + 6 * p else 1 for p, t in zip(patch, thresholds, strict=True)
        ]
        readout = fit_tactile_readout([[p] for p in patch], list(thresholds), outcomes)
        assert readout is not None
        training["tactile_readout"] = readout.to_json()
    path = root / ("with" if with_readout else "without")
    save_checkpoint(model, checkpoint_config(model, training), path)
    return path


@pytest.fixture(scope="module")
def episode(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("episode") / "ep.mcap"
    write_test_episode(path, frames_per_phase=30, seed=1, with_depth=False)
    return path


def test_replay_decides_on_the_readout_of_the_episodes_pinch(episode: Path, tmp_path: Path) -> None:
    replayer = Replayer(_checkpoint(tmp_path, with_readout=True), ReplaySettings(CANDIDATES, rule="tactile"))
    replay = replayer.replay(episode, None)
    assert replay.tactile_features == tactile_features(Episode.open(episode))
    assert replay.tactile_features is not None
    patch = replay.tactile_features[0]
    assert replayer.tactile_readout is not None and replay.tactile_safe is not None
    safe = replayer.tactile_readout.safe_probability(replay.tactile_features, CANDIDATES)
    np.testing.assert_allclose(replay.tactile_safe, safe)
    expected = tactile_rule(CANDIDATES, safe, feature_note=f"pinch peak contact fraction {patch:.4g}")
    assert (replay.decisions["tactile"], replay.decision_reasons["tactile"]) == (
        expected.threshold,
        expected.reason,
    )
    chosen = replay.decisions["tactile"]
    assert chosen is not None and 3.0 + 6 * patch <= chosen <= 8.0 + 6 * patch


def test_without_a_readout_the_rule_takes_the_blend_rules_choice(episode: Path, tmp_path: Path) -> None:
    replay = Replayer(_checkpoint(tmp_path, with_readout=False), ReplaySettings(CANDIDATES)).replay(
        episode, None
    )
    assert replay.decisions["tactile"] == replay.decisions["blend"] and replay.tactile_safe is None
    assert replay.decision_reasons["tactile"].startswith(
        "no tactile readout in this checkpoint: the blend rule's"
    )


def test_the_rules_calibration_is_scored_on_the_readouts_p_safe(episode: Path, tmp_path: Path) -> None:
    """ECE of the tactile rule comes from the readout's p(safe), not the model's."""
    replayer = Replayer(_checkpoint(tmp_path, with_readout=True), ReplaySettings(CANDIDATES))
    replay = replayer.replay(episode, None)
    assert replay.tactile_safe is not None
    result = ReplayResult(
        checkpoint="ckpt", model="vivit", rule="tactile", thresholds=[float(t) for t in CANDIDATES],
        episodes=[replay], failures=[], wall_s=1.0, precision="fp32", device="cpu",
        baselines=replayer.config.training["baselines"], object_classes=list(OBJECTS),
    )  # fmt: skip
    truth = SafeInterval(6.0, 9.0)
    scores = policy_scores(result, [replay], {replay.episode: truth})
    chosen = replay.decisions["tactile"]
    on_readout = score_policy([GraspChoice(chosen, 6.0, 9.0, replay.tactile_safe)], list(CANDIDATES)).ece
    model_safe = [row[1] for row in replay.probabilities]
    on_model = score_policy([GraspChoice(chosen, 6.0, 9.0, model_safe)], list(CANDIDATES)).ece
    assert scores["tactile"].ece == on_readout and on_readout != on_model


def test_the_margin_option_reaches_the_tactile_rule(episode: Path, tmp_path: Path) -> None:
    settings = ReplaySettings(CANDIDATES, margin=0.999)  # no readout is that sure here
    replay = Replayer(_checkpoint(tmp_path, with_readout=True), settings).replay(episode, None)
    assert replay.decisions["tactile"] is None and "< margin 0.999" in replay.decision_reasons["tactile"]
