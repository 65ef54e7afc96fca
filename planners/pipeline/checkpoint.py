"""Weights-only checkpoints: ``<name>.pt`` (a flat dict of tensors, loaded with
``torch.load(weights_only=True)``: loading never runs code) + ``<name>.json`` metadata
(config, seed, data hash, W hash, the weights file's sha256, metrics, the command that
reproduces it).

The sha256 of ``<name>.pt`` (``weights_sha256``) is checked before the weights are read: a
damaged file (bytes flipped, cut short) is refused (:class:`DamagedFileError`, naming the
file and the retrain command), never loaded as a different network (docs/bad_input.md).
The workspace W is a buffer of the model, so it is inside the weights file; its hash is in
the metadata and is checked on load (docs/sources.md#ref-workspace: a different W silently breaks a model).
"""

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
from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE, NetConfig
from cotograsp_gym.planners.pipeline.workspace import workspace_hash


class CheckpointError(FileNotFoundError):
    """A missing or inconsistent checkpoint (the message says how to make one)."""


def save_checkpoint(model: ContactMapCVAE, path: str | Path, metadata: dict[str, Any]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save(state, path.with_suffix(".pt"))
    meta = dict(metadata)
    meta["config"] = model.config.to_dict()
    meta["workspace_hash"] = workspace_hash(model.workspace.numpy())
    meta["weights_sha256"] = sha256_of_file(path.with_suffix(".pt"))
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_checkpoint(path: str | Path, train_command: str = "", expected_workspace_hash: str | None = None) -> tuple[ContactMapCVAE, dict]:
    """(model in eval mode, metadata).

    Raises:
        CheckpointError: a file is missing, or W does not match its recorded hash (or
            ``expected_workspace_hash``); naming the path and ``train_command``.
        DamagedFileError: the metadata JSON does not parse (naming its line), records no
            ``weights_sha256``, or the weights file does not match it; naming the file and
            ``train_command``.
    """
    path = Path(path)
    weights, meta_path = path.with_suffix(".pt"), path.with_suffix(".json")
    remedy = f"retrain with: {train_command}" if train_command else ""
    for file in (weights, meta_path):
        if not file.is_file():
            hint = f"; train one with: {train_command}" if train_command else ""
            raise CheckpointError(f"checkpoint file {file} is missing{hint}")
    metadata = read_json_object(meta_path, remedy, required=("config",))
    verify_sha256(weights, metadata.get("weights_sha256"), meta_path, remedy)
    state = load_torch_weights(weights, remedy)
    try:
        config = NetConfig.from_dict(metadata["config"])
        model = ContactMapCVAE(config, state["workspace"])
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as error:  # weights of another config
        raise DamagedFileError(f"{weights} does not fit the config in {meta_path} ({str(error)[:160]}){'; ' + remedy if remedy else ''}") from None
    found = workspace_hash(model.workspace.numpy())
    for expected in (metadata.get("workspace_hash"), expected_workspace_hash):
        if expected is not None and expected != found:
            raise CheckpointError(f"{weights}: workspace W hash {found[:12]} != expected {expected[:12]}; retrain with: {train_command}")
    return model.eval(), metadata
