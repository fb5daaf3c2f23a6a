"""rosbag: GelSight depth from the images where a bag publishes no max depth: a contact mask
marked uncalibrated by default, the max depth too with --gelsight-calibration."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from converters.pipeline import convert_sources
from tests.converters.lab_bags import write_lab_bag
from tests.gelsight.test_depth import BALL_MM, PIXEL_MM, _synthetic_sensor
from vtlog.episode import Episode, contract
from vtlog.gelsight.depth import fit_calibration

TOPIC_MAP = "gelsight: /gelsight/image/compressed\n"


def _convert(tmp_path: Path, calibration: Path | None) -> Episode:
    bag = write_lab_bag(tmp_path / "kiwi.bag", frames=90, contacts=[(10, 80)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources(
        [bag.path],
        tmp_path / "out",
        jobs=1,
        progress=False,
        topic_map=mapping,
        gelsight_calibration=calibration,
    )
    assert summary.ok, summary.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    return Episode.open(path)


def test_uncalibrated_contact_mask_per_frame(tmp_path: Path) -> None:
    episode = _convert(tmp_path, None)
    masks = [m.message for m in episode.messages(contract.GELSIGHT_CONTACT)]
    frames = episode.frames("gelsight")
    assert len(masks) == len(frames) and not episode.has(contract.GELSIGHT_MAX_DEPTH)
    pressed = cv2.imdecode(np.frombuffer(bytes(masks[len(masks) // 2].data), np.uint8), cv2.IMREAD_UNCHANGED)
    assert pressed.shape == (30, 40) and (pressed == 255).sum() > 20  # the pressed blob
    assert masks[0].frame_id == "gelsight_link"  # the GelSight's own frame
    assert episode.info["gelsight_depth"].startswith("uncalibrated")


def test_calibrated_max_depth_per_frame(tmp_path: Path) -> None:
    no_contact, presses = _synthetic_sensor(8)
    calibration = tmp_path / "sensor.json"
    fit_calibration(no_contact, presses, ball_radius_mm=BALL_MM, pixel_mm=PIXEL_MM).save(calibration)
    episode = _convert(tmp_path, calibration)
    _, depths = episode.max_depth()
    assert (
        len(depths) == len(episode.frames("gelsight")) and np.all(np.isfinite(depths)) and np.all(depths >= 0)
    )
    assert episode.info["gelsight_depth"].startswith("calibrated: photometric stereo (sensor.json")
    # the calibration's presses are another size than these 40x30 frames: its mm/px is scaled
    height, width = no_contact.shape[:2]
    scaled = PIXEL_MM * width / 40
    assert (
        f"mm/px at its {width}x{height} presses, {scaled:.4g} mm/px at these 40x30 frames"
        in (episode.info["gelsight_depth"])
    )
