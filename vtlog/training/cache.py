"""A disk cache of the frames a training sample reads: the selected, resized uint8 arrays of each
episode, one `.npz` bundle per episode, so epochs after the first read one small file per sample
instead of decoding 32 images. Safe with DataLoader worker processes: entries are written
atomically, so a reader sees either nothing or a whole entry."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vtlog.atomic import atomic_output

CACHE_VERSION = 2


def default_cache_dir() -> Path:
    """`$VTLOG_CACHE`, else `~/.cache/vtlog/frames`."""
    env = os.environ.get("VTLOG_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "vtlog" / "frames"


class FrameCache:
    """A disk cache of selected, resized uint8 frame arrays, one `.npz` bundle per episode.

    The key hashes the episode file's absolute path, size and mtime (so a rewritten file
    misses) and a description of the selection (task, indices, sizes). `decodes` and `hits`
    count this process's misses and hits.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self.decodes = 0
        self.hits = 0

    def key(self, path: Path, selection: str) -> str:
        """The cache key of an episode file and a selection."""
        stat = path.stat()
        identity = json.dumps([str(path.resolve()), stat.st_size, stat.st_mtime_ns, selection, CACHE_VERSION])
        return hashlib.sha256(identity.encode()).hexdigest()[:32]

    def has(self, path: Path, selection: str) -> bool:
        """Whether (path, selection) has an entry (a damaged one is found out when read)."""
        return (self.directory / f"{self.key(path, selection)}.npz").is_file()

    def get_or_compute(
        self, path: Path, selection: str, compute: Callable[[], dict[str, np.ndarray]]
    ) -> dict[str, np.ndarray]:
        """The cached arrays of (path, selection), computing and storing them on a miss."""
        target = self.directory / f"{self.key(path, selection)}.npz"
        try:
            with np.load(target, allow_pickle=False) as bundle:
                arrays = {name: bundle[name] for name in bundle.files}
            self.hits += 1
            return arrays
        except (FileNotFoundError, OSError, ValueError, EOFError):
            pass  # a miss, or an unreadable entry: recompute and replace it
        arrays = compute()
        self.decodes += 1
        self._store(target, arrays)
        return arrays

    def _store(self, target: Path, arrays: dict[str, np.ndarray]) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        # Concurrent workers computing the same entry each write a whole file; the last rename wins.
        with atomic_output(target, durable=False) as temporary, temporary.open("wb") as stream:
            np.savez(stream, allow_pickle=False, **arrays)  # uncompressed: reading must beat decoding


__all__ = ["CACHE_VERSION", "FrameCache", "default_cache_dir"]
