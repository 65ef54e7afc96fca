"""Speed and squeeze ablation of the ``dexonomy-style`` planner.

1. **Speed**: planner seconds per grasp for units of 21 (Allegro 20) topologies x
   ``--attempts`` on ``--objects``, (a) one process, one torch thread (a harness worker) and
   (b) amortised on ``--workers`` processes planning different units at once (wall time of
   the whole batch of units / grasps planned), i.e. what the harness gets from 2 workers.
2. **Squeeze ablation** (``--ablation``): the same planned grasps scored twice with the
   protocol's shake test: with the planner's own Dexonomy squeeze / pregrasp targets and with
   the targets removed (the env's squeeze rule instead). SR and TC per attempt.

    python benchmarks/measurements/bench_dexonomy_style.py [--hands shadow,allegro]
        [--objects default/cube_01,default/mug_01] [--attempts 1] [--workers 2] [--ablation]

Prints the load average before and after: the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _requests(hand_id: str, object_id: str, attempts: int):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest

    env = CoToGraspEnv(hand=hand_id, objects=object_id.split("/")[0])
    requests = []
    for k, topology in enumerate(env.hand.topology_ids):
        obs, _ = env.reset(seed=k, options={"object": object_id, "topology": topology})
        requests.append(PlanRequest(obs, k, attempts))
    return env, requests


def _plan_unit(args: tuple[str, str, int]) -> tuple[float, int]:
    """(planner seconds, grasps) of one unit, in a fresh single-threaded worker."""
    import torch

    from cotograsp_gym import planners

    torch.set_num_threads(1)
    hand_id, object_id, attempts = args
    planner = planners.make("dexonomy-style", hand=hand_id)
    _ = planner.templates
    _, requests = _requests(hand_id, object_id, attempts)
    start = time.perf_counter()
    grasps = planner.plan_unit(requests).grasps
    return time.perf_counter() - start, sum(len(g) for g in grasps)


def speed(hands, objects, attempts: int, workers: int) -> None:
    print(f"\n## Speed (attempts {attempts})\n")
    print("| hand | one worker, s/grasp | amortised on", workers, "workers, s/grasp | grasps |")
    print("| --- | --- | --- | --- |")
    for hand_id in hands:
        jobs = [(hand_id, o, attempts) for o in objects]
        single = [_plan_unit(job) for job in jobs]
        one = sum(s for s, _ in single) / sum(n for _, n in single)
        with ProcessPoolExecutor(workers) as pool:
            list(pool.map(_plan_unit, jobs[:workers]))  # warm the workers (imports, templates)
            start = time.perf_counter()
            results = list(pool.map(_plan_unit, jobs * workers))
            wall = time.perf_counter() - start
        grasps = sum(n for _, n in results)
        print(f"| {hand_id} | {one:.3f} | {wall / grasps:.3f} | {grasps} |")


def ablation(hands, objects, attempts: int) -> None:
    import torch

    from cotograsp_gym import planners

    torch.set_num_threads(1)
    print(f"\n## Squeeze ablation (attempts {attempts}, protocol paper)\n")
    print("| hand | grasps | SR planner squeeze (%) | SR env rule (%) | TC planner squeeze (%) | TC env rule (%) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for hand_id in hands:
        planner = planners.make("dexonomy-style", hand=hand_id)
        counts = np.zeros(4)
        total = 0
        by_flag = {True: [0, 0, 0], False: [0, 0, 0]}  # fallback -> [grasps, SR, TC] (own squeeze)
        residuals = []
        for object_id in objects:
            env, requests = _requests(hand_id, object_id, attempts)
            unit = planner.plan_unit(requests)
            grasps = unit.grasps
            flat = [g for gs in grasps for g in gs]
            topologies = [planner.requested_topology(r.obs) for r, gs in zip(requests, grasps) for _ in gs]
            env.reset(seed=0, options={"object": object_id, "topology": topologies[0]})
            own = env.score_grasps(flat, topologies)
            flags = [f for fs in unit.grasp_info for f in fs]
            for f, info in zip(flags, own):
                row = by_flag[f["fallback"]]
                row[0] += 1
                row[1] += bool(info["is_success"])
                row[2] += bool(info["is_success"] and info["topology_match"])
                residuals.append(f["qp_residual"])
            rule = env.score_grasps([g.with_targets(None, None) for g in flat], topologies)
            counts += [
                sum(i["is_success"] for i in own),
                sum(i["is_success"] for i in rule),
                sum(i["is_success"] and i["topology_match"] for i in own),
                sum(i["is_success"] and i["topology_match"] for i in rule),
            ]
            total += len(flat)
        rates = 100.0 * counts / max(total, 1)
        print(f"| {hand_id} | {total} | {rates[0]:.1f} | {rates[1]:.1f} | {rates[2]:.1f} | {rates[3]:.1f} |")
        for fallback, (n, sr, tc) in by_flag.items():
            if n:
                print(f"  {hand_id} {'fallback' if fallback else 'passed filters'}: {n} grasps, SR {100 * sr / n:.1f} %, TC {100 * tc / n:.1f} %")
        finite = np.array([r for r in residuals if np.isfinite(r)])
        if len(finite):
            print(f"  {hand_id} refine QP residual quartiles: {np.round(np.quantile(finite, [0.25, 0.5, 0.75]), 3).tolist()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hands", default="shadow,allegro")
    parser.add_argument("--objects", default="default/cube_01,default/mug_01")
    parser.add_argument("--attempts", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--ablation", action="store_true")
    parser.add_argument("--no-speed", action="store_true")
    args = parser.parse_args()
    hands = [h for h in args.hands.split(",") if h]
    objects = [o for o in args.objects.split(",") if o]
    print(f"load average before: {os.getloadavg()}, cpus {os.cpu_count()}")
    if not args.no_speed:
        speed(hands, objects, args.attempts, args.workers)
    if args.ablation:
        ablation(hands, objects, args.attempts)
    print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
