"""The shipped contact-map CVAE: ``checkpoints/contact_cvae.pt`` (a flat dict of tensors, read
with ``torch.load(weights_only=True)``) + ``contact_cvae.json`` (config, seed, command,
dataset hashes, training curve, held-out metrics and ``weights_sha256``, checked before the
weights are read). One checkpoint for both hands: the map is object-centric."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cotograsp_gym.planners.common.weights_checkpoint import load_weights, save_weights
from cotograsp_gym.planners.gendexgrasp_style.model import ContactCVAE, CVAEConfig
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError  # noqa: F401 - what load_checkpoint raises

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
CHECKPOINT_NAME = "contact_cvae"
TRAIN_COMMAND = "python -m cotograsp_gym.planners.gendexgrasp_style.train --seed 0"


def checkpoint_path() -> Path:
    """The shipped checkpoint, without suffix."""
    return CHECKPOINT_DIR / CHECKPOINT_NAME


def save_checkpoint(model: ContactCVAE, path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``path.pt`` (weights) and ``path.json`` (``metadata`` + config + weights sha256)."""
    save_weights(model, model.config.to_dict(), path, metadata)


def load_checkpoint(path: str | Path | None = None) -> tuple[ContactCVAE, dict[str, Any]]:
    """(model in eval mode, metadata) of ``path`` (default: the shipped checkpoint).

    Raises:
        CheckpointError: ``path.pt`` or ``path.json`` is missing (naming it and the training
            command).
        DamagedFileError: the metadata does not parse or lacks the config / weights sha256,
            the weights do not match their sha256, or they do not fit the config.
    """
    path = Path(path) if path is not None else checkpoint_path()
    return load_weights(path, lambda config: ContactCVAE(CVAEConfig.from_dict(config)), TRAIN_COMMAND)
