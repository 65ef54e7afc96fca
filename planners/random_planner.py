"""The ``random`` planner: uniformly random actions of the env's Box (the sanity floor)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cotograsp_gym.grasp import Grasp, rotation_from_6d
from planners.base import Planner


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
