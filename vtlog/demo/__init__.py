"""`vtlog demo`: everything vtlog is for, on a built-in simulated sample, in minutes on a CPU.

It simulates a fruit dataset (five seen fruits and kiwi, which training never sees) and a
ROS bag recording, converts both to episodes, trains a tiny ViViT on the seen fruits,
replays the safe-force decision on the held-out kiwi grasps and on the bag's grasps, runs the
noise test and the attention rollout, and writes a Rerun recording, plots and `report.md`.
Every figure in the report comes from this run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vtlog.exports import lazy_exports

if TYPE_CHECKING:
    from vtlog.demo.plan import DemoPlan, DemoResult
    from vtlog.demo.run import run_demo

__all__ = ["DemoPlan", "DemoResult", "run_demo"]

__getattr__, __dir__ = lazy_exports(__name__, {"DemoPlan": "plan", "DemoResult": "plan", "run_demo": "run"})
