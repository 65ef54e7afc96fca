"""RL fine-tuning of the energy-based joint optimiser's step (issue 9).

- :mod:`planners.rl.stepper`: the optimiser of :mod:`planners.pipeline.optimiser`, one
  iteration at a time, with per-iteration term weights and step size.
- :mod:`planners.rl.proposals`: where a grasp-in-progress starts (palm pose + contact
  targets); a small protocol so that the CoToGrasp planner can be plugged in.
- :mod:`planners.rl.refine_env`: ``CoToGraspRefine-v0``.
- :mod:`planners.rl.train`, :mod:`planners.rl.evaluate`: SB3 training and the comparison
  with the plain optimiser; :mod:`planners.rl.planner`: the ``cotograsp-rl`` planner.
"""
