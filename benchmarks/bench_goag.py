"""Per-stage time split of the goag planner in ms per grasp (no simulation).

    python benchmarks/bench_goag.py --hand shadow --objects primitives --grasps 3

Plans ``--grasps`` grasps (one per call, as the benchmark harness does) on each object's
observation and prints the mean time per stage (pose sampling, network, checks,
optimisation) and the mean number of rounds.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import planners


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default="primitives")
    parser.add_argument("--grasps", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.objects import available_object_sets, get_object, load_object_set

    if args.objects in available_object_sets():
        ids = [o.id for o in load_object_set(args.objects)]
    else:
        ids = [get_object(item.strip()).id for item in args.objects.split(",") if item.strip()]
    planner = planners.make("goag", hand=args.hand)
    rows = []
    for object_id in ids:
        env = CoToGraspEnv(hand=args.hand, objects=[object_id])
        obs, _ = env.reset(seed=0)
        for seed in range(args.grasps):
            start = time.perf_counter()
            planner.plan(obs, n=1, seed=seed)
            row = dict(planner.last_timing_ms)
            row["wall"] = 1000.0 * (time.perf_counter() - start)
            row["rounds"] = planner.last_stats.get("rounds", 0)
            rows.append(row)
        env.close()
    summary = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    print(json.dumps({"hand": args.hand, "objects": ids, "grasps": len(rows), "ms_per_grasp": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
