"""Fine-tuned vs plain optimiser on held-out objects and seeds, from the same starting points.

    python -m planners.rl.evaluate --hand shadow --seeds 100 101 --out runs/rl_eval

For every (held-out object, requested topology, seed) one proposal (palm pose + contact
targets) is drawn once; the plain optimiser (action 0) and the trained controller both
optimise it and the inner ``CoToGrasp-v0`` env scores both grasps (shake test, Tversky
classification). Reports per controller: n, SR (shake success), TC (success and classified
as the requested topology, per grasp, pooled; and the paper's mean over topologies), mean
Tversky score; 95 % Wilson intervals; and the paired discordant counts (exact two-sided
sign-test p-value), since both controllers see the same starts. Writes ``records.jsonl``,
``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import zlib
from pathlib import Path

import numpy as np

from planners.rl.train import HELD_OUT

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def sign_test_p(b: int, c: int) -> float:
    """Exact two-sided binomial (McNemar) p-value of b vs c discordant pairs."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def episode_seed(seed: int, object_id: str, hand, topology: str) -> int:
    """The seed of one (seed, object, topology) case: the same proposal wherever it is used
    (this evaluation, :mod:`planners.rl.headroom`)."""
    return int(np.random.SeedSequence([seed, zlib.crc32(object_id.encode()), hand.library_index[topology]]).generate_state(1)[0])


def iter_cases(env, proposals, seeds, objects, topologies):
    """Yield ``(seed, object, topology, obs, proposal)`` for every case, ``env`` reset to it
    and one proposal drawn from the case's :func:`episode_seed`."""
    for seed in seeds:
        for obj in objects:
            for topology in topologies:
                case_seed = episode_seed(seed, obj, env.hand, topology)
                obs, _ = env.reset(seed=case_seed, options={"object": obj, "topology": topology})
                yield seed, obj, topology, obs, proposals.propose(obs, topology, np.random.default_rng(case_seed))


def log_record(log, records: list[dict], keys: dict, info: dict, **extra) -> None:
    """One scored grasp: ``keys`` (object, topology, seed, controller) + the score fields of
    the inner env's ``info`` + ``extra``, appended to ``records`` and written as a JSONL line."""
    record = {**keys, "is_success": bool(info["is_success"]), "topology_match": bool(info["topology_match"]),
              "tversky": float(info["tversky"]), "topology_label": info["topology_label"], **extra}
    records.append(record)
    log.write(json.dumps(record) + "\n")
    log.flush()


def write_summary(out: Path, summary: dict, meta: dict, text: str) -> None:
    """``summary.json`` (meta + summary) and ``summary.md`` (text) in ``out``; prints the text."""
    (out / "summary.json").write_text(json.dumps({"meta": meta, **summary}, indent=2) + "\n")
    (out / "summary.md").write_text(text)
    print(text)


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
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--policy", default=None, help="policy.pt (default: the committed checkpoint)")
    parser.add_argument("--objects", nargs="+", default=list(HELD_OUT))
    parser.add_argument("--topologies", nargs="+", default=None, help="default: the hand's whole library")
    parser.add_argument("--seeds", nargs="+", type=int, default=[100, 101])
    parser.add_argument("--proposals", default="template", choices=("template", "cotograsp"),
                        help="where both controllers start (planners.rl.proposals)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
    from planners.rl.planner import default_policy_path, load_policy, refine
    from planners.rl.proposals import PROPOSAL_SOURCES

    policy_path = Path(args.policy) if args.policy else default_policy_path(args.hand)
    env = CoToGraspEnv(hand=args.hand, objects=args.objects)
    policy, _ = load_policy(policy_path, env.hand)
    optimiser = JointOptimiser(env.hand, OptimiserConfig(clones=1))
    proposals = PROPOSAL_SOURCES[args.proposals](env.hand)
    topologies = args.topologies or list(env.hand.topology_ids)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict] = []
    start = time.time()
    with open(out / "records.jsonl", "w") as log:
        for seed, obj, topology, obs, proposal in iter_cases(env, proposals, args.seeds, args.objects, topologies):
            for controller, pol in (("plain", None), ("rl", policy)):
                grasps, stats = refine(optimiser, obs, [proposal], pol)
                info = env.score_grasps([grasps[0]])[0]
                energy = stats["final_energy"]
                total = sum(optimiser.config.weights[t] * float(energy[t][0]) for t in energy)
                log_record(log, records, {"object": obj, "topology": topology, "seed": seed, "controller": controller}, info,
                           final_energy_total=total, mean_action=[float(v) for v in stats["actions"].mean(axis=(0, 1))])
    summary = summarise(records)
    meta = {"objects": args.objects, "seeds": args.seeds, "n_topologies": len(topologies), "policy": str(policy_path),
            "proposals": args.proposals,
            "wall_time_s": round(time.time() - start, 1)}
    write_summary(out, summary, meta, markdown(summary, meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
