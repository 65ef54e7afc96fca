"""Per-stage time split of a contact-map planner (goag, cotograsp or an ablation) in ms per
grasp, no simulation.

    python benchmarks/measurements/bench_stages.py --planner cotograsp --hand shadow --objects primitives --topologies m1,m7,m16 --grasps 2
    python benchmarks/measurements/bench_stages.py --planner goag --hand shadow --objects primitives --grasps 3

``--unit`` plans as the benchmark harness does: one ``plan_unit`` call per object with every
requested topology x ``--attempts`` requests (one grasp each), after one warm-up unit; with
``--variants`` (a JSON list of planner-option objects) each object is planned by every
variant in turn, so that the variants share the machine's conditions and their ratios are
fair on a loaded machine:

    python benchmarks/measurements/bench_stages.py --unit --planner cotograsp --hand shadow --objects default/cube_01 --topologies all --attempts 5 --threads 1 --variants '[{}, {"give_up_rounds": 4}]'

Without ``--unit`` it plans ``--grasps`` grasps (one per call) for each object x
requested topology (an unconditioned planner: each object, ``--topologies`` ignored), after
one warm-up call that builds the caches, and prints the mean time per stage (pose sampling,
network, label check, force closure, optimisation, total), the wall time per call, the mean
number of rounds and the fraction of calls that found a candidate passing the checks (the
rest fall back), and the median and 90th percentile of the total and wall times (calls that
exhaust their rounds make the mean much larger than the median).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from cotograsp_gym import planners


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="cotograsp")
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default="primitives")
    parser.add_argument("--topologies", default="m1,m7,m16", help="comma-separated ids, or 'all'")
    parser.add_argument("--grasps", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--unit", action="store_true", help="plan each object as one harness unit (plan_unit)")
    parser.add_argument("--attempts", type=int, default=5, help="--unit: requests per topology")
    parser.add_argument("--variants", default="[{}]", help="--unit: JSON list of planner-option objects")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.unit:
        return unit_main(args)
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.objects import available_object_sets, get_object, load_object_set
    from cotograsp_gym.planners.base import as_plan_result

    if args.objects in available_object_sets():
        ids = [o.id for o in load_object_set(args.objects)]
    else:
        ids = [get_object(item.strip()).id for item in args.objects.split(",") if item.strip()]
    planner = planners.make(args.planner, hand=args.hand)
    hand = planner.hand
    if not planner.conditioned:  # goag: the requested topology is not read
        topologies = [hand.topology_ids[0]]
    elif args.topologies == "all":
        topologies = hand.topology_ids
    else:
        topologies = [t for t in args.topologies.split(",") if t in hand.library]
    # warm-up: the sub-workspace caches are built once per template (not counted)
    rows = []
    for object_id in ids:
        env = CoToGraspEnv(hand=args.hand, objects=[object_id])
        obs, _ = env.reset(seed=0)
        for topology in topologies:
            obs = dict(obs)
            obs["topology_index"] = hand.library_index[topology]
            planner.plan(obs, n=1, seed=10_000)  # warm-up (caches)
            for seed in range(args.grasps):
                start = time.perf_counter()
                result = as_plan_result(planner.plan(obs, n=1, seed=seed))
                row = dict(result.timing_ms)
                row["wall"] = 1000.0 * (time.perf_counter() - start)
                row["rounds"] = result.stats.get("rounds", 0)
                row["passed_checks"] = float(result.stats.get("accepted", 0) > 0)
                rows.append(row)
        env.close()
    summary = {k: round(float(np.mean([r[k] for r in rows])), 3) for k in rows[0]}
    spread = {f"{k}_p{q}": round(float(np.percentile([r[k] for r in rows], q)), 1) for k in ("total", "wall") for q in (50, 90)}
    print(json.dumps({"planner": args.planner, "hand": args.hand, "objects": ids,
                      "topologies": list(topologies) if planner.conditioned else None,
                      "calls": len(rows), "threads": args.threads, "ms_per_grasp": summary, "ms_per_grasp_percentiles": spread}, indent=2))
    return 0


def _variants(text: str) -> list[dict]:
    """The ``--variants`` JSON: a non-empty list of objects (an error names the bad value)."""
    try:
        variants = json.loads(text)
    except json.JSONDecodeError as error:
        raise SystemExit(f"--variants is not JSON ({error.msg}): {text!r}") from None
    if not isinstance(variants, list) or not variants or not all(isinstance(v, dict) for v in variants):
        raise SystemExit(f"--variants must be a non-empty JSON list of objects, got {text!r}")
    return variants


def unit_main(args) -> int:
    """``--unit``: per variant, ms per grasp of whole units (see the module docstring)."""
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.objects import available_object_sets, get_object, load_object_set
    from cotograsp_gym.planners.base import PlanRequest, as_unit_plan

    if args.attempts < 1:
        raise SystemExit(f"--attempts must be >= 1, got {args.attempts}")
    if args.objects in available_object_sets():
        ids = [o.id for o in load_object_set(args.objects)]
    else:
        ids = [get_object(item.strip()).id for item in args.objects.split(",") if item.strip()]
    variants = _variants(args.variants)
    made = [planners.make(args.planner, hand=args.hand, **options) for options in variants]
    hand = made[0].hand
    topologies = hand.topology_ids if args.topologies == "all" else [t for t in args.topologies.split(",") if t in hand.library]
    if not topologies:
        raise SystemExit(f"no topology of {args.topologies!r} is one of {hand.id}'s: {', '.join(hand.topology_ids)}")

    def requests(obs, seed0: int):
        out = []
        for t, topology in enumerate(topologies):
            for attempt in range(args.attempts):
                request_obs = dict(obs)
                request_obs["topology_index"] = hand.library_index[topology]
                out.append(PlanRequest(request_obs, seed0 + 1000 * t + attempt, 1))
        return out

    rows: list[list[dict]] = [[] for _ in variants]
    for number, object_id in enumerate(ids):
        env = CoToGraspEnv(hand=args.hand, objects=[object_id])
        obs, _ = env.reset(seed=0)
        if number == 0:
            for planner in made:  # warm-up: sub-workspace caches, first-call costs (not counted)
                planner.plan_unit(requests(obs, 10_000_000)[: len(topologies)])
        for v, planner in enumerate(made):
            unit_requests = requests(obs, 100_000 * number)
            start = time.perf_counter()
            unit = as_unit_plan(planner.plan_unit(unit_requests))
            wall_s = time.perf_counter() - start
            n = sum(len(g) for g in unit.grasps)
            row = {k: float(v_) for k, v_ in unit.timing_ms.items()}
            row["wall"] = 1000.0 * wall_s / max(1, n)
            for key in ("rounds", "fallback", "gave_up"):
                row[key] = float(unit.stats.get(key, 0))
            rows[v].append(row)
        env.close()
    summary = []
    for options, variant_rows in zip(variants, rows):
        mean = {k: round(float(np.mean([r[k] for r in variant_rows])), 2) for k in variant_rows[0]}
        summary.append({"options": options, "ms_per_grasp": mean})
    base = summary[0]["ms_per_grasp"]["wall"]
    for entry in summary:
        entry["wall_vs_first"] = round(entry["ms_per_grasp"]["wall"] / base, 3)
    print(json.dumps({"planner": args.planner, "hand": args.hand, "objects": ids, "topologies": list(topologies),
                      "attempts": args.attempts, "threads": args.threads, "variants": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
