"""rosbag --split: grasps found from the recording itself (phase, label, gripper, contact, none),
pinch and slide inferred by the paper's protocol where the bag does not publish them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from converters.errors import SourceFormatError
from converters.pipeline import convert_sources
from converters.rosbag import RosbagConverter
from converters.topic_map import load_topic_map
from tests.converters.lab_bags import write_lab_bag
from tests.converters.source_fixtures import make_bag
from vtlog.episode import Episode
from vtlog.episode.validate import validate_episode
from vtlog_cli.main import cli

KIWI_MAP = "gelsight: /gelsight/image/compressed\n"


def _convert(tmp_path: Path, bag: Path, split: str | None = None, topic_map: str = KIWI_MAP) -> list[Episode]:
    mapping = tmp_path / "map.yaml"
    mapping.write_text(topic_map)
    summary = convert_sources([bag], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split=split)
    assert summary.ok, summary.failed
    return [Episode.open(p) for p in sorted((tmp_path / "out").rglob("*.mcap"))]


def _first_frame(episode: Episode, sensor: str, phase: str) -> int:
    return episode.frames(sensor, phase)[0].capture_ns


def test_the_kiwi_clip_shape_converts_with_only_a_topic_map(tmp_path: Path) -> None:
    """ROS 1, colour rgb8 Image, aligned depth 16UC1, GelSight png CompressedImage on a
    non-default topic, no phase, no label, header stamps 5 ms before bag time."""
    bag = write_lab_bag(tmp_path / "kiwi.bag", frames=110, contacts=[(12, 100)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    result = CliRunner().invoke(
        cli, ["convert", str(bag.path), "-o", str(tmp_path / "out"), "--topic-map", str(mapping), "-q"]
    )
    assert result.exit_code == 0, result.output
    assert "kiwi.bag: 1 grasp split by contact (auto)" in result.output
    assert "pinch/slide inferred" in result.output
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    episode = Episode.open(path)
    assert [p.phase for p in episode.phases] == ["pinch", "slide"]
    assert len(episode.frames("gelsight", "pinch")) == 30 and len(episode.frames("gelsight", "slide")) == 30
    assert len(episode.frames("camera", "pinch")) == 30 and len(episode.frames("camera", "slide")) == 30
    assert _first_frame(episode, "gelsight", "pinch") == bag.frame_stamp(12)  # contact onset
    assert episode.frames("camera")[0].encoding == "rgb8" and episode.frames("depth")[0].encoding == "16UC1"
    # capture time from the header, log time from the bag, 5 ms apart
    frame = episode.frames("gelsight")[0]
    assert frame.log_time_ns - frame.capture_ns == 5_000_000
    info = episode.info
    assert info["grasp_split"] == "contact"
    inferred = json.loads(info["inferred"])
    assert inferred["grasp_start"] == "tactile contact onset" and "paper protocol" in inferred["pinch"]
    assert episode.grasp_label is None
    report = validate_episode(path)  # an unlabelled recording is a valid episode
    assert report.ok, report.problems


def test_contact_split_finds_each_press(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "two.bag", frames=200, contacts=[(10, 80), (120, 190)])
    episodes = _convert(tmp_path, bag.path, split="contact")
    assert len(episodes) == 2
    assert [_first_frame(e, "gelsight", "pinch") for e in episodes] == [
        bag.frame_stamp(10),
        bag.frame_stamp(120),
    ]
    for episode in episodes:  # the gelsight frames of a grasp run from onset to release
        frames = episode.frames("gelsight")
        assert frames[-1].capture_ns - frames[0].capture_ns >= 69 * 33_000_000


def test_gripper_split_uses_the_joint_state_closing(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "grip.bag", frames=200, contacts=[(20, 80), (130, 185)], joints=True)
    episodes = _convert(tmp_path, bag.path, topic_map=KIWI_MAP + "gripper_state: /joint_states\n")
    assert len(episodes) == 2
    for episode, onset in zip(episodes, (20, 130), strict=True):
        assert episode.info["grasp_split"] == "gripper"
        # the grasp starts when the gripper closes, before the contact; the pinch at contact onset
        assert episode.frames("gelsight")[0].capture_ns < bag.frame_stamp(onset)
        assert _first_frame(episode, "gelsight", "pinch") == bag.frame_stamp(onset)
        assert json.loads(episode.info["inferred"])["grasp_start"] == "gripper closing"


@pytest.mark.parametrize(
    ("layout", "gripper_map", "closing"),
    [
        ("panda", "", "gripper closing"),  # the fingers found by name among the arm's joints
        ("panda", "gripper_joint: [panda_finger_joint1, panda_finger_joint2]\n", "gripper closing"),
        ("robotiq", "", "gripper closing (finger_joint rising)"),
    ],
)
def test_gripper_split_finds_the_gripper_joint_and_which_way_it_closes(
    tmp_path: Path, layout: str, gripper_map: str, closing: str
) -> None:
    bag = write_lab_bag(
        tmp_path / "grip.bag", frames=200, contacts=[(20, 80), (130, 185)], joints=True, joint_layout=layout
    )
    topic_map = KIWI_MAP + "gripper_state: /joint_states\n" + gripper_map
    episodes = _convert(tmp_path, bag.path, topic_map=topic_map)
    assert [e.info["grasp_split"] for e in episodes] == ["gripper", "gripper"]
    for episode, onset in zip(episodes, (20, 130), strict=True):
        assert _first_frame(episode, "gelsight", "pinch") == bag.frame_stamp(onset)
        assert json.loads(episode.info["inferred"])["grasp_start"] == closing
        widths = [m.message.width_m for m in episode.messages() if m.topic == "/gripper/state"]
        if layout == "panda":  # the two fingers' positions summed: the opening in metres
            assert min(widths) == pytest.approx(0.05) and max(widths) <= 0.085 + 1e-9
            assert episode.info["gripper_width"] == "panda_finger_joint1 + panda_finger_joint2"
        else:  # an angle is stored as recorded, and the metadata says so
            assert episode.info["gripper_width"].startswith("finger_joint (a joint angle that rises")


def test_a_joint_state_with_no_gripper_joint_says_to_name_it(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "arm.bag", frames=80, contacts=[(20, 60)], joints=True, joint_layout="arm")
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP + "gripper_state: /joint_states\n")
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split="gripper"
    )
    assert not summary.ok and not (tmp_path / "out").exists()
    message = summary.failed[0].message
    assert "7 joints (panda_joint1" in message and "gripper_joint: NAME" in message, message
    # auto goes on to the tactile contact, and says why the gripper was not used
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok and "1 grasp split by contact (auto)" in summary.describe()
    text = summary.describe()
    assert (
        "gripper JointState not kept nor used to split: the JointState on /joint_states has 7 joints" in text
    )
    assert "dropped 1 topic with no role: /joint_states (80)" in text  # no width to store: no NaN channel
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    assert not Episode.open(path).has("/gripper/state")
    mapping.write_text(KIWI_MAP + "gripper_state: /joint_states\ngripper_joint: wrist\n")
    summary = convert_sources(
        [bag.path], tmp_path / "out2", jobs=1, progress=False, topic_map=mapping, split="gripper"
    )
    assert not summary.ok and "has no joint wrist (gripper_joint)" in summary.failed[0].message


def test_none_keeps_the_whole_bag(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "all.bag", frames=150, contacts=[(20, 60), (90, 140)])
    [episode] = _convert(tmp_path, bag.path, split="none")
    assert len(episode.frames("gelsight")) == 150
    assert _first_frame(episode, "gelsight", "pinch") == bag.frame_stamp(20)
    assert episode.info["grasp_split"] == "none"


def test_label_topic_without_phases_splits_and_infers_the_phases(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "lab.bag", frames=200, contacts=[(10, 80), (120, 190)], labels=True)
    episodes = _convert(tmp_path, bag.path)
    assert [e.info["grasp_split"] for e in episodes] == ["label", "label"]
    assert [e.grasp_label.outcome for e in episodes if e.grasp_label] == ["safe", "safe"]
    assert [_first_frame(e, "gelsight", "pinch") for e in episodes] == [
        bag.frame_stamp(10),
        bag.frame_stamp(120),
    ]


def test_each_label_split_episode_holds_only_its_own_label(tmp_path: Path) -> None:
    """The read window opens PHASE_SLACK_NS before a grasp for its sensor frames; the previous
    grasp's label, published just before, must not come with them."""
    labels = [
        {"outcome": "safe", "threshold": 6.0, "object": "apple"},
        {"outcome": "slip", "threshold": 9.0, "object": "kiwi"},
        {"outcome": "damage", "threshold": 12.0, "object": "lemon"},
    ]
    bag = write_lab_bag(
        tmp_path / "lab.bag", frames=200, contacts=[(10, 50), (70, 110), (130, 170)], labels=labels
    )
    episodes = _convert(tmp_path, bag.path)
    assert [e.info["grasp_split"] for e in episodes] == ["label"] * 3
    by_object = {e.info["object_class"]: e for e in episodes}
    for label in labels:
        episode = by_object[str(label["object"])]
        stored = [m.message for m in episode.messages() if m.topic == "/grasp/label"]
        assert len(stored) == 1 and episode.grasp_label is not None, episode.path
        assert (episode.grasp_label.outcome, episode.grasp_label.force_threshold) == (
            label["outcome"],
            label["threshold"],
        )


