"""The residual refinement action (cotograsp_gym.planners.rl.residual: palm pose, per-digit closing and squeeze)
and the batched refinement VecEnv (cotograsp_gym.planners.rl.vec_env). Tiny budgets: one object,
256 points, template starts."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.rl.headroom import RowController, residual_candidates, summarise_channels
from cotograsp_gym.planners.rl.refine_env import N_ACTION_PRESS, CoToGraspRefineEnv
from cotograsp_gym.planners.rl.residual import (
    DIGIT_STEP_RAD,
    PALM_SLICE,
    PALM_STEP_M,
    PALM_STEP_RAD,
    ResidualAction,
    check_actions,
    n_residual_action,
)
from cotograsp_gym.planners.rl.stepper import SteppedOptimiser, joints_moving_zones

SMALL = {"objects": ["primitives/box_5cm"], "n_points": 256}


@pytest.fixture(scope="module")
def shadow():
    return load_hand("shadow")


@pytest.fixture(scope="module")
def case(shadow):
    """An inner env reset to one case, the plain optimiser and one template proposal."""
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.rl.proposals import TemplateProposals

    env = CoToGraspEnv(hand="shadow", **SMALL)
    obs, _ = env.reset(seed=3, options={"object": "primitives/box_5cm", "topology": "m6"})
    proposal = TemplateProposals(shadow).propose(obs, "m6", np.random.default_rng(0))
    yield env, obs, proposal, JointOptimiser(shadow, OptimiserConfig(clones=1))
    env.close()


@pytest.fixture(scope="module")
def residual_env():
    env = CoToGraspRefineEnv(residual=True, **SMALL)
    yield env
    env.close()


def test_digits_come_from_the_kinematic_tree():
    for hand_id, n_digits in (("shadow", 5), ("allegro", 4)):
        hand = load_hand(hand_id)
        joints = [j for group in hand.digits.values() for j in group]
        assert len(hand.digits) == n_digits
        assert sorted(joints) == list(range(hand.n_joints))  # every joint in exactly one digit
        assert ResidualAction(hand).n_action == n_residual_action(n_digits) == N_ACTION_PRESS + 6 + 2 * n_digits


def test_bad_actions_name_the_value_and_the_range():
    n = n_residual_action(5)
    a = np.zeros(n)
    a[3] = np.nan
    with pytest.raises(ValueError, match=r"action\[0, 3\] = nan is outside the valid range \[-1, 1\]"):
        check_actions(a, n)
    a[3] = 1.5
    with pytest.raises(ValueError, match=r"= 1.5 is outside the valid range \[-1, 1\]"):
        check_actions(a, n)
    with pytest.raises(ValueError, match=f"{n} entries per row"):
        check_actions(np.zeros(n + 1), n)
    a[3] = 1.0 + 1e-7  # float noise is clipped
    assert check_actions(a, n).max() == 1.0


def test_env_refuses_bad_actions(residual_env):
    env = residual_env
    env.reset(seed=0)
    a = np.zeros(env.n_action)
    a[PALM_SLICE.start] = np.inf
    with pytest.raises(ValueError, match="outside the valid range"):
        env.step(a)


def test_zero_action_is_the_plain_optimiser(case):
    from cotograsp_gym.planners.rl.planner import refine

    env, obs, proposal, optimiser = case
    residual = ResidualAction(optimiser.hand)
    plain, _ = refine(optimiser, obs, [proposal], None)
    zero, stats = refine(optimiser, obs, [proposal], RowController(np.zeros((1, residual.n_action))),
                         shake=env.shake_test(env.current_object))
    assert np.array_equal(plain[0].joint_angles_rad, zero[0].joint_angles_rad)
    assert np.array_equal(plain[0].rotation, zero[0].rotation) and np.array_equal(plain[0].translation_m, zero[0].translation_m)
    assert not zero[0].has_planner_targets  # the protocol's own squeeze
    assert stats["actions"].shape == (15, 1, residual.n_action)


def test_zero_action_env_equals_the_press_env(residual_env):
    """The residual env at a = 0 gives the 7-D env's episode (same seed): rewards and verdict."""
    runs = []
    press_env = CoToGraspRefineEnv(**SMALL)
    for env in (press_env, residual_env):
        env.reset(seed=5)
        rewards, done = [], False
        while not done:
            _, r, done, _, info = env.step(np.zeros(env.n_action, dtype=np.float32))
            rewards.append(r)
        runs.append((rewards, info["is_success"], info["tversky"], env.final_grasp.joint_angles_rad))
    press_env.close()
    assert runs[0][0] == runs[1][0] and runs[0][1:3] == runs[1][1:3]
    assert np.array_equal(runs[0][3], runs[1][3])


