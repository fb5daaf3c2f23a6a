"""The files of a ROS bag, checked before it is read, so that a recording its recorder did not
finish either converts in full or fails saying what is wrong and what to run, never short in
silence.

* A ROS 1 `.bag` starts with its magic: an empty or foreign file is said to be one at once
  (reindexing or salvaging it cannot help).
* A ROS 2 bag folder's storage is compared with its metadata.yaml. rosbags opens a `.db3`
  immutable, so a non-empty `-wal` beside it (the recorder never closed the database) is not
  read; a storage holding fewer messages than metadata.yaml lists (overall or per topic) and a
  storage file that its `relative_file_paths` does not list are lost data too. Each is a
  SourceFormatError unless `salvage`, which reads what it can (every storage file of the folder)
  and says what it did not in the reader's `notes`.
* A folder holding a `.mcap` or `.db3` but no metadata.yaml (the recorder was killed before it
  wrote it) is a ROS 2 bag as well: a lone storage file is read on its own (an MCAP file embeds
  its schemas and summary, a `.db3` its tables), several are an error saying to reindex.
* A bag passed as one of its files (a storage file, metadata.yaml) is its folder (`bag_of_file`).

The user's files are only ever read: SQLite databases are opened immutable, by rosbags.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path, PurePath
from typing import Any, cast

import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.typesys.store import Typestore

from converters.bag_salvage import ROS1_MAGIC
from converters.errors import SourceFormatError

METADATA = "metadata.yaml"
STORAGE_SUFFIXES = (".mcap", ".db3")  # what rosbags reads without metadata.yaml
COMPRESSED_SUFFIXES = (".mcap.zstd", ".db3.zstd")  # rosbag2 file compression
MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_SMALLEST_CHUNK = 100  # bytes: an MCAP file this small holds its header at most, no message
SQLITE_MAGIC = b"SQLite format 3\x00"
# A folder with more entries than this before a storage file is no bag without metadata.yaml
# (bag detection stays cheap on image datasets of 100,000 files a folder).
SCAN_LIMIT = 64
TOPICS_SHOWN = 4  # topics named in a message about lost messages


class CheckedReader(AnyReader):
    """AnyReader of a ROS 2 bag whose storage `check` compares with its metadata.yaml; `notes`
    say what a salvage or a bag without metadata.yaml read, and what it could not."""

    def __init__(
        self,
        bag: Path,
        paths: Sequence[Path],
        typestore: Typestore,
        *,
        salvage: bool,
        notes: Sequence[str] = (),
        unlisted: Sequence[str] = (),
        unread: Sequence[str] = (),
    ) -> None:
        super().__init__(list(paths), default_typestore=typestore)
        self.bag, self.salvage = bag, salvage
        self.notes = list(notes)
        self.unlisted = list(unlisted)  # storage files metadata.yaml does not list
        self.unread = list(unread)  # of those, the ones not read (file-compressed bags)

    def check(self) -> None:
        """Raise SourceFormatError (closing the reader) where the storage lost messages that
        metadata.yaml lists, unless salvaging: then add to `notes` what was not read."""
        problems, fixes = self._problems()
        if not problems or self.salvage:
            return
        held = sum(self._stored_counts().values())
        self.close()
        what = f"the {held} messages it holds" if not self.unlisted else "every storage file in the folder"
        raise SourceFormatError(
            f"{'; '.join(problems)}. {' '.join(dict.fromkeys(fixes))} Or pass --salvage to convert "
            f"{what} and say what was not read",
            path=self.bag,
        )

    def _problems(self) -> tuple[list[str], list[str]]:
        """What was lost and what to run for each; salvage notes added on the way."""
        problems: list[str] = []
        fixes: list[str] = []
        for db in self._databases():
            wal = _unmerged_log(db)
            if wal is None:
                continue
            size = _size(wal.stat().st_size)
            problems.append(
                f"{db.name} has a {size} write-ahead log {wal.name} that was never merged into it "
                "(the recorder did not close the database), and the log is not read"
            )
            fixes.append(merge_log_fix(self.bag, db) + ".")
            self.notes.append(f"{wal.name} ({size}, the recorder's last writes) not read")
        if self.unlisted:
            names = ", ".join(self.unlisted)
            verb = "is" if len(self.unlisted) == 1 else "are"
            problems.append(
                f"{names} {verb} in the folder but not in metadata.yaml's relative_file_paths (metadata.yaml "
                "was written before the recording ended)"
            )
            fixes.append(
                f"`ros2 bag reindex {self.bag}` (on a copy) rewrites metadata.yaml to list every file."
            )
            read = [name for name in self.unlisted if name not in self.unread]
            if read:
                self.notes.append(f"read {', '.join(read)} too, which metadata.yaml does not list")
            if self.unread:
                them = "it" if len(self.unread) == 1 else "them"
                self.notes.append(f"{', '.join(self.unread)} not read (metadata.yaml does not list {them})")
        short = self._short_of_metadata()
        if short:
            problems.append(short)
            if not fixes:
                fixes.append(
                    "Find the missing part of the recording (a write-ahead log deleted, a file cut or "
                    f"replaced); else `ros2 bag reindex {self.bag}` (on a copy) rewrites metadata.yaml "
                    "to what the storage holds."
                )
            self.notes.append(short.replace("its storage holds", "read"))
        return problems, fixes

    def _short_of_metadata(self) -> str | None:
        """What the storage lacks of the counts metadata.yaml lists, or None."""
        info = _metadata(self.bag)
        if info is None:
            return None
        stored = self._stored_counts()
        listed: dict[str, int] = {}
        for topic in info.get("topics_with_message_count") or []:
            name = str(topic["topic_metadata"]["name"])
            listed[name] = listed.get(name, 0) + int(topic.get("message_count") or 0)
        total = int(info.get("message_count") or 0)
        short = {t: (stored.get(t, 0), n) for t, n in sorted(listed.items()) if stored.get(t, 0) < n}
        held = sum(stored.values())
        if not short and held >= total:
            return None
        topics = ", ".join(f"{t} {have} of {n}" for t, (have, n) in list(short.items())[:TOPICS_SHOWN])
        if len(short) > TOPICS_SHOWN:
            topics += f" and {len(short) - TOPICS_SHOWN} more topics"
        return f"its storage holds {held} of the {total} messages metadata.yaml lists" + (
            f" ({topics})" if topics else ""
        )

    def _stored_counts(self) -> Counter[str]:
        """Messages per topic that the storage files hold (as rosbags will read them)."""
        counts: Counter[str] = Counter()
        for reader in cast(Sequence[Reader2], self.readers):
            storage: Any = reader.storage
            parts = storage.storages if isinstance(storage, DirectoryReader) else [storage]
            for part in parts:
                for connection in part.connections:
                    counts[connection.topic] += connection.msgcount
        return counts

    def _databases(self) -> list[Path]:
        """The sqlite3 files this reader reads, as they lie in the bag folder."""
        files = [p for p in self.paths if isinstance(p, Path) and p.is_file()]
        if any(p.is_dir() for p in self.paths):
            info = _metadata(self.bag) or {}
            files = [self.bag / PurePath(str(x)).name for x in info.get("relative_file_paths") or []]
        return [p for p in files if p.suffix == ".db3"]


def _unmerged_log(db: Path) -> Path | None:
    """The non-empty write-ahead log beside a database, which an immutable open does not read."""
    wal = db.with_name(db.name + "-wal")
    return wal if wal.is_file() and wal.stat().st_size else None


def merge_log_fix(bag: Path, db: Path) -> str:
    """How to merge a database's write-ahead log, on a copy (never on the recording)."""
    return (
        f"Merge the log on a copy, never on the recording: `cp -r {bag} COPY && sqlite3 COPY/{db.name} "
        "'PRAGMA wal_checkpoint(TRUNCATE)'`, then convert COPY"
    )


