"""Replaying recorded episodes through a trained grasp model, as the robot would have online.

Per episode: the four sequences are embedded once, every candidate threshold is scored in
one batched call of the prediction head, a decision rule picks the force threshold (or
none), the object class is predicted, and a copy of the episode is written with the
decision on `/replay/decision`. The input file is never modified.

Each process holds one `Replayer`: the checkpoint loaded once, its config, and the inference
model built once (with bf16, its weights rounded on the run's calibration episodes, which the
parent chooses and hands to every worker as a value, so `--jobs` changes no result).
"""

from __future__ import annotations

import os
import time
from collections.abc import Collection, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from vtlog.atomic import remove_stale_outputs
from vtlog.episode import (
    Episode,
    EpisodeFile,
    EpisodeWriter,
    contract,
    find_episode_files,
    messages,
    read_manifest,
)
from vtlog.episode.writer import Compression
from vtlog.errors import VtlogError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.inputs.model_inputs import GraspInputs, inputs_for_model
from vtlog.models import FAMILIES, GraspOutcomeModel
from vtlog.models.checkpoint import CheckpointConfig, load_grasp_model, readable_checkpoint
from vtlog.models.errors import CheckpointError
from vtlog.models.inference import InferenceModel, inference_model, rounding_is_calibrated
from vtlog.models.precision import PRECISION_REQUESTS, Precision, choose_precision
from vtlog.policies.baselines import Baselines
from vtlog.policies.feature_readout import OUTSIDE_RANGE, FeatureReadout
from vtlog.policies.tactile import tactile_features
from vtlog.replay.errors import ReplayError
from vtlog.replay.rules import (
    DEFAULT_MARGIN,
    DEFAULT_RULE,
    FRAME_RULES,
    LEARNED_MARGIN,
    RULE_REQUESTS,
    SAFE,
    Decision,
    blended_rule,
    decide,
    learned_interval_rule,
    most_confident_safe,
    resolve_rule,
    safe_mask,
    tactile_rule,
    trigger_frame,
)
from vtlog.runtime import decision_threads, die_with_parent, torch_threads, tune_allocator

ROUNDING_CALIBRATION_EPISODES = 4
"""Episodes (the run's first that load) whose inputs calibrate the bf16 weight rounding
(docs/performance.md: 4 give bf16 decisions equal to fp32 on 100/100 benchmark episodes)."""
CALIBRATION_CANDIDATES = 2 * ROUNDING_CALIBRATION_EPISODES  # episodes tried to find them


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
    predicted_interval: list[float] | None = None
    """The interval head's slip limit, damage limit and sharpness (None: the paper's head)."""
    tactile_features: list[float] | None = None
    """The tactile readout's features of this episode (vtlog.policies.tactile; None: not recorded)."""
    tactile_safe: list[float] | None = None
    """The tactile readout's p(safe) at each candidate (None: no readout or no features)."""
    tactile_at_recorded: str | None = None
    """The outcome the tactile readout predicts at the recorded threshold (None: no readout, no
    feature or no label)."""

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
    precision_requested: str = ""
    """What --precision asked for (`auto` resolves by the hardware)."""
    precision_reason: str = ""
    """Why `precision` was used (vtlog.models.precision.choose_precision)."""
    head: str = "paper"
    """The checkpoint's grasp-outcome head."""
    baselines: dict[str, Any] | None = None
    """The fixed-threshold baselines learned from the checkpoint's training labels
    (vtlog.policies.baselines; None for a checkpoint trained before they were recorded)."""
    object_classes: list[str] = field(default_factory=list)
    """The object head's classes, in the order of every episode's `object_class_scores`."""


@dataclass(frozen=True)
class ReplaySettings:
    """How every episode of a run is replayed."""

    thresholds: np.ndarray
    rule: str = DEFAULT_RULE
    margin: float | None = None  # None: each rule's default (DEFAULT_MARGIN, LEARNED_MARGIN)
    precision: Precision = "fp32"
    overwrite: bool = False


