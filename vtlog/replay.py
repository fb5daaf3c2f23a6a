"""Replaying recorded episodes through a trained grasp model, as the robot would have online.

Per episode: the four sequences are embedded once, every candidate threshold is scored in
one batched call of the prediction head, a decision rule picks the force threshold (or
none), the object class is predicted, and a copy of the episode is written with the
decision on `/replay/decision`. The input file is never modified.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtlog import contract, messages
from vtlog.decision import (
    DEFAULT_MARGIN,
    RULES,
    Decision,
    decide,
    most_confident_safe,
    safe_mask,
    trigger_frame,
)
from vtlog.episode import Episode
from vtlog.episode_writer import EpisodeWriter
from vtlog.errors import CheckpointError, EpisodeFileError, VtlogError
from vtlog.frames import load_grasp_sequences, to_model_array
from vtlog.models import FAMILIES, GraspOutcomeModel, load_checkpoint
from vtlog.models.checkpoint import CheckpointConfig
from vtlog.models.inference import inference_model
from vtlog.runtime import tune_allocator

DEFAULT_THRESHOLDS = "4:16:1"
CAMERA_SCALE = 4  # RealSense 640x480 -> 160x120, the reference's 0.25 resize


@dataclass
class EpisodeReplay:
    """Everything replay learned about one episode."""

    episode: str  # path of the input file
    episode_id: str
    output: str | None
    object_class: str
    recorded_threshold: float | None
    recorded_outcome: str | None
    predicted_at_recorded: str | None
    thresholds: list[float]
    probabilities: list[list[float]]  # (K, 3) slip/safe/damage
    decisions: dict[str, float | None]  # rule -> chosen threshold (None: no decision)
    decision_reasons: dict[str, str]
    rule: str
    predicted_object_class: str | None
    object_class_scores: list[float]
    latency_ms: float
    robot_threshold: float | None = None
    robot_decided: bool | None = None
    trigger_frames: dict[str, int | None] = field(default_factory=dict)
    source: str = ""
    source_root: str = ""

    @property
    def outcome_correct(self) -> bool | None:
        if self.recorded_outcome is None or self.predicted_at_recorded is None:
            return None
        return self.recorded_outcome == self.predicted_at_recorded


@dataclass
class ReplayFailure:
    """An episode that could not be replayed, and why."""

    episode: str
    reason: str


@dataclass
class ReplayResult:
    """All replayed episodes of a run plus the ones skipped."""

    checkpoint: str
    model: str
    rule: str
    thresholds: list[float]
    episodes: list[EpisodeReplay]
    failures: list[ReplayFailure]
    wall_s: float
    precision: str
    device: str
    bf16_calibration: list[str] = field(default_factory=list)
    """Episodes whose inputs calibrated the bf16 weight rounding (empty: nearest rounding)."""


# -- finding the model -------------------------------------------------------------------------
def resolve_checkpoint(model: str, checkpoint: str | None = None) -> Path:
    """A checkpoint path from `--checkpoint`, a path given as `--model`, or the most recent
    checkpoint of a model family vtlog trained."""
    if checkpoint:
        return Path(checkpoint)
    candidate = Path(model)
    if model not in FAMILIES:
        if candidate.exists():
            return candidate
        raise CheckpointError(
            f"--model {model!r} is neither a model family ({', '.join(FAMILIES)}) nor an existing checkpoint path"
        )
    from vtlog.checkpoint_registry import latest_checkpoint

    found: Path | None = latest_checkpoint(model)
    if found is None:
        raise CheckpointError(
            f"no trained {model} checkpoint found; train one with "
            f"`vtlog train --task grasp --model {model} --data EPISODES -o RUN` "
            "or pass one with --checkpoint PATH"
        )
    return found


def load_replay_model(path: Path, device: str) -> tuple[GraspOutcomeModel, CheckpointConfig]:
    """Load a grasp checkpoint for replay (eval mode, on `device`)."""
    model, config = load_checkpoint(path, task="grasp")
    assert isinstance(model, GraspOutcomeModel)
    if device == "cuda" and not torch.cuda.is_available():
        raise VtlogError("--device cuda: no CUDA device is available here; use --device cpu")
    return model.to(device), config


# -- one episode -------------------------------------------------------------------------------
def check_input_sizes(episode: Episode, model: GraspOutcomeModel) -> None:
    """Refuse an episode whose frames do not fit the checkpoint's input sizes, naming both."""
    spec = model.spec
    for sensor, geometry, allowed_scales, used in (
        ("gelsight", spec.tactile, (1,), spec.uses_tactile),
        ("camera", spec.visual, (1, CAMERA_SCALE), spec.uses_visual),
    ):
        if not used:
            continue
        frames = episode.frames(sensor, phase="pinch")
        if not frames:
            raise EpisodeFileError(f"has no {sensor} frames in the pinch phase", path=episode.path)
        height, width = frames[0].image().shape[:2]
        w, h = geometry.image_size
        if (width, height) not in [(w * s, h * s) for s in allowed_scales]:
            wanted = " or ".join(f"{w * s}x{h * s}" for s in allowed_scales)
            raise CheckpointError(
                f"episode {episode.path}: {sensor} frames are {width}x{height} but the checkpoint takes "
                f"{wanted} (W x H); use a checkpoint trained on this sensor's frame size"
            )


