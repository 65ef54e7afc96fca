"""``CoToGrasp-v1``: the Gymnasium API, determinism, info, rewards and input errors."""

from __future__ import annotations

import json
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cotograsp_gym  # noqa: F401  (registers CoToGrasp-v1)
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv, RewardWeights
from cotograsp_gym.errors import UnknownHandError, UnknownObjectError, UnknownTopologyError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.objects import load_object_set

# Any warning raised inside a test of this module fails it (the SB3 test records its own).
pytestmark = pytest.mark.filterwarnings("error")

ACTION_DIMS = {"shadow": 31, "allegro": 25}
REWARD_TERMS = ("reward_success", "reward_topology", "reward_match", "reward_penetration")
# Every info key the env docstring lists (## Info), plus the reward terms and the reward.
INFO_KEYS = {
    "is_success",
    "topology_label",
    "topology_label_pre",
    "topology_match",
    "tversky",
    "tversky_pre",
    "topology_ties",
    "achieved_zones",
    "achieved_zones_pre",
    "achieved_zones_mujoco",
    "displacement_m",
    "rotation_rad",
    "displacement_per_direction_m",
    "penetration_m",
    "max_contact_force_n",
    "failure_reason",
    "object",
    "requested_topology",
    "attempt",
    "joints_clipped",
    *REWARD_TERMS,
    "reward",
}
SB3_SHAPE_WARNING = "unconventional shape"


def _env(hand: str = "shadow", **kwargs) -> CoToGraspEnv:
    return CoToGraspEnv(hand=hand, **kwargs)


def _far_grasp(hand) -> Grasp:
    """The open hand 0.5 m from the object: it touches nothing."""
    return Grasp(np.eye(3), [0.5, 0.0, 0.0], hand.pose("open"))


def _palm_at_centre_grasp(hand) -> Grasp:
    """The palm origin at the object centre: deep hand-object penetration."""
    return Grasp(np.eye(3), np.zeros(3), hand.pose("open"))


def _degenerate_action(hand_id: str) -> np.ndarray:
    action = np.zeros(ACTION_DIMS[hand_id], dtype=np.float32)
    action[3:9] = [1, 0, 0, 1, 0, 0]  # parallel 6-D columns, inside the Box
    return action


def _contact_grasp(hand) -> Grasp:
    """The open hand with its palm 3 mm from a face of the 5 cm box: contacts at the
    planned grasp, under the 1 cm penetration limit (the thumb dips ~8 mm in), so the
    grasp is simulated."""
    half_size = 0.025
    centre = hand.palm_contact_point_m + hand.palm_normal * (half_size + 0.003)
    return Grasp(np.eye(3), -centre, hand.pose("open"))


def _assert_same_observation(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        assert type(a[key]) is type(b[key]), key


def _assert_info_valid(info: dict) -> None:
    missing = INFO_KEYS - set(info)
    assert not missing, f"info lacks {sorted(missing)}"
    text = json.dumps(info)  # JSON-serialisable (NaN allowed: Python's json writes NaN)
    assert json.loads(text).keys() == info.keys()
    assert isinstance(info["is_success"], bool)
    assert isinstance(info["topology_match"], bool)
    assert isinstance(info["attempt"], int)
    assert info["failure_reason"] is None or isinstance(info["failure_reason"], str)
    assert info["is_success"] == (info["failure_reason"] is None)
    for key in ("achieved_zones", "achieved_zones_pre", "achieved_zones_mujoco"):
        assert info[key] == sorted(info[key]) and all(type(z) is int for z in info[key]), key
    assert len(info["displacement_per_direction_m"]) == 6
    assert math.fsum(info[k] for k in REWARD_TERMS) == pytest.approx(info["reward"], abs=1e-12)


# ------------------------------------------------------------------ registration / checkers


def test_registered_and_made_by_gymnasium():
    env = gym.make("CoToGrasp-v1", hand="allegro", objects="primitives/can")
    try:
        assert isinstance(env.unwrapped, CoToGraspEnv)
        assert env.action_space.shape == (25,)
        obs, info = env.reset(seed=0)
        assert info["object"] == "primitives/can"
        assert info.keys() == {"object", "requested_topology"}
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_spaces(hand_id):
    env = _env(hand_id)
    hand = env.hand
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (ACTION_DIMS[hand_id],), np.float32)
    assert env.action_space.shape == (9 + hand.n_joints,)
    space = env.observation_space
    keys = {"points", "normals", "topology_index", "topology_one_hot", "extent"}
    assert set(space.spaces) == keys
    assert space["points"].shape == space["normals"].shape == (2048, 3)
    assert space["topology_index"].n == len(hand.library) == (21 if hand_id == "shadow" else 20)
    assert space["topology_one_hot"].shape == (len(hand.library),)
    assert space["extent"].shape == (3,)


