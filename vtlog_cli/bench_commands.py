"""`vtlog bench ...`: side-by-side benchmarks (the measurements live in `vtlog.benchmarks`)."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import click

from vtlog.models.presets import FAMILIES, HEADS, PRESET_NAMES
from vtlog.sim.writer import KINDS


@click.group()
def bench() -> None:
    """Benchmarks that measure vtlog against a baseline in the same run."""


@bench.command("io")
@click.option("--episodes", default=20, show_default=True, help="Episodes written and read per pass.")
@click.option("--frames", default=60, show_default=True, help="Frames per camera per episode.")
@click.option("--frame-kib", default=64, show_default=True, help="Size of each image payload (KiB).")
@click.option("--repeats", default=5, show_default=True, help="Passes per way; the median is reported.")
def bench_io(episodes: int, frames: int, frame_kib: int, repeats: int) -> None:
    """Write and read episodes with vtlog and with the raw mcap library; print MB/s and overhead."""
    from vtlog.benchmarks.episode_io import run_io_benchmark

    click.echo("vtlog bench io: the same payloads written and read by raw mcap and by vtlog's episode layer")
    result = run_io_benchmark(episodes=episodes, frames=frames, frame_kib=frame_kib, repeats=repeats)
    click.echo(result.table())
    click.echo("both ways fsync each file; vtlog also writes to a temporary file and renames it into place")
    click.echo("target: vtlog's layer costs at most 20% over raw mcap")


@bench.command("convert")
@click.argument("source", required=False, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--jobs", "-j", type=click.IntRange(min=1), default=2, show_default=True, help="Processes for both runs."
)
@click.option(
    "--episodes", type=click.IntRange(min=1), default=12, show_default=True,
    help="Fruit grasps to simulate when no SOURCE is given.",
)  # fmt: skip
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["li2018-slip", "gtlidar-fruit"]),
    help="Source format (default: detect).",
)
def bench_convert(source: Path | None, jobs: int, episodes: int, fmt: str | None) -> None:
    """Time `vtlog convert` against reading + decode-checking every source image.

    Both use JOBS processes, one episode per task. The source is read once untimed first,
    so both timed runs see a warm page cache. Without SOURCE a fruit dataset is simulated.
    """
    from converters.pipeline import convert_sources, read_and_check_sources
    from vtlog.benchmarks.conversion import run_conversion_benchmark
    from vtlog.errors import VtlogError

    def convert(sources: Sequence[Path], out: Path, *, jobs: int = 2, progress: bool = False) -> int:
        summary = convert_sources(sources, out, fmt, jobs=jobs, force=True, progress=progress)
        if not summary.ok:
            raise VtlogError(f"conversion failed: {summary.describe()}")
        return len(summary.converted)

    def count_images(sources: Sequence[Path], *, jobs: int = 2) -> int:
        return read_and_check_sources(sources, fmt, jobs=jobs)

    result = run_conversion_benchmark(convert, count_images, source, jobs=jobs, episodes=episodes)
    click.echo(result.table())


@bench.command("synth")
@click.option(
    "--kind", type=click.Choice([k for k in KINDS if k != "rosbag"]), default="fruit", show_default=True
)
@click.option("--episodes", default=12, show_default=True, type=click.IntRange(min=1))
@click.option("--jobs", default=2, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True)
@click.option("--repeats", default=3, show_default=True, type=click.IntRange(min=1), help="Interleaved runs.")
def bench_synth(kind: str, episodes: int, jobs: int, seed: int, repeats: int) -> None:
    """Time encoding pre-rendered frames and depth maps vs the full synth; print both and the ratio."""
    from vtlog.benchmarks.synth import run_synth_benchmark

    click.echo(
        "vtlog bench synth: (a) encode+write pre-rendered frames and depth maps, (b) full synth, same pool"
    )
    result = run_synth_benchmark(kind=kind, episodes=episodes, jobs=jobs, seed=seed, repeats=repeats)
    click.echo(result.table())


@bench.command("load")
@click.argument("source", required=False, type=click.Path(path_type=Path, exists=True, file_okay=False))
@click.option(
    "--episodes-dir", type=click.Path(path_type=Path, exists=True, file_okay=False), default=None,
    help="SOURCE already converted (else it is converted into a temporary folder).",
)  # fmt: skip
@click.option(
    "--episodes", default=12, show_default=True, help="Grasps to synthesize when no SOURCE is given."
)
@click.option("--epochs", default=3, show_default=True, help="Epochs per loader.")
@click.option("--workers", default=0, show_default=True, help="DataLoader worker processes.")
@click.option("--batch-size", default=4, show_default=True)
def bench_load(
    source: Path | None, episodes_dir: Path | None, episodes: int, epochs: int, workers: int, batch_size: int
) -> None:
    """Samples/s of a fruit dataset (SOURCE, gtlidar-fruit layout; synthesized if omitted): the
    reference's cv2.imread-per-sample loader and vtlog's episode dataset with its frame cache."""
    from converters.pipeline import convert_all
    from vtlog.benchmarks.loading import run_load_benchmark

    click.echo(
        "vtlog bench load: reference loader (cv2.imread of 32 PNGs per sample) vs vtlog (episodes + frame cache)"
    )
    result = run_load_benchmark(
        convert_all,
        source,
        episodes_dir,
        episodes=episodes,
        epochs=epochs,
        workers=workers,
        batch_size=batch_size,
    )
    click.echo(result.table())


@bench.command("decision")
@click.option("--preset", type=click.Choice(PRESET_NAMES), default="paper", show_default=True)
@click.option("--model", "family", type=click.Choice(FAMILIES), default="vivit", show_default=True)
@click.option("--episodes", type=click.IntRange(min=1), default=3, show_default=True, help="Timed episodes.")
@click.option("--repeats", type=click.IntRange(min=1), default=1, show_default=True, help="Timings each.")
@click.option(
    "--agreement-episodes", type=click.IntRange(min=1), default=100, show_default=True,
    help="Episodes for the bf16-vs-fp32 decision agreement (not timed).",
)  # fmt: skip
@click.option(
    "--dataset-episodes", type=click.IntRange(min=0), default=8, show_default=True,
    help="Simulated episodes for the whole-dataset replay rate (0: skip).",
)  # fmt: skip
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--precision", type=click.Choice(["auto", "fp32", "bf16"]), default="auto", show_default=True,
    help="What to resolve as `vtlog replay --precision` would (both precisions are timed; the report "
    "marks the one chosen and says why).",
)  # fmt: skip
@click.option(
    "--load", type=click.IntRange(min=0), default=0, show_default=True,
    help="Also time the ways with N busy competing processes started by the benchmark.",
)  # fmt: skip
@click.option(
    "--threads", type=click.IntRange(min=1), default=None,
    help="torch threads (default: the CPUs idle now, at most torch's default).",
)  # fmt: skip
@click.option(
    "--int8", "int8_episodes", type=click.IntRange(min=0), default=0, metavar="N",
    help="Also time dynamically quantised int8 encoders beside fp32 and count their decisions equal to "
    "fp32's on N episodes of their own (CPU; 100 shows whether 99% agree). Default 0: not measured.",
)  # fmt: skip
def bench_decision(
    preset: str, family: str, episodes: int, repeats: int, agreement_episodes: int, dataset_episodes: int,
    device: str, seed: int, precision: str, load: int, threads: int | None, int8_episodes: int,
) -> None:  # fmt: skip
    """Time a 13-candidate threshold decision: the reference way vs vtlog's way (fp32 and bf16),
    against this machine's measured limit; with --load, again under competing load."""
    from converters.pipeline import convert_all
    from vtlog.benchmarks.decision import format_report, run_decision_bench
    from vtlog.models.precision import Bf16EmulatedWarning
    from vtlog_cli.errors import echo_warnings

    with echo_warnings(Bf16EmulatedWarning):
        result = run_decision_bench(
            family,  # type: ignore[arg-type]
            preset, episodes=episodes, repeats=repeats, agreement_episodes=agreement_episodes, device=device,
            seed=seed, progress=lambda msg: click.echo(msg, err=True), dataset_episodes=dataset_episodes,
            convert=convert_all, precision=precision, load=load, threads=threads, int8_episodes=int8_episodes,
        )  # fmt: skip
    command = "vtlog " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    for line in format_report(result, command):
        click.echo(line)


