"""The slip writer's GelSight upscale: bilinear as cv2.resize, on the exact sample grid."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vtlog.sim import slip_writer


def _smooth_frame(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (15, 20, 3), dtype=np.uint8)
    return np.asarray(cv2.resize(small, slip_writer.SLIP_GEL_RENDER, interpolation=cv2.INTER_CUBIC), np.uint8)


def _exact_bilinear(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    def axis(n: int, out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = (np.arange(out) + 0.5) * n / out - 0.5
        low = np.floor(u).astype(int)
        frac = np.where(low < 0, 0.0, u - low)
        return np.clip(low, 0, n - 1), np.clip(low + 1, 0, n - 1), frac

    y0, y1, fy = axis(image.shape[0], size[1])
    x0, x1, fx = axis(image.shape[1], size[0])
    src = image.astype(np.float64)
    top = src[y0][:, x0] * (1 - fx)[None, :, None] + src[y0][:, x1] * fx[None, :, None]
    bottom = src[y1][:, x0] * (1 - fx)[None, :, None] + src[y1][:, x1] * fx[None, :, None]
    return np.asarray(top * (1 - fy)[:, None, None] + bottom * fy[:, None, None])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_upscale_is_rounded_bilinear(seed: int) -> None:
    small = _smooth_frame(seed)
    big = slip_writer.upscale(small)
    assert big.shape == (480, 640, 3)
    exact = _exact_bilinear(small, slip_writer.SLIP_FRAME)
    error = big.astype(np.float64) - exact
    # Rounded: never more than one grey level off, and no bias (cv2.resize truncates).
    assert np.abs(error).max() <= 1.0
    assert abs(float(error.mean())) < 0.02
    reference = np.asarray(
        cv2.resize(small, slip_writer.SLIP_FRAME, interpolation=cv2.INTER_LINEAR), np.int16
    )
    assert np.abs(big.astype(np.int16) - reference).max() <= 1


def test_upscale_map_refuses_ratios_off_the_sample_grid() -> None:
    slip_writer._upscale_map((200, 150), (640, 480))
    with pytest.raises(ValueError, match="1/32"):
        slip_writer._upscale_map((200, 150), (600, 450))
