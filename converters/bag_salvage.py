"""Reading a bag cut short (the recorder was killed, the disk filled): every complete message,
and a count of what was lost, without the index the recorder never wrote.

ROS 1: the records are read in file order from the start; `rosbag record` writes each
connection record into the chunk that first uses it, so every complete chunk (none, bz2 or lz4)
decodes on its own. A chunk cut short, and any record after it, is lost.
ROS 2 MCAP: the records are streamed from the start (the summary at the end is missing); every
complete chunk is kept, over every file of a split bag. Messages compressed one by one (rosbag2's
compression_mode message, zstd) are decompressed; a file compressed whole (compression_mode file,
bag_0.mcap.zstd) is decompressed as far as it goes, up to the cut, and its records salvaged.
sqlite3 bags are not salvaged here (see the converter's hint).

`SalvagedBag` offers what the rosbag converter uses of `rosbags.highlevel.AnyReader`.
"""

from __future__ import annotations

import bz2
import io
import re
import struct
from collections.abc import Collection, Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame  # type: ignore[import-untyped]
import yaml
import zstandard
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from converters.errors import SourceFormatError

ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MESSAGE, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x05, 0x07
_DECOMPRESS = {"none": lambda data: data, "bz2": bz2.decompress, "lz4": lz4.frame.decompress}
# A zstd frame's first bytes; CDR data starts with its encapsulation header (00 0x 00 00) instead
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


@dataclass
class SalvageReport:
    """What a salvage kept and lost."""

    messages: int = 0
    chunks: int = 0
    lost_bytes: int = 0  # from the first incomplete record to the end of the file
    lost_messages: int = 0  # complete messages whose connection record was lost too

    def describe(self) -> str:
        text = f"salvaged {self.messages} messages from {self.chunks} complete chunks"
        if self.lost_bytes:
            text += f"; lost the last {self.lost_bytes} bytes (a record cut short)"
        if self.lost_messages:
            text += f"; lost {self.lost_messages} messages of unknown connections"
        return text