def test_gymnasium_check_env(hand_id):
    from gymnasium.utils.env_checker import check_env

    env = _env(hand_id)
    check_env(env.unwrapped, skip_render_check=True)


def test_sb3_check_env(hand_id):
    from stable_baselines3.common.env_checker import check_env

    env = _env(hand_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [(w.category, str(w.message)) for w in caught]
    unexpected = [m for m in messages if not (m[0] is UserWarning and SB3_SHAPE_WARNING in m[1])]
    assert not unexpected, unexpected
    # exactly the (N, 3) point arrays are flagged
    flagged = {key for _, text in messages for key in ("points", "normals") if f" {key} " in text}
    assert flagged == {"points", "normals"} and len(messages) == 2


# ------------------------------------------------------------------ pickle, determinism


def test_pickle_round_trip_resets_and_steps_like_the_original():
    env = _env("allegro", objects=["primitives/box_5cm", "primitives/can"], max_attempts=2)
    env.reset(seed=3)
    copy = pickle.loads(pickle.dumps(env))
    assert isinstance(copy, CoToGraspEnv)
    assert copy.hand.id == "allegro" and copy.max_attempts == 2
    assert [o.id for o in copy.objects] == ["primitives/box_5cm", "primitives/can"]
    action = np.random.default_rng(0).uniform(-1, 1, 25).astype(np.float32)
    obs_a, info_a = env.reset(seed=11)
    obs_b, info_b = copy.reset(seed=11)
    _assert_same_observation(obs_a, obs_b)
    assert info_a == info_b
    step_a, step_b = env.step(action), copy.step(action)
    _assert_same_observation(step_a[0], step_b[0])
    assert step_a[1:4] == step_b[1:4]
    assert json.dumps(step_a[4]) == json.dumps(step_b[4])
    # the pickled wrapper made by gym.make works too
    wrapped = gym.make("CoToGrasp-v1", hand="allegro", objects="can")
    clone = pickle.loads(pickle.dumps(wrapped))
    (obs_a, _), (obs_b, _) = wrapped.reset(seed=0), clone.reset(seed=0)
    _assert_same_observation(obs_a, obs_b)
    step_a, step_b = wrapped.step(action), clone.step(action)
    _assert_info_valid(step_b[4])
    assert json.dumps(step_a[4]) == json.dumps(step_b[4])


def test_same_seed_and_actions_give_identical_results():
    kwargs = dict(
        hand="shadow", objects=["primitives/box_5cm", "primitives/ball_4cm"], max_attempts=3
    )
    runs = []
    for _ in range(2):
        env = CoToGraspEnv(**kwargs)  # two separate instances
        rng = np.random.default_rng(42)
        obs, info = env.reset(seed=123, options={"object": "box_5cm"})
        record = [(obs, json.dumps(info))]
        for step in range(3):
            if step == 1:
                result = env.step_grasp(_contact_grasp(env.hand))
            else:
                result = env.step(rng.uniform(-1, 1, 31).astype(np.float32))
            obs, reward, terminated, truncated, info = result
            record.append((obs, (reward, terminated, truncated), json.dumps(info)))
        runs.append(record)
    first, second = runs
    assert len(first) == len(second)
    for a, b in zip(first, second):
        _assert_same_observation(a[0], b[0])
        assert a[1:] == b[1:]  # exact equality of reward, flags and the full info text
    # the contact grasp actually touched the object (the comparison is not trivial)
    contact_info = json.loads(first[2][2])
    assert contact_info["achieved_zones_pre"]
    # a different seed draws a different observation
    env = CoToGraspEnv(**kwargs)
    other, _ = env.reset(seed=124, options={"object": "box_5cm"})
    assert not np.array_equal(other["points"], first[0][0]["points"])


def test_reset_without_options_is_seeded():
    env = _env("allegro")
    draws = [env.reset(seed=s)[1] for s in range(8)]
    again = [env.reset(seed=s)[1] for s in range(8)]
    assert draws == again
    assert len({d["object"] for d in draws}) > 1
    assert len({d["requested_topology"] for d in draws}) > 1
    all_ids = {o.id for o in load_object_set("primitives")}
    assert {d["object"] for d in draws} <= all_ids
    assert {d["requested_topology"] for d in draws} <= set(env.hand.library)


# ------------------------------------------------------------------ reset options


@pytest.mark.parametrize(
    "hand_id, object_key, topology, expected_object, expected_topology",
    [
        ("shadow", "can", "m4", "primitives/can", "m4"),
        ("shadow", "primitives/box_5cm", "M21", "primitives/box_5cm", "m21"),
        ("shadow", "marker", "m6", "primitives/marker", "m6"),
        ("allegro", "primitives/ball_7cm", "m7", "primitives/ball_7cm", "m7"),  # index 5 here
        ("allegro", "flat_box", "m1", "primitives/flat_box", "m1"),
        ("allegro", "jar", "m21", "primitives/jar", "m21"),
    ],
)
def test_reset_options_pin_object_and_topology(
    hand_id, object_key, topology, expected_object, expected_topology
):
    env = _env(hand_id)
    hand = env.hand
    obs, info = env.reset(seed=0, options={"object": object_key, "topology": topology})
    assert info == {"object": expected_object, "requested_topology": expected_topology}
    assert env.current_object.id == expected_object
    assert env.requested_topology == expected_topology
    index = hand.library_index[expected_topology]
    assert obs["topology_index"] == index and isinstance(obs["topology_index"], int)
    one_hot = obs["topology_one_hot"]
    assert one_hot.dtype == np.float32 and one_hot.shape == (len(hand.library),)
    assert one_hot.sum() == 1.0 and one_hot[index] == 1.0 and int(np.argmax(one_hot)) == index
    assert env.observation_space.contains(obs)
    obj = env.current_object
    np.testing.assert_array_equal(obs["extent"], obj.half_extent_m.astype(np.float32))
    # observed points come from the object's surface pool, normals with them
    assert np.abs(obj.signed_distance_m(obs["points"].astype(np.float64))).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(obs["normals"], axis=1), 1.0, atol=1e-6)
    # the step reports the pinned pair
    _, _, _, _, step_info = env.step_grasp(_far_grasp(hand))
    assert step_info["object"] == expected_object
    assert step_info["requested_topology"] == expected_topology


