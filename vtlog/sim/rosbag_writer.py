"""Writer of live-recording bags (``rosbag``): a ROS 1 bag and a ROS 2 bag per recording.

Layout: ``<root>/recording_NNN/recording_ros1.bag`` (``Stores.ROS1_NOETIC``, lz4 chunks) and
``<root>/recording_NNN/recording_ros2/`` (``Stores.ROS2_HUMBLE``, rosbag2 version 9, sqlite3
storage by default, mcap with ``storage="mcap"``). Both bags hold the same messages;
``bag_format`` "ros1" or "ros2" writes only that one (its bytes are those it has beside the other).
Truth keys: ``"recording_NNN#<grasp index>"`` (grasp index from 0 within the recording).

Topics (ROS 1 / ROS 2):

* ``/gelsight/image_raw`` sensor_msgs/msg/Image rgb8 200x150 (ROS 1);
  ``/gelsight/image_raw/compressed`` sensor_msgs/msg/CompressedImage format "png" (ROS 2).
* ``/camera/color/image_raw`` Image bgr8 640x480 (ROS 1);
  ``/camera/color/image_raw/compressed`` CompressedImage format "jpeg" (ROS 2).
* ``/camera/aligned_depth_to_color/image_raw`` Image 16UC1 (mm, little endian) 640x480,
  published at 10 Hz (every third camera frame) during the actions.
* ``/gripper/joint_states`` sensor_msgs/msg/JointState: name ["gripper"], position
  [opening width, m], effort [grip force, N]; 30 Hz over the whole recording.
* ``/gelsight/max_depth`` std_msgs/msg/Float32, px, one per GelSight frame.
* ``/grasp/phase`` std_msgs/msg/String, exactly one of ``pinch_start``, ``pinch_end``,
  ``slide_start``, ``slide_end``, ``grasp_start``, ``grasp_end``, stamped with the first /
  last frame of the action.
* ``/grasp/decision`` String, JSON ``{"threshold": 8.5, "candidates": [4, 5, ..., 16]}``
  (threshold null when the robot decides not to grasp; then no grasp phase and no label),
  0.3 s after slide_end, before grasp_start.
* ``/grasp/label`` String, JSON ``{"outcome": "slip"|"safe"|"damage", "threshold": 8.5,
  "object": "apple"}``, 0.2 s after grasp_end.

Timing: header stamps are capture times (30 Hz frames from a fixed base per recording);
bag (log) time = header stamp + a transport latency of 2-15 ms drawn per message from the
recording's seeded RNG; messages are written in bag-time order. Grasps (default 3 per
recording) are separated by 2 s idle gaps (joint states only). The robot's decision is a
noisy reading of the instance's safe interval (mean of the candidates it predicts safe).
During the grasp the gripper closes until the max depth exceeds the threshold for three
consecutive frames, then holds and lifts.
"""

from __future__ import annotations

import heapq
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vtlog.episode.contract import OUTCOMES, TRUTH_ARRAYS
from vtlog.sim.common import JobResult, encode_image, stream_rng
from vtlog.sim.errors import SimulatorError
from vtlog.sim.grasp import FPS, RenderedAction, Scene, pinch_states, render_grasp, slide_states
from vtlog.sim.objects import draw_instance, object_class
from vtlog.sim.truth import write_npz
from vtlog.sim.writer import (
    BAG_FORMATS,
    DEFAULT_OPTIONS,
    DEFAULT_TACTILE,
    STORAGES,
    TactileOptions,
    WriterOptions,
)

KIND_KEY = 3
GRASPS_PER_RECORDING = 3
BASE_TIME_NS = 1_700_000_000 * 10**9
IDLE_GAP_S = 2.0
OPEN_WIDTH_M = 0.085
ROS1_BAG = "recording_ros1.bag"
ROS2_BAG = "recording_ros2"

