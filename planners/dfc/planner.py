"""The ``dfc`` planner: DexGraspNet / DFC-style differentiable force closure.

Taxonomy-unaware (``conditioned = False``): the requested topology in the observation is
ignored. For one observation the planner

1. builds the point-cloud signed distance of the observed points and normals
   (:class:`~cotograsp_gym.planners.common.hand_geometry.PointCloudSDF`),
2. draws ``batch_size`` initial grasps around the observed convex hull
   (:mod:`cotograsp_gym.planners.dfc.initialization`),
3. minimises the DexGraspNet energy (:mod:`cotograsp_gym.planners.dfc.energy`) by annealed
   Metropolis-adjusted gradient steps with contact resampling
   (:mod:`cotograsp_gym.planners.dfc.optimizer`), all grasps at once in torch,
4. clips the joints to their limits, re-scores, and returns the ``n`` lowest-energy grasps.

Contact candidates are the points of the hand's ``learning`` handprint (2048 palmar
surface points on the collision geoms, palm included; ``contact_candidates="digits"``
drops the palm zones 1-7, as DexGraspNet's finger-only candidate list). Results are
cached per (observation, n, seed), so ``predict`` after ``plan`` costs nothing.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp, rotation_from_6d
from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import Handprint, load_handprint
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.base import Planner, PlanRequest, deal, unit_seed
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF
from cotograsp_gym.planners.dfc.energy import N_CONTACTS, EnergyTerms, EnergyWeights, GraspEnergy
from cotograsp_gym.planners.dfc.initialization import InitConfig, initial_poses
from cotograsp_gym.planners.dfc.optimizer import AnnealingConfig, OptimizationResult, anneal

# Grasps optimised together per plan() call; the n lowest-energy ones are returned. Ours:
# on default-quick / Shadow (40 grasps) batch 16 gave SR 70 % and 32 gave 75 %, at 1.2 s and
# 1.6 s per plan on one core (README, "Choosing the defaults"). DexGraspNet: 500 per object.
BATCH_SIZE = 32
CACHE_SIZE = 16  # ours: plan() results kept per planner (observation, n, seed)
# plan_unit: rows optimised per requested grasp (the N lowest-energy of 32 N are kept), the
# same selection as plan()'s best 1 of BATCH_SIZE. Measured (Allegro, 4 quick objects x 20
# topologies, paper protocol, 2026-12-16, loaded 2-core box): oversample 2 / 8 / 32 gave SR
# 10.0 / 12.5 / 22.5 % at 0.22 / 0.73 / 2.79 s per grasp: the selection is what makes dfc
# hold, so the unit keeps it; a unit is one optimisation, not a cheaper one (the energy is
# already vectorised over 32 rows).
UNIT_OVERSAMPLE = BATCH_SIZE
# ours: rows per optimisation call of plan_unit (a 21 x 5 unit is 3,360 rows); the energy's
# sphere-point terms grow with rows x points, 256 rows stay well under 1 GB
UNIT_CHUNK_ROWS = 256

CandidateSet = Literal["handprint", "digits"]


def default_device() -> torch.device:
    """The first CUDA device if there is one, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@dataclass
class DFCBatch:
    """A finished optimisation of one observation.

    Attributes:
        pose: (B, 9 + J) final pose vectors [t, r6, q], joints clipped to the limits.
        contacts: (B, K) contact indices into the candidates.
        terms: energy terms of the clipped grasps.
        order: (B,) grasp indices sorted by total energy (best first).
        result: the optimiser's output (pre-clipping state and the energy curve).
    """

    pose: torch.Tensor
    contacts: torch.Tensor
    terms: EnergyTerms
    order: np.ndarray
    result: OptimizationResult

    def grasps(self, n: int | None = None) -> list[Grasp]:
        """The ``n`` best grasps (all, best first, if None)."""
        pose = self.pose.detach().cpu().double().numpy()
        chosen = self.order if n is None else self.order[:n]
        rotations = rotation_from_6d(pose[chosen, 3:9])
        return [Grasp(r, pose[i, :3], pose[i, 9:]) for r, i in zip(rotations, chosen)]


