"""`vtlog plot thresholds`: counts of chosen thresholds per object class from a real replay run,
from report.json or decisions.csv, drawn as a readable PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from tests.episode_factory import write_test_episode
from vtlog.episode import contract, messages
from vtlog.episode.writer import EpisodeWriter
from vtlog.errors import VtlogError
from vtlog.models import build_grasp_model, checkpoint_config, save_checkpoint
from vtlog.replay.engine import replay_episodes
from vtlog.replay.report import write_report
from vtlog.replay.rules import DEFAULT_RULE, RULES
from vtlog.viz.threshold_histogram import load_chosen_thresholds
from vtlog_cli.main import cli

OBJECTS = ["apple", "lemon", "orange"]
CANDIDATES = np.arange(4.0, 13.0)
CLASS_OF_SEED = {0: "apple", 1: "apple", 2: "lemon", 3: "orange"}


@pytest.fixture(scope="module")
def replay_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A replay run of four episodes of three object classes through a tiny model."""
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=OBJECTS)
    root = tmp_path_factory.mktemp("plot")
    checkpoint = root / "ckpt"
    save_checkpoint(model, checkpoint_config(model), checkpoint)
    episodes = root / "episodes"
    episodes.mkdir()
    for seed, object_class in CLASS_OF_SEED.items():
        base = root / f"base{seed}.mcap"
        write_test_episode(base, frames_per_phase=30, seed=seed, with_depth=False)
        with EpisodeWriter(episodes / f"ep{seed}.mcap") as writer:
            writer.copy_from(base, exclude_topics=frozenset({contract.GRASP_LABEL}))
            label = messages.GraspLabel(
                outcome=2, force_threshold=8.0, object_class=object_class, status_code=1
            )
            writer.write(contract.GRASP_LABEL, label, capture_ns=contract.frame_time_ns(100))
    out = root / "out"
    result = replay_episodes(
        [episodes], model=str(checkpoint), out_dir=out, thresholds=CANDIDATES, progress=False
    )
    assert len(result.episodes) == 4, result.failures
    write_report(result, out)
    return out


def _expected(out: Path, rule: str) -> dict[str, list[float | None]]:
    import json

    run = json.loads((out / "report.json").read_text())["run"]
    by_class: dict[str, list[float | None]] = {}
    for entry in run["episodes"]:
        by_class.setdefault(entry["object_class"], []).append(entry["decisions"][rule])
    return by_class


def test_report_json_gives_the_chosen_thresholds_per_class(replay_out: Path) -> None:
    chosen = load_chosen_thresholds(replay_out)
    # The rule the run wrote: `auto` is the tactile rule for this model (no concept head).
    assert DEFAULT_RULE == "auto" and chosen.rule == "tactile" and chosen.model == "vivit"
    assert chosen.candidates == CANDIDATES.tolist()
    assert {k: sorted(v, key=str) for k, v in chosen.by_class.items()} == {
        k: sorted(v, key=str) for k, v in _expected(replay_out, "tactile").items()
    }
    assert sorted(chosen.by_class) == OBJECTS and len(chosen.by_class["apple"]) == 2
    counts, declined = chosen.counts("apple")
    assert sum(counts) + declined == 2


def test_csv_and_json_agree_for_every_rule(replay_out: Path, tmp_path: Path) -> None:
    csv_only = tmp_path / "decisions.csv"
    csv_only.write_bytes((replay_out / "decisions.csv").read_bytes())
    for rule in RULES:
        from_json = load_chosen_thresholds(replay_out, rule)
        from_csv = load_chosen_thresholds(csv_only, rule)
        assert from_csv.rule == rule
        for object_class in OBJECTS:
            assert sorted(from_csv.by_class[object_class], key=str) == sorted(
                from_json.by_class[object_class], key=str
            )


def test_counts_tally_each_candidate(tmp_path: Path) -> None:
    from vtlog.viz.threshold_histogram import ChosenThresholds

    chosen = ChosenThresholds(tmp_path, "paper", "", [4.0, 5.0, 6.0], {"apple": [5.0, 5.0, None, 6.0]})
    assert chosen.counts("apple") == ([0, 2, 1], 1)


def test_cli_writes_a_png(replay_out: Path, tmp_path: Path) -> None:
    png = tmp_path / "thresholds.png"
    outcome = CliRunner().invoke(
        cli, ["plot", "thresholds", str(replay_out), "-o", str(png), "--rule", "paper"]
    )
    assert outcome.exit_code == 0, outcome.output
    assert "rule paper" in outcome.output and "3 classes" in outcome.output
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape[1] > image.shape[0] > 300  # panels side by side, legible size


def test_a_folder_without_replay_output_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(VtlogError, match=r"has no report\.json or decisions\.csv"):
        load_chosen_thresholds(tmp_path)
    outcome = CliRunner().invoke(cli, ["plot", "thresholds", str(tmp_path)])
    assert outcome.exit_code == 1 and "vtlog replay" in outcome.output


def test_averaged_thresholds_count_for_their_nearest_candidate(tmp_path: Path) -> None:
    from vtlog.viz.threshold_histogram import ChosenThresholds

    # The paper rule averages candidates and the interval rule takes a weighted centre: 8.5 or
    # 7.48 are not candidates, yet each must land in a bar.
    chosen = ChosenThresholds(
        tmp_path, "interval", "", [7.0, 8.0, 9.0], {"kiwi": [7.48, 8.5, 8.49, None, 12.0]}
    )
    counts, declined = chosen.counts("kiwi")
    assert counts == [1, 2, 1]  # 7.48 -> 7; 8.5 (a tie, the lower) and 8.49 -> 8; 12 -> 9
    assert declined == 1
