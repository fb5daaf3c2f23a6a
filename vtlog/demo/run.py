"""The demo run, step by step: simulate, convert, train, replay, noise, attention, viewers, report."""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtlog.analysis.attention import run_attention_analysis
from vtlog.analysis.noise import NoiseResult, run_noise_analysis
from vtlog.atomic import write_text_atomic
from vtlog.demo.plan import SEEN, UNSEEN, DemoPlan, DemoResult, seen_and_unseen
from vtlog.demo.report import report_markdown
from vtlog.episode import contract, find_episode_files
from vtlog.episode.conversion import ConvertSources
from vtlog.errors import VtlogError
from vtlog.models.checkpoint import read_checkpoint_config
from vtlog.replay.engine import ReplayResult, replay_episodes
from vtlog.replay.report import (
    ReplaySummary,
    group_paired_figures,
    group_policy_scores,
    load_truth,
    write_report,
)
from vtlog.replay.rules import DEFAULT_RULE, parse_thresholds
from vtlog.runtime import torch_threads
from vtlog.sim import SynthReport, synthesize
from vtlog.sim.truth import prune_to_truth
from vtlog.training.evaluate import evaluate_checkpoint
from vtlog.training.train import TrainConfig, TrainResult, train
from vtlog.viz.foxglove_layout import write_foxglove_layout
from vtlog.viz.threshold_histogram import load_chosen_thresholds, plot_threshold_histogram

REPLAY_COPIES = 2
"""Replayed episodes that get an annotated copy (the first ones: the viewers' and attention's);
each copy holds every frame again (~21 MB), and the report lists every decision without them."""


def _step(result: DemoResult, name: str, echo: Callable[[str], None]) -> Callable[[], None]:
    echo(f"[demo] {name} ...")
    start = time.perf_counter()

    def done() -> None:
        result.step_seconds[name] = time.perf_counter() - start
        echo(f"[demo] {name}: {result.step_seconds[name]:.1f} s")

    return done


@contextlib.contextmanager
def _idle_threads() -> Iterator[None]:
    """torch's intra-op threads capped at the idle CPUs for the block (as `train` does), restored
    after: on a shared machine, OpenMP threads beyond them spin at barriers."""
    with torch_threads():
        yield


@dataclass
class _Sources:
    """The simulated source folders of a demo run."""

    fruit: SynthReport
    unseen: SynthReport
    bags: SynthReport

    @property
    def folders(self) -> list[Path]:
        return [self.fruit.out_dir, self.unseen.out_dir, self.bags.out_dir]


def _simulate(sources: Path, plan: DemoPlan, seed: int, jobs: int, progress: bool) -> _Sources:
    fruit = synthesize("fruit", sources / "fruit", episodes=plan.fruit_episodes, classes=list(SEEN), seed=seed,
                       jobs=jobs, progress=progress, camera_reduction=plan.camera_reduction)  # fmt: skip
    unseen = synthesize("fruit", sources / UNSEEN, episodes=plan.unseen_episodes, classes=[UNSEEN], seed=seed + 1,
                        jobs=jobs, progress=progress, camera_reduction=plan.camera_reduction)  # fmt: skip
    # One ROS 2 bag: the default pair would convert the same grasps twice, and the ROS 1 bag's raw
    # camera frames make its episodes 40 MB each against 7 MB from the ROS 2 bag's JPEGs.
    bags = synthesize("rosbag", sources / "bags", episodes=plan.bag_grasps, classes=list(SEEN), seed=seed + 2,
                      jobs=jobs, progress=progress, bag_format="ros2")  # fmt: skip
    return _Sources(fruit, unseen, bags)


def _train(
    result: DemoResult, plan: DemoPlan, fruit_episodes: Path, unseen_episodes: Path, seed: int, progress: bool,
    echo: Callable[[str], None],
) -> tuple[TrainResult, Path, float, float]:  # fmt: skip
    """Train the demo's ViViT on the seen fruits; (training result, checkpoint, held-out and unseen accuracy)."""
    run_dir = result.out_dir / "training"
    cache = result.out_dir / ".frame-cache"
    trained = train(
        TrainConfig(task="grasp", family="vivit", data_dir=fruit_episodes, run_dir=run_dir, preset=plan.preset,
                    split="ratio:3:1", epochs=plan.epochs, lr=plan.lr, batch_size=plan.batch_size, seed=seed,
                    cache_dir=cache, progress=progress, register=False),
        echo=lambda line: echo(f"    {line}"),
    )  # fmt: skip
    # The concept recipe stops on its inner validation grasps (part of the training fruits): its
    # best checkpoint. The held-out grasps were never used to choose anything.
    split = trained.splits[0]
    checkpoint = split.best if read_checkpoint_config(split.best).spec.head == "concept" else split.last
    with _idle_threads():
        seen = evaluate_checkpoint(checkpoint, fruit_episodes, cache_dir=cache)
        unseen = evaluate_checkpoint(checkpoint, unseen_episodes, split="all", cache_dir=cache)
    # The cache is keyed by these episodes' paths and mtimes, so nothing after the demo can use it.
    shutil.rmtree(cache, ignore_errors=True)
    result.plots += sorted(run_dir.glob("*.png"))
    return trained, checkpoint, seen.accuracy, unseen.accuracy


