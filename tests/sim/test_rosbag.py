"""The bags follow the documented conventions (topics, types, phases, decision, label, timing)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from vtlog.sim import read_truth, synthesize
from vtlog.sim.errors import SimulatorError

PHASES = ["pinch_start", "pinch_end", "slide_start", "slide_end", "grasp_start", "grasp_end"]


def _messages(bag: Path, store: Stores) -> dict[str, list[tuple[int, Any]]]:
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([bag], default_typestore=get_typestore(store)) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
        types = {c.topic: c.msgtype for c in reader.connections}
    out["__types__"] = [(0, types)]
    return out


@pytest.fixture(scope="module")
def ros1(rosbag_dataset: Path) -> dict[str, list[tuple[int, Any]]]:
    return _messages(rosbag_dataset / "recording_000" / "recording_ros1.bag", Stores.ROS1_NOETIC)


def test_ros1_topics_and_images(ros1: dict[str, list[tuple[int, Any]]]) -> None:
    types = ros1["__types__"][0][1]
    assert types["/gelsight/image_raw"] == "sensor_msgs/msg/Image"
    assert types["/camera/color/image_raw"] == "sensor_msgs/msg/Image"
    assert types["/gripper/joint_states"] == "sensor_msgs/msg/JointState"
    assert types["/gelsight/max_depth"] == "std_msgs/msg/Float32"
    gel = ros1["/gelsight/image_raw"][0][1]
    assert (gel.encoding, gel.width, gel.height) == ("rgb8", 200, 150)
    cam = ros1["/camera/color/image_raw"][0][1]
    assert (cam.encoding, cam.width, cam.height) == ("bgr8", 640, 480)
    depth = ros1["/camera/aligned_depth_to_color/image_raw"][0][1]
    assert (depth.encoding, depth.is_bigendian, depth.step) == ("16UC1", 0, 1280)
    # Depth at 10 Hz: a third of the camera frames.
    assert len(ros1["/camera/aligned_depth_to_color/image_raw"]) * 3 == pytest.approx(
        len(ros1["/camera/color/image_raw"]), abs=6
    )
    joints = ros1["/gripper/joint_states"][0][1]
    assert list(joints.name) == ["gripper"] and 0.0 < joints.position[0] < 0.2


def test_phases_decision_and_label_order(
    ros1: dict[str, list[tuple[int, Any]]], rosbag_dataset: Path
) -> None:
    events = sorted(
        [(t, "phase", m.data) for t, m in ros1["/grasp/phase"]]
        + [(t, "decision", m.data) for t, m in ros1["/grasp/decision"]]
        + [(t, "label", m.data) for t, m in ros1["/grasp/label"]]
    )
    truth = read_truth(rosbag_dataset)["episodes"]
    names = [e[2] if e[1] == "phase" else e[1] for e in events]
    explore = ["pinch_start", "pinch_end", "slide_start", "slide_end", "decision"]
    expected: list[str] = []
    decisions = [json.loads(e[2]) for e in events if e[1] == "decision"]
    for decision in decisions:
        # No grasp (and no label) where the robot decides not to grasp.
        expected += explore + ([] if decision["threshold"] is None else ["grasp_start", "grasp_end", "label"])
    assert names == expected
    labels = iter(json.loads(e[2]) for e in events if e[1] == "label")
    for index, decision in enumerate(decisions):
        record = truth[f"recording_000#{index}"]
        assert decision["threshold"] == record["threshold"]
        assert decision["candidates"] == record["candidates"]
        low, high = record["safe_interval"]
        if decision["threshold"] is None:
            assert record["outcome"] is None
            continue
        label = next(labels)
        assert label["threshold"] == decision["threshold"]
        assert label["object"] == record["class"]
        t = label["threshold"]
        expected_outcome = "slip" if t < low else "damage" if high is not None and t > high else "safe"
        assert label["outcome"] == expected_outcome == record["outcome"]
    # This seed covers both paths: a grasp, and a refusal (an apple whose interval is empty).
    assert {d["threshold"] is None for d in decisions} == {True, False}


def test_grasp_stops_after_three_frames_above_threshold(ros1: dict[str, list[tuple[int, Any]]]) -> None:
    phases = [(t, m.data) for t, m in ros1["/grasp/phase"]]
    stamps = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) for _, m in ros1["/gelsight/image_raw"]]
    depths = [m.data for _, m in ros1["/gelsight/max_depth"]]
    decisions = [t for _, m in ros1["/grasp/decision"] if (t := json.loads(m.data)["threshold"]) is not None]
    starts = [t for t, p in phases if p == "grasp_start"]
    for start_log, threshold in zip(starts, decisions, strict=True):
        first = min(i for i, s in enumerate(stamps) if s >= start_log - 20_000_000)
        run = 0
        for i in range(first, len(depths)):
            run = run + 1 if depths[i] > threshold else 0
            if run == 3:
                break
        assert run == 3
        # The first frames above the threshold come only at the end of the closing.
        assert all(d <= threshold for d in depths[first : i - 2])


def test_bag_time_is_stamp_plus_latency(ros1: dict[str, list[tuple[int, Any]]]) -> None:
    for topic in ("/gelsight/image_raw", "/camera/color/image_raw", "/gripper/joint_states"):
        for t_ns, msg in ros1[topic]:
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert 2_000_000 <= t_ns - stamp <= 15_000_000


def test_ros2_sqlite_has_compressed_images(rosbag_dataset: Path) -> None:
    msgs = _messages(rosbag_dataset / "recording_000" / "recording_ros2", Stores.ROS2_HUMBLE)
    types = msgs["__types__"][0][1]
    assert types["/gelsight/image_raw/compressed"] == "sensor_msgs/msg/CompressedImage"
    assert msgs["/gelsight/image_raw/compressed"][0][1].format == "png"
    assert msgs["/camera/color/image_raw/compressed"][0][1].format == "jpeg"
    assert bytes(msgs["/camera/color/image_raw/compressed"][0][1].data[:2]) == b"\xff\xd8"
    ros1_phases = _messages(rosbag_dataset / "recording_000" / "recording_ros1.bag", Stores.ROS1_NOETIC)
    assert [m.data for _, m in msgs["/grasp/phase"]] == [m.data for _, m in ros1_phases["/grasp/phase"]]
    assert (rosbag_dataset / "recording_000" / "recording_ros2" / "recording_ros2.db3").is_file()


def test_ros2_mcap_storage(tmp_path: Path) -> None:
    synthesize(
        "rosbag", tmp_path / "bags", episodes=1, classes=["plum"], seed=1, storage="mcap", progress=False
    )
    folder = tmp_path / "bags" / "recording_000" / "recording_ros2"
    assert list(folder.glob("*.mcap"))
    msgs = _messages(folder, Stores.ROS2_HUMBLE)
    assert [m.data for _, m in msgs["/grasp/phase"]] == PHASES


@pytest.mark.parametrize("bag_format, kept", [("ros1", "recording_ros1.bag"), ("ros2", "recording_ros2")])
def test_one_bag_format_writes_the_same_bytes_as_beside_the_other(
    tmp_path: Path, rosbag_dataset: Path, bag_format: str, kept: str
) -> None:
    """--bag-format ros1|ros2 leaves out the other bag; the one written is byte-identical to the
    same bag of the default pair (the demo relies on that to write one bag a recording)."""
    alone = tmp_path / "alone"
    synthesize(
        "rosbag",
        alone,
        episodes=2,
        classes=["apple", "orange"],
        seed=0,
        bag_format=bag_format,
        progress=False,
    )
    recording = alone / "recording_000"
    assert sorted(p.name for p in recording.iterdir()) == [kept]
    for path in sorted((recording / kept).rglob("*")) if (recording / kept).is_dir() else [recording / kept]:
        twin = rosbag_dataset / "recording_000" / path.relative_to(recording)
        assert path.read_bytes() == twin.read_bytes(), path.name
    truth = read_truth(alone)
    assert all(record["bags"] == [f"recording_000/{kept}"] for record in truth["episodes"].values())


def test_unknown_bag_format_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SimulatorError, match="unknown bag format 'ros3'"):
        synthesize("rosbag", tmp_path / "bags", episodes=1, bag_format="ros3", progress=False)
    assert not (tmp_path / "bags").exists()
