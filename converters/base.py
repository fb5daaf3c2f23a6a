"""What every source format provides: the `Converter` protocol, the planned `EpisodeSource`,
and the checks all converters share (image decoding, paths that stay inside the dataset)."""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from converters.errors import SourceFormatError
from vtlog import __version__
from vtlog.episode import contract
from vtlog.episode.image_header import ImageHeader, ImageHeaderError, image_header, png_is_whole

# Bumped whenever a converter's output for the same input changes (re-runs then reconvert).
# 2: labels, phases and source records written (and flushed) before the frames, for salvage.
# 3: rosbag images keep the recording's frame_id; its metadata says how the grasps were found.
CONVERTER_VERSION = "3"

# Files the simulator leaves at a dataset root (ground truth); never part of a format.
IGNORED_ROOT_NAMES = frozenset({contract.TRUTH_FILE, contract.TRUTH_ARRAYS})

_JPEG_END = b"\xff\xd9"


@dataclass(frozen=True)
class EpisodeSource:
    """One episode as planned from a source: who it is, where it goes, what it reads.

    Cheap to build (listing and label parsing only) and picklable, so the orchestration can
    fingerprint it for idempotency and ship it to a worker process. `problem` is set when
    planning already found the episode unreadable (malformed label line, missing folder):
    it is then reported as a failure of this episode, not of the whole dataset.
    """

    format: str
    root: str  # the dataset root, absolute
    dataset: str
    object: str
    episode_id: str
    kind: str  # "grasp" | "slip"
    source: str  # path of the episode's source relative to the root (folder or bag)
    files: tuple[str, ...] = ()  # every file the conversion reads, relative to the root
    details: Mapping[str, str] = field(default_factory=dict)  # format-specific facts
    problem: str | None = None

    @property
    def output_name(self) -> str:
        """Relative output path: <dataset>/[<split>/]<object>/<episode_id>.mcap."""
        split = self.details.get("split", "")
        group = "".join(f"{safe_name(part)}/" for part in split.split("/") if part)
        return f"{safe_name(self.dataset)}/{group}{safe_name(self.object)}/{safe_name(self.episode_id)}.mcap"

    def episode_info(self, **facts: str) -> dict[str, str]:
        """The episode's `vtlog.episode` metadata record: who it is and what wrote it, plus `facts`."""
        return {
            "dataset": self.dataset,
            "format": self.format,
            "object": self.object,
            "object_class": self.object,
            "episode_id": self.episode_id,
            "kind": self.kind,
            "source": self.source,
            "converter_version": CONVERTER_VERSION,
            "vtlog_version": __version__,
            **facts,
        }

    def fingerprint(self) -> str:
        """Sizes and mtimes of every source file, the label facts and the converter version."""
        digest = hashlib.sha256()
        digest.update(f"{self.format}\0{CONVERTER_VERSION}\0".encode())
        digest.update(json.dumps(dict(self.details), sort_keys=True).encode())
        root = Path(self.root)
        for name in self.files:
            try:
                stat = (root / name).stat()
                digest.update(f"{name}\0{stat.st_size}\0{stat.st_mtime_ns}\0".encode())
            except OSError:
                digest.update(f"{name}\0missing\0".encode())
        return digest.hexdigest()[:32]


@dataclass(frozen=True)
class ConvertedEpisode:
    """What a conversion wrote, for the manifest: labels and the episode metadata."""

    labels: dict[str, Any]
    info: dict[str, str]
    frames: dict[str, int]


@runtime_checkable
class Converter(Protocol):
    """A source format. Adding a format is one module with one object of this shape,
    registered in `converters/__init__.py`."""

    name: str
    description: str

    def detect(self, path: Path) -> bool:
        """True if `path` looks like this format (cheap: names only, no images read)."""
        ...

    def plan(self, src: Path) -> list[EpisodeSource]:
        """List the episodes of a source with their identity and files (no images read)."""
        ...

    def convert(self, episode: EpisodeSource, out_path: Path, overwrite: bool = False) -> ConvertedEpisode:
        """Write one episode MCAP file atomically; SourceFormatError names file and line."""
        ...


@runtime_checkable
class Exporter(Protocol):
    """A format that can rebuild its source layout byte for byte from episodes."""

    name: str

    def export(self, episodes: Sequence[Path], out_dir: Path) -> list[Path]:
        """Rebuild the source files of `episodes` under `out_dir`; returns the files written."""
        ...


