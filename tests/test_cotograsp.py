"""The cotograsp planner: model shapes (both configs), one-batch overfit, per-template label
projection, checkpoints (committed ones load; a mismatched W is refused), each check's
effect on a constructed case, and one planning call per variant."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cotograsp_gym import planners
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.cotograsp.model import (
    build_model,
    checkpoint_path,
    conditioned_features,
    cotograsp_config,
    projected_features,
    template_batch_loss,
)
from cotograsp_gym.planners.cotograsp.planner import label_consistent, label_mismatch
from cotograsp_gym.planners.cotograsp.training_data import project_template_labels, template_membership
from cotograsp_gym.planners.pipeline.aligned import project_labels
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from cotograsp_gym.planners.pipeline.handprint_data import generate_handprint_dataset
from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE, count_parameters
from cotograsp_gym.planners.pipeline.workspace import build_workspace, workspace_hash

VARIANTS = ("cotograsp", "cotograsp-no-label-check", "cotograsp-no-fc", "cotograsp-no-check")


def tiny_config(hand="shadow"):
    return cotograsp_config(hand).with_(n_workspace=128, n_input_points=64, window=64, feature_dim=32, topology_dim=8,
                                        dgcnn_widths=(16, 16), global_dim=32, latent_hidden=32, decoder_hidden=32, label_dims=(16, 8))


@pytest.fixture(scope="module")
def handprints():
    dataset = generate_handprint_dataset("shadow", 3, 0)
    points, normals, zones = dataset.pose()
    return points, normals, zones


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_small_config_shapes(hand):
    config = cotograsp_config(hand)
    assert config.n_topologies == len(load_hand(hand).topology_ids) and config.n_classes == load_hand(hand).n_zones + 1
    model = build_model(hand, torch.rand(config.n_workspace, 3) * 0.1).eval()
    assert model.topology is not None and model.config.token_dim == config.feature_dim + config.topology_dim
    surface = torch.rand(2, config.n_input_points, 6)
    tokens = projected_features(model, surface)
    assert tokens.shape == (2, config.n_workspace, config.feature_dim)
    phi = conditioned_features(model, tokens, torch.tensor([0, config.n_topologies - 1]))
    assert phi.shape == (2, config.n_workspace, config.token_dim)
    # the shared-encoder path equals the plain per-sample path
    assert torch.allclose(phi, model.features(surface, torch.tensor([0, config.n_topologies - 1])), atol=1e-5)
    labels = model.sample(surface, torch.tensor([1, 2]), generator=torch.Generator().manual_seed(0))
    assert labels.shape == (2, config.n_workspace) and int(labels.max()) < config.n_classes


def test_paper_config_builds_with_the_reference_size():
    config = cotograsp_config("shadow", "paper")
    assert (config.n_workspace, config.n_input_points, config.n_topologies, config.n_classes, config.window) == (8192, 2048, 21, 23, 0)
    model = ContactMapCVAE(config, torch.zeros(config.n_workspace, 3))
    assert abs(count_parameters(model) / 1e6 - 89.37) < 0.5  # docs/sources.md#ref-network
    assert cotograsp_config("allegro", "paper").n_topologies == 20


def test_template_projection_matches_project_labels(handprints):
    points, normals, zones = handprints
    w = torch.as_tensor(build_workspace(points.numpy(), 128, 0))
    member = template_membership("shadow")
    fast = project_template_labels(points, normals, zones, w, member)
    hand = load_hand("shadow")
    for t, topology in enumerate(hand.topology_ids):
        assert torch.equal(fast[:, t], project_labels(points, normals, zones, w, zones=hand.template_zones(topology)))
        assert set(fast[:, t].unique().tolist()) <= {0, *hand.template_zones(topology)}


def test_one_batch_overfit(handprints):
    torch.manual_seed(0)
    points, normals, zones = handprints
    config = tiny_config()
    w = torch.as_tensor(build_workspace(points.numpy(), config.n_workspace, 0))
    labels = project_template_labels(points[:2], normals[:2], zones, w, template_membership("shadow"))[:, :6]
    surface = torch.cat([points[:2, :64], normals[:2, :64]], dim=-1)
    model = ContactMapCVAE(config, w)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss, parts = template_batch_loss(model, surface, labels, torch.arange(6))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(parts["ce"])
    assert losses[-1] < 0.5 * losses[0]


def test_mismatched_workspace_is_refused(tmp_path):
    model = ContactMapCVAE(tiny_config(), torch.rand(128, 3))
    save_checkpoint(model, tmp_path / "m", {"hand": "shadow"})
    loaded, _ = load_checkpoint(tmp_path / "m")
    for a, b in zip(model.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match="workspace W hash"):
        load_checkpoint(tmp_path / "m", expected_workspace_hash="0" * 64)
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["workspace_hash"] = "0" * 64
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="workspace W hash"):
        load_checkpoint(tmp_path / "m")


def test_missing_checkpoint_names_path_and_command(tmp_path):
    with pytest.raises(CheckpointError) as error:
        planners.make("cotograsp", hand="shadow", checkpoint=tmp_path / "nope")
    assert str(tmp_path / "nope.pt") in str(error.value) and "python -m cotograsp_gym.planners.cotograsp.train --hand shadow" in str(error.value)


@pytest.mark.parametrize("hand", ["shadow", "allegro"])
def test_committed_checkpoint_loads(hand):
    model, meta = load_checkpoint(checkpoint_path(hand))
    assert meta["hand"] == hand and meta["data_hash"] and meta["command"].startswith("python -m cotograsp_gym.planners.cotograsp.train")
    assert meta["workspace_hash"] == workspace_hash(model.workspace.numpy())
    assert model.config.n_topologies == meta["n_templates"] and model.config == cotograsp_config(hand)


def test_label_consistency_rule():
    template = (8, 10, 13, 15)
    labels = np.zeros(20, dtype=np.int64)
    labels[:4] = template
    assert label_mismatch(labels, template) == 0 and label_consistent(labels, template)
    labels[0] = 0  # one missing
    assert label_mismatch(labels, template) == 1 and label_consistent(labels, template)
    labels[5] = 3  # one missing + one extra
    assert label_mismatch(labels, template) == 2 and not label_consistent(labels, template)


def _sphere(n, radius):
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    u = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return radius * u, u


def test_each_check_has_its_effect_on_a_constructed_case():
    """W = object = a 3 cm sphere (palm frame). Three label maps: (a) the template's four
    zones at tetrahedron vertices (consistent, force closure), (b) the same zones crowded on
    one cap (consistent, no force closure), (c) four other zones at the vertices (force
    closure, inconsistent). Each variant accepts exactly what its checks allow."""
    config = tiny_config()
    w, outward = _sphere(config.n_workspace, 0.03)
    model = ContactMapCVAE(config, torch.as_tensor(w, dtype=torch.float32))
    template = (8, 10, 13, 15)  # Shadow m1
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    cap = np.array([[0.4, 0, 1], [-0.4, 0, 1], [0, 0.4, 1], [0, -0.4, 1]])
    cap /= np.linalg.norm(cap, axis=1, keepdims=True)

    def labels_at(directions, zones):
        lab = np.zeros(len(w), dtype=np.int64)
        for d, z in zip(directions, zones):
            lab[np.argsort(-(outward @ d))[:3]] = z
        return lab

    cases = {"good": labels_at(tetra, template), "no_fc": labels_at(cap, template), "inconsistent": labels_at(tetra, (16, 17, 18, 19))}
    expected = {
        "cotograsp": {"good": True, "no_fc": False, "inconsistent": False},
        "cotograsp-no-label-check": {"good": True, "no_fc": False, "inconsistent": True},
        "cotograsp-no-fc": {"good": True, "no_fc": True, "inconsistent": False},
        "cotograsp-no-check": {"good": True, "no_fc": True, "inconsistent": True},
    }
    for name in VARIANTS:
        planner = planners.planner_class(name)("shadow", model=model)
        got = {case: planner.accept(lab, frozenset(template), w, -outward)[0] for case, lab in cases.items()}
        assert got == expected[name], name
