"""`vtlog bench learn`: does the learned decision beat the thresholds a lab would use?

For each seed, on a fixed simulated split: simulate grasps of the seen fruits and of the unseen
one, convert them, train a model (the interval head by default) on three quarters of the seen
grasps, replay every grasp, and score on the held-out seen grasps and on the unseen fruit:

- the learned decisions: the tactile rule (the default: the interval read from the pinch's GelSight
  contact patch, fitted to the training labels), the blend rule (the model blended with the class table
  it reads from the frames), the interval rule reading the model alone, and the paper's rule;
- the baselines learned from the same training labels: one fixed threshold, a per-class table;
- a readout of the simulator's TRUE latent parameters (stiffness, mass, friction, size,
  ripeness, bruise depth, class), trained with the same censored likelihood on the same
  labels: a ceiling for these labels; and the same readout on the part of them the frames
  render (`visible_features`: no bruise depth, no mass beyond what the size says, the ripeness
  only where it shows), the ceiling any model of the frames can reach with these labels;
- the hindsight ceilings (thresholds chosen on the scored grasps themselves).

Success is over every grasp (declining is a grasp not made), so a regression in learning
shows as a number. The conversion step is passed in (vtlog never imports converters).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtlog.demo.plan import SEEN, UNSEEN, seen_and_unseen
from vtlog.episode import find_episode_files
from vtlog.episode.contract import DEFAULT_THRESHOLDS, OUTCOMES
from vtlog.episode.conversion import ConvertSources
from vtlog.models.checkpoint import read_checkpoint_config
from vtlog.policies.feature_readout import FeatureReadout, fit_feature_readout
from vtlog.policies.scoring import GraspChoice, PairedComparison, score_policy, sign_test_p_value
from vtlog.replay.engine import EpisodeReplay, ReplayResult, replay_episodes
from vtlog.replay.report import (
    SafeInterval,
    group_paired_figures,
    group_policy_scores,
    safe_intervals,
    truth_records,
)
from vtlog.replay.rules import DEFAULT_RULE, learned_interval_rule, parse_thresholds
from vtlog.sim import synthesize
from vtlog.sim.camera import RIPE_BLOTCH_ONSET
from vtlog.sim.objects import stiffness_ratio
from vtlog.sim.truth import prune_to_truth
from vtlog.training.train import TrainConfig, train

GROUPS = {"held_out_seen": "held-out grasps of the seen fruits", "unseen": f"grasps of the unseen {UNSEEN}"}
SHOWN = (
    "tactile",
    "blend",
    "interval",
    "paper",
    "fixed",
    "per_class",
    "truth_readout",
    "visible_readout",
    "hindsight_fixed",
    "hindsight_per_class",
)


@dataclass(frozen=True)
class LearnSettings:
    """The fixed split every seed is run on."""

    episodes: int = 48
    unseen_episodes: int = 8
    epochs: int = 24
    preset: str = "tiny"
    lr: float = 3e-3
    head: str = "interval"
    jobs: int = 2
    object_loss: float | None = None  # None: training's default (vtlog.training.train.object_loss_weight)
    threads: int | None = None  # torch threads in training (None: the idle CPUs); 1 reproduces exactly


@dataclass
class SeedRun:
    """One seed's scores: {group: {policy: PolicyScore.to_json()}}, and its seconds."""

    seed: int
    groups: dict[str, dict[str, dict[str, Any]]]
    seconds: float
    outcome_accuracy: float | None
    paired: dict[str, dict[str, Any]] = field(default_factory=dict)
    """{group: `vtlog.replay.report.paired_figures`}: the rule against each baseline, grasp by grasp."""


