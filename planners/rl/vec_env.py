"""Batched rollouts of ``CoToGraspRefine-v0``: an SB3 ``VecEnv`` whose N sub-environments are N
rows of one :class:`cotograsp_gym.planners.rl.stepper.SteppedOptimiser` on one object.

Every reset draws one object (through the inner ``CoToGrasp-v1`` env) and N requested
topologies; each row gets its own proposal (the CoToGrasp source proposes all rows in one
:meth:`cotograsp_gym.planners.pipeline.candidates.CandidateProposer.propose_many` call, one network pass), the
optimiser steps all rows together (one batched energy evaluation per iteration), and at the end
the batched scoring engine (:meth:`CoToGraspEnv.score_grasps`, one
:class:`cotograsp_gym.sim.scoring.GraspScorer` batch) shake-tests all N grasps at once. All rows
end together (the episode length is fixed), and are reset together, as SB3 expects from a
``VecEnv`` (``terminal_observation`` in each row's info).

**Same episodes as the single env.** The batch draws its random numbers as
:class:`cotograsp_gym.planners.rl.refine_env.CoToGraspRefineEnv` does: from the batch seed, the inner env's
seed, then one generator whose first proposal is row 0's, and only then the other rows'
topologies and proposals. So with a per-row proposal source (template), row 0 of every episode
is exactly the single env's episode for the same seed and actions (tested). The CoToGrasp
source's batched proposals are drawn differently (one ``propose_many`` call), so there only the
distribution is the same. Rows do not interact: Adam is per row and every energy is per row.

Observation, action and reward are the single env's (same sizes: ``observation_space`` /
``action_space`` per row).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from cotograsp_gym.planners.rl.proposals import Proposal, TemplateProposals
from cotograsp_gym.planners.rl.refine_env import (
    ITERATIONS_PER_STEP,
    OBS_BOUND,
    SHAPING,
    Observer,
    _log_energies,
    apply_action,
    n_action,
    setup_refinement,
)
from cotograsp_gym.planners.rl.residual import check_actions
from cotograsp_gym.planners.rl.stepper import SteppedOptimiser, press_mask


class BatchedRefineVecEnv(VecEnv):
    """N refinement episodes on one object per reset, stepped and scored as one batch.

    Args:
        n_rows: N, the number of sub-environments (rows).
        hand, objects, topologies, protocol, reward_weights, n_points, iterations_per_step,
            shaping, proposals, press, residual, proposal_pool: as :class:`CoToGraspRefineEnv`.
        seed: the first batch seed (None: random); :meth:`seed` sets the next one.
        torch_threads: torch threads set at construction (None leaves it).
    """

    def __init__(self, n_rows: int, hand: str = "shadow", objects: str | Sequence[str] = "primitives",
                 topologies: Sequence[str] | None = None, protocol: str = "paper", reward_weights: dict | None = None,
                 n_points: int = 2048, iterations_per_step: int = ITERATIONS_PER_STEP, shaping: float = SHAPING,
                 proposals: Any = "template", press: bool = True, residual: bool = False, seed: int | None = None,
                 torch_threads: int | None = 1, proposal_pool: int | None = None):
        if int(n_rows) < 1:
            raise ValueError(f"n_rows must be >= 1, got {n_rows!r}")
        setup_refinement(self, hand, objects, topologies, protocol, reward_weights, n_points, iterations_per_step,
                         shaping, proposals, press, residual, torch_threads, proposal_pool)
        self.topologies = list(topologies) if topologies else list(self.hand.topology_ids)
        self.render_mode = None
        super().__init__(int(n_rows), spaces.Box(-OBS_BOUND, OBS_BOUND, (Observer.size(self.hand, self.n_action),), np.float32),
                         spaces.Box(-1.0, 1.0, (self.n_action,), np.float32))
        self._np_random, _ = seeding.np_random(seed)
        self._actions: np.ndarray | None = None
        self._stepper: SteppedOptimiser | None = None
        self.row_topologies: list[str] = []
        self.row_proposals: list[Proposal] = []

    # ------------------------------------------------------------------ episodes

    def _propose(self, obs: dict, topology: str, rng: np.random.Generator) -> Proposal:
        """One row's proposal; the template's where the source finds none (as the single env)."""
        try:
            return self.proposals.propose(obs, topology, rng)
        except RuntimeError:
            if self._fallback is None:
                self._fallback = TemplateProposals(self.hand)
            return self._fallback.propose(obs, topology, rng)

    def _draw_proposals(self, obs: dict, rng: np.random.Generator) -> tuple[list[str], list[Proposal]]:
        """Row 0: the inner env's topology and the generator's first proposal (as the single
        env); rows 1..N-1: topologies drawn from ``rng``, then their proposals. A source with
        ``propose_batch(obs, topologies, rng)`` proposes every row in one call."""
        batch = getattr(self.proposals, "propose_batch", None)
        if batch is not None:
            rows = [self.inner.requested_topology] + [self.topologies[int(i)] for i in rng.integers(len(self.topologies), size=self.num_envs - 1)]
            return rows, batch(obs, rows, rng)
        first = self._propose(obs, self.inner.requested_topology, rng)
        rows = [self.inner.requested_topology] + [self.topologies[int(i)] for i in rng.integers(len(self.topologies), size=self.num_envs - 1)]
        return rows, [first] + [self._propose(obs, t, rng) for t in rows[1:]]

    def _reset_batch(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self._np_random, _ = seeding.np_random(int(self._seeds[0]))
        self._reset_seeds()
        inner_seed = int(self._np_random.integers(2**31))
        obs, _ = self.inner.reset(seed=inner_seed)
        obs["object"] = self.inner.current_object.id  # for sources that key on the object (PooledProposals)
        rng = np.random.default_rng(int(self._np_random.integers(2**63)))
        self.row_topologies, self.row_proposals = self._draw_proposals(obs, rng)
        props = self.row_proposals
        self._stepper = SteppedOptimiser(self.optimiser, np.stack([p.rotation for p in props]), np.stack([p.translation for p in props]),
                                         obs["points"], obs["normals"], [(p.target_points, p.target_zones) for p in props], clones=1)
        one_hot = np.zeros((self.num_envs, len(self.hand.library)))
        one_hot[np.arange(self.num_envs), [self.hand.library_index[t] for t in self.row_topologies]] = 1.0
        self._observer = Observer(self.hand, one_hot, obs["extent"], obs["points"], self.n_action)
        self._press_mask = press_mask(self.optimiser, [p.target_zones for p in props], self._drives) if self.press else None
        self._log_e = _log_energies(self._stepper)
        self._prev_action = np.zeros((self.num_envs, self.n_action))
        self._steps = 0
        self.reset_infos = [{"topology": t, "object": self.inner.current_object.id} for t in self.row_topologies]
        return self._observer(self._stepper, self._log_e, self._log_e, self._prev_action)

    def reset(self) -> np.ndarray:
        """Start N new episodes on one object -> (N, obs_dim) observations."""
        return self._reset_batch()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self.n_action, "actions", rows=self.num_envs)

    def step_wait(self):
        """One step of every row -> (N, obs_dim) obs, (N,) rewards, (N,) dones, N infos."""
        if self._stepper is None or self._actions is None:
            raise RuntimeError("call reset() and step_async() before step_wait()")
        action, self._actions = self._actions, None
        stepper = self._stepper
        apply_action(stepper, action[:, : n_action(self.press)], self.iterations_per_step, self._press_mask)
        if self.residual is not None:
            self.residual.apply_step(stepper, action)
        self._steps += 1
        log_e = _log_energies(stepper)
        rewards = self.shaping * (self._log_e[:, -1] - log_e[:, -1])
        obs = self._observer(stepper, log_e, self._log_e, action)
        self._log_e, self._prev_action = log_e, action
        infos: list[dict[str, Any]] = [{"shaping": float(r)} for r in rewards]
        done = stepper.done or self._steps >= self.max_steps
        if not done:
            return obs, rewards.astype(np.float32), np.zeros(self.num_envs, dtype=bool), infos
        result = stepper.result()
        grasps = result.grasps
        if self.residual is not None:
            shake = self.inner.shake_test(self.inner.current_object)
            grasps = [self.residual.with_squeeze(g, a[self.residual.squeeze_slice], shake) for g, a in zip(grasps, action)]
        scored = self.inner.score_grasps(grasps, self.row_topologies)
        for row, info in enumerate(infos):
            rewards[row] += float(scored[row]["reward"])
            info.update(scored[row])
            info["final_energy"] = {t: float(v[row]) for t, v in result.final.items()}
            info["terminal_observation"] = obs[row]
            info["TimeLimit.truncated"] = False
        self.final_grasps = grasps
        return self._reset_batch(), rewards.astype(np.float32), np.ones(self.num_envs, dtype=bool), infos

    # ------------------------------------------------------------------ VecEnv plumbing

    def close(self) -> None:
        self.inner.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._indices(indices))
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"the rows of {type(self).__name__} share one state; set_attr({attr_name!r}) is not supported")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"the rows of {type(self).__name__} share one state; env_method({method_name!r}) is not supported")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))
