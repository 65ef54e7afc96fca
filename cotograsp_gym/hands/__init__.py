"""The hands: what a hand is to the benchmark, read from its folder in the ``hands`` data package.

This subpackage owns the hand specification (:mod:`.spec`: joints, zones, planning facts and the
MjSpec model of a hand folder), its handprint (:mod:`.handprint`: the zone-labelled points on
the hand's surface), differentiable forward kinematics (:mod:`.kinematics`, the one module
that needs torch), self-collision checks (:mod:`.self_collision`) and the figures of the
``python -m cotograsp_gym hands`` command (:mod:`.figures`). Nothing here knows about objects
or simulation. Public names are re-exported lazily, so importing the subpackage loads none of
its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_EXPORTS = {
    "REQUIRED_FILES": "cotograsp_gym.hands.spec",
    "TYPE_TEMPLATES_FILE": "cotograsp_gym.hands.spec",
    "TypeTemplate": "cotograsp_gym.hands.spec",
    "Zone": "cotograsp_gym.hands.spec",
    "PlanningFacts": "cotograsp_gym.hands.spec",
    "HalfSpaceRule": "cotograsp_gym.hands.spec",
    "HandSpec": "cotograsp_gym.hands.spec",
    "available_hands": "cotograsp_gym.hands.spec",
    "load_hand": "cotograsp_gym.hands.spec",
    "DENSE_POINTS_PER_M2": "cotograsp_gym.hands.handprint",
    "BURIED_DEPTH_M": "cotograsp_gym.hands.handprint",
    "LEARNING_POINTS": "cotograsp_gym.hands.handprint",
    "SAMPLING_SEED": "cotograsp_gym.hands.handprint",
    "HandprintKind": "cotograsp_gym.hands.handprint",
    "Handprint": "cotograsp_gym.hands.handprint",
    "hand_body_names": "cotograsp_gym.hands.handprint",
    "mujoco_body_poses": "cotograsp_gym.hands.handprint",
    "load_handprint": "cotograsp_gym.hands.handprint",
    "HandKinematics": "cotograsp_gym.hands.kinematics",
    "hand_kinematics": "cotograsp_gym.hands.kinematics",
    "SELF_PENETRATION_TOLERANCE_M": "cotograsp_gym.hands.self_collision",
    "MAX_SAMPLING_ROUNDS": "cotograsp_gym.hands.self_collision",
    "SelfCollisionChecker": "cotograsp_gym.hands.self_collision",
    "sample_valid_joint_angles": "cotograsp_gym.hands.self_collision",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
