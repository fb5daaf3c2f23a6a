"""rosbag: what real bags hold. ROS 1 bz2/lz4 chunks, ROS 2 zstd bags, the Image encodings and
CompressedImage formats ROS drivers write, each stored as recorded."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from converters.pipeline import convert_sources
from tests.converters.lab_bags import write_lab_bag
from vtlog.episode import Episode, contract, validate_episode
from vtlog_cli.main import cli

TOPIC_MAP = "gelsight: /gelsight/image/compressed\n"
CAMERA = "/camera/color/image_raw"


def _episode(tmp_path: Path, bag: Path) -> Episode:
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources([bag], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok, summary.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    return Episode.open(path)


def _conversion_failure(tmp_path: Path, bag: Path) -> str:
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources([bag], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert len(summary.failed) == 1, summary
    return summary.failed[0].message


def _with_camera_changed(bag: Path, out: Path, change: Callable[[int, Any], None]) -> Path:
    """A copy of ROS 1 `bag` in which `change(frame, message)` has edited each camera Image."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([bag], default_typestore=ts) as reader, Writer(out) as writer:
        connections = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=ts) for c in reader.connections
        }
        frame = 0
        for connection, log_ns, raw in reader.messages():
            if connection.topic == CAMERA:
                message = reader.deserialize(raw, connection.msgtype)
                change(frame, message)
                frame += 1
                raw = ts.serialize_ros1(message, connection.msgtype)
            writer.write(connections[connection.id], log_ns, raw)
    return out


@pytest.mark.parametrize(
    ("storage", "compression"),
    [("ros1", "bz2"), ("ros1", "lz4"), ("sqlite3", "file"), ("sqlite3", "message"), ("mcap", "message")],
)
def test_compressed_bags_convert_with_their_bytes(tmp_path: Path, storage: str, compression: str) -> None:
    name = "run.bag" if storage == "ros1" else "run"
    bag = write_lab_bag(
        tmp_path / name, storage=storage, compression=compression, frames=70, contacts=[(5, 65)]
    )
    episode = _episode(tmp_path, bag.path)
    written = dict(
        zip(bag.times["/gelsight/image/compressed"], bag.payloads["/gelsight/image/compressed"], strict=True)
    )
    stored = episode.frames("gelsight")
    assert len(stored) > 55
    assert all(written[(f.capture_ns, f.log_time_ns)] == f.data for f in stored)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "mono8", "mono16"])
def test_colour_encodings_are_stored_as_recorded(tmp_path: Path, encoding: str) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", colour_encoding=encoding, frames=70, contacts=[(5, 65)])
    episode = _episode(tmp_path, bag.path)
    frames = episode.frames("camera")
    written = dict(
        zip(bag.times["/camera/color/image_raw"], bag.payloads["/camera/color/image_raw"], strict=True)
    )
    assert frames[0].encoding == encoding
    assert all(written[(f.capture_ns, f.log_time_ns)] == f.data for f in frames)
    pixels = frames[0].image()
    assert pixels.shape[:2] == (24, 32) and (pixels.ndim == 3) == (encoding not in ("mono8", "mono16"))


@pytest.mark.parametrize("depth", ["16UC1", "mono16", "32FC1", "compressedDepth"])
def test_depth_is_kept_in_its_units(tmp_path: Path, depth: str) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", depth_encoding=depth, frames=70, contacts=[(5, 65)])
    episode = _episode(tmp_path, bag.path)
    frames = episode.frames("depth")
    first = bag.times[next(t for t in bag.times if "depth" in t)].index(
        (frames[0].capture_ns, frames[0].log_time_ns)
    )
    recorded = bag.depth[first]
    image = frames[0].image()
    if depth == "32FC1":  # metres, as recorded
        assert frames[0].encoding == "32FC1" and image.dtype == np.float32
        np.testing.assert_array_equal(image, (recorded / 1000.0).astype(np.float32))
    else:  # millimetres; compressedDepth is stored as the 16UC1 image its PNG holds
        assert frames[0].encoding == ("16UC1" if depth == "compressedDepth" else depth)
        np.testing.assert_array_equal(image, recorded)


@pytest.mark.parametrize(
    "declared", ["jpeg", "png", "rgb8; jpeg compressed bgr8", "bgr8; png compressed bgr8"]
)
def test_compressed_formats_as_ros_writes_them(tmp_path: Path, declared: str) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", gelsight_format=declared, frames=70, contacts=[(5, 65)])
    episode = _episode(tmp_path, bag.path)
    message = next(iter(episode.messages(contract.GELSIGHT_IMAGE))).message
    assert message.format == ("png" if "png" in declared else "jpeg")
    assert bytes(message.data) in bag.payloads["/gelsight/image/compressed"]


