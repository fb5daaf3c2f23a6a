"""`--precision auto`: bf16 only where the device computes it natively, else fp32."""

from __future__ import annotations

from pathlib import Path

import pytest

from vtlog.models.errors import ModelInputError
from vtlog.models.precision import (
    Bf16EmulatedWarning,
    Bf16Support,
    bf16_slowdown,
    choose_precision,
    cpu_flags,
)

SKYLAKE_FLAGS = frozenset(
    ["fpu", "sse2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl"]
)
SAPPHIRE_RAPIDS_FLAGS = SKYLAKE_FLAGS | {"avx512_bf16", "amx_tile", "amx_bf16", "amx_int8"}


def test_auto_is_fp32_on_a_cpu_without_bf16_arithmetic() -> None:
    support = Bf16Support.detect("cpu", flags=SKYLAKE_FLAGS)
    assert not support.native
    choice = choose_precision("auto", "cpu", support)
    assert choice.precision == "fp32" and choice.requested == "auto"
    assert "no bf16 arithmetic" in choice.reason and "emulated" in choice.reason


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (SAPPHIRE_RAPIDS_FLAGS, "AMX"),
        (SKYLAKE_FLAGS | {"avx512_bf16"}, "AVX512-BF16"),
        (frozenset({"bf16"}), "ARM"),
    ],
)
def test_auto_is_bf16_where_the_cpu_has_bf16_units(flags: frozenset[str], named: str) -> None:
    choice = choose_precision("auto", "cpu", Bf16Support.detect("cpu", flags=flags))
    assert choice.precision == "bf16"
    assert named in choice.reason


@pytest.mark.parametrize(
    ("environ", "native"),
    [
        ({"ONEDNN_MAX_CPU_ISA": "AVX512_CORE"}, False),  # a Skylake-level cap: oneDNN emulates bf16
        ({"DNNL_MAX_CPU_ISA": "avx2"}, False),  # the older name, any case
        ({"ONEDNN_MAX_CPU_ISA": "AVX512_CORE_AMX"}, True),
        ({"ONEDNN_MAX_CPU_ISA": "ALL"}, True),
        ({}, True),
    ],
)
def test_a_onednn_isa_cap_below_bf16_makes_auto_fp32(environ: dict[str, str], native: bool) -> None:
    support = Bf16Support.detect("cpu", flags=SAPPHIRE_RAPIDS_FLAGS, environ=environ)
    assert support.native is native
    choice = choose_precision("auto", "cpu", support)
    assert choice.precision == ("bf16" if native else "fp32")
    if not native:
        variable, value = next(iter(environ.items()))
        assert f"{variable}={value}" in choice.reason and "emulated" in choice.reason


def test_auto_on_cuda_follows_the_device() -> None:
    assert choose_precision("auto", "cuda", Bf16Support.detect("cuda", cuda_bf16=True)).precision == "bf16"
    assert choose_precision("auto", "cuda", Bf16Support.detect("cuda", cuda_bf16=False)).precision == "fp32"


def test_emulated_bf16_is_kept_as_asked_but_warns_with_the_measured_factor() -> None:
    support = Bf16Support.detect("cpu", flags=SKYLAKE_FLAGS)
    with pytest.warns(Bf16EmulatedWarning, match=r"3\.5x the fp32 time"):
        choice = choose_precision("bf16", "cpu", support, slowdown=lambda _device: 3.5)
    assert choice.precision == "bf16" and choice.bf16_slowdown == 3.5


def test_native_bf16_and_fp32_do_not_warn(recwarn: pytest.WarningsRecorder) -> None:
    native = Bf16Support.detect("cpu", flags=SAPPHIRE_RAPIDS_FLAGS)

    def never(_device: str) -> float:
        raise AssertionError("no measurement where bf16 is native")

    assert choose_precision("bf16", "cpu", native, slowdown=never).precision == "bf16"
    assert choose_precision("fp32", "cpu", native, slowdown=never).precision == "fp32"
    assert not [w for w in recwarn if issubclass(w.category, Bf16EmulatedWarning)]


def test_unknown_precision_is_refused() -> None:
    with pytest.raises(ModelInputError, match="unknown precision 'fp16'"):
        choose_precision("fp16")


def test_cpu_flags_read_the_x86_and_arm_lines(tmp_path: Path) -> None:
    x86 = tmp_path / "x86"
    x86.write_text("processor\t: 0\nmodel name\t: Xeon\nflags\t\t: fpu avx512f amx_bf16\n\nprocessor\t: 1\n")
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nFeatures\t: fp asimd bf16\n")
    assert cpu_flags(x86) == {"fpu", "avx512f", "amx_bf16"}
    assert "bf16" in cpu_flags(arm)
    assert cpu_flags(tmp_path / "missing") == frozenset()


def test_the_slowdown_is_measured_once_per_process() -> None:
    first = bf16_slowdown("cpu")
    assert first > 0
    assert bf16_slowdown("cpu") == first  # cached, not measured again


def test_a_cuda_device_torch_cannot_use_is_refused_before_any_work(monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from vtlog.errors import DeviceUnavailableError

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for request in ("auto", "fp32", "bf16"):
        with pytest.raises(DeviceUnavailableError, match="--device cuda: torch sees no CUDA device"):
            choose_precision(request, "cuda")
    assert choose_precision("fp32", "cpu").precision == "fp32"
