"""Bad input to ``CoToGrasp-v1``, second round (docs/bad_input.md: topologies, planner-supplied joint targets, objects): each test
reproduces one reported case and asserts the new behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym.envs.cotograsp_env import (
    PLANNER_TARGET_REFUSE_RAD,
    CoToGraspEnv,
)
from cotograsp_gym.errors import TopologyNotInLibraryError, UnknownTopologyError
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.validation import InvalidArgumentError

OBJECT = "primitives/box_5cm"


@pytest.fixture(scope="module")
def shadow():
    env = CoToGraspEnv(hand="shadow", objects=OBJECT)
    yield env
    env.close()


def far_grasp(hand, **targets) -> Grasp:
    """The hand 0.5 m from the object: touches nothing, simulated in full."""
    return Grasp(np.eye(3), [0.5, 0.0, 0.0], hand.pose("open"), **targets)


# ------------------------------------------------------------------ item 6: one topology check


def test_item6_score_grasps_says_the_library_lacks_m6_like_reset():
    allegro = CoToGraspEnv(hand="allegro", objects=OBJECT)
    allegro.reset(seed=0)
    grasp = far_grasp(allegro.hand)
    with pytest.raises(TopologyNotInLibraryError) as from_reset:
        allegro.reset(options={"topology": "m6"})
    allegro.reset(seed=0)
    with pytest.raises(TopologyNotInLibraryError) as from_score:
        allegro.score_grasps([grasp], ["m6"])
    with pytest.raises(TopologyNotInLibraryError) as from_init:
        CoToGraspEnv(hand="allegro", objects=OBJECT, topologies=["m6"])
    said = {str(e.value).split(";")[0] for e in (from_reset, from_score, from_init)}
    assert said == {"topology 'm6' is not in hand allegro's library"}
    assert "did you mean" not in str(from_score.value)
    with pytest.raises(UnknownTopologyError, match="unknown topology 'm99'"):
        allegro.score_grasps([grasp], ["m99"])


@pytest.mark.parametrize("bad", [None, 4.5, ["m4"], b"m4"])
def test_item6_a_topology_of_the_wrong_type_is_named_everywhere(shadow, bad):
    shadow.reset(seed=0)
    grasp = far_grasp(shadow.hand)
    with pytest.raises(InvalidArgumentError, match=r"must be a template id"):
        shadow.score_grasps([grasp], [bad])
    with pytest.raises(InvalidArgumentError, match=r"must be a template id"):
        CoToGraspEnv(hand="shadow", objects=OBJECT, topologies=[bad])


def test_item6_a_bare_grasp_says_pass_a_list(shadow):
    shadow.reset(seed=0)
    grasp = far_grasp(shadow.hand)
    with pytest.raises(InvalidArgumentError, match=r"score_grasps takes a list of grasps, got one Grasp; pass \[grasp\]"):
        shadow.score_grasps(grasp)
    with pytest.raises(InvalidArgumentError, match=r"topologies must be a list of 1 topology ids .* got 'm4'"):
        shadow.score_grasps([grasp], "m4")


# ------------------------------------------------------------------ item 14: env parts


def test_item14_score_grasps_refuses_a_topology_outside_the_envs_topologies():
    narrow = CoToGraspEnv(hand="shadow", objects=OBJECT, topologies=["m4", "m9"])
    narrow.reset(seed=0)
    with pytest.raises(TopologyNotInLibraryError, match="'m5' is not in this env's topologies; it has: m4, m9$"):
        narrow.score_grasps([far_grasp(narrow.hand)], ["m5"])
    assert narrow.score_grasps([far_grasp(narrow.hand)], ["m9"])[0]["requested_topology"] == "m9"


def test_item14_an_object_given_twice_is_kept_once_with_a_warning():
    with pytest.warns(UserWarning, match="objects: 'primitives/can' is given more than once; kept once"):
        env = CoToGraspEnv(hand="shadow", objects=["primitives/can", OBJECT, "primitives/can"])
    assert [o.id for o in env.objects] == ["primitives/can", OBJECT]


def test_item14_more_points_than_the_pool_warns_that_points_repeat():
    from cotograsp_gym.objects.spec import SURFACE_POOL_POINTS

    with pytest.warns(UserWarning, match=f"n_points={SURFACE_POOL_POINTS + 1} exceeds the {SURFACE_POOL_POINTS}-point surface pool"):
        env = CoToGraspEnv(hand="shadow", objects=OBJECT, n_points=SURFACE_POOL_POINTS + 1)
    obs, _ = env.reset(seed=0)
    assert len(obs["points"]) == SURFACE_POOL_POINTS + 1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        CoToGraspEnv(hand="shadow", objects=OBJECT, n_points=SURFACE_POOL_POINTS)


# ------------------------------------------------------------------ item 13: planner targets


def test_item13_targets_beyond_the_limits_are_reported(shadow):
    hand = shadow.hand
    squeeze = hand.pose("open").copy()
    squeeze[2] = hand.joint_upper_rad[2] + PLANNER_TARGET_REFUSE_RAD / 2  # clipped: reported
    pregrasp = hand.pose("open").copy()
    pregrasp[4] = hand.joint_lower_rad[4] - 0.01
    shadow.reset(seed=0)
    info = shadow.step_grasp(far_grasp(hand, squeeze_joints_rad=squeeze, pregrasp_joints_rad=pregrasp))[4]
    assert info["squeeze_joints_clipped"] == [hand.joint_names[2]]
    assert info["pregrasp_joints_clipped"] == [hand.joint_names[4]]
    assert info["joints_clipped"] == []
    assert info["failure_reason"] != "targets_beyond_limits"
    shadow.reset(seed=0)
    clean = shadow.step_grasp(far_grasp(hand, squeeze_joints_rad=hand.pose("open")))[4]
    assert clean["squeeze_joints_clipped"] == [] and clean["pregrasp_joints_clipped"] == []


@pytest.mark.parametrize("field", ["squeeze_joints_rad", "pregrasp_joints_rad"])
def test_item13_targets_far_beyond_a_limit_are_refused(shadow, field):
    hand = shadow.hand
    target = hand.pose("open").copy()
    target[0] = 100.0  # the report's case
    shadow.reset(seed=0)
    good, bad = far_grasp(hand), far_grasp(hand, **{field: target})
    infos = shadow.score_grasps([good, bad, good])
    assert [i["failure_reason"] for i in infos][1] == "targets_beyond_limits"
    assert not infos[1]["is_success"] and infos[1]["reward_success"] == 0.0
    assert infos[1][field.replace("_rad", "_clipped")] == [hand.joint_names[0]]
    assert infos[0]["failure_reason"] == infos[2]["failure_reason"] != "targets_beyond_limits"


def test_item13_clipped_targets_go_into_the_record_and_clean_records_are_unchanged(shadow):
    from cotograsp_gym.records import score_fields

    hand = shadow.hand
    shadow.reset(seed=0)
    clean = score_fields(shadow.score_grasps([far_grasp(hand, squeeze_joints_rad=hand.pose("open"))])[0], "m4")
    assert "clipped_joints" not in clean
    squeeze = hand.pose("open").copy()
    squeeze[1] = hand.joint_upper_rad[1] + 0.2
    record = score_fields(shadow.score_grasps([far_grasp(hand, squeeze_joints_rad=squeeze)])[0], "m4")
    assert record["clipped_joints"] == {"squeeze_joints_rad": [hand.joint_names[1]]}


def test_topology_lists_are_checked_in_one_place():
    """The constructor and score_grasps check their topology lists with one function, so an
    empty list is the same error type as every other bad list."""
    with pytest.raises(InvalidArgumentError, match="topologies is empty"):
        CoToGraspEnv(topologies=[])
