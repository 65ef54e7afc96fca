"""The ``goag`` planner: object-agnostic, unconditioned contact-map grasp synthesis.

Per call (``plan(obs, n, seed)``), at most ``max_rounds`` rounds of:

1. **Pose sampling**: ``candidates`` palm poses, half from the palm (convex hull) sampler
   and half from the distal sampler over the sub-workspace of every finger zone; it does
   not know the requested topology (``conditioned = False``).
2. **Network**: the object, moved into each palm frame with its normals flipped (inward, a
   negative mould of the hand), subsampled to the model's N_P points, replaces the handprint;
   z ~ N(0, I) gives a zone label map over W.
3. **Checks**: at least two predicted zones (with no template there is no label-consistency
   check) and force closure of the per-zone barycentres snapped to the object.
4. **Optimisation** of the accepted candidates' joints toward their predicted contacts.

If no candidate passes within ``max_rounds``, the candidates with the most predicted zones
are optimised anyway (the planner always answers). ``last_timing_ms`` holds the per-stage
time split of the last call in ms per returned grasp.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from cotograsp_gym.grasp import Grasp
from planners.base import Planner
from planners.goag.model import checkpoint_path, train_command
from planners.pipeline.checkpoint import load_checkpoint
from planners.pipeline.force_closure import check_label_force_closure
from planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from planners.pipeline.pose_sampling import Poses, PoseSampler

CANDIDATES = 8  # ours: poses per round
NETWORK_CHUNK = 32  # ours: poses per network call (planners.cotograsp.planner.NETWORK_CHUNK)
MAX_ROUNDS = 20  # paper: at most 20 resampling rounds
MIN_ZONES = 2  # ours: fewer than two contacts cannot be force closure


class GOAGPlanner(Planner):
    """GOAG-style planner (see the module docstring).

    Args:
        hand: hand id or spec.
        checkpoint: checkpoint path without suffix (default ``planners/goag/checkpoints/<hand>``).
        candidates: poses per round.
        max_rounds: bound on resampling rounds.
        optimiser: optimiser settings.
    """

    name = "goag"
    conditioned = False

    def __init__(self, hand, checkpoint=None, candidates: int = CANDIDATES, max_rounds: int = MAX_ROUNDS,
                 optimiser: OptimiserConfig | None = None, threads: int | None = None):
        super().__init__(hand)
        if threads:
            torch.set_num_threads(threads)
        path = checkpoint or checkpoint_path(self.hand.id)
        self.model, self.metadata = load_checkpoint(path, train_command(self.hand.id))
        self.workspace = self.model.workspace.numpy().astype(np.float64)
        self.candidates, self.max_rounds = int(candidates), int(max_rounds)
        self.sampler = PoseSampler(self.hand)
        self.optimiser = JointOptimiser(self.hand, optimiser)
        self.last_timing_ms: dict[str, float] = {}
        self.last_stats: dict[str, Any] = {}

    def _sample_poses(self, points, k, rng) -> Poses:
        n_palm = k // 2
        return Poses.concat([self.sampler.palm(points, n_palm, rng), self.sampler.distal(points, self.sampler.finger_zones, k - n_palm, rng)])

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        rng = np.random.default_rng(seed)
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        n_input = self.model.config.n_input_points
        timing = {"pose_sampling": 0.0, "network": 0.0, "checks": 0.0, "optimisation": 0.0}
        accepted: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (R, t, labels)
        fallback: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        rounds = 0
        for rounds in range(1, self.max_rounds + 1):
            t0 = time.perf_counter()
            # n = 1 (one episode): `candidates` poses a round; a unit of n asks for twice
            # what it still lacks, as the cotograsp planner does
            poses = self._sample_poses(points, max(self.candidates, 2 * (n - len(accepted))), rng)
            t1 = time.perf_counter()
            timing["pose_sampling"] += t1 - t0
            if len(poses) == 0:
                continue
            local, local_normals = poses.object_in_palm(points, normals)
            subset = rng.choice(len(points), size=min(n_input, len(points)), replace=False)
            surface = np.concatenate([local[:, subset], -local_normals[:, subset]], axis=-1)
            with torch.inference_mode():
                labels = np.concatenate([
                    self.model.sample(torch.as_tensor(surface[c : c + NETWORK_CHUNK], dtype=torch.float32), generator=generator).numpy()
                    for c in range(0, len(surface), NETWORK_CHUNK)
                ])
            t2 = time.perf_counter()
            timing["network"] += t2 - t1
            for i in range(len(poses)):
                zones = np.unique(labels[i][labels[i] > 0])
                ok = len(zones) >= MIN_ZONES and check_label_force_closure(
                    self.workspace, labels[i], local[i], -local_normals[i], cKDTree(local[i])
                )[0]
                if ok:
                    accepted.append((poses.rotations[i], poses.translations[i], labels[i]))
                else:  # an accepted pose is not a fallback too (n > 1 would get it twice)
                    fallback.append((len(zones), poses.rotations[i], poses.translations[i], labels[i]))
            timing["checks"] += time.perf_counter() - t2
            if len(accepted) >= n:
                break
        chosen = accepted[:n]
        if len(chosen) < n:
            fallback.sort(key=lambda item: -item[0])
            chosen += [item[1:] for item in fallback[: n - len(chosen)]]
        t3 = time.perf_counter()
        grasps: list[Grasp] = []
        if chosen:
            targets = [(self.workspace[lab > 0], lab[lab > 0]) for _, _, lab in chosen]
            result = self.optimiser.optimise(
                np.stack([c[0] for c in chosen]), np.stack([c[1] for c in chosen]), points, normals, targets,
            )
            grasps = result.grasps
            self.last_stats = {"rounds": rounds, "accepted": len(accepted), "final_energy": {k: float(v.mean()) for k, v in result.final.items()}}
        timing["optimisation"] += time.perf_counter() - t3
        per = max(1, len(grasps))
        self.last_timing_ms = {k: 1000.0 * v / per for k, v in timing.items()}
        self.last_timing_ms["total"] = sum(self.last_timing_ms.values())
        return grasps
