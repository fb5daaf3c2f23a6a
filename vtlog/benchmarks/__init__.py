"""Every `vtlog bench ...` measurement: vtlog against a baseline, same run, same data (the CLI only
parses and prints). `episode_io` (write/read vs raw mcap), `conversion` (convert vs reading and
decode-checking the sources), `synth` (simulation vs encoding the same frames), `loading` (the
training loader vs the reference's), `decision` (a threshold decision vs the reference's),
`scale` (convert and replay on the local pool vs on Ray, at each worker count)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from vtlog.exports import lazy_exports

if TYPE_CHECKING:
    from vtlog.benchmarks.conversion import ConversionBenchResult, run_conversion_benchmark
    from vtlog.benchmarks.decision import DecisionBenchResult, format_report, run_decision_bench
    from vtlog.benchmarks.episode_io import IoBenchResult, run_io_benchmark
    from vtlog.benchmarks.loading import LoadBenchResult, run_load_benchmark
    from vtlog.benchmarks.scale import ScaleBenchResult, run_scale_bench
    from vtlog.benchmarks.synth import SynthBenchResult, run_synth_benchmark

__all__ = [
    "ConversionBenchResult",
    "DecisionBenchResult",
    "IoBenchResult",
    "LoadBenchResult",
    "ScaleBenchResult",
    "SynthBenchResult",
    "format_report",
    "run_conversion_benchmark",
    "run_decision_bench",
    "run_io_benchmark",
    "run_load_benchmark",
    "run_scale_bench",
    "run_synth_benchmark",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "ConversionBenchResult": "conversion",
        "run_conversion_benchmark": "conversion",
        "DecisionBenchResult": "decision",
        "format_report": "decision",
        "run_decision_bench": "decision",
        "IoBenchResult": "episode_io",
        "run_io_benchmark": "episode_io",
        "LoadBenchResult": "loading",
        "run_load_benchmark": "loading",
        "ScaleBenchResult": "scale",
        "run_scale_bench": "scale",
        "SynthBenchResult": "synth",
        "run_synth_benchmark": "synth",
    },
)
