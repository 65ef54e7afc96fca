"""Train the CoToGrasp topology-conditioned contact-map model on handprints x templates
(object-agnostic: no objects at all).

    python -m cotograsp_gym.planners.cotograsp.train --hand shadow --seed 0

Steps: draw ``--configs`` valid joint configurations (seeded), pose their 2048-point
labelled handprints, build W over the training handprints (FPS + Morton order), and project
every handprint onto W once per template of the hand (only the template's zones may label
W; the aligned distance, contact value with threshold 0.8, as ``project_labels(zones=...)``
does, but in one pass per handprint: the per-zone minimum aligned distance, then per
template the minimum over its zones). The data set is handprints x templates (reference
5.1). Each step takes ``--batch`` handprints and ``--templates`` of their templates (0 = all
of them): the DGCNN and kNN projection run once per handprint and the template-conditioned
part (embedding, transformer, posterior, decoder) for all its templates in one batch
(docs/sources.md#cpu-budget). Loss CE + beta KL with beta from the first epoch (the authors' code runs epoch 0
with beta = 1e-8, a bug). The last ``--held-out`` configurations are never trained on; their
accuracy (all templates) is reported after each epoch; at the end the label maps' decoding
threshold is calibrated on them (``calibration.py``). Writes ``checkpoints/<hand>.pt`` +
``<hand>.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.cotograsp.calibration import calibrate
from cotograsp_gym.planners.cotograsp.model import (
    CHECKPOINT_DIR,
    build_model,
    conditioned_features,
    cotograsp_config,
    projected_features,
    template_batch_loss,
)
from cotograsp_gym.planners.cotograsp.training_data import prepare, template_groups, template_sampling_weights
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.training import (
    PlateauSchedule,
    add_training_arguments,
    beta_at,
    kl_per_dim,
    label_metrics,
    load_training_data,
    sample_diversity,
    train_epochs,
    write_checkpoint,
)
from cotograsp_gym.planners.pipeline.workspace import workspace_hash

LOSS_WINDOW_STEPS = 50  # ours: an epoch's train loss is the mean of its last 50 steps
DIVERSITY_SAMPLES = 8  # ours: prior samples per (handprint, template) for the diversity measure
ACTIVE_UNIT_NATS = 0.01  # ours: a latent dimension counts as used when its held-out KL exceeds this
# free bits per latent dimension (nats; Kingma et al. 2016): without a floor the KL had collapsed
# to ~0.001. 0.25 (ours) lies between two 4-min Shadow pilots from the shipped checkpoint:
# floor 0.125 -> held-out KL 0.09, floor 0.5 -> 0.29 after 100 steps, both at prior IoU 0.565
# and diversity 1 - IoU 0.080 (0.065 before); the shipped checkpoints use 0.25
COTOGRASP_FREE_BITS_NATS = 0.25


@torch.no_grad()
def evaluate(model, inputs, labels, generator: torch.Generator, batch: int = 2, groups: list[str] | None = None,
             n_samples: int = DIVERSITY_SAMPLES, background_threshold: float | None = None) -> dict[str, float]:
    """Held-out reconstruction (z = posterior mean) and prior samples (z ~ N(0, I)), over all
    templates, plus the label-consistency pass rate of the prior samples, the KL per latent
    dimension and the diversity of ``n_samples`` prior samples per (handprint, template).

    Args:
        inputs: (H, N_P, 6) held-out handprints; labels: (H, T, N_W) their targets.
        groups: the functional group of each template (adds ``prior_contact_iou_<group>``).
        background_threshold: decoding of the prior samples (None = the paper's argmax; the
            recon maps always use argmax).
    """
    from cotograsp_gym.planners.pipeline.decoding import decode_labels

    model.eval()
    t = labels.shape[1]
    topo = torch.arange(t, device=inputs.device)
    recon, prior, ce, consistent, kl, samples = [], [], [], [], [], []
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        h = len(x)
        tokens = projected_features(model, x).repeat_interleave(t, dim=0)
        phi = conditioned_features(model, tokens, topo.repeat(h))
        yy = y.reshape(h * t, -1)
        mu, logvar = model.posterior(phi, yy)
        kl.append(kl_per_dim(mu, logvar) * len(mu))
        logits = model.decoder(phi, mu)
        ce.append(float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), yy.reshape(-1))) * h)
        recon.append(logits.argmax(-1))
        draws = []
        for _ in range(n_samples):
            z = torch.randn(h * t, model.config.latent_dim, generator=generator).to(phi.device)  # CPU generator: same z on any device
            draws.append(decode_labels(model.decoder(phi, z), background_threshold))
        sample = draws[0]
        prior.append(sample)
        samples.append(torch.stack(draws))
        for s, target in zip(sample, yy):
            ps, ts = set(s[s > 0].tolist()), set(target[target > 0].tolist())
            consistent.append(len(ps ^ ts) <= 1)
    target = labels.long().reshape(-1, labels.shape[-1])
    prior_all = torch.cat(prior)
    kl_dims = torch.stack(kl).sum(0) / len(target)
    out = {"held_out_ce": sum(ce) / len(inputs)}
    out.update({f"recon_{k}": v for k, v in label_metrics(torch.cat(recon), target).items()})
    out.update({f"prior_{k}": v for k, v in label_metrics(prior_all, target).items()})
    out["prior_label_consistency_vs_target"] = float(np.mean(consistent))
    out["held_out_kl"] = float(kl_dims.mean())
    out["held_out_kl_per_dim"] = [round(float(v), 5) for v in kl_dims]
    out["active_latent_dims"] = int((kl_dims > ACTIVE_UNIT_NATS).sum())
    out.update({f"prior_{k}": v for k, v in sample_diversity(torch.cat(samples, dim=1)).items()})
    out["diversity_samples"] = n_samples
    if groups is not None:
        group_of = [groups[i % t] for i in range(len(target))]
        for g in sorted(set(groups)):
            rows = torch.tensor([gg == g for gg in group_of], device=prior_all.device)
            out[f"prior_contact_iou_{g}"] = label_metrics(prior_all[rows], target[rows])["contact_iou"]
    model.train()
    return out


@torch.no_grad()
def validation_loss(model, inputs, labels, seed: int, batch: int = 2) -> float:
    """Mean CE of prior-sample logits (z ~ N(0, I), a fixed seed per call) over the
    validation handprints x all templates: what inference decodes, so the LR schedule and
    early stopping select for prior quality, not for reconstruction through z."""
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    t = labels.shape[1]
    total = 0.0
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        h = len(x)
        phi = conditioned_features(model, projected_features(model, x).repeat_interleave(t, dim=0), torch.arange(t, device=x.device).repeat(h))
        z = torch.randn(h * t, model.config.latent_dim, generator=generator).to(phi.device)
        logits = model.decoder(phi, z)
        total += float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))) * h
    model.train()
    return total / max(1, len(inputs))


def _parser() -> argparse.ArgumentParser:
    """The command line: the shared training arguments plus cotograsp's template options."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_training_arguments(parser, configs=1400, held_out=100, epochs=1, batch=2)
    parser.set_defaults(free_bits=COTOGRASP_FREE_BITS_NATS)
    parser.add_argument("--shuffle-seed", type=int, default=None, help="seed of the handprint/template order (default --seed)")
    parser.add_argument("--templates", type=int, default=0, help="templates per handprint per step (0 = all)")
    parser.add_argument("--template-balance", default="uniform", choices=("uniform", "group"),
                        help="how the --templates of a step are drawn (group: each functional group the same share)")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop training after this long (0 = no limit)")
    parser.add_argument("--init", type=Path, default=None, help="warm start from this checkpoint (same hand and config; its W is reused)")
    parser.add_argument("--device", default="cpu", help="torch device (cuda for the paper config)")
    return parser


