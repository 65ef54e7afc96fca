"""``CoToGraspRefine-v0``: one grasp's joint optimisation as an episode, one step = a few
optimiser iterations whose step parameters the agent chooses.

## Description
At reset the inner ``CoToGrasp-v1`` env draws an object and a requested topology; a
proposal source (:mod:`cotograsp_gym.planners.rl.proposals`; default: topology-conditioned pose sampling
with the template's zones projected onto the object) fixes the palm pose and the palm-frame
contact targets, and the joints start at the hand's ``opt_start`` pose. Each step runs
``iterations_per_step`` iterations of the joint optimiser of
:mod:`cotograsp_gym.planners.pipeline.optimiser` (the same energies, Adam and late switch of E_spen/E_rep,
through :class:`cotograsp_gym.planners.rl.stepper.SteppedOptimiser`) with the agent's term weights and
step size. After the optimiser's whole budget (75 iterations: 15 steps at 5 per step) the
clamped grasp is shake-tested and classified by the inner env.

## Action Space
``Box(-1, 1, (7,), float32)``: ``a[0:5]`` scale the default weights of E_dist, E_pen,
E_spen, E_joints, E_rep by ``4 ** a`` (x0.25 .. x4); ``a[5]`` scales the step size by
``2 ** a`` (x0.5 .. x2); ``a[6]`` ("press", only with ``press=True``, the default) shifts
the closing joints that move a target zone by ``a * 0.01`` rad along their closing direction
after the step's iterations (a joint-space delta; at most 0.15 rad over an episode).
``a = 0`` is exactly the plain optimiser. Why this and not free joint deltas: seven
numbers, hand-independent (the same policy shape for Shadow and Allegro), a residual on a
solver that already works (the zero action is the baseline, so the policy can only be
judged by what it adds), and the optimiser's gradients still do the geometry, which a small
CPU budget could not learn from scratch in 22-D joint space. The press dimension exists
because the weights cannot set how hard the contact fingers are planned into the object,
which the position-controlled hold depends on: a constant +0.05 rad on those joints after
the plain optimiser held 34 vs 31 of 63 Shadow and 31 vs 26 of 60 Allegro grasps (CoToGrasp
starts, 3 training objects), +0.1 rad 20 and 9. ``press=False`` gives the 6-D action of
the first policies (``checkpoints/shadow``, ``checkpoints/shadow_cotograsp_starts``).
``residual=True`` extends the 7-D action with a palm-pose residual, per-digit
closing offsets and a per-digit squeeze (:mod:`cotograsp_gym.planners.rl.residual`: 7 + 6 + 2 D, D the
hand's digits; Shadow 23-D); the squeeze part of the last step's action sets the grasp's
``squeeze_joints_rad``. Actions with NaN / inf or entries outside [-1, 1] (beyond 1e-6) are
refused with a ``ValueError`` naming the value and the valid range.

## Observation Space
``Box(-10, 10, (D,), float32)``, D = J + 2*5 + 2 + 2 + A + Z + 5 + L + 6 with A the
action size (Shadow, A = 7: 22 + 10 + 2 + 2 + 7 + 22 + 5 + 21 + 6 = 97), concatenated:
joints normalised to the limits (-1 lower, +1 upper); log10 of each energy term and its
change over the last step; log10 of the default-weighted total and its change; progress
(iteration / budget) and the late-terms flag; the previous action; per hand zone, the current
distance of its targets to the zone's handprint points (cm / 5, clipped at 2; 0 for zones
without targets); the targets summarised (palm-frame centroid / 0.1 m, spread / 0.1 m,
share of targets within 1 cm); the requested topology one-hot; the object's centroid in the
palm frame and its half-extent (/ 0.1 m).

## Rewards
Shaping at every step: ``shaping * (log10 E_prev - log10 E_new)`` with E the total energy at
the *default* weights, all terms on (a potential difference, so it telescopes to
``shaping * log10(E_0 / E_T)`` and cannot be gamed by lowering weights). At the last step
the inner env's reward of the final grasp is added: success + Tversky score vs the requested
topology (if successful) + match - penetration share (:class:`RewardWeights`, the
``reward_weights`` kwarg).

If the proposal source raises ``RuntimeError`` (the CoToGrasp sampler found no pose),
the episode starts from :class:`cotograsp_gym.planners.rl.proposals.TemplateProposals` instead and the
reset ``info`` says ``proposal_fallback=True``.

## Episode End
Terminated after the optimiser's budget (``ceil(iterations / iterations_per_step)``
steps); never truncated. ``info`` of the last step holds the inner env's info and
``final_energy``.

## Arguments
``hand``, ``objects``, ``topologies``, ``protocol``, ``reward_weights``, ``n_points``: as in
``CoToGrasp-v1``. ``iterations_per_step``, ``shaping``, ``proposals`` (a name of
:data:`cotograsp_gym.planners.rl.proposals.PROPOSAL_SOURCES`, "template" or "cotograsp", or a
proposal-source object), ``proposal_pool`` (K: reuse K starts per (object, topology),
:class:`cotograsp_gym.planners.rl.proposals.PooledProposals`), ``press`` (the 7th action dimension; False: 6-D), ``torch_threads`` (torch threads set at construction; 1 for
vectorised envs, None leaves it). No rendering (``render_mode`` must be None).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import EzPickle

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.planners.pipeline.optimiser import TERMS, JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.rl.proposals import PROPOSAL_SOURCES, PooledProposals, Proposal, TemplateProposals
from cotograsp_gym.planners.rl.residual import N_ACTION, N_ACTION_PRESS, ResidualAction, check_actions
from cotograsp_gym.planners.rl.stepper import SteppedOptimiser, joints_moving_zones, press_mask

ITERATIONS_PER_STEP = 5  # ours: 15 decisions per 75-iteration optimisation
SHAPING = 0.1  # ours: the whole energy shaping is ~0.1-0.3, below one success (1.0)
WEIGHT_RANGE_LOG2 = 2.0  # ours: weights x 4**a
LR_RANGE_LOG2 = 1.0  # ours: step size x 2**a
ENERGY_EPS = 1e-6  # floor of log10 energies
OBS_BOUND = 10.0
LENGTH_SCALE_M = 0.1
# ours: a constant +0.05 rad (a = 1/3 for 15 steps) held the most grasps of {0, 0.05, 0.1, 0.2} rad
# (module docstring); +-0.01 rad per step reaches +-0.15 rad
PRESS_STEP_RAD = 0.01


def n_action(press: bool) -> int:
    return N_ACTION_PRESS if press else N_ACTION


def action_to_scales(action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, 6 or 7) actions in [-1, 1] -> (rows, 5) weight multipliers, (rows,) step-size multipliers."""
    a = np.clip(np.atleast_2d(np.asarray(action, dtype=np.float64)), -1.0, 1.0)
    return 2.0 ** (WEIGHT_RANGE_LOG2 * a[:, : len(TERMS)]), 2.0 ** (LR_RANGE_LOG2 * a[:, len(TERMS)])


