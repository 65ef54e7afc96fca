"""The squeeze rule: pregrasp / grasp / squeeze joint targets from a planned joint vector."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cotograsp_gym.hands import load_hand
from cotograsp_gym.sim.squeeze import SqueezeRule


def _centre(hand) -> np.ndarray:
    return 0.5 * (hand.joint_lower_rad + hand.joint_upper_rad)


def test_defaults():
    rule = SqueezeRule()
    assert rule.pregrasp_open_rad == 0.2
    assert rule.squeeze_torque_nm == 0.3
    assert rule.rule == "uniform" and rule.contact_distance_m == 0.005
    with pytest.raises(dataclasses.FrozenInstanceError):
        rule.rule = "none"  # type: ignore[misc]


def test_targets_lie_within_the_joint_limits(hand_id):
    hand = load_hand(hand_id)
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    rng = np.random.default_rng(0)
    span = upper - lower
    # planned joints inside, at and well beyond the limits
    q = rng.uniform(lower - span, upper + span, size=(200, hand.n_joints))
    q[0], q[1] = lower, upper
    for rule in (SqueezeRule(), SqueezeRule(pregrasp_open_rad=1.0, squeeze_torque_nm=5.0), SqueezeRule(rule="none")):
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
    pregrasp, grasp, squeeze = SqueezeRule(rule="none").targets(hand, q)
    np.testing.assert_array_equal(squeeze, grasp)
    np.testing.assert_array_equal(grasp, q)
    # the pregrasp still opens (only the squeeze is ablated)
    enabled_pregrasp = SqueezeRule().targets(hand, q)[0]
    np.testing.assert_array_equal(pregrasp, enabled_pregrasp)
    assert squeeze is not grasp  # a copy: changing one does not change the other


def test_zero_amounts_give_three_equal_targets(hand_id):
    hand = load_hand(hand_id)
    q = _centre(hand)
    pregrasp, grasp, squeeze = SqueezeRule(pregrasp_open_rad=0.0, squeeze_torque_nm=0.0).targets(hand, q)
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


@pytest.mark.parametrize("field", ["pregrasp_open_rad", "squeeze_torque_nm", "contact_distance_m", "contact_force_n"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), -float("inf")])
def test_invalid_parameters_raise(field, value):
    with pytest.raises(ValueError, match=field):
        SqueezeRule(**{field: value})


# ----------------------------------------------------------------- contact rules


def _contacts(n_joints: int, chains: list[list[int]], normals, points, jacobians=None):
    from cotograsp_gym.sim.squeeze import PlannedContacts

    chain = np.zeros((len(chains), n_joints), dtype=bool)
    for i, joints in enumerate(chains):
        chain[i, joints] = True
    if jacobians is None:
        jacobians = np.zeros((len(chains), 3, n_joints))
    return PlannedContacts(
        points_m=np.asarray(points, dtype=float).reshape(-1, 3),
        normals=np.asarray(normals, dtype=float).reshape(-1, 3),
        distances_m=np.zeros(len(chains)),
        chain_joints=chain,
        point_jacobians=np.asarray(jacobians, dtype=float),
    )


def test_contact_chain_moves_only_closing_joints_upstream_of_touching_bodies(hand_id):
    hand = load_hand(hand_id)
    q = _centre(hand)
    closing = np.flatnonzero(hand.closing_direction != 0)
    chain = [int(closing[0]), int(closing[1]), int(np.flatnonzero(hand.closing_direction == 0)[0])]
    contacts = _contacts(hand.n_joints, [chain], [[1.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    rule = SqueezeRule(rule="contact-chain")
    pregrasp, grasp, squeeze = rule.targets(hand, q, contacts)
    moved = np.flatnonzero(squeeze != grasp)
    np.testing.assert_array_equal(moved, closing[:2])  # the chain's closing joints, nothing else
    step = rule.squeeze_torque_nm / hand.actuator_kp * hand.closing_direction
    np.testing.assert_allclose(squeeze[moved] - q[moved], step[moved], atol=1e-12)
    # the pregrasp opens every closing joint, as the uniform rule does
    np.testing.assert_array_equal(pregrasp, SqueezeRule().targets(hand, q)[0])
    # no touching body: nothing is squeezed
    nothing = _contacts(hand.n_joints, [], np.zeros((0, 3)), np.zeros((0, 3)))
    np.testing.assert_array_equal(rule.targets(hand, q, nothing)[2], q)
    with pytest.raises(ValueError, match="needs the planned grasp's contacts"):
        rule.targets(hand, q)


def test_contact_normal_step_is_jacobian_transpose_force_over_kp():
    hand = load_hand("allegro")  # kp 10 on every joint
    q = _centre(hand)
    n = hand.n_joints
    jacobians = np.zeros((2, 3, n))
    jacobians[0, 0, 1] = 0.05  # joint 1 moves contact 0 along +x at 5 cm per rad
    jacobians[1, 0, 5] = -0.04  # joint 5 moves contact 1 along -x
    contacts = _contacts(n, [[1], [5]], [[1.0, 0, 0], [-1.0, 0, 0]], [[-0.03, 0, 0], [0.03, 0, 0]], jacobians)
    weights = contacts.balanced_weights()
    np.testing.assert_allclose(weights, weights[0])  # opposed pushes balance at equal weights
    assert 0.9 < weights[0] <= 1.0
    rule = SqueezeRule(rule="contact-normal", contact_force_n=2.0)
    _, grasp, squeeze = rule.targets(hand, q, contacts)
    expected = np.zeros(n)
    expected[1] = 2.0 * weights[0] * 0.05 / 10.0
    expected[5] = 2.0 * weights[1] * 0.04 / 10.0
    np.testing.assert_allclose(squeeze - grasp, expected, atol=1e-12)
    # a lone push cannot balance: its force shrinks but does not vanish
    alone = _contacts(n, [[1]], [[1.0, 0, 0]], [[0.0, 0, 0]], jacobians[:1])
    assert 0.0 < alone.balanced_weights()[0] < 0.5
