"""This machine's own limit for a decision, measured in the benchmark's run.

A speed-up over the reference says little about how much faster a decision could still get on
the computer at hand; the time the decision's arithmetic needs at this machine's measured
matmul rate does. So the decision benchmark records the CPU (model, torch's kernel level,
bf16 support), the threads and the 1-minute load, measures the peak GFLOP/s of a large matmul
in each precision with the benchmark's own threads, counts the FLOPs of one decision from the
model's shapes (torch's FlopCounterMode over the model's own forward, explicit attention, so
the attention products are counted as matmuls), and divides: the matmul-bound time limit of
one decision here. Every way's time is then also given as a multiple of that limit.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.utils.flop_counter import FlopCounterMode

from vtlog.models import GraspOutcomeModel
from vtlog.models.precision import Bf16Support, cpu_model_name, torch_cpu_capability
from vtlog.runtime import usable_cpus

PEAK_MATMUL_SIZE = 2048
"""Side of the square matmul whose rate stands for the machine's peak (large enough that
memory traffic is hidden behind arithmetic on CPUs of the last decade)."""
PEAK_SECONDS = 0.6
"""How long each precision's peak is measured; the best of the timed repeats counts."""

_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}


def load_average() -> float:
    """The 1-minute load average, or NaN where the OS has none."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def matmul_peak_gflops(
    precision: str, size: int = PEAK_MATMUL_SIZE, device: str = "cpu", seconds: float = PEAK_SECONDS
) -> float:
    """GFLOP/s of a size x size matmul in `precision` (fp32, bf16) with the current threads:
    the best repeat within about `seconds` after a warm-up. The product is x @ W^T, the layout
    of a linear layer: on CPUs without bf16 arithmetic a bf16 x @ W with both operands
    row-major falls to a kernel 20x slower than the one the model's linear layers get (1 against
    20 GFLOP/s on a 2-core AVX2 EPYC), which would give a limit no decision is bound by."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(size, size, generator=g).to(device=device, dtype=_DTYPES[precision])
    b = torch.randn(size, size, generator=g).to(device=device, dtype=_DTYPES[precision]).t()
    out = torch.empty(size, size, device=device, dtype=a.dtype)
    best = float("inf")
    with torch.inference_mode():
        torch.mm(a, b, out=out)  # warm-up: kernel choice, page faults
        deadline = time.perf_counter() + seconds
        repeats = 0
        while repeats < 2 or time.perf_counter() < deadline:
            if device == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            torch.mm(a, b, out=out)
            if device == "cuda":
                torch.cuda.synchronize()
            best = min(best, time.perf_counter() - start)
            repeats += 1
    return 2.0 * size**3 / best / 1e9


def decision_flops(
    model: GraspOutcomeModel,
    inputs: tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None],
    thresholds: Tensor,
) -> int:
    """FLOPs of one decision as vtlog makes it: the encoders once (with explicit attention, so
    q k^T and the weighted sum are counted), fusion, and one head call over all candidates."""
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        if model.spec.family == "cnn_lstm":
            fused = model.embed(*inputs)
        else:
            fused, _ = model.embed_with_attention(*inputs)
        model.score_thresholds(fused, thresholds.reshape(1, -1))
    return int(counter.get_total_flops())


@dataclass(frozen=True)
class MachineLimit:
    """The machine a benchmark ran on and its measured limit for one decision."""

    cpu_model: str
    torch_capability: str
    bf16: Bf16Support
    usable_cpus: int
    threads: int
    threads_reason: str
    load_1min: float
    peak_gflops: dict[str, float]
    """Measured large-matmul GFLOP/s per precision (fp32, bf16), with `threads` threads."""
    decision_gflop: float
    """GFLOP of one decision, counted from the model's shapes."""
    peak_size: int = PEAK_MATMUL_SIZE
    """Side of the square matmul the peaks were measured on."""

    def limit_s(self, precision: str) -> float:
        """The matmul-bound time of one decision in `precision` on this machine."""
        return self.decision_gflop / self.peak_gflops[precision]

    def describe(self) -> Iterator[str]:
        """The report lines about this machine."""
        yield (
            f"machine: {self.cpu_model}; torch CPU capability {self.torch_capability}; bf16 "
            f"{'native' if self.bf16.native else 'not native'}: {self.bf16.reason}"
        )
        yield (
            f"threads: {self.threads} of {self.usable_cpus} usable CPUs ({self.threads_reason}); "
            f"1-minute load {self.load_1min:.2f} at the start"
        )
        peaks = ", ".join(f"{p} {g:.1f} GFLOP/s" for p, g in self.peak_gflops.items())
        limits = ", ".join(f"{p} {self.limit_s(p):.3f} s" for p in self.peak_gflops)
        yield (
            f"limit: a {self.peak_size}x{self.peak_size} matmul (x @ W^T, as in a linear layer) on "
            f"{self.threads} thread(s) runs at {peaks}; one decision is {self.decision_gflop:.1f} GFLOP (counted from the model's shapes), so it needs "
            f"at least {limits} here"
        )


def measure_machine(
    model: GraspOutcomeModel,
    inputs: tuple[Tensor | None, Tensor | None, Tensor | None, Tensor | None],
    thresholds: Tensor,
    *,
    threads_reason: str,
    device: str = "cpu",
    peak_size: int = PEAK_MATMUL_SIZE,
    support: Bf16Support | None = None,
) -> MachineLimit:
    """This machine's limit for one decision of `model` (with the current torch threads)."""
    load = load_average()
    peaks = {p: matmul_peak_gflops(p, peak_size, device) for p in ("fp32", "bf16")}
    return MachineLimit(
        cpu_model=cpu_model_name() if device == "cpu" else torch.cuda.get_device_name(),
        torch_capability=torch_cpu_capability(),
        bf16=support or Bf16Support.detect(device),
        usable_cpus=usable_cpus(),
        threads=torch.get_num_threads(),
        threads_reason=threads_reason,
        load_1min=load,
        peak_gflops=peaks,
        decision_gflop=decision_flops(model, inputs, thresholds) / 1e9,
        peak_size=peak_size,
    )
