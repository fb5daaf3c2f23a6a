"""bf16 weight rounding with error feedback: what it promises, and that the fast path uses it."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from torch import Tensor

from vtlog.models import TACTILE_GRASP_GEOMETRY, VISUAL_GEOMETRY, build_grasp_model
from vtlog.models.calibrated_rounding import SecondMoments, round_with_error_feedback
from vtlog.models.inference import InferenceModel

FrameMaker = Callable[..., Tensor]


def _anisotropic_inputs(rows: int, features: int, seed: int) -> Tensor:
    """Rows whose energy is concentrated in a few directions plus a shared offset, as the
    layer-normed tokens of a transformer are."""
    offset = 0.5 * torch.randn(1, features, generator=torch.Generator().manual_seed(0))
    scales = torch.logspace(0, -3, features)
    return torch.randn(rows, features, generator=torch.Generator().manual_seed(seed)) * scales + offset


def _output_error(weight: Tensor, rounded: Tensor, inputs: Tensor) -> float:
    return float(((weight - rounded.float()) @ inputs.T).pow(2).mean().sqrt())


def test_error_feedback_halves_the_output_error_on_held_out_inputs() -> None:
    weight = torch.randn(192, 128, generator=torch.Generator().manual_seed(1)) * 0.02
    moments = SecondMoments(128)
    moments.add(_anisotropic_inputs(2000, 128, seed=2))
    rounded = round_with_error_feedback(weight, moments.matrix())
    assert rounded.dtype == torch.bfloat16 and rounded.shape == weight.shape
    held_out = _anisotropic_inputs(2000, 128, seed=3)  # same distribution, other rows
    nearest = _output_error(weight, weight.to(torch.bfloat16), held_out)
    feedback = _output_error(weight, rounded, held_out)
    # Measured: 0.54 of the nearest rounding's error here.
    assert feedback < 0.7 * nearest, (feedback, nearest)


def test_isotropic_inputs_give_nearest_rounding() -> None:
    # With H = I no column's error can be moved anywhere cheaper: nearest rounding is optimal.
    weight = torch.randn(40, 24, generator=torch.Generator().manual_seed(4))
    rounded = round_with_error_feedback(weight, torch.eye(24, dtype=torch.float64))
    assert torch.equal(rounded, weight.to(torch.bfloat16))


def test_mismatched_moments_and_empty_moments_are_refused() -> None:
    with pytest.raises(ValueError, match="do not match"):
        round_with_error_feedback(torch.zeros(4, 8), torch.eye(6, dtype=torch.float64))
    with pytest.raises(ValueError, match="no calibration inputs"):
        SecondMoments(8).matrix()


def _episode(make_frames: FrameMaker, seed: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    return (
        make_frames(1, 8, VISUAL_GEOMETRY, seed),
        make_frames(1, 8, TACTILE_GRASP_GEOMETRY, seed + 1),
        make_frames(1, 8, VISUAL_GEOMETRY, seed + 2),
        make_frames(1, 8, TACTILE_GRASP_GEOMETRY, seed + 3),
    )


def test_calibrated_bf16_vivit_tracks_fp32_closer_than_nearest_rounding(make_frames: FrameMaker) -> None:
    model = build_grasp_model("vivit", "small").eval()
    with torch.no_grad():
        # Scaled-up weights: inputs to the matmuls then depend on the frames, as in a trained model.
        for name, parameter in model.named_parameters():
            if "encoder" in name and parameter.ndim > 1:
                parameter.mul_(4.0)
    calibration = [_episode(make_frames, 10 * k) for k in range(2)]
    calibrated = InferenceModel(model, "bf16", calibration)
    nearest = InferenceModel(model, "bf16")
    reference = InferenceModel(model, "fp32")
    assert calibrated.calibrated and not nearest.calibrated
    assert not InferenceModel(model, "fp32", calibration).calibrated  # fp32 weights are not rounded
    errors = {"calibrated": 0.0, "nearest": 0.0}
    with torch.inference_mode():
        for k in range(3):  # episodes the calibration did not see
            inputs = _episode(make_frames, 100 + 10 * k)
            exact = reference.embed(*inputs)
            errors["calibrated"] += float((calibrated.embed(*inputs) - exact).abs().mean())
            errors["nearest"] += float((nearest.embed(*inputs) - exact).abs().mean())
    assert errors["calibrated"] < 0.8 * errors["nearest"], errors  # measured 0.34


def test_other_families_accept_calibration_and_stay_plain_bf16(make_frames: FrameMaker) -> None:
    model = build_grasp_model("timesformer", "tiny").eval()
    fast = InferenceModel(model, "bf16", [_episode(make_frames, 0)])
    assert not fast.calibrated
    with torch.inference_mode():
        assert fast.embed(*_episode(make_frames, 50)).shape == (1, 40)
