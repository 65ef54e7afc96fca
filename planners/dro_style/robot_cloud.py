"""The robot point cloud of DRO-Grasp: N_R points on the hand's surface, each attached to its
body with body-local coordinates, so that forward kinematics of any joint vector moves them.

DRO-Grasp (arXiv 2410.01702 Sec. III-A; ``utils/hand_model.py`` of
https://github.com/zhenyuwei2003/DRO-Grasp) samples its link point clouds on the link meshes,
drops links that never touch the object and keeps 512 points by farthest point sampling.
Here the points are the hand's ``learning`` handprint (2048 palmar points on the collision
geoms MuJoCo collides with, palm included), thinned by farthest point sampling at the
canonical configuration: the palmar side is the side that touches.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.geometry import farthest_point_sampling
from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import Handprint, load_handprint
from cotograsp_gym.hands.kinematics import HandKinematics

# DRO-Grasp utils/hand_model.py get_canonical_q: 0.75 x lower + 0.25 x upper joint limit
CANONICAL_LOWER_SHARE = 0.75
# DRO-Grasp utils/hand_model.py get_initial_q: joints at portion x lower + (1 - portion) x
# upper, portion ~ U(0.65, 0.85), for the robot cloud the network sees in training
INITIAL_LOWER_SHARE = (0.65, 0.85)
MIN_KABSCH_POINTS = 3  # ours: a rigid fit needs 3 non-collinear points; bodies with fewer follow FK


def canonical_joints(hand: HandSpec, lower_share: float = CANONICAL_LOWER_SHARE) -> NDArray[np.float64]:
    """(J,) joints at ``lower_share`` x lower + (1 - lower_share) x upper limit."""
    return lower_share * hand.joint_lower_rad + (1.0 - lower_share) * hand.joint_upper_rad


@dataclass(frozen=True, eq=False)
class RobotCloud:
    """N_R hand surface points attached to bodies.

    Attributes:
        hand: the hand.
        handprint: the N_R points as a handprint (body index, body-local points, normals).
        kinematics: FK of the hand (float32, CPU).
    """

    hand: HandSpec
    handprint: Handprint
    kinematics: HandKinematics

    @staticmethod
    def build(hand: HandSpec, n_points: int, kinematics: HandKinematics | None = None) -> RobotCloud:
        """``n_points`` of the learning handprint by FPS at the canonical configuration."""
        full = load_handprint(hand, kind="learning")
        if not 1 <= int(n_points) <= len(full):
            raise ValueError(f"robot cloud size must be in 1..{len(full)}, got {n_points!r}")
        kinematics = kinematics or HandKinematics(hand)
        q = torch.as_tensor(canonical_joints(hand)[None], dtype=kinematics.dtype)
        points, _ = kinematics.pose_handprint(q, full)
        chosen = farthest_point_sampling(points[0].double().numpy(), int(n_points), start=0)
        return RobotCloud(hand, full.subset(np.sort(chosen)), kinematics)

    def __len__(self) -> int:
        return len(self.handprint)

    @cached_property
    def body_groups(self) -> list[tuple[int, torch.Tensor]]:
        """(body index, point indices) of every body with >= MIN_KABSCH_POINTS points."""
        groups = []
        for body in np.unique(self.handprint.body_index):
            rows = np.flatnonzero(self.handprint.body_index == body)
            if len(rows) >= MIN_KABSCH_POINTS:
                groups.append((int(body), torch.as_tensor(rows, dtype=torch.long)))
        return groups

    @cached_property
    def points_body_m(self) -> torch.Tensor:
        """(N_R, 3) body-local coordinates."""
        return torch.as_tensor(self.handprint.points_body_m, dtype=self.kinematics.dtype)

    def palm_frame(self, joint_angles_rad: torch.Tensor) -> torch.Tensor:
        """(B, J) -> (B, N_R, 3) points in the palm frame."""
        return self.kinematics.pose_handprint(joint_angles_rad, self.handprint)[0]

    def posed(self, joint_angles_rad: torch.Tensor, rotation: torch.Tensor, translation_m: torch.Tensor) -> torch.Tensor:
        """Points in the object frame for palm poses (x_obj = R x_palm + t).

        Args:
            joint_angles_rad: (B, J).
            rotation: (B, 3, 3) palm orientations (columns = palm axes in the object frame).
            translation_m: (B, 3) palm positions.

        Returns:
            (B, N_R, 3).
        """
        return self.palm_frame(joint_angles_rad) @ rotation.transpose(1, 2) + translation_m[:, None, :]
