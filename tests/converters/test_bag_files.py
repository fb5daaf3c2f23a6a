"""A bag's files checked before converting (`converters.bag_files`): a sqlite3 bag whose
write-ahead log was never merged, a storage short of what metadata.yaml lists or holding a file
it does not list, a folder without metadata.yaml, files named .bag that are no bag, a damaged
sqlite3 bag (where --salvage cannot help), and a bag passed as its folder, one of its files or
`.`, all one bag."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
import yaml

from converters.pipeline import ConversionSummary, convert_sources
from converters.rosbag import CONVERTER
from converters.source_report import inspect_sources
from tests.converters.lab_bags import write_lab_bag
from vtlog.episode import Episode

TOPIC_MAP = "gelsight: /gelsight/image/compressed\n"
GELSIGHT = "/gelsight/image/compressed"
FRAMES = 60


def _convert(source: Path, out: Path, *, salvage: bool = False) -> ConversionSummary:
    mapping = out.parent / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    return convert_sources([source], out, jobs=1, progress=False, topic_map=mapping, salvage=salvage)


def _gelsight_frames(out: Path) -> int:
    return sum(len(Episode.open(path).frames("gelsight")) for path in sorted(out.rglob("*.mcap")))


def _snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.iterdir())}


def _sqlite_bag(path: Path) -> tuple[Path, Path]:
    bag = write_lab_bag(path, storage="sqlite3", frames=FRAMES, contacts=[(5, 50)])
    return bag.path, next(bag.path.glob("*.db3"))


def _last_rows_in_a_wal(db: Path, keep: float) -> None:
    """Leave the last rows of `db` in a -wal file the way a recorder that never closed the
    database does (closing a connection would merge the log, so the files are kept from before)."""
    connection = sqlite3.connect(db)
    count = connection.execute("SELECT count(*) FROM messages").fetchone()[0]
    (cut,) = connection.execute(
        "SELECT timestamp FROM messages ORDER BY timestamp LIMIT 1 OFFSET ?", (int(count * keep),)
    ).fetchone()
    rows = connection.execute("SELECT * FROM messages WHERE timestamp >= ?", (cut,)).fetchall()
    connection.execute("DELETE FROM messages WHERE timestamp >= ?", (cut,))
    connection.commit()
    connection.execute("VACUUM")
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA wal_autocheckpoint=0")
    connection.executemany(f"INSERT INTO messages VALUES ({','.join('?' * len(rows[0]))})", rows)
    connection.commit()
    _keep_unmerged(connection, db)


def _keep_unmerged(connection: sqlite3.Connection, db: Path) -> None:
    """Close `connection` leaving its log unmerged (closing merges it: the files are kept from
    before), as a recorder killed with the database open does."""
    wal = db.with_name(db.name + "-wal")
    kept = db.read_bytes(), wal.read_bytes()
    connection.close()
    db.write_bytes(kept[0])
    wal.write_bytes(kept[1])
    for leftover in db.parent.glob("*-shm"):
        leftover.unlink()


def test_a_write_ahead_log_never_merged_is_refused_saying_how_to_merge_it(tmp_path: Path) -> None:
    bag, db = _sqlite_bag(tmp_path / "run")
    _last_rows_in_a_wal(db, keep=0.6)
    before = _snapshot(bag)
    refused = _convert(bag, tmp_path / "out")
    assert not refused.ok and not (tmp_path / "out").exists()
    message = refused.failed[0].message
    assert "write-ahead log run.db3-wal" in message and "wal_checkpoint(TRUNCATE)" in message, message
    assert "metadata.yaml lists" in message and "--salvage" in message, message
    assert "(the recorder did not close the database)" in message, message

    salvaged = _convert(bag, tmp_path / "salvaged", salvage=True)
    assert salvaged.ok, salvaged.failed
    assert "run.db3-wal" in salvaged.describe() and "not read" in salvaged.describe(), salvaged.describe()
    assert 0 < _gelsight_frames(tmp_path / "salvaged") < FRAMES * 0.7
    assert _snapshot(bag) == before  # the recording is only read (no -shm, no merged log)

    # What the message says to run, on a copy, gets every message back.
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)
    connection = sqlite3.connect(copy / db.name)
    connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    connection.close()
    merged = _convert(copy, tmp_path / "merged")
    assert merged.ok, merged.failed
    assert _gelsight_frames(tmp_path / "merged") > FRAMES * 0.7


def test_a_database_whose_tables_are_in_its_log_alone_says_to_merge_it(tmp_path: Path) -> None:
    """A recorder killed before the log's first merge leaves the tables in the -wal alone: the
    database does not open, and the hint is the merge, not a recovery of a damaged database."""
    bag, db = _sqlite_bag(tmp_path / "run")
    source = sqlite3.connect(db)
    schema = [sql for (sql,) in source.execute("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL")]
    names = [name for (name,) in source.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    tables = {name: source.execute(f"SELECT * FROM {name}").fetchall() for name in names}
    source.close()
    db.unlink()
    connection = sqlite3.connect(db)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA wal_autocheckpoint=0")
    for sql in schema:
        connection.execute(sql)
    for name, rows in tables.items():
        if rows:
            connection.executemany(f"INSERT INTO {name} VALUES ({','.join('?' * len(rows[0]))})", rows)
    connection.commit()
    _keep_unmerged(connection, db)
    message = _convert(bag, tmp_path / "out").failed[0].message
    assert "cannot open bag" in message and "wal_checkpoint(TRUNCATE)" in message, message
    assert ".recover" not in message and "--salvage" not in message, message


def test_a_database_short_of_what_metadata_lists_is_refused(tmp_path: Path) -> None:
    bag, db = _sqlite_bag(tmp_path / "run")
    connection = sqlite3.connect(db)
    (count,) = connection.execute("SELECT count(*) FROM messages").fetchone()
    connection.execute(
        "DELETE FROM messages WHERE id IN (SELECT id FROM messages ORDER BY timestamp DESC LIMIT ?)",
        (count // 2,),
    )
    connection.commit()
    connection.close()
    kept = count - count // 2
    refused = _convert(bag, tmp_path / "out")
    message = refused.failed[0].message
    assert f"holds {kept} of the {count} messages metadata.yaml lists" in message, message
    assert f"{GELSIGHT} " in message and "ros2 bag reindex" in message and "--salvage" in message, message

    salvaged = _convert(bag, tmp_path / "salvaged", salvage=True)
    assert salvaged.ok, salvaged.failed
    assert f"read {kept} of the {count} messages metadata.yaml lists" in salvaged.describe()


def _split_in_two(bag: Path) -> None:
    """Rewrite an MCAP bag as the two files of a split recording, metadata.yaml listing only the
    first (written at the split; the recorder was killed after closing the second)."""
    from mcap.writer import Writer
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = list(reader.connections)
        messages = [(c.id, t, bytes(raw)) for c, t, raw in reader.messages()]
    for old in bag.glob("*.mcap"):
        old.unlink()
    half = len(messages) // 2
    for index, part in enumerate((messages[:half], messages[half:])):
        with (bag / f"run_{index}.mcap").open("wb") as stream:
            writer = Writer(stream)
            writer.start(profile="ros2", library="test")
            channels = {}
            for connection in connections:
                schema = writer.register_schema(
                    connection.msgtype, "ros2msg", connection.msgdef.data.encode()
                )
                channels[connection.id] = writer.register_channel(connection.topic, "cdr", schema)
            for cid, log_ns, raw in part:
                writer.add_message(channels[cid], log_ns, raw, log_ns)
            writer.finish()
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["run_0.mcap"]
    info["files"] = [{**info["files"][0], "path": "run_0.mcap", "message_count": half}]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(metadata))


def test_a_storage_file_metadata_does_not_list_is_refused_and_read_with_salvage(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "run", storage="mcap", frames=FRAMES, contacts=[(5, 50)]).path
    assert _convert(bag, tmp_path / "whole").ok
    _split_in_two(bag)
    refused = _convert(bag, tmp_path / "out")
    message = refused.failed[0].message
    assert "run_1.mcap is in the folder but not in metadata.yaml's relative_file_paths" in message, message
    assert "ros2 bag reindex" in message and "--salvage" in message, message

    salvaged = _convert(bag, tmp_path / "salvaged", salvage=True)
    assert salvaged.ok, salvaged.failed
    assert "read run_1.mcap too, which metadata.yaml does not list" in salvaged.describe()
    # Every frame of the grasp, from both files.
    assert _gelsight_frames(tmp_path / "salvaged") == _gelsight_frames(tmp_path / "whole") > 0


@pytest.mark.parametrize(("storage", "suffix"), [("mcap", ".mcap"), ("sqlite3", ".db3")])
def test_a_bag_folder_without_metadata_converts_saying_so(tmp_path: Path, storage: str, suffix: str) -> None:
    bag = write_lab_bag(tmp_path / "bags" / "run", storage=storage, frames=FRAMES, contacts=[(5, 50)]).path
    whole = _convert(tmp_path / "bags", tmp_path / "whole")
    (bag / "metadata.yaml").unlink()
    summary = _convert(tmp_path / "bags", tmp_path / "out")
    assert summary.ok, summary.failed
    assert f"no metadata.yaml: read run{suffix} on its own" in summary.describe(), summary.describe()
    assert "ros2 bag reindex" in summary.describe()
    assert [p.relative_to(tmp_path / "out") for p in (tmp_path / "out").rglob("*.mcap")] == [
        p.relative_to(tmp_path / "whole") for p in (tmp_path / "whole").rglob("*.mcap")
    ]
    assert _gelsight_frames(tmp_path / "out") == _gelsight_frames(tmp_path / "whole") > 0
    assert whole.ok
    [report] = inspect_sources(tmp_path / "bags")
    assert report.format.startswith("ROS 2 bag without metadata.yaml"), report.format

    # Several storage files without metadata.yaml: which belong together is not known.
    shutil.copy(next(bag.glob(f"*{suffix}")), bag / f"other{suffix}")
    several = _convert(bag, tmp_path / "several")
    message = several.failed[0].message
    assert "but no metadata.yaml" in message and f"ros2 bag reindex {bag}" in message, message


def test_a_folder_of_episodes_is_not_taken_for_a_bag(tmp_path: Path) -> None:
    """vtlog's own episodes are MCAP files too, of no `ros2` profile."""
    write_lab_bag(tmp_path / "bags" / "run", storage="mcap", frames=FRAMES, contacts=[(5, 50)])
    assert _convert(tmp_path / "bags", tmp_path / "out").ok
    [episode] = (tmp_path / "out").rglob("*.mcap")
    assert not CONVERTER.detect(tmp_path / "out") and not CONVERTER.detect(episode)