def _tensors(episode: Episode, model: GraspOutcomeModel, device: str) -> dict[str, torch.Tensor | None]:
    spec = model.spec
    sequences = load_grasp_sequences(
        episode, visual_size=spec.visual.image_size, tactile_size=spec.tactile.image_size
    )
    result: dict[str, torch.Tensor | None] = {}
    for name, array in sequences.as_dict().items():
        used = spec.uses_visual if name.endswith("visual") else spec.uses_tactile
        result[name] = torch.from_numpy(to_model_array(array))[None].to(device) if used else None
    return result


def sweep(
    model: GraspOutcomeModel, inputs: dict[str, torch.Tensor | None], thresholds: np.ndarray, precision: str
) -> tuple[np.ndarray, torch.Tensor, float]:
    """Embed once, score every candidate in one head call: (K, 3) probabilities, fused, ms."""
    device_type = "cuda" if next(model.parameters()).is_cuda else "cpu"
    candidates = torch.tensor(thresholds, dtype=torch.float32, device=next(model.parameters()).device)
    # bf16: bf16 encoder weights and activations, fp32 fusion and head (vtlog.models.inference).
    if precision == "bf16":
        # Calibrated rounding (vtlog.models.calibrated_rounding) where this process has its
        # calibration episode; the same episode in every worker, so --jobs does not change results.
        fast = inference_model(model, "bf16", _WORKER.get("calibration", ()))
    else:
        fast = inference_model(model, "fp32")
    start = time.perf_counter()
    with torch.inference_mode():
        fused = fast.embed(
            inputs["pinch_visual"], inputs["pinch_tactile"], inputs["slide_visual"], inputs["slide_tactile"]
        )
        logits = fast.score_thresholds(fused, candidates)
    probabilities = torch.softmax(logits.float()[0], dim=-1).cpu().numpy()
    if device_type == "cuda":
        torch.cuda.synchronize()
    return probabilities, fused, (time.perf_counter() - start) * 1000.0


def _rescore(model: GraspOutcomeModel, fused: torch.Tensor, threshold: float) -> np.ndarray:
    with torch.inference_mode():
        logits = model.score_thresholds(fused.float(), torch.tensor([threshold], device=fused.device))
    return torch.softmax(logits[0], dim=-1).cpu().numpy()


def decide_all_rules(
    model: GraspOutcomeModel,
    fused: torch.Tensor,
    thresholds: np.ndarray,
    probabilities: np.ndarray,
    margin: float,
) -> dict[str, Decision]:
    """Both rules' decisions; the interval rule's centre is re-scored so it is never unsafe."""
    decisions: dict[str, Decision] = {rule: decide(rule, thresholds, probabilities, margin) for rule in RULES}
    interval = decisions["interval"]
    if interval.threshold is not None and not safe_mask(_rescore(model, fused, interval.threshold))[0]:
        decisions["interval"] = most_confident_safe(thresholds, probabilities, interval)
    return decisions


