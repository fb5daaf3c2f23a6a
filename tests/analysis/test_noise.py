"""`vtlog noise`: the paper's protocol, seeded, unclipped unless asked, growing with sigma, files written."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from vtlog.analysis.noise import add_gaussian_noise, noise_topic, run_noise_analysis
from vtlog.episode import Episode
from vtlog.episode.validate import validate_episode
from vtlog.errors import VtlogError
from vtlog_cli.main import cli

THRESHOLDS = np.array([4.0, 8.0, 12.0])


def test_noise_is_clipped_to_pixel_range_only_when_asked_and_zero_sigma_is_identity() -> None:
    frames = np.array([[0, 5, 128, 250, 255]] * 400, dtype=np.uint8)
    noisy = add_gaussian_noise(frames, 100.0, np.random.default_rng(0), clip=True)
    assert noisy.dtype == np.float32 and noisy.min() == 0.0 and noisy.max() == 255.0
    assert np.all((noisy >= 0) & (noisy <= 255))
    assert np.mean(noisy[:, 2] != 128) > 0  # the mid value is perturbed, not just clipped
    np.testing.assert_array_equal(add_gaussian_noise(frames, 0.0, np.random.default_rng(0)), frames)
    # Unclipped (the default), the noise keeps its zero mean on a dark pixel; clipped, it brightens it.
    dark = np.zeros((20000,), np.uint8)
    assert abs(float(add_gaussian_noise(dark, 50.0, np.random.default_rng(1)).mean())) < 1.5
    assert float(add_gaussian_noise(dark, 50.0, np.random.default_rng(1), clip=True).mean()) > 15.0


@pytest.fixture(scope="module")
def noise_run(episodes: Path, vivit_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("noise")
    run_noise_analysis(
        [episodes], checkpoint=vivit_checkpoint, out_dir=out, modalities=("visual", "tactile"),
        sigmas=(0.0, 20.0, 50.0, 100.0), thresholds=THRESHOLDS, repeats=2, seed=7, frames_mcap=True,
        progress=False,
    )  # fmt: skip
    return out


def test_difference_is_zero_at_sigma_zero_and_grows_with_sigma(noise_run: Path) -> None:
    document = json.loads((noise_run / "noise.json").read_text())
    rows = [r for r in document["rows"] if r["object_class"] == "all"]
    for modality in ("visual", "tactile"):
        by_sigma = {s: np.mean([r["difference"] for r in rows if r["modality"] == modality and r["sigma"] == s])
                    for s in (0.0, 20.0, 50.0, 100.0)}  # fmt: skip
        assert by_sigma[0.0] < 1e-5
        assert 1e-4 < by_sigma[20.0] < by_sigma[50.0] < by_sigma[100.0], by_sigma
    shares = [r["share"] for r in rows if r["sigma"] == 100.0]
    assert all(s > 0 for s in shares)


def test_csv_json_png_and_per_class_rows(noise_run: Path) -> None:
    with (noise_run / "noise.csv").open() as handle:
        table = list(csv.DictReader(handle))
    # 2 modalities x 4 sigmas x 3 thresholds x (apple + all)
    assert len(table) == 2 * 4 * 3 * 2
    assert {r["object_class"] for r in table} == {"apple", "all"}
    assert (noise_run / "noise.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    document = json.loads((noise_run / "noise.json").read_text())
    assert document["seed"] == 7 and document["repeats"] == 2 and len(document["episodes"]) == 2


def test_frames_mcap_holds_noisy_frames_and_validates(noise_run: Path) -> None:
    [copy] = (noise_run / "frames").rglob("*.mcap")
    report = validate_episode(copy)
    assert report.ok, report.problems
    episode = Episode.open(copy)
    topic = noise_topic(100.0, "tactile")
    assert topic == "/analysis/noise/sigma_100/gelsight/image"
    frames = [m.message for m in episode.messages(topic)]
    assert len(frames) == 16 and {f.frame_id for f in frames} == {"gelsight"}
    assert episode.has(noise_topic(20.0, "visual"))


def test_same_seed_same_numbers_other_seed_other_numbers(
    episodes: Path, vivit_checkpoint: Path, tmp_path: Path
) -> None:
    def run(seed: int, out: str) -> list[float]:
        result = run_noise_analysis(
            [episodes / "ep0.mcap"], checkpoint=vivit_checkpoint, out_dir=tmp_path / out,
            modalities=("tactile",), sigmas=(50.0,), thresholds=THRESHOLDS, repeats=2, seed=seed,
            progress=False,
        )  # fmt: skip
        return [r.difference for r in result.rows]

    first = run(3, "a")
    assert run(3, "b") == first
    assert run(4, "c") != first


def test_cli_runs_and_refuses_a_modality_the_model_lacks(
    episodes: Path, cnn_lstm_checkpoint: Path, tmp_path: Path
) -> None:
    args = ["noise", str(episodes / "ep0.mcap"), "--checkpoint", str(cnn_lstm_checkpoint), "--sigma", "0,20",
            "--thresholds", "4,8", "--repeats", "1", "-o", str(tmp_path / "out")]  # fmt: skip
    result = CliRunner().invoke(cli, [*args, "--modality", "tactile"])
    assert result.exit_code == 0, result.output
    assert "tactile  sigma     20" in result.output and (tmp_path / "out" / "noise.csv").exists()
    refused = CliRunner().invoke(cli, [*args, "--modality", "visual", "--force"])
    assert refused.exit_code == 1 and "reads no visual frames" in refused.output
    again = CliRunner().invoke(cli, [*args, "--modality", "tactile"])
    assert again.exit_code == 1 and "--force" in again.output
    with pytest.raises(VtlogError, match="sigma"):
        from vtlog.analysis.noise import parse_sigmas

        parse_sigmas("20,-1")


def test_auto_precision_follows_the_cpu_and_is_written_down(
    episodes: Path, vivit_checkpoint: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vtlog.analysis import attention
    from vtlog.models import precision

    def run(native: bool, name: str) -> tuple[np.ndarray, str, str]:
        reason = "the test's CPU has bf16 units" if native else "the test's CPU has no bf16 units"
        detect = staticmethod(lambda device="cpu", **_: precision.Bf16Support(device, native, reason))
        monkeypatch.setattr(precision.Bf16Support, "detect", detect)
        result = run_noise_analysis(
            [episodes], checkpoint=vivit_checkpoint, out_dir=tmp_path / name, modalities=("tactile",),
            sigmas=(20.0,), thresholds=THRESHOLDS, repeats=1, seed=7, progress=False,
        )  # fmt: skip
        document = json.loads((tmp_path / name / "noise.json").read_text())
        return (
            np.array([r.difference for r in result.rows]),
            document["precision"],
            document["precision_reason"],
        )

    fp32, chosen, reason = run(False, "fp32")
    assert (chosen, reason) == ("fp32", "asked: auto; the test's CPU has no bf16 units")
    bf16, chosen, reason = run(True, "bf16")
    assert (chosen, reason) == ("bf16", "asked: auto; the test's CPU has bf16 units")
    assert not np.array_equal(fp32, bf16)  # really ran under bf16 autocast
    np.testing.assert_allclose(fp32, bf16, rtol=0.5, atol=0.05)
    rolled = attention.run_attention_analysis(
        [episodes],
        checkpoint=vivit_checkpoint,
        out_dir=tmp_path / "attention",
        episodes=["ep1"],
        progress=False,
    )
    assert rolled.precision == "bf16" and "bf16 units" in rolled.precision_reason
