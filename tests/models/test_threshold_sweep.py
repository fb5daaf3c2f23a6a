"""Embedding once and scoring all thresholds in one head call equals the per-threshold forward."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from vtlog.models import FAMILIES, TACTILE_GRASP_GEOMETRY, VISUAL_GEOMETRY, ModelInputError, build_grasp_model

THRESHOLDS = torch.arange(4.0, 17.0)


FrameMaker = Callable[..., torch.Tensor]


@pytest.mark.parametrize("family", FAMILIES)
def test_batched_sweep_equals_forward_per_threshold(family: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny").eval()  # type: ignore[arg-type]
    pv, sv = make_frames(3, 8, VISUAL_GEOMETRY, 1), make_frames(3, 8, VISUAL_GEOMETRY, 2)
    pt, st = make_frames(3, 8, TACTILE_GRASP_GEOMETRY, 3), make_frames(3, 8, TACTILE_GRASP_GEOMETRY, 4)
    with torch.inference_mode():
        sweep = model.score_thresholds(model.embed(pv, pt, sv, st), THRESHOLDS)
        per_threshold = torch.stack(
            [model(pv, pt, sv, st, torch.full((3,), float(t))) for t in THRESHOLDS], dim=1
        )
    assert sweep.shape == per_threshold.shape == (3, 13, 3)
    # Only float rounding may differ (the batched matmul sums in another order): 1e-6 of the logit scale.
    scale = per_threshold.abs().max()
    assert (sweep - per_threshold).abs().max() <= 1e-6 * scale
    assert torch.equal(sweep.argmax(-1), per_threshold.argmax(-1))
    # Not vacuous: different thresholds give different logits.
    assert (sweep[:, 0] - sweep[:, -1]).abs().max() > 1e-2


def test_per_sample_thresholds(make_frames: FrameMaker) -> None:
    model = build_grasp_model("vivit", "tiny").eval()
    pv, pt = make_frames(2, 8, VISUAL_GEOMETRY, 1), make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 3)
    with torch.inference_mode():
        fused = model.embed(pv, pt, pv, pt)
        per_sample = model.score_thresholds(fused, torch.tensor([[4.0, 5.0], [6.0, 7.0]]))
        shared = model.score_thresholds(fused, torch.tensor([4.0, 5.0, 6.0, 7.0]))
        with pytest.raises(ModelInputError, match="thresholds"):
            model.score_thresholds(fused, torch.zeros(3, 2))
    torch.testing.assert_close(per_sample[0], shared[0, :2], rtol=0, atol=1e-6)
    torch.testing.assert_close(per_sample[1], shared[1, 2:], rtol=0, atol=1e-6)