def action_to_press_rad(action: np.ndarray) -> np.ndarray:
    """(rows, 6 or 7) actions -> (rows,) joint shift along the closing direction (0 for 6-D actions)."""
    a = np.clip(np.atleast_2d(np.asarray(action, dtype=np.float64)), -1.0, 1.0)
    return a[:, N_ACTION] * PRESS_STEP_RAD if a.shape[1] > N_ACTION else np.zeros(len(a))


def apply_action(stepper: SteppedOptimiser, action: np.ndarray, iterations: int, mask: np.ndarray | None) -> None:
    """One refinement step: ``iterations`` optimiser iterations at the action's weights and
    step size, then the press shift on ``mask`` (rows, J); ``mask`` None (6-D actions): no shift."""
    stepper.run(iterations, *action_to_scales(action))
    if mask is not None:
        stepper.press(action_to_press_rad(action), mask)


def _log_energies(stepper: SteppedOptimiser) -> np.ndarray:
    """(rows, 6): log10 of each term and of the default-weighted total (all terms on)."""
    e = stepper.energies()
    terms = torch.stack([e[t] for t in TERMS], dim=1)
    total = stepper.total(e, late=True)[:, None]
    return np.log10(torch.cat([terms, total], dim=1).double().numpy() + ENERGY_EPS)