def test_allegro_topology_index_skips_m6():
    env = _env("allegro")
    obs, _ = env.reset(seed=0, options={"topology": "m7"})
    assert obs["topology_index"] == 5  # m1..m5 are 0..4; m6 is absent
    obs, _ = env.reset(seed=0, options={"topology": "m21"})
    assert obs["topology_index"] == 19


def test_topologies_kwarg_restricts_the_draws():
    env = _env("shadow", topologies=["m4", "M9"])
    assert env.topology_ids == ("m4", "m9")
    drawn = {env.reset(seed=s)[1]["requested_topology"] for s in range(10)}
    assert drawn == {"m4", "m9"}
    with pytest.raises(UnknownTopologyError):
        env.reset(options={"topology": "m5"})  # in the library, not among the env's


def test_unknown_reset_option_is_an_error():
    env = _env("shadow")
    with pytest.raises(ValueError, match="objekt"):
        env.reset(options={"objekt": "can"})


# ------------------------------------------------------------------ rewards


def test_reward_is_the_sum_of_its_terms(hand_id):
    env = _env(hand_id, objects="primitives/box_5cm", max_attempts=10)
    env.reset(seed=0, options={"topology": "m1"})
    hand = env.hand
    rewards = []
    for result in (
        env.step_grasp(_palm_at_centre_grasp(hand)),
        env.step_grasp(_contact_grasp(hand)),
        env.step_grasp(_far_grasp(hand)),
        env.step(_degenerate_action(hand_id)),
    ):
        _, reward, _, _, info = result
        assert isinstance(reward, float)
        assert reward == info["reward"]
        assert reward == pytest.approx(sum(info[k] for k in REWARD_TERMS), abs=1e-12)
        assert set(k for k in info if k.startswith("reward_")) == set(REWARD_TERMS)
        rewards.append(reward)
    # the penetrating grasp pays the full penetration weight
    assert rewards[0] == pytest.approx(-RewardWeights().penetration)


