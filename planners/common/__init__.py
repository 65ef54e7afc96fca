"""Pieces shared by the optimising and learned planners (torch)."""
