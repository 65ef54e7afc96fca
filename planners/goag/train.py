"""Train the GOAG-style unconditioned contact-map model on handprints only (no objects).

    python -m planners.goag.train --hand shadow --seed 0

Steps: draw ``--configs`` valid joint configurations (seeded), pose their 2048-point
labelled handprints, build W over the training handprints (FPS + Morton order), project
every handprint's full zone labels onto W (the target: all zones, no template), and train
the CVAE with CE + beta KL (beta from the first epoch). The input surface is the first
``n_input_points`` points of the FPS-ordered handprint (itself an FPS subset). The last
``--held-out`` configurations are never trained on; their reconstruction accuracy is
reported after each epoch. Writes ``checkpoints/<hand>.pt`` + ``<hand>.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from planners.goag.model import CHECKPOINT_DIR, build_model
from planners.pipeline.aligned import project_labels
from planners.pipeline.checkpoint import save_checkpoint
from planners.pipeline.handprint_data import generate_handprint_dataset
from planners.pipeline.workspace import build_workspace, workspace_hash


def label_metrics(predicted: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """Accuracy over W, contact IoU (label > 0) and zone accuracy on true-contact points."""
    contact_p, contact_t = predicted > 0, target > 0
    union = (contact_p | contact_t).sum().item()
    return {
        "accuracy": float((predicted == target).float().mean()),
        "contact_iou": float((contact_p & contact_t).sum().item() / max(1, union)),
        "zone_accuracy_on_contacts": float((predicted[contact_t] == target[contact_t]).float().mean()) if contact_t.any() else 0.0,
    }


@torch.no_grad()
def evaluate(model, inputs, labels, batch: int, generator: torch.Generator) -> dict[str, float]:
    model.eval()
    recon, prior, ce = [], [], []
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        phi = model.features(x)
        mu, _ = model.posterior(phi, y)
        logits = model.decoder(phi, mu)
        ce.append(float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))) * len(x))
        recon.append(logits.argmax(-1))
        prior.append(model.sample(x, generator=generator, phi=phi))
    target = labels.long()
    out = {"held_out_ce": sum(ce) / len(inputs)}
    out.update({f"recon_{k}": v for k, v in label_metrics(torch.cat(recon), target).items()})
    out.update({f"prior_{k}": v for k, v in label_metrics(torch.cat(prior), target).items()})
    model.train()
    return out


def prepare(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int):
    dataset = generate_handprint_dataset(hand, n_configs, seed)
    points, normals, zones = dataset.pose()
    n_train = n_configs - held_out
    workspace = build_workspace(points[:n_train].numpy(), n_workspace, seed)
    w = torch.as_tensor(workspace)
    labels = torch.cat([
        project_labels(points[s : s + 64], normals[s : s + 64], zones, w).to(torch.int16)
        for s in range(0, n_configs, 64)
    ])
    inputs = torch.cat([points[:, :n_input], normals[:, :n_input]], dim=-1).contiguous()
    return dataset, workspace, inputs, labels, n_train


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", default="small", choices=("small", "paper"))
    parser.add_argument("--configs", type=int, default=2400, help="handprints generated (paper 10000)")
    parser.add_argument("--held-out", type=int, default=200)
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3, help="paper 1e-5 (50 epochs of 210k samples)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="checkpoint path without suffix")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    started = time.time()
    from planners.goag.model import goag_config

    config = goag_config(args.hand, args.size)
    dataset, workspace, inputs, labels, n_train = prepare(
        args.hand, args.configs, args.held_out, config.n_workspace, config.n_input_points, args.seed
    )
    data_seconds = time.time() - started
    print(f"data: {len(dataset)} handprints, W {workspace.shape}, contact fraction {float((labels > 0).float().mean()):.3f}, {data_seconds:.0f} s", flush=True)
    model = build_model(args.hand, torch.as_tensor(workspace), args.size)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed)
    eval_generator = torch.Generator().manual_seed(args.seed + 1)
    train_x, train_y = inputs[:n_train], labels[:n_train]
    test_x, test_y = inputs[n_train:], labels[n_train:]
    history = []
    step = 0
    train_started = time.time()
    for epoch in range(args.epochs):
        order = torch.randperm(n_train, generator=generator)
        losses = []
        for start in range(0, n_train - args.batch + 1, args.batch):
            index = order[start : start + args.batch]
            loss, parts = model.loss(train_x[index], train_y[index].long())
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(parts)
            step += 1
            if step % 25 == 0:
                print(f"epoch {epoch} step {step} loss {parts['loss']:.4f} ce {parts['ce']:.4f} kl {parts['kl']:.3f} ({time.time() - train_started:.0f} s)", flush=True)
        record = {"epoch": epoch + 1, "step": step, "seconds": round(time.time() - train_started, 1)}
        for key in ("loss", "ce", "kl"):
            record[f"train_{key}"] = float(np.mean([p[key] for p in losses]))
        record.update(evaluate(model, test_x, test_y, 32, eval_generator))
        history.append(record)
        print(json.dumps(record), flush=True)
    out = args.out or CHECKPOINT_DIR / args.hand
    command = "python -m planners.goag.train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    metadata = {
        "planner": "goag",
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
        "train_seconds": round(time.time() - train_started, 1),
        "torch": torch.__version__,
        "metrics": history[-1] if history else {},
        "history": history,
    }
    save_checkpoint(model, out, metadata)
    assert metadata and workspace_hash(workspace)
    print(f"wrote {Path(out).with_suffix('.pt')} ({time.time() - started:.0f} s total)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
