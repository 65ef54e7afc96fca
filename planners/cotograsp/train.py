"""Train the CoToGrasp topology-conditioned contact-map model on handprints x templates
(object-agnostic: no objects at all).

    python -m planners.cotograsp.train --hand shadow --seed 0

Steps: draw ``--configs`` valid joint configurations (seeded), pose their 2048-point
labelled handprints, build W over the training handprints (FPS + Morton order), and project
every handprint onto W once per template of the hand (only the template's zones may label
W; the aligned distance, contact value with threshold 0.8, as ``project_labels(zones=...)``
does, but in one pass per handprint: the per-zone minimum aligned distance, then per
template the minimum over its zones). The data set is handprints x templates (reference
5.1). Each step takes ``--batch`` handprints and ``--templates`` of their templates (0 = all
of them): the DGCNN and kNN projection run once per handprint and the template-conditioned
part (embedding, transformer, posterior, decoder) for all its templates in one batch
(DESIGN 9). Loss CE + beta KL with beta from the first epoch (the reference runs epoch 0
with beta = 1e-8, a bug). The last ``--held-out`` configurations are never trained on; their
accuracy (all templates) is reported after each epoch; at the end the label maps' decoding
threshold is calibrated on them (``calibration.py``). Writes ``checkpoints/<hand>.pt`` +
``<hand>.json``.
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

from cotograsp_gym.hands import load_hand
from planners.cotograsp.calibration import calibrate
from planners.cotograsp.model import CHECKPOINT_DIR, build_model, conditioned_features, cotograsp_config, projected_features, template_batch_loss
from planners.goag.train import label_metrics
from planners.pipeline.aligned import CONTACT_THRESHOLD, GAMMA, _chunks, aligned_distance, contact_value
from planners.pipeline.checkpoint import load_checkpoint, save_checkpoint
from planners.pipeline.handprint_data import generate_handprint_dataset
from planners.pipeline.workspace import build_workspace, workspace_hash


def template_membership(hand: str) -> torch.Tensor:
    """(T, zones + 1) bool: which zones each template of the hand (per-hand index order) has."""
    spec = load_hand(hand)
    member = torch.zeros(len(spec.topology_ids), spec.n_zones + 1, dtype=torch.bool)
    for t, topology in enumerate(spec.topology_ids):
        member[t, list(spec.template_zones(topology))] = True
    return member


@torch.no_grad()
def project_template_labels(points, normals, zones, workspace, membership, threshold: float = CONTACT_THRESHOLD, gamma: float = GAMMA):
    """(B, T, M) labels: for every template, what ``project_labels(..., zones=template)`` gives.

    One dense pass per chunk: per W point the minimum aligned distance within each zone
    (B, Z + 1, M) and the zone's arg-min source; per template the minimum over its zones.
    """
    b, n, _ = points.shape
    m = workspace.shape[0]
    n_zones = membership.shape[1]
    zone_min = torch.full((b, n_zones, m), float("inf"))
    y = workspace[None].expand(b, -1, -1)
    for part in _chunks(b, n, m):
        a = aligned_distance(points, normals, y[:, part], gamma)  # (B, N, m)
        for z in range(1, n_zones):
            mask = zones == z
            if mask.any():
                zone_min[:, z, part] = a[:, mask].min(dim=1).values
    out = torch.zeros(b, membership.shape[0], m, dtype=torch.long)
    for t in range(membership.shape[0]):
        allowed = zone_min.masked_fill(~membership[t][None, :, None], float("inf"))
        a_min, zone = allowed.min(dim=1)  # (B, M): the nearest template point's zone
        finite = torch.isfinite(a_min)
        c = contact_value(torch.where(finite, a_min, torch.full_like(a_min, 1e3)))
        out[:, t] = torch.where((c >= threshold) & finite, zone, torch.zeros_like(zone))
    return out


def prepare(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int):
    dataset = generate_handprint_dataset(hand, n_configs, seed)
    points, normals, zones = dataset.pose()
    n_train = n_configs - held_out
    workspace = build_workspace(points[:n_train].numpy(), n_workspace, seed)
    w = torch.as_tensor(workspace)
    membership = template_membership(hand)
    labels = torch.cat([
        project_template_labels(points[s : s + 32], normals[s : s + 32], zones, w, membership).to(torch.int8)
        for s in range(0, n_configs, 32)
    ])  # (n, T, M)
    inputs = torch.cat([points[:, :n_input], normals[:, :n_input]], dim=-1).contiguous()
    return dataset, workspace, inputs, labels, n_train


@torch.no_grad()
def evaluate(model, inputs, labels, generator: torch.Generator, batch: int = 2) -> dict[str, float]:
    """Held-out reconstruction (z = posterior mean) and prior samples (z ~ N(0, I)), over all
    templates, plus the label-consistency pass rate of the prior samples."""
    model.eval()
    t = labels.shape[1]
    topo = torch.arange(t)
    recon, prior, ce, consistent = [], [], [], []
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        h = len(x)
        tokens = projected_features(model, x).repeat_interleave(t, dim=0)
        phi = conditioned_features(model, tokens, topo.repeat(h))
        yy = y.reshape(h * t, -1)
        mu, _ = model.posterior(phi, yy)
        logits = model.decoder(phi, mu)
        ce.append(float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), yy.reshape(-1))) * h)
        recon.append(logits.argmax(-1))
        z = torch.randn(h * t, model.config.latent_dim, generator=generator)
        sample = model.decoder(phi, z).argmax(-1)
        prior.append(sample)
        for s, target in zip(sample, yy):
            ps, ts = set(s[s > 0].tolist()), set(target[target > 0].tolist())
            consistent.append(len(ps ^ ts) <= 1)
    target = labels.long().reshape(-1, labels.shape[-1])
    out = {"held_out_ce": sum(ce) / len(inputs)}
    out.update({f"recon_{k}": v for k, v in label_metrics(torch.cat(recon), target).items()})
    out.update({f"prior_{k}": v for k, v in label_metrics(torch.cat(prior), target).items()})
    out["prior_label_consistency_vs_target"] = float(np.mean(consistent))
    model.train()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--seed", type=int, default=0, help="data, W, initialisation and (default) shuffling")
    parser.add_argument("--shuffle-seed", type=int, default=None, help="seed of the handprint/template order (default --seed)")
    parser.add_argument("--size", default="small", choices=("small", "paper"))
    parser.add_argument("--configs", type=int, default=1400, help="handprints generated (paper 10000)")
    parser.add_argument("--held-out", type=int, default=100)
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--batch", type=int, default=2, help="handprints per step")
    parser.add_argument("--templates", type=int, default=0, help="templates per handprint per step (0 = all)")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop training after this long (0 = no limit)")
    parser.add_argument("--lr", type=float, default=1e-3, help="paper 1e-5 (50 epochs of 210k samples)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="checkpoint path without suffix")
    parser.add_argument("--init", type=Path, default=None, help="warm start from this checkpoint (same hand, config and W)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    started = time.time()
    config = cotograsp_config(args.hand, args.size)
    dataset, workspace, inputs, labels, n_train = prepare(
        args.hand, args.configs, args.held_out, config.n_workspace, config.n_input_points, args.seed
    )
    data_seconds = time.time() - started
    n_templates = labels.shape[1]
    print(f"data: {len(dataset)} handprints x {n_templates} templates, W {workspace.shape}, contact fraction {float((labels > 0).float().mean()):.3f}, {data_seconds:.0f} s", flush=True)
    model = build_model(args.hand, torch.as_tensor(workspace), args.size)
    init_metadata = None
    if args.init is not None:  # continue an earlier run: W must be the same one (hash checked)
        initial, init_metadata = load_checkpoint(args.init, expected_workspace_hash=workspace_hash(workspace))
        if initial.config != model.config or init_metadata.get("data_hash") != dataset.content_hash:
            raise SystemExit(f"--init {args.init}: config or data hash differs from this run")
        model.load_state_dict(initial.state_dict())
        model.train()
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed if args.shuffle_seed is None else args.shuffle_seed)
    train_x, train_y = inputs[:n_train], labels[:n_train]
    test_x, test_y = inputs[n_train:], labels[n_train:]
    k = args.templates or n_templates
    history, step, stopped_early = [], 0, False
    train_started = time.time()
    for epoch in range(args.epochs):
        order = torch.randperm(n_train, generator=generator)
        losses = []
        for start in range(0, n_train - args.batch + 1, args.batch):
            index = order[start : start + args.batch]
            if k < n_templates:
                topo = torch.stack([torch.randperm(n_templates, generator=generator)[:k] for _ in index])  # (H, K)
                y = torch.gather(train_y[index].long(), 1, topo[:, :, None].expand(-1, -1, train_y.shape[-1]))
            else:
                topo, y = torch.arange(n_templates), train_y[index].long()
            loss, parts = template_batch_loss(model, train_x[index], y, topo)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(parts)
            step += 1
            if step % 25 == 0:
                print(f"epoch {epoch} step {step} loss {parts['loss']:.4f} ce {parts['ce']:.4f} kl {parts['kl']:.3f} ({time.time() - train_started:.0f} s)", flush=True)
            if args.max_minutes and time.time() - train_started > 60 * args.max_minutes:
                stopped_early = True
                break
        record = {"epoch": epoch + 1, "step": step, "handprints_seen": step * args.batch, "samples_seen": step * args.batch * k,
                  "seconds": round(time.time() - train_started, 1), "stopped_early": stopped_early}
        for key in ("loss", "ce", "kl"):
            record[f"train_{key}"] = float(np.mean([p[key] for p in losses[-50:]]))
        record.update(evaluate(model, test_x, test_y, torch.Generator().manual_seed(args.seed + 1)))
        history.append(record)
        print(json.dumps(record), flush=True)
        if stopped_early:
            break
    # the decoding threshold of the label maps, chosen on the held-out handprints (calibration.py)
    calibration = calibrate(model, test_x, args.hand, seed=args.seed + 1) if len(test_x) else None
    if calibration is not None:
        calibration["command"] = "(chosen at the end of training)"
        print(f"calibrated background_threshold = {calibration['background_threshold']}", flush=True)
    out = args.out or CHECKPOINT_DIR / args.hand
    command = "python -m planners.cotograsp.train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    metadata = {
        "planner": "cotograsp",
        "hand": args.hand,
        "seed": args.seed,
        "size": args.size,
        "command": command,
        "args": {k_: (str(v) if isinstance(v, Path) else v) for k_, v in vars(args).items()},
        "data_hash": dataset.content_hash,
        "n_configs": len(dataset),
        "n_train": n_train,
        "n_held_out": args.held_out,
        "n_templates": n_templates,
        "label_contact_fraction": float((labels > 0).float().mean()),
        "data_seconds": round(data_seconds, 1),
        "train_seconds": round(time.time() - train_started, 1),
        "torch": torch.__version__,
        "metrics": history[-1] if history else {},
        "init": None if init_metadata is None else {k: init_metadata[k] for k in ("command", "train_seconds", "metrics", "history", "init") if k in init_metadata},
        "history": history,
        "calibration": calibration,
    }
    save_checkpoint(model, out, metadata)
    assert workspace_hash(workspace)
    print(f"wrote {Path(out).with_suffix('.pt')} ({time.time() - started:.0f} s total)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
