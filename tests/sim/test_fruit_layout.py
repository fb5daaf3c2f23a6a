"""The fruit layout parses with the facts of datasets.md section 2, and agrees with the truth."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vtlog.sim import read_depth_maps, read_truth, synthesize
from vtlog.sim.errors import SimulatorError
from vtlog.sim.objects import CATALOGUE


def _labels(root: Path) -> list[tuple[str, str, int, float]]:
    rows = []
    for labels in sorted(root.glob("*/labels.txt")):
        text = labels.read_text(encoding="utf-8")
        assert "\r" not in text
        for line in text.splitlines():
            sample_dir, status, threshold = line.split(" ")
            rows.append((labels.parent.name, sample_dir, int(status), float(threshold)))
    return rows


def test_labels_and_frames(fruit_dataset: Path) -> None:
    rows = _labels(fruit_dataset)
    assert len(rows) == 12
    assert {fruit for fruit, *_ in rows} == {"apple", "lemon", "orange", "plum", "tomato", "kiwi"}
    for fruit, sample_dir, status, threshold in rows:
        assert status in (0, 1, 2)
        assert threshold in CATALOGUE[fruit].grid.values()
        for action in ("Grasping", "Sliding"):
            cams = sorted((fruit_dataset / fruit / sample_dir / action / "RealSense").glob("*.png"))
            gels = sorted((fruit_dataset / fruit / sample_dir / action / "Gelsight").glob("*.png"))
            assert len(cams) == 30
            assert [p.name for p in cams] == [p.name for p in gels]
    sample = fruit_dataset / rows[0][0] / rows[0][1] / "Grasping"
    cam = cv2.imread(str(sample / "RealSense" / "frame_0000.png"))
    gel = cv2.imread(str(sample / "Gelsight" / "frame_0000.png"))
    assert cam.shape == (480, 640, 3)
    assert gel.shape == (150, 200, 3)


def test_status_matches_the_true_interval(fruit_dataset: Path) -> None:
    truth = read_truth(fruit_dataset)
    assert truth["kind"] == "fruit"
    rows = _labels(fruit_dataset)
    assert set(truth["episodes"]) == {f"{fruit}/{sample}" for fruit, sample, *_ in rows}
    for fruit, sample, status, threshold in rows:
        record = truth["episodes"][f"{fruit}/{sample}"]
        low, high = record["safe_interval"]
        expected = 0 if threshold < low else (2 if high is not None and threshold > high else 1)
        assert status == expected == record["status"]
        assert record["threshold"] == threshold
        assert len(record["max_depth"]["pinch"]) == 30


def test_depth_maps_match_max_depth(fruit_dataset: Path) -> None:
    truth = read_truth(fruit_dataset)
    key, record = next(iter(truth["episodes"].items()))
    maps = read_depth_maps(fruit_dataset, record)
    assert maps["pinch_depth"].shape == (30, 150, 200)
    measured = maps["pinch_depth"].astype(np.float32).reshape(30, -1).max(axis=1)
    assert np.allclose(measured, record["max_depth"]["pinch"], atol=0.02), key
    # The pinch presses in: the last frame is deeper than the first.
    assert measured[-1] > measured[0] + 2.0


def test_truth_is_beside_not_inside(fruit_dataset: Path) -> None:
    # Nothing a converter reads (labels, frame folders) mentions the latent parameters.
    for labels in fruit_dataset.glob("*/labels.txt"):
        assert "stiffness" not in labels.read_text()
    document = json.loads((fruit_dataset / "vtlog_truth.json").read_text())
    assert document["format"] == "vtlog-sim-truth"


def test_smaller_camera_frames_are_the_full_ones_box_averaged_and_the_rest_is_unchanged(
    fruit_dataset: Path, tmp_path: Path
) -> None:
    small = tmp_path / "fruit"
    synthesize("fruit", small, episodes=2, seed=0, jobs=1, progress=False, camera_reduction=2)
    for fruit, sample_dir, status, threshold in _labels(small):
        assert (fruit, sample_dir, status, threshold) in _labels(fruit_dataset)
        for action in ("Grasping", "Sliding"):
            for name in ("frame_0000.png", "frame_0029.png"):
                full = cv2.imread(str(fruit_dataset / fruit / sample_dir / action / "RealSense" / name))
                half = cv2.imread(str(small / fruit / sample_dir / action / "RealSense" / name))
                assert half.shape == (240, 320, 3)
                assert np.array_equal(half, cv2.resize(full, (320, 240), interpolation=cv2.INTER_AREA))
                gelsight = [(root / fruit / sample_dir / action / "Gelsight" / name).read_bytes()
                            for root in (fruit_dataset, small)]  # fmt: skip
                assert gelsight[0] == gelsight[1]


@pytest.mark.parametrize(("kind", "reduction", "message"), [
    ("fruit", 3, r"camera reduction must be one of 1 \(640x480\), 2 \(320x240\), 4 \(160x120\), got 3"),
    ("slip", 2, "only the fruit layout can write smaller camera frames; the slip layout's are 640x480"),
])  # fmt: skip
def test_a_camera_reduction_the_layout_cannot_take_is_refused(
    tmp_path: Path, kind: str, reduction: int, message: str
) -> None:
    with pytest.raises(SimulatorError, match=message):
        synthesize(kind, tmp_path / "out", episodes=1, progress=False, camera_reduction=reduction)
    assert not (tmp_path / "out").exists()
