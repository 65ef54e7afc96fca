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
- :func:`kl_per_dim`, :func:`kl_penalty`, :func:`beta_at`: the KL term against posterior
  collapse (free bits: a per-dimension KL floor; linear beta warm-up);
- :func:`sample_diversity`: how much prior samples of one input differ (the measure of
  whether z matters);
- :class:`PlateauSchedule`: learning-rate halving on a validation plateau + early stopping
  (best weights restored);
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

from cotograsp_gym.planners.pipeline.checkpoint import save_checkpoint
from cotograsp_gym.planners.pipeline.handprint_data import HandprintDataset, generate_handprint_dataset
from cotograsp_gym.planners.pipeline.nets import kl_penalty, kl_per_dim  # noqa: F401  (re-exported: the trainers' KL term)
from cotograsp_gym.planners.pipeline.workspace import build_workspace

PROGRESS_EVERY_STEPS = 25  # ours: one progress line per 25 optimiser steps
TRAIN_LR = 1e-3  # ours; the paper uses 1e-5 over 50 epochs of 210k samples
TRAIN_THREADS = 2  # ours: the 2-core machine the checkpoints were trained on
FREE_BITS_NATS = 0.0  # the reference: no KL floor (its KL collapsed to ~0.001 in our cotograsp runs)
LR_PLATEAU_FACTOR = 0.5  # ours: halve the learning rate when the validation loss stops falling
LR_PLATEAU_PATIENCE = 1  # ours: ... after this many validations without improvement
EARLY_STOP_PATIENCE = 3  # ours: stop after this many validations without improvement
PLATEAU_MIN_DELTA = 1e-3  # ours: relative improvement that counts (0.1 %)
MIN_LR = 1e-5  # the paper's learning rate: the schedule never goes below it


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


def beta_at(step: int, beta: float, warmup_steps: int = 0) -> float:
    """Linear KL warm-up: beta * min(1, step / warmup_steps) (0 = beta from the first step)."""
    if warmup_steps <= 0:
        return beta
    return beta * min(1.0, step / warmup_steps)


@torch.no_grad()
def sample_diversity(samples: torch.Tensor) -> dict[str, float]:
    """How different S decoded label maps of the same input are.

    Args:
        samples: (S, B, N_W) integer label maps: S prior samples of each of B inputs.

    Returns:
        ``pairwise_contact_iou``: mean over inputs and sample pairs of the contact-set IoU
        (1 = all samples identical; two empty maps count as identical);
        ``diversity_1_minus_iou``: 1 - that; ``pairwise_label_hamming``: mean fraction of W
        points whose label differs between two samples; ``distinct_zone_sets``: mean number
        of different zone sets among the S samples (1 = always the same zones);
        ``zone_set_disagreement``: share of sample pairs whose zone sets differ.
    """
    s, b, _ = samples.shape
    if s < 2:
        raise ValueError("sample_diversity needs at least 2 samples per input")
    contact = samples > 0
    ious, hamming, differ = [], [], []
    zone_sets = [[frozenset(torch.unique(samples[i, j][samples[i, j] > 0]).tolist()) for j in range(b)] for i in range(s)]
    for i in range(s):
        for j in range(i + 1, s):
            inter = (contact[i] & contact[j]).sum(-1).float()
            union = (contact[i] | contact[j]).sum(-1).float()
            ious.append(torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union)))
            hamming.append((samples[i] != samples[j]).float().mean(-1))
            differ.append(torch.tensor([zone_sets[i][k] != zone_sets[j][k] for k in range(b)], dtype=torch.float32))
    iou = float(torch.stack(ious).mean())
    return {
        "pairwise_contact_iou": iou,
        "diversity_1_minus_iou": 1.0 - iou,
        "pairwise_label_hamming": float(torch.stack(hamming).mean()),
        "distinct_zone_sets": float(np.mean([len({zone_sets[i][k] for i in range(s)}) for k in range(b)])),
        "zone_set_disagreement": float(torch.stack(differ).mean()),
    }


