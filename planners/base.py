"""The planner protocol: what every planner of the benchmark provides.

A planner sees exactly what an RL policy sees, the env's observation (object surface points
and normals in the object frame, the requested topology's per-hand index and one-hot, the
object's half-extent), and answers with grasps. ``predict`` makes any planner an SB3-shaped
policy and any SB3 model a planner.

A planner answers ``plan`` with a list of grasps or a :class:`PlanResult`, and ``plan_unit``
with a list (per request) of lists of grasps or a :class:`UnitPlan`: the result types carry
what the planner reports about that one call (counts, per-grasp notes, stage times) next to
its grasps. :func:`as_plan_result` and :func:`as_unit_plan` turn either answer into the
result type, so callers read every planner, built-in or installed, the same way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp, GraspCodec
from cotograsp_gym.hands import HandSpec, load_hand


@dataclass(frozen=True)
class PlanRequest:
    """One request of a unit: grasps for one observation.

    Attributes:
        obs: a ``CoToGrasp-v1`` observation (all requests of a unit are of one object).
        seed: the request's seed (the harness's episode seed).
        n: number of grasps wanted.
    """

    obs: Mapping[str, Any]
    seed: int
    n: int = 1


@dataclass(frozen=True)
class PlanResult:
    """One ``plan`` call's answer and what the planner reports about that call.

    Attributes:
        grasps: at most ``n`` grasps, in the planner's order.
        grasp_info: per returned grasp, what the planner knows about it (e.g. dexonomy-style's
            filter verdicts, cotograsp's candidate zones); empty where it reports nothing.
        stats: the call's counts (e.g. the candidate pipeline's rounds, tried, accepted,
            fallback and final energies); empty where it reports nothing.
        timing_ms: per stage, ms per returned grasp, plus their ``total``; empty where the
            planner does not time its stages.
    """

    grasps: Sequence[Grasp]
    grasp_info: Sequence[Mapping[str, Any]] = ()
    stats: Mapping[str, Any] = field(default_factory=dict)
    timing_ms: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class UnitPlan:
    """One ``plan_unit`` call's answer and what the planner reports about that call.

    Attributes:
        grasps: per request, in order, at most ``request.n`` grasps.
        grasp_info: per request and returned grasp, what the planner knows about the grasp;
            empty where it reports nothing.
        stats: the unit's counts; empty where the planner reports nothing.
        timing_ms: per stage, ms per returned grasp of the unit, plus their ``total``.
    """

    grasps: Sequence[Sequence[Grasp]]
    grasp_info: Sequence[Sequence[Mapping[str, Any]]] = ()
    stats: Mapping[str, Any] = field(default_factory=dict)
    timing_ms: Mapping[str, float] = field(default_factory=dict)

    def single(self) -> PlanResult:
        """The answer of a one-request unit as the ``plan`` result of that request.

        Raises:
            ValueError: the unit has another number of requests than one.
        """
        if len(self.grasps) != 1:
            raise ValueError(f"single() needs a unit of one request, this one has {len(self.grasps)}")
        info = self.grasp_info[0] if self.grasp_info else ()
        return PlanResult(self.grasps[0], info, self.stats, self.timing_ms)


def as_plan_result(answer: Sequence[Grasp] | PlanResult) -> PlanResult:
    """A ``plan`` answer as a :class:`PlanResult` (a plain list of grasps reports nothing)."""
    return answer if isinstance(answer, PlanResult) else PlanResult(list(answer))


def as_unit_plan(answer: Sequence[Sequence[Grasp]] | UnitPlan) -> UnitPlan:
    """A ``plan_unit`` answer as a :class:`UnitPlan` (a plain list, per request, of lists of
    grasps reports nothing; each request's list is kept as the planner gave it)."""
    return answer if isinstance(answer, UnitPlan) else UnitPlan(list(answer))


def unit_seed(requests: Sequence[PlanRequest]) -> int:
    """One seed for a whole unit, from its requests' seeds in order: a unit planned again with
    the same requests (e.g. on resume) draws the same numbers."""
    entropy = [int(r.seed) % 2**63 for r in requests] or [0]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint64)[0] % 2**63)


