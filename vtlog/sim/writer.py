"""What every dataset writer of the simulator provides (fruit_writer, slip_writer, rosbag_writer).

A writer plans jobs (one episode, or one recording of several grasps), renders and writes one
job's files in a worker process, and writes the index files from all jobs' results. Every job
seeds its own RNG from (seed, its indices), so the output does not depend on the worker count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

if TYPE_CHECKING:
    from vtlog.sim.common import JobResult

Kind = Literal["fruit", "slip", "rosbag"]
KINDS: tuple[Kind, ...] = ("fruit", "slip", "rosbag")
"""The source layouts the simulator writes: fruit (gtlidar-fruit), slip (li2018-slip), rosbag."""
STORAGES = ("sqlite3", "mcap")
"""ROS 2 bag storages the rosbag writer offers."""
BAG_FORMATS = ("both", "ros1", "ros2")
"""Which bags the rosbag writer writes per recording: a ROS 1 and a ROS 2 bag of the same
messages (the default, for testing both readers), or one of them (a third of the disk for ROS 2)."""


TACTILE_RENDERERS = ("vtlog", "taxim")
"""How GelSight frames are rendered: vtlog's own shading (fast) or taxim's calibrated optics."""
TAXIM_SENSORS = ("gelsight", "gelsight-mini")
"""taxim's calibrations: its GelSight (domed gel) and GelSight Mini (flat gel)."""


@dataclass(frozen=True)
class TactileOptions:
    """The GelSight renderer of a dataset."""

    renderer: str = "vtlog"
    sensor: str = "gelsight"
    """taxim's calibration ("gelsight" or "gelsight-mini"); the vtlog renderer ignores it."""


DEFAULT_TACTILE = TactileOptions()

CAMERA_SIZE = (640, 480)
"""The RealSense colour frames of the fruit dataset (W, H), as `vtlog.sim.camera` renders them."""
CAMERA_REDUCTIONS = (1, 2, 4)
"""The fruit writer's camera frames may be written at 1/N of CAMERA_SIZE: whole multiples of the
models' 160x120 input, so the frames a model reads are the same box average either way."""


def camera_size_for(reduction: int) -> tuple[int, int]:
    """The written camera frame size (W, H) at 1/`reduction` of the RealSense's 640x480."""
    return CAMERA_SIZE[0] // reduction, CAMERA_SIZE[1] // reduction


@dataclass(frozen=True)
class WriterOptions:
    """Layout choices a writer may take (the others ignore them)."""

    storage: str = "sqlite3"  # rosbag: the ROS 2 bag's storage, "sqlite3" or "mcap"
    bag_format: str = "both"  # rosbag: one of BAG_FORMATS
    tactile: TactileOptions = DEFAULT_TACTILE
    camera_reduction: int = 1  # fruit: camera frames at 1/N of 640x480 (one of CAMERA_REDUCTIONS)


DEFAULT_OPTIONS = WriterOptions()


class DatasetWriter(Protocol):
    """A source layout the simulator writes (the writer modules implement it)."""

    def plan(self, classes: list[str], episodes: int, seed: int, options: WriterOptions) -> Sequence[Any]:
        """The jobs of a dataset: `episodes` grasps of `classes`."""
        ...

    def run(self, job: Any, root: Path) -> JobResult:
        """Render and write one job's files under `root`; its truth records and index lines."""
        ...

    def finish(self, results: list[JobResult], root: Path) -> None:
        """Write the index files (label files) from every job's results, in plan order."""
        ...
