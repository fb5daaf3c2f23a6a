"""What vtlog's own jobs (the demo, the benchmarks) need from the conversion pipeline, as a port:
`converters/` depends on `vtlog/`, never the other way, so the caller (the CLI) hands them the
pipeline's `converters.pipeline.convert_all`, or anything else of this shape."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from vtlog.executors.choice import ExecutorChoice


class ConvertSources(Protocol):
    """Convert every episode of the source folders into `out` (episode files and manifest);
    raise a VtlogError naming what failed; return the number of episodes converted."""

    def __call__(
        self, sources: Sequence[Path], out: Path, *, jobs: int = 2, progress: bool = False
    ) -> int: ...


class ConvertOn(Protocol):
    """`ConvertSources` on a chosen executor: `jobs` processes locally, at most `jobs` episodes
    at once on Ray (`vtlog bench scale`)."""

    def __call__(
        self, sources: Sequence[Path], out: Path, *, jobs: int = 2, executor: ExecutorChoice
    ) -> int: ...


class CountSourceImages(Protocol):
    """Read and decode-check every source image of the source folders, as conversion must;
    return how many there were (the floor `vtlog bench convert` compares conversion with)."""

    def __call__(self, sources: Sequence[Path], *, jobs: int = 2) -> int: ...
