"""How much could *any* controller of the optimiser step gain? Constant actions, their per-grasp
oracle, and a jitter control, on the same starts as :mod:`cotograsp_gym.planners.rl.evaluate`.

    python -m cotograsp_gym.planners.rl.headroom --hand allegro --proposals cotograsp --seeds 100 --out runs/rl_headroom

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

``--action residual`` measures the residual action of :mod:`cotograsp_gym.planners.rl.residual`
instead, on the same starts, in the same run as the 12 step actions above (so the baseline is
re-measured under the current protocol): :func:`residual_candidates` per channel (palm pose,
per-digit closing, per-digit squeeze, one combination), all optimised in one batch per case
(squeeze-only candidates re-score the plain grasp with other squeeze targets); the jitter
control gets as many tries as there are non-plain candidates, and the summary gives each
channel's oracle next to the union of plain + the *same number* of jittered grasps (the luck a
channel's oracle of that many tries would get anyway) and the share of grasps whose type
matches *before* physics (``topology_label_pre``).

    python -m cotograsp_gym.planners.rl.headroom --action residual --hand shadow --proposals cotograsp --seeds 100 --out DIR

Writes ``records.jsonl`` (one line per scored grasp), ``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse

import numpy as np

from cotograsp_gym.planners.rl.cases import (
    add_case_arguments,
    episode_seed,
    open_run,
    run_cases,
    wilson,
    write_summary,
)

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


# Residual candidates, in action units of cotograsp_gym.planners.rl.residual, constant over the
# episode's 15 steps: a palm translation of 1/3 -> 15 * 0.002 m / 3 = 1 cm (2/3 of the palm's
# planned clearance, 1.5 cm), a rotation of 2/3 -> 0.1 rad (1.2 cm at a 12 cm reach), a digit
# opening of -1 -> 0.3 rad (the largest offset), -0.5 -> 0.15 rad, a closing of 1/3 -> 0.1 rad
# (press_0.1's size, on whole digits); squeeze entries at the ends of their range.
PALM_TRANSLATION_A = 1 / 3
PALM_ROTATION_A = 2 / 3
DIGIT_OPEN_A = (-1.0, -0.5)
DIGIT_CLOSE_A = 1 / 3


def residual_candidates(residual, template_digits: np.ndarray) -> dict[str, tuple[str, np.ndarray, bool]]:
    """The residual action's candidates of one case: name -> (channel, (A,) constant action,
    whether it needs its own optimisation; False: the plain grasp with another squeeze).

    Args:
        residual: a :class:`cotograsp_gym.planners.rl.residual.ResidualAction`.
        template_digits: (D,) bool, the digits that move a zone of the requested template
            (:meth:`ResidualAction.template_digits`): what a policy can read off the requested
            topology in its observation.
    """
    from cotograsp_gym.planners.rl.residual import PALM_SLICE

    n = residual.n_action
    free = ~np.asarray(template_digits, dtype=bool)
    out: dict[str, tuple[str, np.ndarray, bool]] = {}

    def add(name, channel, entries, optimise=True):
        a = np.zeros(n)
        for index, value in entries:
            a[index] = value
        out[name] = (channel, a, optimise)

    palm = PALM_SLICE.start
    for axis, label in enumerate("xyz"):
        for sign, s in ((1, "+"), (-1, "-")):
            add(f"palm_t{s}{label}_1cm", "palm", [(palm + axis, sign * PALM_TRANSLATION_A)])
            add(f"palm_r{s}{label}_0.1rad", "palm", [(palm + 3 + axis, sign * PALM_ROTATION_A)])
    digit = np.arange(residual.digit_slice.start, residual.digit_slice.stop)
    squeeze = np.arange(residual.squeeze_slice.start, residual.squeeze_slice.stop)
    for value in DIGIT_OPEN_A:
        add(f"open_free_{-value * 0.3:g}rad", "digit", [(i, value) for i in digit[free]])
    add(f"close_template_{DIGIT_CLOSE_A * 0.3:g}rad", "digit", [(i, DIGIT_CLOSE_A) for i in digit[~free]])
    for d, name in enumerate(residual.digit_names):
        add(f"open_{name}_0.3rad", "digit", [(digit[d], -1.0)])
    add("squeeze_hold_free", "squeeze", [(i, -1.0) for i in squeeze[free]], optimise=False)
    add("squeeze_extra_template", "squeeze", [(i, 1.0) for i in squeeze[~free]], optimise=False)
    add("squeeze_hold_free_extra_template", "squeeze", [(i, -1.0) for i in squeeze[free]] + [(i, 1.0) for i in squeeze[~free]],
        optimise=False)
    add("squeeze_hold_all", "squeeze", [(i, -1.0) for i in squeeze], optimise=False)
    add("squeeze_extra_all", "squeeze", [(i, 1.0) for i in squeeze], optimise=False)
    add("open_free_0.3rad_squeeze_hold_free", "combined", [(i, -1.0) for i in digit[free]] + [(i, -1.0) for i in squeeze[free]])
    return out


class RowController:
    """A "policy" that outputs one fixed action per row at every step (``predict`` as SB3's)."""

    def __init__(self, actions):
        from gymnasium import spaces

        self.actions = np.asarray(actions, dtype=np.float32)  # (rows, A)
        self.action_space = spaces.Box(-1.0, 1.0, self.actions.shape[1:], np.float32)

    def predict(self, observation, deterministic: bool = True):
        return self.actions.copy(), None


def summarise_channels(records: list[dict], channels: dict[str, str]) -> dict:
    """Per channel (``channels``: controller -> channel; plain is in every channel's oracle):
    the oracle's SR / TC, the union of plain + as many jittered plain grasps as the channel has
    non-plain members, and the gain over plain of each; plus the share of grasps whose type
    matched before physics per controller group."""
    cases: dict[tuple, dict[str, dict]] = {}
    for r in records:
        cases.setdefault((r["object"], r["topology"], r["seed"]), {})[r["controller"]] = r
    names = list(dict.fromkeys(r["controller"] for r in records))
    complete = [c for c in cases.values() if set(c) == set(names)]
    n = len(complete)
    jitters = [m for m in names if m.startswith("jitter")]
    groups: dict[str, list[str]] = {}
    for name, channel in channels.items():
        groups.setdefault(channel, []).append(name)
    groups["all new (palm, digit, squeeze, combined)"] = [m for m, c in channels.items() if c != "step"]
    groups["all"] = list(channels)
    count = lambda members, key: sum(any(c[m][key] for m in members) for c in complete)
    plain = {key: count(["plain"], key) for key in ("is_success", "topology_match")}
    out: dict = {"n_cases": n, "plain": {"SR": plain["is_success"], "TC": plain["topology_match"],
                                          "type_before_physics": count(["plain"], "type_match_pre")}, "channels": {}}
    for channel, members in groups.items():
        members = ["plain"] + [m for m in members if m != "plain"]
        tries = len(members) - 1
        luck = ["plain"] + jitters[:tries]
        entry = {"candidates": tries, "jitter_tries": len(luck) - 1}
        for label, key in (("SR", "is_success"), ("TC", "topology_match"), ("type_before_physics", "type_match_pre")):
            oracle, union = count(members, key), count(luck, key)
            entry[label] = {"oracle": oracle, "oracle_gain": oracle - count(["plain"], key), "jitter_union": union,
                            "jitter_gain": union - count(["plain"], key), "oracle_ci95": wilson(oracle, n)}
        out["channels"][channel] = entry
    return out


def markdown_channels(summary: dict, meta: dict) -> str:
    p = summary["plain"]
    lines = [(f"Hand {meta['hand']}, proposals {meta['proposals']}, objects {', '.join(meta['objects'])}, seeds {meta['seeds']}: "
              f"{summary['n_cases']} grasp cases; jitter {meta['jitter_rad']} rad. Plain: SR {p['SR']}, TC {p['TC']}, "
              f"requested type before physics {p['type_before_physics']}."), "",
             ("| channel | candidates | oracle SR (gain) | oracle TC (gain) | jitter union SR / TC (same tries) | "
              "oracle type before physics (gain) |"), "| --- | --- | --- | --- | --- | --- |"]
    for channel, e in summary["channels"].items():
        lines.append(f"| {channel} | {e['candidates']} | {e['SR']['oracle']} ({e['SR']['oracle_gain']:+d}) | "
                     f"{e['TC']['oracle']} ({e['TC']['oracle_gain']:+d}) | {e['SR']['jitter_union']} / {e['TC']['jitter_union']} | "
                     f"{e['type_before_physics']['oracle']} ({e['type_before_physics']['oracle_gain']:+d}) |")
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--action", choices=("step", "residual"), default="step",
                        help="step: the 7-D step action's 12 constants (the first measurement); residual: "
                             "those and the residual action's candidates, batched (cotograsp_gym.planners.rl.residual)")
    args = parser.parse_args(argv)
    if not np.isfinite(args.jitter_rad) or args.jitter_rad < 0:
        parser.error(f"--jitter-rad must be finite and >= 0, got {args.jitter_rad}")
    run = open_run(args, parser)
    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.planners.rl.planner import refine

    hand = run.hand
    if args.action == "residual":
        return _main_residual(run, args)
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