class PlateauSchedule:
    """Learning-rate halving on a validation plateau, early stopping, best weights kept.

    Call :meth:`update` with each validation loss (lower is better). An improvement is a
    relative drop of more than ``min_delta``; after ``lr_patience`` validations without one
    the learning rate is multiplied by ``factor`` (not below ``min_lr``); after
    ``stop_patience`` validations without one :attr:`stop` becomes True. The best model's
    weights are copied (``best_state``) so the caller can restore them.
    """

    def __init__(self, optimiser: torch.optim.Optimizer | None, model: torch.nn.Module | None = None,
                 factor: float = LR_PLATEAU_FACTOR, lr_patience: int = LR_PLATEAU_PATIENCE,
                 stop_patience: int = EARLY_STOP_PATIENCE, min_delta: float = PLATEAU_MIN_DELTA, min_lr: float = MIN_LR):
        self.optimiser, self.model = optimiser, model
        self.factor, self.lr_patience, self.stop_patience = factor, lr_patience, stop_patience
        self.min_delta, self.min_lr = min_delta, min_lr
        self.best = float("inf")
        self.best_step: int | None = None
        self.best_state: dict[str, torch.Tensor] | None = None
        self.bad = 0  # validations since the last improvement
        self.bad_since_lr = 0
        self.stop = False

    @property
    def lr(self) -> float | None:
        return None if self.optimiser is None else float(self.optimiser.param_groups[0]["lr"])

    def update(self, value: float, step: int) -> bool:
        """Record one validation loss; True when it is a new best."""
        if value < self.best * (1.0 - self.min_delta):
            self.best, self.best_step, self.bad, self.bad_since_lr = float(value), step, 0, 0
            if self.model is not None:
                self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            return True
        self.bad += 1
        self.bad_since_lr += 1
        if self.optimiser is not None and self.bad_since_lr >= self.lr_patience:
            for group in self.optimiser.param_groups:
                group["lr"] = min(group["lr"], max(self.min_lr, group["lr"] * self.factor))  # never raised
            self.bad_since_lr = 0
        self.stop = self.bad >= self.stop_patience
        return False

    def restore_best(self) -> bool:
        """Load the best weights into the model (False if there are none)."""
        if self.model is None or self.best_state is None:
            return False
        self.model.load_state_dict(self.best_state)
        return True


def prepare_handprints(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int,
                       project: Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
                       chunk: int, workspace: np.ndarray | None = None):
    """Handprints, W and labels of one training run.

    Args:
        hand: hand id.
        n_configs: valid configurations drawn (seeded by ``seed``); the last ``held_out``
            are never trained on and do not shape W.
        n_workspace, n_input: |W| and the network's input points N_P.
        project: (points (B, N, 3), normals (B, N, 3), zones (N,), W (M, 3)) -> labels
            (B, ..., M) of one chunk of handprints.
        chunk: handprints per ``project`` call.
        workspace: (M, 3) a given W (e.g. a warm start's) instead of building one.

    Returns:
        (data set, W (M, 3) float32, inputs (n, N_P, 6), labels (n, ..., M), n_train).
    """
    dataset = generate_handprint_dataset(hand, n_configs, seed)
    points, normals, zones = dataset.pose()
    n_train = n_configs - held_out
    if workspace is None:
        workspace = build_workspace(points[:n_train].numpy(), n_workspace, seed)
    workspace = np.asarray(workspace, dtype=np.float32)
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
    parser.add_argument("--free-bits", type=float, default=FREE_BITS_NATS, help="per-dimension KL floor in nats (0 = off)")
    parser.add_argument("--beta-warmup-steps", type=int, default=0, help="linear KL warm-up over this many steps (0 = off)")
    parser.add_argument("--val", type=int, default=0, help="handprints before the held-out ones used for the LR schedule / early stopping (0 = none)")
    parser.add_argument("--eval-every", type=int, default=0, help="validate every this many steps (0 = at epoch ends only)")
    parser.add_argument("--max-steps", type=int, default=0, help="stop after this many optimiser steps (0 = no limit)")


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


