"""Low-level MCAP reading for episodes: the index-backed seeking path, with every failure of
the `mcap` library (which raises `struct.error`, `EndOfFile`, CRC errors, ...) turned into an
`EpisodeFileError` that names the file and says what to do."""

from __future__ import annotations

import itertools
import os
import struct
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any, cast

import lz4.frame
import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Chunk, Header, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory

from vtlog.episode.errors import EpisodeFileError
from vtlog.episode.messages import contract_differences

MCAP_MAGIC = b"\x89MCAP0\r\n"
MINIMUM_FILE_SIZE = 2 * len(MCAP_MAGIC) + 9 + 20  # two magics around a footer record
MAX_RECORD_BYTES = 128 << 20
"""The largest MCAP record (chunk, message, attachment) and decompressed chunk vtlog reads: 128
MiB, 40x a chunk vtlog writes around a 4K raw frame. A larger declared size means a damaged or
hostile file; it is refused before anything of that size is allocated."""

# Every exception the mcap library lets escape on bad bytes.
LIBRARY_READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    DecodeError,
    struct.error,
    CRCValidationError,
    EOFError,
    ValueError,
    KeyError,
    UnicodeDecodeError,
    MemoryError,
    zstandard.ZstdError,  # a damaged zstd chunk
    RuntimeError,  # what lz4.frame raises on a damaged lz4 chunk
    OverflowError,  # a record length inside a chunk beyond 2**63
)


@dataclass(frozen=True)
class RecordedMessage:
    """One decoded message with its record times."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message: Any
    size: int


def describe_damage(path: Path, err: BaseException) -> str:
    """A user-facing explanation of why the mcap library could not read `path`."""
    try:
        size = path.stat().st_size
        with path.open("rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(0, size - len(MCAP_MAGIC)))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as os_err:
        return f"cannot be read: {os_err.strerror}"
    if size == 0:
        return "is empty (0 bytes); it is not an MCAP file"
    if head != MCAP_MAGIC:
        return "is not an MCAP file (it does not start with the MCAP magic bytes)"
    if isinstance(err, CRCValidationError):
        return f"is damaged: a CRC check failed ({err}); run `vtlog recover` to keep the intact chunks"
    if tail != MCAP_MAGIC or size < MINIMUM_FILE_SIZE:
        return (
            f"is truncated or its writer died before finishing ({size} bytes, no end magic); "
            "run `vtlog recover IN -o OUT` to salvage every complete chunk"
        )
    return f"is damaged ({type(err).__name__}: {err}); run `vtlog recover` to salvage what is intact"


@contextmanager
def translated_errors(path: Path) -> Iterator[None]:
    """Re-raise the mcap library's low-level errors as an EpisodeFileError about `path`."""
    try:
        yield
    except EpisodeFileError:
        raise
    except FileNotFoundError as err:
        raise EpisodeFileError("no such file", path=path) from err
    except IsADirectoryError as err:
        raise EpisodeFileError("is a folder, not an MCAP file", path=path) from err
    except LIBRARY_READ_ERRORS as err:
        raise EpisodeFileError(describe_damage(path, err), path=path) from err


class BoundedReads:
    """A binary file whose `read(n)` never asks for more than is left of it. A damaged length
    inside a record (a metadata string that claims 1.6 GB) would otherwise make Python's buffered
    read allocate n bytes before it finds the file shorter; this turns that into a short read,
    which the mcap library reports as an end of file."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self._size = os.fstat(stream.fileno()).st_size
        self._position = stream.tell()

    def read(self, size: int | None = -1) -> bytes:
        # Called for every record field (~700 times per episode): kept to one comparison.
        remaining = self._size - self._position
        if size is None or not 0 <= size <= remaining:
            size = max(remaining, 0)
        data = self._stream.read(size)
        self._position += len(data)
        return data

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        self._position = self._stream.seek(offset, whence)
        return self._position

    def tell(self) -> int:
        return self._position

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True


@contextmanager
def open_episode_file(path: Path) -> Iterator[IO[bytes]]:
    """`path` opened for the mcap readers, with reads bounded by the file's size and the
    library's errors translated into an EpisodeFileError naming the file."""
    with translated_errors(path), path.open("rb") as stream:
        yield cast(IO[bytes], BoundedReads(stream))


_DECODER_FACTORY = DecoderFactory()
_DECODERS: dict[tuple[str, str, str, bytes], Any] = {}
_PRIVATE_SCHEMA_IDS = itertools.count(1)  # never reused: the factory caches every id it saw, refused ones too


