"""The same grasps judged again: another protocol or squeeze rule without re-planning
(:mod:`.rescore`), runs merged (:mod:`.merge_runs`), and where a planner's requested topology
is lost stage by stage (:mod:`.compliance_stages`).
"""
