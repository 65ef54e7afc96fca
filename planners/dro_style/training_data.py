"""Training targets of the D(R, O) network from a grasp dataset.

For grasp i (palm pose R_i, t_i and joints q_i on object o_i):

- **target robot cloud** (N_R, 3): the robot cloud posed by FK at q_i and moved by (R_i, t_i)
  into the object frame;
- **object cloud** (N_O, 3): N_O points drawn (seeded) from the object's surface pool, the
  pool the env observes from;
- **D** (N_R, N_O): their Euclidean distances (DRO-Grasp ``data_utils/CMapDataset.py``:
  ``torch.cdist(robot_pc_target, object_pc)``, unclipped);
- **input robot cloud** (N_R, 3): the cloud at initial joints (portion ~ U(0.65, 0.85) of the
  way from the upper to the lower limit) and the grasp's palm orientation turned by a random
  angle <= 30 deg about an axis perpendicular to the palm-to-object direction (DRO
  ``utils/hand_model.py`` ``get_initial_q``); the network centres it.

Augmentation (ours): object cloud and grasp are rotated together by one uniform random
rotation about the object-frame origin (the objects have 64 shapes; the grasps' geometry does
not change under a rigid motion of the whole scene).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cotograsp_gym.planners.dro_style.robot_cloud import INITIAL_LOWER_SHARE, RobotCloud, canonical_joints
from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, object_surface

INITIAL_MAX_ANGLE_RAD = np.pi / 6  # DRO-Grasp utils/hand_model.py get_initial_q max_angle
FK_CHUNK = 512  # ours: grasps per FK call when posing the dataset (memory bound)


@dataclass(frozen=True)
class GraspTargets:
    """A dataset's grasps as training targets (see the module docstring).

    Attributes:
        target_palm: (N, N_R, 3) robot cloud at each grasp in the palm frame.
        rotation: (N, 3, 3) palm orientations (object frame).
        translation_m: (N, 3) palm positions.
        object_index: (N,) index into ``surfaces``.
        surfaces: per object, its surface pool (P_o, 3).
    """

    target_palm: torch.Tensor
    rotation: torch.Tensor
    translation_m: torch.Tensor
    object_index: NDArray[np.int64]
    surfaces: list[torch.Tensor]

    def __len__(self) -> int:
        return len(self.object_index)

    @staticmethod
    def build(dataset: GraspDataset, cloud: RobotCloud) -> GraspTargets:
        """Pose every grasp's robot cloud and load every object's surface pool."""
        q = torch.as_tensor(dataset.joint_angles_rad, dtype=torch.float32)
        with torch.no_grad():
            palm = torch.cat([cloud.palm_frame(q[s : s + FK_CHUNK]) for s in range(0, len(q), FK_CHUNK)]) if len(q) else torch.zeros(0, len(cloud), 3)
        surfaces = [torch.as_tensor(object_surface(o)[0], dtype=torch.float32) for o in dataset.object_ids]
        return GraspTargets(palm, torch.as_tensor(dataset.rotation, dtype=torch.float32),
                            torch.as_tensor(dataset.translation_m, dtype=torch.float32),
                            dataset.object_index.astype(np.int64), surfaces)


@dataclass(frozen=True)
class Batch:
    """One training batch (B grasps).

    Attributes:
        robot_pc: (B, N_R, 3) input robot clouds (initial joints, perturbed orientation).
        object_pc: (B, N_O, 3) object clouds.
        target_pc: (B, N_R, 3) robot clouds at the grasps.
        distances_m: (B, N_R, N_O) D(R, O) targets.
    """

    robot_pc: torch.Tensor
    object_pc: torch.Tensor
    target_pc: torch.Tensor
    distances_m: torch.Tensor


def random_rotations(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """(n, 3, 3) uniform random rotations."""
    return Rotation.random(n, random_state=rng).as_matrix() if n else np.zeros((0, 3, 3))


def perturbed_orientations(rotation: NDArray[np.float64], translation_m: NDArray[np.float64],
                           rng: np.random.Generator, max_angle_rad: float = INITIAL_MAX_ANGLE_RAD) -> NDArray[np.float64]:
    """(B, 3, 3) palm orientations turned by U(0, max_angle) about a random axis
    perpendicular to the palm-to-object-origin direction (DRO ``get_initial_q``)."""
    direction = -translation_m / np.linalg.norm(translation_m, axis=1, keepdims=True).clip(1e-9)
    axis = rng.normal(size=translation_m.shape)
    axis -= (axis * direction).sum(axis=1, keepdims=True) * direction
    axis /= np.linalg.norm(axis, axis=1, keepdims=True).clip(1e-9)
    angle = rng.uniform(0.0, max_angle_rad, size=(len(axis), 1))
    return Rotation.from_rotvec(axis * angle).as_matrix() @ rotation


def initial_joints(cloud: RobotCloud, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """(n, J) DRO's initial joints: lower-limit share ~ U(0.65, 0.85)."""
    shares = rng.uniform(*INITIAL_LOWER_SHARE, size=n)
    return np.stack([canonical_joints(cloud.hand, s) for s in shares]) if n else np.zeros((0, cloud.hand.n_joints))


def make_batch(targets: GraspTargets, indices: NDArray[np.int64], cloud: RobotCloud, n_object_points: int,
               rng: np.random.Generator, augment: bool = True) -> Batch:
    """The batch of grasps ``indices`` (object points, perturbations and rotations from ``rng``)."""
    b = len(indices)
    spin = random_rotations(b, rng) if augment else np.repeat(np.eye(3)[None], b, axis=0)
    spin_t = torch.as_tensor(spin, dtype=torch.float32)
    rotation = spin_t @ targets.rotation[indices]
    translation = (spin_t @ targets.translation_m[indices][..., None])[..., 0]
    target_pc = targets.target_palm[indices] @ rotation.transpose(1, 2) + translation[:, None, :]
    objects = []
    for k, i in enumerate(indices):
        pool = targets.surfaces[targets.object_index[i]]
        chosen = rng.choice(len(pool), size=n_object_points, replace=len(pool) < n_object_points)
        objects.append(pool[chosen] @ spin_t[k].T)
    object_pc = torch.stack(objects)
    start = perturbed_orientations(rotation.double().numpy(), translation.double().numpy(), rng)
    q0 = torch.as_tensor(initial_joints(cloud, b, rng), dtype=torch.float32)
    with torch.no_grad():
        robot_pc = cloud.palm_frame(q0) @ torch.as_tensor(start, dtype=torch.float32).transpose(1, 2)
    return Batch(robot_pc, object_pc, target_pc, torch.cdist(target_pc, object_pc))
