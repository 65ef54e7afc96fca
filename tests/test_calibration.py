"""The calibrated decoding of label maps (planners/cotograsp/calibration.py)."""

from __future__ import annotations

import math

import pytest
import torch

from cotograsp_gym.planners.cotograsp.calibration import choose_threshold, consistency_by_threshold
from cotograsp_gym.planners.cotograsp.model import checkpoint_path
from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.decoding import background_threshold, decode_labels, zone_set_mismatch
from cotograsp_gym.planners.pipeline.nets import SMALL_CPU_CONFIG, ContactMapCVAE


def _logits(probabilities):
    return torch.log(torch.tensor(probabilities, dtype=torch.float64))


def test_argmax_when_no_threshold():
    logits = _logits([[0.6, 0.3, 0.1], [0.2, 0.3, 0.5], [0.4, 0.35, 0.25]])
    assert decode_labels(logits, None).tolist() == [0, 2, 0]


def test_threshold_rule_labels_unsure_points_with_their_likeliest_zone():
    logits = _logits([[0.6, 0.3, 0.1], [0.2, 0.3, 0.5], [0.95, 0.01, 0.04], [0.85, 0.1, 0.05]])
    # tau 0.9: p_bg 0.6 and 0.85 < 0.9 -> contact with the likeliest zone; 0.95 stays background
    assert decode_labels(logits, 0.9).tolist() == [1, 2, 0, 1]
    assert decode_labels(logits, 0.5).tolist() == [0, 2, 0, 0]


@pytest.mark.parametrize("tau", [0.0, 1.0, -0.2, 1.5, math.nan])
def test_out_of_range_threshold_is_refused(tau):
    with pytest.raises(ValueError, match="background_threshold"):
        decode_labels(torch.zeros(2, 3), tau)


def test_zone_set_mismatch_counts_missing_and_extra_zones():
    labels = torch.tensor([0, 3, 3, 5, 0, 7])
    assert zone_set_mismatch(labels, (3, 5, 7)) == 0
    assert zone_set_mismatch(labels, (3, 5)) == 1  # 7 extra
    assert zone_set_mismatch(labels, (3, 5, 7, 9, 11)) == 2  # 9, 11 missing


def test_choose_threshold_takes_the_best_and_the_smaller_on_ties():
    row = lambda c: {"label_consistency": c, "mean_mismatch": 0.0, "contact_fraction": 0.0}
    assert choose_threshold({"argmax": row(0.04), "0.8": row(0.6), "0.9": row(0.77), "0.95": row(0.5)}) == 0.9
    assert choose_threshold({"argmax": row(0.1), "0.8": row(0.3), "0.9": row(0.3)}) == 0.8
    assert choose_threshold({"argmax": row(0.3), "0.8": row(0.3)}) is None  # ties: the paper's argmax
    assert choose_threshold({"argmax": row(0.5), "0.8": row(0.3)}) is None


def test_grid_is_computed_for_every_threshold_and_argmax():
    config = SMALL_CPU_CONFIG.with_(n_workspace=64, n_input_points=32, n_classes=23, n_topologies=3, window=16)
    torch.manual_seed(0)
    model = ContactMapCVAE(config, torch.randn(64, 3) * 0.05)
    x = torch.cat([torch.randn(2, 32, 3) * 0.05, torch.nn.functional.normalize(torch.randn(2, 32, 3), dim=-1)], dim=-1)
    table = consistency_by_threshold(model, x, [(1, 2), (3,), (4, 5, 6)], thresholds=(0.5, 0.99))
    assert set(table) == {"argmax", "0.5", "0.99"}
    # a looser threshold never labels fewer points as contact
    assert table["0.99"]["contact_fraction"] >= table["0.5"]["contact_fraction"]
    assert all(0.0 <= r["label_consistency"] <= 1.0 for r in table.values())


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_shipped_checkpoint_carries_its_calibration_and_the_planner_uses_it(hand):
    _, meta = load_checkpoint(checkpoint_path(hand))
    block = meta["calibration"]
    assert block["n_held_out"] == meta["n_held_out"]
    tau = background_threshold(meta)
    best = max(r["label_consistency"] for r in block["grid"].values())
    chosen = "argmax" if tau is None else str(tau)
    assert block["grid"][chosen]["label_consistency"] == best
    assert CoToGraspPlanner(hand).background_threshold == tau
    assert CoToGraspPlanner(hand, background_threshold=None).background_threshold is None
