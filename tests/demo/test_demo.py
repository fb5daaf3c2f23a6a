"""End to end: `vtlog demo --quick` in a temporary folder writes every promised output, each
parses, and the report's outcome accuracy beats chance."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from vtlog.episode import Episode
from vtlog.episode.manifest import read_manifest
from vtlog.episode.validate import validate_episode
from vtlog_cli.main import cli

pytestmark = pytest.mark.slow
CHANCE = 1 / 3


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "vtlog-demo"
    result = CliRunner().invoke(cli, ["demo", "--quick", "-o", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "report:" in result.output and "rerun " in result.output and "Foxglove" in result.output
    return out


def test_episodes_and_manifest(demo_dir: Path) -> None:
    entries = read_manifest(demo_dir / "episodes")
    assert len(entries) >= 42
    assert {e.object for e in entries} >= {"apple", "lemon", "orange", "plum", "tomato", "kiwi"}
    replayed = sorted((demo_dir / "replay" / "episodes").rglob("*.mcap"))
    assert replayed
    for path in replayed[:3]:
        assert validate_episode(path).ok
        assert Episode.open(path).decisions()
    # The quick run's fruit grasps record the camera at 320x240 (the report says so), the bag's at 640x480.
    fruit = next(e for e in entries if e.object == "kiwi")
    camera = Episode.open(demo_dir / "episodes" / fruit.path).frames("camera")[0].image()
    assert camera.shape[:2] == (240, 320)
    assert "camera frames 320x240" in (demo_dir / "report.md").read_text()


def test_report_figures_come_from_this_run_and_beat_chance(demo_dir: Path) -> None:
    figures = json.loads((demo_dir / "figures.json").read_text())
    report = (demo_dir / "report.md").read_text()
    accuracy = figures["test_outcome_accuracy"]  # held-out grasps of the trained fruits
    assert accuracy is not None and accuracy > CHANCE, accuracy
    assert f"{100 * accuracy:.1f}%" in report
    assert figures["unseen_outcome_accuracy"] is not None
    scored = figures["truth_scored_episodes"]
    assert scored > 0
    for group in ("held_out_seen", "unseen"):
        policies = figures["policies"][group]
        assert set(policies) == {
            "tactile",
            "blend",
            "interval",
            "paper",
            "fixed",
            "per_class",
            "hindsight_fixed",
            "hindsight_per_class",
        }
        for name, p in policies.items():
            assert p["safe"] + p["slip"] + p["damage"] + p["declined"] == p["grasps"] > 0, (group, name)
            assert p["success"] == pytest.approx(p["safe"] / p["grasps"]), (group, name)
            assert f"| {100 * p['success']:.1f}% |" in report, (group, name)  # every figure is in the report
        # The decision the demo writes against each baseline, grasp by grasp, in the report.
        paired = figures["paired"][group]
        # The demo's model reads touch (the concept head): replay decides with its interval rule and
        # sets it against the tactile rule and both baselines.
        assert paired["rule"] == "interval" and set(paired["against"]) == {"tactile", "fixed", "per_class"}
        for baseline, c in paired["against"].items():
            assert (
                c["only_first"] - c["only_second"]
                == policies["interval"]["safe"] - policies[baseline]["safe"]
            )
            assert 0 < c["p_value"] <= 1
            assert f"| {c['only_first']} | {c['only_second']} | {c['p_value']:.2f} |" in report
    assert "exact sign test" in report
    kiwi = [e for e in read_manifest(demo_dir / "episodes") if e.object == "kiwi"]
    assert figures["policies"]["unseen"]["interval"]["grasps"] == len(kiwi)
    for label in ("learned: tactile readout (the pinch's GelSight contact patch), from training labels",
                  "learned: model's p(safe) blended with the class table read from the frames",
                  "learned: vtlog interval rule", "baseline: single fixed threshold (from training labels)",
                  "baseline: threshold per class (table from training labels)", "ceiling: best single fixed"):  # fmt: skip
        assert label in report
    assert figures["median_decision_latency_ms"] > 0 and "Decision latency" in report
    assert set(figures["noise"]) == {"visual", "tactile"} and "Noise sensitivity" in report


def test_plots_and_tables_parse(demo_dir: Path) -> None:
    pngs = [demo_dir / p for p in ("training/metrics.png", "replay/thresholds.png", "noise/noise.png",
                                   "attention/attention_temporal.png")]  # fmt: skip
    for png in pngs:
        image = cv2.imread(str(png))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100, png
        assert float(np.std(image)) > 1.0, f"{png} is blank"
    assert json.loads((demo_dir / "replay" / "report.json").read_text())["summary"]["overall"]["episodes"] > 0
    assert json.loads((demo_dir / "noise" / "noise.json").read_text())
    assert (demo_dir / "attention" / "attention_temporal.csv").read_text().count("\n") > 1
    layout = json.loads((demo_dir / "foxglove_layout.json").read_text())
    assert "configById" in layout


def test_rerun_recording_loads(demo_dir: Path) -> None:
    rerun_chunk = pytest.importorskip("rerun.chunk")
    entities = {
        str(chunk.entity_path)
        for chunk in rerun_chunk.RrdReader(str(demo_dir / "demo.rrd")).stream().to_chunks()
    }
    assert any(e.endswith("gelsight/image") for e in entities)
    assert any("attention" in e for e in entities)
