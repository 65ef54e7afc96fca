"""Train the D(R, O) network of one hand on its grasp dataset.

    python -m cotograsp_gym.planners.dro_style.train --hand shadow --seed 0

Steps: load the dataset (``--dataset``, default the shipped one), hold out ``--held-out``
training objects (seeded choice), pose every grasp's robot cloud, then ``--steps`` Adam steps
on batches of ``--batch`` grasps (learning rate cosine-decayed to 10 %): L1 on D(R, O)
+ beta x (sqrt(1 + KL^2) - 1) (DRO-Grasp
``model/module.py``), gradients clipped to norm 0.1 (DRO ``train.py`` gradient_clip_val).
Every ``--eval-every`` steps and at the end the held-out grasps are scored with prior samples
(z ~ N(0, I), as the planner draws them). Writes ``checkpoints/<hand>.pt`` + ``<hand>.json``
(command, seed, config, dataset sha256, curve, wall time, held-out metrics).
Deterministic for a seed on the CPU with one thread.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.file_integrity import sha256_of_file
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.dro_style.grasp_recovery import multilaterate, rigidify
from cotograsp_gym.planners.dro_style.model import CHECKPOINT_DIR, CONFIGS, DRONetwork, kl_divergence, save_checkpoint
from cotograsp_gym.planners.dro_style.robot_cloud import RobotCloud
from cotograsp_gym.planners.dro_style.training_data import GraspTargets, make_batch
from cotograsp_gym.planners.grasp_dataset.dataset import GraspDataset, load_grasp_dataset, shipped_dataset_path

LEARNING_RATE = 1e-3  # ours: DRO-Grasp configs/train.yaml lr 1e-4 over 200 epochs; 10x for a ~12 min budget
KL_WEIGHT = 0.01  # DRO-Grasp configs/train.yaml loss_kl_weight
GRADIENT_CLIP = 0.1  # DRO-Grasp train.py gradient_clip_val
BATCH = 16  # ours: DRO-Grasp configs/dataset/cmap_dataset.yaml batch_size 8 per GPU on 8 GPUs; 16 on one CPU thread
STEPS = 3000  # ours: ~12 min per hand at 0.22 s a step on one loaded thread (README "Training")
FINAL_LR_SHARE = 0.1  # ours: cosine decay of the learning rate to 10 % at the last step
HELD_OUT_OBJECTS = 8  # ours (the learned-baseline brief): ~8 training objects held out
EVAL_EVERY = 500  # ours: steps between held-out evaluations
EVAL_GRASPS = 128  # ours: held-out grasps scored per evaluation (the same ones every time)
CONTACT_M = 0.02  # ours: D entries below 2 cm count as the contact region in the metrics


def split_objects(dataset: GraspDataset, n_held_out: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train grasp indices, held-out grasp indices): ``n_held_out`` objects drawn from ``seed``."""
    objects = np.arange(len(dataset.object_ids))
    n_held_out = min(int(n_held_out), max(0, len(objects) - 1))
    held = np.random.default_rng([int(seed), 7]).choice(objects, size=n_held_out, replace=False)
    mask = np.isin(dataset.object_index, held)
    return np.flatnonzero(~mask), np.flatnonzero(mask)


@torch.no_grad()
def evaluate(model: DRONetwork, targets: GraspTargets, indices: np.ndarray, cloud: RobotCloud, seed: int) -> dict[str, float]:
    """Held-out scores of prior samples (z ~ N(0, I)) and posterior means on ``indices``."""
    model.eval()
    rng = np.random.default_rng([int(seed), 11])
    generator = torch.Generator().manual_seed(int(seed) + 11)
    sums = {"l1_prior_m": 0.0, "l1_posterior_m": 0.0, "contact_l1_prior_m": 0.0, "point_error_prior_m": 0.0,
            "point_error_rigid_prior_m": 0.0, "kl": 0.0}
    for start in range(0, len(indices), BATCH):
        batch = make_batch(targets, indices[start : start + BATCH], cloud, model.config.n_object_points, rng)
        robot, obj = model.features(batch.robot_pc, batch.object_pc)
        grasp = torch.cat([torch.cat([batch.target_pc, robot], -1), torch.cat([batch.object_pc, obj], -1)], dim=1)
        mu, logvar = model.posterior(grasp)
        prior = model.distances(robot, obj, torch.randn(mu.shape, generator=generator))
        posterior = model.distances(robot, obj, mu)
        n = len(mu)
        contact = batch.distances_m < CONTACT_M
        sums["l1_prior_m"] += float((prior - batch.distances_m).abs().mean()) * n
        sums["l1_posterior_m"] += float((posterior - batch.distances_m).abs().mean()) * n
        sums["contact_l1_prior_m"] += float((prior - batch.distances_m).abs()[contact].mean()) * n if contact.any() else 0.0
        points = multilaterate(prior, batch.object_pc)
        sums["point_error_prior_m"] += float((points - batch.target_pc).norm(dim=-1).mean()) * n
        sums["point_error_rigid_prior_m"] += float((rigidify(cloud, points) - batch.target_pc).norm(dim=-1).mean()) * n
        sums["kl"] += float(kl_divergence(mu, logvar).mean()) * n
    model.train()
    return {k: round(v / max(1, len(indices)), 6) for k, v in sums.items()}