@bench.command("learn")
@click.option("--seeds", default="0", show_default=True, help="Comma-separated seeds; one full run each.")
@click.option(
    "--episodes",
    type=click.IntRange(min=8),
    default=48,
    show_default=True,
    help="Seen-fruit grasps per seed.",
)
@click.option(
    "--unseen",
    type=click.IntRange(min=1),
    default=8,
    show_default=True,
    help="Unseen-fruit (kiwi) grasps per seed.",
)
@click.option("--epochs", type=click.IntRange(min=1), default=40, show_default=True,
              help="At most this many (the concept recipe stops early on its inner validation grasps).")  # fmt: skip
@click.option("--preset", type=click.Choice(list(PRESET_NAMES)), default="tiny", show_default=True)
@click.option("--model", "family", type=click.Choice(["vivit", "timesformer", "cnn_lstm"]), default="vivit",
              show_default=True)  # fmt: skip
@click.option("--head", type=click.Choice(list(HEADS)), default=HEADS[0], show_default=True)
@click.option("--split", type=click.Choice(["held-out", "leave-one-out"]), default="held-out", show_default=True,
              help="held-out: a quarter of the seen grasps is scored beside the unseen fruit; leave-one-out: "
              "every seen grasp trains and the unseen fruit alone is scored (the paper's kiwi experiment).")  # fmt: skip
