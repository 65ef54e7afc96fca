"""Weights-only checkpoints: ``<name>.pt`` (a flat dict of tensors, loaded with
``torch.load(weights_only=True)``: loading never runs code) + ``<name>.json`` metadata
(config, seed, data hash, W hash, metrics, the command that reproduces it).

The workspace W is a buffer of the model, so it is inside the weights file; its hash is in
the metadata and is checked on load (docs/sources.md#ref-workspace: a different W silently breaks a model).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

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
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_checkpoint(path: str | Path, train_command: str = "", expected_workspace_hash: str | None = None) -> tuple[ContactMapCVAE, dict]:
    """(model in eval mode, metadata). Raises :class:`CheckpointError` naming the path and
    ``train_command`` when a file is missing, or when W does not match its recorded hash
    (or ``expected_workspace_hash``)."""
    path = Path(path)
    weights, meta_path = path.with_suffix(".pt"), path.with_suffix(".json")
    for file in (weights, meta_path):
        if not file.is_file():
            hint = f"; train one with: {train_command}" if train_command else ""
            raise CheckpointError(f"checkpoint file {file} is missing{hint}")
    metadata = json.loads(meta_path.read_text())
    state = torch.load(weights, map_location="cpu", weights_only=True)
    config = NetConfig.from_dict(metadata["config"])
    model = ContactMapCVAE(config, state["workspace"])
    model.load_state_dict(state)
    found = workspace_hash(model.workspace.numpy())
    for expected in (metadata.get("workspace_hash"), expected_workspace_hash):
        if expected is not None and expected != found:
            raise CheckpointError(f"{weights}: workspace W hash {found[:12]} != expected {expected[:12]}; retrain with: {train_command}")
    return model.eval(), metadata
