"""Where per-episode work runs: this machine's process pool (`local`, the default) or a Ray
cluster (`ray`, the `ray` extra). Both run the very functions the local path runs, one task per
episode, and hand the results back in the order of the jobs, so a run's outputs do not depend
on where it ran.

Public API: `ExecutorChoice` (what the CLI's --executor/--ray-address give), `EXECUTORS`,
`ray_session`, `ray_map`, `ray_map_batches`, `ray_actor_map`.
"""

from __future__ import annotations

from vtlog.executors.choice import EXECUTORS, ExecutorChoice
from vtlog.executors.ray_backend import ray_actor_map, ray_map, ray_map_batches, ray_session

__all__ = ["EXECUTORS", "ExecutorChoice", "ray_actor_map", "ray_map", "ray_map_batches", "ray_session"]
