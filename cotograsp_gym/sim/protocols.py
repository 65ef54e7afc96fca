"""Shake-test protocols: the named presets of every number the shake test uses.

A protocol fixes the simulator options, contact material, object mass, the stage lengths
of close / squeeze / shake, the perturbing force, the success rules and the squeeze rule
(:mod:`cotograsp_gym.sim.squeeze`). The presets (:data:`PROTOCOLS`): ``paper`` (the method
paper's numbers in MuJoCo), ``reference`` (the authors' Isaac validation as closely as MuJoCo
allows), ``bench`` (DexGraspBench's main protocol) and ``dexgraspnet`` (DexGraspNet's Isaac
validation as closely as MuJoCo allows); every number names its source.
Protocols are versioned with the env (``CoToGraspEnv``'s Version History). Pure data: the
shake test (:mod:`cotograsp_gym.sim.shake`) runs them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cotograsp_gym.errors import UnknownNameError
from cotograsp_gym.sim.scene import ContactMaterial, PhysicsOptions
from cotograsp_gym.sim.squeeze import SqueezeRule

CONTACT_FORCE_RULES = ("per_contact", "link_net")
# DexGraspBench's pre-filter: a grasp whose initial penetration exceeds 1 cm fails
# (docs/sources.md#dexgraspbench-shake); the paper and bench protocols use it, and
# ShakeProtocol.penetration_scale_m scales the env's penetration reward by it where a
# protocol has none
DEXGRASPBENCH_MAX_PENETRATION_M = 0.01
# DexGraspNet's Isaac validation (docs/sources.md#dexgraspnet-validation): gravity 9.8 m/s^2
# on the object only; a grasp whose penetration energy is 1 mm or more is not kept
DEXGRASPNET_GRAVITY_M_S2 = 9.8
DEXGRASPNET_MAX_PENETRATION_M = 0.001
# PhysX makes a contact between two shapes closer than the sum of their contact offsets
# (docs/sources.md#dexgraspnet-validation): 2 x 0.01 m in DexGraspNet's scene
DEXGRASPNET_CONTACT_DISTANCE_M = 2 * 0.01


class UnknownProtocolError(UnknownNameError):
    kind = "protocol"


@dataclass(frozen=True)
class ShakeProtocol:
    """All numbers of one shake-test protocol (units in the names).

    Attributes:
        name: preset name.
        physics: simulator options.
        material: friction, condim and hand solver parameters.
        object_mass_kg: object mass.
        force_n: magnitude of the perturbing force (unused where
            ``force_acceleration_m_s2`` is set).
        close_s / squeeze_s: durations of the pregrasp -> grasp and grasp -> squeeze stages.
        hold_s: duration of each direction.
        max_displacement_m: largest allowed object displacement per direction (None: not
            checked).
        max_rotation_rad: largest allowed object rotation per direction (None: not checked).
        max_contact_force_n: largest allowed hand-object contact force (None: not checked).
        max_initial_penetration_m: deepest allowed penetration at the planned grasp (None:
            no pre-filter).
        judge_over_trajectory: True judges the worst displacement over the hold; False the
            displacement at its end.
        displacement_from_initial: True measures from the object's initial pose; False from
            its pose after the squeeze.
        squeeze: the squeeze rule that makes the joint targets of grasps that carry none.
        sequential_directions: True runs the six directions as consecutive phases of one
            trajectory (judged start to end); False as six trajectories from the settled state.
        contact_force_rule: "per_contact" (largest hand-object contact force) or "link_net"
            (largest net contact force on one hand link, every contact of the link summed).
        object_density_kg_m3: where set, the object's mass is this density times its
            volume (``object_mass_kg`` is then unused).
        force_acceleration_m_s2: where set, the perturbing force is the object's mass times
            this (gravity of that size along each direction); ``force_n`` is then unused.
        require_contact_kept: success also needs a hand-object contact at the end of every
            direction (else failure ``"contact_lost"``), DexGraspNet's pass rule.
        contact_kept_distance_m: a hand geom closer than this to the object is a contact
            for ``require_contact_kept``.
    """

    name: str
    physics: PhysicsOptions
    material: ContactMaterial
    object_mass_kg: float
    force_n: float
    close_s: float
    squeeze_s: float
    hold_s: float
    max_displacement_m: float | None
    max_rotation_rad: float | None
    max_contact_force_n: float | None
    max_initial_penetration_m: float | None
    judge_over_trajectory: bool
    displacement_from_initial: bool
    squeeze: SqueezeRule = field(default_factory=SqueezeRule)
    sequential_directions: bool = False
    contact_force_rule: str = "per_contact"
    object_density_kg_m3: float | None = None
    force_acceleration_m_s2: float | None = None
    require_contact_kept: bool = False
    contact_kept_distance_m: float = DEXGRASPNET_CONTACT_DISTANCE_M

    def __post_init__(self) -> None:
        if self.contact_force_rule not in CONTACT_FORCE_RULES:
            raise ValueError(
                f"contact_force_rule {self.contact_force_rule!r} not in {list(CONTACT_FORCE_RULES)}"
            )
        if not (np.isfinite(self.contact_kept_distance_m) and self.contact_kept_distance_m > 0):
            raise ValueError(f"contact_kept_distance_m must be > 0, got {self.contact_kept_distance_m!r}")

    def steps(self, duration_s: float) -> int:
        """Simulation steps of a stage (at least one; none for a zero-length stage)."""
        if duration_s == 0:
            return 0
        return max(1, int(round(duration_s / self.physics.timestep_s)))

    @property
    def penetration_scale_m(self) -> float:
        """The planned-grasp penetration the env's penetration reward counts in full: the
        pre-filter's limit, or where a protocol has none (reference) the DexGraspBench
        pre-filter of the other protocols, 1 cm."""
        limit_m = self.max_initial_penetration_m
        return DEXGRASPBENCH_MAX_PENETRATION_M if limit_m is None else limit_m

    def object_mass_for(self, obj) -> float:
        """The object's mass under this protocol, kg."""
        if self.object_density_kg_m3 is None:
            return self.object_mass_kg
        return float(self.object_density_kg_m3 * obj.volume_m3)

    def force_for(self, object_mass_kg: float) -> float:
        """The perturbing force on an object of this mass, N."""
        if self.force_acceleration_m_s2 is None:
            return self.force_n
        return float(object_mass_kg * self.force_acceleration_m_s2)