def test_32fc1_depth_is_shown_as_depth_in_metres(tmp_path: Path) -> None:
    rr = pytest.importorskip("rerun", reason="rerun-sdk (the viz extra) is not installed")
    from vtlog.viz.rerun_recording import _image_archetype

    bag = write_lab_bag(tmp_path / "run.bag", depth_encoding="32FC1", frames=70, contacts=[(5, 65)])
    frame = _episode(tmp_path, bag.path).frames("depth")[0]
    archetype = _image_archetype(rr, frame)
    assert isinstance(archetype, rr.DepthImage) and archetype.meter.pa_array.to_pylist() == [1.0]


def _no_pixels(frame: int, message: Any) -> None:
    message.width = message.height = message.step = 0
    message.data = np.zeros(0, np.uint8)


def test_an_image_without_pixels_is_refused_naming_topic_and_time(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", frames=70, contacts=[(5, 65)])
    empty = _with_camera_changed(bag.path, tmp_path / "empty.bag", _no_pixels)
    message = _conversion_failure(tmp_path, empty)
    found = re.search(
        f"empty.bag: {CAMERA} at log time ([0-9]+): rgb8 image is 0x0: it has no pixels", message
    )
    assert found and int(found[1]) in {log_ns for _, log_ns in bag.times[CAMERA]}, message


def _padded(frame: int, message: Any) -> None:
    """Each row padded with 8 bytes (as drivers aligning rows write them)."""
    rows = np.asarray(message.data).reshape(message.height, message.step)
    padding = np.full((message.height, 8), 0xAB, np.uint8)
    message.step += 8
    message.data = np.ascontiguousarray(np.concatenate([rows, padding], axis=1)).reshape(-1)


@pytest.mark.parametrize("encoding", ["rgb8", "mono16"])
def test_padded_rows_are_stored_without_their_padding(tmp_path: Path, encoding: str) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", colour_encoding=encoding, frames=70, contacts=[(5, 65)])
    padded = _with_camera_changed(bag.path, tmp_path / "padded.bag", _padded)
    episode = _episode(tmp_path, padded)
    written = dict(zip(bag.times[CAMERA], bag.payloads[CAMERA], strict=True))
    frames = episode.frames("camera")
    assert frames and all(written[(f.capture_ns, f.log_time_ns)] == f.data for f in frames)
    raw = next(iter(episode.messages(contract.REALSENSE_COLOR))).message
    assert raw.step == raw.width * (3 if encoding == "rgb8" else 2)
    assert validate_episode(episode.path).ok


def _cut(frame: int, message: Any) -> None:
    if frame == 20:
        message.data = message.data[:-100]


def _longer(frame: int, message: Any) -> None:
    if frame == 20:
        message.data = np.concatenate([message.data, np.zeros(96, np.uint8)])


def _short_step(frame: int, message: Any) -> None:
    message.step -= 3
    message.data = message.data[: message.step * message.height]


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (_cut, "has 2204 bytes, 100 fewer than height x step = 2304: truncated"),
        (_longer, "has 2400 bytes, 96 more than height x step = 2304: its height or step is wrong"),
        (_short_step, "with step 93: a row of 32 pixels needs 96 bytes, more than the step"),
    ],
)
def test_image_sizes_that_do_not_add_up_say_what_is_wrong(
    tmp_path: Path, change: Callable[[int, Any], None], expected: str
) -> None:
    bag = write_lab_bag(tmp_path / "run.bag", frames=70, contacts=[(5, 65)])
    broken = _with_camera_changed(bag.path, tmp_path / "broken.bag", change)
    message = _conversion_failure(tmp_path, broken)
    assert f"broken.bag: {CAMERA} at log time " in message and expected in message, message


def test_inspect_finds_what_the_conversion_would_refuse_before_it_runs(tmp_path: Path) -> None:
    """The image headers and label JSON are checked as the conversion reads them (no pixel
    decoded): inspect lists the problem, says the grasp would be refused, and exits 1."""
    bag = write_lab_bag(tmp_path / "run.bag", frames=70, contacts=[(5, 65)])
    broken = _with_camera_changed(bag.path, tmp_path / "broken.bag", _cut)
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    result = CliRunner().invoke(cli, ["inspect", str(broken), "--topic-map", str(mapping)])
    assert result.exit_code == 1, result.output
    assert "100 fewer than height x step = 2304: truncated" in result.output
    assert "conversion would refuse 1 grasp" in result.output
    clean = CliRunner().invoke(cli, ["inspect", str(bag.path), "--topic-map", str(mapping)])
    assert clean.exit_code == 0 and "no problems found" in clean.output, clean.output
