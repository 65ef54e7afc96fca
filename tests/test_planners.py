"""Planner protocol and registry."""

from __future__ import annotations

import numpy as np
import pytest

import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp


def test_registry_lists_and_rejects_names():
    assert {"random", "template"} <= set(planners.available())
    with pytest.raises(planners.UnknownPlannerError, match="did you mean 'random'"):
        planners.make("randm")


@pytest.mark.parametrize("name", ["random", "template"])
def test_planner_meets_the_protocol(name, hand_id):
    env = CoToGraspEnv(hand=hand_id, objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    planner = planners.make(name, hand=hand_id)
    assert isinstance(planner.conditioned, bool)
    grasps = planner.plan(obs, n=2, seed=7)
    assert len(grasps) == 2 and all(isinstance(g, Grasp) for g in grasps)
    for grasp in grasps:
        q = grasp.joint_angles_rad
        assert q.shape == (env.hand.n_joints,)
        assert np.all(q >= env.hand.joint_lower_rad - 1e-9) and np.all(q <= env.hand.joint_upper_rad + 1e-9)
    again = planner.plan(obs, n=2, seed=7)
    assert all(a.allclose(b, atol=0.0) for a, b in zip(grasps, again))  # seeded
    action, state = planner.predict(obs)
    assert env.action_space.contains(action) and state is None


def test_template_planner_follows_the_requested_digits():
    env = CoToGraspEnv(hand="shadow", objects="primitives/ball_7cm")
    planner = planners.make("template", hand="shadow")
    obs, _ = env.reset(seed=0, options={"topology": "m21"})
    info = env.score(planner.plan(obs, seed=0)[0])
    assert info["penetration_m"] <= 0.01  # placed on, not in, the object
    assert len(info["achieved_zones_pre"]) >= 2  # the palm grasp touches at several zones
