"""How much could *any* controller of the optimiser step gain? Constant actions, their per-grasp
oracle, and a jitter control, on the same starts as :mod:`planners.rl.evaluate`.

    python -m planners.rl.headroom --hand allegro --proposals cotograsp --seeds 100 --out runs/rl_headroom

For every (held-out object, requested topology, seed) one proposal is drawn (the same episode
seeds as the evaluation). Then:

- every constant action of :data:`CONSTANT_ACTIONS` (the plain optimiser, each term weight
  or the step size up or down, the press dimension) optimises it and the shake test scores it;
- **oracle**: a grasp counts as a success (a type-compliant success) if *any* constant action
  gave one. It bounds what a policy choosing one of these actions per grasp could reach, if
  it could predict the outcome;
- **jitter control**: the plain grasp with Gaussian joint noise (``--jitter-rad``, default
  0.005 rad, i.e. under a millimetre at a fingertip) as many times as there are non-plain
  constant actions. Its union is the part of the oracle that is luck: outcomes that flip under
  a physically negligible change cannot be predicted by any policy.

Writes ``records.jsonl`` (one line per scored grasp), ``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse

import numpy as np

from planners.rl.cases import add_case_arguments, episode_seed, open_run, run_cases, wilson, write_summary

# ours: one axis at a time, at the ends of the action range that kept the optimiser stable
# (weights x4 / x0.25 on one term, step size x2 / x0.5), and press a = 1/3 (+0.05 rad over the
# episode, refine_env.PRESS_STEP_RAD) and 2/3 (+0.1 rad)
CONSTANT_ACTIONS: dict[str, tuple[float, ...]] = {
    "plain": (0, 0, 0, 0, 0, 0, 0),
    "dist_x4": (1, 0, 0, 0, 0, 0, 0),
    "dist_x0.5": (-0.5, 0, 0, 0, 0, 0, 0),
    "pen_spen_x4": (0, 1, 1, 0, 0, 0, 0),
    "pen_spen_x0.25": (0, -1, -1, 0, 0, 0, 0),
    "rep_x0.25": (0, 0, 0, 0, -1, 0, 0),
    "lr_x2": (0, 0, 0, 0, 0, 1, 0),
    "lr_x0.5": (0, 0, 0, 0, 0, -1, 0),
    "press_0.05": (0, 0, 0, 0, 0, 0, 1 / 3),
    "press_0.1": (0, 0, 0, 0, 0, 0, 2 / 3),
    "lr_x0.5_press_0.05": (0, 0, 0, 0, 0, -1, 1 / 3),
    "pen_spen_x4_press_0.05": (0, 1, 1, 0, 0, 0, 1 / 3),
}
JITTER_RAD = 0.005  # ours: ~0.3 deg, < 1 mm at a 10 cm finger: physically the same grasp


class ConstantController:
    """A "policy" that outputs the same action every step (``predict`` as SB3's)."""

    def __init__(self, action):
        from gymnasium import spaces

        self.action = np.asarray(action, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, self.action.shape, np.float32)

    def predict(self, observation, deterministic: bool = True):
        return np.tile(self.action, (len(observation), 1)), None


def summarise(records: list[dict]) -> dict:
    """Per controller SR / TC (with Wilson intervals), the oracle over the constant actions and
    the jitter union, counted over the grasp cases that have every record."""
    cases: dict[tuple, dict[str, dict]] = {}
    for r in records:
        cases.setdefault((r["object"], r["topology"], r["seed"]), {})[r["controller"]] = r
    names = list(dict.fromkeys(r["controller"] for r in records))  # first-seen order
    complete = [c for c in cases.values() if set(c) == set(names)]
    n = len(complete)
    out: dict = {"n_cases": n, "controllers": {}}

    def rate(k: int) -> dict:
        return {"k": k, "rate": k / n if n else float("nan"), "ci95": wilson(k, n)}

    for name in names:
        out["controllers"][name] = {"SR": rate(sum(c[name]["is_success"] for c in complete)),
                                    "TC": rate(sum(c[name]["topology_match"] for c in complete))}
    constant = [m for m in names if not m.startswith("jitter")]
    jitter = ["plain"] + [m for m in names if m.startswith("jitter")]
    for label, group in (("oracle_constant", constant), ("union_jitter", jitter)):
        out[label] = {"members": len(group),
                      "SR": rate(sum(any(c[m]["is_success"] for m in group) for c in complete)),
                      "TC": rate(sum(any(c[m]["topology_match"] for m in group) for c in complete))}
    return out


def markdown(summary: dict, meta: dict) -> str:
    fmt = lambda d: f"{d['k']} ({d['rate']:.3f} [{d['ci95'][0]:.3f}, {d['ci95'][1]:.3f}])"
    lines = [(f"Hand {meta['hand']}, proposals {meta['proposals']}, objects {', '.join(meta['objects'])}, seeds {meta['seeds']}: "
              f"{summary['n_cases']} grasp cases; jitter {meta['jitter_rad']} rad."), "",
             "| controller | SR | TC (success and requested type) |", "| --- | --- | --- |"]
    for name, s in summary["controllers"].items():
        if not name.startswith("jitter"):
            lines.append(f"| constant `{name}` | {fmt(s['SR'])} | {fmt(s['TC'])} |")
    o, j = summary["oracle_constant"], summary["union_jitter"]
    lines.append(f"| **oracle** over the {o['members']} constant actions | {fmt(o['SR'])} | {fmt(o['TC'])} |")
    lines.append(f"| union of plain + {j['members'] - 1} jittered plain grasps | {fmt(j['SR'])} | {fmt(j['TC'])} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_case_arguments(parser, seeds=[100], proposals="cotograsp")
    parser.add_argument("--jitter-rad", type=float, default=JITTER_RAD)
    args = parser.parse_args(argv)
    if not np.isfinite(args.jitter_rad) or args.jitter_rad < 0:
        parser.error(f"--jitter-rad must be finite and >= 0, got {args.jitter_rad}")
    run = open_run(args, parser)
    from cotograsp_gym.grasp import Grasp
    from planners.rl.planner import refine

    hand = run.hand
    controllers = {name: ConstantController(a) for name, a in CONSTANT_ACTIONS.items()}
    n_jitter = len(CONSTANT_ACTIONS) - 1

    def grasps_of_case(seed, obj, topology, obs, proposal):
        grasps = {name: refine(run.optimiser, obs, [proposal], c)[0][0] for name, c in controllers.items()}
        jitter_rng = np.random.default_rng([episode_seed(seed, obj, hand, topology), 1])
        plain = grasps["plain"]
        for k in range(n_jitter):
            q = plain.joint_angles_rad + jitter_rng.normal(0.0, args.jitter_rad, hand.n_joints)
            q = np.clip(q, hand.joint_lower_rad, hand.joint_upper_rad)
            grasps[f"jitter_{k}"] = Grasp(plain.rotation, plain.translation_m, q)
        return {name: (grasp, {}) for name, grasp in grasps.items()}

    records, seconds = run_cases(run, args, grasps_of_case)
    summary = summarise(records)
    meta = {"hand": hand.id, "objects": args.objects, "seeds": args.seeds, "n_topologies": len(run.topologies),
            "proposals": args.proposals, "jitter_rad": args.jitter_rad, "wall_time_s": round(seconds, 1)}
    write_summary(args.out, summary, meta, markdown(summary, meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
