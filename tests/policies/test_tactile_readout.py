"""The tactile readout: an interval fitted to censored labels as a function of the pinch's largest
GelSight contact patch, and what it needs from an episode."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import torch

from tests.episode_factory import write_test_episode
from vtlog.episode.reader import Episode, PhaseSegment
from vtlog.errors import VtlogError
from vtlog.gelsight.depth import spearman
from vtlog.policies.feature_readout import FeatureReadout
from vtlog.policies.interval_fit import fit_interval
from vtlog.policies.tactile import (
    MIN_TACTILE_LABELS,
    TACTILE_FEATURES,
    fit_tactile_readout,
    peak_contact_fraction,
    tactile_features,
)

CANDIDATES = np.arange(4.0, 17.0)


def _grasps(count: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Objects whose safe interval moves with the depth their pinch reaches (stiffer objects
    both press the gel deeper and bruise later): depth d in 4..10, safe from d to d + 2.5.
    Each is recorded once at a random threshold. Returns depth, low, threshold, outcome."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(4.0, 10.0, count)
    low = depth
    threshold = rng.choice(CANDIDATES, count)
    outcome = np.where(threshold < low, 0, np.where(threshold > low + 2.5, 2, 1))
    return depth, low, threshold, outcome


def _press(radius: float, size: tuple[int, int] = (120, 160)) -> np.ndarray:
    """A GelSight-like frame: flat grey with a coloured disc of `radius` px where it is pressed."""
    frame = np.full((*size, 3), 90, np.uint8)
    yy, xx = np.mgrid[: size[0], : size[1]]
    frame[(yy - size[0] / 2) ** 2 + (xx - size[1] / 2) ** 2 <= radius**2] = (150, 60, 110)
    return frame


def test_the_peak_contact_is_the_largest_patch_against_the_sensor_before_contact() -> None:
    frames = [_press(0), _press(10), _press(30), _press(20)]
    expected = np.pi * 30**2 / (120 * 160)
    assert (
        abs(peak_contact_fraction(_press(0), frames) - expected) < 0.15 * expected
    )  # the blur widens the rim
    growing = [peak_contact_fraction(_press(0), [_press(r)]) for r in (10, 20, 30)]
    assert growing == sorted(growing) and growing[0] > 0
    assert peak_contact_fraction(_press(0), [_press(0)]) == 0.0  # nothing touched


def test_a_large_frame_gives_the_patch_of_its_working_size_copy() -> None:
    """640x480 frames are shrunk to 200 px wide first (10x cheaper); the fraction stays the disc's."""
    large = peak_contact_fraction(_press(0, (480, 640)), [_press(120, (480, 640))])
    expected = np.pi * 120**2 / (480 * 640)
    assert abs(large - expected) < 0.1 * expected


def test_an_episode_gives_the_peak_of_its_pinch_frames(tmp_path: Path) -> None:
    write_test_episode(tmp_path / "ep.mcap", frames_per_phase=10, with_depth=False)
    episode = Episode.open(tmp_path / "ep.mcap")
    pinch = [f.image() for f in episode.frames("gelsight", "pinch")]
    assert len(pinch) == 10
    # Against the episode's first frame; the slide's frames are not read.
    assert tactile_features(episode) == [peak_contact_fraction(pinch[0], pinch)]


def test_the_readout_follows_the_depth_and_beats_one_fixed_threshold() -> None:
    depth, _, threshold, outcome = _grasps(40, seed=0)
    readout = fit_tactile_readout([[d] for d in depth], list(threshold), list(outcome))
    assert readout is not None and readout.feature_names == TACTILE_FEATURES and readout.labels == 40
    test_depth, test_low, _, _ = _grasps(300, seed=1)
    chosen = np.array(
        [CANDIDATES[int(np.argmax(readout.safe_probability([d], CANDIDATES)))] for d in test_depth]
    )
    readout_success = float(np.mean((chosen >= test_low) & (chosen <= test_low + 2.5)))
    fixed = fit_interval(list(threshold), list(outcome)).best_threshold(CANDIDATES)
    fixed_success = float(np.mean((fixed >= test_low) & (fixed <= test_low + 2.5)))
    assert np.corrcoef(test_depth, chosen)[0, 1] > 0.8  # the choice moves with the depth
    assert readout_success >= fixed_success + 0.4  # measured: 1.00 against 0.41


