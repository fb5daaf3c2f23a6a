"""The report of a replay run: decisions per episode and per object class, outcome and
object-class accuracy, latency, and, where the simulator's truth exists, the success of each
decision rule against the best fixed thresholds (the paper's point: one hard-coded threshold
cannot serve varied objects). Written as markdown, CSV and JSON."""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtlog.atomic import write_text_atomic
from vtlog.episode import contract
from vtlog.policies.baselines import Baselines
from vtlog.policies.feature_readout import OUTSIDE_RANGE
from vtlog.policies.scoring import GraspChoice, PairedComparison, PolicyScore, compare_paired, score_policy
from vtlog.replay.engine import EpisodeReplay, ReplayResult, result_to_json
from vtlog.replay.rules import RULES, SAFE, blended_safe_probability

# Two decisions agree when they are within half a candidate step (1 px grid).
AGREEMENT_TOLERANCE_PX = 0.5


@dataclass(frozen=True)
class SafeInterval:
    """The force thresholds at which a grasp of this instance succeeds."""

    low: float
    high: float  # inf when the object cannot be damaged

    def outcome(self, threshold: float | None) -> str:
        if threshold is None:
            return "none"
        if threshold < self.low:
            return "slip"
        if threshold > self.high:
            return "damage"
        return "safe"


def truth_key_candidates(replay: EpisodeReplay) -> list[str]:
    """Sidecar keys an episode may have: the source identity, or `<recording>#<grasp>`."""
    keys = [replay.source]
    stem = Path(replay.source).stem
    if "_" in replay.episode_id:
        index = replay.episode_id.rsplit("_", 1)[1]
        if index.isdigit():
            keys += [
                f"{stem}#{int(index)}",
                f"{Path(replay.source).parent.name}#{int(index)}",
                f"{replay.source}#{int(index)}",
            ]
    return keys


def truth_records(replays: list[EpisodeReplay], truth_file: Path | None = None) -> dict[str, dict[str, Any]]:
    """Each replayed episode's record in the simulator's truth sidecar (its instance's latent
    parameters and true safe interval), where one is found: `truth_file`, else the sidecar of
    the episode's source folder."""
    tables: dict[str, dict[str, Any]] = {}

    def table(path: Path) -> dict[str, Any]:
        if str(path) not in tables:
            tables[str(path)] = json.loads(path.read_text()).get("episodes", {}) if path.is_file() else {}
        return tables[str(path)]

    result: dict[str, dict[str, Any]] = {}
    for replay in replays:
        sidecars = [truth_file] if truth_file else []
        if replay.source_root:
            sidecars.append(Path(replay.source_root) / contract.TRUTH_FILE)
        for sidecar in sidecars:
            records = table(sidecar) if sidecar else {}
            for key in truth_key_candidates(replay):
                record = records.get(key)
                if record and record.get("safe_interval"):
                    result[replay.episode] = record
                    break
            if replay.episode in result:
                break
    return result


def load_truth(replays: list[EpisodeReplay], truth_file: Path | None = None) -> dict[str, SafeInterval]:
    """Each replayed episode's true safe interval, from the simulator's sidecar where found."""
    return safe_intervals(truth_records(replays, truth_file))


def safe_intervals(records: dict[str, dict[str, Any]]) -> dict[str, SafeInterval]:
    """The true safe interval of each episode's truth record (`truth_records`)."""
    intervals: dict[str, SafeInterval] = {}
    for episode, record in records.items():
        low, high = record["safe_interval"]
        intervals[episode] = SafeInterval(float(low), math.inf if high is None else float(high))
    return intervals


@dataclass
class RuleScore:
    """How often a way of choosing thresholds would have grasped successfully."""

    name: str
    episodes: int = 0
    outcomes: dict[str, int] = field(default_factory=lambda: {"safe": 0, "slip": 0, "damage": 0, "none": 0})

    def add(self, outcome: str) -> None:
        self.episodes += 1
        self.outcomes[outcome] += 1

    @property
    def success(self) -> float:
        """Safe grasps over all episodes (declining counts as not succeeding)."""
        return self.outcomes["safe"] / self.episodes if self.episodes else float("nan")

    @property
    def grasp_success(self) -> float:
        """Safe grasps over the grasps made (declining means exploring again, not failing)."""
        made = self.episodes - self.outcomes["none"]
        return self.outcomes["safe"] / made if made else float("nan")


