"""Per-stage time split of a contact-map planner (goag, cotograsp or an ablation) in ms per
grasp, no simulation.

    python benchmarks/measurements/bench_stages.py --planner cotograsp --hand shadow --objects primitives --topologies m1,m7,m16 --grasps 2
    python benchmarks/measurements/bench_stages.py --planner goag --hand shadow --objects primitives --grasps 3

Plans ``--grasps`` grasps (one per call, as the benchmark harness does) for each object x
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
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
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


if __name__ == "__main__":
    raise SystemExit(main())
