"""Shared differentiable geometry of the optimising planners."""

from __future__ import annotations

import numpy as np
import torch

from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.hands.self_collision import SelfCollisionChecker
from cotograsp_gym.objects import get_object
from cotograsp_gym.planners.common.hand_geometry import (
    HandSpheres,
    PointCloudSDF,
    joint_limit_energy,
    rotation_from_6d_torch,
)


def test_point_cloud_sdf_matches_the_exact_sdf_near_the_surface():
    obj = get_object("primitives/box_5cm")
    points, normals = obj.surface_pool
    sdf = PointCloudSDF(points, normals)
    rng = np.random.default_rng(0)
    query = points[:500] + rng.normal(scale=0.004, size=(500, 3))
    estimate = sdf(torch.tensor(query, dtype=torch.float32)).numpy()
    exact = obj.signed_distance_m(query)
    assert np.median(np.abs(estimate - exact)) < 5e-4


def test_self_penetration_is_zero_at_free_poses_and_positive_at_colliding_ones(hand_id):
    kinematics = HandKinematics(hand_id)
    spheres = HandSpheres(kinematics)
    hand = kinematics.hand
    checker = SelfCollisionChecker(hand)
    rng = np.random.default_rng(1)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(200, hand.n_joints))
    free = checker.is_free(q)
    energy = spheres.self_penetration(spheres.posed(torch.tensor(q, dtype=torch.float32))).numpy()
    assert np.mean(energy[free] < 1e-3) > 0.9
    assert np.mean(energy[~free] > 1e-4) > 0.6
    for pose in ("open", "canonical", "opt_start"):
        assert float(spheres.self_penetration(spheres.posed(torch.tensor(hand.pose(pose)[None], dtype=torch.float32)))) == 0.0


def test_joint_limit_energy_and_rotation_6d():
    lower, upper = torch.zeros(3), torch.ones(3)
    q = torch.tensor([[0.5, 1.5, -0.25]])
    assert torch.allclose(joint_limit_energy(q, lower, upper), torch.tensor([0.75]))
    sixd = torch.randn(10, 6, dtype=torch.float64)
    rotation = rotation_from_6d_torch(sixd)
    eye = torch.eye(3, dtype=torch.float64).expand(10, 3, 3)
    assert torch.allclose(rotation.transpose(1, 2) @ rotation, eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(rotation), torch.ones(10, dtype=torch.float64))
