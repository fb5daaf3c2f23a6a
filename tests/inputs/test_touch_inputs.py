"""A model that reads touch reads each episode's GelSight frames as their change from its no-contact
frame (the episode's first), 8 frames spread over each phase; training also reads each frame's
neighbour and the contact targets computed from the frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.episode_factory import write_test_episode
from vtlog.episode import Episode
from vtlog.episode.errors import EpisodeFileError
from vtlog.inputs.contact_targets import contact_shares
from vtlog.inputs.frames import resize_frame
from vtlog.inputs.model_inputs import inputs_for_model, read_grasp_inputs
from vtlog.models import build_grasp_model
from vtlog.models.input_spec import TOUCH_INPUTS
from vtlog.training.datasets import EpisodeRecord, GraspDataset


@pytest.fixture
def touch_episode(tmp_path: Path) -> Path:
    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=30, with_depth=False)
    return path


def test_a_touch_model_reads_the_change_from_the_episode_s_first_gelsight_frame(touch_episode: Path) -> None:
    episode = Episode.open(touch_episode)
    model = build_grasp_model("vivit", "tiny", head="concept", object_classes=["apple"])
    inputs = inputs_for_model(episode, model.spec)
    first = episode.frames("gelsight")[0].image()
    assert inputs.reference is not None
    np.testing.assert_array_equal(inputs.reference, resize_frame(first, (200, 150)))
    assert inputs.sequences["pinch_tactile"].frame_indices == (0, 4, 8, 12, 17, 21, 25, 29)
    assert inputs.sequences["slide_tactile"].frame_indices == (0, 4, 8, 12, 17, 21, 25, 29)
    tensor = inputs.tensors()["pinch_tactile"]
    assert tensor is not None
    frames = inputs.sequences["pinch_tactile"].frames.astype(np.float32)
    expected = (frames - inputs.reference.astype(np.float32)) * TOUCH_INPUTS.tactile_gain
    np.testing.assert_array_equal(tensor[0].numpy(), expected.transpose(0, 3, 1, 2))
    # The first pinch frame is the reference itself: no change at all.
    assert float(tensor[0, 0].abs().max()) == 0.0


def test_a_phase_shorter_than_the_model_s_frames_is_refused_naming_the_episode(tmp_path: Path) -> None:
    path = tmp_path / "short.mcap"
    write_test_episode(path, frames_per_phase=6, with_depth=False)
    with pytest.raises(EpisodeFileError, match="6 frames") as caught:
        read_grasp_inputs(Episode.open(path), inputs=TOUCH_INPUTS)
    assert str(path) in str(caught.value)


def test_training_reads_neighbours_and_contact_targets(touch_episode: Path, tmp_path: Path) -> None:
    record = EpisodeRecord(touch_episode, "test_0", "grasp", "apple", "apple", 1, 8.0)
    dataset = GraspDataset([record], object_classes=["apple"], cache=tmp_path / "cache", inputs=TOUCH_INPUTS,
                           touch_targets=True)  # fmt: skip
    sample = dataset[0]
    assert sample["reference"].shape == (3, 150, 200)
    assert sample["pinch_tactile_partners"].shape == sample["pinch_tactile"].shape == (8, 3, 150, 200)
    assert sample["pinch_visual_partners"].shape == (8, 3, 120, 160)
    assert sample["pinch_tactile_contact"].shape == (8, 10, 10)
    inputs = read_grasp_inputs(Episode.open(touch_episode), inputs=TOUCH_INPUTS, partners=True)
    assert inputs.reference is not None
    partners = inputs.sequences["pinch_tactile"].partners
    assert partners is not None
    expected = contact_shares(inputs.reference, partners, (10, 10))
    np.testing.assert_allclose(sample["pinch_tactile_partners_contact"].numpy(), expected)
    # Random pixels differ from the reference almost everywhere; the reference frame itself nowhere.
    assert float(sample["pinch_tactile_contact"][0].max()) == 0.0
    assert float(sample["pinch_tactile_contact"][1:].mean()) > 0.9
    # A second read comes from the cache, unchanged.
    again = dataset[0]
    assert dataset.cache is not None and dataset.cache.hits == 1
    for name, value in sample.items():
        np.testing.assert_array_equal(value.numpy(), again[name].numpy())


def test_contact_shares_follow_a_press() -> None:
    reference = np.full((150, 200, 3), 120, np.uint8)
    pressed = reference.copy()
    pressed[30:75, 40:100] += 40  # a press over 3 x 3 whole patches of 20 x 15 px
    shares = contact_shares(reference, pressed[None], (10, 10))[0]
    assert shares.shape == (10, 10)
    assert shares[2:5, 2:5].min() > 0.9
    assert shares[7:, 7:].max() == 0.0


@pytest.mark.parametrize("sensor", ["gelsight", "gelsight_mini"])
def test_contact_targets_find_real_presses(sensor: str) -> None:
    """Taxim's real calibration presses (a 4 mm ball on a GelSight and a GelSight Mini, 640x480),
    read at the model's 200x150 as a converted recording would be: the patches under the
    labelled contact are in contact, those far from it are not."""
    import importlib.util

    from vtlog.gelsight.depth import presses_from_datapack

    spec = importlib.util.find_spec("taxim")
    if spec is None or spec.origin is None:
        pytest.skip("taxim (the dev extra) is not installed")
    no_contact, presses = presses_from_datapack(Path(spec.origin).parent / "calib" / sensor / "dataPack.npz")
    reference = resize_frame(no_contact, (200, 150))
    scale = 200 / no_contact.shape[1]
    ys, xs = np.mgrid[0:10, 0:10]
    centres = np.stack([(xs + 0.5) * 20, (ys + 0.5) * 15], axis=-1)  # patch centres, px at 200x150
    inside, far = [], []
    for press in presses:
        shares = contact_shares(reference, resize_frame(press.image, (200, 150))[None], (10, 10))[0]
        distance = np.hypot(
            *(centres - np.array([press.centre_x, press.centre_y]) * scale).transpose(2, 0, 1)
        )
        radius = press.radius * scale
        inside.append(shares[distance < radius].mean())
        far.append(shares[distance > 3 * radius + 20].mean())
    assert np.median(inside) > 0.8, inside
    assert np.median(far) < 0.05, far
