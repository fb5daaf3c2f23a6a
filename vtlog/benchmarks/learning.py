"""`vtlog bench learn`: does the learned decision beat the thresholds a lab would use?

For each seed, on a fixed simulated split: simulate grasps of the seen fruits and of the unseen
one, convert them, train a model (the concept head by default) on three quarters of the seen
grasps (`--split held-out`; `--split leave-one-out` trains on every seen grasp, the paper's
leave-one-fruit-out), replay every grasp, and score on the held-out seen grasps and on the unseen
fruit:

- the learned decisions: the interval rule (the network's own: for the concept head, the
  interval it reads from its contact head's touch and its object head's class; the default
  decision for such a model), the tactile rule (the interval read from one hand-made number, the
  pinch's GelSight contact patch, fitted to the training labels: the default before), the blend
  rule (the model blended with the class table it reads from the frames) and the paper's rule;
- the baselines learned from the same training labels: one fixed threshold, a per-class table;
- a readout of the simulator's TRUE latent parameters (stiffness, mass, friction, size,
  ripeness, bruise depth, class), trained with the same censored likelihood on the same
  labels: a ceiling for these labels; and the same readout on the part of them the frames
  render (`visible_features`: no bruise depth, no mass beyond what the size says, the ripeness
  only where it shows), the ceiling any model of the frames can reach with these labels;
- the hindsight ceilings (thresholds chosen on the scored grasps themselves).

Success is over every grasp (declining is a grasp not made), so a regression in learning
shows as a number. Outcome accuracy (the outcome predicted at the recorded threshold against the
recorded one) is given for the network and the readouts too, the paper's figure. The decision that
replay makes by default is set grasp by grasp against the tactile rule and both baselines, pooled
over the seeds with the exact sign test. The conversion step is passed in (vtlog never imports
converters).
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
from vtlog.training.datasets import list_episodes, task_records
from vtlog.training.splits import make_splits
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


SPLITS = {"held-out": "ratio:3:1", "leave-one-out": f"holdout:{UNSEEN}"}
"""`--split`: three quarters of the seen grasps train and a quarter is scored (and the unseen fruit),
or every seen grasp trains (an eighth of them the inner validation) and the unseen fruit is scored."""


@dataclass(frozen=True)
class LearnSettings:
    """The fixed split every seed is run on."""

    episodes: int = 48
    unseen_episodes: int = 8
    epochs: int = 40
    preset: str = "tiny"
    lr: float = 1e-3
    head: str = "concept"
    jobs: int = 2
    object_loss: float | None = None  # None: training's default (vtlog.training.train.object_loss_weight)
    threads: int | None = None  # torch threads in training (None: the idle CPUs); 1 reproduces exactly
    batch_size: int = 8
    family: str = "vivit"
    split: str = "held-out"

    @property
    def checkpoint(self) -> str:
        """Which checkpoint is replayed: `best` where training stops early on its inner validation
        (the concept recipe), else `last` (a few validation grasps would choose `best` by noise)."""
        return "best" if self.head == "concept" else "last"


@dataclass
class SeedRun:
    """One seed's scores: {group: {policy: PolicyScore.to_json()}}, and its seconds."""

    seed: int
    groups: dict[str, dict[str, dict[str, Any]]]
    seconds: float
    outcome_accuracy: float | None
    paired: dict[str, dict[str, Any]] = field(default_factory=dict)
    """{group: `vtlog.replay.report.paired_figures`}: the rule against each baseline, grasp by grasp."""
    rule: str = ""
    """The rule replay decided with by default (`auto` resolved for this seed's checkpoint)."""
    outcome_accuracies: dict[str, dict[str, float]] = field(default_factory=dict)
    """{group: {"network" | "tactile_readout" | "truth_readout" | "visible_readout": accuracy}}."""
    epochs_run: int = 0