# -- finding the model -------------------------------------------------------------------------
def resolve_checkpoint(model: str, checkpoint: str | None = None) -> Path:
    """A checkpoint path from `--checkpoint`, a path given as `--model`, or the most recent
    grasp checkpoint of a model family vtlog trained."""
    if checkpoint:
        return readable_checkpoint(checkpoint)
    candidate = Path(model)
    if model not in FAMILIES:
        if candidate.exists():
            return readable_checkpoint(candidate)
        raise CheckpointError(
            f"--model {model!r} is neither a model family ({', '.join(FAMILIES)}) nor an existing checkpoint path"
        )
    from vtlog.training.registry import latest_checkpoint

    found = latest_checkpoint(model, task="grasp")
    if found is None:
        raise CheckpointError(
            f"no trained {model} grasp checkpoint found; train one with "
            f"`vtlog train --task grasp --model {model} --data EPISODES -o RUN` "
            "or pass one with --checkpoint PATH"
        )
    return found


def calibration_inputs(
    spec_model: GraspOutcomeModel, candidates: Sequence[Path]
) -> list[tuple[Path, GraspInputs]]:
    """The first `ROUNDING_CALIBRATION_EPISODES` candidate episodes that load, with their inputs
    (bf16 rounding calibration); an episode that does not load is passed over (its own replay
    reports what is wrong with it)."""
    found: list[tuple[Path, GraspInputs]] = []
    for path in candidates:
        try:
            found.append((path, inputs_for_model(Episode.open(path), spec_model.spec)))
        except (VtlogError, OSError):
            continue
        if len(found) == ROUNDING_CALIBRATION_EPISODES:
            break
    return found


# -- one episode -------------------------------------------------------------------------------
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


