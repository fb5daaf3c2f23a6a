"""Image dimensions from the bytes' headers (PNG IHDR, JPEG SOF), read before anything is decoded:
sizes per stream without a decoder, and hostile files (a small PNG declaring 50000x50000) refused
before a decoder allocates their pixels. And the proof that a plain PNG is whole without decoding
it (`png_is_whole`), which makes checking a PNG source 3-4x cheaper than decoding it."""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from vtlog import deflate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8"
MAX_IMAGE_PIXELS = 64_000_000
"""The largest image vtlog decodes: 64 megapixels, 8x a 4K camera frame (about 190 MB as RGB)."""
MAX_IMAGE_SIDE = 32_768

_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels as decoded (palette to RGB)
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic); not DHT/JPG/DAC.
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_STANDALONE_MARKERS = frozenset({0x01, *range(0xD0, 0xD8)})
_PNG_PLAIN_SAMPLES = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel (no palette)
_PNG_PLAIN_CHUNKS = frozenset({b"IHDR", b"IDAT", b"IEND", b"pHYs", b"tEXt", b"tIME"})
"""Chunks the proof accepts: those OpenCV, PIL and image_transport write. Any other goes to a decoder."""
_PNG_FILTER_TYPES = 5  # none, sub, up, average, Paeth


class ImageHeaderError(ValueError):
    """The bytes do not start like a PNG or JPEG image, or their header is cut or malformed."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image's header declares."""

    format: str  # "png" or "jpeg"
    width: int
    height: int
    channels: int  # as decoded: 1 grey, 2 grey + alpha, 3 colour, 4 colour + alpha
    bit_depth: int  # per channel: 8 or 16 (PNG), 8 or 12 (JPEG)

    @property
    def pixels(self) -> int:
        return self.width * self.height

    def too_large(self) -> str | None:
        """Why the image is larger than vtlog decodes (naming the limit), or None."""
        if self.width > MAX_IMAGE_SIDE or self.height > MAX_IMAGE_SIDE or self.pixels > MAX_IMAGE_PIXELS:
            return (
                f"declares {self.width}x{self.height} pixels, above vtlog's limit of {MAX_IMAGE_PIXELS:,} pixels "
                f"and {MAX_IMAGE_SIDE} per side"
            )
        return None


def png_header(data: bytes) -> ImageHeader:
    """The IHDR of a PNG image."""
    if not data.startswith(PNG_SIGNATURE):
        raise ImageHeaderError("is not a PNG image (wrong signature)")
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise ImageHeaderError("PNG header is cut or has no IHDR chunk first")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    if colour_type not in _PNG_CHANNELS or width == 0 or height == 0:
        raise ImageHeaderError(f"PNG header is malformed ({width}x{height}, colour type {colour_type})")
    return ImageHeader("png", width, height, _PNG_CHANNELS[colour_type], bit_depth)


def png_is_whole(data: bytes) -> bool:
    """True when `data` is a plain PNG that every conforming decoder reads whole: 8 or 16 bits,
    grey or colour with or without alpha, not interlaced, only the chunks writers commonly add,
    every chunk's CRC right, the IDAT chunks consecutive, IEND present, and the zlib stream
    (checksum included) inflating to exactly the declared scanlines, each with a valid filter
    type. That is everything a decoder checks for such an image, at the cost of inflating it (no
    unfiltering, no colour conversion). False is no verdict: palette, low bit depths, interlacing,
    other chunks and every damaged file are for a decoder to judge."""
    if not data.startswith(PNG_SIGNATURE) or len(data) < 8 + 25 + 12:
        return False
    view = memoryview(data)
    position, compressed, header = 8, [], None
    ended = idat_done = False
    while position + 12 <= len(data):
        length, kind = struct.unpack(">I4s", view[position : position + 8])
        end = position + 12 + length
        if end > len(data) or kind not in _PNG_PLAIN_CHUNKS:
            return False
        body = view[position + 8 : end - 4]
        if zlib.crc32(body, zlib.crc32(kind)) != struct.unpack(">I", view[end - 4 : end])[0]:
            return False
        if header is None:
            if kind != b"IHDR" or length != 13:
                return False
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            if idat_done:
                return False  # IDAT chunks must be consecutive
            compressed.append(body)
        elif kind == b"IHDR":
            return False
        else:
            idat_done = bool(compressed)
            if kind == b"IEND":
                ended = True
                break
        position = end
    if header is None or not ended or not compressed:
        return False
    width, height, bit_depth, colour_type, compression, filter_method, interlace = header
    if (
        colour_type not in _PNG_PLAIN_SAMPLES
        or bit_depth not in (8, 16)
        or compression
        or filter_method
        or interlace
    ):
        return False
    if (
        width == 0
        or height == 0
        or width > MAX_IMAGE_SIDE
        or height > MAX_IMAGE_SIDE
        or width * height > MAX_IMAGE_PIXELS
    ):
        return False
    row_bytes = 1 + width * _PNG_PLAIN_SAMPLES[colour_type] * bit_depth // 8
    expected = row_bytes * height
    inflater = deflate.codec.decompressobj()
    try:
        scanlines = inflater.decompress(b"".join(compressed), expected + 1)
    except deflate.codec.error:
        return False
    if len(scanlines) != expected or not inflater.eof or inflater.unused_data or inflater.unconsumed_tail:
        return False
    return bool(max(scanlines[::row_bytes]) < _PNG_FILTER_TYPES)


def jpeg_header(data: bytes) -> ImageHeader:
    """The frame header (SOF segment) of a JPEG image."""
    if not data.startswith(JPEG_SIGNATURE):
        raise ImageHeaderError("is not a JPEG image (no start-of-image marker)")
    position = 2
    while position + 4 <= len(data):
        if data[position] != 0xFF:
            raise ImageHeaderError(f"JPEG segment at byte {position} does not start with a marker")
        marker = data[position + 1]
        if marker == 0xFF:  # fill byte before a marker
            position += 1
            continue
        if marker in _STANDALONE_MARKERS:
            position += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, or the scan began before any frame header
            break
        (length,) = struct.unpack(">H", data[position + 2 : position + 4])
        if marker in _SOF_MARKERS:
            if position + 10 > len(data):
                break
            bit_depth, height, width, components = struct.unpack(">BHHB", data[position + 4 : position + 10])
            if width == 0 or height == 0 or components not in (1, 3, 4):
                raise ImageHeaderError(
                    f"JPEG frame header is malformed ({width}x{height}, {components} components)"
                )
            return ImageHeader("jpeg", width, height, 1 if components == 1 else 3, bit_depth)
        position += 2 + length
    raise ImageHeaderError(
        "JPEG has no frame header (SOF) before its image data; the file is cut or malformed"
    )


def image_header(data: bytes, image_format: str) -> ImageHeader:
    """The header of PNG ('png') or JPEG ('jpeg') bytes; ImageHeaderError when it does not read."""
    if image_format == "png":
        return png_header(data)
    if image_format == "jpeg":
        return jpeg_header(data)
    raise ImageHeaderError(f"image format {image_format!r} is not png or jpeg")


__all__ = [
    "MAX_IMAGE_PIXELS",
    "MAX_IMAGE_SIDE",
    "ImageHeader",
    "ImageHeaderError",
    "image_header",
    "jpeg_header",
    "png_header",
    "png_is_whole",
]