@dataclass
class LearningBench:
    settings: LearnSettings
    runs: list[SeedRun] = field(default_factory=list)

    def success(self, group: str, policy: str) -> list[float]:
        """Success over all grasps of a policy in a group, one value per seed."""
        return [
            run.groups[group][policy]["success"] for run in self.runs if policy in run.groups.get(group, {})
        ]

    @property
    def rule(self) -> str:
        """The rule replay decided with (the same on every seed of one bench)."""
        return self.runs[0].rule if self.runs and self.runs[0].rule else DEFAULT_RULE

    def table(self) -> str:
        """Success over all grasps per seed, and the mean and spread, for each group."""
        lines = []
        rule = self.rule
        for group, title in GROUPS.items():
            if not any(group in run.groups for run in self.runs):
                continue
            grasps = self.runs[0].groups[group]["interval"]["grasps"]
            lines += [
                f"{title} ({grasps} per seed): success over all grasps (coverage of the {rule} rule, replay's "
                "default for this model)",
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
            coverage = [run.groups[group][rule]["coverage"] for run in self.runs]
            lines.append(f"{'(' + rule + ' coverage)':<22}" + "".join(f"{100 * c:>11.1f}%" for c in coverage))
            for name in OUTCOME_SOURCES:
                found = [run.outcome_accuracies.get(group, {}).get(name) for run in self.runs]
                accuracies = [v for v in found if v is not None]
                if accuracies and len(accuracies) == len(found):
                    cells = "".join(f"{100 * v:>11.1f}%" for v in accuracies)
                    lines.append(
                        f"{'outcome acc. ' + name:<22}{cells}{100 * float(np.mean(accuracies)):>15.1f}%"
                    )
            pooled = self.pooled_paired(group)
            if pooled:
                parts = [
                    f"{baseline} {c.only_first}:{c.only_second} (p = {c.p_value:.3g})"
                    for baseline, c in pooled.items()
                ]
                lines.append(
                    f"{rule} grasp by grasp, pooled over the seeds (grasps only it : only the baseline "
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
        replay, held_out, trained_on, epochs_run = _run_seed(
            out_dir / f"seed-{seed}", convert, seed, settings, progress
        )
        groups = {name: part for name, part in seen_and_unseen(replay.episodes, held_out).items() if part}
        training = [r for r in replay.episodes if r.episode in trained_on]
        records = truth_records(replay.episodes)  # the seed's truth sidecars, read once
        truth = safe_intervals(records)
        scores, accuracies = _score_groups(replay, groups, training, records, truth)
        accuracy = [
            r.outcome_correct for r in groups.get("held_out_seen", []) if r.outcome_correct is not None
        ]
        run = SeedRun(
            seed,
            scores,
            time.perf_counter() - start,
            sum(accuracy) / len(accuracy) if accuracy else None,
            group_paired_figures(replay, groups, truth),
            replay.rule,
            accuracies,
            epochs_run,
        )
        bench.runs.append(run)
        echo(f"seed {seed}: done in {run.seconds:.0f} s")
    return bench


def _run_seed(
    root: Path, convert: ConvertSources, seed: int, settings: LearnSettings, progress: bool
) -> tuple[ReplayResult, set[str], set[str], int]:
    """Simulate, convert, train and replay one seed: (the replay, the held-out seen grasps' paths,
    the training grasps' paths, the epochs trained)."""
    if settings.split not in SPLITS:
        raise ValueError(f"unknown bench split {settings.split!r}; use {' or '.join(SPLITS)}")
    sources = root / "sources"
    fruit = synthesize("fruit", sources / "fruit", episodes=settings.episodes, classes=list(SEEN), seed=seed,
                       jobs=settings.jobs, force=True, progress=progress)  # fmt: skip
    unseen = synthesize("fruit", sources / UNSEEN, episodes=settings.unseen_episodes, classes=[UNSEEN],
                        seed=seed + 1, jobs=settings.jobs, force=True, progress=progress)  # fmt: skip
    episodes = root / "episodes"
    convert([fruit.out_dir, unseen.out_dir], episodes, jobs=settings.jobs, progress=progress)
    for folder in (fruit.out_dir, unseen.out_dir):
        prune_to_truth(folder)  # the episodes hold every source byte; a seed's sources were ~1 GB
    leave_one_out = settings.split == "leave-one-out"
    # Leave-one-out trains on the folder of both fruits' episodes, its split holding the unseen one out.
    data_dir = episodes if leave_one_out else episodes / "fruit"
    trained = train(
        TrainConfig(task="grasp", family=settings.family, data_dir=data_dir, run_dir=root / "training",
                    preset=settings.preset, split=SPLITS[settings.split], epochs=settings.epochs, lr=settings.lr,
                    batch_size=settings.batch_size, seed=seed, cache_dir=root / ".frame-cache", progress=progress,
                    register=False, force=True, head=settings.head, object_loss=settings.object_loss,
                    threads=settings.threads),
        echo=lambda _line: None,
    )  # fmt: skip
    split = trained.splits[0]
    checkpoint = split.best if settings.checkpoint == "best" else split.last
    tested = {str(data_dir / name) for name in read_checkpoint_config(checkpoint).training["test_episodes"]}
    held_out = set() if leave_one_out else tested
    records = task_records(list_episodes(data_dir), "grasp", data_dir)
    trained_on = {str(r.path) for r in make_splits(records, SPLITS[settings.split], seed)[0].train}
    found = [f.path for f in find_episode_files([episodes / "fruit", episodes / UNSEEN])]
    replay = replay_episodes(found, model=str(checkpoint), out_dir=None, thresholds=parse_thresholds(DEFAULT_THRESHOLDS),
                             jobs=1, progress=progress)  # fmt: skip
    return replay, held_out, trained_on, len(split.history)


OUTCOME_SOURCES = ("network", "tactile_readout", "truth_readout", "visible_readout")
"""Whose outcome accuracy (at the recorded threshold) the bench reports."""


def _score_groups(
    replay: ReplayResult,
    groups: dict[str, list[EpisodeReplay]],
    training: list[EpisodeReplay],
    records: dict[str, dict[str, Any]],
    truth: dict[str, SafeInterval],
) -> tuple[dict[str, dict[str, dict[str, Any]]], dict[str, dict[str, float]]]:
    """Every policy of the replay report per group, plus the truth readout and the frames-visible
    readout fitted on `training` (`records`: the episodes' truth records; `truth`: their safe
    intervals); and each group's outcome accuracies (`OUTCOME_SOURCES`)."""
    readouts = {
        "truth_readout": _fit_truth_readout(training, records, truth_features, TRUTH_FEATURES),
        "visible_readout": _fit_truth_readout(training, records, visible_features, VISIBLE_FEATURES),
    }
    candidates = np.asarray(replay.thresholds)
    scored = group_policy_scores(replay, groups, truth)
    accuracies: dict[str, dict[str, float]] = {}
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
        accuracies[name] = _outcome_accuracies(groups[name], records, readouts)
    return scored, accuracies


def _outcome_accuracies(
    replays: list[EpisodeReplay], records: dict[str, dict[str, Any]], readouts: dict[str, TruthReadout]
) -> dict[str, float]:
    """The share of grasps whose recorded outcome each source predicts at the recorded threshold."""
    labelled = [r for r in replays if r.recorded_outcome in OUTCOMES and r.recorded_threshold]
    if not labelled:
        return {}
    found = {"network": [r.outcome_correct for r in labelled]}
    if all(r.tactile_at_recorded is not None for r in labelled):
        found["tactile_readout"] = [r.tactile_at_recorded == r.recorded_outcome for r in labelled]
    for name, readout in readouts.items():
        if all(r.episode in records for r in labelled):
            found[name] = [readout.outcome(records[r.episode], float(r.recorded_threshold or 0.0)) == r.recorded_outcome
                           for r in labelled]  # fmt: skip
    return {name: sum(bool(v) for v in values) / len(values) for name, values in found.items()}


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

    def outcome(self, record: dict[str, Any], threshold: float) -> str:
        """The outcome the readout predicts for one instance at a threshold."""
        probabilities = self.readout.probabilities(self.features(record), np.array([threshold]))[0]
        return OUTCOMES[int(np.argmax(probabilities))]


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
