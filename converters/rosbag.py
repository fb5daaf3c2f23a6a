"""Live recordings (`rosbag`): ROS 1 `.bag` and ROS 2 bags (sqlite3 or mcap storage), read
with `rosbags` (no ROS install), design/datasets.md section 3.

A recording may hold several grasps, found by `split` (`--split`):

* `phase`: each episode spans `pinch_start` (or the first `*_start` after the previous grasp)
  up to `grasp_end` plus the label published after it;
* `label`: each label closes one episode;
* `gripper`: each closing-to-opening of the gripper's JointState width is one grasp;
* `contact`: each tactile contact (GelSight frames against the no-contact frame, onset to
  release) is one grasp;
* `none`: the whole bag is one episode;
* `auto` (the default): the first of phase, label, gripper, contact the bag supports.

Where the bag publishes no phases, the pinch and the slide follow the paper's protocol from
tactile contact onset (`converters.grasp_finder`), and the episode's metadata says how each
boundary was found (`inferred`). Header stamps become capture times, bag receive times log
times. Raw images keep their bytes and encoding (foxglove.RawImage), compressed ones stay
CompressedImage with their bytes (`converters.ros_images`); every image keeps the recording's
frame_id, and the metadata's `sensors` names the contract sensor beside it. Further GelSights
and cameras named in the topic map get their own channels; topics with no role, and messages
outside every grasp, are counted in the conversion summary.
"""

from __future__ import annotations

import json
import math
import statistics
import struct
from bisect import bisect_left, bisect_right
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag1
from rosbags.typesys import Stores, get_typestore
from tqdm import tqdm

from converters.bag_files import (
    MCAP_MAGIC,
    MCAP_SMALLEST_CHUNK,
    CheckedReader,
    bag_of_file,
    bag_reader,
    is_ros2_bag,
    salvage_reads,
    storage_of,
    unmerged_log_hint,
)
from converters.bag_salvage import SalvagedBag, describe_salvage, ros1_chunk_compression
from converters.base import (
    IGNORED_ROOT_NAMES,
    ConvertedEpisode,
    EpisodeSource,
    StreamShapes,
    safe_name,
)
from converters.errors import SourceFormatError
from converters.grasp_finder import (
    GRIPPER_MIN_RANGE_M,
    PROTOCOL_FRAMES,
    REFERENCE_FRAMES,
    ContactSignal,
    ContactTracker,
    Span,
    choose_gripper_joints,
    grey_small,
    gripper_spans,
    gripper_width,
    protocol_phases,
)
from converters.ros_images import StoredImage, pixels, stored_image
from converters.source_report import (
    GAP_FACTOR,
    SourceReport,
    StreamTiming,
    counted,
    largest_pairing_error_ns,
    stream_timing,
)
from converters.topic_map import (
    COMPRESSED,
    IMAGE,
    SPLITS,
    TopicMap,
    extra_sensor_topic,
    load_topic_map,
    role_types,
)
from vtlog.episode import EpisodeWriter, contract, messages
from vtlog.gelsight.depth import Calibration, DepthEstimator

NAME = "rosbag"
SEARCH_DEPTH = 3  # folder levels searched for bags below a source folder
ROLE_TOPICS = {
    "gelsight": contract.GELSIGHT_IMAGE,
    "camera_color": contract.REALSENSE_COLOR,
    "camera_depth": contract.REALSENSE_DEPTH,
    "gripper_state": contract.GRIPPER_STATE,
    "max_depth": contract.GELSIGHT_MAX_DEPTH,
    "phase": contract.GRASP_PHASE,
    "label": contract.GRASP_LABEL,
    "decision": contract.ROBOT_DECISION,
}
PHASE_EVENTS = {f"{p}_{edge}" for p in contract.PHASES for edge in ("start", "end")}
# A phase event (std_msgs/String, no header) carries only its bag time, which lags the moment it
# marks by the transport latency; image stamps are capture times. Frames captured up to this
# long before an event's bag time still belong to the phase it starts (less than a 30 Hz period).
PHASE_SLACK_NS = 25_000_000
EVENT_ROLES = frozenset({"phase", "label", "decision"})  # std_msgs/String events, no header
# A stream whose header stamps sit this far from its bag times is stamped by another clock (sim
# time, a device's boot clock) than the recorder's: its capture times are then its bag times,
# or its frames could not be paired with the others' nor placed in their phases.
OTHER_CLOCK_NS = 5_000_000_000
HEADER_TYPES = frozenset({IMAGE, COMPRESSED, "sensor_msgs/msg/JointState"})  # a Header first


def _is_ros2_bag(path: Path) -> bool:
    return is_ros2_bag(path)  # metadata.yaml, or storage files a killed recorder left without one


def _is_bag(path: Path) -> bool:
    return (path.is_file() and path.suffix == ".bag") or _is_ros2_bag(path)


def _bags(src: Path) -> list[Path]:
    if _is_bag(src):
        return [src]
    folder = bag_of_file(src)  # a bag folder's storage file or metadata.yaml, passed by itself
    if folder is not None:
        return [folder]
    found: list[Path] = []
    if src.is_dir():
        _find_bags(src, SEARCH_DEPTH, found)
    return found


bags_below = _bags


def bag_root(src: Path) -> Path:
    """The folder a source's bags are named from: `src` itself, or the folder of a lone bag (also
    when given as one of its files, or as `.` from inside it: the bag's name and dataset do not
    depend on how it was passed)."""
    bag = bag_of_file(src.resolve()) or src.resolve()
    return bag if bag.is_dir() and not _is_bag(bag) else bag.parent


def episode_stems(bags: list[Path], root: Path) -> dict[Path, str]:
    """The name each bag's episodes start with: its own name where no other bag below the root
    has the same one; else its path below the root (labs keep a `recording/` or `rosbag2/` per
    session folder, and two sessions must not claim the same episode files), and where a ROS 1
    `run.bag` sits beside a ROS 2 `run/`, its format as well."""

    def unique(names: dict[Path, str], longer: Callable[[Path], str]) -> dict[Path, str]:
        counts = Counter(names.values())
        return {bag: name if counts[name] == 1 else longer(bag) for bag, name in names.items()}

    by_path = unique(
        {bag: safe_name(bag.stem) for bag in bags},
        lambda bag: safe_name("_".join((*bag.relative_to(root).parent.parts, bag.stem))),
    )
    return unique(by_path, lambda bag: f"{by_path[bag]}_{'ros1' if bag.is_file() else 'ros2'}")


