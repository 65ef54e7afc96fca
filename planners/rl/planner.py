"""The ``cotograsp-rl-step`` planner (the first RL planner; ``cotograsp-rl`` is now :mod:`cotograsp_gym.planners.rl.final_planner`): proposals refined by the joint optimiser whose step
parameters a trained policy chooses (``CoToGraspRefine-v0``, :mod:`cotograsp_gym.planners.rl.train`).

Per call: ``n`` proposals from the proposal source (default: the one the policy was trained
on, named in its ``metadata.json``: :class:`cotograsp_gym.planners.rl.proposals.TemplateProposals` or
:class:`cotograsp_gym.planners.rl.proposals.CoToGraspProposals`, the CoToGrasp planner's checked pose +
contact map; ``proposals=`` takes any object with ``propose(obs, topology, rng)``),
optimised together (one row each, the ``opt_start`` clone, as in training); at every
5-iteration step the policy maps each row's observation to term weights, a step size and
(7-D policies) the press shift of the contact joints. ``policy=None`` (or :func:`refine` with ``policy=None``) is the
plain optimiser from the same starting points.

The policy loads from ``policy.pt`` (a ``state_dict``, ``torch.load(weights_only=True)``)
and the ``metadata.json`` next to it, which names the algorithm and network shape.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.base import Planner, PlanResult
from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.rl.proposals import PROPOSAL_SOURCES, Proposal
from cotograsp_gym.planners.rl.refine_env import (
    ITERATIONS_PER_STEP,
    Observer,
    _log_energies,
    apply_action,
    n_action,
)
from cotograsp_gym.planners.rl.stepper import SteppedOptimiser, press_mask

CHECKPOINTS = Path(__file__).parent / "checkpoints"


def default_policy_path(hand: str) -> Path:
    return CHECKPOINTS / hand / "policy.pt"


def load_policy(path: str | Path, hand):
    """Rebuild the SB3 policy named by ``metadata.json`` and load the weights-only state dict,
    after checking ``policy.pt`` against the ``policy_sha256`` recorded there.

    Raises:
        DamagedFileError: ``metadata.json`` does not parse (naming its line) or lacks a key,
            or ``policy.pt`` is damaged (its sha256 differs, or it is cut short); naming the
            file and the command that retrains the policy.
    """
    from gymnasium import spaces
    from stable_baselines3 import PPO, SAC

    from cotograsp_gym.file_integrity import load_torch_weights, read_json_object, verify_sha256

    path = Path(path)
    meta_path = path.parent / "metadata.json"
    # the policy's own command when the metadata can be read, else the train module's form
    fallback = f"retrain with: python -m cotograsp_gym.planners.rl.train --hand {hand.id} --algo ppo --seed 0 --out {path.parent}"
    metadata = read_json_object(
        meta_path, fallback, required=("algo", "action_dim", "observation_dim", "algo_settings", "policy_sha256")
    )
    remedy = f"retrain with: {metadata['command']}" if isinstance(metadata.get("command"), str) else fallback
    verify_sha256(path, metadata["policy_sha256"], meta_path, remedy)
    cls = {"ppo": PPO, "sac": SAC}[metadata["algo"]]
    # policies from before the press dimension have no "press" entry: 6-D actions
    env_kwargs = metadata.get("env_kwargs", {})
    if env_kwargs.get("residual"):
        from cotograsp_gym.planners.rl.residual import ResidualAction

        n_act = ResidualAction(hand).n_action
    else:
        n_act = n_action(bool(env_kwargs.get("press", False)))
    if metadata["action_dim"] != n_act:
        raise ValueError(f"{path}: metadata says {metadata['action_dim']}-D actions, its env settings give {n_act}")
    observation_space = spaces.Box(-10.0, 10.0, (Observer.size(hand, n_act),), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (n_act,), np.float32)
    if metadata["observation_dim"] != observation_space.shape[0]:
        raise ValueError(f"{path}: trained on {metadata['observation_dim']}-D observations, this hand gives {observation_space.shape[0]}")
    policy_cls = cls.policy_aliases["MlpPolicy"]
    policy = policy_cls(observation_space, action_space, lambda _: 0.0, **metadata["algo_settings"]["policy_kwargs"])
    policy.load_state_dict(load_torch_weights(path, remedy))
    policy.set_training_mode(False)
    return policy, metadata


def policy_action_dim(policy) -> int:
    """The action size a loaded policy outputs (6, or 7 with the press dimension)."""
    return int(policy.action_space.shape[0])


def refine(optimiser: JointOptimiser, obs: Mapping[str, Any], proposals: list[Proposal], policy=None,
           iterations_per_step: int = ITERATIONS_PER_STEP, shake=None) -> tuple[list[Grasp], dict]:
    """Optimise the proposals' joints, the policy choosing each step's parameters (None: plain).

    A policy with the residual action (:mod:`cotograsp_gym.planners.rl.residual`, 7 + 6 + 2 D) also moves the
    palm and the digits; its last step's squeeze part sets each grasp's squeeze targets under
    ``shake`` (the scoring engine's :class:`cotograsp_gym.sim.shake.ShakeTest`; None: the
    protocol's own squeeze is kept, and ``actions`` still records what the policy asked).

    Returns the grasps and ``{"final_energy": term -> (rows,), "actions": (steps, rows, A)}``."""
    from cotograsp_gym.planners.rl.residual import ResidualAction, check_actions

    stepper = SteppedOptimiser(optimiser, np.stack([p.rotation for p in proposals]), np.stack([p.translation for p in proposals]),
                               obs["points"], obs["normals"], [(p.target_points, p.target_zones) for p in proposals], clones=1)
    n_act = n_action(False) if policy is None else policy_action_dim(policy)
    residual = ResidualAction(optimiser.hand)
    if n_act not in (n_action(False), n_action(True), residual.n_action):
        raise ValueError(f"policy outputs {n_act}-D actions; {optimiser.hand.id} takes {n_action(False)}, "
                         f"{n_action(True)} or {residual.n_action} (residual)")
    if n_act != residual.n_action:
        residual = None
    observer = Observer(optimiser.hand, obs["topology_one_hot"], obs["extent"], obs["points"], n_act)
    mask = press_mask(optimiser, [p.target_zones for p in proposals]) if n_act > n_action(False) else None
    log_e = _log_energies(stepper)
    prev_log_e, prev_action = log_e, np.zeros((stepper.n_rows, n_act))
    actions = []
    while not stepper.done:
        if policy is None:
            action = np.zeros((stepper.n_rows, n_act))
        else:
            action, _ = policy.predict(observer(stepper, log_e, prev_log_e, prev_action), deterministic=True)
            action = check_actions(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0), n_act)
        actions.append(action)
        apply_action(stepper, action[:, : min(n_act, n_action(True))], iterations_per_step, mask)
        if residual is not None:
            residual.apply_step(stepper, action)
        prev_log_e, prev_action = log_e, action
        log_e = _log_energies(stepper)
    result = stepper.result()
    grasps = result.grasps
    if residual is not None and shake is not None:
        grasps = [residual.with_squeeze(g, a[residual.squeeze_slice], shake) for g, a in zip(grasps, actions[-1])]
    return grasps, {"final_energy": result.final, "actions": np.stack(actions)}


class RLPlanner(Planner):
    """See the module docstring.

    Args:
        hand: hand id or spec.
        policy: ``policy.pt`` path (default ``planners/rl/checkpoints/<hand>/policy.pt``);
            ``"plain"`` runs the plain optimiser.
        proposals: proposal source (default: the one named in the policy's metadata, i.e. what it
            was trained on; :class:`TemplateProposals` for ``"plain"``).
    """

    name = "cotograsp-rl-step"
    conditioned = True

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        """Only hands with a trained policy in ``planners/rl/checkpoints/<hand>/``."""
        return default_policy_path(hand_id).is_file()

    def __init__(self, hand, policy: str | Path | None = None, proposals=None, threads: int | None = None):
        super().__init__(hand)
        if threads:
            torch.set_num_threads(threads)
        self.optimiser = JointOptimiser(self.hand, OptimiserConfig(clones=1))
        if policy == "plain":
            self.policy, self.metadata = None, {}
        else:
            self.policy, self.metadata = load_policy(policy or default_policy_path(self.hand.id), self.hand)
        if proposals is None:  # the source the policy was trained on (template for "plain")
            name = self.metadata.get("env_kwargs", {}).get("proposals", "template")
            proposals = PROPOSAL_SOURCES[name](self.hand)
        self.proposals = proposals

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> PlanResult:
        """``n`` refined proposals; ``stats["final_energy"]`` their mean final energy terms."""
        rng = np.random.default_rng(seed)
        topology = self.requested_topology(obs)
        proposals = [self.proposals.propose(obs, topology, rng) for _ in range(n)]
        grasps, stats = refine(self.optimiser, obs, proposals, self.policy)
        return PlanResult(tuple(grasps), stats={"final_energy": {k: float(v.mean()) for k, v in stats["final_energy"].items()}})