@dataclass
class LearningBench:
    settings: LearnSettings
    runs: list[SeedRun] = field(default_factory=list)

    def success(self, group: str, policy: str) -> list[float]:
        """Success over all grasps of a policy in a group, one value per seed."""
        return [
            run.groups[group][policy]["success"] for run in self.runs if policy in run.groups.get(group, {})
        ]

    def table(self) -> str:
        """Success over all grasps per seed, and the mean and spread, for each group."""
        lines = []
        for group, title in GROUPS.items():
            if not any(group in run.groups for run in self.runs):
                continue
            grasps = self.runs[0].groups[group]["interval"]["grasps"]
            lines += [
                f"{title} ({grasps} per seed): success over all grasps (coverage of the {DEFAULT_RULE} rule, the default)",
                "",
            ]
            header = (
                f"{'policy':<22}"
                + "".join(f"{'seed ' + str(r.seed):>12}" for r in self.runs)
                + f"{'mean ± sd':>16}"
            )
            lines.append(header)
            for policy in SHOWN:
                values = self.success(group, policy)
                if not values:
                    continue
                cells = "".join(f"{100 * v:>11.1f}%" for v in values)
                spread = f"{100 * float(np.mean(values)):.1f} ± {100 * float(np.std(values)):.1f}%"
                lines.append(f"{policy:<22}{cells}{spread:>16}")
            coverage = [run.groups[group][DEFAULT_RULE]["coverage"] for run in self.runs]
            lines.append(
                f"{'(' + DEFAULT_RULE + ' coverage)':<22}" + "".join(f"{100 * c:>11.1f}%" for c in coverage)
            )
            pooled = self.pooled_paired(group)
            if pooled:
                parts = [
                    f"{baseline} {c.only_first}:{c.only_second} (p = {c.p_value:.3f})"
                    for baseline, c in pooled.items()
                ]
                lines.append(
                    f"{DEFAULT_RULE} grasp by grasp, pooled over the seeds (grasps only it : only the baseline "
                    f"got right; two-sided exact sign test): {', '.join(parts)}"
                )
            lines.append("")
        return "\n".join(lines)

    def pooled_paired(self, group: str) -> dict[str, PairedComparison]:
        """The rule against each baseline on every seed's grasps of `group` together."""
        pooled: dict[str, list[int]] = {}
        for run in self.runs:
            for baseline, c in run.paired.get(group, {}).get("against", {}).items():
                counts = pooled.setdefault(baseline, [0, 0, 0])
                counts[0] += c["grasps"]
                counts[1] += c["only_first"]
                counts[2] += c["only_second"]
        return {
            baseline: PairedComparison(grasps, first, second, sign_test_p_value(first, second))
            for baseline, (grasps, first, second) in pooled.items()
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "settings": self.settings.__dict__,
            "runs": [run.__dict__ for run in self.runs],
        }


def run_learning_bench(
    out_dir: Path, convert: ConvertSources, *, seeds: Sequence[int] = (0,), settings: LearnSettings = LearnSettings(),
    progress: bool = False, echo: Callable[[str], None] = print,
) -> LearningBench:  # fmt: skip
    """Run every seed into `out_dir/seed-<n>` and return the scores."""
    bench = LearningBench(settings)
    for seed in seeds:
        start = time.perf_counter()
        echo(
            f"seed {seed}: simulate, convert, train a {settings.preset} {settings.head}-head ViViT, replay ..."
        )
        replay, held_out = _run_seed(out_dir / f"seed-{seed}", convert, seed, settings, progress)
        groups = seen_and_unseen(replay.episodes, held_out)
        training = [r for r in replay.episodes if r.episode not in held_out and r.object_class != UNSEEN]
        records = truth_records(replay.episodes)  # the seed's truth sidecars, read once
        truth = safe_intervals(records)
        scores = _score_groups(replay, groups, training, records, truth)
        accuracy = [r.outcome_correct for r in groups["held_out_seen"] if r.outcome_correct is not None]
        run = SeedRun(
            seed,
            scores,
            time.perf_counter() - start,
            sum(accuracy) / len(accuracy) if accuracy else None,
            group_paired_figures(replay, groups, truth),
        )
        bench.runs.append(run)
        echo(f"seed {seed}: done in {run.seconds:.0f} s")
    return bench


def _run_seed(
    root: Path, convert: ConvertSources, seed: int, settings: LearnSettings, progress: bool
) -> tuple[ReplayResult, set[str]]:
    sources = root / "sources"
    fruit = synthesize("fruit", sources / "fruit", episodes=settings.episodes, classes=list(SEEN), seed=seed,
                       jobs=settings.jobs, force=True, progress=progress)  # fmt: skip
    unseen = synthesize("fruit", sources / UNSEEN, episodes=settings.unseen_episodes, classes=[UNSEEN],
                        seed=seed + 1, jobs=settings.jobs, force=True, progress=progress)  # fmt: skip
    episodes = root / "episodes"
    convert([fruit.out_dir, unseen.out_dir], episodes, jobs=settings.jobs, progress=progress)
    for folder in (fruit.out_dir, unseen.out_dir):
        prune_to_truth(folder)  # the episodes hold every source byte; a seed's sources were ~1 GB
    trained = train(
        TrainConfig(task="grasp", family="vivit", data_dir=episodes / "fruit", run_dir=root / "training",
                    preset=settings.preset, split="ratio:3:1", epochs=settings.epochs, lr=settings.lr, batch_size=4,
                    seed=seed, cache_dir=root / ".frame-cache", progress=progress, register=False, force=True,
                    head=settings.head, object_loss=settings.object_loss, threads=settings.threads),
        echo=lambda _line: None,
    )  # fmt: skip
    checkpoint = trained.splits[0].last
    held_out = {
        str(episodes / "fruit" / name)
        for name in read_checkpoint_config(checkpoint).training["test_episodes"]
    }
    found = [f.path for f in find_episode_files([episodes / "fruit", episodes / UNSEEN])]
    replay = replay_episodes(found, model=str(checkpoint), out_dir=None, thresholds=parse_thresholds(DEFAULT_THRESHOLDS),
                             jobs=1, progress=progress)  # fmt: skip
    return replay, held_out


