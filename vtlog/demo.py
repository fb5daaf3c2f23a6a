"""`vtlog demo`: everything vtlog is for, on a built-in simulated sample, in minutes on a CPU.

It simulates a fruit dataset (five seen fruits and kiwi, which training never sees) and a
ROS bag recording, converts both to episodes, trains a small ViViT on the seen fruits,
replays the safe-force decision on the held-out kiwi grasps and on the bag's grasps, runs the
noise test and the attention rollout, and writes a Rerun recording, plots and `report.md`.
Every figure in the report comes from this run.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtlog.errors import VtlogError

SEEN = ("apple", "lemon", "orange", "plum", "tomato")
UNSEEN = "kiwi"


@dataclass(frozen=True)
class DemoPlan:
    """How big each step is; `quick` trades accuracy for time."""

    fruit_episodes: int
    unseen_episodes: int
    bag_grasps: int
    preset: str
    epochs: int
    lr: float
    noise_episodes: int
    noise_repeats: int
    attention_episodes: int

    @classmethod
    def for_mode(cls, quick: bool) -> DemoPlan:
        if quick:
            return cls(fruit_episodes=36, unseen_episodes=6, bag_grasps=2, preset="tiny", epochs=24, lr=3e-3, noise_episodes=2,
                       noise_repeats=3, attention_episodes=1)  # fmt: skip
        return cls(fruit_episodes=80, unseen_episodes=10, bag_grasps=3, preset="small", epochs=20, lr=1e-3, noise_episodes=6,
                   noise_repeats=10, attention_episodes=2)  # fmt: skip


@dataclass
class DemoResult:
    """Where the demo put everything, and the figures of its report."""

    out_dir: Path
    report: Path
    recording: Path | None
    foxglove_layout: Path
    episodes_dir: Path
    plots: list[Path] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    step_seconds: dict[str, float] = field(default_factory=dict)


def _step(result: DemoResult, name: str, echo: Callable[[str], None]) -> Callable[[], None]:
    echo(f"[demo] {name} ...")
    start = time.perf_counter()

    def done() -> None:
        result.step_seconds[name] = time.perf_counter() - start
        echo(f"[demo] {name}: {result.step_seconds[name]:.1f} s")

    return done


def run_demo(
    out_dir: Path, *, quick: bool = False, seed: int = 0, jobs: int = 2, force: bool = False,
    keep_sources: bool = False, echo: Callable[[str], None] = print, progress: bool = True,
) -> DemoResult:  # fmt: skip
    """Run the whole demo into `out_dir` (refused if it exists and is not empty, unless `force`)."""
    from vtlog.analysis.attention import run_attention_analysis
    from vtlog.analysis.noise import run_noise_analysis
    from vtlog.conversion import convert_sources
    from vtlog.decision import parse_thresholds
    from vtlog.evaluate import evaluate_checkpoint
    from vtlog.models import read_checkpoint_config
    from vtlog.replay import replay_episodes
    from vtlog.replay_report import write_report
    from vtlog.sim import synthesize
    from vtlog.train import TrainConfig, train
    from vtlog.viz.foxglove_layout import write_foxglove_layout
    from vtlog.viz.threshold_histogram import load_chosen_thresholds, plot_threshold_histogram

    plan = DemoPlan.for_mode(quick)
    if out_dir.exists() and any(out_dir.iterdir()):
        if not force:
            raise VtlogError("exists and is not empty; pass --force to replace it", path=out_dir)
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sources, episodes_dir = out_dir / "sources", out_dir / "episodes"
    result = DemoResult(out_dir, out_dir / "report.md", None, out_dir / "foxglove_layout.json", episodes_dir)
    started = time.perf_counter()

    done = _step(
        result,
        f"simulate {plan.fruit_episodes} grasps of {', '.join(SEEN)}, {plan.unseen_episodes} of {UNSEEN} "
        f"and a ROS bag of {plan.bag_grasps}",
        echo,
    )
    fruit = synthesize("fruit", sources / "fruit", episodes=plan.fruit_episodes, classes=list(SEEN), seed=seed,
                       jobs=jobs, progress=progress)  # fmt: skip
    unseen = synthesize("fruit", sources / UNSEEN, episodes=plan.unseen_episodes, classes=[UNSEEN], seed=seed + 1,
                        jobs=jobs, progress=progress)  # fmt: skip
    bags = synthesize("rosbag", sources / "bags", episodes=plan.bag_grasps, classes=list(SEEN), seed=seed + 2,
                      jobs=jobs, progress=progress)  # fmt: skip
    done()

    done = _step(result, "convert to episode MCAP files", echo)
    conversion = convert_sources(
        [fruit.out_dir, unseen.out_dir, bags.out_dir], episodes_dir, jobs=jobs, progress=progress
    )
    if not conversion.ok:
        raise VtlogError("conversion failed: " + "; ".join(str(f) for f in conversion.failed))
    if not keep_sources:
        # The episodes hold every source byte (`vtlog export` rebuilds the folders), so the
        # simulated sources would only double the disk use; keep their truth sidecars.
        for report in (fruit, unseen, bags):
            _prune_to_truth(report.out_dir)
    done()

    done = _step(result, f"train a {plan.preset} ViViT on {', '.join(SEEN)} ({plan.epochs} epochs)", echo)
    fruit_episodes = episodes_dir / fruit.out_dir.name
    run_dir = out_dir / "training"
    cache = out_dir / ".frame-cache"
    trained = train(
        TrainConfig(task="grasp", family="vivit", data_dir=fruit_episodes, run_dir=run_dir, preset=plan.preset,
                    split="ratio:3:1", epochs=plan.epochs, lr=plan.lr, batch_size=4, seed=seed, cache_dir=cache,
                    progress=progress, register=False),
        echo=lambda line: echo(f"    {line}"),
    )  # fmt: skip
    split = trained.splits[0]
    # The last checkpoint: with a handful of validation grasps "best" is chosen by noise; the
    # held-out grasps were never used to choose anything.
    checkpoint = split.last
    seen_score = evaluate_checkpoint(checkpoint, fruit_episodes, cache_dir=cache)
    unseen_score = evaluate_checkpoint(
        checkpoint, episodes_dir / unseen.out_dir.name, split="all", cache_dir=cache
    )
    result.plots += sorted(run_dir.glob("*.png"))
    done()

    done = _step(
        result,
        f"replay the safe-force decision on held-out grasps, the unseen {UNSEEN} and the bag's grasps",
        echo,
    )
    candidates = parse_thresholds("4:16:1")
    test_names = read_checkpoint_config(checkpoint).training.get("test_episodes", [])
    held_out = [fruit_episodes / name for name in test_names]
    unseen_episodes = sorted((episodes_dir / unseen.out_dir.name).rglob("*.mcap"))
    bag_episodes = sorted((episodes_dir / bags.out_dir.name).rglob("*.mcap"))
    replay_dir = out_dir / "replay"
    replay = replay_episodes([*held_out, *unseen_episodes, *bag_episodes], model=str(checkpoint),
                             out_dir=replay_dir, thresholds=candidates, rule="interval", progress=progress)  # fmt: skip
    summary = write_report(replay, replay_dir)
    histogram = plot_threshold_histogram(load_chosen_thresholds(replay_dir), replay_dir / "thresholds.png")
    result.plots.append(histogram)
    done()

    done = _step(result, "noise sensitivity (visual vs tactile, sigma 20/50/100)", echo)
    noise = run_noise_analysis(held_out[: plan.noise_episodes], checkpoint=checkpoint, out_dir=out_dir / "noise",
                               modalities=["visual", "tactile"], thresholds=candidates, repeats=plan.noise_repeats,
                               seed=seed, progress=progress)  # fmt: skip
    result.plots += [Path(p) for key, p in noise.outputs.items() if str(p).endswith(".png")]
    done()

    done = _step(result, "attention rollout", echo)
    attention_inputs = [Path(r.output) for r in replay.episodes[: plan.attention_episodes] if r.output]
    attention = run_attention_analysis(attention_inputs, checkpoint=checkpoint, out_dir=out_dir / "attention",
                                       progress=progress)  # fmt: skip
    result.plots += [Path(p) for p in attention.outputs.values() if str(p).endswith(".png")]
    done()

    done = _step(result, "Rerun recording and Foxglove layout", echo)
    write_foxglove_layout(result.foxglove_layout)
    try:
        from vtlog.viz.rerun_recording import write_recording

        overlays = sorted((out_dir / "attention" / "episodes").rglob("*.mcap"))
        shown = overlays or attention_inputs
        result.recording = write_recording(shown, save=out_dir / "demo.rrd", progress=progress).output
    except VtlogError as err:  # rerun is the optional `viz` extra; the rest of the demo stands without it
        echo(f"[demo] skipped the Rerun recording: {err}")
    done()

    result.figures = _figures(
        trained,
        seen_score.accuracy,
        unseen_score.accuracy,
        summary,
        replay,
        noise,
        time.perf_counter() - started,
    )
    result.report.write_text(_report_markdown(result, plan, quick))
    (out_dir / "figures.json").write_text(json.dumps(result.figures, indent=2, default=str))
    return result


def _prune_to_truth(source_dir: Path) -> None:
    """Remove a simulated source folder's images and bags, keeping vtlog_truth.json (+ arrays)."""
    from vtlog.sim import TRUTH_ARRAYS, TRUTH_FILE

    for child in source_dir.iterdir():
        if child.name in (TRUTH_FILE, TRUTH_ARRAYS):
            continue
        if child.is_dir():
            shutil.rmtree(child)
        else:
            child.unlink()


