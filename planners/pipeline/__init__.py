"""The contact-map grasp-synthesis pipeline that goag and cotograsp configure.

One module per piece:

- :mod:`.candidates`: the planner loop (``ContactMapPlanner``): pose sampling, palm-frame
  surface, network, label / force-closure checks, fallback, optimisation, stage timing.
- :mod:`.handprint_data`: random valid joint configurations and their labelled handprints,
  with a content hash.
- :mod:`.workspace`: the canonical workspace W (FPS + Morton order, hashed).
- :mod:`.aligned`: aligned distance, label projection onto W, kNN feature projection.
- :mod:`.pose_sampling`: palm (convex hull) and distal (truncated sub-workspace) pose samplers.
- :mod:`.force_closure`: friction-cone wrench-hull force-closure test with epsilon quality.
- :mod:`.optimiser`: the energy-based joint optimiser (E_dist, E_pen, E_spen, E_joints, E_rep).
- :mod:`.nets`: network blocks (static-graph DGCNN, transformer, PMA/SAB, AdaLN CVAE).
- :mod:`.model_family`: a model family's config per hand, checkpoint path, train command.
- :mod:`.checkpoint`: weights-only checkpoints with JSON metadata.
- :mod:`.training`: the training skeleton (data, options, epoch loop, checkpoint metadata).
"""
