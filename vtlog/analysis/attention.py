"""Attention rollout (Abnar & Zuidema 2020) for the transformer grasp models.

Rollout treats every attention layer, with its residual connection, as a row-stochastic
token-mixing matrix (A + I) / 2 (A = mean over heads) and multiplies them through the blocks;
the row of the output token then says how much each input token contributed to it.

TimeSformer (divided attention, CLS token): each block is temporal attention (patch location
n across the T frames) then spatial attention (the N patches of one frame plus a copy of the
CLS token; the CLS update is the mean of its per-frame updates). Both become transitions of
the joint space-time token set {CLS} + T x N: the temporal one leaves CLS alone; the spatial
one's CLS row is the mean over frames of the per-frame CLS rows. The block is their product
(spatial after temporal) and the relevance is the final CLS row.

ViViT (factorised dot-product attention, no CLS): the spatial and temporal heads read the same
input in parallel and their outputs, half of the heads each, are concatenated into one
projection with one residual around both. So a block is I/2 + (S + T)/4 with S and T the
head-averaged spatial and temporal transitions (equal weight per branch, as each holds half
the heads), and the relevance starts from the mean over all output tokens (the embedding is
their mean).

A model with the concept head decides from its tactile encoder's contact head, which reads every
output token on its own: there the rollout of a tactile sequence starts from the output tokens
weighted by their predicted contact (their share of the touch the decision reads), not evenly.

The relevance of the patches of a sequence, (T, N), gives a spatial map per frame (the
frame's patch relevances, normalised to sum 1 in that frame) and a temporal profile (the
relevance per frame, normalised to sum 1 over the frames). The CLS column (TimeSformer) is
not an image region and is dropped before normalising.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from einops import rearrange
from torch import Tensor
from tqdm import tqdm

from vtlog.atomic import save_figure_atomic, write_text_atomic
from vtlog.episode import Episode, EpisodeWriter, contract, find_episode_files, select_episodes
from vtlog.episode.finder import EpisodeFile
from vtlog.errors import VtlogError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.gelsight.depth import uncalibrated_contact
from vtlog.inputs.model_inputs import (
    SEQUENCE_NAMES,
    GraspInputs,
    inputs_for_model,
    modality_of,
    reference_frame,
    sensor_topic,
)
from vtlog.models import BlockAttention, GraspOutcomeModel, InputGeometry
from vtlog.models.checkpoint import CheckpointConfig, load_grasp_model
from vtlog.models.errors import CheckpointError
from vtlog.models.precision import PrecisionChoice, autocast_for, choose_precision
from vtlog.runtime import default_threads, torch_threads

ROLLOUT_FAMILIES = ("timesformer", "vivit")
OVERLAY_ALPHA = 0.45  # share of the heat colour in an overlay pixel


@dataclass(frozen=True)
class SequenceRollout:
    """Rollout of one sequence (e.g. 'pinch_tactile') of one episode."""

    sequence: str
    spatial: np.ndarray  # (T, grid_h, grid_w), each frame's map sums to 1
    temporal: np.ndarray  # (T,), sums to 1
    frame_indices: tuple[int, ...]  # positions of the selected frames in their phase's stream
    capture_ns: tuple[int, ...]


@dataclass
class EpisodeAttention:
    """The rollouts of every sequence of one episode and the files written for it."""

    episode: str
    episode_id: str
    sequences: dict[str, SequenceRollout]
    outputs: dict[str, str] = field(default_factory=dict)
    contact_ratios: dict[str, float | None] = field(default_factory=dict)
    """Per tactile sequence, `contact_mass_ratio` against the frames' own contact masks (the
    uncalibrated mask against the no-contact frame); None where no selected frame is in contact."""


@dataclass
class AttentionResult:
    """All episodes of an attention run."""

    checkpoint: str
    model: str
    episodes: list[EpisodeAttention]
    outputs: dict[str, str] = field(default_factory=dict)
    precision: str = "fp32"
    precision_reason: str = ""
    """Why `precision` (what --precision auto resolved to, or as asked)."""

    def mean_contact_ratio(self, sequence: str) -> float | None:
        """`contact_mass_ratio` of a tactile sequence, averaged over the episodes that have one."""
        values = [e.contact_ratios.get(sequence) for e in self.episodes]
        found = [v for v in values if v is not None]
        return float(np.mean(found)) if found else None


# -- rollout -----------------------------------------------------------------------------------
def residual_transition(weights: Tensor) -> Tensor:
    """Softmax weights (..., heads, q, k) -> head mean with the residual, (A + I) / 2, rows sum 1."""
    mean = weights.float().mean(dim=-3)
    eye = torch.eye(mean.shape[-1], dtype=mean.dtype, device=mean.device)
    mixed = (mean + eye) / 2
    return mixed / mixed.sum(dim=-1, keepdim=True)


def timesformer_rollout(blocks: Sequence[BlockAttention]) -> Tensor:
    """Patch relevance (B, T, N), summing to 1, of the CLS token through divided attention blocks.

    Propagates the CLS row of the rollout product backwards through the blocks (a vector times
    each block's structured transition) instead of forming the (1+TN)^2 matrices.
    """
    if not blocks:
        raise VtlogError("rollout needs at least one attention block")
    b, t, _, tokens, _ = blocks[0].spatial.shape
    n = tokens - 1
    r_cls = torch.ones(b)
    r_patch = torch.zeros(b, t, n)
    for block in reversed(blocks):
        spatial = residual_transition(block.spatial)  # (B, T, 1+N, 1+N)
        temporal = residual_transition(block.temporal)  # (B, N, T, T)
        # Spatial (applied last in the block, so first going backwards): the shared CLS row is
        # the mean of its per-frame rows, hence r_cls / T joins every frame.
        per_frame = torch.cat([(r_cls / t)[:, None, None].expand(b, t, 1), r_patch], dim=-1)
        per_frame = torch.einsum("btq,btqk->btk", per_frame, spatial)
        r_cls, r_patch = per_frame[..., 0].sum(dim=1), per_frame[..., 1:]
        # Temporal: the CLS token takes no part (identity row); patches mix across frames.
        r_patch = torch.einsum("btn,bntk->bkn", r_patch, temporal)
    return _normalised(r_patch)


def vivit_rollout(blocks: Sequence[BlockAttention], start: Tensor | None = None) -> Tensor:
    """Patch relevance (B, T, N), summing to 1, of the mean output token (or of the output tokens
    weighted by `start`, (B, T, N)) through factorised blocks: per block I/2 + (spatial +
    temporal)/4 (parallel branches, one residual)."""
    if not blocks:
        raise VtlogError("rollout needs at least one attention block")
    b, t, _, n, _ = blocks[0].spatial.shape
    relevance = torch.full((b, t, n), 1.0 / (t * n)) if start is None else _normalised(start.float())
    for block in reversed(blocks):
        spatial = block.spatial.float().mean(dim=2)  # (B, T, N, N)
        temporal = block.temporal.float().mean(dim=2)  # (B, N, T, T)
        through_space = torch.einsum("btq,btqk->btk", relevance, spatial)
        through_time = torch.einsum("btn,bntk->bkn", relevance, temporal)
        relevance = 0.5 * relevance + 0.25 * through_space + 0.25 * through_time
    return _normalised(relevance)


def _normalised(relevance: Tensor) -> Tensor:
    total = relevance.sum(dim=(1, 2), keepdim=True)
    return relevance / total.clamp_min(torch.finfo(relevance.dtype).tiny)


def rollout(family: str, blocks: Sequence[BlockAttention], start: Tensor | None = None) -> Tensor:
    """Patch relevance (B, T, N) for a model family; VtlogError for models without attention.
    `start`: the output tokens' weights (ViViT only; TimeSformer's output is its CLS token)."""
    if family == "timesformer":
        return timesformer_rollout(blocks)
    if family == "vivit":
        return vivit_rollout(blocks, start)
    raise VtlogError(
        f"attention rollout needs a transformer ({' or '.join(ROLLOUT_FAMILIES)}); "
        f"a {family} model has no attention weights to roll out"
    )


def split_relevance(relevance: np.ndarray, geometry: InputGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Relevance (T, N) -> spatial maps (T, grid_h, grid_w) normalised per frame, temporal (T,)."""
    per_frame = relevance.sum(axis=1)
    temporal = per_frame / per_frame.sum()
    grid_w, grid_h = geometry.grid
    # Token order is row-major over the patch grid (PatchEmbedding flattens (gh gw)).
    maps = rearrange(relevance, "t (gh gw) -> t gh gw", gh=grid_h, gw=grid_w)
    spatial = maps / np.maximum(per_frame, np.finfo(np.float64).tiny)[:, None, None]
    return spatial, temporal


