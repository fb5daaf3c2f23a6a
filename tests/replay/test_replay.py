"""`vtlog replay`: batched sweep = per-threshold calls, annotated copies that validate and open
in Rerun, inputs untouched, bad episodes skipped, mismatched checkpoints refused."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from tests.episode_factory import write_test_episode
from vtlog.episode import Episode, contract
from vtlog.episode.validate import validate_episode
from vtlog.inputs.model_inputs import inputs_for_model
from vtlog.models import InputGeometry, build_grasp_model, checkpoint_config, save_checkpoint
from vtlog.models.errors import CheckpointError
from vtlog.replay.engine import Replayer, ReplaySettings, calibration_inputs, replay_episodes
from vtlog.replay.rules import FRAME_RULES, decide
from vtlog_cli.main import cli

OBJECTS = ["apple", "lemon", "orange", "plum", "tomato"]
CANDIDATES = np.arange(4.0, 17.0)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=OBJECTS)
    path = tmp_path_factory.mktemp("ckpt") / "vivit_tiny"
    save_checkpoint(model, checkpoint_config(model), path)
    return path


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("episodes")
    for seed in range(3):
        write_test_episode(folder / f"ep{seed}.mcap", frames_per_phase=30, seed=seed, with_depth=False)
    return folder


def test_batched_sweep_equals_per_threshold_calls(checkpoint: Path, episodes: Path) -> None:
    replayer = Replayer(checkpoint, ReplaySettings(CANDIDATES))
    model = replayer.model
    episode_inputs = inputs_for_model(Episode.open(episodes / "ep0.mcap"), model.spec)
    batched, _, _ = replayer.sweep(episode_inputs)
    inputs = episode_inputs.tensors()
    with torch.inference_mode():
        single = np.stack([
            torch.softmax(model(inputs["pinch_visual"], inputs["pinch_tactile"], inputs["slide_visual"],
                                inputs["slide_tactile"], torch.tensor([t]))[0], -1).numpy()
            for t in CANDIDATES
        ])  # fmt: skip
    np.testing.assert_allclose(batched, single, atol=1e-5)
    for rule in FRAME_RULES:
        assert decide(rule, CANDIDATES, batched) == decide(rule, CANDIDATES, single)


def test_replay_writes_valid_annotated_copies_and_leaves_inputs_alone(
    checkpoint: Path, episodes: Path, tmp_path: Path
) -> None:
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in episodes.glob("*.mcap")}
    out = tmp_path / "out"
    result = replay_episodes(
        [episodes], model=str(checkpoint), out_dir=out, thresholds=CANDIDATES, progress=False
    )
    assert len(result.episodes) == 3 and not result.failures
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in episodes.glob("*.mcap")}
    assert before == after
    for replay in result.episodes:
        assert replay.output is not None
        report = validate_episode(replay.output)
        assert report.ok, report.problems
        copy, original = Episode.open(replay.output), Episode.open(replay.episode)
        [decision] = copy.decisions()
        assert list(decision.candidate_thresholds) == CANDIDATES.tolist()
        assert len(decision.scores) == 13
        assert decision.rule == "tactile" and decision.model == "vivit"  # the default rule
        assert decision.decided == (replay.decisions["tactile"] is not None)
        # This checkpoint has no tactile readout and no per-class table: the tactile rule takes the
        # blend rule's choice, which takes the interval rule's.
        assert replay.decisions["tactile"] == replay.decisions["blend"] == replay.decisions["interval"]
        assert replay.decision_reasons["tactile"].startswith("no tactile readout in this checkpoint")
        assert replay.decision_reasons["blend"].startswith("no object head or per-class table")
        assert decision.predicted_object_class in OBJECTS and len(decision.object_class_scores) == 5
        assert [f.data for f in copy.frames("gelsight")] == [f.data for f in original.frames("gelsight")]
        assert copy.message_count == original.message_count + 1


def test_replayed_copy_opens_in_rerun_with_the_decision(
    checkpoint: Path, episodes: Path, tmp_path: Path
) -> None:
    rerun_chunk = pytest.importorskip("rerun.chunk")
    result = replay_episodes(
        [episodes / "ep1.mcap"],
        model=str(checkpoint),
        out_dir=tmp_path,
        thresholds=CANDIDATES,
        progress=False,
    )
    entities = {}
    for chunk in rerun_chunk.McapReader(str(result.episodes[0].output)).stream().to_chunks():
        entities.setdefault(str(chunk.entity_path), set()).update(chunk.to_record_batch().schema.names)
    assert "vtlog.ReplayDecision:message" in entities[contract.REPLAY_DECISION]
    assert "EncodedImage:blob" in entities[contract.GELSIGHT_IMAGE]


def test_bad_episodes_are_skipped_and_reported(checkpoint: Path, episodes: Path, tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    write_test_episode(mixed / "good.mcap", frames_per_phase=30, with_depth=False)
    write_test_episode(mixed / "short.mcap", frames_per_phase=12, with_depth=False)
    (mixed / "broken.mcap").write_bytes((mixed / "good.mcap").read_bytes()[:5000])
    outcome = CliRunner().invoke(
        cli, ["replay", str(mixed), "--model", str(checkpoint), "-o", str(tmp_path / "o")]
    )
    assert outcome.exit_code == 1
    assert "replayed 1 episodes" in outcome.output
    assert "short.mcap" in outcome.output and "needs at least 22" in outcome.output
    assert "broken.mcap" in outcome.output and "truncated" in outcome.output
    short_lines = [line for line in outcome.output.splitlines() if "short.mcap" in line]
    assert short_lines and all(line.count("short.mcap") == 1 for line in short_lines), short_lines
    assert (tmp_path / "o" / "report.md").is_file()
    assert "Skipped episodes" in (tmp_path / "o" / "report.md").read_text()


def test_checkpoint_with_other_input_sizes_is_refused(episodes: Path, tmp_path: Path) -> None:
    model = build_grasp_model("vivit", "tiny", tactile=InputGeometry((160, 120), (16, 12)))
    path = tmp_path / "small_tactile"
    save_checkpoint(model, checkpoint_config(model), path)
    with pytest.raises(
        CheckpointError, match=r"gelsight frames are 200x150 but the checkpoint takes 160x120"
    ):
        replay_episodes(
            [episodes / "ep0.mcap"], model=str(path), out_dir=None, thresholds=CANDIDATES, progress=False
        )


def test_family_without_a_trained_checkpoint_says_how_to_get_one(
    episodes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("VTLOG_HOME", str(tmp_path / "home"))
    outcome = CliRunner().invoke(
        cli, ["replay", str(episodes), "--model", "timesformer", "-o", str(tmp_path / "o")]
    )
    assert outcome.exit_code == 1
    assert "no trained timesformer grasp checkpoint" in outcome.output and "vtlog train" in outcome.output
    assert "--checkpoint" in outcome.output


def test_replay_cli_report(checkpoint: Path, episodes: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    outcome = CliRunner().invoke(
        cli, ["replay", str(episodes), "--model", str(checkpoint), "-o", str(out), "--rule", "paper"]
    )
    assert outcome.exit_code == 0, outcome.output
    report = (out / "report.md").read_text()
    assert "| apple | 3 |" in report
    lines = (out / "decisions.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("episode_id,object_class")


def test_replay_says_which_precision_auto_chose_and_warns_about_emulated_bf16(
    checkpoint: Path, episodes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vtlog.models import precision

    def no_bf16(device: str = "cpu", **_: object) -> precision.Bf16Support:
        return precision.Bf16Support(device, False, "the test's CPU has no bf16 arithmetic")

    monkeypatch.setattr(precision.Bf16Support, "detect", staticmethod(no_bf16))
    monkeypatch.setattr(precision, "bf16_slowdown", lambda _device: 2.5)
    out = tmp_path / "auto"
    outcome = CliRunner().invoke(cli, ["replay", str(episodes), "--model", str(checkpoint), "-o", str(out)])
    assert outcome.exit_code == 0, outcome.output
    assert "precision: fp32 (asked: auto; the test's CPU has no bf16 arithmetic)" in outcome.output
    assert (
        "- precision: fp32 (asked: auto; the test's CPU has no bf16 arithmetic)"
        in (out / "report.md").read_text()
    )
    result = replay_episodes(
        [episodes], model=str(checkpoint), out_dir=None, thresholds=CANDIDATES, progress=False
    )
    assert (result.precision, result.precision_requested) == ("fp32", "auto")
    args = [
        "replay",
        str(episodes),
        "--model",
        str(checkpoint),
        "-o",
        str(tmp_path / "b"),
        "--precision",
        "bf16",
    ]
    outcome = CliRunner().invoke(cli, args)
    assert outcome.exit_code == 0, outcome.output
    assert "warning: --precision bf16: as asked, but the test's CPU has no bf16 arithmetic" in outcome.output
    assert "2.5x the fp32 time" in outcome.output


def test_bf16_replay_calibrates_on_the_first_loadable_episodes_whatever_the_jobs(
    checkpoint: Path, episodes: Path, tmp_path: Path
) -> None:
    def run(jobs: int) -> tuple[list[list[list[float]]], list[str]]:
        result = replay_episodes(
            [episodes], model=str(checkpoint), out_dir=None, thresholds=CANDIDATES,
            precision="bf16", jobs=jobs, progress=False,
        )  # fmt: skip
        ordered = sorted(result.episodes, key=lambda e: e.episode)
        return [e.probabilities for e in ordered], result.bf16_calibration

    one, calibrated_on = run(1)
    assert [Path(p).name for p in calibrated_on] == ["ep0.mcap", "ep1.mcap", "ep2.mcap"]
    # Every worker calibrates on the same (first) episodes, so the split does not change a bit.
    assert run(2) == (one, calibrated_on)
    outcome = CliRunner().invoke(
        cli,
        [
            "replay",
            str(episodes),
            "--model",
            str(checkpoint),
            "-o",
            str(tmp_path / "o"),
            "--precision",
            "bf16",
        ],
    )
    assert outcome.exit_code == 0, outcome.output
    assert "calibrated on `ep0.mcap`, `ep1.mcap`, `ep2.mcap`" in (tmp_path / "o" / "report.md").read_text()
    # Bad candidates are passed over; with none that loads, bf16 falls back to nearest rounding.
    bad = tmp_path / "bad"
    bad.mkdir()
    write_test_episode(bad / "short.mcap", frames_per_phase=12, with_depth=False)
    (bad / "broken.mcap").write_bytes((episodes / "ep0.mcap").read_bytes()[:5000])
    model = Replayer(checkpoint, ReplaySettings(CANDIDATES)).model
    assert calibration_inputs(model, [bad / "broken.mcap", bad / "short.mcap"]) == []
    picked = calibration_inputs(model, [bad / "broken.mcap", episodes / "ep1.mcap"])
    assert [path for path, _ in picked] == [episodes / "ep1.mcap"]


def test_a_model_family_replays_its_latest_grasp_checkpoint_even_after_a_slip_run(
    episodes: Path, tmp_path: Path
) -> None:
    from converters.pipeline import convert_sources
    from tests.converters.source_fixtures import make_li_dataset
    from vtlog.training.train import TrainConfig, train

    grasp = train(
        TrainConfig(task="grasp", family="vivit", data_dir=episodes, run_dir=tmp_path / "grasp", preset="tiny",
                    split="ratio:2:1", epochs=1, progress=False),
        echo=lambda _line: None,
    )  # fmt: skip
    slip_data = tmp_path / "slip_episodes"
    assert convert_sources([make_li_dataset(tmp_path / "li")], slip_data, jobs=1, progress=False).ok
    train(
        TrainConfig(task="slip", family="vivit", data_dir=slip_data, run_dir=tmp_path / "slip", preset="tiny",
                    split="ratio:2:1", epochs=1, progress=False),
        echo=lambda _line: None,
    )  # fmt: skip
    outcome = CliRunner().invoke(
        cli, ["replay", str(episodes), "--model", "vivit", "-o", str(tmp_path / "out")]
    )
    assert outcome.exit_code == 0, outcome.output
    assert str(grasp.splits[0].best.resolve()) in outcome.output


def test_a_copy_is_compressed_as_its_source_was(checkpoint: Path, episodes: Path, tmp_path: Path) -> None:
    """A ROS bag's raw images are converted into zstd chunks; the replayed copy keeps them so
    (uncompressed, a bag's copy was 3x its episode); PNG episodes stay uncompressed."""
    from vtlog.episode import EpisodeWriter

    zstd_folder = tmp_path / "zstd"
    zstd_folder.mkdir()
    with EpisodeWriter(zstd_folder / "ep0.mcap", compression="zstd") as writer:
        writer.copy_from(episodes / "ep0.mcap")
    result = replay_episodes(
        [zstd_folder / "ep0.mcap", episodes / "ep1.mcap"], model=str(checkpoint), out_dir=tmp_path / "out",
        thresholds=CANDIDATES, progress=False,
    )  # fmt: skip
    compression = {
        Path(r.episode).name: Episode.open(str(r.output)).chunk_compression for r in result.episodes
    }
    assert compression == {"ep0.mcap": "zstd", "ep1.mcap": "none"}
    assert Episode.open(zstd_folder / "ep0.mcap").chunk_compression == "zstd"


def test_copies_limits_the_annotated_copies_and_not_the_decisions(
    checkpoint: Path, episodes: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    everything = replay_episodes([episodes], model=str(checkpoint), out_dir=tmp_path / "all", thresholds=CANDIDATES,
                                 progress=False)  # fmt: skip
    some = replay_episodes([episodes], model=str(checkpoint), out_dir=out, thresholds=CANDIDATES, progress=False,
                           copies=[episodes / "ep1.mcap"])  # fmt: skip
    assert [r.probabilities for r in some.episodes] == [r.probabilities for r in everything.episodes]
    assert [Path(r.output).name for r in some.episodes if r.output] == ["ep1.mcap"]
    assert sorted(p.name for p in (out / "episodes").rglob("*.mcap")) == ["ep1.mcap"]