@dataclass
class SalvagedBag:
    """The complete messages of a cut bag, read into memory once, in AnyReader's shape."""

    path: Path
    connections: list[Connection] = field(default_factory=list)
    report: SalvageReport = field(default_factory=SalvageReport)
    _messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (connection id, log ns, raw)
    _ros1: bool = True

    def open(self) -> None:
        """Read every complete message (SourceFormatError when the file holds none)."""
        if self.path.is_file():
            self._ros1 = True
            counts = self._read_ros1(self.path.read_bytes())
        else:
            names = {p.name for p in self.path.iterdir()}
            # rosbag2 compresses each split file once it is closed, then deletes it; a recorder
            # killed meanwhile leaves both, the .mcap complete
            files = sorted(
                (
                    self.path / name
                    for name in names
                    if name.endswith(".mcap") or (name.endswith(".mcap.zstd") and name[:-5] not in names)
                ),
                key=_natural,
            )
            if not files:
                raise SourceFormatError(
                    "--salvage reads ROS 1 bags and ROS 2 MCAP bags; this bag has no .mcap file "
                    "(nor .mcap.zstd, compressed whole; sqlite3 bags: see the hint without --salvage)",
                    path=self.path,
                )
            self._ros1 = False
            mode, compression = _rosbag2_compression(self.path)
            if mode == "message" and compression not in ("", "zstd"):
                raise SourceFormatError(
                    f"metadata.yaml says each message is compressed with {compression!r}; salvage "
                    "decompresses zstd only",
                    path=self.path,
                )
            # rosbag2 registers every topic again in each split file, under that file's own channel
            # and schema ids: one connection per (topic, type) across the files
            connections: dict[tuple[str, str], Connection] = {}
            counts = {}
            for file in files:
                self._read_mcap(file, connections, counts)
            self.connections = list(connections.values())
        self.connections = [
            Connection(c.id, c.topic, c.msgtype, c.msgdef, c.digest, counts.get(c.id, 0), c.ext, self)
            for c in self.connections
        ]
        self._messages.sort(key=lambda m: m[1])
        self.report.messages = len(self._messages)
        if not self._messages:
            raise SourceFormatError(
                f"no complete message to salvage ({self.report.describe()})", path=self.path
            )

    def close(self) -> None:
        self._messages = []

    @property
    def start_time(self) -> int:
        return self._messages[0][1]

    @property
    def end_time(self) -> int:
        return self._messages[-1][1] + 1

    def messages(
        self, connections: Collection[Connection] = (), start: int | None = None, stop: int | None = None
    ) -> Generator[tuple[Connection, int, bytes], None, None]:
        """(connection, log time, raw bytes) in log-time order, within [start, stop)."""
        by_id = {c.id: c for c in self.connections}
        wanted = {c.id for c in connections} if connections else set(by_id)
        for cid, log_ns, raw in self._messages:
            if cid in wanted and (start is None or log_ns >= start) and (stop is None or log_ns < stop):
                yield by_id[cid], log_ns, raw

    def deserialize(self, rawdata: bytes, typ: str) -> object:
        store = get_typestore(Stores.ROS1_NOETIC if self._ros1 else Stores.ROS2_HUMBLE)
        if typ not in store.types:
            raise SourceFormatError(
                f"{self._where(rawdata)}: salvage cannot decode messages of type {typ}", path=self.path
            )
        try:
            if self._ros1:
                return store.deserialize_ros1(rawdata, typ)
            return store.deserialize_cdr(rawdata, typ)
        except (SerdeError, ValueError, IndexError, struct.error) as err:  # bytes that are not a typ
            raise SourceFormatError(
                f"{self._where(rawdata)}: cannot decode the {typ} message ({str(err).rstrip('.')})",
                path=self.path,
            ) from err

    def _where(self, rawdata: bytes) -> str:
        """The topic and log time of a message that `messages` gave (for an error only: a scan)."""
        found = next((m for m in self._messages if m[2] is rawdata), None)
        found = found or next((m for m in self._messages if m[2] == rawdata), None)
        if found is None:
            return "a message"
        topic = next((c.topic for c in self.connections if c.id == found[0]), "?")
        return f"{topic} at log time {found[1]}"

    # -- ROS 1 ----------------------------------------------------------------------------------
    def _read_ros1(self, data: bytes) -> dict[int, int]:
        if not data.startswith(ROS1_MAGIC):
            raise SourceFormatError("is not a ROS 1 bag (no '#ROSBAG V2.0' magic)", path=self.path)
        known: dict[int, Connection] = {}
        counts: dict[int, int] = {}
        position = len(ROS1_MAGIC)
        while position < len(data):
            record = _ros1_record(data, position)
            if record is None:
                self.report.lost_bytes = len(data) - position
                break
            fields, payload, position = record
            op = fields.get("op", b"\0")[0]
            if op == _OP_CHUNK:
                compression = fields.get("compression", b"none").decode()
                decompress = _DECOMPRESS.get(compression)
                if decompress is None:
                    raise SourceFormatError(
                        f"chunk compression {compression!r} is not supported", path=self.path
                    )
                try:
                    inner = decompress(payload)
                except (OSError, ValueError, RuntimeError):
                    self.report.lost_bytes = len(data) - position
                    break
                self.report.chunks += 1
                self._ros1_records(inner, known, counts)
            elif op == _OP_CONNECTION:
                _ros1_connection(fields, payload, known)
        self.connections = list(known.values())
        return counts

    def _ros1_records(self, data: bytes, known: dict[int, Connection], counts: dict[int, int]) -> None:
        position = 0
        while position < len(data):
            record = _ros1_record(data, position)
            if record is None:
                return
            fields, payload, position = record
            op = fields.get("op", b"\0")[0]
            if op == _OP_CONNECTION:
                _ros1_connection(fields, payload, known)
            elif op == _OP_MESSAGE:
                cid = struct.unpack("<I", fields["conn"])[0]
                if cid not in known:
                    self.report.lost_messages += 1
                    continue
                sec, nsec = struct.unpack("<II", fields["time"])
                self._messages.append((cid, sec * 1_000_000_000 + nsec, payload))
                counts[cid] = counts.get(cid, 0) + 1

    # -- MCAP -----------------------------------------------------------------------------------
    def _read_mcap(
        self, file: Path, connections: dict[tuple[str, str], Connection], counts: dict[int, int]
    ) -> None:
        """Append the complete messages of one MCAP file; `connections` (by topic and type) and
        `counts` (by connection id) gather the files of a split bag."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        schemas: dict[int, Schema] = {}
        channels: dict[int, Connection] = {}  # this file's channel ids
        data = file.read_bytes()
        if data.startswith(ZSTD_MAGIC):  # compression_mode file: bag_0.mcap.zstd
            data = _unzstd_stream(data)
        stream = io.BytesIO(data)
        reader = StreamReader(stream, skip_magic=False, emit_chunks=False)
        consumed = 0
        try:
            for record in reader.records:
                consumed = stream.tell()  # where the last complete record (or chunk) ends
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    msgtype = schema.name if schema else ""
                    key = (record.topic, msgtype)
                    if key not in connections:
                        msgdef = MessageDefinition(
                            MessageDefinitionFormat.MSG, schema.data.decode() if schema else ""
                        )
                        ext = ConnectionExtRosbag2(record.message_encoding, [])
                        cid = len(connections) + 1
                        connections[key] = Connection(cid, record.topic, msgtype, msgdef, "", 0, ext, self)
                    channels[record.id] = connections[key]
                elif isinstance(record, Message):
                    connection = channels.get(record.channel_id)
                    if connection is None:
                        self.report.lost_messages += 1
                        continue
                    payload = bytes(record.data)
                    if payload.startswith(ZSTD_MAGIC):  # compression_mode message (or metadata.yaml lost)
                        payload = self._unzstd(payload, connection.topic, record.log_time)
                    self._messages.append((connection.id, record.log_time, payload))
                    counts[connection.id] = counts.get(connection.id, 0) + 1
        except (McapError, struct.error, EOFError, ValueError):
            self.report.lost_bytes += len(data) - consumed
        self.report.chunks += _complete_mcap_chunks(data, consumed)

    def _unzstd(self, data: bytes, topic: str, log_ns: int) -> bytes:
        """The message compressed as one zstd frame (its header need not hold the size)."""
        decompressor = zstandard.ZstdDecompressor().decompressobj()
        try:
            plain = decompressor.decompress(data)
            reason = "" if decompressor.eof else "the frame is cut short"
        except zstandard.ZstdError as err:
            plain, reason = b"", str(err)
        if reason:
            raise SourceFormatError(
                f"{topic} at log time {log_ns}: the message's zstd frame does not decompress ({reason})",
                path=self.path,
            )
        return plain


def _unzstd_stream(data: bytes) -> bytes:
    """A file compressed whole with zstd, decompressed as far as it goes: every byte up to where a
    file cut short ends (or where its data turns corrupt)."""
    reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
    plain = bytearray()
    try:
        while block := reader.read(1 << 20):
            plain += block
    except zstandard.ZstdError:
        pass  # what came before stands
    return bytes(plain)


def _rosbag2_compression(bag: Path) -> tuple[str, str]:
    """(compression_mode, compression_format) of a rosbag2 bag's metadata.yaml, lower case;
    empty when it is absent or unreadable (rosbag2 writes it last, so a killed recorder may not)."""
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        mode, compression = info.get("compression_mode"), info.get("compression_format")
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return "", ""
    return str(mode or "").lower(), str(compression or "").lower()


def _natural(path: Path) -> list[str | int]:
    """A sort key putting bag_2.mcap before bag_10.mcap (the order rosbag2 splits in)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _complete_mcap_chunks(data: bytes, consumed: int) -> int:
    """How many chunk records (opcode 0x06) lie complete within the first `consumed` bytes."""
    count, position = 0, 8
    while position + 9 <= consumed:
        opcode = data[position]
        length = struct.unpack("<Q", data[position + 1 : position + 9])[0]
        if position + 9 + length > consumed:
            break
        count += opcode == 0x06
        position += 9 + length
    return count