def test_reward_terms_follow_the_weights():
    weights = {"success": 0.0, "topology": 0.0, "match": 0.0, "penetration": 0.0}
    zero = _env("shadow", objects="primitives/box_5cm", reward_weights=weights)
    zero.reset(seed=0)
    _, reward, _, _, info = zero.step_grasp(_palm_at_centre_grasp(zero.hand))
    assert info["failure_reason"] == "penetration"
    assert all(info[k] == 0.0 for k in REWARD_TERMS) and reward == 0.0
    doubled = _env("shadow", objects="primitives/box_5cm", reward_weights={"penetration": 2.0})
    doubled.reset(seed=0)
    _, reward, _, _, info = doubled.step_grasp(_palm_at_centre_grasp(doubled.hand))
    assert info["reward_penetration"] == pytest.approx(-2.0) and reward == pytest.approx(-2.0)
    assert doubled.reward_weights == RewardWeights(penetration=2.0)


def test_unknown_reward_weight_name_is_named():
    with pytest.raises(ValueError, match="sucess") as caught:
        _env("shadow", reward_weights={"sucess": 1.0})
    assert "success" in str(caught.value)  # the valid names are listed
    with pytest.raises(ValueError, match="penetration"):
        _env("shadow", reward_weights={"penetration": float("nan")})


# ------------------------------------------------------------------ info, step_grasp, score


def test_info_keys_and_json_on_every_path(hand_id):
    env = _env(hand_id, objects="primitives/box_5cm", max_attempts=10)
    env.reset(seed=0)
    infos = {
        "penetration": env.step_grasp(_palm_at_centre_grasp(env.hand))[4],
        "invalid_rotation": env.step(_degenerate_action(hand_id))[4],
        "contact": env.step_grasp(_contact_grasp(env.hand))[4],
        "simulated": env.step_grasp(_far_grasp(env.hand))[4],
    }
    for path, info in infos.items():
        _assert_info_valid(info)
        assert info["object"] == "primitives/box_5cm", path
    assert [infos[p]["attempt"] for p in infos] == [1, 2, 3, 4]
    assert infos["penetration"]["failure_reason"] == "penetration"
    assert infos["invalid_rotation"]["failure_reason"] == "invalid_rotation"
    contact = infos["contact"]
    assert contact["failure_reason"] != "penetration" and contact["achieved_zones_pre"]
    assert 0.0 < contact["penetration_m"] <= env.protocol.max_initial_penetration_m
    assert contact["reward_penetration"] == pytest.approx(
        -RewardWeights().penetration * contact["penetration_m"] / 0.01
    )
    assert contact["achieved_zones_per_direction"].keys() == {"+x", "+y", "+z", "-x", "-y", "-z"}
    # wall times stay out of info (it is deterministic) and live on the env
    assert not any("time" in key for key in infos["simulated"])
    assert set(env.last_timings_s) >= {"check", "close", "shake", "post"}


def test_step_grasp_scores_an_exact_grasp(hand_id):
    env = _env(hand_id, objects="primitives/can")
    env.reset(seed=0, options={"topology": "m3"})
    obs, reward, terminated, truncated, info = env.step_grasp(_far_grasp(env.hand))
    assert env.observation_space.contains(obs)
    assert terminated is True and truncated is False  # max_attempts = 1
    assert info["is_success"] is False and info["failure_reason"] == "displacement"
    assert info["achieved_zones"] == [] and info["achieved_zones_pre"] == []
    assert info["topology_label"] == "none" and info["tversky"] == 0.0
    assert reward == 0.0
    with pytest.raises(gym.error.ResetNeeded, match="terminated"):
        env.step_grasp(_far_grasp(env.hand))  # the one-attempt episode is over
    env.reset(seed=1)
    with pytest.raises(ValueError, match=rf"\({env.hand.n_joints},\)"):
        env.step_grasp(Grasp(np.eye(3), np.zeros(3), np.zeros(env.hand.n_joints - 1)))


def test_score_of_an_open_hand_far_away_fails_with_a_reason():
    env = _env("shadow", objects="primitives/box_5cm")
    env.reset(seed=0)
    info = env.score(_far_grasp(env.hand))
    assert info["is_success"] is False
    assert isinstance(info["failure_reason"], str) and info["failure_reason"] == "displacement"
    assert info["achieved_zones"] == [] and info["achieved_zones_mujoco"] == []
    assert info["penetration_m"] == 0.0
    assert info["attempt"] == 0  # score() is not an attempt


