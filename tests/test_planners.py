"""Planner protocol and registry."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.base import as_plan_result


def test_registry_lists_and_rejects_names():
    assert {"random", "template"} <= set(planners.available())
    with pytest.raises(planners.UnknownPlannerError, match="did you mean 'random'"):
        planners.make("randm")


@pytest.fixture(scope="module")
def observations() -> dict:
    """One observation per hand (requested topology m3, in both libraries)."""
    out = {}
    for hand in ("shadow", "allegro"):
        env = CoToGraspEnv(hand=hand, objects="primitives/box_5cm")
        out[hand] = (env.hand, env.reset(seed=0, options={"topology": "m3"})[0])
    return out


@pytest.mark.parametrize("hand_id", ["shadow", pytest.param("allegro", marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", planners.available())
def test_planner_contract(name, hand_id, observations):
    """Every registered planner: n grasps of the hand's shape inside its joint limits, the
    same (R, t, q) for the same seed, other grasps for another seed and within one call.
    Allegro is in the slow set (about a minute more: dfc, goag and cotograsp optimise)."""
    if not planners.planner_class(name).supports(hand_id):
        pytest.skip(f"{name} does not support {hand_id} as installed (e.g. no checkpoint for it)")
    hand, obs = observations[hand_id]
    planner = planners.make(name, hand=hand_id)
    assert isinstance(planner.conditioned, bool)
    grasps = as_plan_result(planner.plan(obs, n=2, seed=7)).grasps
    assert len(grasps) == 2 and all(isinstance(g, Grasp) for g in grasps)
    for grasp in grasps:  # float32 round-off of a limit (dfc clips in torch float32) is allowed
        q = grasp.joint_angles_rad
        assert q.shape == (hand.n_joints,)
        assert np.all(q >= hand.joint_lower_rad - 1e-6) and np.all(q <= hand.joint_upper_rad + 1e-6)
    assert not grasps[0].allclose(grasps[1], atol=1e-9)  # two grasps, not one twice
    again = as_plan_result(planner.plan(obs, n=2, seed=7)).grasps
    for a, b in zip(grasps, again):  # R, t and q all equal, bit for bit
        np.testing.assert_array_equal(a.rotation, b.rotation)
        np.testing.assert_array_equal(a.translation_m, b.translation_m)
        np.testing.assert_array_equal(a.joint_angles_rad, b.joint_angles_rad)
    other = as_plan_result(planner.plan(obs, n=1, seed=8)).grasps[0]
    assert not np.allclose(other.rotation, grasps[0].rotation) or not np.allclose(other.translation_m, grasps[0].translation_m)


@pytest.mark.parametrize("name", ["random", "template"])
def test_predict_gives_an_action_in_the_box(name, hand_id, observations):
    _, obs = observations[hand_id]
    env = CoToGraspEnv(hand=hand_id, objects="primitives/box_5cm")
    action, state = planners.make(name, hand=hand_id).predict(obs)
    assert env.action_space.contains(action) and state is None


@pytest.mark.parametrize("topology", ["m1", "m3", "m21"])
def test_template_planner_follows_the_requested_digits(topology):
    """The requested template's digits close along the sweep until contact; every other digit
    is tucked away (fully closed) or left open, never half closed; the grasp sits on the
    object (not in it) and touches it with a requested digit."""
    env = CoToGraspEnv(hand="shadow", objects="primitives/ball_7cm")
    planner = planners.make("template", hand="shadow")
    joint_digit, _, zone_digit = planner._digits
    requested = {zone_digit[z] for z in env.hand.library[topology] if zone_digit.get(z, -1) >= 0}
    open_q = env.hand.pose("open")
    direction = env.hand.closing_direction
    closed_q = np.where(direction > 0, env.hand.joint_upper_rad, np.where(direction < 0, env.hand.joint_lower_rad, open_q))
    moving = closed_q != open_q
    for seed in range(2):
        obs, _ = env.reset(seed=seed, options={"topology": topology})
        grasp = planner.plan(obs, seed=seed)[0]
        share = (grasp.joint_angles_rad - open_q)[moving] / (closed_q - open_q)[moving]
        for digit in np.unique(joint_digit):
            along = share[joint_digit[moving] == digit]
            assert np.ptp(along) < 1e-9, (digit, along)  # one sweep step per digit
            step = along[0] * 16
            assert abs(step - round(step)) < 1e-9
            if digit not in requested:
                assert round(step) in (0, 16), (topology, digit, step)
        info = env.score(grasp)
        assert info["penetration_m"] <= 0.01  # placed on, not in, the object
        touched = {zone_digit.get(z) for z in info["achieved_zones_pre"]}
        assert touched & requested, (topology, touched, requested)