@click.option("--object-loss", type=click.FloatRange(min=0), default=None,
              help="Weight of the auxiliary object-class loss in training [vtlog train's default].")  # fmt: skip
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="Torch threads in training [the idle CPUs]; 1 makes a seed's figures exactly reproducible.")  # fmt: skip
@click.option(
    "-o", "--output", "out_dir", type=click.Path(path_type=Path), default=None,
    help="Keep every seed's data, model and learn.json here [a temporary folder, removed].",
)  # fmt: skip
def bench_learn(
    seeds: str, episodes: int, unseen: int, epochs: int, preset: str, family: str, head: str, split: str,
    object_loss: float | None, threads: int | None, out_dir: Path | None,
) -> None:  # fmt: skip
    """The learned decision against a fixed threshold and a per-class table learned from the
    same training labels, a readout of the simulator's true parameters, and the hindsight
    ceilings: success over all grasps on a fixed simulated split, per seed."""
    import json
    import tempfile

    from converters.pipeline import convert_all
    from vtlog.atomic import write_text_atomic
    from vtlog.benchmarks.learning import LearnSettings, run_learning_bench

    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError as err:
        raise click.BadParameter(
            f"{seeds!r}: use comma-separated integers, e.g. 0,1,2", param_hint="--seeds"
        ) from err
    concept = head == "concept"  # the other heads keep the settings they were measured with before
    settings = LearnSettings(
        episodes=episodes, unseen_episodes=unseen, epochs=epochs, preset=preset, head=head,
        object_loss=object_loss, threads=threads, family=family, split=split,
        lr=1e-3 if concept else 3e-3, batch_size=8 if concept else 4,
    )  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="vtlog-bench-learn-") as scratch:
        root = out_dir or Path(scratch)
        result = run_learning_bench(root, convert_all, seeds=seed_list, settings=settings, echo=click.echo)
        if out_dir is not None:
            write_text_atomic(out_dir / "learn.json", json.dumps(result.to_json(), indent=2))
    click.echo("")
    click.echo(result.table())


@bench.command("scale")
@click.option(
    "--episodes", type=click.IntRange(min=1), default=8, show_default=True, help="Simulated grasps."
)
@click.option("--kind", type=click.Choice(["fruit", "rosbag"]), default="fruit", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--workers", default="1,2", show_default=True,
    help="Comma-separated worker counts, each timed locally and on Ray (a local Ray of the largest).",
)  # fmt: skip
@click.option(
    "--repeats", type=click.IntRange(min=1), default=1, show_default=True, help="Runs each; the best counts."
)
@click.option(
    "-o", "--output", "out_dir", type=click.Path(path_type=Path, file_okay=False), default=None,
    help="Keep the simulated data, every run's outputs and scale.json here [a temporary folder, removed].",
)  # fmt: skip
@click.option(
    "--json", "json_path", type=click.Path(path_type=Path, dir_okay=False), default=None,
    help="Where to write the report as JSON [OUT/scale.json with -o, else ./scale.json].",
)  # fmt: skip
def bench_scale(
    episodes: int,
    kind: str,
    seed: int,
    workers: str,
    repeats: int,
    out_dir: Path | None,
    json_path: Path | None,
) -> None:
    """Episodes/s of `convert` and `replay` on the local pool and on Ray at each worker count,
    side by side in one run on the same simulated data; Ray's start-up and its overhead per
    task and per actor call; whether every run's outputs equal the local one-worker run's."""
    import json
    from dataclasses import replace

    from converters.pipeline import convert_all
    from vtlog.atomic import write_text_atomic
    from vtlog.benchmarks.scale import run_scale_bench

    try:
        counts = sorted({int(w) for w in workers.split(",") if w.strip()})
    except ValueError as err:
        raise click.BadParameter(
            f"{workers!r}: use comma-separated integers, e.g. 1,2", param_hint="--workers"
        ) from err
    if not counts or counts[0] < 1:
        raise click.BadParameter(f"{workers!r}: worker counts are 1 or more", param_hint="--workers")
    result = run_scale_bench(
        convert_all, episodes=episodes, kind=kind, seed=seed, workers=counts, repeats=repeats, out=out_dir,
        progress=lambda msg: click.echo(msg, err=True),
    )  # fmt: skip
    result = replace(result, command="vtlog " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    target = json_path or (out_dir / "scale.json" if out_dir is not None else Path("scale.json"))
    write_text_atomic(target, json.dumps(result.to_json(), indent=2))
    for line in result.table():
        click.echo(line)
    click.echo(f"report: {target}")
