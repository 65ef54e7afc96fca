"""The hand surface points whose aligned distance to the object makes a contact map.

GenDexGrasp samples points over each link's whole surface (``get_surface_points_new`` of its
hand model). Ours are the first ``HAND_POINTS`` points of the hand's ``learning`` handprint
(docs/sources.md#ref-handprint): palmar points on the collision geoms, in farthest-point
order, so any prefix is itself well spread. The back of the hand is left out: DFC grasps
touch with the palmar side, and fewer points keep the fitting within the speed budget.
"""

from __future__ import annotations

import numpy as np
import torch

from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import Handprint, load_handprint
from cotograsp_gym.hands.kinematics import HandKinematics

# ours: 512 of the 2048 FPS-ordered learning points (about 6 mm apart on Shadow's palmar side);
# the same count makes the training maps and the fitting maps (README, "Choosing the defaults")
HAND_POINTS = 512


def hand_surface(hand: HandSpec, n_points: int = HAND_POINTS) -> Handprint:
    """The first ``n_points`` points of the hand's learning handprint (FPS order).

    Raises:
        ValueError: ``n_points`` outside 1..(handprint size).
    """
    handprint = load_handprint(hand, kind="learning")
    if not 1 <= int(n_points) <= len(handprint):
        raise ValueError(f"n_points must be in 1..{len(handprint)}, got {n_points!r}")
    return handprint.subset(np.arange(int(n_points)))


def posed_surface(kinematics: HandKinematics, surface: Handprint, rotation: torch.Tensor,
                  translation_m: torch.Tensor, joint_angles_rad: torch.Tensor) -> torch.Tensor:
    """Surface points of posed hands in the object frame.

    Args:
        kinematics: the hand's forward kinematics.
        surface: the points (:func:`hand_surface`).
        rotation: (B, 3, 3) palm orientations (columns = palm axes, object frame).
        translation_m: (B, 3) palm positions.
        joint_angles_rad: (B, J).

    Returns:
        (B, M, 3) points (m), differentiable in all three pose inputs.
    """
    palm, _ = kinematics.pose_handprint(joint_angles_rad, surface)
    return palm @ rotation.transpose(1, 2) + translation_m[:, None, :]