def best_fixed_threshold(intervals: list[SafeInterval], candidates: list[float]) -> tuple[float, RuleScore]:
    """The single candidate that would have succeeded most often (chosen with hindsight)."""
    best: tuple[float, RuleScore] | None = None
    for candidate in candidates:
        score = RuleScore(f"fixed {candidate:g}")
        for interval in intervals:
            score.add(interval.outcome(candidate))
        if best is None or score.success > best[1].success:
            best = (candidate, score)
    assert best is not None
    return best


@dataclass
class ReplaySummary:
    """Figures of a replay run, overall and per object class."""

    per_class: dict[str, dict[str, Any]]
    overall: dict[str, Any]


def _accuracy(values: list[bool]) -> float | None:
    return sum(values) / len(values) if values else None


def summarize(result: ReplayResult, truth: dict[str, SafeInterval]) -> ReplaySummary:
    """Accuracy, latency, decision counts, and truth-scored success per class and overall."""
    by_class: dict[str, list[EpisodeReplay]] = defaultdict(list)
    for replay in result.episodes:
        by_class[replay.object_class or contract.UNKNOWN_OBJECT].append(replay)
    groups = {**{name: by_class[name] for name in sorted(by_class)}, "all": result.episodes}
    per_class: dict[str, dict[str, Any]] = {}
    for name, replays in groups.items():
        row: dict[str, Any] = {"episodes": len(replays)}
        row["outcome_accuracy"] = _accuracy(
            [r.outcome_correct for r in replays if r.outcome_correct is not None]
        )
        # Only episodes whose object is known can score the classifier (not a lab bag's grasps).
        predicted = [
            r
            for r in replays
            if r.predicted_object_class is not None and r.object_class not in ("", contract.UNKNOWN_OBJECT)
        ]
        row["object_class_accuracy"] = _accuracy(
            [r.predicted_object_class == r.object_class for r in predicted]
        )
        chosen = [r.decisions[result.rule] for r in replays]
        made = [c for c in chosen if c is not None]
        row["decisions_made"] = len(made)
        row["mean_threshold"] = float(np.mean(made)) if made else None
        row["median_latency_ms"] = float(np.median([r.latency_ms for r in replays])) if replays else None
        robot = [r for r in replays if r.robot_decided is not None]
        if robot:
            row["robot_agreement"] = _accuracy(
                [_agree(r.robot_threshold, r.decisions[result.rule]) for r in robot]
            )
        scored = [r for r in replays if r.episode in truth]
        if scored:
            row["truth_scored_episodes"] = len(scored)
            row["policies"] = {
                policy: score.to_json() for policy, score in policy_scores(result, scored, truth).items()
            }
        per_class[name] = row
    overall = per_class.pop("all")
    paired = paired_figures(result, result.episodes, truth)
    if paired:
        overall["paired"] = paired
    overall["failed_episodes"] = len(result.failures)
    overall["episodes_per_second"] = len(result.episodes) / result.wall_s if result.wall_s > 0 else None
    return ReplaySummary(per_class, overall)


POLICIES: dict[str, str] = {
    "tactile": "learned: tactile readout (the pinch's GelSight contact patch), from training labels",
    "blend": "learned: model's p(safe) blended with the class table read from the frames",
    "interval": "learned: vtlog interval rule",
    "paper": "learned: paper rule (mean of safe candidates)",
    "fixed": "baseline: single fixed threshold (from training labels)",
    "per_class": "baseline: threshold per class (table from training labels)",
    "hindsight_fixed": "ceiling: best single fixed threshold in hindsight",
    "hindsight_per_class": "ceiling: best threshold per class in hindsight",
}
"""Every way of choosing thresholds a report scores, in its order, with its label."""


