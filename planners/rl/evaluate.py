"""Fine-tuned vs plain optimiser on held-out objects and seeds, from the same starting points.

    python -m cotograsp_gym.planners.rl.evaluate --hand shadow --seeds 100 101 --out runs/rl_eval

For every (held-out object, requested topology, seed) one proposal (palm pose + contact
targets) is drawn once; the plain optimiser (action 0) and the trained controller both
optimise it and the inner ``CoToGrasp-v1`` env scores both grasps (shake test, Tversky
classification). Reports per controller: n, SR (shake success), TC (success and classified
as the requested topology, per grasp, pooled; and the paper's mean over topologies), mean
Tversky score; 95 % Wilson intervals; and the paired discordant counts (exact two-sided
sign-test p-value), since both controllers see the same starts. Writes ``records.jsonl``,
``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from cotograsp_gym.planners.rl.cases import add_case_arguments, open_run, run_cases, wilson, write_summary
from cotograsp_gym.planners.rl.train import HELD_OUT


def sign_test_p(b: int, c: int) -> float:
    """Exact two-sided binomial (McNemar) p-value of b vs c discordant pairs."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def summarise(records: list[dict]) -> dict:
    out: dict = {}
    for controller in ("plain", "rl"):
        rows = [r for r in records if r["controller"] == controller]
        n = len(rows)
        k_sr = sum(r["is_success"] for r in rows)
        k_tc = sum(r["topology_match"] for r in rows)
        per_topology: dict[str, list[bool]] = {}
        for r in rows:
            per_topology.setdefault(r["topology"], []).append(r["topology_match"])
        out[controller] = {
            "n": n, "SR": k_sr / n if n else float("nan"), "SR_ci95": wilson(k_sr, n),
            "TC": k_tc / n if n else float("nan"), "TC_ci95": wilson(k_tc, n),
            "TC_paper": float(np.mean([np.mean(v) for v in per_topology.values()])) if per_topology else float("nan"),
            "tversky_mean": float(np.mean([r["tversky"] for r in rows])) if n else float("nan"),
            "final_energy_mean": float(np.mean([r["final_energy_total"] for r in rows])) if n else float("nan"),
        }
    pairs: dict = {}
    by_key = {(r["object"], r["topology"], r["seed"], r["controller"]): r for r in records}
    for metric in ("is_success", "topology_match"):
        b = c = 0
        for (o, t, s, ctrl), r in by_key.items():
            if ctrl != "plain" or (o, t, s, "rl") not in by_key:
                continue
            plain, rl = r[metric], by_key[(o, t, s, "rl")][metric]
            b += int(rl and not plain)
            c += int(plain and not rl)
        pairs[metric] = {"rl_only": b, "plain_only": c, "p_sign_test": sign_test_p(b, c)}
    out["paired"] = pairs
    return out


def markdown(summary: dict, meta: dict) -> str:
    fmt = lambda v, ci: f"{v:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"
    which = "Held-out objects" if set(meta["objects"]) <= set(HELD_OUT) else "Objects (not all held out)"
    lines = [(f"{which} {', '.join(meta['objects'])}; seeds {meta['seeds']}; topologies: {meta['n_topologies']}; "
             f"policy `{meta['policy']}`."), "",
             "| optimiser | n grasps | SR [95 % Wilson] | TC per grasp [95 % Wilson] | TC (paper, mean over topologies) | mean Tversky | mean final energy |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, key in (("plain", "plain"), ("fine-tuned (RL)", "rl")):
        s = summary[key]
        lines.append(f"| {name} | {s['n']} | {fmt(s['SR'], s['SR_ci95'])} | {fmt(s['TC'], s['TC_ci95'])} | {s['TC_paper']:.3f} | "
                     f"{s['tversky_mean']:.3f} | {s['final_energy_mean']:.4f} |")
    p = summary["paired"]
    lines += ["", ("Paired (same start): success RL-only / plain-only = "
              f"{p['is_success']['rl_only']} / {p['is_success']['plain_only']} (sign test p = {p['is_success']['p_sign_test']:.3f}); "
              f"match RL-only / plain-only = {p['topology_match']['rl_only']} / {p['topology_match']['plain_only']} "
              f"(p = {p['topology_match']['p_sign_test']:.3f}).")]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_case_arguments(parser, seeds=[100, 101], proposals="template")
    parser.add_argument("--policy", default=None, help="policy.pt (default: the committed checkpoint)")
    args = parser.parse_args(argv)
    run = open_run(args, parser)
    from cotograsp_gym.planners.rl.planner import default_policy_path, load_policy, refine

    policy_path = Path(args.policy) if args.policy else default_policy_path(args.hand)
    policy, _ = load_policy(policy_path, run.hand)
    weights = run.optimiser.config.weights

    def grasps_of_case(seed, obj, topology, obs, proposal):
        out = {}
        for controller, pol in (("plain", None), ("rl", policy)):
            grasps, stats = refine(run.optimiser, obs, [proposal], pol)
            energy = stats["final_energy"]
            out[controller] = (grasps[0], {"final_energy_total": sum(weights[t] * float(energy[t][0]) for t in energy),
                                           "mean_action": [float(v) for v in stats["actions"].mean(axis=(0, 1))]})
        return out

    records, seconds = run_cases(run, args, grasps_of_case)
    summary = summarise(records)
    meta = {"objects": args.objects, "seeds": args.seeds, "n_topologies": len(run.topologies), "policy": str(policy_path),
            "proposals": args.proposals, "wall_time_s": round(seconds, 1)}
    write_summary(args.out, summary, meta, markdown(summary, meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
