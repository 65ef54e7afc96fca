"""Calibrated decoding of the contact-map model's label maps (ours, not the paper's).

The paper and the authors' code decode hat Lambda as the per-W-point argmax over the zone classes
and background. With a model trained on a small budget that rule is heavily biased to the
background: only ~5 % of the W points are contacts under a template, so wherever the model
is unsure the background wins and whole zones go missing. Measured on the 100 held-out
Shadow handprints (shipped stage-3 checkpoint, 40 x 21 prior samples): argmax labels 2.0 %
of W as contact (target 5.1 %) and passes the label-consistency check 4 % of the time.

The calibrated rule keeps the model and changes the decision:

    label(w) = argmax_{c >= 1} p_c(w)   if p_0(w) < tau   else 0 (background)

i.e. a W point is a contact when the model gives it at least 1 - tau contact probability,
with its most likely zone. ``tau`` is chosen on **held-out training-domain data** (handprints
never trained on, never objects, never benchmark data) as the value of a fixed grid that
maximises the prior samples' label-consistency rate against the template; the choice is
stored in the checkpoint's metadata (``calibration``) and read by the planner. ``tau = None``
is the paper's argmax.

    python -m cotograsp_gym.planners.cotograsp.calibration --hand shadow      # writes checkpoints/shadow.json

The weights file is not touched (the W hash check still applies).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.cotograsp.model import (
    checkpoint_path,
    conditioned_features,
    projected_features,
    train_command,
)
from cotograsp_gym.planners.cotograsp.training_data import prepare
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


@torch.no_grad()
def consistency_by_threshold(model, inputs: torch.Tensor, template_zones: list, thresholds=THRESHOLD_GRID,
                             generator: torch.Generator | None = None, batch: int = 2) -> dict[str, dict[str, float]]:
    """Prior samples (z ~ N(0, I), one per handprint x template) decoded at every threshold.

    Args:
        inputs: (H, N_P, 6) held-out handprints (palm frame, outward normals).
        template_zones: per template index (the hand's order), its zone ids.

    Returns:
        {str(tau) or "argmax": {"label_consistency": pass rate of |sym-diff| <= 1 against the
        template, "mean_mismatch", "contact_fraction"}}.
    """
    generator = generator or torch.Generator().manual_seed(1)
    model.eval()
    n_templates = len(template_zones)
    keys = ["argmax"] + [str(t) for t in thresholds]
    mismatch = {k: [] for k in keys}
    fraction = {k: [] for k in keys}
    for start in range(0, len(inputs), batch):
        x = inputs[start : start + batch]
        h = len(x)
        tokens = projected_features(model, x).repeat_interleave(n_templates, dim=0)
        phi = conditioned_features(model, tokens, torch.arange(n_templates, device=x.device).repeat(h))
        logits = model.decoder(phi, torch.randn(h * n_templates, model.config.latent_dim, generator=generator).to(phi.device))
        for key in keys:
            labels = decode_labels(logits, None if key == "argmax" else float(key))
            fraction[key].append(float((labels > 0).float().mean()))
            for i, lab in enumerate(labels):
                mismatch[key].append(zone_set_mismatch(lab, template_zones[i % n_templates]))
    return {
        k: {
            "label_consistency": float(np.mean(np.asarray(mismatch[k]) <= LABEL_TOLERANCE)),
            "mean_mismatch": float(np.mean(mismatch[k])),
            "contact_fraction": float(np.mean(fraction[k])),
        }
        for k in keys
    }


def choose_threshold(table: dict[str, dict[str, float]]) -> float | None:
    """The grid entry with the highest label consistency; None = argmax. Ties go to argmax
    (the paper's rule), then to the smaller tau."""
    best = max(table, key=lambda k: (table[k]["label_consistency"], -(0.0 if k == "argmax" else float(k))))
    return None if best == "argmax" else float(best)


def calibrate(model, inputs: torch.Tensor, hand: str, seed: int = 1) -> dict:
    """The ``calibration`` metadata block for a model of ``hand`` on held-out ``inputs``."""
    spec = load_hand(hand)
    zones = [spec.template_zones(t) for t in spec.topology_ids]
    table = consistency_by_threshold(model, inputs, zones, generator=torch.Generator().manual_seed(seed))
    return calibration_block(choose_threshold(table),
                             "highest prior label consistency vs the template on the held-out handprints",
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
    inputs, _, n_train = held_out_split(path, metadata, model, prepare, workspace=model.workspace.numpy())
    block = calibrate(model, inputs[n_train:], args.hand)
    meta_path = record_calibration(path, metadata, block, f"python -m cotograsp_gym.planners.cotograsp.calibration --hand {args.hand}", started)
    for key, row in block["grid"].items():
        print(f"tau {key:>7}: consistency {row['label_consistency']:.3f}  mismatch {row['mean_mismatch']:.2f}  contact {row['contact_fraction']:.4f}")
    print(f"chosen background_threshold = {block['background_threshold']}; wrote {meta_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
