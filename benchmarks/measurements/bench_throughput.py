"""Throughput of the benchmark: batched against one-at-a-time, in one run (ratios cancel load).

Three parts, each printed as a table (``--out DIR`` also writes them to ``DIR/throughput.md``
with the machine description):

1. **Scoring** (``GraspScorer``): the jittered hand-made grasps of
   ``tests/data/handmade_grasps.json`` (3 mm / 3 deg / 0.05 rad, as ``bench_shake.py``), per
   hand x protocol x rollout threads: grasps/s scored as one batch per object vs one grasp per
   call, the ratio, ``bench`` with the early-stopping shake, and the batched per-stage split
   (ms per grasp).
2. **Planning**: per planner x hand, planner seconds per grasp for a unit of 21 topologies x
   1 attempt and of 21 x ``--attempts`` (``plan_unit``), against ``plan()`` one request at a
   time (timed on ``--single`` requests spread over the unit's templates, seconds per grasp).
3. **Harness end to end** (optional, ``--harness``): ``benchmarks/run.py --quick-full`` with the
   given planners and ``--workers 2``: grasps/s over the whole run.

    python benchmarks/measurements/bench_throughput.py [--grasps 40] [--planners all] [--hands shadow,allegro]
        [--attempts 5] [--single 3] [--harness] [--out results/reference/throughput]

Run it on an otherwise idle machine; it prints what else was running (load average).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from cotograsp_gym.benchmarks.harness import run_folder

REPO = Path(__file__).resolve().parents[2]
HANDMADE = REPO / "tests" / "data" / "handmade_grasps.json"
UNIT_OBJECT = "default/mug_01"  # ours: a non-convex default object (convexity 0.28)


def jittered_grasps(hand_id: str, n: int, rng: np.random.Generator):
    """(object id, grasp) pairs: hand-made grasps with 3 mm / 3 deg / 0.05 rad noise."""
    from cotograsp_gym.grasp import Grasp

    records = [r for r in json.loads(HANDMADE.read_text())["grasps"] if r["hand"] == hand_id]
    out = []
    for i in range(n):
        record = records[i % len(records)]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.deg2rad(3.0) * rng.uniform()
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        tilt = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        q = np.asarray(record["joint_angles_rad"])
        out.append((
            record["object"],
            Grasp(tilt @ np.asarray(record["rotation"]),
                  np.asarray(record["translation_m"]) + rng.normal(scale=0.003, size=3),
                  q + rng.normal(scale=0.05, size=len(q))),
        ))
    return out


def scoring_rows(n_grasps: int) -> list[str]:
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.objects import get_object
    from cotograsp_gym.sim.scoring import GraspScorer

    rows = ["| hand | protocol | threads | grasps/s batched | grasps/s one at a time | ratio | batched + early stop (bench) | held | batched split (ms/grasp): check / close / shake / post / zones |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for hand_id in ("shadow", "allegro"):
        hand = load_hand(hand_id)
        grasps = jittered_grasps(hand_id, n_grasps, np.random.default_rng(0))
        by_object = defaultdict(list)
        for object_id, grasp in grasps:
            by_object[object_id].append(grasp)
        for protocol in ("paper", "bench"):
            for threads in (1, 2):
                scorers = {o: GraspScorer(hand, get_object(o), protocol, n_threads=threads) for o in by_object}
                for o, scorer in scorers.items():  # warm: compile, first rollout
                    scorer.score(by_object[o][:1])
                stages = defaultdict(float)
                start = time.perf_counter()
                held = 0
                for o, batch in by_object.items():
                    scored = scorers[o].score(batch)
                    held += sum(s.success for s in scored.scores)
                    for stage, seconds in scored.timings_s.items():
                        stages[stage] += seconds * len(batch)
                batched = n_grasps / (time.perf_counter() - start)
                start = time.perf_counter()
                for o, batch in by_object.items():
                    for grasp in batch:
                        scorers[o].score([grasp])
                single = n_grasps / (time.perf_counter() - start)
                early = "-"
                if protocol == "bench":
                    stoppers = {o: GraspScorer(hand, get_object(o), protocol, n_threads=threads, early_stop=True) for o in by_object}
                    start = time.perf_counter()
                    for o, batch in by_object.items():
                        stoppers[o].score(batch)
                    early = f"{n_grasps / (time.perf_counter() - start):.1f}"
                split = " / ".join(f"{1e3 * stages[s] / n_grasps:.1f}" for s in ("check", "close", "shake", "post", "zones"))
                rows.append(f"| {hand_id} | {protocol} | {threads} | {batched:.1f} | {single:.1f} | {batched / single:.2f} | {early} | {held}/{n_grasps} | {split} |")
                print(rows[-1], flush=True)
    return rows


def planning_rows(planner_names: list[str], hands: list[str], attempts: int, n_single: int) -> list[str]:
    import torch

    from cotograsp_gym import planners
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.base import PlanRequest

    torch.set_num_threads(1)  # as a harness worker
    rows = ["| planner | hand | unit 21 x 1 (s/grasp) | unit 21 x %d (s/grasp) | plan() one at a time (s/grasp) | ratio 21 x %d |" % (attempts, attempts),
            "| --- | --- | --- | --- | --- | --- |"]
    for hand_id in hands:
        env = CoToGraspEnv(hand=hand_id, objects=[UNIT_OBJECT])
        library = env.hand.topology_ids
        for name in planner_names:
            cls = planners.planner_class(name)
            if not cls.supports(hand_id):
                continue
            planner = planners.make(name, hand=hand_id)
            times = {}
            for n_attempts in (1, attempts):
                requests = []
                for t in library:
                    for a in range(n_attempts):
                        obs, _ = env.reset(seed=len(requests), options={"object": UNIT_OBJECT, "topology": t})
                        requests.append(PlanRequest(obs, 1000 + len(requests)))
                start = time.perf_counter()
                planner.plan_unit(requests)
                times[n_attempts] = (time.perf_counter() - start) / len(requests)
            # spread over the unit's templates (the first requests would all be m1's)
            sample = requests[:: max(1, len(requests) // n_single)][:n_single]
            start = time.perf_counter()
            for request in sample:
                planner.plan(request.obs, n=1, seed=request.seed)
            single = (time.perf_counter() - start) / len(sample)
            rows.append(f"| {name} | {hand_id} | {times[1]:.3f} | {times[attempts]:.3f} | {single:.3f} | {single / times[attempts]:.1f} |")
            print(rows[-1], flush=True)
    return rows


def harness_rows(planner_names: list[str]) -> list[str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, str(REPO / "benchmarks" / "run.py"), "--planners", ",".join(planner_names), "--quick-full",
             "--workers", "2", "--no-report", "--out", str(out)],
            check=False, capture_output=True, text=True,
        )
        wall = time.perf_counter() - start
        n = len(run_folder.read_records(out))
    row = f"| {','.join(planner_names)} | --quick-full, --workers 2 | {n} | {wall:.0f} | {n / wall:.2f} |"
    print(row, flush=True)
    return ["| planners | run | grasps | wall (s) | grasps/s |", "| --- | --- | --- | --- | --- |", row]


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    import mujoco
    import torch

    return (f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, mujoco {mujoco.__version__}, "
            f"torch {torch.__version__}; load average at start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=40)
    parser.add_argument("--planners", default="all")
    parser.add_argument("--hands", default="shadow,allegro")
    parser.add_argument("--attempts", type=int, default=5)
    parser.add_argument("--single", type=int, default=3, help="requests timed one at a time per planner")
    parser.add_argument("--skip-scoring", action="store_true")
    parser.add_argument("--skip-planning", action="store_true")
    parser.add_argument("--harness", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    from cotograsp_gym import planners

    names = list(planners.available()) if args.planners == "all" else args.planners.split(",")
    hands = args.hands.split(",")
    header = [f"# Throughput ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})", "", f"Machine: {machine()}", "",
              f"Command: python benchmarks/measurements/bench_throughput.py {' '.join(argv if argv is not None else sys.argv[1:])}", ""]
    print("\n".join(header))
    sections = []
    if not args.skip_scoring:
        sections += ["## Scoring", ""] + scoring_rows(args.grasps) + [""]
    if not args.skip_planning:
        sections += ["## Planning", "", f"Object {UNIT_OBJECT}, one torch thread (as a harness worker)", ""]
        sections += planning_rows(names, hands, args.attempts, args.single) + [""]
    if args.harness:
        sections += ["## Harness", ""] + harness_rows(names) + [""]
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "throughput.md").write_text("\n".join(header + sections) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
