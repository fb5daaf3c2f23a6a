"""Fixtures of the training tests: a private VTLOG_HOME and frame cache, small episode folders."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.episode_factory import write_test_episode


@pytest.fixture(autouse=True)
def private_vtlog_dirs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Never touch the user's registry or cache."""
    monkeypatch.setenv("VTLOG_HOME", str(tmp_path / "vtlog_home"))
    monkeypatch.setenv("VTLOG_CACHE", str(tmp_path / "frame_cache"))


@pytest.fixture
def grasp_folder(tmp_path: Path) -> Path:
    """Three factory grasp episodes (random pixels), no manifest."""
    root = tmp_path / "episodes"
    root.mkdir()
    for seed in range(3):
        write_test_episode(root / f"ep{seed}.mcap", seed=seed)
    return root
