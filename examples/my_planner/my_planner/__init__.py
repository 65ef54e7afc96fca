"""An example cotograsp-gym planner package (see README.md)."""

from my_planner.planner import ShortestExtentPlanner

__all__ = ["ShortestExtentPlanner"]
