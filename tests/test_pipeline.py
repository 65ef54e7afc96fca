"""Shared pipeline pieces: aligned distance, projection, W, data hash, FC, pose sampling, optimiser."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.planners.pipeline import aligned
from cotograsp_gym.planners.pipeline.aligned import aligned_distance, aligned_min, knn_project, project_labels
from cotograsp_gym.planners.pipeline.candidates import STAGES, ContactMapPlanner, palm_frame_surface
from cotograsp_gym.planners.pipeline.force_closure import check_label_force_closure, force_closure_quality
from cotograsp_gym.planners.pipeline.handprint_data import HandprintDataset, generate_handprint_dataset
from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.pipeline.pose_sampling import PALM_CLEARANCE_M, PoseSampler
from cotograsp_gym.planners.pipeline.workspace import build_workspace, morton_order, workspace_hash


def _sphere(n=2048, radius=0.035, seed=0):
    normals = np.random.default_rng(seed).normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return normals * radius, normals


def _open_handprint(hand="shadow"):
    spec = load_hand(hand)
    handprint = load_handprint(spec, "learning")
    points, normals = hand_kinematics(hand).pose_handprint(torch.as_tensor(spec.pose("open")[None], dtype=torch.float32), handprint)
    return spec, handprint, points, normals


def test_aligned_distance_factors():
    x = torch.zeros(1, 1, 3)
    n = torch.tensor([[[0.0, 0.0, 1.0]]])
    y = torch.tensor([[[0.0, 0.0, 0.01], [0.01, 0.0, 0.0], [0.0, 0.0, -0.01]]])
    a = aligned_distance(x, n, y)[0, 0]
    assert a[0] == pytest.approx(0.01, rel=1e-2)
    assert a[1] == pytest.approx(0.01 * math.e**2, rel=1e-2)
    assert a[2] == pytest.approx(0.01 * math.e**4, rel=1e-2)


def test_chunked_equals_dense(monkeypatch):
    rng = torch.Generator().manual_seed(0)
    x, y = torch.rand(2, 50, 3, generator=rng), torch.rand(2, 70, 3, generator=rng)
    n = torch.nn.functional.normalize(torch.randn(2, 50, 3, generator=rng), dim=-1)
    dense = aligned_distance(x, n, y)
    monkeypatch.setattr(aligned, "MAX_ELEMENTS", 300)  # forces 3-row chunks
    a_min, index = aligned_min(x, n, y)
    assert torch.allclose(a_min, dense.min(dim=1).values)
    assert torch.equal(index, dense.argmin(dim=1))
    features = torch.rand(2, 50, 4, generator=rng)
    out = knn_project(x, n, features, y, k=5, scale_m=0.1)
    a, i = torch.topk(dense.transpose(1, 2), 5, largest=False)
    expected = (torch.gather(features[:, None].expand(-1, 70, -1, -1), 2, i[..., None].expand(-1, -1, -1, 4)) * (torch.exp(-a / 0.1) / 5)[..., None]).sum(2)
    assert torch.allclose(out, expected, atol=1e-6)


def test_projection_of_a_known_template():
    spec, handprint, points, normals = _open_handprint()
    template = spec.library["m2"]
    zones = torch.as_tensor(handprint.zone)
    in_template = torch.isin(zones, torch.as_tensor(template))
    front = points[0] + 0.003 * normals[0]  # 3 mm in front of every handprint point
    behind = points[0] - 0.003 * normals[0]
    far = points[0][:50] + torch.tensor([0.0, -0.1, 0.0])
    workspace = torch.cat([front, behind, far])
    labels = project_labels(points, normals, zones, workspace, zones=template)[0]
    n = len(front)
    assert (labels[:n][in_template] == zones[in_template]).float().mean() > 0.95
    assert set(torch.unique(labels).tolist()) <= set(template) | {0}
    assert (labels[n : 2 * n] == 0).float().mean() > 0.95  # behind the surface: no contact
    assert (labels[2 * n :] == 0).all()  # 10 cm away
    assert (project_labels(points, normals, zones, workspace, zones=(99,)) == 0).all()  # no target


def test_workspace_and_data_hash(tmp_path):
    first = generate_handprint_dataset("shadow", 20, seed=0)
    assert first.content_hash == generate_handprint_dataset("shadow", 20, seed=0).content_hash
    assert first.content_hash != generate_handprint_dataset("shadow", 20, seed=1).content_hash
    first.save(tmp_path / "d.npz")
    assert HandprintDataset.load(tmp_path / "d.npz").content_hash == first.content_hash
    points, normals, zones = first.pose()
    assert points.shape == (20, 2048, 3) and torch.allclose(normals.norm(dim=-1), torch.ones(1), atol=1e-5)
    w = build_workspace(points.numpy(), 256, seed=0)
    assert w.shape == (256, 3) and w.dtype == np.float32
    assert np.array_equal(morton_order(w), np.arange(256))  # already in curve order
    assert workspace_hash(w) == workspace_hash(build_workspace(points.numpy(), 256, seed=0))
    assert workspace_hash(w) != workspace_hash(w[::-1])  # the order is part of W
    # consecutive W points are close (spatially coherent order) compared to random order
    step = np.linalg.norm(np.diff(w, axis=0), axis=1).mean()
    shuffled = w[np.random.default_rng(0).permutation(len(w))]
    assert step < 0.5 * np.linalg.norm(np.diff(shuffled, axis=0), axis=1).mean()


def test_force_closure_pinch_vs_one_sided():
    points = np.array([[0.03, 0.01, 0.01], [0.03, -0.01, -0.01], [-0.03, 0.0, 0.01], [-0.03, 0.01, -0.01]])
    inward = np.array([[-1.0, 0, 0], [-1, 0, 0], [1, 0, 0], [1, 0, 0]])
    ok, epsilon = force_closure_quality(points, inward, np.zeros(3))
    assert ok and epsilon > 0
    one_sided = force_closure_quality(points, np.tile([[-1.0, 0, 0]], (4, 1)), np.zeros(3))
    assert one_sided == (False, 0.0)
    assert force_closure_quality(points[:1], inward[:1]) == (False, 0.0)
    # from a label map: two zones whose W points sit on opposite faces of a cube
    workspace = np.concatenate([points[:2], points[2:]])
    labels = np.array([5, 5, 9, 9])
    cube = np.concatenate([points, points * [1, 1.5, 1.5]])
    normals = np.concatenate([inward, inward])
    ok, _, contacts = check_label_force_closure(workspace, labels, cube, normals)
    assert list(contacts.zones) == [5, 9] and not ok  # two point contacts: torque about their line is free


@pytest.fixture(scope="module")
def sampler():
    return PoseSampler("shadow", n_configs=60)


def test_palm_sampler_faces_the_object(sampler):
    points, _ = _sphere()
    poses = sampler.palm(points, 16, np.random.default_rng(0))
    palm_point = poses.rotations @ sampler.hand.palm_contact_point_m + poses.translations
    palm_normal = poses.rotations @ sampler.hand.palm_normal
    distance = np.linalg.norm(palm_point, axis=1)
    offset = sampler.hand.planning.palm_offset_m
    assert np.all(distance > 0.035 + offset - 2e-3) and np.all(distance < 0.035 + offset + 2e-3)
    assert np.all(np.einsum("ki,ki->k", palm_normal, -palm_point / distance[:, None]) > 0.99)  # toward the centre


def test_distal_sampler_respects_filters(sampler):
    points, _ = _sphere(radius=0.02)
    zones = sampler.hand.library["m2"]
    workspace = sampler.sub_workspace(zones)
    assert len(workspace) > 0 and sampler.filter_mask(workspace).all()
    poses = sampler.distal(points, zones, 6, np.random.default_rng(1))
    assert len(poses) == 6
    local = poses.object_in_palm(points)
    assert not sampler.collides_with_open_hand(local).any()
    for k in range(len(poses)):  # one object point sits on a truncated sub-workspace point
        gap = np.linalg.norm(local[k][:, None] - workspace[None], axis=-1).min()
        assert gap < 1e-6
    centres, radii, on_palm = sampler._open_spheres
    gaps = np.linalg.norm(local.reshape(-1, 3)[:, None] - centres[on_palm][None], axis=-1) - radii[on_palm]
    assert gaps.min() >= PALM_CLEARANCE_M - 1e-9
    # every candidate colliding: bounded attempts, no endless loop
    drawn = []

    def always(local):
        drawn.append(len(local))
        return np.ones(len(local), dtype=bool)

    sampler.collides_with_open_hand = always
    try:
        assert len(sampler.distal(points, zones, 3, np.random.default_rng(0))) == 0
    finally:
        del sampler.collides_with_open_hand
    assert sum(drawn) == sampler.max_attempts_per_pose * 3


def _single_term(term, **kwargs):
    weights = {t: 0.0 for t in ("dist", "pen", "spen", "joints", "rep")}
    weights[term] = 1.0
    return OptimiserConfig(weights=weights, iterations=25, clones=1, late_fraction=0.0, **kwargs)


def test_optimiser_reduces_every_energy_term(sampler):
    spec = sampler.hand
    points, normals = _sphere(radius=0.03)
    poses = sampler.palm(points, 2, np.random.default_rng(0))
    # targets: the canonical-pose fingertip handprint points of zones of m2, in the palm frame
    handprint = load_handprint(spec, "learning")
    posed, _ = hand_kinematics(spec.id).pose_handprint(torch.as_tensor(spec.pose("canonical")[None], dtype=torch.float32), handprint)
    keep = np.isin(handprint.zone, spec.library["m2"])
    targets = [(posed[0].numpy()[keep][:40], handprint.zone[keep][:40])] * 2
    start = np.tile(spec.pose("opt_start"), (2, 1))
    rng = np.random.default_rng(0)
    raw = rng.uniform(spec.joint_lower_rad, spec.joint_upper_rad, size=(400, spec.n_joints))
    probe = JointOptimiser(spec, _single_term("spen"))
    with torch.no_grad():
        spen = probe.spheres.self_penetration(probe._pose(torch.as_tensor(raw, dtype=torch.float32))[1]).numpy()
    colliding = raw[np.argsort(-spen)[:2]]
    cases = {
        "dist": (start, targets),
        "pen": (np.tile(spec.pose("canonical"), (2, 1)), [(np.zeros((0, 3)), np.zeros(0, int))] * 2),
        "rep": (np.tile(spec.pose("canonical"), (2, 1)), [(np.zeros((0, 3)), np.zeros(0, int))] * 2),
        "joints": (start + 0.3 * np.sign(start - 0.5 * (spec.joint_lower_rad + spec.joint_upper_rad) + 1e-9) * 2, targets),
        "spen": (colliding, targets),
    }
    # a pose close enough that the closed hand penetrates and the fingers are near the surface
    close = poses.translations - 0.012 * (poses.rotations @ spec.palm_normal)
    # for E_pen / E_rep: identity palm pose, a 2 cm ball around the canonical fingertips
    tips = posed[0].numpy()[handprint.zone == spec.library["m2"][0]].mean(axis=0)
    ball, ball_normals = _sphere(radius=0.02)
    for term, (q0, tg) in cases.items():
        optimiser = JointOptimiser(spec, _single_term(term))
        if term == "joints":
            q0 = np.where(np.arange(spec.n_joints) % 2 == 0, spec.joint_upper_rad + 0.2, spec.joint_lower_rad - 0.2)[None].repeat(2, 0)
        if term in ("pen", "rep"):
            result = optimiser.optimise(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), ball + tips, ball_normals, tg, initial_joints=q0)
        else:
            result = optimiser.optimise(poses.rotations, close, points, normals, tg, initial_joints=q0)
        before, after = result.initial[term], result.final[term]
        assert np.all(before > 0), (term, before)
        assert np.all(after < before), (term, before, after)
    full = JointOptimiser(spec, OptimiserConfig(iterations=20))
    result = full.optimise(poses.rotations, poses.translations, points, normals, targets)
    assert len(result.grasps) == 2
    assert np.all((result.joint_angles_rad >= spec.joint_lower_rad - 1e-9) & (result.joint_angles_rad <= spec.joint_upper_rad + 1e-9))


# ------------------------------------------------------------------ the candidate pipeline

CONTACT_MAP_PLANNERS = [("goag", {"candidates": 4}, False)] + [
    (name, {}, True) for name in ("cotograsp", "cotograsp-no-label-check", "cotograsp-no-fc", "cotograsp-no-check")
]


@pytest.mark.parametrize("name, options, conditioned", CONTACT_MAP_PLANNERS)
def test_contact_map_planners_plan_deterministically_with_every_stage_timed(name, options, conditioned):
    from cotograsp_gym import planners

    planner = planners.make(name, hand="shadow", max_rounds=2, optimiser=OptimiserConfig(iterations=3), **options)
    assert isinstance(planner, ContactMapPlanner) and planner.conditioned is conditioned
    normals = np.random.default_rng(0).normal(size=(1024, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    obs = {"points": normals * 0.035, "normals": normals, "topology_index": 3, "extent": np.full(3, 0.035)}
    result = planner.plan(obs, n=1, seed=0)
    grasps = result.grasps
    assert len(grasps) == 1 and grasps[0].joint_angles_rad.shape == (planner.hand.n_joints,)
    again = planner.plan(obs, n=1, seed=0).grasps
    assert np.allclose(again[0].joint_angles_rad, grasps[0].joint_angles_rad)
    assert set(result.timing_ms) == {*STAGES, "total"}
    assert result.stats["rounds"] >= 1 and result.stats["tried"] >= 1


def test_palm_frame_surface_flips_the_normals_inward(sampler):
    points, normals = _sphere()
    poses = sampler.palm(points, 3, np.random.default_rng(1))
    local, inward, surface = palm_frame_surface(poses, points, normals, 100, np.random.default_rng(2))
    assert local.shape == inward.shape == (3, len(points), 3) and surface.shape == (3, 100, 6)
    back = np.einsum("kij,kmj->kmi", poses.rotations, local) + poses.translations[:, None]
    np.testing.assert_allclose(back, np.broadcast_to(points, back.shape), atol=1e-12)
    np.testing.assert_allclose(np.einsum("kij,kmj->kmi", poses.rotations, inward), -np.broadcast_to(normals, inward.shape), atol=1e-12)

