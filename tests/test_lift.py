"""The ``lift`` protocol: the table placement, each success rule at its edges, the physics on
hand-made grasps, and ``CoToGrasp-v1`` with ``protocol="lift"``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.spec import load_hand
from cotograsp_gym.objects.sets import resolve_objects
from cotograsp_gym.sim.lift import LiftTest
from cotograsp_gym.sim.lift_verdict import Lifted, judge_lift, lift_failure_reason, palm_slices, table_too_deep
from cotograsp_gym.sim.protocols import PROTOCOLS, LiftProtocol, get_protocol
from cotograsp_gym.sim.readings import ObjectSlices
from cotograsp_gym.sim.table import lowest_along_m, resting_placement
from cotograsp_gym.validation import InvalidArgumentError

LIFT = get_protocol("lift")
HANDMADE = Path(__file__).parent / "data" / "handmade_grasps.json"


def _handmade(name: str) -> tuple[dict, Grasp]:
    entry = next(g for g in json.loads(HANDMADE.read_text())["grasps"] if g["name"] == name)
    grasp = Grasp(np.array(entry["rotation"]), np.array(entry["translation_m"]), np.array(entry["joint_angles_rad"]))
    return entry, grasp


# ---------------------------------------------------------------- the table


def test_box_rests_on_a_face_touching_the_table():
    box = resolve_objects(["primitives/box_5cm"])[0]
    placement = resting_placement(box)
    assert np.isclose(np.abs(placement.up).max(), 1.0)  # a face normal of an axis-aligned box
    assert placement.height_m == pytest.approx(-0.025)
    points, _ = box.surface_pool
    assert placement.height_above_m(points).min() == pytest.approx(0.0, abs=1e-9)
    pose = placement.object_to_table_pose
    lowest = min(lowest_along_m(piece, placement.up) for piece in box.pieces)
    assert (pose[:3, :3] @ (lowest * placement.up) + pose[:3, 3])[2] == pytest.approx(0.0, abs=1e-12)


def test_can_stands_upright_and_placement_is_deterministic():
    can = resolve_objects(["primitives/can"])[0]
    first = resting_placement(can)
    again = resting_placement(resolve_objects(["primitives/can"])[0])  # a fresh object, recomputed
    assert abs(first.up[2]) == pytest.approx(1.0)
    np.testing.assert_array_equal(first.up, again.up)
    assert first.height_m == again.height_m


# ---------------------------------------------------------------- the rules at their edges


def test_table_penetration_rule_edges():
    limit = LIFT.max_table_penetration_m
    assert not table_too_deep(LIFT, limit - 1e-4)
    assert table_too_deep(LIFT, limit + 1e-4)


def test_sweep_rule_edges():
    still = np.zeros(10)
    rise = LIFT.lift_height_m
    limit = LIFT.max_table_penetration_m
    assert lift_failure_reason(LIFT, limit - 1e-4, still, rise) is None
    assert lift_failure_reason(LIFT, limit + 1e-4, still, rise) == "table_collision"


def test_slip_limit_edges_and_the_whole_hold_counts():
    limit, rise = LIFT.max_displacement_m, LIFT.lift_height_m
    assert lift_failure_reason(LIFT, 0.0, np.full(10, limit - 1e-4), rise) is None
    assert lift_failure_reason(LIFT, 0.0, np.full(10, limit + 1e-4), rise) == "slip"
    n_steps = LIFT.steps(LIFT.lift_s) + LIFT.steps(LIFT.hold_s)
    late = np.zeros(n_steps)
    late[-1] = limit + 1e-4  # a slip at the hold's very last step fails too
    assert lift_failure_reason(LIFT, 0.0, late, rise) == "slip"


def test_lift_height_rule_edges():
    needed = LIFT.lift_height_m - LIFT.max_displacement_m
    assert lift_failure_reason(LIFT, 0.0, np.zeros(5), needed + 1e-4) is None
    assert lift_failure_reason(LIFT, 0.0, np.zeros(5), needed - 1e-4) == "not_lifted"


def test_stage_lengths_are_the_protocols():
    """15 cm at 0.1 m/s, 3 s of hold, 10 cm of approach at 0.1 m/s, at 4 ms a step."""
    assert LIFT.steps(LIFT.hold_s) == 750
    assert LIFT.steps(LIFT.lift_s) == 375
    assert LIFT.steps(LIFT.approach_s) == 250


def _slices() -> tuple[ObjectSlices, ObjectSlices, int]:
    """Object and palm slices of a made-up state layout: time, object (7), palm (7), then
    velocities (object 6, palm 6)."""
    obj = ObjectSlices(slice(1, 4), slice(4, 8), slice(15, 18))
    return obj, palm_slices(7), 27


def _state(nstate: int, object_m, palm_m) -> np.ndarray:
    state = np.zeros(nstate)
    state[1:4], state[4] = object_m, 1.0
    state[8:11], state[11] = palm_m, 1.0
    return state


def test_judge_reads_slip_in_the_palm_frame():
    """The object rising with the palm has not slipped; one left behind has."""
    obj, palm, nstate = _slices()
    up = np.array([0.0, 0.0, 1.0])
    settled = _state(nstate, [0, 0, 0], [0, 0.05, 0])
    heights = np.linspace(0.0, LIFT.lift_height_m, 50)
    carried = np.stack([_state(nstate, [0, 0, h], [0, 0.05, h]) for h in heights])
    result = judge_lift(LIFT, Lifted(carried, False, settled, 0.0, 0.0, 0.0), obj, palm, up)
    assert result.success and result.displacement_m[0] == pytest.approx(0.0, abs=1e-12)
    dropped = np.stack([_state(nstate, [0, 0, 0], [0, 0.05, h]) for h in heights])
    result = judge_lift(LIFT, Lifted(dropped, False, settled, 0.0, 0.0, 0.0), obj, palm, up)
    assert result.failure_reason == "slip"
    assert result.displacement_m[0] == pytest.approx(LIFT.lift_height_m)
    exploded = carried.copy()
    exploded[3, 1] = np.nan
    result = judge_lift(LIFT, Lifted(exploded, False, settled, 0.0, 0.0, 0.0), obj, palm, up)
    assert result.failure_reason == "unstable_simulation"


# ---------------------------------------------------------------- physics


def test_handmade_power_grasp_lifts_the_can():
    entry, grasp = _handmade("shadow_can_power")
    test = LiftTest(load_hand(entry["hand"]), resolve_objects([entry["object"]])[0], "lift")
    result = test.run(grasp)
    assert result.success, result.failure_reason
    assert result.displacement_m.shape == (1,) and result.displacement_m[0] < LIFT.max_displacement_m
    assert result.final_states.shape[0] == 1
    obj = test.reader.object
    rise = (result.final_states[0, obj.position] - result.settled_state[obj.position]) @ test.placement.up
    assert rise > LIFT.lift_height_m - LIFT.max_displacement_m


def test_a_grasp_under_the_table_fails_on_the_table():
    entry, grasp = _handmade("shadow_can_power")
    test = LiftTest(load_hand(entry["hand"]), resolve_objects([entry["object"]])[0], "lift")
    sunk = dataclasses.replace(grasp, translation_m=grasp.translation_m - 0.08 * test.placement.up)
    assert test.run(sunk).failure_reason in ("table_penetration", "penetration")
    below = dataclasses.replace(grasp, translation_m=grasp.translation_m - 0.3 * test.placement.up)
    assert test.run(below).failure_reason == "table_penetration"


def test_an_approach_through_the_table_is_a_table_collision(monkeypatch):
    """The same grasp, its approach started under the table: the hand sweeps through it."""
    entry, grasp = _handmade("shadow_can_power")
    test = LiftTest(load_hand(entry["hand"]), resolve_objects([entry["object"]])[0], "lift")
    start = grasp.translation_m - 0.25 * test.placement.up
    monkeypatch.setattr(test, "pregrasp_palm_position_m", lambda g: start)
    assert test.run(grasp).failure_reason == "table_collision"


def test_lift_test_refuses_a_shake_protocol():
    with pytest.raises(TypeError, match="LiftProtocol"):
        LiftTest(load_hand("shadow"), resolve_objects(["primitives/can"])[0], "paper")


# ---------------------------------------------------------------- the env


def test_env_checker_passes_with_lift_and_the_table_observed():
    # The marker: the checker's seeded random grasp of it is simulated. A grasp that fails
    # before the simulation reports NaN for what was not measured, and gymnasium's
    # determinism check compares NaN as unequal to itself.
    env = gym.make("CoToGrasp-v1", hand="shadow", objects=["primitives/marker"], protocol="lift", observe_table=True,
                   n_points=64)
    check_env(env.unwrapped, skip_render_check=True)
    env = gym.make("CoToGrasp-v1", hand="shadow", objects="primitives", protocol="lift", observe_table=True,
                   n_points=64)
    obs, _ = env.reset(seed=3)
    plane = obs["table_plane"]
    points = obs["points"]
    assert np.all(points @ plane[:3] - plane[3] >= -1e-4)  # every observed point is above the table
    pose = obs["object_pose_on_table"]  # the resting pose: the table's normal is the table frame's z
    rotation = quat_to_matrix(pose[3:].astype(np.float64))
    np.testing.assert_allclose(rotation @ plane[:3], [0.0, 0.0, 1.0], atol=1e-5)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert list(info["achieved_zones_per_direction"]) == ["hold"]


def test_sb3_checker_flags_only_the_point_arrays_with_the_table_observed():
    import warnings

    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("CoToGrasp-v1", hand="shadow", objects=["primitives/marker"], protocol="lift", observe_table=True,
                   n_points=64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped)
    flagged = {key for w in caught for key in env.unwrapped.observation_space if f" {key} " in str(w.message)}
    assert flagged == {"points", "normals"}


def test_observe_table_needs_a_protocol_with_a_table():
    with pytest.raises(InvalidArgumentError, match="lift"):
        gym.make("CoToGrasp-v1", hand="shadow", objects="primitives", protocol="paper", observe_table=True)


def test_lift_is_a_named_preset():
    assert isinstance(PROTOCOLS["lift"], LiftProtocol)
    assert PROTOCOLS["lift"].object_density_kg_m3 == 500.0


# ---------------------------------------------------------------- the harness


def test_harness_runs_lift_and_shows_the_planner_the_table(tmp_path, monkeypatch):
    """``benchmarks/run.py --protocol lift``: the manifest names the protocol, the records carry
    the lift's verdicts, and the planner's observation holds the table."""
    from cotograsp_gym.benchmarks import run as harness
    from cotograsp_gym.benchmarks.harness.run_folder import read_records
    from cotograsp_gym.planners.template_planner.planner import TemplatePlanner

    seen = []
    plan = TemplatePlanner.plan
    monkeypatch.setattr(TemplatePlanner, "plan", lambda self, obs, *a, **k: seen.append("table_plane" in obs) or plan(self, obs, *a, **k))
    out = tmp_path / "lift"
    code = harness.main(["--planners", "template", "--hands", "shadow", "--objects", "primitives/can",
                         "--topologies", "m1,m21", "--attempts", "1", "--protocol", "lift", "--no-report",
                         "--out", str(out)])
    assert code == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["protocol"]["name"] == "lift" and manifest["protocol"]["lift_height_m"] == 0.15
    rows = read_records(out)
    assert len(rows) == 2 and all(r["protocol"] == "lift" for r in rows)
    lift_reasons = {None, "penetration", "table_penetration", "table_collision", "slip", "not_lifted"}
    assert {r["failure_reason"] for r in rows} <= lift_reasons
    assert seen and all(seen)
