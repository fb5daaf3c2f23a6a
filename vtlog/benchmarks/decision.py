"""The threshold-decision benchmark: the reference way vs vtlog's way, same weights, same inputs.

Reference way (as the paper's code does it): for each of the 13 candidate thresholds 4..16
the whole network runs again, with the reference's explicit softmax attention, in fp32.
vtlog's way (`vtlog.models.inference.InferenceModel`, as `vtlog replay` runs it): the four
sequence embeddings are computed once per episode (fused attention, no reshape copies) and
all 13 candidates are scored in one batched call of the small head; with fp32 encoders, and
with bf16 encoder weights and activations (fusion and head in fp32). For comparison, the
model's own `embed` under bf16 autocast is timed too. Decisions use `vtlog.replay.rules.paper_rule`.

Random weights give near-constant predictions (every candidate 'safe', or none), which
would make decision agreement meaningless; so episodes get varied brightness and
contrast, and the head's output bias is calibrated once (before any timing, for all ways
alike) so that the three classes are predicted about equally often over all candidates.

Beside the speed-ups, the run measures this machine's own limit (`vtlog.benchmarks.machine`:
CPU, threads, load, large-matmul GFLOP/s per precision, the FLOPs of one decision) and gives
each way's time as a multiple of it; it says what `--precision auto` resolves to here and why;
threads are chosen from the CPUs idle now (`vtlog.runtime.decision_threads`); with `load` > 0
the ways are timed again while that many busy processes compete (`competitor.competing_load`).

Timings are repeatable only with a controlled allocator: glibc's default malloc returns
activation buffers to the OS after each forward and faults them in again, so the benchmark
raises glibc's thresholds first (`vtlog.runtime.tune_allocator`), as replay and training do.
"""

from __future__ import annotations

import statistics
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import torch
from torch import Tensor

from vtlog.benchmarks.competitor import competing_load
from vtlog.benchmarks.machine import PEAK_MATMUL_SIZE, MachineLimit, load_average, measure_machine
from vtlog.benchmarks.quantised import Int8Trial, int8_lines, measure_int8
from vtlog.episode import contract
from vtlog.episode.conversion import ConvertSources
from vtlog.models import GraspOutcomeModel, build_grasp_model
from vtlog.models.heads import GraspOutcomeHead
from vtlog.models.inference import InferenceModel
from vtlog.models.precision import Bf16EmulatedWarning, PrecisionChoice, choose_precision
from vtlog.models.presets import GRASP_CLASS_NAMES, Family
from vtlog.replay.engine import ROUNDING_CALIBRATION_EPISODES
from vtlog.replay.rules import paper_rule, parse_thresholds, same_decision
from vtlog.runtime import decision_threads, idle_cpus_now, tune_allocator

CANDIDATE_THRESHOLDS: tuple[float, ...] = tuple(
    float(t) for t in parse_thresholds(contract.DEFAULT_THRESHOLDS)
)

Episode = tuple[Tensor, Tensor, Tensor, Tensor]

FAST_TIMINGS = 5
"""Timings of each fast way per reference timing."""


def decide(logits: Tensor, thresholds: Sequence[float]) -> float | None:
    """The library's paper rule on one episode's logits (K, 3): the threshold, or None."""
    probabilities = torch.softmax(logits.float(), dim=-1).cpu().numpy()
    return paper_rule(np.asarray(thresholds, dtype=np.float64), probabilities).threshold


INT8_SEED_OFFSET = 1000
"""The int8 trial's episode i has seed + 1000 + i: none of the timed, agreement or calibration
episodes (seeds seed, seed + 1, seed + 2)."""


def make_episodes(model: GraspOutcomeModel, count: int, seed: int, device: str) -> list[Episode]:
    """Random raw-pixel episodes (batch 1) with per-sequence brightness and contrast, so embeddings differ."""
    g = torch.Generator().manual_seed(seed)
    spec = model.spec
    out: list[Episode] = []
    for _ in range(count):
        sequences = []
        for geometry in (spec.visual, spec.tactile, spec.visual, spec.tactile):
            w, h = geometry.image_size
            level = 30 + 190 * torch.rand(1, generator=g)
            contrast = 5 + 75 * torch.rand(1, generator=g)
            frames = level + contrast * torch.randn(1, spec.num_frames, 3, h, w, generator=g)
            sequences.append(frames.clamp(0, 255).to(device))
        out.append((sequences[0], sequences[1], sequences[2], sequences[3]))
    return out