class Replayer:
    """One process's replay: the checkpoint loaded once, the inference model built once."""

    def __init__(
        self,
        checkpoint: Path,
        settings: ReplaySettings,
        *,
        device: str = "cpu",
        calibration: Sequence[GraspInputs] = (),
        loaded: tuple[GraspOutcomeModel, CheckpointConfig] | None = None,
    ) -> None:
        """`calibration`: the inputs bf16 weights are rounded on (ignored in fp32); `loaded`: the
        checkpoint's model and config where the caller has loaded them already."""
        self.checkpoint = checkpoint
        self.settings = settings
        self.device = device
        self.model, self.config = loaded or load_grasp_model(checkpoint, device)
        learned = self.config.training.get("baselines")
        self.baselines = Baselines.from_json(learned) if learned else None
        """The checkpoint's fixed threshold and per-class table (None: trained before they were kept)."""
        readout = self.config.training.get("tactile_readout")
        self.tactile_readout = FeatureReadout.from_json(readout) if readout else None
        """The checkpoint's tactile readout (None: trained before it was kept, or too few labels)."""
        self.fast: InferenceModel = inference_model(
            self.model, settings.precision, [inputs.embed_arguments(device) for inputs in calibration]
        )

    @property
    def learned_margin(self) -> float:
        """The margin of the rules that read a likelihood-trained p(safe) (interval head, blend,
        tactile): `--margin`, else `LEARNED_MARGIN`."""
        return LEARNED_MARGIN if self.settings.margin is None else self.settings.margin

    @property
    def family(self) -> str:
        return self.config.spec.family

    def sweep(self, inputs: GraspInputs) -> tuple[np.ndarray, torch.Tensor, float]:
        """Embed once, score every candidate in one head call: (K, 3) probabilities, fused, ms."""
        candidates = torch.tensor(self.settings.thresholds, dtype=torch.float32, device=self.device)
        arguments = inputs.embed_arguments(self.device)
        start = time.perf_counter()
        with torch.inference_mode():
            fused = self.fast.embed(*arguments)
            logits = self.fast.score_thresholds(fused, candidates)
        probabilities = torch.softmax(logits.float()[0], dim=-1).cpu().numpy()
        if self.device == "cuda":
            torch.cuda.synchronize()
        return probabilities, fused, (time.perf_counter() - start) * 1000.0

    def _rescore(self, fused: torch.Tensor, threshold: float) -> np.ndarray:
        with torch.inference_mode():
            logits = self.model.score_thresholds(
                fused.float(), torch.tensor([threshold], device=fused.device)
            )
        return torch.softmax(logits[0], dim=-1).cpu().numpy()

    def predicted_interval(self, fused: torch.Tensor) -> list[float] | None:
        """The interval head's (slip limit, damage limit, sharpness); None for the paper's head."""
        with torch.inference_mode():
            limits = self.model.safe_interval(fused.float())
        return None if limits is None else [float(v) for v in limits[0]]

    def decide_all_rules(
        self, fused: torch.Tensor, probabilities: np.ndarray, interval_limits: list[float] | None = None,
        class_scores: Sequence[float] = (),
    ) -> dict[str, Decision]:  # fmt: skip
        """Every rule's decision. With the interval head the interval rule reads the predicted
        interval; otherwise its centre is re-scored so it is never unsafe. The blend rule reads
        the object head's `class_scores` (in `self.model.object_classes` order)."""
        thresholds, asked = self.settings.thresholds, self.settings.margin
        margin = DEFAULT_MARGIN if asked is None else asked
        decisions: dict[str, Decision] = {
            rule: decide(rule, thresholds, probabilities, margin) for rule in FRAME_RULES
        }
        if interval_limits is not None:
            decisions["interval"] = learned_interval_rule(
                thresholds, interval_limits[0], interval_limits[1],
                lambda t: float(self._rescore(fused, t)[0, SAFE]), self.learned_margin,
            )  # fmt: skip
        else:
            interval = decisions["interval"]
            if interval.threshold is not None and not safe_mask(self._rescore(fused, interval.threshold))[0]:
                decisions["interval"] = most_confident_safe(thresholds, probabilities, interval)
        decisions["blend"] = self._blend(probabilities, class_scores, decisions["interval"])
        return decisions

    def _blend(
        self, probabilities: np.ndarray, class_scores: Sequence[float], interval: Decision
    ) -> Decision:
        if self.baselines is None or not class_scores:
            return Decision(
                interval.threshold, "blend",
                "no object head or per-class table in this checkpoint: the interval rule's choice, "
                + interval.reason,
            )  # fmt: skip
        scores = dict(zip(self.model.object_classes, class_scores, strict=True))
        thresholds = np.asarray(self.settings.thresholds, dtype=np.float64)
        named = max(scores, key=lambda name: scores[name])
        return blended_rule(
            thresholds, probabilities[:, SAFE], self.baselines.safe_probability_given(scores, thresholds),
            self.learned_margin,
            f"read as {named} {scores[named]:.2f}",
        )  # fmt: skip

    def _tactile(self, features: list[float] | None, blend: Decision) -> tuple[Decision, np.ndarray | None]:
        """The tactile rule's decision and the readout's p(safe); the blend rule's choice where
        the checkpoint has no readout, the episode no feature, or the feature lies outside what
        the readout was fitted on."""
        missing = (
            "no tactile readout in this checkpoint" if self.tactile_readout is None
            else "no GelSight frames in a pinch phase in this episode" if features is None else ""
        )  # fmt: skip
        if self.tactile_readout is None or features is None:
            return Decision(
                blend.threshold, "tactile", f"{missing}: the blend rule's choice, {blend.reason}"
            ), None
        thresholds = np.asarray(self.settings.thresholds, dtype=np.float64)
        safe = self.tactile_readout.safe_probability(features, thresholds)
        outside = self.tactile_readout.outside_range(features)
        if outside:  # an extrapolation is no decision a robot should act on
            return Decision(
                blend.threshold,
                "tactile",
                f"{OUTSIDE_RANGE} ({outside}): the blend rule's choice, {blend.reason}",
            ), safe
        note = ", ".join(
            f"{name.replace('_', ' ')} {value:.4g}"
            for name, value in zip(self.tactile_readout.feature_names, features, strict=True)
        )
        return tactile_rule(thresholds, safe, self.learned_margin, note), safe

    def _object_class(self, fused: torch.Tensor) -> tuple[str | None, list[float]]:
        if self.model.object_head is None:
            return None, []
        with torch.inference_mode():
            scores = torch.softmax(self.model.classify_object(fused.float())[0], dim=-1).cpu().numpy()
        return self.model.object_classes[int(np.argmax(scores))], [float(s) for s in scores]

    def replay(self, path: Path, output: Path | None) -> EpisodeReplay:
        """Replay one episode; write its copy with `/replay/decision` to `output` if given."""
        episode = Episode.open(path)
        inputs = inputs_for_model(episode, self.config.spec)
        probabilities, fused, latency_ms = self.sweep(inputs)
        interval_limits = self.predicted_interval(fused)
        predicted_class, object_scores = self._object_class(fused)
        decisions = self.decide_all_rules(fused, probabilities, interval_limits, object_scores)
        features = tactile_features(episode)
        decisions["tactile"], tactile_safe = self._tactile(features, decisions["blend"])
        label = episode.grasp_label
        predicted_at_recorded = tactile_at_recorded = None
        if label is not None and label.force_threshold > 0:
            recorded = self._rescore(fused, label.force_threshold)
            predicted_at_recorded = contract.OUTCOMES[int(np.argmax(recorded))]
            if self.tactile_readout is not None and features is not None:
                at = self.tactile_readout.probabilities(features, np.array([label.force_threshold]))[0]
                tactile_at_recorded = contract.OUTCOMES[int(np.argmax(at))]
        robot_threshold, robot_decided = _robot_decision(episode)
        replay = EpisodeReplay(
            episode=str(path),
            episode_id=episode.episode_id,
            output=None,
            object_class=episode.object_class,
            recorded_threshold=label.force_threshold if label else None,
            recorded_outcome=label.outcome if label else None,
            predicted_at_recorded=predicted_at_recorded,
            thresholds=[float(t) for t in self.settings.thresholds],
            probabilities=[[float(p) for p in row] for row in probabilities],
            decisions={r: d.threshold for r, d in decisions.items()},
            decision_reasons={r: d.reason for r, d in decisions.items()},
            rule=self.settings.rule,
            predicted_object_class=predicted_class,
            object_class_scores=object_scores,
            latency_ms=latency_ms,
            robot_threshold=robot_threshold,
            robot_decided=robot_decided,
            trigger_frames=_trigger_frames(episode, decisions),
            source=episode.info.get("source", ""),
            predicted_interval=interval_limits,
            tactile_features=features,
            tactile_safe=None if tactile_safe is None else [float(p) for p in tactile_safe],
            tactile_at_recorded=tactile_at_recorded,
        )
        if output is not None:
            self._write_copy(episode, replay, output)
        return replay

    def _is_own_copy(self, output: Path) -> bool:
        """Whether `output` is a copy this replay (same checkpoint and rule) wrote before: a rerun
        after an interruption replaces it without --force."""
        try:
            decisions = Episode.open(output).decisions()
        except VtlogError:
            return False
        return any(d.checkpoint == str(self.checkpoint) and d.rule == self.settings.rule for d in decisions)

    def _write_copy(self, episode: Episode, replay: EpisodeReplay, output: Path) -> None:
        output.parent.mkdir(parents=True, exist_ok=True)
        slide = [p for p in episode.phases if p.phase == "slide"]
        decided_at = slide[0].end_ns if slide else episode.time_span_ns[1]
        overwrite = self.settings.overwrite or (output.exists() and self._is_own_copy(output))
        # Compressed as the source was: a ROS bag's raw images stay zstd (3x smaller), PNGs stay plain.
        source = episode.chunk_compression
        compression: Compression = "zstd" if source == "zstd" else "lz4" if source == "lz4" else "none"
        with EpisodeWriter(output, overwrite=overwrite, compression=compression) as writer:
            writer.copy_from(episode.path, exclude_topics=frozenset({contract.REPLAY_DECISION}))
            writer.write(
                contract.REPLAY_DECISION,
                decision_message(replay, self.family, str(self.checkpoint), self.model.object_classes),
                capture_ns=decided_at,
            )
        replay.output = str(output)

    def replay_or_failure(self, job: ReplayJob) -> EpisodeReplay | ReplayFailure:
        """`replay`, with an episode's own problems reported as its failure (a checkpoint that
        does not fit the data stops the run)."""
        try:
            return self.replay(job.path, job.output)
        except CheckpointError:
            raise
        except VtlogError as err:
            # the failure names its episode already: its reason need not repeat the path
            reason = err.reason if err.path == str(job.path) and err.line is None else str(err)
            return ReplayFailure(str(job.path), reason)


