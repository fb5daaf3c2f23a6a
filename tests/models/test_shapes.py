"""Output shapes of every family, task and modality, including non-square images and patches."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from vtlog.models import (
    FAMILIES,
    MODALITIES,
    TACTILE_GRASP_GEOMETRY,
    TACTILE_SLIP_GEOMETRY,
    VISUAL_GEOMETRY,
    InputGeometry,
    ModelInputError,
    build_grasp_model,
    build_slip_model,
)
from vtlog.models.attention import PatchEmbedding

FrameMaker = Callable[..., torch.Tensor]


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("modality", MODALITIES)
def test_grasp_model_shapes(family: str, modality: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny", modality).eval()  # type: ignore[arg-type]
    pv, sv = make_frames(2, 8, VISUAL_GEOMETRY, 1), make_frames(2, 8, VISUAL_GEOMETRY, 2)
    pt, st = make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 3), make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 4)
    with torch.inference_mode():
        fused = model.embed(pv, pt, sv, st)
        logits = model.score_thresholds(fused, torch.arange(4.0, 17.0))
        single = model(pv, pt, sv, st, torch.tensor([5.0, 9.0]))
    assert fused.shape == (2, 40)
    assert logits.shape == (2, 13, 3)
    assert single.shape == (2, 3)
    # The fusion sees 2 sequences per modality used.
    per_modality = 2 if modality != "visual_tactile" else 4
    encoders = [e for e in (model.visual_encoder, model.tactile_encoder) if e is not None]
    assert model.head.fusion.in_features == per_modality * encoders[0].embed_dim


def test_single_modality_model_ignores_the_other_modality_and_needs_its_own(make_frames: FrameMaker) -> None:
    model = build_grasp_model("vivit", "tiny", "tactile").eval()
    pt, st = make_frames(1, 8, TACTILE_GRASP_GEOMETRY, 3), make_frames(1, 8, TACTILE_GRASP_GEOMETRY, 4)
    assert model.visual_encoder is None
    with torch.inference_mode():
        assert model.embed(None, pt, None, st).shape == (1, 40)
        with pytest.raises(ModelInputError, match="tactile"):
            model.embed(None, None, None, st)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("modality", MODALITIES)
def test_slip_model_shapes(family: str, modality: str, make_frames: FrameMaker) -> None:
    model = build_slip_model(family, "tiny", modality).eval()  # type: ignore[arg-type]
    visual = make_frames(2, 14, VISUAL_GEOMETRY, 1)
    tactile = make_frames(2, 14, TACTILE_SLIP_GEOMETRY, 2)
    with torch.inference_mode():
        assert model(visual, tactile).shape == (2, 2)


def test_non_square_patch_grid_keeps_patch_order() -> None:
    # 80x45 with 20x15 patches -> 4 across, 3 down: a row-major grid that is not square.
    geometry = InputGeometry((80, 45), (20, 15))
    embed = PatchEmbedding(geometry, dim=4)
    frames = torch.zeros(1, 2, 3, 45, 80)
    frames[0, 1, :, 15:30, 60:80] = 255.0  # frame 1, patch row 1, column 3 -> token 1*4+3 = 7
    with torch.no_grad():
        tokens = embed(frames) - embed(torch.zeros_like(frames))
    assert tokens.shape == (1, 2, 12, 4)
    changed = (tokens.abs().sum(-1) > 0).nonzero().tolist()
    assert changed == [[0, 1, 7]]


@pytest.mark.parametrize("family", ["timesformer", "vivit"])
def test_non_square_grid_model_runs(family: str, make_frames: FrameMaker) -> None:
    geometry = InputGeometry((80, 45), (20, 15))
    model = build_grasp_model(family, "tiny", "tactile", tactile=geometry, num_frames=3).eval()  # type: ignore[arg-type]
    frames = make_frames(2, 3, geometry)
    with torch.inference_mode():
        assert model.embed(None, frames, None, frames).shape == (2, 40)


def test_wrong_frame_shape_is_a_clear_error(make_frames: FrameMaker) -> None:
    model = build_grasp_model("vivit", "tiny", "visual")
    wrong = make_frames(1, 8, TACTILE_GRASP_GEOMETRY)
    with pytest.raises(ModelInputError, match=r"\(B, T, 3, 120, 160\)"):
        model.embed(wrong, None, wrong, None)
    with pytest.raises(ModelInputError, match="8 frames"):
        short = make_frames(1, 5, VISUAL_GEOMETRY)
        model.embed(short, None, short, None)


def test_patch_size_must_divide_image() -> None:
    with pytest.raises(ModelInputError, match="whole number"):
        InputGeometry((200, 150), (30, 15))
