"""vtlog: vision-tactile robot grasping logs as MCAP episodes, converters, replay and analysis."""

from vtlog.errors import VtlogError

__version__ = "0.1.0"

__all__ = ["VtlogError", "__version__"]
