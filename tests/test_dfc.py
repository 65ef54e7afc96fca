"""The DFC-style planner: energy, gradients, initialisation, optimiser, protocol."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from cotograsp_gym import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, PointCloudSDF
from cotograsp_gym.planners.dfc.energy import (
    EnergyTerms,
    EnergyWeights,
    GraspEnergy,
    force_closure_energy,
    self_pairs,
)
from cotograsp_gym.planners.dfc.initialization import InitConfig, initial_poses
from cotograsp_gym.planners.dfc.optimizer import AnnealingConfig, anneal
from cotograsp_gym.planners.dfc.planner import DFCPlanner


def sphere_cloud(n: int = 400, radius: float = 0.04, seed: int = 0):
    """Points and outward normals on a sphere (a stand-in observation)."""
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return radius * normals, normals


def test_dfc_is_registered_and_unconditioned():
    assert "dfc" in planners.available()
    assert planners.planner_class("dfc") is DFCPlanner
    assert DFCPlanner.conditioned is False


def test_force_closure_energy_is_the_net_wrench_of_unit_normals():
    # four contacts on a sphere, two antipodal pairs: forces and torques cancel
    points = (
        torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]]], dtype=torch.float64)
        * 0.05
    )
    inward = -points / 0.05
    assert float(force_closure_energy(points, inward)) == pytest.approx(0.0, abs=1e-12)
    # the same normal four times: |sum n|^2 = 16, no torque (points on the normal's line)
    same = torch.tensor([[[0.0, 0, 1]] * 4], dtype=torch.float64)
    line = torch.tensor([[[0.0, 0, z] for z in (0.01, 0.02, 0.03, 0.04)]], dtype=torch.float64)
    assert float(force_closure_energy(line, same)) == pytest.approx(16.0)
    # G c written out as the DexGraspNet grasp map: [I ... I; [x]x ...] @ [n_1; ...; n_K]
    rng = np.random.default_rng(0)
    x, n = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))

    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    grasp_map = np.concatenate(
        [np.concatenate([np.eye(3)] * 4, axis=1), np.concatenate([skew(v) for v in x], axis=1)]
    )
    expected = np.sum((grasp_map @ n.reshape(-1)) ** 2)
    assert float(
        force_closure_energy(torch.tensor(x[None]), torch.tensor(n[None]))
    ) == pytest.approx(expected)


@pytest.fixture(scope="module")
def shadow_energy64():
    kinematics = HandKinematics("shadow", dtype=torch.float64)
    points, normals = sphere_cloud()
    sdf = PointCloudSDF(points, normals, dtype=torch.float64)
    return GraspEnergy(kinematics, load_handprint("shadow", "learning"), sdf)


def _active_batch(energy: GraspEnergy) -> tuple[torch.Tensor, torch.Tensor]:
    """Three grasps that switch every term on: close to (and into) the object, fingers
    crossing (self-penetration), joints past their limits."""
    hand = energy.hand
    rng = np.random.default_rng(3)
    points = energy.sdf.points.numpy()
    pose = initial_poses(points, hand, 3, rng, InitConfig(inflate_m=0.0, distance_m=(0.0, 0.0)))
    pose[0, :3] -= 0.01 * pose[0, :3] / np.linalg.norm(pose[0, :3])  # push the palm into the ball
    spheres = energy.spheres
    q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad, size=(256, hand.n_joints))
    colliding = spheres.self_penetration(spheres.posed(torch.tensor(q))).numpy() > 1e-3
    pose[1, 9:] = q[np.flatnonzero(colliding)[0]]
    pose[2, 9:] = hand.joint_upper_rad + 0.05
    pose[2, :3] += 0.02 * pose[2, :3] / np.linalg.norm(pose[2, :3])
    contacts = torch.as_tensor(rng.integers(energy.n_candidates, size=(3, 4)))
    return torch.tensor(pose, dtype=torch.float64), contacts


def test_energy_terms_are_named_and_weighted(shadow_energy64):
    pose, contacts = _active_batch(shadow_energy64)
    terms = shadow_energy64(pose, contacts)
    assert isinstance(terms, EnergyTerms)
    assert terms._fields == ("total", "fc", "dis", "pen", "spen", "joints")
    w = shadow_energy64.weights
    assert w == EnergyWeights(100.0, 100.0, 10.0, 1.0)  # DexGraspNet main branch
    assert EnergyWeights.for_hand(load_hand("allegro")).w_spen == 30.0  # DexGraspNet allegro branch
    weighted = (
        terms.fc
        + w.w_dis * terms.dis
        + w.w_pen * terms.pen
        + w.w_spen * terms.spen
        + w.w_joints * terms.joints
    )
    assert torch.allclose(terms.total, weighted)
    for name in ("fc", "dis", "pen", "spen", "joints"):  # the batch switches every term on
        assert float(getattr(terms, name).max()) > 0.0, name
    assert all(bool((t >= 0).all()) for t in terms)


def test_energy_gradient_matches_finite_differences_in_float64(shadow_energy64):
    pose, contacts = _active_batch(shadow_energy64)
    pose.requires_grad_(True)

    def every_term(x):
        return torch.stack(tuple(shadow_energy64(x, contacts)), dim=1)

    assert torch.autograd.gradcheck(every_term, (pose,), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_pruned_self_penetration_equals_the_full_sphere_sum(hand_id):
    kinematics = HandKinematics(hand_id, dtype=torch.float64)
    points, normals = sphere_cloud()
    energy = GraspEnergy(
        kinematics, load_handprint(hand_id), PointCloudSDF(points, normals, dtype=torch.float64)
    )
    hand = kinematics.hand
    span = hand.joint_upper_rad - hand.joint_lower_rad
    rng = np.random.default_rng(11)  # fresh joint vectors, up to 5 % past the limits
    q = rng.uniform(
        hand.joint_lower_rad - 0.05 * span,
        hand.joint_upper_rad + 0.05 * span,
        size=(256, hand.n_joints),
    )
    pose = torch.zeros(len(q), 9 + hand.n_joints, dtype=torch.float64)
    pose[:, 0] = 1.0  # far from the object
    pose[:, 3], pose[:, 7] = 1.0, 1.0  # identity rotation
    pose[:, 9:] = torch.as_tensor(q)
    spheres = HandSpheres(kinematics)
    full = spheres.self_penetration(spheres.posed(torch.as_tensor(q)))
    pruned = energy(pose, torch.zeros(len(q), 4, dtype=torch.long)).spen
    assert bool((full > 0).sum() > 25)
    assert torch.allclose(pruned, full, atol=1e-9)
    first, _ = self_pairs(hand_id)
    assert len(first) < int(spheres.pair_mask.sum())


def test_grid_sdf_agrees_with_the_point_cloud_sdf():
    points, normals = sphere_cloud(n=2048)
    sdf = PointCloudSDF(points, normals, dtype=torch.float64)
    grid = GridPointCloudSDF(sdf)
    rng = np.random.default_rng(1)
    query = torch.tensor(
        points[rng.integers(2048, size=1000)] + rng.normal(scale=0.01, size=(1000, 3))
    )
    error = (grid(query) - sdf(query)).abs()
    assert float(error.median()) < 1e-4 and float(error.max()) < 3e-3
    far = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)  # outside the grid: clamped cell
    assert float(grid(far)) > 0.9


def test_initial_poses_face_the_object_and_respect_the_limits(hand_id):
    hand = load_hand(hand_id)
    points, _ = sphere_cloud()
    config = InitConfig()
    pose = initial_poses(points, hand, 16, np.random.default_rng(0), config)
    again = initial_poses(points, hand, 16, np.random.default_rng(0), config)
    assert np.array_equal(pose, again)
    from cotograsp_gym.grasp import rotation_from_6d

    rotation = rotation_from_6d(pose[:, 3:9])
    palm_point = pose[:, :3] + rotation @ hand.palm_contact_point_m
    palm_normal = rotation @ hand.palm_normal
    towards = -palm_point / np.linalg.norm(palm_point, axis=1, keepdims=True)
    assert np.all(np.sum(palm_normal * towards, axis=1) > np.cos(config.cone_rad) - 0.05)
    gap = np.linalg.norm(palm_point, axis=1) - 0.04
    assert np.all(gap > config.inflate_m + config.distance_m[0] - 1e-3)
    assert np.all(gap < config.inflate_m + config.distance_m[1] + 0.01)
    q = pose[:, 9:]
    assert np.all(q >= hand.joint_lower_rad) and np.all(q <= hand.joint_upper_rad)


def test_annealing_at_zero_temperature_never_accepts_a_worse_state():
    def bowl(pose, contacts):  # a toy energy: distance to the origin plus a contact-index cost
        total = (pose**2).sum(dim=1) + 0.01 * contacts.double().sum(dim=1)
        zero = torch.zeros_like(total)
        return EnergyTerms(total, zero, zero, zero, zero, zero)

    pose = torch.tensor(np.random.default_rng(0).normal(size=(8, 5)))
    contacts = torch.full((8, 2), 9)
    config = AnnealingConfig(n_iter=60, starting_temperature=1e-12, step_size=0.05)
    result = anneal(bowl, pose, contacts, 10, config, torch.Generator().manual_seed(0))
    medians = [row["total_median"] for row in result.history]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(medians))
    before, after = bowl(pose, contacts).total, bowl(result.pose, result.contacts).total
    assert bool((after <= before).all()) and float(after.mean()) < 0.5 * float(before.mean())
    assert len(result.history) == config.n_iter + 1


def test_optimiser_lowers_the_grasp_energy():
    env = CoToGraspEnv(hand="shadow", objects="primitives/ball_7cm")
    obs, _ = env.reset(seed=0)
    planner = DFCPlanner("shadow", batch_size=8, n_iter=60)
    batch = planner.optimize(obs, seed=0)
    history = batch.result.history
    assert history[-1]["total_median"] < 0.5 * history[0]["total_median"]
    assert history[-1]["dis_median"] < history[0]["dis_median"]
    assert np.all(np.diff(batch.terms.total.numpy()[batch.order]) >= 0)  # best first


@pytest.mark.parametrize("kind", ["handprint", "digits"])
def test_planner_meets_the_protocol_on_both_hands(hand_id, kind):
    env = CoToGraspEnv(hand=hand_id, objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    planner = planners.make("dfc", hand=hand_id, batch_size=6, n_iter=15, contact_candidates=kind)
    assert str(planner.device) == ("cuda" if torch.cuda.is_available() else "cpu")
    grasps = planner.plan(obs, n=2, seed=7)
    assert len(grasps) == 2 and all(isinstance(g, Grasp) for g in grasps)
    for grasp in grasps:
        q = grasp.joint_angles_rad
        assert q.shape == (env.hand.n_joints,)
        assert np.all(q >= env.hand.joint_lower_rad) and np.all(q <= env.hand.joint_upper_rad)
    fresh = planners.make("dfc", hand=hand_id, batch_size=6, n_iter=15, contact_candidates=kind)
    again = fresh.plan(obs, n=2, seed=7)  # deterministic across instances, not only via the cache
    assert all(a.allclose(b, atol=0.0) for a, b in zip(grasps, again))
    other = fresh.plan(obs, n=2, seed=8)
    assert not other[0].allclose(grasps[0], atol=1e-6)
    action, state = planner.predict(obs)
    assert env.action_space.contains(action) and state is None
    if kind == "digits":
        zones = planner.candidates.zone
        assert not np.isin(zones, range(1, 8)).any()
