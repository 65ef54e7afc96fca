"""The ``random`` planner: uniformly random actions of the env's Box (the sanity floor)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cotograsp_gym.grasp import Grasp, rotation_from_6d
from cotograsp_gym.planners.base import Planner, PlanRequest, deal, unit_seed


class RandomPlanner(Planner):
    """Grasps decoded from uniform samples of [-1, 1]^(9 + J); unconditioned."""

    name = "random"
    conditioned = False

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        rng = np.random.default_rng(seed)
        codec = self.codec(obs)
        grasps = []
        while len(grasps) < n:
            action = rng.uniform(-1.0, 1.0, size=codec.action_dim)
            try:
                rotation_from_6d(action[3:9])
            except ValueError:  # a measure-zero degenerate rotation: draw again
                continue
            grasps.append(codec.decode(action))
        return grasps

    def plan_unit(self, requests: Sequence[PlanRequest]) -> list[list[Grasp]]:
        """A unit's grasps from one generator seeded by the unit (the smallest batched
        planner: what the harness's unit-determinism tests run on)."""
        requests = list(requests)
        wanted = [max(0, int(r.n)) for r in requests]
        if not requests or sum(wanted) == 0:
            return [[] for _ in requests]
        seed = unit_seed(requests)
        return deal(self.plan(requests[0].obs, n=sum(wanted), seed=seed), wanted, seed)