def _inputs(
    model: GraspOutcomeModel, episode: Episode
) -> tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None]:
    pv, pt, sv, st = episode
    visual, tactile = model.spec.uses_visual, model.spec.uses_tactile
    return (pv if visual else None, pt if tactile else None, sv if visual else None, st if tactile else None)


def reference_scores(model: GraspOutcomeModel, episode: Episode, thresholds: Tensor) -> Tensor:
    """The reference way: the whole network for every candidate -> logits (K, 3)."""
    inputs = _inputs(model, episode)
    rows = []
    for t in thresholds:
        # The reference computes attention explicitly (softmax of q k^T); cnn_lstm has none.
        if model.spec.family == "cnn_lstm":
            fused = model.embed(*inputs)
        else:
            fused, _ = model.embed_with_attention(*inputs)
        rows.append(model.score_thresholds(fused, t.reshape(1, 1))[0, 0])
    return torch.stack(rows)


def recompute_scores(model: GraspOutcomeModel, episode: Episode, thresholds: Tensor) -> Tensor:
    """The reference's recompute-per-candidate pattern with vtlog's fused attention -> (K, 3)."""
    inputs = _inputs(model, episode)
    return torch.stack([model(*inputs, t.reshape(1))[0] for t in thresholds])


def vtlog_scores(fast: InferenceModel, episode: Episode, thresholds: Tensor) -> Tensor:
    """vtlog's way: embed once, all candidates in one head call -> logits (K, 3)."""
    fused = fast.embed(*_inputs(fast.model, episode))
    return fast.score_thresholds(fused, thresholds)[0]


def autocast_scores(model: GraspOutcomeModel, episode: Episode, thresholds: Tensor) -> Tensor:
    """The model's own embed under bf16 autocast, all candidates in one head call -> logits (K, 3)."""
    with torch.autocast(device_type=thresholds.device.type, dtype=torch.bfloat16):
        fused = model.embed(*_inputs(model, episode))
        return model.score_thresholds(fused, thresholds)[0]


def calibrate_head(model: GraspOutcomeModel, fused: Tensor, thresholds: Tensor) -> dict[str, float]:
    """Shift the output bias so each class wins about equally often; returns the class mix
    (the paper's head: the bench measures the paper's model)."""
    if not isinstance(model.head, GraspOutcomeHead):
        raise TypeError("calibrate_head shifts the paper head's output bias; this model has another head")
    with torch.inference_mode():
        logits = model.score_thresholds(fused, thresholds)
    with torch.no_grad():
        bias = model.head.out.bias
        # Centre each class's logits over all (episode, candidate) pairs: no class dominates.
        bias.sub_(logits.float().mean(dim=(0, 1)).to(bias.dtype))
    with torch.inference_mode():
        classes = model.score_thresholds(fused, thresholds).argmax(-1).flatten()
    return {name: float((classes == i).float().mean()) for i, name in enumerate(GRASP_CLASS_NAMES)}


@dataclass(frozen=True)
class DatasetReplayRate:
    """`vtlog replay` over a whole (simulated) dataset with the benchmark's model."""

    episodes: int
    fp32_episodes_per_s: float
    bf16_episodes_per_s: float


def dataset_replay_rate(
    model: GraspOutcomeModel, episodes: int, seed: int, convert: ConvertSources
) -> DatasetReplayRate:
    """Episodes per second of a whole-dataset `vtlog replay` (one process, the paper rule), fp32
    and bf16, everything included: reading and decoding the frames, resizing, the decision,
    writing each episode's annotated copy and the report. The data are simulated fruit grasps
    (`vtlog synth` + `vtlog convert`), the model is the benchmark's (calibrated) one."""
    import shutil
    import tempfile
    from pathlib import Path

    from vtlog.models import save_checkpoint
    from vtlog.replay.engine import replay_episodes
    from vtlog.sim import synthesize

    work = Path(tempfile.mkdtemp(prefix="vtlog-bench-replay-"))
    try:
        synthesize("fruit", work / "sim", episodes=episodes, seed=seed, jobs=2, progress=False)
        convert([work / "sim"], work / "episodes", jobs=2)
        save_checkpoint(model, None, work / "model")
        rates: dict[str, float] = {}
        for precision in ("fp32", "bf16"):
            with warnings.catch_warnings():
                # Both precisions are measured on purpose; the report says which one auto picks.
                warnings.simplefilter("ignore", Bf16EmulatedWarning)
                result = replay_episodes(
                    [work / "episodes"],
                    model=model.spec.family,
                    checkpoint=str(work / "model"),
                    out_dir=work / f"replay-{precision}",
                    thresholds=np.asarray(CANDIDATE_THRESHOLDS),
                    rule="paper",
                    precision=precision,
                    jobs=1,
                    progress=False,
                )
            if result.failures:
                raise RuntimeError(f"bench replay failed on {result.failures[0]}")
            rates[precision] = len(result.episodes) / result.wall_s
        return DatasetReplayRate(episodes, rates["fp32"], rates["bf16"])
    finally:
        shutil.rmtree(work, ignore_errors=True)