TOPICS_ROS1 = {
    "gelsight": ("/gelsight/image_raw", "sensor_msgs/msg/Image"),
    "camera": ("/camera/color/image_raw", "sensor_msgs/msg/Image"),
}
TOPICS_ROS2 = {
    "gelsight": ("/gelsight/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
    "camera": ("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
}
TOPICS_COMMON = {
    "depth": ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image"),
    "joints": ("/gripper/joint_states", "sensor_msgs/msg/JointState"),
    "max_depth": ("/gelsight/max_depth", "std_msgs/msg/Float32"),
    "phase": ("/grasp/phase", "std_msgs/msg/String"),
    "decision": ("/grasp/decision", "std_msgs/msg/String"),
    "label": ("/grasp/label", "std_msgs/msg/String"),
}
FRAME_IDS = {
    "gelsight": "gelsight",
    "camera": "camera_color_optical_frame",
    "depth": "camera_color_optical_frame",
}


def _checked(what: str, value: str, choices: Sequence[str]) -> str:
    """`value` if it is one of `choices`, else SimulatorError naming `what` and the choices."""
    if value not in choices:
        raise SimulatorError(f"unknown {what} {value!r}; choose one of {', '.join(choices)}")
    return value


@dataclass(frozen=True)
class RecordingJob:
    """One recording of several grasps."""

    recording: int
    grasps: tuple[tuple[int, str], ...]
    """(global grasp index, class name) per grasp."""
    seed: int
    storage: str = "sqlite3"
    tactile: TactileOptions = DEFAULT_TACTILE
    bag_format: str = "both"

    @property
    def name(self) -> str:
        return f"recording_{self.recording:03d}"

    @property
    def bags(self) -> list[str]:
        """The bags this recording writes, relative to the dataset root."""
        names = {"ros1": [ROS1_BAG], "ros2": [ROS2_BAG], "both": [ROS1_BAG, ROS2_BAG]}[self.bag_format]
        return [f"{self.name}/{name}" for name in names]


def plan(
    classes: list[str], episodes: int, seed: int, options: WriterOptions = DEFAULT_OPTIONS
) -> list[RecordingJob]:
    """Recordings of up to three grasps; classes cycle over the global grasp index."""
    storage = _checked("ROS 2 storage", options.storage, STORAGES)
    bag_format = _checked("bag format", options.bag_format, BAG_FORMATS)
    jobs = []
    for r in range(math.ceil(episodes / GRASPS_PER_RECORDING)):
        indices = range(r * GRASPS_PER_RECORDING, min((r + 1) * GRASPS_PER_RECORDING, episodes))
        grasps = tuple((i, classes[i % len(classes)]) for i in indices)
        jobs.append(RecordingJob(r, grasps, seed, storage, options.tactile, bag_format))
    return jobs


@dataclass(order=True)
class _Message:
    log_ns: int
    order: int
    key: str
    payload: Any
    stamp_ns: int


class _BagPair:
    """The recording's bag writers (ROS 1, ROS 2 or both) behind one reorder buffer (latencies
    may swap neighbouring messages). The buffer and the RNG do not depend on which bags are
    written, so a bag's bytes are the same alone or beside the other."""

    def __init__(self, folder: Path, storage: str, bag_format: str, rng: np.random.Generator) -> None:
        self.rng = rng
        self.ts1 = get_typestore(Stores.ROS1_NOETIC)
        self.ts2 = get_typestore(Stores.ROS2_HUMBLE)
        self.ros1: Ros1Writer | None = None
        self.ros2: Ros2Writer | None = None
        self.conn1: dict[str, Any] = {}
        self.conn2: dict[str, Any] = {}
        if bag_format in ("both", "ros1"):
            self.ros1 = Ros1Writer(folder / ROS1_BAG)
            self.ros1.set_compression(Ros1Writer.CompressionFormat.LZ4)
            self.ros1.open()
            for key, (topic, msgtype) in {**TOPICS_ROS1, **TOPICS_COMMON}.items():
                self.conn1[key] = self.ros1.add_connection(topic, msgtype, typestore=self.ts1)
        if bag_format in ("both", "ros2"):
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.ros2 = Ros2Writer(folder / ROS2_BAG, version=9, storage_plugin=plugin)
            self.ros2.open()
            for key, (topic, msgtype) in {**TOPICS_ROS2, **TOPICS_COMMON}.items():
                self.conn2[key] = self.ros2.add_connection(topic, msgtype, typestore=self.ts2)
        self.heap: list[_Message] = []
        self.order = 0
        self.seq: dict[str, int] = {}

    def publish(self, key: str, stamp_ns: int, payload: Any) -> None:
        """Queue a message; everything logged before this capture time is final and written."""
        latency = int(self.rng.integers(2_000_000, 15_000_001))
        self.order += 1
        heapq.heappush(self.heap, _Message(stamp_ns + latency, self.order, key, payload, stamp_ns))
        while self.heap and self.heap[0].log_ns < stamp_ns:
            self._write(heapq.heappop(self.heap))

    def close(self) -> None:
        while self.heap:
            self._write(heapq.heappop(self.heap))
        for writer in (self.ros1, self.ros2):
            if writer is not None:
                writer.close()

    def _header(self, ts: Typestore, key: str, stamp_ns: int, ros1: bool) -> Any:
        time_cls = ts.types["builtin_interfaces/msg/Time"]
        header_cls = ts.types["std_msgs/msg/Header"]
        stamp = time_cls(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        frame_id = FRAME_IDS.get(key, "gripper")
        if ros1:
            seq = self.seq.get(key, 0)
            self.seq[key] = seq + 1
            return header_cls(seq=seq, stamp=stamp, frame_id=frame_id)
        return header_cls(stamp=stamp, frame_id=frame_id)

    def _write(self, msg: _Message) -> None:
        if self.ros1 is not None:
            self.ros1.write(self.conn1[msg.key], msg.log_ns, self._serialize(msg, ros1=True))
        if self.ros2 is not None:
            self.ros2.write(self.conn2[msg.key], msg.log_ns, self._serialize(msg, ros1=False))

    def _serialize(self, msg: _Message, *, ros1: bool) -> bytes:
        ts = self.ts1 if ros1 else self.ts2
        key, payload = msg.key, msg.payload
        types = ts.types
        if key in ("gelsight", "camera"):
            image: np.ndarray[Any, np.dtype[np.uint8]] = payload
            header = self._header(ts, key, msg.stamp_ns, ros1)
            if ros1:
                pixels = cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if key == "gelsight" else image
                out = types["sensor_msgs/msg/Image"](
                    header=header,
                    height=pixels.shape[0],
                    width=pixels.shape[1],
                    encoding="rgb8" if key == "gelsight" else "bgr8",
                    is_bigendian=0,
                    step=pixels.shape[1] * 3,
                    data=np.ascontiguousarray(pixels).reshape(-1),
                )
            else:
                ext, fmt = (".png", "png") if key == "gelsight" else (".jpg", "jpeg")
                data = np.frombuffer(encode_image(image, ext), np.uint8)
                out = types["sensor_msgs/msg/CompressedImage"](header=header, format=fmt, data=data)
            typename = "sensor_msgs/msg/Image" if ros1 else "sensor_msgs/msg/CompressedImage"
        elif key == "depth":
            depth = np.ascontiguousarray(payload.astype("<u2"))
            out = types["sensor_msgs/msg/Image"](
                header=self._header(ts, key, msg.stamp_ns, ros1),
                height=depth.shape[0],
                width=depth.shape[1],
                encoding="16UC1",
                is_bigendian=0,
                step=depth.shape[1] * 2,
                data=depth.view(np.uint8).reshape(-1),
            )
            typename = "sensor_msgs/msg/Image"
        elif key == "joints":
            width_m, force_n = payload
            out = types["sensor_msgs/msg/JointState"](
                header=self._header(ts, key, msg.stamp_ns, ros1),
                name=["gripper"],
                position=np.array([width_m], np.float64),
                velocity=np.zeros(0, np.float64),
                effort=np.array([force_n], np.float64),
            )
            typename = "sensor_msgs/msg/JointState"
        elif key == "max_depth":
            out = types["std_msgs/msg/Float32"](data=float(payload))
            typename = "std_msgs/msg/Float32"
        else:
            out = types["std_msgs/msg/String"](data=str(payload))
            typename = "std_msgs/msg/String"
        return bytes(ts.serialize_ros1(out, typename) if ros1 else ts.serialize_cdr(out, typename))


def _frame_ns(t0_ns: int, index: int) -> int:
    return t0_ns + round(index * 1e9 / FPS)


def _decide(
    candidates: Sequence[float], slip: float, damage: float | None, rng: np.random.Generator
) -> float | None:
    """The robot's decision: mean of the candidates a noisy predictor calls safe."""
    noise = rng.normal(0.0, 0.6, len(candidates))
    upper = math.inf if damage is None else damage
    safe = [c for c, e in zip(candidates, noise, strict=True) if slip <= c + e <= upper]
    return round(float(np.mean(safe)), 2) if safe else None


def _publish_action(
    bags: _BagPair, action: RenderedAction, t0_ns: int, start: str, end: str
) -> tuple[int, list[int]]:
    stamps = [_frame_ns(t0_ns, i) for i in range(len(action.camera))]
    bags.publish("phase", stamps[0], start)
    for i, stamp in enumerate(stamps):
        state = action.states[i]
        bags.publish("joints", stamp, (state.opening_mm / 1000.0, state.force_n))
        bags.publish("camera", stamp, action.camera[i])
        bags.publish("gelsight", stamp, action.gelsight[i])
        bags.publish("max_depth", stamp, action.max_depth[i])
        depth = action.camera_depth[i]
        if depth is not None:
            bags.publish("depth", stamp, depth)
    bags.publish("phase", stamps[-1], end)
    return stamps[-1], stamps


def _idle(bags: _BagPair, t0_ns: int, seconds: float, width_m: float) -> int:
    frames = round(seconds * FPS)
    for i in range(1, frames + 1):
        bags.publish("joints", _frame_ns(t0_ns, i), (width_m, 0.0))
    return _frame_ns(t0_ns, frames + 1)


def run(job: RecordingJob, root: Path) -> JobResult:
    """Simulate and write one recording (both bags) and its depth maps."""
    rng = stream_rng(job.seed, KIND_KEY, job.recording)
    folder = root / job.name
    folder.mkdir(parents=True, exist_ok=True)
    setup_seed = int(rng.integers(0, 2**31 - 1))
    bags = _BagPair(folder, job.storage, job.bag_format, rng)
    result = JobResult()
    now = BASE_TIME_NS + job.recording * 3600 * 10**9
    try:
        now = _idle(bags, now, 0.5, OPEN_WIDTH_M)
        for local, (index, class_name) in enumerate(job.grasps):
            grasp_rng = stream_rng(job.seed, KIND_KEY, 1000 + index)
            inst = draw_instance(object_class(class_name), grasp_rng)
            scene = Scene(inst, grasp_rng, setup_seed=setup_seed, tactile=job.tactile)
            pinch = scene.render("pinch", pinch_states(inst, grasp_rng, scene.contact_centre), depth_every=3)
            slide = scene.render("slide", slide_states(inst, grasp_rng, scene.contact_centre), depth_every=3)
            end_ns, pinch_stamps = _publish_action(bags, pinch, now, "pinch_start", "pinch_end")
            now = _idle(bags, end_ns, 0.5, OPEN_WIDTH_M)
            end_ns, slide_stamps = _publish_action(bags, slide, now, "slide_start", "slide_end")
            threshold = _decide(inst.grid, inst.slip_limit, inst.damage_limit, grasp_rng)
            decision_ns = end_ns + 300_000_000
            bags.publish(
                "decision", decision_ns, json.dumps({"threshold": threshold, "candidates": inst.grid})
            )
            record: dict[str, Any] = {
                "class": inst.class_name,
                "category": inst.category,
                "class_index": object_class(class_name).class_index,
                "instance": inst.to_json(),
                "safe_interval": list(inst.safe_interval),
                "threshold": threshold,
                "candidates": inst.grid,
                "bags": job.bags,
                "stamps_ns": {
                    "pinch": [pinch_stamps[0], pinch_stamps[-1]],
                    "slide": [slide_stamps[0], slide_stamps[-1]],
                },
                "max_depth": {"pinch": pinch.max_depth, "slide": slide.max_depth},
            }
            arrays: dict[str, Any] = {
                "pinch_depth": pinch.depth_maps.astype(np.float16),
                "slide_depth": slide.depth_maps.astype(np.float16),
            }
            now = _idle(bags, decision_ns, 0.2, OPEN_WIDTH_M)
            if threshold is not None:
                grasp = render_grasp(scene, grasp_rng, threshold)
                end_ns, grasp_stamps = _publish_action(bags, grasp, now, "grasp_start", "grasp_end")
                status = inst.outcome(threshold)
                label = {"outcome": OUTCOMES[status], "threshold": threshold, "object": inst.class_name}
                bags.publish("label", end_ns + 200_000_000, json.dumps(label))
                record.update(outcome=OUTCOMES[status], status=status)
                record["stamps_ns"]["grasp"] = [grasp_stamps[0], grasp_stamps[-1]]
                record["max_depth"]["grasp"] = grasp.max_depth
                arrays["grasp_depth"] = grasp.depth_maps.astype(np.float16)
                now = end_ns
            else:
                record.update(outcome=None, status=None)
            key = f"{job.name}#{local}"
            path = f"{TRUTH_ARRAYS}/{job.name}/grasp_{local}.npz"
            write_npz(root / path, arrays)
            record["arrays"] = path
            result.truth[key] = record
            now = _idle(bags, now, IDLE_GAP_S, OPEN_WIDTH_M)
    finally:
        bags.close()
    return result


def finish(results: list[JobResult], root: Path) -> None:
    """Bags need no index file."""