def _replay(
    result: DemoResult, checkpoint: Path, held_out: list[Path], others: list[Path], jobs: int, progress: bool
) -> tuple[ReplayResult, ReplaySummary]:
    replay_dir = result.out_dir / "replay"
    episodes = [*held_out, *others]
    # Annotated copies only of the episodes the viewers show: a copy holds every frame again
    # (~21 MB a fruit episode), and the report lists every decision without them.
    replay = replay_episodes(episodes, model=str(checkpoint), out_dir=replay_dir,
                             thresholds=parse_thresholds(contract.DEFAULT_THRESHOLDS), rule=DEFAULT_RULE,
                             progress=progress, copies=episodes[:REPLAY_COPIES], jobs=jobs)  # fmt: skip
    summary = write_report(replay, replay_dir)
    result.plots.append(
        plot_threshold_histogram(load_chosen_thresholds(replay_dir), replay_dir / "thresholds.png")
    )
    return replay, summary


def _analyses(
    result: DemoResult, plan: DemoPlan, checkpoint: Path, held_out: list[Path], replay: ReplayResult, seed: int,
    progress: bool, echo: Callable[[str], None],
) -> NoiseResult:  # fmt: skip
    """Noise sensitivity, attention rollout and the viewers' files; returns the noise result."""
    done = _step(result, "noise sensitivity (visual vs tactile, sigma 20/50/100)", echo)
    noise = run_noise_analysis(held_out[: plan.noise_episodes], checkpoint=checkpoint,
                               out_dir=result.out_dir / "noise", modalities=["visual", "tactile"],
                               thresholds=parse_thresholds(contract.DEFAULT_THRESHOLDS),
                               repeats=plan.noise_repeats, seed=seed, progress=progress)  # fmt: skip
    result.plots += [Path(p) for p in noise.outputs.values() if str(p).endswith(".png")]
    done()
    done = _step(result, "attention rollout", echo)
    attention_inputs = [Path(r.output) for r in replay.episodes[: plan.attention_episodes] if r.output]
    attention = run_attention_analysis(attention_inputs, checkpoint=checkpoint, out_dir=result.out_dir / "attention",
                                       progress=progress)  # fmt: skip
    result.plots += [Path(p) for p in attention.outputs.values() if str(p).endswith(".png")]
    done()
    done = _step(result, "Rerun recording and Foxglove layout", echo)
    _views(result, attention_inputs, progress, echo)
    done()
    return noise


CONTACT_DEPTH_PX = 0.05
"""The simulator's true contact region: where its depth map is deeper than this."""


def attention_in_true_contact(
    checkpoint: Path, episodes: list[Path], source_dir: Path
) -> dict[str, dict[str, float | None]]:
    """Per tactile sequence, the rollout's mass inside the simulator's true contact region over that
    region's share of the frame (`vtlog.analysis.attention.contact_mass_ratio`), averaged over
    `episodes` (those of `source_dir`'s truth): as replay's rollout starts (`contact`: from the
    tokens the decision reads, for a concept model) and from the mean output token (`mean`)."""
    from vtlog.analysis.attention import contact_mass_ratio, episode_rollout
    from vtlog.episode import Episode
    from vtlog.models.checkpoint import load_grasp_model
    from vtlog.sim import read_depth_maps, read_truth

    model, config = load_grasp_model(checkpoint)
    model.eval()
    truth = read_truth(source_dir)["episodes"]
    found: dict[str, dict[str, list[float]]] = {"contact": {}, "mean": {}}
    for path in episodes:
        episode = Episode.open(path)
        record = truth.get(episode.info.get("source", ""))
        if record is None:
            continue
        depth = read_depth_maps(source_dir, record)
        for start, contact_start in (("contact", True), ("mean", False)):
            for name, result in episode_rollout(model, episode, contact_start=contact_start).items():
                if not name.endswith("tactile"):
                    continue
                masks = depth[f"{name.split('_')[0]}_depth"][list(result.frame_indices)] > CONTACT_DEPTH_PX
                ratio = contact_mass_ratio(result.spatial, masks, config.spec.tactile.image_size)
                if ratio is not None:
                    found[start].setdefault(name, []).append(ratio)
    return {
        start: {name: float(sum(values) / len(values)) for name, values in per_name.items()}
        for start, per_name in found.items()
    }