def test_a_free_object_moves_only_under_the_perturbation():
    env = _env("shadow", objects="primitives/box_5cm")
    env.reset(seed=0)
    info = env.score(_far_grasp(env.hand))
    # nothing holds the 100 g object: 0.05 N for 1 s moves it a * t^2 / 2 = 0.25 m
    # (semi-implicit Euler, 250 steps of 4 ms: 0.251 m) in every direction
    np.testing.assert_allclose(info["displacement_per_direction_m"], 0.251, rtol=1e-3)


def test_max_attempts_ends_the_episode_after_that_many_grasps():
    env = _env("shadow", objects="primitives/box_5cm", max_attempts=3)
    env.reset(seed=0)
    flags = [env.step_grasp(_far_grasp(env.hand))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (True, False)]
    env.reset(seed=0)
    assert env.step_grasp(_far_grasp(env.hand))[4]["attempt"] == 1


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize("shape", [(30,), (32,), (1, 31), (25,), ()])
def test_wrong_action_shape_names_the_expected_shape_shadow(shape):
    env = _env("shadow")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(31,\)"):
        env.step(np.zeros(shape, dtype=np.float32))


@pytest.mark.parametrize("shape", [(24,), (26,), (31,), (5, 5)])
def test_wrong_action_shape_names_the_expected_shape_allegro(shape):
    env = _env("allegro")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(25,\)"):
        env.step(np.zeros(shape, dtype=np.float32))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_action_is_an_error(hand_id, bad):
    env = _env(hand_id)
    env.reset(seed=0)
    action = np.zeros(ACTION_DIMS[hand_id], dtype=np.float32)
    action[-1] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)


@pytest.mark.parametrize("index, value", [(0, 1.01), (5, -1.5), (12, 2.0)])
def test_action_outside_the_box_is_an_error(index, value):
    env = _env("shadow")
    env.reset(seed=0)
    action = np.zeros(31, dtype=np.float32)
    action[3] = 1.0  # a valid rotation: only the bad entry is wrong
    action[7] = 1.0
    action[index] = value
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        env.step(action)


def test_action_at_the_box_bounds_is_accepted():
    env = _env("shadow", objects="primitives/box_5cm")
    env.reset(seed=0)
    action = np.ones(31, dtype=np.float32)
    action[3:9] = [1, 0, 0, 0, -1, 0]
    grasp = env.codec.decode(action)
    codec = env.codec
    np.testing.assert_allclose(grasp.translation_m, codec.extent_m + codec.hand_reach_m, rtol=1e-12)
    np.testing.assert_array_equal(grasp.joint_angles_rad, env.hand.joint_upper_rad)
    *_, info = env.step(action)
    _assert_info_valid(info)
    # the palm at the corner of the reachable box touches nothing: scored, not rejected
    assert info["joints_clipped"] == [] and info["achieved_zones_pre"] == []
    assert info["penetration_m"] == 0.0 and info["failure_reason"] == "displacement"


def test_unknown_hand_lists_and_suggests():
    makers = (lambda: CoToGraspEnv(hand="shadwo"), lambda: gym.make("CoToGrasp-v1", hand="shadwo"))
    for make in makers:
        with pytest.raises(UnknownHandError) as caught:
            make()
        message = str(caught.value)
        assert "'shadwo'" in message
        assert "allegro" in message and "shadow" in message
        assert "did you mean 'shadow'?" in message


def test_unknown_object_lists_the_valid_ids():
    env = _env("shadow", objects=["primitives/can", "primitives/jar"])
    with pytest.raises(UnknownObjectError) as caught:
        env.reset(options={"object": "primitives/box_5cm"})  # valid id, not in this env
    message = str(caught.value)
    assert "primitives/can" in message and "primitives/jar" in message
    env = _env("shadow")
    with pytest.raises(UnknownObjectError) as caught:
        env.reset(options={"object": "primitives/cann"})
    message = str(caught.value)
    for obj in load_object_set("primitives"):
        assert obj.id in message
    assert "did you mean 'primitives/can'?" in message
    with pytest.raises(UnknownObjectError):
        _env("shadow", objects="teapot")


def test_unknown_topology_is_an_error(hand_id):
    env = _env(hand_id)
    with pytest.raises(UnknownTopologyError, match="'m99'"):
        env.reset(options={"topology": "m99"})
    with pytest.raises(UnknownTopologyError, match="'m99'"):
        _env(hand_id, topologies=["m4", "m99"])


