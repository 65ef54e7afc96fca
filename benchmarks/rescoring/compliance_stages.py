"""Where a contact-map planner loses the requested topology, stage by stage.

For every (object, topology, attempt) the planner (``cotograsp`` or one of its variants,
with planner options as JSON) plans through ``plan_unit`` as in the harness, and the env
scores the grasps; the unit's ``grasp_info`` says, per grasp, which zones the chosen label
map predicted and whether that candidate passed the checks. Each grasp then has four
labels along the pipeline:

1. **checks**: the candidate passed the enabled checks (else it is a fallback: the closest
   to passing after every round);
2. **map**: the classification of the predicted zone set (the label map the optimiser is
   asked to reach);
3. **pre**: the classification of the zones touching the object at the planned grasp
   (before physics);
4. **post**: success, and the classification of the zones held after the shake.

The requested label is lost at the first stage whose label differs from it: ``map`` (the
network / pose did not predict it), ``optimiser`` (predicted but not reached), ``physics``
(reached but dropped or relabelled), or kept. Per topology the summary gives each share, and
the mean extra / missing zones before physics (the Tversky index weighs an extra zone 2,
a missing one 0.5).

    python benchmarks/rescoring/compliance_stages.py --hand shadow --objects default --attempts 1 \\
        --planner cotograsp --options '{"supply_squeeze": "template-chain"}' --out DIR

Writes ``DIR/stages.jsonl`` (one line per grasp, appended per unit, so an interrupted run
resumes with ``--resume`` and loses nothing) and ``DIR/stages.md`` (+ ``stages.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from cotograsp_gym.benchmarks.harness.episodes import episode_seed

LOST_AT = ("map", "optimiser", "physics", "kept")


def stage_of_loss(requested: str, map_label: str, pre_label: str, success: bool, post_label: str) -> str:
    """The first stage whose label is not ``requested`` (see the module docstring)."""
    if map_label != requested:
        return "map"
    if pre_label != requested:
        return "optimiser"
    if not success or post_label != requested:
        return "physics"
    return "kept"


def run_unit(planner, env, hand, object_id: str, attempts: int, run_seed: int, label: str) -> list[dict]:
    """Plan and score every topology x attempt of one object; one row per grasp."""
    from cotograsp_gym.topology import classify
    from cotograsp_gym.planners.base import PlanRequest

    requests, keys = [], []
    for topology in hand.topology_ids:
        for attempt in range(attempts):
            key = f"{label}|{hand.id}|{object_id}|{topology}|{attempt}"
            seed = episode_seed(run_seed, key)
            obs, _ = env.reset(seed=seed, options={"object": object_id, "topology": topology})
            requests.append(PlanRequest(obs, seed, 1))
            keys.append((key, topology, attempt))
    started = time.perf_counter()
    unit = planner.plan_unit(requests)
    planner_s = (time.perf_counter() - started) / max(1, len(requests))
    candidates = unit.grasp_info
    grasps = [a[0] for a in unit.grasps]
    infos = env.unwrapped.score_grasps(grasps, [k[1] for k in keys])
    rows = []
    for (key, topology, attempt), info, cand, grasp in zip(keys, infos, candidates, grasps):
        template = set(hand.template_zones(topology))
        predicted = cand[0]["predicted_zones"]
        map_label = classify(predicted, hand.library).label
        pre_zones = set(info["achieved_zones_pre"])
        success = bool(info["is_success"])
        rows.append({
            "key": key, "variant": label, "hand": hand.id, "object": object_id, "topology": topology, "attempt": attempt,
            "passed_checks": cand[0]["passed_checks"], "predicted_zones": predicted, "map_label": map_label,
            "pre_label": info["topology_label_pre"], "achieved_zones_pre": sorted(pre_zones),
            "extra_pre": len(pre_zones - template), "missing_pre": len(template - pre_zones),
            "is_success": success, "post_label": info["topology_label"], "achieved_zones": info["achieved_zones"],
            "lost_at": stage_of_loss(topology, map_label, info["topology_label_pre"], success, info["topology_label"]),
            "squeeze_source": info["squeeze_source"], "planner_time_s": planner_s, "grasp": grasp.to_record(),
        })
    return rows


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``stages.jsonl`` (an error names the file and line of a corrupt one)."""
    rows = []
    if not path.exists():
        return rows
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as error:
            raise SystemExit(f"{path}:{number}: not a JSON line ({error.msg}); delete the line or the file") from None
    return rows


