"""How often each candidate force threshold is chosen, per object class, over a replay run (the
paper's threshold histogram): one panel per class, one bar per candidate, plus a bar for the
episodes where the rule declined to grasp. Reads `vtlog replay` output (report.json, or
decisions.csv when the JSON is missing)."""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtlog.atomic import atomic_output
from vtlog.errors import VtlogError

REPORT_JSON = "report.json"
DECISIONS_CSV = "decisions.csv"
NO_DECISION = "none"
RULE_COLUMNS = {
    "paper": "paper_threshold",
    "interval": "interval_threshold",
    "blend": "blend_threshold",
    "tactile": "tactile_threshold",
}


@dataclass(frozen=True)
class ChosenThresholds:
    """The thresholds one rule chose in a replay run, by recorded object class."""

    source: Path
    rule: str
    model: str
    candidates: list[float]
    by_class: dict[str, list[float | None]]  # None: the rule made no decision

    @property
    def episodes(self) -> int:
        return sum(len(chosen) for chosen in self.by_class.values())

    def counts(self, object_class: str) -> tuple[list[int], int]:
        """Times each candidate was chosen for a class (a rule's averaged or weighted value counts
        for its nearest candidate), and the number of no-decisions."""
        chosen = self.by_class[object_class]
        tally: Counter[int] = Counter()
        for value in chosen:
            if value is not None:
                tally[min(range(len(self.candidates)), key=lambda i: abs(self.candidates[i] - value))] += 1
        return [tally.get(i, 0) for i in range(len(self.candidates))], sum(c is None for c in chosen)


def _threshold(value: Any) -> float | None:
    if value is None or value == "":
        return None
    number = float(value)
    return None if math.isnan(number) else number


def _from_report(path: Path, rule: str | None) -> ChosenThresholds:
    try:
        run = json.loads(path.read_text())["run"]
        chosen_rule = rule or run["rule"]
        by_class: dict[str, list[float | None]] = {}
        for entry in run["episodes"]:
            if chosen_rule not in entry["decisions"]:
                raise VtlogError(f"has no decisions of rule {chosen_rule!r}", path=path)
            by_class.setdefault(entry.get("object_class") or "unknown", []).append(
                _threshold(entry["decisions"][chosen_rule])
            )
        return ChosenThresholds(
            path, chosen_rule, str(run.get("model", "")), [float(t) for t in run["thresholds"]], by_class
        )
    except (KeyError, TypeError, ValueError) as err:
        raise VtlogError(f"is not a vtlog replay report ({err!r})", path=path) from err


def _from_csv(path: Path, rule: str | None) -> ChosenThresholds:
    with path.open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    if not rows:
        raise VtlogError("has no decisions", path=path)
    try:
        run_rule = rows[0]["rule"]
        chosen_rule = rule or run_rule
        column = "chosen_threshold" if chosen_rule == run_rule else RULE_COLUMNS[chosen_rule]
        by_class: dict[str, list[float | None]] = {}
        for row in rows:
            by_class.setdefault(row["object_class"] or "unknown", []).append(_threshold(row[column]))
    except (KeyError, ValueError) as err:
        raise VtlogError(f"is not a vtlog decisions table ({err!r})", path=path) from err
    # The CSV does not list the candidates; the thresholds seen stand in for them.
    seen = sorted({t for chosen in by_class.values() for t in chosen if t is not None})
    return ChosenThresholds(path, chosen_rule, "", seen, by_class)


def load_chosen_thresholds(replay_out: Path, rule: str | None = None) -> ChosenThresholds:
    """The chosen thresholds of a `vtlog replay` output folder (or its report.json/decisions.csv);
    `rule` picks paper or interval (default: the rule the run wrote)."""
    if replay_out.is_file():
        report = replay_out if replay_out.suffix == ".json" else None
        table = replay_out if replay_out.suffix == ".csv" else None
    else:
        report, table = replay_out / REPORT_JSON, replay_out / DECISIONS_CSV
    if report is not None and report.is_file():
        return _from_report(report, rule)
    if table is not None and table.is_file():
        return _from_csv(table, rule)
    raise VtlogError(
        f"has no {REPORT_JSON} or {DECISIONS_CSV}; give the output folder of `vtlog replay`", path=replay_out
    )


def plot_threshold_histogram(chosen: ChosenThresholds, output: Path, *, dpi: int = 130) -> Path:
    """Draw the per-class histogram of chosen thresholds to a PNG at `output` (atomically)."""
    # The object-oriented API: no pyplot global state, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if chosen.episodes == 0:
        raise VtlogError("has no replayed episodes to plot", path=chosen.source)
    classes = sorted(chosen.by_class)
    columns = min(len(classes), 3)
    rows = math.ceil(len(classes) / columns)
    labels = [f"{t:g}" for t in chosen.candidates] + [NO_DECISION]
    width = max(4.2, 0.42 * len(labels) + 1.2)
    figure = Figure(figsize=(width * columns, 3.2 * rows + 0.9), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, columns, squeeze=False, sharey=True)
    tallies = {c: chosen.counts(c) for c in classes}
    highest = max(max([*counts, declined]) for counts, declined in tallies.values())
    for index, object_class in enumerate(classes):
        ax = axes[index // columns][index % columns]
        counts, declined = tallies[object_class]
        positions = list(range(len(labels)))
        ax.bar(positions[:-1], counts, color="#2c7fb8", edgecolor="#1d4f73", width=0.8, label="chosen")
        ax.bar(positions[-1:], [declined], color="#bdbdbd", edgecolor="#636363", hatch="//", width=0.8,
               label="no decision")  # fmt: skip
        for x, count in zip(positions, [*counts, declined], strict=True):
            if count:
                ax.text(x, count, str(count), ha="center", va="bottom", fontsize=8)
        total = len(chosen.by_class[object_class])
        made = [t for t in chosen.by_class[object_class] if t is not None]
        mean = f", mean {sum(made) / len(made):.1f} px" if made else ""
        ax.set_title(f"{object_class} (n={total}{mean})", fontsize=11)
        ax.set_xticks(positions, labels, fontsize=8, rotation=0 if len(labels) <= 16 else 90)
        ax.set_xlabel("chosen force threshold, nearest candidate (px of max depth)", fontsize=9)
        ax.set_ylim(0, highest * 1.18 + 0.5)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
        if index % columns == 0:
            ax.set_ylabel("episodes", fontsize=9)
    for index in range(len(classes), rows * columns):
        axes[index // columns][index % columns].set_visible(False)
    axes[0][0].legend(fontsize=8, loc="upper left")
    model = f", model {chosen.model}" if chosen.model else ""
    figure.suptitle(
        f"Chosen threshold per object class — rule: {chosen.rule}{model} ({chosen.episodes} episodes)",
        fontsize=12,
    )
    with atomic_output(output) as temporary:
        figure.savefig(temporary, format="png")
    return output
