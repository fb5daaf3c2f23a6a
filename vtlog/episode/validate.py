"""`vtlog validate`: is an episode file intact (CRCs) and does it keep the contract
(required topics, schemas, timestamps, frame ids, decodable images)?"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, cast

import cv2
import numpy as np
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from vtlog.episode import contract
from vtlog.episode.errors import EpisodeFileError
from vtlog.episode.image_header import ImageHeader, ImageHeaderError, image_header
from vtlog.episode.mcap_io import (
    LIBRARY_READ_ERRORS,
    MAX_RECORD_BYTES,
    BoundedReads,
    chunk_records,
    describe_damage,
)
from vtlog.episode.reader import RAW_LAYOUTS, Episode, decode_raw, stamp_ns, timestamp_ns
from vtlog.errors import VtlogError

MAX_PROBLEMS_PER_KIND = 5  # a broken stream reports its first few frames, not thousands of lines


@dataclass
class ValidationReport:
    """What `validate_episode` found in one file."""

    path: Path
    problems: list[str] = field(default_factory=list)
    messages_checked: int = 0
    images_decoded: int = 0
    _per_kind: dict[str, int] = field(default_factory=lambda: defaultdict(int), repr=False)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, kind: str, text: str) -> None:
        self._per_kind[kind] += 1
        count = self._per_kind[kind]
        if count <= MAX_PROBLEMS_PER_KIND:
            self.problems.append(text)
        elif count == MAX_PROBLEMS_PER_KIND + 1:
            self.problems.append(f"... more {kind} problems not listed")


def check_crcs(path: Path) -> str | None:
    """Stream the whole file validating every chunk CRC and the data-section CRC (one record in
    memory at a time, each chunk's declared size checked before it is decompressed)."""
    try:
        with path.open("rb") as file:
            stream = cast(IO[bytes], BoundedReads(file))
            reader = StreamReader(
                stream, validate_crcs=True, emit_chunks=True, record_size_limit=MAX_RECORD_BYTES
            )
            for record in reader.records:
                if isinstance(record, Chunk):
                    chunk_records(record, path, stream.tell())
    except EpisodeFileError as err:
        return err.reason
    except LIBRARY_READ_ERRORS as err:
        return describe_damage(path, err)
    return None


def image_shape(schema_name: str, message: Any) -> tuple[ImageHeader | None, str | None]:
    """(What an image message declares, why it cannot be used); the header is read before any
    pixel, and an image larger than vtlog decodes is refused."""
    if schema_name == contract.COMPRESSED_IMAGE:
        if message.format not in ("png", "jpeg"):
            return None, f"format {message.format!r} is not 'png' or 'jpeg'"
        try:
            header = image_header(bytes(message.data), message.format)
        except ImageHeaderError as err:
            return None, f"data is not a {message.format} image ({err})"
        return header, header.too_large()
    channels, item_size = RAW_LAYOUTS.get(message.encoding, (1, 1))
    header = ImageHeader(message.encoding, int(message.width), int(message.height), channels, 8 * item_size)
    if header.pixels == 0:  # no bytes to disagree with, so it would decode to an empty array
        return header, f"image is {header.width}x{header.height}: it has no pixels"
    return header, header.too_large()


def image_problem(schema_name: str, message: Any, header: ImageHeader | None = None) -> str | None:
    """Why an image message does not decode, or None when it does."""
    if header is None:
        header, problem = image_shape(schema_name, message)
        if problem:
            return problem
    if schema_name == contract.COMPRESSED_IMAGE:
        decoded = cv2.imdecode(np.frombuffer(bytes(message.data), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if decoded is None:
            return f"{message.format} data does not decode"
        return None
    try:
        decode_raw(message.encoding, bytes(message.data), message.width, message.height)
    except VtlogError as err:
        return str(err)
    return None


def _shape_text(shape: tuple[int, int, int, str]) -> str:
    width, height, channels, image_format = shape
    return f"{width}x{height} {image_format}, {channels} channel{'s' * (channels != 1)}"


def _robot_declined(episode: Episode) -> bool:
    """An exploration the robot chose not to grasp has no outcome to label: no grasp phase and
    a recorded robot decision without a threshold."""
    if not episode.has(contract.ROBOT_DECISION) or not episode.has(contract.GRASP_PHASE):
        return False
    if any(segment.phase == "grasp" for segment in episode.phases):
        return False
    return not any(m.message.decided for m in episode.messages(contract.ROBOT_DECISION))


def _unlabelled_recording(episode: Episode) -> bool:
    """A lab's own recording whose grasps were found from its signals (gripper, tactile contact,
    or the whole bag) records no outcome: it is replayed for a decision, not trained on."""
    return episode.info.get("grasp_split") in ("gripper", "contact", "none")


def validate_episode(path: str | Path, *, decode_images: bool = True) -> ValidationReport:
    """Check one episode file; never raises for a bad file, the report lists what is wrong."""
    file_path = Path(path)
    report = ValidationReport(file_path)
    try:
        episode = Episode.open(file_path)
    except EpisodeFileError as err:
        report.problems.append(err.reason)
        return report
    crc_problem = check_crcs(file_path)
    if crc_problem:
        report.problems.append(crc_problem)
        return report

    topics = episode.topics
    for topic in contract.REQUIRED_TOPICS:
        if topic not in topics or topics[topic].message_count == 0:
            report.add("topic", f"required topic {topic} is missing")
    labelled = episode.has(contract.GRASP_LABEL) or episode.has(contract.SLIP_LABEL)
    if not labelled and not _robot_declined(episode) and not _unlabelled_recording(episode):
        report.add("topic", f"no label: neither {contract.GRASP_LABEL} nor {contract.SLIP_LABEL} is present")
    for topic, info in topics.items():
        allowed = contract.TOPIC_SCHEMAS.get(topic)
        if topic.startswith(contract.ATTENTION_PREFIX):
            allowed = frozenset({contract.COMPRESSED_IMAGE})
        if allowed is not None and info.schema_name not in allowed:
            report.add(
                "schema", f"{topic} has schema {info.schema_name!r}; the contract allows {sorted(allowed)}"
            )
    if not episode.info:
        report.add("metadata", f"metadata record {contract.EPISODE_METADATA!r} is missing")

    last_log: dict[str, int] = {}
    last_stamp: dict[str, int] = {}
    recorded_out_of_order = _recorded_out_of_order(episode.info or {})
    frame_ids: dict[str, str] = {}
    shapes: dict[str, tuple[int, int, int, str]] = {}
    try:
        for recorded in episode.messages(file_order=True):
            report.messages_checked += 1
            topic, message = recorded.topic, recorded.message
            where = f"{topic} message {recorded.sequence} (log time {recorded.log_time_ns})"
            if topic in last_log and recorded.log_time_ns < last_log[topic]:
                report.add("time", f"{where}: log time goes backwards")
            last_log[topic] = recorded.log_time_ns
            if hasattr(message, "timestamp"):
                stamp = timestamp_ns(message)
                if stamp == 0:
                    report.add("time", f"{where}: timestamp is not set (Rerun would place it at 1970)")
                elif topic in last_stamp and stamp < last_stamp[topic]:
                    if recorded_out_of_order.get(topic, 0) > 0:
                        recorded_out_of_order[topic] -= 1  # one the source stamped so
                    else:
                        report.add("time", f"{where}: capture timestamp goes backwards")
                last_stamp[topic] = stamp
            if recorded.schema_name in (contract.COMPRESSED_IMAGE, contract.RAW_IMAGE):
                frame_id = str(message.frame_id)
                if frame_ids.setdefault(topic, frame_id) != frame_id:
                    report.add(
                        "frame_id", f"{where}: frame_id {frame_id!r} differs from {frame_ids[topic]!r}"
                    )
                header, problem = image_shape(recorded.schema_name, message)
                if header is not None:
                    shape = (header.width, header.height, header.channels, header.format)
                    first = shapes.setdefault(topic, shape)
                    if first != shape:
                        report.add(
                            "shape",
                            f"{where}: frame is {_shape_text(shape)} but the stream's first is {_shape_text(first)}",
                        )
                if problem:
                    report.add("image", f"{where}: {problem}")
                elif decode_images:
                    problem = image_problem(recorded.schema_name, message, header)
                    if problem:
                        report.add("image", f"{where}: {problem}")
                    else:
                        report.images_decoded += 1
            if topic == contract.GRASP_PHASE and recorded.schema_name == "vtlog.GraspPhase":
                if message.phase not in contract.PHASES:
                    report.add("phase", f"{where}: unknown phase {message.phase!r}")
                if stamp_ns(message.end) < stamp_ns(message.start):
                    report.add("phase", f"{where}: phase ends before it starts")
            if recorded.schema_name == "vtlog.GraspLabel" and message.outcome == 0:
                report.add("label", f"{where}: outcome is unknown")
    except EpisodeFileError as err:
        report.problems.append(err.reason)
    return report


def _recorded_out_of_order(info: dict[str, str]) -> dict[str, int]:
    """Per topic, how many backward capture stamps the episode's metadata says the recording
    itself has (contract.CAPTURE_OUT_OF_ORDER); {} where it says none or cannot be read."""
    try:
        declared = json.loads(info.get(contract.CAPTURE_OUT_OF_ORDER, "{}"))
    except ValueError:
        return {}
    if not isinstance(declared, dict):
        return {}
    return {str(k): int(v) for k, v in declared.items() if isinstance(v, int)}
