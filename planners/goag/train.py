"""Train the GOAG-style unconditioned contact-map model on handprints only (no objects).

    python -m cotograsp_gym.planners.goag.train --hand shadow --seed 0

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
import time

import torch

from cotograsp_gym.planners.goag.model import CHECKPOINT_DIR, build_model, goag_config
from cotograsp_gym.planners.pipeline.aligned import project_labels
from cotograsp_gym.planners.pipeline.training import (
    PlateauSchedule,
    add_training_arguments,
    beta_at,
    kl_per_dim,
    label_metrics,
    load_training_data,
    prepare_handprints,
    sample_diversity,
    train_epochs,
    write_checkpoint,
)

LABEL_CHUNK = 64  # ours: handprints per label-projection call (memory bound)
DIVERSITY_SAMPLES = 4  # ours: prior samples per held-out handprint for the diversity measure


@torch.no_grad()
def evaluate(model, inputs, labels, batch: int, generator: torch.Generator) -> dict[str, float]:
    model.eval()
    recon, prior, ce, kl, samples = [], [], [], [], []
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        phi = model.features(x)
        mu, logvar = model.posterior(phi, y)
        kl.append(kl_per_dim(mu, logvar) * len(x))
        logits = model.decoder(phi, mu)
        ce.append(float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))) * len(x))
        recon.append(logits.argmax(-1))
        draws = torch.stack([model.sample(x, generator=generator, phi=phi) for _ in range(DIVERSITY_SAMPLES)])
        prior.append(draws[0])
        samples.append(draws)
    target = labels.long()
    kl_dims = torch.stack(kl).sum(0) / len(inputs)
    out = {"held_out_ce": sum(ce) / len(inputs)}
    out.update({f"recon_{k}": v for k, v in label_metrics(torch.cat(recon), target).items()})
    out.update({f"prior_{k}": v for k, v in label_metrics(torch.cat(prior), target).items()})
    out["held_out_kl"] = float(kl_dims.mean())
    out["held_out_kl_per_dim"] = [round(float(v), 5) for v in kl_dims]
    out.update({f"prior_{k}": v for k, v in sample_diversity(torch.cat(samples, dim=1)).items()})
    model.train()
    return out


@torch.no_grad()
def validation_loss(model, inputs, labels, batch: int, seed: int) -> float:
    """Mean CE of prior-sample logits (z ~ N(0, I), fixed seed) on the validation handprints."""
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    total = 0.0
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        phi = model.features(x)
        logits = model.decoder(phi, torch.randn(len(x), model.config.latent_dim, generator=generator))
        total += float(torch.nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))) * len(x)
    model.train()
    return total / max(1, len(inputs))


def _project_all_zones(points, normals, zones, workspace):
    return project_labels(points, normals, zones, workspace).to(torch.int16)


def prepare(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int, workspace=None):
    """Data set, W, inputs (n, N_P, 6), labels (n, N_W) of every zone, n_train."""
    return prepare_handprints(hand, n_configs, held_out, n_workspace, n_input, seed, _project_all_zones, LABEL_CHUNK, workspace)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_training_arguments(parser, configs=2400, held_out=200, epochs=4, batch=16)
    args = parser.parse_args(argv)
    data = load_training_data(args, goag_config(args.hand, args.size), prepare)
    inputs, labels, n_train = data.inputs, data.labels, data.n_train
    model = build_model(args.hand, torch.as_tensor(data.workspace), args.size)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed)
    eval_generator = torch.Generator().manual_seed(args.seed + 1)
    n_fit = n_train - args.val  # the --val handprints just before the held-out ones steer the schedule
    train_x, train_y = inputs[:n_fit], labels[:n_fit]
    val_x, val_y = inputs[n_fit:n_train], labels[n_fit:n_train]
    test_x, test_y = inputs[n_train:], labels[n_train:]
    train_started = time.time()
    history = train_epochs(
        model, optimiser, n_fit, args.batch, args.epochs, generator,
        batch_loss=lambda index, step: model.loss(train_x[index], train_y[index].long(), beta=beta_at(step, model.config.beta, args.beta_warmup_steps),
                                                  free_bits_nats=args.free_bits),
        evaluate=lambda: evaluate(model, test_x, test_y, 32, eval_generator),
        max_steps=args.max_steps, eval_every=args.eval_every,
        validate=(lambda: validation_loss(model, val_x, val_y, 32, args.seed + 1)) if len(val_x) else None,
        schedule=PlateauSchedule(optimiser, model) if len(val_x) else None,
    )
    out = args.out or CHECKPOINT_DIR / args.hand
    write_checkpoint(model, out, "goag", args, argv, data.dataset, n_train, data.data_seconds, time.time() - train_started, history)
    print(f"wrote {out.with_suffix('.pt')} ({time.time() - data.started:.0f} s total)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