def test_phase_split_of_vtlog_bags_is_unchanged_and_explicit_phase_needs_the_topic(tmp_path: Path) -> None:
    make_bag(tmp_path / "run.bag", grasps=2)
    summary = convert_sources([tmp_path / "run.bag"], tmp_path / "out", jobs=1, progress=False, split="phase")
    assert summary.ok and len(summary.converted) == 2
    assert "run.bag: 2 grasps split by phase" in summary.describe()
    lab = write_lab_bag(tmp_path / "lab.bag", frames=60, contacts=[(10, 50)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    refused = convert_sources(
        [lab.path], tmp_path / "out2", jobs=1, progress=False, topic_map=mapping, split="phase"
    )
    assert not refused.ok and "no phase topic for --split phase" in refused.failed[0].message


@pytest.mark.parametrize(
    ("split", "expected"),
    [
        ("auto", "pass --split none"),
        ("contact", "never left its no-contact frame"),
        ("gripper", "no gripper"),
    ],
)
def test_a_bag_without_any_grasp_says_what_to_do(tmp_path: Path, split: str, expected: str) -> None:
    bag = write_lab_bag(tmp_path / "idle.bag", frames=40, contacts=[])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split=split
    )
    assert not summary.ok and not (tmp_path / "out").exists()
    assert expected in summary.failed[0].message and "idle.bag" in summary.failed[0].message


@pytest.mark.parametrize("split", ["auto", "none"])
def test_an_empty_bag_or_a_silent_gelsight_is_refused_by_name(tmp_path: Path, split: str) -> None:
    empty = write_lab_bag(tmp_path / "empty.bag", frames=0, contacts=[])
    silent = write_lab_bag(tmp_path / "silent.bag", frames=40, contacts=[], dropped_gelsight_frames=range(40))
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    for bag, expected in (
        (empty, "the bag holds no messages"),
        (silent, "topic /gelsight/image/compressed (gelsight) has no messages"),
    ):
        summary = convert_sources(
            [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split=split
        )
        assert not summary.ok and not (tmp_path / "out").exists()
        assert expected in summary.failed[0].message, summary.failed[0].message


def test_a_grasp_cut_by_the_end_of_the_recording_says_so_and_counts_its_frames(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "held.bag", frames=90, contacts=[(40, 89)], joints=True)
    [episode] = _convert(tmp_path, bag.path, topic_map=KIWI_MAP + "gripper_state: /joint_states\n")
    inferred = json.loads(episode.info["inferred"])
    assert inferred["grasp_end"] == "end of the recording (the gripper still closed)"
    pinch, slide = len(episode.frames("gelsight", "pinch")), len(episode.frames("gelsight", "slide"))
    assert (pinch, slide) == (30, 20)
    assert inferred["pinch"].startswith("30 GelSight frames from the tactile contact onset")
    assert inferred["slide"].startswith("the next 20 GelSight frames") and "ends sooner" in inferred["slide"]
    assert validate_episode(episode.path).ok


def test_a_grasp_too_short_for_a_pinch_and_a_slide_is_refused(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "one.bag", frames=1, contacts=[])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split="none"
    )
    assert not summary.ok and not (tmp_path / "out").exists()
    assert (
        "has 1 GelSight frames from its pinch's start: a pinch and a slide need 2"
        in summary.failed[0].message
    )


@pytest.mark.parametrize("clock", ["boot clock", "zero"])
def test_stamps_of_another_clock_or_none_give_way_to_bag_time(tmp_path: Path, clock: str) -> None:
    """A GelSight stamping by its boot clock, or a driver leaving stamps at zero: the frames'
    capture times are their bag times, so the phases hold them and pair with the camera's."""
    bag = write_lab_bag(
        tmp_path / "clock.bag",
        frames=90,
        contacts=[(20, 80)],
        gelsight_clock_ns=1_234_500_000_000 if clock == "boot clock" else None,
        zero_stamps=clock == "zero",
    )
    [episode] = _convert(tmp_path, bag.path)
    gel_topic = "/gelsight/image/compressed"
    pinch = episode.frames("gelsight", "pinch")
    assert len(pinch) == 30 and pinch[0].capture_ns == bag.times[gel_topic][20][1]  # its bag time
    assert len(episode.frames("camera", "pinch")) >= 29
    from_bag_time = json.loads(episode.info["capture_time_from_bag_time"])
    assert gel_topic in from_bag_time
    assert ("all zero" if clock == "zero" else "another clock") in from_bag_time[gel_topic]
    assert validate_episode(episode.path).ok


def test_frames_stamped_out_of_order_are_kept_as_recorded_and_validate(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "swap.bag", frames=90, contacts=[(20, 80)], early_stamped_frames=[30, 50])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert summary.ok, summary.failed
    assert "/gelsight/image/compressed: 2 frames stamped before the one before (kept as recorded)" in (
        summary.describe()
    )
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    episode = Episode.open(path)
    assert json.loads(episode.info["capture_out_of_order"]) == {"/gelsight/image": 2, "/gelsight/contact": 2}
    assert validate_episode(path).ok
    captures = [f.capture_ns for f in episode.frames("gelsight")]
    assert captures == sorted(captures)  # read back in capture order
    assert bag.frame_stamp(30) - 2 * (bag.frame_stamp(1) - bag.frame_stamp(0)) in captures


def test_a_message_that_does_not_decode_fails_its_bag_by_name_and_keep_going_converts_the_rest(
    tmp_path: Path,
) -> None:
    (tmp_path / "in").mkdir()
    bad = write_lab_bag(tmp_path / "in" / "bad.bag", frames=60, contacts=[(10, 50)], cut_gelsight_frame=30)
    write_lab_bag(tmp_path / "in" / "good.bag", frames=60, contacts=[(10, 50)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    summary = convert_sources(
        [tmp_path / "in"], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, keep_going=True
    )
    [failed] = summary.failed
    log_ns = bad.times["/gelsight/image/compressed"][30][1]
    assert f"/gelsight/image/compressed at log time {log_ns}: a sensor_msgs/msg/CompressedImage message" in (
        failed.message
    )
    assert "does not decode" in failed.message and "bad.bag" in failed.message
    assert [p.name for p in (tmp_path / "out").rglob("*.mcap")] == ["good_000.mcap"]


def test_a_bag_converted_again_into_fewer_grasps_leaves_no_stale_episode(tmp_path: Path) -> None:
    bag = write_lab_bag(tmp_path / "two.bag", frames=200, contacts=[(20, 80), (130, 185)])
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    first = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping)
    assert first.ok and len(first.converted) == 2
    again = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, split="none"
    )
    assert again.ok, again.failed
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    assert path.name == "two_000.mcap" and Episode.open(path).info["grasp_split"] == "none"
    manifest = (tmp_path / "out" / "manifest.jsonl").read_text().splitlines()
    assert len(manifest) == 1 and "two_000.mcap" in manifest[0]
    assert "removed 1 episode its source no longer makes (" in again.describe()
    assert "two_001.mcap" in again.describe()


def test_a_label_without_its_threshold_is_refused_and_an_empty_object_is_unknown(tmp_path: Path) -> None:
    labels = [{"outcome": "slip", "object": "kiwi"}, {"outcome": "safe", "threshold": 7.0, "object": ""}]
    bag = write_lab_bag(tmp_path / "lab.bag", frames=140, contacts=[(10, 50), (80, 120)], labels=labels)
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    summary = convert_sources(
        [bag.path], tmp_path / "out", jobs=1, progress=False, topic_map=mapping, keep_going=True
    )
    [failed] = summary.failed
    assert "the label has no threshold (the force it was grasped at)" in failed.message
    [path] = sorted((tmp_path / "out").rglob("*.mcap"))
    episode = Episode.open(path)
    assert path.parent.name == "unknown" and episode.grasp_label is not None
    assert (episode.grasp_label.object_class, episode.grasp_label.force_threshold) == ("unknown", 7.0)


def test_a_slow_joint_state_does_not_cut_the_grasp_short_and_one_held_to_the_end_keeps_its_frames(
    tmp_path: Path,
) -> None:
    """At 2 Hz the gripper's last closed sample comes up to half a second before it opens: the
    grasp runs to the first open sample. A grasp the recording cuts off runs to its last frame."""
    slow = write_lab_bag(tmp_path / "slow.bag", frames=120, contacts=[(30, 66)], joints=True, joint_every=15)
    held = write_lab_bag(tmp_path / "held.bag", frames=90, contacts=[(40, 89)], joints=True)
    topic_map = KIWI_MAP + "gripper_state: /joint_states\n"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    [slow_episode] = _convert(tmp_path / "a", slow.path, split="gripper", topic_map=topic_map)
    assert slow_episode.frames("gelsight")[-1].capture_ns >= slow.frame_stamp(66)
    [held_episode] = _convert(tmp_path / "b", held.path, topic_map=topic_map)
    assert held_episode.frames("gelsight")[-1].capture_ns == held.frame_stamp(89)
    assert held_episode.frames("camera")[-1].capture_ns == held.frame_stamp(89)


def test_what_looks_wrong_but_converts_is_said_in_the_summary_and_by_inspect(tmp_path: Path) -> None:
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP)
    unlabelled = write_lab_bag(
        tmp_path / "one_label.bag",
        frames=140,
        contacts=[(10, 50), (80, 120)],
        labels=[{"outcome": "safe", "threshold": 7.0, "object": "kiwi"}, None],
    )
    sparse = write_lab_bag(
        tmp_path / "sparse.bag", frames=90, contacts=[(20, 89)], dropped_gelsight_frames=range(30, 89)
    )
    expected = {
        unlabelled.path: "a tactile contact at 2.667 s lies outside every grasp (not kept)",
        sparse.path: "grasp 0 ends with the recording",
    }
    for bag, warning in expected.items():
        summary = convert_sources(
            [bag], tmp_path / "out" / bag.stem, jobs=1, progress=False, topic_map=mapping
        )
        assert summary.ok and warning in summary.describe(), summary.describe()
        report = RosbagConverter().with_topic_map(mapping).inspect_bag(bag)
        assert warning in report.problems and not report.failing
    report = RosbagConverter().with_topic_map(mapping).with_split("none").inspect_bag(sparse.path)
    assert any(p.startswith("grasp 0 has 31 GelSight frames over") for p in report.problems), report.problems


