"""RL fine-tuning of the optimiser step (cotograsp_gym.planners.rl): env API, vectorisation, a tiny PPO run,
the weights-only policy round trip and the cotograsp-rl-step planner. Tiny budgets throughout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gymnasium as gym

import cotograsp_gym  # noqa: F401
from cotograsp_gym import planners
from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.rl.evaluate import sign_test_p, summarise, wilson
from cotograsp_gym.planners.rl.refine_env import (
    N_ACTION,
    N_ACTION_PRESS,
    PRESS_STEP_RAD,
    action_to_press_rad,
    action_to_scales,
)
from cotograsp_gym.planners.rl.stepper import SteppedOptimiser, joints_moving_zones, press_mask
from cotograsp_gym.planners.rl.train import ENV_ID

SMALL = {"objects": ["primitives/box_5cm"], "n_points": 256}


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, **SMALL)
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
        _, reward, terminated, truncated, info = env.step(np.zeros(N_ACTION_PRESS, dtype=np.float32))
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
    assert N_ACTION == 6 and N_ACTION_PRESS == 7
    np.testing.assert_allclose(action_to_press_rad(np.array([[0, 0, 0, 0, 0, 0, 3.0], [0, 0, 0, 0, 0, 0, -0.5]])),
                               [PRESS_STEP_RAD, -0.5 * PRESS_STEP_RAD])
    np.testing.assert_array_equal(action_to_press_rad(np.zeros((2, 6))), [0.0, 0.0])


def test_press_mask_follows_the_kinematic_tree():
    opt = JointOptimiser("shadow", OptimiserConfig(clones=1))
    names = opt.hand.joint_names
    drives = joints_moving_zones(opt)
    zone = {z.name: z.index for z in opt.hand.zones}
    # the index fingertip zone is moved by every index joint and by no other finger's joint
    moving = {names[j] for j in np.nonzero(drives[:, zone["index_distal_radial"]])[0]}
    assert moving == {"robot0:FFJ3", "robot0:FFJ2", "robot0:FFJ1", "robot0:FFJ0"}
    assert not drives[:, zone["palm_proximal"]][[names.index("robot0:FFJ2"), names.index("robot0:THJ0")]].any()
    mask = press_mask(opt, [[zone["index_distal_radial"]], [zone["thumb_distal"], zone["middle_distal_ulnar"]]])
    assert {names[j] for j in np.nonzero(mask[0])[0]} == {"robot0:FFJ2", "robot0:FFJ1", "robot0:FFJ0"}  # no abduction J3
    assert {names[j] for j in np.nonzero(mask[1])[0]} == {"robot0:MFJ2", "robot0:MFJ1", "robot0:MFJ0", "robot0:THJ3",
                                                         "robot0:THJ2", "robot0:THJ0"}


def test_press_shifts_only_the_masked_joints_along_closing(env):
    env.reset(seed=5)
    u = env.unwrapped
    stepper = u._stepper
    before = stepper.joints(clamp=False).numpy().copy()
    mask = u._press_mask
    assert mask.shape == (1, u.hand.n_joints) and mask.any() and not mask.all()
    stepper.press(np.array([0.02]), mask)
    delta = stepper.joints(clamp=False).numpy() - before
    np.testing.assert_allclose(delta[0], 0.02 * u.hand.closing_direction * mask[0], atol=1e-6)


def test_press_action_changes_the_grasp_and_is_bounded(env):
    """A full positive press episode closes the contact joints (relative to the plain run) by at
    most 15 steps x PRESS_STEP_RAD, and leaves the other joints' press shift at zero."""
    grasps = {}
    for press in (0.0, 1.0):
        env.reset(seed=6)
        terminated = False
        action = np.zeros(N_ACTION_PRESS, dtype=np.float32)
        action[-1] = press
        while not terminated:
            _, _, terminated, _, _ = env.step(action)
        grasps[press] = env.unwrapped.final_grasp.joint_angles_rad
    mask = env.unwrapped._press_mask[0]
    closing = env.unwrapped.hand.closing_direction
    moved = (grasps[1.0] - grasps[0.0]) * closing
    assert moved[mask].max() > 0.0
    assert moved[mask].max() <= 15 * PRESS_STEP_RAD + 1e-6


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
            obs, rewards, dones, _ = vec.step(np.zeros((2, N_ACTION_PRESS), dtype=np.float32))
            assert np.all(np.isfinite(rewards))
            dones_seen += int(dones.sum())
        assert dones_seen == 2
    finally:
        vec.close()


def test_train_smoke_and_planner(tmp_path):
    from cotograsp_gym.planners.rl import train

    out = tmp_path / "run"
    assert train.main(["--algo", "ppo", "--timesteps", "16", "--n-envs", "1", "--vec", "dummy",
                       "--n-steps", "16", "--out", str(out)]) == 0
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata["timesteps"] >= 16 and metadata["algo"] == "ppo" and (out / "model.zip").exists()
    planner = planners.make("cotograsp-rl-step", hand="shadow", policy=out / "policy.pt")
    e = gym.make("CoToGrasp-v1", **SMALL)
    obs, _ = e.reset(seed=0)
    first = planner.plan(obs, n=2, seed=1).grasps
    again = planner.plan(obs, n=2, seed=1).grasps
    assert len(first) == 2
    np.testing.assert_array_equal(first[0].joint_angles_rad, again[0].joint_angles_rad)
    assert metadata["env_kwargs"]["press"] is True and metadata["action_dim"] == N_ACTION_PRESS
    plain = planners.make("cotograsp-rl-step", hand="shadow", policy="plain").plan(obs, n=1, seed=1).grasps
    assert plain[0].joint_angles_rad.shape == (22,)
    assert e.unwrapped.step_grasp(first[0])[4]["object"] == "primitives/box_5cm"


