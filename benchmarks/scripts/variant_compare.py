"""Planner variants against their source run on the same requests (``benchmarks/rescoring/replan.py``).

    python benchmarks/scripts/variant_compare.py --base results/reference/full_default/paper_cotograsp:cotograsp \\
        --variant DIR1 --variant DIR2 --out results/reference/cotograsp_variants/subset16

Each ``--variant`` folder holds the records ``replan.py`` made from the base run's requests (one
planner name per folder). The base is restricted to the (hand, object) units every variant
covers, so both answered the same requests: ``statistic(variant) - statistic(base)`` with the
reproduction report's bootstrap interval (:func:`cotograsp_gym.benchmarks.reproduction.claims.compare`,
which resamples each planner's records on its own, so for these paired samples the interval is
if anything wide) for SR and TC per attempt on all requests (filter none), TC as the paper
defines it on the compatible pairs and H_TC; then planning seconds per grasp (the records' ``planner_time_s``:
the unit's wall time over its requests, on whatever machine and load each run had, so only a
rough ratio: use ``benchmarks/measurements/bench_stages.py --unit`` for speed) and, per
template, the share of requests planned compliant (``topology_match_pre``) and held compliant.
Writes ``<out>.md`` and ``<out>.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from cotograsp_gym.benchmarks.reproduction import claims
from cotograsp_gym.benchmarks.reproduction import report as reproduction

STATISTICS = (("SR", "none"), ("TC", "none"), ("TC_paper", "compatible"), ("H_TC", "none"))
PLANNED_FLOOR = 0.10  # the share of its requests every template should be planned compliant in


def _planner_of(folder: Path) -> str:
    replan = folder / "replan.json"
    if not replan.is_file():
        raise SystemExit(f"{folder}: no replan.json (not a benchmarks/rescoring/replan.py folder)")
    return json.loads(replan.read_text())["name"]


def per_template(records: list[dict]) -> dict[tuple[str, str], tuple[float, float, int]]:
    """(hand, topology) -> (planned-compliant share, held-compliant share, requests)."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        if r.get("status") == "ok":
            groups[(r["hand"], r["requested_topology"])].append(r)
    return {k: (float(np.mean([bool(r["topology_match_pre"]) for r in v])),
                float(np.mean([bool(r["is_success"]) and bool(r["topology_match"]) for r in v])), len(v))
            for k, v in groups.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="RUN_DIR:PLANNER of the source run")
    parser.add_argument("--variant", action="append", required=True, type=Path, help="a replan.py output folder (repeat)")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    base_dir, sep, base_name = args.base.rpartition(":")
    if not sep or not base_name:
        parser.error(f"--base {args.base!r}: give RUN_DIR:PLANNER")
    names = [_planner_of(v) for v in args.variant]
    if base_name in names or len(set(names)) != len(names):
        parser.error(f"the variants' names {names} must differ from each other and from the base {base_name!r}")
    frame_of, records_of = {}, {}
    for folder, name in zip(args.variant, names):
        frames, records, _ = reproduction.read_runs([args.base, f"{folder}:{name}"])
        if set(frames) != {"paper"} and "paper" not in frames:
            raise SystemExit(f"{folder}: no paper-protocol records")
        frame = frames["paper"]
        units = {(r["hand"], r["object"]) for r in records if r["planner"] == name}
        keep = [(h, o) in units for h, o in zip(frame["hand"], frame["object"])]
        frame_of[name] = frame[keep].copy()
        records_of[name] = [r for r in records if (r["hand"], r["object"]) in units]
    rows, lines = [], []
    for name in names:
        frame = frame_of[name]
        for hand in sorted(set(frame["hand"])):
            part = frame[frame["hand"] == hand].copy()
            part.attrs["cotograsp_normalised"] = True
            mine = [r for r in records_of[name] if r["hand"] == hand]
            seconds = {p: float(np.mean([r["planner_time_s"] for r in mine if r["planner"] == p])) for p in (name, base_name)}
            for statistic, filter_ in STATISTICS:
                c = claims.compare(part, statistic, name, base_name, filter_=filter_)
                rows.append({"variant": name, "hand": hand, "statistic": statistic, "filter": filter_, "variant_value": c.value_a,
                             "base_value": c.value_b, "difference": c.difference, "low": c.low, "high": c.high, "outcome": c.outcome,
                             "objects": int(part["object"].nunique()), "requests": int((part["planner"] == name).sum()),
                             "variant_s_per_grasp": seconds[name], "base_s_per_grasp": seconds[base_name]})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"# Planner variants against `{base_name}` on its own requests (paper protocol)", "",
             " ".join(__doc__.split("\n\n")[2].split()), "",
             f"Made by `python benchmarks/scripts/variant_compare.py {' '.join(sys.argv[1:] if argv is None else argv)}`.", "",
             "| variant | hand | objects / requests | statistic | filter | variant | base | difference [95 % CI] | outcome | s per grasp (variant / base) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        percent = r["statistic"] in claims.PERCENT
        scale, digits = (100.0, 2) if percent else (1.0, 4)
        lines.append(f"| {r['variant']} | {r['hand']} | {r['objects']} / {r['requests']} | {r['statistic']} | {r['filter']} | "
                     f"{scale * r['variant_value']:.{digits}f} | {scale * r['base_value']:.{digits}f} | "
                     f"{scale * r['difference']:+.{digits}f} [{scale * r['low']:+.{digits}f}, {scale * r['high']:+.{digits}f}] | "
                     f"{r['outcome']} | {r['variant_s_per_grasp']:.2f} / {r['base_s_per_grasp']:.2f} |")
    lines += ["", f"Planned compliant / held compliant per template (% of requests; planned below "
              f"{100 * PLANNED_FLOOR:.0f} % in bold):", ""]
    for name in names:
        table = per_template(records_of[name])
        for hand in sorted({h for h, _ in table}):
            topologies = sorted({t for h, t in table if h == hand}, key=lambda t: int(t[1:]))
            lines += [f"**{name} vs {base_name}, {hand}**", "", "| | " + " | ".join(topologies) + " |",
                      "| --- |" + " --- |" * len(topologies)]
            for planner in (base_name, name):
                cells = []
                for t in topologies:
                    planned, held, _ = per_template([r for r in records_of[name] if r["planner"] == planner]).get((hand, t), (0.0, 0.0, 0))
                    text = f"{100 * planned:.0f} / {100 * held:.0f}"
                    cells.append(f"**{text}**" if planned < PLANNED_FLOOR else text)
                lines.append(f"| {planner} | " + " | ".join(cells) + " |")
            lines.append("")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
