"""The batched scoring engine: a batch scores exactly as one grasp at a time, and as before.

``tests/data/engine_golden.json`` froze what the pre-engine scorer (one grasp per call) gave
for 24 jittered hand-made grasps per hand and protocol (a third with a large jitter, so
penetration, displacement and rotation failures are all there).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim.contacts import ContactConfig, geometric_zones, geometric_zones_batch
from cotograsp_gym.sim.scoring import GraspScorer
from cotograsp_gym.sim.squeeze import SqueezeRule

GOLDEN = json.loads((Path(__file__).parent / "data" / "engine_golden.json").read_text())["cases"]
CASES = [(hand, protocol) for hand in ("shadow", "allegro") for protocol in ("paper", "bench")]
# Read with the pregrasp controls left in the scratch data before the engine (a bug, fixed):
# not comparable with the golden values.
NOT_FROZEN = {"max_contact_force_n", "attempt"}


def _golden(hand: str, protocol: str) -> list[dict]:
    return [c for c in GOLDEN if c["hand"] == hand and c["protocol"] == protocol]


def _grasp(case: dict) -> Grasp:
    return Grasp(**case["grasp"])


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _differences(expected: dict, actual: dict, ignore=NOT_FROZEN) -> list[str]:
    return [k for k in expected if k not in ignore and not _same(expected[k], actual[k])]


@lru_cache(maxsize=None)
def _env(hand: str, protocol: str, n_threads: int) -> CoToGraspEnv:
    objects = sorted({c["object"] for c in _golden(hand, protocol)})
    # the golden file holds env v0's scores: the uniform squeeze of both protocols then
    return CoToGraspEnv(hand=hand, objects=objects, protocol=protocol, n_threads=n_threads, squeeze="uniform")


def test_golden_covers_every_failure_kind():
    reasons = {c["info"]["failure_reason"] for c in GOLDEN}
    assert {None, "penetration", "displacement", "rotation"} <= reasons
    for hand, protocol in CASES:
        assert len(_golden(hand, protocol)) >= 20


@pytest.mark.parametrize("hand,protocol", CASES)
def test_stepping_one_by_one_equals_the_pre_engine_scorer(hand, protocol):
    env = _env(hand, protocol, 1)
    for i, case in enumerate(_golden(hand, protocol)):
        env.reset(seed=i, options={"object": case["object"], "topology": case["topology"]})
        info = env.step_grasp(_grasp(case))[4]
        assert _differences(case["info"], info) == [], case["info"]["failure_reason"]


@pytest.mark.parametrize("hand,protocol", CASES)
def test_a_batch_scores_as_its_grasps_one_by_one(hand, protocol):
    """score_grasps (2 rollout threads, one batch per object) == step_grasp one at a time
    (1 thread), every info key but ``attempt``; and == the frozen pre-engine scores."""
    batched, single = _env(hand, protocol, 2), _env(hand, protocol, 1)
    cases = _golden(hand, protocol)
    topology = load_hand(hand).topology_ids[0]
    compared = 0
    for object_id in sorted({c["object"] for c in cases}):
        group = [c for c in cases if c["object"] == object_id]
        batched.reset(seed=0, options={"object": object_id, "topology": topology})
        infos = batched.score_grasps([_grasp(c) for c in group])
        assert len(infos) == len(group)
        for case, info in zip(group, infos):
            single.reset(seed=0, options={"object": object_id, "topology": topology})
            stepped = single.step_grasp(_grasp(case))[4]
            assert _differences(stepped, info, ignore={"attempt"}) == []
            assert info["attempt"] == 0 and stepped["attempt"] == 1
            topology_free = {k for k in case["info"] if k.startswith(("tversky", "reward", "topology_match"))}
            assert _differences(case["info"], info, NOT_FROZEN | topology_free | {"requested_topology"}) == []
            compared += 1
    assert compared == len(cases)


def test_score_grasps_does_not_advance_the_episode():
    env = _env("allegro", "paper", 1)
    case = _golden("allegro", "paper")[0]
    env.reset(seed=0, options={"object": case["object"]})
    env.score_grasps([_grasp(case)] * 3)
    _, _, terminated, _, info = env.step_grasp(_grasp(case))
    assert info["attempt"] == 1 and terminated
    assert env.score_grasps([]) == []
    with pytest.raises(TypeError, match="Grasp"):
        env.score_grasps([np.zeros(25)])


def test_a_grasps_score_does_not_depend_on_its_batch():
    """The same grasp scored alone, first and last in a batch: bit-identical physics."""
    cases = [c for c in _golden("shadow", "bench") if c["object"] == "primitives/can"]
    scorer = GraspScorer(load_hand("shadow"), get_object("primitives/can"), "bench", n_threads=2)
    target = _grasp(cases[0])
    others = [_grasp(c) for c in cases[1:6]]
    alone = scorer.score([target]).scores[0]
    first = scorer.score([target, *others]).scores[0]
    last = scorer.score([*others, target]).scores[-1]
    for score in (first, last):
        assert np.array_equal(score.physics.final_states, alone.physics.final_states)
        assert score.zones_held == alone.zones_held and score.zones_pre == alone.zones_pre
        assert score.physics.max_contact_force_n == alone.physics.max_contact_force_n or (
            math.isnan(alone.physics.max_contact_force_n)
        )


def test_contact_force_check_uses_the_held_controls():
    """The 500 N rule reads forces at the end of each direction with the squeeze targets as
    controls: a stiffer squeeze presses harder on the same state."""
    case = next(c for c in _golden("allegro", "paper") if c["info"]["is_success"] and c["object"] == "primitives/can")
    scorer = GraspScorer(load_hand("allegro"), get_object("primitives/can"), "paper")
    result = scorer.score([_grasp(case)]).scores[0].physics
    shake = scorer.shake
    _, _, squeeze = shake.joint_targets(_grasp(case))
    from cotograsp_gym.sim.contacts import max_hand_object_force_n

    forces = [
        max_hand_object_force_n(shake.scene, shake.reader.contact_data(f, result.mocap_pose, shake._ctrl(squeeze)))
        for f in result.final_states
    ]
    assert result.max_contact_force_n == pytest.approx(max(forces), rel=1e-12)
    zero = [
        max_hand_object_force_n(shake.scene, shake.reader.contact_data(f, result.mocap_pose))
        for f in result.final_states
    ]
    assert max(zero) < max(forces)


@pytest.mark.parametrize("mode", ["distance", "aligned"])
@pytest.mark.parametrize("hand_id", ["shadow", "allegro"])
def test_vectorised_zones_equal_the_per_state_reading(hand_id, mode):
    """geometric_zones_batch over many states == geometric_zones state by state, including
    states where nothing touches and states deep in contact."""
    hand = load_hand(hand_id)
    obj = get_object("primitives/can")
    scorer = GraspScorer(hand, obj, "paper")
    config = ContactConfig(mode=mode)
    handprint = load_handprint(hand, "dense")
    cases = [c for c in _golden(hand_id, "paper") if c["object"] == "primitives/can"]
    rng = np.random.default_rng(0)
    states, mocaps = [], []
    for case in cases:
        for shift_m in (0.0, 0.004, 0.3):
            grasp = _grasp(case)
            moved = Grasp(grasp.rotation, grasp.translation_m + shift_m * rng.normal(size=3), grasp.joint_angles_rad)
            shake = scorer.shake
            shake.set_grasp_state(shake.data, moved, np.clip(moved.joint_angles_rad, hand.joint_lower_rad, hand.joint_upper_rad))
            state = np.empty(shake.nstate)
            mujoco.mj_getState(shake.model, shake.data, state, shake.STATE_SPEC)
            states.append(state)
            mocaps.append(np.concatenate(shake._mocap_pose))
    xpos, xmat = [], []
    for state, mocap in zip(states, mocaps):
        p, m = scorer.shake.reader.body_poses(state[None], mocap)
        xpos.append(p[0])
        xmat.append(m[0])
    batch = geometric_zones_batch(scorer.scene, np.stack(xpos), np.stack(xmat), obj, handprint, config)
    data = mujoco.MjData(scorer.model)
    expected = []
    for state, mocap in zip(states, mocaps):
        mujoco.mj_setState(scorer.model, data, state, scorer.shake.STATE_SPEC)
        data.mocap_pos[0], data.mocap_quat[0] = mocap[:3], mocap[3:]
        mujoco.mj_kinematics(scorer.model, data)
        expected.append(geometric_zones(scorer.scene, data, obj, handprint, config))
    assert batch == expected
    assert any(len(z) >= 3 for z in expected) and any(len(z) == 0 for z in expected)


def test_early_stop_keeps_every_bench_verdict():
    """The early-stopping shake (bench only) gives the exact scorer's verdict for every
    frozen grasp; it never applies to paper (judged at the end of the hold)."""
    cases = _golden("allegro", "bench")
    hand = load_hand("allegro")
    for object_id in sorted({c["object"] for c in cases}):
        group = [c for c in cases if c["object"] == object_id]
        scores = GraspScorer(hand, get_object(object_id), "bench", early_stop=True).score([_grasp(c) for c in group]).scores
        assert [s.success for s in scores] == [c["info"]["is_success"] for c in group]
        assert [s.physics.failure_reason is None for s in scores] == [c["info"]["is_success"] for c in group]
    case = next(c for c in _golden("allegro", "paper") if c["info"]["failure_reason"] == "displacement")
    paper = GraspScorer(hand, get_object(case["object"]), "paper", SqueezeRule(rule="uniform"), early_stop=True)
    result = paper.score([_grasp(case)]).scores[0].physics
    assert result.final_states is not None
    assert list(result.displacement_m) == pytest.approx(case["info"]["displacement_per_direction_m"], abs=1e-12)


def test_a_batch_larger_than_the_memory_cap_is_scored_in_chunks(monkeypatch):
    """Batches above MAX_BATCH_GRASPS are split; the scores are those of one batch."""
    from cotograsp_gym.sim import scoring

    cases = [c for c in _golden("allegro", "paper") if c["object"] == "primitives/can"]
    scorer = GraspScorer(load_hand("allegro"), get_object("primitives/can"), "paper")
    whole = scorer.score([_grasp(c) for c in cases]).scores
    monkeypatch.setattr(scoring, "MAX_BATCH_GRASPS", 5)
    batch = scorer.score([_grasp(c) for c in cases])
    split = batch.scores
    assert len(split) == len(whole) == len(cases)
    for a, b in zip(whole, split):
        assert a.success == b.success and a.zones_held == b.zones_held and a.zones_pre == b.zones_pre
        assert np.array_equal(a.physics.displacement_m, b.physics.displacement_m, equal_nan=True)
    assert set(batch.timings_s) == set(scoring.STAGES)
