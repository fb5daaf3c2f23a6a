"""The rendered frames carry the latent physics: a hand-made feature recovers stiffness, and
camera frames tell the classes apart."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vtlog.sim import read_truth
from vtlog.sim.camera import CameraFrame, CameraRenderer
from vtlog.sim.common import stream_rng
from vtlog.sim.objects import CATALOGUE, FRUITS, draw_instance


def _contact_growth(folder: Path) -> float:
    """Growth of the contact area over the pinch, from the PNGs, by differencing with frame 0."""
    frames = [cv2.imread(str(p)).astype(np.float32) for p in sorted(folder.glob("*.png"))]
    area = [float((np.abs(f - frames[0]).max(axis=2) > 15).mean()) for f in frames]
    # Frames 5..20 span the closing (contact at 5..7, then 16 frames at constant speed).
    return area[20] - area[5]


def test_contact_area_growth_correlates_with_stiffness(fruit_dataset: Path) -> None:
    truth = read_truth(fruit_dataset)["episodes"]
    growth = [_contact_growth(fruit_dataset / key / "Grasping" / "Gelsight") for key in truth]
    stiffness = [record["instance"]["stiffness_mpa"] for record in truth.values()]
    r = float(np.corrcoef(growth, stiffness)[0, 1])
    # Measured 0.92 on this 12-episode set (seed 0) and 0.93 on 18 episodes (seed 7).
    assert r > 0.75, r


def _camera_features(name: str, k: int, ci: int) -> list[float]:
    rng = stream_rng(3, ci, k)
    inst = draw_instance(CATALOGUE[name], rng)
    image = CameraRenderer(inst, rng).render(CameraFrame(inst.size_mm[0] + 5, 0.0, (0.0, 0.0), 0.0))
    bright = image.astype(np.float32).max(axis=2) > 60
    ys, xs = np.nonzero(bright[:400, 160:480])
    cy, cx = int(np.median(ys)), int(np.median(xs)) + 160
    colour = image[cy - 15 : cy + 15, cx - 15 : cx + 15].reshape(-1, 3).astype(np.float32).mean(axis=0)
    return [*colour.tolist(), float(bright[cy, 160:480].sum()), float(bright[:400, cx].sum())]


def test_camera_frames_differ_by_class() -> None:
    features, labels = [], []
    for ci, name in enumerate(FRUITS):
        for k in range(5):
            features.append(_camera_features(name, k, ci))
            labels.append(ci)
    x = np.array(features)
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    y = np.array(labels)
    correct = 0
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        centroids = np.array([x[keep & (y == c)].mean(axis=0) for c in range(len(FRUITS))])
        correct += int(np.argmin(((centroids - x[i]) ** 2).sum(axis=1)) == y[i])
    # Leave-one-out nearest centroid on colour and size: measured 0.83 (chance 0.17).
    assert correct / len(y) >= 0.7
