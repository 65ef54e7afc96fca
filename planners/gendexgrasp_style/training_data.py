"""Training targets: every dataset grasp as a contact map on its object's points.

For each training object a fixed set of ``pool_points`` surface points with normals is drawn
once (seeded) from the surface pool the env observes from; for each grasp its hand surface
(:mod:`.hand_surface`) is posed at the grasp and the contact map of
:mod:`.contact_map` is computed on those points. Grasps of several hands are pooled: the
map is object-centric, so a Shadow and an Allegro grasp of one object are samples of one
distribution (GenDexGrasp trains one model on all its hands).

:func:`training_batch` draws the network's input: ``n_points`` of an object's pool points
(without replacement), optionally a random rotation of object and grasp about the object
centre (the map's values do not change under it, so the targets are rotated for free) and
GenDexGrasp's 1 mm Gaussian jitter of the points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.gendexgrasp_style.contact_map import object_contact_map
from cotograsp_gym.planners.gendexgrasp_style.hand_surface import HAND_POINTS, hand_surface, posed_surface
from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, object_surface

POOL_POINTS = 1024  # ours: points per training object the targets are computed on (2x the input)
TARGET_CHUNK = 64  # ours: grasps per contact-map call (memory bound: 64 x 1024 x 512 floats)


@dataclass(frozen=True)
class ContactMapData:
    """Contact-map targets of pooled grasp datasets.

    Attributes:
        object_ids: (O,) objects.
        points: (O, P, 3) float32 object points (object frame, m).
        normals: (O, P, 3) float32 outward unit normals.
        grasp_object: (N,) int64 index into ``object_ids`` per grasp.
        grasp_hand: (N,) the hand id of each grasp.
        contact: (N, P) float32 contact values in [0, 1].
    """

    object_ids: tuple[str, ...]
    points: NDArray[np.float32]
    normals: NDArray[np.float32]
    grasp_object: NDArray[np.int64]
    grasp_hand: tuple[str, ...]
    contact: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.grasp_object)

    def subset(self, indices) -> ContactMapData:
        idx = np.asarray(indices, dtype=np.int64)
        return ContactMapData(self.object_ids, self.points, self.normals, self.grasp_object[idx],
                              tuple(self.grasp_hand[i] for i in idx), self.contact[idx])


@torch.no_grad()
def grasp_contact_maps(dataset: GraspDataset, indices: NDArray[np.int64], points: torch.Tensor,
                       normals: torch.Tensor, hand_points: int = HAND_POINTS) -> torch.Tensor:
    """(k,) grasps of ``dataset`` with their objects' (k, P, 3) points and normals -> (k, P) maps."""
    hand = load_hand(dataset.hand_id)
    kinematics = HandKinematics(hand, dtype=torch.float32)
    surface = hand_surface(hand, hand_points)
    out = []
    for start in range(0, len(indices), TARGET_CHUNK):
        idx = indices[start : start + TARGET_CHUNK]
        rotation = torch.as_tensor(dataset.rotation[idx], dtype=torch.float32)
        translation = torch.as_tensor(dataset.translation_m[idx], dtype=torch.float32)
        joints = torch.as_tensor(dataset.joint_angles_rad[idx], dtype=torch.float32)
        posed = posed_surface(kinematics, surface, rotation, translation, joints)
        out.append(object_contact_map(points[start : start + len(idx)], normals[start : start + len(idx)], posed))
    return torch.cat(out) if out else torch.empty(0, points.shape[1])


def build_contact_maps(datasets: Sequence[GraspDataset], pool_points: int = POOL_POINTS, seed: int = 0,
                       hand_points: int = HAND_POINTS) -> ContactMapData:
    """Targets of every grasp of ``datasets`` (any hands) on seeded object point pools.

    Object ``o``'s points are ``object_surface(o, pool_points, seed)``, so the same seed gives
    the same targets.
    """
    object_ids = tuple(sorted({o for d in datasets for o in d.object_ids}))
    surfaces = [object_surface(o, pool_points, seed=seed) for o in object_ids]
    points = np.stack([s[0] for s in surfaces]).astype(np.float32)
    normals = np.stack([s[1] for s in surfaces]).astype(np.float32)
    grasp_object, grasp_hand, contact = [], [], []
    for dataset in datasets:
        index = np.array([object_ids.index(o) for o in dataset.object_ids], dtype=np.int64)[dataset.object_index]
        order = np.arange(len(dataset))
        maps = grasp_contact_maps(dataset, order, torch.as_tensor(points[index]), torch.as_tensor(normals[index]),
                                  hand_points)
        grasp_object.append(index)
        grasp_hand.extend([dataset.hand_id] * len(dataset))
        contact.append(maps.numpy().astype(np.float32))
    return ContactMapData(object_ids, points, normals,
                          np.concatenate(grasp_object) if grasp_object else np.zeros(0, np.int64),
                          tuple(grasp_hand),
                          np.concatenate(contact) if contact else np.zeros((0, pool_points), np.float32))


def random_rotations(n: int, generator: torch.Generator) -> torch.Tensor:
    """(n, 3, 3) uniformly random rotations (QR of Gaussian matrices, sign-fixed)."""
    q, r = torch.linalg.qr(torch.randn(n, 3, 3, generator=generator))
    q = q * torch.sign(torch.diagonal(r, dim1=1, dim2=2))[:, None, :]
    flip = torch.det(q) < 0
    q[flip, :, 0] = -q[flip, :, 0]
    return q


def training_batch(data: ContactMapData, grasps: torch.Tensor, n_points: int, generator: torch.Generator,
                   rotate: bool, jitter_m: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The network input of ``grasps`` (B,): points (B, n, 3), normals (B, n, 3), targets (B, n)."""
    pool = data.points.shape[1]
    choice = torch.argsort(torch.rand(len(grasps), pool, generator=generator), dim=1)[:, :n_points]  # (B, n)
    objects = torch.as_tensor(data.grasp_object)[grasps]
    points = torch.as_tensor(data.points)[objects[:, None], choice]
    normals = torch.as_tensor(data.normals)[objects[:, None], choice]
    target = torch.as_tensor(data.contact)[grasps[:, None], choice]
    if rotate:
        rotation = random_rotations(len(grasps), generator)
        centre = points.mean(dim=1, keepdim=True)
        points = (points - centre) @ rotation.transpose(1, 2) + centre
        normals = normals @ rotation.transpose(1, 2)
    if jitter_m > 0:
        points = points + jitter_m * torch.randn(points.shape, generator=generator)
    return points, normals, target
