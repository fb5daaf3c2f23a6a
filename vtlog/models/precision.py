"""Which precision the encoders run in: bf16 only where the device computes it natively.

bf16 halves the bytes of every weight and activation, but only pays where the hardware has
bf16 arithmetic: x86 CPUs with AMX (`amx_bf16`) or AVX512-BF16, ARM CPUs with the BF16
extension, CUDA GPUs that support it. Elsewhere oneDNN emulates bf16 by converting to fp32
around every matmul, which is slower than fp32 itself (measured 2.75x slower on a 2-core
AVX-512 Xeon without avx512_bf16, issue 20). So `auto` (the default of replay, noise,
attention and `vtlog bench decision`) picks bf16 only on such hardware, and asking for bf16
elsewhere runs it as asked but warns with the slowdown measured on this machine.

A CPU's bf16 units count only where oneDNN, which runs torch's bf16 matmuls, may use them: an
`ONEDNN_MAX_CPU_ISA` (or the older `DNNL_MAX_CPU_ISA`) below AVX512_CORE_BF16 makes oneDNN
emulate bf16 (on a 2-core AMD EPYC with avx512_bf16, `ONEDNN_MAX_CPU_ISA=AVX512_CORE` took a
2048x2048 bf16 matmul from 968 to 183 GFLOP/s, fp32 235), so `auto` then picks fp32.

Detection is injectable (`Bf16Support.detect(flags=..., cuda_bf16=..., environ=...)`) so a
test can pose as a CPU with or without bf16 units.
"""

from __future__ import annotations

import functools
import os
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from vtlog.models.errors import ModelInputError
from vtlog.runtime import require_device

Precision = Literal["fp32", "bf16"]
"""A precision the encoders actually run in."""
PrecisionRequest = Literal["auto", "fp32", "bf16"]
"""What a user may ask for: `auto` resolves to a Precision by the device."""
PRECISION_REQUESTS: tuple[PrecisionRequest, ...] = ("auto", "fp32", "bf16")

# /proc/cpuinfo flags of native bf16 arithmetic: x86 AMX tiles and AVX512-BF16, ARM's BF16.
NATIVE_BF16_CPU_FLAGS: dict[str, str] = {
    "amx_bf16": "AMX bf16 matrix units (amx_bf16)",
    "avx512_bf16": "AVX512-BF16 instructions (avx512_bf16)",
    "bf16": "ARM BF16 extension (bf16)",
}
CPUINFO = Path("/proc/cpuinfo")

# oneDNN's ISA caps (ONEDNN_MAX_CPU_ISA values) under which it has no bf16 arithmetic; the caps
# above them (AVX512_CORE_BF16, the AMX and AVX10 ones, ALL, DEFAULT) leave the CPU's bf16 in use.
ONEDNN_ISA_VARIABLES = ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA")
ONEDNN_CAPS_WITHOUT_BF16 = frozenset(
    {"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI"}
)

# The emulation probe: small enough to cost well under a second, large enough to be matmul-bound.
_PROBE_SIZE = 512
_PROBE_REPEATS = 10


class Bf16EmulatedWarning(UserWarning):
    """bf16 was asked for on a device that emulates it (slower than fp32)."""


def cpu_flags(cpuinfo: Path = CPUINFO) -> frozenset[str]:
    """The CPU feature flags of the first processor in /proc/cpuinfo (x86 `flags`, ARM
    `Features`); empty where there is no such file (not Linux)."""
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return frozenset(value.split())
    return frozenset()


