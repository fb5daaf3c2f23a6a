"""A bag's files checked before converting (`converters.bag_files`): files named .bag that are
no bag, and a damaged sqlite3 bag (where --salvage cannot help)."""

from __future__ import annotations

from pathlib import Path

import pytest

from converters.pipeline import ConversionSummary, convert_sources
from converters.source_report import inspect_sources
from tests.converters.lab_bags import write_lab_bag

TOPIC_MAP = "gelsight: /gelsight/image/compressed\n"
FRAMES = 60


def _convert(source: Path, out: Path, *, salvage: bool = False) -> ConversionSummary:
    mapping = out.parent / "map.yaml"
    mapping.write_text(TOPIC_MAP)
    return convert_sources([source], out, jobs=1, progress=False, topic_map=mapping, salvage=salvage)


def _sqlite_bag(path: Path) -> tuple[Path, Path]:
    bag = write_lab_bag(path, storage="sqlite3", frames=FRAMES, contacts=[(5, 50)])
    return bag.path, next(bag.path.glob("*.db3"))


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