def pixel_attention(spatial_map: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """A (grid_h, grid_w) map -> (H, W) attention mass per pixel (nearest: each patch's mass
    spread evenly over its pixels), so masses over pixel regions can be measured."""
    width, height = image_size
    grid_h, grid_w = spatial_map.shape
    ph, pw = height // grid_h, width // grid_w
    spread: np.ndarray = np.repeat(np.repeat(spatial_map, ph, axis=0), pw, axis=1) / (ph * pw)
    return spread


def episode_rollout(
    model: GraspOutcomeModel,
    episode: Episode,
    inputs: GraspInputs | None = None,
    *,
    contact_start: bool = True,
) -> dict[str, SequenceRollout]:
    """The rollout of every sequence the model reads, for one episode (`inputs`: the episode's
    model inputs where the caller has read them already). `contact_start` False rolls a concept
    ViViT's tactile sequences out from the mean output token too (module docstring)."""
    family = model.spec.family
    if family not in ROLLOUT_FAMILIES:
        rollout(family, [])  # raises the clear error
    if inputs is None:
        inputs = inputs_for_model(episode, model.spec)
    tensors = inputs.tensors(str(next(model.parameters()).device))
    with torch.inference_mode():
        _, attention = model.embed_with_attention(
            tensors["pinch_visual"],
            tensors["pinch_tactile"],
            tensors["slide_visual"],
            tensors["slide_tactile"],
        )
    starts = contact_starts(model, tensors) if contact_start else {}
    result: dict[str, SequenceRollout] = {}
    for name in SEQUENCE_NAMES:
        if name not in attention:
            continue
        geometry = model.spec.visual if name.endswith("visual") else model.spec.tactile
        relevance = rollout(family, attention[name], starts.get(name))[0].double().cpu().numpy()
        spatial, temporal = split_relevance(relevance, geometry)
        sequence = inputs.sequences[name]
        result[name] = SequenceRollout(name, spatial, temporal, sequence.frame_indices, sequence.capture_ns)
    return result


def contact_starts(model: GraspOutcomeModel, tensors: dict[str, Tensor | None]) -> dict[str, Tensor]:
    """Per tactile sequence of a concept ViViT, its output tokens' predicted contact (B, T, N): the
    rollout's starting weights (module docstring); empty for every other model."""
    encoder = model.tactile_encoder
    if not is_concept_head(model) or model.spec.family != "vivit" or encoder is None:
        return {}
    starts: dict[str, Tensor] = {}
    with torch.inference_mode():
        for name in ("pinch_tactile", "slide_tactile"):
            frames = tensors.get(name)
            if frames is None:
                continue
            probability = torch.sigmoid(model.contact_logits(encoder.encode_tokens(frames)[1]))
            starts[name] = probability.flatten(2)  # (B, T, gh * gw), row-major as the tokens
    return starts


def frame_contact_ratios(
    episode: Episode, inputs: GraspInputs, rollouts: dict[str, SequenceRollout], size: tuple[int, int]
) -> dict[str, float | None]:
    """`contact_mass_ratio` of each tactile rollout against its frames' own contact masks."""
    tactile = [name for name in rollouts if modality_of(name) == "tactile"]
    if not tactile:
        return {}
    try:
        reference = inputs.reference if inputs.reference is not None else reference_frame(episode, size)
    except VtlogError:
        return {}
    ratios: dict[str, float | None] = {}
    for name in tactile:
        masks = np.stack(
            [uncalibrated_contact(reference, frame).contact for frame in inputs.sequences[name].frames]
        )
        ratios[name] = contact_mass_ratio(rollouts[name].spatial, masks, size)
    return ratios


def is_concept_head(model: GraspOutcomeModel) -> bool:
    """Whether the model decides from its contact head (vtlog.models.heads.ConceptOutcomeHead)."""
    return model.spec.head == "concept"


def contact_mass_ratio(spatial: np.ndarray, masks: np.ndarray, image_size: tuple[int, int]) -> float | None:
    """How much more rollout mass lies inside the contact than its share of the frame: the mean over
    the frames in contact of the mass inside the mask, over the mean share of the frame the mask
    covers (1.0: no more than its area; uniform attention gives 1.0). Maps (T, gh, gw) summing to 1
    per frame, masks (T, H, W); None when no frame is in contact."""
    touched = [k for k in range(len(masks)) if masks[k].any()]
    if not touched:
        return None
    masses = [float(pixel_attention(spatial[k], image_size)[masks[k]].sum()) for k in touched]
    return float(np.mean(masses) / np.mean([masks[k].mean() for k in touched]))


# -- pictures ----------------------------------------------------------------------------------
def overlay(frame: np.ndarray, spatial_map: np.ndarray) -> np.ndarray:
    """RGB uint8 frame (H, W, 3) with the map (grid_h, grid_w) as a jet heat map blended on top
    (smoothly upsampled). The scale is fixed relative to uniform attention, on a log2 axis:
    uniform is mid (green), 4x uniform or more is red, 1/4 or less is blue, so a near-uniform
    map looks uniform instead of being stretched to its own extremes."""
    from matplotlib import colormaps

    height, width = frame.shape[:2]
    relative_grid = spatial_map.astype(np.float32) * spatial_map.size  # 1.0 = uniform
    relative = cv2.resize(relative_grid, (width, height), interpolation=cv2.INTER_CUBIC)
    heat = np.clip(0.5 + np.log2(np.maximum(relative, 1e-6)) / 4.0, 0.0, 1.0)
    colour = colormaps["jet"](heat)[..., :3] * 255.0
    blended = (1 - OVERLAY_ALPHA) * frame.astype(np.float32) + OVERLAY_ALPHA * colour
    overlay: np.ndarray = np.clip(np.rint(blended), 0, 255).astype(np.uint8)
    return overlay


def _png(image: np.ndarray) -> bytes:
    ok, buffer = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VtlogError("could not encode an attention overlay as PNG")
    return bytes(buffer.tobytes())


def attention_topic(sequence: str) -> str:
    """'/replay/attention/pinch_tactile' and so on."""
    return f"{contract.ATTENTION_PREFIX}{sequence}"


def write_overlay_episode(
    source: Path,
    target: Path,
    frames: dict[str, np.ndarray],
    rollouts: dict[str, SequenceRollout],
    *,
    overwrite: bool = False,
) -> Path:
    """A copy of `source` with `/replay/attention/<sequence>` PNG overlays at the frames' capture
    times, frame_id of the sensor (previous attention channels are replaced)."""
    episode = Episode.open(source)
    old = frozenset(t for t in episode.topics if t.startswith(contract.ATTENTION_PREFIX))
    target.parent.mkdir(parents=True, exist_ok=True)
    with EpisodeWriter(target, overwrite=overwrite) as writer:
        writer.copy_from(source, exclude_topics=old)
        for name, result in rollouts.items():
            frame_id = contract.FRAME_IDS[sensor_topic(modality_of(name))]
            for capture_ns, frame, spatial in zip(
                result.capture_ns, frames[name], result.spatial, strict=True
            ):
                writer.write_compressed_image(
                    attention_topic(name), _png(overlay(frame, spatial)),
                    image_format="png", frame_id=frame_id, capture_ns=capture_ns,
                )  # fmt: skip
    return target


def plot_grid(
    frames: dict[str, np.ndarray], rollouts: dict[str, SequenceRollout], path: Path, title: str
) -> None:
    """Overlays as a figure grid like the paper's: a row per sequence, a column per frame."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    names = list(rollouts)
    columns = max(len(rollouts[n].temporal) for n in names)
    figure, axes = plt.subplots(len(names), columns, figsize=(1.7 * columns, 1.55 * len(names) + 0.6),
                                squeeze=False)  # fmt: skip
    for row, name in enumerate(names):
        result = rollouts[name]
        for col in range(columns):
            ax = axes[row][col]
            ax.set_xticks([])
            ax.set_yticks([])
            if col >= len(result.temporal):
                ax.axis("off")
                continue
            ax.imshow(overlay(frames[name][col], result.spatial[col]))
            ax.set_title(f"frame {result.frame_indices[col]}  t={result.temporal[col]:.2f}", fontsize=7)
            if col == 0:
                ax.set_ylabel(name.replace("_", "\n"), fontsize=8)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    save_figure_atomic(figure, path, dpi=110)
    plt.close(figure)


def plot_temporal(episodes: Sequence[EpisodeAttention], path: Path, title: str) -> None:
    """Temporal weight per frame position, one line per sequence (mean over episodes; thin
    lines are the single episodes)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(7, 4))
    names = [n for n in SEQUENCE_NAMES if all(n in e.sequences for e in episodes)]
    colours = {name: f"C{i}" for i, name in enumerate(SEQUENCE_NAMES)}
    for name in names:
        profiles = np.array([e.sequences[name].temporal for e in episodes])
        x = np.arange(1, profiles.shape[1] + 1)
        if len(episodes) > 1:
            for profile in profiles:
                ax.plot(x, profile, color=colours[name], alpha=0.2, linewidth=0.8)
        ax.plot(x, profiles.mean(axis=0), marker="o", color=colours[name], label=name)
    count = profiles.shape[1] if names else 0
    ax.axhline(1 / max(count, 1), color="grey", linestyle="--", linewidth=0.8, label="uniform")
    ax.set(xlabel="selected frame (1 = first of the action)", ylabel="attention weight (sums to 1)",
           title=title)  # fmt: skip
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    save_figure_atomic(figure, path, dpi=110)
    plt.close(figure)


