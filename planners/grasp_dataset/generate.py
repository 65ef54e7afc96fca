"""Make a grasp dataset the way GenDexGrasp's and DRO-Grasp's were made: DFC grasps,
post-filtered by simulation (docs/sources.md#learned-baselines).

For every object of ``--objects`` and every round: observe 2048 surface points (as the env
does, seeded by the round), optimise ``--batch`` grasps with our ``dfc`` planner, keep the
``--keep`` lowest-energy ones and score them with the ``paper`` shake test; the successes
enter the dataset. Work items (object, round) run in ``--workers`` processes of one torch
thread each; each finished item is written to ``<out>.parts/`` first, so a run that is
stopped resumes where it was and loses nothing (``--resume`` is the default).

    python -m cotograsp_gym.planners.grasp_dataset.generate --hand shadow

writes ``planners/grasp_dataset/data/shadow.npz`` and ``.json`` (the command, the counts per
object, the CPU seconds the items took and the wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, save_grasp_dataset, shipped_dataset_path

# ours, the shipped datasets' settings (planners/grasp_dataset/README.md says how they were
# chosen): 64 rows per optimisation (the dfc README's batch-64 cost, 2.7 s Shadow / 3.6 s Allegro
# on one core) and the 16 lowest-energy kept for the shake test
BATCH_ROWS = 64
KEEP_ROWS = 16
ROUNDS = 6  # ours: rounds per object; 64 objects x 6 rounds is about 40 CPU min a hand (README)
OBSERVED_POINTS = 2048  # as the env observes (cotograsp_gym.envs.cotograsp_env.OBSERVED_POINTS)


@dataclass(frozen=True)
class WorkItem:
    hand_id: str
    object_id: str
    round_index: int
    seed: int
    batch_rows: int
    keep_rows: int
    protocol: str

    @property
    def key(self) -> str:
        return f"{self.object_id.replace('/', '__').replace(':', '_')}__r{self.round_index:03d}"


def item_seed(seed: int, object_id: str, round_index: int) -> int:
    """The seed of one item, from the run's seed, the object and the round."""
    import zlib

    return int(np.random.SeedSequence([int(seed), zlib.crc32(object_id.encode()), int(round_index)]).generate_state(1)[0])


_PLANNERS: dict[str, object] = {}  # per worker process: one dfc planner per hand, built once


def run_item(item: WorkItem) -> dict:
    """One (object, round): the successes' arrays and the counts (a JSON-able dict)."""
    import torch

    torch.set_num_threads(1)
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.objects import get_object
    from cotograsp_gym.planners.dfc.planner import DFCPlanner
    from cotograsp_gym.planners.grasp_dataset.dataset import object_surface
    from cotograsp_gym.sim.scoring import GraspScorer

    start_cpu, start_wall = time.process_time(), time.perf_counter()
    hand = load_hand(item.hand_id)
    obj = get_object(item.object_id)
    points, normals = object_surface(item.object_id, OBSERVED_POINTS, seed=item.seed)
    obs = {"points": points.astype(np.float32), "normals": normals.astype(np.float32)}
    if item.hand_id not in _PLANNERS:
        _PLANNERS[item.hand_id] = DFCPlanner(hand, device="cpu")
    planner = _PLANNERS[item.hand_id]
    batch = planner.optimize(obs, item.batch_rows, seed=item.seed)
    grasps = batch.grasps(item.keep_rows)
    plan_cpu = time.process_time() - start_cpu
    scores = GraspScorer(hand, obj, item.protocol).score(grasps).scores
    kept = [g for g, s in zip(grasps, scores) if s.success]
    return {
        "key": item.key,
        "object_id": item.object_id,
        "round": item.round_index,
        "candidates": len(grasps),
        "successes": len(kept),
        "rotation": [g.rotation.tolist() for g in kept],
        "translation_m": [g.translation_m.tolist() for g in kept],
        "joint_angles_rad": [g.joint_angles_rad.tolist() for g in kept],
        "plan_cpu_s": plan_cpu,
        "cpu_s": time.process_time() - start_cpu,
        "wall_s": time.perf_counter() - start_wall,
    }


def _write_part(parts: Path, result: dict) -> None:
    tmp = parts / f".{result['key']}.json.tmp"
    tmp.write_text(json.dumps(result))
    os.replace(tmp, parts / f"{result['key']}.json")


