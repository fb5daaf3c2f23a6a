"""`vtlog bench synth`: the cost of rendering measured against the image-encoding floor.

(a) **floor**: encode and write what the dataset holds, pre-rendered: frames of the same
count, sizes and formats as the dataset, and each episode's truth depth maps as the writers
store them (those of two simulated episodes, cycled), in the same process pool;
(b) **synth**: the full `synthesize` run. The ratio b / a is the rendering overhead
(target: at most 1.5 with two workers).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from vtlog.runtime import single_threaded_opencv
from vtlog.sim import fruit_writer, slip_writer
from vtlog.sim.common import write_image
from vtlog.sim.errors import SimulatorError
from vtlog.sim.grasp import Scene, lift_window_states
from vtlog.sim.lanes import map_in_lanes
from vtlog.sim.synth import DEFAULT_CLASSES, synthesize
from vtlog.sim.truth import write_npz

Frames = list[tuple[str, npt.NDArray[np.uint8]]]
DepthMaps = dict[str, npt.NDArray[np.float16]]
_FRAMES: list[tuple[Frames, DepthMaps]] = []
"""Pre-rendered (suffix-tagged) frames and truth depth maps per sample episode; inherited by
forked workers."""


@dataclass(frozen=True)
class SynthBenchResult:
    """Timings of one side-by-side run."""

    kind: str
    episodes: int
    jobs: int
    frames: int
    floor_s: float
    synth_s: float
    repeats: int = 1

    @property
    def ratio(self) -> float:
        return self.synth_s / self.floor_s

    def table(self) -> str:
        """The result as a small text table."""
        rows = [
            f"kind {self.kind}, {self.episodes} episodes, {self.frames} image files, {self.jobs} workers, "
            f"median of {self.repeats} interleaved runs",
            f"(a) encode+write pre-rendered frames and depth maps: {self.floor_s:8.2f} s",
            f"(b) full synth (render+encode+write):                 {self.synth_s:8.2f} s",
            f"ratio b/a: {self.ratio:.2f} (rendering adds {100 * (self.ratio - 1):.0f}%; target <= 50%)",
        ]
        return "\n".join(rows)


def _sample_frames(kind: str, seed: int) -> list[tuple[Frames, DepthMaps]]:
    samples: list[tuple[Frames, DepthMaps]] = []
    classes = list(DEFAULT_CLASSES[kind])
    if kind == "fruit":
        for job in fruit_writer.plan(classes, 2, seed):
            _, pinch, slide = fruit_writer.simulate(job)
            frames: Frames = []
            for action in (pinch, slide):
                frames += [(".png", im) for im in action.camera] + [(".png", im) for im in action.gelsight]
            depth = {f"{a.name}_depth": a.depth_maps.astype(np.float16) for a in (pinch, slide)}
            samples.append((frames, depth))
    elif kind == "slip":
        for slip_job in slip_writer.plan(classes, 2, seed):
            rng = np.random.default_rng(seed)
            inst = slip_job.instance
            scene = Scene(inst, rng, gel_size=slip_writer.SLIP_GEL_RENDER, backdrop="light")
            action = scene.render("lift", lift_window_states(inst, scene.contact_centre, slip_job.closure_mm))
            frames = []
            for cam, gel in zip(action.camera, action.gelsight, strict=True):
                gel_big, lab_big = slip_writer.gelsight_streams(gel)
                frames += [(".jpg", cam), (".jpg", gel_big), (".jpg", lab_big)]
            # Frame axis innermost, as slip_writer stores it.
            samples.append((frames, {"lift_depth": np.asfortranarray(action.depth_maps.astype(np.float16))}))
    else:
        raise SimulatorError(f"bench synth supports kinds fruit and slip, not {kind!r}")
    return samples


def _encode_episode(args: tuple[int, str]) -> int:
    index, root = args
    folder = Path(root) / f"episode_{index:05d}"
    folder.mkdir(parents=True, exist_ok=True)
    frames, depth_maps = _FRAMES[index % len(_FRAMES)]
    for i, (suffix, image) in enumerate(frames):
        write_image(folder / f"frame_{i:04d}{suffix}", image)
    write_npz(folder / "truth.npz", depth_maps)
    return len(frames)


def run_synth_benchmark(
    kind: str = "fruit", episodes: int = 12, jobs: int = 2, seed: int = 0, repeats: int = 3
) -> SynthBenchResult:
    """Time (a) encoding pre-rendered frames and (b) the full synth, with the same pool size.

    The two are interleaved ``repeats`` times and the medians reported, so a busy machine
    slows both alike.
    """
    _FRAMES[:] = _sample_frames(kind, seed)
    work = Path(tempfile.mkdtemp(prefix="vtlog-bench-synth-"))
    floors: list[float] = []
    synths: list[float] = []
    counts: list[int] = []
    try:
        for rep in range(repeats):
            started = time.perf_counter()
            with single_threaded_opencv():
                # The same pool as synthesize's (see vtlog.sim.lanes).
                tasks = [(i, str(work / f"floor{rep}")) for i in range(episodes)]
                counts = map_in_lanes(_encode_episode, tasks, jobs)
            floors.append(time.perf_counter() - started)
            shutil.rmtree(work / f"floor{rep}", ignore_errors=True)
            out = work / f"synth{rep}"
            started = time.perf_counter()
            synthesize(kind, out, episodes=episodes, jobs=jobs, seed=seed, progress=False)
            synths.append(time.perf_counter() - started)
            shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        _FRAMES.clear()
    return SynthBenchResult(
        kind, episodes, jobs, sum(counts), float(np.median(floors)), float(np.median(synths)), repeats
    )
