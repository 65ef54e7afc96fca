"""Benchmark of the hand foundation: batched FK + handprint posing and valid-pose sampling.

Prints, for both hands: the time to pose the 2048-point handprint for 1024 joint vectors with
the torch chain (float32, CPU; forward only and forward + backward), MuJoCo's own kinematics
for the same batch as a baseline, and the rate of random self-collision-free joint vectors.

    python benchmarks/measurements/bench_hands.py [--threads 2] [--repeats 5]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint, mujoco_body_poses
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.hands.self_collision import SelfCollisionChecker, sample_valid_joint_angles

BATCH = 1024  # FK + handprint for 1024 configurations, the batch of docs/speed.md


def best_of(repeats: int, function) -> float:
    """Best wall time (s) of ``repeats`` calls after one warm-up call."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch threads (2 = a CI machine)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--samples", type=int, default=2000, help="valid joint vectors to draw")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{args.threads} torch thread(s), best of {args.repeats}")
    for hand_id in ("shadow", "allegro"):
        hand = load_hand(hand_id)
        handprint = load_handprint(hand)
        kinematics = HandKinematics(hand)
        rng = np.random.default_rng(0)
        q_np = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(BATCH, hand.n_joints))
        q = torch.tensor(q_np, dtype=torch.float32)

        def forward():
            with torch.no_grad():
                kinematics.pose_handprint(q, handprint)

        def forward_backward():
            q_grad = q.clone().requires_grad_(True)
            points, normals = kinematics.pose_handprint(q_grad, handprint)
            (points.square().sum() + normals.sum()).backward()

        fk_s = best_of(args.repeats, forward)
        fk_bw_s = best_of(args.repeats, forward_backward)
        mj_s = best_of(1, lambda: mujoco_body_poses(hand, q_np))
        checker = SelfCollisionChecker(hand)
        start = time.perf_counter()
        samples = sample_valid_joint_angles(hand, args.samples, np.random.default_rng(1), checker)
        sampling_s = time.perf_counter() - start
        uniform = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(2000, hand.n_joints))
        acceptance = checker.is_free(uniform).mean()
        print(
            f"{hand_id:8s} handprint {len(handprint)} pts x {BATCH} configs: "
            f"FK+pose {fk_s * 1e3:6.1f} ms, +backward {fk_bw_s * 1e3:6.1f} ms | "
            f"MuJoCo body poses {mj_s * 1e3:5.1f} ms | "
            f"valid sampling {len(samples) / sampling_s:7.0f} configs/s "
            f"(acceptance {acceptance:.0%})"
        )


if __name__ == "__main__":
    main()