def _figures(
    trained: Any,
    seen_accuracy: float,
    unseen_accuracy: float,
    summary: Any,
    replay: Any,
    noise: Any,
    wall_s: float,
) -> dict[str, Any]:
    split = trained.splits[0]
    overall = summary.overall
    figures: dict[str, Any] = {
        "unseen_class": UNSEEN,
        "test_outcome_accuracy": seen_accuracy,
        "unseen_outcome_accuracy": unseen_accuracy,
        "test_episodes": split.test.samples if split.test else 0,
        "best_validation_accuracy": split.best_val_accuracy,
        "epochs": len(split.history),
        "epoch_seconds": [round(m.seconds, 2) for m in split.history],
        "replay_outcome_accuracy": overall.get("outcome_accuracy"),
        "replayed_episodes": len(replay.episodes),
        "median_decision_latency_ms": overall.get("median_latency_ms"),
        "success": overall.get("success"),
        "truth_scored_episodes": overall.get("truth_scored_episodes", 0),
        "per_class": summary.per_class,
        "noise": {
            modality: {
                f"{sigma:g}": {
                    "difference": noise.mean_difference(modality, sigma),
                    "share": noise.mean_share(modality, sigma),
                }
                for sigma in noise.sigmas
            }
            for modality in noise.modalities
        },
        "wall_seconds": round(wall_s, 1),
    }
    return figures


