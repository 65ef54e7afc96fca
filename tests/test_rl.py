"""RL fine-tuning of the optimiser step (planners.rl): env API, vectorisation, a tiny PPO run,
the weights-only policy round trip and the cotograsp-rl planner. Tiny budgets throughout."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym

import cotograsp_gym  # noqa: F401
import planners
from planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from planners.rl.evaluate import sign_test_p, summarise, wilson
from planners.rl.refine_env import N_ACTION, action_to_scales
from planners.rl.stepper import SteppedOptimiser
from planners.rl.train import ENV_ID

SMALL = {"objects": ["primitives/box_5cm"], "n_points": 256}


@pytest.fixture(scope="module")
def env():
    e = gym.make("CoToGraspRefine-v0", **SMALL)
    yield e
    e.close()


def test_env_checkers(env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)


def test_zero_action_is_the_plain_optimiser(env):
    env.reset(seed=3)
    u = env.unwrapped
    terminated, steps = False, 0
    while not terminated:
        _, reward, terminated, truncated, info = env.step(np.zeros(N_ACTION, dtype=np.float32))
        assert np.isfinite(reward) and not truncated
        steps += 1
    assert steps == u.max_steps == 15
    assert {"is_success", "tversky", "topology_match", "final_energy"} <= set(info)
    p, obs = u.proposal, u.inner._observation
    plain = JointOptimiser(u.hand, OptimiserConfig(clones=1)).optimise(
        p.rotation[None], p.translation[None], obs["points"], obs["normals"], [(p.target_points, p.target_zones)])
    np.testing.assert_array_equal(plain.joint_angles_rad[0], u.final_grasp.joint_angles_rad)


def test_stepper_with_two_clones_matches_optimise(env):
    env.reset(seed=4)
    u = env.unwrapped
    p, obs = u.proposal, u.inner._observation
    base = JointOptimiser(u.hand, OptimiserConfig(iterations=12))
    args = (np.stack([p.rotation] * 2), np.stack([p.translation] * 2), obs["points"], obs["normals"],
            [(p.target_points, p.target_zones)] * 2)
    stepper = SteppedOptimiser(base, *args)
    while not stepper.done:
        stepper.run(5)
    np.testing.assert_allclose(stepper.result().joint_angles_rad, base.optimise(*args).joint_angles_rad, atol=1e-6)


def test_action_scales_are_bounded():
    w, lr = action_to_scales(np.array([[1, -1, 0, 5, -5, 1]], dtype=np.float32))
    np.testing.assert_allclose(w[0], [4, 0.25, 1, 4, 0.25])
    np.testing.assert_allclose(lr, [2.0])


def test_subproc_vec_env_steps():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": "forkserver"}, env_kwargs={**SMALL, "render_mode": None})
    try:
        obs = vec.reset()
        assert obs.shape == (2,) + vec.observation_space.shape
        dones_seen = 0
        for _ in range(16):  # one full episode (15 steps) and an auto-reset
            obs, rewards, dones, _ = vec.step(np.zeros((2, N_ACTION), dtype=np.float32))
            assert np.all(np.isfinite(rewards))
            dones_seen += int(dones.sum())
        assert dones_seen == 2
    finally:
        vec.close()


def test_train_smoke_and_planner(tmp_path):
    from planners.rl import train

    out = tmp_path / "run"
    assert train.main(["--algo", "ppo", "--timesteps", "16", "--n-envs", "1", "--vec", "dummy",
                       "--n-steps", "16", "--out", str(out)]) == 0
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata["timesteps"] >= 16 and metadata["algo"] == "ppo" and (out / "model.zip").exists()
    planner = planners.make("cotograsp-rl", hand="shadow", policy=out / "policy.pt")
    e = gym.make("CoToGrasp-v0", **SMALL)
    obs, _ = e.reset(seed=0)
    first = planner.plan(obs, n=2, seed=1)
    again = planner.plan(obs, n=2, seed=1)
    assert len(first) == 2
    np.testing.assert_array_equal(first[0].joint_angles_rad, again[0].joint_angles_rad)
    plain = planners.make("cotograsp-rl", hand="shadow", policy="plain").plan(obs, n=1, seed=1)
    assert plain[0].joint_angles_rad.shape == (22,)
    assert e.unwrapped.step_grasp(first[0])[4]["object"] == "primitives/box_5cm"


def test_registered():
    assert "cotograsp-rl" in planners.available()
    assert "CoToGraspRefine-v0" in gym.registry


def test_statistics():
    lo, hi = wilson(5, 10)
    assert 0.23 < lo < 0.24 and 0.76 < hi < 0.77
    assert wilson(0, 10)[0] == 0.0
    assert sign_test_p(0, 0) == 1.0 and sign_test_p(0, 6) == pytest.approx(2 / 64)
    records = [{"object": "o", "topology": "m1", "seed": 0, "controller": c, "is_success": s, "topology_match": m,
                "tversky": 0.5, "final_energy_total": 0.1} for c, s, m in (("plain", True, False), ("rl", True, True))]
    summary = summarise(records)
    assert summary["rl"]["TC"] == 1.0 and summary["plain"]["TC"] == 0.0
    assert summary["paired"]["topology_match"] == {"rl_only": 1, "plain_only": 0, "p_sign_test": 1.0}


def test_cotograsp_proposals_are_the_planners_checked_candidate():
    from planners.cotograsp.planner import CoToGraspPlanner
    from planners.rl.proposals import CoToGraspProposals

    planner = CoToGraspPlanner("shadow", max_rounds=2)
    source = CoToGraspProposals("shadow", planner=planner)
    normals = np.random.default_rng(0).normal(size=(1024, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    obs = {"points": normals * 0.035, "normals": normals, "extent": np.full(3, 0.035)}
    first = source.propose(obs, "m12", np.random.default_rng(3))
    again = source.propose(obs, "m12", np.random.default_rng(3))
    assert np.allclose(first.rotation, again.rotation) and np.allclose(first.target_points, again.target_points)
    assert np.allclose(first.rotation @ first.rotation.T, np.eye(3), atol=1e-5)
    assert len(first.target_points) == len(first.target_zones) > 0
    template = set(planner.hand.template_zones("m12"))
    # the targets are the W points of the map that carry the template's zones
    assert set(first.target_zones.tolist()) <= template
