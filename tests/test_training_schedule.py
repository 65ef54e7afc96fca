"""The training additions against posterior collapse and for convergence: the KL
per dimension and its free-bits floor, the beta warm-up, the diversity measure of prior
samples, the plateau learning-rate schedule with early stopping, the training loop's step
cap / early stop / best-weights restore, and group-balanced template sampling."""

from __future__ import annotations

import math

import pytest
import torch

from cotograsp_gym.planners.cotograsp.training_data import template_groups, template_sampling_weights
from cotograsp_gym.planners.pipeline.training import (
    PlateauSchedule,
    beta_at,
    kl_penalty,
    kl_per_dim,
    sample_diversity,
    train_epochs,
)


def test_kl_per_dim_is_zero_at_the_prior_and_matches_the_closed_form():
    assert torch.allclose(kl_per_dim(torch.zeros(4, 3), torch.zeros(4, 3)), torch.zeros(3))
    mu = torch.tensor([[1.0, 0.0], [3.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(4.0)], [0.0, math.log(4.0)]])
    # KL(N(mu, s^2) || N(0, 1)) = 0.5 (mu^2 + s^2 - 1 - ln s^2)
    expected = torch.tensor([0.5 * (1 + 9) / 2, 0.5 * (4 - 1 - math.log(4.0))])
    assert torch.allclose(kl_per_dim(mu, logvar), expected)


def test_free_bits_floor_each_dimension_and_cut_its_gradient():
    mu = torch.tensor([[0.1, 2.0]], requires_grad=True)  # KL 0.005 (below 0.125) and 2.0 (above)
    logvar = torch.zeros(1, 2, requires_grad=True)
    penalised, raw = kl_penalty(mu, logvar, free_bits_nats=0.125)
    assert raw.item() == pytest.approx((0.005 + 2.0) / 2)
    assert penalised.item() == pytest.approx((0.125 + 2.0) / 2)
    penalised.backward()
    assert mu.grad[0, 0].item() == 0.0  # below the floor: the encoder may use it for free
    assert mu.grad[0, 1].item() == pytest.approx(2.0 / 2)  # above: the usual d KL / d mu = mu (/ 2 dims)
    off, raw_off = kl_penalty(mu, logvar, 0.0)
    assert off.item() == pytest.approx(raw_off.item()) == pytest.approx(raw.item())


def test_beta_warm_up_is_linear_then_constant():
    assert beta_at(0, 0.01, 0) == 0.01
    assert [beta_at(s, 0.01, 100) for s in (0, 50, 100, 500)] == pytest.approx([0.0, 0.005, 0.01, 0.01])


def test_identical_samples_have_zero_diversity():
    one = torch.randint(0, 4, (3, 50))
    out = sample_diversity(one[None].expand(8, -1, -1))
    assert out["diversity_1_minus_iou"] == 0.0 and out["pairwise_label_hamming"] == 0.0
    assert out["distinct_zone_sets"] == 1.0 and out["zone_set_disagreement"] == 0.0


def test_different_samples_have_the_expected_diversity():
    a = torch.zeros(1, 10, dtype=torch.long)
    a[0, :4] = 1  # contact {0..3}, zone 1
    b = torch.zeros(1, 10, dtype=torch.long)
    b[0, 2:6] = 2  # contact {2..5}, zone 2: IoU 2 / 6, labels differ on 6 of 10 points
    out = sample_diversity(torch.stack([a, b]))
    assert out["pairwise_contact_iou"] == pytest.approx(1 / 3)
    assert out["pairwise_label_hamming"] == pytest.approx(0.6)
    assert out["distinct_zone_sets"] == 2.0 and out["zone_set_disagreement"] == 1.0
    with pytest.raises(ValueError):
        sample_diversity(a[None])


def test_plateau_halves_the_rate_stops_and_keeps_the_best_weights():
    model = torch.nn.Linear(2, 1)
    optimiser = torch.optim.SGD(model.parameters(), lr=1.0)
    schedule = PlateauSchedule(optimiser, model, factor=0.5, lr_patience=1, stop_patience=3, min_delta=0.0, min_lr=0.2)
    assert schedule.update(1.0, step=10) and schedule.best_step == 10
    best = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        model.weight.add_(5.0)
    lrs = []
    for step, value in ((20, 1.5), (30, 1.2), (40, 1.1)):
        assert not schedule.update(value, step)
        lrs.append(schedule.lr)
    assert lrs == [0.5, 0.25, 0.2]  # halved after each bad validation, floored at min_lr
    assert schedule.stop
    assert schedule.restore_best() and torch.equal(model.weight, best["weight"])