def deal(grasps: Sequence[Grasp], wanted: Sequence[int], seed: int) -> list[list[Grasp]]:
    """Hand a pool of interchangeable grasps (an unconditioned planner's unit) out to the
    requests: ``wanted[i]`` each, in an order drawn from ``seed`` so that a grasp's rank in
    the pool does not follow its request's position (attempt index)."""
    order = np.random.default_rng([int(seed), 1]).permutation(len(grasps))
    out, cursor = [], 0
    for n in wanted:
        out.append([grasps[i] for i in order[cursor : cursor + int(n)]])
        cursor += int(n)
    return out


class Planner(ABC):
    """Base class of planners.

    Subclasses set ``name`` and ``conditioned`` and implement :meth:`plan`.

    Args:
        hand: hand id or spec.
    """

    name: str = "planner"
    conditioned: bool = True  # whether plan() uses the requested topology

    def __init__(self, hand: str | HandSpec):
        self.hand = self.resolve_hand(hand)

    @staticmethod
    def resolve_hand(hand: str | HandSpec) -> HandSpec:
        """The spec of a hand id (a spec is returned as is)."""
        return hand if isinstance(hand, HandSpec) else load_hand(hand)

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        """Whether this planner can plan for ``hand_id`` as installed (e.g. has a checkpoint)."""
        return True

    @abstractmethod
    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp] | PlanResult:
        """Up to ``n`` grasps for one observation (deterministic for a given seed).

        Args:
            obs: a ``CoToGrasp-v1`` observation.
            n: number of grasps wanted.
            seed: seed of every random choice this call makes.

        Returns:
            A list of at most ``n`` grasps (palm pose in the object frame + joints); fewer if
            the planner found fewer. Or a :class:`PlanResult` holding them with what the
            planner reports about the call (:func:`as_plan_result` reads either).
        """

    def plan_unit(self, requests: Sequence[PlanRequest]) -> list[list[Grasp]] | UnitPlan:
        """Answer every request of one unit (one hand, one object) at once.

        The benchmark harness calls this with all (topology, attempt) requests of a
        (planner, hand, object) unit. The default plans each request with :meth:`plan`, so
        a planner that only implements ``plan`` keeps working; batched planners override it
        (one network pass / one optimisation for the unit). An override must be a
        deterministic function of the requests (their observations, seeds and order), so that
        a unit re-planned on resume gives the same grasps.

        Args:
            requests: the unit's requests, all of one object.

        Returns:
            Per request, in order, a list of at most ``request.n`` grasps; or a
            :class:`UnitPlan` holding them with what the planner reports about the call
            (:func:`as_unit_plan` reads either). The default returns the lists.
        """
        return [list(as_plan_result(self.plan(r.obs, n=r.n, seed=r.seed)).grasps) for r in requests]

    def requested_topology(self, obs: Mapping[str, Any]) -> str:
        """The topology id the observation asks for (per-hand index -> id)."""
        return self.hand.topology_ids[int(obs["topology_index"])]

    def codec(self, obs: Mapping[str, Any]) -> GraspCodec:
        """The env's action codec for this observation's object."""
        return GraspCodec(self.hand, float(np.linalg.norm(obs["extent"])))

    def predict(
        self,
        obs: Mapping[str, Any],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3-shaped: the action (in the env's Box) of the first planned grasp.

        ``deterministic`` uses seed 0; otherwise a fresh random seed.
        """
        seed = 0 if deterministic else int(np.random.SeedSequence().generate_state(1)[0])
        grasps = as_plan_result(self.plan(obs, n=1, seed=seed)).grasps
        if not grasps:
            raise RuntimeError(f"planner {self.name} produced no grasp")
        return self.codec(obs).encode(grasps[0]), state
