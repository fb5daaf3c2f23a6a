"""Model sizes (presets), input geometry and the full build specification of a model.

A `ModelSpec` says everything needed to rebuild a model with identical parameter shapes; it
is what a checkpoint's JSON config stores and what loading compares against.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Final, Literal

from vtlog.episode.contract import OUTCOMES, REFERENCE_FRUIT_CLASSES
from vtlog.models.errors import ModelInputError
from vtlog.models.input_spec import PAPER_INPUTS, PAPER_PINCH_INDICES, PAPER_SLIDE_INDICES, InputSpec

Family = Literal["timesformer", "vivit", "cnn_lstm"]
Task = Literal["grasp", "slip"]
Modality = Literal["visual", "tactile", "visual_tactile"]

FAMILIES: Final[tuple[Family, ...]] = ("timesformer", "vivit", "cnn_lstm")
TASKS: Final[tuple[Task, ...]] = ("grasp", "slip")
MODALITIES: Final[tuple[Modality, ...]] = ("visual", "tactile", "visual_tactile")
PRESET_NAMES: Final[tuple[str, ...]] = ("paper", "paper-code", "small", "tiny")

GRASP_CLASS_NAMES: Final[tuple[str, ...]] = OUTCOMES
SLIP_CLASS_NAMES: Final[tuple[str, ...]] = ("no_slip", "slip")
FRUIT_CLASS_NAMES: Final[tuple[str, ...]] = REFERENCE_FRUIT_CLASSES

# Frame selection of the paper: 8 frames every 3rd of a 30-frame recording, 14 from the slip key frame.
PINCH_FRAME_INDICES: Final[tuple[int, ...]] = PAPER_PINCH_INDICES
SLIDE_FRAME_INDICES: Final[tuple[int, ...]] = PAPER_SLIDE_INDICES
SLIP_FRAME_OFFSETS: Final[tuple[int, ...]] = tuple(range(14))

FUSED_DIM: Final[int] = 40
THRESHOLD_SPAN: Final[tuple[float, float]] = (4.0, 16.0)
"""The force thresholds (max gel depth, px) the paper's robot chooses among: the default
candidates 4..16, and the range the interval head's limits are parametrised in."""
Head = Literal["paper", "interval", "concept"]
HEADS: Final[tuple[Head, ...]] = ("concept", "interval", "paper")
"""Grasp-outcome heads (vtlog.models.heads); the first is the default for new models."""


@dataclass(frozen=True)
class ModelSize:
    """Widths and depths of one preset for one task.

    `embed_dim`, `depth`, `num_heads` and `mlp_ratio` size the transformers; `cnn_width` is the
    ResNet18 base width (64 in the standard ResNet18) and `lstm_hidden` the LSTM state size
    of the CNN+LSTM baseline (the sequence embedding of that family).
    """

    embed_dim: int
    depth: int
    num_heads: int
    mlp_ratio: float = 4.0
    cnn_width: int = 64
    lstm_input: int = 64
    lstm_hidden: int = 64


_PAPER_CNN = {"cnn_width": 64, "lstm_input": 64, "lstm_hidden": 64}
PRESETS: Final[dict[str, dict[Task, ModelSize]]] = {
    # The paper's text: grasping D=256, 16 layers, 8 heads; slip detection D=256, 8 layers, 16 heads.
    "paper": {
        "grasp": ModelSize(256, 16, 8, **_PAPER_CNN),
        "slip": ModelSize(256, 8, 16, **_PAPER_CNN),
    },
    # The public reference code builds the grasping transformers with 8 layers and 16 heads.
    "paper-code": {
        "grasp": ModelSize(256, 8, 16, **_PAPER_CNN),
        "slip": ModelSize(256, 8, 16, **_PAPER_CNN),
    },
    "small": {
        "grasp": ModelSize(64, 4, 4, cnn_width=16, lstm_input=32, lstm_hidden=32),
        "slip": ModelSize(64, 4, 4, cnn_width=16, lstm_input=32, lstm_hidden=32),
    },
    "tiny": {
        "grasp": ModelSize(32, 2, 2, cnn_width=8, lstm_input=16, lstm_hidden=16),
        "slip": ModelSize(32, 2, 2, cnn_width=8, lstm_input=16, lstm_hidden=16),
    },
}


MAX_FRAMES: Final = 256
"""The most frames per sequence a spec may declare (the paper reads 8 or 14): a config asking for
more is refused before anything is allocated for it."""
MAX_SIDE: Final = 4096
"""The largest input side (px) a spec may declare."""


@dataclass(frozen=True)
class InputGeometry:
    """Frame and patch size of one modality, both as (width, height) in pixels."""

    image_size: tuple[int, int]
    patch_size: tuple[int, int]

    def __post_init__(self) -> None:
        (w, h), (pw, ph) = self.image_size, self.patch_size
        if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
            raise ModelInputError(f"image size {w}x{h} (W x H) must be 1..{MAX_SIDE} px a side")
        if pw <= 0 or ph <= 0 or w % pw or h % ph:
            raise ModelInputError(
                f"image size {w}x{h} (W x H) is not a whole number of {pw}x{ph} patches; "
                "choose a patch size that divides the image size"
            )

    @property
    def grid(self) -> tuple[int, int]:
        """Patches per frame as (across width, across height)."""
        return self.image_size[0] // self.patch_size[0], self.image_size[1] // self.patch_size[1]

    @property
    def num_patches(self) -> int:
        """Patches per frame."""
        gw, gh = self.grid
        return gw * gh