@dataclass(frozen=True)
class LoadedTimings:
    """The ways timed again while `processes` busy processes compete for the CPUs."""

    processes: int
    threads: int
    idle_cpus: float | None
    """CPUs idle just before the timings (what the thread count was chosen from)."""
    load_1min: float
    reference_s: float
    vtlog_fp32_s: float
    vtlog_bf16_s: float
    autocast_bf16_s: float


@dataclass(frozen=True)
class DecisionBenchResult:
    """Everything `vtlog bench decision` reports."""

    family: str
    preset: str
    depth: int
    embed_dim: int
    num_heads: int
    device: str
    threads: int
    allocator_controlled: bool
    timed_episodes: int
    repeats: int
    agreement_episodes: int
    reference_s: float
    recompute_sdpa_s: float
    vtlog_fp32_s: float
    vtlog_bf16_s: float
    autocast_bf16_s: float
    max_diff_fp32: float
    max_diff_bf16: float
    agree_fp32: int
    agree_bf16_timed: int
    agree_bf16: int
    agree_bf16_nearest: int
    """bf16 vs fp32 decisions with the weights rounded to the nearest bf16 value instead."""
    max_diff_bf16_nearest: float
    max_diff_bf16_agreement: float
    """Largest |bf16 - fp32 logit| over the agreement episodes (calibrated rounding)."""
    rounding_calibration_s: float
    class_mix: dict[str, float]
    no_decision: int
    distinct_decisions: int
    dataset: DatasetReplayRate | None = None
    precision: PrecisionChoice | None = None
    """What `--precision` (auto by default) chose on this machine, and why."""
    machine: MachineLimit | None = None
    """The machine's measured limit for one decision."""
    loaded: LoadedTimings | None = None
    """The same timings again with `--load N` busy competing processes."""
    int8: Int8Trial | None = None
    """Dynamic int8 encoders measured beside fp32 (`--int8`)."""

    @property
    def speedup_fp32(self) -> float:
        """Reference latency over vtlog fp32 latency."""
        return self.reference_s / self.vtlog_fp32_s

    @property
    def speedup_bf16(self) -> float:
        """Reference latency over vtlog bf16 latency."""
        return self.reference_s / self.vtlog_bf16_s


def _timed(fn: Callable[[], Tensor], device: str) -> tuple[float, Tensor]:
    if device == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    out = fn()
    if device == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start, out


@dataclass
class _Ways:
    """The benchmark's model and its fast inference ways (sharing the model's head)."""

    model: GraspOutcomeModel
    fast32: InferenceModel
    fast16: InferenceModel
    nearest16: InferenceModel
    rounding_s: float


def _build_ways(family: Family, preset: str, device: str, seed: int, say: Callable[[str], None]) -> _Ways:
    torch.manual_seed(seed)
    model = build_grasp_model(family, preset).eval().to(device)
    # Built before the head's bias calibration: they share the head, so they see its calibrated bias.
    fast32 = InferenceModel(model, "fp32")
    # bf16 weights rounded with error feedback on episodes of their own (neither timed nor
    # compared), as `vtlog replay --precision bf16` does on its first episodes; the plain
    # nearest rounding is kept for comparison.
    say(f"rounding the bf16 weights with error feedback on {ROUNDING_CALIBRATION_EPISODES} other episodes")
    calibration = make_episodes(model, ROUNDING_CALIBRATION_EPISODES, seed + 2, device)
    started = time.perf_counter()
    fast16 = InferenceModel(model, "bf16", [_inputs(model, e) for e in calibration])
    rounding_s = time.perf_counter() - started
    return _Ways(model, fast32, fast16, InferenceModel(model, "bf16"), rounding_s)


