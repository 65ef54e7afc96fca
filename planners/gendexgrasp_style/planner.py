"""The ``gendexgrasp-style`` planner: GenDexGrasp (Li et al., ICRA 2023, arXiv 2210.00722).

Unconditioned (``conditioned = False``): the requested topology is ignored. For one unit
(one object; every request observes its surface) the planner

1. takes ``n_points`` of the observed points (a seeded choice, as in training) with their
   normals: the points the contact maps live on;
2. samples ``maps_per_unit`` contact maps from the hand-agnostic CVAE's prior
   (z ~ N(0, I)) and sharpens them with GenDexGrasp's "sharp_lift" (:func:`sharp_lift`);
3. draws ``particles_per_grasp`` x (grasps requested) initial poses around the observed
   convex hull (DexGraspNet's initialisation, :mod:`cotograsp_gym.planners.dfc.initialization`),
   particle i fitting map i mod ``maps_per_unit``;
4. fits them all by Adam (:mod:`.fitting`) in chunks of ``chunk_rows`` particles;
5. keeps the lowest-energy particles (joints clamped) and deals them to the requests
   (:func:`~cotograsp_gym.planners.base.deal`).

Deterministic for the requests' seeds (one seed for the unit, :func:`~cotograsp_gym.planners.base.unit_seed`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp, rotation_from_6d
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.base import Planner, PlanRequest, UnitPlan, deal, unit_seed
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF
from cotograsp_gym.planners.dfc.initialization import InitConfig, initial_poses
from cotograsp_gym.planners.gendexgrasp_style.checkpoint import checkpoint_path, load_checkpoint
from cotograsp_gym.planners.gendexgrasp_style.fitting import FitConfig, MapFitEnergy, fit_to_maps
from cotograsp_gym.planners.gendexgrasp_style.hand_surface import HAND_POINTS, hand_surface

# ours: particles fitted per grasp requested (the best third kept). Default-quick, 1 attempt,
# shipped checkpoint: 4 gave SR 67.3 % Shadow / 28.7 % Allegro, 3 gave 69.0 / 32.5 % (equal
# within the +-3.6 % of 168 grasps) at 3/4 of the time (README, "Measured"). GenDexGrasp fits
# 32 particles per map (run_grasp_gen.py --num_particles) and samples 16 maps per unseen
# object (inf_cvae.py --num_per_unseen_object).
PARTICLES_PER_GRASP = 3
MAPS_PER_UNIT = 16  # GenDexGrasp inf_cvae.py --num_per_unseen_object default
PLAN_PARTICLES = 32  # plan(): at least GenDexGrasp's 32 particles for one observation
CHUNK_ROWS = 64  # ours: particles per optimisation call (memory: 64 x 512 x 512 floats per step)
LIFT_ABOVE = 0.4  # GenDexGrasp inf_cvae.py pre_process_sharp_clamp: values above 0.4 are lifted
LIFT_GAP = 0.5  # GenDexGrasp inf_cvae.py: gap_th = 0.5, lift = 1 - min(max value, 0.5)


def sharp_lift(maps: torch.Tensor) -> torch.Tensor:
    """GenDexGrasp's "sharp_lift" of predicted maps (B, N): values above 0.4 are raised by
    1 - min(max of the map, 0.5), then clamped to 1 (so the contact region reaches ~1)."""
    top = maps.max(dim=1, keepdim=True).values.clamp_max(LIFT_GAP)
    return torch.where(maps > LIFT_ABOVE, maps + (1.0 - top), maps).clamp_max(1.0)


class GenDexGraspStylePlanner(Planner):
    """GenDexGrasp-style planner (see the module docstring).

    Args:
        hand: hand id or spec.
        checkpoint: checkpoint path without suffix (default the shipped ``contact_cvae``).
        particles_per_grasp: particles fitted per grasp requested in :meth:`plan_unit`.
        maps_per_unit: prior maps sampled per unit.
        fit: the fitting's settings.
        init: the initial poses' settings.
        threads: torch threads (None leaves the process setting).
    """

    name = "gendexgrasp-style"
    conditioned = False

    def __init__(self, hand, checkpoint: str | Path | None = None, particles_per_grasp: int = PARTICLES_PER_GRASP,
                 maps_per_unit: int = MAPS_PER_UNIT, fit: FitConfig | None = None, init: InitConfig | None = None,
                 threads: int | None = None):
        super().__init__(hand)
        if threads:
            torch.set_num_threads(int(threads))
        for label, value in (("particles_per_grasp", particles_per_grasp), ("maps_per_unit", maps_per_unit)):
            if int(value) < 1:
                raise ValueError(f"{label} must be >= 1, got {value!r}")
        self.model, self.metadata = load_checkpoint(checkpoint)
        self.particles_per_grasp = int(particles_per_grasp)
        self.maps_per_unit = int(maps_per_unit)
        self.fit = fit or FitConfig()
        self.init = init or InitConfig()
        self.kinematics = HandKinematics(self.hand, dtype=torch.float32)
        self.spheres = HandSpheres(self.kinematics)
        self.surface = hand_surface(self.hand, HAND_POINTS)

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        """True for a known hand when the shipped checkpoint's files exist (the model is
        hand-agnostic: one checkpoint serves every hand)."""
        try:
            load_hand(hand_id)
        except Exception:  # noqa: BLE001 - an unknown hand is simply not supported
            return False
        path = checkpoint_path()
        return path.with_suffix(".pt").is_file() and path.with_suffix(".json").is_file()

    # ------------------------------------------------------------------ pieces

    @staticmethod
    def _observed(obs: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
            raise ValueError(f"obs points / normals must be (P, 3) of one shape, got {points.shape} / {normals.shape}")
        for name, array in (("points", points), ("normals", normals)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f"obs[{name!r}] holds NaN or infinite values")
        return points, normals

    def predict_maps(self, points: torch.Tensor, normals: torch.Tensor, count: int,
                     generator: torch.Generator) -> torch.Tensor:
        """``count`` sharpened prior maps (count, N) on (N, 3) points and normals."""
        with torch.no_grad():
            maps = self.model.sample(points.expand(count, -1, -1), normals.expand(count, -1, -1), generator)
        return sharp_lift(maps)

    def optimise(self, obs: Mapping[str, Any], n_particles: int, seed: int) -> tuple[list[Grasp], np.ndarray, dict]:
        """Fit ``n_particles`` to maps of one observation: (grasps best first, their energies, times)."""
        started = time.perf_counter()
        points, normals = self._observed(obs)
        rng = np.random.default_rng([int(seed), 11])
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        n = min(self.model.config.n_points, len(points))
        chosen = rng.choice(len(points), size=n, replace=False)
        map_points = torch.as_tensor(points[chosen], dtype=torch.float32)
        map_normals = torch.as_tensor(normals[chosen], dtype=torch.float32)
        map_normals = map_normals / map_normals.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        maps = self.predict_maps(map_points, map_normals, self.maps_per_unit, generator)
        sdf = GridPointCloudSDF(PointCloudSDF(points, normals))
        energy = MapFitEnergy(self.kinematics, self.surface, map_points, map_normals, sdf, self.fit, self.spheres)
        initial = torch.as_tensor(initial_poses(points, self.hand, n_particles, rng, self.init), dtype=torch.float32)
        network_s = time.perf_counter() - started
        poses, totals = [], []
        for start in range(0, n_particles, CHUNK_ROWS):
            rows = torch.arange(start, min(n_particles, start + CHUNK_ROWS))
            final, terms = fit_to_maps(energy, initial[rows], maps[rows % self.maps_per_unit])
            poses.append(final)
            totals.append(terms.total)
        pose = torch.cat(poses).double().numpy()
        total = torch.cat(totals).double().numpy()
        total = np.where(np.isfinite(total), total, np.inf)
        order = np.argsort(total, kind="stable")
        rotations = rotation_from_6d(pose[order, 3:9])
        grasps = [Grasp(r, pose[i, :3], pose[i, 9:]) for r, i in zip(rotations, order)]
        times = {"network_s": network_s, "fit_s": time.perf_counter() - started - network_s}
        return grasps, total[order], times

    # ------------------------------------------------------------------ protocol

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        """The ``n`` lowest-energy of max(PLAN_PARTICLES, particles_per_grasp x n) particles."""
        if int(n) < 1:
            return []
        seed = int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else int(seed)
        grasps, _, _ = self.optimise(obs, max(PLAN_PARTICLES, self.particles_per_grasp * int(n)), seed)
        return grasps[: int(n)]

    def plan_unit(self, requests: Sequence[PlanRequest]) -> UnitPlan:
        """One fit of ``particles_per_grasp`` x (grasps requested) particles on the first
        request's observation; the best are dealt to the requests (topologies ignored)."""
        requests = list(requests)
        wanted = [max(0, int(r.n)) for r in requests]
        if sum(wanted) == 0:
            return UnitPlan([[] for _ in requests])
        seed = unit_seed(requests)
        grasps, total, times = self.optimise(requests[0].obs, self.particles_per_grasp * sum(wanted), seed)
        kept = grasps[: sum(wanted)]
        per_grasp_ms = {key.removesuffix("_s"): 1000.0 * value / len(kept) for key, value in times.items()}
        per_grasp_ms["total"] = sum(per_grasp_ms.values())
        stats = {"particles": len(grasps), "maps": self.maps_per_unit,
                 "kept_energy_max": float(total[len(kept) - 1]), "kept_energy_min": float(total[0])}
        return UnitPlan(deal(kept, wanted, seed), stats=stats, timing_ms=per_grasp_ms)
