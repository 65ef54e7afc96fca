"""The decoding rule of the contact-map models' label maps and its calibration records
(shared by cotograsp and goag; the rule and why: :mod:`cotograsp_gym.planners.cotograsp.calibration`).

- :func:`decode_labels`: argmax (paper) or the background-threshold rule
  ``label(w) = argmax_{c >= 1} p_c(w) if p_0(w) < tau else 0``;
- :data:`THRESHOLD_GRID`: the taus a calibration tries;
- :func:`zone_set_mismatch`: the label check's symmetric difference for one map;
- :func:`background_threshold`: the tau a checkpoint's metadata records;
- :func:`held_out_split` / :func:`record_calibration`: regenerate a checkpoint's data (its
  hash checked) and write a calibration block into its JSON.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import torch

# grid of background thresholds (ours); on the stage-3 checkpoints 0.9 (Shadow, 77 % consistency
# vs 4 % argmax) and 0.93 (Allegro, 61 % vs 0.8 %) won, inside the grid
THRESHOLD_GRID = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.93, 0.95, 0.98)


def decode_labels(logits: torch.Tensor, background_threshold: float | None = None) -> torch.Tensor:
    """(..., C) logits -> (...,) long labels; ``None`` = plain argmax (paper), else the
    background-threshold rule of the module docstring."""
    if background_threshold is None:
        return logits.argmax(dim=-1)
    if not 0.0 < background_threshold < 1.0:
        raise ValueError(f"background_threshold must be in (0, 1), got {background_threshold!r}")
    prob = logits.softmax(dim=-1)
    zone = prob[..., 1:].argmax(dim=-1) + 1
    return torch.where(prob[..., 0] < background_threshold, zone, torch.zeros_like(zone))


def zone_set_mismatch(labels: torch.Tensor, zones) -> int:
    """|zones sym-diff (non-zero labels of ``labels``)| for one (N_W,) label map."""
    present = set(torch.unique(labels[labels > 0]).tolist())
    return len(present ^ {int(z) for z in zones})


def background_threshold(metadata: dict) -> float | None:
    """The calibrated tau recorded in a checkpoint's metadata (None: argmax, as the paper)."""
    block = metadata.get("calibration") or {}
    value = block.get("background_threshold")
    return None if value is None else float(value)


def held_out_split(path, metadata: dict, model, prepare: Callable, **options):
    """A checkpoint's training data regenerated from its recorded arguments: (inputs,
    labels, n_train). ``prepare(hand, configs, held_out, n_workspace, n_input, seed,
    **options)`` is the planner's; a data hash that differs from the recorded one stops with
    an error naming the checkpoint."""
    run = metadata["args"]
    dataset, _, inputs, labels, n_train = prepare(metadata["hand"], run["configs"], run["held_out"],
                                                  model.config.n_workspace, model.config.n_input_points, run["seed"],
                                                  **options)
    if dataset.content_hash != metadata.get("data_hash"):
        raise SystemExit(f"{path}: regenerated data hash differs from the checkpoint's; cannot find its held-out set")
    return inputs, labels, n_train


# the decoding rule of decode_labels, as the calibration block states it
DECODING_RULE = "label = argmax over zones where p_background < tau, else background (None = argmax)"


def calibration_block(threshold: float | None, selected_by: str, n_held_out: int, seed: int, grid: dict) -> dict:
    """The ``calibration`` metadata block of a checkpoint: the chosen tau, the rule, the
    criterion that chose it, the held-out size and seed, and the whole grid of scores."""
    return {
        "background_threshold": threshold,
        "rule": DECODING_RULE,
        "selected_by": selected_by,
        "n_held_out": n_held_out,
        "seed": seed,
        "grid": grid,
    }


def record_calibration(path, metadata: dict, block: dict, command: str, started_s: float) -> Path:
    """Write ``block`` (with its command and seconds since ``started_s``) as the
    ``calibration`` of the checkpoint JSON at ``path`` (without suffix); returns the JSON path.
    The weights file is not touched."""
    block["command"] = command
    block["seconds"] = round(time.time() - started_s, 1)
    metadata["calibration"] = block
    meta_path = Path(path).with_suffix(".json")
    meta_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return meta_path
