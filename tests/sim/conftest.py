"""Small simulated datasets shared by the simulator tests (written once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vtlog.sim import synthesize


@pytest.fixture(scope="session")
def fruit_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "fruit"
    synthesize("fruit", out, episodes=12, seed=0, jobs=2, progress=False)
    return out


@pytest.fixture(scope="session")
def slip_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "slip"
    synthesize("slip", out, episodes=6, seed=0, jobs=2, progress=False)
    return out


@pytest.fixture(scope="session")
def rosbag_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "rosbag"
    synthesize("rosbag", out, episodes=2, classes=["apple", "orange"], seed=0, jobs=1, progress=False)
    return out
