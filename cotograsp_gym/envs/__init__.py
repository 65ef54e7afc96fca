"""Gymnasium environments of cotograsp-gym (registered by ``import cotograsp_gym``)."""

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv, RewardWeights

__all__ = ["CoToGraspEnv", "RewardWeights"]