def _main_residual(run, args) -> int:
    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.planners.rl.planner import refine
    from cotograsp_gym.planners.rl.residual import ResidualAction
    from cotograsp_gym.planners.rl.stepper import joints_moving_zones

    hand = run.hand
    residual = ResidualAction(hand)
    drives = joints_moving_zones(run.optimiser)
    channels: dict[str, str] = {}

    def grasps_of_case(seed, obj, topology, obs, proposal):
        candidates = {name: ("step", np.pad(np.asarray(a, dtype=np.float64), (0, residual.n_action - len(a))), True)
                      for name, a in CONSTANT_ACTIONS.items()}
        candidates.update(residual_candidates(residual, residual.template_digits(drives, hand.library[topology])))
        channels.update({name: c[0] for name, c in candidates.items()})
        optimised = [name for name, c in candidates.items() if c[2]]
        controller = RowController(np.stack([candidates[name][1] for name in optimised]))
        shake = run.env.shake_test(run.env.current_object)
        grasps, _ = refine(run.optimiser, obs, [proposal] * len(optimised), controller, shake=shake)
        out = dict(zip(optimised, grasps))
        plain = out["plain"]
        for name, (_, a, optimise) in candidates.items():
            if not optimise:
                out[name] = residual.with_squeeze(plain, a[residual.squeeze_slice], shake)
        jitter_rng = np.random.default_rng([episode_seed(seed, obj, hand, topology), 1])
        for k in range(len(candidates) - 1):
            q = plain.joint_angles_rad + jitter_rng.normal(0.0, args.jitter_rad, hand.n_joints)
            out[f"jitter_{k}"] = Grasp(plain.rotation, plain.translation_m, np.clip(q, hand.joint_lower_rad, hand.joint_upper_rad))
        return {name: (grasp, {}) for name, grasp in out.items()}

    records, seconds = run_cases(run, args, grasps_of_case, info_fields={"type_match_pre": _type_match_pre})
    summary = {**summarise_channels(records, channels), "per_controller": summarise(records)["controllers"]}
    meta = {"hand": hand.id, "objects": args.objects, "seeds": args.seeds, "n_topologies": len(run.topologies),
            "proposals": args.proposals, "jitter_rad": args.jitter_rad, "action": "residual", "n_action": residual.n_action,
            "digits": list(residual.digit_names), "wall_time_s": round(seconds, 1)}
    write_summary(args.out, summary, meta, markdown_channels(summary, meta))
    return 0


def _type_match_pre(info, topology: str) -> bool:
    """Whether the grasp's zones at the planned pose (before physics) classify as ``topology``."""
    return info.get("topology_label_pre") == topology


if __name__ == "__main__":
    raise SystemExit(main())
