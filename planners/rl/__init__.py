"""RL fine-tuning of the energy-based joint optimiser's step.

- :mod:`cotograsp_gym.planners.rl.stepper`: the optimiser of :mod:`cotograsp_gym.planners.pipeline.optimiser`, one
  iteration at a time, with per-iteration term weights and step size.
- :mod:`cotograsp_gym.planners.rl.proposals`: where a grasp-in-progress starts (palm pose + contact
  targets); a small protocol so that the CoToGrasp planner can be plugged in.
- :mod:`cotograsp_gym.planners.rl.refine_env`: ``CoToGraspRefine-v0``, registered with Gymnasium when this
  package is imported (an entry-point string: the env module and torch load only on
  ``gymnasium.make``), so ``gymnasium.make("cotograsp_gym.planners.rl:CoToGraspRefine-v0")`` imports it.
- :mod:`cotograsp_gym.planners.rl.train`: SB3 training; :mod:`cotograsp_gym.planners.rl.planner`: the ``cotograsp-rl-step``
  planner (the optimiser-step policy on template proposals).
- :mod:`cotograsp_gym.planners.rl.final_residual`, :mod:`cotograsp_gym.planners.rl.final_train`,
  :mod:`cotograsp_gym.planners.rl.final_planner`: ``cotograsp-rl``, CoToGrasp followed by a PPO policy that
  corrects each planned grasp once (palm pose, per-digit closing and squeeze).
- :mod:`cotograsp_gym.planners.rl.cases`: the episode runner of the evaluations,
  :mod:`cotograsp_gym.planners.rl.evaluate` (fine-tuned vs plain optimiser) and :mod:`cotograsp_gym.planners.rl.headroom`
  (constant actions, their oracle, a jitter control).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

REFINE_ENV_ID = "CoToGraspRefine-v0"

if REFINE_ENV_ID not in registry:
    register(id=REFINE_ENV_ID, entry_point="cotograsp_gym.planners.rl.refine_env:CoToGraspRefineEnv")