def _read_part(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # a torn part is redone, never trusted
    needed = ("key", "object_id", "candidates", "successes", "rotation", "translation_m", "joint_angles_rad", "cpu_s")
    return value if isinstance(value, dict) and all(k in value for k in needed) else None


def generate(hand_id: str, object_ids: list[str], out: Path, rounds: int, batch_rows: int, keep_rows: int,
             seed: int, workers: int, protocol: str, command: str, progress: bool = True) -> GraspDataset:
    """Run (or resume) every item and write the dataset at ``out`` (``.npz`` + ``.json``)."""
    parts = out.with_suffix(".parts")
    parts.mkdir(parents=True, exist_ok=True)
    items = [WorkItem(hand_id, o, r, item_seed(seed, o, r), batch_rows, keep_rows, protocol)
             for o in object_ids for r in range(rounds)]
    done = {}
    for item in items:
        found = _read_part(parts / f"{item.key}.json")
        if found is not None:
            done[item.key] = found
    todo = [item for item in items if item.key not in done]
    start = time.perf_counter()
    if todo:
        if workers > 1:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(workers) as pool:
                for i, result in enumerate(pool.imap_unordered(run_item, todo), 1):
                    _write_part(parts, result)
                    done[result["key"]] = result
                    if progress:
                        print(f"[{i}/{len(todo)}] {result['object_id']} r{result['round']}: "
                              f"{result['successes']}/{result['candidates']} ({result['wall_s']:.1f} s)", flush=True)
        else:
            for i, item in enumerate(todo, 1):
                result = run_item(item)
                _write_part(parts, result)
                done[result["key"]] = result
                if progress:
                    print(f"[{i}/{len(todo)}] {item.object_id} r{item.round_index}: "
                          f"{result['successes']}/{result['candidates']}", flush=True)
    results = [done[item.key] for item in items]
    object_list, rotation, translation, joints = [], [], [], []
    per_object: dict[str, dict[str, int]] = {}
    for result in results:
        counts = per_object.setdefault(result["object_id"], {"candidates": 0, "successes": 0})
        counts["candidates"] += result["candidates"]
        counts["successes"] += result["successes"]
        object_list += [result["object_id"]] * result["successes"]
        rotation += result["rotation"]
        translation += result["translation_m"]
        joints += result["joint_angles_rad"]
    from cotograsp_gym.hands import load_hand

    n_joints = load_hand(hand_id).n_joints
    names = sorted(object_ids)
    metadata = {
        "command": command,
        "made_by": "dfc (planners/dfc) grasps, the keep lowest-energy of each batch, kept where the "
                   f"'{protocol}' shake test holds them",
        "objects": object_ids[0].split("/")[0] if object_ids else "",
        "settings": {"rounds": rounds, "batch_rows": batch_rows, "keep_rows": keep_rows, "seed": seed,
                     "protocol": protocol, "observed_points": OBSERVED_POINTS},
        "n_candidates": int(sum(r["candidates"] for r in results)),
        "per_object": per_object,
        "item_cpu_s": round(float(sum(r["cpu_s"] for r in results)), 1),
        "item_plan_cpu_s": round(float(sum(r.get("plan_cpu_s", 0.0) for r in results)), 1),
        "wall_s_last_run": round(time.perf_counter() - start, 1),
        "workers": workers,
        "machine": {"cpus": os.cpu_count()},
    }
    dataset = GraspDataset(
        hand_id, tuple(names), np.array([names.index(o) for o in object_list], dtype=np.int32),
        np.array(rotation, dtype=np.float64).reshape(-1, 3, 3), np.array(translation, dtype=np.float64).reshape(-1, 3),
        np.array(joints, dtype=np.float64).reshape(-1, n_joints), metadata,
    )
    save_grasp_dataset(dataset, out)
    return dataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cotograsp_gym.planners.grasp_dataset.generate",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--hand", required=True, help="hand id (shadow, allegro)")
    parser.add_argument("--objects", default="training", help="object set to grasp (default: training)")
    parser.add_argument("--rounds", type=int, default=ROUNDS, help=f"optimisations per object (default {ROUNDS})")
    parser.add_argument("--batch", type=int, default=BATCH_ROWS, help=f"dfc rows per optimisation (default {BATCH_ROWS})")
    parser.add_argument("--keep", type=int, default=KEEP_ROWS, help=f"lowest-energy rows scored per optimisation (default {KEEP_ROWS})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--protocol", default="paper", help="shake protocol of the filter (default paper)")
    parser.add_argument("--out", type=Path, default=None, help="output path without suffix (default: the shipped dataset)")
    args = parser.parse_args(argv)
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.objects import load_object_set
    from cotograsp_gym.sim.shake import get_protocol

    load_hand(args.hand)
    get_protocol(args.protocol)
    for name in ("rounds", "batch", "keep", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.keep > args.batch:
        parser.error(f"--keep ({args.keep}) must not exceed --batch ({args.batch})")
    object_ids = [o.id for o in load_object_set(args.objects)]
    out = args.out if args.out is not None else shipped_dataset_path(args.hand)
    command = "python -m cotograsp_gym.planners.grasp_dataset.generate " + shlex.join(argv if argv is not None else sys.argv[1:])
    dataset = generate(args.hand, object_ids, out, args.rounds, args.batch, args.keep, args.seed, args.workers,
                       args.protocol, command)
    meta = dataset.metadata
    print(f"{out.with_suffix('.npz')}: {len(dataset)} grasps of {meta['n_candidates']} candidates on "
          f"{len(object_ids)} objects; {meta['item_cpu_s']} CPU s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
