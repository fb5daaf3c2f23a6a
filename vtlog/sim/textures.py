"""Procedural surface textures shared by the tactile and camera renderers (zero mean, unit std)."""

from __future__ import annotations

from statistics import NormalDist

import cv2
import numpy as np
import numpy.typing as npt

FloatImage = npt.NDArray[np.float32]


def _normalise(field: FloatImage) -> FloatImage:
    field = field - field.mean()
    std = float(field.std())
    normalised: FloatImage = (field / std if std > 1e-6 else field).astype(np.float32)
    return normalised


def _blurred_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> FloatImage:
    noise = rng.standard_normal(shape).astype(np.float32)
    return np.asarray(cv2.GaussianBlur(noise, (0, 0), sigmaX=max(sigma, 0.3)), np.float32)


def surface_texture(kind: str, shape: tuple[int, int], scale: float, rng: np.random.Generator) -> FloatImage:
    """A texture field of a surface family; ``scale`` is pixels per reference pixel."""
    height, width = shape
    if kind == "dimpled":
        # Oil-gland pits of citrus peel: sparse sharp depressions on a fine grain.
        pits = (rng.random(shape) < 0.035).astype(np.float32)
        field = -cv2.GaussianBlur(pits, (0, 0), sigmaX=1.2 * scale) + 0.2 * _blurred_noise(
            rng, shape, 0.8 * scale
        )
    elif kind == "hairy":
        # Kiwi fuzz: fine, streaky, high-frequency.
        noise = rng.standard_normal(shape).astype(np.float32)
        field = cv2.GaussianBlur(noise, (0, 0), sigmaX=0.5 * scale, sigmaY=2.0 * scale)
    elif kind == "ridged":
        # Banana: ridges along the fruit's length plus faint grain.
        xs = np.arange(width, dtype=np.float32)[None, :]
        period = 9.0 * scale
        ridges = np.cos(2 * np.pi * xs / period) * np.ones((height, 1), np.float32)
        field = ridges + 0.3 * _blurred_noise(rng, shape, 1.5 * scale)
    elif kind == "speckled":
        field = _blurred_noise(rng, shape, 0.9 * scale) + 0.5 * _blurred_noise(rng, shape, 4.0 * scale)
    elif kind == "printed":
        # Printed labels: blocky regions with sharp edges.
        blocks = cv2.resize(
            rng.standard_normal((max(height // 12, 2), max(width // 12, 2))).astype(np.float32),
            (width, height),
            interpolation=cv2.INTER_NEAREST,
        )
        field = blocks + 0.2 * _blurred_noise(rng, shape, 0.8 * scale)
    else:  # smooth, waxy
        field = _blurred_noise(rng, shape, 6.0 * scale) + 0.15 * _blurred_noise(rng, shape, 1.0 * scale)
    return _normalise(field.astype(np.float32))


def byte_normal_quantiles(sigma: float) -> npt.NDArray[np.float64]:
    """The N(0, sigma) quantile at (k + 0.5) / 256 for each byte k: uniform random bytes mapped
    through it (a lookup table) are normal noise, 10x cheaper to draw than normals."""
    return np.array([NormalDist(0.0, sigma).inv_cdf((k + 0.5) / 256) for k in range(256)])
