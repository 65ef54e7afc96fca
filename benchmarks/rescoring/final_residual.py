"""``cotograsp-rl`` on a committed CoToGrasp run: the final-residual policy applied to the recorded
grasps, re-scored (no re-planning).

    python benchmarks/rescoring/final_residual.py --records results/reference/full_default/paper_cotograsp \\
        --policy shadow=planners/rl/checkpoints/final_residual/shadow/seed0/policy.pt \\
        --policy allegro=planners/rl/checkpoints/final_residual/allegro/seed0/policy.pt \\
        --workers 2 --out DIR

``cotograsp-rl`` (:class:`cotograsp_gym.planners.rl.final_planner.CoToGraspFinalRLPlanner`) is CoToGrasp's
own deterministic ``plan_unit`` followed by a deterministic correction of each grasp computed from
that grasp and its request's observation. So on the requests of a CoToGrasp run it plans exactly
this: for every recorded CoToGrasp grasp, the observation is rebuilt by ``env.reset`` from the
record's seed (as the harness made it), the policy's action corrects the grasp, and the corrected
grasp is scored under the record's protocol in ``CoToGrasp-v1`` (``tests/test_final_residual.py``
checks it against the planner's ``plan_unit`` on the same requests). The two planners then face
the same episodes, so their difference is paired. (``benchmarks/run.py --planners cotograsp-rl``
would draw its own episodes: the harness seeds each episode with the planner's name, so that run is
another sample of the same distribution, and costs CoToGrasp's planning again.)

Each output record is the source record with ``planner`` (``--name``, default ``cotograsp-rl``),
``episode_key``, ``grasp``, the score fields and ``sim_time_s`` replaced (the episode-record
schema, nothing added: the action is recomputable from the grasp and the policy);
``final_residual.json`` names each hand's policy and its sha256. Work goes one (hand, object) unit at a time, appended as it finishes, so a
killed run resumes (``--resume``). Writes the run folder's report (``benchmarks/report.py``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.benchmarks.rescoring import unit_runner
from cotograsp_gym.benchmarks.rescoring.unit_runner import SCORE_KEYS, new_key
from cotograsp_gym.records import score_fields

SOURCE_PLANNER = "cotograsp"

_WORKER: dict[str, Any] = {}


def parse_args(argv: Iterable[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--records", type=Path, required=True, help="a run folder holding cotograsp records")
    parser.add_argument("--policy", action="append", required=True, metavar="HAND=PATH",
                        help="a final-residual policy.pt per hand (repeat for each hand); 'plain' for no correction")
    parser.add_argument("--name", default="cotograsp-rl", help="the planner name of the output records")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(list(argv) if argv is not None else None)
    from cotograsp_gym.hands import available_hands

    policies = {}
    for item in args.policy:
        hand, sep, path = item.partition("=")
        if not sep or hand not in available_hands():
            parser.error(f"--policy {item!r}: give HAND=PATH with HAND one of {', '.join(available_hands())}")
        if path != "plain" and not Path(path).is_file():
            parser.error(f"--policy {item!r}: {path} is not a file")
        policies[hand] = path
    args.policies = policies
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    return args



def correct_unit(unit: tuple[str, str, str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Correct and score one (hand, object) unit's records (see the module docstring). A failure
    becomes each record's ``status`` ("sim_error"), as in the harness."""
    import gymnasium as gym
    import torch

    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.planners.rl.final_planner import FinalResidualCorrector

    torch.set_num_threads(1)
    name, policy, obj, records = unit
    hand_id = records[0]["hand"]
    key = (hand_id, policy)
    if _WORKER.get("key") != key:
        _WORKER.update(key=key, corrector=FinalResidualCorrector(load_hand(hand_id), policy))
    corrector = _WORKER["corrector"]
    protocol = records[0]["protocol"]
    out = []
    try:
        env = gym.make("CoToGrasp-v1", hand=hand_id, objects=[obj], protocol=protocol).unwrapped
        grasps = []
        for r in records:
            obs, _ = env.reset(seed=int(r["seed"]), options={"object": obj, "topology": r["requested_topology"]})
            grasps.append(corrector.correct([Grasp.from_record(r["grasp"])], obs, r["requested_topology"])[0][0])
        start = time.perf_counter()
        infos = env.score_grasps(grasps, [r["requested_topology"] for r in records])
        seconds = (time.perf_counter() - start) / len(grasps)
        env.close()
    except Exception as error:  # recorded, the run goes on
        return [dict(r, planner=name, episode_key=new_key(r, name), status="sim_error", is_success=False,
                     error=f"{type(error).__name__}: {error}") for r in records]
    for r, grasp, info in zip(records, grasps, infos):
        record = {k: v for k, v in r.items() if k not in SCORE_KEYS}
        record.update(planner=name, episode_key=new_key(r, name), grasp=grasp.to_record(), sim_time_s=seconds)
        record.update(score_fields(info, r["requested_topology"]))
        out.append(record)
    return out


def write_policies(out: Path, policies: dict[str, str]) -> None:
    """``<out>/final_residual.json``: each hand's policy path and sha256 (hands added by a resumed
    run are merged in; a hand whose policy changed is refused, as its records would mix two)."""
    import json

    from cotograsp_gym.file_integrity import sha256_of_file

    path = out / "final_residual.json"
    known = json.loads(path.read_text()) if path.is_file() else {}
    for hand, policy in policies.items():
        entry = {"policy": policy, "sha256": "plain" if policy == "plain" else sha256_of_file(policy)}
        if hand in known and known[hand]["sha256"] != entry["sha256"]:
            raise SystemExit(f"{out} holds {hand} records of the policy with sha256 {known[hand]['sha256']}; "
                             f"{policy} is another one: use another --out")
        known[hand] = entry
    path.write_text(json.dumps(known, indent=2, sort_keys=True) + "\n")


def plan_units(records: list[dict[str, Any]], args: argparse.Namespace, done: set[str]) -> list[tuple]:
    units: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        if (r.get("planner") == SOURCE_PLANNER and r.get("status") == "ok" and isinstance(r.get("grasp"), dict)
                and r.get("requested_topology") and r["hand"] in args.policies and new_key(r, args.name) not in done):
            units.setdefault((r["hand"], r["object"]), []).append(r)
    return [(args.name, args.policies[hand], obj, sorted(group, key=lambda r: r["episode_key"]))
            for (hand, obj), group in sorted(units.items())]


def main(argv: Iterable[str] | None = None) -> int:
    argv = list(argv) if argv is not None else sys.argv[1:]
    args = parse_args(argv)
    source = run_folder.read_episode_file(args.records)
    if not any(r.get("planner") == SOURCE_PLANNER for r in source.records):
        raise SystemExit(f"{args.records} holds no {SOURCE_PLANNER!r} records; planners there: "
                         f"{sorted({r.get('planner') for r in source.records})}")
    out, path, done = unit_runner.open_resumable(args.out, args.resume)
    units = plan_units(source.records, args, done)
    write_policies(out, args.policies)
    unit_runner.log_command(out, "benchmarks/rescoring/final_residual.py", argv)
    print(f"{sum(len(u[3]) for u in units)} grasps to correct and score in {len(units)} units ({len(done)} on file)")
    unit_runner.work_units(path, units, correct_unit, args.workers, done, "scored")
    unit_runner.write_summary(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
