"""Shake test acceptance: hand-made grasps hold and are labelled right; clear failures fail.

The four hand-made grasps (Shadow / Allegro x power wrap of primitives/can / pinch of
primitives/box_3cm) are hand-written palm poses whose joints were found by closing onto the
object in simulation: ``tests/data/make_handmade_grasps.py`` builds
``tests/data/handmade_grasps.json``. These tests re-run the shake test on them; the
"measured" block of the JSON is only a record.
"""

from __future__ import annotations

import dataclasses
import json
import math
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim.contacts import geometric_zones, held_zones
from cotograsp_gym.sim.shake import (
    DIRECTION_NAMES,
    DIRECTIONS,
    MAX_OBJECT_SPEED_M_S,
    PROTOCOLS,
    ShakeResult,
    ShakeTest,
)
from cotograsp_gym.taxonomy import get_topology
from cotograsp_gym.topology import classify

DATA = Path(__file__).parent / "data" / "handmade_grasps.json"
HANDMADE = {g["name"]: g for g in json.loads(DATA.read_text())["grasps"]}
NAMES = tuple(HANDMADE)
HANDS = ("shadow", "allegro")


@lru_cache(maxsize=None)
def shake_test(hand_id: str, object_id: str, protocol: str = "paper") -> ShakeTest:
    return ShakeTest(load_hand(hand_id), get_object(object_id), protocol)


def reference_grasp(name: str) -> Grasp:
    entry = HANDMADE[name]
    return Grasp(entry["rotation"], entry["translation_m"], entry["joint_angles_rad"])


def reference_test(name: str) -> ShakeTest:
    entry = HANDMADE[name]
    return shake_test(entry["hand"], entry["object"], entry["protocol"])


@lru_cache(maxsize=None)
def reference_result(name: str) -> ShakeResult:
    return reference_test(name).run(reference_grasp(name))


def held_zone_set(test: ShakeTest, result: ShakeResult) -> frozenset[int]:
    """Post-physics zones: geometric zones at the end of each direction, majority-combined."""
    handprint = load_handprint(test.hand, "dense")
    data = mujoco.MjData(test.model)
    per_direction = []
    for final in result.final_states:
        mujoco.mj_setState(test.model, data, final, ShakeTest.STATE_SPEC)
        mujoco.mj_forward(test.model, data)
        per_direction.append(geometric_zones(test.scene, data, test.obj, handprint))
    return held_zones(per_direction)


def test_reference_data_covers_both_hands_and_kinds():
    kinds = {(g["hand"], g["object"], g["kind"]) for g in HANDMADE.values()}
    assert kinds == {
        (hand, obj, kind)
        for hand in HANDS
        for obj, kind in (("primitives/can", "power"), ("primitives/box_3cm", "pinch"))
    }
    assert all(g["protocol"] == "paper" for g in HANDMADE.values())


@pytest.mark.parametrize("name", NAMES)
def test_reference_grasp_holds_under_paper(name):
    result = reference_result(name)
    protocol = reference_test(name).protocol
    assert result.penetration_m <= protocol.max_initial_penetration_m
    assert result.success, (
        f"{name}: failure_reason={result.failure_reason}, "
        f"displacement_m={np.round(result.displacement_m, 4).tolist()}"
    )
    assert result.failure_reason is None
    assert np.all(result.displacement_m <= protocol.max_displacement_m)
    assert result.max_contact_force_n <= protocol.max_contact_force_n
    assert result.final_states.shape == (len(DIRECTIONS), reference_test(name).nstate)


@pytest.mark.parametrize("name", NAMES)
def test_reference_grasp_topology(name):
    test, result = reference_test(name), reference_result(name)
    assert result.final_states is not None, f"{name}: not simulated ({result.failure_reason})"
    zones = held_zone_set(test, result)
    topology = classify(zones, test.hand.library)
    assert topology.matched, f"{name}: held zones {sorted(zones)} -> {topology.label}"
    template = get_topology(topology.label)
    if HANDMADE[name]["kind"] == "power":
        assert template.palm, f"{name}: {topology.label} ({sorted(zones)}) is not a palm template"
    else:
        assert template.group == "Precision", (
            f"{name}: {topology.label} ({sorted(zones)}) is {template.group}, not Precision"
        )


