"""The decision benchmark's machine limit, competing load and thread choice."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import torch

from vtlog import runtime
from vtlog.benchmarks.competitor import competing_load
from vtlog.benchmarks.decision import CANDIDATE_THRESHOLDS, format_report, make_episodes, run_decision_bench
from vtlog.benchmarks.machine import decision_flops, matmul_peak_gflops
from vtlog.models import build_grasp_model
from vtlog.runtime import decision_threads, idle_cpus_now


def test_decision_flops_count_every_matmul_of_the_model() -> None:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny").eval()
    pv, pt, sv, st = make_episodes(model, 1, 0, "cpu")[0]
    thresholds = torch.tensor(CANDIDATE_THRESHOLDS)
    flops = decision_flops(model, (pv, pt, sv, st), thresholds)
    spec = model.spec
    d = spec.size.embed_dim
    # A lower bound from the shapes alone: every token of the 4 sequences goes through each
    # block's qkv (both branches), projection and 4x-wide MLP at least once.
    per_sequence = 0
    for geometry in (spec.visual, spec.tactile):
        (w, h), (pw, ph) = geometry.image_size, geometry.patch_size
        tokens = spec.num_frames * (w // pw) * (h // ph)
        per_block = 2 * tokens * d * (6 * d + 2 * d + 8 * d)
        per_sequence += 2 * per_block * spec.size.depth  # pinch and slide
    assert flops >= per_sequence
    assert flops < 3 * per_sequence  # the attention products and patch embedding are not larger


def test_matmul_peak_is_a_rate() -> None:
    assert 0.01 < matmul_peak_gflops("fp32", size=128, seconds=0.05) < 1e5
    assert matmul_peak_gflops("bf16", size=128, seconds=0.05) > 0.01


def test_bf16_peak_is_measured_on_the_kernel_linear_layers_get() -> None:
    # Without bf16 arithmetic, a bf16 x @ W with both operands row-major runs ~20x slower than
    # x @ W^T (a linear layer's layout); a peak taken from the former would be no limit at all.
    import torch.nn.functional as F  # noqa: N812

    size = 256
    x = torch.randn(size, size).bfloat16()
    weight = torch.randn(size, size).bfloat16()
    with torch.inference_mode():
        F.linear(x, weight)
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            F.linear(x, weight)
            best = min(best, time.perf_counter() - start)
    linear_gflops = 2.0 * size**3 / best / 1e9
    assert matmul_peak_gflops("bf16", size=size, seconds=0.05) > 0.3 * linear_gflops


def test_decision_threads_follow_the_idle_cpus() -> None:
    assert decision_threads(idle=0.0) == 1
    assert decision_threads(idle=0.4) == 1
    assert decision_threads(idle=1000.0) == min(torch.get_num_threads(), len(os.sched_getaffinity(0)))


def test_default_threads_read_the_cpus_idle_now_not_the_lagging_load_average(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Right after a step that kept both cores busy the 1-minute load still reads ~2 while the
    # CPUs are idle: threads follow the CPUs idle now; the load average only where /proc is absent.
    most = min(torch.get_num_threads(), len(os.sched_getaffinity(0)))
    monkeypatch.setattr(runtime.os, "getloadavg", lambda: (float(os.cpu_count() or 1), 0.0, 0.0))
    monkeypatch.setattr(runtime, "idle_cpus_now", lambda: 1000.0)
    assert runtime.default_threads() == most
    monkeypatch.setattr(runtime, "idle_cpus_now", lambda: 0.3)
    assert runtime.default_threads() == 1
    monkeypatch.setattr(runtime, "idle_cpus_now", lambda: None)  # no /proc/stat: the load average
    assert runtime.default_threads() == 1
    assert runtime.default_threads(idle=1000.0) == most


def test_idle_cpus_read_proc_stat(tmp_path: Path) -> None:
    assert idle_cpus_now(0.01, tmp_path / "missing") is None
    measured = idle_cpus_now(0.05)
    if measured is not None:  # Linux
        assert 0.0 <= measured <= (os.cpu_count() or 1) + 1e-6


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_competing_load_spins_while_the_block_runs_and_ends_with_it() -> None:
    def spinning(pid: int) -> bool:
        # Running or runnable and using CPU (utime, field 14 of /proc/PID/stat), not sleeping.
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return fields[0] == "R" and int(fields[11]) > 0

    with competing_load(2) as pids:
        assert len(pids) == 2
        # On a crowded machine a fresh interpreter may still be importing (reading files) at
        # first: each must be seen spinning within a few seconds.
        deadline = time.monotonic() + 10.0
        waiting = set(pids)
        while waiting and time.monotonic() < deadline:
            waiting = {pid for pid in waiting if not spinning(pid)}
            time.sleep(0.05)
        assert not waiting
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.slow
def test_tiny_bench_reports_the_limit_the_precision_and_the_load() -> None:
    result = run_decision_bench(
        "vivit",
        "tiny",
        episodes=1,
        repeats=1,
        agreement_episodes=2,
        dataset_episodes=0,
        load=1,
        peak_size=256,
    )
    assert result.machine is not None and result.loaded is not None and result.precision is not None
    assert result.machine.decision_gflop > 0 and result.machine.peak_gflops["fp32"] > 0
    assert result.loaded.processes == 1 and result.loaded.vtlog_fp32_s > 0
    lines = list(format_report(result, "vtlog bench decision --preset tiny --load 1"))
    assert any(line.startswith("machine: ") for line in lines)
    assert any(
        line.startswith("limit: a 256x256 matmul (x @ W^T, as in a linear layer) on ") for line in lines
    )
    assert any(line.startswith("--precision auto -> ") for line in lines)
    assert any("x limit" in line for line in lines)
    assert any(line.startswith("under load: 1 busy competing") for line in lines)
