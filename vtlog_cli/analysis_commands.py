"""`vtlog noise` and `vtlog attention`: analyses of a trained grasp model on episodes."""

from __future__ import annotations

from pathlib import Path

import click

from vtlog.episode.contract import DEFAULT_THRESHOLDS
from vtlog_cli.errors import echo_warnings
from vtlog_cli.executor_options import executor_choice, executor_options

PRECISION_OPTION = click.option(
    "--precision", type=click.Choice(["auto", "fp32", "bf16"]), default="auto", show_default=True,
    help="auto: bf16 autocast where the CPU computes bf16 natively (AMX, AVX512-BF16), else fp32 "
    "(the model's own numbers); bf16 where it is emulated warns with the measured slowdown.",
)  # fmt: skip


@click.command()
@click.argument("data", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--checkpoint", required=True, type=click.Path(path_type=Path), help="Grasp checkpoint to analyse."
)
@click.option("--modality", type=click.Choice(["visual", "tactile", "both"]), default="both", show_default=True,
              help="Which frames get the noise (both: each in turn).")  # fmt: skip
@click.option("--sigma", "sigmas", default="20,50,100", show_default=True,
              help="Noise standard deviations in 0..255 pixel units, comma-separated.")  # fmt: skip
@click.option("--thresholds", default=DEFAULT_THRESHOLDS, show_default=True,
              help="Candidate thresholds: start:stop:step (inclusive) or a list 4,5,6.5.")  # fmt: skip
@click.option(
    "--repeats", type=int, default=10, show_default=True, help="Noisy predictions per (sigma, threshold)."
)
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed (same seed, same numbers).")
@click.option(
    "--episodes",
    "episodes",
    multiple=True,
    help="Only these episodes (file stem or relative path); repeatable.",
)
@click.option(
    "--frames-mcap", is_flag=True, help="Also write a copy of the first episode with the noisy frames."
)
@click.option(
    "--clip", is_flag=True,
    help="Clip the noisy frames to 0..255 (the paper's protocol). Not the default: clipping shifts the mean of "
    "dark camera frames, a change beyond the noise that overstates the camera's sensitivity.",
)  # fmt: skip
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(path_type=Path, file_okay=False))
@click.option("--force", is_flag=True, help="Replace results already in OUTPUT.")
@PRECISION_OPTION
@executor_options
def noise(
    data: tuple[Path, ...], checkpoint: Path, modality: str, sigmas: str, thresholds: str, repeats: int,
    seed: int, episodes: tuple[str, ...], frames_mcap: bool, clip: bool, out_dir: Path, force: bool,
    precision: str, executor: str, ray_address: str | None,
) -> None:  # fmt: skip
    """Noise sensitivity: how far Gaussian pixel noise moves the grasp model's logits."""
    from vtlog.analysis.noise import parse_modalities, parse_sigmas, run_noise_analysis
    from vtlog.models.precision import Bf16EmulatedWarning
    from vtlog.replay.rules import parse_thresholds

    with echo_warnings(Bf16EmulatedWarning):
        result = run_noise_analysis(
            list(data), checkpoint=checkpoint, out_dir=out_dir, modalities=parse_modalities(modality),
            sigmas=parse_sigmas(sigmas), thresholds=parse_thresholds(thresholds), repeats=repeats, seed=seed,
            episodes=episodes, frames_mcap=frames_mcap, overwrite=force, precision=precision,
            executor=executor_choice(executor, ray_address), clip=clip,
        )  # fmt: skip
    clipping = "clipped to 0..255" if result.clipped else "not clipped"
    click.echo(
        f"{len(result.episodes)} episodes, {repeats} repeats, thresholds {thresholds}, noise {clipping}"
    )
    click.echo(f"precision: {result.precision} ({result.precision_reason})")
    for name in result.modalities:
        for sigma in result.sigmas:
            click.echo(
                f"  {name:8s} sigma {sigma:6g}: difference {result.mean_difference(name, sigma):.4f} "
                f"({100 * result.mean_share(name, sigma):.1f}% of the clean logits)"
            )
    for kind, path in result.outputs.items():
        click.echo(f"{kind}: {path}")


@click.command()
@click.argument("data", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--checkpoint", required=True, type=click.Path(path_type=Path),
              help="TimeSformer or ViViT grasp checkpoint.")  # fmt: skip
@click.option(
    "--episodes",
    "episodes",
    multiple=True,
    help="Only these episodes (file stem or relative path); repeatable.",
)
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(path_type=Path, file_okay=False))
@click.option("--force", is_flag=True, help="Replace results already in OUTPUT.")
@PRECISION_OPTION
@executor_options
def attention(
    data: tuple[Path, ...],
    checkpoint: Path,
    episodes: tuple[str, ...],
    out_dir: Path,
    force: bool,
    precision: str,
    executor: str,
    ray_address: str | None,
) -> None:
    """Attention rollout: heat-map overlay channels, frame grids and temporal weights."""
    from vtlog.analysis.attention import run_attention_analysis
    from vtlog.models.precision import Bf16EmulatedWarning

    with echo_warnings(Bf16EmulatedWarning):
        result = run_attention_analysis(
            list(data),
            checkpoint=checkpoint,
            out_dir=out_dir,
            episodes=episodes,
            overwrite=force,
            precision=precision,
            executor=executor_choice(executor, ray_address),
        )
    click.echo(f"precision: {result.precision} ({result.precision_reason})")
    for item in result.episodes:
        profile = ", ".join(
            f"{n} first/last {r.temporal[0]:.2f}/{r.temporal[-1]:.2f}" for n, r in item.sequences.items()
        )
        click.echo(f"{item.episode_id}: {profile}")
        click.echo(f"  {item.outputs['episode']}  {item.outputs['grid']}")
    for name in ("pinch_tactile", "slide_tactile"):
        ratio = result.mean_contact_ratio(name)
        if ratio is not None:
            click.echo(
                f"{name}: rollout mass inside the frames' contact {ratio:.2f}x its area share (1.00: no more than "
                "its area)"
            )
    for kind, path in result.outputs.items():
        click.echo(f"{kind}: {path}")
