"""Noise sensitivity of a grasp model (the paper's protocol, Han et al. section on noise).

Gaussian noise of standard deviation sigma, in 0..255 pixel units, is added to every frame
of the visual or the tactile sequences (pinch and slide). It is not clipped to 0..255 unless
asked (`clip`, the paper's protocol): clipping takes the lower half of the noise away wherever a
frame is dark, so it moves the mean of a camera frame of a dark backdrop by up to 0.4 sigma, a
change of the picture on top of the noise, while the grey gel barely clips; the clipped figures
then overstate the camera's sensitivity against the touch's. A model that reads touch as the
change from the no-contact frame reads the noisy frames against that frame as recorded, so each
modality's input carries noise of the same sigma. Per episode,
modality, sigma and candidate threshold, the model scores `repeats` noisy copies; the
difference is the mean over the three logits of |mean noisy logit - clean logit|, and its
share is that difference divided by the mean |clean logit|. Results are averaged per object
class and over all episodes (share = mean difference / mean |clean logit|).

Each noisy repeat is embedded once and all thresholds are scored in one head call. Noise is
drawn from a generator seeded by (seed, episode position, modality, sigma), so the same seed
gives identical numbers and adding a sigma does not change the others.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from vtlog.atomic import save_figure_atomic, write_text_atomic
from vtlog.episode import Episode, EpisodeWriter, contract, find_episode_files, select_episodes
from vtlog.errors import VtlogError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.inputs.model_inputs import (
    GraspInputs,
    inputs_for_model,
    modality_of,
    model_modalities,
    sensor_topic,
    sequence_tensor,
)
from vtlog.models import GraspOutcomeModel
from vtlog.models.checkpoint import load_grasp_model
from vtlog.models.precision import PrecisionChoice, autocast_for, choose_precision
from vtlog.runtime import default_threads, torch_threads

NOISE_MODALITIES = ("visual", "tactile")
DEFAULT_SIGMAS = (20.0, 50.0, 100.0)
NOISE_TOPIC_PREFIX = "/analysis/noise/"
ALL_CLASSES = "all"


@dataclass(frozen=True)
class NoiseRow:
    """One (modality, sigma, threshold, object class) cell of the noise table."""

    modality: str
    sigma: float
    threshold: float
    object_class: str
    episodes: int
    difference: float  # mean over episodes of mean_logits |mean noisy - clean|
    clean_abs: float  # mean over episodes of mean_logits |clean|
    share: float  # difference / clean_abs


@dataclass
class NoiseResult:
    """The whole table of a noise run and where its files went."""

    checkpoint: str
    model: str
    modalities: list[str]
    sigmas: list[float]
    thresholds: list[float]
    repeats: int
    seed: int
    episodes: list[str]
    rows: list[NoiseRow]
    outputs: dict[str, str] = field(default_factory=dict)
    precision: str = "fp32"
    precision_reason: str = ""
    """Why `precision` (what --precision auto resolved to, or as asked)."""
    clipped: bool = False
    """Whether the noisy frames were clipped to 0..255 (the paper's protocol)."""

    def row(self, modality: str, sigma: float, threshold: float, object_class: str = ALL_CLASSES) -> NoiseRow:
        """The row of one cell; KeyError if the run has no such cell."""
        for r in self.rows:
            if (r.modality, r.sigma, r.threshold, r.object_class) == (
                modality,
                sigma,
                threshold,
                object_class,
            ):
                return r
        raise KeyError((modality, sigma, threshold, object_class))

    def mean_difference(self, modality: str, sigma: float, object_class: str = ALL_CLASSES) -> float:
        """Difference averaged over the thresholds."""
        values = [r.difference for r in self.rows
                  if (r.modality, r.sigma, r.object_class) == (modality, sigma, object_class)]  # fmt: skip
        return float(np.mean(values))

    def mean_share(self, modality: str, sigma: float, object_class: str = ALL_CLASSES) -> float:
        """Share of the clean logits averaged over the thresholds."""
        values = [r.share for r in self.rows
                  if (r.modality, r.sigma, r.object_class) == (modality, sigma, object_class)]  # fmt: skip
        return float(np.mean(values))


def parse_modalities(text: str) -> list[str]:
    """'visual', 'tactile' or 'both' -> the modalities to perturb."""
    if text == "both":
        return list(NOISE_MODALITIES)
    if text not in NOISE_MODALITIES:
        raise VtlogError(f"unknown modality {text!r}; use visual, tactile or both")
    return [text]


def parse_sigmas(text: str) -> list[float]:
    """'20,50,100' -> [20.0, 50.0, 100.0]; sigmas are pixel units and must be >= 0."""
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise VtlogError(f"--sigma {text!r}: give comma-separated numbers such as 20,50,100") from None
    if not values or any(v < 0 or not np.isfinite(v) for v in values):
        raise VtlogError(f"--sigma {text!r}: give one or more finite values >= 0 (pixel units, 0..255)")
    return values


def add_gaussian_noise(
    frames: np.ndarray, sigma: float, rng: np.random.Generator, clip: bool = False
) -> np.ndarray:
    """Frames (any shape, 0..255) plus N(0, sigma^2) per pixel as float32; with `clip`, clipped to
    0..255 as an image would be (the paper's protocol; see the module docstring)."""
    noisy = frames.astype(np.float32) + rng.standard_normal(frames.shape, dtype=np.float32) * np.float32(
        sigma
    )
    return np.clip(noisy, 0.0, 255.0, out=noisy) if clip else noisy


def noise_rng(seed: int, episode_index: int, modality: str, sigma: float) -> np.random.Generator:
    """The generator of one (episode, modality, sigma) cell; keyed by value, not by position."""
    return np.random.default_rng([seed, episode_index, NOISE_MODALITIES.index(modality), round(sigma * 1000)])


def _logits(
    model: GraspOutcomeModel,
    frames: dict[str, np.ndarray],
    candidates: torch.Tensor,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Frames (R, T, H, W, 3) per used sequence -> logits (R, K, 3): one embed, one head call
    (`reference`: the no-contact frame (H, W, 3) of a model that reads the tactile change)."""
    tensors = {
        name: sequence_tensor(array, modality_of(name), model.spec.inputs, reference)
        for name, array in frames.items()
    }
    with torch.inference_mode():
        fused = model.embed(
            tensors.get("pinch_visual"), tensors.get("pinch_tactile"),
            tensors.get("slide_visual"), tensors.get("slide_tactile"),
        )  # fmt: skip
        logits = model.score_thresholds(fused, candidates)
    return logits.float().numpy().astype(np.float64)


def clean_logits(model: GraspOutcomeModel, inputs: GraspInputs, candidates: np.ndarray) -> np.ndarray:
    """The logits (K, 3) of the episode's frames without noise, one per candidate threshold."""
    frames = {name: array[None] for name, array in inputs.frames.items()}
    logits: np.ndarray = _logits(
        model, frames, torch.tensor(candidates, dtype=torch.float32), inputs.reference
    )[0]
    return logits


def episode_noise(
    model: GraspOutcomeModel,
    inputs: GraspInputs,
    *,
    modality: str,
    sigma: float,
    candidates: np.ndarray,
    repeats: int,
    rng: np.random.Generator,
    batch: int = 10,
    clean: np.ndarray | None = None,
    clip: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Per threshold: (mean over logits |mean noisy - clean|, mean over logits |clean|), each (K,).
    `clean`: the episode's clean logits (K, 3) from `clean_logits`, computed here when not given;
    `clip`: noisy frames clipped to 0..255 (the paper's protocol)."""
    if modality not in model_modalities(model.spec):
        raise VtlogError(f"the checkpoint is a {model.spec.modality} model; it reads no {modality} frames")
    thresholds = torch.tensor(candidates, dtype=torch.float32)
    if clean is None:
        clean = clean_logits(model, inputs, candidates)
    total = np.zeros_like(clean)
    done = 0
    while done < repeats:
        # Repeats go through the encoder as one batch (chunked to bound memory on big models).
        count = min(batch, repeats - done)
        frames: dict[str, np.ndarray] = {}
        for name, array in inputs.frames.items():
            stacked = np.repeat(array[None], count, axis=0)
            frames[name] = (
                add_gaussian_noise(stacked, sigma, rng, clip) if name.endswith(modality) else stacked
            )
        total += _logits(model, frames, thresholds, inputs.reference).sum(axis=0)
        done += count
    mean_noisy = total / repeats
    return np.abs(mean_noisy - clean).mean(axis=-1), np.abs(clean).mean(axis=-1)


Cell = tuple[np.ndarray, np.ndarray]
"""Per candidate threshold: (mean over logits |mean noisy - clean|, mean over logits |clean|)."""


@dataclass(frozen=True)
class EpisodeNoise:
    """The noise cells of one episode, by (modality, sigma)."""

    episode: str
    object_class: str
    cells: dict[tuple[str, float], Cell]


def _check_request(
    modalities: Sequence[str], sigmas: Sequence[float], thresholds: np.ndarray, repeats: int
) -> None:
    if repeats < 1:
        raise VtlogError(f"--repeats must be at least 1, got {repeats}")
    if not sigmas:
        raise VtlogError("give at least one sigma")
    if len(thresholds) == 0:
        raise VtlogError("give at least one threshold")
    for modality in modalities:
        if modality not in NOISE_MODALITIES:
            raise VtlogError(f"unknown modality {modality!r}; use visual, tactile or both")


def episode_noise_cells(
    model: GraspOutcomeModel,
    path: Path,
    index: int,
    *,
    modalities: Sequence[str],
    sigmas: Sequence[float],
    thresholds: np.ndarray,
    repeats: int,
    seed: int,
    clip: bool = False,
) -> EpisodeNoise:
    """Every (modality, sigma) cell of the episode at position `index` of the run (its noise is
    seeded by that position)."""
    episode = Episode.open(path)
    inputs = inputs_for_model(episode, model.spec)
    cells: dict[tuple[str, float], Cell] = {}
    clean = clean_logits(model, inputs, thresholds)  # the same for every (modality, sigma) cell
    for modality in modalities:
        for sigma in sigmas:
            rng = noise_rng(seed, index, modality, sigma)
            cells[(modality, float(sigma))] = episode_noise(
                model, inputs, modality=modality, sigma=sigma, candidates=thresholds, repeats=repeats, rng=rng,
                clean=clean, clip=clip,
            )  # fmt: skip
    return EpisodeNoise(str(path), episode.object_class or "unknown", cells)


def noise_rows(
    episodes: Sequence[EpisodeNoise],
    modalities: Sequence[str],
    sigmas: Sequence[float],
    thresholds: np.ndarray,
) -> list[NoiseRow]:
    """The table: per (modality, sigma, object class and all classes, threshold), the mean over episodes."""
    grouped: dict[tuple[str, float, str], list[Cell]] = {}
    for item in episodes:
        for (modality, sigma), cell in item.cells.items():
            for key in (item.object_class, ALL_CLASSES):
                grouped.setdefault((modality, sigma, key), []).append(cell)
    rows: list[NoiseRow] = []
    classes = [*sorted({c for _, _, c in grouped} - {ALL_CLASSES}), ALL_CLASSES]
    for modality in modalities:
        for sigma in sigmas:
            for object_class in classes:
                per_episode = grouped.get((modality, float(sigma), object_class))
                if not per_episode:
                    continue
                difference = np.mean([d for d, _ in per_episode], axis=0)
                clean_abs = np.mean([c for _, c in per_episode], axis=0)
                for k, threshold in enumerate(thresholds):
                    share = float(difference[k] / clean_abs[k]) if clean_abs[k] > 0 else float("nan")
                    rows.append(NoiseRow(modality, float(sigma), float(threshold), object_class,
                                         len(per_episode), float(difference[k]), float(clean_abs[k]), share))  # fmt: skip
    return rows


@dataclass(frozen=True)
class NoiseRequest:
    """What every episode of a noise run is measured with."""

    modalities: tuple[str, ...]
    sigmas: tuple[float, ...]
    thresholds: np.ndarray
    repeats: int
    seed: int
    clip: bool = False


class NoiseWorker:
    """The model loaded once and the noise cells of one episode per call: the local loop's worker
    and, with --executor ray, each Ray actor's. `threads`: torch's intra-op threads per call
    (None: the idle CPUs when the worker is made, as training)."""

    def __init__(
        self,
        checkpoint: Path,
        request: NoiseRequest,
        precision: PrecisionChoice,
        threads: int | None = None,
        model: GraspOutcomeModel | None = None,
    ) -> None:
        if model is None:
            model = load_grasp_model(checkpoint, "cpu")[0]
            model.eval()
        self.model, self.request, self.precision = model, request, precision
        # Measured once: sampling the idle CPUs takes 0.25 s a call.
        self.threads = threads or default_threads()

    def cells(self, job: tuple[Path, int]) -> EpisodeNoise:
        """The cells of the episode at `job` = (path, its position in the run)."""
        path, index = job
        request = self.request
        with torch_threads(self.threads), autocast_for(self.precision):
            return episode_noise_cells(
                self.model, path, index, modalities=request.modalities, sigmas=request.sigmas,
                thresholds=request.thresholds, repeats=request.repeats, seed=request.seed, clip=request.clip,
            )  # fmt: skip


def _measure(
    checkpoint: Path,
    model: GraspOutcomeModel,
    request: NoiseRequest,
    precision: PrecisionChoice,
    paths: Sequence[Path],
    progress: bool,
    executor: ExecutorChoice,
) -> list[EpisodeNoise]:
    """Every episode's cells, in the order of `paths`: locally, or on one Ray actor per CPU of
    the cluster, each loading the model once."""
    jobs = [(path, index) for index, path in enumerate(paths)]
    bar = tqdm(total=len(jobs), desc="noise", unit="episode", disable=not progress)
    measured: list[EpisodeNoise] = []
    try:
        if not executor.is_ray:
            worker = NoiseWorker(checkpoint, request, precision, model=model)
            for job in jobs:
                measured.append(worker.cells(job))
                bar.update()
            return measured
        from vtlog.executors import ray_actor_map, ray_session
        from vtlog.executors.ray_backend import cluster_cpus

        with ray_session(executor.ray_address):
            for item in ray_actor_map(
                NoiseWorker, (checkpoint, request, precision, 1), "cells", jobs, actors=cluster_cpus()
            ):
                measured.append(item)
                bar.update()
        return measured
    finally:
        bar.close()


def run_noise_analysis(
    data: Sequence[Path],
    *,
    checkpoint: Path,
    out_dir: Path,
    modalities: Sequence[str] = ("tactile",),
    sigmas: Sequence[float] = DEFAULT_SIGMAS,
    thresholds: np.ndarray,
    repeats: int = 10,
    seed: int = 0,
    episodes: Sequence[str] = (),
    frames_mcap: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    precision: str = "auto",
    executor: ExecutorChoice = LOCAL,
    clip: bool = False,
) -> NoiseResult:
    """Run the noise protocol on every episode under `data`; write CSV, JSON, PNG (and MCAP).
    `clip`: noisy frames clipped to 0..255, the paper's protocol (module docstring: not the default).
    `precision`: auto (bf16 autocast where the CPU computes bf16 natively, else fp32), fp32, bf16.
    With `executor` ray the episodes are measured on Ray actors (one per CPU of the cluster, one
    thread each, the model loaded once per actor); the numbers do not depend on where they ran."""
    _check_request(modalities, sigmas, thresholds, repeats)
    executor.check_available()
    choice = choose_precision(precision, "cpu")
    model, config = load_grasp_model(checkpoint, "cpu")
    model.eval()
    for modality in modalities:
        if modality not in model_modalities(model.spec):
            raise VtlogError(
                f"--modality {modality}: the checkpoint is a {model.spec.modality} model and reads no "
                f"{modality} frames; choose {'tactile' if modality == 'visual' else 'visual'}",
                path=checkpoint,
            )
    found = select_episodes(find_episode_files(data), episodes)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path, png_path = out_dir / "noise.csv", out_dir / "noise.json", out_dir / "noise.png"
    if not overwrite:
        for path in (csv_path, json_path, png_path):
            if path.exists():
                raise VtlogError("exists; pass --force to replace it", path=path)
    request = NoiseRequest(
        tuple(modalities), tuple(float(s) for s in sigmas), thresholds, repeats, seed, clip
    )
    measured = _measure(checkpoint, model, request, choice, [item.path for item in found], progress, executor)
    result = NoiseResult(
        checkpoint=str(checkpoint),
        model=config.spec.family,
        modalities=list(modalities),
        sigmas=[float(s) for s in sigmas],
        thresholds=[float(t) for t in thresholds],
        repeats=repeats,
        seed=seed,
        episodes=[item.episode for item in measured],
        rows=noise_rows(measured, modalities, sigmas, thresholds),
        precision=choice.precision,
        precision_reason=f"asked: {choice.requested}; {choice.reason}",
        clipped=clip,
    )
    write_noise_csv(result, csv_path)
    plot_noise(result, png_path)
    result.outputs = {"csv": str(csv_path), "json": str(json_path), "png": str(png_path)}
    if frames_mcap:
        first = found[0]
        target = out_dir / "frames" / first.relative
        write_noisy_frames(first.path, model, target, modalities=modalities, sigmas=sigmas, seed=seed,
                           overwrite=overwrite)  # fmt: skip
        result.outputs["frames_mcap"] = str(target)
    write_text_atomic(json_path, json.dumps(_json_ready(asdict(result)), indent=2) + "\n")
    return result


def _json_ready(value: object) -> object:
    # NaN (an all-zero clean logit row) is not JSON: write null.
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_noise_csv(result: NoiseResult, path: Path) -> None:
    """One line per (modality, sigma, threshold, object class)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["modality", "sigma", "threshold", "object_class", "episodes",
                     "difference", "clean_abs", "share"])  # fmt: skip
    for r in result.rows:
        writer.writerow([r.modality, f"{r.sigma:g}", f"{r.threshold:g}", r.object_class, r.episodes,
                         f"{r.difference:.6g}", f"{r.clean_abs:.6g}", f"{r.share:.6g}"])  # fmt: skip
    write_text_atomic(path, buffer.getvalue())


def plot_noise(result: NoiseResult, path: Path) -> None:
    """Difference (top) and its share of the clean logits (bottom) against threshold; one
    line per sigma, one column per modality; all episodes."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    columns = len(result.modalities)
    figure, axes = plt.subplots(2, columns, figsize=(5.2 * columns, 7), squeeze=False, sharex=True)
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(result.sigmas)))
    for col, modality in enumerate(result.modalities):
        top, bottom = axes[0][col], axes[1][col]
        for colour, sigma in zip(colours, result.sigmas, strict=True):
            rows = [r for r in result.rows
                    if r.modality == modality and r.sigma == sigma and r.object_class == ALL_CLASSES]  # fmt: skip
            x = [r.threshold for r in rows]
            top.plot(x, [r.difference for r in rows], marker="o", color=colour, label=f"sigma {sigma:g}")
            bottom.plot(x, [100 * r.share for r in rows], marker="o", color=colour, label=f"sigma {sigma:g}")
        count = len(result.episodes)
        clipping = "clipped to 0..255" if result.clipped else "not clipped"
        top.set_title(
            f"{modality} noise ({count} episode{'s' * (count != 1)}, {result.repeats} repeats, {clipping})"
        )
        top.set_ylabel("mean |noisy - clean| logit")
        bottom.set_ylabel("share of mean |clean logit| (%)")
        bottom.set_xlabel("force threshold (GelSight max depth, px)")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.set_ylim(bottom=0)
            ax.legend(fontsize=8)
    figure.suptitle(f"Noise sensitivity of {result.model} ({Path(result.checkpoint).name})")
    figure.tight_layout()
    save_figure_atomic(figure, path, dpi=110)
    plt.close(figure)


def _encode_png(image: np.ndarray) -> bytes:
    ok, buffer = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VtlogError("could not encode a noisy frame as PNG")
    return bytes(buffer.tobytes())


def noise_topic(sigma: float, modality: str) -> str:
    """E.g. '/analysis/noise/sigma_100/gelsight/image' (a '.' in sigma becomes 'p')."""
    label = f"{sigma:g}".replace(".", "p")
    return f"{NOISE_TOPIC_PREFIX}sigma_{label}{sensor_topic(modality)}"


def write_noisy_frames(
    source: Path,
    model: GraspOutcomeModel,
    target: Path,
    *,
    modalities: Sequence[str],
    sigmas: Sequence[float],
    seed: int,
    overwrite: bool = False,
) -> Path:
    """A copy of `source` with one noisy copy of every selected model frame per sigma, as
    CompressedImage (PNG) topics such as /analysis/noise/sigma_100/gelsight/image."""
    episode = Episode.open(source)
    inputs = inputs_for_model(episode, model.spec)
    target.parent.mkdir(parents=True, exist_ok=True)
    with EpisodeWriter(target, overwrite=overwrite) as writer:
        writer.copy_from(
            source, exclude_topics=frozenset(t for t in episode.topics if t.startswith(NOISE_TOPIC_PREFIX))
        )
        for modality in modalities:
            frame_id = contract.FRAME_IDS[sensor_topic(modality)]
            for sigma in sigmas:
                rng = noise_rng(seed, 0, modality, sigma)
                shown: list[tuple[int, np.ndarray]] = []
                for phase in ("pinch", "slide"):
                    name = f"{phase}_{modality}"
                    sequence = inputs.sequences[name]
                    noisy = add_gaussian_noise(sequence.frames, sigma, rng, clip=True)  # shown as images
                    shown.extend(zip(sequence.capture_ns, noisy, strict=True))
                for capture_ns, frame in sorted(shown, key=lambda item: item[0]):
                    writer.write_compressed_image(
                        noise_topic(sigma, modality), _encode_png(np.rint(frame).astype(np.uint8)),
                        image_format="png", frame_id=frame_id, capture_ns=capture_ns,
                    )  # fmt: skip
    return target


__all__ = [
    "DEFAULT_SIGMAS",
    "NOISE_MODALITIES",
    "EpisodeNoise",
    "NoiseRequest",
    "NoiseResult",
    "NoiseRow",
    "NoiseWorker",
    "add_gaussian_noise",
    "clean_logits",
    "episode_noise",
    "episode_noise_cells",
    "noise_rows",
    "noise_topic",
    "parse_modalities",
    "parse_sigmas",
    "plot_noise",
    "run_noise_analysis",
    "write_noise_csv",
    "write_noisy_frames",
]
