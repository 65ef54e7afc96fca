"""The hands: what a hand is to the benchmark, read from its folder in the ``hands`` data package.

This subpackage owns the hand specification (:mod:`.spec`: joints, poses, the template
library and the MjSpec model of a hand folder) and the plain records it holds (:mod:`.facts`:
zones, half-space rules, planning facts, type templates), its handprint (:mod:`.handprint`:
the zone-labelled points on the hand's surface), differentiable forward kinematics
(:mod:`.kinematics`, the one module that needs torch), self-collision checks
(:mod:`.self_collision`) and the figures of the ``python -m cotograsp_gym hands`` command
(:mod:`.figures`). Nothing here knows about objects or simulation. Public names are
re-exported lazily, so importing the subpackage loads none of its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_MODULES = {
    "cotograsp_gym.hands.spec": (
        "REQUIRED_FILES", "TYPE_TEMPLATES_FILE", "HandSpec", "available_hands", "load_hand",
    ),
    "cotograsp_gym.hands.facts": ("TypeTemplate", "Zone", "PlanningFacts", "HalfSpaceRule"),
    "cotograsp_gym.hands.handprint": (
        "DENSE_POINTS_PER_M2", "BURIED_DEPTH_M", "LEARNING_POINTS", "SAMPLING_SEED",
        "HandprintKind", "Handprint", "hand_body_names", "mujoco_body_poses", "load_handprint",
    ),
    "cotograsp_gym.hands.kinematics": ("HandKinematics", "hand_kinematics"),
    "cotograsp_gym.hands.self_collision": (
        "SELF_PENETRATION_TOLERANCE_M", "MAX_SAMPLING_ROUNDS", "SelfCollisionChecker",
        "sample_valid_joint_angles",
    ),
}

__all__ = sorted(name for names in _MODULES.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
