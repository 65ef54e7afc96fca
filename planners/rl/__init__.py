"""RL fine-tuning of the energy-based joint optimiser's step (issue 9).

- :mod:`planners.rl.stepper`: the optimiser of :mod:`planners.pipeline.optimiser`, one
  iteration at a time, with per-iteration term weights and step size.
- :mod:`planners.rl.proposals`: where a grasp-in-progress starts (palm pose + contact
  targets); a small protocol so that the CoToGrasp planner can be plugged in.
- :mod:`planners.rl.refine_env`: ``CoToGraspRefine-v0``, registered with Gymnasium when this
  package is imported (an entry-point string: the env module and torch load only on
  ``gymnasium.make``), so ``gymnasium.make("planners.rl:CoToGraspRefine-v0")`` imports it.
- :mod:`planners.rl.train`: SB3 training; :mod:`planners.rl.planner`: the ``cotograsp-rl``
  planner.
- :mod:`planners.rl.cases`: the episode runner of the evaluations,
  :mod:`planners.rl.evaluate` (fine-tuned vs plain optimiser) and :mod:`planners.rl.headroom`
  (constant actions, their oracle, a jitter control).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

REFINE_ENV_ID = "CoToGraspRefine-v0"

if REFINE_ENV_ID not in registry:
    register(id=REFINE_ENV_ID, entry_point="planners.rl.refine_env:CoToGraspRefineEnv")