def policy_scores(
    result: ReplayResult, replays: list[EpisodeReplay], truth: dict[str, SafeInterval]
) -> dict[str, PolicyScore]:
    """Each policy of `POLICIES` scored on those of `replays` the truth knows (`policy_choices`)."""
    return {
        name: score_policy(choices, result.thresholds)
        for name, choices in policy_choices(result, replays, truth).items()
    }


# The baselines the decision rule is set against grasp by grasp (`paired_comparisons`): the tactile
# rule (one hand-made number) wherever another rule decided, and the two thresholds a lab would use.
PAIRED_BASELINES = ("tactile", "fixed", "per_class")


def paired_comparisons(
    result: ReplayResult, replays: list[EpisodeReplay], truth: dict[str, SafeInterval]
) -> dict[str, PairedComparison]:
    """The run's decision rule against each learned baseline on the same grasps (none where the
    checkpoint has no baselines or the truth knows none of the grasps)."""
    if not any(r.episode in truth for r in replays):
        return {}
    choices = policy_choices(result, replays, truth)
    if result.rule not in choices:
        return {}
    return {
        baseline: compare_paired(choices[result.rule], choices[baseline])
        for baseline in PAIRED_BASELINES
        if baseline in choices and baseline != result.rule
    }


def policy_choices(
    result: ReplayResult, replays: list[EpisodeReplay], truth: dict[str, SafeInterval]
) -> dict[str, list[GraspChoice]]:
    """Each policy of `POLICIES`' choices on those of `replays` the truth knows, in one order.
    The baselines are the checkpoint's (learned from its training labels); a checkpoint without
    them gets the learned rules and the hindsight ceilings only. The ceilings are chosen on
    these same grasps (per class: on each class's of them)."""
    scored = [r for r in replays if r.episode in truth]
    candidates = np.asarray(result.thresholds, dtype=np.float64)
    baselines = Baselines.from_json(result.baselines) if result.baselines else None
    hindsight_fixed = best_fixed_threshold([truth[r.episode] for r in scored], result.thresholds)[0]
    classes = sorted({r.object_class or "unknown" for r in scored})
    hindsight_tables = {
        name: best_fixed_threshold(
            [truth[r.episode] for r in scored if (r.object_class or "unknown") == name], result.thresholds
        )[0]
        for name in classes
    }

    def choice(r: EpisodeReplay, chosen: float | None, safe: Any = None) -> GraspChoice:
        interval = truth[r.episode]
        return GraspChoice(chosen, interval.low, interval.high, None if safe is None else list(safe))

    choices: dict[str, list[GraspChoice]] = {
        rule: [
            choice(r, r.decisions[rule], _rule_safe_probability(rule, r, result, baselines)) for r in scored
        ]
        for rule in RULES
        if all(rule in r.decisions for r in scored)  # a report from before a rule existed lacks it
    }
    if baselines is not None:
        choices["fixed"] = [
            choice(r, baselines.fixed_threshold, baselines.fixed_fit.safe_probability(candidates))
            for r in scored
        ]
        choices["per_class"] = [
            choice(r, baselines.threshold_for(r.object_class), baselines.fit_for(r.object_class).safe_probability(candidates))
            for r in scored
        ]  # fmt: skip
    choices["hindsight_fixed"] = [choice(r, hindsight_fixed) for r in scored]
    choices["hindsight_per_class"] = [
        choice(r, hindsight_tables.get(r.object_class or "unknown")) for r in scored
    ]
    return {name: choices[name] for name in POLICIES if name in choices}


def _rule_safe_probability(
    rule: str, replay: EpisodeReplay, result: ReplayResult, baselines: Baselines | None
) -> np.ndarray:
    """The p(safe) at each candidate a rule decided on, for its calibration: the model's; for the
    blend rule, its mean with the table's under the episode's class probabilities (where known);
    for the tactile rule, the readout's (the blend rule's where it fell back to that)."""
    model_safe = np.asarray(replay.probabilities)[:, SAFE]
    if rule == "tactile":
        if replay.tactile_safe is not None:
            return np.asarray(replay.tactile_safe, dtype=np.float64)
        rule = "blend"
    if rule != "blend" or baselines is None or not replay.object_class_scores or not result.object_classes:
        return model_safe
    scores = dict(zip(result.object_classes, replay.object_class_scores, strict=True))
    table_safe = baselines.safe_probability_given(scores, np.asarray(result.thresholds, dtype=np.float64))
    return blended_safe_probability(model_safe, table_safe)