@pytest.mark.parametrize("hand_id", HANDS)
def test_open_hand_far_from_object_fails_on_displacement(hand_id):
    """Nothing touches the object: the 0.05 N push moves the 100 g object ~0.25 m in 1 s.

    The palm is 35 cm from the object, off every shake axis: the closest point of the six
    0.25 m paths is 28 cm away, more than the hand's reach (< 0.2 m) plus the cube's corner.
    """
    hand = load_hand(hand_id)
    test = shake_test(hand_id, "primitives/box_3cm")
    translation = np.array([0.2, 0.2, 0.2])
    result = test.run(Grasp(np.eye(3), translation, hand.pose("open")))
    assert not result.success
    assert result.failure_reason == "displacement"
    assert result.penetration_m == 0.0
    # The palm stays on its mocap target and nothing touches the object while closing.
    settled = mujoco.MjData(test.model)
    mujoco.mj_setState(test.model, settled, result.settled_state, ShakeTest.STATE_SPEC)
    palm = settled.qpos[test.scene.palm_qpos : test.scene.palm_qpos + 3]
    assert np.linalg.norm(palm - translation) < 1e-3, f"palm left its pose: at {palm}"
    obj = settled.qpos[test.scene.object_qpos : test.scene.object_qpos + 3]
    assert np.linalg.norm(obj) < 1e-9, f"object moved before the shake: at {obj}"
    # Free flight under a constant force (semi-implicit Euler: a dt^2 n (n + 1) / 2).
    protocol = test.protocol
    n, dt = protocol.steps(protocol.hold_s), protocol.physics.timestep_s
    free_flight = protocol.force_n / protocol.object_mass_kg * dt**2 * n * (n + 1) / 2
    np.testing.assert_allclose(result.displacement_m, free_flight, rtol=1e-3)
    assert abs(free_flight - 0.25) < 0.002


@pytest.mark.parametrize("hand_id", HANDS)
def test_grasp_inside_object_fails_on_penetration_without_simulating(hand_id):
    hand = load_hand(hand_id)
    test = shake_test(hand_id, "primitives/can")
    result = test.run(Grasp(np.eye(3), np.zeros(3), hand.pose("open")))
    assert not result.success
    assert result.failure_reason == "penetration"
    assert result.penetration_m > test.protocol.max_initial_penetration_m
    assert result.settled_state is None and result.final_states is None
    assert np.all(np.isnan(result.displacement_m))
    assert set(result.timings_s) == {"check"}


@pytest.mark.parametrize("name", ["shadow_can_power", "allegro_box_3cm_pinch"])
def test_batched_rollout_matches_plain_mj_step(name):
    """Direction +x of the batched shake = an mj_step loop from the same settled state."""
    test, grasp, result = reference_test(name), reference_grasp(name), reference_result(name)
    assert result.settled_state is not None
    protocol = test.protocol
    _, _, squeeze = test.joint_targets(grasp)
    data = mujoco.MjData(test.model)
    test.set_grasp_state(data, grasp, squeeze)  # mocap at the grasp pose
    mujoco.mj_setState(test.model, data, result.settled_state, ShakeTest.STATE_SPEC)
    data.ctrl[:] = test._ctrl(squeeze)
    data.xfrc_applied[:] = 0.0
    data.xfrc_applied[test.scene.object_body, :3] = protocol.force_n * DIRECTIONS[0]
    for _ in range(protocol.steps(protocol.hold_s)):
        mujoco.mj_step(test.model, data)
    final = mujoco.MjData(test.model)
    mujoco.mj_setState(test.model, final, result.final_states[0], ShakeTest.STATE_SPEC)
    q = slice(test.scene.object_qpos, test.scene.object_qpos + 3)
    np.testing.assert_allclose(data.qpos[q], final.qpos[q], rtol=0, atol=1e-7)


def test_shake_is_deterministic():
    name = "shadow_box_3cm_pinch"
    first = reference_result(name)
    again = reference_test(name).run(reference_grasp(name))
    entry = HANDMADE[name]
    fresh = ShakeTest(load_hand(entry["hand"]), get_object(entry["object"]), "paper").run(
        reference_grasp(name)
    )
    for other in (again, fresh):
        assert other.success == first.success and other.failure_reason == first.failure_reason
        np.testing.assert_array_equal(other.displacement_m, first.displacement_m)
        np.testing.assert_array_equal(other.rotation_rad, first.rotation_rad)
        np.testing.assert_array_equal(other.final_states, first.final_states)


