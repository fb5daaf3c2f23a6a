"""Writer of the fruit grasping dataset layout (``gtlidar-fruit``, datasets.md section 2)::

    <root>/<fruit>/labels.txt        "<sample_dir> <status> <threshold>" per line (LF)
    <root>/<fruit>/<sample_dir>/Grasping/RealSense/frame_0000.png ... frame_0029.png  (640x480, or 1/2, 1/4)
    <root>/<fruit>/<sample_dir>/Grasping/Gelsight/frame_0000.png  ...                  (200x150)
    <root>/<fruit>/<sample_dir>/Sliding/{RealSense,Gelsight}/frame_00NN.png

``sample_dir`` is ``sample_NNNN`` (per fruit); ``threshold`` is drawn from the class's
candidate grid and ``status`` (0 slip, 1 safe, 2 damage) follows from the instance's limits.
Truth keys: ``"<fruit>/<sample_dir>"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vtlog.episode.contract import OUTCOMES, TRUTH_ARRAYS
from vtlog.sim.common import JobResult, stream_rng, write_image
from vtlog.sim.grasp import RenderedAction, Scene, pinch_states, slide_states
from vtlog.sim.objects import draw_instance, object_class
from vtlog.sim.truth import write_npz
from vtlog.sim.writer import (
    DEFAULT_OPTIONS,
    DEFAULT_TACTILE,
    TactileOptions,
    WriterOptions,
    camera_size_for,
)

KIND_KEY = 1
SESSIONS = 4
ACTION_DIRS = {"pinch": "Grasping", "slide": "Sliding"}


@dataclass(frozen=True)
class FruitJob:
    """One grasp sample of the fruit layout."""

    index: int
    class_name: str
    sample: int
    seed: int
    tactile: TactileOptions = DEFAULT_TACTILE
    camera_reduction: int = 1

    @property
    def sample_dir(self) -> str:
        return f"sample_{self.sample:04d}"


def plan(
    classes: list[str], episodes: int, seed: int, options: WriterOptions = DEFAULT_OPTIONS
) -> list[FruitJob]:
    """Episodes spread round-robin over the classes."""
    return [
        FruitJob(
            i, classes[i % len(classes)], i // len(classes), seed, options.tactile, options.camera_reduction
        )
        for i in range(episodes)
    ]


def format_threshold(value: float) -> str:
    """Thresholds as the dataset writes them: 4, 4.5, 12."""
    return f"{value:g}"


def simulate(job: FruitJob) -> tuple[dict[str, Any], RenderedAction, RenderedAction]:
    """Draw the instance and threshold and render pinch and slide (no file I/O)."""
    rng = stream_rng(job.seed, KIND_KEY, job.index)
    inst = draw_instance(object_class(job.class_name), rng)
    threshold = float(inst.grid[int(rng.integers(0, len(inst.grid)))])
    status = inst.outcome(threshold)
    # Four recording sessions (sensor + camera setups) shared by all classes.
    setup_seed = int(stream_rng(job.seed, KIND_KEY, 10**6, job.index % SESSIONS).integers(0, 2**31 - 1))
    scene = Scene(inst, rng, setup_seed=setup_seed, tactile=job.tactile)
    pinch = scene.render("pinch", pinch_states(inst, rng, scene.contact_centre))
    slide = scene.render("slide", slide_states(inst, rng, scene.contact_centre))
    cls = object_class(job.class_name)
    record: dict[str, Any] = {
        "class": inst.class_name,
        "category": inst.category,
        "class_index": cls.class_index,
        "instance": inst.to_json(),
        "safe_interval": list(inst.safe_interval),
        "threshold": threshold,
        "candidates": inst.grid,
        "outcome": OUTCOMES[status],
        "status": status,
        "max_depth": {"pinch": pinch.max_depth, "slide": slide.max_depth},
    }
    return record, pinch, slide


def run(job: FruitJob, root: Path) -> JobResult:
    """Render and write one sample's 120 PNG frames and its depth maps."""
    record, pinch, slide = simulate(job)
    # Rendered at 640x480 and box-averaged down, so the grasp (its draws and GelSight frames)
    # is the same at every size; the PNG work of a frame shrinks with its pixels.
    camera_size = camera_size_for(job.camera_reduction)
    sample_root = root / job.class_name / job.sample_dir
    for action in (pinch, slide):
        base = sample_root / ACTION_DIRS[action.name]
        (base / "RealSense").mkdir(parents=True, exist_ok=True)
        (base / "Gelsight").mkdir(parents=True, exist_ok=True)
        for i, (cam, gel) in enumerate(zip(action.camera, action.gelsight, strict=True)):
            name = f"frame_{i:04d}.png"
            if job.camera_reduction != 1:
                cam = np.asarray(cv2.resize(cam, camera_size, interpolation=cv2.INTER_AREA), np.uint8)
            write_image(base / "RealSense" / name, cam)
            write_image(base / "Gelsight" / name, gel)
    key = f"{job.class_name}/{job.sample_dir}"
    arrays = f"{TRUTH_ARRAYS}/{job.class_name}/{job.sample_dir}.npz"
    write_npz(
        root / arrays,
        {
            "pinch_depth": pinch.depth_maps.astype(np.float16),
            "slide_depth": slide.depth_maps.astype(np.float16),
        },
    )
    record["arrays"] = arrays
    line = (job.class_name, job.sample_dir, record["status"], format_threshold(record["threshold"]))
    return JobResult(truth={key: record}, lines=[line])


def finish(results: list[JobResult], root: Path) -> None:
    """Write each fruit's labels.txt in sample order."""
    per_class: dict[str, list[str]] = {}
    for result in results:
        for fruit, sample_dir, status, threshold in result.lines:
            per_class.setdefault(fruit, []).append(f"{sample_dir} {status} {threshold}")
    for fruit, lines in per_class.items():
        (root / fruit / "labels.txt").write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")
