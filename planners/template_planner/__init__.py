"""The ``template`` planner: per-topology joint templates placed by an approach heuristic (README.md)."""

from cotograsp_gym.planners.template_planner.planner import TemplatePlanner

__all__ = ["TemplatePlanner"]
