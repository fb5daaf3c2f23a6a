"""Process-level settings that make model inference fast and repeatable on CPU."""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache

# glibc mallopt parameters: keep freed activation buffers instead of returning them to the OS,
# so a forward pass does not page-fault its buffers in again every time (library-facts.md §5).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 2**31 - 1  # mallopt takes a C int


@cache
def tune_allocator() -> bool:
    """Raise glibc's mmap and trim thresholds in this process; False where that is not glibc."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