@pytest.mark.parametrize(
    ("content", "said", "shown_as"),
    [
        (b"", "is an empty file (0 bytes), not a ROS 1 bag", "empty file, not a bag"),
        (
            b"this is not a bag\nrosbag record -a\n",
            "is not a ROS 1 bag (no #ROSBAG V2.0 magic",
            "not a ROS 1 bag (no #ROSBAG V2.0 magic)",
        ),
        (
            b"#ROSBAG",
            "holds only 7 bytes, part of the #ROSBAG V2.0 magic",
            "the first 7 bytes of a ROS 1 bag's magic, no bag",
        ),
    ],
)
@pytest.mark.parametrize("salvage", [False, True])
def test_a_file_that_is_no_bag_is_said_to_be_one(
    tmp_path: Path, content: bytes, said: str, shown_as: str, salvage: bool
) -> None:
    (tmp_path / "run.bag").write_bytes(content)
    summary = _convert(tmp_path / "run.bag", tmp_path / "out", salvage=salvage)
    message = summary.failed[0].message
    assert said in message, message
    assert "reindex" not in message and "--salvage" not in message and "cut short" not in message, message
    [report] = inspect_sources(tmp_path / "run.bag", salvage=salvage)
    assert report.format == shown_as and said in report.problems[0], report.problems


