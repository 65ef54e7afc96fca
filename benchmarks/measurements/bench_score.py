"""Speed of ``score`` beside the harness's own scoring, on N grasps of one object (not a test).

    python benchmarks/measurements/bench_score.py [--grasps 1000] [--workers 2] [--hand shadow]
        [--object primitives/can] [--protocol paper] [--out results/reference/score_speed]

The grasps are the frozen ``paper`` grasps of ``tests/data/engine_golden.json`` for the hand
and object, jittered (3 mm, 3 deg, 0.05 rad, as ``bench_throughput.py``) up to N; every
other grasp requests its topology, the rest request none. Three timings, in one run so that
the machine's load is shared (compare ratios, not absolute rates):

- **harness**: the harness's one-process unit scoring, one ``CoToGraspEnv.score_grasps``
  call on all N grasps in this process (what ``benchmarks/run.py`` does per unit; the env is
  built and reset before the clock starts, as the harness's ``sim_time_s`` counts);
- **score, 1 worker** and **score, W workers**: ``cotograsp-score`` end to end on the grasps
  written to a ``cotograsp-grasps`` file: reading, worker start-up (spawned processes), the
  object and env per worker, scoring, the records (``--no-report``).

Also the grasps/s of ``score_grasps`` by batch size (``--batch-sizes``, on the first
``--batch-grasps`` grasps), which chose ``score``'s default ``--chunk``. Prints grasps/s of
each and the ratios; ``--out`` writes ``score_speed.json`` there. Also
checks that the three give the same verdicts (``is_success``, ``topology_label``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parents[2] / "tests" / "data" / "engine_golden.json"
JITTER_M, JITTER_RAD, JOINT_JITTER_RAD = 0.003, np.deg2rad(3.0), 0.05  # as bench_throughput.py


def jittered(hand: str, obj: str, n: int, seed: int = 0):
    """(grasps, topologies): N jittered frozen grasps of ``obj``, every other one requesting
    its recorded topology."""
    from cotograsp_gym.grasp import Grasp

    cases = [c for c in json.loads(GOLDEN.read_text())["cases"]
             if c["hand"] == hand and c["object"] == obj and c["protocol"] == "paper"]
    if not cases:
        raise SystemExit(f"no frozen paper grasps of {hand} on {obj} in {GOLDEN}")
    rng = np.random.default_rng(seed)
    grasps, topologies = [], []
    for i in range(n):
        case = cases[i % len(cases)]
        base = Grasp.from_record(case["grasp"])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = JITTER_RAD * rng.uniform()
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        tilt = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        grasps.append(Grasp(tilt @ base.rotation, base.translation_m + rng.normal(scale=JITTER_M, size=3),
                            base.joint_angles_rad + rng.normal(scale=JOINT_JITTER_RAD, size=base.n_joints)))
        topologies.append(case["topology"] if i % 2 == 0 else None)
    return grasps, topologies


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grasps", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--object", default="primitives/can")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--batch-sizes", type=lambda text: [int(v) for v in text.split(",")], default=[1, 10, 50],
                        help="score_grasps batch sizes to time (comma list)")
    parser.add_argument("--batch-grasps", type=int, default=50, help="grasps timed per batch size")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)

    from cotograsp_gym.benchmarks.harness import run_folder
    from cotograsp_gym.benchmarks.score import main as score_main

    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.grasp_files import GraspTable, ObjectRef
    from cotograsp_gym.grasp_files.format import write_grasp_file

    grasps, topologies = jittered(args.hand, args.object, args.grasps)
    env = CoToGraspEnv(hand=args.hand, objects=[args.object], protocol=args.protocol)
    env.reset(seed=0, options={"object": args.object})
    first = env.hand.topology_ids[0]
    start = time.perf_counter()
    infos = env.score_grasps(grasps, [t or first for t in topologies])
    harness_s = time.perf_counter() - start
    verdicts = [(bool(i["is_success"]), i["topology_label"]) for i in infos]
    batches = {}  # grasps/s of score_grasps by batch size, on the first grasps (the --chunk choice)
    for size in args.batch_sizes:
        count = min(len(grasps), max(size, args.batch_grasps))
        start = time.perf_counter()
        for begin in range(0, count, size):
            part = slice(begin, min(begin + size, count))
            env.score_grasps(grasps[part], [t or first for t in topologies[part]])
        batches[size] = count / (time.perf_counter() - start)

    table = GraspTable(
        hand=args.hand, objects=(ObjectRef(object_id=args.object),), object_index=np.zeros(len(grasps), np.int64),
        topologies=tuple(topologies), rotation=np.stack([g.rotation for g in grasps]),
        translation_m=np.stack([g.translation_m for g in grasps]),
        joint_angles_rad=np.stack([g.joint_angles_rad for g in grasps]),
    )
    timings = {}
    with tempfile.TemporaryDirectory() as folder:
        path = write_grasp_file(Path(folder) / "grasps.npz", table)
        for workers in sorted({1, args.workers}):
            out = Path(folder) / f"w{workers}"
            start = time.perf_counter()
            score_main([str(path), "--out", str(out), "--workers", str(workers), "--protocol", args.protocol,
                        "--no-report", "--no-progress"])
            timings[workers] = time.perf_counter() - start
            records = sorted(run_folder.read_records(out), key=lambda r: r["attempt"])  # either layout
            if [(r["is_success"], r["topology_label"]) for r in records] != verdicts:
                raise SystemExit(f"score with {workers} workers gave other verdicts than the harness's scoring")

    n = len(grasps)
    result = {
        "grasps": n, "hand": args.hand, "object": args.object, "protocol": args.protocol,
        "successes": sum(s for s, _ in verdicts),
        "harness_unit_scoring": {"seconds": harness_s, "grasps_per_s": n / harness_s},
        **{f"score_workers_{w}": {"seconds": s, "grasps_per_s": n / s} for w, s in timings.items()},
        f"ratio_score_w{args.workers}_to_harness": harness_s / timings[args.workers],
        f"ratio_score_w{args.workers}_to_w1": timings[1] / timings[args.workers],
        "score_grasps_grasps_per_s_by_batch_size": batches,
        "load_average_1_5_15": list(os.getloadavg()),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
    }
    for name in ("harness_unit_scoring", *(f"score_workers_{w}" for w in timings)):
        print(f"{name:24s} {result[name]['seconds']:8.1f} s  {result[name]['grasps_per_s']:7.2f} grasps/s")
    print("score_grasps grasps/s by batch size: " + ", ".join(f"{k}: {v:.2f}" for k, v in batches.items()))
    print(f"score with {args.workers} workers / harness unit scoring: "
          f"{result[f'ratio_score_w{args.workers}_to_harness']:.2f}x; / score with 1 worker: "
          f"{result[f'ratio_score_w{args.workers}_to_w1']:.2f}x; load average {result['load_average_1_5_15']}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "score_speed.json").write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
