"""``CoToGrasp-v1`` as a ``dm_env.Environment``, for dm_control / Acme style agents.

    from cotograsp_gym.envs.dm_env_adapter import CoToGraspDmEnv
    env = CoToGraspDmEnv(hand="shadow", objects="primitives", seed=0)
    timestep = env.reset()                       # StepType.FIRST, the observation dict
    timestep = env.step(env.action_spec().generate_value())

The Gymnasium env is wrapped, not copied: the same observation (``points``, ``normals``,
``topology_index``, ``topology_one_hot``, ``extent``), action (the grasp codec's Box) and
reward. Gymnasium's ``terminated`` is ``dm_env.termination`` (discount 0), ``truncated``
``dm_env.truncation`` (discount 1; the env never truncates), anything else a transition.
``step`` on a fresh env or after the last step of an episode resets, as dm_env requires
(the action is then ignored). Episode seeds come from one ``numpy`` generator seeded with
``seed``, so a run of resets is reproducible.
"""

from __future__ import annotations

from typing import Any

import dm_env
import numpy as np
from dm_env import specs
from gymnasium import spaces

from cotograsp_gym import validation
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

SEED_BOUND = 2**31  # episode seeds are drawn in [0, 2**31)


def spec_of(space: spaces.Space, name: str):
    """The dm_env spec of a Gymnasium space (Box -> BoundedArray, Discrete -> DiscreteArray,
    Dict -> a dict of specs)."""
    if isinstance(space, spaces.Dict):
        return {key: spec_of(sub, key) for key, sub in space.spaces.items()}
    if isinstance(space, spaces.Box):
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)
    if isinstance(space, spaces.Discrete):
        if int(space.start) != 0:
            raise TypeError(f"{name}: a Discrete space must start at 0 for dm_env, not {space.start}")
        return specs.DiscreteArray(int(space.n), dtype=np.int64, name=name)
    raise TypeError(f"{name}: no dm_env spec for {type(space).__name__}")


def _as_spec_values(observation: dict[str, Any], spec: dict[str, specs.Array]) -> dict[str, np.ndarray]:
    """The observation's values as arrays of their spec's dtype (a Discrete value is a Python int)."""
    return {key: np.asarray(value, dtype=spec[key].dtype) for key, value in observation.items()}


class CoToGraspDmEnv(dm_env.Environment):
    """``CoToGrasp-v1`` behind the ``dm_env.Environment`` interface (see the module docstring).

    Args:
        env: a :class:`CoToGraspEnv` to wrap (default: one built from ``env_kwargs``).
        seed: seed of the episode seeds (None: fresh entropy).
        **env_kwargs: :class:`CoToGraspEnv` arguments (``hand``, ``objects``, ...).
    """

    def __init__(self, env: CoToGraspEnv | None = None, seed: int | None = None, **env_kwargs: Any):
        if env is not None and env_kwargs:
            raise TypeError("give either env or CoToGraspEnv arguments, not both")
        self.env = env if env is not None else CoToGraspEnv(**env_kwargs)
        self._seeds = np.random.default_rng(seed)
        self._observation_spec = spec_of(self.env.observation_space, "observation")
        self._action_spec = spec_of(self.env.action_space, "action")
        self._needs_reset = True

    def reset(self) -> dm_env.TimeStep:
        observation, _ = self.env.reset(seed=int(self._seeds.integers(SEED_BOUND)))
        self._needs_reset = False
        return dm_env.restart(_as_spec_values(observation, self._observation_spec))

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        # the env's own check first (real numbers of the action's shape), then the spec's
        # dtype: a cast alone would turn complex, bool and string actions into numbers
        action = validation.real_array(f"action (hand {self.env.hand.id})", action, self._action_spec.shape)
        observation, reward, terminated, truncated, _ = self.env.step(action.astype(self._action_spec.dtype))
        observation = _as_spec_values(observation, self._observation_spec)
        if terminated or truncated:
            self._needs_reset = True
            return dm_env.termination(reward, observation) if terminated else dm_env.truncation(reward, observation)
        return dm_env.transition(reward, observation)

    def observation_spec(self) -> dict[str, specs.Array]:
        return self._observation_spec

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def close(self) -> None:
        self.env.close()
