"""Preset sizes match the paper's text and the reference code (parameter shapes)."""

from __future__ import annotations

import pytest

from vtlog.models import GraspOutcomeModel, build_grasp_model, build_slip_model
from vtlog.models.cnn_lstm import ResNet18


def _shapes(model: GraspOutcomeModel) -> dict[str, tuple[int, ...]]:
    return {name: tuple(p.shape) for name, p in model.named_parameters()}


@pytest.mark.parametrize(("preset", "depth", "heads"), [("paper", 16, 8), ("paper-code", 8, 16)])
def test_grasp_vivit_sizes(preset: str, depth: int, heads: int) -> None:
    model = build_grasp_model("vivit", preset)
    shapes = _shapes(model)
    encoder = model.visual_encoder
    assert encoder is not None
    assert len(encoder.blocks) == depth  # type: ignore[arg-type]
    assert encoder.blocks[0].attn.heads_per_branch == heads // 2  # type: ignore[index]
    assert shapes["visual_encoder.patch_embed.proj.weight"] == (256, 3, 12, 16)  # D, C, patch H, patch W
    assert shapes["tactile_encoder.patch_embed.proj.weight"] == (256, 3, 15, 20)
    assert shapes["tactile_encoder.pos_embed"] == (1, 1, 100, 256)
    assert shapes["visual_encoder.blocks.0.attn.qkv_spatial.weight"] == (768, 256)
    assert shapes["visual_encoder.blocks.0.attn.qkv_temporal.weight"] == (768, 256)
    assert shapes["visual_encoder.blocks.0.attn.proj.weight"] == (256, 512)
    assert shapes["visual_encoder.blocks.0.mlp.fc1.weight"] == (1024, 256)
    assert f"visual_encoder.blocks.{depth - 1}.mlp.fc2.weight" in shapes
    assert f"visual_encoder.blocks.{depth}.mlp.fc2.weight" not in shapes
    # The head of the paper: fusion 4D -> 40, threshold 1 -> 8 -> 20, MLP 60-30-15-3.
    assert shapes["head.fusion.weight"] == (40, 1024)
    assert shapes["head.threshold.fc1.weight"] == (8, 1)
    assert shapes["head.threshold.fc2.weight"] == (20, 8)
    assert shapes["head.fc1.weight"] == (30, 60)
    assert shapes["head.fc2.weight"] == (15, 30)
    assert shapes["head.out.weight"] == (3, 15)


def test_grasp_timesformer_paper_sizes() -> None:
    model = build_grasp_model("timesformer", "paper")
    shapes = _shapes(model)
    encoder = model.tactile_encoder
    assert encoder is not None
    assert len(encoder.blocks) == 16  # type: ignore[arg-type]
    assert encoder.blocks[0].temporal_attn.num_heads == 8  # type: ignore[index]
    assert shapes["tactile_encoder.cls_token"] == (1, 1, 256)
    assert shapes["tactile_encoder.pos_embed"] == (1, 101, 256)  # CLS + 10x10 patches
    assert shapes["tactile_encoder.time_embed"] == (1, 8, 1, 256)
    assert shapes["tactile_encoder.blocks.0.temporal_attn.qkv.weight"] == (768, 256)
    assert shapes["tactile_encoder.blocks.0.spatial_attn.qkv.weight"] == (768, 256)
    assert shapes["tactile_encoder.blocks.0.temporal_fc.weight"] == (256, 256)


def test_slip_paper_sizes() -> None:
    model = build_slip_model("timesformer", "paper")
    encoder = model.visual_encoder
    assert encoder is not None
    assert len(encoder.blocks) == 8  # type: ignore[arg-type]
    assert encoder.blocks[0].spatial_attn.num_heads == 16  # type: ignore[index]
    assert encoder.time_embed.shape == (1, 14, 1, 256)  # type: ignore[union-attr]


def test_resnet18_has_the_standard_parameter_count() -> None:
    # torchvision's resnet18 has 11,689,512 parameters, 513,000 of them in the 1000-class fc.
    assert sum(p.numel() for p in ResNet18(3, 64).parameters()) == 11_689_512 - 513_000
