"""The campaign's grasps under the tabletop lift, beside the same grasps under ``paper``.

    python benchmarks/scripts/lift_summary.py   # writes results/reference/full_default/lift_summary.md

Reads the ``lift_<run>/lift__own`` re-scorings (the paper-protocol grasps of each planner,
planned without a table, scored again under ``lift``: ``rescore.py --protocols lift``) and the
harness runs under ``lift`` (``lift_*/manifest.json``: planners shown the table, e.g.
``dexonomy-style`` and ``cotograsp`` on the whole set; each beside the
re-scored grasps of the same units), and writes, per planner and hand: the grasps, SR under ``paper`` (the same grasps) and under
``lift``, TC per attempt under ``lift``, and what the lift's failures were, the share lost to
the table (``table_penetration`` + ``table_collision``) first.
"""

from __future__ import annotations

import collections
from pathlib import Path

from cotograsp_gym.benchmarks.harness import run_folder

REPO_ROOT = Path(__file__).resolve().parents[2]
HERE = REPO_ROOT / "results" / "reference" / "full_default"  # the campaign's run folders
TABLE_REASONS = ("table_penetration", "table_collision")
REASONS = ("table_penetration", "table_collision", "penetration", "slip", "not_lifted", "unstable_simulation")


def _rows(records: list[dict], paper_by_key: dict[str, dict] | None, source: str) -> list[str]:
    groups: dict[tuple[str, str], list[dict]] = collections.defaultdict(list)
    for record in records:
        groups[(record["planner"], record["hand"])].append(record)
    rows = []
    for (planner, hand), group in sorted(groups.items()):
        n = len(group)
        reasons = collections.Counter(r["failure_reason"] for r in group if not r["is_success"])
        success = sum(bool(r["is_success"]) for r in group)
        compliant = sum(bool(r.get("topology_match")) for r in group)
        paper = "" if paper_by_key is None else f"{100 * sum(bool(paper_by_key[r['episode_key']]['is_success']) for r in group) / n:.1f}"
        table = sum(reasons[k] for k in TABLE_REASONS)
        cells = " | ".join(f"{100 * reasons[k] / n:.1f}" for k in REASONS)
        tc = f"{100 * compliant / n:.2f}" if group[0].get("requested_topology") else ""
        rows.append(f"| {planner} | {hand} | {source} | {n} | {paper} | {100 * success / n:.1f} | {tc} | "
                    f"{100 * table / n:.1f} | {cells} |")
    return rows


def main() -> int:
    header = ("| planner | hand | grasps from | grasps | SR paper (%) | SR lift (%) | TC / attempt lift (%) | "
              "lost to the table (%) | " + " | ".join(f"{k} (%)" for k in REASONS) + " |")
    lines = [
        "# The campaign's grasps under the tabletop lift",
        "",
        "Written by `python benchmarks/scripts/lift_summary.py`. The protocol: docs/environment.md#lift. "
        "\"re-scored\": every grasp of the paper-protocol run (2 attempts per object and topology, or "
        "42 unconditioned grasps per object), planned in free space, scored again under `lift` "
        "(`rescore.py --protocols lift --squeeze-rules own`; each folder's `command.txt`). "
        "\"planned with the table\": a harness run under `--protocol lift`, which shows the planner the table "
        "(each folder's `manifest.json`), beside the re-scored grasps of the same units (planner, hand, "
        "object, topology, attempt). SR paper: the same grasps under `paper`. "
        "Failure shares are of all grasps.",
        "",
        header,
        "| " + " | ".join(["---"] * (8 + len(REASONS))) + " |",
    ]
    rescored: list[dict] = []
    for folder in sorted(HERE.glob("lift_*/lift__own")):
        source = HERE / f"paper_{folder.parent.name.removeprefix('lift_')}"
        paper = {r["episode_key"]: r for r in run_folder.read_records(source)}
        records = run_folder.read_records(folder)
        rescored += records
        lines += _rows(records, paper, "re-scored")
    for planned in sorted(p.parent for p in HERE.glob("lift_*/manifest.json")):  # harness runs under lift
        records = run_folder.read_records(planned)
        lines += _rows(records, None, f"planned with the table (`{planned.name}`)")
        units = {(r["planner"], r["hand"], r["object"], r["requested_topology"], r["attempt"]) for r in records}
        same = [r for r in rescored if (r["planner"], r["hand"], r["object"], r["requested_topology"], r["attempt"]) in units]
        lines += _rows(same, None, f"re-scored, the units of `{planned.name}`")
    out = HERE / "lift_summary.md"
    out.write_text("\n".join(lines) + "\n")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