# -- many episodes -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ReplayJob:
    """One episode to replay and where its annotated copy goes (None: no copy)."""

    path: Path
    output: Path | None


_WORKER_REPLAYER: list[Replayer] = []  # the pool worker's own Replayer, set by its initializer


def make_worker_replayer(
    checkpoint: Path,
    settings: ReplaySettings,
    device: str,
    threads: int,
    calibration: Sequence[GraspInputs],
) -> Replayer:
    """A worker's own Replayer (a pool process's or a Ray actor's): the model loaded once, on
    `threads` threads."""
    tune_allocator()
    torch.set_num_threads(threads)
    return Replayer(checkpoint, settings, device=device, calibration=calibration)


def _init_worker(
    checkpoint: Path,
    settings: ReplaySettings,
    device: str,
    threads: int,
    calibration: Sequence[GraspInputs],
    parent: int,
) -> None:
    die_with_parent(parent)
    _WORKER_REPLAYER[:] = [make_worker_replayer(checkpoint, settings, device, threads, calibration)]


def _run_job(job: ReplayJob) -> EpisodeReplay | ReplayFailure:
    return _WORKER_REPLAYER[0].replay_or_failure(job)


def replay_jobs(found: Sequence[EpisodeFile], out_dir: Path | None) -> list[ReplayJob]:
    """A job per episode file; copies go to `out_dir/episodes/<path below the folder given>`."""
    return [ReplayJob(f.path, None if out_dir is None else out_dir / "episodes" / f.relative) for f in found]