def _ros1_record(data: bytes, position: int) -> tuple[dict[str, bytes], bytes, int] | None:
    """(header fields, payload, next position) of the record at `position`; None when cut."""
    if position + 4 > len(data):
        return None
    header_length = struct.unpack("<I", data[position : position + 4])[0]
    header_end = position + 4 + header_length
    if header_end + 4 > len(data):
        return None
    data_length = struct.unpack("<I", data[header_end : header_end + 4])[0]
    end = header_end + 4 + data_length
    if end > len(data):
        return None
    return _ros1_fields(data[position + 4 : header_end]), data[header_end + 4 : end], end


def _ros1_fields(header: bytes) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    position = 0
    while position + 4 <= len(header):
        length = struct.unpack("<I", header[position : position + 4])[0]
        entry = header[position + 4 : position + 4 + length]
        name, _, value = entry.partition(b"=")
        fields[name.decode(errors="replace")] = value
        position += 4 + length
    return fields


def _ros1_connection(fields: dict[str, bytes], payload: bytes, known: dict[int, Connection]) -> None:
    cid = struct.unpack("<I", fields["conn"])[0]
    if cid in known:
        return
    details = _ros1_fields(payload)
    msgtype = details.get("type", b"").decode()
    package, _, name = msgtype.partition("/")
    normalized = f"{package}/msg/{name}" if name and "/msg/" not in msgtype else msgtype
    msgdef = MessageDefinition(MessageDefinitionFormat.MSG, details.get("message_definition", b"").decode())
    ext = ConnectionExtRosbag1(None, None)
    topic = fields.get("topic", details.get("topic", b"")).decode()
    known[cid] = Connection(cid, topic, normalized, msgdef, details.get("md5sum", b"").decode(), 0, ext, None)


def describe_salvage(reader: Any) -> str | None:
    """The salvage report of a reader, or what a checked reader read past (`bag_files`: a
    write-ahead log, no metadata.yaml), or None for a bag that opened normally."""
    if isinstance(reader, SalvagedBag):
        return reader.report.describe()
    notes = getattr(reader, "notes", None)
    return "; ".join(notes) if notes else None


def ros1_chunk_compression(path: Path) -> str | None:
    """The compression of a ROS 1 bag's first chunk ("none", "bz2", "lz4"), read from its header
    alone; None when the file has no chunk there."""
    with path.open("rb") as stream:
        head = stream.read(64 * 1024)
    if not head.startswith(ROS1_MAGIC):
        return None
    position = len(ROS1_MAGIC)
    for _ in range(8):  # the bag header record, then the first chunk (or connection records)
        if position + 4 > len(head):
            return None
        header_length = struct.unpack("<I", head[position : position + 4])[0]
        header_end = position + 4 + header_length
        if header_end + 4 > len(head):
            return None
        fields = _ros1_fields(head[position + 4 : header_end])
        if fields.get("op", b"\0")[0] == _OP_CHUNK:
            return fields.get("compression", b"none").decode()
        position = header_end + 4 + struct.unpack("<I", head[header_end : header_end + 4])[0]
    return None
