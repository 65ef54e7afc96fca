"""The ``dro-style`` planner: DRO-Grasp (Wei et al., ICRA 2025, arXiv 2410.01702) on this
benchmark's hands. Unconditioned (``conditioned = False``): the requested topology is ignored.

For one observation and a pool of rows (each row one candidate grasp):

1. the **object cloud**: N_O of the observed points (a seeded draw per row);
2. the **robot cloud**: the hand's N_R points at DRO's initial joints (lower-limit share
   ~ U(0.65, 0.85)) under a uniform random palm orientation (DRO ``validate.py`` /
   ``utils/hand_model.py`` ``get_initial_q`` without a target);
3. **D(R, O)** from the network with z ~ N(0, I) (:mod:`.model`);
4. **grasp recovery** (:mod:`.grasp_recovery`): multilateration, per-body Kabsch fits, 64 IK
   steps, joints clamped to their limits;
5. a **cheap score** per row: the IK residual (how well a real hand configuration explains
   the predicted cloud) plus the hand-object penetration of the hand's collision spheres
   against the observed surface; the best-scored rows are kept.

``plan_unit`` pools ``oversample x (grasps requested)`` rows for the whole unit and deals the
best ones to the requests (:func:`~cotograsp_gym.planners.base.deal`), deterministic from the
requests' seeds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.base import Planner, PlanRequest, deal, unit_seed
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF
from cotograsp_gym.planners.dro_style.grasp_recovery import (
    IK_STEPS,
    PENETRATION_MARGIN_M,
    PENETRATION_WEIGHT,
    SURFACE_BAND_M,
    SURFACE_WEIGHT,
    fit_grasps,
    multilaterate,
    rigidify,
)
from cotograsp_gym.planners.dro_style.model import checkpoint_path, load_checkpoint, train_command
from cotograsp_gym.planners.dro_style.robot_cloud import RobotCloud
from cotograsp_gym.planners.dro_style.training_data import initial_joints, random_rotations

OVERSAMPLE = 4  # ours: rows per requested grasp; the best-scored quarter is kept (README "Choosing the defaults")
NETWORK_CHUNK = 16  # ours: rows per network call (the pair kernel holds rows x N_R x N_O x 64 floats)
PENETRATION_SCORE_WEIGHT = 1.0  # ours: metres of penetration depth sum per metre of IK residual in the score
TOUCH = False  # ours: whether the surface term pulls predicted contacts onto the surface
CONTACT_SCORE_WEIGHT = 0.0  # ours: score bonus (m) per unit share of robot points touching the surface


class DROStylePlanner(Planner):
    """DRO-Grasp-style planner (see the module docstring).

    Args:
        hand: hand id or spec.
        checkpoint: checkpoint path (``.pt``; default ``planners/dro_style/checkpoints/<hand>.pt``).
        oversample: rows per requested grasp.
        ik_steps: IK iterations.
        penetration_weight: weight of the IK's penetration term (0 = DRO's IK).
        surface_weight: weight of the IK's surface term (0 = DRO's IK).
        contact_score_weight: score bonus per unit share of robot points on the surface.
        penetration_score_weight: score cost per metre of penetration depth sum.
        surface_band_m: robot points predicted closer than this enter the surface term.
        touch: the surface term pulls them onto the surface (else to their predicted distance).
        penetration_margin_m: sphere depth the IK's penetration term tolerates.
        threads: torch threads (None leaves the process setting).
    """

    name = "dro-style"
    conditioned = False

    def __init__(self, hand, checkpoint=None, oversample: int = OVERSAMPLE, ik_steps: int = IK_STEPS,
                 penetration_weight: float = PENETRATION_WEIGHT, surface_weight: float = SURFACE_WEIGHT,
                 contact_score_weight: float = CONTACT_SCORE_WEIGHT,
                 penetration_score_weight: float = PENETRATION_SCORE_WEIGHT, surface_band_m: float = SURFACE_BAND_M,
                 touch: bool = TOUCH, penetration_margin_m: float = PENETRATION_MARGIN_M, threads: int | None = None):
        super().__init__(hand)
        if threads:
            torch.set_num_threads(int(threads))
        if int(oversample) < 1:
            raise ValueError(f"oversample must be >= 1, got {oversample!r}")
        self.model, self.metadata = load_checkpoint(checkpoint or checkpoint_path(self.hand.id), train_command(self.hand.id))
        if self.metadata.get("hand", self.hand.id) != self.hand.id:
            raise ValueError(f"checkpoint of hand {self.metadata['hand']!r} used for hand {self.hand.id!r}")
        self.config = self.model.config
        self.cloud = RobotCloud.build(self.hand, self.config.n_robot_points)
        self.spheres = HandSpheres(self.cloud.kinematics)
        self.oversample = int(oversample)
        self.ik_steps = int(ik_steps)
        self.penetration_weight = float(penetration_weight)
        self.surface_weight = float(surface_weight)
        self.contact_score_weight = float(contact_score_weight)
        self.penetration_score_weight = float(penetration_score_weight)
        self.surface_band_m = float(surface_band_m)
        self.touch = bool(touch)
        self.penetration_margin_m = float(penetration_margin_m)

    @classmethod
    def supports(cls, hand_id: str) -> bool:
        path = checkpoint_path(hand_id)
        return path.is_file() and path.with_suffix(".json").is_file()

    @staticmethod
    def _observed(obs: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        for name, array in (("points", points), ("normals", normals)):
            if array.ndim != 2 or array.shape[1] != 3 or len(array) == 0:
                raise ValueError(f"obs[{name!r}] must have shape (P, 3) with P > 0, got {array.shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"obs[{name!r}] holds NaN or infinite values")
        return points, normals

    def pool(self, obs: Mapping[str, Any], rows: int, seed: int) -> tuple[list[Grasp], np.ndarray]:
        """``rows`` candidate grasps for one observation and their scores (lower is better)."""
        points, normals = self._observed(obs)
        rng = np.random.default_rng(int(seed))
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        n_o = self.config.n_object_points
        observed = torch.as_tensor(points, dtype=torch.float32)
        picks = np.stack([rng.choice(len(points), size=n_o, replace=len(points) < n_o) for _ in range(rows)])
        object_pc = observed[torch.as_tensor(picks)]
        q0 = torch.as_tensor(initial_joints(self.cloud, rows, rng), dtype=torch.float32)
        start = torch.as_tensor(random_rotations(rows, rng), dtype=torch.float32)
        z = torch.randn(rows, self.config.latent_dim, generator=generator)
        with torch.no_grad():
            robot_pc = self.cloud.palm_frame(q0) @ start.transpose(1, 2)
            fitted, surface = [], []
            for s in range(0, rows, NETWORK_CHUNK):
                d = self.model.sample(robot_pc[s : s + NETWORK_CHUNK], object_pc[s : s + NETWORK_CHUNK], z[s : s + NETWORK_CHUNK])
                fitted.append(rigidify(self.cloud, multilaterate(d, object_pc[s : s + NETWORK_CHUNK])))
                surface.append(d.min(dim=-1).values)
            targets, surface_m = torch.cat(fitted), torch.cat(surface)
        sdf = GridPointCloudSDF(PointCloudSDF(points, normals))
        recovered = fit_grasps(self.cloud, targets, q0, self.ik_steps, spheres=self.spheres, sdf=sdf,
                               penetration_weight=self.penetration_weight, surface_m=surface_m,
                               surface_weight=self.surface_weight, surface_band_m=self.surface_band_m,
                               touch=self.touch, penetration_margin_m=self.penetration_margin_m)
        score = (recovered.residual_m + self.penetration_score_weight * recovered.penetration_m
                 - self.contact_score_weight * recovered.contact_share).double().numpy()
        score = np.where(np.isfinite(score), score, np.inf)
        grasps = []
        for r, t, q in zip(recovered.rotation.double().numpy(), recovered.translation_m.double().numpy(),
                           recovered.joint_angles_rad.double().numpy()):
            u, _, vt = np.linalg.svd(r)
            rotation = u @ vt
            if np.linalg.det(rotation) < 0:
                rotation = u @ np.diag([1.0, 1.0, -1.0]) @ vt
            grasps.append(Grasp(rotation, t, np.clip(q, self.hand.joint_lower_rad, self.hand.joint_upper_rad)))
        return grasps, score

    def _best(self, obs: Mapping[str, Any], n: int, seed: int) -> list[Grasp]:
        grasps, score = self.pool(obs, self.oversample * n, seed)
        order = np.argsort(score, kind="stable")[:n]
        return [grasps[i] for i in order]

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        if int(n) < 1:
            return []
        seed = int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else int(seed)
        return self._best(obs, int(n), seed)

    def plan_unit(self, requests: Sequence[PlanRequest]) -> list[list[Grasp]]:
        """One pool for the unit (every request of a unit observes the same object), the best
        ``sum(n)`` rows dealt to the requests in an order drawn from the unit's seed."""
        requests = list(requests)
        wanted = [max(0, int(r.n)) for r in requests]
        if sum(wanted) == 0:
            return [[] for _ in requests]
        seed = unit_seed(requests)
        return deal(self._best(requests[0].obs, sum(wanted), seed), wanted, seed)
