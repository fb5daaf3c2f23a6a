"""The input specification a checkpoint records: versions, frame selection, the tactile change,
and that a spec written before it existed reads exactly as it did."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vtlog.inputs.model_inputs import batch_tensor, partner_indices, sequence_tensor
from vtlog.models import build_grasp_model, default_spec
from vtlog.models.errors import ModelInputError
from vtlog.models.input_spec import PAPER_INPUTS, TOUCH_INPUTS, InputSpec, spread_indices
from vtlog.models.presets import ModelSpec


def test_spread_indices_reach_the_phase_s_last_frame() -> None:
    assert spread_indices(30, 8) == (0, 4, 8, 12, 17, 21, 25, 29)
    assert spread_indices(8, 8) == tuple(range(8))
    assert spread_indices(61, 8)[-1] == 60
    with pytest.raises(ModelInputError, match="cannot give 8 distinct frames"):
        spread_indices(7, 8)


def test_paper_inputs_select_the_paper_s_frames() -> None:
    assert PAPER_INPUTS.indices("pinch", 30, 8) == tuple(range(0, 22, 3))
    assert PAPER_INPUTS.indices("slide", 30, 8) == tuple(range(8, 30, 3))
    assert TOUCH_INPUTS.indices("pinch", 30, 8)[-1] == 29  # through the deepest press


def test_an_older_spec_reads_and_writes_exactly_as_before() -> None:
    # A checkpoint's "model" entry as vtlog wrote it before input versions existed.
    old = {
        "family": "vivit", "preset": "tiny", "task": "grasp", "modality": "visual_tactile",
        "visual": {"image_size": [160, 120], "patch_size": [16, 12]},
        "tactile": {"image_size": [200, 150], "patch_size": [20, 15]},
        "num_frames": 8, "head": "interval",
    }  # fmt: skip
    spec = ModelSpec.from_json(old)
    assert spec.inputs == PAPER_INPUTS and not spec.contact_head and not spec.fused_norm
    assert json.loads(json.dumps(spec.to_json())) == old


def test_a_touch_spec_round_trips_with_its_version() -> None:
    model = build_grasp_model("vivit", "tiny", object_classes=["apple", "lemon"], head="concept")
    data = json.loads(json.dumps(model.spec.to_json()))
    assert data["inputs"]["version"] == 2 and data["inputs"]["tactile"] == "difference"
    assert data["contact_head"] is True and data["fused_norm"] is True
    assert ModelSpec.from_json(data) == model.spec


@pytest.mark.parametrize(
    "inputs",
    [
        {"version": 3, "pinch": "spread", "slide": "spread"},
        {"version": 2, "pinch": "spread", "slide": "spread", "tactile": "depth"},
        {"version": 2, "pinch": "spread", "slide": "spread", "tactile_gain": -1},
        {"version": 2, "pinch": [-1, 2], "slide": "spread"},
        {"version": 2, "pinch": "everything", "slide": "spread"},
    ],
)
def test_a_malformed_input_spec_is_refused(inputs: dict[str, object]) -> None:
    with pytest.raises((ModelInputError, ValueError, TypeError)):
        InputSpec.from_json(inputs)


def test_the_concept_head_needs_the_touch_options() -> None:
    spec = default_spec("vivit", "tiny", "grasp", "visual_tactile")
    with pytest.raises(ModelInputError, match="concept head"):
        ModelSpec(**{**spec.__dict__, "head": "concept"})
    with pytest.raises(ModelInputError, match="tactile"):
        ModelSpec(**{**default_spec("vivit", "tiny", "grasp", "visual").__dict__, "contact_head": True})


def test_the_tactile_change_is_the_gain_times_the_difference_from_the_no_contact_frame() -> None:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (2, 8, 15, 20, 3), dtype=np.uint8)
    reference = rng.integers(0, 255, (15, 20, 3), dtype=np.uint8)
    change = sequence_tensor(frames, "tactile", TOUCH_INPUTS, reference)
    expected = (frames.astype(np.float32) - reference.astype(np.float32)) * TOUCH_INPUTS.tactile_gain
    assert change.shape == (2, 8, 3, 15, 20)
    np.testing.assert_array_equal(change.numpy(), expected.transpose(0, 1, 4, 2, 3))
    # The camera, and any sequence of a paper-input model, stays raw pixels.
    raw = sequence_tensor(frames, "visual", TOUCH_INPUTS, reference)
    np.testing.assert_array_equal(raw.numpy(), frames.astype(np.float32).transpose(0, 1, 4, 2, 3))
    np.testing.assert_array_equal(sequence_tensor(frames, "tactile", PAPER_INPUTS).numpy(), raw.numpy())
    # The training cache's channel-first layout gives the same tensor.
    layout = batch_tensor(
        torch.from_numpy(frames.transpose(0, 1, 4, 2, 3).copy()),
        "tactile",
        TOUCH_INPUTS,
        torch.from_numpy(np.broadcast_to(reference.transpose(2, 0, 1), (2, 3, 15, 20)).copy()),
    )
    np.testing.assert_array_equal(layout.numpy(), change.numpy())
    with pytest.raises(ModelInputError, match="no-contact frame"):
        sequence_tensor(frames, "tactile", TOUCH_INPUTS)


def test_jitter_partners_stay_inside_the_phase() -> None:
    assert partner_indices((0, 4, 29), 30) == (1, 5, 28)
    assert partner_indices((0,), 1) == (0,)
