"""The final-residual policy: its action, its features, its training env, its planner
(``cotograsp-rl``) and the re-scoring that measures it on a recorded CoToGrasp run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.rl.final_residual import (
    DIGIT_CLOSE_RAD,
    PALM_SHIFT_M,
    FinalResidual,
    GraspFeatures,
    n_final_action,
)

ROOT = Path(__file__).resolve().parent.parent
RUN = ROOT / "benchmarks" / "run.py"
RESCORE = ROOT / "benchmarks" / "rescoring" / "final_residual.py"


@pytest.fixture(scope="module")
def shadow():
    return load_hand("shadow")


def grasp_of(hand, squeeze: bool = True) -> Grasp:
    q = hand.pose("canonical")
    return Grasp(np.eye(3), np.array([0.0, -0.02, 0.09]), q, None, q + 0.05 * hand.closing_direction if squeeze else None)


@pytest.mark.parametrize("hand_id, size", [("shadow", 16), ("allegro", 14)])
def test_action_size_follows_the_digits(hand_id, size):
    assert FinalResidual(hand_id).n_action == size == n_final_action(len(load_hand(hand_id).digits))


def test_zero_action_is_the_grasp_itself(shadow):
    residual = FinalResidual(shadow)
    grasp = grasp_of(shadow)
    assert residual.apply(grasp, np.zeros(residual.n_action)) is grasp


def test_bad_actions_name_the_entry(shadow):
    residual = FinalResidual(shadow)
    grasp = grasp_of(shadow)
    action = np.zeros(residual.n_action)
    action[3] = np.nan
    with pytest.raises(ValueError, match=r"\[0, 3\].*nan"):
        residual.apply(grasp, action)
    action[3] = 1.5
    with pytest.raises(ValueError, match=r"\[0, 3\] = 1.5 is outside the valid range \[-1, 1\]"):
        residual.apply(grasp, action)
    with pytest.raises(ValueError, match=r"shape \(16,\)"):
        residual.apply(grasp, np.zeros(residual.n_action + 1))


def test_palm_shift_moves_along_the_palm_axes(shadow):
    residual = FinalResidual(shadow)
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    q = shadow.pose("canonical")
    grasp = Grasp(rotation, np.zeros(3), q)
    action = np.zeros(residual.n_action)
    action[0] = 1.0  # +x of the palm = +y of the object here
    moved = residual.apply(grasp, action)
    np.testing.assert_allclose(moved.translation_m, [0.0, PALM_SHIFT_M, 0.0], atol=1e-12)
    np.testing.assert_allclose(moved.rotation, rotation)
    np.testing.assert_allclose(moved.joint_angles_rad, q)


def test_digit_closing_moves_one_digit_and_its_targets(shadow):
    residual = FinalResidual(shadow)
    grasp = grasp_of(shadow)
    action = np.zeros(residual.n_action)
    action[residual.digit_slice.start] = 0.5  # the first digit
    moved = residual.apply(grasp, action)
    joints = list(shadow.digits.values())[0]
    delta = moved.joint_angles_rad - grasp.joint_angles_rad
    expected = np.zeros(shadow.n_joints)
    expected[list(joints)] = 0.5 * DIGIT_CLOSE_RAD * shadow.closing_direction[list(joints)]
    np.testing.assert_allclose(delta, expected, atol=1e-12)
    np.testing.assert_allclose(moved.squeeze_joints_rad - grasp.squeeze_joints_rad, expected, atol=1e-12)


def test_squeeze_channel_holds_or_presses_per_digit(shadow):
    residual = FinalResidual(shadow)
    grasp = grasp_of(shadow)
    joints = list(list(shadow.digits.values())[1])
    action = np.zeros(residual.n_action)
    action[residual.squeeze_slice.start + 1] = -1.0  # the second digit holds its planned joints
    held = residual.apply(grasp, action)
    np.testing.assert_allclose(held.squeeze_joints_rad[joints], grasp.joint_angles_rad[joints])
    others = [j for j in range(shadow.n_joints) if j not in joints]
    np.testing.assert_allclose(held.squeeze_joints_rad[others], grasp.squeeze_joints_rad[others])
    action[residual.squeeze_slice.start + 1] = 1.0  # one more step past its own squeeze
    pressed = residual.apply(grasp, action)
    expected = np.clip(grasp.squeeze_joints_rad + residual.squeeze_step_rad, shadow.joint_lower_rad, shadow.joint_upper_rad)
    np.testing.assert_allclose(pressed.squeeze_joints_rad[joints], expected[joints])


def test_features_shape_and_what_they_see(shadow):
    features = GraspFeatures(shadow)
    assert features.size == 90 and GraspFeatures("allegro").size == 77
    rng = np.random.default_rng(0)
    points = rng.normal(size=(512, 3))
    points = 0.03 * points / np.linalg.norm(points, axis=1, keepdims=True)  # a 3 cm ball at the origin
    normals = points / 0.03
    near = grasp_of(shadow)
    far = Grasp(near.rotation, near.translation_m + np.array([0.0, 0.0, 0.2]), near.joint_angles_rad)
    out = features([near, far], points, normals, ["m1", "m21"])
    assert out.shape == (2, features.size) and out.dtype == np.float32 and np.all(np.isfinite(out))
    j, z = shadow.n_joints, shadow.n_zones
    assert np.all(out[1, j:j + z] >= out[0, j:j + z])  # every zone is farther when the palm is 20 cm away
    np.testing.assert_array_equal(out[0, j + z:j + 2 * z] > 0, np.isin(np.arange(1, z + 1), shadow.template_zones("m1")))


def test_rewards_follow_their_formulas():
    from cotograsp_gym.planners.rl.final_train import REWARDS

    s, m, m0 = np.array([1.0, 1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(REWARDS["success"](s, m, m0), [1, 1, 0, 0])
    np.testing.assert_allclose(REWARDS["kept"](s, m, m0), [1.25, 0.25, 0, 0])
    np.testing.assert_allclose(REWARDS["guarded"](s, m, m0), [2, -1, -2, 0])


def make_policy(tmp_path: Path, hand, scale: float = 0.3, seed: int = 0) -> Path:
    """A PPO policy of the final-residual spaces with a non-zero action head, saved as the
    trainer saves one."""
    import torch
    from gymnasium import spaces
    from stable_baselines3 import PPO

    from cotograsp_gym.planners.rl.final_train import ppo_settings, save_policy

    features, residual = GraspFeatures(hand), FinalResidual(hand)
    settings = ppo_settings()
    policy = PPO.policy_aliases["MlpPolicy"](spaces.Box(-10.0, 10.0, (features.size,), np.float32),
                                             spaces.Box(-1.0, 1.0, (residual.n_action,), np.float32),
                                             lambda _: 0.0, **settings["policy_kwargs"])
    torch.manual_seed(seed)
    with torch.no_grad():
        policy.action_net.bias.uniform_(-scale, scale)

    class Model:  # what save_policy reads
        pass

    model = Model()
    model.policy = policy
    out = tmp_path / f"{hand.id}_policy"
    save_policy(model, out, {"kind": "final-residual", "hand": hand.id, "command": "made by the test", "algo": "ppo",
                             "algo_settings": settings, "observation_dim": features.size, "action_dim": residual.n_action})
    return out / "policy.pt"


def test_policy_loading_refuses_damage_and_other_hands(tmp_path, shadow):
    from cotograsp_gym.file_integrity import DamagedFileError
    from cotograsp_gym.planners.rl.final_planner import load_final_policy

    path = make_policy(tmp_path, shadow)
    policy, metadata = load_final_policy(path, shadow)
    assert metadata["kind"] == "final-residual"
    with pytest.raises(ValueError, match="'final-residual' policy of 'allegro'"):
        load_final_policy(path, load_hand("allegro"))
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DamagedFileError, match="sha256"):
        load_final_policy(path, shadow)
    (path.parent / "metadata.json").write_text("{")
    with pytest.raises(DamagedFileError, match="metadata.json"):
        load_final_policy(path, shadow)


def test_shipped_policies_load_and_name_the_committed_starts():
    """Three seeds per hand, each loading, each trained on the committed starts (the records'
    digest in its metadata is that of results/reference/rl_starts)."""
    from cotograsp_gym.planners.rl.final_planner import CHECKPOINTS, CoToGraspFinalRLPlanner, load_final_policy
    from cotograsp_gym.planners.rl.final_train import select_starts

    for hand_id in ("shadow", "allegro"):
        hand = load_hand(hand_id)
        assert CoToGraspFinalRLPlanner.supports(hand_id)
        _, digest = select_starts(ROOT / "results" / "reference" / "rl_starts", hand)
        folders = sorted((CHECKPOINTS / hand_id).glob("seed*"))
        assert [f.name for f in folders] == ["seed0", "seed1", "seed2"]
        for seed_folder in folders:
            _, metadata = load_final_policy(seed_folder / "policy.pt", hand)
            assert metadata["hand"] == hand_id and metadata["seed"] == int(seed_folder.name.removeprefix("seed"))
            assert metadata["starts"]["records_sha256"] == digest
            assert (seed_folder / "learning_curve.png").is_file() and (seed_folder / "curve.csv").is_file()


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """cotograsp through the harness on two objects, two topologies, and a test policy."""
    tmp = tmp_path_factory.mktemp("final_residual")
    policy = make_policy(tmp, load_hand("shadow"), scale=0.4)
    out = tmp / "run"
    result = subprocess.run(
        [sys.executable, str(RUN), "--planners", "cotograsp", "--hands", "shadow", "--objects", "primitives/box_5cm,primitives/can",
         "--topologies", "m3,m21", "--attempts", "1", "--no-report", "--out", str(out)],
        capture_output=True, text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return out, policy


def test_rescoring_a_cotograsp_run_equals_the_planner_on_its_requests(quick_run, tmp_path):
    """The re-scoring's grasps are what cotograsp-rl plans for the recorded requests (the same
    observations, seeds and order as the harness gave cotograsp), and it resumes."""
    from cotograsp_gym.benchmarks.harness.run_folder import read_records
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest
    from cotograsp_gym.planners.rl.final_planner import CoToGraspFinalRLPlanner

    run, policy = quick_run
    source = {r["episode_key"]: r for r in read_records(run)}
    out = tmp_path / "rescored"
    result = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy", f"shadow={policy}",
                             "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    rescored = {r["episode_key"]: r for r in read_records(out)}
    assert len(rescored) == 4 and all(k.startswith("cotograsp-rl|") for k in rescored)
    planner = CoToGraspFinalRLPlanner("shadow", policy=policy)
    env = CoToGraspEnv(hand="shadow", objects="primitives/box_5cm")
    unit = sorted((r for r in source.values() if r["object"] == "primitives/box_5cm"),
                  key=lambda r: (env.hand.library_index[r["requested_topology"]], r["attempt"]))
    requests = [PlanRequest(env.reset(seed=r["seed"], options={"object": r["object"], "topology": r["requested_topology"]})[0],
                            r["seed"], 1) for r in unit]
    planned = planner.plan_unit(requests).grasps
    for r, grasps in zip(unit, planned):
        mine = rescored[r["episode_key"].replace("cotograsp|", "cotograsp-rl|", 1)]
        np.testing.assert_allclose(mine["grasp"]["joint_angles_rad"], grasps[0].joint_angles_rad, atol=1e-12)
        np.testing.assert_allclose(mine["grasp"]["translation_m"], grasps[0].translation_m, atol=1e-12)
        np.testing.assert_allclose(mine["grasp"]["squeeze_joints_rad"], grasps[0].squeeze_joints_rad, atol=1e-12)
        assert not np.allclose(mine["grasp"]["translation_m"], r["grasp"]["translation_m"])  # the policy moved it
        assert mine["status"] == "ok" and "final_residual_action" not in mine  # the record schema, nothing added
    policies = json.loads((out / "final_residual.json").read_text())
    assert set(policies) == {"shadow"} and len(policies["shadow"]["sha256"]) == 64
    resumed = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy", f"shadow={policy}",
                              "--out", str(out), "--resume"], capture_output=True, text=True)
    assert resumed.returncode == 0 and "0 grasps to correct" in resumed.stdout
    again = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy", f"shadow={policy}",
                            "--out", str(out)], capture_output=True, text=True)
    assert again.returncode != 0 and "--resume" in again.stdout + again.stderr


def test_plain_policy_reproduces_the_records(quick_run, tmp_path):
    from cotograsp_gym.benchmarks.harness.run_folder import read_records

    run, _ = quick_run
    out = tmp_path / "plain"
    result = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy", "shadow=plain",
                             "--name", "cotograsp-again", "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    source = {r["episode_key"]: r for r in read_records(run)}
    for r in read_records(out):
        s = source[r["episode_key"].replace("cotograsp-again|", "cotograsp|", 1)]
        assert r["grasp"] == s["grasp"] and r["is_success"] == s["is_success"] and r["tversky"] == s["tversky"]


def test_rescoring_refuses_bad_arguments(tmp_path, quick_run):
    run, _ = quick_run
    bad = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy", "sheep=plain", "--out",
                          str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and "HAND one of" in bad.stderr and "shadow" in bad.stderr
    missing = subprocess.run([sys.executable, str(RESCORE), "--records", str(run), "--policy",
                              f"shadow={tmp_path / 'none.pt'}", "--out", str(tmp_path / "y")], capture_output=True, text=True)
    assert missing.returncode == 2 and "is not a file" in missing.stderr


def test_training_env_and_a_short_run(quick_run, tmp_path):
    from cotograsp_gym.planners.rl import final_train

    run, _ = quick_run
    starts = final_train.load_starts(run, load_hand("shadow"))
    assert starts.objects == ["primitives/box_5cm", "primitives/can"] and len(starts.grasps["primitives/can"]) == 2
    assert starts.split() == (["primitives/can"], ["primitives/box_5cm"])
    env = final_train.FinalResidualVecEnv(starts, ["primitives/can"], "kept", rows=4, seed=1)
    obs = env.reset()
    assert obs.shape == (4, 90)
    env.step_async(np.zeros((4, env.action_space.shape[0])))
    _, rewards, dones, infos = env.step_wait()
    rows = env._rows  # noqa: SLF001 (the next draw; the scored rows were drawn before)
    assert dones.all() and len(infos) == 4 and rows.shape == (4,)
    assert set(np.round(rewards, 6)) <= {0.0, 0.25, 1.25}
    env.close()
    with pytest.raises(ValueError, match="unknown reward 'fast'; valid: success, kept, guarded"):
        final_train.FinalResidualVecEnv(starts, starts.objects, "fast")
    out = tmp_path / "trained"
    assert final_train.main(["--hand", "shadow", "--starts", str(run), "--seed", "3", "--timesteps", "64", "--rows", "4",
                             "--eval-every", "32", "--out", str(out)]) == 0
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata["kind"] == "final-residual" and metadata["timesteps"] == 64 and (out / "learning_curve.png").is_file()
    curve = (out / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("steps,") and len(curve) >= 3
    again = tmp_path / "again"  # the same seed gives the same policy
    assert final_train.main(["--hand", "shadow", "--starts", str(run), "--seed", "3", "--timesteps", "64", "--rows", "4",
                             "--eval-every", "32", "--out", str(again)]) == 0
    assert json.loads((again / "metadata.json").read_text())["policy_sha256"] == metadata["policy_sha256"]


def test_channels_switch_parts_of_the_action_off(shadow, tmp_path):
    from cotograsp_gym.planners.rl.final_planner import FinalResidualCorrector

    residual = FinalResidual(shadow)
    mask = residual.channel_mask(["digits", "squeeze"])
    assert mask[:6].sum() == 0 and mask[6:].sum() == 10
    with pytest.raises(ValueError, match="valid: palm, digits, squeeze"):
        residual.channel_mask(["wrist"])
    policy = make_policy(tmp_path, shadow, scale=0.5)
    metadata = json.loads((policy.parent / "metadata.json").read_text())
    corrector = FinalResidualCorrector(shadow, policy)
    rng = np.random.default_rng(0)
    points = rng.normal(size=(256, 3))
    points = 0.03 * points / np.linalg.norm(points, axis=1, keepdims=True)
    obs = {"points": points, "normals": points / 0.03}
    full = corrector.actions([grasp_of(shadow)], obs, "m3")
    assert np.any(full[0, :6] != 0)
    metadata["channels"] = ["squeeze"]  # as a policy trained with --channels squeeze records it
    from cotograsp_gym.planners.rl.final_train import save_policy

    class Model:
        pass

    model = Model()
    model.policy = corrector.policy
    save_policy(model, policy.parent, {k: v for k, v in metadata.items() if k != "policy_sha256"})
    squeeze_only = FinalResidualCorrector(shadow, policy).actions([grasp_of(shadow)], obs, "m3")
    assert np.all(squeeze_only[0, :6 + 5] == 0) and np.allclose(squeeze_only[0, 11:], full[0, 11:])
