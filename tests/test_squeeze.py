"""The squeeze rule: pregrasp / grasp / squeeze joint targets from a planned joint vector."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cotograsp_gym.hands import load_hand
from cotograsp_gym.squeeze import SqueezeRule


def _centre(hand) -> np.ndarray:
    return 0.5 * (hand.joint_lower_rad + hand.joint_upper_rad)


def test_defaults():
    rule = SqueezeRule()
    assert rule.pregrasp_open_rad == 0.2
    assert rule.squeeze_torque_nm == 0.3
    assert rule.enabled is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        rule.enabled = False  # type: ignore[misc]


def test_targets_lie_within_the_joint_limits(hand_id):
    hand = load_hand(hand_id)
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    rng = np.random.default_rng(0)
    span = upper - lower
    # planned joints inside, at and well beyond the limits
    q = rng.uniform(lower - span, upper + span, size=(200, hand.n_joints))
    q[0], q[1] = lower, upper
    for rule in (SqueezeRule(), SqueezeRule(1.0, 5.0), SqueezeRule(enabled=False)):
        targets = rule.targets(hand, q)
        assert len(targets) == 3
        for target in targets:
            assert target.shape == q.shape and target.dtype == np.float64
            assert np.all(target >= lower) and np.all(target <= upper)
    # the grasp target is the planned vector clipped to the limits
    np.testing.assert_array_equal(SqueezeRule().targets(hand, q)[1], np.clip(q, lower, upper))


def test_closing_joints_move_by_the_rule_in_the_closing_direction(hand_id):
    hand = load_hand(hand_id)
    rule = SqueezeRule()
    direction = hand.closing_direction
    assert set(np.unique(direction)) <= {-1.0, 0.0, 1.0}
    closing = direction != 0
    assert closing.sum() >= 10  # every finger has closing joints
    q = _centre(hand)
    pregrasp, grasp, squeeze = rule.targets(hand, q)
    np.testing.assert_array_equal(grasp, q)
    open_step = rule.pregrasp_open_rad * direction
    squeeze_step = rule.squeeze_torque_nm / hand.actuator_kp * direction
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    # exactly the rule, clipped to the limits
    np.testing.assert_allclose(pregrasp, np.clip(q - open_step, lower, upper), rtol=0, atol=1e-15)
    np.testing.assert_allclose(squeeze, np.clip(q + squeeze_step, lower, upper), rtol=0, atol=1e-15)
    # where no limit is in the way, the joints move by exactly the rule's amounts
    free_open = closing & (q - open_step >= lower) & (q - open_step <= upper)
    free_squeeze = closing & (q + squeeze_step >= lower) & (q + squeeze_step <= upper)
    assert free_open.sum() >= 10 and free_squeeze.sum() >= 10
    np.testing.assert_allclose((q - pregrasp)[free_open], open_step[free_open], atol=1e-12)
    np.testing.assert_allclose(
        (squeeze - q)[free_squeeze], (0.3 / hand.actuator_kp * direction)[free_squeeze], atol=1e-12
    )
    # pregrasp opens and squeeze closes: never the other way
    assert np.all((pregrasp - q)[closing] * direction[closing] <= 0.0)
    assert np.all((squeeze - q)[closing] * direction[closing] >= 0.0)
    assert np.all((squeeze - q)[free_squeeze] * direction[free_squeeze] > 0.0)


def test_squeeze_step_is_torque_over_kp():
    # Shadow's actuators have kp = 1 N m/rad: 0.3 N m -> 0.3 rad; Allegro's kp = 10 -> 0.03 rad
    for hand_id, expected_step in (("shadow", 0.3), ("allegro", 0.03)):
        hand = load_hand(hand_id)
        q = _centre(hand)
        joint = int(np.flatnonzero(hand.closing_direction > 0)[0])  # a J2-type flexion joint
        squeeze = SqueezeRule().targets(hand, q)[2]
        assert squeeze[joint] - q[joint] == pytest.approx(expected_step, abs=1e-12)
        assert squeeze[joint] - q[joint] == pytest.approx(0.3 / hand.actuator_kp[joint], abs=1e-12)


def test_custom_parameters_scale_the_steps(hand_id):
    hand = load_hand(hand_id)
    q = _centre(hand)
    rule = SqueezeRule(pregrasp_open_rad=0.05, squeeze_torque_nm=0.01)
    pregrasp, _, squeeze = rule.targets(hand, q)
    direction = hand.closing_direction
    np.testing.assert_allclose(pregrasp, q - 0.05 * direction, atol=1e-12)
    np.testing.assert_allclose(squeeze, q + 0.01 / hand.actuator_kp * direction, atol=1e-12)


def test_joints_without_closing_direction_do_not_move(hand_id):
    hand = load_hand(hand_id)
    still = hand.closing_direction == 0
    assert still.any()  # abduction / thumb-rotation joints
    rng = np.random.default_rng(1)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(20, hand.n_joints))
    rule = SqueezeRule(pregrasp_open_rad=0.5, squeeze_torque_nm=2.0)
    pregrasp, grasp, squeeze = rule.targets(hand, q)
    np.testing.assert_array_equal(pregrasp[:, still], q[:, still])
    np.testing.assert_array_equal(grasp[:, still], q[:, still])
    np.testing.assert_array_equal(squeeze[:, still], q[:, still])


def test_abduction_joints_are_left_alone():
    shadow = load_hand("shadow")
    still = {n for n, d in zip(shadow.joint_names, shadow.closing_direction) if d == 0}
    assert {"robot0:FFJ3", "robot0:MFJ3", "robot0:RFJ3", "robot0:LFJ3", "robot0:THJ4"} <= still
    # the thumb's distal joint flexes with a negative angle (upstream range [-1.571, 0])
    assert shadow.closing_direction[shadow.joint_names.index("robot0:THJ0")] == -1.0


def test_disabled_squeeze_targets_stay_at_the_grasp(hand_id):
    hand = load_hand(hand_id)
    rng = np.random.default_rng(2)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(10, hand.n_joints))
    pregrasp, grasp, squeeze = SqueezeRule(enabled=False).targets(hand, q)
    np.testing.assert_array_equal(squeeze, grasp)
    np.testing.assert_array_equal(grasp, q)
    # the pregrasp still opens (only the squeeze is ablated)
    enabled_pregrasp = SqueezeRule().targets(hand, q)[0]
    np.testing.assert_array_equal(pregrasp, enabled_pregrasp)
    assert squeeze is not grasp  # a copy: changing one does not change the other


def test_zero_amounts_give_three_equal_targets(hand_id):
    hand = load_hand(hand_id)
    q = _centre(hand)
    pregrasp, grasp, squeeze = SqueezeRule(0.0, 0.0).targets(hand, q)
    np.testing.assert_array_equal(pregrasp, q)
    np.testing.assert_array_equal(squeeze, q)
    np.testing.assert_array_equal(grasp, q)


def test_targets_broadcast_over_leading_dimensions(hand_id):
    hand = load_hand(hand_id)
    rng = np.random.default_rng(3)
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(4, 3, hand.n_joints))
    batched = SqueezeRule().targets(hand, q)
    for target in batched:
        assert target.shape == q.shape
    single = SqueezeRule().targets(hand, q[2, 1])
    for b, s in zip(batched, single):
        np.testing.assert_array_equal(b[2, 1], s)
    # the input is not modified
    q_copy = q.copy()
    SqueezeRule().targets(hand, q)
    np.testing.assert_array_equal(q, q_copy)


def test_at_the_closing_limit_the_squeeze_is_clipped():
    hand = load_hand("shadow")
    j = hand.joint_names.index("robot0:FFJ1")  # closes with +1, range [0, 1.571]
    q = _centre(hand)
    q[j] = hand.joint_upper_rad[j]
    pregrasp, _, squeeze = SqueezeRule().targets(hand, q)
    assert squeeze[j] == hand.joint_upper_rad[j]
    assert pregrasp[j] == pytest.approx(hand.joint_upper_rad[j] - 0.2, abs=1e-12)
    q[j] = hand.joint_lower_rad[j]
    pregrasp, _, squeeze = SqueezeRule().targets(hand, q)
    assert pregrasp[j] == hand.joint_lower_rad[j]
    assert squeeze[j] == pytest.approx(hand.joint_lower_rad[j] + 0.3, abs=1e-12)


@pytest.mark.parametrize("field", ["pregrasp_open_rad", "squeeze_torque_nm"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), -float("inf")])
def test_invalid_parameters_raise(field, value):
    with pytest.raises(ValueError, match=field):
        SqueezeRule(**{field: value})
