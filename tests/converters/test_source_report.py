"""`vtlog inspect`: a source's format, topics, timing, roles, grasps and problems, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from converters.source_report import largest_pairing_error_ns, stream_timing
from tests.converters.lab_bags import write_lab_bag
from tests.converters.source_fixtures import make_fruit_dataset
from vtlog_cli.main import cli


def test_stream_timing_measures_rate_jitter_gaps_and_offset() -> None:
    stamps = [0, 10, 20, 30, 60, 70]  # ms; one 30 ms gap
    timing = stream_timing(
        "/t", "x", "gelsight", [(s + 5) * 10**6 for s in stamps], [s * 10**6 for s in stamps]
    )
    assert round(timing.rate_hz or 0, 3) == round(5 / 0.07, 3)
    assert timing.gaps == 1 and timing.largest_gap_ms == 30.0
    assert timing.stamp_offset_ms == 5.0 and timing.stamps_backwards == 0
    assert timing.jitter_ms is not None and timing.jitter_ms > 0
    assert largest_pairing_error_ns([0, 10, 24], [0, 20]) == 10


def test_inspect_a_bag_reports_before_anything_is_written(tmp_path: Path) -> None:
    bag = write_lab_bag(
        tmp_path / "kiwi.bag",
        frames=110,
        contacts=[(12, 100)],
        extra_cameras=[("/wrist/image_raw", 2)],
        unmapped=["/diagnostics_text"],
        dropped_gelsight_frames=[50, 51, 52],
    )
    mapping = tmp_path / "map.yaml"
    mapping.write_text(
        "gelsight: /gelsight/image/compressed\ncameras: {realsense: /camera/color/image_raw, wrist: /wrist/image_raw}\n"
    )
    before = sorted(tmp_path.rglob("*"))
    result = CliRunner().invoke(cli, ["inspect", str(bag.path), "--topic-map", str(mapping)])
    assert result.exit_code == 0, result.output
    assert sorted(tmp_path.rglob("*")) == before  # nothing written
    text = result.output
    assert "ROS 1 bag, none chunks" in text
    assert "role gelsight         <- /gelsight/image/compressed" in text
    assert "role camera/wrist     <- /wrist/image_raw" in text
    assert "grasps: 1, found by contact (auto)" in text and "tactile contact onset" in text
    assert "/gelsight/image/compressed: 1 gap over" in text and "largest 133.3 ms" in text
    assert "dropped 1 topic with no role: /diagnostics_text" in text
    as_json = CliRunner().invoke(cli, ["inspect", str(bag.path), "--topic-map", str(mapping), "--json"])
    [report] = [json.loads(line) for line in as_json.output.splitlines()]
    streams = {s["topic"]: s for s in report["streams"]}
    assert (
        round(streams["/wrist/image_raw"]["rate_hz"]) == 15
        and round(streams["/camera/color/image_raw"]["rate_hz"]) == 30
    )
    assert streams["/camera/color/image_raw"]["stamp_offset_ms"] == 5.0
    assert report["pairing_error_ms"] == 0.0


def test_inspect_a_bag_without_grasps_lists_the_problem(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "idle.bag", frames=30, contacts=[])
    result = CliRunner().invoke(cli, ["inspect", str(bag.path)])
    assert result.exit_code == 1, result.output  # a script can stop before converting it
    assert "problem:" in result.output and "no gelsight topic" in result.output
    assert "conversion would fail (see the problems)" in result.output
    assert "1 source(s) would not convert as they are" in result.output


def test_inspect_a_dataset_folder(tmp_path: Path) -> None:
    root = make_fruit_dataset(tmp_path / "fruit")
    result = CliRunner().invoke(cli, ["inspect", str(root)])
    assert result.exit_code == 0, result.output
    assert "gtlidar-fruit dataset" in result.output and "grasps: 3" in result.output
    assert "no problems found" in result.output
    short = make_fruit_dataset(tmp_path / "short", frames=3)  # too few frames for the model window
    result = CliRunner().invoke(cli, ["inspect", str(short)])
    assert "grasps: 0" in result.output and "problem:" in result.output and "needs 30" in result.output
    assert result.exit_code == 1, result.output