def summarise(rows: list[dict], library_order: dict[str, list[str]]) -> tuple[str, list[dict]]:
    """Markdown and CSV rows: per variant x hand x topology (and per group, and all) the
    share passing the checks, each label's match rate and where the label was lost."""
    from cotograsp_gym.taxonomy import get_topology

    groups = defaultdict(list)
    for row in rows:
        groups[(row["variant"], row["hand"], row["topology"])].append(row)
        groups[(row["variant"], row["hand"], get_topology(row["topology"]).group)].append(row)
        groups[(row["variant"], row["hand"], "all")].append(row)
    table = []
    for (variant, hand, scope), members in groups.items():
        n = len(members)
        entry = {
            "variant": variant, "hand": hand, "scope": scope, "grasps": n,
            "passed_checks": np.mean([r["passed_checks"] for r in members]),
            "map_match": np.mean([r["map_label"] == r["topology"] for r in members]),
            "pre_match": np.mean([r["pre_label"] == r["topology"] for r in members]),
            "success": np.mean([r["is_success"] for r in members]),
            "post_match": np.mean([r["is_success"] and r["post_label"] == r["topology"] for r in members]),
            "extra_pre": np.mean([r["extra_pre"] for r in members]),
            "missing_pre": np.mean([r["missing_pre"] for r in members]),
        }
        for stage in LOST_AT:
            entry[f"lost_at_{stage}"] = np.mean([r["lost_at"] == stage for r in members])
        table.append(entry)
    scope_rank = {"all": 0, "Precision": 1, "Power": 2, "Object-Specific": 3}

    def order(e):
        topologies = library_order.get(e["hand"], [])
        rank = scope_rank.get(e["scope"], 4 + (topologies.index(e["scope"]) if e["scope"] in topologies else 99))
        return (e["hand"], e["variant"], rank)

    table.sort(key=order)
    pct = lambda v: f"{100 * v:.1f}"
    lines = [
        "# Where the requested topology is lost (benchmarks/rescoring/compliance_stages.py)",
        "",
        (
            "Shares in % of the grasps of each row. checks = passed the enabled checks (else a fallback); "
            "map / pre / post = the predicted label map's, the planned grasp's (before physics) and the held "
            "grasp's label equal the request (post: and the grasp held); lost at = the first stage whose label "
            "differs; extra / missing = zones before physics beyond / short of the template (mean)."
        ),
        "",
        "| variant | hand | scope | grasps | checks | map | pre | SR | post (TC) | lost: map | lost: optimiser | lost: physics | kept | extra pre | missing pre |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for e in table:
        lines.append(
            f"| {e['variant']} | {e['hand']} | {e['scope']} | {e['grasps']} | {pct(e['passed_checks'])} | {pct(e['map_match'])} | "
            f"{pct(e['pre_match'])} | {pct(e['success'])} | {pct(e['post_match'])} | {pct(e['lost_at_map'])} | "
            f"{pct(e['lost_at_optimiser'])} | {pct(e['lost_at_physics'])} | {pct(e['lost_at_kept'])} | "
            f"{e['extra_pre']:.2f} | {e['missing_pre']:.2f} |"
        )
    return "\n".join(lines) + "\n", table


def write_summary(out: Path) -> str:
    """Rebuild ``stages.md`` / ``stages.csv`` from ``stages.jsonl``; returns the markdown."""
    from cotograsp_gym.hands import load_hand

    rows = read_rows(out / "stages.jsonl")
    order = {h: list(load_hand(h).topology_ids) for h in sorted({r["hand"] for r in rows})}
    markdown, table = summarise(rows, order)
    (out / "stages.md").write_text(markdown)
    if table:
        with open(out / "stages.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(table[0]))
            writer.writeheader()
            for entry in table:
                writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in entry.items()})
    return markdown


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default="default", help="object set name or comma list of object ids")
    parser.add_argument("--attempts", type=int, default=1)
    parser.add_argument("--planner", default="cotograsp")
    parser.add_argument("--options", default="{}", help="planner keyword options as JSON")
    parser.add_argument("--variant", default=None, help="row label (default: planner + options)")
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--resume", action="store_true", help="append to --out, skipping its finished units")
    parser.add_argument("--summarise", action="store_true", help="only rebuild stages.md from stages.jsonl")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    if args.summarise:
        print(write_summary(out))
        return 0
    import torch

    from cotograsp_gym import planners
    from cotograsp_gym.benchmarks.harness.object_specs import object_ids as _object_ids
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.hands import load_hand

    torch.set_num_threads(args.threads)
    try:
        options = json.loads(args.options)
    except json.JSONDecodeError as error:
        raise SystemExit(f"--options is not JSON: {args.options!r} ({error.msg})") from None
    if not isinstance(options, dict):
        raise SystemExit(f"--options must be a JSON object of planner keyword options, got {args.options!r}")
    label = args.variant or (args.planner + ("" if not options else " " + json.dumps(options, sort_keys=True)))
    hand = load_hand(args.hand)
    planner = planners.make(args.planner, hand=args.hand, **options)
    from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner

    if not isinstance(planner, CoToGraspPlanner):
        raise SystemExit(f"planner {args.planner!r} does not report its candidates (grasp_info); use cotograsp or an ablation")
    object_ids, _ = _object_ids(args.objects)
    path = out / "stages.jsonl"
    if path.exists() and not args.resume:
        raise SystemExit(f"{path} exists: pass --resume to continue it, or another --out")
    done = {(r["variant"], r["hand"], r["object"]) for r in read_rows(path)}
    started = time.time()
    for number, object_id in enumerate(object_ids, 1):
        if (label, hand.id, object_id) in done:
            continue
        env = CoToGraspEnv(hand=args.hand, objects=[object_id], protocol=args.protocol)
        rows = run_unit(planner, env, hand, object_id, args.attempts, args.seed, label)
        with open(path, "a") as handle:
            handle.writelines(json.dumps(r, sort_keys=True) + "\n" for r in rows)
        print(f"[{number}/{len(object_ids)}] {object_id}: {sum(r['lost_at'] == 'kept' for r in rows)}/{len(rows)} kept "
              f"({time.time() - started:.0f} s)", flush=True)
    print(write_summary(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