def _robot_decision(episode: Episode) -> tuple[float | None, bool | None]:
    if not episode.has(contract.ROBOT_DECISION):
        return None, None
    message = next(iter(episode.messages(contract.ROBOT_DECISION))).message
    return (float(message.chosen_threshold) if message.decided else None), bool(message.decided)


def _trigger_frames(episode: Episode, decisions: dict[str, Decision]) -> dict[str, int | None]:
    times, depth = episode.max_depth()
    if depth.size == 0:
        return {}
    grasp = [p for p in episode.phases if p.phase == "grasp"]
    if grasp:
        inside = (times >= grasp[0].start_ns) & (times <= grasp[0].end_ns)
        depth = depth[inside]
    return {
        rule: (None if d.threshold is None else trigger_frame(depth, d.threshold))
        for rule, d in decisions.items()
    }


def decision_message(
    replay: EpisodeReplay, model_name: str, checkpoint: str, object_classes: Sequence[str]
) -> Any:
    """The `/replay/decision` message of an episode's replay."""
    chosen = replay.decisions[replay.rule]
    message = messages.ReplayDecision(
        model=model_name,
        checkpoint=checkpoint,
        rule=replay.rule,
        candidate_thresholds=replay.thresholds,
        decided=chosen is not None,
        chosen_threshold=chosen if chosen is not None else 0.0,
        object_classes=list(object_classes),
        object_class_scores=replay.object_class_scores,
        predicted_object_class=replay.predicted_object_class or "",
        latency_ms=replay.latency_ms,
    )
    for threshold, (slip, safe, damage) in zip(replay.thresholds, replay.probabilities, strict=True):
        message.scores.add(threshold=threshold, slip=slip, safe=safe, damage=damage)  # type: ignore[attr-defined]
    return message


def replay_episode(
    path: Path,
    model: GraspOutcomeModel,
    config: CheckpointConfig,
    *,
    checkpoint: Path,
    thresholds: np.ndarray,
    rule: str,
    margin: float,
    precision: str,
    output: Path | None,
    overwrite: bool = False,
) -> EpisodeReplay:
    """Replay one episode; write its copy with `/replay/decision` to `output` if given."""
    episode = Episode.open(path)
    device = str(next(model.parameters()).device)
    check_input_sizes(episode, model)
    inputs = _tensors(episode, model, device)
    probabilities, fused, latency_ms = sweep(model, inputs, thresholds, precision)
    decisions = decide_all_rules(model, fused, thresholds, probabilities, margin)

    label = episode.grasp_label
    predicted_at_recorded = None
    if label is not None and label.force_threshold > 0:
        recorded = _rescore(model, fused, label.force_threshold)
        predicted_at_recorded = contract.OUTCOMES[int(np.argmax(recorded))]
    object_scores: list[float] = []
    predicted_class = None
    if model.object_head is not None:
        with torch.inference_mode():
            scores = torch.softmax(model.classify_object(fused.float())[0], dim=-1).cpu().numpy()
        object_scores = [float(s) for s in scores]
        predicted_class = model.object_classes[int(np.argmax(scores))]
    robot_threshold, robot_decided = _robot_decision(episode)
    replay = EpisodeReplay(
        episode=str(path),
        episode_id=episode.episode_id,
        output=None,
        object_class=(
            label.object_class
            if label and label.object_class
            else episode.info.get("object_class", episode.info.get("object", ""))
        ),
        recorded_threshold=label.force_threshold if label else None,
        recorded_outcome=label.outcome if label else None,
        predicted_at_recorded=predicted_at_recorded,
        thresholds=[float(t) for t in thresholds],
        probabilities=[[float(p) for p in row] for row in probabilities],
        decisions={r: d.threshold for r, d in decisions.items()},
        decision_reasons={r: d.reason for r, d in decisions.items()},
        rule=rule,
        predicted_object_class=predicted_class,
        object_class_scores=object_scores,
        latency_ms=latency_ms,
        robot_threshold=robot_threshold,
        robot_decided=robot_decided,
        trigger_frames=_trigger_frames(episode, decisions),
        source=episode.info.get("source", ""),
    )
    if output is not None:
        output.parent.mkdir(parents=True, exist_ok=True)
        slide = [p for p in episode.phases if p.phase == "slide"]
        decided_at = slide[0].end_ns if slide else episode.time_span_ns[1]
        with EpisodeWriter(output, overwrite=overwrite, compression="none") as writer:
            writer.copy_from(path, exclude_topics=frozenset({contract.REPLAY_DECISION}))
            writer.write(
                contract.REPLAY_DECISION,
                decision_message(replay, config.spec.family, str(checkpoint), model.object_classes),
                capture_ns=decided_at,
            )
        replay.output = str(output)
    return replay


