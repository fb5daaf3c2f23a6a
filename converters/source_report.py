"""`vtlog inspect`: what a conversion would make of a source, before anything is written.

For a bag: its format, every topic with its type, count and timing (rate, jitter, gaps, the
header-stamp to bag-time offset), which topic fills which role, the grasps that would be made and
how they were found, the largest GelSight-to-camera pairing error by nearest capture time, and
every problem found. For a dataset folder: its format, the episodes it would make and the
problems planning found. Nothing is written.
"""

from __future__ import annotations

import statistics
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

from converters.errors import SourceFormatError

GAP_FACTOR = 2.0  # an interval over twice the stream's median interval is a gap


@dataclass(frozen=True)
class StreamTiming:
    """The timing of one recorded topic (times in ms, rate in Hz)."""

    topic: str
    msgtype: str
    messages: int
    role: str | None
    rate_hz: float | None
    jitter_ms: float | None  # standard deviation of the intervals between messages
    gaps: int  # intervals over GAP_FACTOR x the median interval
    largest_gap_ms: float | None
    stamp_offset_ms: float | None  # median of bag time - header stamp (transport latency)
    stamp_offset_max_ms: float | None
    stamps_backwards: int  # header stamps earlier than the previous one


def stream_timing(
    topic: str, msgtype: str, role: str | None, log_ns: Sequence[int], stamps: Sequence[int] | None
) -> StreamTiming:
    """Timing of a stream from its bag times and (where its messages have a header) stamps."""
    # In capture order: a driver's swapped frames are counted below, not as two gaps.
    times = sorted(stamps) if stamps else list(log_ns)
    intervals = [b - a for a, b in pairwise(times)]
    rate = jitter = largest = None
    gaps = 0
    if intervals and times[-1] > times[0]:
        rate = (len(times) - 1) / ((times[-1] - times[0]) / 1e9)
        jitter = statistics.pstdev(intervals) / 1e6
        median = statistics.median(intervals)
        gaps = sum(i > GAP_FACTOR * median for i in intervals)
        largest = max(intervals) / 1e6
    offset = offset_max = None
    backwards = 0
    if stamps:
        offsets = [log - stamp for log, stamp in zip(log_ns, stamps, strict=True)]
        offset, offset_max = statistics.median(offsets) / 1e6, max(offsets) / 1e6
        backwards = sum(b < a for a, b in pairwise(stamps))
    return StreamTiming(
        topic, msgtype, len(log_ns), role, rate, jitter, gaps, largest, offset, offset_max, backwards
    )


def largest_pairing_error_ns(tactile: Sequence[int], camera: Sequence[int]) -> int | None:
    """Over the tactile capture times, the largest distance to the nearest camera capture time
    (how far apart the frames a model sees side by side can be)."""
    ordered = sorted(camera)
    if not tactile or not ordered:
        return None
    worst = 0
    for stamp in tactile:
        index = bisect_left(ordered, stamp)
        near = [ordered[i] for i in (index - 1, index) if 0 <= i < len(ordered)]
        worst = max(worst, min(abs(stamp - n) for n in near))
    return worst


@dataclass
class SourceReport:
    """What `vtlog inspect` found in one source (a bag, or a dataset folder)."""

    path: str
    format: str
    streams: list[StreamTiming] = field(default_factory=list)
    roles: dict[str, str] = field(default_factory=dict)
    split: str | None = None
    grasps: list[dict[str, Any]] = field(default_factory=list)
    summary: str | None = None
    pairing_error_ms: float | None = None
    problems: list[str] = field(default_factory=list)
    failing: int = 0  # grasps (or the whole source) the conversion would refuse, by the problems

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def lines(self) -> list[str]:
        """The report as text, one fact a line."""
        out = [f"{self.path}: {self.format}"]
        if self.streams:
            out.append(
                f"  {'topic':<44} {'type':<34} {'msgs':>6} {'Hz':>7} {'jitter':>8} {'gaps':>5} {'offset':>8}  role"
            )
            for s in self.streams:
                out.append(
                    f"  {s.topic:<44} {s.msgtype:<34} {s.messages:>6} {_num(s.rate_hz, 7, 1)} "
                    f"{_num(s.jitter_ms, 8, 2, 'ms')} {s.gaps:>5} {_num(s.stamp_offset_ms, 8, 1, 'ms')}  {s.role or '-'}"
                )
        for role, topic in sorted(self.roles.items()):
            out.append(f"  role {role:<16} <- {topic}")
        if self.split:
            out.append(f"  grasps: {len(self.grasps)}, found by {self.split}")
        for grasp in self.grasps:
            out.append(f"    {grasp['name']}: {grasp['span']}  {grasp['why']}")
        if self.pairing_error_ms is not None:
            out.append(
                f"  pairing: each GelSight frame with the camera frame nearest in capture time, "
                f"largest error {self.pairing_error_ms:.1f} ms"
            )
        if self.summary:
            out.append(f"  conversion would say: {self.summary}")
        out.extend(f"  problem: {p}" for p in self.problems)
        if self.failing and not self.grasps:
            out.append("  conversion would fail (see the problems)")
        elif self.failing:
            out.append(f"  conversion would refuse {counted(self.failing, 'grasp')} (see the problems)")
        elif not self.problems:
            out.append("  no problems found")
        return out


def counted(number: int, noun: str) -> str:
    """'1 grasp', '2 grasps'."""
    return f"{number} {noun}{'s' * (number != 1)}"


def _num(value: float | None, width: int, digits: int, unit: str = "") -> str:
    text = f"{value:.{digits}f}{unit}" if value is not None else "-"
    return f"{text:>{width}}"


def inspect_sources(
    path: Path, *, topic_map: Path | None = None, split: str | None = None, salvage: bool = False
) -> list[SourceReport]:
    """One report per bag below `path`, or one for a dataset folder; SourceFormatError for a
    path that matches no format."""
    from converters import detect_format
    from converters.rosbag import CONVERTER, bag_root, bags_below, episode_stems

    if not path.exists():
        raise SourceFormatError("does not exist", path=path)
    bags = bags_below(path)
    if bags:
        converter = CONVERTER.with_topic_map(topic_map) if topic_map else CONVERTER
        converter = converter.with_split(split or "auto").with_salvage(salvage)
        root = bag_root(path)
        stems = episode_stems([bag.resolve() for bag in bags], root)
        return [
            converter.inspect_bag(bag, stems[bag.resolve()], bag.resolve().relative_to(root).as_posix())
            for bag in bags
        ]
    dataset = detect_format(path)
    report = SourceReport(str(path), f"{dataset.name} dataset")
    planned = dataset.plan(path)
    report.split = "the dataset's label files"
    for source in planned:
        if source.problem:
            report.problems.append(f"{source.output_name}: {source.problem}")
            report.failing += 1
        else:
            report.grasps.append(
                {"name": source.output_name.removesuffix(".mcap"), "span": source.source, "why": source.kind}
            )
    report.streams = []
    report.summary = f"{len(planned)} episodes; frames without timestamps are placed at 30 Hz"
    return [report]