def safe_name(text: str) -> str:
    """A file-name-safe form of an identifier (keeps letters, digits, '.', '-', '_')."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")
    return cleaned or "_"


def inside_root(root: Path, relative: str, *, label_file: Path, line: int, under: str = "") -> Path:
    """`root/under/relative` (`relative` as a label file names it), refused before anything is read
    when it leaves the dataset root, by `..`, by an absolute path or through a link."""
    if "\x00" in relative:
        raise SourceFormatError(
            f"{relative!r} holds a NUL byte; not a folder name", path=label_file, line=line
        )
    candidate = Path(relative)
    if candidate.is_absolute():
        raise SourceFormatError(
            f"{relative!r} is an absolute path; a label file names its folders relative to the dataset root {root}",
            path=label_file,
            line=line,
        )
    resolved_root = root.resolve()
    target = (resolved_root / under / candidate).resolve()
    if not target.is_relative_to(resolved_root):
        raise SourceFormatError(
            f"{relative!r} points outside the dataset root {root} (through '..' or a link); refusing to read it",
            path=label_file,
            line=line,
        )
    return target


def check_inside_root(root: Path, path: Path) -> None:
    """Refuse a file that is, or lies below, a link leading out of the dataset root."""
    resolved = path.resolve()
    if not resolved.is_relative_to(root.resolve()):
        raise SourceFormatError(
            f"is a link to {resolved}, outside the dataset root {root}; vtlog reads only files inside the dataset",
            path=path,
        )


def check_image(data: bytes, image_format: str, path: Path | str) -> ImageHeader:
    """The header of `data`; SourceFormatError naming `path` unless it is a complete, decodable
    image of a size vtlog takes (the size is read from the header before anything is decoded)."""
    if image_format == "jpeg" and not data.rstrip(b"\x00").endswith(_JPEG_END):
        # libjpeg decodes a truncated file with only a warning: demand the end-of-image marker.
        raise SourceFormatError("is not a complete JPEG image (corrupt or truncated)", path=path)
    try:
        header = image_header(data, image_format)
    except ImageHeaderError as err:
        raise SourceFormatError(str(err), path=path) from err
    too_large = header.too_large()
    if too_large:
        raise SourceFormatError(f"{image_format} image {too_large}; refusing to decode it", path=path)
    if image_format == "png" and png_is_whole(data):
        return header  # proven whole without decoding it (checked against libpng in tests/episode)
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise SourceFormatError(f"{image_format} data does not decode", path=path)
    if decoded.shape[:2] != (header.height, header.width):
        raise SourceFormatError(
            f"decodes to {decoded.shape[1]}x{decoded.shape[0]} but its header says {header.width}x{header.height}",
            path=path,
        )
    return header


def read_source_image(root: Path, name: str, image_format: str) -> tuple[bytes, ImageHeader]:
    """The bytes and header of image file `name` below `root`, refused (naming the file) unless
    it lies inside the dataset root and is a complete, decodable `image_format` image."""
    path = root / name
    check_inside_root(root, path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise SourceFormatError(f"cannot read: {err}", path=path) from err
    return data, check_image(data, image_format, path)


@dataclass
class StreamShapes:
    """Every frame of a stream has the stream's size, channel count and format: the first frame
    of each stream sets them, a later frame that differs is refused, naming both."""

    first: dict[str, tuple[ImageHeader, str]] = field(default_factory=dict)

    def check(self, stream: str, header: ImageHeader, where: str | Path) -> None:
        """Record or compare a frame of `stream` (`where` names its file, or topic and time)."""
        known = self.first.setdefault(stream, (header, str(where)))
        reference, first_where = known
        if (header.width, header.height, header.channels, header.format) != (
            reference.width, reference.height, reference.channels, reference.format,
        ):  # fmt: skip
            raise SourceFormatError(
                f"{stream} frame is {describe_shape(header)} but the stream's first frame ({first_where}) is "
                f"{describe_shape(reference)}: every frame of a stream must have one size, channel count and format",
                path=str(where),
            )


def describe_shape(header: ImageHeader) -> str:
    """'640x480 png, 3 channels'."""
    return f"{header.width}x{header.height} {header.format}, {header.channels} channel{'s' * (header.channels != 1)}"


def image_format_of(name: str) -> str:
    """'png' or 'jpeg' from a file name."""
    suffix = Path(name).suffix.lower()
    if suffix == ".png":
        return "png"
    if suffix in (".jpg", ".jpeg"):
        return "jpeg"
    raise SourceFormatError("is not a .png or .jpg image file", path=name)
