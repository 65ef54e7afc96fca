"""Benchmark of grasp scoring: shake-test throughput and the per-stage time split.

For each hand and protocol preset, scores ``--grasps`` grasps through ``CoToGrasp-v1``'s
``step_grasp`` (the full env step: penetration check, close + squeeze rollout, batched
six-direction shake, zone reading, classification) and prints grasps/s with the six
directions rolled out on 1 thread and on 2 threads, plus where the time goes; then the
squeeze ablation: the success rate of the same grasps with and without the squeeze rule.

Grasps: the hand-made grasps of ``tests/data/handmade_grasps.json`` (a can power grasp and a
small-box pinch per hand, both holding under ``paper``), each jittered by a few mm and a few
degrees so that every call simulates contact-rich physics.

    python benchmarks/measurements/bench_shake.py [--grasps 40]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

import cotograsp_gym  # noqa: F401  (registers the env)
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp

HANDMADE = Path(__file__).resolve().parents[2] / "tests" / "data" / "handmade_grasps.json"


def jittered_grasps(hand_id: str, n: int, rng: np.random.Generator) -> list[tuple[str, Grasp]]:
    """(object id, grasp) pairs: hand-made grasps with 3 mm / 3 deg / 0.05 rad noise."""
    records = [r for r in json.loads(HANDMADE.read_text())["grasps"] if r["hand"] == hand_id]
    out = []
    for i in range(n):
        record = records[i % len(records)]
        rotation = np.asarray(record["rotation"])
        axis = rng.normal(size=3)
        angle = np.deg2rad(3.0) * rng.uniform()
        axis /= np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        tilt = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        grasp = Grasp(
            tilt @ rotation,
            np.asarray(record["translation_m"]) + rng.normal(scale=0.003, size=3),
            np.asarray(record["joint_angles_rad"]) + rng.normal(scale=0.05, size=len(record["joint_angles_rad"])),
        )
        out.append((record["object"], grasp))
    return out


def run(
    hand_id: str, protocol: str, n_threads: int, grasps, squeeze: bool = True
) -> tuple[float, dict[str, float], int]:
    objects = sorted({o for o, _ in grasps})
    env = CoToGraspEnv(
        hand=hand_id, objects=objects, protocol=protocol, n_threads=n_threads, squeeze=squeeze
    )
    for object_id in objects:  # compile scenes outside the timed loop (cached per object)
        env.reset(seed=0, options={"object": object_id})
        env.shake_test(env.current_object)
    stages: dict[str, float] = defaultdict(float)
    successes = 0
    start = time.perf_counter()
    for i, (object_id, grasp) in enumerate(grasps):
        env.reset(seed=i, options={"object": object_id})
        step_start = time.perf_counter()
        _, _, _, _, info = env.step_grasp(grasp)
        step_s = time.perf_counter() - step_start
        successes += info["is_success"]
        for stage, seconds in env.last_timings_s.items():
            stages[stage] += seconds
        stages["zones+classification"] += step_s - sum(env.last_timings_s.values())
    total = time.perf_counter() - start
    return len(grasps) / total, {k: v / len(grasps) for k, v in stages.items()}, successes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=40)
    args = parser.parse_args()
    print(f"{args.grasps} jittered hand-made grasps per row; times are per grasp")
    print(f"{'hand':8s} {'protocol':8s} {'threads':>7s} {'grasps/s':>9s} {'held':>5s}  stage split (ms)")
    for hand_id in ("shadow", "allegro"):
        grasps = jittered_grasps(hand_id, args.grasps, np.random.default_rng(0))
        for protocol in ("paper", "bench"):
            for n_threads in (1, 2):
                rate, stages, successes = run(hand_id, protocol, n_threads, grasps)
                split = ", ".join(f"{k} {v * 1e3:.1f}" for k, v in stages.items())
                print(f"{hand_id:8s} {protocol:8s} {n_threads:7d} {rate:9.1f} {successes:5d}  {split}")
    print("\nSqueeze ablation: success rate of the same jittered grasps with and without the squeeze")
    print(f"{'hand':8s} {'protocol':8s} {'SR squeeze':>11s} {'SR no squeeze':>14s}")
    for hand_id in ("shadow", "allegro"):
        grasps = jittered_grasps(hand_id, args.grasps, np.random.default_rng(0))
        for protocol in ("paper", "bench"):
            with_squeeze = run(hand_id, protocol, 2, grasps, squeeze=True)[2] / len(grasps)
            without = run(hand_id, protocol, 2, grasps, squeeze=False)[2] / len(grasps)
            print(f"{hand_id:8s} {protocol:8s} {with_squeeze:11.0%} {without:14.0%}")


if __name__ == "__main__":
    main()
