"""Headroom of the final-residual action on CoToGrasp's training-object grasps: constant actions,
their per-grasp oracle, and the "gate" rule (squeeze harder only where the planner's own contact
estimate does not carry the requested label).

    python benchmarks/measurements/bench_final_residual_headroom.py --hand shadow \\
        --starts results/reference/rl_starts --every 4 --out results/reference/rl_headroom/final_residual_shadow.md

On the starts of every ``--every``-th training object (offset 1, so never the first validation
object), every candidate of :func:`candidates` corrects every grasp and the shake test scores it
(``paper``). The replay of a = 0 must agree with the recorded outcomes (it is printed). The oracle
counts a grasp if any candidate holds it (type-compliantly); it bounds what a policy choosing among
these actions per grasp could reach if it could predict the outcome. One torch thread.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def candidates(n_digits: int, n_action: int) -> dict[str, np.ndarray]:
    """Named constant actions: digit closing / opening, squeeze, each palm axis at the bound."""
    out = {"plain": np.zeros(n_action)}
    d0, s0 = 6, 6 + n_digits
    for name, value in (("close +0.05 rad", 0.5), ("close +0.1 rad", 1.0), ("open 0.05 rad", -0.5)):
        a = np.zeros(n_action)
        a[d0:s0] = value
        out[name] = a
    for name, value in (("squeeze +1 step", 1.0), ("squeeze +0.5 step", 0.5), ("squeeze hold planned", -1.0)):
        a = np.zeros(n_action)
        a[s0:] = value
        out[name] = a
    for axis in range(6):
        for sign in (1.0, -1.0):
            a = np.zeros(n_action)
            a[axis] = sign
            kind = "shift" if axis < 3 else "turn"
            out[f"palm {kind} {'xyz'[axis % 3]}{'+' if sign > 0 else '-'}"] = a
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", required=True)
    parser.add_argument("--starts", type=Path, required=True)
    parser.add_argument("--every", type=int, default=4)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    import torch

    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.planners.rl.final_train import Scorer, load_starts

    torch.set_num_threads(1)
    hand = load_hand(args.hand)
    start = time.time()
    starts = load_starts(args.starts, hand)
    objects = starts.objects[1::args.every]
    scorer = Scorer(hand, objects)
    residual = scorer.residual
    named = candidates(residual.n_digits, residual.n_action)
    own_match_index = -2  # GraspFeatures: the planner's own estimate carries the requested label
    success = {k: [] for k in [*named, "gate"]}
    match = {k: [] for k in success}
    squeeze = named["squeeze +1 step"]
    for obj in objects:
        grasps, topologies = starts.grasps[obj], starts.topologies[obj]
        for name, action in named.items():
            s, m, _ = scorer.score(obj, grasps, topologies, np.tile(action, (len(grasps), 1)))
            success[name].append(s)
            match[name].append(m)
        gate = np.stack([np.zeros(residual.n_action) if f[own_match_index] > 0.5 else squeeze for f in starts.features[obj]])
        s, m, _ = scorer.score(obj, grasps, topologies, gate)
        success["gate"].append(s)
        match["gate"].append(m)
    success = {k: np.concatenate(v) for k, v in success.items()}
    match = {k: np.concatenate(v) for k, v in match.items()}
    recorded_s = np.concatenate([starts.plain_success[o] for o in objects])
    recorded_m = np.concatenate([starts.plain_match[o] for o in objects])
    n = len(recorded_s)
    oracle_s = np.max(np.stack([success[k] for k in named]), axis=0)
    oracle_m = np.max(np.stack([match[k] for k in named]), axis=0)
    own = np.concatenate([starts.features[o][:, own_match_index] for o in objects]) > 0.5
    lines = [
        f"# Final-residual headroom, {hand.id}", "",
        " ".join(__doc__.split("\n\n")[2].split()), "",
        f"Command: `python benchmarks/measurements/bench_final_residual_headroom.py {' '.join(sys.argv[1:] if argv is None else argv)}`; "
        f"{n} grasps on {len(objects)} training objects; {time.time() - start:.0f} s on one thread.", "",
        f"Replay of a = 0 agrees with the recorded outcomes on {int((success['plain'] == recorded_s).sum())} / {n} "
        f"successes and {int((match['plain'] == recorded_m).sum())} / {n} type-compliant successes.", "",
        f"The planner's own estimate carries the requested label on {own.mean():.1%} of the grasps; TC per attempt "
        f"{recorded_m[own].mean():.1%} there and {recorded_m[~own].mean():.1%} elsewhere.", "",
        "| action | SR (%) | TC / attempt (%) | successes vs plain | type-compliant vs plain |", "| --- | --- | --- | --- | --- |",
    ]
    for name in [*named, "gate"]:
        label = "gate: squeeze +1 step where the own estimate misses the label, else a = 0" if name == "gate" else name
        lines.append(f"| {label} | {100 * success[name].mean():.1f} | {100 * match[name].mean():.1f} | "
                     f"{int(success[name].sum() - success['plain'].sum()):+d} | {int(match[name].sum() - match['plain'].sum()):+d} |")
    lines += [f"| oracle over the {len(named)} constants | {100 * oracle_s.mean():.1f} | {100 * oracle_m.mean():.1f} | "
              f"{int(oracle_s.sum() - success['plain'].sum()):+d} | {int(oracle_m.sum() - match['plain'].sum()):+d} |", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
