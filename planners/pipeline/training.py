"""The training skeleton the contact-map models share (goag and cotograsp ``train.py``).

Both models learn from handprints only (no objects): draw valid joint configurations,
pose their labelled handprints, build W over the training handprints, project labels onto
W, then train a CVAE with CE + beta KL over a seeded shuffle, evaluate on the held-out
handprints after every epoch and write a weights-only checkpoint with JSON metadata. What
differs between the two (the label projection, the batch loss, the evaluation, extra
metadata) is passed in; this module holds the rest once:

- :func:`label_metrics`: accuracy / contact IoU / zone accuracy of label maps;
- :func:`prepare_handprints`: data set, W, per-handprint labels and the network inputs;
- :func:`add_training_arguments`: the command-line options both have;
- :func:`load_training_data`: seeds, data and its one-line summary;
- :func:`train_epochs`: the epoch / batch loop with its progress lines;
- :func:`write_checkpoint`: the metadata both record, and the checkpoint write.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from planners.pipeline.checkpoint import save_checkpoint
from planners.pipeline.handprint_data import HandprintDataset, generate_handprint_dataset
from planners.pipeline.workspace import build_workspace

PROGRESS_EVERY_STEPS = 25  # ours: one progress line per 25 optimiser steps
TRAIN_LR = 1e-3  # ours; the paper uses 1e-5 over 50 epochs of 210k samples
TRAIN_THREADS = 2  # ours: the 2-core machine the checkpoints were trained on


def label_metrics(predicted: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """Accuracy over W, contact IoU (label > 0) and zone accuracy on true-contact points.

    Args:
        predicted, target: (B, N_W) integer label maps (0 = background).
    """
    contact_p, contact_t = predicted > 0, target > 0
    union = (contact_p | contact_t).sum().item()
    return {
        "accuracy": float((predicted == target).float().mean()),
        "contact_iou": float((contact_p & contact_t).sum().item() / max(1, union)),
        "zone_accuracy_on_contacts": float((predicted[contact_t] == target[contact_t]).float().mean()) if contact_t.any() else 0.0,
    }


def prepare_handprints(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int,
                       project: Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
                       chunk: int):
    """Handprints, W and labels of one training run.

    Args:
        hand: hand id.
        n_configs: valid configurations drawn (seeded by ``seed``); the last ``held_out``
            are never trained on and do not shape W.
        n_workspace, n_input: |W| and the network's input points N_P.
        project: (points (B, N, 3), normals (B, N, 3), zones (N,), W (M, 3)) -> labels
            (B, ..., M) of one chunk of handprints.
        chunk: handprints per ``project`` call.

    Returns:
        (data set, W (M, 3) float32, inputs (n, N_P, 6), labels (n, ..., M), n_train).
    """
    dataset = generate_handprint_dataset(hand, n_configs, seed)
    points, normals, zones = dataset.pose()
    n_train = n_configs - held_out
    workspace = build_workspace(points[:n_train].numpy(), n_workspace, seed)
    w = torch.as_tensor(workspace)
    labels = torch.cat([
        project(points[s : s + chunk], normals[s : s + chunk], zones, w) for s in range(0, n_configs, chunk)
    ])
    inputs = torch.cat([points[:, :n_input], normals[:, :n_input]], dim=-1).contiguous()
    return dataset, workspace, inputs, labels, n_train


def add_training_arguments(parser: argparse.ArgumentParser, configs: int, held_out: int, epochs: int, batch: int) -> None:
    """The options of both trainers, with each trainer's defaults for the data and the loop."""
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--seed", type=int, default=0, help="data, W, initialisation and (default) shuffling")
    parser.add_argument("--size", default="small", choices=("small", "paper"))
    parser.add_argument("--configs", type=int, default=configs, help="handprints generated (paper 10000)")
    parser.add_argument("--held-out", type=int, default=held_out)
    parser.add_argument("--epochs", type=int, default=epochs)
    parser.add_argument("--batch", type=int, default=batch, help="handprints per step")
    parser.add_argument("--lr", type=float, default=TRAIN_LR, help="paper 1e-5 (50 epochs of 210k samples)")
    parser.add_argument("--threads", type=int, default=TRAIN_THREADS)
    parser.add_argument("--out", type=Path, default=None, help="checkpoint path without suffix")


@dataclass(frozen=True)
class TrainingData:
    """What :func:`prepare_handprints` gives, plus the wall-clock start and data seconds."""

    dataset: HandprintDataset
    workspace: np.ndarray  # (M, 3) float32 W
    inputs: torch.Tensor  # (n, N_P, 6)
    labels: torch.Tensor  # (n, ..., M)
    n_train: int
    started: float  # time.time() at the start of the run
    data_seconds: float