def _bag_format(bag: Path) -> str:
    """'ROS 1 bag, lz4 chunks' or 'ROS 2 bag, mcap storage, zstd file compression'."""
    other = storage_of(bag)  # not a bag at all, or a ROS 2 bag without metadata.yaml
    if other:
        return other
    if bag.is_file():
        compression = ros1_chunk_compression(bag)
        return "ROS 1 bag" + (f", {compression} chunks" if compression else "")
    try:
        document = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))
        info = document["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return "ROS 2 bag (metadata.yaml unreadable)"
    text = f"ROS 2 bag, {info.get('storage_identifier', '?')} storage"
    if info.get("compression_format"):
        text += f", {info['compression_format']} {str(info.get('compression_mode', '')).lower()} compression"
    return text


def _timing_problems(timing: StreamTiming) -> list[str]:
    """What a stream's timing shows to be wrong or worth knowing before converting it."""
    problems: list[str] = []
    if timing.role is None:
        return problems
    if timing.gaps:
        problems.append(
            f"{timing.topic}: {counted(timing.gaps, 'gap')} over {GAP_FACTOR:g}x its median interval, "
            f"the largest {timing.largest_gap_ms:.1f} ms"
        )
    if timing.stamps_backwards:
        problems.append(
            f"{timing.topic}: {timing.stamps_backwards} header stamps earlier than the one before"
        )
    if timing.stamp_offset_ms is not None and timing.stamp_offset_ms < 0:
        problems.append(
            f"{timing.topic}: header stamps are {-timing.stamp_offset_ms:.1f} ms after bag time "
            "(the sensor's clock runs ahead of the recorder's)"
        )
    return problems


def _find_bags(folder: Path, depth: int, found: list[Path]) -> None:
    # Depth-limited: detection must stay cheap on image datasets with 100,000 files.
    for child in sorted(folder.iterdir()):
        if child.name in IGNORED_ROOT_NAMES or child.name.startswith("."):
            continue
        if _is_bag(child):
            found.append(child)
        elif depth > 1 and child.is_dir():
            _find_bags(child, depth - 1, found)


def _stamp(message: Any, fallback: int) -> int:
    header = getattr(message, "header", None)
    if header is None:
        return fallback
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns or fallback


def _open(bag: Path, salvage: bool = False) -> AnyReader | SalvagedBag:
    """The bag opened for reading, a ROS 2 bag's storage checked against its metadata.yaml
    (`bag_files`); with `salvage`, a bag that does not open (cut short) is read for its complete
    messages instead, and one whose storage lost messages for what it holds. SourceFormatError
    says what to run otherwise."""
    reader = bag_reader(bag, salvage, get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as err:  # rosbags raises its own families per storage
        reason = str(err).rstrip(".")
        if not salvage or not salvage_reads(bag):
            # Offer --salvage only where it reads something (ROS 1, MCAP; not a damaged sqlite3).
            offer = "; or pass --salvage to convert its complete messages" if salvage_reads(bag) else ""
            cannot = "; --salvage cannot read a sqlite3 database that does not open" if salvage else ""
            raise SourceFormatError(
                f"cannot open bag: {reason}{_damaged_bag_hint(bag)}{offer}{cannot}", path=bag
            ) from err
        salvaged = SalvagedBag(bag)
        salvaged.open()
        return salvaged
    if isinstance(reader, CheckedReader):
        reader.check()  # a ROS 2 bag: what its storage lost of what metadata.yaml lists
    return reader


def _damaged_bag_hint(bag: Path) -> str:
    """What to run on a bag that does not open: most often a recording cut short (the recorder
    was killed, the disk filled), whose index or end was never written."""
    if bag.is_file():
        return (
            ". A ROS 1 bag cut short has no index: `rosbag reindex` rebuilds it (ROS 1 tools), "
            "then convert the reindexed bag"
        )
    unmerged = unmerged_log_hint(bag)  # the database's tables may be in its log alone
    if unmerged:
        return unmerged
    storages = {p.suffix for p in bag.iterdir() if p.is_file()}
    if ".mcap" in storages or any(bag.glob("*.mcap.zstd")):
        files = sorted(bag.glob("*.mcap"))
        if files and all(f.stat().st_size <= MCAP_SMALLEST_CHUNK for f in files):
            sizes = ", ".join(f"{f.name} is {f.stat().st_size} bytes" for f in files)
            return f". {sizes}: the recorder wrote no message, there is nothing to recover"
        cut = [f.name for f in files if not _ends_as_mcap(f)] or ["FILE"]
        first = (
            "`zstd -d FILE.mcap.zstd` (rosbag2's file compression), then " if ".mcap" not in storages else ""
        )
        return (
            f". An MCAP bag cut short has no summary: {first}`mcap recover {cut[0]} -o FIXED.mcap` (the "
            f"mcap CLI) keeps every complete chunk; put FIXED.mcap in place of {cut[0]}, rebuild "
            "metadata.yaml with `ros2 bag reindex DIR` (its message counts change), and convert again"
        )
    return (
        ". A sqlite3 bag cut short has a damaged database: `sqlite3 FILE.db3 .recover | sqlite3 FIXED.db3` "
        "salvages its rows, and `ros2 bag reindex DIR` rebuilds metadata.yaml"
    )


def _ends_as_mcap(path: Path) -> bool:
    """Whether an MCAP file ends with its closing magic (one cut short does not)."""
    size = path.stat().st_size
    if size < len(MCAP_MAGIC):
        return False
    with path.open("rb") as stream:
        stream.seek(size - len(MCAP_MAGIC))
        return stream.read() == MCAP_MAGIC


@dataclass(frozen=True)
class _Window:
    """One grasp of a bag as planned: its bag-time span and, where the bag does not publish its
    phases, the capture time of the GelSight frame the pinch starts at and how each boundary
    was found."""

    start_ns: int
    end_ns: int
    object: str
    problem: str | None
    onset_ns: int | None = None
    inferred: dict[str, str] | None = None
    ends_with_recording: bool = False  # the gripper still closed, or in contact, at the end


@dataclass
class _Scan:
    """What one pass over a bag's role topics gathered for planning."""

    events: list[tuple[str, int, str]] = field(default_factory=list)
    log_times: dict[str, list[int]] = field(default_factory=dict)
    joint_log: list[int] = field(default_factory=list)
    joint_width: list[float] = field(default_factory=list)
    gripper_joints: tuple[str, ...] = ()  # whose summed position is the width (grasp_finder)
    gripper_problem: str | None = None  # why no joint could be chosen
    gripper_closing_rises: bool = False  # the joint is an angle that grows as it closes
    gel_log: list[int] = field(default_factory=list)
    gel_capture: list[int] = field(default_factory=list)
    stamps: dict[str, list[int]] = field(default_factory=dict)  # header stamps (0: none) by topic
    bag_time_topics: dict[str, str] = field(default_factory=dict)  # capture = bag time, and why
    contact: ContactTracker = field(default_factory=ContactTracker)


@dataclass(frozen=True)
class RosbagConverter:
    """`rosbag`: one episode per grasp of a recording."""

    topic_map: TopicMap = field(default_factory=TopicMap)
    name: str = NAME
    description: str = "a ROS 1 .bag file, a ROS 2 bag folder (metadata.yaml), or a folder of them"
    split: str = "auto"
    salvage: bool = False
    gelsight_calibration: str | None = None  # calibration JSON (vtlog calibrate gelsight)

    def with_topic_map(self, path: Path) -> RosbagConverter:
        """This converter with the roles of a YAML topic map."""
        return replace(self, topic_map=load_topic_map(path))

    def with_split(self, split: str) -> RosbagConverter:
        """This converter finding grasps by `split` (one of SPLITS)."""
        if split not in SPLITS:
            raise SourceFormatError(f"unknown --split {split!r}; choose one of {', '.join(SPLITS)}")
        return replace(self, split=split)

    def with_gelsight_calibration(self, path: Path) -> RosbagConverter:
        """This converter estimating GelSight depth with the calibration at `path` (checked now)."""
        Calibration.load(path)
        return replace(self, gelsight_calibration=str(path.resolve()))

    def with_salvage(self, salvage: bool) -> RosbagConverter:
        """This converter reading the complete messages of bags cut short (when `salvage`)."""
        return replace(self, salvage=salvage)

    def detect(self, path: Path) -> bool:
        """A bag, or a folder holding bags."""
        return bool(_bags(path))

    def plan(self, src: Path) -> list[EpisodeSource]:
        """One EpisodeSource per grasp; a bag that cannot be read is one failing entry."""
        bags = _bags(src)
        if not bags:
            raise SourceFormatError("holds no .bag file or ROS 2 bag folder", path=src)
        root = bag_root(src)
        bags = [bag.resolve() for bag in bags]
        stems = episode_stems(bags, root)
        planned: list[EpisodeSource] = []
        for bag in bags:
            relative = bag.relative_to(root).as_posix()
            files = (
                tuple(p.relative_to(root).as_posix() for p in sorted(bag.iterdir()) if p.is_file())
                if bag.is_dir()
                else (relative,)
            )
            base: dict[str, Any] = {
                "format": NAME,
                "root": str(root),
                "dataset": safe_name(root.name),
                "kind": "grasp",
            }
            try:
                plan = self.bag_plan(bag, relative)
            except SourceFormatError as err:
                planned.append(
                    EpisodeSource(
                        **base,
                        object=contract.UNKNOWN_OBJECT,
                        episode_id=stems[bag],
                        source=relative,
                        files=files,
                        problem=str(err),
                    )
                )
                continue
            for index, window in enumerate(plan.windows):
                details = {
                    "start_ns": str(window.start_ns),
                    "end_ns": str(window.end_ns),
                    "roles": json.dumps(plan.roles, sort_keys=True),
                    "grasp_index": str(index),
                    "grasp_split": plan.strategy,
                    "bag_summary": plan.summary,
                }
                if plan.gripper_joints and "gripper_state" in plan.roles:
                    details["gripper_joints"] = json.dumps(plan.gripper_joints)
                    details["gripper_width"] = " + ".join(plan.gripper_joints) + (
                        " (a joint angle that rises as the gripper closes, stored as recorded in width_m)"
                        if plan.gripper_closing_rises
                        else ""
                    )
                if plan.bag_time_topics:
                    details["bag_time_topics"] = json.dumps(plan.bag_time_topics, sort_keys=True)
                if window.inferred is not None:
                    details["inferred"] = json.dumps(window.inferred, sort_keys=True)
                    details["onset_ns"] = str(window.onset_ns)
                planned.append(
                    EpisodeSource(
                        **base,
                        object=safe_name(window.object),
                        episode_id=f"{stems[bag]}_{index:03d}",
                        source=relative,
                        files=files,
                        details=details,
                        # the conversion names the bag file in its failure, as for any other
                        problem=window.problem
                        if window.problem is None or str(bag) in window.problem
                        else f"{bag}: {window.problem}",
                    )
                )
        return planned

    def _roles(self, bag: Path, reader: AnyReader | SalvagedBag) -> dict[str, str]:
        if not reader.connections:
            raise SourceFormatError("the bag declares no topics (the recording is empty)", path=bag)
        present = {c.topic: c.msgtype for c in reader.connections}
        roles = self.topic_map.resolve(set(present))
        for role, topic in roles.items():
            if present[topic] not in role_types(role):
                raise SourceFormatError(
                    f"topic {topic} ({role}) has type {present[topic]}; expected {' or '.join(sorted(role_types(role)))}",
                    path=bag,
                )
        filled: dict[str, str] = {}
        for role, topic in sorted(roles.items()):
            if topic in filled:
                raise SourceFormatError(f"topic {topic} fills both {filled[topic]} and {role}", path=bag)
            filled[topic] = role
        for role in ("gelsight", "camera_color"):
            if role not in roles:
                raise SourceFormatError(
                    f"no {role} topic (looked for {', '.join(self.topic_map.topics[role]) or 'none'}); "
                    "name it in a --topic-map YAML",
                    path=bag,
                )
        counts = Counter[str]()
        for connection in reader.connections:
            counts[connection.topic] += connection.msgcount
        if not sum(counts.values()):
            raise SourceFormatError(
                "the bag holds no messages (its topics are declared, none was recorded)", path=bag
            )
        for role in ("gelsight", "camera_color"):
            if not counts[roles[role]]:
                raise SourceFormatError(
                    f"topic {roles[role]} ({role}) has no messages: the sensor published nothing while "
                    "the bag recorded",
                    path=bag,
                )
        return roles

    def bag_plan(self, bag: Path, shown_as: str | None = None) -> BagPlan:
        """The grasps of one bag, which topic fills which role, and how the grasps were found;
        `shown_as` names the bag in the summary line (its path below the source, so that two
        sessions' `recording/` bags can be told apart; by default its own name)."""
        reader = _open(bag, self.salvage)
        try:
            roles = self._roles(bag, reader)
            # Phase events alone place the phases; every other split infers them from contact.
            infer_phases = "phase" not in roles or self.split in ("gripper", "contact")
            scan = _scan(
                bag,
                reader,
                roles,
                tactile=infer_phases,
                named_joints=self.topic_map.gripper_joints,
            )
            bag_start, bag_end = reader.start_time, reader.end_time
            present = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        finally:
            reader.close()
        strategy, windows = self._split(bag, roles, scan, bag_start, bag_end, infer_phases)
        windows = [_with_frames_checked(bag, w, roles, scan) for w in windows]
        gripper_unused = scan.gripper_problem if not scan.joint_width else None
        if gripper_unused:
            roles.pop("gripper_state", None)  # no width to store: listed as dropped, and why
        dropped = {t: v for t, v in present.items() if t not in roles.values()}
        summary = _bag_summary(
            shown_as or bag.name, strategy, self.split, windows, roles, dropped, scan, infer_phases
        )
        salvaged = describe_salvage(reader)
        if salvaged:  # a bag cut short, or one whose storage and metadata.yaml disagree
            summary += f"; {'cut short: ' if isinstance(reader, SalvagedBag) else ''}{salvaged}"
        if gripper_unused:
            summary += f"; gripper JointState not kept nor used to split: {gripper_unused}"
        contact = scan.contact.signal() if infer_phases else None
        warnings = _plan_warnings(
            strategy, windows, scan, contact, roles, bag_start, self.topic_map.gripper_closing is not None
        )
        if warnings:
            summary += "; " + "; ".join(warnings)
        missing = self.topic_map.missing(set(present))
        if missing:
            summary += "; mapped but not in the bag: " + ", ".join(f"{r} ({t})" for r, t in missing.items())
        return BagPlan(
            roles,
            strategy,
            windows,
            summary,
            dropped,
            scan.gripper_joints,
            scan.bag_time_topics,
            missing,
            gripper_unused,
            scan.gripper_closing_rises,
            warnings,
        )

    def _split(
        self,
        bag: Path,
        roles: dict[str, str],
        scan: _Scan,
        bag_start: int,
        bag_end: int,
        infer_phases: bool,
    ) -> tuple[str, list[_Window]]:
        """The strategy used and its windows (SourceFormatError when it finds no grasp)."""
        strategy = self.split
        contact = scan.contact.signal() if infer_phases else None
        if scan.gripper_problem and not scan.joint_width and strategy == "gripper":
            raise SourceFormatError(scan.gripper_problem, path=bag)
        gripper, closing_rises = _gripper_grasps(scan, contact, self.topic_map.gripper_closing)
        scan.gripper_closing_rises = closing_rises
        if strategy == "auto":
            if "phase" in roles:
                strategy = "phase"
            elif "label" in roles:
                strategy = "label"
            elif gripper:
                strategy = "gripper"
            elif contact is not None and contact.spans():
                strategy = "contact"
            else:
                joints = (
                    f"the gripper on {roles['gripper_state']} never closed"
                    if "gripper_state" in roles
                    else "no gripper JointState topic"
                )
                raise SourceFormatError(
                    f"found no grasp: no phase or label topic, {joints}, and the GelSight on "
                    f"{roles['gelsight']} never left its no-contact frame; pass --split none to keep "
                    "the whole bag as one episode",
                    path=bag,
                )
        if strategy in ("phase", "label"):
            if strategy not in roles:
                raise SourceFormatError(
                    f"has no {strategy} topic for --split {strategy} (looked for "
                    f"{', '.join(self.topic_map.topics[strategy]) or 'none'})",
                    path=bag,
                )
            found = _split_grasps(bag, scan.events, strategy == "phase", bag_start, bag_end)
            windows = [_Window(*w) for w in found]
            if infer_phases and contact is not None:
                windows = [_with_protocol_phases(w, scan, contact, f"{strategy} topic") for w in windows]
            return strategy, windows
        assert contact is not None
        if strategy == "gripper":
            if "gripper_state" not in roles:
                raise SourceFormatError(
                    "has no gripper JointState topic for --split gripper (looked for "
                    f"{', '.join(self.topic_map.topics['gripper_state']) or 'none'})",
                    path=bag,
                )
            if not gripper:
                why = (
                    f"its JointState carries no position of {' + '.join(scan.gripper_joints) or 'any joint'}"
                    if not scan.joint_width
                    else f"its width varies by less than {GRIPPER_MIN_RANGE_M * 1000:g} mm"
                )
                raise SourceFormatError(
                    f"the gripper on {roles['gripper_state']} never closed ({why}); try --split contact",
                    path=bag,
                )
            last = [s.last == len(scan.joint_log) - 1 for s in gripper]
            # A grasp ends when the gripper opens: up to the first open sample (a JointState at
            # 2 Hz is open half a second after its last closed one), or the recording's end.
            windows = [
                _Window(
                    scan.joint_log[s.first],
                    bag_end
                    if cut
                    else max(scan.joint_log[s.last] + PHASE_SLACK_NS, scan.joint_log[s.last + 1] - 1),
                    contract.UNKNOWN_OBJECT,
                    None,
                )
                for s, cut in zip(gripper, last, strict=True)
            ]
            closing = "gripper closing" + (
                f" ({' + '.join(scan.gripper_joints)} rising)" if closing_rises else ""
            )
            return strategy, [
                _with_protocol_phases(w, scan, contact, "gripper", closing, ends_with_recording=cut)
                for w, cut in zip(windows, last, strict=True)
            ]
        if strategy == "contact":
            spans = contact.spans()
            if not spans:
                raise SourceFormatError(
                    f"the GelSight on {roles['gelsight']} never left its no-contact frame (the median "
                    f"of its first {REFERENCE_FRAMES} frames); try --split none",
                    path=bag,
                )
            windows = [
                _Window(
                    scan.gel_log[s.first],
                    bag_end if s.last == len(scan.gel_log) - 1 else scan.gel_log[s.last] + PHASE_SLACK_NS,
                    contract.UNKNOWN_OBJECT,
                    None,
                )
                for s in spans
            ]
            return strategy, [
                _with_protocol_phases(
                    w, scan, contact, "contact", ends_with_recording=s.last == len(scan.gel_log) - 1
                )
                for w, s in zip(windows, spans, strict=True)
            ]
        label_objects = [_label_object(text) for kind, _, text in scan.events if kind == "label"]
        whole = _Window(
            bag_start, bag_end, label_objects[-1] if label_objects else contract.UNKNOWN_OBJECT, None
        )
        if infer_phases:
            whole = _with_protocol_phases(whole, scan, contact, "whole bag")
        return strategy, [whole]

    def inspect_bag(self, bag: Path, stem: str | None = None, shown_as: str | None = None) -> SourceReport:
        """What converting `bag` would make, and every problem found (`vtlog inspect`); `stem`:
        the name its episodes start with (`episode_stems`), by default the bag's own; `shown_as`:
        the bag's name in the summary line, as the conversion gives it (`bag_plan`)."""
        report = SourceReport(str(bag), _bag_format(bag))
        plan: BagPlan | None = None
        try:
            plan = self.bag_plan(bag, shown_as)
        except SourceFormatError as err:
            report.problems.append(str(err))
            report.failing = 1
        try:
            reader = _open(bag, self.salvage)
        except SourceFormatError:
            return report  # the plan's error says why already
        roles = plan.roles if plan else {}
        by_topic = {topic: role for role, topic in roles.items()}
        log_times: dict[str, list[int]] = {}
        stamps: dict[str, list[int] | None] = {}
        types: dict[str, str] = {}
        content = _ContentCheck(bag, plan.windows if plan else [])
        try:
            for connection, log_ns, raw in reader.messages():
                topic = connection.topic
                types[topic] = connection.msgtype
                log_times.setdefault(topic, []).append(log_ns)
                if stamps.setdefault(topic, []) is None and topic not in by_topic:
                    continue
                try:
                    message = reader.deserialize(raw, connection.msgtype)
                except Exception:  # a type rosbags cannot decode: timing from bag time only
                    message = None
                if topic in by_topic and message is not None:
                    content.check(by_topic[topic], connection.msgtype, topic, log_ns, message)
                header = getattr(message, "header", None)
                known = stamps[topic]
                if header is None or known is None:
                    stamps[topic] = None
                else:
                    known.append(int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec))
        finally:
            reader.close()
        report.problems.extend(content.problems)
        report.failing += content.failing
        for topic in sorted(log_times):
            timing = stream_timing(topic, types[topic], by_topic.get(topic), log_times[topic], stamps[topic])
            report.streams.append(timing)
            report.problems.extend(_timing_problems(timing))
        report.roles = dict(roles)
        report.problems.extend(plan.warnings if plan else [])
        if plan and plan.gripper_unused:
            report.problems.append(f"gripper JointState not kept nor used to split: {plan.gripper_unused}")
        for role, topic in (plan.missing if plan else {}).items():
            report.problems.append(f"the topic map's {role} topic {topic} is not in the bag")
        for topic, why in sorted(plan.bag_time_topics.items() if plan else ()):
            report.problems.append(f"{topic}: {why}; its capture times will be its bag times")
            stamps[topic] = log_times.get(topic, [])  # as the conversion will pair them
        gel, cam = stamps.get(roles.get("gelsight", "")), stamps.get(roles.get("camera_color", ""))
        if gel and cam:
            error = largest_pairing_error_ns(gel, cam)
            report.pairing_error_ms = None if error is None else error / 1e6
        if plan is not None:
            report.split = plan.strategy + (" (auto)" if self.split == "auto" else "")
            report.summary = plan.summary
            base = min((t[0] for t in log_times.values() if t), default=0)
            for index, window in enumerate(plan.windows):
                why = (
                    "; ".join(f"{k}: {v}" for k, v in sorted(window.inferred.items()))
                    if window.inferred
                    else ("the whole bag" if plan.strategy == "none" else f"from the {plan.strategy} topic")
                )
                span = f"{(window.start_ns - base) / 1e9:.3f} s .. {(window.end_ns - base) / 1e9:.3f} s"
                report.grasps.append(
                    {"name": f"{stem or safe_name(bag.stem)}_{index:03d}", "span": span, "why": why}
                )
                if window.problem:
                    report.problems.append(window.problem)
                    report.failing += 1
        return report

    def _depth_estimator(
        self, bag: Path, reader: AnyReader | SalvagedBag, roles: dict[str, str]
    ) -> tuple[DepthEstimator, str]:
        """A GelSight depth estimator against the bag's no-contact frame (the median of its first
        REFERENCE_FRAMES GelSight frames), and what the metadata says of it."""
        gel = [c for c in reader.connections if c.topic == roles["gelsight"]]
        first: list[np.ndarray] = []
        for connection, log_ns, raw in reader.messages(connections=gel):
            message = _decode(bag, reader, connection, log_ns, raw)
            where = f"{connection.topic} at log time {log_ns}"
            first.append(_rgb(pixels(stored_image(bag, where, connection.msgtype, message, depth=False))))
            if len(first) == REFERENCE_FRAMES:
                break
        if not first:
            raise SourceFormatError(f"topic {roles['gelsight']} (gelsight) has no messages", path=bag)
        no_contact = np.median(np.stack(first), axis=0).astype(np.uint8)
        if self.gelsight_calibration is None:
            return DepthEstimator(no_contact), (
                "uncalibrated: contact mask from the colour change to the no-contact frame, no max "
                "depth (pass --gelsight-calibration)"
            )
        calibration = Calibration.load(Path(self.gelsight_calibration))
        scale = f"{calibration.pixel_mm:g} mm/px"
        height, width = no_contact.shape[:2]
        if calibration.image_size and calibration.image_size != (width, height):
            # Max depth is in pixels of these frames; the calibration's mm/px holds at its own size.
            at_these = calibration.pixel_mm * calibration.image_size[0] / width
            scale = (
                f"{scale} at its {calibration.image_size[0]}x{calibration.image_size[1]} presses, "
                f"{at_these:.4g} mm/px at these {width}x{height} frames"
            )
        return DepthEstimator(no_contact, calibration), (
            f"calibrated: photometric stereo ({Path(self.gelsight_calibration).name}, ball "
            f"{calibration.ball_radius_mm:g} mm, {scale})"
        )

    def convert(self, episode: EpisodeSource, out_path: Path, overwrite: bool = False) -> ConvertedEpisode:
        """Write one grasp of the bag as an episode."""
        if episode.problem:
            raise SourceFormatError(episode.problem)
        bag = Path(episode.root) / episode.source
        roles: dict[str, str] = json.loads(episode.details["roles"])
        start_ns, end_ns = int(episode.details["start_ns"]), int(episode.details["end_ns"])
        inferred: dict[str, str] | None = (
            json.loads(episode.details["inferred"]) if "inferred" in episode.details else None
        )
        reader = _open(bag, self.salvage)
        try:
            connections = [c for c in reader.connections if c.topic in roles.values()]
            raw_images = any(c.msgtype == IMAGE for c in connections)
            with EpisodeWriter(
                out_path, overwrite=overwrite, compression="zstd" if raw_images else "none"
            ) as writer:
                depth, depth_note = None, None
                if "max_depth" not in roles:  # the bag publishes none: estimate it from the frames
                    depth, depth_note = self._depth_estimator(bag, reader, roles)
                grasp = _GraspWriter(writer, bag, roles, self.topic_map.sensor_names, depth, start_ns)
                grasp.gripper_joints = tuple(json.loads(episode.details.get("gripper_joints", "[]")))
                bag_time = json.loads(episode.details.get("bag_time_topics", "{}"))
                grasp.bag_time_topics = frozenset(bag_time)
                for connection, log_ns, raw in reader.messages(
                    connections=connections, start=start_ns - PHASE_SLACK_NS, stop=end_ns + 1
                ):
                    grasp.add(
                        connection.topic,
                        log_ns,
                        _decode(bag, reader, connection, log_ns, raw),
                        connection.msgtype,
                    )
                onset = int(episode.details["onset_ns"]) if inferred is not None else None
                grasp.finish(start_ns, end_ns, onset)
                label = grasp.label
                facts = {
                    "object_class": str(label.get("object") or episode.object) if label else episode.object,
                    "bag_start_ns": str(start_ns),
                    "bag_end_ns": str(end_ns),
                    "grasp_index": episode.details["grasp_index"],
                    "topics": episode.details["roles"],
                    "grasp_split": episode.details.get("grasp_split", "phase"),
                    "sensors": json.dumps(grasp.sensors, sort_keys=True),
                }
                if inferred is not None:
                    facts["inferred"] = json.dumps(inferred, sort_keys=True)
                if depth_note:
                    facts["gelsight_depth"] = depth_note
                if "gripper_width" in episode.details:
                    facts["gripper_width"] = episode.details["gripper_width"]
                if bag_time:
                    facts["capture_time_from_bag_time"] = json.dumps(bag_time, sort_keys=True)
                if grasp.out_of_order:
                    facts[contract.CAPTURE_OUT_OF_ORDER] = json.dumps(
                        dict(grasp.out_of_order), sort_keys=True
                    )
                info = episode.episode_info(**facts)
                writer.add_metadata(contract.EPISODE_METADATA, info)
        finally:
            reader.close()
        # An exploration the robot declined to grasp has no outcome label.
        labels: dict[str, Any] = {"object_class": info["object_class"]}
        if label is not None:
            outcome = str(label["outcome"])
            labels.update(
                outcome=outcome,
                status_code=contract.outcome_status_code(outcome),
                force_threshold=float(label["threshold"]),
            )
        frames = {_episode_topic(r).split("/")[1] + ":" + r: n for r, n in grasp.counts.items()}
        return ConvertedEpisode(labels, info, frames)


class _ContentCheck:
    """inspect's look at each role message as the conversion will read it, without decoding
    pixels: image headers (encoding, size, step, data length), one size per stream, label and
    decision JSON. The first problem of each topic is said; any inside a grasp fails it."""

    def __init__(self, bag: Path, windows: list[_Window]) -> None:
        self.bag, self.windows = bag, windows
        self.shapes = StreamShapes()
        self.problems: list[str] = []
        self._reported: set[str] = set()
        self._failing: set[int] = set()

    def check(self, role: str, msgtype: str, topic: str, log_ns: int, message: Any) -> None:
        where = f"{topic} at log time {log_ns}"
        try:
            if _is_image_role(role):
                image = stored_image(self.bag, where, msgtype, message, depth=role == "camera_depth")
                self.shapes.check(topic, image.header, f"{self.bag}: {where}")
            elif role == "label":
                _grasp_label(self.bag, where, _parse_json(self.bag, where, str(message.data)))
            elif role == "decision":
                _decision(self.bag, where, str(message.data))
        except SourceFormatError as err:
            if topic not in self._reported or not _is_image_role(role):  # a stream: one line
                self._reported.add(topic)
                self.problems.append(str(err))
            self._failing.update(
                i for i, w in enumerate(self.windows) if w.start_ns - PHASE_SLACK_NS <= log_ns <= w.end_ns
            )

    @property
    def failing(self) -> int:
        """The grasps a refused message falls in."""
        return len(self._failing)


@dataclass(frozen=True)
class BagPlan:
    """How one bag becomes episodes (what `vtlog inspect` reports and `plan` uses)."""

    roles: dict[str, str]
    strategy: str
    windows: list[_Window]
    summary: str
    dropped: dict[str, tuple[str, int]]  # topic -> (type, message count) of topics with no role
    gripper_joints: tuple[str, ...] = ()  # the JointState joints summed into the gripper's width
    bag_time_topics: dict[str, str] = field(default_factory=dict)  # capture time = bag time: why
    missing: dict[str, str] = field(default_factory=dict)  # role -> topics the map names, not here
    gripper_unused: str | None = None  # why the gripper's JointState gives no width
    gripper_closing_rises: bool = False  # its joint is an angle that grows as it closes
    warnings: list[str] = field(default_factory=list)  # what looks wrong but converts


def _scan(
    bag: Path,
    reader: AnyReader | SalvagedBag,
    roles: dict[str, str],
    *,
    tactile: bool,
    named_joints: tuple[str, ...] = (),
) -> _Scan:
    """One pass over the role topics: event strings, log times, gripper widths and, when the
    phases are to be inferred, every GelSight frame small and grey for the contact signal."""
    scan = _Scan()
    kinds = {roles.get("phase"): "phase", roles.get("label"): "label", roles.get("decision"): "decision"}
    connections = [c for c in reader.connections if c.topic in roles.values()]
    # A lab's bag can hold minutes of GelSight frames, each decoded here: say how far the scan is
    # (on a terminal only, so logs and piped output stay clean).
    bar = tqdm(
        reader.messages(connections=connections), total=sum(c.msgcount for c in connections) or None,
        desc=f"scan {bag.name}", unit="msg", leave=False, disable=None,
    )  # fmt: skip
    for connection, log_ns, raw in bar:
        topic = connection.topic
        scan.log_times.setdefault(topic, []).append(log_ns)
        if connection.msgtype in HEADER_TYPES:
            scan.stamps.setdefault(topic, []).append(_raw_stamp(raw, connection))
        if topic in kinds:
            message: Any = _decode(bag, reader, connection, log_ns, raw)
            scan.events.append((kinds[topic], log_ns, str(message.data)))
        elif topic == roles.get("gripper_state"):
            message = _decode(bag, reader, connection, log_ns, raw)
            names = [str(n) for n in message.name]
            if not scan.gripper_joints:
                try:
                    scan.gripper_joints = choose_gripper_joints(names, len(message.position), named_joints)
                except ValueError as err:
                    scan.gripper_problem = scan.gripper_problem or f"the JointState on {topic} {err}"
                    continue
            width = gripper_width(names, message.position, scan.gripper_joints)
            if not math.isnan(width):  # a message of other joints on a shared /joint_states
                scan.joint_log.append(log_ns)
                scan.joint_width.append(width)
        elif tactile and topic == roles["gelsight"]:
            message = _decode(bag, reader, connection, log_ns, raw)
            where = f"{topic} at log time {log_ns}"
            image = stored_image(bag, where, connection.msgtype, message, depth=False)
            try:
                scan.contact.add(grey_small(pixels(image)))
            except ValueError as err:
                raise SourceFormatError(
                    f"{where}: GelSight frame size changes within the bag ({err})", path=bag
                ) from err
            scan.gel_log.append(log_ns)
            scan.gel_capture.append(_stamp(message, log_ns))
    if scan.gripper_joints:
        scan.gripper_problem = None
    scan.bag_time_topics = _bag_time_topics(scan.log_times, scan.stamps)
    if roles["gelsight"] in scan.bag_time_topics:
        scan.gel_capture = list(scan.gel_log)
    return scan


def _decode(bag: Path, reader: AnyReader | SalvagedBag, connection: Any, log_ns: int, raw: bytes) -> Any:
    """One message decoded; a message that does not decode (cut in half, a wrong type) is a
    SourceFormatError naming the bag, topic and time, so --keep-going can go on to the others."""
    try:
        return reader.deserialize(raw, connection.msgtype)
    except SourceFormatError:
        raise
    except Exception as err:  # rosbags raises its own families per serialization
        raise SourceFormatError(
            f"{connection.topic} at log time {log_ns}: a {connection.msgtype} message that does not "
            f"decode ({type(err).__name__}: {err})",
            path=bag,
        ) from err


def _raw_stamp(raw: bytes, connection: Any) -> int:
    """The header stamp (ns) of a serialized message that starts with a std_msgs/Header, read
    from its bytes (decoding a whole image to learn its time would cost the scan its speed):
    ROS 1 puts seq, then secs and nsecs; CDR its 4-byte encapsulation, then sec and nanosec."""
    if len(raw) < 12:
        return 0
    if isinstance(connection.ext, ConnectionExtRosbag1):
        sec, nanosec = struct.unpack_from("<II", raw, 4)
    else:
        sec, nanosec = struct.unpack_from("<iI" if raw[1] & 1 else ">iI", raw, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def _bag_time_topics(log_times: dict[str, list[int]], stamps: dict[str, list[int]]) -> dict[str, str]:
    """The streams whose capture times must be their bag times, and why: header stamps all zero,
    or on another clock (their median distance to bag time over OTHER_CLOCK_NS)."""
    found = {}
    for topic, topic_stamps in stamps.items():
        if not any(topic_stamps):
            found[topic] = "its header stamps are all zero"
            continue
        offsets = [log - stamp for log, stamp in zip(log_times[topic], topic_stamps, strict=True) if stamp]
        offset = statistics.median(offsets)
        if abs(offset) > OTHER_CLOCK_NS:
            found[topic] = (
                f"its header stamps are {abs(offset) / 1e9:.1f} s {'before' if offset > 0 else 'after'} "
                "bag time: another clock (sim time or the device's own)"
            )
    return found


def _gripper_grasps(
    scan: _Scan, contact: ContactSignal | None, closing: str | None = None
) -> tuple[list[Span], bool]:
    """The gripper's closing-to-opening spans and whether its joint rises as it closes: a width
    falls, a finger angle (a Robotiq's finger_joint) rises. `closing` (the topic map's
    gripper_closing) says which; else the way whose spans hold more tactile contact wins, and
    without contact a width is assumed."""
    falling = gripper_spans(scan.joint_width)
    rising = gripper_spans(scan.joint_width, closing_rises=True)
    if closing is not None:
        return (rising, True) if closing == "rises" else (falling, False)
    if contact is None or not contact.has_contact or not rising:
        return falling, False
    touching = [scan.gel_log[i] for s in contact.spans() for i in range(s.first, s.last + 1)]

    def held(spans: list[Span]) -> int:
        windows = [(scan.joint_log[s.first], scan.joint_log[s.last]) for s in spans]
        return sum(any(a <= t <= b for a, b in windows) for t in touching)

    return (rising, True) if held(rising) > held(falling) else (falling, False)


def _with_protocol_phases(
    window: _Window,
    scan: _Scan,
    contact: ContactSignal,
    found_by: str,
    closing: str = "gripper closing",
    *,
    ends_with_recording: bool = False,
) -> _Window:
    """`window` with the capture time of its pinch's first GelSight frame (tactile contact onset
    inside the window, else its first frame) and how each boundary was found, the phases' real
    frame counts among them; a grasp too short for a pinch and a slide gets a problem instead.
    `ends_with_recording`: the gripper was still closed, or the sensor in contact, at its end."""
    inside = _frames_inside(scan.gel_log, window)
    if not inside:
        return window
    onset = contact.onset_within(inside[0], inside[-1])
    first = inside[0] if onset is None else onset
    phases = protocol_phases(inside[-1] + 1 - inside[0], first - inside[0])
    if phases is None:
        return replace(
            window,
            problem=f"grasp at {_span(window.start_ns, window.end_ns)} has "
            f"{inside[-1] + 1 - first} GelSight frames from its pinch's start: a pinch and a slide need 2",
        )
    pinch_from = "tactile contact onset" if onset is not None else "first GelSight frame (no contact seen)"
    pinch, slide = (phases.pinch[1] + 1 - phases.pinch[0], phases.slide[1] + 1 - phases.slide[0])
    short = f"; the paper's {PROTOCOL_FRAMES}: the grasp ends sooner"
    # The paper's 30 frames are 1 s at its 30 Hz; a faster or slower GelSight is said so.
    period = (
        statistics.median(b - a for a, b in pairwise(scan.gel_log[inside[0] : inside[-1] + 1]))
        if len(inside) > 1
        else 0
    )
    hz = 1e9 / period if period else PAPER_RATE_HZ
    rate = (
        ""
        if abs(hz / PAPER_RATE_HZ - 1) < 0.2
        else f"; {PROTOCOL_FRAMES / hz:.2f} s at this GelSight's {hz:.0f} Hz, the paper's 1 s at 30 Hz"
    )
    end = {"gripper": "gripper opening", "contact": "tactile contact release"}.get(found_by, found_by)
    if ends_with_recording:
        still = "the gripper still closed" if found_by == "gripper" else "still in contact"
        end = f"end of the recording ({still})"
    inferred = {
        "grasp_start": found_by if found_by != "contact" else "tactile contact onset",
        "grasp_end": end,
        "pinch": f"{counted(pinch, 'GelSight frame')} from the {pinch_from} (paper protocol"
        + (short if pinch < PROTOCOL_FRAMES else "")
        + rate
        + ")",
        "slide": f"the next {counted(slide, 'GelSight frame')} (paper protocol"
        + (short if slide < PROTOCOL_FRAMES else "")
        + rate
        + ")",
    }
    if found_by == "gripper":
        inferred["grasp_start"] = closing
    return replace(
        window, onset_ns=scan.gel_capture[first], inferred=inferred, ends_with_recording=ends_with_recording
    )


def _span(start_ns: int, end_ns: int) -> str:
    """A grasp's bag-time span in seconds, as people read it (not 19-digit nanoseconds)."""
    return f"bag time {start_ns / 1e9:.3f} s .. {end_ns / 1e9:.3f} s"


PAPER_RATE_HZ = 30.0  # the paper's GelSight and camera rate (design/method.md)
# A grasp whose GelSight frames number less than this share of what its stream's rate gives.
SPARSE_SHARE = 0.5


def _frames_inside(log_times: list[int], window: _Window, slack_ns: int = 0) -> range:
    """Indices of the messages (log times in bag order) inside `window`, from `slack_ns` before
    its start."""
    return range(bisect_left(log_times, window.start_ns - slack_ns), bisect_right(log_times, window.end_ns))


def _with_frames_checked(bag: Path, window: _Window, roles: dict[str, str], scan: _Scan) -> _Window:
    """`window` with a problem where it holds no GelSight or colour frame (the sensor died, or
    started late): the conversion refuses such a grasp, and inspect says so before."""
    if window.problem:
        return window
    for role in ("gelsight", "camera_color"):
        if not _frames_inside(scan.log_times.get(roles[role], []), window, PHASE_SLACK_NS):
            return replace(
                window,
                problem=f"{bag}: grasp at {_span(window.start_ns, window.end_ns)} has no {roles[role]} frames",
            )
    return window


def _plan_warnings(
    strategy: str,
    windows: list[_Window],
    scan: _Scan,
    contact: ContactSignal | None,
    roles: dict[str, str],
    bag_start: int,
    closing_named: bool = False,
) -> list[str]:
    """What looks wrong in a bag's grasps but converts: the summary and inspect say it
    (`closing_named`: the topic map says which way the gripper joint closes)."""
    warnings: list[str] = []
    if scan.gripper_closing_rises and strategy == "gripper" and not closing_named:
        joint = " + ".join(scan.gripper_joints)
        warnings.append(
            f"{joint} is read as rising as the gripper closes (an angle, as a Robotiq's), from where the "
            "tactile contact is; confirm it with gripper_closing: rises in the topic map (were it a width, "
            "the GelSight touched when the recording started)"
        )
    gel = scan.gel_log
    touching = contact.spans() if contact is not None else []
    period = (statistics.median(b - a for a, b in pairwise(gel)) or 1) if len(gel) > 2 else 0
    for index, window in enumerate(windows):
        inside = _frames_inside(gel, window)
        spans = contact.spans_within(inside[0], inside[-1]) if contact is not None and inside else []
        if contact is not None and contact.has_contact and inside and not spans:
            hint = " (a label may mark its grasp's start, not its end: try --split gripper or contact)"
            warnings.append(f"grasp {index} shows no tactile contact{hint if strategy == 'label' else ''}")
        if strategy == "gripper" and len(spans) > 1:
            warnings.append(
                f"grasp {index}: the tactile contact releases and resumes {counted(len(spans) - 1, 'time')} while "
                "the gripper stays closed (two grasps without a full opening? try --split contact)"
            )
        if window.ends_with_recording:
            warnings.append(f"grasp {index} ends with the recording")
        if period and inside:
            expected = (window.end_ns - window.start_ns) / period
            if len(inside) < SPARSE_SHARE * expected:
                warnings.append(
                    f"grasp {index} has {counted(len(inside), 'GelSight frame')} over "
                    f"{(window.end_ns - window.start_ns) / 1e9:.2f} s, its stream's rate gives {expected:.0f}"
                )
    for span in touching if strategy in ("label", "gripper") else []:
        onset = gel[span.first]
        if not any(w.start_ns <= onset <= w.end_ns for w in windows):
            # seconds from the bag's start, as inspect lists the grasps
            warnings.append(
                f"a tactile contact at {(onset - bag_start) / 1e9:.3f} s lies outside every grasp (not kept)"
            )
    camera = roles["camera_color"]
    cam = sorted(
        c
        for c in (scan.log_times[camera] if camera in scan.bag_time_topics else scan.stamps.get(camera, []))
        if c
    )
    grasp_gel = [
        c
        for c, t in zip(scan.gel_capture, gel, strict=False)
        if any(w.start_ns <= t <= w.end_ns for w in windows)
    ]
    if len(cam) > 1 and grasp_gel:
        error = largest_pairing_error_ns(grasp_gel, cam) or 0
        cam_period = statistics.median(b - a for a, b in pairwise(cam))
        if error > max(2 * cam_period, 100_000_000):
            warnings.append(
                f"GelSight frames of the grasps are up to {error / 1e6:.0f} ms from the nearest camera frame "
                f"(its period {cam_period / 1e6:.0f} ms): the camera misses part of them, or the clocks disagree"
            )
    return warnings


def _bag_summary(
    shown_as: str,
    strategy: str,
    asked: str,
    windows: list[_Window],
    roles: dict[str, str],
    dropped: dict[str, tuple[str, int]],
    scan: _Scan,
    infer_phases: bool,
) -> str:
    """One line: how the bag was split, what was kept, dropped, left outside and inferred."""
    how = f"split by {strategy}" + (" (auto)" if asked == "auto" else "")
    parts = [f"{shown_as}: {counted(len(windows), 'grasp')} {how}"]
    parts.append(f"kept {counted(len(roles), 'topic')}")
    if dropped:
        names = ", ".join(f"{t} ({n})" for t, (_, n) in sorted(dropped.items()))
        parts.append(f"dropped {counted(len(dropped), 'topic')} with no role: {names}")
    outside = {}
    for topic, times in scan.log_times.items():
        count = sum(not any(w.start_ns - PHASE_SLACK_NS <= t <= w.end_ns for w in windows) for t in times)
        if count and topic not in (roles.get("phase"), roles.get("label"), roles.get("decision")):
            outside[topic] = count
    if outside:
        total = sum(outside.values())
        names = ", ".join(f"{t} {n}" for t, n in sorted(outside.items()))
        parts.append(f"{total} messages outside the grasps not kept ({names})")
    if infer_phases and any(w.inferred for w in windows):
        parts.append("pinch/slide inferred by the paper's protocol from contact onset")
    for topic, why in sorted(scan.bag_time_topics.items()):
        parts.append(f"capture time of {topic} from bag time ({why})")
    for topic, topic_stamps in sorted(scan.stamps.items()):
        backwards = sum(b < a for a, b in pairwise(topic_stamps) if a and b)
        if backwards and topic not in scan.bag_time_topics:
            parts.append(
                f"{topic}: {counted(backwards, 'frame')} stamped before the one before (kept as recorded)"
            )
    return "; ".join(parts)


class _GraspWriter:
    """Turns the bag messages of one grasp into episode messages, then its phases."""

    def __init__(
        self,
        writer: EpisodeWriter,
        bag: Path,
        roles: dict[str, str],
        names: dict[str, str],
        depth: DepthEstimator | None = None,
        start_ns: int = 0,
    ) -> None:
        self.writer, self.bag, self.roles, self.names, self.depth = writer, bag, roles, names, depth
        # Sensor frames are read from PHASE_SLACK_NS before the grasp (their capture may precede
        # its first event); events are not: the previous grasp's label sits just before it.
        self.start_ns = start_ns
        self.gripper_joints: tuple[str, ...] = ()  # whose summed position is the width
        self.bag_time_topics: frozenset[str] = frozenset()  # capture time = bag time (other clock)
        # Per episode topic, frames stamped earlier than the one before (kept as recorded; a
        # driver's threads can swap them), so validate knows they are the recording's own.
        self.last_capture: dict[str, int] = {}
        self.out_of_order: Counter[str] = Counter()
        self.by_topic = {topic: role for role, topic in roles.items()}
        self.phases: dict[str, list[int]] = {}
        self.gelsight_stamps: list[int] = []
        self.image_stamps: list[int] = []
        self.label: dict[str, Any] | None = None
        self.counts: dict[str, int] = {}
        self.shapes = StreamShapes()
        # Episode image topic -> the recording's frame_id and the contract's sensor name.
        self.sensors: dict[str, dict[str, str]] = {}

    def add(self, bag_topic: str, log_ns: int, message: Any, msgtype: str) -> None:
        """Write one bag message as its role's episode message (phase events are kept for later)."""
        role = self.by_topic[bag_topic]
        if role in EVENT_ROLES and log_ns < self.start_ns:
            return
        where = f"{bag_topic} at log time {log_ns}"
        topic = _episode_topic(role)
        writer = self.writer
        capture_ns = log_ns if bag_topic in self.bag_time_topics else _stamp(message, log_ns)
        if role not in EVENT_ROLES:
            self._note_capture(topic, capture_ns)
        if _is_image_role(role):
            image = stored_image(self.bag, where, msgtype, message, depth=role == "camera_depth")
            frame_id = self._frame_id(topic, role, message)
            if image.compressed:
                writer.write_compressed_image(
                    topic,
                    image.data,
                    image_format=image.image_format,
                    frame_id=frame_id,
                    capture_ns=capture_ns,
                    log_ns=log_ns,
                )
            else:
                header = image.header
                raw = RawImage(
                    frame_id=frame_id,
                    width=header.width,
                    height=header.height,
                    encoding=image.encoding,
                    step=len(image.data) // max(header.height, 1),
                    data=image.data,
                )
                writer.write(topic, raw, capture_ns=capture_ns, log_ns=log_ns)
            self.shapes.check(topic, image.header, f"{self.bag}: {where}")
            self.counts[role] = self.counts.get(role, 0) + 1
            if role in ("gelsight", "camera_color", "camera_depth"):
                self.image_stamps.append(capture_ns)
            if role == "gelsight":
                self.gelsight_stamps.append(capture_ns)
                if self.depth is not None:
                    self._write_depth(image, frame_id, capture_ns, log_ns)
        elif role == "gripper_state":
            names = [str(n) for n in message.name]
            width = gripper_width(names, message.position, self.gripper_joints or ("",))
            if math.isnan(width) and self.gripper_joints:  # an arm's joints on a shared topic
                return
            first = (
                names.index(self.gripper_joints[0]) if self.gripper_joints and self.gripper_joints[0] else 0
            )
            effort = float(message.effort[first]) if first < len(message.effort) else 0.0
            writer.write(
                topic,
                messages.GripperState(width_m=width, effort=effort),
                capture_ns=capture_ns,
                log_ns=log_ns,
            )
        elif role == "max_depth":
            writer.write(topic, messages.MaxDepth(max_depth_px=float(message.data)), capture_ns=log_ns)
        elif role == "phase":
            self.phases.setdefault(str(message.data), []).append(log_ns)
        elif role == "decision":
            writer.write(topic, _decision(self.bag, where, str(message.data)), capture_ns=log_ns)
        elif role == "label":
            self.label = _parse_json(self.bag, where, str(message.data))
            writer.write(topic, _grasp_label(self.bag, where, self.label), capture_ns=log_ns)

    def _note_capture(self, topic: str, capture_ns: int) -> None:
        """Count a frame of `topic` stamped before the one before it (out_of_order)."""
        if capture_ns < self.last_capture.get(topic, capture_ns):
            self.out_of_order[topic] += 1
        self.last_capture[topic] = capture_ns

    def _write_depth(self, image: StoredImage, frame_id: str, capture_ns: int, log_ns: int) -> None:
        """The estimated max depth (when calibrated) and contact mask of one GelSight frame."""
        assert self.depth is not None
        result = self.depth.estimate(_rgb(pixels(image)))
        self._note_capture(contract.GELSIGHT_CONTACT, capture_ns)
        if result.max_depth_px is not None:
            self._note_capture(contract.GELSIGHT_MAX_DEPTH, capture_ns)
            self.writer.write(
                contract.GELSIGHT_MAX_DEPTH,
                messages.MaxDepth(max_depth_px=result.max_depth_px),
                capture_ns=capture_ns,
                log_ns=log_ns,
            )
        ok, png = cv2.imencode(".png", result.contact.astype(np.uint8) * 255)
        assert ok  # a 2-D uint8 array always encodes
        self.writer.write_compressed_image(
            contract.GELSIGHT_CONTACT,
            png.tobytes(),
            image_format="png",
            frame_id=frame_id,
            capture_ns=capture_ns,
            log_ns=log_ns,
        )

    def _frame_id(self, topic: str, role: str, message: Any) -> str:
        """The recording's frame_id (the contract's sensor frame where the header has none); the
        first one of a stream is kept for all its frames, as the contract wants one per sensor."""
        known = self.sensors.get(topic)
        if known is not None:
            return known["frame_id"]
        header = getattr(message, "header", None)
        recorded = str(header.frame_id) if header is not None else ""
        sensor = contract.FRAME_IDS.get(topic) or self.names.get(role) or role.split("/")[-1]
        self.sensors[topic] = {
            "frame_id": recorded or sensor,
            "sensor": sensor,
            "bag_topic": self.roles[role],
        }
        return recorded or sensor

    def finish(self, start_ns: int, end_ns: int, onset_ns: int | None) -> None:
        """Check the grasp is complete and write its phase segments (inferred from contact onset
        by the paper's protocol when `onset_ns` is given)."""
        if self.label is None and "grasp_start" in self.phases:
            raise SourceFormatError(
                f"grasp at {_span(start_ns, end_ns)} has no label on {self.roles.get('label')}", path=self.bag
            )
        for missing in ("gelsight", "camera_color"):
            if not self.counts.get(missing):
                raise SourceFormatError(
                    f"grasp at {_span(start_ns, end_ns)} has no {self.roles[missing]} frames", path=self.bag
                )
        segments = (
            _segments(self.phases, self.gelsight_stamps, self.image_stamps)
            if onset_ns is None
            else _protocol_segments(sorted(self.gelsight_stamps), onset_ns)
        )
        for phase, seg_start, seg_end, frames in segments:
            self.writer.write(
                contract.GRASP_PHASE,
                messages.phase_segment(phase, seg_start, seg_end, frames),
                capture_ns=seg_start,
                log_ns=seg_end,
            )


def _rgb(frame: np.ndarray) -> np.ndarray:
    """A decoded frame as 8-bit RGB (mono repeated, 16-bit scaled) for the depth estimator."""
    if frame.dtype != np.uint8:
        frame = (frame.astype(np.float32) / 256.0).astype(np.uint8)
    return np.repeat(frame[..., None], 3, axis=2) if frame.ndim == 2 else frame


def _is_image_role(role: str) -> bool:
    return role in ("gelsight", "camera_color", "camera_depth") or "/" in role


def _episode_topic(role: str) -> str:
    return ROLE_TOPICS.get(role) or extra_sensor_topic(role)


def _protocol_segments(stamps: list[int], onset_ns: int) -> list[tuple[str, int, int, int]]:
    """Pinch and slide segments over the GelSight capture times `stamps` by the paper's protocol
    from the frame captured at `onset_ns`. Each segment reaches half a frame period beyond its
    first and last frame, so the camera frames captured beside them fall inside it too."""
    onset = bisect_left(stamps, onset_ns)
    phases = protocol_phases(len(stamps), onset)
    if phases is None:
        return []
    period = (stamps[-1] - stamps[0]) // max(len(stamps) - 1, 1)
    (p0, p1), (s0, s1) = phases.pinch, phases.slide
    boundary = (stamps[p1] + stamps[s0]) // 2
    return [
        ("pinch", stamps[p0] - period // 2, boundary, p1 - p0 + 1),
        ("slide", boundary + 1, stamps[s1] + period // 2, s1 - s0 + 1),
    ]


def _split_grasps(
    bag: Path, events: list[tuple[str, int, str]], has_phases: bool, bag_start: int, bag_end: int
) -> list[tuple[int, int, str, str | None]]:
    """(start, end, object, problem) per grasp from the phase, label and decision events.

    An episode runs from its first `*_start` to the label after `grasp_end`. An exploration
    the robot declined to grasp (its decision was null: no grasp phase, no label) is an
    episode too, ending at its last event; replay compares its own decision with the robot's.
    """
    windows: list[tuple[int, int, str, str | None]] = []
    if not has_phases:
        label_start = bag_start
        for kind, log_ns, text in events:
            if kind == "label":
                windows.append((label_start, log_ns, _label_object(text), None))
                label_start = log_ns + 1
        return windows
    start: int | None = None
    grasp_started = grasp_ended = False
    last = 0
    for kind, log_ns, text in events:
        if kind == "phase" and text not in PHASE_EVENTS:
            raise SourceFormatError(f"unknown phase event {text!r} at log time {log_ns}", path=bag)
        if kind == "phase" and text == "pinch_start" and start is not None:
            # A new exploration begins: close the previous one.
            problem = None if not grasp_started else f"{bag}: grasp ending at {last} has no label"
            windows.append((start, last, contract.UNKNOWN_OBJECT, problem))
            start = None
        if kind == "phase" and text.endswith("_start") and start is None:
            start, grasp_started, grasp_ended = log_ns, False, False
        if start is None:
            continue
        last = log_ns
        if kind == "phase" and text == "grasp_start":
            grasp_started = True
        elif kind == "phase" and text == "grasp_end":
            grasp_ended = True
        elif kind == "label" and grasp_ended:
            windows.append((start, log_ns, _label_object(text), None))
            start = None
    if start is not None:
        problem = (
            None if not grasp_started else f"{bag}: grasp starting at {start} has no grasp_end and label"
        )
        windows.append((start, last if not grasp_started else bag_end, contract.UNKNOWN_OBJECT, problem))
    return windows


def _label_object(text: str) -> str:
    try:
        value = json.loads(text)
    except ValueError:
        return contract.UNKNOWN_OBJECT
    return (
        str(value.get("object") or contract.UNKNOWN_OBJECT)
        if isinstance(value, dict)
        else contract.UNKNOWN_OBJECT
    )


def _parse_json(bag: Path, where: str, text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError as err:
        raise SourceFormatError(f"{where}: not JSON ({err}): {text[:80]!r}", path=bag) from err
    if not isinstance(value, dict):
        raise SourceFormatError(f"{where}: expected a JSON object, got {text[:80]!r}", path=bag)
    return value


def _grasp_label(bag: Path, where: str, label: dict[str, Any]) -> Any:
    outcome = label.get("outcome")
    if outcome not in contract.OUTCOMES:
        raise SourceFormatError(
            f"{where}: unknown outcome {outcome!r} (expected slip, safe or damage)", path=bag
        )
    if label.get("threshold") is None:  # 0.0 would train as a real threshold
        raise SourceFormatError(
            f"{where}: the label has no threshold (the force it was grasped at): {json.dumps(label)[:80]}",
            path=bag,
        )
    try:
        threshold = float(label["threshold"])
    except (TypeError, ValueError) as err:
        raise SourceFormatError(
            f"{where}: threshold {label.get('threshold')!r} is not a number", path=bag
        ) from err
    return messages.GraspLabel(
        outcome=contract.outcome_proto_value(outcome),
        force_threshold=threshold,
        object_class=str(label.get("object") or contract.UNKNOWN_OBJECT),
        status_code=contract.outcome_status_code(outcome),
    )


def _decision(bag: Path, where: str, text: str) -> Any:
    value = _parse_json(bag, where, text)
    threshold = value.get("threshold")
    try:
        candidates = [float(c) for c in value.get("candidates", [])]
        chosen = 0.0 if threshold is None else float(threshold)
    except (TypeError, ValueError) as err:
        raise SourceFormatError(f"{where}: decision fields are not numbers: {text[:80]!r}", path=bag) from err
    return messages.ReplayDecision(
        model="robot",
        rule="robot",
        candidate_thresholds=candidates,
        decided=threshold is not None,
        chosen_threshold=chosen,
    )


def _segments(
    phases: dict[str, list[int]], gelsight_stamps: list[int], image_stamps: list[int]
) -> list[tuple[str, int, int, int]]:
    """(phase, start, end, GelSight frame count) in capture time from *_start/*_end events: a
    segment spans the image frames captured from its start event (less PHASE_SLACK_NS) to its
    end event, so `Episode.frames(sensor, phase)` finds every frame of the action. One 'grasp'
    segment over all frames when the bag publishes no phases."""
    result = []
    for phase in contract.PHASES:
        starts, ends = phases.get(f"{phase}_start"), phases.get(f"{phase}_end")
        if starts and ends and ends[-1] >= starts[0]:
            low, high = starts[0] - PHASE_SLACK_NS, ends[-1]
            inside = [s for s in image_stamps if low <= s <= high]
            start, end = (min(inside), max(inside)) if inside else (starts[0], ends[-1])
            result.append((phase, start, end, sum(start <= s <= end for s in gelsight_stamps)))
    if not result and gelsight_stamps:
        result.append(("grasp", min(gelsight_stamps), max(gelsight_stamps), len(gelsight_stamps)))
    return sorted(result, key=lambda item: item[2])


CONVERTER = RosbagConverter()
