"""Measure the dexonomy-style planner's ranking tiers and its refine normal weight.

The planner ranks candidates by lexicographic keys "tier + term" (``INIT_FAILED_RANK``,
``NOT_QP_CHECKED_RANK``, ``REFINE_FAILED_RANK`` in :mod:`.planner`): a tier is meant to exceed
anything its lower terms reach, so that a worse tier never ranks first. Per (hand, object)
unit (every topology, one grasp each) this measures, on the planner's own stages:

- **init**: the largest key of a candidate that passed every init filter (the QP included),
  the smallest key of a QP-checked one that failed, the largest key of a QP-checked one and
  the smallest of an unchecked one, per topology block;
- **refine**: the refine energy of the passing and the failing candidates, and the hand-out
  order's tier inversions (a candidate of a worse (refine, init) tier before a better one);
- **refine normal weight** ``refine_normal_weight`` (the refine's normal term, 0.1 x the
  init's by default): for each factor of ``--normal-factors``, the refine pass rate and the
  SR / TC of the handed-out grasps, scored by the env (paper protocol).

    python -m cotograsp_gym.planners.dexonomy_style.rank_weights --hands shadow,allegro \\
        --objects default/cube_01,default/mug_01 --out results/reference/dexonomy_weights

Writes ``<out>/measurements.json`` (one entry per hand, object and factor) and prints the
summary table.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

NORMAL_FACTORS = (0.0, 0.1, 1.0)  # ours: off, the default, the init's weight


def qp_residual_bound(mu: float) -> float:
    """The largest wrench error :func:`~.qp.solve_contact_forces` can return for active
    contacts: the residual is the norm of a convex combination of G's columns (forces on the
    simplex), each a cone edge ``n + mu t`` (norm sqrt(1 + mu^2)) stacked with its torque
    about the centroid over the largest arm (norm at most the edge's)."""
    return float(np.sqrt(2.0 * (1.0 + mu**2)))


def passing_init_key_bound(config) -> float:
    """The largest init rank key a candidate passing every init filter can have: its filters
    bound each loss term (contact distance, normal error, sphere depth over the checked
    spheres), plus the QP residual (at most :func:`qp_residual_bound`)."""
    from cotograsp_gym.planners.dexonomy_style import planner as p

    contact = p.W_DIST * p.INIT_MAX_DISTANCE_M**2 + p.W_NORMAL * p.INIT_MAX_NORMAL_ERROR**2  # mean over contacts
    spheres = p.W_PEN * config.init_spheres * p.INIT_MAX_PENETRATION_M**2
    return float(contact + spheres + qp_residual_bound(p.INIT_MU))


def _unit_requests(env, hand, object_id: str):
    """One request per topology of ``hand`` on ``object_id`` (seed = the topology's index)."""
    from cotograsp_gym.planners.base import PlanRequest

    requests = []
    for k, topology in enumerate(hand.topology_ids):
        obs, _ = env.reset(seed=k, options={"object": object_id, "topology": topology})
        requests.append(PlanRequest(obs, k, 1))
    return requests


def tier_inversions(pools: dict[int, list[int]], refine_ok: np.ndarray, init_ok: np.ndarray) -> int:
    """Adjacent pairs of a pool whose second candidate has a better (refine, init) tier."""
    tier = 2 * (~refine_ok).astype(int) + (~init_ok).astype(int)
    return sum(int(tier[a] > tier[b]) for pool in pools.values() for a, b in zip(pool, pool[1:]))


def measure_unit(planner, requests) -> dict[str, Any]:
    """The tier and refine measurements of one unit (see the module docstring)."""
    from cotograsp_gym.planners.base import unit_seed

    rng = np.random.default_rng(unit_seed(requests))
    surface = planner._observed_surface(requests[0].obs)
    _, wanted = planner._requested_rows(requests)
    ranked = planner.ranked_init(wanted, surface, rng)
    key, ok, checked = ranked.rank_key.double(), ranked.init_ok, ranked.checked
    gaps = []
    for _, block in ranked.blocks:
        inside, outside = block[checked[block]], block[~checked[block]]
        if len(inside) and len(outside):
            gaps.append(float(key[outside].min() - key[inside].max()))
    failed_checked = checked & ~ok

    def extreme(values: torch.Tensor, how) -> float | None:
        return float(how(values)) if len(values) else None

    # stage 1's picks, then stage 2 as plan_unit runs them
    rows, R, t, init_ok = planner._picked(ranked, wanted)
    _, verdict = planner._refine(rows, R, t, surface)
    pools = planner._ranked_pools(rows, wanted, verdict, init_ok)
    energy, refine_ok = verdict["energy"].double(), verdict["ok"]
    return {
        "init_candidates": int(len(key)),
        "init_passed": int(ok.sum()),
        "init_max_key_passed": extreme(key[ok], torch.max),
        "init_min_key_failed_checked": extreme(key[failed_checked], torch.min),
        "init_min_gap_unchecked_minus_checked": min(gaps) if gaps else None,
        "refined": int(len(rows)),
        "refine_passed": int(refine_ok.sum()),
        "refine_max_energy_passed": extreme(energy[refine_ok], torch.max),
        "refine_max_energy": float(energy.max()),
        "refine_min_energy": float(energy.min()),
        "handout_tier_inversions": tier_inversions(pools, refine_ok.numpy(), init_ok.numpy()),
    }


def measure(hands: list[str], objects: list[str], factors: tuple[float, ...]) -> list[dict[str, Any]]:
    """Every (hand, object, factor): the unit's measurements and its grasps' SR / TC."""
    from cotograsp_gym import planners
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.dexonomy_style.planner import W_NORMAL, DexonomyConfig

    torch.set_num_threads(1)
    entries = []
    for hand_id in hands:
        env = CoToGraspEnv(hand=hand_id, objects=objects)
        hand = env.unwrapped.hand
        for object_id in objects:
            requests = _unit_requests(env, hand, object_id)
            for factor in factors:
                planner = planners.make("dexonomy-style", hand=hand_id,
                                        config=replace(DexonomyConfig(), refine_normal_weight=factor * W_NORMAL))
                entry = {"hand": hand_id, "object": object_id, "normal_factor": factor, **measure_unit(planner, requests)}
                unit = planner.plan_unit(requests)
                grasps = [g[0] for g in unit.grasps]
                topologies = [planner.requested_topology(r.obs) for r in requests]
                env.reset(seed=0, options={"object": object_id})
                infos = env.unwrapped.score_grasps(grasps, topologies)
                entry["grasps"] = len(grasps)
                entry["fallbacks"] = sum(info[0]["fallback"] for info in unit.grasp_info)
                entry["success"] = sum(bool(i["is_success"]) for i in infos)
                entry["topology_match_and_success"] = sum(bool(i["is_success"] and i["topology_match"]) for i in infos)
                entries.append(entry)
                print(json.dumps(entry), flush=True)
    return entries


def summary(entries: list[dict[str, Any]]) -> str:
    """Per hand and factor: the worst case of every tier measurement and the SR / TC."""
    lines = ["| hand | factor | units | init max key passed | init min key failed (checked) | min gap unchecked - checked "
             "| refine passed | refine max energy passed | refine max energy | hand-out inversions | SR (%) | TC (%) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for hand in sorted({e["hand"] for e in entries}):
        for factor in sorted({e["normal_factor"] for e in entries}):
            rows = [e for e in entries if e["hand"] == hand and e["normal_factor"] == factor]

            def worst(key, how):
                values = [e[key] for e in rows if e[key] is not None]
                return f"{how(values):.4g}" if values else "-"

            grasps = sum(e["grasps"] for e in rows)
            lines.append(
                f"| {hand} | {factor} | {len(rows)} | {worst('init_max_key_passed', max)} | "
                f"{worst('init_min_key_failed_checked', min)} | {worst('init_min_gap_unchecked_minus_checked', min)} | "
                f"{sum(e['refine_passed'] for e in rows)}/{sum(e['refined'] for e in rows)} | "
                f"{worst('refine_max_energy_passed', max)} | {worst('refine_max_energy', max)} | "
                f"{sum(e['handout_tier_inversions'] for e in rows)} | "
                f"{100.0 * sum(e['success'] for e in rows) / max(grasps, 1):.1f} | "
                f"{100.0 * sum(e['topology_match_and_success'] for e in rows) / max(grasps, 1):.1f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hands", default="shadow,allegro")
    parser.add_argument("--objects", default="default/cube_01,default/mug_01")
    parser.add_argument("--normal-factors", default=",".join(str(f) for f in NORMAL_FACTORS))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    entries = measure(args.hands.split(","), args.objects.split(","),
                      tuple(float(f) for f in args.normal_factors.split(",")))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "measurements.json").write_text(json.dumps(entries, indent=1) + "\n")
    from cotograsp_gym.planners.dexonomy_style.planner import INIT_MU, DexonomyConfig

    print(summary(entries))
    print(f"bounds: passing init key <= {passing_init_key_bound(DexonomyConfig()):.4g}, "
          f"QP residual (mu {INIT_MU}) <= {qp_residual_bound(INIT_MU):.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