def _views(
    result: DemoResult, attention_inputs: list[Path], progress: bool, echo: Callable[[str], None]
) -> None:
    write_foxglove_layout(result.foxglove_layout)
    try:
        from vtlog.viz.rerun_recording import write_recording

        overlays = sorted((result.out_dir / "attention" / "episodes").rglob("*.mcap"))
        shown = overlays or attention_inputs
        result.recording = write_recording(shown, save=result.out_dir / "demo.rrd", progress=progress).output
    except VtlogError as err:  # rerun is the optional `viz` extra; the rest of the demo stands without it
        echo(f"[demo] skipped the Rerun recording: {err}")


def run_demo(
    out_dir: Path, convert: ConvertSources, *, quick: bool = False, seed: int = 0, jobs: int = 2,
    force: bool = False, keep_sources: bool = False, echo: Callable[[str], None] = print, progress: bool = True,
) -> DemoResult:  # fmt: skip
    """Run the whole demo into `out_dir` (refused if it exists and is not empty, unless `force`);
    `convert` is the conversion pipeline (`converters.pipeline.convert_all`)."""
    plan = DemoPlan.for_mode(quick)
    if out_dir.exists() and any(out_dir.iterdir()):
        if not force:
            raise VtlogError("exists and is not empty; pass --force to replace it", path=out_dir)
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes_dir = out_dir / "episodes"
    result = DemoResult(out_dir, out_dir / "report.md", None, out_dir / "foxglove_layout.json", episodes_dir)
    started = time.perf_counter()

    done = _step(
        result,
        f"simulate {plan.fruit_episodes} grasps of {', '.join(SEEN)}, {plan.unseen_episodes} of {UNSEEN} "
        f"and a ROS bag of {plan.bag_grasps}",
        echo,
    )
    sources = _simulate(out_dir / "sources", plan, seed, jobs, progress)
    done()

    done = _step(result, "convert to episode MCAP files", echo)
    convert(sources.folders, episodes_dir, jobs=jobs, progress=progress)
    if not keep_sources:
        # The episodes hold every source byte (`vtlog export` rebuilds the folders), so the
        # simulated sources would only double the disk use; keep their truth sidecars.
        for folder in sources.folders:
            prune_to_truth(folder)
    done()

    done = _step(result, f"train a {plan.preset} ViViT on {', '.join(SEEN)} ({plan.epochs} epochs)", echo)
    fruit_episodes = episodes_dir / sources.fruit.out_dir.name
    unseen_dir = episodes_dir / sources.unseen.out_dir.name
    trained, checkpoint, seen_accuracy, unseen_accuracy = _train(
        result, plan, fruit_episodes, unseen_dir, seed, progress, echo
    )
    done()

    done = _step(
        result,
        f"replay the safe-force decision on held-out grasps, the unseen {UNSEEN} and the bag's grasps",
        echo,
    )
    test_names = read_checkpoint_config(checkpoint).training.get("test_episodes", [])
    held_out = [fruit_episodes / name for name in test_names]
    others = [f.path for f in find_episode_files([unseen_dir, episodes_dir / sources.bags.out_dir.name])]
    # In `jobs` processes: decoding each episode's frames is most of a replay, one core's work
    # (17 quick-demo episodes: 10.1-11.4 s in one process, 5.1-6.2 s in two; same decisions).
    replay, summary = _replay(result, checkpoint, held_out, others, jobs, progress)
    echo(f"    decision rule: {replay.rule} ({_rule_note(replay.rule)})")
    done()

    noise = _analyses(result, plan, checkpoint, held_out, replay, seed, progress, echo)
    done = _step(result, "attention inside the simulator's true contact region", echo)
    with _idle_threads():
        in_contact = attention_in_true_contact(
            checkpoint, held_out[: plan.contact_episodes], sources.fruit.out_dir
        )
    done()
    result.figures = _figures(
        trained, seen_accuracy, unseen_accuracy, summary, replay, noise, time.perf_counter() - started
    )
    result.figures["attention_in_contact"] = in_contact
    result.figures["contact_episodes"] = min(plan.contact_episodes, len(held_out))
    result.figures["decision_rule"] = replay.rule
    result.figures["noise_clipped"] = noise.clipped
    result.figures["replay_processes"] = jobs
    groups = seen_and_unseen(replay.episodes, {str(path) for path in held_out})
    truth = load_truth(replay.episodes)
    result.figures["policies"] = group_policy_scores(replay, groups, truth)
    result.figures["paired"] = group_paired_figures(replay, groups, truth)
    write_text_atomic(result.report, report_markdown(result, plan, quick))
    write_text_atomic(out_dir / "figures.json", json.dumps(result.figures, indent=2, default=str))
    return result


def _rule_note(rule: str) -> str:
    return (
        "the network's own interval, read from the touch its contact head sees and the class its object head sees"
        if rule == "interval"
        else "the interval read from the pinch's GelSight contact patch"
        if rule == "tactile"
        else "as asked"
    )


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
        "policies_all_replayed": overall.get("policies"),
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
