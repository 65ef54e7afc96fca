"""Gymnasium environments of cotograsp-gym (registered by ``import cotograsp_gym``).

:mod:`cotograsp_gym.envs.dm_env_adapter` gives ``CoToGrasp-v1`` as a ``dm_env.Environment``
(imported on its own: dm_env is not loaded here).
"""

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv, RewardWeights

__all__ = ["CoToGraspEnv", "RewardWeights"]
