"""Simulation: the MuJoCo side of scoring a grasp.

This subpackage owns the grasp scene (:mod:`.scene`: hand, object, weld and physics options),
the squeeze rules (:mod:`.squeeze`) and planner-supplied squeeze targets
(:mod:`.planned_contacts`), the shake-test protocols (:mod:`.protocols`) and the shake test
itself (:mod:`.shake`), contact reading (:mod:`.contacts`) and the scoring engine that runs
them in stages (:mod:`.scoring`). It uses hands and objects; the pure core (taxonomy,
topology, metrics) does not use it. Public names are re-exported lazily, so importing the
subpackage loads none of its modules.
"""

from __future__ import annotations

from cotograsp_gym._lazy import lazy_exports

_EXPORTS = {
    "MOCAP_BODY": "cotograsp_gym.sim.scene",
    "WELD_NAME": "cotograsp_gym.sim.scene",
    "WELD_SOLIMP": "cotograsp_gym.sim.scene",
    "PhysicsOptions": "cotograsp_gym.sim.scene",
    "hand_scene_spec": "cotograsp_gym.sim.scene",
    "hand_joint_qpos_addresses": "cotograsp_gym.sim.scene",
    "hand_actuator_joint_index": "cotograsp_gym.sim.scene",
    "ContactMaterial": "cotograsp_gym.sim.scene",
    "GraspScene": "cotograsp_gym.sim.scene",
    "OBJECT_BODY": "cotograsp_gym.sim.scene",
    "SCENE_CACHE_SIZE": "cotograsp_gym.sim.scene",
    "build_grasp_scene": "cotograsp_gym.sim.scene",
    "compile_grasp_scene": "cotograsp_gym.sim.scene",
    "SQUEEZE_RULES": "cotograsp_gym.sim.squeeze",
    "CONTACT_RULES": "cotograsp_gym.sim.squeeze",
    "BALANCE_REGULARISER": "cotograsp_gym.sim.squeeze",
    "MIN_CONTACT_SPREAD_M": "cotograsp_gym.sim.squeeze",
    "UnknownSqueezeRuleError": "cotograsp_gym.sim.squeeze",
    "PlannedContacts": "cotograsp_gym.sim.squeeze",
    "check_squeeze_rule": "cotograsp_gym.sim.squeeze",
    "SqueezeRule": "cotograsp_gym.sim.squeeze",
    "PlannedContactReader": "cotograsp_gym.sim.planned_contacts",
    "CONTACT_FORCE_RULES": "cotograsp_gym.sim.protocols",
    "UnknownProtocolError": "cotograsp_gym.sim.protocols",
    "ShakeProtocol": "cotograsp_gym.sim.protocols",
    "PROTOCOLS": "cotograsp_gym.sim.protocols",
    "get_protocol": "cotograsp_gym.sim.protocols",
    "DIRECTIONS": "cotograsp_gym.sim.shake",
    "DIRECTION_NAMES": "cotograsp_gym.sim.shake",
    "MAX_OBJECT_SPEED_M_S": "cotograsp_gym.sim.shake",
    "EARLY_STOP_CHUNK_S": "cotograsp_gym.sim.shake",
    "ShakeResult": "cotograsp_gym.sim.shake",
    "rotation_to_quat": "cotograsp_gym.sim.shake",
    "ShakeTest": "cotograsp_gym.sim.shake",
    "CONTACT_DISTANCE_M": "cotograsp_gym.sim.contacts",
    "ALIGNED_GAMMA": "cotograsp_gym.sim.contacts",
    "ContactConfig": "cotograsp_gym.sim.contacts",
    "handprint_in_object_frame": "cotograsp_gym.sim.contacts",
    "geometric_zones": "cotograsp_gym.sim.contacts",
    "geometric_zones_batch": "cotograsp_gym.sim.contacts",
    "mujoco_contact_zones": "cotograsp_gym.sim.contacts",
    "hand_object_penetration_m": "cotograsp_gym.sim.contacts",
    "max_hand_object_force_n": "cotograsp_gym.sim.contacts",
    "max_hand_link_net_force_n": "cotograsp_gym.sim.contacts",
    "held_zones": "cotograsp_gym.sim.contacts",
    "STAGES": "cotograsp_gym.sim.scoring",
    "MAX_BATCH_GRASPS": "cotograsp_gym.sim.scoring",
    "GraspScore": "cotograsp_gym.sim.scoring",
    "GraspScorer": "cotograsp_gym.sim.scoring",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
