"""The planner protocol: what every planner of the benchmark provides.

A planner sees exactly what an RL policy sees, the env's observation (object surface points
and normals in the object frame, the requested topology's per-hand index and one-hot, the
object's half-extent), and answers with grasps. ``predict`` makes any planner an SB3-shaped
policy and any SB3 model a planner.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp, GraspCodec
from cotograsp_gym.hands import HandSpec, load_hand


class Planner(ABC):
    """Base class of planners.

    Subclasses set ``name`` and ``conditioned`` and implement :meth:`plan`.

    Args:
        hand: hand id or spec.
    """

    name: str = "planner"
    conditioned: bool = True  # whether plan() uses the requested topology

    def __init__(self, hand: str | HandSpec):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        """Whether this planner can plan for ``hand_id`` as installed (e.g. has a checkpoint)."""
        return True

    @abstractmethod
    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        """Up to ``n`` grasps for one observation (deterministic for a given seed).

        Args:
            obs: a ``CoToGrasp-v0`` observation.
            n: number of grasps wanted.
            seed: seed of every random choice this call makes.

        Returns:
            A list of at most ``n`` grasps (palm pose in the object frame + joints); fewer if
            the planner found fewer.
        """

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
        grasps = self.plan(obs, n=1, seed=seed)
        if not grasps:
            raise RuntimeError(f"planner {self.name} produced no grasp")
        return self.codec(obs).encode(grasps[0]), state