def test_m6_is_not_in_the_allegro_library():
    env = _env("allegro")
    with pytest.raises(UnknownTopologyError) as caught:
        env.reset(options={"topology": "m6"})
    message = str(caught.value)
    assert "'m6'" in message and "m5" in message and "m7" in message
    assert "m6," not in message  # not among the valid choices
    with pytest.raises(UnknownTopologyError, match="'m6'"):
        _env("allegro", topologies=["m6"])
    # Shadow has it
    _, info = _env("shadow").reset(options={"topology": "m6"})
    assert info["requested_topology"] == "m6"


def test_degenerate_rotation_is_a_failed_grasp_not_an_exception(hand_id):
    env = _env(hand_id, objects="primitives/box_5cm")
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(_degenerate_action(hand_id))
    assert info["failure_reason"] == "invalid_rotation"
    assert info["is_success"] is False
    assert reward == 0.0 and terminated is True and truncated is False
    assert env.observation_space.contains(obs)
    _assert_info_valid(info)
    # a zero 6-D vector is degenerate too
    env.reset(seed=0)
    action = np.zeros(ACTION_DIMS[hand_id], dtype=np.float32)
    assert env.step(action)[4]["failure_reason"] == "invalid_rotation"


def test_palm_at_the_object_centre_fails_with_penetration(hand_id):
    env = _env(hand_id, objects="primitives/box_5cm")
    env.reset(seed=0)
    *_, info = env.step_grasp(_palm_at_centre_grasp(env.hand))
    assert info["failure_reason"] == "penetration"
    assert info["penetration_m"] > env.protocol.max_initial_penetration_m
    assert info["is_success"] is False
    # the same through the action codec (the zero translation is the object centre)
    env.reset(seed=0)
    action = env.codec.encode(_palm_at_centre_grasp(env.hand))
    assert env.step(action)[4]["failure_reason"] == "penetration"


def test_step_before_reset_raises_reset_needed(hand_id):
    env = _env(hand_id)
    action = np.zeros(ACTION_DIMS[hand_id], dtype=np.float32)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(action)
    with pytest.raises(gym.error.ResetNeeded):
        env.step_grasp(_far_grasp(env.hand))
    with pytest.raises(gym.error.ResetNeeded):
        env.codec  # noqa: B018
    wrapped = gym.make("CoToGrasp-v1", hand=hand_id)
    with pytest.raises(gym.error.ResetNeeded):
        wrapped.step(action)


def test_invalid_constructor_arguments():
    with pytest.raises(ValueError, match="max_attempts"):
        _env("shadow", max_attempts=0)
    with pytest.raises(ValueError, match="render_mode"):
        _env("shadow", render_mode="human")
    with pytest.raises(ValueError, match="contact_distance_m"):
        _env("shadow", contact_distance_m=0.0)
    with pytest.raises(ValueError, match="'distance' or 'aligned'"):
        _env("shadow", contact_mode="nearest")
    with pytest.raises(ValueError, match="empty"):
        _env("shadow", objects=[])
    with pytest.raises(ValueError, match="empty"):
        _env("shadow", topologies=[])
    with pytest.raises(Exception, match="protocol"):
        _env("shadow", protocol="papr")


def test_load_hand_is_shared():
    assert _env("shadow").hand is load_hand("shadow")


def test_v1_squeezes_touching_fingers_on_paper_and_v0_keeps_the_uniform_rule():
    import gymnasium as gym

    current = gym.make("CoToGrasp-v1", hand="allegro", objects="primitives/can").unwrapped
    with pytest.warns(DeprecationWarning, match="out of date"):  # Gymnasium's note on old versions
        old = gym.make("CoToGrasp-v0", hand="allegro", objects="primitives/can").unwrapped
    assert current.squeeze_rule.rule == "contact-chain" and old.squeeze_rule.rule == "uniform"
    bench = gym.make("CoToGrasp-v1", hand="allegro", objects="primitives/can", protocol="bench").unwrapped
    assert bench.squeeze_rule.rule == "uniform"
    reference = gym.make("CoToGrasp-v1", hand="allegro", objects="primitives/can", protocol="reference").unwrapped
    assert reference.squeeze_rule.rule == "none" and reference.squeeze_rule.pregrasp_open_rad == 0.0
