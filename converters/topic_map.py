"""Which bag topic is which sensor: a small YAML map with defaults for the usual names.

```yaml
gelsight: /gelsight/image_raw          # a topic, or a list of candidates (first present wins)
camera_color: /camera/color/image_raw
camera_depth: /camera/aligned_depth_to_color/image_raw
gripper_state: /gripper/joint_states
gripper_joint: panda_finger_joint1     # which joint(s) of it are the gripper (a list is summed)
gripper_closing: rises                 # or falls (a width); by default read from the tactile contact
max_depth: /gelsight/max_depth
phase: /grasp/phase
label: /grasp/label
decision: /grasp/decision
```
Roles left out keep their defaults; `null` switches a role off.

More than one sensor of a kind: `gelsight` takes a mapping of sensor names to topics, and
`cameras` names the cameras (`cameras: {realsense: ..., wrist: ...}`). The first GelSight, and
the camera named `realsense` (else the first), fill the roles above and keep the contract's
topics; each further one is its own channel, `/gelsight/<name>/image` or `/camera/<name>/image`.

Topics that fill no role are not converted; the conversion summary lists each of them as dropped.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from converters.errors import SourceFormatError

# How `--split` finds the grasps of a bag (the rosbag converter reads the roles below): `auto`
# takes the first of phase, label, gripper and contact that the bag supports; `none` keeps the
# whole bag as one episode. Here, not in converters.rosbag, so the CLI lists them cheaply.
SPLITS = ("auto", "phase", "label", "gripper", "contact", "none")

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
STRING = "std_msgs/msg/String"

DEFAULT_TOPICS: dict[str, tuple[str, ...]] = {
    "gelsight": ("/gelsight/image_raw", "/gelsight/image_raw/compressed"),
    # realsense2_camera 4.x (ROS 2) names its node `camera` inside the namespace `camera`.
    "camera_color": (
        "/camera/color/image_raw",
        "/camera/color/image_raw/compressed",
        "/camera/camera/color/image_raw",
        "/camera/camera/color/image_raw/compressed",
    ),
    "camera_depth": (
        "/camera/aligned_depth_to_color/image_raw",
        "/camera/aligned_depth_to_color/image_raw/compressedDepth",
        "/camera/camera/aligned_depth_to_color/image_raw",
        "/camera/camera/aligned_depth_to_color/image_raw/compressedDepth",
    ),
    # A robot's /joint_states too: its gripper joint is found by name (grasp_finder).
    "gripper_state": ("/gripper/joint_states", "/joint_states"),
    "max_depth": ("/gelsight/max_depth",),
    "phase": ("/grasp/phase",),
    "label": ("/grasp/label",),
    "decision": ("/grasp/decision",),
}

# The message types each role accepts (rosbags names ROS 1 types the ROS 2 way too).
ROLE_TYPES: dict[str, frozenset[str]] = {
    "gelsight": frozenset({IMAGE, COMPRESSED}),
    "camera_color": frozenset({IMAGE, COMPRESSED}),
    "camera_depth": frozenset({IMAGE, COMPRESSED}),  # compressedDepth png
    "gripper_state": frozenset({"sensor_msgs/msg/JointState"}),
    "max_depth": frozenset({"std_msgs/msg/Float32", "std_msgs/msg/Float64"}),
    "phase": frozenset({STRING}),
    "label": frozenset({STRING}),
    "decision": frozenset({STRING}),
}


def role_types(role: str) -> frozenset[str]:
    """The message types a role accepts (a further named sensor takes images)."""
    return ROLE_TYPES.get(role, ROLE_TYPES["gelsight"])


MAIN_CAMERA_NAME = "realsense"
GRIPPER_CLOSING = ("rises", "falls")  # how the gripper joint moves as it closes


def extra_sensor_topic(role: str) -> str:
    """The episode topic of a further sensor role (`gelsight/right` -> `/gelsight/right/image`)."""
    return f"/{role}/image"


@dataclass(frozen=True)
class TopicMap:
    """Candidate topics per role, in preference order, and further named sensors (role
    `gelsight/<name>` or `camera/<name>` -> topic)."""

    topics: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(DEFAULT_TOPICS))
    extra_sensors: dict[str, str] = field(default_factory=dict)
    sensor_names: dict[str, str] = field(default_factory=dict)  # role -> the map's sensor name
    # The JointState joints whose summed position is the gripper's width (none: found by name).
    gripper_joints: tuple[str, ...] = ()
    named: frozenset[str] = frozenset()  # roles the map names itself (not defaults): must be there
    gripper_closing: str | None = None  # "rises" (an angle) or "falls" (a width); None: from contact

    def missing(self, present: set[str]) -> dict[str, str]:
        """Role -> its topics, of the roles the map names whose topics none is in a bag."""
        wanted = {role: self.topics[role] for role in self.named if role in self.topics}
        wanted.update({role: (topic,) for role, topic in self.extra_sensors.items()})
        return {
            role: " or ".join(topics)
            for role, topics in sorted(wanted.items())
            if topics and not any(t in present for t in topics)
        }

    def resolve(self, present: set[str]) -> dict[str, str]:
        """Role -> the first of its candidate topics present in a bag."""
        chosen = {}
        for role, candidates in self.topics.items():
            for topic in candidates:
                if topic in present:
                    chosen[role] = topic
                    break
        chosen.update({role: topic for role, topic in self.extra_sensors.items() if topic in present})
        return chosen


def _sensor_names(path: Path, role: str, value: object) -> list[tuple[str, str]]:
    """(name, topic) pairs of a `name: topic` mapping, names checked for use in a topic."""
    if not isinstance(value, dict) or not value:
        raise SourceFormatError(f"{role!r} needs a mapping of sensor names to topics", path=path)
    pairs = []
    for name, topic in value.items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            raise SourceFormatError(
                f"sensor name {name!r} under {role!r} must be letters, digits, '_' or '-'", path=path
            )
        if not isinstance(topic, str):
            raise SourceFormatError(f"sensor {role}.{name} needs one topic name", path=path)
        pairs.append((name, topic))
    return pairs


def load_topic_map(path: Path) -> TopicMap:
    """Read a YAML topic map; errors name the file and line."""
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.MarkedYAMLError as err:
        line = err.problem_mark.line + 1 if err.problem_mark else None
        raise SourceFormatError(f"not valid YAML: {err.problem}", path=path, line=line) from err
    except (OSError, yaml.YAMLError) as err:
        raise SourceFormatError(f"cannot read topic map: {err}", path=path) from err
    if document is None:
        document = {}
    if not isinstance(document, dict):
        raise SourceFormatError("a topic map is a mapping of role: topic", path=path)
    topics = dict(DEFAULT_TOPICS)
    extra: dict[str, str] = {}
    names: dict[str, str] = {}
    joints: tuple[str, ...] = ()
    closing: str | None = None
    named: set[str] = set()
    cameras: list[tuple[str, str]] = []
    for role, value in document.items():
        if role == "gripper_closing":
            if value not in GRIPPER_CLOSING:
                raise SourceFormatError(
                    f"gripper_closing is {value!r}; write rises (a finger angle) or falls (a width)",
                    path=path,
                )
            closing = str(value)
            continue
        if role == "gripper_joint":
            if isinstance(value, str):
                joints = (value,)
            elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
                joints = tuple(value)
            else:
                raise SourceFormatError("gripper_joint needs a joint name or a list of them", path=path)
            continue
        if role == "cameras":
            cameras = _sensor_names(path, role, value)
            continue
        if role == "gelsight" and isinstance(value, dict):
            pairs = _sensor_names(path, role, value)
            topics["gelsight"], names["gelsight"] = (pairs[0][1],), pairs[0][0]
            named.add("gelsight")
            for name, topic in pairs[1:]:
                extra[f"gelsight/{name}"], names[f"gelsight/{name}"] = topic, name
            continue
        if role not in DEFAULT_TOPICS:
            known = ", ".join((*DEFAULT_TOPICS, "cameras", "gripper_joint", "gripper_closing"))
            raise SourceFormatError(f"unknown role {role!r}; roles: {known}", path=path)
        named.add(role)
        if value is None:
            topics[role] = ()
        elif isinstance(value, str):
            topics[role] = (value,)
        elif isinstance(value, list) and all(isinstance(v, str) for v in value):
            topics[role] = tuple(value)
        else:
            raise SourceFormatError(f"role {role!r} needs a topic name or a list of them", path=path)
    if cameras:
        # The main camera: `realsense`, else the first; or, where camera_color names it, none
        # of these (each is a further camera), and naming it twice is refused.
        main = next((i for i, (n, _) in enumerate(cameras) if n == MAIN_CAMERA_NAME), None)
        if "camera_color" in named and main is not None:
            raise SourceFormatError(
                f"camera_color and cameras.{MAIN_CAMERA_NAME} both name the main camera; keep one", path=path
            )
        if "camera_color" not in named:
            main = main or 0
            topics["camera_color"], names["camera_color"] = (cameras[main][1],), cameras[main][0]
            named.add("camera_color")
        for index, (name, topic) in enumerate(cameras):
            if index != main:
                extra[f"camera/{name}"], names[f"camera/{name}"] = topic, name
    explicit = [(role, t) for role in named for t in topics[role]] + list(extra.items())
    seen: dict[str, str] = {}
    for role, topic in sorted(explicit):
        if topic in seen and seen[topic] != role:
            raise SourceFormatError(f"topic {topic} is mapped to both {seen[topic]} and {role}", path=path)
        seen[topic] = role
    return TopicMap(topics, extra, names, joints, frozenset(named), closing)
