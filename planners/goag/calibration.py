"""Calibrated decoding for the unconditioned GOAG-style model (ours, as for cotograsp).

``cotograsp`` decodes its label maps with a background threshold tau chosen on held-out
handprints (:mod:`cotograsp_gym.planners.cotograsp.calibration`): a W point is a contact when
p_background < tau, with its most likely zone. GOAG is the same network without the
topology condition, and its argmax decoding has the same bias toward the background, so
comparing cotograsp (calibrated) with GOAG (argmax) would credit the condition with what
the decoding rule did. Here GOAG gets the same rule and the same grid. The criterion has to
differ: cotograsp's (the label check's pass rate against the template) has no template
here, and its analogue, the zone set of the held-out handprint's own label map, is
degenerate: GOAG's target is the whole handprint, which carries nearly every zone, so the
loosest tau "agrees" best (measured on the shipped Shadow model: 0.745 agreement at tau 0.8,
with 85 % of W labelled contact against 12 % in the truth). The tau kept is the one with the
highest **contact IoU** of prior samples against the held-out handprints' true maps (ties to
argmax, the paper's rule); the agreement is recorded in the grid too. Held-out handprints
only (never objects, never benchmark data); the choice and the whole grid go into the
checkpoint JSON (``calibration``), which the planner reads
(``background_threshold="calibrated"``).

    python -m cotograsp_gym.planners.goag.calibration --hand shadow      # writes checkpoints/shadow.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.planners.goag.model import checkpoint_path, train_command
from cotograsp_gym.planners.goag.train import prepare
from cotograsp_gym.planners.pipeline.candidates import LABEL_TOLERANCE
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.decoding import (
    THRESHOLD_GRID,
    calibration_block,
    decode_labels,
    held_out_split,
    record_calibration,
    zone_set_mismatch,
)
from cotograsp_gym.planners.pipeline.training import label_metrics


@torch.no_grad()
def agreement_by_threshold(model, inputs: torch.Tensor, labels: torch.Tensor, thresholds=THRESHOLD_GRID,
                           generator: torch.Generator | None = None, batch: int = 8) -> dict[str, dict[str, float]]:
    """One prior sample (z ~ N(0, I)) per held-out handprint, decoded at every threshold.

    Args:
        inputs: (H, N_P, 6) held-out handprints (palm frame, outward normals).
        labels: (H, N_W) their true zone label maps over W (0 = background).

    Returns:
        {str(tau) or "argmax": {"label_consistency": share of samples whose zone set is
        within ``LABEL_TOLERANCE`` of the handprint's own, "mean_mismatch",
        "contact_fraction", "contact_iou"}}.
    """
    generator = generator or torch.Generator().manual_seed(1)
    model.eval()
    keys = ["argmax"] + [str(t) for t in thresholds]
    mismatch = {k: [] for k in keys}
    decoded = {k: [] for k in keys}
    for start in range(0, len(inputs), batch):
        x, y = inputs[start : start + batch], labels[start : start + batch].long()
        phi = model.features(x)
        logits = model.decoder(phi, torch.randn(len(x), model.config.latent_dim, generator=generator))
        for key in keys:
            lab = decode_labels(logits, None if key == "argmax" else float(key))
            decoded[key].append(lab)
            for predicted, truth in zip(lab, y):
                zones = torch.unique(truth[truth > 0]).tolist()
                mismatch[key].append(zone_set_mismatch(predicted, zones))
    target = labels.long()
    table = {}
    for k in keys:
        predicted = torch.cat(decoded[k])
        table[k] = {
            "label_consistency": float(np.mean(np.asarray(mismatch[k]) <= LABEL_TOLERANCE)),
            "mean_mismatch": float(np.mean(mismatch[k])),
            "contact_fraction": float((predicted > 0).float().mean()),
            "contact_iou": label_metrics(predicted, target)["contact_iou"],
        }
    return table


def choose_threshold(table: dict[str, dict[str, float]]) -> float | None:
    """The grid entry with the highest contact IoU; None = argmax. Ties go to argmax (the
    paper's rule), then to the smaller tau."""
    best = max(table, key=lambda k: (table[k]["contact_iou"], -(0.0 if k == "argmax" else float(k))))
    return None if best == "argmax" else float(best)


def calibrate(model, inputs: torch.Tensor, labels: torch.Tensor, seed: int = 1) -> dict:
    """The ``calibration`` metadata block for a GOAG model on held-out ``inputs`` / ``labels``."""
    table = agreement_by_threshold(model, inputs, labels, generator=torch.Generator().manual_seed(seed))
    return calibration_block(choose_threshold(table),
                             "highest contact IoU of prior samples against the held-out handprints' true maps",
                             len(inputs), seed, table)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--checkpoint", type=Path, default=None, help="path without suffix (default: the shipped one)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    path = args.checkpoint or checkpoint_path(args.hand).with_suffix("")
    model, metadata = load_checkpoint(path, train_command(args.hand))
    started = time.time()
    inputs, labels, n_train = held_out_split(path, metadata, model, prepare)
    block = calibrate(model, inputs[n_train:], labels[n_train:])
    meta_path = record_calibration(path, metadata, block, f"python -m cotograsp_gym.planners.goag.calibration --hand {args.hand}", started)
    for key, row in block["grid"].items():
        print(f"tau {key:>7}: zone-set agreement {row['label_consistency']:.3f}  mismatch {row['mean_mismatch']:.2f}  "
              f"contact {row['contact_fraction']:.4f}  IoU {row['contact_iou']:.3f}")
    print(f"chosen background_threshold = {block['background_threshold']}; wrote {meta_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