def decoder_for(message_encoding: str, schema: Schema | None) -> Any:
    """A decoder for a channel, cached by schema content across files (building a protobuf
    pool per file would cost more than reading a small episode)."""
    if schema is None:
        return None
    key = (message_encoding, schema.name, schema.encoding, schema.data)
    if key not in _DECODERS:
        # The factory caches by schema id, which differs between files: give it a fresh id.
        private = Schema(
            id=next(_PRIVATE_SCHEMA_IDS), name=schema.name, encoding=schema.encoding, data=schema.data
        )
        try:
            decoder = _DECODER_FACTORY.decoder_for(message_encoding, private)
        except TypeError as err:  # the protobuf pool refuses a damaged descriptor set this way
            raise ValueError(f"schema {schema.name!r} does not build: {err}") from err
        if decoder is not None and message_encoding == "protobuf":
            # A contract schema must define the contract's fields: the readers rely on them.
            differences = contract_differences(schema.name, decoder(b"").DESCRIPTOR)
            if differences:
                raise ValueError(
                    f"schema {schema.name!r} differs from the contract: {'; '.join(differences)}"
                )
        _DECODERS[key] = decoder
    return _DECODERS[key]


def check_chunk_sizes(summary: Summary, path: Path) -> None:
    """Refuse a file whose chunk index declares a chunk larger than vtlog reads."""
    for index in summary.chunk_indexes:
        declared = max(index.uncompressed_size, index.compressed_size)
        if declared > MAX_RECORD_BYTES:
            raise EpisodeFileError(
                f"chunk at byte {index.chunk_start_offset} declares {declared:,} bytes, above vtlog's limit of "
                f"{MAX_RECORD_BYTES:,}; the file is damaged or not an episode",
                path=path,
            )


def chunk_records(chunk: Chunk, path: Path, offset: int) -> list[Any]:
    """The records of a chunk, its declared size checked before it is decompressed (a chunk
    declaring gigabytes is refused, not allocated) and its CRC validated."""
    if chunk.uncompressed_size > MAX_RECORD_BYTES:
        raise EpisodeFileError(
            f"chunk at byte {offset} declares {chunk.uncompressed_size:,} bytes uncompressed, above vtlog's "
            f"limit of {MAX_RECORD_BYTES:,}; the file is damaged or not an episode",
            path=path,
        )
    data = chunk.data
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=chunk.uncompressed_size + 1)
    if len(data) != chunk.uncompressed_size:
        raise EpisodeFileError(
            f"chunk at byte {offset} decompresses to {len(data):,} bytes, not the {chunk.uncompressed_size:,} "
            "it declares; the file is damaged",
            path=path,
        )
    return breakup_chunk(replace(chunk, compression="", data=data), validate_crc=True)


@dataclass(frozen=True)
class FileSummary:
    """What the summary section of a finished MCAP file says."""

    header: Header
    summary: Summary
    metadata: dict[str, dict[str, str]]


def read_summary(path: Path) -> FileSummary:
    """Read header, summary and metadata through the index; fail clearly on a damaged file."""
    with open_episode_file(path) as stream:
        reader = SeekingReader(stream, record_size_limit=MAX_RECORD_BYTES)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            raise EpisodeFileError(
                "has no summary section (written without one, or by a writer that died); "
                "run `vtlog recover IN -o OUT` to rebuild it",
                path=path,
            )
        check_chunk_sizes(summary, path)
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    return FileSummary(header=header, summary=summary, metadata=metadata)


def iter_messages(
    path: Path,
    topics: Iterable[str] | None = None,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    validate_crcs: bool = False,
    decode: bool = True,
    file_order: bool = False,
) -> Iterator[RecordedMessage]:
    """Decoded messages of `topics` with log time in [start_ns, end_ns], in log-time order
    (or in the order they were written, with `file_order`), read through the indexes."""
    cache: dict[int, Any] = {}
    with open_episode_file(path) as stream:
        reader = SeekingReader(stream, validate_crcs=validate_crcs, record_size_limit=MAX_RECORD_BYTES)
        summary = reader.get_summary()
        if summary is not None:
            check_chunk_sizes(summary, path)
        selected = None if topics is None else list(topics)
        for schema, channel, message in reader.iter_messages(
            topics=selected, starting_at=start_ns, ending_at=end_ns, log_time_order=not file_order
        ):
            decoded: Any = message.data
            if decode:
                decoder = cache.get(channel.id)
                if decoder is None:
                    decoder = decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        raise EpisodeFileError(
                            f"topic {channel.topic} has encoding {channel.message_encoding!r}, "
                            "which vtlog cannot decode (episodes use protobuf)",
                            path=path,
                        )
                    cache[channel.id] = decoder
                decoded = decoder(message.data)
            yield RecordedMessage(
                topic=channel.topic,
                schema_name=schema.name if schema is not None else "",
                log_time_ns=message.log_time,
                publish_time_ns=message.publish_time,
                sequence=message.sequence,
                message=decoded,
                size=len(message.data),
            )
