"""One score, one field list: the env's info and the record's score fields both come from
:class:`cotograsp_gym.outcome.GraspOutcome`."""

from __future__ import annotations

import dataclasses
import math

import pytest

from cotograsp_gym.outcome import INFO_KEYS, RECORDED, GraspOutcome, Recorded
from cotograsp_gym.records import FIELD_NAMES, score_fields


def _outcome(**changes) -> GraspOutcome:
    values = {
        "is_success": True, "failure_reason": None, "object": "primitives/can", "requested_topology": "m4",
        "attempt": 1, "topology_label": "m4", "topology_label_pre": "m3", "topology_match": True,
        "topology_ties": ("m4",), "tversky": 0.75, "tversky_pre": 0.5, "achieved_zones": (1, 2),
        "achieved_zones_pre": (2,), "achieved_zones_mujoco": (1,),
        "achieved_zones_per_direction": {"+x": (1, 2), "-x": ()}, "displacement_m": 0.001,
        "rotation_rad": float("nan"), "displacement_per_direction_m": (0.001, 0.0005),
        "penetration_m": 0.002, "max_contact_force_n": 3.0, "joints_clipped": (),
        "squeeze_joints_clipped": ("THJ1",), "pregrasp_joints_clipped": (), "squeeze_source": "planner",
        "pregrasp_source": "rule", "reward_success": 1.0, "reward_topology": 0.75, "reward_match": 1.0,
        "reward_penetration": -0.02, "reward": 2.73,
    }
    return GraspOutcome(**{**values, **changes})


def test_info_has_every_field_under_its_name_as_plain_lists():
    info = _outcome().info()
    assert tuple(info) == INFO_KEYS
    assert info["topology_ties"] == ["m4"] and info["squeeze_joints_clipped"] == ["THJ1"]
    assert info["achieved_zones_per_direction"] == {"+x": [1, 2], "-x": []}
    assert not any(isinstance(v, tuple) for v in info.values())


def test_every_recorded_field_is_in_the_record_schema():
    assert {recorded.key for _, recorded in RECORDED} <= set(FIELD_NAMES)
    assert {key for key, _ in RECORDED} <= set(INFO_KEYS)


def test_record_fields_follow_the_field_rules():
    info = _outcome().info()
    fields = score_fields(info, "m4")
    assert list(fields) == [name for name in FIELD_NAMES if name in fields]  # schema order
    assert fields["topology_match"] is True and fields["topology_match_pre"] is False
    assert fields["tversky"] == 0.75 and fields["rotation_rad"] is None
    assert fields["clipped_joints"] == {"squeeze_joints_rad": ["THJ1"]}
    unrequested = score_fields(info, None)
    assert unrequested["tversky"] is None and unrequested["topology_match"] is False
    assert "clipped_joints" not in score_fields(_outcome(squeeze_joints_clipped=()).info(), "m4")
    assert math.isclose(fields["penetration_m"], 0.002)


def test_a_field_rule_is_checked():
    with pytest.raises(ValueError, match="record rule 'rounded'"):
        Recorded("tversky", "rounded")
    with pytest.raises(ValueError, match="for 'entry' rules only"):
        Recorded("clipped_joints", "entry")


def test_outcome_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        _outcome().tversky = 0.0  # type: ignore[misc]
