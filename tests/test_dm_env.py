"""``CoToGrasp-v1`` as a ``dm_env.Environment`` (cotograsp_gym/envs/dm_env_adapter.py): dm_env's
own conformance tests, and the same observation and reward as the Gymnasium env."""

from __future__ import annotations

import unittest

import dm_env
import numpy as np
from dm_env import test_utils

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.envs.dm_env_adapter import CoToGraspDmEnv

SMALL = {"hand": "allegro", "objects": ["primitives/box_5cm"], "n_points": 64}


class CoToGraspDmEnvConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """dm_env.test_utils: reset / step / FIRST-LAST order, every value against its spec."""

    def make_object_under_test(self):
        return CoToGraspDmEnv(seed=0, **SMALL)

    def make_action_sequence(self):
        # one grasp per episode: three actions cross an episode end (LAST, then FIRST again)
        for _ in range(3):
            yield self.make_action()


def test_same_observation_and_reward_as_the_gymnasium_env():
    adapter = CoToGraspDmEnv(seed=3, **SMALL)
    env = CoToGraspEnv(**SMALL)
    try:
        first = adapter.reset()
        seed = int(np.random.default_rng(3).integers(2**31))
        observation, _ = env.reset(seed=seed)
        assert first.first() and set(first.observation) == set(observation)
        for key, value in observation.items():
            np.testing.assert_array_equal(first.observation[key], value)
        action = np.zeros(adapter.action_spec().shape, dtype=np.float32)
        last = adapter.step(action)
        _, reward, terminated, _, _ = env.step(action)
        assert terminated and last.step_type is dm_env.StepType.LAST and last.discount == 0.0
        assert last.reward == reward
        assert adapter.step(action).first()  # after the last step, step() resets
    finally:
        adapter.close()
        env.close()