def test_registered():
    assert {"cotograsp-rl", "cotograsp-rl-step"} <= set(planners.available())
    assert ENV_ID == "cotograsp_gym.planners.rl:CoToGraspRefine-v0" and "CoToGraspRefine-v0" in gym.registry


def test_refine_env_is_registered_by_planners_rl_not_by_cotograsp_gym():
    code = ("import gymnasium, cotograsp_gym\n"
            "before = 'CoToGraspRefine-v0' in gymnasium.registry\n"
            "env = gymnasium.make('cotograsp_gym.planners.rl:CoToGraspRefine-v0', hand='shadow', objects=['primitives/box_5cm'])\n"
            "print(before, type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(__file__).resolve().parent.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "CoToGraspRefineEnv"]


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
    from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner
    from cotograsp_gym.planners.rl.proposals import CoToGraspProposals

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


def test_six_dimensional_policies_still_load():
    """The first committed policies (no press dimension) load and refine with 6-D actions."""
    from cotograsp_gym.planners.rl.planner import CHECKPOINTS, load_policy, refine
    from cotograsp_gym.planners.rl.proposals import TemplateProposals

    e = gym.make("CoToGrasp-v1", **SMALL)
    obs, _ = e.reset(seed=2)
    policy, metadata = load_policy(CHECKPOINTS / "shadow_cotograsp_starts" / "policy.pt", e.unwrapped.hand)
    assert metadata["action_dim"] == N_ACTION and policy.action_space.shape == (N_ACTION,)
    proposal = TemplateProposals(e.unwrapped.hand).propose(obs, "m1", np.random.default_rng(0))
    grasps, stats = refine(JointOptimiser(e.unwrapped.hand, OptimiserConfig(clones=1)), obs, [proposal], policy)
    assert stats["actions"].shape == (15, 1, N_ACTION) and grasps[0].joint_angles_rad.shape == (22,)


def test_reward_weights_argument():
    from cotograsp_gym.planners.rl.train import parse_reward_weights

    assert parse_reward_weights(["match=2", "topology=0.5"]) == {"match": 2.0, "topology": 0.5}
    assert parse_reward_weights(None) is None
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_reward_weights(["match"])
    with pytest.raises(ValueError, match="unknown reward weights"):
        parse_reward_weights(["speed=1"])


def test_headroom_summary_counts_oracle_and_jitter():
    from cotograsp_gym.planners.rl.headroom import CONSTANT_ACTIONS, ConstantController, summarise

    assert CONSTANT_ACTIONS["plain"] == (0,) * N_ACTION_PRESS and all(len(a) == N_ACTION_PRESS for a in CONSTANT_ACTIONS.values())
    action, _ = ConstantController(CONSTANT_ACTIONS["press_0.05"]).predict(np.zeros((3, 5)))
    assert action.shape == (3, N_ACTION_PRESS) and np.allclose(action[:, -1], 1 / 3)

    def rec(case, controller, ok, match):
        return {"object": "o", "topology": f"m{case}", "seed": 0, "controller": controller, "is_success": ok,
                "topology_match": match, "tversky": 0.0, "topology_label": "none"}

    records = [rec(1, "plain", False, False), rec(1, "lr_x2", True, True), rec(1, "jitter_0", True, False),
               rec(2, "plain", True, False), rec(2, "lr_x2", False, False), rec(2, "jitter_0", False, False),
               rec(3, "plain", True, True)]  # case 3 is incomplete: left out
    s = summarise(records)
    assert s["n_cases"] == 2
    assert s["controllers"]["plain"]["SR"]["k"] == 1 and s["controllers"]["lr_x2"]["TC"]["k"] == 1
    assert s["oracle_constant"]["SR"]["k"] == 2 and s["oracle_constant"]["TC"]["k"] == 1
    assert s["union_jitter"]["SR"]["k"] == 2 and s["union_jitter"]["TC"]["k"] == 0


def test_headroom_script_runs_one_case(tmp_path):
    from cotograsp_gym.planners.rl import headroom

    out = tmp_path / "hr"
    assert headroom.main(["--hand", "allegro", "--objects", "primitives/box_5cm", "--topologies", "m1",
                          "--proposals", "template", "--out", str(out)]) == 0
    lines = (out / "records.jsonl").read_text().splitlines()
    assert len(lines) == 2 * len(headroom.CONSTANT_ACTIONS) - 1
    assert json.loads((out / "summary.json").read_text())["n_cases"] == 1
    with pytest.raises(SystemExit):
        headroom.main(["--hand", "allegro", "--topologies", "m99", "--out", str(out)])


def test_failing_proposal_source_falls_back_to_the_template():
    class NoPose:
        def propose(self, obs, topology, rng):
            raise RuntimeError("no pose")

    e = gym.make(ENV_ID, proposals=NoPose(), **SMALL)
    try:
        _, info = e.reset(seed=0)
        assert info["proposal_fallback"] is True
        assert len(e.unwrapped.proposal.target_points) > 0
    finally:
        e.close()
    _, info = gym.make(ENV_ID, **SMALL).reset(seed=0)
    assert info["proposal_fallback"] is False