def _score_groups(
    replay: ReplayResult,
    groups: dict[str, list[EpisodeReplay]],
    training: list[EpisodeReplay],
    records: dict[str, dict[str, Any]],
    truth: dict[str, SafeInterval],
) -> dict[str, dict[str, dict[str, Any]]]:
    """Every policy of the replay report per group, plus the truth readout and the frames-visible
    readout fitted on `training` (`records`: the episodes' truth records; `truth`: their safe
    intervals)."""
    readouts = {
        "truth_readout": _fit_truth_readout(training, records, truth_features, TRUTH_FEATURES),
        "visible_readout": _fit_truth_readout(training, records, visible_features, VISIBLE_FEATURES),
    }
    candidates = np.asarray(replay.thresholds)
    scored = group_policy_scores(replay, groups, truth)
    for name, scores in scored.items():
        for policy, readout in readouts.items():
            choices = [
                GraspChoice(
                    readout.choose(records[r.episode], candidates),
                    truth[r.episode].low,
                    truth[r.episode].high,
                )
                for r in groups[name]
                if r.episode in truth
            ]
            scores[policy] = score_policy(choices, replay.thresholds).to_json()
    return scored


def truth_features(record: dict[str, Any]) -> list[float]:
    """The latent parameters of a simulated instance a perfect perception would see: class
    one-hot (seen fruits; zeros for another), log stiffness, log mass, friction, log size,
    ripeness, log bruise depth."""
    instance = record["instance"]
    one_hot = [1.0 if record["class"] == name else 0.0 for name in SEEN]
    damage = instance.get("damage_mm") or 10.0
    return [
        *one_hot,
        math.log(instance["stiffness_mpa"]),
        math.log(instance["mass_kg"]),
        instance["friction"],
        math.log(float(np.mean(instance["size_mm"]))),
        instance["ripeness"],
        math.log(damage),
    ]


TRUTH_FEATURES = (*(f"is_{name}" for name in SEEN), "log_stiffness", "log_mass", "friction", "log_size",
                  "ripeness", "log_bruise_depth")  # fmt: skip


def visible_features(record: dict[str, Any]) -> list[float]:
    """The part of an instance's parameters that its frames render, as a perfect reading of the
    frames would give it: class one-hot, the log stiffness ratio (the gel's share of the pinch's
    closure), log friction (the slide's shear per unit of force), the log curvature at the
    contact (the GelSight patch), log size (the camera), and the ripeness above the onset of the
    blotches it shows (`vtlog.sim.camera.RIPE_BLOTCH_ONSET`; below it a riper fruit looks the
    same). What no frame shows is left out: the bruise depth, the mass's spread at a given size,
    the ripeness below the onset. Its readout is the ceiling a model of the frames can reach."""
    instance = record["instance"]
    one_hot = [1.0 if record["class"] == name else 0.0 for name in SEEN]
    ratio = instance.get("stiffness_ratio") or stiffness_ratio(
        instance["stiffness_mpa"], instance["curvature_mm"]
    )
    return [
        *one_hot,
        math.log(ratio),
        math.log(instance["friction"]),
        math.log(instance["curvature_mm"]),
        math.log(float(np.mean(instance["size_mm"]))),
        max(instance["ripeness"] - RIPE_BLOTCH_ONSET, 0.0),
    ]


VISIBLE_FEATURES = (*(f"is_{name}" for name in SEEN), "log_stiffness_ratio", "log_friction", "log_curvature",
                    "log_size", "ripeness_shown")  # fmt: skip


@dataclass
class TruthReadout:
    """The interval readout on an instance's true parameters (`features` of its truth record),
    trained on training labels."""

    readout: FeatureReadout
    features: Callable[[dict[str, Any]], list[float]]

    def choose(self, record: dict[str, Any], candidates: np.ndarray) -> float | None:
        """The interval rule on the readout's interval for one instance's true parameters."""
        features = self.features(record)
        lower, upper, _ = self.readout.interval(features)

        def safe_at(threshold: float) -> float:
            return float(self.readout.safe_probability(features, np.array([threshold]))[0])

        return learned_interval_rule(candidates, lower, upper, safe_at).threshold


def _fit_truth_readout(
    training: list[EpisodeReplay], records: dict[str, dict[str, Any]],
    features: Callable[[dict[str, Any]], list[float]], names: Sequence[str],
) -> TruthReadout:  # fmt: skip
    labelled = [
        r
        for r in training
        if r.episode in records and r.recorded_outcome in OUTCOMES and r.recorded_threshold
    ]
    return TruthReadout(
        fit_feature_readout(
            [features(records[r.episode]) for r in labelled],
            [float(r.recorded_threshold or 0.0) for r in labelled],
            [OUTCOMES.index(str(r.recorded_outcome)) for r in labelled],
            names,
        ),
        features,
    )
