"""The ``random`` planner: uniformly random actions of the env's Box (the sanity floor; README.md)."""

from cotograsp_gym.planners.random_planner.planner import RandomPlanner

__all__ = ["RandomPlanner"]
