"""What our addition to the paper's pipeline changes, on the campaign's paper-protocol runs.

    python benchmarks/scripts/full_default_additions.py   # writes results/reference/full_default/additions.md

The additions: verification of the optimised grasp (``cotograsp``, the best of 3 candidates
per grasp) against the paper's pipeline (``cotograsp-no-verify``), and the final-residual RL
policy (``cotograsp-rl``: cotograsp's grasps corrected once by the shipped PPO policy,
``planners/rl/final_planner.py``) against ``cotograsp``.

Each row is ``statistic(with) - statistic(without)`` with the claims' bootstrap interval and
outcome (:func:`cotograsp_gym.benchmarks.reproduction.claims.compare`: "supported" = the addition raises it), on the
report's filters: none for SR and H_TC (the paper's Table 2), compatible for SR Avg. Topo.
and TC (Table 3), the compatible pairs decided as in the report.
"""

from __future__ import annotations

import sys
from pathlib import Path

from cotograsp_gym.benchmarks.reproduction import claims, report as reproduction

REPO_ROOT = Path(__file__).resolve().parents[2]
HERE = REPO_ROOT / "results" / "reference" / "full_default"  # the campaign's run folders
ADDITIONS = (  # (with, without, what the addition is)
    ("cotograsp", "cotograsp-no-verify", "verification of 3 candidates"),
    ("cotograsp-rl", "cotograsp", "the final-residual RL policy"),
)
STATISTICS = (("SR", "none"), ("SR_avg_topo", "compatible"), ("TC_paper", "compatible"), ("TC", "compatible"), ("H_TC", "none"))


def main() -> int:
    runs = sorted(HERE.glob("paper_*"))
    frame = reproduction.read_runs(runs)[0]["paper"]
    lines = [
        "# What our addition to the paper's pipeline changes (paper protocol)",
        "",
        " ".join(__doc__.split("\n\n")[2:4]).replace("\n", " ").replace("``", "`"),
        "",
        f"Runs: {', '.join(r.name for r in runs)}. Made by `python {Path(__file__).resolve().relative_to(REPO_ROOT)}`.",
        "",
        "| addition | hand | statistic | filter | with | without | difference [95 % CI] | outcome |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for with_, without, what in ADDITIONS:
        for hand in sorted(set(frame["hand"])):
            part = frame[frame["hand"] == hand].copy()
            if not {with_, without} <= set(part["planner"]):
                continue
            part.attrs["cotograsp_normalised"] = True
            for statistic, filter_ in STATISTICS:
                c = claims.compare(part, statistic, with_, without, filter_=filter_)
                percent = statistic in claims.PERCENT
                scale, digits = (100.0, 2) if percent else (1.0, 4)
                lines.append(
                    f"| {what} (`{with_}` vs `{without}`) | {hand} | {statistic} | {filter_} | "
                    f"{scale * c.value_a:.{digits}f} | {scale * c.value_b:.{digits}f} | "
                    f"{scale * c.difference:+.{digits}f} [{scale * c.low:+.{digits}f}, {scale * c.high:+.{digits}f}] | {c.outcome} |"
                )
    lines += ["", "SR, SR Avg. Topo. and TC in %, H_TC a fraction.", ""]
    out = HERE / "additions.md"
    out.write_text("\n".join(lines), encoding="utf-8")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