# Paper inputs: GelSight 200x150 with 20x15 patches, RealSense scaled to 160x120 with 16x12 patches.
TACTILE_GRASP_GEOMETRY: Final = InputGeometry((200, 150), (20, 15))
VISUAL_GEOMETRY: Final = InputGeometry((160, 120), (16, 12))
# Slip detection (Li et al.): both camera and GelSight frames scaled by 0.25 to 160x120.
TACTILE_SLIP_GEOMETRY: Final = InputGeometry((160, 120), (16, 12))


@dataclass(frozen=True)
class ModelSpec:
    """Everything that fixes a model's parameter shapes: family, preset, task, modality, inputs."""

    family: Family
    preset: str
    task: Task
    modality: Modality
    visual: InputGeometry
    tactile: InputGeometry
    num_frames: int
    head: Head = "paper"
    """The grasp-outcome head (vtlog.models.heads); "paper" for the slip task and for every
    checkpoint written before the interval head existed."""
    inputs: InputSpec = PAPER_INPUTS
    """How the model reads an episode's frames (vtlog.models.input_spec); version 1, the paper's,
    for every checkpoint written before the specification existed."""
    contact_head: bool = False
    """A per-patch contact read-out on the tactile encoder's tokens (an auxiliary training target:
    the contact masks computed from the frames, vtlog.gelsight.depth)."""
    fused_norm: bool = False
    """The fused embedding standardised (per grasp, a layer norm without parameters) before every
    head reads it."""

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ModelInputError(
                f"unknown model family {self.family!r}; choose one of {', '.join(FAMILIES)}"
            )
        if self.preset not in PRESETS:
            raise ModelInputError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESET_NAMES)}")
        if self.task not in TASKS:
            raise ModelInputError(f"unknown task {self.task!r}; choose one of {', '.join(TASKS)}")
        if self.modality not in MODALITIES:
            raise ModelInputError(
                f"unknown modality {self.modality!r}; choose one of {', '.join(MODALITIES)}"
            )
        if not 1 <= self.num_frames <= MAX_FRAMES:
            raise ModelInputError(f"num_frames must be between 1 and {MAX_FRAMES}, got {self.num_frames}")
        if self.head not in HEADS:
            raise ModelInputError(f"unknown head {self.head!r}; choose one of {', '.join(HEADS)}")
        if self.task != "grasp" and self.head != "paper":
            raise ModelInputError(
                f"the {self.head} head is a grasp-outcome head; the {self.task} task has none"
            )
        if self.task != "grasp" and (self.touch_options or self.inputs != PAPER_INPUTS):
            raise ModelInputError(f"input versions and touch options are for grasp models, not {self.task}")
        if self.contact_head and not self.uses_tactile:
            raise ModelInputError(
                "a contact head reads the tactile encoder: the model needs the tactile modality"
            )
        if self.head == "concept" and not (self.contact_head and self.fused_norm):
            raise ModelInputError(
                "the concept head reads the contact head's touch and the object head's class: "
                "it needs contact_head and fused_norm"
            )

    @property
    def touch_options(self) -> dict[str, Any]:
        """The options a model written before them lacks (their non-default values only)."""
        options: dict[str, Any] = {}
        for name in ("contact_head", "fused_norm"):
            if getattr(self, name):
                options[name] = True
        return options

    @property
    def size(self) -> ModelSize:
        """The preset's widths and depths for this task."""
        return PRESETS[self.preset][self.task]

    @property
    def uses_visual(self) -> bool:
        """Whether the model has a visual encoder."""
        return self.modality in ("visual", "visual_tactile")

    @property
    def uses_tactile(self) -> bool:
        """Whether the model has a tactile encoder."""
        return self.modality in ("tactile", "visual_tactile")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists); the head only when it is not the paper's,
        so a paper model's spec reads exactly as before the interval head existed."""
        data = asdict(self)
        if self.head == "paper":
            del data["head"]
        # Written only where they differ from the paper's, so an older spec reads as it did.
        for name in ("contact_head", "fused_norm"):
            del data[name]
        data.update(self.touch_options)
        del data["inputs"]
        if self.inputs != PAPER_INPUTS:
            data["inputs"] = self.inputs.to_json()
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ModelSpec:
        """Inverse of `to_json`; raises KeyError/TypeError/ModelInputError on bad content."""

        def geometry(d: dict[str, Any]) -> InputGeometry:
            iw, ih = d["image_size"]
            pw, ph = d["patch_size"]
            return InputGeometry((int(iw), int(ih)), (int(pw), int(ph)))

        return cls(
            family=data["family"],
            preset=data["preset"],
            task=data["task"],
            modality=data["modality"],
            visual=geometry(data["visual"]),
            tactile=geometry(data["tactile"]),
            num_frames=int(data["num_frames"]),
            head=data.get("head", "paper"),
            inputs=InputSpec.from_json(data["inputs"]) if "inputs" in data else PAPER_INPUTS,
            contact_head=bool(data.get("contact_head", False)),
            fused_norm=bool(data.get("fused_norm", False)),
        )


def default_spec(family: Family, preset: str, task: Task, modality: Modality) -> ModelSpec:
    """The paper's input geometry and frame count for a task."""
    if task == "grasp":
        return ModelSpec(family, preset, task, modality, VISUAL_GEOMETRY, TACTILE_GRASP_GEOMETRY, 8)
    return ModelSpec(
        family, preset, task, modality, VISUAL_GEOMETRY, TACTILE_SLIP_GEOMETRY, len(SLIP_FRAME_OFFSETS)
    )
