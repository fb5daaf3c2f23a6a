"""ROS image messages as vtlog stores them: sensor_msgs/Image encodings and the CompressedImage
`format` strings ROS writes (image_transport's "jpeg", "png", "rgb8; jpeg compressed bgr8",
compressed_depth_image_transport's "16UC1; compressedDepth png").

Raw images keep their bytes and encoding (foxglove.RawImage, 32FC1 depth in metres as recorded),
less any padding a driver adds at the end of each row (step above width x pixel size); png and
jpeg keep their bytes (foxglove.CompressedImage). A compressedDepth message is a 12-byte
header (format, two depth-quantisation floats) before a 16-bit PNG; the PNG holds the depth in
millimetres, so it is stored as the 16UC1 RawImage it decodes to (same values, same size).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from converters.base import check_image
from converters.errors import SourceFormatError
from vtlog.episode.image_header import ImageHeader

# Bytes per pixel, channels and numpy dtype of each raw encoding vtlog takes.
RAW_LAYOUT: dict[str, tuple[int, int, str]] = {
    "rgb8": (3, 3, "u1"),
    "bgr8": (3, 3, "u1"),
    "rgba8": (4, 4, "u1"),
    "mono8": (1, 1, "u1"),
    "mono16": (2, 1, "<u2"),
    "16UC1": (2, 1, "<u2"),
    "32FC1": (4, 1, "<f4"),
}
COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "mono8", "mono16")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
COMPRESSED_DEPTH_HEADER = 12  # bytes before the PNG in a compressedDepth message


@dataclass(frozen=True)
class StoredImage:
    """One image as the episode stores it: compressed bytes (`image_format` png/jpeg), or a raw
    image (`encoding`, width, height, step) with its bytes."""

    data: bytes
    header: ImageHeader
    image_format: str = ""
    encoding: str = ""

    @property
    def compressed(self) -> bool:
        return bool(self.image_format)


def _compressed(bag: Path, where: str, message: Any, depth: bool) -> StoredImage:
    declared = str(message.format)
    lowered = declared.lower()
    data = bytes(message.data)
    if "compresseddepth" in lowered:
        return _compressed_depth(bag, where, declared, data)
    if depth:
        raise SourceFormatError(
            f"{where}: depth as compressed {declared!r} is not a compressedDepth png; vtlog stores "
            "depth as recorded 16UC1/32FC1 or compressedDepth",
            path=bag,
        )
    # "rgb8; jpeg compressed bgr8": the codec is the word after ';' (image_transport's form).
    codec = lowered.split(";")[-1]
    image_format = "png" if "png" in codec else "jpeg" if ("jpeg" in codec or "jpg" in codec) else ""
    if not image_format:
        raise SourceFormatError(f"{where}: compressed format {declared!r} is not png or jpeg", path=bag)
    return StoredImage(data, check_image(data, image_format, f"{bag}: {where}"), image_format=image_format)


def _compressed_depth(bag: Path, where: str, declared: str, data: bytes) -> StoredImage:
    source_encoding = declared.split(";")[0].strip()
    if source_encoding not in ("16UC1", "mono16") or "png" not in declared.lower():
        raise SourceFormatError(
            f"{where}: compressedDepth {declared!r}: only 16UC1 depth in png is supported "
            "(32FC1 compressedDepth is quantised inverse depth; record it raw)",
            path=bag,
        )
    png = data[COMPRESSED_DEPTH_HEADER:]
    check_image(png, "png", f"{bag}: {where}")
    pixels = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.ndim != 2 or pixels.dtype != np.uint16:
        raise SourceFormatError(f"{where}: compressedDepth png is not one 16-bit channel", path=bag)
    height, width = pixels.shape
    raw = np.ascontiguousarray(pixels.astype("<u2")).tobytes()
    return StoredImage(raw, ImageHeader("16UC1", width, height, 1, 16), encoding="16UC1")


def _raw(bag: Path, where: str, message: Any, depth: bool) -> StoredImage:
    encoding, width, height, step = (
        str(message.encoding),
        int(message.width),
        int(message.height),
        int(message.step),
    )
    allowed = DEPTH_ENCODINGS if depth else COLOUR_ENCODINGS
    if encoding not in allowed:
        raise SourceFormatError(
            f"{where}: image encoding {encoding!r} is not one of {', '.join(allowed)}", path=bag
        )
    pixel_bytes, channels, _ = RAW_LAYOUT[encoding]
    data = bytes(message.data)
    if width == 0 or height == 0:
        raise SourceFormatError(f"{where}: {encoding} image is {width}x{height}: it has no pixels", path=bag)
    declared = f"{encoding} image {width}x{height} with step {step}"
    row = width * pixel_bytes
    if step < row:
        raise SourceFormatError(
            f"{where}: {declared}: a row of {width} pixels needs {row} bytes, more than the step", path=bag
        )
    expected = step * height
    if len(data) < expected:
        raise SourceFormatError(
            f"{where}: {declared} has {len(data)} bytes, {expected - len(data)} fewer than height x step = "
            f"{expected}: truncated",
            path=bag,
        )
    if len(data) > expected:
        raise SourceFormatError(
            f"{where}: {declared} has {len(data)} bytes, {len(data) - expected} more than height x step = "
            f"{expected}: its height or step is wrong",
            path=bag,
        )
    if pixel_bytes // channels > 1 and message.is_bigendian:
        raise SourceFormatError(f"{where}: big-endian {encoding} is not supported", path=bag)
    if step > row:  # padded rows (a driver aligning each row): stored without the padding
        data = np.frombuffer(data, np.uint8).reshape(height, step)[:, :row].tobytes()
    bits = 8 * (pixel_bytes // channels)
    return StoredImage(data, ImageHeader(encoding, width, height, channels, bits), encoding=encoding)


def stored_image(bag: Path, where: str, msgtype: str, message: Any, *, depth: bool) -> StoredImage:
    """The episode form of one Image or CompressedImage message; SourceFormatError naming the bag
    and topic when its encoding or format is not one vtlog takes or its bytes do not add up."""
    if msgtype.endswith("CompressedImage"):
        return _compressed(bag, where, message, depth)
    return _raw(bag, where, message, depth)


def pixels(image: StoredImage) -> np.ndarray:
    """The decoded pixels of a stored image: RGB uint8, or 2-D for mono and depth."""
    if image.compressed:
        decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if decoded is None:  # check_image decoded it once already: only a changed buffer gets here
            raise SourceFormatError(f"{image.image_format} data does not decode")
        if decoded.ndim == 3:
            return cv2.cvtColor(decoded[..., :3], cv2.COLOR_BGR2RGB)
        return np.asarray(decoded)
    _, channels, dtype = RAW_LAYOUT[image.encoding]
    array = np.frombuffer(image.data, np.dtype(dtype))
    shape = (image.header.height, image.header.width)
    array = array.reshape((*shape, channels) if channels > 1 else shape)
    if image.encoding == "bgr8":
        return np.ascontiguousarray(array[..., ::-1])
    return np.ascontiguousarray(array[..., :3]) if channels == 4 else array
