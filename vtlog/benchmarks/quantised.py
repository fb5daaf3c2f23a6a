"""Dynamic int8 quantisation of the encoders' linear layers, measured beside fp32.

vtlog offers no `--precision int8`: it would have to be faster than vtlog's fp32 path and agree
with fp32 on at least 99% of decisions; on the CPUs measured it agreed on 97/100 (AVX2, where
it was 1.07x faster) and 8/10 (AVX-512, not faster): docs/performance.md. The measurement stays reproducible: `vtlog bench decision --int8` times
the encoders with every `nn.Linear` dynamically quantised (torch's x86 engine: FBGEMM, VNNI
where the CPU has it, else AVX-512 or AVX2), fusion and head kept in fp32 as the bf16 way
keeps them, against the same model's own fp32 modules and vtlog's fp32 path, and counts how
often its decision equals the fp32 one.
"""

from __future__ import annotations

import copy
import statistics
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from vtlog.models import GraspOutcomeModel
from vtlog.models.inference import InferenceModel
from vtlog.replay.rules import same_decision


@dataclass(frozen=True)
class Int8Trial:
    """What `--int8` measured."""

    engine: str
    """torch's quantised engine (x86: FBGEMM / oneDNN)."""
    int8_s: float
    """Median seconds per decision: the int8 encoders' embed and one head call."""
    fp32_modules_s: float
    """The same model's own fp32 modules, timed interleaved with int8."""
    vtlog_fp32_s: float
    """vtlog's fp32 path, timed interleaved with both."""
    agree: int
    """Episodes whose int8 decision equals the fp32 one."""
    episodes: int
    max_diff: float
    """Largest |int8 - fp32 logit| over those episodes."""


def quantised_copy(model: GraspOutcomeModel) -> GraspOutcomeModel:
    """A copy of `model` whose encoders' linear layers are dynamically quantised to int8."""
    out = copy.deepcopy(model).eval()
    with warnings.catch_warnings():
        # torch.ao.quantization announces its move to torchao; the kernels are the same.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.filterwarnings("ignore", "torch.quantize_per_tensor", UserWarning)
        from torch.ao.quantization import quantize_dynamic

        for name in ("visual_encoder", "tactile_encoder"):
            encoder = getattr(out, name, None)
            if isinstance(encoder, nn.Module):
                setattr(out, name, quantize_dynamic(encoder, {nn.Linear}, dtype=torch.qint8))
    return out


Inputs = tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None]


def _scores(model: GraspOutcomeModel | InferenceModel, inputs: Inputs, thresholds: Tensor) -> Tensor:
    with torch.inference_mode():
        return model.score_thresholds(model.embed(*inputs), thresholds.reshape(1, -1))[0]


def measure_int8(
    model: GraspOutcomeModel,
    vtlog_fp32: InferenceModel,
    timed: Sequence[Inputs],
    agreement: Iterable[Inputs],
    thresholds: Tensor,
    decide: Callable[[Tensor], float | None],
    timings: int = 3,
    progress: Callable[[str], None] | None = None,
) -> Int8Trial:
    """Time int8, the model's fp32 modules and vtlog's fp32 path (`vtlog_fp32`, the model's fp32
    `InferenceModel`) interleaved on the `timed` inputs, `timings` times each; then compare int8's decisions
    with vtlog fp32's on `agreement` (read once, one episode at a time)."""
    quantised = quantised_copy(model)
    ways: dict[str, Callable[[Inputs], Tensor]] = {
        "int8": lambda x: _scores(quantised, x, thresholds),
        "fp32_modules": lambda x: _scores(model, x, thresholds),
        "vtlog_fp32": lambda x: _scores(vtlog_fp32, x, thresholds),
    }
    seconds: dict[str, list[float]] = {name: [] for name in ways}
    for way in ways.values():
        way(timed[0])  # warm-up: packed weights, kernel choice
    for inputs in timed:
        for _ in range(timings):
            for name, way in ways.items():
                start = time.perf_counter()
                way(inputs)
                seconds[name].append(time.perf_counter() - start)
    agree, max_diff, episodes = 0, 0.0, 0
    for inputs in agreement:
        episodes += 1
        int8_logits, fp32_logits = ways["int8"](inputs), ways["vtlog_fp32"](inputs)
        max_diff = max(max_diff, float((int8_logits - fp32_logits).abs().max()))
        a, b = decide(int8_logits), decide(fp32_logits)
        agree += same_decision(a, b)
        if progress is not None and episodes % 25 == 0:
            progress(f"int8 agreement: {agree} of {episodes} episodes equal so far")
    return Int8Trial(
        engine=torch.backends.quantized.engine,
        int8_s=statistics.median(seconds["int8"]),
        fp32_modules_s=statistics.median(seconds["fp32_modules"]),
        vtlog_fp32_s=statistics.median(seconds["vtlog_fp32"]),
        agree=agree,
        episodes=episodes,
        max_diff=max_diff,
    )


def int8_lines(trial: Int8Trial) -> list[str]:
    """The report's lines about the int8 trial, with the verdict by the offer rule."""
    pct = 100.0 * trial.agree / max(trial.episodes, 1)
    faster = trial.int8_s < trial.vtlog_fp32_s
    offered = faster and pct >= 99.0
    verdict = (
        "it would qualify for a --precision int8"
        if offered
        else "so vtlog offers no --precision int8 here: "
        + " and ".join(
            reason
            for reason, failed in (
                ("it is not faster than vtlog's fp32 path", not faster),
                ("it agrees with fp32 on fewer than 99% of decisions", pct < 99.0),
            )
            if failed
        )
    )
    return [
        "",
        (
            f"int8 (dynamic quantisation of the encoders' linear layers, engine {trial.engine}; fusion and head "
            f"fp32): {trial.int8_s:.4f} s per decision against {trial.fp32_modules_s:.4f} s for the same "
            f"modules in fp32 and {trial.vtlog_fp32_s:.4f} s for vtlog's fp32 path "
            f"({trial.vtlog_fp32_s / trial.int8_s:.2f}x); decisions equal to fp32 on "
            f"{trial.agree}/{trial.episodes} episodes ({pct:.1f}%), largest |logit difference| "
            f"{trial.max_diff:.2e}; {verdict}"
        ),
    ]