@dataclass
class _Timings:
    reference: list[float] = field(default_factory=list)
    recompute: list[float] = field(default_factory=list)
    fp32: list[float] = field(default_factory=list)
    bf16: list[float] = field(default_factory=list)
    autocast: list[float] = field(default_factory=list)
    max_diff_fp32: float = 0.0
    max_diff_bf16: float = 0.0
    agree_fp32: int = 0
    agree_bf16: int = 0


def _time_ways(
    ways: _Ways,
    timed: list[Episode],
    thresholds: Tensor,
    repeats: int,
    device: str,
    say: Callable[[str], None],
) -> _Timings:
    """Every way on every timed episode, interleaved; their logits compared with the reference's."""
    model, fast32, fast16 = ways.model, ways.fast32, ways.fast16
    result = _Timings()
    with torch.inference_mode():
        # Warm-up: first calls allocate buffers and pick kernels.
        reference_scores(model, timed[0], thresholds)
        for fast in (fast32, fast16):
            vtlog_scores(fast, timed[0], thresholds)
        autocast_scores(model, timed[0], thresholds)
        for i, episode in enumerate(timed):
            say(
                f"episode {i + 1}/{len(timed)}: "
                f"{repeats} x (reference, recompute-SDPA, {FAST_TIMINGS} x (vtlog fp32, vtlog bf16, bf16 autocast))"
            )
            for _ in range(repeats):
                t_ref, ref = _timed(partial(reference_scores, model, episode, thresholds), device)
                t_rec, _ = _timed(partial(recompute_scores, model, episode, thresholds), device)
                result.reference.append(t_ref)
                result.recompute.append(t_rec)
                # The fast ways are timed more often, interleaved, so one stall of the machine
                # does not decide their median.
                for _ in range(FAST_TIMINGS):
                    t32, out32 = _timed(partial(vtlog_scores, fast32, episode, thresholds), device)
                    t16, out16 = _timed(partial(vtlog_scores, fast16, episode, thresholds), device)
                    t_ac, _ = _timed(partial(autocast_scores, model, episode, thresholds), device)
                    result.fp32.append(t32)
                    result.bf16.append(t16)
                    result.autocast.append(t_ac)
            result.max_diff_fp32 = max(result.max_diff_fp32, float((ref - out32).abs().max()))
            result.max_diff_bf16 = max(result.max_diff_bf16, float((ref - out16.float()).abs().max()))
            ref_decision = decide(ref, CANDIDATE_THRESHOLDS)
            result.agree_fp32 += same_decision(ref_decision, decide(out32, CANDIDATE_THRESHOLDS))
            result.agree_bf16 += same_decision(ref_decision, decide(out16, CANDIDATE_THRESHOLDS))
    return result


def run_decision_bench(
    family: Family = "vivit",
    preset: str = "paper",
    episodes: int = 3,
    repeats: int = 1,
    agreement_episodes: int = 100,
    device: str = "cpu",
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    dataset_episodes: int = 8,
    convert: ConvertSources | None = None,
    precision: str = "auto",
    load: int = 0,
    threads: int | None = None,
    peak_size: int = PEAK_MATMUL_SIZE,
    int8_episodes: int = 0,
) -> DecisionBenchResult:
    """Time and compare the ways on the same random model and inputs (see module doc). With
    `convert` (the conversion pipeline) and `dataset_episodes`, a simulated dataset is also
    replayed whole. `precision`: what `--precision` resolves to here is reported (both
    precisions are timed). `threads`: torch threads (default: the CPUs idle now, as
    `vtlog.runtime.decision_threads`). `load`: busy competing processes to time the ways again
    under. The machine's limit is measured with a `peak_size` square matmul. `int8_episodes`: also
    time dynamically quantised int8 encoders and compare their decisions with fp32's on that many
    episodes of their own (`vtlog.benchmarks.quantised`)."""
    choice = choose_precision(precision, device)
    initial_threads = torch.get_num_threads()
    torch.set_num_threads(threads or decision_threads())
    try:
        return _run(
            family, preset, episodes, repeats, agreement_episodes, device, seed, progress,
            dataset_episodes, convert, choice, load, initial_threads, threads is not None, peak_size, int8_episodes,
        )  # fmt: skip
    finally:
        torch.set_num_threads(initial_threads)


