"""Bad input to ``CoToGrasp-v1``: each test reproduces one reported
case and asserts the new behaviour. Add a case as one more parameter or test."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym.envs.cotograsp_env import JOINT_LIMIT_TOLERANCE_RAD, CoToGraspEnv
from cotograsp_gym.errors import TopologyNotInLibraryError, UnknownTopologyError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.validation import InvalidArgumentError

OBJECT = "primitives/box_5cm"


@pytest.fixture(scope="module")
def env():
    env = CoToGraspEnv(hand="shadow", objects=OBJECT)
    yield env
    env.close()


def far_grasp(hand, joints=None) -> Grasp:
    """The hand 0.5 m from the object: touches nothing, simulated in full."""
    return Grasp(np.eye(3), [0.5, 0.0, 0.0], hand.pose("open") if joints is None else joints)


# ------------------------------------------------------------------ item 9: no silent coercion


@pytest.mark.parametrize(
    ("kwargs", "said"),
    [
        ({"max_attempts": 1.9}, "max_attempts must be a whole number >= 1, got 1.9"),
        ({"max_attempts": None}, "max_attempts must be a whole number >= 1, got None"),
        ({"max_attempts": True}, "max_attempts must be a whole number >= 1, got True"),
        ({"n_points": 2.7}, "n_points must be a whole number >= 1, got 2.7"),
        ({"n_points": "64"}, "n_points must be a whole number >= 1, got '64'"),
        ({"n_threads": 0}, "n_threads must be >= 1, got 0"),
        ({"squeeze": 0}, "squeeze must be True or False, got 0"),
        ({"squeeze": None}, "squeeze must be True or False, got None"),
        ({"contact_distance_m": "0.005"}, "contact_distance_m must be a real number, got '0.005'"),
    ],
)
def test_item9_constructor_counts_and_flags_are_not_coerced(kwargs, said):
    with pytest.raises(InvalidArgumentError) as caught:
        CoToGraspEnv(hand="shadow", objects=OBJECT, **kwargs)
    assert str(caught.value) == said
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, TypeError)


def test_item9_whole_valued_counts_are_accepted():
    env = CoToGraspEnv(hand="shadow", objects=OBJECT, max_attempts=2.0, n_points=np.int64(16), squeeze=np.bool_(False))
    assert (env.max_attempts, env.n_points, env.squeeze_rule.rule) == (2, 16, "none")
    assert type(env.max_attempts) is int and type(env.n_points) is int


def test_an_unknown_squeeze_rule_names_the_valid_ones():
    from cotograsp_gym.sim.squeeze import UnknownSqueezeRuleError

    with pytest.raises(UnknownSqueezeRuleError, match="unknown squeeze rule 'no'; valid choices: contact-chain, contact-normal, dexgraspnet, none, uniform"):
        CoToGraspEnv(hand="shadow", objects=OBJECT, squeeze="no")


def test_item9_a_complex_action_is_rejected_not_truncated(env):
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.complex128)
    action[3:9] = [1, 0, 0, 0, 1, 0]
    action[0] = 0.5j
    with pytest.raises(InvalidArgumentError, match=r"action \(hand shadow\) must be an array of real numbers .* complex"):
        env.step(action)


def test_item9_joints_beyond_the_limits_are_flagged_as_clipped(env):
    hand = env.hand
    joints = hand.pose("open").copy()
    joints[0] = 100.0
    joints[3] = hand.joint_lower_rad[3] - 10 * JOINT_LIMIT_TOLERANCE_RAD
    joints[5] = hand.joint_upper_rad[5] + JOINT_LIMIT_TOLERANCE_RAD / 2  # within the tolerance
    env.reset(seed=0)
    info = env.step_grasp(far_grasp(hand, joints))[4]
    assert info["joints_clipped"] == [hand.joint_names[0], hand.joint_names[3]]
    env.reset(seed=0)
    assert env.step_grasp(far_grasp(hand))[4]["joints_clipped"] == []


# ------------------------------------------------------------------ item 12


def test_item12_allegro_m6_says_the_library_lacks_it_and_lists_the_library():
    with pytest.raises(TopologyNotInLibraryError) as caught:
        CoToGraspEnv(hand="allegro", objects=OBJECT, topologies=["m6"])
    message = str(caught.value)
    assert message.startswith("topology 'm6' is not in hand allegro's library; it has: m1, m2, m3, m4, m5, m7,")
    assert "did you mean" not in message and "m16'?" not in message
    assert isinstance(caught.value, UnknownTopologyError)  # except UnknownTopologyError still works
    allegro = CoToGraspEnv(hand="allegro", objects=OBJECT)
    with pytest.raises(TopologyNotInLibraryError, match="is not in hand allegro's library; it has: m1,"):
        allegro.reset(options={"topology": "m6"})
    narrow = CoToGraspEnv(hand="shadow", objects=OBJECT, topologies=["m4", "m9"])
    with pytest.raises(TopologyNotInLibraryError, match="'m5' is not in this env's topologies; it has: m4, m9$"):
        narrow.reset(options={"topology": "m5"})


# ------------------------------------------------------------------ item 13: name the argument


@pytest.mark.parametrize(
    ("action", "said"),
    [
        ("abc", "strings"),
        (None, "objects"),
        ({"a": 1}, "objects"),
        ([0.0] * 30 + [None], "objects"),
        ([[0.0, 1.0], [0.0]], "must be an array of real numbers"),
        (np.zeros(31, dtype=bool), "bools"),
    ],
)
def test_item13_actions_that_are_not_real_arrays_name_the_action(env, action, said):
    env.reset(seed=0)
    with pytest.raises(InvalidArgumentError, match=r"^action \(hand shadow\) must be an array of real numbers") as caught:
        env.step(action)
    assert said in str(caught.value)


def test_item13_step_grasp_of_an_array_says_it_takes_a_grasp(env):
    env.reset(seed=0)
    with pytest.raises(InvalidArgumentError, match="step_grasp takes a cotograsp_gym.grasp.Grasp .* got ndarray; a flat action goes to step()"):
        env.step_grasp(np.zeros(env.action_space.shape))


@pytest.mark.parametrize(
    ("options", "said"),
    [
        (["object"], "options must be a dict (keys 'object', 'topology') or None, got ['object']"),
        ("object", "options must be a dict (keys 'object', 'topology') or None, got 'object'"),
        ({"object": [OBJECT]}, "options['object'] must be one object id (a string), got ['primitives/box_5cm']"),
        ({"topology": ["m4"]}, "options['topology'] must be a template id or a library index, got ['m4']"),
        ({"topology": None}, "options['topology'] must be a template id or a library index, got None"),
    ],
)
def test_item13_reset_options_name_the_bad_option(env, options, said):
    with pytest.raises(InvalidArgumentError) as caught:
        env.reset(options=options)
    assert str(caught.value).startswith(said)


@pytest.mark.parametrize(
    ("weights", "said"),
    [
        ({"success": "abc"}, "reward weight success must be a real number, got 'abc'"),
        ({"match": None}, "reward weight match must be a real number, got None"),
        ({"topology": float("nan")}, "reward weight topology must be finite, got nan"),
        ([1.0, 2.0], "reward_weights must be a dict (keys among ['match', 'penetration', 'success', 'topology']) or None"),
    ],
)
def test_item13_reward_weights_name_the_weight(weights, said):
    with pytest.raises(InvalidArgumentError) as caught:
        CoToGraspEnv(hand="shadow", objects=OBJECT, reward_weights=weights)
    assert str(caught.value).startswith(said)


def test_item13_topologies_must_be_ids_in_order():
    with pytest.raises(InvalidArgumentError, match="topologies must be a template id, a list of them or None, got 4"):
        CoToGraspEnv(hand="shadow", objects=OBJECT, topologies=4)
    assert CoToGraspEnv(hand="shadow", objects=OBJECT, topologies=np.array(["m4", "m9"])).topology_ids == ("m4", "m9")


@pytest.mark.parametrize("objects", [None, 3, {"id": OBJECT}])
def test_item13_objects_of_the_wrong_type_name_the_argument(objects):
    with pytest.raises(InvalidArgumentError, match="objects must be a set name, a mesh folder, an object id or a list of them"):
        CoToGraspEnv(hand="shadow", objects=objects)
