"""Differentiable hand/object geometry shared by the optimising planners (torch).

- :class:`PointCloudSDF`: signed distance to an object known only by its observed surface
  points and outward normals (what a planner sees), chunked so memory stays bounded.
- :class:`HandSpheres`: the hand's collision geoms approximated by spheres in body frames,
  posed by forward kinematics; gives hand-object penetration and self-penetration energies.
- :func:`joint_limit_energy`.

All functions are batched over grasps (leading dimension B) and differentiable.
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
import torch
from scipy.spatial import cKDTree

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.hands.self_collision import SelfCollisionChecker

SDF_CHUNK_ELEMENTS = 4_000_000  # ours: max B*N*M distances held at once (16 MB in float32)
SPHERE_SPACING_M = 0.01  # ours: sphere centres at most 1 cm apart along capsules / over boxes


class PointCloudSDF:
    """d(x) = (x - p) . n_p for the nearest observed point p (negative inside).

    Exact on flat patches, an estimate elsewhere (to about the point spacing). Gradients flow
    to ``x`` (the nearest-point index is treated as constant, as a piecewise-linear SDF).

    Args:
        points: (M, 3) object surface points (object frame, m).
        normals: (M, 3) outward unit normals.
    """

    def __init__(self, points, normals, dtype=torch.float32, device="cpu"):
        self.points = torch.as_tensor(np.asarray(points), dtype=dtype, device=device)
        normals = torch.as_tensor(np.asarray(normals), dtype=dtype, device=device)
        self.normals = normals / normals.norm(dim=-1, keepdim=True).clamp_min(1e-12)

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.points.detach().cpu().numpy())

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> (...,) index of the nearest observed point (no gradient).

        A k-d tree on the CPU (10x faster than a chunked torch cdist at 32k x 2048); on a
        GPU the chunked cdist keeps the data on the device.
        """
        flat = x.detach().reshape(-1, 3)
        if flat.device.type == "cpu":
            _, index = self._tree.query(flat.numpy().astype(np.float64))
            return torch.as_tensor(index, dtype=torch.long).reshape(x.shape[:-1])
        rows = max(1, SDF_CHUNK_ELEMENTS // max(1, len(self.points)))
        index = torch.empty(len(flat), dtype=torch.long, device=flat.device)
        for start in range(0, len(flat), rows):
            chunk = flat[start : start + rows]
            index[start : start + rows] = torch.cdist(chunk, self.points).argmin(dim=1)
        return index.reshape(x.shape[:-1])

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) points -> (...,) signed distances (m)."""
        index = self.nearest(x)
        return ((x - self.points[index]) * self.normals[index]).sum(dim=-1)


class HandSpheres:
    """The hand's collision geoms as spheres, for penetration energies.

    Capsules become spheres of their radius along the axis; boxes a grid of spheres of the
    half-thickness over their largest face; spheres stay spheres. Pairs of spheres on
    kinematically adjacent bodies (the self-collision checker's ignore list) or the same
    body are never tested against each other.

    Args:
        kinematics: the hand's :class:`HandKinematics`.
    """

    def __init__(self, kinematics: HandKinematics):
        self.kinematics = kinematics
        hand: HandSpec = kinematics.hand
        model = hand.standalone_model
        centres, radii, bodies = [], [], []
        for g in hand.collision_geoms:
            kind, size = int(model.geom_type[g]), model.geom_size[g]
            rotation = quat_to_matrix(model.geom_quat[g])
            local = self._sphere_centres(kind, size)
            for centre, radius in local:
                centres.append(rotation @ centre + model.geom_pos[g])
                radii.append(radius)
                bodies.append(int(model.geom_bodyid[g]) - 1)
        dtype, device = kinematics.dtype, kinematics.device
        self.centres_body = torch.tensor(np.array(centres), dtype=dtype, device=device)
        self.radii = torch.tensor(radii, dtype=dtype, device=device)
        self.body_index = torch.tensor(bodies, dtype=torch.long, device=device)
        ignored = SelfCollisionChecker(hand).ignored_body_pairs
        names = [n for n in kinematics.body_names]
        pairs = {(names.index(a.removeprefix(hand.prefix)), names.index(b.removeprefix(hand.prefix))) for a, b in ignored}
        body = np.array(bodies)
        allowed = body[:, None] != body[None, :]
        for a, b in pairs:
            allowed &= ~(((body[:, None] == a) & (body[None, :] == b)) | ((body[:, None] == b) & (body[None, :] == a)))
        self.pair_mask = torch.tensor(np.triu(allowed, 1), device=device)

    @staticmethod
    def _sphere_centres(kind: int, size: np.ndarray) -> list[tuple[np.ndarray, float]]:
        if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
            return [(np.zeros(3), float(size[0]))]
        if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
            r, half = float(size[0]), float(size[1])
            n = max(2, int(np.ceil(2 * half / SPHERE_SPACING_M)) + 1)
            return [(np.array([0.0, 0.0, z]), r) for z in np.linspace(-half, half, n)]
        if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
            half = np.asarray(size[:3], dtype=float)
            thin = int(np.argmin(half))
            radius = float(half[thin])
            axes = [a for a in range(3) if a != thin]
            grids = [np.linspace(-half[a] + radius, half[a] - radius, max(1, int(np.ceil(2 * (half[a] - radius) / SPHERE_SPACING_M)) + 1)) for a in axes]
            out = []
            for u in grids[0]:
                for v in grids[1]:
                    centre = np.zeros(3)
                    centre[axes[0]], centre[axes[1]] = u, v
                    out.append((centre, radius))
            return out
        raise ValueError(f"no sphere approximation for geom type {kind}")

    def posed(self, joint_angles_rad: torch.Tensor) -> torch.Tensor:
        """(B, J) -> (B, S, 3) sphere centres in the palm frame."""
        transforms = self.kinematics.body_transforms(joint_angles_rad)[:, self.body_index]
        return torch.einsum("bsij,sj->bsi", transforms[..., :3, :3], self.centres_body) + transforms[..., :3, 3]

    def self_penetration(self, centres: torch.Tensor) -> torch.Tensor:
        """(B, S, 3) palm-frame centres -> (B,) sum of sphere-pair overlaps (m)."""
        distance = torch.cdist(centres, centres)
        overlap = torch.relu(self.radii[:, None] + self.radii[None, :] - distance)
        return (overlap * self.pair_mask).sum(dim=(1, 2))

    def object_penetration(self, centres_object: torch.Tensor, sdf: PointCloudSDF) -> torch.Tensor:
        """(B, S, 3) object-frame centres -> (B,) sum of depths of spheres inside the object."""
        return torch.relu(self.radii - sdf(centres_object)).sum(dim=1)


def joint_limit_energy(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """(B, J) -> (B,) sum of limit violations (rad)."""
    return (torch.relu(q - upper) + torch.relu(lower - q)).sum(dim=-1)


def rotation_from_6d_torch(sixd: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (columns x, y, z), differentiable."""
    a, b = sixd[..., :3], sixd[..., 3:]
    x = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    b = b - (x * b).sum(dim=-1, keepdim=True) * x
    y = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return torch.stack([x, y, torch.cross(x, y, dim=-1)], dim=-1)
