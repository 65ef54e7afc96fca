"""The goag planner: committed checkpoints, clear errors, one planning call."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import planners
from planners.goag.model import build_model, checkpoint_path
from planners.pipeline.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from planners.pipeline.optimiser import OptimiserConfig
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


def test_plan_returns_a_grasp():
    assert "goag" in planners.available()
    planner = planners.make("goag", hand="shadow", candidates=4, max_rounds=2, optimiser=OptimiserConfig(iterations=5))
    assert planner.conditioned is False
    normals = np.random.default_rng(0).normal(size=(2048, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    obs = {"points": normals * 0.035, "normals": normals, "topology_index": 0, "extent": np.full(3, 0.035)}
    grasps = planner.plan(obs, n=1, seed=0)
    assert len(grasps) == 1 and grasps[0].joint_angles_rad.shape == (planner.hand.n_joints,)
    again = planner.plan(obs, n=1, seed=0)
    assert np.allclose(again[0].joint_angles_rad, grasps[0].joint_angles_rad)
    assert set(planner.last_timing_ms) >= {"pose_sampling", "network", "label_check", "force_closure", "optimisation", "total"}