def cpu_model_name(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name from /proc/cpuinfo, else what `platform` knows."""
    try:
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                return value.strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine() or "unknown CPU"


def torch_cpu_capability() -> str:
    """torch's CPU kernel level (DEFAULT, AVX2, AVX512, ...): the vector width of its own kernels."""
    try:
        return str(torch.backends.cpu.get_cpu_capability())
    except (AttributeError, RuntimeError):
        return "unknown"


@dataclass(frozen=True)
class Bf16Support:
    """Whether a device computes bf16 natively, and why vtlog thinks so."""

    device: str
    native: bool
    reason: str

    @classmethod
    def detect(
        cls,
        device: str = "cpu",
        *,
        flags: frozenset[str] | None = None,
        cuda_bf16: bool | None = None,
        environ: Mapping[str, str] | None = None,
    ) -> Bf16Support:
        """The support of `device` ("cpu" or "cuda"); `flags` (CPU feature flags), `cuda_bf16`
        and `environ` (where oneDNN's ISA cap is read) replace what the machine reports (tests)."""
        if device == "cuda":
            supported = torch.cuda.is_bf16_supported() if cuda_bf16 is None else cuda_bf16
            name = torch.cuda.get_device_name() if cuda_bf16 is None else "the CUDA device"
            if supported:
                return cls(device, True, f"{name} supports bf16")
            return cls(device, False, f"{name} does not support bf16")
        if flags is None:
            flags = cpu_flags() | _torch_reported_flags()
        found = [label for flag, label in NATIVE_BF16_CPU_FLAGS.items() if flag in flags]
        if found:
            cap = onednn_isa_cap(os.environ if environ is None else environ)
            if cap is not None and cap[1].upper() in ONEDNN_CAPS_WITHOUT_BF16:
                return cls(
                    device,
                    False,
                    f"the CPU has {' and '.join(found)}, but {cap[0]}={cap[1]} keeps oneDNN below "
                    "AVX512_CORE_BF16, so bf16 is emulated through fp32",
                )
            return cls(device, True, f"the CPU has {' and '.join(found)}")
        return cls(
            device,
            False,
            f"the CPU has no bf16 arithmetic (no amx_bf16, avx512_bf16 or bf16 flag; torch capability "
            f"{torch_cpu_capability()}), so bf16 is emulated through fp32",
        )


def onednn_isa_cap(environ: Mapping[str, str]) -> tuple[str, str] | None:
    """The variable and value that cap oneDNN's instruction set, if one is set."""
    for name in ONEDNN_ISA_VARIABLES:
        value = environ.get(name, "").strip()
        if value:
            return name, value
    return None


def _torch_reported_flags() -> frozenset[str]:
    """The bf16 flags torch's own cpuinfo reports (where /proc/cpuinfo is unavailable)."""
    found = set()
    probes = (("amx_bf16", "_is_amx_tile_supported"), ("avx512_bf16", "_is_avx512_bf16_supported"))
    for flag, probe in probes:
        check: Callable[[], bool] | None = getattr(torch.cpu, probe, None)
        try:
            if check is not None and check():
                found.add(flag)
        except RuntimeError:
            pass
    return frozenset(found)


@functools.cache
def bf16_slowdown(device: str = "cpu") -> float:
    """Time of a small bf16 matmul over the same fp32 one on `device`, measured once per process
    (>1: bf16 is slower here). The two are timed alternately and the best of each counts, so
    a busy moment of a shared machine slows both alike instead of deciding the ratio."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(_PROBE_SIZE, _PROBE_SIZE, generator=g).to(device)
    b = torch.randn(_PROBE_SIZE, _PROBE_SIZE, generator=g).to(device)
    pairs = ((a, b), (a.bfloat16(), b.bfloat16()))
    best = [float("inf"), float("inf")]
    with torch.inference_mode():
        for x, y in pairs:
            x @ y  # warm-up: kernel choice, buffers
        for _ in range(_PROBE_REPEATS):
            for index, (x, y) in enumerate(pairs):
                if device == "cuda":
                    torch.cuda.synchronize()
                start = time.perf_counter()
                x @ y
                if device == "cuda":
                    torch.cuda.synchronize()
                best[index] = min(best[index], time.perf_counter() - start)
    return best[1] / best[0]


@dataclass(frozen=True)
class PrecisionChoice:
    """The precision a run uses, what was asked, and why."""

    requested: PrecisionRequest
    precision: Precision
    reason: str
    bf16_slowdown: float | None = None
    """Measured bf16/fp32 matmul time where bf16 was asked for but is emulated, else None."""

    def describe(self) -> str:
        """One line for reports: `bf16 (auto: the CPU has ...)`."""
        return f"{self.precision} ({self.requested}: {self.reason})"


def choose_precision(
    requested: str,
    device: str = "cpu",
    support: Bf16Support | None = None,
    slowdown: Callable[[str], float] | None = None,
) -> PrecisionChoice:
    """Resolve a `--precision` request on `device`. `auto` is bf16 where the device runs it
    natively, else fp32; an explicit bf16 where it is emulated is kept (as asked) but warns
    (Bf16EmulatedWarning) with the measured slowdown (`bf16_slowdown`). `support` and
    `slowdown` replace the machine's detection and measurement (tests)."""
    if requested not in PRECISION_REQUESTS:
        raise ModelInputError(f"unknown precision {requested!r}; use one of {', '.join(PRECISION_REQUESTS)}")
    if support is None:
        require_device(device)  # before CUDA's bf16 query, which fails without CUDA
    if requested == "fp32":
        return PrecisionChoice("fp32", "fp32", "as asked")
    support = support or Bf16Support.detect(device)
    if requested == "auto":
        precision: Precision = "bf16" if support.native else "fp32"
        return PrecisionChoice("auto", precision, support.reason)
    if support.native:
        return PrecisionChoice("bf16", "bf16", f"as asked; {support.reason}")
    factor = (slowdown or bf16_slowdown)(device)
    reason = (
        f"as asked, but {support.reason}: a {_PROBE_SIZE}x{_PROBE_SIZE} bf16 matmul takes {factor:.1f}x the fp32 time here; "
        "--precision auto would use fp32"
    )
    warnings.warn(f"--precision bf16: {reason}", Bf16EmulatedWarning, stacklevel=2)
    return PrecisionChoice("bf16", "bf16", reason, factor)


def autocast_for(choice: PrecisionChoice, device: str = "cpu") -> torch.autocast:
    """The autocast context of a choice, for model code outside the fast inference path (noise
    and attention analyses, which need the model's own modules): bf16 autocast where the choice
    is bf16, a disabled one (plain fp32, the model's own numbers) otherwise."""
    return torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=choice.precision == "bf16")
