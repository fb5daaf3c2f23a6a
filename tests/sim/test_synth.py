"""synthesize / `vtlog synth`: determinism across --jobs, refusal to overwrite, atomic output."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from click.testing import CliRunner

from vtlog.errors import OverwriteError
from vtlog.sim import SimulatorError, synthesize
from vtlog_cli.main import cli


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("kind", ["fruit", "slip", "rosbag"])
def test_same_seed_same_bytes_whatever_jobs(kind: str, tmp_path: Path) -> None:
    episodes = 2
    synthesize(
        kind, tmp_path / "a", episodes=episodes, seed=5, jobs=1, progress=False, classes=["apple", "can"]
    )
    synthesize(
        kind, tmp_path / "b", episodes=episodes, seed=5, jobs=2, progress=False, classes=["apple", "can"]
    )
    a, b = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert a == b and len(a) > 3


def test_another_seed_gives_other_data(tmp_path: Path) -> None:
    synthesize("slip", tmp_path / "a", episodes=2, seed=1, progress=False)
    synthesize("slip", tmp_path / "b", episodes=2, seed=2, progress=False)
    assert _digest(tmp_path / "a") != _digest(tmp_path / "b")


def test_refuses_a_non_empty_folder_unless_forced(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OverwriteError, match="not empty"):
        synthesize("slip", out, episodes=1, progress=False)
    assert (out / "keep.txt").read_text() == "mine"
    synthesize("slip", out, episodes=1, progress=False, force=True)
    assert not (out / "keep.txt").exists()
    assert (out / "vtlog_truth.json").is_file()
    # No temporary folders left beside the output.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_failure_leaves_nothing_behind(tmp_path: Path) -> None:
    with pytest.raises(SimulatorError, match="unknown object class"):
        synthesize("fruit", tmp_path / "out", episodes=1, classes=["durian"], progress=False)
    assert list(tmp_path.iterdir()) == []


def test_cli_synth(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "cli"
    result = runner.invoke(
        cli, ["synth", "--kind", "slip", "-o", str(out), "--episodes", "2", "--classes", "cup,box"]
    )
    assert result.exit_code == 0, result.output
    assert "wrote 2 slip episodes" in result.output
    again = runner.invoke(cli, ["synth", "--kind", "slip", "-o", str(out), "--episodes", "2"])
    assert again.exit_code != 0
    assert "not empty" in again.output
    bad = runner.invoke(cli, ["synth", "--kind", "slip", "-o", str(tmp_path / "x"), "--classes", "durian"])
    assert bad.exit_code != 0 and "unknown object class" in bad.output


def test_cli_synth_camera_reduction(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "small"
    result = runner.invoke(
        cli, ["synth", "--kind", "fruit", "-o", str(out), "--episodes", "1", "--camera-reduction", "2"]
    )
    assert result.exit_code == 0, result.output
    frame = next(out.rglob("RealSense/frame_0000.png"))
    assert frame.read_bytes()[16:24] == (320).to_bytes(4, "big") + (240).to_bytes(
        4, "big"
    )  # the PNG header's size
    refused = runner.invoke(
        cli, ["synth", "--kind", "slip", "-o", str(tmp_path / "s"), "--camera-reduction", "2"]
    )
    assert (
        refused.exit_code != 0 and "only the fruit layout can write smaller camera frames" in refused.output
    )
    assert not (tmp_path / "s").exists()