def _loaded_timings(
    ways: _Ways, timed: list[Episode], thresholds: Tensor, repeats: int, device: str,
    processes: int, initial_threads: int, fixed_threads: bool, say: Callable[[str], None],
) -> LoadedTimings:  # fmt: skip
    """The ways timed again with `processes` busy competitors, threads chosen afresh from the
    CPUs they leave idle (unless the thread count was given)."""
    threads = torch.get_num_threads()
    with competing_load(processes):
        idle = idle_cpus_now()
        if not fixed_threads:
            torch.set_num_threads(initial_threads)  # decision_threads caps at the current count
            torch.set_num_threads(decision_threads(idle))
        say(f"under load: {processes} busy competing processes, {torch.get_num_threads()} threads")
        timings = _time_ways(ways, timed, thresholds, repeats, device, say)
        load_now = load_average()
    loaded_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    return LoadedTimings(
        processes=processes,
        threads=loaded_threads,
        idle_cpus=idle,
        load_1min=load_now,
        reference_s=statistics.median(timings.reference),
        vtlog_fp32_s=statistics.median(timings.fp32),
        vtlog_bf16_s=statistics.median(timings.bf16),
        autocast_bf16_s=statistics.median(timings.autocast),
    )


def _run(
    family: Family, preset: str, episodes: int, repeats: int, agreement_episodes: int, device: str, seed: int,
    progress: Callable[[str], None] | None, dataset_episodes: int, convert: ConvertSources | None,
    choice: PrecisionChoice, load: int, initial_threads: int, threads_given: bool, peak_size: int,
    int8_episodes: int = 0,
) -> DecisionBenchResult:  # fmt: skip
    threads_reason = "as asked" if threads_given else "from the CPUs idle now, vtlog.runtime.decision_threads"
    say = progress or (lambda _msg: None)
    allocator = tune_allocator()
    ways = _build_ways(family, preset, device, seed, say)
    model, size = ways.model, ways.model.spec.size
    thresholds = torch.tensor(CANDIDATE_THRESHOLDS, device=device)
    timed = make_episodes(model, episodes, seed, device)
    extra = make_episodes(model, max(agreement_episodes - episodes, 0), seed + 1, device)
    with torch.inference_mode():
        say(f"embedding {len(timed) + len(extra)} episodes for the head's bias and bf16 agreement")
        fused = {
            name: torch.cat([way.embed(*_inputs(model, e)) for e in [*timed, *extra]])
            for name, way in (("fp32", ways.fast32), ("bf16", ways.fast16), ("nearest", ways.nearest16))
        }
    class_mix = calibrate_head(model, fused["fp32"], thresholds)
    say(f"measuring this machine's limit: {peak_size}x{peak_size} matmuls, the FLOPs of one decision")
    machine = measure_machine(
        model, _inputs(model, timed[0]), thresholds, threads_reason=threads_reason, device=device,
        peak_size=peak_size,
    )  # fmt: skip
    timings = _time_ways(ways, timed, thresholds, repeats, device, say)
    loaded = None
    if load > 0:
        loaded = _loaded_timings(
            ways, timed, thresholds, repeats, device, load, initial_threads, threads_given, say
        )
    # bf16 vs fp32 over more episodes: vtlog's fp32 way is checked equal to the reference above.
    with torch.inference_mode():
        logits32 = ways.fast32.score_thresholds(fused["fp32"], thresholds)
        logits16 = ways.fast16.score_thresholds(fused["bf16"], thresholds)
        nearest_logits16 = ways.nearest16.score_thresholds(fused["nearest"], thresholds)
    decisions32 = [decide(x, CANDIDATE_THRESHOLDS) for x in logits32]
    decisions16 = [decide(x, CANDIDATE_THRESHOLDS) for x in logits16]
    nearest_decisions16 = [decide(x, CANDIDATE_THRESHOLDS) for x in nearest_logits16]
    int8_trial = None
    if int8_episodes > 0 and device != "cpu":
        say(f"int8: not measured on {device}: torch's dynamic int8 linear layers run on the CPU only")
    if int8_episodes > 0 and device == "cpu":
        say(
            f"int8: dynamic quantisation of the encoders' linear layers, timed beside fp32; "
            f"{int8_episodes} decisions of their own compared"
        )
        int8_trial = measure_int8(
            model,
            ways.fast32,
            [_inputs(model, e) for e in timed],
            # One episode at a time: a hundred paper-size episodes would hold 2 GB of pixels.
            (_inputs(model, make_episodes(model, 1, seed + INT8_SEED_OFFSET + i, device)[0]) for i in range(int8_episodes)),
            thresholds,
            lambda logits: decide(logits, CANDIDATE_THRESHOLDS),
            progress=say,
        )  # fmt: skip
    dataset = None
    if convert is not None and dataset_episodes > 0 and device == "cpu" and family != "cnn_lstm":
        say(f"whole-dataset replay: {dataset_episodes} simulated episodes, fp32 and bf16")
        dataset = dataset_replay_rate(model, dataset_episodes, seed, convert)
    return DecisionBenchResult(
        family=family,
        preset=preset,
        depth=size.depth,
        embed_dim=size.embed_dim,
        num_heads=size.num_heads,
        device=device,
        threads=torch.get_num_threads(),
        allocator_controlled=allocator,
        timed_episodes=len(timed),
        repeats=repeats,
        agreement_episodes=len(decisions32),
        reference_s=statistics.median(timings.reference),
        recompute_sdpa_s=statistics.median(timings.recompute),
        vtlog_fp32_s=statistics.median(timings.fp32),
        vtlog_bf16_s=statistics.median(timings.bf16),
        autocast_bf16_s=statistics.median(timings.autocast),
        max_diff_fp32=timings.max_diff_fp32,
        max_diff_bf16=timings.max_diff_bf16,
        agree_fp32=timings.agree_fp32,
        agree_bf16_timed=timings.agree_bf16,
        agree_bf16=sum(same_decision(a, b) for a, b in zip(decisions32, decisions16, strict=True)),
        agree_bf16_nearest=sum(
            same_decision(a, b) for a, b in zip(decisions32, nearest_decisions16, strict=True)
        ),
        max_diff_bf16_nearest=float((nearest_logits16 - logits32).abs().max()),
        max_diff_bf16_agreement=float((logits16 - logits32).abs().max()),
        rounding_calibration_s=ways.rounding_s,
        class_mix=class_mix,
        no_decision=sum(d is None for d in decisions32),
        distinct_decisions=len({d for d in decisions32 if d is not None}),
        dataset=dataset,
        precision=choice,
        machine=machine,
        loaded=loaded,
        int8=int8_trial,
    )


