"""A planner variant re-planned on a committed run's own episodes: a paired comparison.

    python benchmarks/rescoring/replan.py --records results/reference/full_default/paper_cotograsp \\
        --planner cotograsp --options '{"give_up_rounds": 4}' --name cotograsp-give-up-4 \\
        --every 4 --workers 2 --out DIR

The harness seeds each episode with its planner's name (``episode_seed(seed, key)``, the key
starting with the planner), so ``benchmarks/run.py`` with a variant draws other episodes than
the run it is compared with: an unpaired comparison. Here every (hand, object) unit of
``--records``' ``--planner`` records is rebuilt as the harness built it: the episodes in plan
order (the hand's library order of topologies, then attempts), each observation made by
``env.reset`` from the record's seed, one ``PlanRequest(obs, seed, 1)`` each, all in one
``plan_unit`` call of ``planners.make(--planner, hand, **--options)``, and the grasps scored
under the record's protocol (a protocol with a table shows it to the planner, as the harness
does). With ``--options '{}'`` this re-plans the source run itself (a
check that the code still plans what was recorded). The variant and the source then face the
same requests and the same unit seeds; their difference is paired.

Each output record is the source record with ``planner`` (``--name``), ``episode_key``,
``grasp``, ``planner_time_s``, ``sim_time_s`` and the score fields replaced (the
episode-record schema, nothing added); ``replan.json`` records the planner, its options and
the source. ``--every N`` keeps every N-th object of the source (sorted ids) per hand, for a
cheaper subset. Work goes one unit at a time, appended as it finishes, so a killed run
resumes (``--resume``). Writes the run folder's report (``benchmarks/report.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.benchmarks.rescoring import unit_runner
from cotograsp_gym.benchmarks.rescoring.unit_runner import SCORE_KEYS, new_key
from cotograsp_gym.records import score_fields


_WORKER: dict[str, Any] = {}


def parse_args(argv: Iterable[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--records", type=Path, required=True, help="a run folder holding the --planner's records")
    parser.add_argument("--planner", default="cotograsp", help="the source planner, also the variant's class")
    parser.add_argument("--options", default="{}", help="JSON object of planner options of the variant")
    parser.add_argument("--name", required=True, help="the planner name of the output records")
    parser.add_argument("--hands", default=None, help="comma list (default: every hand of the source)")
    parser.add_argument("--every", type=int, default=1, help="keep every N-th object per hand (sorted ids)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(list(argv) if argv is not None else None)
    from cotograsp_gym import planners
    from cotograsp_gym.hands import available_hands

    if args.planner not in planners.available():
        parser.error(f"--planner {args.planner!r} is not one of {', '.join(planners.available())}")
    try:
        args.planner_options = json.loads(args.options)
    except json.JSONDecodeError as error:
        parser.error(f"--options is not JSON ({error.msg}): {args.options!r}")
    if not isinstance(args.planner_options, dict):
        parser.error(f"--options must be a JSON object, got {args.options!r}")
    args.hand_ids = None
    if args.hands:
        args.hand_ids = [h.strip() for h in args.hands.split(",") if h.strip()]
        bad = [h for h in args.hand_ids if h not in available_hands()]
        if bad:
            parser.error(f"--hands {', '.join(bad)}: not one of {', '.join(available_hands())}")
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if "|" in args.name or not args.name.strip():
        parser.error(f"--name must be a non-empty name without '|', got {args.name!r}")
    return args



def replan_unit(unit: tuple[str, str, dict, str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Re-plan and score one (hand, object) unit's records in plan order (see the module
    docstring). A failure becomes each record's ``status`` ("planner_error" / "sim_error")."""
    import gymnasium as gym
    import torch

    from cotograsp_gym import planners
    from cotograsp_gym.planners.base import PlanRequest, as_unit_plan

    torch.set_num_threads(1)
    name, planner_name, options, obj, records = unit
    hand_id, protocol = records[0]["hand"], records[0]["protocol"]
    key = (planner_name, hand_id, json.dumps(options, sort_keys=True))
    if _WORKER.get("key") != key:
        _WORKER.update(key=key, planner=planners.make(planner_name, hand=hand_id, **options))
    planner = _WORKER["planner"]
    stage = "planner_error"
    try:
        from cotograsp_gym.sim.protocols import LiftProtocol, get_protocol

        # as the harness: a protocol with a table shows it to the planner
        table = isinstance(get_protocol(protocol), LiftProtocol)
        env = gym.make("CoToGrasp-v1", hand=hand_id, objects=[obj], protocol=protocol, observe_table=table).unwrapped
        requests = []
        for r in records:
            obs, _ = env.reset(seed=int(r["seed"]), options={"object": obj, "topology": r["requested_topology"]})
            requests.append(PlanRequest(obs, int(r["seed"]), 1))
        start = time.perf_counter()
        answers = as_unit_plan(planner.plan_unit(requests)).grasps
        planner_s = (time.perf_counter() - start) / len(records)
        grasps = [answer[0] for answer in answers]
        if len(grasps) != len(records):
            raise RuntimeError(f"planner answered {len(grasps)} of {len(records)} requests")
        stage = "sim_error"
        start = time.perf_counter()
        infos = env.score_grasps(grasps, [r["requested_topology"] for r in records])
        sim_s = (time.perf_counter() - start) / len(grasps)
        env.close()
    except Exception as error:  # recorded, the run goes on
        return [dict({k: v for k, v in r.items() if k not in SCORE_KEYS}, planner=name, episode_key=new_key(r, name),
                     status=stage, is_success=False, error=f"{type(error).__name__}: {error}") for r in records]
    out = []
    for r, grasp, info in zip(records, grasps, infos):
        record = {k: v for k, v in r.items() if k not in SCORE_KEYS}
        record.update(planner=name, episode_key=new_key(r, name), grasp=grasp.to_record(),
                      planner_time_s=planner_s, sim_time_s=sim_s)
        record.update(score_fields(info, r["requested_topology"]))
        out.append(record)
    return out