def load_training_data(args: argparse.Namespace, config, prepare: Callable, what: str = "",
                       workspace: np.ndarray | None = None) -> TrainingData:
    """Seeds, then ``prepare(hand, configs, held_out, |W|, N_P, seed[, workspace=W])``; prints
    one line ("data: <n> handprints<what>, W ..., contact fraction ..., <s> s")."""
    seed_everything(args)
    started = time.time()
    extra = {} if workspace is None else {"workspace": workspace}
    dataset, workspace, inputs, labels, n_train = prepare(
        args.hand, args.configs, args.held_out, config.n_workspace, config.n_input_points, args.seed, **extra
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
                 generator: torch.Generator, batch_loss: Callable[[torch.Tensor, int], tuple[torch.Tensor, dict[str, float]]],
                 evaluate: Callable[[], dict[str, float]], progress: Callable[[int], dict[str, Any]] | None = None,
                 loss_window: int | None = None, max_minutes: float = 0.0, max_steps: int = 0,
                 validate: Callable[[], float] | None = None, schedule: PlateauSchedule | None = None,
                 eval_every: int = 0, partial_evaluate: Callable[[], dict[str, float]] | None = None) -> list[dict[str, Any]]:
    """The epoch loop: a seeded permutation per epoch, full batches only, Adam steps.

    Args:
        n_train: training handprints (indices 0..n_train-1 are shuffled).
        batch: handprints per step.
        generator: draws each epoch's order (and whatever ``batch_loss`` draws from it).
        batch_loss: (handprint indices (batch,), step so far) -> (loss, {"loss", "ce", "kl", ...}).
        evaluate: the held-out metrics of a record (after an epoch, or every ``eval_every``).
        progress: (steps so far) -> extra fields of the record (placed after ``step``).
        loss_window: a record's train losses are the mean of its last ``loss_window`` steps
            (None: all of them).
        max_minutes: stop after this long (0 = no limit); the record says so.
        max_steps: stop after this many steps (0 = no limit).
        validate: () -> validation loss (lower is better), fed to ``schedule`` at every record.
        schedule: learning-rate plateau / early stopping; when it stops training, or at the
            end, the best validated weights are restored (and the last record says which).
        eval_every: also make a record every this many steps (0 = at epoch ends only).
        partial_evaluate: the metrics of those mid-epoch records (None = ``evaluate``; a
            cheaper one keeps frequent validation affordable).

    Returns:
        One record per evaluation point (``epoch``, ``step``, progress fields, ``seconds``,
        ``stopped_early``, ``train_loss`` / ``train_ce`` / ``train_kl``, ``val_loss`` and
        ``lr`` when validated, the evaluation).
    """
    history: list[dict[str, Any]] = []
    step, stopped_early, stop_reason = 0, False, None
    started = time.time()
    losses: list[dict[str, float]] = []

    def record(epoch: float, partial: bool = False) -> None:
        nonlocal losses
        metrics = (partial_evaluate or evaluate) if partial else evaluate
        history.append(_history_record(epoch, step, started, stopped_early, losses, progress, loss_window, validate,
                                       schedule, metrics))
        losses = []

    for epoch in range(epochs):
        order = torch.randperm(n_train, generator=generator)
        for start in range(0, n_train - batch + 1, batch):
            losses.append(_optimiser_step(optimiser, batch_loss, order[start : start + batch], step))
            step += 1
            if step % PROGRESS_EVERY_STEPS == 0:
                parts = losses[-1]
                print(f"epoch {epoch} step {step} loss {parts['loss']:.4f} ce {parts['ce']:.4f} kl {parts['kl']:.3f} ({time.time() - started:.0f} s)", flush=True)
            limit = _limit_reached(step, started, max_minutes, max_steps)
            if limit is not None:
                stopped_early, stop_reason = True, limit
                break
            if eval_every and step % eval_every == 0 and start + 2 * batch <= n_train:
                record(round(epoch + (start + batch) / n_train, 3), partial=True)  # fractional epoch
                if schedule is not None and schedule.stop:
                    stopped_early, stop_reason = True, "early_stopping"
                    break
        if stopped_early and stop_reason == "early_stopping":
            break
        record(epoch + 1)
        if stopped_early or (schedule is not None and schedule.stop):
            stop_reason = stop_reason or "early_stopping"
            stopped_early = True
            break
    _close_history(history, schedule, step, stop_reason, evaluate)
    return history


