"""Finding grasps in a recording that does not mark them: from the gripper's opening width
(sensor_msgs/JointState) or from tactile contact (GelSight frames against the sensor's
no-contact frame), each with hysteresis, and the pinch and slide phases inside a grasp by the
paper's protocol (design/method.md: 30 frames per action at 30 Hz, the pinch from contact
onset, then the slide).

Pure signal logic: the rosbag converter reads the bag and hands the series in.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

# The paper's actions are 30 frames each (design/method.md); the pinch starts at contact onset.
PROTOCOL_FRAMES = 30
# The no-contact reference: the median of the recording's first GelSight frames (the sensor is
# free before the gripper closes); their own spread is the noise floor.
REFERENCE_FRAMES = 5
# Contact when the difference to the reference rises above ENTER of the way from the noise floor
# to the recording's peak, released when it falls below LEAVE: two levels, so the sensor's
# noise on one level cannot toggle a contact on and off.
CONTACT_ENTER = 0.25
CONTACT_LEAVE = 0.125
# A peak that is not this many times the noise floor (and this many grey levels) is no contact.
CONTACT_MIN_SNR = 4.0
CONTACT_MIN_LEVEL = 1.0
# Closing when the width falls ENTER of the recorded range below the open width, opening when
# it is back within LEAVE of it; a range under MIN_RANGE_M is a gripper that never moved.
GRIPPER_ENTER = 0.2
GRIPPER_LEAVE = 0.1
GRIPPER_MIN_RANGE_M = 0.002
# Spans shorter than this many samples are noise, not a grasp.
MIN_SPAN_SAMPLES = 3
# Frames are compared at this width (grey, area-averaged): enough for a contact patch, cheap.
COMPARE_WIDTH = 64


@dataclass(frozen=True)
class Span:
    """One grasp found in a signal: indices of its first and last sample."""

    first: int
    last: int


def _spans(active_enter: np.ndarray, active_stay: np.ndarray) -> list[Span]:
    """Hysteresis: a span is a run of samples where `active_stay` holds that contains one where
    `active_enter` holds (so it starts where the signal first left the lower level)."""
    spans: list[Span] = []
    start: int | None = None
    for index in range(len(active_enter)):
        if start is None and active_enter[index]:
            start = index
            floor = spans[-1].last + 1 if spans else 0
            while start > floor and active_stay[start - 1]:
                start -= 1
        elif start is not None and not active_stay[index]:
            if index - start >= MIN_SPAN_SAMPLES:
                spans.append(Span(start, index - 1))
            start = None
    if start is not None and len(active_enter) - start >= MIN_SPAN_SAMPLES:
        spans.append(Span(start, len(active_enter) - 1))
    return spans


def gripper_spans(widths: Sequence[float], *, closing_rises: bool = False) -> list[Span]:
    """Closing-to-opening spans of a gripper's opening width (metres); [] if it never closed.
    `closing_rises`: the joint grows as the gripper closes (a finger angle, as a Robotiq's)."""
    if closing_rises:
        widths = [-w for w in widths]
    values = np.asarray(widths, dtype=np.float64)
    values = values[np.isfinite(values)] if len(values) else values
    if len(values) < MIN_SPAN_SAMPLES:
        return []
    full = np.asarray(widths, dtype=np.float64)
    open_width, closed_width = float(np.percentile(values, 98)), float(np.percentile(values, 2))
    span = open_width - closed_width
    if span < GRIPPER_MIN_RANGE_M:
        return []
    with np.errstate(invalid="ignore"):
        closing = full < open_width - GRIPPER_ENTER * span
        closed = full < open_width - GRIPPER_LEAVE * span
    return _spans(closing, closed)


# Words in the names of a gripper's joints in a JointState that also carries an arm's joints.
GRIPPER_JOINT_WORDS = ("finger", "gripper")


def _same_but_side(first: str, second: str) -> bool:
    """Two joint names that differ only by a digit or left/right (a parallel gripper's fingers)."""

    def bare(name: str) -> str:
        return re.sub(r"\d|left|right|_l\b|_r\b", "", name.lower())

    return first != second and bare(first) == bare(second)


def choose_gripper_joints(
    names: Sequence[str], positions: int, configured: Sequence[str] = ()
) -> tuple[str, ...]:
    """The joints of a JointState (its `names`, `positions` values) whose positions, summed, are
    the gripper's width: `configured` (the topic map's `gripper_joint`), else the only joint,
    else the one joint named like a gripper's, or the two fingers of a parallel gripper (a
    Panda's finger_joint1 and 2). ValueError saying what to name otherwise."""
    listed = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
    if configured:
        missing = [n for n in configured if n not in names]
        if missing:
            raise ValueError(
                f"has no joint {', '.join(missing)} (gripper_joint); its joints: {listed or 'none'}"
            )
        return tuple(configured)
    if not names and not positions:
        raise ValueError("carries no joint positions (its name and position lists are empty)")
    if len(names) == 1 or (not names and positions == 1):
        return tuple(names) or ("",)
    like = [n for n in names if any(word in n.lower() for word in GRIPPER_JOINT_WORDS)]
    if len(like) == 1 or (len(like) == 2 and _same_but_side(*like)):
        return tuple(like)
    raise ValueError(
        f"has {len(names) or positions} joints ({listed or 'unnamed'}) and no single gripper joint among "
        "them; name it in the topic map: gripper_joint: NAME (a list is summed, e.g. both fingers)"
    )


def gripper_width(names: Sequence[str], positions: Sequence[float], joints: Sequence[str]) -> float:
    """The summed position of `joints` in one JointState; NaN where one has no position."""
    if joints == ("",):
        return float(positions[0]) if len(positions) == 1 else math.nan
    total = 0.0
    for joint in joints:
        try:
            index = list(names).index(joint)
        except ValueError:
            return math.nan
        if index >= len(positions):
            return math.nan
        total += float(positions[index])
    return total


def grey_small(pixels: np.ndarray) -> np.ndarray:
    """A frame as float32 grey at COMPARE_WIDTH wide (colour or mono input, any depth)."""
    grey = pixels if pixels.ndim == 2 else cv2.cvtColor(pixels[..., :3], cv2.COLOR_RGB2GRAY)
    grey = grey.astype(np.float32)
    height, width = grey.shape
    if width > COMPARE_WIDTH:
        size = (COMPARE_WIDTH, max(1, round(height * COMPARE_WIDTH / width)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    return grey


@dataclass(frozen=True)
class ContactSignal:
    """Per GelSight frame, the mean absolute grey difference to the no-contact frame, with the
    noise floor and the levels that start and end a contact."""

    difference: np.ndarray
    noise: float
    enter: float
    leave: float

    @property
    def has_contact(self) -> bool:
        peak = float(self.difference.max()) if len(self.difference) else 0.0
        return peak >= max(CONTACT_MIN_SNR * self.noise, self.noise + CONTACT_MIN_LEVEL)

    def spans(self) -> list[Span]:
        """Contact onset-to-release spans; [] when the sensor never left its no-contact state."""
        if not self.has_contact:
            return []
        return _spans(self.difference > self.enter, self.difference > self.leave)

    def onset_within(self, first: int, last: int) -> int | None:
        """The first frame of the first contact that reaches into [first, last], if any (not
        before `first`): the contact level there is set by that grasp's own peak, so a light
        object grasped after a heavy one is found (a level from the whole recording's peak
        missed it)."""
        for span in self.spans_within(first, last):
            return max(span.first, first)
        return None

    def spans_within(self, first: int, last: int) -> list[Span]:
        """Contact spans among frames [first, last], with levels from their own peak (none when
        it is too weak to be a contact: CONTACT_MIN_SNR times the noise floor)."""
        part = self.difference[first : last + 1]
        if not len(part):
            return []
        peak = float(part.max())
        if peak < max(CONTACT_MIN_SNR * self.noise, self.noise + CONTACT_MIN_LEVEL):
            return []
        enter = self.noise + CONTACT_ENTER * (peak - self.noise)
        leave = self.noise + CONTACT_LEAVE * (peak - self.noise)
        return [Span(s.first + first, s.last + first) for s in _spans(part > enter, part > leave)]


class ContactTracker:
    """Builds the contact signal one GelSight frame at a time, keeping one number per frame
    (a long recording's frames are never held): the first REFERENCE_FRAMES frames are kept
    until their median, the no-contact frame, is known."""

    def __init__(self) -> None:
        self._first: list[np.ndarray] = []
        self._reference: np.ndarray | None = None
        self._difference: list[float] = []

    def add(self, frame: np.ndarray) -> None:
        """One frame as `grey_small` gives it; ValueError when its size differs from the first."""
        first = self._first[0] if self._first else None
        if first is not None and frame.shape != first.shape:
            raise ValueError(f"frame is {frame.shape}, the first frame {first.shape}")
        if self._reference is None:
            self._first.append(frame)
            if len(self._first) == REFERENCE_FRAMES:
                self._settle()
        else:
            self._difference.append(float(np.abs(frame - self._reference).mean()))

    def _settle(self) -> None:
        self._reference = np.median(np.stack(self._first), axis=0)
        self._difference = [float(np.abs(f - self._reference).mean()) for f in self._first]
        self._first = self._first[:1]  # kept for the size check only

    def signal(self) -> ContactSignal:
        """The contact signal of every frame added."""
        if self._reference is None and self._first:
            self._settle()
        if not self._difference:
            return ContactSignal(np.zeros(0, np.float32), 0.0, 0.0, 0.0)
        difference = np.asarray(self._difference, np.float32)
        noise = float(difference[:REFERENCE_FRAMES].max())
        peak = float(difference.max())
        return ContactSignal(
            difference,
            noise,
            noise + CONTACT_ENTER * (peak - noise),
            noise + CONTACT_LEAVE * (peak - noise),
        )


def contact_signal(frames: Sequence[np.ndarray]) -> ContactSignal:
    """The contact signal of GelSight frames (as `grey_small` gives them, all one size)."""
    tracker = ContactTracker()
    for frame in frames:
        tracker.add(frame)
    return tracker.signal()


@dataclass(frozen=True)
class ProtocolPhases:
    """Pinch and slide by the paper's protocol, as indices into a grasp's GelSight frames."""

    pinch: tuple[int, int]
    slide: tuple[int, int]


def protocol_phases(frame_count: int, onset: int) -> ProtocolPhases | None:
    """PROTOCOL_FRAMES frames from contact onset are the pinch, up to as many after it the slide;
    a grasp with no more than PROTOCOL_FRAMES frames after onset splits them in half. None with
    fewer than 2 frames after onset."""
    after = frame_count - onset
    if after < 2:
        return None
    pinch_frames = PROTOCOL_FRAMES if after > PROTOCOL_FRAMES else after // 2
    pinch_end = onset + pinch_frames - 1
    slide_end = min(pinch_end + PROTOCOL_FRAMES, frame_count - 1)
    return ProtocolPhases((onset, pinch_end), (pinch_end + 1, slide_end))
