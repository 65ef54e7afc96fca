"""Speed and energy curve of the ``dfc`` planner.

    python benchmarks/measurements/bench_dfc.py [--hand shadow] [--object default/can_01] [--batches 1,16,64]
        [--threads 1,2] [--repeats 1] [--seed 0] [--plot planners/dfc/energy_curve.png]
    python benchmarks/measurements/bench_dfc.py --summarize RUN_DIR   # SR and topology histogram of a run

For each torch thread count and batch size B, one full optimisation of B grasps for one
observation (the planner's default settings otherwise) is timed: wall-clock and process CPU
seconds, per optimisation and per grasp (divided by B). ``plan(obs, n=1)`` runs one
optimisation of the default batch (32), so its time is the "wall s" of B = 32. Two cores
are used either as one process with 2 torch threads, or (as ``benchmarks/run.py --workers
2`` does) as two single-threaded processes: the 1-thread row is then the per-process figure.
With other processes on the cores, 2 OpenMP threads spin-wait and small batches become
20-30x slower (measured: B = 8 and 16 took 24 s and 36 s instead of 1 s); prefer 1 thread
per process there. The energy curve (batch minimum and median of the total and
the median of each term against the iteration) of the largest batch is printed and, with
``--plot``, drawn. On a shared machine the CPU seconds are the steadier number; the wall
time includes waiting for the cores.

``--summarize RUN_DIR`` reads a ``benchmarks/run.py`` run folder instead and prints, per
planner and hand, the success rate (paper protocol: the harness's ``is_success``), the
effective-topology histogram of the successful grasps (``topology_label``) and its split by
functional group and palm use, per object too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--object", default="default/can_01")
    parser.add_argument("--batches", default="1,16,64", help="comma list of batch sizes")
    parser.add_argument("--threads", default="1,2", help="comma list of torch thread counts")
    parser.add_argument(
        "--repeats", type=int, default=1, help="timed runs per batch size (the fastest is kept)"
    )
    parser.add_argument(
        "--n-iter", type=int, default=None, help="iterations (default: the planner's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--every", type=int, default=25, help="print the energy curve every this many iterations"
    )
    parser.add_argument(
        "--plot", type=Path, default=None, help="write the energy curve figure here (.png)"
    )
    parser.add_argument("--json", type=Path, default=None, help="write timings and the curve here")
    parser.add_argument(
        "--summarize",
        type=Path,
        default=None,
        help="summarise a run folder's records (episodes.jsonl.gz or episodes.jsonl) and exit",
    )
    return parser.parse_args(argv)


def _time_batches(planner, obs, args) -> tuple[list[dict], object]:
    """Best-of-``args.repeats`` wall and CPU seconds of ``planner.optimize`` per thread count
    and batch size (after a warm-up per thread count); the rows and the last batch."""
    import torch

    rows, batch = [], None
    print(f"{'threads':>7} {'batch':>6} {'wall s':>8} {'cpu s':>8} {'wall s/grasp':>13} {'cpu s/grasp':>12} {'best E':>8}")
    for threads in [int(t) for t in args.threads.split(",") if t.strip()]:
        torch.set_num_threads(threads)
        planner.optimize(obs, batch_size=2, seed=args.seed)  # warm-up: caches, pair list, allocator
        for size in [int(b) for b in args.batches.split(",") if b.strip()]:
            best = None
            for _ in range(args.repeats):
                wall, cpu = time.perf_counter(), time.process_time()
                batch = planner.optimize(obs, batch_size=size, seed=args.seed)
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
                if best is None or wall < best[0]:
                    best = (wall, cpu)
            wall, cpu = best
            energy = float(batch.terms.total[batch.order[0]])
            rows.append({"threads": threads, "batch": size, "wall_s": wall, "cpu_s": cpu,
                         "wall_s_per_grasp": wall / size, "cpu_s_per_grasp": cpu / size, "best_energy": energy})
            print(f"{threads:>7} {size:>6} {wall:>8.2f} {cpu:>8.2f} {wall / size:>13.3f} {cpu / size:>12.3f} {energy:>8.3f}")
    return rows, batch


def _print_energy_curve(history: list[dict], batch_size: int, every: int) -> None:
    """Every ``every``-th iteration of the annealing history (and the last)."""
    print(f"\nenergy curve, batch {batch_size} (min / median of E; medians of the terms):")
    print(
        f"{'iter':>5} {'T':>8} {'step':>8} {'accept':>6} {'E min':>8} {'E med':>8} {'fc':>7} {'dis m':>7} {'pen m':>7} {'spen m':>7} {'joints':>7}"
    )
    for row in history:
        if row["iteration"] % every == 0 or row is history[-1]:
            print(
                f"{row['iteration']:>5} {row['temperature']:>8.4f} {row['step_size']:>8.5f} "
                f"{row['accept_rate']:>6.2f} {row['total_min']:>8.3f} {row['total_median']:>8.3f} "
                f"{row['fc_median']:>7.3f} {row['dis_median']:>7.4f} {row['pen_median']:>7.4f} "
                f"{row['spen_median']:>7.4f} {row['joints_median']:>7.4f}"
            )


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.summarize is not None:
        summarize(args.summarize)
        return 0
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.dfc.planner import DFCPlanner

    env = CoToGraspEnv(hand=args.hand, objects=[args.object])
    obs, _ = env.reset(seed=args.seed)
    planner = DFCPlanner(args.hand, n_iter=args.n_iter)
    a = planner.annealing
    print(
        f"dfc on {args.hand} / {args.object}: {a.n_iter} iterations, {planner.n_contacts} contacts, "
        f"{planner.candidates.zone.size} candidates, device {planner.device}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average "
        f"{os.getloadavg()[0]:.2f}"
    )
    rows, batch = _time_batches(planner, obs, args)
    history = batch.result.history
    _print_energy_curve(history, rows[-1]["batch"], args.every)
    if args.plot is not None:
        w = planner.weights
        weights = {"fc": 1.0, "dis": w.w_dis, "pen": w.w_pen, "spen": w.w_spen, "joints": w.w_joints}
        plot_curve(history, args.plot, f"dfc, {args.hand} / {args.object}, batch {rows[-1]['batch']}", weights)
        print(f"\nwrote {args.plot}")
    if args.json is not None:
        args.json.write_text(json.dumps({"timings": rows, "history": history}, indent=1) + "\n")
    return 0


def summarize(run_dir: Path) -> None:
    """Print SR and the effective-topology histogram of a run folder."""
    from collections import Counter, defaultdict

    from cotograsp_gym.taxonomy import get_topology

    from cotograsp_gym.benchmarks.harness.run_folder import read_records

    records = read_records(run_dir)  # either record layout
    groups = defaultdict(list)
    for record in records:
        groups[(record["planner"], record["hand"])].append(record)
    for (planner, hand), rows in sorted(groups.items()):
        ok = [r for r in rows if r.get("status") == "ok"]
        wins = [r for r in ok if r["is_success"]]
        times = [r["planner_time_s"] for r in ok if r.get("planner_time_s") is not None]
        print(
            f"{planner} / {hand}: {len(rows)} grasps on {len({r['object'] for r in rows})} objects, "
            f"{len(rows) - len(ok)} errors; SR {len(wins)}/{len(ok)} = {len(wins) / max(1, len(ok)):.1%}; "
            f"planner time mean {sum(times) / max(1, len(times)):.2f} s"
        )
        labels = Counter(r["topology_label"] for r in wins)
        print(
            "  effective topologies of the successes: "
            + ", ".join(f"{k} {v}" for k, v in labels.most_common())
        )
        by_group, palm = Counter(), Counter()
        for label, count in labels.items():
            if label in ("unknown", "none"):
                by_group[label] += count
                continue
            topology = get_topology(label)
            by_group[topology.group] += count
            palm["palm" if topology.palm else "no palm"] += count
        print(
            "  by functional group: "
            + ", ".join(f"{k} {v} ({v / max(1, len(wins)):.0%})" for k, v in by_group.most_common())
        )
        print("  palm in the template: " + ", ".join(f"{k} {v}" for k, v in palm.most_common()))
        failures = Counter(r["failure_reason"] for r in ok if not r["is_success"])
        print("  failures: " + ", ".join(f"{k} {v}" for k, v in failures.most_common()))
        for obj in sorted({r["object"] for r in rows}):
            mine = [r for r in ok if r["object"] == obj]
            won = [r for r in mine if r["is_success"]]
            top = Counter(r["topology_label"] for r in won).most_common(3)
            print(
                f"    {obj:<22} SR {len(won)}/{len(mine)}  " + " ".join(f"{k}:{v}" for k, v in top)
            )


def plot_curve(history, path: Path, title: str, weights: dict[str, float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    it = np.array([r["iteration"] for r in history])
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    left.semilogy(it, [r["total_min"] for r in history], label="E min")
    left.semilogy(it, [r["total_median"] for r in history], label="E median")
    left.semilogy(it, [r["temperature"] for r in history], "--", color="grey", label="temperature")
    left.set_xlabel("iteration")
    left.set_title("total energy")
    left.legend()
    for name, w in weights.items():
        right.semilogy(
            it,
            np.maximum([w * r[f"{name}_median"] for r in history], 1e-6),
            label=f"{w:g} E_{name}",
        )
    right.set_xlabel("iteration")
    right.set_title("weighted terms (batch median)")
    right.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