def test_the_readout_round_trips_through_json_exactly() -> None:
    depth, _, threshold, outcome = _grasps(20, seed=2)
    readout = fit_tactile_readout([[d] for d in depth], list(threshold), list(outcome))
    assert readout is not None
    again = FeatureReadout.from_json(json.loads(json.dumps(readout.to_json())))
    for d in (3.0, 6.5, 11.0):
        np.testing.assert_array_equal(
            again.safe_probability([d], CANDIDATES), readout.safe_probability([d], CANDIDATES)
        )
        assert again.interval([d]) == readout.interval([d])


def test_too_few_grasps_with_the_feature_make_no_readout() -> None:
    depth, _, threshold, outcome = _grasps(MIN_TACTILE_LABELS, seed=3)
    features: list[list[float] | None] = [[d] for d in depth]
    features[0] = None  # an episode without a pinch does not count
    assert fit_tactile_readout(features, list(threshold), list(outcome)) is None
    features[0] = [float(depth[0])]
    assert fit_tactile_readout(features, list(threshold), list(outcome)) is not None


class _Recording:
    """An episode as `tactile_features` reads it: its phases and its GelSight frames."""

    def __init__(self, phases: list[str], frames: list[np.ndarray] | None) -> None:
        self.phases = [PhaseSegment(name, 0, 10, 1) for name in phases]
        self._frames = frames

    def frames(self, sensor: str, phase: str | None = None) -> list[object]:
        if self._frames is None:
            raise VtlogError("has no /gelsight/image stream")
        return [SimpleNamespace(image=lambda f=f: f, capture_ns=i) for i, f in enumerate(self._frames)]


def test_an_episode_without_a_pinch_or_colour_gelsight_frames_has_no_feature() -> None:
    presses = [_press(0), _press(20)]
    assert tactile_features(_Recording(["pinch", "slide"], presses)) is not None  # type: ignore[arg-type]
    assert tactile_features(_Recording(["grasp"], presses)) is None  # type: ignore[arg-type]
    assert tactile_features(_Recording(["pinch"], None)) is None  # type: ignore[arg-type]
    mono = [p[:, :, 0] for p in presses]
    assert tactile_features(_Recording(["pinch"], mono)) is None  # type: ignore[arg-type]
    assert tactile_features(_Recording(["pinch"], presses[:1])) is None  # type: ignore[arg-type]
    # a GelSight channel without a message (a bag whose sensor published outside the grasp)
    assert tactile_features(_Recording(["pinch"], [])) is None  # type: ignore[arg-type]


def test_on_real_gelsight_frames_the_patch_grows_as_the_gripper_closes(real_slip_sample: Path) -> None:
    """Li et al.'s real grasps (GelSight, 640x480 JPEG) at gripper widths 1-2 mm apart: a
    narrower grip presses the gel more, so the patch over each grasp's 21 frames (against its
    first) ranks against the width. Measured: Spearman -0.67 (object001, 11 grasps) and -0.42
    (object002, 9 grasps)."""
    for name in ("object001", "object002"):
        widths, patches = [], []
        for line in (real_slip_sample / f"{name}_result.dat").read_text().splitlines():
            fields = line.split()
            folder = real_slip_sample / name / f"{fields[6]}_mm"
            frames = [
                cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)
                for p in sorted(folder.glob("gelsight_imgw*.jpg"))
            ]
            assert len(frames) == 21, folder
            widths.append(float(fields[0]))
            patches.append(peak_contact_fraction(frames[0], frames[1:]))
        assert spearman(patches, widths) <= -0.3, (name, widths, patches)


def test_fitting_leaves_the_callers_random_state_alone() -> None:
    """Training fits the readout before its first epoch: a reseeded global generator would change
    every dropout mask after it."""
    depth, _, threshold, outcome = _grasps(20, seed=4)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    assert fit_tactile_readout([[d] for d in depth], list(threshold), list(outcome)) is not None
    assert torch.equal(torch.random.get_rng_state(), before)


def test_a_feature_far_outside_the_training_range_is_said_to_be() -> None:
    """A real sensor's patch read by a simulator's fit: the tactile rule then takes the blend
    rule's choice (vtlog.replay.engine), so the readout's extrapolation is never acted on."""
    depth, _, threshold, outcome = _grasps(40, seed=0)
    readout = fit_tactile_readout([[d] for d in depth], list(threshold), list(outcome))
    assert readout is not None
    mean, spread = float(readout.mean.flatten()[0]), float(readout.scale.flatten()[0])
    assert readout.outside_range([mean + 3.9 * spread]) is None
    far = readout.outside_range([mean + 8.5 * spread])
    assert far is not None and "is 8.5 spreads from its training mean" in far