def _agree(robot: float | None, replayed: float | None) -> bool:
    if robot is None or replayed is None:
        return robot is None and replayed is None
    return abs(robot - replayed) <= AGREEMENT_TOLERANCE_PX


def _fmt(value: Any, percent: bool = False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if percent:
        return f"{100 * value:.1f}%"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def markdown_report(result: ReplayResult, summary: ReplaySummary) -> str:
    """The human report: per-class table, truth comparison, failures."""
    lines = [
        "# vtlog replay report",
        "",
        f"- checkpoint: `{result.checkpoint}` ({result.model}), rule `{result.rule}`, {result.precision} on {result.device}",
        f"- candidates: {', '.join(f'{t:g}' for t in result.thresholds)}",
        *_precision_lines(result),
        *_calibration_lines(result),
        f"- episodes replayed: {len(result.episodes)}, skipped: {len(result.failures)}, "
        f"{_fmt(summary.overall['episodes_per_second'])} episodes/s, median decision latency "
        f"{_fmt(summary.overall['median_latency_ms'])} ms (embed once + {len(result.thresholds)} candidates in one head call)",
        "",
        "## Per object class",
        "",
        "| class | episodes | outcome accuracy at recorded threshold | object-class accuracy | decisions | mean threshold | median latency (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in [*summary.per_class.items(), ("**all**", summary.overall)]:
        lines.append(
            f"| {name} | {row['episodes']} | {_fmt(row['outcome_accuracy'], True)} | {_fmt(row['object_class_accuracy'], True)} "
            f"| {row['decisions_made']} | {_fmt(row['mean_threshold'])} | {_fmt(row['median_latency_ms'])} |"
        )
    outside = [
        r.episode_id
        for r in result.episodes
        if r.decision_reasons.get("tactile", "").startswith(OUTSIDE_RANGE)
    ]
    if outside:  # a real sensor's frames read by a readout fitted on other data: said, not hidden
        lines += [
            "",
            f"The tactile rule took the blend rule's choice on {len(outside)} episode(s) whose GelSight contact "
            f"lies outside what its readout was fitted on ({', '.join(outside[:8])}{', ...' if len(outside) > 8 else ''}); "
            "decisions.csv gives each reason.",
        ]
    if "policies" in summary.overall:
        lines += ["", "## Grasp success against the simulator's truth", "", *policy_table_lines(summary)]
    if "robot_agreement" in summary.overall:
        lines += ["", f"Agreement with the robot's own recorded decision (within {AGREEMENT_TOLERANCE_PX} px): "
                  f"{_fmt(summary.overall['robot_agreement'], True)}"]  # fmt: skip
    if result.failures:
        lines += ["", "## Skipped episodes", ""] + [f"- `{f.episode}`: {f.reason}" for f in result.failures]
    return "\n".join(lines) + "\n"


def group_policy_scores(
    result: ReplayResult, groups: dict[str, list[EpisodeReplay]], truth: dict[str, SafeInterval]
) -> dict[str, dict[str, dict[str, Any]]]:
    """`policy_scores` of each named group of replays, as JSON-ready figures; a group none of
    whose episodes the truth knows is left out."""
    return {
        name: {policy: score.to_json() for policy, score in policy_scores(result, replays, truth).items()}
        for name, replays in groups.items()
        if any(r.episode in truth for r in replays)
    }


def paired_figures(
    result: ReplayResult, replays: list[EpisodeReplay], truth: dict[str, SafeInterval]
) -> dict[str, Any] | None:
    """`paired_comparisons` as JSON-ready figures, `{"rule": ..., "against": {baseline: ...}}`
    (None where there is nothing to compare)."""
    paired = paired_comparisons(result, replays, truth)
    if not paired:
        return None
    return {"rule": result.rule, "against": {baseline: c.to_json() for baseline, c in paired.items()}}


def group_paired_figures(
    result: ReplayResult, groups: dict[str, list[EpisodeReplay]], truth: dict[str, SafeInterval]
) -> dict[str, dict[str, Any]]:
    """`paired_figures` of each named group of replays (groups with nothing to compare left out)."""
    figures = {name: paired_figures(result, replays, truth) for name, replays in groups.items()}
    return {name: paired for name, paired in figures.items() if paired}


SHORT_NAMES = {
    "tactile": "tactile rule",
    "blend": "blend rule",
    "interval": "interval rule",
    "paper": "paper rule",
    "fixed": "fixed threshold",
    "per_class": "per-class table",
    "hindsight_fixed": "hindsight fixed",
    "hindsight_per_class": "hindsight per class",
}


def policy_summary_line(policies: dict[str, dict[str, Any]]) -> str:
    """One line for a terminal: each policy's success over all grasps (and coverage where
    some were declined)."""
    parts = []
    for name, short in SHORT_NAMES.items():
        if name in policies:
            p = policies[name]
            coverage = "" if p["declined"] == 0 else f" ({p['declined']} declined)"
            parts.append(f"{short} {_fmt(p['success'], True)}{coverage}")
    return "success over all grasps: " + ", ".join(parts)


def paired_summary_line(paired: dict[str, Any]) -> str:
    """One line for a terminal: the grasps only the rule, or only each baseline, got right."""
    parts = [
        f"{SHORT_NAMES[baseline]} {c['only_first']}:{c['only_second']} (p = {c['p_value']:.2f})"
        for baseline, c in paired["against"].items()
    ]
    return (
        f"{SHORT_NAMES[paired['rule']]} grasp by grasp (only it right : only the baseline right): "
        + ", ".join(parts)
    )


def paired_table_lines(paired: dict[str, Any]) -> list[str]:
    """The rule against each baseline grasp by grasp (markdown), and what one run can show."""
    name = SHORT_NAMES[paired["rule"]]
    grasps = next(iter(paired["against"].values()))["grasps"]
    lines = [
        f"The {name} against each baseline on the same {grasps} grasps, counted where only one of them chose a "
        f"safe threshold; p is the two-sided exact sign test on those grasps (how often chance alone would split "
        f"them at least this unevenly). One grasp is {100 / grasps:.1f} points here, so one run rarely separates "
        "two policies: `vtlog bench learn --seeds 3,4,5` compares them over seeds (docs/experiments.md).",
        "",
        f"| against | only the {name} right | only the baseline right | p |",
        "|---|---|---|---|",
    ]
    for baseline, c in paired["against"].items():
        lines.append(
            f"| {POLICIES[baseline]} | {c['only_first']} | {c['only_second']} | {c['p_value']:.2f} |"
        )
    return lines


def policy_table_lines(summary: ReplaySummary) -> list[str]:
    """The policies side by side, overall and per class (markdown)."""
    lines = [
        "A grasp succeeds when the chosen threshold lies in the instance's true safe interval. Success is over "
        "every grasp (a declined grasp is a grasp not made); coverage = grasps made / grasps; success of made = "
        "safe / grasps made; distance = how far (px) the chosen thresholds lie outside the true interval, over "
        "the grasps made; ECE = calibration error of p(safe) over every candidate. Baselines are learned from the "
        "checkpoint's training labels; ceilings are chosen with hindsight on these same grasps.",
        "",
        "| policy | success | coverage | success of made | slip | damage | declined | distance (px) | ECE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    policies = summary.overall["policies"]
    for name, label in POLICIES.items():
        if name in policies:
            p = policies[name]
            lines.append(
                f"| {label} | {_fmt(p['success'], True)} | {_fmt(p['coverage'], True)} | {_fmt(p['success_made'], True)} "
                f"| {p['slip']} | {p['damage']} | {p['declined']} | {_fmt(p['mean_distance'])} | {_fmt(p['ece'])} |"
            )
    shown = [name for name in POLICIES if name in policies]
    lines += [
        "",
        "Success over all grasps per class:",
        "",
        "| class | grasps | " + " | ".join(shown) + " |",
        "|---|---|" + "---|" * len(shown),
    ]
    for cls, row in summary.per_class.items():
        if "policies" in row:
            cells = " | ".join(
                _fmt(row["policies"][name]["success"], True) for name in shown if name in row["policies"]
            )
            lines.append(f"| {cls} | {row['truth_scored_episodes']} | {cells} |")
    if summary.overall.get("paired"):
        lines += ["", *paired_table_lines(summary.overall["paired"])]
    return lines


CSV_COLUMNS = ("episode_id", "object_class", "recorded_threshold", "recorded_outcome", "predicted_at_recorded",
               "outcome_correct", "rule", "chosen_threshold", "paper_threshold", "interval_threshold",
               "blend_threshold", "tactile_threshold", "predicted_object_class", "latency_ms", "true_low", "true_high",
               "chosen_outcome", "robot_threshold", "trigger_frame", "output", "predicted_low", "predicted_high",
               "fixed_baseline_threshold", "per_class_baseline_threshold")  # fmt: skip


def write_report(result: ReplayResult, out_dir: Path, truth_file: Path | None = None) -> ReplaySummary:
    """Write report.md, decisions.csv and report.json into `out_dir`; returns the summary."""
    truth = load_truth(result.episodes, truth_file)
    summary = summarize(result, truth)
    baselines = Baselines.from_json(result.baselines) if result.baselines else None
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "report.md", markdown_report(result, summary))
    rows = []
    for r in result.episodes:
        interval = truth.get(r.episode)
        chosen = r.decisions[result.rule]
        rows.append({
            "episode_id": r.episode_id, "object_class": r.object_class, "recorded_threshold": r.recorded_threshold,
            "recorded_outcome": r.recorded_outcome, "predicted_at_recorded": r.predicted_at_recorded,
            "outcome_correct": r.outcome_correct, "rule": result.rule, "chosen_threshold": chosen,
            "paper_threshold": r.decisions["paper"], "interval_threshold": r.decisions["interval"],
            "blend_threshold": r.decisions.get("blend"), "tactile_threshold": r.decisions.get("tactile"),
            "predicted_object_class": r.predicted_object_class, "latency_ms": round(r.latency_ms, 3),
            "true_low": interval.low if interval else None, "true_high": interval.high if interval else None,
            "chosen_outcome": interval.outcome(chosen) if interval else None, "robot_threshold": r.robot_threshold,
            "trigger_frame": r.trigger_frames.get(result.rule), "output": r.output,
            "predicted_low": r.predicted_interval[0] if r.predicted_interval else None,
            "predicted_high": r.predicted_interval[1] if r.predicted_interval else None,
            "fixed_baseline_threshold": baselines.fixed_threshold if baselines else None,
            "per_class_baseline_threshold": baselines.threshold_for(r.object_class) if baselines else None,
        })  # fmt: skip
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=CSV_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out_dir / "decisions.csv", table.getvalue())
    document = {
        "run": result_to_json(result),
        "summary": {"per_class": summary.per_class, "overall": summary.overall},
    }
    write_text_atomic(out_dir / "report.json", json.dumps(document, indent=2, default=_json_default))
    return summary


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return None
    raise TypeError(type(value))


def _precision_lines(result: ReplayResult) -> list[str]:
    """Why the run used its precision (empty for results from before `--precision auto`)."""
    if not result.precision_reason:
        return []
    return [
        f"- precision: {result.precision} (asked: {result.precision_requested}; {result.precision_reason})"
    ]


def _calibration_lines(result: ReplayResult) -> list[str]:
    """How the bf16 weights were rounded (bf16 runs only)."""
    if result.precision != "bf16":
        return []
    if not result.bf16_calibration:
        return ["- bf16 weights: rounded to the nearest value (no calibration)"]
    names = ", ".join(f"`{Path(p).name}`" for p in result.bf16_calibration)
    return [f"- bf16 weights: rounded with error feedback, calibrated on {names}"]