def _loaded_lines(r: DecisionBenchResult, loaded: LoadedTimings) -> Iterator[str]:
    idle = "unknown" if loaded.idle_cpus is None else f"{loaded.idle_cpus:.1f}"
    yield ""
    yield (
        f"under load: {loaded.processes} busy competing process(es) started by the benchmark; "
        f"{idle} CPUs idle before the timings -> {loaded.threads} thread(s); 1-minute load {loaded.load_1min:.2f} after"
    )
    yield f"{'way':<60}{'idle s':>10}{'loaded s':>10}{'slowdown':>10}"
    for name, idle_s, loaded_s in (
        ("reference, fp32", r.reference_s, loaded.reference_s),
        ("vtlog, fp32", r.vtlog_fp32_s, loaded.vtlog_fp32_s),
        ("vtlog, bf16 encoders", r.vtlog_bf16_s, loaded.vtlog_bf16_s),
        ("model.embed under bf16 autocast + head", r.autocast_bf16_s, loaded.autocast_bf16_s),
    ):
        yield f"{name:<60}{idle_s:>10.4f}{loaded_s:>10.4f}{loaded_s / idle_s:>9.2f}x"


def format_report(result: DecisionBenchResult, command: str) -> Iterator[str]:
    """The human-readable table of a result, line by line."""
    r = result
    size = (
        f"D={r.embed_dim}, {r.depth} layers, {r.num_heads} heads"
        if r.family != "cnn_lstm"
        else "ResNet18+LSTM"
    )
    alloc = "controlled (glibc mmap and trim thresholds raised, vtlog.runtime.tune_allocator)"
    yield f"$ {command}"
    yield (
        f"model {r.family}, preset {r.preset} ({size}); {len(CANDIDATE_THRESHOLDS)} candidates "
        f"{CANDIDATE_THRESHOLDS[0]:g}..{CANDIDATE_THRESHOLDS[-1]:g}; device {r.device}, {r.threads} thread(s); "
        f"allocator {alloc if r.allocator_controlled else 'NOT controlled (timings less repeatable)'}"
    )
    yield (
        f"timed: {r.timed_episodes} episodes x {r.repeats} repeats, the vtlog and autocast ways "
        f"{FAST_TIMINGS} times per repeat (median per decision)"
    )
    if r.machine is not None:
        yield from r.machine.describe()
    if r.precision is not None:
        yield f"--precision {r.precision.requested} -> {r.precision.precision}: {r.precision.reason}"
    yield ""
    chosen = r.precision.precision if r.precision is not None else None
    rows = [
        ("reference: network recomputed per candidate, fp32", r.reference_s, "fp32"),
        ("recompute per candidate with vtlog's SDPA attention, fp32", r.recompute_sdpa_s, "fp32"),
        ("vtlog: embed once + 1 batched head call, fp32", r.vtlog_fp32_s, "fp32"),
        ("vtlog: embed once + 1 batched head call, bf16 encoders", r.vtlog_bf16_s, "bf16"),
        ("(for comparison) model.embed under bf16 autocast + head", r.autocast_bf16_s, "bf16"),
    ]
    yield f"{'way':<60}{'s / decision':>14}{'speed-up':>11}{'x limit':>10}"
    for index, (name, seconds, precision) in enumerate(rows):
        over = f"{seconds / r.machine.limit_s(precision):>9.2f}x" if r.machine is not None else f"{'-':>10}"
        mark = (
            "  <- vtlog replay's --precision " + r.precision.requested
            if r.precision and index in (2, 3) and precision == chosen
            else ""
        )
        yield f"{name:<60}{seconds:>14.4f}{r.reference_s / seconds:>10.1f}x{over}{mark}"
    if r.machine is not None:
        yield (
            "x limit: the time over the matmul-bound limit of one decision in the way's precision on this "
            "machine (the reference does 13 decisions' work for one)"
        )
    if r.loaded is not None:
        yield from _loaded_lines(r, r.loaded)
    yield ""
    yield f"largest |logit difference| vs reference: fp32 {r.max_diff_fp32:.2e}, bf16 {r.max_diff_bf16:.2e}"
    yield (
        f"decision agreement with the reference ({r.timed_episodes} timed episodes): "
        f"fp32 {r.agree_fp32}/{r.timed_episodes}, bf16 {r.agree_bf16_timed}/{r.timed_episodes}"
    )
    pct = 100.0 * r.agree_bf16 / max(r.agreement_episodes, 1)
    yield (
        f"bf16 vs fp32 decisions over {r.agreement_episodes} episodes: {r.agree_bf16}/{r.agreement_episodes} "
        f"({pct:.1f}%), largest |logit difference| {r.max_diff_bf16_agreement:.2e}; bf16 weights rounded with "
        f"error feedback on {ROUNDING_CALIBRATION_EPISODES} other episodes ({r.rounding_calibration_s:.1f} s, once "
        f"per model). With nearest rounding instead: {r.agree_bf16_nearest}/{r.agreement_episodes}, "
        f"largest difference {r.max_diff_bf16_nearest:.2e}"
    )
    if r.int8 is not None:
        yield from int8_lines(r.int8)
    if r.dataset is not None:
        d = r.dataset
        # The bf16 run starts with its weight calibration, which costs about what the bench's took.
        bf16_s = d.episodes / d.bf16_episodes_per_s
        after = d.episodes / max(bf16_s - r.rounding_calibration_s, 1e-9)
        yield (
            f"whole-dataset `vtlog replay` ({d.episodes} simulated episodes, one process, all I/O included): "
            f"fp32 {d.fp32_episodes_per_s:.2f} episodes/s, bf16 {d.bf16_episodes_per_s:.2f} episodes/s including "
            f"its one-off weight calibration (about {after:.2f} episodes/s after it); "
            f"the reference way's decision alone: {1.0 / r.reference_s:.3f} episodes/s"
        )
    mix = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r.class_mix.items())
    yield (
        f"random weights, head bias calibrated so classes are mixed: {mix} of (episode, candidate) pairs; "
        f"{r.no_decision} episodes without a safe candidate; {r.distinct_decisions} distinct decisions"
    )
    yield (
        "reference = the paper code's pattern: whole network per candidate with explicit softmax attention; "
        "row 2 isolates the attention kernel; vtlog's bf16 way keeps fusion and head in fp32 "
        "(vtlog.models.inference.InferenceModel)"
    )
