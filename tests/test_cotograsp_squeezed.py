"""The CoToGrasp planner's squeezed configuration Q_s* (paper supp. J)."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.cotograsp.squeezed import SQUEEZE_STEP_M, BarycentreSqueeze

HANDMADE = {g["name"]: g for g in json.loads((Path(__file__).parent / "data" / "handmade_grasps.json").read_text())["grasps"]}


def _zone_points(squeezer: BarycentreSqueeze, q: np.ndarray, zones) -> np.ndarray:
    data = mujoco.MjData(squeezer.model)
    data.qpos[:] = q
    mujoco.mj_forward(squeezer.model, data)
    return np.array([
        data.xpos[body] + data.xmat[body].reshape(3, 3) @ local
        for zone in sorted(zones) for body, local in squeezer.zone_points.get(zone, [])
    ])


@pytest.mark.parametrize("name", ["shadow_box_3cm_pinch", "allegro_box_3cm_pinch"])
def test_involved_links_move_toward_the_centre_and_nothing_else_moves(name):
    entry = HANDMADE[name]
    hand = load_hand(entry["hand"])
    grasp = Grasp(entry["rotation"], entry["translation_m"], entry["joint_angles_rad"])
    squeezer = BarycentreSqueeze(hand)
    zones = hand.template_zones("m9") if hand.id == "shadow" else hand.template_zones("m3")
    centre = np.zeros(3)
    squeezed = squeezer.squeezed_joints(grasp, zones, centre)
    q = np.clip(grasp.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad)
    assert np.all(squeezed >= hand.joint_lower_rad) and np.all(squeezed <= hand.joint_upper_rad)
    before, after = _zone_points(squeezer, q, zones), _zone_points(squeezer, squeezed, zones)
    centre_palm = grasp.rotation.T @ (centre - grasp.translation_m)
    closer = np.linalg.norm(before - centre_palm, axis=1) - np.linalg.norm(after - centre_palm, axis=1)
    assert closer.mean() > 0.3 * SQUEEZE_STEP_M  # the zone points approach the centre
    assert np.all(np.linalg.norm(after - before, axis=1) < 3 * SQUEEZE_STEP_M)
    # only joints upstream of the involved links move
    model = squeezer.model
    involved = {body for zone in zones for body, _ in squeezer.zone_points.get(zone, [])}
    upstream = set()
    for body in involved:
        while body > 0:
            upstream.update(range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]))
            body = int(model.body_parentid[body])
    moved = set(np.flatnonzero(np.abs(squeezed - q) > 1e-12).tolist())
    assert moved and moved <= upstream
    supplied = squeezer.supply(grasp, zones, centre)
    np.testing.assert_array_equal(supplied.squeeze_joints_rad, squeezed)
    assert supplied.pregrasp_joints_rad is None and supplied.allclose(grasp.with_targets(None, squeezed))


def test_a_palm_only_template_or_zero_step_squeezes_nothing():
    hand = load_hand("shadow")
    entry = HANDMADE["shadow_can_power"]
    grasp = Grasp(entry["rotation"], entry["translation_m"], entry["joint_angles_rad"])
    palm_zones = [z for z in range(1, 23) if z not in BarycentreSqueeze(hand).zone_points]
    assert palm_zones  # zones that lie on the palm only
    q = np.clip(grasp.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad)
    np.testing.assert_array_equal(BarycentreSqueeze(hand).squeezed_joints(grasp, palm_zones, np.zeros(3)), q)
    np.testing.assert_array_equal(BarycentreSqueeze(hand, 0.0).squeezed_joints(grasp, hand.template_zones("m21"), np.zeros(3)), q)
    with pytest.raises(ValueError, match="squeeze_step_m"):
        BarycentreSqueeze(hand, -0.01)


def test_the_planner_supplies_q_s_star_by_default_and_not_when_told_not_to():
    from cotograsp_gym import planners
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest

    env = CoToGraspEnv(hand="allegro", objects="primitives/can")
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    plain = planners.make("cotograsp", hand="allegro", max_rounds=1, supply_squeeze=False)
    supplied = planners.make("cotograsp", hand="allegro", max_rounds=1)
    a = plain.plan_unit([PlanRequest(obs, 3, 1)]).grasps[0][0]
    b = supplied.plan_unit([PlanRequest(obs, 3, 1)]).grasps[0][0]
    assert a.squeeze_joints_rad is None and b.squeeze_joints_rad is not None
    assert Grasp(b.rotation, b.translation_m, b.joint_angles_rad).allclose(a)  # same grasp, plus Q_s*
    centre = np.asarray(obs["points"], dtype=float).mean(axis=0)
    expected = BarycentreSqueeze(load_hand("allegro")).squeezed_joints(a, load_hand("allegro").template_zones("m3"), centre)
    np.testing.assert_allclose(b.squeeze_joints_rad, expected)
    assert env.score_grasps([b], ["m3"])[0]["squeeze_source"] == "planner"


@pytest.mark.parametrize("name", ["shadow_box_3cm_pinch", "allegro_box_3cm_pinch"])
def test_template_chain_squeeze_closes_the_template_digits_and_opens_the_rest(name):
    from cotograsp_gym.planners.cotograsp.squeezed import TemplateChainSqueeze

    entry = HANDMADE[name]
    hand = load_hand(entry["hand"])
    grasp = Grasp(entry["rotation"], entry["translation_m"], entry["joint_angles_rad"])
    squeezer = TemplateChainSqueeze(hand)
    zones = hand.template_zones("m3")  # index distal + thumb distal on both hands
    q = np.clip(grasp.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad)
    squeezed = squeezer.squeezed_joints(grasp, zones)
    assert np.all(squeezed >= hand.joint_lower_rad) and np.all(squeezed <= hand.joint_upper_rad)
    used = np.zeros(hand.n_joints, dtype=bool)
    for zone in zones:
        used |= squeezer.zone_chains[zone]
    closing = (hand.closing_direction != 0) & (squeezed != np.clip(q, hand.joint_lower_rad, hand.joint_upper_rad))
    step = (squeezed - q) * hand.closing_direction
    assert used.any() and (~used & (hand.closing_direction != 0)).any()
    assert np.all(step[used & closing] > 0)  # the template's digits close ...
    assert np.all(step[~used & closing] < 0)  # ... the others open
    np.testing.assert_array_equal(squeezed[hand.closing_direction == 0], q[hand.closing_direction == 0])
    opened = ~used & (hand.closing_direction != 0) & (q - squeezer.retract_rad * hand.closing_direction >= hand.joint_lower_rad) & (
        q - squeezer.retract_rad * hand.closing_direction <= hand.joint_upper_rad)
    np.testing.assert_allclose(step[opened], -squeezer.retract_rad)
    supplied = squeezer.supply(grasp, zones)
    np.testing.assert_array_equal(supplied.squeeze_joints_rad, squeezed)
    assert supplied.pregrasp_joints_rad is None


def test_unknown_supplied_squeeze_names_the_choices():
    from cotograsp_gym.planners.cotograsp.planner import make_squeezer

    hand = load_hand("allegro")
    assert make_squeezer(hand, False) is None
    assert type(make_squeezer(hand, True)).__name__ == "BarycentreSqueeze"
    with pytest.raises(ValueError, match="barycentre.*template-chain"):
        make_squeezer(hand, "tight")
