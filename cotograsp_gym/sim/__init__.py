"""Simulation: the MuJoCo side of scoring a grasp.

This subpackage owns the grasp scene (:mod:`.scene`: hand, object, weld and physics options),
the squeeze rules (:mod:`.squeeze`) and planner-supplied squeeze targets
(:mod:`.planned_contacts`), the shake-test protocols (:mod:`.protocols`), the shake test
itself (:mod:`.shake`), the protocols' success rules (:mod:`.verdict`), the readings of saved
states (:mod:`.readings`), contact reading (:mod:`.contacts`) and the scoring engine that runs
them in stages (:mod:`.scoring`). It uses hands and objects; the pure core (taxonomy,
topology, metrics) does not use it. Public names are re-exported lazily, so importing the
subpackage loads none of its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_MODULES = {
    "cotograsp_gym.sim.scene": (
        "MOCAP_BODY", "WELD_NAME", "WELD_SOLIMP", "PhysicsOptions", "hand_scene_spec",
        "hand_joint_qpos_addresses", "hand_actuator_joint_index", "ContactMaterial",
        "GraspScene", "OBJECT_BODY", "SCENE_CACHE_SIZE", "build_grasp_scene",
        "compile_grasp_scene",
    ),
    "cotograsp_gym.sim.squeeze": (
        "SQUEEZE_RULES", "CONTACT_RULES", "BALANCE_REGULARISER", "MIN_CONTACT_SPREAD_M",
        "DEXGRASPNET_PUSH_CONTACT_DISTANCE_M", "DEXGRASPNET_PUSH_DISTANCE_M", "PUSH_DAMPING_M",
        "UnknownSqueezeRuleError", "PlannedContacts", "check_squeeze_rule", "SqueezeRule",
    ),
    "cotograsp_gym.sim.planned_contacts": ("PlannedContactReader",),
    "cotograsp_gym.sim.protocols": (
        "CONTACT_FORCE_RULES", "UnknownProtocolError", "ShakeProtocol", "PROTOCOLS",
        "get_protocol",
    ),
    "cotograsp_gym.sim.shake": (
        "DIRECTIONS", "DIRECTION_NAMES", "EARLY_STOP_CHUNK_S", "rotation_to_quat", "ShakeTest",
    ),
    "cotograsp_gym.sim.verdict": (
        "MAX_OBJECT_SPEED_M_S", "FORCE_READERS", "ShakeResult", "Shaken", "too_deep",
        "unstable_close", "quat_angle_rad", "displacement_origin", "object_motion",
        "failed_during_hold", "contact_kept", "failure_reason", "judge", "judged_displacement_m",
        "worst_rotation_rad",
    ),
    "cotograsp_gym.sim.readings": ("STATE_SPEC", "ObjectSlices", "StateReader"),
    "cotograsp_gym.sim.contacts": (
        "CONTACT_DISTANCE_M", "ALIGNED_GAMMA", "ContactConfig", "handprint_in_object_frame",
        "geometric_zones", "geometric_zones_batch", "HandContacts", "hand_object_contacts",
        "contact_zones", "mujoco_contact_zones",
        "hand_object_penetration_m", "hand_object_geom_distances", "hand_object_within", "max_hand_object_force_n", "max_hand_link_net_force_n",
        "held_zones",
    ),
    "cotograsp_gym.sim.scoring": ("STAGES", "MAX_BATCH_GRASPS", "GraspScore", "ScoredBatch", "GraspScorer"),
}

__all__ = sorted(name for names in _MODULES.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, _MODULES)
