"""vtlog.sim: a physical grasp simulator that writes the source datasets' on-disk layouts.

Use :func:`synthesize` (``vtlog synth``) to write a fruit, slip or rosbag dataset with its
ground truth in ``<DIR>/vtlog_truth.json``; :func:`read_truth` reads it back. The model is
documented in :mod:`vtlog.sim.objects`, rendering in :mod:`vtlog.sim.tactile` and
:mod:`vtlog.sim.camera`, the actions in :mod:`vtlog.sim.grasp`, the layouts in the
``*_writer`` modules.
"""

from vtlog.sim.objects import (
    CATALOGUE,
    FRUITS,
    RIGID,
    ObjectClass,
    ObjectInstance,
    SimulatorError,
    draw_instance,
)
from vtlog.sim.synth import DEFAULT_CLASSES, KINDS, SynthReport, synthesize
from vtlog.sim.truth import TRUTH_ARRAYS, TRUTH_FILE, read_depth_maps, read_truth

__all__ = [
    "CATALOGUE",
    "DEFAULT_CLASSES",
    "FRUITS",
    "KINDS",
    "RIGID",
    "TRUTH_ARRAYS",
    "TRUTH_FILE",
    "ObjectClass",
    "ObjectInstance",
    "SimulatorError",
    "SynthReport",
    "draw_instance",
    "read_depth_maps",
    "read_truth",
    "synthesize",
]