PROTOCOLS: dict[str, ShakeProtocol] = {
    # The method paper's protocol (docs/sources.md#isaac-settings and docs/sources.md#isaac-protocol; docs/sources.md#object-mass), in MuJoCo.
    "paper": ShakeProtocol(
        name="paper",
        # dt 4 ms with implicitfast as DexGraspBench (the paper's Isaac run uses 1/60 s with
        # 2 substeps); elliptic cone + impratio 10 (docs/sources.md#physics-prototype).
        physics=PhysicsOptions(timestep_s=0.004),
        # mu = 3 for hand and object (docs/sources.md#isaac-settings); torsional/rolling: MuJoCo defaults.
        material=ContactMaterial(friction=(3.0, 0.005, 0.0001), condim=4),
        object_mass_kg=0.1,  # 100 g (docs/sources.md#object-mass)
        force_n=0.05,  # 0.5 m/s^2 x 0.1 kg (docs/sources.md#isaac-protocol: constant 0.05 N)
        close_s=0.4,  # DexGraspBench stage lengths (docs/sources.md#dexgraspbench-shake)
        squeeze_s=0.4,
        hold_s=1.0,  # 60 steps at 60 Hz per direction (docs/sources.md#isaac-protocol)
        max_displacement_m=0.02,  # docs/sources.md#isaac-protocol
        max_rotation_rad=None,  # the authors' code checks position only
        max_contact_force_n=500.0,  # docs/sources.md#isaac-protocol: no link force above 500 N
        max_initial_penetration_m=DEXGRASPBENCH_MAX_PENETRATION_M,
        judge_over_trajectory=False,  # reference: start vs end displacement
        displacement_from_initial=False,  # reference: start = after the settle
        # Only fingers that touch squeeze (env v1): on the recorded acceptance grasps
        # (attempts 0-1 of every planner, both hands; results/reference/protocols/paper) it
        # kept the planned type as often as "uniform" or more and made fewer grasps by the
        # squeeze alone (goag Shadow 8.2 vs 10.7 % of successes). The two differ on only 5 of
        # 2,624 verdicts: at planned grasps almost every finger is within 5 mm of the object.
        squeeze=SqueezeRule(rule="contact-chain"),
    ),
    # The authors' Isaac validation as MuJoCo allows (docs/sources.md#isaac-settings and docs/sources.md#isaac-protocol): no
    # approach and no squeeze, stiff position servos hold the planned joints, a settle,
    # then the six 0.05 N phases one after another without resets, judged start to end.
    "reference": ShakeProtocol(
        name="reference",
        # Isaac drives every DoF in position mode with stiffness 10,000 / damping 200 (per
        # rad); PhysX drives are implicit, and so is MuJoCo's actuator damping under
        # implicitfast: with kv 200 the hold is a first-order lag of kv / kp = 20 ms, stable
        # at dt 4 ms (0 unstable of 6,888 re-scored acceptance grasps,
        # results/reference/protocols/reference).
        # The force limits stay the hand models' (Isaac applies the URDF effort limits to
        # its drives): the hold presses at most with the actuators' forcerange.
        physics=PhysicsOptions(timestep_s=0.004, hand_kp=10_000.0, hand_kv=200.0),
        material=ContactMaterial(friction=(3.0, 0.005, 0.0001), condim=4),  # mu 3 (docs/sources.md#isaac-settings)
        object_mass_kg=0.1,  # unused: density below
        object_density_kg_m3=500.0,  # docs/sources.md#isaac-settings: density 500, mass from the mesh volume
        force_n=0.05,  # docs/sources.md#isaac-protocol: constant 0.05 N
        close_s=0.0,  # no approach: the hand starts at the planned joints (docs/sources.md#isaac-protocol)
        # docs/sources.md#isaac-protocol: 10 settle steps at 1/60 s. The settle is the squeeze stage: with the
        # preset's rule (none) the targets stay at the plan; a planner-supplied squeeze is
        # ramped in over it rather than jumped to at the shake's start.
        squeeze_s=10 / 60,
        hold_s=1.0,  # docs/sources.md#isaac-protocol: 60 steps at 60 Hz per phase
        max_displacement_m=0.02,  # docs/sources.md#isaac-protocol: start-to-end displacement <= 2 cm
        max_rotation_rad=None,
        max_contact_force_n=500.0,  # docs/sources.md#isaac-protocol: no link net contact force > 500 N
        # none: the authors' code has no penetration pre-filter (its 500 N rule is the guard)
        max_initial_penetration_m=None,
        judge_over_trajectory=False,
        displacement_from_initial=False,  # start = after the settle (docs/sources.md#isaac-protocol)
        # docs/sources.md#isaac-protocol: use_controller=False, targets = the planned q; no pregrasp
        squeeze=SqueezeRule(rule="none", pregrasp_open_rad=0.0),
        sequential_directions=True,  # docs/sources.md#isaac-protocol: six phases, no reset
        contact_force_rule="link_net",  # docs/sources.md#isaac-protocol: net contact force per link, last step
    ),
    # DexGraspBench main "fc" protocol (docs/sources.md#dexgraspbench-scene, docs/sources.md#dexgraspbench-shake, docs/sources.md#mujoco-shake).
    "bench": ShakeProtocol(
        name="bench",
        # dt 4 ms, implicitfast, elliptic, impratio 10, noslip 2 (docs/sources.md#dexgraspbench-scene)
        physics=PhysicsOptions(timestep_s=0.004, noslip_iterations=2),
        material=ContactMaterial(
            friction=(0.6, 0.02, 0.0001),  # mu 0.6 / 0.02 (docs/sources.md#dexgraspbench-scene)
            condim=4,
            hand_solref=(0.005, 1.0),  # docs/sources.md#mujoco-shake: hand geoms solref
            hand_solimp=(0.5, 0.99, 0.0001),  # docs/sources.md#mujoco-shake: hand geoms solimp[:3]
        ),
        object_mass_kg=0.1,
        force_n=1.0,  # 10 x m N (docs/sources.md#dexgraspbench-shake)
        close_s=0.4,
        squeeze_s=0.4,
        hold_s=2.0,
        max_displacement_m=0.05,  # 5 cm
        max_rotation_rad=float(np.deg2rad(15.0)),  # 15 deg
        max_contact_force_n=None,
        max_initial_penetration_m=DEXGRASPBENCH_MAX_PENETRATION_M,
        judge_over_trajectory=True,  # DexGraspBench early-stops on failure during the hold
        displacement_from_initial=True,  # DexGraspBench: vs the initial object pose
    ),
    # DexGraspNet's Isaac validation as MuJoCo allows (docs/sources.md#dexgraspnet-validation):
    # the hand starts at the pushed joints and holds them; each of six scene rotations is
    # gravity along one axis of the object frame, here six parallel trajectories under
    # m x 9.8 N; a grasp passes if the hand still touches the object at all six ends.
    "dexgraspnet": ShakeProtocol(
        name="dexgraspnet",
        # Their drives: stiffness 1000, damping 0 (docs/sources.md#dexgraspnet-validation),
        # kept; the hand models' force limits and passive joint damping stay (as reference).
        # Their 1/60 s with 2 substeps would be dt 1/120 s, but PhysX drives are implicit and
        # MuJoCo integrates the servo's stiffness explicitly: at 1/120 s and 1/240 s the
        # fingers chatter to the end of the hold (16-27 rad/s) with any kv tried (0-10) and
        # no test grasp holds. With kv 0 both free hands settle from dt 1/720 s (Shadow keeps
        # a 9-13 mrad limit cycle at 1/480-1/600 s), and the 52 test grasps get the same
        # verdicts at 1/480-1/1200 s (docs/sources.md#dexgraspnet-timestep). 1/720 s is 12
        # steps per 1/60 s.
        physics=PhysicsOptions(timestep_s=1 / 720, hand_kp=1000.0, hand_kv=0.0),
        # friction 3 on hand and object (docs/sources.md#dexgraspnet-validation); torsional /
        # rolling and condim 4 as the other presets (PhysX has no torsional coefficient)
        material=ContactMaterial(friction=(3.0, 0.005, 0.0001), condim=4),
        object_mass_kg=0.1,  # unused: density below
        object_density_kg_m3=500.0,  # docs/sources.md#dexgraspnet-validation: density 500, mass from the mesh
        force_n=0.0,  # unused: the force is the object's weight (force_acceleration_m_s2)
        force_acceleration_m_s2=DEXGRASPNET_GRAVITY_M_S2,  # gravity (0, -9.8, 0) on the object only
        close_s=0.0,  # no approach: the simulation starts at the pushed joints
        squeeze_s=0.0,  # no settle: gravity acts from the first step
        hold_s=100 / 60,  # docs/sources.md#dexgraspnet-validation: 100 steps of 1/60 s
        max_displacement_m=None,  # their rule has no displacement limit
        max_rotation_rad=None,
        max_contact_force_n=None,
        # docs/sources.md#dexgraspnet-validation: penetration energy under 1 mm; ours is MuJoCo's
        # deepest hand-object penetration at the planned (unpushed) grasp
        max_initial_penetration_m=DEXGRASPNET_MAX_PENETRATION_M,
        judge_over_trajectory=False,  # contacts read at each direction's end only
        displacement_from_initial=True,  # (reported only) the start is the initial state
        # the 1 mm push of every link within 1 mm (docs/sources.md#dexgraspnet-validation);
        # no pregrasp: the pushed joints are the start state and the targets
        squeeze=SqueezeRule(rule="dexgraspnet", pregrasp_open_rad=0.0),
        sequential_directions=False,  # six scene copies, each from the start state
        require_contact_kept=True,  # docs/sources.md#dexgraspnet-validation: contact in all six copies
        contact_kept_distance_m=DEXGRASPNET_CONTACT_DISTANCE_M,
    ),
}


