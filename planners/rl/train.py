"""Train the optimiser-step controller on ``CoToGraspRefine-v0`` with SB3 PPO or SAC.

    python -m cotograsp_gym.planners.rl.train --algo ppo --hand shadow --seed 0 --timesteps 30000 --out runs/rl

Writes to ``--out``: ``policy.pt`` (the policy's ``state_dict``, loadable with
``torch.load(weights_only=True)``: loading never runs code; :mod:`cotograsp_gym.planners.rl.planner`
rebuilds the policy from ``metadata.json``), ``model.zip`` (SB3's own format, for resuming;
``PPO.load`` may unpickle entries, so load only zips you made), ``metadata.json`` (command,
seed, env and algorithm settings, spaces, wall time, versions, sha256 of ``policy.pt``),
``monitor.csv`` files (per-episode return, length, success, Tversky) and
``learning_curve.png`` / ``learning_curve.csv``.

Training objects (``--objects``): by default the primitives minus :data:`HELD_OUT` (kept for
:mod:`cotograsp_gym.planners.rl.evaluate`), or any list / set name (``default``: the 64 generated household
objects) that avoids them. ``--max-wall-s`` stops a run at a wall-clock budget (and saves it);
``--reward-weights match=2 ...`` reweights the inner env's terminal reward; ``--no-press``
trains the 6-D action without the press dimension.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from cotograsp_gym.planners.rl import REFINE_ENV_ID

HELD_OUT = ("primitives/can", "primitives/ball_4cm", "primitives/flat_box")  # ours: one per shape family
TRAIN_OBJECTS = ("primitives/box_5cm", "primitives/box_3cm", "primitives/jar", "primitives/ball_7cm",
                 "primitives/marker", "primitives/bar")
ENV_ID = f"cotograsp_gym.planners.rl:{REFINE_ENV_ID}"  # the module prefix makes gym.make import cotograsp_gym.planners.rl, which registers it (subprocesses)
INFO_KEYWORDS = ("is_success", "tversky", "topology_match")
LOG_STD_INIT = -1.0  # ours: std 0.37 at start: explore around the plain optimiser (a = 0)


def algo_settings(algo: str, n_envs: int) -> dict:
    """Small-budget hyper-parameters (ours; a 15-step episode, a 2-core machine)."""
    if algo == "ppo":
        return {"n_steps": 150, "batch_size": 100, "n_epochs": 5, "learning_rate": 3e-4, "gamma": 0.99,
                "gae_lambda": 0.95, "ent_coef": 0.0,
                "policy_kwargs": {"net_arch": [64, 64], "log_std_init": LOG_STD_INIT}}
    if algo == "sac":
        return {"learning_starts": 300, "buffer_size": 100_000, "batch_size": 128, "learning_rate": 3e-4,
                "gamma": 0.99, "train_freq": 1, "gradient_steps": 1,
                "policy_kwargs": {"net_arch": [64, 64], "log_std_init": LOG_STD_INIT}}
    raise ValueError(f"unknown algo {algo!r}; use ppo or sac")


def make_env_kwargs(hand: str, objects=TRAIN_OBJECTS, proposals: str = "template", press: bool = True,
                    reward_weights: dict | None = None, residual: bool = False, proposal_pool: int | None = None) -> dict:
    kwargs = {"hand": hand, "objects": objects if isinstance(objects, str) else list(objects), "torch_threads": 1, "render_mode": None,
              "proposals": proposals, "press": press, "reward_weights": reward_weights}
    if residual:  # only then, so the metadata of the earlier policies reads as before
        kwargs["residual"] = True
    if proposal_pool:
        kwargs["proposal_pool"] = int(proposal_pool)
    return kwargs


def build(algo: str, hand: str, seed: int, n_envs: int, vec: str, monitor_dir: str | None, objects=TRAIN_OBJECTS,
          overrides: dict | None = None, proposals: str = "template", press: bool = True, reward_weights: dict | None = None,
          residual: bool = False, proposal_pool: int | None = None):
    """The SB3 model and its VecEnv. ``vec``: "subproc" / "dummy" (``n_envs`` single envs) or
    "batched" (:class:`cotograsp_gym.planners.rl.vec_env.BatchedRefineVecEnv`: ``n_envs`` rows of one object
    per reset, one process)."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    env_kwargs = make_env_kwargs(hand, objects, proposals, press, reward_weights, residual, proposal_pool)
    if vec == "batched":
        from cotograsp_gym.planners.rl.vec_env import BatchedRefineVecEnv

        batched = {k: v for k, v in env_kwargs.items() if k != "render_mode"}
        env = BatchedRefineVecEnv(n_envs, seed=seed, **batched)
        env = VecMonitor(env, filename=str(Path(monitor_dir) / "batched") if monitor_dir else None, info_keywords=INFO_KEYWORDS)
    else:
        vec_cls = SubprocVecEnv if vec == "subproc" and n_envs > 1 else DummyVecEnv
        kwargs = {"start_method": "forkserver"} if vec_cls is SubprocVecEnv else None
        env = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, vec_env_cls=vec_cls, vec_env_kwargs=kwargs,
                           env_kwargs=env_kwargs, monitor_dir=monitor_dir, monitor_kwargs={"info_keywords": INFO_KEYWORDS})
    settings = {**algo_settings(algo, n_envs), **(overrides or {})}
    cls = PPO if algo == "ppo" else SAC
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **settings)
    return model, env, settings


