"""The DFC / DexGraspNet grasp energy, batched over grasps, differentiable (torch).

A grasp state is a pose vector ``x = [t (3), r6 (6), q (J)]`` (palm translation in the object
frame, the 6-D rotation [first column, second column] of the palm orientation R, joint
angles) plus ``K`` contact indices into a set of hand-surface candidate points. With the
contact points ``x_k`` (object frame) and the object's outward normals ``n_k`` at their
nearest observed surface points, the energy is DexGraspNet's (docs/sources.md#dexgraspnet-energy)

    E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints

- ``E_fc = || G c ||^2``, ``G = [I_3 ... I_3; [x_1]x ... [x_K]x]``, ``c = [n_1; ...; n_K]``:
  the net wrench of unit normal forces at the contacts (DFC's force-closure estimator "8b"
  without its rank term; DexGraspNet's form). ``G c = [sum n_k; sum x_k x n_k]``, torques
  about the object-frame origin (the env centres every object there), metres.
- ``E_dis = sum_k |d(x_k)|``: contact points on the surface (d: the point-cloud signed
  distance of :class:`cotograsp_gym.planners.common.hand_geometry.PointCloudSDF`, metres).
- ``E_pen = sum_s max(0, r_s - d(c_s))``: depth of the hand's collision spheres
  (:class:`~cotograsp_gym.planners.common.hand_geometry.HandSpheres`) inside the observed object, d looked
  up on a voxel grid of the same point-cloud SDF (:mod:`cotograsp_gym.planners.common.grid_sdf`). This is
  the hand-side form; DexGraspNet sums object points inside the hand instead (docs/sources.md#dexgraspnet-energy).
  The hand side needs B x S nearest-point queries instead of B x M x S distances (S = 142
  spheres on Shadow, 173 on Allegro; M = 2048 points), which is what keeps an iteration at a
  few milliseconds on a CPU.
- ``E_spen = sum_{(i, j)} max(0, r_i + r_j - |c_i - c_j|)`` over sphere pairs of
  non-adjacent bodies (HandSpheres' pair rule), restricted to the pairs that came within
  ``SELF_PAIR_MARGIN_M`` of touching in a dense sample of the joint box (:func:`self_pairs`;
  equal to ``HandSpheres.self_penetration`` on fresh samples, tests/test_dfc.py). DexGraspNet
  uses fixed keypoints with a 2 cm threshold instead (docs/sources.md#dexgraspnet-energy).
- ``E_joints = sum_j max(0, q_j - q_max) + max(0, q_min - q_j)`` (radians).

Every term is returned per grasp in :class:`EnergyTerms`; weights are :class:`EnergyWeights`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import torch

from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import Handprint
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import (
    HandSpheres,
    PointCloudSDF,
    joint_limit_energy,
    rotation_from_6d_torch,
)

N_CONTACTS = 4  # DexGraspNet n_contact = 4 (docs/sources.md#dexgraspnet-energy); DFC uses 5 on MANO (docs/sources.md#dfc-energy)
# Self-penetration pairs (:func:`self_pairs`): a sphere pair is kept for E_spen if its surfaces
# come within SELF_PAIR_MARGIN_M of each other in any of SELF_PAIR_SAMPLES joint vectors drawn
# from the joint box widened by SELF_PAIR_WIDEN of each range per side (E_joints is soft, so the
# optimiser strays past the limits), each coordinate at a widened limit with probability
# SELF_PAIR_AT_LIMIT (extremes are where digits meet). All four numbers are ours, measured:
# Shadow keeps 1964 of 5630 pairs, Allegro 2972 of 10228, and on 32768 fresh joint vectors
# within +-5 % of the limits no touching pair is missed (1022 / 1390 pairs touch); with plain
# uniform samples in the limits 5 / 49 were missed. tests/test_dfc.py checks the pruned energy
# against HandSpheres.self_penetration.
SELF_PAIR_MARGIN_M = 0.01
SELF_PAIR_SAMPLES = 4096
SELF_PAIR_WIDEN = 0.1
SELF_PAIR_AT_LIMIT = 0.3
SELF_PAIR_SEED = 0  # fixed, so every process builds the same pair list


@dataclass(frozen=True)
class EnergyWeights:
    """Weights of the energy terms (E_fc has weight 1).

    Defaults are DexGraspNet's main-branch (Shadow) weights (docs/sources.md#dexgraspnet-energy);
    :meth:`for_hand` takes the hand's w_spen from its folder (the allegro branch's 30 for Allegro).
    """

    w_dis: float = 100.0  # DexGraspNet main and allegro branch
    w_pen: float = 100.0  # DexGraspNet main and allegro branch
    w_spen: float = 10.0  # DexGraspNet main (Shadow); allegro branch: 30
    w_joints: float = 1.0  # DexGraspNet main and allegro branch

    @classmethod
    def for_hand(cls, hand: HandSpec) -> EnergyWeights:
        """DexGraspNet's weights for the hand: its w_spen from the hand folder (``planning.toml``)."""
        return cls(w_spen=hand.planning.dfc_self_penetration_weight)


