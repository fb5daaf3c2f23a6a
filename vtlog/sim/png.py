"""The simulator's PNG encoder: 8-bit frames, the average filter, Huffman coding only.

The same choice OpenCV was given before (`IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY` with
`IMWRITE_PNG_FILTER_AVG`): the frames' sensor noise leaves deflate's string matching little to find.
Written out here because the Huffman pass was most of the time and OpenCV cannot be given a
faster one: on a 2-core AMD EPYC (OpenCV 5.1) a 640x480 frame took 22-25 ms in `cv2.imencode`, the
standard zlib's Huffman pass alone 21-24 ms, zlib-ng's 8-10 ms. The filter is vectorised (a PNG
filter reads only raw bytes, so every row is done at once, 2 ms) and the Huffman pass is
zlib-ng's, whose output is byte for byte the standard
library's (`vtlog.deflate`). Measured on the same machine: 6 simulated fruit grasps (720 frames)
took 6.45 s against 11.08 s with OpenCV's encoder, one core; the same pixels, files 0.27% smaller
(no chunks beyond IHDR, IDAT and IEND).
"""

from __future__ import annotations

import struct
import zlib
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from vtlog import deflate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_AVERAGE_FILTER = 3
_COLOUR_TYPES = {1: 0, 2: 4, 3: 2, 4: 6}  # channels -> PNG colour type (grey, grey+alpha, RGB, RGBA)
_MEM_LEVEL = 9  # zlib's largest symbol buffer: fewer, larger Huffman blocks


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


def average_filtered(rows: npt.NDArray[np.uint8], bytes_per_pixel: int) -> npt.NDArray[np.uint8]:
    """(H, W*C) raw scanlines -> (H, 1 + W*C) scanlines each led by filter type 3 (average):
    byte - floor((left + up) / 2) modulo 256, with left and up 0 beyond the image."""
    c = bytes_per_pixel
    height, width = rows.shape
    out = np.empty((height, width + 1), np.uint8)
    out[:, 0] = _AVERAGE_FILTER
    body = out[:, 1:]
    body[0, :c] = rows[0, :c]
    np.subtract(rows[0, c:], rows[0, :-c] >> 1, out=body[0, c:])
    np.subtract(rows[1:, :c], rows[:-1, :c] >> 1, out=body[1:, :c])
    left, up = rows[1:, :-c], rows[:-1, c:]
    mean = np.bitwise_and(left, up)  # floor((l + u) / 2) == (l & u) + ((l ^ u) >> 1), without overflow
    half_difference = np.bitwise_xor(left, up)
    np.right_shift(half_difference, 1, out=half_difference)
    np.add(mean, half_difference, out=mean)
    np.subtract(rows[1:, c:], mean, out=body[1:, c:])
    return out


def encode_png(image: npt.NDArray[Any], *, bgr: bool = True) -> bytes:
    """PNG bytes of an 8-bit (H, W) or (H, W, C) image, C 1-4; with `bgr` (OpenCV's order) the
    colour channels are written as RGB, as PNG stores them. Deterministic for the same pixels."""
    if (
        image.dtype != np.uint8
        or image.ndim not in (2, 3)
        or (image.ndim == 3 and image.shape[2] not in _COLOUR_TYPES)
    ):
        raise ValueError(f"encode_png takes 8-bit images of 1-4 channels, got {image.dtype} {image.shape}")
    height, width = image.shape[:2]
    if height == 0 or width == 0:
        raise ValueError(f"encode_png cannot encode an empty image {image.shape}")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if bgr and channels >= 3:  # OpenCV's conversion: ~40x numpy's fancy indexing on a 640x480 frame
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB if channels == 3 else cv2.COLOR_BGRA2RGBA)
    rows = np.ascontiguousarray(image).reshape(height, width * channels)
    library = deflate.codec
    compressor = library.compressobj(1, library.DEFLATED, 15, _MEM_LEVEL, library.Z_HUFFMAN_ONLY)
    scanlines = average_filtered(rows, channels)
    idat = compressor.compress(scanlines) + compressor.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, _COLOUR_TYPES[channels], 0, 0, 0)
    return PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")


__all__ = ["average_filtered", "encode_png"]