def parse_reward_weights(items: list[str] | None) -> dict | None:
    """["match=2", "topology=1.5"] -> {"match": 2.0, "topology": 1.5} (names checked by the env)."""
    if not items:
        return None
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"reward weight {item!r} is not NAME=VALUE (e.g. match=2)")
        out[name.strip()] = float(value)
    from cotograsp_gym.envs.cotograsp_env import RewardWeights

    RewardWeights.from_mapping(out)  # unknown names / bad values raise here, before any worker starts
    return out


def wall_clock_stop(limit_s: float):
    """An SB3 callback that ends training once ``limit_s`` seconds have passed (checked every env step)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Stop(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.time()

        def _on_step(self) -> bool:
            return time.time() - self.start < limit_s

    return _Stop()


def learning_curve(out: Path, window: int = 50) -> dict:
    """Monitor files -> learning_curve.csv / .png (rolling mean over episodes, by timestep)."""
    import pandas as pd

    frames = [pd.read_csv(p, skiprows=1) for p in sorted(out.glob("*monitor.csv"))]
    frames = [f for f in frames if len(f)]
    if not frames:
        return {}
    df = pd.concat(frames).sort_values("t").reset_index(drop=True)
    df["timesteps"] = df["l"].cumsum()
    for col in ("r", "is_success", "tversky", "topology_match"):
        df[col] = df[col].astype(float)
        df[f"{col}_mean"] = df[col].rolling(window, min_periods=1).mean()
    df.to_csv(out / "learning_curve.csv", index=False)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
        ax[0].plot(df["timesteps"], df["r_mean"])
        ax[0].set(xlabel="timesteps", ylabel=f"episode return ({window}-ep mean)")
        for col, label in (("is_success_mean", "success"), ("tversky_mean", "Tversky"), ("topology_match_mean", "match")):
            ax[1].plot(df["timesteps"], df[col], label=label)
        ax[1].set(xlabel="timesteps", ylabel=f"rate ({window}-ep mean)")
        ax[1].legend()
        fig.tight_layout()
        fig.savefig(out / "learning_curve.png", dpi=100)
        plt.close(fig)
    except ImportError:  # pragma: no cover
        pass
    head, tail = df.iloc[:window], df.iloc[-window:]
    return {"episodes": len(df), "first_window": {c: float(head[c].mean()) for c in ("r", "is_success", "tversky", "topology_match")},
            "last_window": {c: float(tail[c].mean()) for c in ("r", "is_success", "tversky", "topology_match")}}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, default=30_000)
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--vec", choices=("subproc", "dummy", "batched"), default="subproc",
                        help="batched: --n-envs rows of one object per reset in one process (cotograsp_gym.planners.rl.vec_env)")
    parser.add_argument("--residual", action="store_true",
                        help="the residual action: palm pose, per-digit closing and squeeze (cotograsp_gym.planners.rl.residual)")
    parser.add_argument("--proposal-pool", type=int, default=None, metavar="K",
                        help="reuse K starts per (object, topology) (cotograsp_gym.planners.rl.proposals.PooledProposals)")
    parser.add_argument("--proposals", choices=("template", "cotograsp"), default="template",
                        help="where each episode's grasp starts (cotograsp_gym.planners.rl.proposals)")
    parser.add_argument("--objects", nargs="+", default=list(TRAIN_OBJECTS),
                        help="training objects or one set name (e.g. default); the evaluation's held-out primitives are refused")
    parser.add_argument("--no-press", action="store_true", help="6-D action without the press dimension (refine_env)")
    parser.add_argument("--reward-weights", nargs="+", default=None, metavar="NAME=VALUE",
                        help="inner env reward weights (success, topology, match, penetration), e.g. match=2")
    parser.add_argument("--max-wall-s", type=float, default=None,
                        help="stop (and save) after this many seconds even if --timesteps is not reached")
    parser.add_argument("--out", required=True)
    parser.add_argument("--n-steps", type=int, default=None, help="PPO rollout length per env (smoke tests)")
    args = parser.parse_args(argv)

    import stable_baselines3
    import torch

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    overrides = {"n_steps": args.n_steps, "batch_size": args.n_steps * args.n_envs} if args.n_steps and args.algo == "ppo" else None
    reward_weights = parse_reward_weights(args.reward_weights)
    objects = args.objects[0] if len(args.objects) == 1 and "/" not in args.objects[0] else args.objects
    # the held-out objects are all in the "primitives" set
    overlap = list(HELD_OUT) if objects == "primitives" else sorted(set([objects] if isinstance(objects, str) else objects) & set(HELD_OUT))
    if overlap:
        parser.error(f"training objects {overlap} are the evaluation's held-out objects ({', '.join(HELD_OUT)})")
    press = not args.no_press
    if args.residual and not press:
        parser.error("--residual extends the 7-D press action; it cannot go with --no-press")
    model, env, settings = build(args.algo, args.hand, args.seed, args.n_envs, args.vec, str(out), objects=objects,
                                 overrides=overrides, proposals=args.proposals, press=press, reward_weights=reward_weights,
                                 residual=args.residual, proposal_pool=args.proposal_pool)
    callback = wall_clock_stop(args.max_wall_s) if args.max_wall_s else None
    model.learn(total_timesteps=args.timesteps, progress_bar=False, callback=callback)
    wall = time.time() - start
    model.save(out / "model.zip")
    torch.save(model.policy.state_dict(), out / "policy.pt")
    env.close()
    digest = hashlib.sha256((out / "policy.pt").read_bytes()).hexdigest()
    metadata = {
        "command": "python -m cotograsp_gym.planners.rl.train " + " ".join(sys.argv[1:] if argv is None else argv),
        "algo": args.algo, "hand": args.hand, "seed": args.seed, "timesteps": int(model.num_timesteps),
        "n_envs": args.n_envs, "vec_env": args.vec, "wall_time_s": round(wall, 1),
        "algo_settings": settings, "env_id": REFINE_ENV_ID, "env_kwargs": make_env_kwargs(args.hand, objects, args.proposals, press, reward_weights, args.residual,
                                                                                    args.proposal_pool),
        "max_wall_s": args.max_wall_s,
        "held_out_objects": list(HELD_OUT),
        "observation_dim": int(model.observation_space.shape[0]), "action_dim": int(model.action_space.shape[0]),
        "policy_sha256": digest, "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                                              "numpy": np.__version__},
    }
    metadata["curve"] = learning_curve(out)
    (out / "metadata.json").write_text(json.dumps(metadata, indent=2) + "\n")
    print(json.dumps({k: metadata[k] for k in ("timesteps", "wall_time_s", "curve")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