def unmerged_log_hint(bag: Path) -> str | None:
    """What to run on a bag folder that does not open where a database's write-ahead log was
    never merged (its tables may be in the log alone), or None."""
    for db in sorted(bag.glob("*.db3")) if bag.is_dir() else []:
        wal = _unmerged_log(db)
        if wal is not None:
            return (
                f". {db.name} has a {_size(wal.stat().st_size)} write-ahead log {wal.name} never merged "
                f"into it (the recorder did not close the database). {merge_log_fix(bag, db)}"
            )
    return None


def not_a_bag(path: Path) -> str | None:
    """Why a `.bag` file is no ROS 1 bag at all (empty, too short, another format), or None for
    one that starts with the magic, however it ends."""
    if not path.is_file():
        return None
    with path.open("rb") as stream:
        head = stream.read(len(ROS1_MAGIC))
    if not head:
        return "is an empty file (0 bytes), not a ROS 1 bag: there is nothing to convert or salvage"
    if head.startswith(ROS1_MAGIC):
        return None
    if ROS1_MAGIC.startswith(head):
        return (
            f"holds only {len(head)} bytes, part of the #ROSBAG V2.0 magic: the recorder stopped before "
            "writing any message, so there is nothing to convert or salvage"
        )
    other = _format_of(head)
    return f"is not a ROS 1 bag (no #ROSBAG V2.0 magic at its start{'; ' + other if other else ''})"