def _optimiser_step(optimiser: torch.optim.Optimizer, batch_loss: Callable, index: torch.Tensor, step: int) -> dict[str, float]:
    """One Adam step on the loss of handprints ``index`` (batch,) -> the loss's parts."""
    loss, parts = batch_loss(index, step)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return parts


def _limit_reached(step: int, started: float, max_minutes: float, max_steps: int) -> str | None:
    """"max_minutes" or "max_steps" when that limit (0 = none) is reached, else None."""
    if max_minutes and time.time() - started > 60 * max_minutes:
        return "max_minutes"
    if max_steps and step >= max_steps:
        return "max_steps"
    return None


def _history_record(epoch: float, step: int, started: float, stopped_early: bool, losses: list[dict[str, float]],
                    progress, loss_window: int | None, validate, schedule: PlateauSchedule | None,
                    metrics: Callable[[], dict[str, float]]) -> dict[str, Any]:
    """One record of :func:`train_epochs` (printed as a JSON line): the mean train losses of the
    last ``loss_window`` steps since the previous record, the validation loss fed to
    ``schedule``, then ``metrics()``."""
    rec = {"epoch": epoch, "step": step, **(progress(step) if progress else {}),
           "seconds": round(time.time() - started, 1), "stopped_early": stopped_early}
    window = losses if loss_window is None else losses[-loss_window:]
    for key in ("loss", "ce", "kl"):
        rec[f"train_{key}"] = float(np.mean([p[key] for p in window])) if window else float("nan")
    if validate is not None:
        rec["val_loss"] = float(validate())
        if schedule is not None:
            rec["lr"] = schedule.lr
            rec["val_best"] = schedule.update(rec["val_loss"], step)
    rec.update(metrics())
    print(json.dumps(rec), flush=True)
    return rec


def _close_history(history: list[dict[str, Any]], schedule: PlateauSchedule | None, step: int, stop_reason: str | None,
                   evaluate: Callable[[], dict[str, float]]) -> None:
    """Mark the last record with the stop reason; with a schedule, restore the best validated
    weights and, if they are not the last step's, add their evaluation as a final record."""
    if schedule is not None and history and schedule.restore_best():
        history[-1]["stop_reason"] = stop_reason
        history[-1]["restored_best_step"] = schedule.best_step
        if schedule.best_step != step:
            history.append({"restored_best_step": schedule.best_step, "step": step, "stop_reason": stop_reason,
                            "val_loss": schedule.best, **evaluate()})
            print(json.dumps(history[-1]), flush=True)
    elif history:
        history[-1]["stop_reason"] = stop_reason


def write_checkpoint(model: torch.nn.Module, out: Path, planner: str, args: argparse.Namespace, argv: Sequence[str] | None,
                     dataset: HandprintDataset, n_train: int, data_seconds: float,
                     train_seconds: float, history: list[dict[str, Any]], extra: Mapping[str, Any] | None = None) -> None:
    """Write ``out``.pt + .json with the metadata both trainers record (+ ``extra``)."""
    command = f"python -m cotograsp_gym.planners.{planner}.train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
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
