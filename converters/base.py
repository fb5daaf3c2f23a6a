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

from vtlog.errors import SourceFormatError

# Bumped whenever a converter's output for the same input changes (re-runs then reconvert).
CONVERTER_VERSION = "1"

# Files the simulator leaves at a dataset root (ground truth); never part of a format.
IGNORED_ROOT_NAMES = frozenset({"vtlog_truth.json", "vtlog_truth"})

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


def inside_root(root: Path, relative: str, *, label_file: Path, line: int) -> Path:
    """`root/relative`, refused (before anything is read) when it leaves the dataset root."""
    candidate = Path(relative)
    resolved_root = root.resolve()
    target = (resolved_root / candidate).resolve()
    if candidate.is_absolute() or not target.is_relative_to(resolved_root):
        raise SourceFormatError(
            f"{relative!r} points outside the dataset root {root}; refusing to read it",
            path=label_file,
            line=line,
        )
    return target


def check_image(data: bytes, image_format: str, path: Path | str) -> None:
    """Raise SourceFormatError naming `path` unless `data` is a complete, decodable image."""
    if image_format == "jpeg":
        # libjpeg decodes a truncated file with only a warning: demand the end-of-image marker.
        if not data.startswith(b"\xff\xd8\xff") or not data.rstrip(b"\x00").endswith(_JPEG_END):
            raise SourceFormatError("is not a complete JPEG image (corrupt or truncated)", path=path)
    elif image_format == "png":
        if not data.startswith(b"\x89PNG\r\n\x1a\n"):
            raise SourceFormatError("is not a PNG image (wrong signature)", path=path)
    else:
        raise SourceFormatError(f"image format {image_format!r} is not png or jpeg", path=path)
    if cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED) is None:
        raise SourceFormatError(f"{image_format} data does not decode", path=path)


def image_format_of(name: str) -> str:
    """'png' or 'jpeg' from a file name."""
    suffix = Path(name).suffix.lower()
    if suffix == ".png":
        return "png"
    if suffix in (".jpg", ".jpeg"):
        return "jpeg"
    raise SourceFormatError("is not a .png or .jpg image file", path=name)


def read_label_lines(path: Path) -> tuple[list[tuple[int, str]], bool]:
    """Non-blank lines of a label file as (1-based line number, verbatim text without the
    newline), and whether the file ends with a newline (export rebuilds it exactly)."""
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SourceFormatError(f"cannot read label file: {err}", path=path) from err
    ends_with_newline = text.endswith("\n")
    lines = text.split("\n")
    if ends_with_newline:
        lines.pop()
    return [(number, line) for number, line in enumerate(lines, 1) if line.strip()], ends_with_newline


def rebuild_label_file(lines: Mapping[int, str], ends_with_newline: bool) -> bytes:
    """The label file from its numbered lines (lines never seen, i.e. blank ones, stay blank)."""
    if not lines:
        return b""
    last = max(lines)
    text = "\n".join(lines.get(number, "") for number in range(1, last + 1))
    return (text + ("\n" if ends_with_newline else "")).encode("utf-8")


def write_new_file(path: Path, data: bytes, base: Path) -> None:
    """Write an exported file under `base`, refusing to leave it or to overwrite anything."""
    resolved = path.resolve()
    if not resolved.is_relative_to(base.resolve()):
        raise SourceFormatError(f"exported file would leave the export folder {base}", path=path)
    if path.exists():
        raise SourceFormatError("exists already; export into an empty folder", path=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def bool_text(value: bool) -> str:
    """Metadata values are strings: 'true'/'false'."""
    return "true" if value else "false"
