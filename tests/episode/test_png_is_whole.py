"""`png_is_whole` lets conversion accept a plain PNG without decoding it, so it must never accept
what libpng (through OpenCV) would refuse: checked on damaged files whose CRCs are made right
again, so that damage reaches the zlib stream, the scanlines and the header fields."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from vtlog.episode.image_header import png_header, png_is_whole
from vtlog.sim.png import encode_png


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    chunks, position = [], 8
    while position + 12 <= len(data):
        (length,) = struct.unpack(">I", data[position : position + 4])
        chunks.append((data[position + 4 : position + 8], data[position + 8 : position + 8 + length]))
        position += 12 + length
    return chunks


def _png(chunks: list[tuple[bytes, bytes]]) -> bytes:
    out = b"\x89PNG\r\n\x1a\n"
    for kind, body in chunks:
        out += struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return out


def _plain_pngs() -> list[bytes]:
    rng = np.random.default_rng(0)
    colour = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    return [
        encode_png(colour),
        cv2.imencode(".png", colour)[1].tobytes(),
        cv2.imencode(".png", colour, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes(),
        cv2.imencode(".png", colour[..., 0])[1].tobytes(),
        cv2.imencode(".png", rng.integers(0, 65535, (20, 24), dtype=np.uint16))[1].tobytes(),
        cv2.imencode(".png", rng.integers(0, 256, (16, 8, 4), dtype=np.uint8))[1].tobytes(),
    ]


def _decodes_to_its_header(data: bytes) -> bool:
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    header = png_header(data)
    return decoded is not None and decoded.shape[:2] == (header.height, header.width)


def test_plain_pngs_are_whole() -> None:
    for data in _plain_pngs():
        assert png_is_whole(data)
        assert _decodes_to_its_header(data)


def test_what_the_proof_does_not_cover_goes_to_a_decoder() -> None:
    colour = np.random.default_rng(1).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    data = encode_png(colour)
    chunks = _chunks(data)
    ihdr = bytearray(chunks[0][1])
    interlaced = bytearray(ihdr)
    interlaced[12] = 1
    assert not png_is_whole(_png([(b"IHDR", bytes(interlaced)), *chunks[1:]]))
    assert not png_is_whole(_png([chunks[0], (b"iCCP", b"x\x00\x00"), *chunks[1:]]))  # another chunk
    assert not png_is_whole(_png(chunks[:-1]))  # no IEND
    assert not png_is_whole(data[:-20])  # cut
    idat = chunks[1][1]
    split = [chunks[0], (b"IDAT", idat[:10]), (b"tEXt", b"a\x00b"), (b"IDAT", idat[10:]), chunks[2]]
    assert not png_is_whole(_png(split))  # IDAT chunks not consecutive
    assert png_is_whole(_png([chunks[0], (b"IDAT", idat[:10]), (b"IDAT", idat[10:]), chunks[2]]))


@pytest.mark.parametrize("seed", range(6))
def test_a_damaged_png_is_never_taken_for_whole(seed: int) -> None:
    """Random damage to each chunk (bytes changed, cut, added), CRCs recomputed; wherever the
    proof says whole, OpenCV must decode the file to the size its header declares."""
    rng = np.random.default_rng(seed)
    accepted = 0
    for data in _plain_pngs():
        chunks = _chunks(data)
        for _ in range(150):
            index = int(rng.integers(0, len(chunks)))
            kind, body = chunks[index]
            mutable = bytearray(body)
            action = int(rng.integers(0, 4))
            if action == 0 and mutable:
                for _ in range(int(rng.integers(1, 4))):
                    mutable[int(rng.integers(0, len(mutable)))] = int(rng.integers(0, 256))
            elif action == 1 and mutable:
                del mutable[int(rng.integers(0, len(mutable))) :]
            elif action == 2:
                mutable[int(rng.integers(0, len(mutable) + 1)) : 0] = bytes(
                    rng.integers(0, 256, 3, dtype=np.uint8)
                )
            else:  # the scanlines re-deflated with a changed filter byte or length
                if kind != b"IDAT":
                    continue
                raw = bytearray(zlib.decompress(b"".join(b for k, b in chunks if k == b"IDAT")))
                raw[int(rng.integers(0, len(raw)))] = int(rng.integers(0, 256))
                if rng.random() < 0.5:
                    del raw[-int(rng.integers(1, 5)) :]
                mutable = bytearray(zlib.compress(bytes(raw)))
            damaged = _png([*chunks[:index], (kind, bytes(mutable)), *chunks[index + 1 :]])
            if png_is_whole(damaged):
                accepted += 1
                assert _decodes_to_its_header(damaged), (seed, kind, action)
    assert accepted > 0  # some damage leaves a whole image (pixel bytes changed): the proof was exercised
