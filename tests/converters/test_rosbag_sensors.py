"""rosbag: every sensor kept (named GelSights and cameras on their own channels, the recording's
frame_id), and what is not kept (topics without a role, messages outside the grasps) counted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from converters.errors import SourceFormatError
from converters.pipeline import convert_sources
from converters.rosbag import RosbagConverter
from converters.topic_map import load_topic_map
from tests.converters.lab_bags import write_lab_bag
from vtlog.episode import Episode, contract

TOPIC_MAP = """\
gelsight: {left: /gelsight/image/compressed, right: /gelsight_right/image/compressed}
cameras: {wrist: /wrist/image_raw, realsense: /camera/color/image_raw}
"""


def test_named_sensors_each_get_a_channel_and_keep_their_frame_id(tmp_path: Path) -> None:
    bag = write_lab_bag(
        tmp_path / "lab",
        storage="mcap",
        frames=120,
        contacts=[(20, 100)],
        extra_gelsights=["/gelsight_right/image/compressed"],
        extra_cameras=[("/wrist/image_raw", 2)],  # 15 Hz beside the 30 Hz RealSense
        unmapped=["/diagnostics_text"],
    )
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok, summary.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    episode = Episode.open(path)
    # the first GelSight and the RealSense keep the contract's topics (the models' inputs)
    left = [f.data for f in episode.frames("gelsight")]
    right = [f.data for f in episode.frames("/gelsight/right/image")]
    wrist = episode.frames("/camera/wrist/image")
    assert len(left) == len(right) > 60 and left != right
    assert len(wrist) == len(episode.frames("camera")) // 2 + len(episode.frames("camera")) % 2
    written_left = dict(bag.times["/gelsight/image/compressed"])
    assert all(f.capture_ns in written_left for f in episode.frames("gelsight"))
    camera = next(iter(episode.messages(contract.REALSENSE_COLOR))).message
    assert camera.frame_id == "camera_color_optical_frame"  # the recording's, not rewritten
    assert next(iter(episode.messages("/camera/wrist/image"))).message.frame_id == "wrist_camera"
    sensors = json.loads(episode.info["sensors"])
    assert sensors[contract.REALSENSE_COLOR] == {
        "frame_id": "camera_color_optical_frame",
        "sensor": "camera_color",
        "bag_topic": "/camera/color/image_raw",
    }
    assert sensors["/gelsight/right/image"]["sensor"] == "right"
    # nothing left out silently: the unmapped topic and the frames before the contact are counted
    text = summary.describe()
    assert "dropped 1 topic with no role: /diagnostics_text (120)" in text, text
    assert "messages outside the grasps not kept" in text and "/wrist/image_raw" in text, text


def test_a_slower_camera_is_paired_with_the_gelsight_by_capture_time(tmp_path: Path) -> None:
    """The RealSense at 15 Hz beside a 30 Hz GelSight: every frame stored as recorded, the model's
    camera frames the ones nearest each selected GelSight frame, the largest error reported."""
    from vtlog.inputs.model_inputs import read_grasp_inputs

    bag = write_lab_bag(
        tmp_path / "slow.bag", frames=100, contacts=[(10, 95)], extra_cameras=[("/wrist/image_raw", 2)]
    )
    mapping = tmp_path / "map.yaml"
    mapping.write_text("gelsight: /gelsight/image/compressed\ncameras: {realsense: /wrist/image_raw}\n")
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok, summary.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    episode = Episode.open(path)
    assert len(episode.frames("camera", "pinch")) == 15 and len(episode.frames("gelsight", "pinch")) == 30
    inputs = read_grasp_inputs(episode)
    tactile = inputs.sequences["pinch_tactile"].capture_ns
    visual = inputs.sequences["pinch_visual"].capture_ns
    assert all(abs(v - t) <= 33_333_334 for v, t in zip(visual, tactile, strict=True))
    assert inputs.pairing_error_ns is not None and 33_000_000 <= inputs.pairing_error_ns <= 33_333_334
    assert list(inputs.sequences) == ["pinch_visual", "pinch_tactile", "slide_visual", "slide_tactile"]


def test_camera_color_beside_cameras_keeps_it_the_main_camera(tmp_path: Path) -> None:
    mapping = tmp_path / "map.yaml"
    mapping.write_text("camera_color: /camera/color/image_raw\ncameras: {wrist: /wrist/image_raw}\n")
    topic_map = load_topic_map(mapping)
    assert topic_map.topics["camera_color"] == ("/camera/color/image_raw",)
    assert topic_map.extra_sensors == {"camera/wrist": "/wrist/image_raw"}
    mapping.write_text("camera_color: /a\ncameras: {realsense: /b, wrist: /c}\n")
    with pytest.raises(SourceFormatError, match="both name the main camera"):
        load_topic_map(mapping)


def test_one_topic_mapped_to_two_roles_is_refused(tmp_path: Path) -> None:
    mapping = tmp_path / "map.yaml"
    mapping.write_text("gelsight: {left: /gelsight/image_raw, right: /gelsight/image_raw}\n")
    with pytest.raises(SourceFormatError, match="mapped to both gelsight and gelsight/right"):
        load_topic_map(mapping)


def test_topics_the_map_names_but_the_bag_lacks_are_reported(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "lab.bag", frames=60, contacts=[(10, 50)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(
        "gelsight: {left: /gelsight/image/compressed, right: /gelsight_right/image}\n"
        "gripper_state: /franka_gripper/joint_states\n"
    )
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok, summary.failed
    assert (
        "mapped but not in the bag: gelsight/right (/gelsight_right/image), "
        "gripper_state (/franka_gripper/joint_states)"
    ) in summary.describe()
    report = RosbagConverter().with_topic_map(mapping).inspect_bag(bag.path)
    assert "the topic map's gelsight/right topic /gelsight_right/image is not in the bag" in report.problems
