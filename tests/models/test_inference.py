"""The fast inference path computes the model's function: fp32 to rounding, bf16 to bf16 rounding."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from torch import Tensor, nn

from vtlog.models import (
    FAMILIES,
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
    ModelInputError,
    ViViTEncoder,
    build_grasp_model,
)
from vtlog.models.inference import InferenceModel, inference_model

THRESHOLDS = torch.arange(4.0, 17.0)
FrameMaker = Callable[..., Tensor]


def _inputs(make_frames: FrameMaker, batch: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    # Distinct pinch and slide sequences, so a mix-up of batch order would show.
    return (
        make_frames(batch, 8, VISUAL_GEOMETRY, 1),
        make_frames(batch, 8, TACTILE_GRASP_GEOMETRY, 2) * 0.6,
        make_frames(batch, 8, VISUAL_GEOMETRY, 3) * 0.3 + 100,
        make_frames(batch, 8, TACTILE_GRASP_GEOMETRY, 4),
    )


@pytest.mark.parametrize("family", FAMILIES)
def test_fp32_fast_path_equals_model_embed(family: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny").eval()  # type: ignore[arg-type]
    inputs = _inputs(make_frames, 3)
    fast = InferenceModel(model, "fp32")
    with torch.inference_mode():
        fused = model.embed(*inputs)
        logits = model.score_thresholds(fused, THRESHOLDS)
        fast_fused = fast.embed(*inputs)
        fast_logits = fast.score_thresholds(fast_fused, THRESHOLDS)
    assert fast_fused.dtype == torch.float32 and fast_fused.shape == fused.shape == (3, 40)
    assert (fast_fused - fused).abs().max() <= 1e-5 * fused.abs().max()
    assert torch.equal(fast_logits.argmax(-1), logits.argmax(-1))
    assert (fused[0] - fused[1]).abs().max() > 1e-3  # not vacuous: episodes differ


@pytest.mark.parametrize("family", FAMILIES)
def test_bf16_fast_path_is_bf16_rounding_of_fp32(family: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny").eval()  # type: ignore[arg-type]
    inputs = _inputs(make_frames, 2)
    with torch.inference_mode():
        fused = model.embed(*inputs)
        # Under an enclosing autocast too: the fast path decides its own dtypes.
        with torch.autocast("cpu", dtype=torch.bfloat16):
            fast_fused = InferenceModel(model, "bf16").embed(*inputs)
    assert fast_fused.dtype == torch.float32
    error = float((fast_fused - fused).abs().max() / fused.abs().max())
    assert 0 < error < 3e-2  # bf16 has 8 mantissa bits: about 0.4% per op, not exact
    assert model.visual_encoder is not None
    assert next(model.visual_encoder.parameters()).dtype == torch.float32  # the model is untouched


def test_vivit_fast_path_at_paper_width(make_frames: FrameMaker) -> None:
    # Paper width and heads (D=256, 8 heads: head size 64) with 2 of the 16 blocks keep it quick.
    model = build_grasp_model("vivit", "paper").eval()
    for encoder in (model.visual_encoder, model.tactile_encoder):
        assert isinstance(encoder, ViViTEncoder)
        encoder.blocks = nn.ModuleList(list(encoder.blocks)[:2])
    inputs = _inputs(make_frames, 1)
    with torch.inference_mode():
        fused = model.embed(*inputs)
        fused32 = InferenceModel(model, "fp32").embed(*inputs)
        fused16 = InferenceModel(model, "bf16").embed(*inputs)
    scale = fused.abs().max()
    assert (fused32 - fused).abs().max() <= 1e-5 * scale
    assert (fused16 - fused).abs().max() <= 3e-2 * scale


def test_cached_inference_model_follows_weight_updates() -> None:
    model = build_grasp_model("vivit", "tiny").eval()
    first = inference_model(model, "bf16")
    assert inference_model(model, "bf16") is first
    assert inference_model(model, "fp32") is not first
    with torch.no_grad():
        next(model.parameters()).add_(1.0)  # what an optimiser step or load_state_dict does
    assert inference_model(model, "bf16") is not first


def test_unknown_precision_is_refused() -> None:
    model = build_grasp_model("vivit", "tiny").eval()
    with pytest.raises(ModelInputError, match="precision"):
        InferenceModel(model, "fp16")  # type: ignore[arg-type]


def test_fast_path_folds_the_input_centring(make_frames: FrameMaker) -> None:
    # A data-set centre per channel (as training sets it) is folded into the patch bias.
    model = build_grasp_model("vivit", "tiny").eval()
    for encoder, centre in (
        (model.visual_encoder, (0.2, 0.3, 0.4)),
        (model.tactile_encoder, (0.66, 0.7, 0.6)),
    ):
        assert isinstance(encoder, ViViTEncoder)
        encoder.patch_embed.set_pixel_mean(torch.tensor(centre))
    inputs = _inputs(make_frames, 2)
    with torch.inference_mode():
        fused = model.embed(*inputs)
        fast_fused = InferenceModel(model, "fp32").embed(*inputs)
    assert (fast_fused - fused).abs().max() <= 1e-5 * fused.abs().max()