def _format_of(head: bytes) -> str | None:
    if head.startswith(MCAP_MAGIC):
        return "it is an MCAP file: put it in a folder of its own and convert the folder"
    if SQLITE_MAGIC.startswith(head):
        return "it is an SQLite database: a ROS 2 .db3 belongs in a bag folder"
    if head.isascii():
        return "it starts with text"
    return None


def storage_files(folder: Path) -> list[Path]:
    """The storage files of a ROS 2 bag folder (plain or zstd file-compressed), by name."""
    suffixes = STORAGE_SUFFIXES + COMPRESSED_SUFFIXES
    return sorted(p for p in folder.iterdir() if p.name.endswith(suffixes) and p.is_file())


def is_ros2_storage(path: Path) -> bool:
    """A ROS 2 storage file by its first bytes: an MCAP file of the `ros2` profile (vtlog's own
    episodes are MCAP files too), or an SQLite database named `.db3`."""
    try:
        with path.open("rb") as stream:
            head = stream.read(256)
    except OSError:
        return False
    if path.suffix == ".db3":
        return head.startswith(SQLITE_MAGIC)
    if path.suffix != ".mcap" or not head.startswith(MCAP_MAGIC) or head[8:9] != b"\x01":
        return False
    # Header record: opcode, uint64 length, then the profile as a uint32-length string.
    start = len(MCAP_MAGIC) + 9
    length = int.from_bytes(head[start : start + 4], "little")
    return head[start + 4 : start + 4 + length] == b"ros2"


def lone_recordings(folder: Path, limit: int | None = SCAN_LIMIT) -> list[Path]:
    """The ROS 2 storage files of a folder that has no metadata.yaml (a recorder killed before
    writing it); empty for any other folder, and for one with no such file among its first
    `limit` entries (a folder of vtlog episodes or images)."""
    if not folder.is_dir() or (folder / METADATA).exists():
        return []
    found: list[Path] = []
    try:
        with os.scandir(folder) as entries:
            for count, entry in enumerate(entries):
                if limit is not None and count >= limit and not found:
                    return []
                path = Path(entry.path)
                if entry.name.endswith(STORAGE_SUFFIXES) and entry.is_file() and is_ros2_storage(path):
                    found.append(path)
    except OSError:
        return []
    return sorted(found)


def is_ros2_bag(path: Path) -> bool:
    """A ROS 2 bag folder: metadata.yaml, or ROS 2 storage files without one."""
    return path.is_dir() and ((path / METADATA).is_file() or bool(lone_recordings(path)))


def bag_of_file(path: Path) -> Path | None:
    """The ROS 2 bag folder a file passed by itself belongs to (its metadata.yaml or one of its
    storage files), else None."""
    if not path.is_file():
        return None
    folder = path.parent
    if (folder / METADATA).is_file() and (
        path.name == METADATA or path.name.endswith(STORAGE_SUFFIXES + COMPRESSED_SUFFIXES)
    ):
        return folder
    if not (folder / METADATA).exists() and is_ros2_storage(path):
        return folder
    return None