def load_training_data(args: argparse.Namespace, config, prepare: Callable, what: str = "") -> TrainingData:
    """Seeds, then ``prepare(hand, configs, held_out, |W|, N_P, seed)``; prints one line
    ("data: <n> handprints<what>, W ..., contact fraction ..., <s> s")."""
    seed_everything(args)
    started = time.time()
    dataset, workspace, inputs, labels, n_train = prepare(
        args.hand, args.configs, args.held_out, config.n_workspace, config.n_input_points, args.seed
    )
    data_seconds = time.time() - started
    print(f"data: {len(dataset)} handprints{what}, W {workspace.shape}, contact fraction {float((labels > 0).float().mean()):.3f}, {data_seconds:.0f} s", flush=True)
    return TrainingData(dataset, workspace, inputs, labels, n_train, started, data_seconds)


def seed_everything(args: argparse.Namespace) -> None:
    """torch threads and the global torch / numpy seeds from ``args``."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)


def train_epochs(model: torch.nn.Module, optimiser: torch.optim.Optimizer, n_train: int, batch: int, epochs: int,
                 generator: torch.Generator, batch_loss: Callable[[torch.Tensor], tuple[torch.Tensor, dict[str, float]]],
                 evaluate: Callable[[], dict[str, float]], progress: Callable[[int], dict[str, Any]] | None = None,
                 loss_window: int | None = None, max_minutes: float = 0.0) -> list[dict[str, Any]]:
    """The epoch loop: a seeded permutation per epoch, full batches only, Adam steps.

    Args:
        n_train: training handprints (indices 0..n_train-1 are shuffled).
        batch: handprints per step.
        generator: draws each epoch's order (and whatever ``batch_loss`` draws from it).
        batch_loss: (handprint indices (batch,)) -> (loss, {"loss", "ce", "kl", ...}).
        evaluate: the held-out metrics after an epoch.
        progress: (steps so far) -> extra fields of the epoch record (placed after ``step``).
        loss_window: the epoch's train losses are the mean of its last ``loss_window`` steps
            (None: all of them).
        max_minutes: stop after this long (0 = no limit); the epoch record says so.

    Returns:
        One record per epoch (``epoch``, ``step``, progress fields, ``seconds``,
        ``stopped_early``, ``train_loss`` / ``train_ce`` / ``train_kl``, the evaluation).
    """
    history: list[dict[str, Any]] = []
    step, stopped_early = 0, False
    started = time.time()
    for epoch in range(epochs):
        order = torch.randperm(n_train, generator=generator)
        losses = []
        for start in range(0, n_train - batch + 1, batch):
            loss, parts = batch_loss(order[start : start + batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(parts)
            step += 1
            if step % PROGRESS_EVERY_STEPS == 0:
                print(f"epoch {epoch} step {step} loss {parts['loss']:.4f} ce {parts['ce']:.4f} kl {parts['kl']:.3f} ({time.time() - started:.0f} s)", flush=True)
            if max_minutes and time.time() - started > 60 * max_minutes:
                stopped_early = True
                break
        record = {"epoch": epoch + 1, "step": step, **(progress(step) if progress else {}),
                  "seconds": round(time.time() - started, 1), "stopped_early": stopped_early}
        window = losses if loss_window is None else losses[-loss_window:]
        for key in ("loss", "ce", "kl"):
            record[f"train_{key}"] = float(np.mean([p[key] for p in window]))
        record.update(evaluate())
        history.append(record)
        print(json.dumps(record), flush=True)
        if stopped_early:
            break
    return history


def write_checkpoint(model: torch.nn.Module, out: Path, planner: str, args: argparse.Namespace, argv: Sequence[str] | None,
                     dataset: HandprintDataset, n_train: int, data_seconds: float,
                     train_seconds: float, history: list[dict[str, Any]], extra: Mapping[str, Any] | None = None) -> None:
    """Write ``out``.pt + .json with the metadata both trainers record (+ ``extra``)."""
    command = f"python -m planners.{planner}.train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    metadata = {
        "planner": planner,
        "hand": args.hand,
        "seed": args.seed,
        "size": args.size,
        "command": command,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "data_hash": dataset.content_hash,
        "n_configs": len(dataset),
        "n_train": n_train,
        "n_held_out": args.held_out,
        "data_seconds": round(data_seconds, 1),
        "train_seconds": round(train_seconds, 1),
        "torch": torch.__version__,
        "metrics": history[-1] if history else {},
        "history": history,
        **(extra or {}),
    }
    save_checkpoint(model, out, metadata)
