"""Visualisation of episodes and replay runs: a Rerun recording with a blueprint, the Foxglove
layout shipped with vtlog, and plots of replay output. Rerun is the optional `viz` extra and is
imported only by `vtlog.viz.rerun_recording`."""

from __future__ import annotations

from vtlog.viz.foxglove_layout import foxglove_layout, write_foxglove_layout
from vtlog.viz.threshold_histogram import ChosenThresholds, load_chosen_thresholds, plot_threshold_histogram

__all__ = [
    "ChosenThresholds",
    "foxglove_layout",
    "load_chosen_thresholds",
    "plot_threshold_histogram",
    "write_foxglove_layout",
]