def replay_episodes(
    data: Sequence[Path],
    *,
    model: str,
    checkpoint: str | None = None,
    out_dir: Path | None,
    thresholds: np.ndarray,
    rule: str = DEFAULT_RULE,
    margin: float | None = None,
    device: str = "cpu",
    precision: str = "auto",
    jobs: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    executor: ExecutorChoice = LOCAL,
    copies: Collection[Path] | None = None,
) -> ReplayResult:
    """Replay every episode found under `data`; bad episodes are reported and skipped.
    `copies`: only these episode files get an annotated copy under `out_dir` (None: every one).
    `precision`: auto (bf16 where the device computes it natively, else fp32), fp32 or bf16. With
    `executor` ray, `jobs` Ray actors (None: one per CPU of the cluster; locally None is one
    process) each load the model once and replay their share; the results are the same as a local run's."""
    if rule not in RULE_REQUESTS:
        raise ReplayError(f"unknown rule {rule!r}; use one of {', '.join(RULE_REQUESTS)}")
    if precision not in PRECISION_REQUESTS:
        raise ReplayError(f"unknown precision {precision!r}; use one of {', '.join(PRECISION_REQUESTS)}")
    choice = choose_precision(precision, device)
    executor.check_available()
    checkpoint_path = resolve_checkpoint(model, checkpoint)
    loaded = load_grasp_model(checkpoint_path, device)  # fail fast, before any work, on a bad checkpoint
    rule = resolve_rule(rule, loaded[1].spec.head)
    settings = ReplaySettings(thresholds, rule, margin, choice.precision, overwrite)
    work = replay_jobs(find_episode_files(data), out_dir)
    if copies is not None:
        wanted = {Path(path).resolve() for path in copies}
        work = [job if job.path.resolve() in wanted else ReplayJob(job.path, None) for job in work]
    if out_dir is not None:
        remove_stale_outputs(out_dir)  # what a killed replay into this folder left
    start = time.perf_counter()
    calibration: list[tuple[Path, GraspInputs]] = []
    if choice.precision == "bf16":
        # The same calibration episodes in every worker, so --jobs does not change bf16 results.
        calibration = calibration_inputs(loaded[0], [job.path for job in work[:CALIBRATION_CANDIDATES]])
    results = list(
        _run_all(work, checkpoint_path, settings, device, jobs, progress, calibration, loaded, executor)
    )
    calibrated = rounding_is_calibrated(loaded[1].spec.family, settings.precision, bool(calibration))
    wall = time.perf_counter() - start
    replays = [r for r in results if isinstance(r, EpisodeReplay)]
    _attach_source_roots(replays, data)
    return ReplayResult(
        checkpoint=str(checkpoint_path),
        model=loaded[1].spec.family,
        rule=rule,
        thresholds=[float(t) for t in thresholds],
        episodes=replays,
        failures=[r for r in results if isinstance(r, ReplayFailure)],
        wall_s=wall,
        precision=choice.precision,
        device=device,
        bf16_calibration=[str(path) for path, _ in calibration] if calibrated else [],
        precision_requested=choice.requested,
        precision_reason=choice.reason,
        head=loaded[1].spec.head,
        baselines=loaded[1].training.get("baselines"),
        object_classes=list(loaded[0].object_classes),
    )


