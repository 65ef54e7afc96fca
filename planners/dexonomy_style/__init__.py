"""The ``dexonomy-style`` planner (template-driven, type-conditioned; see planner.py)."""
