"""Grasp planners (the planner protocol and registry arrive with the benchmark harness)."""
