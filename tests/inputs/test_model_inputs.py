"""An episode's model inputs are read once: the selected frames decoded once each, with their
capture times and recorded size, and frames of a size the model cannot take refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.episode_factory import write_test_episode
from vtlog.episode import Episode, Frame
from vtlog.episode.errors import EpisodeFileError
from vtlog.inputs.model_inputs import inputs_for_model, read_grasp_inputs
from vtlog.models import build_grasp_model
from vtlog.models.errors import CheckpointError
from vtlog.models.presets import PINCH_FRAME_INDICES, SLIDE_FRAME_INDICES


@pytest.fixture
def decodes(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, int]]:
    """(topic, capture time) of every frame decoded while the test runs."""
    seen: list[tuple[str, int]] = []
    decode = Frame.image

    def counting(frame: Frame) -> object:
        seen.append((frame.topic, frame.capture_ns))
        return decode(frame)

    monkeypatch.setattr(Frame, "image", counting)
    return seen


def test_the_selected_frames_are_decoded_once_each_with_their_capture_times(
    tmp_path: Path, decodes: list[tuple[str, int]]
) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=30, with_depth=False)
    episode = Episode.open(path)
    inputs = read_grasp_inputs(episode)
    assert len(decodes) == len(set(decodes)) == 4 * 8
    pinch = episode.frames("gelsight", phase="pinch")
    sequence = inputs.sequences["pinch_tactile"]
    assert sequence.frame_indices == PINCH_FRAME_INDICES
    assert sequence.capture_ns == tuple(pinch[i].capture_ns for i in PINCH_FRAME_INDICES)
    assert inputs.sequences["slide_visual"].frame_indices == SLIDE_FRAME_INDICES
    assert sequence.frames.shape == (8, 150, 200, 3) and sequence.recorded_size == (200, 150)
    assert inputs.sequences["pinch_visual"].frames.shape == (8, 120, 160, 3)


def test_a_tactile_model_reads_only_the_tactile_frames(
    tmp_path: Path, decodes: list[tuple[str, int]]
) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=30, with_depth=False)
    model = build_grasp_model("vivit", "tiny", "tactile")
    inputs = inputs_for_model(Episode.open(path), model.spec)
    assert set(inputs.sequences) == {"pinch_tactile", "slide_tactile"}
    assert {topic for topic, _ in decodes} == {"/gelsight/image"} and len(decodes) == 16
    tensors = inputs.tensors()
    assert tensors["pinch_visual"] is None and tensors["pinch_tactile"] is not None
    assert tuple(tensors["pinch_tactile"].shape) == (1, 8, 3, 150, 200)


def test_frames_of_a_size_the_checkpoint_does_not_take_are_refused_naming_both(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=30, with_depth=False, gelsight_size=(320, 240))
    model = build_grasp_model("vivit", "tiny", "visual_tactile")
    with pytest.raises(CheckpointError, match="gelsight frames are 320x240 but the checkpoint takes 200x150"):
        inputs_for_model(Episode.open(path), model.spec)


def test_a_phase_too_short_for_the_model_window_names_the_stream(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=12, with_depth=False)
    # the GelSight frames are chosen by index (the camera's are paired with them by capture time)
    with pytest.raises(EpisodeFileError, match=r"the pinch /gelsight/image stream has 12 frames"):
        read_grasp_inputs(Episode.open(path))
    with pytest.raises(EpisodeFileError, match=r"the pinch /realsense/color/image stream has 12 frames"):
        read_grasp_inputs(Episode.open(path), modalities=("visual",))


@pytest.mark.parametrize("camera_size", [(160, 120), (320, 240), (640, 480)])
def test_camera_frames_at_one_two_or_four_times_the_input_size_are_read(
    tmp_path: Path, camera_size: tuple[int, int]
) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(
        path, frames_per_phase=30, with_depth=False, camera_format="png", camera_size=camera_size
    )
    model = build_grasp_model("vivit", "tiny", "visual_tactile")
    sequence = inputs_for_model(Episode.open(path), model.spec).sequences["pinch_visual"]
    assert sequence.frames.shape == (8, 120, 160, 3) and sequence.recorded_size == camera_size


def test_camera_frames_of_no_whole_multiple_of_the_input_size_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    write_test_episode(
        path, frames_per_phase=30, with_depth=False, camera_format="png", camera_size=(480, 360)
    )
    model = build_grasp_model("vivit", "tiny", "visual_tactile")
    with pytest.raises(
        CheckpointError,
        match="camera frames are 480x360 but the checkpoint takes 160x120 or 320x240 or 640x480",
    ):
        inputs_for_model(Episode.open(path), model.spec)
