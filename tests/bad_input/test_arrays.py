"""Numeric arrays that users give (docs/bad_input.md, "Numeric arrays"): every entry point refuses complex,
bool, string, object and ragged input and a wrong shape with the same error type and wording
(``cotograsp_gym.validation.real_array``), instead of coercing it. Add a case as one more
parameter."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym.grasp import Grasp, GraspBatch, GraspCodec
from cotograsp_gym.hands import load_hand
from cotograsp_gym.validation import InvalidArgumentError

OBJECT = "primitives/box_5cm"


def _bad_values(good: np.ndarray) -> list[tuple[object, str]]:
    """(value, what the message says) for each kind of bad array derived from ``good``."""
    ragged = [list(good.ravel()[:2]), [0.0]]
    return [
        (good.astype(np.complex128) + 0.5j, "complex numbers"),
        (np.zeros(good.shape, dtype=bool), "bools"),
        (good.astype(str), "strings"),
        (good.astype(object), "objects"),
        ("abc", "strings"),
        (ragged, "ragged nesting"),
    ]


# ------------------------------------------------------------------ item 12: Grasp


def _grasp_fields(hand):
    return {"rotation": np.eye(3), "translation_m": np.array([0.5, 0.0, 0.0]),
            "joint_angles_rad": hand.pose("open").astype(float)}


@pytest.mark.parametrize("field", ["rotation", "translation_m", "joint_angles_rad",
                                   "pregrasp_joints_rad", "squeeze_joints_rad"])
def test_item12_grasp_refuses_arrays_that_are_not_real(field):
    hand = load_hand("shadow")
    fields = _grasp_fields(hand)
    good = fields.get(field, fields["joint_angles_rad"])
    for value, said in _bad_values(good):
        kwargs = dict(fields, **{field: value})
        with pytest.raises(InvalidArgumentError, match=f"^{field} must be an array of real numbers") as caught:
            Grasp(**kwargs)
        assert said in str(caught.value), (field, said, str(caught.value))
    # a real array of the right shape still works, ints included
    assert Grasp(**dict(fields, **{field: good.astype(np.int64) if field != "rotation" else good})) is not None


def test_item12_grasp_batch_refuses_complex_and_bools():
    hand = load_hand("shadow")
    joints = np.tile(hand.pose("open"), (2, 1))
    with pytest.raises(InvalidArgumentError, match="^joint_angles_rad must be an array of real numbers .*complex"):
        GraspBatch(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), joints + 1j)
    with pytest.raises(InvalidArgumentError, match=r"^translations_m must be an array of real numbers of shape \(2, 3\), got bools"):
        GraspBatch(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3), bool), joints)


def test_item12_the_codec_refuses_complex_and_string_actions():
    hand = load_hand("shadow")
    codec = GraspCodec(hand, 0.05)
    good = np.zeros(codec.action_dim)
    good[3], good[7] = 1.0, 1.0
    for value, said in _bad_values(good):
        with pytest.raises(InvalidArgumentError, match="^action must be an array of real numbers") as caught:
            codec.decode(value)
        assert said in str(caught.value)
    with pytest.raises(InvalidArgumentError, match=r"^actions must be an array of real numbers of shape \(B, 31\), got bools"):
        codec.decode_batch(np.zeros((2, codec.action_dim), bool))
    assert codec.decode(good).joint_angles_rad.shape == (hand.n_joints,)


# ------------------------------------------------------------------ item 11: the adapters


@pytest.fixture(scope="module")
def dm_env():
    from cotograsp_gym.envs.dm_env_adapter import CoToGraspDmEnv

    env = CoToGraspDmEnv(hand="shadow", objects=OBJECT, seed=0)
    yield env
    env.close()


def test_item11_the_dm_env_adapter_refuses_what_the_env_refuses(dm_env):
    good = dm_env.action_spec().generate_value().astype(np.float64)
    good[3], good[7] = 1.0, 1.0
    for value, said in _bad_values(good):
        dm_env.reset()
        with pytest.raises(InvalidArgumentError, match=r"^action \(hand shadow\) must be an array of real numbers") as caught:
            dm_env.step(value)
        assert said in str(caught.value)
    dm_env.reset()
    with pytest.raises(InvalidArgumentError, match=r"^action \(hand shadow\) must have shape \(31,\), got \(31, 1\)"):
        dm_env.step(good[:, None])


@pytest.fixture(scope="module")
def refine_env():
    from cotograsp_gym.planners.rl.refine_env import CoToGraspRefineEnv

    env = CoToGraspRefineEnv(hand="shadow", objects=[OBJECT])
    yield env
    env.close()


def test_item11_the_refine_env_refuses_complex_bool_string_and_a_column(refine_env):
    refine_env.reset(seed=0)
    good = np.zeros(refine_env.n_action)
    for value, said in _bad_values(good):
        with pytest.raises(InvalidArgumentError, match="^action must be an array of real numbers") as caught:
            refine_env.step(value)
        assert said in str(caught.value)
    with pytest.raises(InvalidArgumentError, match=rf"^action must have shape \({refine_env.n_action},\), got \({refine_env.n_action}, 1\)"):
        refine_env.step(good[:, None])
    with pytest.raises(InvalidArgumentError, match=rf"^action must have shape \({refine_env.n_action},\), got \(1, {refine_env.n_action}\)"):
        refine_env.step(good[None])
    refine_env.step(good)  # a real action of the right shape still steps


def test_item11_the_residual_check_refuses_complex_and_a_flat_batch():
    from cotograsp_gym.planners.rl.residual import check_actions

    with pytest.raises(InvalidArgumentError, match="complex numbers"):
        check_actions(np.zeros(7) + 1j, 7)
    with pytest.raises(InvalidArgumentError, match="bools"):
        check_actions(np.zeros((2, 7), bool), 7)
    with pytest.raises(InvalidArgumentError, match=r"must have shape \(7,\) or \(rows, 7\) \(7 entries per row\), got \(14,\)"):
        check_actions(np.zeros(14), 7)  # two rows run together are not two rows
    assert check_actions(np.zeros(7), 7).shape == (1, 7)
    assert check_actions(np.zeros((3, 7)), 7).shape == (3, 7)


def test_one_row_of_a_vec_env_is_a_row_and_one_refine_step_is_one_action():
    """A 1-env VecEnv gets (1, n_action) from SB3 (rows=1); the refinement env's step takes
    only (n_action,) (single=True): the two are different requests, not one."""
    from cotograsp_gym.planners.rl.residual import check_actions

    assert check_actions(np.zeros((1, 7)), 7, rows=1).shape == (1, 7)
    with pytest.raises(InvalidArgumentError, match=r"must have shape \(1, 7\), got \(7,\)"):
        check_actions(np.zeros(7), 7, rows=1)
    assert check_actions(np.zeros(7), 7, single=True).shape == (1, 7)
    with pytest.raises(InvalidArgumentError, match=r"must have shape \(7,\), got \(1, 7\)"):
        check_actions(np.zeros((1, 7)), 7, single=True)