def test_palm_move_keeps_targets_on_the_object_and_is_bounded(case):
    _, obs, proposal, optimiser = case
    stepper = SteppedOptimiser(optimiser, proposal.rotation[None], proposal.translation[None], obs["points"], obs["normals"],
                               [(proposal.target_points, proposal.target_zones)], clones=1)
    in_object = lambda: np.einsum("ij,kj->ki", stepper.rotations[0], stepper.batch.targets[0].double().numpy()) + stepper.translations[0]
    before = in_object()
    residual = ResidualAction(optimiser.hand)
    action = np.zeros((1, residual.n_action))
    action[0, PALM_SLICE] = 1.0  # the largest move on every axis
    for _ in range(15):
        residual.apply_step(stepper, action)
    assert np.abs(in_object() - before).max() < 1e-6  # float32 targets
    moved_palm_frame = proposal.rotation.T @ (stepper.translations[0] - proposal.translation)
    assert np.linalg.norm(moved_palm_frame) <= 15 * PALM_STEP_M * np.sqrt(3) + 1e-9
    relative = proposal.rotation.T @ stepper.rotations[0]
    angle = np.arccos(np.clip((np.trace(relative) - 1) / 2, -1, 1))
    assert angle == pytest.approx(15 * PALM_STEP_RAD * np.sqrt(3), rel=1e-6)  # one axis (1, 1, 1) throughout


def test_digit_offsets_move_only_that_digits_closing_joints(case):
    _, obs, proposal, optimiser = case
    hand = optimiser.hand
    stepper = SteppedOptimiser(optimiser, proposal.rotation[None], proposal.translation[None], obs["points"], obs["normals"],
                               [(proposal.target_points, proposal.target_zones)], clones=1)
    residual = ResidualAction(hand)
    q0 = stepper.joints(clamp=False).double().numpy()[0]
    action = np.zeros((1, residual.n_action))
    action[0, residual.digit_slice.start] = -1.0  # open the first digit by one step
    residual.apply_step(stepper, action)
    delta = stepper.joints(clamp=False).double().numpy()[0] - q0
    first = next(iter(hand.digits.values()))
    expected = np.zeros(hand.n_joints)
    expected[list(first)] = -DIGIT_STEP_RAD * hand.closing_direction[list(first)]
    assert np.allclose(delta, expected, atol=1e-6)
    assert np.all(delta[hand.closing_direction == 0] == 0)  # abduction joints untouched


def test_squeeze_channel_interpolates_hold_rule_and_extra(shadow):
    residual = ResidualAction(shadow)
    j = shadow.n_joints
    planned, rule, step = np.zeros(j), np.full(j, 0.1), np.full(j, 0.05)
    a = np.zeros(residual.n_digits)
    assert np.array_equal(residual.squeeze_joints(a, planned, rule, step), rule)
    a[0], a[1] = -1.0, 1.0
    s = residual.squeeze_joints(a, planned, rule, step)
    first, second = (list(g) for g in list(shadow.digits.values())[:2])
    assert np.allclose(s[first], 0.0) and np.allclose(s[second], 0.15)
    rest = [k for k in range(j) if k not in first + second]
    assert np.allclose(s[rest], 0.1)


def test_residual_candidates_follow_the_template(shadow):
    residual = ResidualAction(shadow)
    optimiser = JointOptimiser(shadow, OptimiserConfig(clones=1))
    template = residual.template_digits(joints_moving_zones(optimiser), shadow.library["m1"])  # index + middle only
    assert template.any() and not template.all()
    candidates = residual_candidates(residual, template)
    hold = candidates["squeeze_hold_free"][1][residual.squeeze_slice]
    assert np.array_equal(hold < 0, ~template) and not candidates["squeeze_hold_free"][2]
    assert all(np.abs(a).max() <= 1.0 for _, a, _ in candidates.values())


def test_channel_summary_counts_oracle_and_equal_tries_jitter():
    def rec(case, controller, ok, match, pre=False):
        return {"object": "o", "topology": f"m{case}", "seed": 0, "controller": controller, "is_success": ok,
                "topology_match": match, "type_match_pre": pre}

    records = [rec(1, "plain", False, False), rec(1, "palm_a", True, True, True), rec(1, "sq_b", False, False),
               rec(1, "jitter_0", True, False), rec(1, "jitter_1", True, True),
               rec(2, "plain", True, False), rec(2, "palm_a", False, False), rec(2, "sq_b", True, True),
               rec(2, "jitter_0", False, False), rec(2, "jitter_1", False, False)]
    s = summarise_channels(records, {"plain": "step", "palm_a": "palm", "sq_b": "squeeze"})
    palm = s["channels"]["palm"]
    assert palm["candidates"] == 1 and palm["TC"]["oracle_gain"] == 1 and palm["TC"]["jitter_union"] == 0
    assert palm["SR"]["jitter_union"] == 2  # plain + jitter_0 only: the same number of tries
    assert s["channels"]["all"]["TC"]["oracle"] == 2 and s["channels"]["all"]["TC"]["jitter_union"] == 1
    assert s["plain"]["type_before_physics"] == 0 and palm["type_before_physics"]["oracle"] == 1


