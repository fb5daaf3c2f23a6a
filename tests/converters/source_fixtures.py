"""Small hand-made source datasets and bags (tiny images, so tests take seconds)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

TINY = (24, 18)  # width, height


def image_bytes(seed: int, ext: str, size: tuple[int, int] = TINY) -> bytes:
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    ok, buffer = cv2.imencode(ext, pixels)
    assert ok
    return buffer.tobytes()


def make_fruit_dataset(root: Path, fruits: dict[str, int] | None = None, frames: int = 30) -> Path:
    """<root>/<fruit>/labels.txt and <sample>/{Grasping,Sliding}/{RealSense,Gelsight}/*.png."""
    fruits = fruits or {"apple": 2, "lemon": 1}
    seed = 0
    for fruit, samples in fruits.items():
        lines = []
        for sample in range(samples):
            name = f"{sample + 1}"
            for action in ("Grasping", "Sliding"):
                for sensor in ("RealSense", "Gelsight"):
                    folder = root / fruit / name / action / sensor
                    folder.mkdir(parents=True)
                    for index in range(frames):
                        seed += 1
                        (folder / f"{index:04d}.png").write_bytes(image_bytes(seed, ".png"))
            lines.append(f"{name} {sample % 3} {4 + sample * 0.5:g}")
        (root / fruit / "labels.txt").write_text("\n".join(lines) + "\n")
    return root


def make_li_dataset(root: Path, objects: dict[str, list[int]] | None = None) -> Path:
    """objectNNN_result.dat + objectNNN/<width>_mm/{external,gelsight,gelsight_lab}_imgw...jpg."""
    objects = objects or {"object001": [6700, 6680], "object002": [6500]}
    seed = 0
    for obj, widths in objects.items():
        lines = []
        for number, width in enumerate(widths):
            width_id = f"{width // 100:03d}_{width % 100:02d}"
            key = 1000 * (number + 1)
            folder = root / obj / f"{width_id}_mm"
            folder.mkdir(parents=True)
            for frame in range(key - 5, key + 16):
                for stream in ("external", "gelsight", "gelsight_lab"):
                    seed += 1
                    name = f"{stream}_imgw{width_id}_s01_{frame:08d}.jpg"
                    (folder / name).write_bytes(image_bytes(seed, ".jpg"))
            text, numeric = ("fail", 0) if number % 2 == 0 else ("ok", 1)
            lines.append(f"{width / 100:g} {text} {numeric} {key - 100} {key + 100} {key} {width_id} _s01_")
        (root / f"{obj}_result.dat").write_text("\n".join(lines))  # no trailing newline, like the real files
    return root


def _header(ts: object, ns: int, ros1: bool) -> object:
    time_type = ts.types["builtin_interfaces/msg/Time"]  # type: ignore[attr-defined]
    header_type = ts.types["std_msgs/msg/Header"]  # type: ignore[attr-defined]
    stamp = time_type(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    if ros1:
        return header_type(seq=0, stamp=stamp, frame_id="f")
    return header_type(stamp=stamp, frame_id="f")


def make_bag(
    path: Path,
    *,
    storage: str = "ros1",
    grasps: int = 2,
    compressed: bool = False,
    frames_per_phase: int = 4,
    extra_topics: dict[str, str] | None = None,
    gelsight_topic: str | None = None,
) -> dict[str, list[tuple[int, int, bytes]]]:
    """Write a bag with `grasps` grasps (pinch, slide, grasp, label); returns, per source
    topic, (header stamp, bag time, payload bytes) of every image written."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: object = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    types = ts.types
    gel_topic = gelsight_topic or ("/gelsight/image_raw/compressed" if compressed else "/gelsight/image_raw")
    cam_topic = "/camera/color/image_raw/compressed" if compressed else "/camera/color/image_raw"
    topics = {
        gel_topic: "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image",
        cam_topic: "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image",
        "/camera/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
        "/gripper/joint_states": "sensor_msgs/msg/JointState",
        "/gelsight/max_depth": "std_msgs/msg/Float32",
        "/grasp/phase": "std_msgs/msg/String",
        "/grasp/label": "std_msgs/msg/String",
        "/grasp/decision": "std_msgs/msg/String",
        **(extra_topics or {}),
    }
    written: dict[str, list[tuple[int, int, bytes]]] = {
        gel_topic: [],
        cam_topic: [],
        "/camera/aligned_depth_to_color/image_raw": [],
    }
    rng = np.random.default_rng(0)
    with writer as w:  # type: ignore[attr-defined]
        conns = {t: w.add_connection(t, m, typestore=ts) for t, m in topics.items()}

        def put(topic: str, msg: object, bag_ns: int) -> None:
            w.write(conns[topic], bag_ns, serialize(msg, topics[topic]))

        def string(text: str) -> object:
            return types["std_msgs/msg/String"](data=text)

        t = 1_700_000_000_000_000_000
        step = 33_000_000
        outcomes = ["slip", "safe", "damage"]
        for grasp in range(grasps):
            for phase in ("pinch", "slide", "grasp"):
                put("/grasp/phase", string(f"{phase}_start"), t)
                t += 1_000_000
                for _ in range(frames_per_phase):
                    stamp, bag_ns = t, t + 5_000_000  # received 5 ms after capture
                    for topic, fmt in ((gel_topic, "png"), (cam_topic, "jpeg")):
                        if compressed:
                            data = image_bytes(int(rng.integers(1 << 30)), ".png" if fmt == "png" else ".jpg")
                            msg = types["sensor_msgs/msg/CompressedImage"](
                                header=_header(ts, stamp, ros1),
                                format=fmt,
                                data=np.frombuffer(data, np.uint8),
                            )
                        else:
                            data = rng.integers(0, 255, 8 * 6 * 3, dtype=np.uint8).tobytes()
                            msg = types["sensor_msgs/msg/Image"](
                                header=_header(ts, stamp, ros1),
                                height=6,
                                width=8,
                                encoding="rgb8" if topic == gel_topic else "bgr8",
                                is_bigendian=0,
                                step=24,
                                data=np.frombuffer(data, np.uint8),
                            )
                        put(topic, msg, bag_ns)
                        written[topic].append((stamp, bag_ns, data))
                    depth = rng.integers(300, 600, (6, 8), dtype=np.uint16).astype("<u2").tobytes()
                    put(
                        "/camera/aligned_depth_to_color/image_raw",
                        types["sensor_msgs/msg/Image"](
                            header=_header(ts, stamp, ros1),
                            height=6,
                            width=8,
                            encoding="16UC1",
                            is_bigendian=0,
                            step=16,
                            data=np.frombuffer(depth, np.uint8),
                        ),
                        bag_ns,
                    )
                    written["/camera/aligned_depth_to_color/image_raw"].append((stamp, bag_ns, depth))
                    put(
                        "/gripper/joint_states",
                        types["sensor_msgs/msg/JointState"](
                            header=_header(ts, stamp, ros1),
                            name=["w"],
                            position=np.array([0.05]),
                            velocity=np.array([0.0]),
                            effort=np.array([3.0]),
                        ),
                        bag_ns,
                    )
                    put("/gelsight/max_depth", types["std_msgs/msg/Float32"](data=5.0), bag_ns)
                    t += step
                put("/grasp/phase", string(f"{phase}_end"), t)
                t += 1_000_000
                if phase == "slide":
                    put(
                        "/grasp/decision", string(json.dumps({"threshold": 8.5, "candidates": [4.0, 8.5]})), t
                    )
                    t += 1_000_000
            put(
                "/grasp/label",
                string(json.dumps({"outcome": outcomes[grasp % 3], "threshold": 8.5, "object": "apple"})),
                t,
            )
            t += 500_000_000
    return written
