"""rosbag --salvage: a bag cut short (recorder killed) converts its complete messages and says
what was lost; without --salvage the error says how to reindex or salvage."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
import yaml

from converters.bag_salvage import SalvagedBag
from converters.errors import SourceFormatError
from converters.pipeline import convert_sources
from tests.converters.lab_bags import LabBag, cut_like_a_killed_recorder, write_lab_bag
from vtlog.episode import Episode

TOPIC_MAP = "gelsight: /gelsight/image/compressed\n"
GELSIGHT = "/gelsight/image/compressed"


def record_like_rosbag2(bag: Path, *, keep: float, parts: int = 1, compress_file: bool = False) -> list[Path]:
    """Rewrite a rosbags-written MCAP bag the way rosbag2's recorder lays it out while it runs:
    16 KiB zstd chunks in `parts` files (run_0.mcap, run_1.mcap, ... as --max-bag-size splits),
    each registering its channels anew, the later ones in reverse order (so there a channel id
    means another topic); with `compress_file`, each file one zstd stream (run_0.mcap.zstd, as
    compression_mode file). Message data is kept as written. The last file is then cut after
    `keep` of its bytes."""
    import zstandard
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    [source] = [p for p in bag.iterdir() if p.name != "metadata.yaml"]
    data = source.read_bytes()
    if source.suffix == ".zstd":
        data = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)).read()
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    messages = [(m.channel_id, m.log_time, m.data) for _, _, m in reader.iter_messages()]
    source.unlink()
    per_part = -(-len(messages) // parts)
    files = [bag / f"{bag.name}_{part}.mcap{'.zstd' if compress_file else ''}" for part in range(parts)]
    for part, file in enumerate(files):
        with io.BytesIO() as stream:
            writer = Writer(stream, chunk_size=16 * 1024, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library="rosbag2 (test)")
            ids = {}
            for cid in sorted(summary.channels, reverse=part > 0):
                channel = summary.channels[cid]
                schema = summary.schemas[channel.schema_id]
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[cid] = writer.register_channel(channel.topic, channel.message_encoding, schema_id)
            for cid, log_ns, raw in messages[part * per_part : (part + 1) * per_part]:
                writer.add_message(ids[cid], log_ns, raw, log_ns)
            writer.finish()
            written = stream.getvalue()
        if compress_file:  # streamed, as rosbag2 does: the frame header holds no size
            compressor = zstandard.ZstdCompressor().compressobj()
            written = compressor.compress(written) + compressor.flush()
        file.write_bytes(written)
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    metadata["rosbag2_bagfile_information"]["relative_file_paths"] = [f.name for f in files]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    files[-1].write_bytes(files[-1].read_bytes()[: int(files[-1].stat().st_size * keep)])
    return files


def assert_salvaged_as_written(bag: LabBag) -> SalvagedBag:
    """Salvage `bag`: one connection per topic, whose messages are the first ones written to it,
    intact, the counts adding up."""
    salvaged = SalvagedBag(bag.path)
    salvaged.open()
    stored = sum(p.stat().st_size for p in bag.path.iterdir() if p.name != "metadata.yaml")
    report = salvaged.report
    assert report.chunks > 0 and 0 < report.lost_bytes < stored, report.describe()
    assert sorted(c.topic for c in salvaged.connections) == sorted(bag.times)
    assert sum(c.msgcount for c in salvaged.connections) == salvaged.report.messages
    for connection in salvaged.connections:
        got = list(salvaged.messages([connection]))
        assert len(got) == connection.msgcount > 0, connection.topic
        log_times = [log_ns for _, log_ns, _ in got]
        assert log_times == [log_ns for _, log_ns in bag.times[connection.topic]][: len(got)]
        for (_, _, raw), payload in zip(got, bag.payloads.get(connection.topic, []), strict=False):
            assert bytes(salvaged.deserialize(raw, connection.msgtype).data) == payload  # type: ignore[attr-defined]
    return salvaged


@pytest.mark.parametrize(("storage", "hint"), [("ros1", "rosbag reindex"), ("mcap", "mcap recover")])
def test_a_cut_bag_converts_its_complete_messages_with_salvage(
    tmp_path: Path, storage: str, hint: str
) -> None:
    bag = write_lab_bag(
        tmp_path / ("run.bag" if storage == "ros1" else "run"),
        storage=storage,
        frames=200,
        contacts=[(10, 190)],
    )
    cut_like_a_killed_recorder(bag.path, keep=0.6)
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    refused = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert not refused.ok and not (tmp_path / "out").exists()
    message = refused.failed[0].message
    assert hint in message and "--salvage" in message, message

    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, salvage=True
    )
    assert summary.ok, summary.failed
    text = summary.describe()
    assert "cut short: salvaged" in text and "lost the last" in text, text
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    frames = Episode.open(path).frames("gelsight")
    written = dict(
        zip(bag.times["/gelsight/image/compressed"], bag.payloads["/gelsight/image/compressed"], strict=True)
    )
    assert 60 < len(frames) < 180  # about 60 % of the recording survived, every frame intact
    assert all(written[(f.capture_ns, f.log_time_ns)] == f.data for f in frames)


def test_salvage_refuses_a_sqlite3_bag_saying_what_to_run(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "run", storage="sqlite3", frames=60, contacts=[(5, 50)])
    db = next(bag.path.glob("*.db3"))
    db.write_bytes(db.read_bytes()[:2048])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, salvage=True
    )
    assert not summary.ok and "sqlite3" in summary.failed[0].message


def test_salvage_of_a_split_bag_puts_each_file_s_messages_on_their_own_topics(tmp_path: Path) -> None:
    # MCAP channel (and schema) ids belong to one file: in run_1.mcap id 1 is another topic than
    # in run_0.mcap, and of another type
    bag = write_lab_bag(tmp_path / "run", storage="mcap", frames=90, contacts=[(10, 80)], joints=True)
    record_like_rosbag2(bag.path, keep=0.7, parts=2)
    salvaged = assert_salvaged_as_written(bag)
    assert len(salvaged.connections) == len(bag.times) == 4
    assert salvaged.report.messages > 4 * 45  # all of run_0.mcap, part of run_1.mcap

    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, salvage=True
    )
    assert summary.ok, summary.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    written = dict(zip(bag.times[GELSIGHT], bag.payloads[GELSIGHT], strict=True))
    frames = Episode.open(path).frames("gelsight")
    assert len(frames) > 45 and all(written[(f.capture_ns, f.log_time_ns)] == f.data for f in frames)


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_salvage_names_the_topic_and_log_time_of_a_message_it_cannot_decode(
    tmp_path: Path, storage: str
) -> None:
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    path = tmp_path / ("run.bag" if ros1 else "run")
    string = "std_msgs/msg/String"
    broken = (b"" if ros1 else b"\0\1\0\0") + (1000).to_bytes(4, "little") + b"tf"  # 1000 chars said
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer as w:
        connection = w.add_connection("/notes", string, typestore=store)
        for index in range(100):
            text = store.types[string](data=f"note {index} " * 20)
            serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
            w.write(connection, 1000 + index, broken if index == 10 else bytes(serialize(text, string)))
    cut_like_a_killed_recorder(path, keep=0.7, chunk_bytes=1024)
    salvaged = SalvagedBag(path)
    salvaged.open()
    with pytest.raises(SourceFormatError, match=f"{path}: /notes at log time 1010: cannot decode"):
        for connection, _, raw in salvaged.messages():
            salvaged.deserialize(raw, connection.msgtype)


@pytest.mark.parametrize("metadata", [True, False], ids=["metadata.yaml", "no metadata.yaml"])
def test_salvage_decompresses_messages_compressed_one_by_one(tmp_path: Path, metadata: bool) -> None:
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    # rosbag2's compression_mode message: each message's data is a zstd frame; a recorder killed
    # may not have written metadata.yaml, then the frame's magic says so
    bag = write_lab_bag(
        tmp_path / "run", storage="mcap", frames=90, contacts=[(10, 80)], compression="message"
    )
    [file] = record_like_rosbag2(bag.path, keep=0.7)
    first = next(r for r in StreamReader(io.BytesIO(file.read_bytes())).records if isinstance(r, Message))
    assert first.data.startswith(b"\x28\xb5\x2f\xfd")  # a zstd frame, as rosbag2 writes it
    if not metadata:
        (bag.path / "metadata.yaml").unlink()
    assert_salvaged_as_written(bag)


def test_salvage_refuses_messages_compressed_otherwise_than_zstd(tmp_path: Path) -> None:
    bag = write_lab_bag(
        tmp_path / "run", storage="mcap", frames=30, contacts=[(5, 25)], compression="message"
    )
    record_like_rosbag2(bag.path, keep=0.7)
    metadata = bag.path / "metadata.yaml"
    metadata.write_text(metadata.read_text().replace("compression_format: zstd", "compression_format: lz4"))
    with pytest.raises(SourceFormatError, match="compressed with 'lz4'; salvage decompresses zstd only"):
        SalvagedBag(bag.path).open()


def test_salvage_decompresses_a_file_compressed_whole_up_to_the_cut(tmp_path: Path) -> None:
    import zstandard

    # rosbag2's compression_mode file: run_0.mcap.zstd, one zstd stream cut where the recorder died
    bag = write_lab_bag(tmp_path / "run", storage="mcap", frames=90, contacts=[(10, 80)], compression="file")
    [file] = record_like_rosbag2(bag.path, keep=0.7, compress_file=True)
    assert file.name == "run_0.mcap.zstd"
    salvaged = assert_salvaged_as_written(bag)
    assert salvaged.report.messages > 3 * 60  # 70 % of 3 topics' 90 frames, less a chunk

    mapping = tmp_path / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, salvage=True
    )
    assert summary.ok, summary.failed
    assert "cut short: salvaged" in summary.describe()

    # killed while compressing it: the .mcap is still there, and its messages are read once
    plain = zstandard.ZstdDecompressor().decompressobj().decompress(file.read_bytes())
    (bag.path / "run_0.mcap").write_bytes(plain)
    assert assert_salvaged_as_written(bag).report.messages == salvaged.report.messages
