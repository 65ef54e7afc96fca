"""The compliance-stages diagnostic: where the requested label is lost, and the planner's
per-grasp candidate report it reads."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cotograsp_gym.benchmarks.rescoring.compliance_stages import LOST_AT, read_rows, stage_of_loss, summarise, write_summary


def test_the_first_stage_whose_label_differs_is_where_the_label_is_lost():
    assert stage_of_loss("m3", "m4", "m3", True, "m3") == "map"
    assert stage_of_loss("m3", "m3", "m21", True, "m3") == "optimiser"
    assert stage_of_loss("m3", "m3", "m3", False, "m3") == "physics"
    assert stage_of_loss("m3", "m3", "m3", True, "m21") == "physics"
    assert stage_of_loss("m3", "m3", "m3", True, "m3") == "kept"


def _row(topology, lost_at, passed=True, hand="allegro"):
    labels = {"map": ("m9", "m9", "m9"), "optimiser": (topology, "m9", "m9"), "physics": (topology, topology, "m9"),
              "kept": (topology, topology, topology)}[lost_at]
    return {"variant": "v", "hand": hand, "object": "o", "topology": topology, "passed_checks": passed,
            "map_label": labels[0], "pre_label": labels[1], "post_label": labels[2], "is_success": True,
            "extra_pre": 1, "missing_pre": 2, "lost_at": lost_at}


def test_summary_shares_add_up_per_row_and_follow_the_data():
    rows = [_row("m3", "kept"), _row("m3", "optimiser"), _row("m3", "map", passed=False), _row("m21", "physics")]
    _, table = summarise(rows, {"allegro": ["m3", "m21"]})
    by_scope = {e["scope"]: e for e in table}
    m3 = by_scope["m3"]
    assert m3["grasps"] == 3
    assert m3["passed_checks"] == pytest.approx(2 / 3)
    assert m3["lost_at_kept"] == pytest.approx(1 / 3) and m3["lost_at_optimiser"] == pytest.approx(1 / 3)
    for entry in table:
        assert sum(entry[f"lost_at_{s}"] for s in LOST_AT) == pytest.approx(1.0)
    assert by_scope["all"]["grasps"] == 4 and by_scope["all"]["post_match"] == pytest.approx(1 / 4)
    assert by_scope["Power"]["lost_at_physics"] == 1.0  # m21 is a power topology


def test_summary_rebuilds_the_same_bytes_and_a_corrupt_line_is_named(tmp_path):
    rows = [_row("m3", "kept"), _row("m21", "physics")]
    (tmp_path / "stages.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    first = write_summary(tmp_path)
    assert write_summary(tmp_path) == first and (tmp_path / "stages.csv").exists()
    with open(tmp_path / "stages.jsonl", "a") as handle:
        handle.write("{not json\n")
    with pytest.raises(SystemExit, match=r"stages.jsonl:3"):
        read_rows(tmp_path / "stages.jsonl")


def test_cotograsp_reports_each_grasps_candidate():
    from cotograsp_gym import planners
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest

    planner = planners.make("cotograsp", hand="allegro", max_rounds=1)
    env = CoToGraspEnv(hand="allegro", objects=["primitives/box_3cm"])
    requests = []
    for topology in ("m3", "m21"):
        obs, _ = env.reset(seed=0, options={"topology": topology})
        requests.append(PlanRequest(obs, 0, 1))
    unit = planner.plan_unit(requests)
    assert [len(a) for a in unit.grasps] == [1, 1]
    assert [len(c) for c in unit.grasp_info] == [1, 1]
    for entry in (c[0] for c in unit.grasp_info):
        assert isinstance(entry["passed_checks"], bool)
        assert all(1 <= z <= planner.hand.n_zones for z in entry["predicted_zones"])


def test_contact_estimate_reads_the_zones_the_surface_touches():
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser

    hand = load_hand("allegro")
    optimiser = JointOptimiser(hand)
    q = hand.pose("open")[None]
    transforms = optimiser.kinematics.body_transforms(__import__("torch").as_tensor(q, dtype=__import__("torch").float32))
    handprint = optimiser.full_handprint
    body = handprint.body_index
    posed = (np.einsum("nij,nj->ni", transforms[0, body, :3, :3].numpy(), handprint.points_body_m) + transforms[0, body, :3, 3].numpy())
    pick = handprint.zone == 10  # one zone's points, as the observed surface
    normals = np.tile([0.0, 0.0, 1.0], (int(pick.sum()), 1))
    identity, origin = np.eye(3)[None], np.zeros((1, 3))
    touched = optimiser.contact_zones(q, identity, origin, posed[pick], normals)[0]
    assert 10 in touched and len(touched) < hand.n_zones
    far = optimiser.contact_zones(q, identity, origin, posed[pick] + [1.0, 0.0, 0.0], normals)[0]
    assert far == frozenset()


@pytest.mark.parametrize("bad", [0, -1, True, 1.5])
def test_verify_candidates_must_be_a_positive_integer(bad):
    from cotograsp_gym import planners

    with pytest.raises(ValueError, match="verify_candidates"):
        planners.make("cotograsp", hand="allegro", verify_candidates=bad)


def test_verification_keeps_n_grasps_per_request_and_prefers_the_requested_label(monkeypatch):
    from cotograsp_gym import planners
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest

    planner = planners.make("cotograsp", hand="allegro", max_rounds=1, verify_candidates=2)
    env = CoToGraspEnv(hand="allegro", objects=["primitives/box_3cm"])
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    seen = {}
    original = planner.optimiser.contact_zones

    def spy(joints, *args, **kwargs):
        zones = original(joints, *args, **kwargs)
        # make the second candidate the only one with exactly the template's zones
        zones = [frozenset(), frozenset(planner.hand.template_zones("m3"))] + list(zones[2:])
        seen["joints"] = np.asarray(joints).copy()
        return zones

    monkeypatch.setattr(planner.optimiser, "contact_zones", spy)
    unit = planner.plan_unit([PlanRequest(obs, 0, 1)])
    assert len(unit.grasps[0]) == 1 and len(unit.grasp_info[0]) == 1
    np.testing.assert_allclose(unit.grasps[0][0].joint_angles_rad, seen["joints"][1])
