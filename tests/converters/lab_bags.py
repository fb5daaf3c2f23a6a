"""Bags shaped like a lab's own recordings (no vtlog topics): a GelSight, a colour camera,
aligned depth, maybe the gripper's JointState and further sensors, with tactile contacts at
known frames. Tiny images, so a test takes seconds."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

FPS = 30
FRAME_NS = 1_000_000_000 // FPS
BASE_NS = 1_700_000_000_000_000_000
STAMP_LAG_NS = 5_000_000  # header stamps 5 ms before bag time, as the kiwi clip's
GEL_SIZE = (40, 30)  # width, height
CAM_SIZE = (32, 24)
OPEN_M, HELD_M = 0.085, 0.05
CLOSING_FRAMES = 10  # the gripper closes over this many frames before contact, opens as long after


@dataclass
class LabBag:
    """What was written: per bag topic (header stamp, bag time) of each message, and the
    depth maps as arrays."""

    path: Path
    times: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    payloads: dict[str, list[bytes]] = field(default_factory=dict)
    depth: list[np.ndarray] = field(default_factory=list)

    def frame_stamp(self, frame: int) -> int:
        """The header stamp of frame `frame`."""
        return BASE_NS + frame * FRAME_NS


def _gelsight(rng: np.random.Generator, background: np.ndarray, depth: float, ext: str = ".png") -> bytes:
    """A GelSight frame: the no-contact background, sensor noise and a pressed blob of `depth`."""
    height, width = background.shape[:2]
    y, x = np.mgrid[0:height, 0:width]
    blob = depth * 120.0 * np.exp(-((x - width / 2) ** 2 + (y - height / 2) ** 2) / (2 * 6.0**2))
    noisy = background.astype(np.float32) + blob[..., None] + rng.normal(0, 1.0, background.shape)
    ok, png = cv2.imencode(ext, np.clip(noisy, 0, 255).astype(np.uint8))
    assert ok
    return png.tobytes()


def _colour(rng: np.random.Generator, encoding: str) -> np.ndarray:
    """Random pixels of a raw colour encoding."""
    shape = (CAM_SIZE[1], CAM_SIZE[0])
    if encoding == "mono16":
        return rng.integers(0, 65535, shape, dtype=np.uint16).astype("<u2")
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "mono8": 1}[encoding]
    return rng.integers(0, 255, (*shape, channels) if channels > 1 else shape, dtype=np.uint8)


def write_lab_bag(
    path: Path,
    *,
    frames: int,
    contacts: Sequence[tuple[int, int]],
    storage: str = "ros1",
    joints: bool = False,
    joint_layout: str = "width",
    gelsight_clock_ns: int | None = None,
    zero_stamps: bool = False,
    early_stamped_frames: Sequence[int] = (),
    cut_gelsight_frame: int | None = None,
    joint_every: int = 1,
    camera_topic: str = "/camera/color/image_raw",
    contact_depths: Sequence[float] = (),
    labels: bool | Sequence[dict[str, Any] | None] = False,
    gelsight_topic: str = "/gelsight/image/compressed",
    extra_gelsights: Sequence[str] = (),
    extra_cameras: Sequence[tuple[str, int]] = (),
    unmapped: Sequence[str] = (),
    colour_encoding: str = "rgb8",
    depth_encoding: str = "16UC1",
    gelsight_format: str = "png",
    frame_id: str = "camera_color_optical_frame",
    compression: str = "",
    dropped_gelsight_frames: Sequence[int] = (),
) -> LabBag:
    """`frames` frames at 30 Hz; the GelSight is pressed during each (onset, release) frame range
    of `contacts`. `extra_cameras` are (topic, every n-th frame); `unmapped` topics carry
    std_msgs/String. With `labels`, a /grasp/label follows each release (a safe kiwi, or the
    given label of each contact in turn; None: no label after that contact). `depth_encoding` is a
    raw encoding or "compressedDepth" (on /camera/aligned_depth_to_color/image_raw/compressedDepth);
    `gelsight_format` a CompressedImage format string (its codec png or jpeg); `compression`
    "bz2"/"lz4" (ROS 1 chunks) or "file"/"message" (ROS 2 zstd). `dropped_gelsight_frames` are
    left out of the GelSight stream (a gap). `joint_layout`: "width" (one finger_joint, the
    opening in metres), "panda" (an arm's 7 moving joints, then panda_finger_joint1 and 2, each
    half the opening), "robotiq" (one finger_joint, an angle that rises as it closes) or "arm"
    (7 joints, none a gripper's). `gelsight_clock_ns`: the GelSight stamps its frames by
    another clock starting there (a device's boot clock); `zero_stamps`: every header stamp 0; `early_stamped_frames`:
    GelSight frames stamped 2 frames early (before the one before, as a driver's threads do);
    `cut_gelsight_frame`: that GelSight message's bytes cut in half (a corrupted record);
    `joint_every`: the JointState on every n-th frame only (a slow gripper driver); `camera_topic`:
    the colour camera's topic; `contact_depths`: each contact's press, as a share of the full one
    (a lighter or smaller object)."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
        if compression:
            writer.set_compression(Writer1.CompressionFormat[compression.upper()])
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        if compression:
            from rosbags.rosbag2 import CompressionFormat, CompressionMode

            writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    types = ts.types
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    image, compressed = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
    depth_topic = "/camera/aligned_depth_to_color/image_raw"
    if depth_encoding == "compressedDepth":
        depth_topic += "/compressedDepth"
    topics = {
        gelsight_topic: compressed,
        camera_topic: image,
        depth_topic: compressed if depth_encoding == "compressedDepth" else image,
        **dict.fromkeys(extra_gelsights, compressed),
        **{t: image for t, _ in extra_cameras},
        **dict.fromkeys(unmapped, "std_msgs/msg/String"),
    }
    if joints:
        topics["/joint_states"] = "sensor_msgs/msg/JointState"
    if labels:
        topics["/grasp/label"] = "std_msgs/msg/String"
    rng = np.random.default_rng(7)
    background = rng.integers(60, 190, (GEL_SIZE[1], GEL_SIZE[0], 3), dtype=np.uint8)
    result = LabBag(path)
    sequence = [0]

    def header(stamp: int, frame: str) -> Any:
        stamp = 0 if zero_stamps else stamp
        time = types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
        sequence[0] += 1
        if ros1:
            return types["std_msgs/msg/Header"](seq=sequence[0], stamp=time, frame_id=frame)
        return types["std_msgs/msg/Header"](stamp=time, frame_id=frame)

    def raw(stamp: int, encoding: str, pixels: np.ndarray, frame: str) -> Any:
        data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
        return types[image](
            header=header(stamp, frame),
            height=pixels.shape[0],
            width=pixels.shape[1],
            encoding=encoding,
            is_bigendian=0,
            step=len(data) // pixels.shape[0],
            data=data,
        )

    def depth_at(frame: int) -> float:
        for index, (onset, release) in enumerate(contacts):
            if onset <= frame <= release:
                share = contact_depths[index] if index < len(contact_depths) else 1.0
                return share * min(1.0, (frame - onset + 1) / 5)
        return 0.0

    def width_at(frame: int) -> float:
        for onset, release in contacts:
            if onset - CLOSING_FRAMES <= frame < onset:
                return OPEN_M - (OPEN_M - HELD_M) * (frame - onset + CLOSING_FRAMES) / CLOSING_FRAMES
            if onset <= frame <= release:
                return HELD_M
            if release < frame <= release + CLOSING_FRAMES:
                return HELD_M + (OPEN_M - HELD_M) * (frame - release) / CLOSING_FRAMES
        return OPEN_M

    with writer as w:
        conns = {t: w.add_connection(t, m, typestore=ts) for t, m in topics.items()}

        def put(topic: str, message: Any, stamp: int, cut: bool = False) -> None:
            bag_ns = stamp + STAMP_LAG_NS
            data = serialize(message, topics[topic])
            w.write(conns[topic], bag_ns, data[: len(data) // 2] if cut else data)
            result.times.setdefault(topic, []).append((stamp, bag_ns))
            if topics[topic] in (image, compressed):
                result.payloads.setdefault(topic, []).append(bytes(message.data))

        for frame in range(frames):
            stamp = result.frame_stamp(frame)
            ext = ".png" if "png" in gelsight_format.split(";")[-1] else ".jpg"
            for topic in (gelsight_topic, *extra_gelsights):
                data = _gelsight(rng, background, depth_at(frame), ext)
                if frame in dropped_gelsight_frames:
                    continue
                message = types[compressed](
                    header=header(
                        (stamp if gelsight_clock_ns is None else gelsight_clock_ns + frame * FRAME_NS)
                        - 2 * FRAME_NS * (frame in early_stamped_frames),
                        "gelsight_link",
                    ),
                    format=gelsight_format,
                    data=np.frombuffer(data, np.uint8),
                )
                put(topic, message, stamp, cut=frame == cut_gelsight_frame and topic == gelsight_topic)
            put(
                camera_topic,
                raw(stamp, colour_encoding, _colour(rng, colour_encoding), frame_id),
                stamp,
            )
            millimetres = rng.integers(300, 600, (CAM_SIZE[1], CAM_SIZE[0]), dtype=np.uint16).astype("<u2")
            result.depth.append(millimetres)
            if depth_encoding == "compressedDepth":
                ok, png = cv2.imencode(".png", millimetres)
                assert ok
                data = np.frombuffer(bytes(12) + png.tobytes(), np.uint8)  # 12-byte header, then PNG
                message = types[compressed](
                    header=header(stamp, frame_id), format="16UC1; compressedDepth png", data=data
                )
                put(depth_topic, message, stamp)
            elif depth_encoding == "32FC1":
                put(depth_topic, raw(stamp, "32FC1", (millimetres / 1000.0).astype("<f4"), frame_id), stamp)
            else:
                put(depth_topic, raw(stamp, depth_encoding, millimetres, frame_id), stamp)
            colour = rng.integers(0, 255, (CAM_SIZE[1], CAM_SIZE[0], 3), dtype=np.uint8)
            for topic, every in extra_cameras:
                if frame % every == 0:
                    put(topic, raw(stamp, "bgr8", colour, "wrist_camera"), stamp)
            if joints and frame % joint_every == 0:
                arm = [f"panda_joint{i}" for i in range(1, 8)]
                swing = [0.3 * np.sin(frame / 20 + i) for i in range(7)]
                names, values = {
                    "width": (["finger_joint"], [width_at(frame)]),
                    "panda": (
                        [*arm, "panda_finger_joint1", "panda_finger_joint2"],
                        [*swing, *[width_at(frame) / 2] * 2],
                    ),
                    "robotiq": (["finger_joint"], [0.8 * (OPEN_M - width_at(frame)) / (OPEN_M - HELD_M)]),
                    "arm": (arm, swing),
                }[joint_layout]
                message = types["sensor_msgs/msg/JointState"](
                    header=header(stamp, ""),
                    name=names,
                    position=np.array(values),
                    velocity=np.zeros(len(values)),
                    effort=np.full(len(values), 2.0),
                )
                put("/joint_states", message, stamp)
            for topic in unmapped:
                put(topic, types["std_msgs/msg/String"](data=f"tf {frame}"), stamp)
            released = [i for i, (_, release) in enumerate(contacts) if frame == release + 3]
            label = None if isinstance(labels, bool) or not released else labels[released[0]]
            if labels and released and (label is not None or isinstance(labels, bool)):
                text = json.dumps(label or {"outcome": "safe", "threshold": 8.0, "object": "kiwi"})
                put("/grasp/label", types["std_msgs/msg/String"](data=text), stamp)
    return result


def _ros1_fields(fields: dict[str, bytes]) -> bytes:
    return b"".join(
        (len(k) + 1 + len(v)).to_bytes(4, "little") + k.encode() + b"=" + v for k, v in fields.items()
    )


def _ros1_record(fields: dict[str, bytes], payload: bytes) -> bytes:
    header = _ros1_fields(fields)
    return len(header).to_bytes(4, "little") + header + len(payload).to_bytes(4, "little") + payload


def cut_like_a_killed_recorder(bag: Path, keep: float, *, chunk_bytes: int = 64 * 1024) -> Path:
    """Rewrite a bag the way a recorder lays it out while it runs (ROS 1: `rosbag record`, each
    connection record in the chunk that first uses it, lz4 chunks; ROS 2: MCAP chunks of
    `chunk_bytes`), then cut it after `keep` of its bytes, index and summary never written."""
    import lz4.frame
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = list(reader.connections)
        messages = [(c, t, bytes(raw)) for c, t, raw in reader.messages()]
    if bag.is_file():
        out = bytearray(b"#ROSBAG V2.0\n")
        header = _ros1_record(
            {"op": b"\x03", "index_pos": bytes(8), "conn_count": bytes(4), "chunk_count": bytes(4)}, b""
        )
        out += header[:-4] + (4096 - len(header)).to_bytes(4, "little") + b" " * (4096 - len(header))
        chunk, seen = bytearray(), set()

        def flush() -> None:
            fields = {"op": b"\x05", "compression": b"lz4", "size": len(chunk).to_bytes(4, "little")}
            out.extend(_ros1_record(fields, lz4.frame.compress(bytes(chunk))))
            chunk.clear()

        for connection, log_ns, raw in messages:
            cid = connection.id.to_bytes(4, "little")
            if connection.id not in seen:
                seen.add(connection.id)
                body = _ros1_fields(
                    {
                        "topic": connection.topic.encode(),
                        "type": connection.msgtype.replace("/msg/", "/").encode(),
                        "md5sum": connection.digest.encode(),
                        "message_definition": connection.msgdef.data.encode(),
                    }
                )
                chunk += _ros1_record({"op": b"\x07", "conn": cid, "topic": connection.topic.encode()}, body)
            stamp = (log_ns // 10**9).to_bytes(4, "little") + (log_ns % 10**9).to_bytes(4, "little")
            chunk += _ros1_record({"op": b"\x02", "conn": cid, "time": stamp}, raw)
            if len(chunk) > chunk_bytes:
                flush()
        flush()
        bag.write_bytes(bytes(out[: int(len(out) * keep)]))
        return bag
    from mcap.writer import CompressionType, Writer

    [file] = sorted(bag.glob("*.mcap"))
    with file.open("wb") as stream:
        writer = Writer(stream, chunk_size=chunk_bytes, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="test")
        channels = {}
        for connection in connections:
            schema = writer.register_schema(connection.msgtype, "ros2msg", connection.msgdef.data.encode())
            channels[connection.id] = writer.register_channel(connection.topic, "cdr", schema)
        for connection, log_ns, raw in messages:
            writer.add_message(channels[connection.id], log_ns, raw, log_ns)
        writer.finish()
    file.write_bytes(file.read_bytes()[: int(file.stat().st_size * keep)])
    return bag
