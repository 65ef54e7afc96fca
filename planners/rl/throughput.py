"""Env steps per second of the single refinement env (as trained before: SB3 ``DummyVecEnv`` over
one ``CoToGraspRefine-v0``) and of the batched :class:`cotograsp_gym.planners.rl.vec_env.BatchedRefineVecEnv`,
in one process, one torch thread, same hand, objects, starts and action distribution.

    python -m cotograsp_gym.planners.rl.throughput --hand shadow --proposals cotograsp --single-episodes 6 --rows 32 --batches 2 --out DIR

Actions are uniform in [-0.3, 0.3] (seeded): the step cost does not depend on them much, and
they stay near the plain optimiser as a starting PPO policy does (std 0.37). Counts whole
episodes only (every episode is 15 steps). ``--pool K`` reuses K starts per (object, topology)
(:class:`cotograsp_gym.planners.rl.proposals.PooledProposals`) and fills the pools before timing (their cost
is ``pool_fill_s``). Writes ``throughput.json`` with the load average before and after (other
jobs share the machine: read the ratio, not the absolute numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from cotograsp_gym.planners.rl.train import TRAIN_OBJECTS

ACTION_SCALE = 0.3  # ours: near a = 0, as a fresh PPO policy (log_std_init -1: std 0.37)


def _fill_pools(refine_env, args) -> float:
    """Fill a pooled proposal source's pools for every (object, topology) before timing ->
    seconds spent (0 without a pool)."""
    if not args.pool:
        return 0.0
    start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    for obj in args.objects:
        obs, _ = refine_env.inner.reset(seed=args.seed, options={"object": obj})
        obs["object"] = obj
        for topology in args.topologies or refine_env.hand.topology_ids:
            refine_env.proposals.propose(obs, topology, rng)
    return time.perf_counter() - start


def _single(args, residual: bool) -> dict:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cotograsp_gym.planners.rl.refine_env import CoToGraspRefineEnv

    env = DummyVecEnv([lambda: CoToGraspRefineEnv(hand=args.hand, objects=list(args.objects), proposals=args.proposals,
                                                  residual=residual, proposal_pool=args.pool,
                                                  topologies=args.topologies)])
    fill_s = _fill_pools(env.envs[0], args)
    env.seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env.reset()
    start, steps, episodes = time.perf_counter(), 0, 0
    while episodes < args.single_episodes:
        _, _, dones, _ = env.step(rng.uniform(-ACTION_SCALE, ACTION_SCALE, (1, env.action_space.shape[0])).astype(np.float32))
        steps += 1
        episodes += int(dones[0])
    seconds = time.perf_counter() - start
    env.close()
    return {"env": "DummyVecEnv(CoToGraspRefine-v0) x1", "residual": residual, "steps": steps, "episodes": episodes,
            "seconds": round(seconds, 2), "steps_per_s": steps / seconds, "pool_fill_s": round(fill_s, 2)}


def _batched(args, residual: bool) -> dict:
    from cotograsp_gym.planners.rl.vec_env import BatchedRefineVecEnv

    env = BatchedRefineVecEnv(args.rows, hand=args.hand, objects=list(args.objects), proposals=args.proposals,
                              residual=residual, seed=args.seed, proposal_pool=args.pool, topologies=args.topologies)
    fill_s = _fill_pools(env, args)
    rng = np.random.default_rng(args.seed)
    env.reset()
    start, steps, batches = time.perf_counter(), 0, 0
    while batches < args.batches:
        _, _, dones, _ = env.step(rng.uniform(-ACTION_SCALE, ACTION_SCALE, (args.rows, env.n_action)).astype(np.float32))
        steps += args.rows
        batches += int(dones[0])
    seconds = time.perf_counter() - start
    env.close()
    return {"env": f"BatchedRefineVecEnv({args.rows} rows)", "residual": residual, "steps": steps, "episodes": args.rows * batches,
            "seconds": round(seconds, 2), "steps_per_s": steps / seconds, "pool_fill_s": round(fill_s, 2)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", nargs="+", default=list(TRAIN_OBJECTS))
    parser.add_argument("--proposals", default="cotograsp", choices=("template", "cotograsp"))
    parser.add_argument("--single-episodes", type=int, default=6)
    parser.add_argument("--rows", type=int, default=32)
    parser.add_argument("--batches", type=int, default=2)
    parser.add_argument("--residual", action="store_true", help="also time both with the residual action")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--topologies", nargs="+", default=None, help="default: the hand's whole library")
    parser.add_argument("--pool", type=int, default=None,
                        help="reuse this many starts per (object, topology) (PooledProposals), filled before timing")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    for name in ("single_episodes", "rows", "batches"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    import torch

    torch.set_num_threads(1)
    load_before = os.getloadavg()
    runs = []
    for residual in ((False, True) if args.residual else (False,)):
        runs.append(_single(args, residual))
        runs.append(_batched(args, residual))
    pairs = [{"residual": runs[i]["residual"], "ratio": runs[i + 1]["steps_per_s"] / runs[i]["steps_per_s"]}
             for i in range(0, len(runs), 2)]
    out = {"command": "python -m cotograsp_gym.planners.rl.throughput " + " ".join(argv if argv is not None else sys.argv[1:]),
           "hand": args.hand, "objects": list(args.objects), "topologies": args.topologies, "proposals": args.proposals,
           "proposal_pool": args.pool, "torch_threads": 1,
           "load_average_before": load_before, "load_average_after": os.getloadavg(), "runs": runs, "ratios": pairs,
           "cpu_count": os.cpu_count()}
    path = Path(args.out)
    path.mkdir(parents=True, exist_ok=True)
    (path / "throughput.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
