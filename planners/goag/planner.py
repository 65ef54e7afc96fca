"""The ``goag`` planner: object-agnostic, unconditioned contact-map grasp synthesis.

Per call (``plan(obs, n, seed)``), at most ``max_rounds`` rounds of:

1. **Pose sampling**: ``candidates`` palm poses, half from the palm (convex hull) sampler
   and half from the distal sampler over the sub-workspace of every finger zone; it does
   not know the requested topology (``conditioned = False``).
2. **Network**: the object, moved into each palm frame with its normals flipped (inward, a
   negative mould of the hand), subsampled to the model's N_P points, replaces the handprint;
   z ~ N(0, I) gives a zone label map over W, decoded with the checkpoint's calibrated
   background threshold (:mod:`cotograsp_gym.planners.goag.calibration`, the same rule and grid as
   cotograsp's, so the unconditioned comparison is not a comparison of decoding rules) or
   argmax (the paper).
3. **Checks**: at least two predicted zones (with no template there is no label-consistency
   check) and force closure of the per-zone barycentres snapped to the object.
4. **Optimisation** of the accepted candidates' joints toward their predicted contacts.

If no candidate passes within ``max_rounds``, the candidates with the most predicted zones
are optimised anyway (the planner always answers). The loop is the shared candidate
pipeline (:mod:`cotograsp_gym.planners.pipeline.candidates`) with the label check off and the force-closure
check on; ``plan`` returns a :class:`~cotograsp_gym.planners.base.PlanResult` whose
``timing_ms`` is the call's per-stage time split in ms per returned grasp.
"""

from __future__ import annotations

import numpy as np
import torch

from cotograsp_gym.planners.goag.model import checkpoint_path, train_command
from cotograsp_gym.planners.pipeline.candidates import MAX_ROUNDS, ContactMapPlanner
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.decoding import background_threshold as calibrated_threshold
from cotograsp_gym.planners.pipeline.decoding import decode_labels
from cotograsp_gym.planners.pipeline.optimiser import OptimiserConfig
from cotograsp_gym.planners.pipeline.pose_sampling import Poses

CANDIDATES = 8  # ours: poses per round


class GOAGPlanner(ContactMapPlanner):
    """GOAG-style planner (see the module docstring).

    Args:
        hand: hand id or spec.
        checkpoint: checkpoint path without suffix (default ``planners/goag/checkpoints/<hand>``).
        candidates: poses per round.
        max_rounds: bound on resampling rounds.
        optimiser: optimiser settings.
        threads: torch threads (None leaves the process setting).
        background_threshold: decoding rule of the label maps: "calibrated" (default) = the
            tau stored in the checkpoint by ``python -m cotograsp_gym.planners.goag.calibration`` (argmax
            if none), None = argmax (paper), or a tau in (0, 1).
    """

    name = "goag"
    conditioned = False

    def __init__(self, hand, checkpoint=None, candidates: int = CANDIDATES, max_rounds: int = MAX_ROUNDS,
                 optimiser: OptimiserConfig | None = None, threads: int | None = None,
                 background_threshold: float | str | None = "calibrated"):
        if threads:
            torch.set_num_threads(threads)
        hand = self.resolve_hand(hand)
        model, metadata = load_checkpoint(checkpoint or checkpoint_path(hand.id), train_command(hand.id))
        super().__init__(hand, model, metadata, label_check=False, fc_check=True, candidates=candidates,
                         max_rounds=max_rounds, optimiser=optimiser)
        if background_threshold == "calibrated":
            background_threshold = calibrated_threshold(self.metadata)
        self.background_threshold = None if background_threshold is None else float(background_threshold)

    def sample_poses(self, points, template_zones, k, rng) -> Poses:
        """Half palm poses, half distal poses over every finger zone (no template)."""
        n_palm = k // 2
        return Poses.concat([self.sampler.palm(points, n_palm, rng), self.sampler.distal(points, self.sampler.finger_zones, k - n_palm, rng)])

    @torch.inference_mode()
    def predict_labels(self, surface, topology_index, generator, same_points: bool = False) -> np.ndarray:
        """(K, N_P, 6) -> (K, 1, N_W): one prior sample z ~ N(0, I) per pose, decoded with
        ``background_threshold`` (``same_points``: one DGCNN graph for all K, as in
        ``ContactMapPlanner.predict_labels``)."""
        x = torch.as_tensor(surface, dtype=torch.float32)
        graph = self.model.encoder.graph(x[:1]) if same_points and len(x) else None
        phi = self.model.features(x, graph=graph)
        z = torch.randn(phi.shape[0], self.model.config.latent_dim, generator=generator, dtype=phi.dtype)
        return decode_labels(self.model.decoder(phi, z), self.background_threshold).numpy()[:, None]
