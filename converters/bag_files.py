"""The files of a ROS bag, checked before it is read.

* A ROS 1 `.bag` starts with its magic: an empty or foreign file is said to be one at once
  (reindexing or salvaging it cannot help).
"""

from __future__ import annotations

from pathlib import Path

from converters.bag_salvage import ROS1_MAGIC

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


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


def salvage_reads(bag: Path) -> bool:
    """Whether --salvage can read `bag` should it not open (`bag_salvage`: ROS 1 and MCAP)."""
    return bag.is_file() or any(bag.glob("*.mcap"))


def storage_of(bag: Path) -> str | None:
    """What a `.bag` file that is no bag is ('empty file, not a bag'); None for any other bag
    (`_bag_format` says it)."""
    if not bag.is_file():
        return None
    refused = not_a_bag(bag)
    if refused is None:
        return None
    size = bag.stat().st_size
    if size == 0:
        return "empty file, not a bag"
    if size < len(ROS1_MAGIC) and refused.startswith("holds only"):
        return f"the first {size} bytes of a ROS 1 bag's magic, no bag"
    return "not a ROS 1 bag (no #ROSBAG V2.0 magic)"
