"""Train the hand-agnostic contact-map CVAE on the grasp datasets of both hands, pooled.

    python -m cotograsp_gym.planners.gendexgrasp_style.train --seed 0

Steps: load every ``--hands`` dataset (``--dataset [HAND=]PATH`` overrides the shipped
file of a hand; a bare PATH is read for the hand its metadata names), hold out
``--held-out`` training objects (a seeded choice; their grasps are never trained on), turn
every grasp into a contact map on its object's seeded point pool
(:mod:`.training_data`), train the CVAE (:mod:`.model`) with Adam for ``--epochs`` epochs
(or until ``--max-minutes``), evaluate the held-out grasps after every epoch and keep the
epoch with the lowest held-out reconstruction error (GenDexGrasp keeps its best validation
epoch the same way). Writes ``checkpoints/contact_cvae.pt`` + ``.json`` with the command,
seed, config, the datasets' sha256, the curve, the wall time and the held-out metrics.

Reproducible: one torch thread, every draw from ``--seed`` (same seed, same weights on CPU).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.hands import available_hands
from cotograsp_gym.file_integrity import read_json_object
from cotograsp_gym.planners.gendexgrasp_style.checkpoint import CHECKPOINT_DIR, CHECKPOINT_NAME, save_checkpoint
from cotograsp_gym.planners.gendexgrasp_style.model import (
    PAPER_CONFIG,
    SMALL_CPU_CONFIG,
    ContactCVAE,
    CVAEConfig,
    cvae_loss,
    kl_weight_at,
    weighted_rmse,
)
from cotograsp_gym.planners.gendexgrasp_style.training_data import (
    POOL_POINTS,
    ContactMapData,
    build_contact_maps,
    training_batch,
)
from cotograsp_gym.planners.grasp_dataset.dataset import load_grasp_dataset, shipped_dataset_path

HELD_OUT_OBJECTS = 8  # ours: training objects held out for validation (of 64)
PRIOR_SAMPLES = 8  # ours: prior maps per held-out grasp for the best-of-k error
CONFIGS = {"small": SMALL_CPU_CONFIG, "paper": PAPER_CONFIG}


def parse_datasets(items: list[str] | None, hands: list[str]) -> dict[str, Path | None]:
    """``--dataset`` items -> {hand: path or None (shipped)} for ``hands``.

    Raises:
        ValueError: a hand that is not in ``hands`` or a bare path without readable metadata.
    """
    paths: dict[str, Path | None] = {hand: None for hand in hands}
    for item in items or []:
        hand, sep, path = item.partition("=")
        if not sep:
            path = item
            meta = read_json_object(Path(path).with_suffix(".json"), required=("hand",))
            hand = str(meta["hand"])
        if hand not in paths:
            raise ValueError(f"--dataset {item!r}: hand {hand!r} is not one of --hands {hands}")
        paths[hand] = Path(path)
    return paths


def held_out_objects(object_ids: tuple[str, ...], count: int, seed: int) -> tuple[str, ...]:
    """A seeded choice of ``count`` objects (sorted)."""
    if count <= 0:
        return ()
    rng = np.random.default_rng([int(seed), 7])
    chosen = rng.choice(len(object_ids), size=min(count, max(0, len(object_ids) - 1)), replace=False)
    return tuple(sorted(object_ids[i] for i in chosen))


@torch.no_grad()
def evaluate(model: ContactCVAE, data: ContactMapData, n_points: int, seed: int) -> dict[str, float]:
    """Held-out errors (attention-weighted RMS, GenDexGrasp's metric, and plain RMS) of the
    posterior-mean reconstruction, of one prior sample and of the best of PRIOR_SAMPLES, and of
    the constant map at the training mean (the floor a map that ignores the object reaches)."""
    if len(data) == 0:
        return {}
    model.eval()
    generator = torch.Generator().manual_seed(int(seed))
    alpha = model.config.attention_alpha
    sums: dict[str, float] = {}
    for start in range(0, len(data), 64):
        grasps = torch.arange(start, min(len(data), start + 64))
        points, normals, target = training_batch(data, grasps, n_points, generator, rotate=False, jitter_m=0.0)
        mu, _ = model.posterior(points, normals, target)
        recon = model.decode(points, normals, mu)
        samples = torch.stack([model.sample(points, normals, generator) for _ in range(PRIOR_SAMPLES)])
        errors = torch.stack([weighted_rmse(target, s, alpha) for s in samples])  # (K, B)
        values = {
            "recon_weighted_rmse": weighted_rmse(target, recon, alpha),
            "recon_rmse": ((recon - target) ** 2).mean(dim=1).sqrt(),
            "prior_weighted_rmse": errors[0],
            "prior_best_of_k_weighted_rmse": errors.min(dim=0).values,
            "prior_rmse": ((samples[0] - target) ** 2).mean(dim=1).sqrt(),
        }
        for key, value in values.items():
            sums[key] = sums.get(key, 0.0) + float(value.sum())
    model.train()
    return {key: round(value / len(data), 5) for key, value in sums.items()}


def train(model: ContactCVAE, train_data: ContactMapData, held_out: ContactMapData, seed: int,
          epochs: int, max_minutes: float = float("inf"), max_steps: int | None = None,
          log=print) -> tuple[ContactCVAE, list[dict], dict]:
    """Adam on the CVAE loss; returns (best model, curve, best record)."""
    config = model.config
    generator = torch.Generator().manual_seed(int(seed))
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    steps_per_epoch = max(1, len(train_data) // config.batch_size)
    total_steps = epochs * steps_per_epoch if max_steps is None else min(max_steps, epochs * steps_per_epoch)
    started, step, curve = time.perf_counter(), 0, []
    best: dict = {"epoch": -1, "held_out": {}, "state": None}
    model.train()
    stopped = None
    for epoch in range(epochs):
        order = torch.randperm(len(train_data), generator=generator)
        losses = []
        for b in range(steps_per_epoch):
            if step >= total_steps or (time.perf_counter() - started) / 60.0 > max_minutes:
                stopped = "max_steps" if step >= total_steps else "max_minutes"
                break
            grasps = order[b * config.batch_size : (b + 1) * config.batch_size]
            points, normals, target = training_batch(train_data, grasps, config.n_points, generator,
                                                     config.rotate, config.jitter_m)
            loss, parts = cvae_loss(model, points, normals, target, kl_weight_at(config, epoch), generator)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(parts)
            step += 1
        if not losses:
            break
        record = {"epoch": epoch + 1, "step": step, "seconds": round(time.perf_counter() - started, 1),
                  **{f"train_{k}": round(float(np.mean([p[k] for p in losses])), 5) for k in losses[0]}}
        record["held_out"] = evaluate(model, held_out, config.n_points, seed + 1)
        curve.append(record)
        log(f"epoch {epoch + 1}: {record}")
        score = record["held_out"].get("recon_weighted_rmse", -float(epoch))
        if best["state"] is None or score < best["held_out"].get("recon_weighted_rmse", float("inf")):
            best = {"epoch": epoch + 1, "held_out": record["held_out"],
                    "state": {k: v.clone() for k, v in model.state_dict().items()}}
        if stopped:
            break
    if best["state"] is not None:
        model.load_state_dict(best["state"])
    return model.eval(), curve, {"epoch": best["epoch"], "held_out": best["held_out"], "stopped": stopped}


def dataset_record(hand: str, path: Path | None) -> dict:
    """What identifies a dataset file: its path and the arrays sha256 its metadata records."""
    npz = Path(path).with_suffix(".npz") if path is not None else shipped_dataset_path(hand)
    meta = read_json_object(npz.with_suffix(".json"))
    return {"path": str(npz), "arrays_sha256": meta.get("arrays_sha256"), "n_grasps": meta.get("n_grasps")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hands", nargs="+", default=None, help="hands whose datasets are pooled (default: every installed hand)")
    parser.add_argument("--dataset", action="append", metavar="[HAND=]PATH",
                        help="a grasp dataset (.npz) to use instead of the shipped one of its hand")
    parser.add_argument("--size", choices=sorted(CONFIGS), default="small")
    parser.add_argument("--epochs", type=int, default=None, help="default: the config's")
    parser.add_argument("--max-minutes", type=float, default=float("inf"))
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--held-out", type=int, default=HELD_OUT_OBJECTS)
    parser.add_argument("--pool-points", type=int, default=POOL_POINTS)
    parser.add_argument("--out", type=Path, default=CHECKPOINT_DIR / CHECKPOINT_NAME)
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)  # docs/sources.md#torch-threads: reproducible weights on CPU
    torch.manual_seed(args.seed)
    started = time.perf_counter()
    if args.hands is None:
        args.hands = list(available_hands())  # the model is hand-agnostic: every hand pooled
    paths = parse_datasets(args.dataset, args.hands)
    datasets = [load_grasp_dataset(hand, paths[hand]) for hand in args.hands]
    config: CVAEConfig = CONFIGS[args.size]
    data = build_contact_maps(datasets, args.pool_points, seed=args.seed)
    data_seconds = time.perf_counter() - started
    held = held_out_objects(data.object_ids, args.held_out, args.seed)
    is_held = np.isin(np.asarray(data.object_ids)[data.grasp_object], held)
    train_data, held_data = data.subset(np.flatnonzero(~is_held)), data.subset(np.flatnonzero(is_held))
    print(f"{len(train_data)} training grasps, {len(held_data)} held out on {list(held)} ({data_seconds:.0f} s)")
    model = ContactCVAE(config)
    epochs = int(args.epochs if args.epochs is not None else config.epochs)
    train_started = time.perf_counter()
    model, curve, best = train(model, train_data, held_data, args.seed, epochs, args.max_minutes, args.max_steps)
    command = "python -m cotograsp_gym.planners.gendexgrasp_style.train " + shlex.join(
        sys.argv[1:] if argv is None else list(argv))
    metadata = {
        "planner": "gendexgrasp-style",
        "command": command.strip(),
        "seed": args.seed,
        "size": args.size,
        "hands": list(args.hands),
        "datasets": {hand: dataset_record(hand, paths[hand]) for hand in args.hands},
        "grasps_per_hand": {hand: int(sum(h == hand for h in train_data.grasp_hand)) for hand in args.hands},
        "n_train": len(train_data),
        "n_held_out": len(held_data),
        "held_out_objects": list(held),
        "pool_points": args.pool_points,
        "epochs_requested": epochs,
        "best_epoch": best["epoch"],
        "stopped": best["stopped"],
        "held_out_metrics": best["held_out"],
        "curve": curve,
        "data_seconds": round(data_seconds, 1),
        "train_seconds": round(time.perf_counter() - train_started, 1),
        "wall_seconds": round(time.perf_counter() - started, 1),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }
    save_checkpoint(model, args.out, metadata)
    print(f"wrote {Path(args.out).with_suffix('.pt')} ({metadata['wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
