"""The shipped contact-map CVAE: ``checkpoints/contact_cvae.pt`` (a flat dict of tensors, read
with ``torch.load(weights_only=True)``) + ``contact_cvae.json`` (config, seed, command,
dataset hashes, training curve, held-out metrics and ``weights_sha256``, checked before the
weights are read). One checkpoint for both hands: the map is object-centric."""

from __future__ import annotations

import json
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
from cotograsp_gym.planners.gendexgrasp_style.model import ContactCVAE, CVAEConfig
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
CHECKPOINT_NAME = "contact_cvae"
TRAIN_COMMAND = "python -m cotograsp_gym.planners.gendexgrasp_style.train --seed 0"


def checkpoint_path() -> Path:
    """The shipped checkpoint, without suffix."""
    return CHECKPOINT_DIR / CHECKPOINT_NAME


def save_checkpoint(model: ContactCVAE, path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``path.pt`` (weights) and ``path.json`` (``metadata`` + config + weights sha256)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    weights = path.with_suffix(".pt")
    torch.save({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, weights)
    meta = dict(metadata)
    meta["config"] = model.config.to_dict()
    meta["weights_sha256"] = sha256_of_file(weights)
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_checkpoint(path: str | Path | None = None) -> tuple[ContactCVAE, dict[str, Any]]:
    """(model in eval mode, metadata) of ``path`` (default: the shipped checkpoint).

    Raises:
        CheckpointError: ``path.pt`` or ``path.json`` is missing (naming it and the training
            command).
        DamagedFileError: the metadata does not parse or lacks the config / weights sha256,
            the weights do not match their sha256, or they do not fit the config.
    """
    path = Path(path) if path is not None else checkpoint_path()
    weights, meta_path = path.with_suffix(".pt"), path.with_suffix(".json")
    for file in (weights, meta_path):
        if not file.is_file():
            raise CheckpointError(f"checkpoint file {file} is missing; train one with: {TRAIN_COMMAND}")
    remedy = f"retrain with: {TRAIN_COMMAND}"
    metadata = read_json_object(meta_path, remedy, required=("config", "weights_sha256"))
    verify_sha256(weights, metadata["weights_sha256"], meta_path, remedy)
    state = load_torch_weights(weights, remedy)
    try:
        model = ContactCVAE(CVAEConfig.from_dict(metadata["config"]))
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise DamagedFileError(f"{weights} does not fit the config in {meta_path} ({str(error)[:160]}); {remedy}") from None
    return model.eval(), metadata
