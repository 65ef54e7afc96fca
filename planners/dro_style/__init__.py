"""The ``dro-style`` planner: DRO-Grasp (Wei et al., ICRA 2025, arXiv 2410.01702) on this
benchmark's hands; see ``README.md``."""
