"""Train the final-residual policy (:mod:`cotograsp_gym.planners.rl.final_residual`) with SB3 PPO on
the CoToGrasp planner's own grasps.

    python -m cotograsp_gym.planners.rl.final_train --hand shadow --starts RUN_FOLDER --seed 0 \\
        --reward kept --timesteps 24000 --out DIR

**Starts.** ``--starts`` is a benchmark run folder of the ``cotograsp`` planner on training objects
(``benchmarks/run.py --planners cotograsp --objects training/...``, the ``training`` object set,
disjoint from the default evaluation set). Every recorded grasp of the hand is one start: its
object, requested topology and grasp, with the observation the planner saw rebuilt by
``env.reset`` from the record's seed, and its recorded (plain) outcome. Objects whose index in the
sorted object list is a multiple of :data:`VALIDATION_EVERY` are kept out of training for the
learning curve's deterministic evaluation.

**Episode.** One decision: the policy sees :class:`GraspFeatures` of a start and outputs one final
residual action; the corrected grasp is shake-tested under ``--protocol`` (``paper``). The VecEnv
draws one object per step and ``--rows`` starts of it, and scores them in one batch
(:meth:`cotograsp_gym.envs.cotograsp_env.CoToGraspEnv.score_grasps`). Every episode ends after its step, so PPO's
advantage is the reward minus the value of the start.

**Rewards** (:data:`REWARDS`, ``--reward``): with s = held, m = held and classified as the requested
topology, and m0 the plain grasp's m (its record):

- ``success``: s;
- ``kept``: m + 0.25 s (the type pays, a hold of another type a quarter);
- ``guarded``: s + m - 2 m0 (1 - m) (a hold pays, the type pays again, and losing a type the plain
  grasp had costs twice what a hold earns).

Writes to ``--out``: ``policy.pt`` (the policy's ``state_dict``; loading it never runs code),
``metadata.json`` (command, seed, settings, spaces, the starts' folder and digest, wall time,
versions, sha256 of ``policy.pt``), ``curve.csv`` (per evaluation point: steps, training SR / TC
of the episodes since the last point, validation SR / TC of the deterministic policy and of the
plain grasps) and ``learning_curve.png``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from cotograsp_gym.planners.rl.final_residual import CHANNELS, FinalResidual, GraspFeatures

VALIDATION_EVERY = 8  # ours: 4 of the 32 training objects of the shipped starts check generalisation
ROWS = 16  # ours: starts scored per batch (one object); 16 grasps ~ 1.6 s on one core
LOG_STD_INIT = -1.0  # ours: std 0.37 at start: explore around the planner's grasp (a = 0)
EVAL_EVERY_STEPS = 2_000  # ours: ~10 points over a 20k-step run


def _reward_success(success, match, plain_match):
    return success


def _reward_kept(success, match, plain_match):
    return match + 0.25 * success


def _reward_guarded(success, match, plain_match):
    return success + match - 2.0 * plain_match * (1.0 - match)


REWARDS: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
    "success": _reward_success,
    "kept": _reward_kept,
    "guarded": _reward_guarded,
}


@dataclass
class Starts:
    """The CoToGrasp grasps a policy trains on, of one hand, grouped by object.

    Attributes:
        hand: the :class:`cotograsp_gym.hands.HandSpec`.
        objects: object ids, sorted.
        grasps: per object, its grasps (list of :class:`cotograsp_gym.grasp.Grasp`).
        topologies: per object, the requested topology of each grasp.
        features: per object, (n, F) float32 :class:`GraspFeatures`.
        plain_success, plain_match: per object, (n,) the recorded outcome of each grasp.
        keys: per object, the records' episode keys.
        digest: sha256 of the records used (their canonical lines).
    """

    hand: Any
    objects: list[str]
    grasps: dict[str, list]
    topologies: dict[str, list[str]]
    features: dict[str, np.ndarray]
    plain_success: dict[str, np.ndarray]
    plain_match: dict[str, np.ndarray]
    keys: dict[str, list[str]]
    digest: str

    def split(self, every: int = VALIDATION_EVERY) -> tuple[list[str], list[str]]:
        """(training objects, validation objects): every ``every``-th sorted object validates."""
        validation = [o for i, o in enumerate(self.objects) if i % every == 0]
        return [o for o in self.objects if o not in validation], validation


def select_starts(folder: str | Path, hand, planner: str = "cotograsp") -> tuple[list[dict[str, Any]], str]:
    """The ``planner``'s scored, conditioned records of ``hand`` in a run folder, and their digest
    (sha256 of their canonical lines: what a policy's ``metadata.json`` records of its starts).

    Raises:
        ValueError: not a run folder, or no such records (naming the planners and hands it has).
    """
    from cotograsp_gym.record_files import parse, records_digest, records_file

    path = records_file(folder)
    if not path.is_file():
        raise ValueError(f"--starts {folder}: not a benchmark run folder (no {path.name}); give the folder of a "
                         "`benchmarks/run.py --planners cotograsp` run on training objects")
    records = [v for _, v in parse(path, strict=True).values if isinstance(v, dict) and "episode_key" in v]
    chosen = [r for r in records if r.get("planner") == planner and r.get("hand") == hand.id and r.get("status") == "ok"
              and isinstance(r.get("grasp"), dict) and r.get("requested_topology")]
    if not chosen:
        have = sorted({(r.get("planner"), r.get("hand")) for r in records})
        raise ValueError(f"{path}: no scored {planner!r} grasps of hand {hand.id!r}; it has (planner, hand) {have}")
    return chosen, records_digest(chosen)


def load_starts(folder: str | Path, hand, planner: str = "cotograsp") -> Starts:
    """The ``planner``'s scored grasps of ``hand`` in a run folder, with their features.

    Raises:
        ValueError: the folder holds no such grasps (naming the planners and hands it has).
    """
    import gymnasium as gym

    from cotograsp_gym.grasp import Grasp

    chosen, digest = select_starts(folder, hand, planner)
    by_object: dict[str, list[dict]] = {}
    for r in sorted(chosen, key=lambda r: r["episode_key"]):
        by_object.setdefault(r["object"], []).append(r)
    features = GraspFeatures(hand)
    objects = sorted(by_object)
    env = gym.make("CoToGrasp-v1", hand=hand.id, objects=objects).unwrapped
    out = Starts(hand, objects, {}, {}, {}, {}, {}, {}, digest)
    for obj in objects:
        rows = by_object[obj]
        grasps, observed = [], {}
        for r in rows:
            grasps.append(Grasp.from_record(r["grasp"]))
            obs, _ = env.reset(seed=int(r["seed"]), options={"object": obj, "topology": r["requested_topology"]})
            observed[r["episode_key"]] = obs
        topologies = [r["requested_topology"] for r in rows]
        out.features[obj] = np.concatenate([
            features([g], observed[r["episode_key"]]["points"], observed[r["episode_key"]]["normals"], [t])
            for g, r, t in zip(grasps, rows, topologies)
        ])
        out.grasps[obj], out.topologies[obj] = grasps, topologies
        out.plain_success[obj] = np.array([bool(r["is_success"]) for r in rows], dtype=np.float64)
        out.plain_match[obj] = np.array([bool(r["is_success"]) and bool(r["topology_match"]) for r in rows], dtype=np.float64)
        out.keys[obj] = [r["episode_key"] for r in rows]
    env.close()
    return out


class Scorer:
    """Shake-tests corrected grasps of one object at a time (one ``CoToGrasp-v1`` env)."""

    def __init__(self, hand, objects: Sequence[str], protocol: str = "paper"):
        import gymnasium as gym

        self.residual = FinalResidual(hand)
        self.env = gym.make("CoToGrasp-v1", hand=hand.id, objects=list(objects), protocol=protocol).unwrapped
        self._object: str | None = None

    def score(self, obj: str, grasps: Sequence, topologies: Sequence[str], actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        """(n,) success, (n,) type-compliant success and the n corrected grasps."""
        if obj != self._object:
            self.env.reset(seed=0, options={"object": obj})
            self._object = obj
        corrected = [self.residual.apply(g, a) for g, a in zip(grasps, actions)]
        infos = self.env.score_grasps(corrected, list(topologies))
        success = np.array([bool(i["is_success"]) for i in infos], dtype=np.float64)
        match = np.array([bool(i["is_success"]) and bool(i["topology_match"]) for i in infos], dtype=np.float64)
        return success, match, corrected

    def close(self) -> None:
        self.env.close()


class FinalResidualVecEnv(VecEnv):
    """``rows`` one-step episodes per step, all starts of one object drawn per step.

    Args:
        starts: the :class:`Starts`.
        objects: the objects to draw (the training split).
        reward: a :data:`REWARDS` name.
        rows: episodes per step.
        seed: the draws' seed.
        protocol: the scoring protocol.
        channels: the action's parts the policy controls (:data:`CHANNELS`); the others stay 0.
    """

    render_mode = None  # nothing to render (SB3 asks)

    def __init__(self, starts: Starts, objects: Sequence[str], reward: str, rows: int = ROWS, seed: int = 0,
                 protocol: str = "paper", channels: Sequence[str] = CHANNELS):
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; valid: {', '.join(REWARDS)}")
        hand = starts.hand
        self.starts, self.objects, self.reward_name = starts, list(objects), reward
        self.reward = REWARDS[reward]
        self.scorer = Scorer(hand, self.objects, protocol)
        self.mask = self.scorer.residual.channel_mask(channels)
        n_features = next(iter(starts.features.values())).shape[1]
        observation_space = spaces.Box(-10.0, 10.0, (n_features,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (self.scorer.residual.n_action,), np.float32)
        super().__init__(int(rows), observation_space, action_space)
        weights = np.array([len(starts.grasps[o]) for o in self.objects], dtype=np.float64)
        self._weights = weights / weights.sum()  # every start equally likely
        self._rng = np.random.default_rng(seed)
        self._actions: np.ndarray | None = None
        self.history: list[tuple[float, float]] = []  # (success, type-compliant success) per episode
        self._draw()

    def _draw(self) -> np.ndarray:
        self._obj = self.objects[int(self._rng.choice(len(self.objects), p=self._weights))]
        self._rows = self._rng.integers(len(self.starts.grasps[self._obj]), size=self.num_envs)
        return self.starts.features[self._obj][self._rows]

    def reset(self):
        return self.starts.features[self._obj][self._rows]

    def step_async(self, actions) -> None:
        self._actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0) * self.mask

    def step_wait(self):
        actions, self._actions = self._actions, None
        obj, rows = self._obj, self._rows
        success, match, _ = self.scorer.score(obj, [self.starts.grasps[obj][i] for i in rows],
                                              [self.starts.topologies[obj][i] for i in rows], actions)
        rewards = self.reward(success, match, self.starts.plain_match[obj][rows])
        terminal = self.starts.features[obj][rows]
        self.history.extend(zip(success.tolist(), match.tolist()))
        infos = [{"terminal_observation": terminal[i], "TimeLimit.truncated": False, "is_success": bool(success[i]),
                  "episode": {"r": float(rewards[i]), "l": 1, "t": 0.0}} for i in range(self.num_envs)]
        return self._draw(), rewards.astype(np.float32), np.ones(self.num_envs, dtype=bool), infos

    def close(self) -> None:
        self.scorer.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * self._count(indices)

    def set_attr(self, attr_name, value, indices=None):
        raise AttributeError(f"{type(self).__name__} rows share one state; set_attr({attr_name!r}) is not supported")

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise AttributeError(f"{type(self).__name__} rows share one state; env_method({method_name!r}) is not supported")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self._count(indices)

    def seed(self, seed=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return [seed] * self.num_envs

    def _count(self, indices) -> int:
        if indices is None:
            return self.num_envs
        return 1 if isinstance(indices, int) else len(list(indices))


def evaluate(policy_predict, starts: Starts, objects: Sequence[str], scorer: Scorer) -> dict[str, float]:
    """SR and TC per attempt of the deterministic policy on every start of ``objects``, next to
    the plain grasps' recorded ones."""
    n = s = m = s0 = m0 = 0.0
    for obj in objects:
        feats = starts.features[obj]
        actions = policy_predict(feats)
        success, match, _ = scorer.score(obj, starts.grasps[obj], starts.topologies[obj], actions)
        n += len(feats)
        s, m = s + success.sum(), m + match.sum()
        s0, m0 = s0 + starts.plain_success[obj].sum(), m0 + starts.plain_match[obj].sum()
    return {"n": int(n), "SR": s / n, "TC": m / n, "plain_SR": s0 / n, "plain_TC": m0 / n}


def ppo_settings(log_std_init: float = LOG_STD_INIT) -> dict:
    """PPO hyper-parameters (ours, for one-step episodes on a 2-core machine): 16 rows x 16 steps =
    256 episodes per update, minibatches of 64, 10 epochs; gamma is irrelevant (every episode is one step)."""
    return {"n_steps": 16, "batch_size": 64, "n_epochs": 10, "learning_rate": 3e-4, "gamma": 0.0, "gae_lambda": 1.0,
            "ent_coef": 0.0, "clip_range": 0.2,
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": float(log_std_init)}}


def zero_mean_action(policy) -> None:
    """Zero the action head, so the untrained deterministic policy is exactly a = 0 (the planner's
    own grasps) and training explores around it."""
    import torch

    with torch.no_grad():
        policy.action_net.weight.zero_()
        policy.action_net.bias.zero_()


def save_policy(model, out: Path, metadata: Mapping[str, Any]) -> None:
    """``policy.pt`` (the state dict) and ``metadata.json`` with its sha256."""
    import torch

    out.mkdir(parents=True, exist_ok=True)
    torch.save(model.policy.state_dict(), out / "policy.pt")
    digest = hashlib.sha256((out / "policy.pt").read_bytes()).hexdigest()
    (out / "metadata.json").write_text(json.dumps({**metadata, "policy_sha256": digest}, indent=2) + "\n")


def plot_curve(rows: list[dict], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["steps"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, key in zip(axes, ("SR", "TC")):
        ax.plot(steps, [r[f"val_{key}"] for r in rows], "o-", label="policy, validation objects")
        ax.plot(steps, [r[f"val_plain_{key}"] for r in rows], "--", label="cotograsp (a = 0), validation")
        ax.plot(steps, [r[f"train_{key}"] for r in rows], ".:", label="training episodes (stochastic)")
        ax.set_xlabel("environment steps (episodes)")
        ax.set_ylabel(f"{key} per attempt")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--starts", required=True, help="run folder of the cotograsp planner on training objects")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reward", default="kept", choices=sorted(REWARDS))
    parser.add_argument("--timesteps", type=int, default=16_384)
    parser.add_argument("--rows", type=int, default=ROWS)
    parser.add_argument("--protocol", default="paper")
    parser.add_argument("--eval-every", type=int, default=EVAL_EVERY_STEPS)
    parser.add_argument("--channels", default=",".join(CHANNELS),
                        help=f"comma list of the action parts the policy controls ({', '.join(CHANNELS)}); the others stay 0")
    parser.add_argument("--log-std-init", type=float, default=LOG_STD_INIT,
                        help="initial log std of the Gaussian policy (the exploration around a = 0)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    if args.timesteps < 1 or args.rows < 1 or args.seed < 0:
        parser.error(f"--timesteps, --rows must be >= 1 and --seed >= 0; got {args.timesteps}, {args.rows}, {args.seed}")

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from cotograsp_gym.hands import available_hands, load_hand

    if args.hand not in available_hands():
        parser.error(f"unknown hand {args.hand!r}; valid: {', '.join(available_hands())}")
    torch.set_num_threads(1)
    hand = load_hand(args.hand)
    start_time = time.time()
    starts = load_starts(args.starts, hand)
    train_objects, validation_objects = starts.split()
    if not train_objects:
        parser.error(f"--starts {args.starts} has {len(starts.objects)} object(s) of {hand.id}; every {VALIDATION_EVERY}-th "
                     "validates, so training needs at least 2")
    load_s = time.time() - start_time
    channels = [c for c in args.channels.split(",") if c]
    if not channels or set(channels) - set(CHANNELS):
        parser.error(f"--channels {args.channels!r}: give a comma list of {', '.join(CHANNELS)}")
    env = FinalResidualVecEnv(starts, train_objects, args.reward, rows=args.rows, seed=args.seed, protocol=args.protocol,
                              channels=channels)
    val_scorer = Scorer(hand, validation_objects, args.protocol)
    settings = ppo_settings(args.log_std_init)
    model = PPO("MlpPolicy", env, seed=args.seed, verbose=0, device="cpu", **settings)
    zero_mean_action(model.policy)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    curve: list[dict] = []

    def predict(features):
        action, _ = model.predict(features, deterministic=True)
        return np.asarray(action, dtype=np.float64) * env.mask

    def point(steps: int, since: int) -> int:
        val = evaluate(predict, starts, validation_objects, val_scorer)
        recent = np.array(env.history[since:]) if len(env.history) > since else np.zeros((0, 2))
        row = {"steps": steps, "wall_s": round(time.time() - start_time, 1), "train_n": len(recent),
               "train_SR": float(recent[:, 0].mean()) if len(recent) else float("nan"),
               "train_TC": float(recent[:, 1].mean()) if len(recent) else float("nan"),
               "val_n": val["n"], "val_SR": val["SR"], "val_TC": val["TC"],
               "val_plain_SR": val["plain_SR"], "val_plain_TC": val["plain_TC"]}
        curve.append(row)
        print(json.dumps(row), flush=True)
        return len(env.history)

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_at, self.since = args.eval_every, 0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.since = point(self.num_timesteps, self.since)
                self.next_at += args.eval_every
            return True

    since = point(0, 0)
    callback = Curve()
    callback.since = since
    model.learn(total_timesteps=args.timesteps, callback=callback)
    if not curve or curve[-1]["steps"] != model.num_timesteps:
        point(model.num_timesteps, callback.since)
    wall_s = time.time() - start_time
    with open(out / "curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(curve[0]))
        writer.writeheader()
        writer.writerows(curve)
    plot_curve(curve, out / "learning_curve.png",
               f"{hand.id}, reward {args.reward}, seed {args.seed}: {model.num_timesteps} episodes, {wall_s / 60:.1f} min")
    import stable_baselines3

    metadata = {
        "kind": "final-residual",
        "command": "python -m cotograsp_gym.planners.rl.final_train " + " ".join(sys.argv[1:] if argv is None else argv),
        "hand": hand.id, "seed": args.seed, "reward": args.reward, "channels": channels, "protocol": args.protocol, "algo": "ppo",
        "timesteps": int(model.num_timesteps), "rows": args.rows, "algo_settings": settings,
        "observation_dim": int(env.observation_space.shape[0]), "action_dim": int(env.action_space.shape[0]),
        "starts": {"folder": str(args.starts), "records_sha256": starts.digest, "n": int(sum(len(g) for g in starts.grasps.values())),
                   "training_objects": train_objects, "validation_objects": validation_objects},
        "wall_s": round(wall_s, 1), "starts_load_s": round(load_s, 1), "final_validation": curve[-1],
        "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__},
    }
    save_policy(model, out, metadata)
    env.close()
    val_scorer.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
