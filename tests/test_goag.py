"""The goag planner: committed checkpoints, clear errors, one planning call."""

from __future__ import annotations

import json

import pytest
import torch

import planners
from planners.goag.model import build_model, checkpoint_path
from planners.pipeline.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from planners.pipeline.workspace import workspace_hash


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_checkpoint_loads(hand):
    model, meta = load_checkpoint(checkpoint_path(hand))
    assert meta["hand"] == hand and meta["data_hash"] and meta["command"].startswith("python -m planners.goag.train")
    assert meta["workspace_hash"] == workspace_hash(model.workspace.numpy())
    assert model.config.n_topologies == 0
    surface = torch.rand(2, model.config.n_input_points, 6)
    labels = model.sample(surface, generator=torch.Generator().manual_seed(0))
    assert labels.shape == (2, model.config.n_workspace) and int(labels.max()) < model.config.n_classes


def test_missing_checkpoint_names_path_and_command(tmp_path):
    with pytest.raises(CheckpointError) as error:
        planners.make("goag", hand="shadow", checkpoint=tmp_path / "nope")
    message = str(error.value)
    assert str(tmp_path / "nope.pt") in message and "python -m planners.goag.train --hand shadow" in message


def test_mismatched_workspace_is_refused(tmp_path):
    model = build_model("shadow", torch.rand(1024, 3))
    save_checkpoint(model, tmp_path / "m", {"hand": "shadow"})
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["workspace_hash"] = "0" * 64
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="workspace W hash"):
        load_checkpoint(tmp_path / "m")
