"""Planning a unit at once: the planner protocol's ``plan_unit`` and the harness's units."""

from __future__ import annotations

import numpy as np
import pytest

from cotograsp_gym import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.planners.base import Planner, PlanRequest, PlanResult, UnitPlan, as_plan_result, as_unit_plan, deal, unit_seed
from cotograsp_gym.planners.dexonomy_style.planner import DexonomyConfig

OBJECT = "primitives/box_5cm"


def _requests(hand: str, topologies: list[str], attempts: int = 1) -> list[PlanRequest]:
    env = CoToGraspEnv(hand=hand, objects=[OBJECT])
    out = []
    for topology in topologies:
        for _ in range(attempts):
            obs, _ = env.reset(seed=len(out), options={"object": OBJECT, "topology": topology})
            out.append(PlanRequest(obs, 100 + len(out)))
    return out


def _as_arrays(answers):
    return [np.concatenate([g.rotation.ravel(), g.translation_m, g.joint_angles_rad]) for a in answers for g in a]


class OnlyPlan(Planner):
    """A third-party planner that implements plan() only."""

    name = "only-plan"
    conditioned = True

    def plan(self, obs, n=1, seed=None):
        rng = np.random.default_rng(seed)
        from cotograsp_gym.grasp import Grasp

        return [Grasp(np.eye(3), rng.normal(size=3), np.zeros(self.hand.n_joints)) for _ in range(n)]


def test_default_plan_unit_loops_over_plan():
    planner = OnlyPlan("allegro")
    requests = _requests("allegro", ["m3", "m21"], attempts=2)
    answers = planner.plan_unit(requests)
    assert [len(a) for a in answers] == [1, 1, 1, 1]
    for request, answer in zip(requests, answers):
        expected = planner.plan(request.obs, n=1, seed=request.seed)[0]
        assert answer[0].allclose(expected)


def test_plain_answers_and_result_types_read_the_same():
    """An installed planner's plain lists and a built-in's result types normalise alike; a
    result carries its own call's notes."""
    planner = OnlyPlan("allegro")
    requests = _requests("allegro", ["m3", "m21"])
    plain = planner.plan_unit(requests)
    unit = as_unit_plan(plain)
    assert isinstance(unit, UnitPlan) and list(unit.grasps) == plain and unit.stats == {} and unit.grasp_info == ()
    assert as_unit_plan(unit) is unit
    grasps = planner.plan(requests[0].obs, n=2, seed=3)
    result = as_plan_result(grasps)
    assert isinstance(result, PlanResult) and list(result.grasps) == grasps and result.timing_ms == {}
    assert as_plan_result(result) is result
    one = UnitPlan(((grasps[0],),), (({"note": 1},),), {"rounds": 2}, {"total": 1.0}).single()
    assert one == PlanResult((grasps[0],), ({"note": 1},), {"rounds": 2}, {"total": 1.0})
    with pytest.raises(ValueError, match="one request"):
        UnitPlan(((), ())).single()


def test_unit_seed_depends_on_every_request_and_their_order():
    requests = _requests("allegro", ["m3", "m21", "m4"])
    seed = unit_seed(requests)
    assert unit_seed(requests) == seed
    assert unit_seed(requests[::-1]) != seed
    assert unit_seed(requests[:2]) != seed
    changed = [requests[0], requests[1], PlanRequest(requests[2].obs, requests[2].seed + 1)]
    assert unit_seed(changed) != seed


def test_deal_hands_each_request_its_count_without_repeats():
    pool = list(range(7))
    dealt = deal(pool, [2, 0, 3, 2], seed=5)
    assert [len(d) for d in dealt] == [2, 0, 3, 2]
    assert sorted(x for d in dealt for x in d) == pool
    assert dealt == deal(pool, [2, 0, 3, 2], seed=5) and dealt != deal(pool, [2, 0, 3, 2], seed=6)


BATCHED = {
    # planner: constructor keywords that keep the test fast (the batching logic is the same).
    # goag keeps the default loop over plan(): its pooled unit was measured slower
    # (results/reference/throughput)
    "random": {},
    "dfc": {"n_iter": 20},
    "cotograsp": {"max_rounds": 2},
    "dexonomy-style": {"config": DexonomyConfig(n_init_points=4, n_inplane=2, init_steps=5, refine_steps=5)},
}


@pytest.mark.parametrize("name", sorted(BATCHED))
def test_batched_plan_unit_answers_every_request_deterministically(name):
    hand = "allegro"
    if not planners.planner_class(name).supports(hand):
        pytest.skip(f"{name} has no {hand} model installed")
    planner = planners.make(name, hand=hand, **BATCHED[name])
    # two attempts per template where planning is cheap; the networks' planners get one
    requests = _requests(hand, ["m3", "m21", "m4"], attempts=2 if name in ("random", "dfc") else 1)
    first = as_unit_plan(planner.plan_unit(requests)).grasps
    assert [len(a) for a in first] == [1] * len(requests)
    again = as_unit_plan(planners.make(name, hand=hand, **BATCHED[name]).plan_unit(requests)).grasps
    assert all(np.array_equal(a, b) for a, b in zip(_as_arrays(first), _as_arrays(again)))
    arrays = _as_arrays(first)
    assert len({a.tobytes() for a in arrays}) == len(arrays), "two requests got the same grasp"
    lower, upper = planner.hand.joint_lower_rad, planner.hand.joint_upper_rad
    for grasp in (g for a in first for g in a):
        assert np.all(grasp.joint_angles_rad >= lower - 1e-9) and np.all(grasp.joint_angles_rad <= upper + 1e-9)
    reseeded = [PlanRequest(r.obs, r.seed + 1000) for r in requests]
    other = _as_arrays(as_unit_plan(planner.plan_unit(reseeded)).grasps)
    assert not any(np.array_equal(a, b) for a, b in zip(arrays, other))


def test_harness_replans_a_partly_done_unit_whole(monkeypatch):
    """A unit with some episodes on file is planned complete (same grasps as an untouched
    run) and returns only the missing episodes."""
    from cotograsp_gym.benchmarks import run as harness
    from cotograsp_gym.benchmarks.harness.episodes import plan_episodes, plan_units
    from cotograsp_gym.benchmarks.harness.units import run_unit, worker_setup

    args = harness.parse_args(["--planners", "random", "--hands", "allegro", "--objects", OBJECT,
                               "--topologies", "m3,m21", "--attempts", "3", "--out", "/nonexistent/x"])
    episodes = plan_episodes(args)
    units = plan_units(episodes, set())
    assert len(units) == 1 and len(units[0][0]) == 6
    worker_setup("paper")
    full = {r["episode_key"]: r for r in run_unit(units[0])}
    done = {episodes[0].key, episodes[3].key}
    (unit,) = plan_units(episodes, done)
    assert unit[1] == frozenset(done) and len(unit[0]) == 6
    rest = run_unit(unit)
    assert sorted(r["episode_key"] for r in rest) == sorted(set(full) - done)
    for record in rest:
        assert record["grasp"] == full[record["episode_key"]]["grasp"]
        assert record["is_success"] == full[record["episode_key"]]["is_success"]
    assert plan_units(episodes, {e.key for e in episodes}) == []
