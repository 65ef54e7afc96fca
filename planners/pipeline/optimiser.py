"""Energy-based joint optimiser (paper eq. joint_optimization and supp. D; docs/sources.md#ref-optimiser).

Only the joint vector Q moves; the palm pose (R, t) from the sampler stays fixed. For a
batch of grasps, each with its target contact points (W points with a predicted zone,
palm frame), Adam minimises per grasp

    E = l_d E_dist + l_p E_pen + l_s E_spen + l_j E_joints + l_r E_rep

- E_dist (l_d = 1): sum over target points p of min over handprint points h carrying p's
  zone of ||p - h||^2 (paper supp. D; zones absent from the optimiser's handprint are skipped).
- E_pen (l_p = 0.5): sum of depths of the hand's collision spheres inside the object, from
  the observed points and normals (cotograsp_gym.planners.common.hand_geometry, not the authors' code's
  point-normal test on handprint points).
- E_spen (l_s = 0.01): sum of overlaps between collision spheres of non-adjacent bodies.
- E_joints (l_j = 1): sum of joint-limit violations.
- E_rep (l_r = 0.01): sum over handprint points *not* on an active body (a body carrying a
  target zone, the palm included when a palm zone is targeted: the authors' code always treats
  the palm as non-active) of relu(5 mm - signed distance to the object).

E_spen and E_rep switch on after a third of the iterations (reference). Every grasp runs
``clones`` copies, from the "opt_start" pose and from the "open" pose (the authors' code starts
the second clone from the open pose for the first grasp only); the lower final energy wins.
Returned joints are clamped to the limits. Vectorised over grasps x clones x points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF, joint_limit_energy
from cotograsp_gym.sim.contacts import CONTACT_DISTANCE_M

TERMS = ("dist", "pen", "spen", "joints", "rep")
# the env's contact distance (cotograsp_gym.sim.contacts.CONTACT_DISTANCE_M, docs/sources.md#ref-tc), so
# the planner's own estimate reads contacts as the scorer does, on its observed point cloud
CONTACT_ESTIMATE_M = CONTACT_DISTANCE_M
# ours: ... and within this of an observed point (about 3x the spacing of 2048 points on a
# 10 cm object), so that a point beyond an edge, in the plane of a face, does not count
EDGE_GUARD_M = 0.015


@dataclass(frozen=True)
class OptimiserConfig:
    lr: float = 0.05  # docs/sources.md#ref-optimiser
    iterations: int = 75  # docs/sources.md#ref-optimiser
    clones: int = 2  # docs/sources.md#ref-optimiser: opt_start and open
    weights: dict = field(default_factory=lambda: {"dist": 1.0, "pen": 0.5, "spen": 0.01, "joints": 1.0, "rep": 0.01})  # paper supp. D
    rep_margin_m: float = 0.005  # paper supp. D
    late_fraction: float = 1.0 / 3.0  # reference: E_spen, E_rep from iteration 75 // 3
    handprint_points: int = 512  # docs/sources.md#ref-handprint (optimiser N_H)
    start_poses: tuple[str, ...] = ("opt_start", "open")
    # E_pen / E_rep signed distances from the voxel nearest-point lookup (cotograsp_gym.planners.common.grid_sdf)
    # instead of a k-d tree query per point per iteration. Off: measured 28 % less optimiser
    # time (9 calls, Shadow, loaded machine) but other local minima near edges, and not
    # validated in simulation
    grid_sdf: bool = False


@dataclass
class OptimisationResult:
    """Per grasp: final joints, the grasps, and each energy term at the start and the end."""

    joint_angles_rad: NDArray[np.float64]
    grasps: list[Grasp]
    initial: dict[str, NDArray[np.float64]]
    final: dict[str, NDArray[np.float64]]


class JointOptimiser:
    """The joint optimiser of one hand (see the module docstring)."""

    def __init__(self, hand: str | HandSpec, config: OptimiserConfig | None = None):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.config = config or OptimiserConfig()
        self.kinematics = hand_kinematics(self.hand.id)
        self.spheres = HandSpheres(self.kinematics)
        handprint = load_handprint(self.hand, "learning")
        self.full_handprint = handprint  # every learning point: the contact estimate reads zones off it
        self.handprint = handprint.subset(np.arange(min(self.config.handprint_points, len(handprint))))
        self.points_body = torch.as_tensor(self.handprint.points_body_m, dtype=torch.float32)
        self.point_body = torch.as_tensor(self.handprint.body_index)
        self.point_zone = torch.as_tensor(self.handprint.zone)
        n_bodies = len(self.kinematics.body_names)
        zone_body = torch.zeros(self.hand.n_zones + 1, n_bodies, dtype=torch.bool)
        zone_body[self.point_zone, self.point_body] = True
        zone_body[0] = False
        self.zone_body = zone_body  # (zones + 1, bodies): bodies carrying each zone
        # (zones + 1, P_max) handprint point indices per zone, padded with -1: E_dist only
        # compares a target with the points of its own zone (no dense B x K x N mask)
        members = [np.flatnonzero(self.handprint.zone == z) for z in range(self.hand.n_zones + 1)]
        members[0] = np.zeros(0, dtype=np.int64)
        width = max(1, max(len(m) for m in members))
        table = np.full((len(members), width), -1, dtype=np.int64)
        for z, m in enumerate(members):
            table[z, : len(m)] = m
        self.zone_members = torch.as_tensor(table)
        self.lower = torch.as_tensor(self.hand.joint_lower_rad, dtype=torch.float32)
        self.upper = torch.as_tensor(self.hand.joint_upper_rad, dtype=torch.float32)

    @torch.no_grad()
    def contact_zones(self, joints, rotations, translations, object_points, object_normals,
                      distance_m: float = CONTACT_ESTIMATE_M) -> list[frozenset[int]]:
        """The planner's own estimate of the zones touching the object (no simulator).

        Args:
            joints: (B, J) joint vectors; rotations, translations: (B, 3, 3), (B, 3) palm
                poses in the object frame.
            object_points, object_normals: (M, 3) observed surface and outward normals.
            distance_m: a learning-handprint point this close to the observed surface (signed
                distance, so inside counts too) touches.

        Returns:
            Per grasp, the zones (>= 1) of its touching points.
        """
        handprint = self.full_handprint
        body = torch.as_tensor(handprint.body_index)
        local = torch.as_tensor(handprint.points_body_m, dtype=torch.float32)
        transforms = self.kinematics.body_transforms(torch.as_tensor(np.asarray(joints), dtype=torch.float32))
        points = torch.einsum("bnij,nj->bni", transforms[:, body, :3, :3], local) + transforms[:, body, :3, 3]
        rot = torch.as_tensor(np.asarray(rotations), dtype=torch.float32)
        trans = torch.as_tensor(np.asarray(translations), dtype=torch.float32)
        world = torch.einsum("bij,bnj->bni", rot, points) + trans[:, None]
        sdf = PointCloudSDF(object_points, object_normals)
        index = sdf.nearest(world)
        offset = world - sdf.points[index]
        signed = (offset * sdf.normals[index]).sum(dim=-1)
        # the plane of the nearest point reads ~0 far beyond an edge: also ask for nearness
        touching = ((signed <= distance_m) & (offset.norm(dim=-1) <= EDGE_GUARD_M)).numpy()
        zones = np.asarray(handprint.zone)
        return [frozenset(int(z) for z in np.unique(zones[row]) if z > 0) for row in touching]

    def _pose(self, q: torch.Tensor):
        transforms = self.kinematics.body_transforms(q)  # (B, bodies, 4, 4)
        rot, pos = transforms[..., :3, :3], transforms[..., :3, 3]
        points = torch.einsum("bnij,nj->bni", rot[:, self.point_body], self.points_body) + pos[:, self.point_body]
        centres = torch.einsum("bsij,sj->bsi", rot[:, self.spheres.body_index], self.spheres.centres_body) + pos[:, self.spheres.body_index]
        return points, centres

    def energies(self, q, rotations, translations, targets, target_labels, active, sdf, late: bool = True) -> dict[str, torch.Tensor]:
        """Each term per sample (B,) for joints q (B, J); poses (B, 3, 3), (B, 3); targets
        (B, K, 3) palm frame with labels (B, K) (0 = padding); active (B, N) bool. With
        ``late`` False the late terms (E_spen, E_rep) are not computed (zeros): the
        optimiser does not use them in the first third of its iterations."""
        points, centres = self._pose(q)
        to_object = lambda x: torch.einsum("bij,bnj->bni", rotations, x) + translations[:, None]
        members = self.zone_members[target_labels]  # (B, K, P)
        b, k, p = members.shape
        candidates = torch.gather(points, 1, members.clamp_min(0).reshape(b, k * p, 1).expand(-1, -1, 3)).reshape(b, k, p, 3)
        distance2 = (candidates - targets[:, :, None]).pow(2).sum(-1)
        distance2 = distance2.masked_fill(members < 0, float("inf")).min(dim=-1).values  # (B, K)
        valid = torch.isfinite(distance2) & (target_labels > 0)
        e_dist = torch.where(valid, distance2, torch.zeros_like(distance2)).sum(dim=1)
        e_pen = self.spheres.object_penetration(to_object(centres), sdf)
        e_joints = joint_limit_energy(q, self.lower, self.upper)
        if late:
            e_spen = self.spheres.self_penetration(centres)
            signed = sdf(to_object(points))
            e_rep = (torch.relu(self.config.rep_margin_m - signed) * (~active)).sum(dim=1)
        else:
            e_spen = e_rep = torch.zeros_like(e_joints)
        return {"dist": e_dist, "pen": e_pen, "spen": e_spen, "joints": e_joints, "rep": e_rep}

    def _total(self, energies, late: bool) -> torch.Tensor:
        w = self.config.weights
        total = sum(w[t] * energies[t] for t in ("dist", "pen", "joints"))
        if late:
            total = total + w["spen"] * energies["spen"] + w["rep"] * energies["rep"]
        return total

    def optimise(
        self,
        rotations: NDArray[np.float64],
        translations: NDArray[np.float64],
        object_points: NDArray[np.float64],
        object_normals: NDArray[np.float64],
        targets: list[tuple[NDArray[np.float64], NDArray[np.int64]]],
        initial_joints: NDArray[np.float64] | None = None,
    ) -> OptimisationResult:
        """Optimise the joints of B grasps.

        Args:
            rotations, translations: (B, 3, 3), (B, 3) palm poses in the object frame.
            object_points, object_normals: (M, 3) observed surface, outward normals (object frame).
            targets: per grasp, (K_b, 3) palm-frame target points and (K_b,) their zones.
            initial_joints: (B, J) start of every clone of each grasp (default: the
                config's start poses, one per clone).
        """
        cfg = self.config
        b = len(rotations)
        starts = [self.hand.pose(name) for name in cfg.start_poses[: cfg.clones]]
        c = len(starts)
        k_max = max(1, max(len(t[0]) for t in targets))
        target_points = torch.zeros(b, k_max, 3)
        target_labels = torch.zeros(b, k_max, dtype=torch.long)
        for i, (p, lab) in enumerate(targets):
            target_points[i, : len(p)] = torch.as_tensor(p, dtype=torch.float32)
            target_labels[i, : len(p)] = torch.as_tensor(lab, dtype=torch.long)
        active_bodies = torch.zeros(b, self.zone_body.shape[1], dtype=torch.bool)
        for i in range(b):
            active_bodies[i] = self.zone_body[target_labels[i]].any(dim=0)
        active = active_bodies[:, self.point_body]
        rep = lambda x: x.repeat_interleave(c, dim=0)
        rot = rep(torch.as_tensor(rotations, dtype=torch.float32))
        trans = rep(torch.as_tensor(translations, dtype=torch.float32))
        tp, tl, act = rep(target_points), rep(target_labels), rep(active)
        start = np.tile(np.stack(starts), (b, 1)) if initial_joints is None else np.repeat(np.asarray(initial_joints), c, axis=0)
        q = torch.as_tensor(start, dtype=torch.float32).requires_grad_(True)
        sdf = PointCloudSDF(object_points, object_normals)
        if cfg.grid_sdf:
            sdf = GridPointCloudSDF(sdf)
        optimiser = torch.optim.Adam([q], lr=cfg.lr)
        late_from = int(cfg.iterations * cfg.late_fraction)
        with torch.no_grad():
            initial = self.energies(q, rot, trans, tp, tl, act, sdf)
        for it in range(cfg.iterations):
            late = it >= late_from
            energies = self.energies(q, rot, trans, tp, tl, act, sdf, late)
            loss = self._total(energies, late).sum()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        with torch.no_grad():
            q_final = torch.minimum(torch.maximum(q.detach(), self.lower), self.upper)
            final = self.energies(q_final, rot, trans, tp, tl, act, sdf)
            total = self._total(final, True).reshape(b, c)
            best = total.argmin(dim=1) + torch.arange(b) * c
        pick = lambda d: {t: d[t][best].double().numpy() for t in TERMS}
        joints = q_final[best].double().numpy()
        grasps = [Grasp(rotations[i], translations[i], joints[i]) for i in range(b)]
        return OptimisationResult(joints, grasps, pick(initial), pick(final))