class EnergyTerms(NamedTuple):
    """Per-grasp energy terms, each (B,). ``total`` is the weighted sum."""

    total: torch.Tensor
    fc: torch.Tensor  # ||G c||^2 (dimensionless; force + torque in m N for unit forces)
    dis: torch.Tensor  # sum of |signed distance| of the contact points, m
    pen: torch.Tensor  # sum of hand-sphere depths inside the object, m
    spen: torch.Tensor  # sum of sphere-pair overlaps between non-adjacent bodies, m
    joints: torch.Tensor  # sum of joint-limit violations, rad

    def detach(self) -> EnergyTerms:
        return EnergyTerms(*(t.detach() for t in self))


def force_closure_energy(points: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """||G c||^2 for contact points (B, K, 3) and unit normals (B, K, 3) -> (B,)."""
    force = normals.sum(dim=1)
    torque = torch.cross(points, normals, dim=-1).sum(dim=1)
    return (force * force).sum(dim=-1) + (torque * torque).sum(dim=-1)


@lru_cache(maxsize=8)
def _self_pairs_cpu(hand_id: str) -> tuple[np.ndarray, np.ndarray, int]:
    """(first, second) sphere indices of the pairs kept for E_spen, and the full pair count."""
    kinematics = HandKinematics(hand_id, dtype=torch.float32)  # float32: 10x faster cdist
    spheres = HandSpheres(kinematics)
    hand = kinematics.hand
    rng = np.random.default_rng(SELF_PAIR_SEED)
    span = hand.joint_upper_rad - hand.joint_lower_rad
    lower, upper = (
        hand.joint_lower_rad - SELF_PAIR_WIDEN * span,
        hand.joint_upper_rad + SELF_PAIR_WIDEN * span,
    )
    shape = (SELF_PAIR_SAMPLES, hand.n_joints)
    q = rng.uniform(lower, upper, size=shape)
    at_limit = rng.random(shape) < SELF_PAIR_AT_LIMIT
    q = np.where(at_limit, np.where(rng.random(shape) < 0.5, lower, upper), q)
    q = np.concatenate([np.stack([hand.pose(name) for name in hand.pose_names]), q])
    mask = spheres.pair_mask.cpu().numpy()
    radii = spheres.radii.cpu().numpy()
    reach = radii[:, None] + radii[None, :] + SELF_PAIR_MARGIN_M
    closest = np.full(mask.shape, np.inf)
    with torch.no_grad():
        for chunk in torch.split(torch.as_tensor(q, dtype=torch.float32), 256):
            centres = spheres.posed(chunk)
            closest = np.minimum(closest, torch.cdist(centres, centres).min(dim=0).values.numpy())
    first, second = np.nonzero(mask & (closest < reach))
    return first, second, int(mask.sum())


def self_pairs(hand_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Sphere pairs (i, j) of non-adjacent bodies that can come within
    ``SELF_PAIR_MARGIN_M`` of touching (cached per process)."""
    first, second, _ = _self_pairs_cpu(hand_id)
    return first, second


class GraspEnergy:
    """The energy of grasps of one observed object (see the module docstring).

    Args:
        kinematics: the hand's forward kinematics (its dtype and device are used throughout).
        candidates: the hand-surface points contact indices refer to (a handprint, or a
            subset of one).
        sdf: the observed object's signed distance (same dtype and device); the contact
            points use it directly.
        weights: term weights.
        spheres: the hand's collision spheres (built from ``kinematics`` if None).
        sphere_sdf: the SDF of the penetration term; default a :class:`GridPointCloudSDF`
            of ``sdf`` (same values up to edge effects, 10x cheaper for many queries).
    """

    def __init__(
        self,
        kinematics: HandKinematics,
        candidates: Handprint,
        sdf: PointCloudSDF,
        weights: EnergyWeights | None = None,
        spheres: HandSpheres | None = None,
        sphere_sdf: GridPointCloudSDF | PointCloudSDF | None = None,
    ):
        self.kinematics = kinematics
        self.hand = kinematics.hand
        self.sdf = sdf
        self.sphere_sdf = sphere_sdf if sphere_sdf is not None else GridPointCloudSDF(sdf)
        self.weights = weights or EnergyWeights.for_hand(self.hand)
        dtype, device = kinematics.dtype, kinematics.device
        self.spheres = spheres if spheres is not None else HandSpheres(kinematics)
        self.candidate_body = torch.as_tensor(
            candidates.body_index, dtype=torch.long, device=device
        )
        self.candidate_points = torch.as_tensor(
            candidates.points_body_m, dtype=dtype, device=device
        )
        self.n_candidates = len(candidates)
        first, second = self_pairs(self.hand.id)
        self.pair_first = torch.as_tensor(first, dtype=torch.long, device=device)
        self.pair_second = torch.as_tensor(second, dtype=torch.long, device=device)
        self.pair_reach = self.spheres.radii[self.pair_first] + self.spheres.radii[self.pair_second]
        self.lower = torch.as_tensor(self.hand.joint_lower_rad, dtype=dtype, device=device)
        self.upper = torch.as_tensor(self.hand.joint_upper_rad, dtype=dtype, device=device)

    @property
    def pose_dim(self) -> int:
        return 9 + self.hand.n_joints

    def contact_points(self, pose: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
        """(B, 9 + J) poses, (B, K) indices -> (B, K, 3) contact points in the object frame."""
        rotation = rotation_from_6d_torch(pose[:, 3:9])
        transforms = self.kinematics.body_transforms(pose[:, 9:])
        return self._contact_points(pose[:, :3], rotation, transforms, contacts)

    def _contact_points(self, translation, rotation, transforms, contacts):
        batch = torch.arange(len(contacts), device=contacts.device)[:, None]
        body_pose = transforms[batch, self.candidate_body[contacts]]  # (B, K, 4, 4)
        local = self.candidate_points[contacts]  # (B, K, 3)
        palm = (body_pose[..., :3, :3] @ local[..., None])[..., 0] + body_pose[..., :3, 3]
        return palm @ rotation.transpose(1, 2) + translation[:, None, :]

    def __call__(self, pose: torch.Tensor, contacts: torch.Tensor) -> EnergyTerms:
        """Energy terms of B grasps.

        Args:
            pose: (B, 9 + J) pose vectors [t, r6, q].
            contacts: (B, K) indices into the candidate points.
        """
        translation, rotation = pose[:, :3], rotation_from_6d_torch(pose[:, 3:9])
        q = pose[:, 9:]
        transforms = self.kinematics.body_transforms(q)  # (B, n_bodies, 4, 4)

        points = self._contact_points(translation, rotation, transforms, contacts)
        index = self.sdf.nearest(points)
        normals = self.sdf.normals[index]
        distance = ((points - self.sdf.points[index]) * normals).sum(dim=-1)
        e_dis = distance.abs().sum(dim=-1)
        e_fc = force_closure_energy(points, normals)

        # index_select rather than advanced indexing: 1.7x faster forward + backward on a CPU
        sphere_pose = torch.index_select(transforms, 1, self.spheres.body_index)  # (B, S, 4, 4)
        centres = (sphere_pose[..., :3, :3] @ self.spheres.centres_body[..., None])[
            ..., 0
        ] + sphere_pose[..., :3, 3]
        e_pen = self.spheres.object_penetration(
            centres @ rotation.transpose(1, 2) + translation[:, None, :], self.sphere_sdf
        )
        gap = (
            torch.index_select(centres, 1, self.pair_first)
            - torch.index_select(centres, 1, self.pair_second)
        ).norm(dim=-1)
        e_spen = torch.relu(self.pair_reach - gap).sum(dim=-1)
        e_joints = joint_limit_energy(q, self.lower, self.upper)

        w = self.weights
        total = e_fc + w.w_dis * e_dis + w.w_pen * e_pen + w.w_spen * e_spen + w.w_joints * e_joints
        return EnergyTerms(total, e_fc, e_dis, e_pen, e_spen, e_joints)