# -- many episodes -----------------------------------------------------------------------------
def find_episodes(data: Iterable[Path]) -> list[tuple[Path, Path]]:
    """(episode file, the folder it was found under) for files and folders given."""
    found: list[tuple[Path, Path]] = []
    for item in data:
        if item.is_dir():
            files = sorted(item.rglob("*.mcap"))
            if not files:
                raise VtlogError("folder holds no .mcap episode files", path=item)
            found.extend((f, item) for f in files)
        elif item.is_file():
            found.append((item, item.parent))
        else:
            raise VtlogError("no such file or folder", path=item)
    return found


@dataclass(frozen=True)
class _Job:
    path: Path
    base: Path
    output: Path | None


_WORKER: dict[str, Any] = {}


ROUNDING_CALIBRATION_EPISODES = 4
"""Episodes (the run's first ones that load) whose inputs calibrate the bf16 weight rounding:
paper-size ViViT, 100 other episodes: 98-99/100 bf16 decisions equal to fp32 with 2, 100/100
with 4 or 8 (vtlog.decision_bench; ~9 s once per worker with 4)."""


def _init_worker(checkpoint: Path, device: str, threads: int, calibrate_on: Sequence[Path] = ()) -> None:
    tune_allocator()
    torch.set_num_threads(threads)
    _WORKER["model"], _WORKER["config"] = load_replay_model(checkpoint, device)
    found = _calibration_episodes(_WORKER["model"], calibrate_on, device)
    _WORKER["calibration"] = [inputs for _, inputs in found]
    _WORKER["calibration_paths"] = [path for path, _ in found]


def _calibration_inputs(
    model: GraspOutcomeModel, candidates: Sequence[Path], device: str
) -> list[tuple[torch.Tensor | None, ...]]:
    """The inputs of the first `ROUNDING_CALIBRATION_EPISODES` candidate episodes that load (bf16
    rounding calibration); none if none loads (then bf16 weights are rounded to the nearest
    value; an episode's own replay reports what is wrong with it)."""
    return [inputs for _, inputs in _calibration_episodes(model, candidates, device)]


def _calibration_episodes(
    model: GraspOutcomeModel, candidates: Sequence[Path], device: str
) -> list[tuple[Path, tuple[torch.Tensor | None, ...]]]:
    found: list[tuple[Path, tuple[torch.Tensor | None, ...]]] = []
    for path in candidates:
        try:
            episode = Episode.open(path)
            check_input_sizes(episode, model)
            inputs = _tensors(episode, model, device)
        except (VtlogError, OSError):
            continue
        names = ("pinch_visual", "pinch_tactile", "slide_visual", "slide_tactile")
        found.append((path, tuple(inputs[name] for name in names)))
        if len(found) == ROUNDING_CALIBRATION_EPISODES:
            break
    return found


def _run_job(job: _Job, options: dict[str, Any]) -> EpisodeReplay | ReplayFailure:
    try:
        return replay_episode(job.path, _WORKER["model"], _WORKER["config"], output=job.output, **options)
    except CheckpointError:
        raise
    except VtlogError as err:
        return ReplayFailure(str(job.path), str(err))