@pytest.mark.parametrize("name", ["shadow_can_power", "allegro_box_3cm_pinch"])
def test_blow_up_is_reported_as_unstable_simulation(name, tmp_path, monkeypatch):
    """An absurd perturbation (1e9 N) is a failure with a reason, never an exception."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its bad-QACC warnings to ./MUJOCO_LOG.TXT
    entry = HANDMADE[name]
    protocol = dataclasses.replace(PROTOCOLS["paper"], name="absurd_force", force_n=1e9)
    test = ShakeTest(load_hand(entry["hand"]), get_object(entry["object"]), protocol)
    result = test.run(reference_grasp(name))
    assert not result.success
    assert result.failure_reason == "unstable_simulation"


# ------------------------------------------------------------------ each failure rule, at its edge


def far_grasp(hand) -> Grasp:
    """The open hand 35 cm from the object, off every shake axis: the object flies free."""
    return Grasp(np.eye(3), [0.2, 0.2, 0.2], hand.pose("open"))


def free_flight_force_n(protocol, displacement_m: float) -> float:
    """The force that moves the free object ``displacement_m`` in the hold (semi-implicit
    Euler: x = a dt^2 n (n + 1) / 2)."""
    n, dt = protocol.steps(protocol.hold_s), protocol.physics.timestep_s
    return displacement_m * protocol.object_mass_kg / (dt**2 * n * (n + 1) / 2)


def with_rules(name: str, base: str = "paper", **changes) -> ShakeTest:
    entry = HANDMADE[name]
    protocol = dataclasses.replace(PROTOCOLS[base], name=f"{base}-edited", **changes)
    return ShakeTest(load_hand(entry["hand"]), get_object(entry["object"]), protocol)


@pytest.mark.parametrize(("flight_m", "reason"), [(0.019, None), (0.021, "displacement")])
def test_free_flight_just_under_and_over_the_2_cm_limit(flight_m, reason):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    paper = PROTOCOLS["paper"]
    assert paper.max_displacement_m == 0.02
    protocol = dataclasses.replace(paper, name="edge", force_n=free_flight_force_n(paper, flight_m))
    hand = load_hand("shadow")
    result = ShakeTest(hand, get_object("primitives/box_3cm"), protocol).run(far_grasp(hand))
    np.testing.assert_allclose(result.displacement_m, flight_m, rtol=1e-3)
    assert result.failure_reason == reason and result.success is (reason is None)
    # the env applies the same rule
    env = CoToGraspEnv(hand="shadow", objects="primitives/box_3cm", protocol=protocol)
    env.reset(seed=0)
    info = env.step_grasp(far_grasp(hand))[4]
    assert info["failure_reason"] == reason and info["displacement_m"] == pytest.approx(flight_m, rel=1e-3)


@pytest.mark.parametrize(("speed_m_s", "reason"), [(150.0, "displacement"), (250.0, "unstable_simulation")])
def test_object_faster_than_200_m_s_is_an_unstable_simulation(speed_m_s, reason):
    """A free flight is finite and raises no MuJoCo warning: only the speed check fires."""
    paper = PROTOCOLS["paper"]
    assert MAX_OBJECT_SPEED_M_S == 200.0
    n, dt = paper.steps(paper.hold_s), paper.physics.timestep_s
    force = speed_m_s / (n * dt) * paper.object_mass_kg  # v = a n dt at the end of the hold
    hand = load_hand("shadow")
    protocol = dataclasses.replace(paper, name="fast", force_n=force)
    result = ShakeTest(hand, get_object("primitives/box_3cm"), protocol).run(far_grasp(hand))
    assert result.failure_reason == reason
    assert np.all(np.isfinite(result.displacement_m)) == (reason == "displacement")


def test_instability_while_closing_is_a_failure_before_the_shake(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to ./MUJOCO_LOG.TXT
    test = with_rules("shadow_can_power")
    damping = test.model.dof_damping.copy()  # compiled scenes are shared: put it back after
    test.model.dof_damping[:] = -1e3  # negative damping: the close rollout blows up
    try:
        result = test.run(reference_grasp("shadow_can_power"))
    finally:
        test.model.dof_damping[:] = damping
    assert result.failure_reason == "unstable_simulation" and not result.success
    assert result.settled_state is None and set(result.timings_s) == {"check", "close"}


def test_contact_force_rule_fires_above_its_threshold_only():
    name = "shadow_can_power"
    measured = reference_result(name).max_contact_force_n  # paper: 500 N, not reached
    assert reference_result(name).success and 1.0 < measured < PROTOCOLS["paper"].max_contact_force_n
    over = with_rules(name, max_contact_force_n=measured * 0.99).run(reference_grasp(name))
    assert over.failure_reason == "contact_force" and over.max_contact_force_n == pytest.approx(measured)
    under = with_rules(name, max_contact_force_n=measured * 1.01).run(reference_grasp(name))
    assert under.success
    unchecked = with_rules(name, max_contact_force_n=None).run(reference_grasp(name))
    assert unchecked.success and math.isnan(unchecked.max_contact_force_n)


def test_rotation_rule_fires_above_its_threshold_only():
    name = "shadow_box_3cm_pinch"
    bench = with_rules(name, "bench").run(reference_grasp(name))
    turned = float(bench.rotation_rad.max())
    assert bench.success and 0.01 < turned < PROTOCOLS["bench"].max_rotation_rad  # 15 deg
    over = with_rules(name, "bench", max_rotation_rad=turned * 0.99).run(reference_grasp(name))
    assert over.failure_reason == "rotation"
    assert with_rules(name, "bench", max_rotation_rad=turned * 1.01).run(reference_grasp(name)).success


def test_displacement_beats_rotation_beats_contact_force():
    name, grasp = "shadow_can_power", reference_grasp("shadow_can_power")
    everything = {"max_displacement_m": 0.0, "max_rotation_rad": 0.0, "max_contact_force_n": 0.0}
    assert with_rules(name, **everything).run(grasp).failure_reason == "displacement"
    everything["max_displacement_m"] = 1.0
    assert with_rules(name, **everything).run(grasp).failure_reason == "rotation"
    everything["max_rotation_rad"] = None
    assert with_rules(name, **everything).run(grasp).failure_reason == "contact_force"


def hold_trajectory(test: ShakeTest, grasp: Grasp, settled: np.ndarray, direction: int):
    """Object positions and rotation angles (from identity) at every step of one direction's
    hold, stepped with plain mj_step (independent of the batched rollout)."""
    protocol = test.protocol
    _, _, squeeze = test.joint_targets(grasp)
    data = mujoco.MjData(test.model)
    test.set_grasp_state(data, grasp, squeeze)
    mujoco.mj_setState(test.model, data, settled, ShakeTest.STATE_SPEC)
    data.ctrl[:] = test._ctrl(squeeze)
    data.xfrc_applied[:] = 0.0
    data.xfrc_applied[test.scene.object_body, :3] = protocol.force_n * DIRECTIONS[direction]
    start = test.scene.object_qpos
    positions, angles = [], []
    for _ in range(protocol.steps(protocol.hold_s)):
        mujoco.mj_step(test.model, data)
        positions.append(data.qpos[start : start + 3].copy())
        angles.append(2.0 * np.arccos(min(1.0, abs(data.qpos[start + 3]))))  # object starts at identity
    return np.array(positions), np.array(angles)


def test_bench_judges_the_worst_displacement_over_the_hold_from_the_initial_pose():
    """bench: judge_over_trajectory and displacement_from_initial. On this pinch the object
    moves back during the +z hold, so the worst displacement is not the final one."""
    name, grasp = "allegro_box_3cm_pinch", reference_grasp("allegro_box_3cm_pinch")
    test = with_rules(name, "bench")
    assert test.protocol.judge_over_trajectory and test.protocol.displacement_from_initial
    result = test.run(grasp)
    at_end = with_rules(name, "bench", judge_over_trajectory=False).run(grasp)
    from_settled = with_rules(name, "bench", displacement_from_initial=False).run(grasp)
    settled_data = mujoco.MjData(test.model)
    test.load_state(settled_data, result.settled_state)
    settled_pos = settled_data.qpos[test.scene.object_qpos : test.scene.object_qpos + 3].copy()
    assert np.linalg.norm(settled_pos) > 1e-4  # the squeeze moved it: the two origins differ
    for direction in range(len(DIRECTIONS)):
        positions, angles = hold_trajectory(test, grasp, result.settled_state, direction)
        from_origin = np.linalg.norm(positions, axis=1)  # the object starts at the origin
        assert result.displacement_m[direction] == pytest.approx(from_origin.max(), abs=1e-6)
        assert result.rotation_rad[direction] == pytest.approx(angles.max(), abs=1e-6)
        assert at_end.displacement_m[direction] == pytest.approx(from_origin[-1], abs=1e-6)
        moved = np.linalg.norm(positions - settled_pos, axis=1)
        assert from_settled.displacement_m[direction] == pytest.approx(moved.max(), abs=1e-6)
    plus_z = DIRECTION_NAMES.index("+z")
    assert result.displacement_m[plus_z] > at_end.displacement_m[plus_z] + 1e-4


def test_planner_supplied_targets_replace_the_rule_and_change_the_rollout():
    name = NAMES[0]
    test, grasp = reference_test(name), reference_grasp(name)
    rule_pregrasp, planned, rule_squeeze = test.joint_targets(grasp)
    own = grasp.with_targets(planned, planned)  # the planner asks for no approach and no squeeze
    pregrasp, planned_again, squeeze = test.joint_targets(own)
    np.testing.assert_array_equal(pregrasp, planned)
    np.testing.assert_array_equal(squeeze, planned)
    np.testing.assert_array_equal(planned_again, planned)
    assert not np.allclose(rule_squeeze, planned)  # the rule would have squeezed
    beyond = grasp.with_targets(None, test.hand.joint_upper_rad + 1.0)  # clipped to the limits
    np.testing.assert_array_equal(test.joint_targets(beyond)[2], test.hand.joint_upper_rad)
    np.testing.assert_array_equal(test.joint_targets(beyond)[0], rule_pregrasp)
    held = test.run(own)
    if held.settled_state is not None:
        assert not np.allclose(held.settled_state, reference_result(name).settled_state)


def test_contact_chain_on_a_real_grasp_squeezes_only_the_touching_fingers():
    from cotograsp_gym.sim.squeeze import SqueezeRule

    name = "shadow_box_3cm_pinch"
    entry = HANDMADE[name]
    test = ShakeTest(load_hand("shadow"), get_object(entry["object"]), "paper", SqueezeRule(rule="contact-chain"))
    grasp = reference_grasp(name)
    pregrasp, planned, squeeze = test.joint_targets(grasp)
    data = test.data  # joint_targets left the hand at the planned grasp
    contacts = test.planned_contacts(data)
    assert len(contacts) >= 2  # a pinch: at least two bodies touch
    moved = squeeze != planned
    closing = test.hand.closing_direction != 0
    assert moved.any()
    assert not np.any(moved & ~(contacts.touching_joints & closing))
    assert np.any(closing & ~contacts.touching_joints)  # some finger is left where it was planned
    uniform = ShakeTest(load_hand("shadow"), get_object(entry["object"]), "paper").joint_targets(grasp)
    np.testing.assert_array_equal(pregrasp, uniform[0])
    np.testing.assert_array_equal(squeeze[moved], uniform[2][moved])
    assert test.run(grasp).squeeze_source == "contact-chain"


def test_reference_protocol_settles_at_the_plan_then_shakes_six_phases_in_one_trajectory():
    name = "allegro_can_power"
    entry = HANDMADE[name]
    hand, obj = load_hand("allegro"), get_object(entry["object"])
    test = ShakeTest(hand, obj, "reference")
    protocol = test.protocol
    assert protocol.sequential_directions and protocol.squeeze.rule == "none"
    np.testing.assert_allclose(test.kp, 10_000.0)  # docs/sources.md#isaac-settings stiffness on every joint
    body = test.scene.object_body
    assert test.model.body_subtreemass[body] == pytest.approx(500.0 * obj.volume_m3, rel=1e-6)
    grasp = reference_grasp(name)
    pregrasp, planned, squeeze = test.joint_targets(grasp)
    np.testing.assert_array_equal(pregrasp, planned)
    np.testing.assert_array_equal(squeeze, planned)
    result = test.run(grasp)
    assert result.squeeze_source == "none"
    # the same physics stepped by hand: settle at the plan, then the six phases back to back
    data = mujoco.MjData(test.model)
    test.set_grasp_state(data, grasp, planned)
    n_settle = protocol.steps(protocol.close_s) + protocol.steps(protocol.squeeze_s)
    n_hold = protocol.steps(protocol.hold_s)
    assert protocol.steps(protocol.close_s) == 0 and n_settle == 42  # 1/6 s at 4 ms
    for _ in range(n_settle):
        mujoco.mj_step(test.model, data)
    settled_pos = data.qpos[test.scene.object_qpos : test.scene.object_qpos + 3].copy()
    data.qacc_warmstart[:] = 0.0  # the shake rollout starts from a zero warm start
    for d, direction in enumerate(DIRECTIONS):
        data.xfrc_applied[body, :3] = protocol.force_n * direction
        for _ in range(n_hold):
            mujoco.mj_step(test.model, data)
        end_pos = data.qpos[test.scene.object_qpos : test.scene.object_qpos + 3]
        assert result.displacement_m[d] == pytest.approx(np.linalg.norm(end_pos - settled_pos), abs=1e-6)
    # judged start to end: the verdict reads the last phase only
    assert result.success == bool(result.displacement_m[-1] <= protocol.max_displacement_m)
