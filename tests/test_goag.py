"""The goag planner: committed checkpoints, clear errors, one planning call."""

from __future__ import annotations

import json

import pytest
import torch

from cotograsp_gym import planners
from cotograsp_gym.planners.goag.model import build_model, checkpoint_path
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from cotograsp_gym.planners.pipeline.workspace import workspace_hash


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_checkpoint_loads(hand):
    model, meta = load_checkpoint(checkpoint_path(hand))
    assert meta["hand"] == hand and meta["data_hash"] and meta["command"].startswith("python -m cotograsp_gym.planners.goag.train")
    assert meta["workspace_hash"] == workspace_hash(model.workspace.numpy())
    assert model.config.n_topologies == 0
    surface = torch.rand(2, model.config.n_input_points, 6)
    labels = model.sample(surface, generator=torch.Generator().manual_seed(0))
    assert labels.shape == (2, model.config.n_workspace) and int(labels.max()) < model.config.n_classes


def test_missing_checkpoint_names_path_and_command(tmp_path):
    with pytest.raises(CheckpointError) as error:
        planners.make("goag", hand="shadow", checkpoint=tmp_path / "nope")
    message = str(error.value)
    assert str(tmp_path / "nope.pt") in message and "python -m cotograsp_gym.planners.goag.train --hand shadow" in message


def test_mismatched_workspace_is_refused(tmp_path):
    model = build_model("shadow", torch.rand(1024, 3))
    save_checkpoint(model, tmp_path / "m", {"hand": "shadow"})
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["workspace_hash"] = "0" * 64
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="workspace W hash"):
        load_checkpoint(tmp_path / "m")


def test_calibration_grid_measures_agreement_with_the_handprints_own_zones():
    from cotograsp_gym.planners.goag.calibration import agreement_by_threshold, choose_threshold
    from cotograsp_gym.planners.goag.model import goag_config
    from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE

    config = goag_config("shadow", "small").with_(n_workspace=64, n_input_points=32, window=16)
    torch.manual_seed(0)
    model = ContactMapCVAE(config, torch.randn(64, 3) * 0.05)
    x = torch.cat([torch.randn(3, 32, 3) * 0.05, torch.nn.functional.normalize(torch.randn(3, 32, 3), dim=-1)], dim=-1)
    labels = torch.zeros(3, 64, dtype=torch.long)
    table = agreement_by_threshold(model, x, labels, thresholds=(0.5, 0.99))
    assert choose_threshold({"argmax": {"contact_iou": 0.3}, "0.5": {"contact_iou": 0.3}, "0.9": {"contact_iou": 0.2}}) is None
    assert choose_threshold({"argmax": {"contact_iou": 0.1}, "0.5": {"contact_iou": 0.3}, "0.9": {"contact_iou": 0.3}}) == 0.5
    assert set(table) == {"argmax", "0.5", "0.99"}
    assert table["0.99"]["contact_fraction"] >= table["0.5"]["contact_fraction"]
    # the truth has no zones: a map labelling >= 2 zones fails the agreement, so the share
    # that passes is the share of maps with at most one zone
    for row in table.values():
        assert 0.0 <= row["label_consistency"] <= 1.0 and row["mean_mismatch"] >= 0.0


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_shipped_goag_checkpoint_carries_its_calibration_and_the_planner_uses_it(hand):
    from cotograsp_gym.planners.pipeline.decoding import background_threshold

    _, meta = load_checkpoint(checkpoint_path(hand))
    block = meta["calibration"]
    assert block["n_held_out"] == meta["n_held_out"] and block["command"].startswith("python -m cotograsp_gym.planners.goag.calibration")
    tau = background_threshold(meta)
    best = max(r["contact_iou"] for r in block["grid"].values())
    assert block["grid"]["argmax" if tau is None else str(tau)]["contact_iou"] == best
    assert planners.make("goag", hand=hand).background_threshold == tau
    assert planners.make("goag", hand=hand, background_threshold=None).background_threshold is None


def test_goag_argmax_decoding_equals_the_models_own_sample():
    planner = planners.make("goag", hand="shadow", background_threshold=None)
    surface = torch.rand(2, planner.model.config.n_input_points, 6).numpy()
    labels = planner.predict_labels(surface, [None, None], torch.Generator().manual_seed(3))
    expected = planner.model.sample(torch.as_tensor(surface), generator=torch.Generator().manual_seed(3)).numpy()
    assert labels.shape == (2, 1, planner.model.config.n_workspace)
    assert (labels[:, 0] == expected).all()