# ----------------------------------------------------------------------------- batched VecEnv


def test_vec_env_row_zero_matches_the_single_env(residual_env):
    from cotograsp_gym.planners.rl.vec_env import BatchedRefineVecEnv

    rng = np.random.default_rng(0)
    single = residual_env
    vec = BatchedRefineVecEnv(3, residual=True, **SMALL)
    vec.seed(11)
    obs_vec = vec.reset()
    obs_single, _ = single.reset(seed=11)
    assert obs_vec.shape == (3, single.observation_space.shape[0])
    assert np.array_equal(obs_vec[0], obs_single)
    actions = rng.uniform(-0.3, 0.3, size=(15, 3, vec.n_action)).astype(np.float32)
    for t in range(15):
        obs_vec, r_vec, done_vec, infos = vec.step(actions[t])
        obs_single, r_single, done, _, info = single.step(actions[t, 0])
        assert r_vec[0] == pytest.approx(r_single, abs=1e-6)
        assert bool(done_vec[0]) == done
    assert done and done_vec.all()
    assert np.allclose(infos[0]["terminal_observation"], obs_single, atol=1e-6)
    for key in ("is_success", "tversky", "topology_match", "requested_topology"):
        assert infos[0][key] == info[key]
    vec.close()


@pytest.mark.slow
def test_vec_env_rows_do_not_interact():
    """Row 0's episode is the same whether the batch has 1 or 3 rows (same seed, same actions)."""
    from cotograsp_gym.planners.rl.vec_env import BatchedRefineVecEnv

    finals = []
    for n_rows in (1, 3):
        vec = BatchedRefineVecEnv(n_rows, **SMALL)
        vec.seed(2)
        vec.reset()
        for _ in range(15):
            _, rewards, _, infos = vec.step(np.full((n_rows, vec.n_action), 0.1, dtype=np.float32))
        finals.append((float(rewards[0]), infos[0]["is_success"], vec.final_grasps[0].joint_angles_rad))
        vec.close()
    assert finals[0][:2] == finals[1][:2] and np.array_equal(finals[0][2], finals[1][2])


@pytest.mark.slow
def test_batched_residual_training_and_reload(tmp_path):
    """PPO on the batched VecEnv with the residual action (one batch of 4 rows), then the
    weights-only reload through cotograsp-rl-step plans residual grasps."""
    import json

    from cotograsp_gym import planners
    from cotograsp_gym.planners.rl import train

    out = tmp_path / "run"
    assert train.main(["--algo", "ppo", "--timesteps", "60", "--n-envs", "4", "--vec", "batched", "--residual",
                       "--objects", "primitives/box_5cm", "--n-steps", "15", "--out", str(out)]) == 0
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata["env_kwargs"]["residual"] is True and metadata["action_dim"] == n_residual_action(5)
    assert metadata["curve"]["episodes"] == 4  # VecMonitor wrote the 4 rows' episodes
    planner = planners.make("cotograsp-rl-step", hand="shadow", policy=out / "policy.pt")
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    env = CoToGraspEnv(hand="shadow", **SMALL)
    obs, _ = env.reset(seed=0)
    assert len(planner.plan(obs, n=2, seed=1).grasps) == 2
    with pytest.raises(SystemExit):
        train.main(["--residual", "--no-press", "--out", str(tmp_path / "bad")])


def test_pooled_proposals_fill_once_and_reuse():
    from cotograsp_gym.planners.rl.proposals import PooledProposals, Proposal

    class Counting:
        hand = load_hand("allegro")
        calls = 0

        def propose(self, obs, topology, rng):
            Counting.calls += 1
            return Proposal(np.eye(3), np.full(3, float(Counting.calls)), np.zeros((1, 3)), np.ones(1, dtype=np.int64))

    pooled = PooledProposals(Counting(), pool_size=3)
    rng = np.random.default_rng(0)
    drawn = {float(pooled.propose({"object": "o"}, "m1", rng).translation[0]) for _ in range(20)}
    assert Counting.calls == 3 and drawn <= {1.0, 2.0, 3.0} and len(drawn) > 1
    pooled.propose({"object": "o"}, "m2", rng)
    assert Counting.calls == 6  # a new (object, topology) pair fills its own pool
    with pytest.raises(ValueError, match="'object' id"):
        pooled.propose({}, "m1", rng)
    with pytest.raises(ValueError, match="pool_size"):
        PooledProposals(Counting(), 0)