def get_protocol(protocol: str | ShakeProtocol) -> ShakeProtocol:
    """A protocol preset by name (or pass one through)."""
    if isinstance(protocol, ShakeProtocol):
        return protocol
    if protocol not in PROTOCOLS:
        raise UnknownProtocolError(protocol, PROTOCOLS)
    return PROTOCOLS[protocol]


@dataclass(frozen=True)
class LiftProtocol(ShakeProtocol):
    """A tabletop lift (:mod:`cotograsp_gym.sim.lift`): the object rests on a table, the
    floating hand approaches from its pregrasp, closes and squeezes, lifts the object and
    holds it under gravity. The inherited fields keep their meaning where the lift has the
    stage (``close_s``, ``squeeze_s``, ``hold_s``, the penetration pre-filter, the squeeze
    rule, ``object_density_kg_m3``); ``max_displacement_m`` is the slip limit: the object's
    largest motion in the palm frame over the lift and the hold; ``force_n`` is unused (gravity
    is the load).

    Attributes:
        approach_distance_m: the pregrasp palm sits this far back along the palm normal.
        approach_speed_m_s: palm speed from the pregrasp to the grasp.
        lift_height_m: how far the palm rises along the table's normal.
        lift_speed_m_s: palm speed of the lift.
        max_table_penetration_m: deepest allowed hand-table penetration at the planned grasp
            and over the approach, close and squeeze.
        table_friction: sliding friction of the table geom.
    """

    # the defaults are the "lift" preset's numbers below, where each names its source
    approach_distance_m: float = 0.10
    approach_speed_m_s: float = 0.10
    lift_height_m: float = 0.15
    lift_speed_m_s: float = 0.10
    max_table_penetration_m: float = 0.005
    table_friction: float = 1.0

    @property
    def approach_s(self) -> float:
        return self.approach_distance_m / self.approach_speed_m_s

    @property
    def lift_s(self) -> float:
        return self.lift_height_m / self.lift_speed_m_s


