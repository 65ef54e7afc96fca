"""``cotograsp-rl`` against ``cotograsp`` on the whole default set, one row per policy seed and hand.

    python benchmarks/scripts/rl_seeds.py --seed-run 0=results/reference/full_default/paper_cotograsp-rl \\
        --seed-run 1=DIR1 --seed-run 2=DIR2 --out results/reference/full_default/rl_seeds

Each seed's run folder holds the ``cotograsp-rl`` records that ``benchmarks/rescoring/final_residual.py``
made from ``paper_cotograsp`` with that seed's policy (the shipped seed 0 is the committed
``paper_cotograsp-rl``; the other seeds' records are re-made by the command in their
``command.txt`` and only their summaries are committed: the records are a deterministic function
of the committed CoToGrasp records and the committed policy). Every difference is
``statistic(cotograsp-rl) - statistic(cotograsp)`` with the reproduction report's bootstrap
interval (:func:`cotograsp_gym.benchmarks.reproduction.claims.compare`): SR and TC per attempt
on all requests (filter none, the issue's acceptance), TC as the paper defines it on the
compatible pairs, and H_TC. Writes ``<out>.md``, ``<out>.csv`` and ``<out>_curves.png`` (every shipped
seed's learning curve, from its ``curve.csv``).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from cotograsp_gym.benchmarks.reproduction import claims
from cotograsp_gym.benchmarks.reproduction import report as reproduction

REPO_ROOT = Path(__file__).resolve().parents[2]
BASE_RUN = REPO_ROOT / "results" / "reference" / "full_default" / "paper_cotograsp"
STATISTICS = (("SR", "none"), ("TC", "none"), ("TC_paper", "compatible"), ("H_TC", "none"))
CHECKPOINTS = REPO_ROOT / "planners" / "rl" / "checkpoints" / "final_residual"


def plot_curves(out: Path) -> Path:
    """``<out>_curves.png``: every shipped seed's validation SR and TC per attempt against steps,
    per hand, beside CoToGrasp's own grasps on the same validation objects (each seed's
    ``curve.csv``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    hands = sorted(p.name for p in CHECKPOINTS.iterdir() if p.is_dir())
    fig, axes = plt.subplots(len(hands), 2, figsize=(9, 3.2 * len(hands)), squeeze=False)
    for row, hand in enumerate(hands):
        for folder in sorted((CHECKPOINTS / hand).glob("seed*")):
            curve = pd.read_csv(folder / "curve.csv")
            for col, key in enumerate(("SR", "TC")):
                axes[row, col].plot(curve["steps"], 100 * curve[f"val_{key}"], "o-", ms=3, label=f"{folder.name}, validation")
                axes[row, col].plot(curve["steps"], 100 * curve[f"train_{key}"], ":", alpha=0.6, label=f"{folder.name}, training episodes")
        for col, key in enumerate(("SR", "TC")):
            axes[row, col].axhline(100 * curve[f"val_plain_{key}"].iloc[0], color="k", ls="--", label="cotograsp, validation")
            axes[row, col].set_title(f"{hand}: {key} per attempt (%)", fontsize=9)
            axes[row, col].set_xlabel("environment steps (one grasp each)")
            axes[row, col].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    path = out.parent / f"{out.name}_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed-run", action="append", required=True, metavar="SEED=DIR")
    parser.add_argument("--base", type=Path, default=BASE_RUN, help="the cotograsp run the policies corrected")
    parser.add_argument("--out", type=Path, required=True, help="output path without suffix")
    args = parser.parse_args(argv)
    seeds = []
    for item in args.seed_run:
        seed, sep, folder = item.partition("=")
        if not sep or not seed.isdigit() or not Path(folder).is_dir():
            parser.error(f"--seed-run {item!r}: give SEED=DIR with an integer seed and an existing run folder")
        seeds.append((int(seed), Path(folder)))
    rows = []
    for seed, folder in sorted(seeds):
        frame = reproduction.read_runs([str(args.base) + ":cotograsp", str(folder) + ":cotograsp-rl"])[0]["paper"]
        for hand in sorted(set(frame["hand"])):
            part = frame[frame["hand"] == hand].copy()
            part.attrs["cotograsp_normalised"] = True
            for statistic, filter_ in STATISTICS:
                c = claims.compare(part, statistic, "cotograsp-rl", "cotograsp", filter_=filter_)
                rows.append({"seed": seed, "hand": hand, "statistic": statistic, "filter": filter_, "cotograsp_rl": c.value_a,
                             "cotograsp": c.value_b, "difference": c.difference, "low": c.low, "high": c.high, "outcome": c.outcome})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["# cotograsp-rl against cotograsp, per policy seed (whole default set, paper protocol, 2 attempts)", "",
             " ".join(__doc__.split("\n\n")[2].split()), "",
             f"Made by `python benchmarks/scripts/rl_seeds.py {' '.join(sys.argv[1:] if argv is None else argv)}`.", "",
             "| seed | hand | statistic | filter | cotograsp-rl | cotograsp | difference [95 % CI] | outcome |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        percent = r["statistic"] in claims.PERCENT
        scale, digits = (100.0, 2) if percent else (1.0, 4)
        lines.append(f"| {r['seed']} | {r['hand']} | {r['statistic']} | {r['filter']} | {scale * r['cotograsp_rl']:.{digits}f} | "
                     f"{scale * r['cotograsp']:.{digits}f} | {scale * r['difference']:+.{digits}f} "
                     f"[{scale * r['low']:+.{digits}f}, {scale * r['high']:+.{digits}f}] | {r['outcome']} |")
    lines += ["", "Mean over seeds:", "", "| hand | statistic | cotograsp-rl (mean, min-max) | cotograsp | difference (mean) |",
              "| --- | --- | --- | --- | --- |"]
    for hand in sorted({r["hand"] for r in rows}):
        for statistic, _ in STATISTICS:
            group = [r for r in rows if r["hand"] == hand and r["statistic"] == statistic]
            percent = statistic in claims.PERCENT
            scale, digits = (100.0, 2) if percent else (1.0, 4)
            values = np.array([r["cotograsp_rl"] for r in group]) * scale
            lines.append(f"| {hand} | {statistic} | {values.mean():.{digits}f} ({values.min():.{digits}f}-{values.max():.{digits}f}) | "
                         f"{scale * group[0]['cotograsp']:.{digits}f} | {scale * np.mean([r['difference'] for r in group]):+.{digits}f} |")
    lines += ["", "SR and TC in %, H_TC a fraction; [95 % CI] the reproduction report's topology-stratified bootstrap.", ""]
    lines += [f"![learning curves]({plot_curves(args.out).name})", ""]
    args.out.with_suffix(".md").write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
