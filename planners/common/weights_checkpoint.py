"""Weights-only checkpoints of a network with a config: ``<path>.pt`` (a flat dict of
tensors, read with ``torch.load(weights_only=True)``: loading never runs code) and
``<path>.json`` (the caller's metadata, the config and ``weights_sha256``, checked before the
weights are read). Shared by the learned baselines (``gendexgrasp_style``, ``dro_style``);
the contact-map pipeline's checkpoints (:mod:`cotograsp_gym.planners.pipeline.checkpoint`)
add a workspace check of their own.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from cotograsp_gym.file_integrity import (
    DamagedFileError,
    load_torch_weights,
    read_json_object,
    sha256_of_file,
    verify_sha256,
)
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError


def save_weights(model: torch.nn.Module, config: dict[str, Any], path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``<path>.pt`` (the model's weights) and ``<path>.json`` (``metadata``, ``config``
    and the weights file's sha256)."""
    weights = Path(path).with_suffix(".pt")
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, weights)
    meta = dict(metadata)
    meta["config"] = config
    meta["weights_sha256"] = sha256_of_file(weights)
    weights.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_weights(path: str | Path, build: Callable[[dict[str, Any]], torch.nn.Module], command: str,
                 what: str = "checkpoint") -> tuple[torch.nn.Module, dict[str, Any]]:
    """(model in eval mode, metadata) of ``<path>.pt`` + ``<path>.json``; ``build`` makes the
    network from the recorded config.

    Raises:
        CheckpointError: a file is missing (naming it, as ``what``, and ``command``).
        DamagedFileError: unparsable metadata, no config or sha256 recorded, weights that do
            not match their sha256 or do not fit the config (naming the file and ``command``).
    """
    weights = Path(path).with_suffix(".pt")
    meta_path = weights.with_suffix(".json")
    for file in (weights, meta_path):
        if not file.is_file():
            raise CheckpointError(f"{what} file {file} is missing; train one with: {command}")
    remedy = f"retrain with: {command}"
    metadata = read_json_object(meta_path, remedy, required=("config", "weights_sha256"))
    verify_sha256(weights, metadata["weights_sha256"], meta_path, remedy)
    state = load_torch_weights(weights, remedy)
    try:
        model = build(metadata["config"])
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as error:  # weights of another config
        raise DamagedFileError(f"{weights} does not fit the config in {meta_path} ({str(error)[:160]}); {remedy}") from None
    return model.eval(), metadata