def train(dataset: GraspDataset, config_name: str = "small", seed: int = 0, steps: int = STEPS, batch: int = BATCH,
          lr: float = LEARNING_RATE, kl_weight: float = KL_WEIGHT, held_out: int = HELD_OUT_OBJECTS,
          eval_every: int = EVAL_EVERY, augment: bool = True, log=print) -> tuple[DRONetwork, dict]:
    """Train a network on ``dataset``; returns (model in eval mode, metadata without command)."""
    torch.manual_seed(seed)
    started = time.perf_counter()
    config = CONFIGS[config_name]
    hand = load_hand(dataset.hand_id)
    cloud = RobotCloud.build(hand, config.n_robot_points)
    train_idx, held_idx = split_objects(dataset, held_out, seed)
    if len(train_idx) == 0:
        raise ValueError(f"dataset of hand {dataset.hand_id} leaves no training grasp after holding out {held_out} objects")
    targets = GraspTargets.build(dataset, cloud)
    eval_idx = np.random.default_rng([seed, 5]).permutation(held_idx)[:EVAL_GRASPS] if len(held_idx) else held_idx
    model = DRONetwork(config)
    model.train()
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng([seed, 3])
    generator = torch.Generator().manual_seed(seed)
    curve, window = [], []
    prepared_s = time.perf_counter() - started
    for step in range(1, int(steps) + 1):
        share = FINAL_LR_SHARE + (1.0 - FINAL_LR_SHARE) * 0.5 * (1.0 + np.cos(np.pi * (step - 1) / max(1, int(steps))))
        for group in optimiser.param_groups:
            group["lr"] = lr * share
        chosen = train_idx[rng.integers(len(train_idx), size=batch)]
        b = make_batch(targets, chosen, cloud, config.n_object_points, rng, augment=augment)
        distances, mu, logvar = model(b.robot_pc, b.object_pc, b.target_pc, generator)
        l1 = (distances - b.distances_m).abs().mean()
        kl = kl_divergence(mu, logvar).mean()
        loss = l1 + kl_weight * (torch.sqrt(1.0 + kl**2) - 1.0)  # DRO-Grasp model/module.py KL form
        optimiser.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), GRADIENT_CLIP)
        optimiser.step()
        window.append((float(loss.detach()), float(l1.detach()), float(kl.detach())))
        if step % eval_every == 0 or step == steps:
            mean = np.mean(window, axis=0)
            entry = {"step": step, "s": round(time.perf_counter() - started, 1), "loss": round(float(mean[0]), 6),
                     "l1_m": round(float(mean[1]), 6), "kl": round(float(mean[2]), 4)}
            if len(eval_idx):
                entry["held_out"] = evaluate(model, targets, eval_idx, cloud, seed)
            curve.append(entry)
            window = []
            log(entry)
    model.eval()
    metadata = {
        "hand": dataset.hand_id, "seed": int(seed), "config_name": config_name, "steps": int(steps),
        "batch": int(batch), "learning_rate": lr, "kl_weight": kl_weight, "augment_rotation": bool(augment),
        "n_train_grasps": int(len(train_idx)), "n_held_out_grasps": int(len(held_idx)),
        "held_out_objects": sorted({dataset.object_of(i) for i in held_idx}),
        "curve": curve, "held_out_metrics": curve[-1].get("held_out") if curve else None,
        "prepare_s": round(prepared_s, 1), "wall_s": round(time.perf_counter() - started, 1),
        "torch_threads": torch.get_num_threads(), "torch_version": torch.__version__,
    }
    return model, metadata


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--hand", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dataset", default=None, help="grasp dataset .npz (default: the shipped one)")
    parser.add_argument("--config", default="small", choices=sorted(CONFIGS))
    parser.add_argument("--steps", type=int, default=STEPS)
    parser.add_argument("--batch", type=int, default=BATCH)
    parser.add_argument("--lr", type=float, default=LEARNING_RATE)
    parser.add_argument("--held-out", type=int, default=HELD_OUT_OBJECTS)
    parser.add_argument("--eval-every", type=int, default=EVAL_EVERY)
    parser.add_argument("--no-augment", action="store_true", help="no random rotation of object + grasp")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=None, help="checkpoint path without suffix (default checkpoints/<hand>)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    dataset = load_grasp_dataset(args.hand, args.dataset)
    data_path = Path(args.dataset).with_suffix(".npz") if args.dataset else shipped_dataset_path(args.hand)
    model, metadata = train(dataset, args.config, args.seed, args.steps, args.batch, args.lr, KL_WEIGHT,
                            args.held_out, args.eval_every, not args.no_augment)
    metadata["command"] = "python -m cotograsp_gym.planners.dro_style.train " + shlex.join(sys.argv[1:] if argv is None else argv)
    metadata["dataset_sha256"] = sha256_of_file(data_path)
    metadata["dataset_n_grasps"] = len(dataset)
    out = Path(args.out) if args.out else CHECKPOINT_DIR / args.hand
    save_checkpoint(model, out, metadata)
    print(f"wrote {out.with_suffix('.pt')} and {out.with_suffix('.json')} ({metadata['wall_s']} s)")


if __name__ == "__main__":
    main()
