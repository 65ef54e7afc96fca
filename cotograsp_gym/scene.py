"""Scene assembly with MjSpec: a hand whose palm follows a mocap body through a weld.

The palm body gets a free joint and is welded to a mocap body (as DexGraspBench does,
reference/anchors.md 1.2): moving the mocap moves the hand, softly, and the palm frame is
the mocap frame, so a grasp's (R, t) is the palm pose in the object (= world) frame.
Gravity is off: forces on the object are applied explicitly by the shake test.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from cotograsp_gym.hands import HandSpec, load_hand

MOCAP_BODY = "hand_mocap"
WELD_NAME = "hand_weld"
# Weld softness of DexGraspBench's mocap hand (reference/anchors.md 1.2).
WELD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class PhysicsOptions:
    """Simulator options of a scene.

    Attributes:
        timestep_s: integration step (0.002 s: the hand MJCF's own and the paper protocol's).
        integrator: MuJoCo integrator (implicitfast: stable with position actuators and tiny
            finger inertias; Euler blew up for Allegro, reference/assets.md 2b).
        cone: friction cone (elliptic: 18 of 22 stable box grasps in the survey used it,
            reference/assets.md 4).
        impratio: friction-to-normal impedance ratio (10, with the elliptic cone, as above).
    """

    timestep_s: float = 0.002
    integrator: int = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    cone: int = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    impratio: float = 10.0

    def apply(self, spec: mujoco.MjSpec) -> None:
        spec.option.timestep = self.timestep_s
        spec.option.integrator = self.integrator
        spec.option.cone = self.cone
        spec.option.impratio = self.impratio
        spec.option.gravity = [0.0, 0.0, 0.0]


def hand_scene_spec(
    hand: str | HandSpec,
    physics: PhysicsOptions | None = None,
    palm_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> mujoco.MjSpec:
    """Spec of a hand on a mocap weld, nothing else (objects are added by the env's scene).

    Args:
        hand: hand id or spec.
        physics: simulator options (defaults: :class:`PhysicsOptions`).
        palm_position_m: initial palm and mocap position in the world.

    Returns:
        An uncompiled ``MjSpec``; hand element names carry the prefix ``"<hand id>/"``.
    """
    hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
    spec = mujoco.MjSpec()
    spec.compiler.autolimits = True
    (physics or PhysicsOptions()).apply(spec)
    mocap = spec.worldbody.add_body(name=MOCAP_BODY, mocap=True, pos=list(palm_position_m))
    frame = spec.worldbody.add_frame(pos=list(palm_position_m))
    palm = hand.attach(spec, frame)
    palm.add_freejoint(name=hand.model_name("palm_free"))
    weld = spec.add_equality(
        name=WELD_NAME,
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1=MOCAP_BODY,
        name2=palm.name,
        solimp=list(WELD_SOLIMP),
    )
    # Explicit weld data (MjSpec's default is not the XML default): anchor at the palm origin,
    # relative pose identity (palm frame = mocap frame), torque scale 1 (DexGraspBench).
    weld.data = [0.0] * len(weld.data)
    weld.data[6] = 1.0
    weld.data[10] = 1.0
    del mocap
    return spec


def hand_joint_qpos_addresses(model: mujoco.MjModel, hand: HandSpec) -> np.ndarray:
    """(n_joints,) qpos addresses of the hand's joints, in the hand's joint order."""
    return np.array(
        [model.jnt_qposadr[model.joint(hand.model_name(name)).id] for name in hand.joint_names]
    )


def hand_actuator_joint_index(model: mujoco.MjModel, hand: HandSpec) -> np.ndarray:
    """(nu,) for each actuator, the index of the hand joint it drives (position actuators).

    Actuator order in the model need not be joint order (the Shadow hand's distal
    actuators are added after the upstream ones), so controls are set through this map.
    """
    joint_ids = [model.joint(hand.model_name(name)).id for name in hand.joint_names]
    index = []
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ValueError(f"actuator {model.actuator(a).name} does not drive a joint")
        index.append(joint_ids.index(int(model.actuator_trnid[a, 0])))
    return np.array(index)
