"""The scoring engine: a batch of grasps of one object in, their scores out.

Everything between a decoded grasp and the env's ``info`` happens here, and only here is
MuJoCo touched (the env, the refinement env and every evaluation call this):

1. **Physics** (:meth:`ShakeTest.run_batch`; for a :class:`~cotograsp_gym.sim.protocols.LiftProtocol`,
   :meth:`~cotograsp_gym.sim.lift.LiftTest.run_batch`: approach, close, squeeze, then lift and hold,
   one phase ``"hold"`` in place of the six directions): penetration check at each planned grasp, then
   the close + squeeze of the K grasps that passed as one ``mujoco.rollout`` call, then their
   6 K shake trajectories as one more; the protocol's verdict (:mod:`.verdict`); and the
   readings zones need, taken off the kept states once (:mod:`.readings`: body poses at the
   planned grasp and at the end of each direction, MuJoCo's contacts after the squeeze).
2. **Zones**: the dense handprint posed at the planned grasp (pre-physics) and at the end of
   each direction (post-physics, majority-combined by :func:`held_zones`), for every grasp of
   the batch in one array pass (:func:`geometric_zones_batch`); MuJoCo's own contact zones
   after the squeeze.
3. **Classification**: asymmetric Tversky against every template of the hand.

A grasp's score does not depend on the other grasps of its batch nor on the number of
threads (each trajectory starts from its own state and a zero warm start; tested bit for
bit against one-at-a-time scoring).

GPU backends (mujoco-warp) plug in at :meth:`GraspScorer.score`: a backend must take the
same K grasps, run the same three stages as one batch of worlds (K close worlds, then 6 K
shake worlds of the one object), and return the same :class:`GraspScore` fields; it is
checked against this CPU engine on ``tests/data/engine_golden.json`` (same verdicts and
failure reasons; displacements within the backends' integration tolerance; zone sets equal
on the grasps whose verdict agrees).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.handprint import Handprint, load_handprint
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim.contacts import (
    ContactConfig,
    contact_zones,
    geometric_zones_batch,
    held_zones,
)
from cotograsp_gym.sim.lift import LiftTest
from cotograsp_gym.sim.protocols import LiftProtocol
from cotograsp_gym.sim.shake import ShakeProtocol, ShakeResult, ShakeTest, get_protocol
from cotograsp_gym.sim.squeeze import SqueezeRule
from cotograsp_gym.topology import TopologyConfig, TopologyResult, classify

STAGES = ("check", "close", "shake", "post", "zones")
# ours: grasps per physics batch. The shake keeps every state of 6 K trajectories: at 64
# grasps, Shadow bench (500 steps) holds ~95 MB, paper ~48 MB; a 21 x 20 unit would be 0.6 GB
MAX_BATCH_GRASPS = 64


@dataclass(frozen=True)
class GraspScore:
    """The score of one grasp: physics verdict, achieved zones and their classification.

    Attributes:
        physics: the shake-test result (verdict, failure reason, displacement and rotation
            per direction (6,), penetration, contact force, states).
        zones_pre: zones touching the object at the planned grasp.
        zones_per_direction: per direction (6 entries; empty tuple if never shaken) the
            zones touching at the end of its hold.
        zones_held: post-physics zones (majority over directions).
        zones_mujoco: zones of MuJoCo's contacts at the settled post-squeeze state.
        label: classification of ``zones_held`` against the hand's templates.
        label_pre: classification of ``zones_pre``.
    """

    physics: ShakeResult
    zones_pre: frozenset[int]
    zones_per_direction: tuple[frozenset[int], ...]
    zones_held: frozenset[int]
    zones_mujoco: frozenset[int]
    label: TopologyResult
    label_pre: TopologyResult

    @property
    def success(self) -> bool:
        return bool(self.physics.success)


@dataclass(frozen=True)
class ScoredBatch:
    """One :meth:`GraspScorer.score` call's answer.

    Attributes:
        scores: K scores, in the order of the grasps.
        timings_s: the batch's seconds per stage (:data:`STAGES`: physics "check", "close",
            "shake", "post"; "zones" = zones + classification) divided by K, so the stages
            add up to the batch's seconds per grasp.
    """

    scores: list[GraspScore]
    timings_s: dict[str, float]


class GraspScorer:
    """Scores batches of grasps of one object on one hand under one protocol.

    Args:
        hand: the hand.
        obj: the object (:class:`cotograsp_gym.objects.spec.ObjectSpec`).
        protocol: preset name or :class:`ShakeProtocol`.
        squeeze: a squeeze rule in place of the protocol's own (None: the protocol's).
        contact: how zones are read.
        topology: the Tversky classification settings.
        n_threads: threads of the rollouts.
        handprint: dense handprint (default: the hand's).
        early_stop: stop shaking failed grasps early where the protocol judges over the
            trajectory (:class:`ShakeTest`; off: every score is exact).
    """

    def __init__(
        self,
        hand: HandSpec,
        obj,
        protocol: str | ShakeProtocol = "paper",
        squeeze: SqueezeRule | None = None,
        contact: ContactConfig | None = None,
        topology: TopologyConfig | None = None,
        n_threads: int = 1,
        handprint: Handprint | None = None,
        early_stop: bool = False,
    ):
        self.hand = hand
        self.obj = obj
        self.protocol = get_protocol(protocol)
        self.contact = contact or ContactConfig()
        self.topology = topology or TopologyConfig()
        test = LiftTest if isinstance(self.protocol, LiftProtocol) else ShakeTest
        self.shake = test(hand, obj, self.protocol, squeeze, n_threads=n_threads, early_stop=early_stop)
        self.handprint = handprint if handprint is not None else load_handprint(hand, kind="dense")

    @property
    def model(self):
        """The compiled MjModel of the scene (for rendering)."""
        return self.shake.model

    @property
    def scene(self):
        return self.shake.scene

    def score(self, grasps: Sequence[Grasp]) -> ScoredBatch:
        """Score K grasps of this object.

        Args:
            grasps: K grasps (palm pose in the object frame, joints in the hand's order).

        Returns:
            The K scores, in order, with the batch's seconds per stage per grasp.
        """
        grasps = list(grasps)
        if not grasps:
            return ScoredBatch([], dict.fromkeys(STAGES, 0.0))
        if len(grasps) > MAX_BATCH_GRASPS:  # bounded memory; scores do not depend on the batch
            scores, totals = [], dict.fromkeys(STAGES, 0.0)
            for begin in range(0, len(grasps), MAX_BATCH_GRASPS):
                part = grasps[begin : begin + MAX_BATCH_GRASPS]
                batch = self.score(part)
                scores += batch.scores
                for stage, seconds in batch.timings_s.items():
                    totals[stage] += seconds * len(part)
            return ScoredBatch(scores, {stage: seconds / len(grasps) for stage, seconds in totals.items()})
        results = self.shake.run_batch(grasps)
        start = time.perf_counter()
        # One zone query for every state of the batch: K planned states + 6 per shaken grasp,
        # at the body poses the shake test read off them.
        xpos = np.concatenate([result.body_xpos_m for result in results])
        xmat = np.concatenate([result.body_xmat for result in results])
        zone_sets = geometric_zones_batch(self.scene, xpos, xmat, self.obj, self.handprint, self.contact)
        scores, cursor = [], 0
        for result in results:
            n_states = len(result.body_xpos_m)
            scores.append(self._score(result, zone_sets[cursor], tuple(zone_sets[cursor + 1 : cursor + n_states])))
            cursor += n_states
        zones_s = time.perf_counter() - start
        totals = dict.fromkeys(STAGES, 0.0)
        for result in results:
            for stage, seconds in result.timings_s.items():
                totals[stage] += seconds
        totals["zones"] = zones_s
        return ScoredBatch(scores, {stage: seconds / len(grasps) for stage, seconds in totals.items()})

    def _score(
        self, result: ShakeResult, pre: frozenset[int], per_direction: tuple[frozenset[int], ...]
    ) -> GraspScore:
        """One grasp's score from its shake result and the zones at its planned state and at
        the end of each direction (empty if never shaken)."""
        mujoco_zones: frozenset[int] = frozenset()
        if result.settled_contacts is not None:
            mujoco_zones = contact_zones(result.settled_contacts, self.scene, self.handprint)
        if self.protocol.sequential_directions:  # the authors' code reads the contacts at the end
            held = per_direction[-1] if per_direction else frozenset()
        else:
            held = held_zones(list(per_direction))
        return GraspScore(
            physics=result,
            zones_pre=pre,
            zones_per_direction=per_direction,
            zones_held=held,
            zones_mujoco=mujoco_zones,
            label=classify(held, self.hand.library, self.topology),
            label_pre=classify(pre, self.hand.library, self.topology),
        )
