"""CoToGrasp followed by a trained final-residual policy (:mod:`cotograsp_gym.planners.rl.final_residual`).

Per unit the CoToGrasp planner plans exactly as it does alone (same requests, same seeds, same
grasps); then every grasp's :class:`GraspFeatures` (on the observation of its request) go through
the policy's deterministic action, and :class:`FinalResidual` applies it. ``policy="plain"``
applies no correction: the planner is then CoToGrasp itself (tested).

Because the first stage is CoToGrasp's own deterministic ``plan_unit``, the policy's effect on a
benchmark can also be measured on a committed CoToGrasp run without planning again, on the same
episodes: ``benchmarks/rescoring/final_residual.py`` applies the same correction to the recorded
grasps, rebuilding each request's observation from its recorded seed.

The policy loads from ``policy.pt`` (a ``state_dict``, ``torch.load(weights_only=True)``, after a
sha256 check against ``metadata.json``), whose metadata names the network shape.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.base import Planner, PlanRequest, PlanResult, UnitPlan, as_plan_result, as_unit_plan
from cotograsp_gym.planners.rl.final_residual import CHANNELS, FinalResidual, GraspFeatures

CHECKPOINTS = Path(__file__).parent / "checkpoints" / "final_residual"
DEFAULT_SEED = 0  # the shipped default of the three seeds trained per hand (checkpoints/final_residual/README.md)


def default_final_policy_path(hand_id: str) -> Path:
    return CHECKPOINTS / hand_id / f"seed{DEFAULT_SEED}" / "policy.pt"


def load_final_policy(path: str | Path, hand):
    """The SB3 PPO policy of a final-residual checkpoint, weights only, checked.

    Raises:
        DamagedFileError: ``metadata.json`` unreadable or lacking a key, or ``policy.pt`` damaged
            (sha256 differs, cut short), naming the file and the command that retrains it.
        ValueError: the checkpoint is of another hand or another observation / action size.
    """
    from gymnasium import spaces
    from stable_baselines3 import PPO

    from cotograsp_gym.file_integrity import load_torch_weights, read_json_object, verify_sha256

    path = Path(path)
    meta_path = path.parent / "metadata.json"
    fallback = (f"retrain with: python -m cotograsp_gym.planners.rl.final_train --hand {hand.id} --starts RUN_FOLDER "
                f"--seed 0 --out {path.parent}")
    metadata = read_json_object(meta_path, fallback,
                                required=("kind", "hand", "action_dim", "observation_dim", "algo_settings", "policy_sha256"))
    remedy = f"retrain with: {metadata['command']}" if isinstance(metadata.get("command"), str) else fallback
    if metadata["kind"] != "final-residual" or metadata["hand"] != hand.id:
        raise ValueError(f"{meta_path}: a {metadata['kind']!r} policy of hand {metadata['hand']!r}; "
                         f"this planner needs a 'final-residual' policy of {hand.id!r}")
    verify_sha256(path, metadata["policy_sha256"], meta_path, remedy)
    features, residual = GraspFeatures(hand), FinalResidual(hand)
    if (metadata["observation_dim"], metadata["action_dim"]) != (features.size, residual.n_action):
        raise ValueError(f"{meta_path}: {metadata['observation_dim']}-D observations and {metadata['action_dim']}-D actions; "
                         f"{hand.id} gives {features.size} and {residual.n_action}")
    observation_space = spaces.Box(-10.0, 10.0, (features.size,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (residual.n_action,), np.float32)
    policy = PPO.policy_aliases["MlpPolicy"](observation_space, action_space, lambda _: 0.0,
                                             **metadata["algo_settings"]["policy_kwargs"])
    policy.load_state_dict(load_torch_weights(path, remedy))
    policy.set_training_mode(False)
    return policy, metadata


class FinalResidualCorrector:
    """Features -> deterministic policy action -> corrected grasps, for one hand.

    Args:
        hand: the :class:`HandSpec`.
        policy: ``policy.pt`` path, or ``"plain"`` (no correction).
    """

    def __init__(self, hand, policy: str | Path = "plain"):
        self.hand = hand
        self.features = GraspFeatures(hand)
        self.residual = FinalResidual(hand)
        if policy == "plain":
            self.policy, self.metadata = None, {}
        else:
            self.policy, self.metadata = load_final_policy(policy, hand)
        # the channels the policy was trained to control; the others stay 0 (all where unrecorded)
        self.mask = self.residual.channel_mask(self.metadata.get("channels", CHANNELS))

    def actions(self, grasps: Sequence[Grasp], obs: Mapping[str, Any], topology: str) -> np.ndarray:
        """(n, n_action) the policy's deterministic actions for grasps planned on ``obs``."""
        if self.policy is None or not grasps:
            return np.zeros((len(grasps), self.residual.n_action))
        features = self.features(grasps, obs["points"], obs["normals"], [topology] * len(grasps))
        action, _ = self.policy.predict(features, deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float64).reshape(len(grasps), -1), -1.0, 1.0) * self.mask

    def correct(self, grasps: Sequence[Grasp], obs: Mapping[str, Any], topology: str) -> tuple[list[Grasp], np.ndarray]:
        """The corrected grasps and the (n, n_action) actions that made them."""
        actions = self.actions(grasps, obs, topology)
        return [self.residual.apply(g, a) for g, a in zip(grasps, actions)], actions


class CoToGraspFinalRLPlanner(Planner):
    """See the module docstring.

    Args:
        hand: hand id or spec.
        policy: ``policy.pt`` path (default ``checkpoints/final_residual/<hand>/seed0/policy.pt``), or
            ``"plain"``.
        threads: torch threads (None leaves them).
        **cotograsp_kwargs: passed to :class:`cotograsp_gym.planners.cotograsp.planner.CoToGraspPlanner`.
    """

    name = "cotograsp-rl"
    conditioned = True

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        """Hands with a shipped policy (``checkpoints/final_residual/<hand>/``)."""
        return default_final_policy_path(hand_id).is_file()

    def __init__(self, hand, policy: str | Path | None = None, threads: int | None = None, **cotograsp_kwargs):
        super().__init__(hand)
        from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner

        if threads:
            torch.set_num_threads(threads)
        self.base = CoToGraspPlanner(self.hand, **cotograsp_kwargs)
        self.corrector = FinalResidualCorrector(self.hand, policy or default_final_policy_path(self.hand.id))

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> PlanResult:
        result = as_plan_result(self.base.plan(obs, n=n, seed=seed))
        grasps, actions = self.corrector.correct(list(result.grasps), obs, self.requested_topology(obs))
        return replace(result, grasps=tuple(grasps), stats={**result.stats, "final_residual_actions": actions.tolist()})

    def plan_unit(self, requests: Sequence[PlanRequest]) -> UnitPlan:
        unit = as_unit_plan(self.base.plan_unit(requests))
        corrected = [self.corrector.correct(list(grasps), r.obs, self.requested_topology(r.obs))[0]
                     for r, grasps in zip(requests, unit.grasps)]
        return replace(unit, grasps=corrected)
