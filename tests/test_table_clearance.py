"""Planners that use the observed table: the clearance helper and dexonomy-style's ranking."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

import cotograsp_gym  # noqa: F401  (registers the env)
from cotograsp_gym import planners
from cotograsp_gym.planners.base import PlanRequest
from cotograsp_gym.planners.common.table_clearance import TABLE_TOLERANCE_M, into_table, table_plane


def test_into_table_at_the_tolerance():
    plane = np.array([0.0, 0.0, 1.0, -0.05])  # the table at z = -5 cm
    radii = torch.tensor([0.01])
    lowest_ok = -0.05 - TABLE_TOLERANCE_M + 1e-4  # the sphere's lowest point
    centres = torch.tensor([[[0.0, 0.0, lowest_ok + 0.01]], [[0.0, 0.0, lowest_ok - 2e-4 + 0.01]]])
    assert into_table(centres, radii, plane).tolist() == [False, True]
    assert into_table(centres, radii, None).tolist() == [False, False]


def test_table_plane_is_read_from_the_observation_only_when_shown():
    assert table_plane({"points": np.zeros((1, 3))}) is None
    np.testing.assert_allclose(table_plane({"table_plane": np.array([0, 0, 1, -0.1], np.float32)}), [0, 0, 1, -0.1], rtol=1e-6)


def _clear_share(observe_table: bool) -> float:
    """Share of dexonomy-style's Shadow grasps on the can (4 topologies x 2) whose hand
    spheres stay out of the table."""
    env = gym.make("CoToGrasp-v1", hand="shadow", objects=["primitives/can"], protocol="lift",
                   observe_table=observe_table, n_points=512).unwrapped
    planner = planners.make("dexonomy-style", hand="shadow")
    requests = []
    for topology in ("m1", "m5", "m12", "m21"):
        obs, _ = env.reset(seed=0, options={"object": "primitives/can", "topology": topology})
        requests.append(PlanRequest(obs, 0, 2))
    grasps = [g for per_request in planner.plan_unit(requests).grasps for g in per_request]
    shown = env.unwrapped._table_observation()["table_plane"]
    R = torch.as_tensor(np.stack([g.rotation for g in grasps]), dtype=torch.float32)
    t = torch.as_tensor(np.stack([g.translation_m for g in grasps]), dtype=torch.float32)
    q = torch.as_tensor(np.stack([g.joint_angles_rad for g in grasps]), dtype=torch.float32)
    centres = planner.spheres.posed(q) @ R.transpose(1, 2) + t[:, None]
    return 1.0 - into_table(centres, planner.spheres.radii, np.asarray(shown, np.float64)).float().mean().item()


def test_dexonomy_style_keeps_the_hand_out_of_an_observed_table():
    assert _clear_share(observe_table=True) > _clear_share(observe_table=False)
    assert _clear_share(observe_table=True) == 1.0


def test_cotograsp_answers_when_every_open_hand_pose_is_in_the_table():
    """A thin frame lying flat: every sampled open Allegro hand reaches into the table, and
    the planner still returns a grasp for each request (it measured 15 of 656 unanswered
    requests on the default subset before)."""
    env = gym.make("CoToGrasp-v1", hand="allegro", objects=["default/frame_01"], protocol="lift",
                   observe_table=True, n_points=2048).unwrapped
    planner = planners.make("cotograsp", hand="allegro")
    requests = []
    for topology in ("m1", "m9"):
        obs, _ = env.reset(seed=0, options={"object": "default/frame_01", "topology": topology})
        requests.append(PlanRequest(obs, 0, 1))
    assert [len(g) for g in planner.plan_unit(requests).grasps] == [1, 1]
