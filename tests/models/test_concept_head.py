"""The concept head: a grasp embedding of the fused values followed by the concepts, the outcome
read from the concepts alone, the same numbers on the fast inference path and after a save."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vtlog.models import build_grasp_model, load_checkpoint, save_checkpoint
from vtlog.models.grasp_model import CONTACT_FLOOR, GraspOutcomeModel
from vtlog.models.heads import ConceptOutcomeHead
from vtlog.models.inference import InferenceModel

CLASSES = ("apple", "lemon", "plum")


def _inputs(seed: int = 0) -> tuple[torch.Tensor, ...]:
    generator = torch.Generator().manual_seed(seed)
    visual = torch.rand(2, 8, 3, 120, 160, generator=generator) * 255
    tactile = torch.randn(2, 8, 3, 150, 200, generator=generator) * 20
    return visual, tactile, visual.flip(0), tactile.flip(0)


@pytest.fixture(params=["vivit", "timesformer", "cnn_lstm"])
def model(request: pytest.FixtureRequest) -> GraspOutcomeModel:
    torch.manual_seed(0)
    return build_grasp_model(request.param, "tiny", object_classes=CLASSES, head="concept").eval()


def test_the_embedding_is_the_fused_values_then_touch_then_class(model: GraspOutcomeModel) -> None:
    with torch.no_grad():
        embedding = model.embed(*_inputs())
    assert isinstance(model.head, ConceptOutcomeHead)
    assert embedding.shape == (2, 40 + 2 + len(CLASSES))
    concepts = model.concepts(embedding)
    assert concepts is not None
    assert model.concept_names() == (
        "log_pinch_peak_contact",
        "log_slide_mean_contact",
        "p_apple",
        "p_lemon",
        "p_plum",
    )
    touch, classes = concepts[:, :2], concepts[:, 2:]
    assert bool((touch >= torch.log(torch.tensor(CONTACT_FLOOR))).all() and (touch <= 0).all())
    torch.testing.assert_close(classes.sum(dim=1), torch.ones(2))
    torch.testing.assert_close(
        classes,
        torch.softmax(model.object_head(model.fused_part(embedding)), dim=1),  # type: ignore[misc]
    )


def test_the_outcome_reads_the_concepts_alone(model: GraspOutcomeModel) -> None:
    with torch.no_grad():
        embedding = model.embed(*_inputs())
        thresholds = torch.arange(4.0, 17.0)
        scored = model.score_thresholds(embedding, thresholds)
        changed = embedding.clone()
        changed[:, :40] += 5.0  # the fused part: only the object head reads it, through the concepts
        torch.testing.assert_close(model.score_thresholds(changed, thresholds), scored)
        touched = embedding.clone()
        touched[:, 40] -= 3.0  # a smaller pinch contact moves the interval
        assert not torch.allclose(model.score_thresholds(touched, thresholds), scored)
    assert scored.shape == (2, 13, 3)


def test_the_fast_path_and_a_saved_checkpoint_give_the_same_grasp_embedding(
    model: GraspOutcomeModel, tmp_path: Path
) -> None:
    with torch.no_grad():
        reference = model.embed(*_inputs())
        fast = InferenceModel(model, "fp32").embed(*_inputs())
    torch.testing.assert_close(fast, reference, rtol=1e-5, atol=1e-5)
    save_checkpoint(model, None, tmp_path / "ckpt")
    loaded, config = load_checkpoint(tmp_path / "ckpt")
    assert config.spec == model.spec
    with torch.no_grad():
        torch.testing.assert_close(loaded.embed(*_inputs()), reference)  # type: ignore[union-attr]


def test_a_model_without_object_classes_reads_touch_alone() -> None:
    model = build_grasp_model("vivit", "tiny", head="concept").eval()
    with torch.no_grad():
        embedding = model.embed(*_inputs())
    assert embedding.shape == (2, 42) and model.concept_names() == (
        "log_pinch_peak_contact",
        "log_slide_mean_contact",
    )