PROTOCOLS["lift"] = LiftProtocol(
    name="lift",
    # the paper protocol's simulator and contact material (docs/sources.md#isaac-settings)
    physics=PhysicsOptions(timestep_s=0.004),
    material=ContactMaterial(friction=(3.0, 0.005, 0.0001), condim=4),
    object_mass_kg=0.1,  # unused: density below
    # the object's real mass: density 500 kg/m^3 x its volume, as the authors' Isaac
    # validation weighs objects (docs/sources.md#isaac-settings)
    object_density_kg_m3=500.0,
    force_n=0.0,  # no perturbing force: gravity is the load
    close_s=0.4,  # the paper protocol's close and squeeze (docs/sources.md#dexgraspbench-shake)
    squeeze_s=0.4,
    hold_s=3.0,  # docs/sources.md#paper-real-world: held still for 3 s
    # slip limit in the palm frame: the paper protocol's 2 cm displacement limit
    # (docs/sources.md#isaac-protocol)
    max_displacement_m=0.02,
    max_rotation_rad=None,
    max_contact_force_n=None,  # a lift has no force rule (docs/sources.md#paper-real-world)
    max_initial_penetration_m=DEXGRASPBENCH_MAX_PENETRATION_M,
    judge_over_trajectory=True,  # the object must stay in the hand during the whole lift and hold
    displacement_from_initial=False,
    # grasps without a squeeze get the paper protocol's rule (cotograsp supplies its Q_s*,
    # the squeeze of docs/sources.md#paper-real-world); "fully extended" fingers at the
    # approach: every closing joint opened to its limit (pi rad is past every limit)
    squeeze=SqueezeRule(rule="contact-chain", pregrasp_open_rad=float(np.pi)),
    approach_distance_m=0.10,  # docs/sources.md#paper-real-world: 10 cm back along the palm normal
    approach_speed_m_s=0.10,  # ours: the paper gives no speed; 1 s for the 10 cm
    lift_height_m=0.15,  # docs/sources.md#paper-real-world: 15 cm above the tabletop
    lift_speed_m_s=0.10,  # ours: the paper gives no speed; 1.5 s for the 15 cm
    # ours: half the object's pre-filter; nothing plans to press into a rigid table. The
    # limit hardly matters: of cotograsp's, dexonomy-style's, goag's and dfc's planned grasps
    # 87-96 % reach deeper than 1 mm and 82-94 % deeper than 1 cm
    # (results/reference/full_default/lift_table_depth.md)
    max_table_penetration_m=0.005,
    table_friction=1.0,  # MuJoCo's default sliding friction
)