def zone_residuals(stepper: SteppedOptimiser, n_zones: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, Z) per zone: mean distance (m) of its targets to the zone's nearest handprint
    point (0 where no target); (rows, K) per target distance (inf for padding)."""
    base, bt = stepper.base, stepper.batch
    with torch.no_grad():
        points, _ = base._pose(stepper.joints(clamp=False))
        members = base.zone_members[bt.labels]
        b, k, p = members.shape
        cand = torch.gather(points, 1, members.clamp_min(0).reshape(b, k * p, 1).expand(-1, -1, 3)).reshape(b, k, p, 3)
        d2 = (cand - bt.targets[:, :, None]).pow(2).sum(-1).masked_fill(members < 0, float("inf")).min(dim=-1).values
        valid = torch.isfinite(d2) & (bt.labels > 0)
        dist = torch.where(valid, d2.clamp_min(0).sqrt(), torch.full_like(d2, float("inf")))
    dist_np, labels = dist.double().numpy(), bt.labels.numpy()
    out = np.zeros((b, n_zones))
    for row in range(b):
        for z in np.unique(labels[row][np.isfinite(dist_np[row])]):
            if z > 0:
                out[row, z - 1] = dist_np[row][(labels[row] == z) & np.isfinite(dist_np[row])].mean()
    return out, dist_np


class Observer:
    """Builds the refinement observation of every row of a :class:`SteppedOptimiser`."""

    def __init__(self, hand, topology_one_hot: np.ndarray, extent: np.ndarray, object_points: np.ndarray,
                 n_action: int = N_ACTION_PRESS):
        self.hand = hand
        self.n_action = int(n_action)
        self.one_hot = np.asarray(topology_one_hot, dtype=np.float64)  # (L,) for every row, or (rows, L)
        self.extent = np.asarray(extent, dtype=np.float64)
        self.centre = np.asarray(object_points, dtype=np.float64).mean(axis=0)

    @staticmethod
    def size(hand, n_action: int = N_ACTION_PRESS) -> int:
        return hand.n_joints + 2 * len(TERMS) + 2 + 2 + n_action + hand.n_zones + 5 + len(hand.library) + 6

    def __call__(self, stepper: SteppedOptimiser, log_e: np.ndarray, prev_log_e: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        rows = stepper.n_rows
        q = stepper.joints(clamp=False).double().numpy()
        lo, hi = self.hand.joint_lower_rad, self.hand.joint_upper_rad
        q_norm = 2.0 * (q - lo) / np.maximum(hi - lo, 1e-6) - 1.0
        zones, dist = zone_residuals(stepper, self.hand.n_zones)
        targets = stepper.batch.targets.double().numpy()
        labels = stepper.batch.labels.numpy()
        summary = np.zeros((rows, 5))
        centre_palm = np.zeros((rows, 3))
        rotations = np.repeat(stepper.rotations, stepper.n_clones, axis=0)
        translations = np.repeat(stepper.translations, stepper.n_clones, axis=0)
        for row in range(rows):
            valid = labels[row] > 0
            t = targets[row][valid]
            summary[row, :3] = t.mean(axis=0) / LENGTH_SCALE_M
            summary[row, 3] = np.linalg.norm(t - t.mean(axis=0), axis=1).mean() / LENGTH_SCALE_M
            d = dist[row][valid]
            summary[row, 4] = float(np.mean(np.isfinite(d) & (d < 0.01)))
            centre_palm[row] = rotations[row].T @ (self.centre - translations[row]) / LENGTH_SCALE_M
        progress = np.full((rows, 1), stepper.iteration / stepper.iterations)
        late = np.full((rows, 1), float(stepper.iteration >= stepper.late_from))
        obs = np.concatenate([
            q_norm, log_e[:, :-1] / 3.0, (log_e[:, :-1] - prev_log_e[:, :-1]), log_e[:, -1:] / 3.0,
            log_e[:, -1:] - prev_log_e[:, -1:], progress, late, np.asarray(prev_action).reshape(rows, self.n_action),
            np.minimum(zones * 100.0 / 5.0, 2.0), summary, np.broadcast_to(self.one_hot, (rows, self.one_hot.shape[-1])), centre_palm,
            np.tile(self.extent / LENGTH_SCALE_M, (rows, 1)),
        ], axis=1)
        return np.clip(np.nan_to_num(obs, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND), -OBS_BOUND, OBS_BOUND).astype(np.float32)


def setup_refinement(env, hand, objects, topologies, protocol, reward_weights, n_points, iterations_per_step,
                     shaping, proposals, press, residual, torch_threads, proposal_pool=None) -> None:
    """Set what the single (:class:`CoToGraspRefineEnv`) and the batched
    (:class:`cotograsp_gym.planners.rl.vec_env.BatchedRefineVecEnv`) refinement envs share on ``env``: the inner
    env, hand, optimiser, proposal source, step budget and action layout (arguments as the
    single env's)."""
    if torch_threads:
        torch.set_num_threads(int(torch_threads))
    env.inner = CoToGraspEnv(hand=hand, objects=objects, protocol=protocol, topologies=topologies,
                             reward_weights=reward_weights, n_points=n_points)
    env.hand = env.inner.hand
    env.optimiser = JointOptimiser(env.hand, OptimiserConfig(clones=1))
    if isinstance(proposals, str):
        if proposals not in PROPOSAL_SOURCES:
            raise ValueError(f"unknown proposals {proposals!r}; valid: {', '.join(PROPOSAL_SOURCES)}")
        proposals = PROPOSAL_SOURCES[proposals](env.hand)
    if proposal_pool:  # reuse starts: proposal_pool per (object, topology), filled on first use
        proposals = PooledProposals(proposals, int(proposal_pool))
    env.proposals = proposals
    env._fallback = None  # TemplateProposals, made when a proposal source first finds no pose
    if int(iterations_per_step) < 1:
        raise ValueError(f"iterations_per_step must be >= 1, got {iterations_per_step!r}")
    env.iterations_per_step = int(iterations_per_step)
    env.shaping = float(shaping)
    env.max_steps = math.ceil(env.optimiser.config.iterations / env.iterations_per_step)
    env.press = bool(press)
    if residual and not env.press:
        raise ValueError("residual=True extends the 7-D press action; it needs press=True")
    env.residual = ResidualAction(env.hand) if residual else None
    env.n_action = env.residual.n_action if env.residual else n_action(env.press)
    env._drives = joints_moving_zones(env.optimiser) if env.press else None  # once: the kinematic tree


class CoToGraspRefineEnv(gym.Env, EzPickle):
    """See the module docstring."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, hand: str = "shadow", objects: str | Sequence[str] = "primitives",
                 topologies: Sequence[str] | None = None, protocol: str = "paper",
                 reward_weights: dict | None = None, n_points: int = 2048,
                 iterations_per_step: int = ITERATIONS_PER_STEP, shaping: float = SHAPING,
                 proposals: Any = "template", torch_threads: int | None = 1, render_mode: str | None = None,
                 press: bool = True, residual: bool = False, proposal_pool: int | None = None):
        EzPickle.__init__(self, hand, objects, topologies, protocol, reward_weights, n_points,
                          iterations_per_step, shaping, proposals, torch_threads, render_mode, press, residual, proposal_pool)
        if render_mode is not None:  # SB3's make_vec_env asks for rgb_array; there is nothing to draw
            raise TypeError(f"CoToGraspRefine-v0 does not render (render_mode={render_mode!r})")
        setup_refinement(self, hand, objects, topologies, protocol, reward_weights, n_points, iterations_per_step,
                         shaping, proposals, press, residual, torch_threads, proposal_pool)
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_action,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (Observer.size(self.hand, self.n_action),), np.float32)
        self._stepper: SteppedOptimiser | None = None
        self._done = True
        self.proposal: Proposal | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        inner_seed = int(self.np_random.integers(2**31))
        obs, info = self.inner.reset(seed=inner_seed, options=options)
        obs["object"] = self.inner.current_object.id  # for sources that key on the object (PooledProposals)
        rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        try:
            self.proposal = self.proposals.propose(obs, self.inner.requested_topology, rng)
            info["proposal_fallback"] = False
        except RuntimeError:  # e.g. the CoToGrasp sampler found no pose: start from the template instead
            if self._fallback is None:
                self._fallback = TemplateProposals(self.hand)
            self.proposal = self._fallback.propose(obs, self.inner.requested_topology, rng)
            info["proposal_fallback"] = True
        p = self.proposal
        self._stepper = SteppedOptimiser(self.optimiser, p.rotation[None], p.translation[None], obs["points"],
                                         obs["normals"], [(p.target_points, p.target_zones)], clones=1)
        self._observer = Observer(self.hand, obs["topology_one_hot"], obs["extent"], obs["points"], self.n_action)
        self._press_mask = press_mask(self.optimiser, [p.target_zones], self._drives) if self.press else None
        self._log_e = _log_energies(self._stepper)
        self._prev_action = np.zeros((1, self.n_action))
        self._steps = 0
        self._done = False
        return self._observer(self._stepper, self._log_e, self._log_e, self._prev_action)[0], info

    def step(self, action):
        if self._done or self._stepper is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action = check_actions(action, self.n_action, single=True)  # (n_action,) only: not (n_action, 1)
        apply_action(self._stepper, action[:, : n_action(self.press)], self.iterations_per_step, self._press_mask)
        if self.residual is not None:
            self.residual.apply_step(self._stepper, action)
        self._steps += 1
        log_e = _log_energies(self._stepper)
        reward = self.shaping * float(self._log_e[0, -1] - log_e[0, -1])
        obs = self._observer(self._stepper, log_e, self._log_e, action)[0]
        self._log_e, self._prev_action = log_e, action
        info: dict[str, Any] = {"shaping": reward}
        terminated = self._stepper.done or self._steps >= self.max_steps
        if terminated:
            result = self._stepper.result()
            grasp = result.grasps[0]
            if self.residual is not None:  # the last step's squeeze channel
                grasp = self.residual.with_squeeze(grasp, action[0, self.residual.squeeze_slice],
                                                   self.inner.shake_test(self.inner.current_object))
            scored = self.inner.score_grasps([grasp])[0]
            reward += float(scored["reward"])
            info.update(scored)
            info["final_energy"] = {t: float(v[0]) for t, v in result.final.items()}
            self.final_grasp = grasp
            self._done = True
        return obs, float(reward), bool(terminated), False, info

    def close(self):
        self.inner.close()