class DFCPlanner(Planner):
    """Differentiable-force-closure grasps (see the module docstring).

    Args:
        hand: hand id or spec.
        batch_size: grasps optimised per call (at least ``n`` are).
        n_iter: optimiser iterations (overrides ``annealing.n_iter``).
        annealing: optimiser settings; default :class:`AnnealingConfig` (for Allegro with
            DexGraspNet's allegro-branch T_0 = 3).
        init: initialisation settings.
        weights: energy weights; default DexGraspNet's for the hand.
        n_contacts: contact points per grasp (K).
        contact_candidates: "handprint" (all learning-handprint points) or "digits"
            (without the palm zones).
        device: torch device; default CUDA if available, else CPU.
        dtype: torch dtype of the optimisation.
        unit_oversample: rows optimised per grasp requested in :meth:`plan_unit`.
    """

    name = "dfc"
    conditioned = False

    def __init__(
        self,
        hand,
        batch_size: int = BATCH_SIZE,
        n_iter: int | None = None,
        annealing: AnnealingConfig | None = None,
        init: InitConfig | None = None,
        weights: EnergyWeights | None = None,
        n_contacts: int = N_CONTACTS,
        contact_candidates: CandidateSet = "handprint",
        device: str | torch.device | None = None,
        dtype: torch.dtype = torch.float32,
        unit_oversample: int = UNIT_OVERSAMPLE,
    ):
        super().__init__(hand)
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        if int(n_contacts) < 1:
            raise ValueError(f"n_contacts must be >= 1, got {n_contacts!r}")
        self.batch_size = int(batch_size)
        annealing = annealing or self.default_annealing(self.hand)
        if n_iter is not None:
            annealing = _replace(annealing, n_iter=int(n_iter))
        self.annealing = annealing
        self.init = init or InitConfig()
        self.weights = weights or EnergyWeights.for_hand(self.hand)
        self.n_contacts = int(n_contacts)
        self.device = torch.device(device) if device is not None else default_device()
        self.dtype = dtype
        self.candidates = self._candidates(contact_candidates)
        self.kinematics = HandKinematics(self.hand, dtype=dtype, device=self.device)
        self.spheres = HandSpheres(self.kinematics)
        self._cache: OrderedDict[tuple, list[Grasp]] = OrderedDict()
        if int(unit_oversample) < 1:
            raise ValueError(f"unit_oversample must be >= 1, got {unit_oversample!r}")
        self.unit_oversample = int(unit_oversample)

    @staticmethod
    def default_annealing(hand: HandSpec) -> AnnealingConfig:
        """DexGraspNet's optimiser settings for the hand: its starting temperature from the
        hand folder (``planning.toml``; switch probability 0.1, our default for both hands)."""
        return AnnealingConfig(starting_temperature=hand.planning.dfc_starting_temperature)

    def _candidates(self, kind: CandidateSet) -> Handprint:
        handprint = load_handprint(self.hand, kind="learning")
        if kind == "handprint":
            return handprint
        if kind == "digits":
            return handprint.subset(np.flatnonzero(~np.isin(handprint.zone, sorted(self.hand.planning.palm_zones))))
        raise ValueError(f"contact_candidates must be 'handprint' or 'digits', got {kind!r}")

    # ---------------------------------------------------------------- optimisation

    def energy(self, obs: Mapping[str, Any]) -> GraspEnergy:
        """The energy of grasps of the observed object."""
        sdf = PointCloudSDF(obs["points"], obs["normals"], dtype=self.dtype, device=self.device)
        return GraspEnergy(self.kinematics, self.candidates, sdf, self.weights, self.spheres)

    def optimize(
        self, obs: Mapping[str, Any], batch_size: int | None = None, seed: int | None = None
    ) -> DFCBatch:
        """Optimise a batch of grasps for one observation (deterministic for a seed)."""
        batch = int(batch_size or self.batch_size)
        rng = np.random.default_rng(seed)
        generator = torch.Generator(device=self.device)
        generator.manual_seed(int(rng.integers(2**62)))
        energy = self.energy(obs)
        points = np.asarray(obs["points"], dtype=np.float64)
        pose = torch.as_tensor(
            initial_poses(points, self.hand, batch, rng, self.init),
            dtype=self.dtype,
            device=self.device,
        )
        contacts = torch.as_tensor(
            rng.integers(energy.n_candidates, size=(batch, self.n_contacts)),
            dtype=torch.long,
            device=self.device,
        )
        result = anneal(energy, pose, contacts, energy.n_candidates, self.annealing, generator)
        final = result.pose.clone()
        final[:, 9:] = torch.minimum(torch.maximum(final[:, 9:], energy.lower), energy.upper)
        with torch.no_grad():
            terms = energy(final, result.contacts)
        total = terms.total.detach().cpu().double().numpy()
        order = np.argsort(np.where(np.isfinite(total), total, np.inf), kind="stable")
        return DFCBatch(final, result.contacts, terms, order, result)

    # ---------------------------------------------------------------- protocol

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        if int(n) < 1:
            return []
        key = None
        if seed is not None:
            digest = hashlib.sha1()
            for name in ("points", "normals"):
                digest.update(np.ascontiguousarray(obs[name], dtype=np.float32).tobytes())
            key = (digest.hexdigest(), int(n), int(seed))
            if key in self._cache:
                self._cache.move_to_end(key)
                return list(self._cache[key])
        batch = self.optimize(obs, max(self.batch_size, int(n)), seed)
        grasps = batch.grasps(int(n))
        if key is not None:
            self._cache[key] = grasps
            while len(self._cache) > CACHE_SIZE:
                self._cache.popitem(last=False)
        return list(grasps)


    def plan_unit(self, requests: Sequence[PlanRequest]) -> list[list[Grasp]]:
        """All requests of a unit (one object) as batched optimisations.

        ``UNIT_OVERSAMPLE x (grasps requested)`` rows are optimised on the first request's
        observation (every request of a unit observes the same object surface), in chunks of
        ``UNIT_CHUNK_ROWS``; the lowest-energy ones of all chunks are kept and dealt to the requests in an order drawn from the
        unit's seed (so that rank does not follow attempt index). Unconditioned: the
        requested topologies are ignored.
        """
        requests = list(requests)
        wanted = [max(0, int(r.n)) for r in requests]
        if sum(wanted) == 0:
            return [[] for _ in requests]
        seed = unit_seed(requests)
        rows = max(sum(wanted), self.unit_oversample * sum(wanted))
        pooled: list[tuple[float, int, Grasp]] = []  # (energy, row, grasp)
        for start in range(0, rows, UNIT_CHUNK_ROWS):  # bounded memory: chunks of rows
            size = min(UNIT_CHUNK_ROWS, rows - start)
            batch = self.optimize(requests[0].obs, size, int(np.random.SeedSequence([seed, start]).generate_state(1)[0]))
            total = batch.terms.total.detach().cpu().double().numpy()
            for rank, grasp in zip(batch.order, batch.grasps()):
                energy = float(total[rank]) if np.isfinite(total[rank]) else float("inf")
                pooled.append((energy, start + int(rank), grasp))
        pooled.sort(key=lambda item: (item[0], item[1]))
        return deal([g for _, _, g in pooled[: sum(wanted)]], wanted, seed)


def _replace(config: AnnealingConfig, **changes) -> AnnealingConfig:
    from dataclasses import replace

    return replace(config, **changes)