def bag_reader(bag: Path, salvage: bool, typestore: Typestore) -> AnyReader:
    """The reader of `bag` (unopened): SourceFormatError for a `.bag` that is no bag, and for a
    folder of several storage files but no metadata.yaml unless `salvage`. A ROS 2 reader's
    `check` compares what it read with metadata.yaml once it is open."""
    refused = not_a_bag(bag)
    if refused:
        raise SourceFormatError(refused, path=bag)
    if bag.is_file():
        return AnyReader([bag], default_typestore=typestore)
    if not (bag / METADATA).exists():
        return _reader_without_metadata(bag, salvage, typestore)
    info = _metadata(bag)
    if info is None:  # rosbags says what is wrong with it
        return CheckedReader(bag, [bag], typestore, salvage=salvage)
    listed = [PurePath(str(x)).name for x in info.get("relative_file_paths") or []]
    unlisted = [p.name for p in storage_files(bag) if p.name not in listed]
    if not (salvage and unlisted):
        return CheckedReader(bag, [bag], typestore, salvage=salvage, unlisted=unlisted)
    if str(info.get("compression_mode") or "none").lower() != "none":
        # rosbags decompresses a compressed bag's files by metadata.yaml only.
        return CheckedReader(bag, [bag], typestore, salvage=True, unlisted=unlisted, unread=unlisted)
    files = [bag / name for name in listed if (bag / name).is_file()] + [bag / n for n in unlisted]
    return CheckedReader(bag, files, typestore, salvage=True, unlisted=unlisted)


def _reader_without_metadata(bag: Path, salvage: bool, typestore: Typestore) -> CheckedReader:
    files = lone_recordings(bag, limit=None)
    names = ", ".join(p.name for p in files) or "no storage file"
    if not files or (len(files) > 1 and not salvage):
        raise SourceFormatError(
            f"has {names} but no metadata.yaml (the recorder was killed before writing it): run "
            f"`ros2 bag reindex {bag}` (on a copy) to write it, then convert"
            + (", or pass --salvage to read each file without it" if len(files) > 1 else ""),
            path=bag,
        )
    note = (
        f"no metadata.yaml: read {names} on {'its' if len(files) == 1 else 'their'} own (the "
        f"recorder was killed before writing it; `ros2 bag reindex {bag}` writes it)"
    )
    return CheckedReader(bag, files, typestore, salvage=salvage, notes=[note])


def salvage_reads(bag: Path) -> bool:
    """Whether --salvage can read `bag` should it not open (`bag_salvage`: ROS 1 and MCAP)."""
    if bag.is_file():
        return True
    mcap = any(f.stat().st_size > MCAP_SMALLEST_CHUNK for f in bag.glob("*.mcap"))
    return mcap or any(bag.glob("*.mcap.zstd"))


def storage_of(bag: Path) -> str | None:
    """What a `.bag` file that is no bag is ('empty file, not a bag'), or 'ROS 2 bag without
    metadata.yaml, mcap storage (x.mcap)'; None for any other bag (`_bag_format` says it)."""
    if bag.is_file():
        refused = not_a_bag(bag)
        if refused is None:
            return None
        size = bag.stat().st_size
        if size == 0:
            return "empty file, not a bag"
        if size < len(ROS1_MAGIC) and refused.startswith("holds only"):
            return f"the first {size} bytes of a ROS 1 bag's magic, no bag"
        return "not a ROS 1 bag (no #ROSBAG V2.0 magic)"
    if (bag / METADATA).exists():
        return None
    files = lone_recordings(bag, limit=None)
    kinds = sorted({"mcap" if p.suffix == ".mcap" else "sqlite3" for p in files})
    names = ", ".join(p.name for p in files)
    return f"ROS 2 bag without metadata.yaml, {'/'.join(kinds)} storage ({names})"


def _metadata(bag: Path) -> dict[str, Any] | None:
    """The `rosbag2_bagfile_information` of a bag folder's metadata.yaml, None if unreadable."""
    try:
        document = yaml.safe_load((bag / METADATA).read_text(encoding="utf-8"))
        info = document["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    return info if isinstance(info, dict) else None


def _size(size: int) -> str:
    return f"{size / 1e6:.1f} MB" if size >= 100_000 else f"{size} bytes"
