"""Fixtures of the analysis tests: factory episodes and tiny checkpoints whose attention and
outputs depend on their inputs (weights scaled up from the near-uniform default init)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.episode_factory import write_test_episode
from vtlog.models import build_grasp_model, checkpoint_config, save_checkpoint


@pytest.fixture(scope="session")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two factory grasp episodes with the paper's 30 frames per action."""
    folder = tmp_path_factory.mktemp("analysis_episodes")
    for seed in range(2):
        write_test_episode(folder / f"ep{seed}.mcap", frames_per_phase=30, seed=seed, with_depth=False)
    return folder


def _checkpoint(folder: Path, family: str, modality: str, scale: float) -> Path:
    torch.manual_seed(0)
    model = build_grasp_model(family, "tiny", modality)  # type: ignore[arg-type]
    with torch.no_grad():
        # The default init (std 0.02) gives near-uniform attention and outputs that barely
        # move with the input; scaled weights make both input-dependent, as in a trained model.
        for name, parameter in model.named_parameters():
            if "encoder" in name and parameter.ndim > 1:
                parameter.mul_(scale)
    path = folder / f"{family}_{modality}"
    save_checkpoint(model, checkpoint_config(model), path)
    return path


@pytest.fixture(scope="session")
def vivit_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "vivit", "visual_tactile", 10.0)


@pytest.fixture(scope="session")
def timesformer_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "timesformer", "visual_tactile", 10.0)


@pytest.fixture(scope="session")
def cnn_lstm_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "cnn_lstm", "tactile", 1.0)
