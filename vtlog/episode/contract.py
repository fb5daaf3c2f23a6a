"""The episode contract (design/channels.md): topic names, schemas, frame ids, metadata keys.

Every tool reads and writes episodes through these names; they are part of the file format.
"""

from __future__ import annotations

from typing import Final

GELSIGHT_IMAGE: Final = "/gelsight/image"
GELSIGHT_LAB_IMAGE: Final = (
    "/gelsight/lab_image"  # Li et al. ship a BGR->Lab copy; kept so export is lossless
)
REALSENSE_COLOR: Final = "/realsense/color/image"
REALSENSE_DEPTH: Final = "/realsense/depth/image"
GELSIGHT_MAX_DEPTH: Final = "/gelsight/max_depth"
# Where the GelSight touches, per frame (png, 255 = contact), estimated where a bag has no max depth.
GELSIGHT_CONTACT: Final = "/gelsight/contact"
GRIPPER_STATE: Final = "/gripper/state"
GRASP_PHASE: Final = "/grasp/phase"
GRASP_LABEL: Final = "/grasp/label"
SLIP_LABEL: Final = "/slip/label"
REPLAY_DECISION: Final = "/replay/decision"
ROBOT_DECISION: Final = "/robot/decision"  # the recording robot's own decision, where its stack published one
ATTENTION_PREFIX: Final = "/replay/attention/"

COMPRESSED_IMAGE: Final = "foxglove.CompressedImage"
RAW_IMAGE: Final = "foxglove.RawImage"

# Image streams by sensor name, as `Episode.frames(sensor)` takes them.
SENSOR_TOPICS: Final[dict[str, str]] = {
    "gelsight": GELSIGHT_IMAGE,
    "camera": REALSENSE_COLOR,
    "depth": REALSENSE_DEPTH,
    "gelsight_lab": GELSIGHT_LAB_IMAGE,
}

# One frame_id per sensor, the same on every message (Rerun builds its frame tree from them).
FRAME_IDS: Final[dict[str, str]] = {
    GELSIGHT_IMAGE: "gelsight",
    GELSIGHT_LAB_IMAGE: "gelsight",
    REALSENSE_COLOR: "camera_color",
    REALSENSE_DEPTH: "camera_depth",
}

# Allowed schema names per contract topic; topics not listed here are free.
TOPIC_SCHEMAS: Final[dict[str, frozenset[str]]] = {
    GELSIGHT_IMAGE: frozenset({COMPRESSED_IMAGE, RAW_IMAGE}),
    GELSIGHT_LAB_IMAGE: frozenset({COMPRESSED_IMAGE, RAW_IMAGE}),
    REALSENSE_COLOR: frozenset({COMPRESSED_IMAGE, RAW_IMAGE}),
    REALSENSE_DEPTH: frozenset({RAW_IMAGE}),
    GELSIGHT_MAX_DEPTH: frozenset({"vtlog.MaxDepth"}),
    GELSIGHT_CONTACT: frozenset({COMPRESSED_IMAGE}),
    GRASP_PHASE: frozenset({"vtlog.GraspPhase"}),
    GRASP_LABEL: frozenset({"vtlog.GraspLabel"}),
    SLIP_LABEL: frozenset({"vtlog.SlipLabel"}),
    REPLAY_DECISION: frozenset({"vtlog.ReplayDecision"}),
    ROBOT_DECISION: frozenset({"vtlog.ReplayDecision"}),
    GRIPPER_STATE: frozenset({"vtlog.GripperState"}),
}

REQUIRED_TOPICS: Final = (GELSIGHT_IMAGE, REALSENSE_COLOR, GRASP_PHASE)
IMAGE_TOPICS: Final = frozenset({GELSIGHT_IMAGE, GELSIGHT_LAB_IMAGE, REALSENSE_COLOR, REALSENSE_DEPTH})

PHASES: Final = ("pinch", "slide", "grasp")

# Grasp outcomes in their physical order as the force threshold rises. The index of a name is
# the fruit datasets' status code and the models' class index; the `vtlog.GraspLabel.Outcome`
# protobuf value is the index + 1 (0 is OUTCOME_UNKNOWN).
OUTCOMES: Final = ("slip", "safe", "damage")
UNKNOWN_OUTCOME: Final = "unknown"
UNKNOWN_OBJECT: Final = "unknown"  # a grasp no label names the object of (a bag split by its signals)


def outcome_status_code(outcome: str) -> int:
    """The dataset status code (= model class index) of an outcome name: slip 0, safe 1, damage 2."""
    return OUTCOMES.index(outcome)


def outcome_proto_value(outcome: str) -> int:
    """The `vtlog.GraspLabel.Outcome` value of an outcome name (OUTCOME_SLIP = 1, ...)."""
    return OUTCOMES.index(outcome) + 1


def outcome_from_proto(value: int) -> str:
    """The outcome name of a `vtlog.GraspLabel.Outcome` value ('unknown' for 0 or a value vtlog
    does not know)."""
    return OUTCOMES[value - 1] if 1 <= value <= len(OUTCOMES) else UNKNOWN_OUTCOME


# Object classes of the fruit datasets; the reference classifier's indices are the positions of
# the five fruits it was trained on (kiwi is the held-out class, banana a separate dataset).
FRUIT_CLASSES: Final = ("apple", "lemon", "orange", "plum", "tomato", "kiwi")
REFERENCE_FRUIT_CLASSES: Final = FRUIT_CLASSES[:5]

# The simulator's ground truth beside a synthesized source dataset (never read by a model).
TRUTH_FILE: Final = "vtlog_truth.json"
TRUTH_ARRAYS: Final = "vtlog_truth"

# Candidate force thresholds of the paper's online decision: GelSight max depth 4..16 px.
DEFAULT_THRESHOLDS: Final = "4:16:1"

# MCAP metadata record names.
EPISODE_METADATA: Final = "vtlog.episode"
SOURCE_METADATA: Final = "vtlog.source"
# An episode metadata key: JSON {topic: count} of frames whose capture stamps go backwards as
# the recording stamped them (a driver's threads swapping frames); validate accepts those.
CAPTURE_OUT_OF_ORDER: Final = "capture_out_of_order"

# Datasets without capture timestamps: frame n is at BASE + n / 30 Hz, so conversions repeat exactly.
DATASET_TIME_BASE_NS: Final = 1_600_000_000 * 1_000_000_000
DATASET_FRAME_RATE_HZ: Final = 30


def frame_time_ns(frame_number: int) -> int:
    """Capture time of frame `frame_number` of a dataset without timestamps (30 Hz, fixed base)."""
    return DATASET_TIME_BASE_NS + frame_number * 1_000_000_000 // DATASET_FRAME_RATE_HZ


def is_image_topic(topic: str) -> bool:
    """True for the contract's image streams and attention overlays."""
    return topic in IMAGE_TOPICS or topic.startswith(ATTENTION_PREFIX)