def _warm_start(args: argparse.Namespace, config):
    """The ``--init`` checkpoint's (model, metadata), or (None, None) without one."""
    if args.init is None:
        return None, None
    initial, init_metadata = load_checkpoint(args.init)
    if initial.config != config:
        raise SystemExit(f"--init {args.init}: its config differs from --size {args.size} of {args.hand}")
    return initial, init_metadata


def _split_handprints(args: argparse.Namespace, inputs: torch.Tensor, labels: torch.Tensor, n_train: int, device):
    """The handprints on ``device`` split in order into fit, validation (the ``--val`` just
    before the held-out ones, which steer the schedule) and held-out test rows ->
    n_fit, (x, y) of each part; x (H, N_P, 6), y (H, T, N_W)."""
    n_fit = n_train - args.val
    if n_fit < args.batch:
        raise SystemExit(f"--val {args.val} leaves {n_fit} training handprints")
    inputs, labels = inputs.to(device), labels.to(device)
    fit = (inputs[:n_fit], labels[:n_fit])
    val = (inputs[n_fit:n_train], labels[n_fit:n_train])
    test = (inputs[n_train:], labels[n_train:])
    return n_fit, fit, val, test


def _template_batch_loss(model, args: argparse.Namespace, fit, n_templates: int, k: int, weights, generator, device):
    """The training step's loss of handprints ``index`` at ``step``: each handprint with all
    templates, or with ``k`` drawn from ``generator`` (uniformly, or by ``weights``)."""
    train_x, train_y = fit

    def batch_loss(index, step):
        if k < n_templates:
            if args.template_balance == "uniform":  # the draw of stages 1-4 (kept so they reproduce)
                topo = torch.stack([torch.randperm(n_templates, generator=generator)[:k] for _ in index])  # (H, K)
            else:
                topo = torch.stack([torch.multinomial(weights, k, replacement=False, generator=generator) for _ in index])
            topo = topo.to(device)
            y = torch.gather(train_y[index].long(), 1, topo[:, :, None].expand(-1, -1, train_y.shape[-1]))
        else:
            topo, y = torch.arange(n_templates, device=device), train_y[index].long()
        beta = beta_at(step, model.config.beta, args.beta_warmup_steps)
        return template_batch_loss(model, train_x[index], y, topo, beta=beta, free_bits_nats=args.free_bits)

    return batch_loss


