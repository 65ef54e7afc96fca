"""Topology-conditioned palm poses (paper supp. E, docs/sources.md#ref-pose-sampling and docs/sources.md#ref-palm-pose-sampling).

A pose is the palm frame in the object frame: rotation R (columns = palm axes) and
translation t, so a palm-frame point x sits at R x + t in the object frame and an object
point p at R^T (p - t) in the palm frame.

- **Palm topologies** (:meth:`PoseSampler.palm`): a point p sampled by area on the object's
  convex hull with the outward face normal n; the palm normal faces -n (toward the object's
  interior), the finger axis is turned to a random tangent direction, and the palm
  anchor point sits the hand's ``planning.palm_offset_m`` (Shadow: 0.5 cm + 1 cm
  clearance) outside the hull.
- **Distal / precision topologies** (:meth:`PoseSampler.distal`): the template's
  sub-workspace (every handprint point of the data set whose zone is in the template,
  5 mm voxels), truncated by a radial, a half-space (in front of the palm) and a height
  (along the finger axis) filter; a uniformly random object rotation, and a translation
  that puts a random object point on a random sub-workspace point; rejected if an object
  point is within ``PALM_CLEARANCE_M`` of the open hand's palm spheres or inside any other
  open-hand sphere.

Both are bounded: at most ``max_attempts_per_pose * n`` draws, returning what was found.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, cKDTree

from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.planners.common.hand_geometry import HandSpheres
from cotograsp_gym.planners.common.table_clearance import into_table
from cotograsp_gym.planners.pipeline.handprint_data import generate_handprint_dataset

PALM_CLEARANCE_M = 0.01  # paper supp. E: 1 cm between the object and the palm
VOXEL_M = 0.005  # docs/sources.md#ref-pose-sampling: sub-workspace voxel size
MAX_ATTEMPTS_PER_POSE = 50  # ours: bound on rejection sampling
N_WORKSPACE_CONFIGS = 400  # ours: configurations whose handprints make the sub-workspaces
PALM_ANCHORS = ("hand", "template")  # PoseSampler.sample's palm_anchor choices
# The palm offset and the authors' distal filter (docs/sources.md#ref-pose-sampling)s are hand facts: HandSpec.planning
# (hands/<id>/planning.toml).


def rotation_facing(hand, outward: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """Palm rotation whose palm normal points along -outward (into the object) and whose
    finger axis is a uniformly random direction of the tangent plane. (3, 3)."""
    helper = np.eye(3)[np.argmin(np.abs(outward))]
    tangent = np.cross(outward, helper)
    tangent /= np.linalg.norm(tangent)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    finger = np.cos(angle) * tangent + np.sin(angle) * np.cross(outward, tangent)
    a, b = hand.palm_normal, hand.finger_axis
    hand_axes = np.stack([a, b, np.cross(a, b)], axis=1)
    world_axes = np.stack([-outward, finger, np.cross(-outward, finger)], axis=1)
    return world_axes @ hand_axes.T


@dataclass(frozen=True)
class Poses:
    """(K, 3, 3) rotations and (K, 3) translations of palm poses in the object frame."""

    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.rotations)

    @staticmethod
    def concat(parts) -> Poses:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Poses(np.zeros((0, 3, 3)), np.zeros((0, 3)))
        return Poses(np.concatenate([p.rotations for p in parts]), np.concatenate([p.translations for p in parts]))

    def object_in_palm(self, points: NDArray, normals: NDArray | None = None):
        """(K, M, 3) object points (and normals) in each palm frame."""
        local = np.einsum("kji,kmj->kmi", self.rotations, points[None] - self.translations[:, None])
        if normals is None:
            return local
        return local, np.einsum("kji,mj->kmi", self.rotations, normals)


def random_rotations(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Uniform rotations (QR of Gaussian matrices with sign fix)."""
    q, r = np.linalg.qr(rng.standard_normal((n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


class PoseSampler:
    """Palm and distal pose samplers of one hand (see the module docstring).

    Args:
        hand: hand id or spec.
        n_configs: handprints (valid random configurations, seeded) the sub-workspaces use.
        seed: seed of those configurations.
    """

    def __init__(self, hand: str | HandSpec, n_configs: int = N_WORKSPACE_CONFIGS, seed: int = 0,
                 max_attempts_per_pose: int = MAX_ATTEMPTS_PER_POSE):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.n_configs, self.seed = int(n_configs), int(seed)
        self.max_attempts_per_pose = int(max_attempts_per_pose)
        handprint = load_handprint(self.hand, "learning")
        self.palm_zones = frozenset(int(z) for z in np.unique(handprint.zone[handprint.body_index == 0]) if z > 0)
        on_palm = handprint.body_index == 0
        # (3,) palm-frame centroid of each palm zone's learning-handprint points (the palm
        # body is the palm frame: these points do not move with the joints)
        self.palm_zone_centroids_m = {z: handprint.points_body_m[on_palm & (handprint.zone == z)].mean(axis=0)
                                      for z in sorted(self.palm_zones)}

    # ------------------------------------------------------------------ geometry caches

    @cached_property
    def _posed_handprints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        dataset = generate_handprint_dataset(self.hand, self.n_configs, self.seed)
        points, _, zones = dataset.pose()
        return points.numpy().astype(np.float64), np.broadcast_to(zones.numpy(), points.shape[:2])

    def sub_workspace(self, zones, truncated: bool = True) -> NDArray[np.float64]:
        """(P, 3) voxel-downsampled handprint points of ``zones``, optionally truncated.

        Cached per (zones, truncated): the voxel de-duplication sorts ~10^6 points.
        """
        key = (frozenset(int(z) for z in zones), bool(truncated))
        cache = self.__dict__.setdefault("_sub_workspace_cache", {})
        if key not in cache:
            cache[key] = self._sub_workspace(key[0], key[1])
        return cache[key]

    def _sub_workspace(self, zones, truncated: bool) -> NDArray[np.float64]:
        points, labels = self._posed_handprints
        selected = points[np.isin(labels, list(zones))]
        if len(selected) == 0:
            return selected.reshape(0, 3)
        _, first = np.unique(np.floor(selected / VOXEL_M).astype(np.int64), axis=0, return_index=True)
        selected = selected[np.sort(first)]
        return selected[self.filter_mask(selected)] if truncated else selected

    def filter_mask(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Radial, half-space (in front of the palm) and height filters (docs/sources.md#ref-pose-sampling)."""
        f = self.hand.planning
        radial = np.linalg.norm(points - f.distal_centre_m, axis=1) < f.distal_radius_m
        front = points @ self.hand.palm_normal >= 0.0
        high = points @ self.hand.finger_axis >= f.distal_min_height_m
        return radial & front & high

    @cached_property
    def _open_spheres(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        spheres = HandSpheres(hand_kinematics(self.hand.id))
        with torch.no_grad():
            centres = spheres.posed(torch.as_tensor(self.hand.pose("open")[None], dtype=torch.float32))[0]
        return centres.numpy().astype(np.float64), spheres.radii.numpy().astype(np.float64), (spheres.body_index == 0).numpy()

    def collides_with_open_hand(self, object_points_palm: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(K, M, 3) palm-frame object points -> (K,) whether any is within the palm clearance
        of a palm sphere or inside another sphere of the open hand."""
        centres, radii, on_palm = self._open_spheres
        reach = radii + np.where(on_palm, PALM_CLEARANCE_M, 0.0)
        k, m, _ = object_points_palm.shape
        flat = object_points_palm.reshape(-1, 3)
        hits = np.zeros(len(flat), dtype=bool)
        point_tree = cKDTree(flat)
        for found in point_tree.query_ball_point(centres, reach):
            hits[found] = True
        return hits.reshape(k, m).any(axis=1)

    def off_table(self, poses: Poses, plane: NDArray[np.float64]) -> Poses:
        """The poses whose open hand stays out of the table ``plane`` (4,) (``obs["table_plane"]``;
        :func:`~cotograsp_gym.planners.common.table_clearance.into_table`)."""
        if len(poses) == 0:
            return poses
        centres, radii, _ = self._open_spheres
        placed = np.einsum("kij,sj->ksi", poses.rotations, centres) + poses.translations[:, None]
        keep = ~into_table(torch.as_tensor(placed), torch.as_tensor(radii), plane).numpy()
        return Poses(poses.rotations[keep], poses.translations[keep])

    # ------------------------------------------------------------------ samplers

    def _rotation_facing(self, outward: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
        return rotation_facing(self.hand, outward, rng)

    def palm(self, object_points: NDArray[np.float64], n: int, rng: np.random.Generator,
             anchor_m: NDArray[np.float64] | None = None, offset_m: float | None = None) -> Poses:
        """``n`` palm poses on the convex hull, palm facing the object's interior.

        ``anchor_m``: the (3,) palm-frame point placed over the sampled hull point (default
        the hand's ``palm_contact_point_m``); ``offset_m``: its distance outside the hull
        along the face normal (default ``planning.palm_offset_m``)."""
        points = np.asarray(object_points, dtype=np.float64)
        hull = ConvexHull(points)
        triangles = points[hull.simplices]  # (F, 3, 3)
        area = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
        face = rng.choice(len(area), size=n, p=area / area.sum())
        u, v = rng.uniform(size=(2, n))
        flip = u + v > 1
        u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
        tri = triangles[face]
        p = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        outward = hull.equations[face, :3]
        rotations = np.stack([self._rotation_facing(o, rng) for o in outward])
        palm_point = self.hand.palm_contact_point_m if anchor_m is None else np.asarray(anchor_m, dtype=np.float64)
        offset = self.hand.planning.palm_offset_m if offset_m is None else float(offset_m)
        translations = p + offset * outward - rotations @ palm_point
        return Poses(rotations, translations)

    def distal(self, object_points: NDArray[np.float64], zones, n: int, rng: np.random.Generator) -> Poses:
        """Up to ``n`` collision-free poses placing the object in the truncated sub-workspace."""
        points = np.asarray(object_points, dtype=np.float64)
        workspace = self.sub_workspace(zones)
        if len(workspace) == 0 or n <= 0:
            return Poses(np.zeros((0, 3, 3)), np.zeros((0, 3)))
        found: list[Poses] = []
        count, attempts, budget = 0, 0, self.max_attempts_per_pose * n
        while count < n and attempts < budget:
            k = min(budget - attempts, max(2 * (n - count), 8))
            attempts += k
            object_rotation = random_rotations(k, rng)  # object -> palm rotation
            anchor = points[rng.integers(len(points), size=k)]
            target = workspace[rng.integers(len(workspace), size=k)]
            rotations = np.transpose(object_rotation, (0, 2, 1))  # palm axes in the object frame
            translations = anchor - np.einsum("kij,kj->ki", rotations, target)
            poses = Poses(rotations, translations)
            free = ~self.collides_with_open_hand(poses.object_in_palm(points))
            if free.any():
                found.append(Poses(rotations[free], translations[free]))
                count += int(free.sum())
        poses = Poses.concat(found)
        return Poses(poses.rotations[:n], poses.translations[:n])

    def template_anchor_m(self, zones) -> NDArray[np.float64] | None:
        """The (3,) palm-frame mean of the centroids of ``zones``' palm zones (None: no palm zone)."""
        mine = sorted(self.palm_zones & set(int(z) for z in zones))
        if not mine:
            return None
        return np.mean([self.palm_zone_centroids_m[z] for z in mine], axis=0)

    def sample(self, object_points, zones, n: int, rng: np.random.Generator, palm_anchor: str = "hand") -> Poses:
        """Palm sampler if the template touches the palm, else the distal sampler.

        ``palm_anchor``: the palm point put over the sampled hull point, "hand" (the hand's
        ``palm_contact_point_m``, the paper's sampler) or "template" (the template's own palm
        zones' centroid, :meth:`template_anchor_m`)."""
        if palm_anchor not in PALM_ANCHORS:
            raise ValueError(f"palm_anchor must be one of {', '.join(PALM_ANCHORS)}; got {palm_anchor!r}")
        if self.palm_zones & set(int(z) for z in zones):
            anchor = self.template_anchor_m(zones) if palm_anchor == "template" else None
            return self.palm(object_points, n, rng, anchor_m=anchor)
        return self.distal(object_points, zones, n, rng)

    @cached_property
    def finger_zones(self) -> tuple[int, ...]:
        return tuple(z for z in range(1, self.hand.n_zones + 1) if z not in self.palm_zones)
