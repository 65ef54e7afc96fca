"""``CoToGrasp-v1``: score one grasp of a requested contact topology on an object."""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from cotograsp_gym import validation
from cotograsp_gym.errors import UnknownObjectError
from cotograsp_gym.grasp import Grasp, GraspCodec
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.spec import HandSpec, load_hand
from cotograsp_gym.objects.sets import resolve_objects
from cotograsp_gym.objects.spec import SURFACE_POOL_POINTS, ObjectSpec
from cotograsp_gym.outcome import GraspOutcome
from cotograsp_gym.sim.contacts import ContactConfig
from cotograsp_gym.sim.scoring import GraspScore, GraspScorer
from cotograsp_gym.sim.protocols import PROTOCOLS, LiftProtocol
from cotograsp_gym.sim.shake import ShakeResult, ShakeTest, get_protocol, rotation_to_quat
from cotograsp_gym.sim.table import resting_placement
from cotograsp_gym.sim.squeeze import SqueezeRule, check_squeeze_rule
from cotograsp_gym.sim.verdict import judged_displacement_m, worst_rotation_rad
from cotograsp_gym.topology import TopologyConfig, classify, tversky

# ours: joints of step_grasp beyond the limits by more than this are flagged in info
# ("joints_clipped"), as physics clips them; float32 round-off of a limit is far below it.
JOINT_LIMIT_TOLERANCE_RAD = 1e-4
# ours: a planner-supplied squeeze or pregrasp target beyond a joint limit by more than
# JOINT_LIMIT_TOLERANCE_RAD is clipped (physics cannot go there) and reported in info
# ("squeeze_joints_clipped", "pregrasp_joints_clipped") and the record ("clipped_joints");
# one beyond by more than this is refused (the grasp fails with "targets_beyond_limits",
# not simulated). Measured: the shipped planners' targets (cotograsp*, dexonomy-style:
# 155,508 squeeze and pregrasp vectors in results/reference) lie at most 5.1e-8 rad beyond
# a limit (float32 round-off); 0.5 rad is more than the smallest joint range of the shipped
# hands (Shadow 0.418 rad), so a target that far out is not a squeeze of that joint but a
# planner bug (+-100 rad in the report), and nothing a shipped planner makes comes near it.
PLANNER_TARGET_REFUSE_RAD = 0.5
PLANNER_TARGETS = ("squeeze_joints_rad", "pregrasp_joints_rad")
OBSERVED_POINTS = 2048  # object surface points per observation (docs/sources.md#ref-object-input: 2048 served)
POINT_BOUND_M = 1.0  # observation bound on object-frame coordinates (objects are <= 25 cm)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (each term is reported in ``info`` as ``reward_<name>``).

    Attributes:
        success: times 1 if the shake test passed.
        topology: times the Tversky score of the held zones against the requested template,
            counted only for a successful grasp (a dropped object has no topology).
        match: times 1 if the grasp succeeded and was classified as the requested topology.
        penetration: times -min(penetration / max_initial_penetration, 1) at the planned grasp.
    """

    success: float = 1.0  # ours: SR and TC weigh equally in the paper's tables
    topology: float = 1.0
    match: float = 1.0
    penetration: float = 0.1  # ours: a mild shaping term, 10 % of a success

    @classmethod
    def from_mapping(cls, weights: Mapping[str, float] | None) -> RewardWeights:
        valid = set(cls.__dataclass_fields__)
        weights = validation.mapping("reward_weights", weights, f"keys among {sorted(valid)}")
        bad = sorted(set(weights) - valid)
        if bad:
            raise ValueError(f"unknown reward weights {bad}; valid: {sorted(valid)}")
        return cls(**{k: validation.real(f"reward weight {k}", v) for k, v in weights.items()})


class CoToGraspEnv(gym.Env, EzPickle):
    """Score a grasp of a requested contact topology on an object, in MuJoCo.

    ## Description
    Each episode draws (or is given) an object and a requested contact topology from the
    hand's library of Gonzalez templates (M1..M21; Allegro has no M6). The agent answers
    with a grasp: the palm pose in the object frame and the hand's joint angles. The grasp
    is closed with a fixed squeeze rule and shaken along +-x, +-y, +-z (the ``protocol``);
    the hand zones touching the object are read at the planned grasp (pre-physics) and at
    the end of the shake (post-physics) and classified by the asymmetric Tversky index
    against every template of the hand.

    ## Action Space
    ``Box(-1, 1, (9 + J,), float32)``, J = 22 (Shadow) or 16 (Allegro): ``a[0:3]``
    translation (scaled so the palm can reach extent + 0.12 m from the object centre per
    axis), ``a[3:9]`` rotation in the 6-D representation, ``a[9:]`` joints (-1 = lower
    limit, +1 = upper). See :class:`cotograsp_gym.grasp.GraspCodec`, built with
    ``extent_m = norm(obs["extent"])`` (the bounding radius). A planner holding an
    exact :class:`~cotograsp_gym.grasp.Grasp` can call ``env.unwrapped.step_grasp(grasp)``.

    ## Observation Space
    A one-level Dict: ``points`` (N, 3) and ``normals`` (N, 3) float32: N = 2048 object
    surface points (object frame, metres) with outward unit normals, drawn from the object's
    pool at reset; ``topology_index`` Discrete(L): the requested template's per-hand index;
    ``topology_one_hot`` (L,) float32; ``extent`` (3,) float32: the object's half-extent (m).

    ## Rewards
    ``reward = reward_success + reward_topology + reward_match + reward_penetration`` with
    weights from :class:`RewardWeights` (``reward_weights`` kwarg); every term is in
    ``info``.

    ## Starting State
    The object sits at the origin, identity orientation; nothing is simulated before a step.

    ## Episode End
    Terminated when a grasp succeeds and is classified as the requested topology, or after
    ``max_attempts`` grasps (default 1: one grasp per episode). Never truncated.

    ## Info
    ``is_success``, ``topology_label`` (post-physics; "unknown" / "none" as named
    categories), ``topology_label_pre``, ``topology_match``, ``tversky`` (post-physics score
    against the requested template), ``tversky_pre``, ``topology_ties``, ``achieved_zones``
    and ``achieved_zones_pre`` (sorted zone lists), ``achieved_zones_mujoco`` (MuJoCo's own
    contacts after the squeeze), ``displacement_m`` / ``rotation_rad`` (worst direction; for
    the sequential ``reference`` protocol the judged start-to-end displacement) and
    ``displacement_per_direction_m``, ``penetration_m``, ``max_contact_force_n``,
    ``failure_reason`` (None if successful), ``squeeze_source``, ``pregrasp_source``,
    ``object``, ``requested_topology``,
    ``attempt``, ``joints_clipped`` (names of the grasp's joints beyond their limits by more
    than ``JOINT_LIMIT_TOLERANCE_RAD``, which the simulation holds at the limit),
    ``squeeze_joints_clipped`` / ``pregrasp_joints_clipped`` (the same for planner-supplied
    targets; a target beyond a limit by more than ``PLANNER_TARGET_REFUSE_RAD`` is refused:
    the grasp fails with ``failure_reason`` "targets_beyond_limits", not simulated) and the
    ``reward_*`` terms: the fields of :class:`~cotograsp_gym.outcome.GraspOutcome`, in its
    order. Per-stage wall times of the last grasp are in
    ``env.unwrapped.last_timings_s`` (not in info, which is deterministic).

    ## Arguments
    - ``hand``: "shadow" or "allegro".
    - ``objects``: a set name ("primitives"), an object id, or a list of ids (an id given
      twice is kept once, with a warning).
    - ``protocol``: "paper" (default), "reference" (the authors' Isaac protocol as MuJoCo
      allows), "bench" (DexGraspBench), "dexgraspnet" (DexGraspNet's Isaac validation as
      MuJoCo allows) (:mod:`cotograsp_gym.sim.shake`) or "lift" (the paper's tabletop
      lift, :mod:`cotograsp_gym.sim.lift`: one phase, ``"hold"``).
    - ``observe_table``: with a protocol that has a table (``lift``), add ``table_plane``
      (4,) (up, height_m: the plane ``up . x = height_m``, object frame) and
      ``object_pose_on_table`` (7,) (the object frame in the table frame: position in
      metres, then quaternion w, x, y, z) to the
      observation (default False).
    - ``topologies``: template ids to draw from (default: the hand's whole library).
    - ``reward_weights``: dict overriding :class:`RewardWeights`.
    - ``max_attempts``: grasps per episode.
    - ``render_mode``: None or "rgb_array" (needs ``MUJOCO_GL=egl`` on a headless machine).
    - ``contact_distance_m``, ``contact_mode`` ("distance" | "aligned"): zone reading.
    - ``squeeze``: True (the protocol's squeeze rule), False (rule "none": targets stay at
      the grasp) or a rule name: "uniform", "contact-chain", "contact-normal",
      "dexgraspnet", "none"
      (:mod:`cotograsp_gym.sim.squeeze`). A grasp carrying its own ``squeeze_joints_rad`` /
      ``pregrasp_joints_rad`` is replayed with them; info says which (``squeeze_source``:
      "planner" or the rule, ``pregrasp_source``: "planner" or "rule").
    - ``n_points``: observed object points; ``n_threads``: threads of the shake rollout.

    ## Batch scoring
    ``env.unwrapped.score_grasps(grasps, topologies=None)`` scores K grasps of the current
    object in one batch through the scoring engine (:mod:`cotograsp_gym.sim.scoring`: one
    rollout per stage for the batch, zones of every state in one array pass); its infos
    equal those of stepping the grasps one by one (tested), without advancing the episode.

    ## Version History
    - v0: initial version (paper and bench protocols, majority-of-directions held zones).
    - v0, 2026-12-16 (scores unchanged): the batched scoring engine; ``score_grasps``.
      ``max_contact_force_n`` is now read with the squeeze targets held during the shake
      as controls (before, the pregrasp controls left in the scratch data were used, a bug);
      no verdict changed on the 96 frozen grasps of ``tests/data/engine_golden.json``, and
      every other info key is identical.
    - v1, 2026-12-16: squeeze rules are a protocol field, and ``paper`` now squeezes only
      the fingers that touch the object at the planned grasp (``contact-chain``; on the
      re-scored acceptance grasps it kept the planned type at least as often as ``uniform``
      and differed on 5 of 2,624 verdicts, results/reference/protocols/); ``bench`` keeps
      ``uniform`` (the two gave identical verdicts on all 1,312 bench grasps). New protocol
      ``reference`` (the authors' Isaac validation). ``squeeze`` takes a rule name. Grasps may
      carry planner-supplied pregrasp / squeeze targets. Info gains ``squeeze_source`` and
      ``pregrasp_source``. ``gymnasium.make("CoToGrasp-v0")`` still gives v0's scores (the
      ``uniform`` rule on every protocol).
    - v1, 2026-12-24 (scores unchanged): new protocol ``dexgraspnet``, DexGraspNet's Isaac
      validation as MuJoCo allows (docs/sources.md#dexgraspnet-validation): density 500,
      mu 3, kp 1000 / kv 0, dt 1/720 s (docs/sources.md#dexgraspnet-timestep), the
      ``dexgraspnet`` squeeze rule (links within 1 mm pushed 1 mm), the object's weight
      along the six axes for 100/60 s, pass = the hand within 2 cm of the object at all six
      ends (new failure reason ``"contact_lost"``) and planned penetration under 1 mm.
    - v1, 2026-12-24 (the other protocols' scores unchanged): protocol ``lift`` and the
      ``observe_table`` option; ``achieved_zones_per_direction`` is keyed by the protocol's
      phases (the six directions, or ``"hold"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        hand: str = "shadow",
        objects: str | Sequence[str] = "primitives",
        protocol: str = "paper",
        topologies: Sequence[str] | None = None,
        reward_weights: Mapping[str, float] | None = None,
        max_attempts: int = 1,
        render_mode: str | None = None,
        contact_distance_m: float = ContactConfig.contact_distance_m,
        contact_mode: str = "distance",
        squeeze: bool | str = True,
        n_points: int = OBSERVED_POINTS,
        n_threads: int = 1,
        observe_table: bool = False,
    ):
        EzPickle.__init__(
            self, hand, objects, protocol, topologies, reward_weights, max_attempts, render_mode,
            contact_distance_m, contact_mode, squeeze, n_points, n_threads, observe_table,
        )
        self.hand: HandSpec = load_hand(hand)
        if objects is None or isinstance(objects, (bytes, numbers.Number, Mapping)):
            raise validation.InvalidArgumentError(
                f"objects must be a set name, a mesh folder, an object id or a list of them, got {objects!r}"
            )
        self.objects: tuple[ObjectSpec, ...] = self._unique_objects(resolve_objects(objects))
        self._objects_by_id = {o.id: o for o in self.objects}
        self.protocol = get_protocol(protocol)
        self.observe_table = validation.flag("observe_table", observe_table)
        if self.observe_table and not isinstance(self.protocol, LiftProtocol):
            lifts = sorted(name for name, p in PROTOCOLS.items() if isinstance(p, LiftProtocol))
            raise validation.InvalidArgumentError(
                f"observe_table=True needs a protocol with a table ({lifts}); protocol {self.protocol.name!r} "
                f"scores grasps in free space"
            )
        self.topology_ids = self._resolve_topologies(topologies)
        self.reward_weights = RewardWeights.from_mapping(reward_weights)
        self.max_attempts = validation.whole_number("max_attempts", max_attempts, minimum=1)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.contact_config = ContactConfig(validation.real("contact_distance_m", contact_distance_m), contact_mode)
        self.topology_config = TopologyConfig()
        self.squeeze_rule = self._resolve_squeeze(squeeze)
        self.n_points = validation.whole_number("n_points", n_points, minimum=1)
        if self.n_points > SURFACE_POOL_POINTS:
            warnings.warn(
                f"n_points={self.n_points} exceeds the {SURFACE_POOL_POINTS}-point surface pool of "
                f"each object: observations repeat points (drawn with replacement)",
                UserWarning, stacklevel=2,
            )
        self.n_threads = validation.whole_number("n_threads", n_threads, minimum=1)
        self.handprint = load_handprint(self.hand, kind="dense")

        library_size = len(self.hand.library)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(9 + self.hand.n_joints,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "points": spaces.Box(-POINT_BOUND_M, POINT_BOUND_M, (self.n_points, 3), np.float32),
                "normals": spaces.Box(-1.0, 1.0, (self.n_points, 3), np.float32),
                "topology_index": spaces.Discrete(library_size),
                "topology_one_hot": spaces.Box(0.0, 1.0, (library_size,), np.float32),
                "extent": spaces.Box(0.0, POINT_BOUND_M, (3,), np.float32),
            }
        )
        if self.observe_table:
            self.observation_space["table_plane"] = spaces.Box(-POINT_BOUND_M, POINT_BOUND_M, (4,), np.float32)
            self.observation_space["object_pose_on_table"] = spaces.Box(-POINT_BOUND_M, POINT_BOUND_M, (7,), np.float32)
        self._scorers: dict[str, GraspScorer] = {}
        self._object: ObjectSpec | None = None
        self._topology: str | None = None
        self._observation: dict[str, Any] | None = None
        self._attempt = 0
        self._done = False
        self._last_render_state: tuple | None = None
        self._renderer = None
        self.last_timings_s: dict[str, float] = {}

    # ------------------------------------------------------------------ set-up helpers

    def _resolve_topologies(self, topologies: Sequence[str] | None) -> tuple[str, ...]:
        if topologies is None:
            return self.hand.topology_ids
        return validation.topology_ids("topologies", topologies, self.hand)

    @staticmethod
    def _unique_objects(objects: tuple[ObjectSpec, ...]) -> tuple[ObjectSpec, ...]:
        """``objects`` with each id once (the first kept): a repeated id would be drawn
        twice as often, silently."""
        unique: dict[str, ObjectSpec] = {}
        for obj in objects:
            if obj.id in unique:
                warnings.warn(f"objects: {obj.id!r} is given more than once; kept once", UserWarning, stacklevel=3)
            else:
                unique[obj.id] = obj
        return tuple(unique.values())

    def _resolve_squeeze(self, squeeze: bool | str) -> SqueezeRule:
        """The squeeze rule in effect: the protocol's (True), none (False) or a named rule
        with the protocol's other squeeze numbers."""
        if isinstance(squeeze, str):
            rule = check_squeeze_rule(squeeze)
        else:
            rule = self.protocol.squeeze.rule if validation.flag("squeeze", squeeze) else "none"
        return replace(self.protocol.squeeze, rule=rule)

    @property
    def codec(self) -> GraspCodec:
        """The action codec of the current object (translation scales with its extent)."""
        if self._object is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        return GraspCodec(self.hand, self._object.bounding_radius_m)

    @property
    def current_object(self) -> ObjectSpec | None:
        return self._object

    @property
    def requested_topology(self) -> str | None:
        return self._topology

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(validation.mapping("options", options, "keys 'object', 'topology'"))
        bad = sorted(set(options) - {"object", "topology"}, key=str)
        if bad:
            raise ValueError(f"unknown reset options {bad}; valid: ['object', 'topology']")
        if "object" in options:
            key = options["object"]
            if not isinstance(key, str):
                raise validation.InvalidArgumentError(
                    f"options['object'] must be one object id (a string), got {key!r}; "
                    f"this env's objects: {', '.join(self._objects_by_id)}"
                )
            key = key if key in self._objects_by_id else f"primitives/{key}"
            if key not in self._objects_by_id:
                raise UnknownObjectError(options["object"], self._objects_by_id)
            self._object = self._objects_by_id[key]
        else:
            self._object = self.objects[int(self.np_random.integers(len(self.objects)))]
        if "topology" in options:
            self._topology = validation.topology_id(
                "options['topology']", options["topology"], self.hand, self.topology_ids, index_ok=True
            )
        else:
            self._topology = self.topology_ids[int(self.np_random.integers(len(self.topology_ids)))]
        self._attempt = 0
        self._done = False
        self._last_render_state = None
        self._observation = self._make_observation()
        return self._copy_observation(), {"object": self._object.id, "requested_topology": self._topology}

    def _make_observation(self) -> dict[str, Any]:
        pool_points, pool_normals = self._object.surface_pool
        chosen = self.np_random.choice(len(pool_points), size=self.n_points, replace=len(pool_points) < self.n_points)
        index = self.hand.library_index[self._topology]
        one_hot = np.zeros(len(self.hand.library), dtype=np.float32)
        one_hot[index] = 1.0
        return {
            "points": pool_points[chosen].astype(np.float32),
            "normals": pool_normals[chosen].astype(np.float32),
            "topology_index": int(index),
            "topology_one_hot": one_hot,
            "extent": self._object.half_extent_m.astype(np.float32),
            **(self._table_observation() if self.observe_table else {}),
        }

    def _table_observation(self) -> dict[str, Any]:
        """The table of the current object: ``table_plane`` (up_x, up_y, up_z, height_m), the
        plane ``up . x = height_m`` in the object frame, and ``object_pose_on_table`` (7,),
        the object frame's pose in the table frame as position (m) and quaternion (w, x, y, z)
        (:mod:`cotograsp_gym.sim.table`; flat, as Stable-Baselines3 wants its inputs)."""
        placement = resting_placement(self._object)
        pose = placement.object_to_table_pose
        return {"table_plane": placement.observation(),
                "object_pose_on_table": np.concatenate([pose[:3, 3], rotation_to_quat(pose[:3, :3])]).astype(np.float32)}

    def _copy_observation(self) -> dict[str, Any]:
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._observation.items()}

    def _check_can_step(self) -> None:
        if self._object is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gym.error.ResetNeeded("the episode has terminated; call reset() before step()")

    def step(self, action):
        self._check_can_step()
        codec = self.codec
        array = validation.real_array(f"action (hand {self.hand.id})", action, (codec.action_dim,))
        try:
            grasp = codec.decode(array)
        except ValueError as error:
            if "degenerate 6-D rotation" not in str(error):
                raise
            return self._finish(None, "invalid_rotation")
        return self.step_grasp(grasp)

    def step_grasp(self, grasp: Grasp):
        """Score an exact :class:`Grasp` (palm pose in the object frame + joints) as a step."""
        self._check_can_step()
        self._check_grasp(grasp)
        return self._finish(grasp, None)

    def _finish(self, grasp: Grasp | None, invalid_reason: str | None):
        self._attempt += 1
        info = self.score(grasp, invalid_reason)
        # The attempt budget is the task's natural end (a one-shot, bandit-like task), not a
        # time limit: the episode terminates; it is never truncated.
        terminated = bool(info["topology_match"]) or self._attempt >= self.max_attempts
        self._done = terminated
        return self._copy_observation(), float(info["reward"]), terminated, False, info

    # ------------------------------------------------------------------ scoring

    def score_grasps(
        self, grasps: Sequence[Grasp], topologies: Sequence[str] | None = None
    ) -> list[dict[str, Any]]:
        """Score K exact grasps of the current object in one batch.

        The infos equal those of stepping the grasps one by one after resets with the same
        object and topology (tested), except ``attempt``: this call does not advance the
        episode (``attempt`` is the number of steps taken so far) and never terminates it.

        Args:
            grasps: K grasps (palm pose in the object frame + joints in the hand's order).
            topologies: K requested topology ids, one per grasp (default: the episode's);
                they set ``requested_topology``, ``tversky``, ``topology_match`` and the
                reward terms of each info.

        Returns:
            K info dicts (see the class docstring), in order.
        """
        if self._object is None:
            raise gym.error.ResetNeeded("call reset() before score_grasps()")
        if isinstance(grasps, Grasp):
            raise validation.InvalidArgumentError("score_grasps takes a list of grasps, got one Grasp; pass [grasp]")
        grasps = list(grasps)
        for grasp in grasps:
            self._check_grasp(grasp)
        if topologies is None:
            requested = [self._topology] * len(grasps)
        else:
            requested = list(validation.topology_ids("topologies", topologies, self.hand, self.topology_ids,
                                                     count=len(grasps)))
        return self._infos(grasps, requested)

    def score(self, grasp: Grasp | None, invalid_reason: str | None = None) -> dict[str, Any]:
        """Score one grasp of the current object and topology -> info (``None``: an action
        that decodes to no grasp, scored as a failure with ``invalid_reason``)."""
        if self._object is None:
            raise gym.error.ResetNeeded("call reset() before score()")
        if grasp is None:
            return self._info(ShakeResult(False, invalid_reason, 0.0), None, self._topology, {})
        self._check_grasp(grasp)
        return self._infos([grasp], [self._topology])[0]

    def scorer(self, obj: ObjectSpec) -> GraspScorer:
        """The (cached) scoring engine of one object."""
        if obj.id not in self._scorers:
            self._scorers[obj.id] = GraspScorer(
                self.hand, obj, self.protocol, self.squeeze_rule, self.contact_config,
                self.topology_config, n_threads=self.n_threads, handprint=self.handprint,
            )
        return self._scorers[obj.id]

    def shake_test(self, obj: ObjectSpec) -> ShakeTest:
        """The shake test (physics stage) of one object's scoring engine."""
        return self.scorer(obj).shake

    def _infos(self, grasps: list[Grasp], topologies: list[str]) -> list[dict[str, Any]]:
        # planner targets far beyond a limit are refused (not simulated); the rest are scored
        refused = [self._targets_far_beyond(g) for g in grasps]
        simulated = [g for g, far in zip(grasps, refused) if not far]
        batch = self.scorer(self._object).score(simulated) if simulated else None
        scores = iter(batch.scores if batch is not None else ())
        # Wall times are kept out of ``info`` so that info is a deterministic function of
        # (seed, action); step() returns nothing else, so they stay here for its callers.
        self.last_timings_s = dict(batch.timings_s) if batch is not None else {}
        infos, last = [], None
        for grasp, topology, far in zip(grasps, topologies, refused):
            clipped = {name: self._joints_clipped(grasp, name) for name in ("joint_angles_rad", *PLANNER_TARGETS)}
            if far:
                result = ShakeResult(False, "targets_beyond_limits", 0.0)
                result.squeeze_source = "planner" if grasp.squeeze_joints_rad is not None else None
                result.pregrasp_source = "planner" if grasp.pregrasp_joints_rad is not None else None
                infos.append(self._info(result, None, topology, clipped))
            else:
                last = next(scores)
                infos.append(self._info(last.physics, last, topology, clipped))
        if last is not None:
            physics = last.physics
            state = physics.settled_state if physics.settled_state is not None else physics.planned_state
            zones = last.zones_held if physics.success else last.zones_pre
            self._last_render_state = (self._object.id, state.copy(), physics.mocap_pose.copy(), sorted(zones))
        return infos

    def _info(
        self, result: ShakeResult, score: GraspScore | None, topology: str, clipped: Mapping[str, list[str]]
    ) -> dict[str, Any]:
        """The info dict of one scored grasp for a requested ``topology`` (``score`` None: no
        grasp was simulated); ``clipped``: per grasp field (``joint_angles_rad`` and the
        planner targets), the names of its joints beyond the limits."""
        return self._outcome(result, score, topology, clipped).info()

    def _outcome(
        self, result: ShakeResult, score: GraspScore | None, topology: str, clipped: Mapping[str, list[str]]
    ) -> GraspOutcome:
        """The :class:`~cotograsp_gym.outcome.GraspOutcome` of :meth:`_info`'s arguments."""
        template = self.hand.library[topology]
        config = self.topology_config
        empty: frozenset[int] = frozenset()
        pre_zones = score.zones_pre if score is not None else empty
        post_zones = score.zones_held if score is not None else empty
        per_direction = score.zones_per_direction if score is not None else ()
        post = score.label if score is not None else classify(empty, self.hand.library, config)
        pre = score.label_pre if score is not None else post
        success = bool(result.success)
        score_post = tversky(post_zones, template, config.alpha, config.beta)
        match = success and post.label == topology
        w = self.reward_weights
        terms = {
            "reward_success": w.success * float(success),
            "reward_topology": w.topology * (score_post if success else 0.0),
            "reward_match": w.match * float(match),
            "reward_penetration": -w.penetration * min(result.penetration_m / self.protocol.penetration_scale_m, 1.0),
        }
        return GraspOutcome(
            is_success=success,
            failure_reason=result.failure_reason,
            object=self._object.id,
            requested_topology=topology,
            attempt=self._attempt,
            topology_label=post.label,
            topology_label_pre=pre.label,
            topology_match=bool(match),
            topology_ties=tuple(post.ties),
            tversky=float(score_post),
            tversky_pre=float(tversky(pre_zones, template, config.alpha, config.beta)),
            achieved_zones=tuple(sorted(post_zones)),
            achieved_zones_pre=tuple(sorted(pre_zones)),
            achieved_zones_mujoco=tuple(sorted(score.zones_mujoco)) if score is not None else (),
            achieved_zones_per_direction={
                name: tuple(sorted(per_direction[i])) if per_direction else ()
                for i, name in enumerate(self.shake_test(self._object).PHASE_NAMES)
            },
            displacement_m=judged_displacement_m(self.protocol, result.displacement_m),
            rotation_rad=worst_rotation_rad(result.rotation_rad),
            displacement_per_direction_m=tuple(float(v) for v in result.displacement_m),
            penetration_m=float(result.penetration_m),
            max_contact_force_n=float(result.max_contact_force_n),
            joints_clipped=tuple(clipped.get("joint_angles_rad", [])),
            squeeze_joints_clipped=tuple(clipped.get("squeeze_joints_rad", [])),
            pregrasp_joints_clipped=tuple(clipped.get("pregrasp_joints_rad", [])),
            squeeze_source=result.squeeze_source or self.squeeze_rule.rule,
            pregrasp_source=result.pregrasp_source or "rule",
            **terms,
            reward=float(sum(terms.values())),
        )

    def _check_grasp(self, grasp: Grasp) -> None:
        if not isinstance(grasp, Grasp):
            raise validation.InvalidArgumentError(
                f"step_grasp takes a cotograsp_gym.grasp.Grasp (rotation, translation_m, "
                f"joint_angles_rad), as do score_grasps and score; got {type(grasp).__name__}; "
                f"a flat action goes to step()"
            )
        if grasp.joint_angles_rad.shape != (self.hand.n_joints,):
            raise ValueError(
                f"grasp joint vector must have shape ({self.hand.n_joints},) for hand "
                f"{self.hand.id}; got {grasp.joint_angles_rad.shape}"
            )

    def _joints_clipped(self, grasp: Grasp, field: str = "joint_angles_rad") -> list[str]:
        """Names of the joints of one of the grasp's joint vectors (``joint_angles_rad``, or a
        planner target: ``squeeze_joints_rad``, ``pregrasp_joints_rad``) beyond their limits
        by more than the tolerance (the simulation holds them at the limit); [] for a target
        the grasp does not carry."""
        joints = getattr(grasp, field)
        if joints is None:
            return []
        beyond = (joints < self.hand.joint_lower_rad - JOINT_LIMIT_TOLERANCE_RAD) | (
            joints > self.hand.joint_upper_rad + JOINT_LIMIT_TOLERANCE_RAD
        )
        return [self.hand.joint_names[i] for i in np.flatnonzero(beyond)]

    def _targets_far_beyond(self, grasp: Grasp) -> bool:
        """Whether a planner-supplied target lies beyond a limit by more than
        :data:`PLANNER_TARGET_REFUSE_RAD` (such a grasp is refused, not simulated)."""
        for field in PLANNER_TARGETS:
            joints = getattr(grasp, field)
            if joints is not None and bool(np.any(
                (joints < self.hand.joint_lower_rad - PLANNER_TARGET_REFUSE_RAD)
                | (joints > self.hand.joint_upper_rad + PLANNER_TARGET_REFUSE_RAD)
            )):
                return True
        return False

    # ------------------------------------------------------------------ rendering

    def render(self):
        """The last scored grasp's settled state (or the bare scene), as an (H, W, 3) uint8
        image: camera on the contact side, neutral background, the achieved zones coloured
        (:mod:`cotograsp_gym.sim.rendering`)."""
        if self.render_mode != "rgb_array":
            return None
        if self._object is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        from cotograsp_gym.sim.rendering import GraspRenderer, state_data

        test = self.shake_test(self._object)
        zones: list[int] = []
        if self._last_render_state is not None and self._last_render_state[0] == self._object.id:
            _, state, mocap_pose, zones = self._last_render_state
            data = state_data(test.model, state, mocap_pose, test.STATE_SPEC)
        else:
            data = mujoco.MjData(test.model)
            mujoco.mj_forward(test.model, data)
        if self._renderer is None or self._renderer.source is not test.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = GraspRenderer(test.model, test.scene)
        return self._renderer.render(data, self.hand, self.handprint, self._object, zones)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
