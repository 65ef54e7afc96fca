"""How deep the campaign's planned grasps reach into the lift protocol's table (not a test).

    python benchmarks/measurements/bench_lift_table_depth.py [--runs cotograsp,baselines,goag,dfc]
        [--out results/reference/full_default/lift_table_depth.md]

For each planned grasp of the ``full_default/paper_<run>/`` folders that ``lift_<run>/``
re-scored, the hand's deepest penetration of the table at the planned grasp, as the lift
test's ``table_penetration`` rule reads it (MuJoCo's hand-table contacts with the hand at the
planned grasp; no simulation). Writes, per planner and hand, the share of grasps deeper than
each of 1, 2, 5, 10 and 20 mm: how many grasps the rule's 5 mm limit
(``LiftProtocol.max_table_penetration_m``) loses against a stricter or looser one.
"""

from __future__ import annotations

import argparse
import collections
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]
HERE = REPO_ROOT / "results" / "reference" / "full_default"
LIMITS_M = (0.001, 0.002, 0.005, 0.01, 0.02)  # the rule's 5 mm, and stricter and looser limits


def table_depths(records: list[dict]) -> dict[tuple[str, str], list[float]]:
    """Per (planner, hand), the planned grasps' depths in the table (m)."""
    import mujoco

    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.hands.spec import load_hand
    from cotograsp_gym.objects.sets import resolve_objects
    from cotograsp_gym.sim.contacts import hand_table_penetration_m
    from cotograsp_gym.sim.lift import LiftTest

    tests: dict[tuple[str, str], LiftTest] = {}
    depths: dict[tuple[str, str], list[float]] = collections.defaultdict(list)
    for record in records:
        key = (record["hand"], record["object"])
        if key not in tests:
            tests[key] = LiftTest(load_hand(record["hand"]), resolve_objects([record["object"]])[0], "lift")
        test = tests[key]
        grasp = Grasp.from_record(record["grasp"])
        joints = np.clip(grasp.joint_angles_rad, test.hand.joint_lower_rad, test.hand.joint_upper_rad)
        test.set_grasp_state(test.data, grasp, joints)
        mujoco.mj_forward(test.model, test.data)
        depths[(record["planner"], record["hand"])].append(hand_table_penetration_m(test.scene, test.data))
    return depths


def main(argv=None) -> int:
    from cotograsp_gym.benchmarks.harness import run_folder

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", default="cotograsp,baselines,goag,dfc")
    parser.add_argument("--out", type=Path, default=HERE / "lift_table_depth.md")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = []
    for run in args.runs.split(","):
        kept = {r["episode_key"] for r in run_folder.read_records(HERE / f"lift_{run}" / "lift__own")}
        records = [r for r in run_folder.read_records(HERE / f"paper_{run}") if r["episode_key"] in kept]
        for (planner, hand), values in sorted(table_depths(records).items()):
            depth = np.array(values)
            shares = " | ".join(f"{100 * float(np.mean(depth > limit)):.1f}" for limit in LIMITS_M)
            rows.append(f"| {planner} | {hand} | {len(depth)} | {1000 * float(np.median(depth)):.1f} | {shares} |")
    seconds = time.perf_counter() - start
    lines = [
        "# How deep planned grasps reach into the lift protocol's table",
        "",
        f"Written by `python benchmarks/measurements/bench_lift_table_depth.py --runs {args.runs}` "
        f"({seconds:.0f} s on the project's 2-core CPU machine). The grasps that `lift_<run>/` re-scored, "
        "planned in free space; depth = the hand's deepest penetration of the table at the planned grasp "
        "(MuJoCo's contacts, no simulation). The lift protocol fails a grasp deeper than 5 mm.",
        "",
        "| planner | hand | grasps | median depth (mm) | "
        + " | ".join(f"> {1000 * limit:g} mm (%)" for limit in LIMITS_M) + " |",
        "| " + " | ".join(["---"] * (4 + len(LIMITS_M))) + " |",
        *rows,
    ]
    args.out.write_text("\n".join(lines) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