def plan_order(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One unit's records in the harness's plan order: library order of the topologies, then attempt."""
    from cotograsp_gym.hands import load_hand

    index = load_hand(records[0]["hand"]).library_index
    return sorted(records, key=lambda r: (index[r["requested_topology"]], int(r["attempt"])))


def plan_units(records: list[dict[str, Any]], args: argparse.Namespace, done: set[str]) -> list[tuple]:
    """The source's (hand, object) units still to re-plan, each complete (a unit's grasps
    depend on all of its requests), restricted to ``--hands`` and every ``--every``-th object."""
    units: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        if (r.get("planner") == args.planner and r.get("requested_topology") and r.get("seed") is not None
                and (args.hand_ids is None or r["hand"] in args.hand_ids)):
            units.setdefault((r["hand"], r["object"]), []).append(r)
    kept = []
    for hand in sorted({h for h, _ in units}):
        objects = sorted(o for h, o in units if h == hand)
        kept += [(hand, o) for o in objects[:: args.every]]
    out = []
    for hand, obj in kept:
        group = plan_order(units[(hand, obj)])
        if any(new_key(r, args.name) not in done for r in group):
            out.append((args.name, args.planner, args.planner_options, obj, group))
    return out


def write_variant(out: Path, args: argparse.Namespace) -> None:
    """``<out>/replan.json``: the variant's planner, options and source (a resumed run with
    another variant under the same name is refused: its records would mix two)."""
    path = out / "replan.json"
    entry = {"name": args.name, "planner": args.planner, "options": args.planner_options, "source": str(args.records)}
    if path.is_file():
        known = json.loads(path.read_text())
        if {k: known.get(k) for k in ("name", "planner", "options")} != {k: entry[k] for k in ("name", "planner", "options")}:
            raise SystemExit(f"{out} holds records of {known}; this run is {entry}: use another --out")
    path.write_text(json.dumps(entry, indent=2, sort_keys=True) + "\n")


def main(argv: Iterable[str] | None = None) -> int:
    argv = list(argv) if argv is not None else sys.argv[1:]
    args = parse_args(argv)
    source = run_folder.read_episode_file(args.records)
    if not any(r.get("planner") == args.planner for r in source.records):
        raise SystemExit(f"{args.records} holds no {args.planner!r} records; planners there: "
                         f"{sorted({r.get('planner') for r in source.records})}")
    out, path, done = unit_runner.open_resumable(args.out, args.resume)
    write_variant(out, args)
    units = plan_units(source.records, args, done)
    unit_runner.log_command(out, "benchmarks/rescoring/replan.py", argv)
    print(f"{sum(len(u[4]) for u in units)} requests to re-plan and score in {len(units)} units ({len(done)} on file)")
    unit_runner.work_units(path, units, replan_unit, args.workers, done, "re-planned")
    unit_runner.write_summary(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
