"""Pieces shared by the dataset writers: seeded RNG streams, image files, job results."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from vtlog.sim.errors import SimulatorError
from vtlog.sim.png import encode_png

JPEG_QUALITY = 95
"""As the real Li et al. frames: their quantisation tables are the IJG tables at quality 95
(luma 2, 1, 1, 2, 2, 4, 5, 6, ...), 4:2:0 chroma subsampling (OpenCV's default too)."""


def stream_rng(seed: int, *keys: int) -> np.random.Generator:
    """An RNG for one (seed, stream keys...) so results never depend on job order or count."""
    return np.random.default_rng([int(seed), *[int(k) for k in keys]])


def encode_image(image: npt.NDArray[np.uint8], ext: str) -> bytes:
    """PNG or JPEG bytes of a BGR image (deterministic for the same pixels); 8-bit PNGs by
    vtlog's own encoder (`vtlog.sim.png`, twice as fast as OpenCV's on the simulator's frames)."""
    if ext == ".png" and image.dtype == np.uint8:
        return encode_png(image)
    ok, buffer = cv2.imencode(ext, image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if ext == ".jpg" else [])
    if not ok:
        raise SimulatorError(f"OpenCV could not encode a {image.shape} image as {ext}")
    return buffer.tobytes()


def write_image(path: Path, image: npt.NDArray[np.uint8]) -> None:
    """Encode by the file's suffix and write."""
    path.write_bytes(encode_image(image, path.suffix))


@dataclass
class JobResult:
    """What a worker hands back: truth records and the index lines of its episodes."""

    truth: dict[str, dict[str, Any]] = field(default_factory=dict)
    lines: list[tuple[Any, ...]] = field(default_factory=list)
