"""The attention-weights path, ViViT's half-spatial/half-temporal heads and TimeSformer's blocks."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from vtlog.models import (
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
    ModelInputError,
    build_grasp_model,
    build_slip_model,
)
from vtlog.models.presets import PRESETS
from vtlog.models.timesformer import DividedSpaceTimeBlock
from vtlog.models.vivit import FactorisedDotProductAttention

FrameMaker = Callable[..., torch.Tensor]


@pytest.mark.parametrize("family", ["timesformer", "vivit"])
def test_weights_path_equals_sdpa_path(family: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny").eval()  # type: ignore[arg-type]
    pv, sv = make_frames(2, 8, VISUAL_GEOMETRY, 1), make_frames(2, 8, VISUAL_GEOMETRY, 2)
    pt, st = make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 3), make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 4)
    with torch.inference_mode():
        fast = model.embed(pv, pt, sv, st)
        explicit, attention = model.embed_with_attention(pv, pt, sv, st)
    torch.testing.assert_close(explicit, fast, rtol=1e-5, atol=1e-5)
    assert set(attention) == {"pinch_visual", "pinch_tactile", "slide_visual", "slide_tactile"}
    depth, heads = PRESETS["tiny"]["grasp"].depth, PRESETS["tiny"]["grasp"].num_heads
    for maps in attention.values():
        assert len(maps) == depth
        for block in maps:
            torch.testing.assert_close(block.spatial.sum(-1), torch.ones(block.spatial.shape[:-1]))
            torch.testing.assert_close(block.temporal.sum(-1), torch.ones(block.temporal.shape[:-1]))
            if family == "timesformer":
                assert block.temporal.shape == (2, 100, heads, 8, 8)
                assert block.spatial.shape == (2, 8, heads, 101, 101)  # CLS + 100 patches
            else:
                assert block.temporal.shape == (2, 100, heads // 2, 8, 8)
                assert block.spatial.shape == (2, 8, heads // 2, 100, 100)
    # Pinch and slide maps come from different inputs, so they differ.
    assert not torch.equal(attention["pinch_visual"][0].spatial, attention["slide_visual"][0].spatial)


def test_slip_weights_path_equals_sdpa_path(make_frames: FrameMaker) -> None:
    model = build_slip_model("timesformer", "tiny").eval()
    visual, tactile = make_frames(1, 14, VISUAL_GEOMETRY, 1), make_frames(1, 14, VISUAL_GEOMETRY, 2)
    with torch.inference_mode():
        explicit, attention = model.forward_with_attention(visual, tactile)
        torch.testing.assert_close(explicit, model(visual, tactile), rtol=1e-5, atol=1e-5)
    assert set(attention) == {"visual", "tactile"}


def test_cnn_lstm_has_no_attention_to_return(make_frames: FrameMaker) -> None:
    model = build_grasp_model("cnn_lstm", "tiny", "visual")
    frames = make_frames(1, 8, VISUAL_GEOMETRY)
    with pytest.raises(ModelInputError, match="no attention"):
        model.embed_with_attention(frames, None, frames, None)


def _perturbed_outputs(module: torch.nn.Module, x: torch.Tensor, frame: int, patch: int) -> torch.Tensor:
    """Which (frame, patch) outputs change when one input token (frame, patch) changes."""
    y = x.clone()
    y[:, frame, patch] += 3.0 * torch.randn(x.shape[-1])  # not a constant: LayerNorm would remove it
    with torch.no_grad():
        delta = module(y)[0] - module(x)[0]
    return (delta.abs().amax(dim=(0, -1)) > 1e-6).nonzero().tolist()  # type: ignore[no-any-return]


def test_vivit_spatial_heads_mix_only_within_a_frame_and_temporal_only_within_a_patch() -> None:
    dim = 16
    attn = FactorisedDotProductAttention(dim, num_heads=4)
    x = torch.randn(1, 5, 6, dim)  # B, T=5 frames, N=6 patches, D
    spatial_only = FactorisedDotProductAttention(dim, 4)
    spatial_only.load_state_dict(attn.state_dict())
    temporal_only = FactorisedDotProductAttention(dim, 4)
    temporal_only.load_state_dict(attn.state_dict())
    with torch.no_grad():
        spatial_only.proj.weight[:, dim:] = 0  # silence the temporal half
        temporal_only.proj.weight[:, :dim] = 0  # silence the spatial half
    # Spatial half: frame 2 patch 4 reaches every patch of frame 2 and nothing else.
    assert _perturbed_outputs(spatial_only, x, 2, 4) == [[2, n] for n in range(6)]
    # Temporal half: it reaches patch 4 in every frame and nothing else.
    assert _perturbed_outputs(temporal_only, x, 2, 4) == [[t, 4] for t in range(5)]
    # Both halves together: the union.
    together = _perturbed_outputs(attn, x, 2, 4)
    assert sorted(together) == sorted([[2, n] for n in range(6)] + [[t, 4] for t in range(5) if t != 2])


def test_vivit_output_depends_on_frame_order(make_frames: FrameMaker) -> None:
    model = build_grasp_model("vivit", "tiny", "visual").eval()
    encoder = model.visual_encoder
    assert encoder is not None
    with torch.no_grad():
        encoder.time_embed.normal_(std=1.0)
    frames = make_frames(1, 8, VISUAL_GEOMETRY)
    with torch.inference_mode():
        assert not torch.allclose(encoder(frames), encoder(frames.flip(1)), atol=1e-4)


def test_timesformer_temporal_and_spatial_sublayers_mix_the_right_tokens() -> None:
    block = DividedSpaceTimeBlock(dim=16, num_heads=2, mlp_ratio=2.0)
    with torch.no_grad():
        for p in block.parameters():
            p.normal_(std=0.3)
    x, cls = torch.randn(1, 5, 6, 16), torch.randn(1, 1, 16)
    y = x.clone()
    y[:, 2, 4] += 3.0 * torch.randn(16)
    with torch.no_grad():
        temporal_delta = block.temporal(y)[0] - block.temporal(x)[0]
        spatial_delta = block.spatial(y, cls)[0] - block.spatial(x, cls)[0]
        cls_delta = block.spatial(y, cls)[1] - block.spatial(x, cls)[1]
    assert (temporal_delta[0].abs().amax(-1) > 1e-6).nonzero().tolist() == [[t, 4] for t in range(5)]
    assert (spatial_delta[0].abs().amax(-1) > 1e-6).nonzero().tolist() == [[2, n] for n in range(6)]
    assert cls_delta.abs().max() > 1e-6  # the CLS token attends to every frame's patches


def test_timesformer_embedding_is_the_cls_token(make_frames: FrameMaker) -> None:
    model = build_grasp_model("timesformer", "tiny", "visual").eval()
    encoder = model.visual_encoder
    assert encoder is not None
    frames = make_frames(1, 8, VISUAL_GEOMETRY)
    captured: list[torch.Tensor] = []
    handle = encoder.norm.register_forward_hook(lambda _m, inputs, _out: captured.append(inputs[0]))
    with torch.inference_mode():
        out = encoder(frames)
    handle.remove()
    # The final norm sees only the CLS token (B, D), not the T*N patch tokens.
    assert captured[0].shape == (1, encoder.embed_dim)
    # Every frame reaches the CLS output.
    for t in (0, 7):
        changed = frames.clone()
        changed[:, t] = 255 - changed[:, t]
        with torch.inference_mode():
            assert not torch.allclose(encoder(changed), out, atol=1e-5)