def write_temporal_csv(episodes: Sequence[EpisodeAttention], path: Path) -> None:
    """One line per (episode, sequence, frame): its temporal weight."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["episode", "episode_id", "sequence", "position", "frame_index", "capture_ns", "weight"])
    for item in episodes:
        for name, result in item.sequences.items():
            for position, (index, capture_ns, weight) in enumerate(
                zip(result.frame_indices, result.capture_ns, result.temporal, strict=True)
            ):
                writer.writerow(
                    [item.episode, item.episode_id, name, position, index, capture_ns, f"{weight:.6f}"]
                )
    write_text_atomic(path, buffer.getvalue())


# -- the run -----------------------------------------------------------------------------------
class AttentionWorker:
    """The model loaded once; per call, one episode's rollout, overlay copy and frame grid: the
    local loop's worker and, with --executor ray, each Ray actor's. `threads`: torch's intra-op
    threads per call (None: the idle CPUs when the worker is made, as training and noise)."""

    def __init__(
        self,
        checkpoint: Path,
        out_dir: Path,
        precision: PrecisionChoice,
        overwrite: bool,
        threads: int | None = None,
        loaded: tuple[GraspOutcomeModel, CheckpointConfig] | None = None,
    ) -> None:
        if loaded is None:
            loaded = load_grasp_model(checkpoint, "cpu")
            loaded[0].eval()
        self.model, self.config = loaded
        self.out_dir, self.precision, self.overwrite = out_dir, precision, overwrite
        # Measured once: sampling the idle CPUs takes 0.25 s, a tenth of an episode's rollout.
        self.threads = threads or default_threads()

    def run(self, found_file: EpisodeFile) -> EpisodeAttention:
        path, relative = found_file.path, found_file.relative
        episode = Episode.open(path)
        inputs = inputs_for_model(episode, self.model.spec)
        with torch_threads(self.threads), autocast_for(self.precision):
            rollouts = episode_rollout(self.model, episode, inputs)
        frames = inputs.frames
        item = EpisodeAttention(str(path), episode.episode_id, rollouts)
        item.contact_ratios = frame_contact_ratios(
            episode, inputs, rollouts, self.model.spec.tactile.image_size
        )
        target = write_overlay_episode(path, self.out_dir / "episodes" / relative, frames, rollouts,
                                       overwrite=self.overwrite)  # fmt: skip
        grid = self.out_dir / "grids" / relative.with_suffix(".png")
        family = self.config.spec.family
        plot_grid(frames, rollouts, grid, f"{family} attention rollout: {episode.episode_id}")
        item.outputs = {"episode": str(target), "grid": str(grid)}
        return item


def run_attention_analysis(
    data: Sequence[Path],
    *,
    checkpoint: Path,
    out_dir: Path,
    episodes: Sequence[str] = (),
    overwrite: bool = False,
    progress: bool = True,
    precision: str = "auto",
    executor: ExecutorChoice = LOCAL,
) -> AttentionResult:
    """Roll out the attention of every chosen episode; write overlay copies under
    OUT/episodes/, grids under OUT/grids/, OUT/attention_temporal.csv and .png. `precision`:
    auto (bf16 autocast where the CPU computes bf16 natively, else fp32), fp32 or bf16. With
    `executor` ray the episodes run on Ray actors (one per CPU of the cluster, the model loaded
    once per actor) that write into OUT, which must then be on a file system every node sees."""
    executor.check_available()
    choice = choose_precision(precision, "cpu")
    model, config = load_grasp_model(checkpoint, "cpu")
    model.eval()
    if config.spec.family not in ROLLOUT_FAMILIES:
        raise CheckpointError(
            f"is a {config.spec.family} model; attention rollout needs a transformer "
            f"({' or '.join(ROLLOUT_FAMILIES)}): train one with --model timesformer or --model vivit",
            path=checkpoint,
        )
    found = select_episodes(find_episode_files(data), episodes)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = out_dir / "attention_temporal.csv", out_dir / "attention_temporal.png"
    if not overwrite and (csv_path.exists() or png_path.exists()):
        raise VtlogError("already holds attention results; pass --force to replace them", path=out_dir)
    results: list[EpisodeAttention] = []
    bar = tqdm(total=len(found), desc="attention", unit="episode", disable=not progress)
    try:
        if executor.is_ray:
            from vtlog.executors import ray_actor_map, ray_session
            from vtlog.executors.ray_backend import cluster_cpus

            with ray_session(executor.ray_address):
                arguments = (checkpoint, out_dir, choice, overwrite, 1)
                for item in ray_actor_map(AttentionWorker, arguments, "run", found, actors=cluster_cpus()):
                    results.append(item)
                    bar.update()
        else:
            worker = AttentionWorker(checkpoint, out_dir, choice, overwrite, loaded=(model, config))
            for found_file in found:
                results.append(worker.run(found_file))
                bar.update()
    finally:
        bar.close()
    write_temporal_csv(results, csv_path)
    plot_temporal(results, png_path, f"{config.spec.family} temporal attention ({len(results)} episodes)")
    return AttentionResult(str(checkpoint), config.spec.family, results,
                           {"temporal_csv": str(csv_path), "temporal_png": str(png_path)},
                           choice.precision, f"asked: {choice.requested}; {choice.reason}")  # fmt: skip


__all__ = [
    "ROLLOUT_FAMILIES",
    "AttentionResult",
    "AttentionWorker",
    "EpisodeAttention",
    "SequenceRollout",
    "attention_topic",
    "episode_rollout",
    "overlay",
    "pixel_attention",
    "plot_grid",
    "plot_temporal",
    "residual_transition",
    "rollout",
    "run_attention_analysis",
    "split_relevance",
    "timesformer_rollout",
    "vivit_rollout",
    "write_overlay_episode",
    "write_temporal_csv",
]