def _run_all(
    work: list[ReplayJob],
    checkpoint: Path,
    settings: ReplaySettings,
    device: str,
    jobs: int | None,
    progress: bool,
    calibration: Sequence[tuple[Path, GraspInputs]],
    loaded: tuple[GraspOutcomeModel, CheckpointConfig],
    executor: ExecutorChoice = LOCAL,
) -> Iterator[EpisodeReplay | ReplayFailure]:
    calibration_inputs_only = [inputs for _, inputs in calibration]
    bar = tqdm(total=len(work), desc="replay", unit="episode", disable=not progress)
    try:
        if executor.is_ray:
            for result in _run_on_ray(
                work, checkpoint, settings, device, jobs, calibration_inputs_only, executor
            ):
                yield result
                bar.update()
            return
        if jobs is None or jobs <= 1:
            tune_allocator()
            replayer = Replayer(
                checkpoint, settings, device=device, calibration=calibration_inputs_only, loaded=loaded
            )
            # No more threads than idle CPUs: on a busy robot computer fewer threads decide sooner.
            with torch_threads(decision_threads()):
                for job in work:
                    yield replayer.replay_or_failure(job)
                    bar.update()
            return
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ProcessPoolExecutor(
            jobs,
            initializer=_init_worker,
            initargs=(checkpoint, settings, device, threads, calibration_inputs_only, os.getpid()),
        ) as pool:
            for result in pool.map(_run_job, work):
                yield result
                bar.update()
    finally:
        bar.close()


def _run_on_ray(
    work: list[ReplayJob],
    checkpoint: Path,
    settings: ReplaySettings,
    device: str,
    jobs: int | None,
    calibration: Sequence[GraspInputs],
    executor: ExecutorChoice,
) -> Iterator[EpisodeReplay | ReplayFailure]:
    """The local workers' Replayer as Ray actors, one model load per actor, results in job order."""
    from vtlog.executors import ray_actor_map, ray_session
    from vtlog.executors.ray_backend import cluster_cpus

    with ray_session(executor.ray_address):
        cpus = cluster_cpus()
        actors = max(1, jobs) if jobs is not None else cpus
        threads = max(1, cpus // actors)
        yield from ray_actor_map(
            make_worker_replayer, (checkpoint, settings, device, threads, calibration), "replay_or_failure", work,
            actors=actors, cpus_per_actor=threads,
        )  # fmt: skip


def _attach_source_roots(replays: list[EpisodeReplay], data: Sequence[Path]) -> None:
    """Where a conversion manifest lists an episode, remember its dataset root (for truth)."""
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