def _toy_loop(values, **kw):
    model = torch.nn.Linear(1, 1)
    optimiser = torch.optim.SGD(model.parameters(), lr=0.0)
    calls = iter(values)
    steps = []

    def batch_loss(index, step):
        steps.append(step)
        loss = model.weight.sum() * 0.0
        return loss, {"loss": 0.0, "ce": 0.0, "kl": 0.0}

    schedule = PlateauSchedule(optimiser, model, stop_patience=2, min_delta=0.0)
    history = train_epochs(model, optimiser, 20, 2, 5, torch.Generator().manual_seed(0), batch_loss, evaluate=lambda: {"m": 1.0},
                           validate=lambda: next(calls), schedule=schedule, **kw)
    return history, steps


def test_early_stopping_ends_training_and_restores_the_best_step():
    history, steps = _toy_loop([1.0, 0.5, 0.7, 0.9, 0.1], eval_every=3, partial_evaluate=dict)
    # 10 steps per epoch: validations at steps 3, 6 (0.5, the best), 9 and the epoch end 10;
    # two without improvement -> stop
    assert [h["step"] for h in history[:4]] == [3, 6, 9, 10]
    assert history[3]["stop_reason"] == "early_stopping" and history[3]["restored_best_step"] == 6
    assert history[-1]["restored_best_step"] == 6 and history[-1]["m"] == 1.0 and len(steps) == 10
    assert "m" not in history[0]  # mid-epoch records use partial_evaluate


def test_step_cap_stops_the_loop():
    history, steps = _toy_loop([1.0, 0.9, 0.8], max_steps=7)
    assert len(steps) == 7 and history[-1]["stop_reason"] == "max_steps"


def test_group_balanced_templates_give_each_group_the_same_share():
    for hand in ("shadow", "allegro"):
        weights, groups = template_sampling_weights(hand, "group"), template_groups(hand)
        shares = {g: float(sum(w for w, gg in zip(weights, groups) if gg == g)) for g in set(groups)}
        assert shares == pytest.approx({g: 1 / 3 for g in shares})
        assert torch.allclose(template_sampling_weights(hand, "uniform"), torch.full((len(groups),), 1 / len(groups)))
    with pytest.raises(ValueError):
        template_sampling_weights("shadow", "nope")


@pytest.mark.slow
def test_paper_config_trains_one_step_on_cpu(tmp_path):
    """The paper-size model (89.37 M parameters, N_W 8192, full attention) through the real
    trainer for one step on tiny data (the GPU command in planners/cotograsp/README.md with
    ``--device cpu --max-steps 1``); minutes and several GB on CPU, hence slow."""
    import json

    from cotograsp_gym.planners.cotograsp.train import main

    out = tmp_path / "paper"
    assert main(["--hand", "shadow", "--size", "paper", "--configs", "4", "--held-out", "0", "--batch", "1", "--templates", "1",
                 "--max-steps", "1", "--threads", "1", "--device", "cpu", "--out", str(out)]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["size"] == "paper" and meta["config"]["n_workspace"] == 8192 and meta["history"][-1]["step"] == 1
    assert math.isfinite(meta["history"][-1]["train_loss"])


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_shipped_checkpoints_record_the_latent_use_and_its_schedule(hand):
    """The shipped cotograsp checkpoints carry what a training report needs: KL per latent
    dimension, the diversity of 8 prior samples per input (argmax and at the calibrated tau),
    the warm start's numbers on the same held-out set, and the schedule's record."""
    import json

    from cotograsp_gym.planners.cotograsp.model import checkpoint_path

    meta = json.loads(checkpoint_path(hand).with_suffix(".json").read_text())
    metrics, args = meta["metrics"], meta["args"]
    assert args["free_bits"] > 0 and args["template_balance"] == "group" and "--free-bits" in meta["command"]
    assert len(metrics["held_out_kl_per_dim"]) == meta["config"]["latent_dim"]
    assert metrics["held_out_kl"] == pytest.approx(sum(metrics["held_out_kl_per_dim"]) / meta["config"]["latent_dim"], abs=1e-4)
    for block in (metrics, meta["calibration"]["held_out_at_threshold"], meta["init"]["metrics_on_this_held_out_set"]):
        assert block["diversity_samples"] == 8
        assert 0.0 <= block["prior_diversity_1_minus_iou"] <= 1.0 and block["prior_distinct_zone_sets"] >= 1.0
    # z is used: more KL and more diverse prior samples than the collapsed warm start
    before = meta["init"]["metrics_on_this_held_out_set"]
    assert metrics["held_out_kl"] > 10 * before["held_out_kl"]
    assert metrics["prior_diversity_1_minus_iou"] > before["prior_diversity_1_minus_iou"]
    assert meta["history"][-1].get("stop_reason") in ("max_minutes", "max_steps", "early_stopping", None)
    assert meta["init"]["command"].startswith("python -m cotograsp_gym.planners.cotograsp.train")
