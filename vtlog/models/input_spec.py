"""How a grasp model reads an episode: which frames of each phase, and what it sees of the touch.

Every checkpoint records its `InputSpec` with a version, so a model always reads episodes the way
it was trained to:

- version 1 (`PAPER_INPUTS`, every checkpoint written before version 2 existed): the paper's
  frames 0,3,...,21 of the pinch and 8,11,...,29 of the slide, GelSight frames as raw pixels.
- version 2 (`TOUCH_INPUTS`, new models): 8 frames spread evenly over each phase, so the pinch
  is sampled through its deepest press (the paper's indices stop at frame 21, where a
  simulated press is still closing), and GelSight frames given as their signed change from the
  episode's no-contact GelSight frame, times `tactile_gain`. The change is what touch is: the
  raw frame is mostly the sensor's own background (its lighting and markers, different from
  one sensor session to the next), against which a press is a few grey levels.

Pure data: reading the frames is `vtlog.inputs.model_inputs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, Literal

from vtlog.models.errors import ModelInputError

TactileInput = Literal["raw", "difference"]
TACTILE_INPUTS: Final[tuple[TactileInput, ...]] = ("raw", "difference")
SPREAD: Final = "spread"
"""A phase's frames chosen evenly from its first to its last (`spread_indices`)."""
REFERENCE_FIRST_GELSIGHT: Final = "first_gelsight_frame"
"""The no-contact frame: the episode's earliest GelSight frame (a dataset's pinch starts before
the fingers touch; a converted recording keeps a pre-roll before its grasp)."""
INPUT_VERSIONS: Final = (1, 2)

PhaseSelection = tuple[int, ...] | Literal["spread"]


def spread_indices(count: int, frames: int) -> tuple[int, ...]:
    """`frames` distinct indices spread evenly over a phase of `count` frames, first and last
    included (30 frames -> 0, 4, 8, 12, 17, 21, 25, 29)."""
    if frames < 1:
        raise ModelInputError(f"a sequence needs at least one frame, got {frames}")
    if count < frames:
        raise ModelInputError(f"a phase of {count} frames cannot give {frames} distinct frames")
    if frames == 1:
        return (count - 1,)
    return tuple(int(i * (count - 1) / (frames - 1) + 0.5) for i in range(frames))


@dataclass(frozen=True)
class InputSpec:
    """Which frames a grasp model reads and how it sees the tactile ones (module docstring)."""

    version: int
    pinch: PhaseSelection
    slide: PhaseSelection
    tactile: TactileInput = "raw"
    tactile_gain: float = 1.0
    """The change from the no-contact frame is multiplied by this before the model reads it
    (difference input): presses of 5-40 grey levels then span about the range raw pixels do."""
    reference: str = REFERENCE_FIRST_GELSIGHT

    def __post_init__(self) -> None:
        if self.version not in INPUT_VERSIONS:
            raise ModelInputError(
                f"input version {self.version} is not one this vtlog reads ({', '.join(map(str, INPUT_VERSIONS))}); "
                "upgrade vtlog"
            )
        if self.tactile not in TACTILE_INPUTS:
            raise ModelInputError(f"unknown tactile input {self.tactile!r}; use raw or difference")
        if not (self.tactile_gain > 0 and self.tactile_gain < 1e4):
            raise ModelInputError(f"tactile gain must be positive and below 1e4, got {self.tactile_gain}")
        if self.reference != REFERENCE_FIRST_GELSIGHT:
            raise ModelInputError(f"unknown no-contact reference {self.reference!r}")
        for name, selection in (("pinch", self.pinch), ("slide", self.slide)):
            if selection != SPREAD and (
                not isinstance(selection, tuple) or not selection or min(selection) < 0
            ):
                raise ModelInputError(f"{name} frames must be 'spread' or a list of indices >= 0")

    @property
    def uses_reference(self) -> bool:
        """Whether the tactile input needs the episode's no-contact frame."""
        return self.tactile == "difference"

    def indices(self, phase: str, count: int, frames: int) -> tuple[int, ...]:
        """The positions read in a phase of `count` frames (ModelInputError when it is too short)."""
        selection = self.pinch if phase == "pinch" else self.slide
        if selection == SPREAD:
            return spread_indices(count, frames)
        return tuple(selection)

    def describe(self) -> str:
        """One line for reports: what the model reads."""
        if self.version == 1:
            return "paper inputs (pinch frames 0,3,...,21, slide 8,...,29; raw GelSight pixels)"
        seen = (
            f"GelSight change from the no-contact frame x{self.tactile_gain:g}"
            if self.tactile == "difference"
            else "raw GelSight pixels"
        )
        return f"inputs v{self.version}: frames spread over each phase; {seen}"

    def to_json(self) -> dict[str, Any]:
        def selection(value: PhaseSelection) -> Any:
            return value if value == SPREAD else list(value)

        return {
            "version": self.version,
            "pinch": selection(self.pinch),
            "slide": selection(self.slide),
            "tactile": self.tactile,
            "tactile_gain": self.tactile_gain,
            "reference": self.reference,
        }

    @classmethod
    def from_json(cls, data: Any) -> InputSpec:
        """Inverse of `to_json` (KeyError/TypeError/ValueError/ModelInputError when malformed)."""
        if not isinstance(data, dict):
            raise TypeError(f"inputs must be an object, got {type(data).__name__}")

        def selection(value: Any) -> PhaseSelection:
            if value == SPREAD:
                return SPREAD
            if not isinstance(value, list) or len(value) > 4096:
                raise ValueError(f"frame selection must be 'spread' or a list of indices, got {value!r}")
            return tuple(int(v) for v in value)

        return cls(
            version=int(data["version"]),
            pinch=selection(data["pinch"]),
            slide=selection(data["slide"]),
            tactile=data.get("tactile", "raw"),
            tactile_gain=float(data.get("tactile_gain", 1.0)),
            reference=str(data.get("reference", REFERENCE_FIRST_GELSIGHT)),
        )


PAPER_PINCH_INDICES: Final[tuple[int, ...]] = tuple(range(0, 22, 3))
PAPER_SLIDE_INDICES: Final[tuple[int, ...]] = tuple(range(8, 30, 3))
PAPER_INPUTS: Final = InputSpec(1, PAPER_PINCH_INDICES, PAPER_SLIDE_INDICES)
"""Version 1: what every checkpoint written before the input specification existed reads."""
TOUCH_GAIN: Final = 4.0
TOUCH_INPUTS: Final = InputSpec(2, SPREAD, SPREAD, "difference", TOUCH_GAIN)
"""Version 2, the default of new grasp models."""


__all__ = [
    "INPUT_VERSIONS",
    "PAPER_INPUTS",
    "PAPER_PINCH_INDICES",
    "PAPER_SLIDE_INDICES",
    "REFERENCE_FIRST_GELSIGHT",
    "SPREAD",
    "TOUCH_GAIN",
    "TOUCH_INPUTS",
    "InputSpec",
    "spread_indices",
]
