"""Scene assembly with MjSpec: a hand whose palm follows a mocap body through a weld.

The palm body gets a free joint and is welded to a mocap body (as DexGraspBench does,
docs/sources.md#dexgraspbench-scene): moving the mocap moves the hand, softly, and the palm frame is
the mocap frame, so a grasp's (R, t) is the palm pose in the object (= world) frame.
Gravity is off: forces on the object are applied explicitly by the shake test. A scene with
a table (:class:`TablePlane`, the ``lift`` protocol) gets a plane under the object and gravity
along its normal, on hand and object.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np

from cotograsp_gym.hands.spec import HandSpec, load_hand

MOCAP_BODY = "hand_mocap"
WELD_NAME = "hand_weld"
# Weld softness of DexGraspBench's mocap hand (docs/sources.md#dexgraspbench-scene).
WELD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class PhysicsOptions:
    """Simulator options of a scene.

    Attributes:
        timestep_s: integration step (0.002 s: the hand MJCF's own and the paper protocol's).
        integrator: MuJoCo integrator (implicitfast: stable with position actuators and tiny
            finger inertias; Euler blew up for Allegro, docs/sources.md#allegro-mjcf-sources).
        cone: friction cone (elliptic: 18 of 22 stable box grasps in the survey used it,
            docs/sources.md#physics-prototype).
        impratio: friction-to-normal impedance ratio (10, with the elliptic cone, as above).
        noslip_iterations: MuJoCo's no-slip solver iterations (0 = off, MuJoCo's default;
            DexGraspBench uses 2, docs/sources.md#dexgraspbench-scene).
        hand_kp / hand_kv: where set, every hand position actuator gets this stiffness
            (N m / rad) and damping (N m s / rad) in place of the hand model's own; the
            actuators' force limits are kept.
    """

    timestep_s: float = 0.002
    integrator: int = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    cone: int = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    impratio: float = 10.0
    noslip_iterations: int = 0
    hand_kp: float | None = None
    hand_kv: float | None = None

    def apply(self, spec: mujoco.MjSpec) -> None:
        spec.option.timestep = self.timestep_s
        spec.option.integrator = self.integrator
        spec.option.cone = self.cone
        spec.option.impratio = self.impratio
        spec.option.noslip_iterations = self.noslip_iterations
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


@dataclass(frozen=True)
class ContactMaterial:
    """Contact parameters applied to every hand and object geom of a grasp scene.

    Attributes:
        friction: (sliding, torsional, rolling) coefficients.
        condim: contact dimensionality (4 = sliding + torsional friction).
        hand_solref / hand_solimp: solver parameters of the hand geoms (None keeps the MJCF's).
    """

    friction: tuple[float, float, float]
    condim: int
    hand_solref: tuple[float, float] | None = None
    hand_solimp: tuple[float, float, float] | None = None


@dataclass(eq=False)
class GraspScene:
    """A compiled hand + object scene and the indices the shake test and contacts need.

    Attributes:
        model: compiled model (object at the origin, palm on the mocap weld).
        object_body: body id of the object.
        object_qpos: qpos address of the object's free joint (pos 3 + quat 4).
        object_dof: dof address of the object's free joint.
        palm_qpos: qpos address of the palm's free joint.
        hand_qpos: (n_joints,) qpos addresses of the hand joints, joint order.
        actuator_joint: (nu,) hand joint index driven by each actuator.
        hand_geoms: (G,) hand collision geom ids; object_geoms: (K,) object geom ids.
        hand_bodies: (n_bodies,) body ids of the handprint bodies (Handprint.body_names order).
        table_geom: geom id of the table plane (None: no table, gravity off).
    """

    hand: HandSpec
    object_id: str
    model: mujoco.MjModel
    object_body: int
    object_qpos: int
    object_dof: int
    palm_qpos: int
    hand_qpos: np.ndarray
    actuator_joint: np.ndarray
    hand_geoms: np.ndarray
    object_geoms: np.ndarray
    hand_bodies: np.ndarray
    table_geom: int | None = None


OBJECT_BODY = "object"
TABLE_GEOM = "table"


@dataclass(frozen=True)
class TablePlane:
    """A table under the object, object frame (:mod:`cotograsp_gym.sim.table`).

    Attributes:
        up: (3,) unit normal toward the object, as a tuple (scene cache keys are hashed).
        height_m: the plane is ``up . x = height_m``.
        friction: the table geom's sliding friction (torsional and rolling: the material's).
        gravity_m_s2: gravity along ``-up`` (the scene's only gravity).
    """

    up: tuple[float, float, float]
    height_m: float
    friction: float
    gravity_m_s2: float


def add_table(spec: mujoco.MjSpec, table: TablePlane, material: ContactMaterial) -> None:
    """Add the table plane and turn gravity on along ``-up``."""
    up = np.asarray(table.up, dtype=np.float64)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, up)
    spec.option.gravity = list(-table.gravity_m_s2 * up)
    spec.worldbody.add_geom(
        name=TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.5, 0.5, 0.01],  # display only: a plane collides everywhere
        pos=list(table.height_m * up),
        quat=list(quat),
        friction=[table.friction, material.friction[1], material.friction[2]],
        condim=material.condim,
        contype=1,
        conaffinity=1,
        rgba=[0.55, 0.45, 0.35, 1.0],
    )


SCENE_CACHE_SIZE = 64  # compiled scenes kept per process (~1-3 MB each; a benchmark's objects)
_SCENE_CACHE: OrderedDict[tuple, tuple[object, GraspScene]] = OrderedDict()


def build_grasp_scene(
    hand: HandSpec,
    obj,
    physics: PhysicsOptions,
    material: ContactMaterial,
    object_mass_kg: float,
    table: TablePlane | None = None,
) -> GraspScene:
    """A compiled hand + object scene, cached per (hand, object, physics, material, mass, table).

    The returned :class:`GraspScene` (and its ``MjModel``) is shared: callers make their own
    ``MjData``. See :func:`compile_grasp_scene` for what is built.
    """
    key = (hand.id, obj.id, id(obj), physics, material, float(object_mass_kg), table)
    cached = _SCENE_CACHE.get(key)
    if cached is not None and cached[0] is obj:
        _SCENE_CACHE.move_to_end(key)
        return cached[1]
    scene = compile_grasp_scene(hand, obj, physics, material, object_mass_kg, table)
    _SCENE_CACHE[key] = (obj, scene)
    while len(_SCENE_CACHE) > SCENE_CACHE_SIZE:
        _SCENE_CACHE.popitem(last=False)
    return scene


def compile_grasp_scene(
    hand: HandSpec,
    obj,
    physics: PhysicsOptions,
    material: ContactMaterial,
    object_mass_kg: float,
    table: TablePlane | None = None,
) -> GraspScene:
    """Compile a hand on its mocap weld plus a free object at the origin (gravity off, or
    with a table: gravity along the table's ``-up``).

    Args:
        hand: the hand.
        obj: an :class:`cotograsp_gym.objects.spec.ObjectSpec`.
        physics: simulator options.
        material: contact parameters for all hand and object geoms.
        object_mass_kg: object mass (uniform density over its pieces).
        table: where set, a table plane under the object (:func:`add_table`).
    """
    from cotograsp_gym.objects.bodies import add_object_body

    spec = hand_scene_spec(hand, physics)
    add_object_body(spec, obj, OBJECT_BODY, object_mass_kg)
    for geom in spec.geoms:
        if not (geom.contype or geom.conaffinity):
            continue
        geom.friction = list(material.friction)
        geom.condim = material.condim
        if geom.name.startswith(hand.prefix):
            if material.hand_solref is not None:
                geom.solref = list(material.hand_solref)
            if material.hand_solimp is not None:
                geom.solimp = list(material.hand_solimp) + list(geom.solimp)[3:]
    if physics.hand_kp is not None or physics.hand_kv is not None:
        for actuator in spec.actuators:
            if not actuator.name.startswith(hand.prefix):
                continue
            if physics.hand_kp is not None:  # position actuator: force = kp (ctrl - q) - kv qdot
                actuator.gainprm[0] = physics.hand_kp
                actuator.biasprm[1] = -physics.hand_kp
            if physics.hand_kv is not None:
                actuator.biasprm[2] = -physics.hand_kv
    if table is not None:  # after the material loop: the table keeps its own friction
        add_table(spec, table, material)
    for pair in spec.pairs:  # hand-hand pairs of the MJCF get the same material
        pair.friction = list(material.friction) + [material.friction[1], material.friction[2]]
    model = spec.compile()
    body = model.body(OBJECT_BODY).id
    joint = model.body_jntadr[body]
    palm_joint = model.joint(hand.model_name("palm_free")).id
    from cotograsp_gym.hands.handprint import hand_body_names

    collision = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    geom_names = [model.geom(g).name for g in range(model.ngeom)]
    hand_geoms = np.array(
        [g for g in range(model.ngeom) if collision[g] and geom_names[g].startswith(hand.prefix)]
    )
    object_geoms = np.flatnonzero(model.geom_bodyid == body)
    return GraspScene(
        hand=hand,
        object_id=obj.id,
        model=model,
        object_body=int(body),
        object_qpos=int(model.jnt_qposadr[joint]),
        object_dof=int(model.jnt_dofadr[joint]),
        palm_qpos=int(model.jnt_qposadr[palm_joint]),
        hand_qpos=hand_joint_qpos_addresses(model, hand),
        actuator_joint=hand_actuator_joint_index(model, hand),
        hand_geoms=hand_geoms,
        object_geoms=object_geoms,
        hand_bodies=np.array([model.body(hand.model_name(n)).id for n in hand_body_names(hand)]),
        table_geom=None if table is None else int(model.geom(TABLE_GEOM).id),
    )