def _calibration(model, test, hand_id: str, eval_seed: int, groups) -> dict | None:
    """The decoding threshold of the label maps, chosen on the held-out handprints
    (calibration.py), with the held-out metrics at it; None without held-out handprints."""
    test_x, test_y = test
    if not len(test_x):
        return None
    calibration = calibrate(model, test_x, hand_id, seed=eval_seed)
    calibration["command"] = "(chosen at the end of training)"
    tau = calibration["background_threshold"]
    calibration["held_out_at_threshold"] = evaluate(model, test_x, test_y, torch.Generator().manual_seed(eval_seed), groups=groups, background_threshold=tau)
    print(f"calibrated background_threshold = {tau}", flush=True)
    return calibration


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    n_templates = len(load_hand(args.hand).topology_ids)
    config = cotograsp_config(args.hand, args.size)
    # continue an earlier run on its W (labels are projected onto it)
    initial, init_metadata = _warm_start(args, config)
    init_workspace = None if initial is None else initial.workspace.numpy()
    data = load_training_data(args, config, prepare, f" x {n_templates} templates", workspace=init_workspace)
    if init_metadata is not None and init_metadata.get("workspace_hash") != workspace_hash(data.workspace):
        raise SystemExit(f"--init {args.init}: W hash changed")
    device = torch.device(args.device)
    model = build_model(args.hand, torch.as_tensor(data.workspace), args.size)
    if initial is not None:
        model.load_state_dict(initial.state_dict())
    model.to(device).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed if args.shuffle_seed is None else args.shuffle_seed)
    n_fit, fit, val, test = _split_handprints(args, data.inputs, data.labels, data.n_train, device)
    (val_x, val_y), (test_x, test_y) = val, test
    k = args.templates or n_templates
    weights = template_sampling_weights(args.hand, args.template_balance)
    groups = template_groups(args.hand)
    batch_loss = _template_batch_loss(model, args, fit, n_templates, k, weights, generator, device)
    eval_seed = args.seed + 1
    schedule = PlateauSchedule(optimiser, model) if len(val_x) else None
    initial_metrics = None
    if init_metadata is not None and len(test_x):  # the warm start's own numbers on this held-out set
        initial_metrics = evaluate(model, test_x, test_y, torch.Generator().manual_seed(eval_seed), groups=groups)
        print("init on this held-out set:", json.dumps(initial_metrics), flush=True)
    train_started = time.time()
    history = train_epochs(
        model, optimiser, n_fit, args.batch, args.epochs, generator, batch_loss,
        evaluate=lambda: evaluate(model, test_x, test_y, torch.Generator().manual_seed(eval_seed), groups=groups) if len(test_x) else {},
        progress=lambda step: {"handprints_seen": step * args.batch, "samples_seen": step * args.batch * k},
        loss_window=LOSS_WINDOW_STEPS, max_minutes=args.max_minutes, max_steps=args.max_steps,
        validate=(lambda: validation_loss(model, val_x, val_y, eval_seed)) if len(val_x) else None,
        schedule=schedule, eval_every=args.eval_every, partial_evaluate=dict,  # mid-epoch records: validation loss only
    )
    train_seconds = time.time() - train_started
    calibration = _calibration(model, test, args.hand, eval_seed, groups)
    out = args.out or CHECKPOINT_DIR / args.hand
    extra = {
        "n_templates": n_templates,
        "n_val": args.val,
        "n_fit": n_fit,
        "template_sampling_weights": [round(float(w), 5) for w in weights],
        "label_contact_fraction": float((data.labels.to(device) > 0).float().mean()),
        "workspace_source": "built on the training handprints" if args.init is None else f"inherited from --init {args.init}",
        "init": None if init_metadata is None else {
            **{key: init_metadata[key] for key in ("command", "train_seconds", "metrics", "history", "init", "data_hash", "calibration") if key in init_metadata},
            "metrics_on_this_held_out_set": initial_metrics,
        },
        "calibration": calibration,
    }
    model.cpu()  # the checkpoint (and its W hash) is written from CPU tensors
    write_checkpoint(model, out, "cotograsp", args, argv, data.dataset, data.n_train, data.data_seconds, train_seconds, history, extra)
    print(f"wrote {out.with_suffix('.pt')} ({time.time() - data.started:.0f} s total)")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