def _pct(value: Any) -> str:
    return "–" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{100 * value:.1f}%"


def _report_markdown(result: DemoResult, plan: DemoPlan, quick: bool) -> str:
    f = result.figures
    out = result.out_dir
    lines = [
        "# vtlog demo report",
        "",
        f"Mode: {'quick' if quick else 'default'} — {plan.fruit_episodes} simulated grasps of {', '.join(SEEN)} "
        f"(a quarter held out), {plan.unseen_episodes} of {UNSEEN} (never trained on) and a ROS bag of {plan.bag_grasps} grasps; "
        f"a {plan.preset} ViViT trained {f['epochs']} epochs. Whole run: {f['wall_seconds']} s. "
        "All figures below were measured in this run.",
        "",
        "## Grasp-outcome accuracy",
        "",
        "| what | accuracy | chance |",
        "|---|---|---|",
        f"| held-out grasps of the seen fruits ({f['test_episodes']}; never trained on) | {_pct(f['test_outcome_accuracy'])} | 33.3% |",
        f"| grasps of the unseen {UNSEEN} (a class never trained on) | {_pct(f['unseen_outcome_accuracy'])} | 33.3% |",
        f"| best validation accuracy (seen fruits) | {_pct(f['best_validation_accuracy'])} | 33.3% |",
        f"| all replayed episodes ({f['replayed_episodes']}: held-out, {UNSEEN}, bag grasps) | {_pct(f['replay_outcome_accuracy'])} | 33.3% |",
        "",
        f"Seconds per training epoch: {', '.join(str(s) for s in f['epoch_seconds'])}.",
        "",
    ]
    success = f.get("success")
    if success:
        lines += [
            "## Replayed decisions scored against the simulator's truth",
            "",
            "A grasp succeeds when the chosen threshold lies in the object's true safe interval; slip and damage "
            "are failures; no decision means the robot explores again. Grasp success = safe grasps / grasps made.",
            "",
            "| way of choosing the force threshold | grasp success | safe | slip | damage | no decision |",
            "|---|---|---|---|---|---|",
        ]
        for name, key in (("paper rule (mean of safe candidates)", "paper"), ("vtlog interval rule", "interval"),
                          (f"best single fixed threshold ({success['best_fixed']['threshold']:g} px, hindsight)", "best_fixed"),
                          ("best fixed threshold per class (hindsight)", "best_fixed_per_class")):  # fmt: skip
            row = success[key]
            lines.append(
                f"| {name} | {_pct(row['grasp_success'])} | {row['safe']} | {row['slip']} | {row['damage']} | {row['none']} |"
            )
        lines.append("")
    lines += [
        "## Decision latency",
        "",
        f"Median {f['median_decision_latency_ms']:.1f} ms per decision (embed the four sequences once, "
        "score the 13 candidates 4..16 px in one head call), on this machine's CPU.",
        "",
        "## Noise sensitivity",
        "",
        "Mean over thresholds of the mean |noisy logit − clean logit| (and as a share of the clean logits).",
        "",
        "| modality | " + " | ".join(f"σ={s}" for s in next(iter(f["noise"].values()))) + " |",
        "|---|" + "---|" * len(next(iter(f["noise"].values()))),
    ]
    for modality, cells in f["noise"].items():
        lines.append(
            f"| {modality} | "
            + " | ".join(f"{c['difference']:.3f} ({_pct(c['share'])})" for c in cells.values())
            + " |"
        )
    lines += [
        "",
        "## Files",
        "",
        f"- episodes: `{result.episodes_dir}` (one MCAP per grasp; manifest `{result.episodes_dir / 'manifest.jsonl'}`); "
        f"the simulated sources in `{out / 'sources'}` keep only their truth sidecars unless `--keep-sources` "
        "(`vtlog export` rebuilds their images byte for byte from the episodes)",
        f"- replay: `{out / 'replay' / 'report.md'}`, decisions with `/replay/decision` in `{out / 'replay' / 'episodes'}`",
        f"- plots: {', '.join(f'`{p.relative_to(out)}`' for p in result.plots)}",
        f"- Rerun recording: `{result.recording}`"
        if result.recording
        else "- Rerun recording: not written (install vtlog[viz])",
        f"- Foxglove layout: `{result.foxglove_layout}`",
        "",
        "Open them:",
        "",
        f"    rerun {result.recording or out / 'demo.rrd'}",
        f"    # Foxglove: open {out / 'replay' / 'episodes'} files, then Layouts > Import {result.foxglove_layout}",
        "",
    ]
    return "\n".join(lines)