def test_realsense2_camera_4_topics_and_joint_states_need_no_topic_map(tmp_path: Path) -> None:
    """ROS 2's realsense2_camera 4.x doubles the namespace (/camera/camera/...), and a robot's
    gripper is most often on /joint_states: both are found without a map."""
    bag = write_lab_bag(
        tmp_path / "ros2",
        storage="mcap",
        frames=120,
        contacts=[(20, 100)],
        joints=True,
        joint_layout="panda",
        gelsight_topic="/gelsight/image_raw/compressed",
        camera_topic="/camera/camera/color/image_raw",
    )
    summary = convert_sources([bag.path], tmp_path / "out", jobs=1, progress=False)
    assert summary.ok, summary.failed
    assert "1 grasp split by gripper (auto)" in summary.describe()


def test_a_light_grasp_after_a_heavy_one_is_found_at_its_own_contact_onset(tmp_path: Path) -> None:
    """The contact level inside a grasp comes from that grasp's own peak: a strawberry pressed
    after an apple (a seventh of its press) still starts its pinch at its contact onset."""
    bag = write_lab_bag(
        tmp_path / "two.bag",
        frames=200,
        contacts=[(20, 80), (130, 185)],
        joints=True,
        contact_depths=[1.0, 0.15],
    )
    episodes = _convert(tmp_path, bag.path, topic_map=KIWI_MAP + "gripper_state: /joint_states\n")
    assert [_first_frame(e, "gelsight", "pinch") for e in episodes] == [
        bag.frame_stamp(20),
        bag.frame_stamp(130),
    ]
    assert all("no contact seen" not in json.loads(e.info["inferred"])["pinch"] for e in episodes)


def test_gripper_closing_in_the_map_confirms_a_rising_joint(tmp_path: Path) -> None:
    bag = write_lab_bag(
        tmp_path / "robotiq.bag",
        frames=200,
        contacts=[(20, 80), (130, 185)],
        joints=True,
        joint_layout="robotiq",
    )
    mapping = tmp_path / "map.yaml"
    mapping.write_text(KIWI_MAP + "gripper_state: /joint_states\n")
    guessed = RosbagConverter().with_topic_map(mapping).inspect_bag(bag.path)
    assert any("confirm it with gripper_closing: rises" in p for p in guessed.problems), guessed.problems
    mapping.write_text(KIWI_MAP + "gripper_state: /joint_states\ngripper_closing: rises\n")
    told = RosbagConverter().with_topic_map(mapping).inspect_bag(bag.path)
    assert not told.problems and len(told.grasps) == 2, told
    mapping.write_text(KIWI_MAP + "gripper_closing: up\n")
    with pytest.raises(SourceFormatError, match=r"write rises \(a finger angle\) or falls \(a width\)"):
        load_topic_map(mapping)