def test_a_damaged_sqlite3_bag_is_not_offered_salvage(tmp_path: Path) -> None:
    bag, db = _sqlite_bag(tmp_path / "run")
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    message = _convert(bag, tmp_path / "out").failed[0].message
    assert ".recover" in message and "--salvage" not in message, message
    salvaged = _convert(bag, tmp_path / "out", salvage=True).failed[0].message
    assert (
        ".recover" in salvaged and "--salvage cannot read a sqlite3 database that does not open" in salvaged
    ), salvaged
    assert "see the hint without --salvage" not in salvaged


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_has_one_name_however_it_is_passed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, storage: str
) -> None:
    bag = write_lab_bag(tmp_path / "lab" / "run", storage=storage, frames=FRAMES, contacts=[(5, 50)]).path
    out = tmp_path / "out"
    first = _convert(bag, out)
    assert first.ok and first.converted, first.failed
    [episode] = [p.relative_to(out).as_posix() for p in out.rglob("*.mcap")]
    assert episode.startswith("lab/") and first.notes[0].startswith("run: "), (episode, first.notes)
    storage_file = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    monkeypatch.chdir(bag)
    for passed in (storage_file, bag / "metadata.yaml", Path()):
        again = _convert(passed, out)
        assert again.ok and again.converted == [] and len(again.skipped) == 1, (passed, again.describe())
        assert again.notes[0].startswith("run: "), (passed, again.notes)
    assert [p.relative_to(out).as_posix() for p in out.rglob("*.mcap")] == [episode]


def test_an_mcap_bag_cut_before_its_first_message_is_said_to_hold_nothing(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "tiny", storage="mcap", frames=10, contacts=[]).path
    [storage] = bag.glob("*.mcap")
    storage.write_bytes(storage.read_bytes()[:8])  # the recorder killed after the magic
    summary = convert_sources([bag], tmp_path / "out", jobs=1, progress=False)
    [failed] = summary.failed
    assert (
        f"{storage.name} is 8 bytes: the recorder wrote no message, there is nothing to recover"
        in failed.message
    )
    assert "--salvage" not in failed.message and "mcap recover" not in failed.message
