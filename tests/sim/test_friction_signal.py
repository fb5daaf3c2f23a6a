"""Slide frames carry friction: with everything else equal, a grippier surface shears the gel's
markers further before the contact slips (measured from the encoded GelSight frames)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import numpy.typing as npt

from vtlog.sim.common import encode_image
from vtlog.sim.grasp import Scene, slide_states
from vtlog.sim.objects import CATALOGUE, draw_instance


def _markers(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    background = cv2.medianBlur(image, 9).max(axis=2).astype(np.float32)
    dark = (grey < 0.6 * background).astype(np.uint8)
    _, _, stats, centroids = cv2.connectedComponentsWithStats(dark)
    keep = (stats[1:, cv2.CC_STAT_AREA] >= 3) & (stats[1:, cv2.CC_STAT_AREA] <= 40)
    return np.asarray(centroids[1:][keep], np.float64)


def _max_marker_shift(friction: float) -> float:
    inst = dataclasses.replace(
        draw_instance(CATALOGUE["tomato"], np.random.default_rng(4)), friction=friction
    )
    rng = np.random.default_rng(9)
    scene = Scene(inst, rng, setup_seed=1)
    action = scene.render("slide", slide_states(inst, rng, scene.contact_centre))
    decoded = [
        cv2.imdecode(np.frombuffer(encode_image(f, ".png"), np.uint8), cv2.IMREAD_COLOR)
        for f in action.gelsight
    ]
    before, after = _markers(decoded[2]), _markers(decoded[26])
    shifts = []
    for x, y in before:
        distance = np.hypot(after[:, 0] - x, after[:, 1] - y)
        j = int(np.argmin(distance))
        if distance[j] < 8.0:
            shifts.append(after[j, 1] - y)
    # The stuck centre of the contact carries the largest (downward) shear.
    return float(np.max(shifts))


def test_marker_shear_grows_with_friction() -> None:
    low, high = _max_marker_shift(0.2), _max_marker_shift(0.8)
    # Measured 1.5 px at mu 0.2 and 7.5 px at mu 0.8 (3.5 and 5.5 at 0.4 and 0.6).
    assert high > low + 3.0, (low, high)
