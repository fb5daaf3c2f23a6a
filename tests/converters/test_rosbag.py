"""rosbag: ROS 1 and ROS 2 (sqlite3, mcap) bags, one episode per grasp, times and bytes kept."""

from __future__ import annotations

from pathlib import Path

import pytest

from converters import detect_format
from converters.pipeline import convert_sources
from converters.source_report import inspect_sources
from tests.converters.source_fixtures import make_bag
from vtlog.episode import Episode, contract
from vtlog.episode.validate import validate_episode


@pytest.mark.parametrize(("storage", "compressed"), [("ros1", False), ("sqlite3", False), ("mcap", True)])
def test_bag_splits_into_grasps_keeping_times_and_bytes(
    tmp_path: Path, storage: str, compressed: bool
) -> None:
    bag = tmp_path / "bags" / ("run.bag" if storage == "ros1" else "run")
    bag.parent.mkdir()
    written = make_bag(bag, storage=storage, grasps=2, compressed=compressed)
    assert detect_format(tmp_path / "bags").name == "rosbag"
    summary = convert_sources([tmp_path / "bags"], tmp_path / "out", jobs=1, progress=False)
    assert summary.ok and len(summary.converted) == 2, summary.failed
    paths = sorted((tmp_path / "out").rglob("*.mcap"))
    episodes = [Episode.open(p) for p in paths]
    assert [e.grasp_label.outcome for e in episodes if e.grasp_label] == ["slip", "safe"]
    gel_topic = next(t for t in written if t.startswith("/gelsight"))
    stored = [f for e in episodes for f in e.frames("gelsight")]
    assert [(f.capture_ns, f.log_time_ns, f.data) for f in stored] == written[gel_topic]
    depth = [f for e in episodes for f in e.frames("depth")]
    assert [f.data for f in depth] == [d for _, _, d in written["/camera/aligned_depth_to_color/image_raw"]]
    assert depth[0].encoding == "16UC1"
    first = episodes[0]
    assert [p.phase for p in first.phases] == ["pinch", "slide", "grasp"]
    assert first.frames("camera")[0].encoding == ("jpeg" if compressed else "bgr8")
    decision = next(iter(first.messages(contract.ROBOT_DECISION))).message
    assert decision.model == "robot" and decision.chosen_threshold == 8.5 and decision.decided
    assert first.has(contract.GRIPPER_STATE) and first.has(contract.GELSIGHT_MAX_DEPTH)
    assert all(validate_episode(p).ok for p in paths)


def test_topic_of_unexpected_type_is_refused(tmp_path: Path) -> None:
    make_bag(tmp_path / "bad.bag", grasps=1)
    topic_map = tmp_path / "topics.yaml"
    topic_map.write_text("max_depth: /grasp/phase\n")  # a String where a Float32 is expected
    summary = convert_sources(
        [tmp_path / "bad.bag"], tmp_path / "out", jobs=1, progress=False, topic_map=topic_map
    )
    assert not summary.ok and not (tmp_path / "out").exists()
    message = summary.failed[0].message
    assert "bad.bag" in message and "/grasp/phase" in message and "std_msgs/msg/String" in message


def test_topic_map_names_the_gelsight_topic(tmp_path: Path) -> None:
    make_bag(tmp_path / "custom.bag", grasps=1, gelsight_topic="/tactile/left")
    unmapped = convert_sources([tmp_path / "custom.bag"], tmp_path / "out", jobs=1, progress=False)
    assert not unmapped.ok and "no gelsight topic" in unmapped.failed[0].message
    topic_map = tmp_path / "topics.yaml"
    topic_map.write_text("gelsight: /tactile/left\n")
    summary = convert_sources(
        [tmp_path / "custom.bag"], tmp_path / "out", jobs=1, progress=False, topic_map=topic_map
    )
    assert summary.ok and len(summary.converted) == 1


@pytest.mark.parametrize(
    ("storage", "hint"), [("ros1", "rosbag reindex"), ("sqlite3", ".recover"), ("mcap", "mcap recover")]
)
def test_a_bag_cut_short_fails_with_what_to_run(tmp_path: Path, storage: str, hint: str) -> None:
    bag = tmp_path / "bags" / ("run.bag" if storage == "ros1" else "run")
    bag.parent.mkdir()
    make_bag(bag, storage=storage, grasps=2)
    data_file = bag if storage == "ros1" else next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
    data_file.write_bytes(data_file.read_bytes()[: data_file.stat().st_size // 2])  # the recorder was killed
    summary = convert_sources([tmp_path / "bags"], tmp_path / "out", jobs=1, progress=False)
    assert not summary.ok and not (tmp_path / "out").exists()
    message = summary.failed[0].message
    assert "cannot open bag" in message and hint in message, message


def test_bags_of_the_same_name_in_session_folders_all_convert(tmp_path: Path) -> None:
    """Labs keep one `recording` bag per session folder: the episodes of each are named by the
    bag's path below the source, where a lone bag keeps its own name (found by the demo's bags)."""
    root = tmp_path / "bags"
    for session in ("monday", "tuesday"):
        (root / session).mkdir(parents=True)
        make_bag(root / session / "recording", storage="sqlite3", grasps=1)
    make_bag(root / "kiwi.bag", storage="ros1", grasps=1)
    make_bag(root / "run.bag", storage="ros1", grasps=1)  # a ROS 1 and a ROS 2 bag of one name
    make_bag(root / "run", storage="sqlite3", grasps=1)
    summary = convert_sources([root], tmp_path / "out", jobs=1, progress=False)
    assert summary.ok, summary.failed
    names = sorted(p.stem for p in (tmp_path / "out").rglob("*.mcap"))
    assert names == [
        "kiwi_000",
        "monday_recording_000",
        "run_ros1_000",
        "run_ros2_000",
        "tuesday_recording_000",
    ]
    sources = {
        Episode.open(p).metadata["vtlog.episode"]["source"] for p in (tmp_path / "out").rglob("*.mcap")
    }
    assert sources == {"kiwi.bag", "monday/recording", "run", "run.bag", "tuesday/recording"}
    # One summary line a bag, each led by its path below the source (two sessions' lines were
    # one: both read "recording: 1 grasp ..." and the identical lines were merged).
    leads = sorted(note.split(":")[0] for note in summary.notes)
    assert leads == ["kiwi.bag", "monday/recording", "run", "run.bag", "tuesday/recording"], summary.notes
    inspected = sorted(report.summary.split(":")[0] for report in inspect_sources(root))
    assert inspected == leads  # `vtlog inspect` quotes the line the conversion prints
