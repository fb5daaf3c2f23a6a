"""What the GelSight shows of the object during the pinch, and the readout of it.

The pinch closes the fingers by about the same distance on every object. A stiffer object
leaves more of that closure to the gel (two contacts in series), and a larger one is curved
less, so the contact patch the gel sees at the pinch's deepest grows with both the object's
stiffness (a riper, softer fruit bruises earlier) and its size (a heavier fruit needs more grip
to lift). That one number, the largest contact patch over the pinch as a fraction of the frame,
is the feature: read from the GelSight frames every episode has (the contact against the
episode's first GelSight frame, the fingers still approaching; a bag's episode starts before
its pinch, a dataset's with it; `vtlog.gelsight.depth.uncalibrated_contact`), with no
calibration and no class, hence also defined for a fruit never trained on.

The readout (vtlog.policies.feature_readout) is fitted at training time to the training grasps'
labels and kept in the checkpoint; the decision rule `tactile` reads it (vtlog.replay.rules).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from vtlog.episode.reader import Episode
from vtlog.errors import VtlogError
from vtlog.gelsight.depth import uncalibrated_contact
from vtlog.policies.feature_readout import FeatureReadout, fit_feature_readout

TACTILE_FEATURES = ("pinch_peak_contact_fraction",)
MIN_TACTILE_LABELS = 8
"""Fewer training grasps with the feature than this make no readout (the rule then falls back)."""
MIN_PINCH_FRAMES = 2
WORKING_WIDTH = 200
"""Wider frames are shrunk to this width first: the patch is a fraction of the frame, so the
size only sets the cost (a 640x480 frame's contact mask takes 15 ms, one of 200x150 1.4 ms)."""


def _working(frame: np.ndarray) -> np.ndarray:
    if frame.shape[1] <= WORKING_WIDTH:
        return frame
    height = max(1, round(frame.shape[0] * WORKING_WIDTH / frame.shape[1]))
    return np.asarray(cv2.resize(frame, (WORKING_WIDTH, height), interpolation=cv2.INTER_AREA))


def peak_contact_fraction(reference: np.ndarray, frames: Sequence[np.ndarray]) -> float:
    """The largest contact patch of `frames` against `reference` (the sensor before contact), as
    a fraction of the frame's pixels (measured at `WORKING_WIDTH` at most)."""
    before = _working(reference)
    return max(float(uncalibrated_contact(before, _working(frame)).contact.mean()) for frame in frames)


def tactile_features(episode: Episode) -> list[float] | None:
    """The readout's features for one episode, None when it has no pinch with GelSight frames."""
    pinch = [p for p in episode.phases if p.phase == "pinch"]
    if not pinch:
        return None
    try:
        recorded = episode.frames("gelsight")  # read once: the first frame and the pinch's
        if not recorded:
            return None  # a GelSight channel without a message
        first = recorded[0].image()
        frames = [f.image() for f in recorded if pinch[0].start_ns <= f.capture_ns <= pinch[0].end_ns]
    except VtlogError:
        return None  # no GelSight stream: the rule falls back and says why
    if len(frames) < MIN_PINCH_FRAMES or any(f.shape != first.shape or f.ndim != 3 for f in frames):
        return None
    return [peak_contact_fraction(first, frames)]


def fit_tactile_readout(
    features: Sequence[Sequence[float] | None], thresholds: Sequence[float], outcomes: Sequence[int]
) -> FeatureReadout | None:
    """The readout from the training grasps that have the feature; None below `MIN_TACTILE_LABELS`."""
    rows = [(f, t, o) for f, t, o in zip(features, thresholds, outcomes, strict=True) if f is not None]
    if len(rows) < MIN_TACTILE_LABELS:
        return None
    return fit_feature_readout(
        [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows], TACTILE_FEATURES
    )
