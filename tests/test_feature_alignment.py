"""The feature-alignment diagnostic (paper supp. C): the cosine helper on constructed vectors,
the random-partner draws, identical domains (matched = 1 at every stage, random lower), a
shifted object (matched < 1), the empty-pair error, and the palm-frame construction of a
case from a grasp (object cloud = the posed handprint when the object *is* the hand)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.planners.cotograsp.feature_alignment import (
    STAGES,
    AlignmentCase,
    NoContactPairsError,
    build_case,
    cosine_similarity,
    feature_alignment,
    matched_pairs,
    random_partners,
    stage_features,
    uniform_partners,
)
from cotograsp_gym.planners.cotograsp.model import cotograsp_config
from cotograsp_gym.planners.cotograsp.training_data import project_template_labels, template_membership
from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE
from cotograsp_gym.planners.pipeline.pose_sampling import random_rotations

RADIUS_M = 0.03  # a 3 cm sphere: object-sized, like the planner tests' constructed case


def tiny_model(seed: int = 0) -> ContactMapCVAE:
    config = cotograsp_config("shadow").with_(
        n_workspace=128, n_input_points=64, window=64, feature_dim=32, topology_dim=8, dgcnn_widths=(16, 16),
        global_dim=32, latent_hidden=32, decoder_hidden=32, label_dims=(16, 8), knn_scale_m=0.05,
    )
    torch.manual_seed(seed)
    w, _ = sphere(config.n_workspace, RADIUS_M * 1.1, seed + 1)
    return ContactMapCVAE(config, torch.as_tensor(w, dtype=torch.float32)).eval()


def sphere(n: int, radius_m: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return radius_m * u, u


def sphere_case(model: ContactMapCVAE, shift_m=(0.0, 0.0, 0.0), seed: int = 0) -> AlignmentCase:
    """Hand domain = a sphere with outward normals; object domain = the same surface, moved by ``shift_m``."""
    n = model.config.n_input_points
    p, u = sphere(n, RADIUS_M, seed)
    surface = np.concatenate([p, u], axis=1).astype(np.float32)
    moved = surface.copy()
    moved[:, :3] += np.asarray(shift_m, dtype=np.float32)
    zones = np.where(np.arange(n) % 2 == 0, 8, 16)  # half the points in a template zone (m1: 8 10 13 15)
    w_labels = np.zeros(model.config.n_workspace, dtype=np.int64)
    w_labels[:20] = 8
    return AlignmentCase("sphere", "m1", 0, (8, 10, 13, 15), surface, zones, moved, w_labels, moved[:, :3].copy())


def test_cosine_similarity_on_constructed_vectors():
    a = np.array([[1.0, 0, 0], [1, 2, 3], [1, 0, 0], [0, 1, 0], [0, 0, 0]])
    b = np.array([[3.0, 0, 0], [-2, -4, -6], [0, 5, 0], [1, 1, 0], [1, 1, 1]])
    got = cosine_similarity(a, b)
    assert np.allclose(got, [1.0, -1.0, 0.0, 1 / np.sqrt(2), 0.0])
    with pytest.raises(ValueError, match="shape"):
        cosine_similarity(a, b[:, :2])


def test_random_partners_never_correspond_and_are_seeded():
    partners = np.arange(10, 40)
    out = random_partners(partners, 100, np.random.default_rng(0))
    assert sorted(out) == sorted(partners) and np.all(out != partners)  # a derangement of the partners
    assert np.array_equal(out, random_partners(partners, 100, np.random.default_rng(0)))
    single = random_partners(np.array([5]), 8, np.random.default_rng(1))
    assert single.shape == (1,) and single[0] != 5 and 0 <= single[0] < 8
    draws = uniform_partners(np.full(2000, 3), 7, np.random.default_rng(2))
    assert np.all(draws != 3) and set(draws) == {0, 1, 2, 4, 5, 6}


def test_identical_domains_match_exactly_at_every_stage():
    model = tiny_model()
    cases = [sphere_case(model, seed=s) for s in (0, 1)]
    result = feature_alignment(model, cases, seed=0)
    for stage in STAGES:
        row = result.stages[stage]
        assert row["matched"] == pytest.approx(1.0, abs=1e-5), stage
        assert row["random"] < row["matched"] - 1e-3 and row["random_any"] < row["matched"] - 1e-3, stage
    assert result.stages["dgcnn"]["pairs"] == 2 * 32  # the template-zone half of 64 points, both cases
    assert result.stages["workspace"]["pairs"] == result.stages["phi"]["pairs"] == 2 * 20
    assert result.stages["dgcnn"]["mean_pair_distance_m"] == pytest.approx(0.0, abs=1e-7)
    assert result.stages["workspace"]["other_case"] < 0.999  # another input at the same W point differs
    assert result.skipped == 0 and "| Matched pairs | 1.00 | 1.00 | 1.00 |" in result.markdown()
    again = feature_alignment(model, cases, seed=0)
    assert again.stages == result.stages  # deterministic


def test_a_shifted_object_is_not_aligned():
    model = tiny_model()
    case = sphere_case(model, shift_m=(0.0, 0.0, 0.003))  # 3 mm: still within the 5 mm contact distance
    result = feature_alignment(model, [case])
    assert result.stages["dgcnn"]["pairs"] > 0
    assert result.stages["dgcnn"]["matched"] < 0.999 and result.stages["workspace"]["matched"] < 0.999
    # (not Phi: in an untrained model the shared positional encoding and topology embedding of
    # one W index dominate the token, so Phi of matched pairs stays ~1 even for other inputs)


def test_no_contact_pairs_is_a_clear_error():
    model = tiny_model()
    far = sphere_case(model, shift_m=(1.0, 0.0, 0.0))  # 1 m away: nothing touches
    assert len(matched_pairs(far)["dgcnn"][0]) == 0
    with pytest.raises(NoContactPairsError, match="no matched pairs at stage"):
        feature_alignment(model, [far])
    with pytest.raises(NoContactPairsError, match="0 case"):
        feature_alignment(model, [])


def test_stage_feature_shapes():
    model = tiny_model()
    features = stage_features(model, sphere_case(model))
    cfg = model.config
    assert features["dgcnn"][0].shape == (cfg.n_input_points, cfg.feature_dim)
    assert features["workspace"][1].shape == (cfg.n_workspace, cfg.feature_dim)
    assert features["phi"][0].shape == (cfg.n_workspace, cfg.token_dim)


def test_build_case_puts_both_domains_in_the_palm_frame():
    """The object *is* the posed handprint, seen from a random palm pose, with normals pointing
    into the hand: in the palm frame its cloud is the handprint and its (flipped) input normals
    are the handprint's; the W labels are the training targets of the template."""
    hand = load_hand("shadow")
    model = tiny_model()
    q = hand.pose("open")
    handprint = load_handprint(hand, "learning")
    with torch.no_grad():
        hp, hn = hand_kinematics("shadow").pose_handprint(torch.tensor(q[None], dtype=torch.float32), handprint)
    rotation = random_rotations(1, np.random.default_rng(0))[0]
    translation_m = np.array([0.1, -0.2, 0.05])
    points = hp[0].double().numpy() @ rotation.T + translation_m  # object frame
    normals = -hn[0].double().numpy() @ rotation.T
    grasp = Grasp(rotation, translation_m, q)
    case = build_case(hand, model, grasp, points, normals, "m3", np.random.default_rng(0), "hand-as-object")
    assert np.allclose(case.object_cloud_m, hp[0].numpy(), atol=1e-6)
    n = model.config.n_input_points
    assert np.allclose(case.hand_surface, torch.cat([hp[0, :n], hn[0, :n]], -1).numpy(), atol=1e-6)
    lookup = {tuple(np.round(p, 6)): i for i, p in enumerate(hp[0].numpy())}
    index = [lookup[tuple(np.round(p, 6))] for p in case.object_surface[:, :3]]
    assert np.allclose(case.object_surface[:, 3:], hn[0, index].numpy(), atol=1e-6)  # inward = the hand's outward
    t = hand.topology_ids.index("m3")
    expected = project_template_labels(hp, hn, torch.as_tensor(handprint.zone), model.workspace, template_membership("shadow"))[0, t]
    assert case.topology_index == t and np.array_equal(case.w_labels, expected.numpy())