def replay_episodes(
    data: Sequence[Path],
    *,
    model: str,
    checkpoint: str | None = None,
    out_dir: Path | None,
    thresholds: np.ndarray,
    rule: str = "interval",
    margin: float = DEFAULT_MARGIN,
    device: str = "cpu",
    precision: str = "fp32",
    jobs: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> ReplayResult:
    """Replay every episode found under `data`; bad episodes are reported and skipped."""
    if rule not in RULES:
        raise VtlogError(f"unknown rule {rule!r}; use one of {', '.join(RULES)}")
    if precision not in ("fp32", "bf16"):
        raise VtlogError(f"unknown precision {precision!r}; use fp32 or bf16")
    checkpoint_path = resolve_checkpoint(model, checkpoint)
    loaded, _ = load_replay_model(checkpoint_path, device)  # fail fast, before any work, on a bad checkpoint
    jobs_list = [
        _Job(path, base, None if out_dir is None else out_dir / "episodes" / path.relative_to(base))
        for path, base in find_episodes(data)
    ]
    options = {"checkpoint": checkpoint_path, "thresholds": thresholds, "rule": rule, "margin": margin,
               "precision": precision, "overwrite": overwrite}  # fmt: skip
    start = time.perf_counter()
    # The same calibration episodes in every worker, so --jobs does not change bf16 results.
    tried = 2 * ROUNDING_CALIBRATION_EPISODES
    calibrate_on = [job.path for job in jobs_list[:tried]] if precision == "bf16" else []
    results = list(_run_all(jobs_list, options, checkpoint_path, device, jobs, progress, calibrate_on))
    calibrated_on: list[str] = []
    if calibrate_on and loaded.spec.family == "vivit":  # the family whose bf16 rounding is calibrated
        if jobs <= 1:
            calibrated_on = [str(path) for path in _WORKER["calibration_paths"]]
        else:  # the workers picked the same episodes (the first that load): found again, to name them
            calibrated_on = [str(path) for path, _ in _calibration_episodes(loaded, calibrate_on, "cpu")]
    wall = time.perf_counter() - start
    _attach_source_roots([r for r in results if isinstance(r, EpisodeReplay)], data)
    return ReplayResult(
        checkpoint=str(checkpoint_path),
        model=str(load_checkpoint_family(checkpoint_path)),
        rule=rule,
        thresholds=[float(t) for t in thresholds],
        episodes=[r for r in results if isinstance(r, EpisodeReplay)],
        failures=[r for r in results if isinstance(r, ReplayFailure)],
        wall_s=wall,
        precision=precision,
        device=device,
        bf16_calibration=calibrated_on,
    )


def load_checkpoint_family(path: Path) -> str:
    from vtlog.models import read_checkpoint_config

    return read_checkpoint_config(path).spec.family


def _run_all(
    jobs_list: list[_Job],
    options: dict[str, Any],
    checkpoint: Path,
    device: str,
    jobs: int,
    progress: bool,
    calibrate_on: Sequence[Path] = (),
) -> Iterator[EpisodeReplay | ReplayFailure]:
    from tqdm import tqdm

    bar = tqdm(total=len(jobs_list), desc="replay", unit="episode", disable=not progress)
    try:
        if jobs <= 1:
            _init_worker(checkpoint, device, torch.get_num_threads(), calibrate_on)
            for job in jobs_list:
                yield _run_job(job, options)
                bar.update()
            return
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(
            jobs, initializer=_init_worker, initargs=(checkpoint, device, threads, calibrate_on)
        ) as pool:
            for result in pool.map(_run_job, jobs_list, [options] * len(jobs_list)):
                yield result
                bar.update()
    finally:
        bar.close()


def _attach_source_roots(replays: list[EpisodeReplay], data: Sequence[Path]) -> None:
    """Where a conversion manifest lists an episode, remember its dataset root (for truth)."""
    from vtlog.manifest import read_manifest

    roots: dict[str, str] = {}
    for folder in {p if p.is_dir() else p.parent for p in data}:
        for candidate in (folder, *folder.parents):
            try:
                entries = read_manifest(candidate)
            except (VtlogError, OSError):
                continue
            if not entries:
                continue  # no manifest here: look further up
            for entry in entries:
                roots[str((candidate / entry.path).resolve())] = entry.source_root
            break
    for replay in replays:
        replay.source_root = roots.get(str(Path(replay.episode).resolve()), "")


def result_to_json(result: ReplayResult) -> dict[str, Any]:
    """A JSON-able form of a replay run."""
    document = asdict(result)
    for replay, entry in zip(result.episodes, document["episodes"], strict=True):
        entry["outcome_correct"] = replay.outcome_correct
    return document


def dump_json(result: ReplayResult, path: Path) -> None:
    path.write_text(json.dumps(result_to_json(result), indent=2))
