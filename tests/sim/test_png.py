"""vtlog's PNG encoder: every supported image decodes (by OpenCV's libpng) to its own pixels,
the bytes do not depend on which deflate library wrote them, and bad input is refused."""

from __future__ import annotations

import zlib

import cv2
import numpy as np
import pytest

import vtlog.deflate
from vtlog.sim import png


def _decoded(data: bytes) -> np.ndarray:
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded is not None
    return decoded


@pytest.mark.parametrize(
    "shape",
    [
        (1, 1),
        (1, 7),
        (5, 1),
        (2, 2, 3),
        (1, 1, 3),
        (3, 1, 4),
        (37, 53, 3),
        (150, 200, 3),
        (48, 64, 4),
        (9, 11, 2),
        (480, 640, 3),
    ],
)
def test_every_shape_decodes_to_its_own_pixels(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(len(shape) * 1000 + shape[0] * 31 + shape[1])
    for image in (
        rng.integers(0, 256, shape, dtype=np.uint8),
        np.full(shape, 255, np.uint8),
        np.zeros(shape, np.uint8),
    ):
        decoded = _decoded(png.encode_png(image))
        if image.ndim == 3 and image.shape[2] == 2:  # OpenCV decodes grey+alpha as BGRA
            assert np.array_equal(decoded[..., 0], image[..., 0]) and np.array_equal(
                decoded[..., 3], image[..., 1]
            )
        else:
            assert np.array_equal(
                decoded, image.squeeze(-1) if image.ndim == 3 and image.shape[2] == 1 else image
            )


def test_rgb_order_is_kept_when_asked() -> None:
    image = np.zeros((2, 3, 3), np.uint8)
    image[..., 0] = 200  # red in RGB order
    decoded = _decoded(png.encode_png(image, bgr=False))  # OpenCV decodes to BGR
    assert (decoded[..., 2] == 200).all() and (decoded[..., 0] == 0).all()


def test_the_filter_is_pngs_average_filter() -> None:
    """Against the specification's formula, byte by byte (left and up are 0 outside the image)."""
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 256, (6, 15), dtype=np.uint8)
    filtered = png.average_filtered(rows, 3)
    assert (filtered[:, 0] == 3).all()
    for y in range(6):
        for x in range(15):
            left = int(rows[y, x - 3]) if x >= 3 else 0
            up = int(rows[y - 1, x]) if y >= 1 else 0
            assert filtered[y, x + 1] == (int(rows[y, x]) - (left + up) // 2) % 256


def test_the_bytes_are_the_standard_librarys(monkeypatch: pytest.MonkeyPatch) -> None:
    """zlib-ng's Huffman pass writes what zlib writes, so an install without zlib-ng makes the
    same files (the simulator's outputs are compared by hash across runs)."""
    image = np.random.default_rng(5).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    fast = png.encode_png(image)
    monkeypatch.setattr(vtlog.deflate, "codec", zlib)
    assert png.encode_png(image) == fast
    assert fast == png.encode_png(image.copy())  # deterministic


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((4, 4), np.uint16),
        np.zeros((4, 4, 5), np.uint8),
        np.zeros((0, 4, 3), np.uint8),
        np.zeros(4, np.uint8),
    ],
)
def test_unsupported_images_are_refused(image: np.ndarray) -> None:
    with pytest.raises(ValueError, match="encode_png"):
        png.encode_png(image)
