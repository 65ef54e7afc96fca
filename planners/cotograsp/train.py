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
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.hands import load_hand
from planners.cotograsp.calibration import calibrate
from planners.cotograsp.model import CHECKPOINT_DIR, build_model, conditioned_features, cotograsp_config, projected_features, template_batch_loss
from planners.cotograsp.training_data import prepare
from planners.pipeline.checkpoint import load_checkpoint
from planners.pipeline.training import add_training_arguments, label_metrics, load_training_data, train_epochs, write_checkpoint
from planners.pipeline.workspace import workspace_hash

LOSS_WINDOW_STEPS = 50  # ours: an epoch's train loss is the mean of its last 50 steps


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
    add_training_arguments(parser, configs=1400, held_out=100, epochs=1, batch=2)
    parser.add_argument("--shuffle-seed", type=int, default=None, help="seed of the handprint/template order (default --seed)")
    parser.add_argument("--templates", type=int, default=0, help="templates per handprint per step (0 = all)")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop training after this long (0 = no limit)")
    parser.add_argument("--init", type=Path, default=None, help="warm start from this checkpoint (same hand, config and W)")
    args = parser.parse_args(argv)
    n_templates = len(load_hand(args.hand).topology_ids)
    data = load_training_data(args, cotograsp_config(args.hand, args.size), prepare, f" x {n_templates} templates")
    dataset, workspace, inputs, labels, n_train = data.dataset, data.workspace, data.inputs, data.labels, data.n_train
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

    def batch_loss(index):
        if k < n_templates:
            topo = torch.stack([torch.randperm(n_templates, generator=generator)[:k] for _ in index])  # (H, K)
            y = torch.gather(train_y[index].long(), 1, topo[:, :, None].expand(-1, -1, train_y.shape[-1]))
        else:
            topo, y = torch.arange(n_templates), train_y[index].long()
        return template_batch_loss(model, train_x[index], y, topo)

    train_started = time.time()
    history = train_epochs(
        model, optimiser, n_train, args.batch, args.epochs, generator, batch_loss,
        evaluate=lambda: evaluate(model, test_x, test_y, torch.Generator().manual_seed(args.seed + 1)),
        progress=lambda step: {"handprints_seen": step * args.batch, "samples_seen": step * args.batch * k},
        loss_window=LOSS_WINDOW_STEPS, max_minutes=args.max_minutes,
    )
    train_seconds = time.time() - train_started
    # the decoding threshold of the label maps, chosen on the held-out handprints (calibration.py)
    calibration = calibrate(model, test_x, args.hand, seed=args.seed + 1) if len(test_x) else None
    if calibration is not None:
        calibration["command"] = "(chosen at the end of training)"
        print(f"calibrated background_threshold = {calibration['background_threshold']}", flush=True)
    out = args.out or CHECKPOINT_DIR / args.hand
    extra = {
        "n_templates": n_templates,
        "label_contact_fraction": float((labels > 0).float().mean()),
        "init": None if init_metadata is None else {key: init_metadata[key] for key in ("command", "train_seconds", "metrics", "history", "init") if key in init_metadata},
        "calibration": calibration,
    }
    write_checkpoint(model, out, "cotograsp", args, argv, dataset, n_train, data.data_seconds, train_seconds, history, extra)
    print(f"wrote {out.with_suffix('.pt')} ({time.time() - data.started:.0f} s total)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
