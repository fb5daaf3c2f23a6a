"""`vtlog bench decision --int8`: dynamic int8 encoders measured beside fp32, and the offer rule."""

from __future__ import annotations

import torch
from torch import nn

from vtlog.benchmarks.decision import CANDIDATE_THRESHOLDS, _inputs, decide, make_episodes
from vtlog.benchmarks.quantised import Int8Trial, int8_lines, measure_int8, quantised_copy
from vtlog.models import build_grasp_model
from vtlog.models.inference import InferenceModel


def _trial(int8_s: float, agree: int) -> Int8Trial:
    return Int8Trial("x86", int8_s, 1.2, 1.0, agree, 100, 1e-3)


def test_only_encoders_are_quantised_and_the_original_is_untouched() -> None:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny").eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    quantised = quantised_copy(model)
    linear_types = {type(m) for m in quantised.visual_encoder.modules() if "Linear" in type(m).__name__}
    assert linear_types and nn.Linear not in linear_types  # every encoder linear is the int8 kind
    assert any(type(m) is nn.Linear for m in quantised.head.modules())  # the head stays fp32
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_measure_int8_times_three_ways_and_counts_agreement() -> None:
    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny").eval()
    fast = InferenceModel(model, "fp32")
    thresholds = torch.tensor(CANDIDATE_THRESHOLDS)
    episodes = [_inputs(model, e) for e in make_episodes(model, 4, 0, "cpu")]
    trial = measure_int8(
        model,
        fast,
        episodes[:1],
        episodes,
        thresholds,
        lambda logits: decide(logits, CANDIDATE_THRESHOLDS),
        timings=1,
    )
    assert trial.episodes == 4 and 0 <= trial.agree <= 4
    assert trial.int8_s > 0 and trial.fp32_modules_s > 0 and trial.vtlog_fp32_s > 0
    # int8 rounds: its logits differ from fp32's, but not wildly (the encoders still work).
    assert 0 < trial.max_diff < 1.0


def test_the_verdict_follows_the_offer_rule() -> None:
    assert "would qualify" in int8_lines(_trial(0.5, 99))[-1]
    slow = int8_lines(_trial(1.1, 100))[-1]
    assert "not faster" in slow and "fewer than 99%" not in slow
    disagreeing = int8_lines(_trial(0.5, 98))[-1]
    assert "fewer than 99%" in disagreeing and "not faster" not in disagreeing


def test_the_cli_reports_the_int8_trial_on_its_own_episodes() -> None:
    from click.testing import CliRunner

    from vtlog_cli.main import cli

    args = ["bench", "decision", "--preset", "tiny", "--episodes", "1", "--repeats", "1"]
    args += ["--agreement-episodes", "2", "--dataset-episodes", "0", "--int8", "3", "--threads", "1"]
    done = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert done.exit_code == 0, done.output
    int8_line = next(line for line in done.output.splitlines() if line.startswith("int8 ("))
    assert "on 3 episodes" not in int8_line and "/3 episodes" in int8_line
    assert "--precision int8" in int8_line  # the verdict, either way
