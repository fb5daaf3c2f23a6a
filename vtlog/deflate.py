"""Deflate for PNG scanlines: zlib-ng where it is installed (a dependency), else the standard
library's zlib. The two read and write the same streams (zlib-ng's Huffman-only output is zlib's
byte for byte: tests/sim/test_png.py); zlib-ng does it 1.4-2.6x faster on camera frames."""

from __future__ import annotations

import types
import zlib

codec: types.ModuleType
"""The module to call (read it at call time: tests swap in zlib)."""
try:
    from zlib_ng import zlib_ng as codec
except ImportError:  # pragma: no cover - zlib-ng is a dependency; zlib is the same format
    codec = zlib

__all__ = ["codec"]
