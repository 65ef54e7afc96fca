"""The dexonomy-style planner: template data contract, init, QP and squeeze."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cotograsp_gym import planners
from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
from cotograsp_gym.errors import UnknownTopologyError
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.planners.base import PlanRequest
from cotograsp_gym.planners.dexonomy_style.planner import DexonomyConfig
from cotograsp_gym.planners.dexonomy_style.qp import project_simplex, solve_contact_forces
from cotograsp_gym.planners.dexonomy_style.structure import hand_structure

HANDS = ("shadow", "allegro")


@pytest.mark.parametrize("hand_id", HANDS)
def test_every_topology_has_a_template_whose_contact_bodies_carry_its_zones(hand_id):
    hand = load_hand(hand_id)
    handprint = load_handprint(hand, kind="learning")
    names = list(handprint.body_names)
    assert set(hand.type_templates) == set(hand.library)
    for topology, zones in hand.library.items():
        tpl = hand.type_template(topology)
        assert tpl.joints_rad.shape == (hand.n_joints,)
        assert np.all(tpl.joints_rad >= hand.joint_lower_rad - 1e-6) and np.all(tpl.joints_rad <= hand.joint_upper_rad + 1e-6)
        # every zone of the topology is annotated, on a body whose handprint carries that zone
        assert set(tpl.contact_zones.tolist()) == set(zones), topology
        for body, zone, point in zip(tpl.contact_bodies, tpl.contact_zones, tpl.contact_points_body_m):
            rows = (handprint.body_index == names.index(body)) & (handprint.zone == zone)
            assert rows.any(), (topology, body, zone)
            # the annotated point is a handprint point of that body and zone
            assert np.min(np.linalg.norm(handprint.points_body_m[rows] - point, axis=1)) < 1e-5
        np.testing.assert_allclose(np.linalg.norm(tpl.contact_normals_body, axis=1), 1.0, atol=1e-6)
        # groups: non-empty, disjoint, made of contact bodies, covering every contact body
        members = [b for g in tpl.required_groups for b in g]
        assert all(tpl.required_groups) and len(members) == len(set(members))
        assert set(members) == set(tpl.contact_bodies)


def test_bad_topology_names_the_choices():
    with pytest.raises(UnknownTopologyError, match="m6"):
        load_hand("allegro").type_template("m6")  # Allegro has no m6
    with pytest.raises(UnknownTopologyError):
        load_hand("shadow").type_template("m99")


def test_qp_balances_antipodal_contacts_and_not_one_sided_ones():
    points = torch.tensor([[[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0], [0.0, 0.03, 0.0]]], dtype=torch.float64)
    inward = -points / points.norm(dim=-1, keepdim=True)
    antipodal = solve_contact_forces(points, inward, torch.tensor([[True, True, False]]), mu=0.2)[1]
    corner = solve_contact_forces(points, inward, torch.tensor([[True, False, True]]), mu=0.2)[1]
    assert float(antipodal) < 1e-6 and float(corner) > 0.3
    x = project_simplex(torch.randn(5, 7, dtype=torch.float64), torch.rand(5, 7) > 0.3)
    assert torch.all(x >= 0) and torch.allclose(x.sum(1), torch.ones(5, dtype=torch.float64))


@pytest.fixture(scope="module")
def box():
    env = CoToGraspEnv(hand="shadow", objects="primitives/box_5cm")
    obs, _ = env.reset(seed=0, options={"topology": "m3"})
    return env, obs


@pytest.mark.parametrize("topology", ["m3", "m4"])
def test_init_on_a_box_puts_the_annotated_points_on_the_surface(box, topology):
    env, obs = box
    planner = planners.make("dexonomy-style", hand="shadow")
    points, normals = np.asarray(obs["points"], float), np.asarray(obs["normals"], float)
    surface = planner._observed_surface(obs)
    row = planner.templates.ids.index(topology)
    topo = torch.tensor([row])
    R0, t0, _ = planner._initial_poses(topo, points, normals, np.random.default_rng(0))
    rows = topo.repeat_interleave(len(R0))
    R, t, loss, _, _, _ = planner._init(rows, R0, t0, surface)
    mask = planner.templates.mask[row]
    contacts = planner.templates.points_palm[row][mask].double()

    def true_distance(R, t):
        h = contacts @ R.double().transpose(1, 2) + t.double()[:, None]
        return np.abs(env.unwrapped.current_object.signed_distance_m(h.numpy().reshape(-1, 3))).reshape(len(R), -1)

    best = torch.argsort(loss)[:3]
    after = true_distance(R[best], t[best])
    before = true_distance(R0, t0)
    assert np.all(np.median(after, axis=1) <= 0.002)  # annotated points on the box (2 mm)
    assert np.all(after.max(axis=1) <= 0.006)  # every contact within 6 mm of a rigid template
    assert np.median(after) < 0.5 * np.median(before)  # the gradient steps did the matching


def test_squeeze_moves_only_chains_with_contacts():
    """m3 (index tip + thumb tip): the squeeze changes index and thumb joints only."""
    planner = planners.make("dexonomy-style", hand="shadow")
    tpl = planner.templates
    row = tpl.ids.index("m3")
    rows = torch.tensor([row])
    q = tpl.joints[rows].clone()
    mask = tpl.mask[rows]
    points = tpl.points_palm[rows]  # palm frame = object frame (R = I)
    inward = tpl.normals_palm[rows]  # the hand pushes along its outward surface normal
    distance = torch.where(mask, 0.0, 1.0)
    pregrasp, squeeze, active = planner.squeeze_targets(rows, torch.eye(3)[None], q, distance, points, inward)
    structure = hand_structure(planner.hand)
    bodies = {tpl.body[row, c].item() for c in range(tpl.mask.shape[1]) if active[0, c]}
    moved_by_contacts = structure.chain_mask[sorted(bodies)].any(axis=0)
    dq = (squeeze - q)[0].numpy()
    assert np.all(dq[~moved_by_contacts] == 0.0)  # other digits exactly where they were
    assert np.abs(dq[moved_by_contacts]).max() > 1e-3  # the contacting chains do move
    assert np.all((pregrasp - q)[0].numpy()[~moved_by_contacts] == 0.0)
    # squeezing presses into the object: the contact points move along the pushing direction
    transforms = planner.kinematics.body_transforms(squeeze)
    from cotograsp_gym.planners.dexonomy_style.structure import pose_body_points

    moved, _ = pose_body_points(transforms, tpl.body[rows], tpl.points_body[rows])
    assert float(((moved - points) * inward).sum(-1)[active].sum()) > 0.0


def test_plan_unit_answers_every_request_reproducibly():
    planner = planners.make("dexonomy-style", hand="shadow", config=DexonomyConfig(n_init_points=4, n_inplane=2, init_steps=5, refine_steps=5))
    env = CoToGraspEnv(hand="shadow", objects="primitives/box_5cm")
    requests = []
    for k, topology in enumerate(["m1", "m3", "m3"]):
        o, _ = env.reset(seed=k, options={"topology": topology})
        requests.append(PlanRequest(o, k, 2))
    first = planner.plan_unit(requests)
    again = planner.plan_unit(requests)
    assert [len(g) for g in first.grasps] == [2, 2, 2]
    assert [len(f) for f in first.grasp_info] == [2, 2, 2]
    for a_list, b_list in zip(first.grasps, again.grasps):
        for a, b in zip(a_list, b_list):
            assert a.allclose(b, atol=0.0)
            assert a.squeeze_joints_rad.shape == a.pregrasp_joints_rad.shape == (22,)


def test_the_qp_residual_never_exceeds_its_bound():
    """The residual is a convex combination of G's columns, so at most their largest norm."""
    from cotograsp_gym.planners.dexonomy_style.rank_weights import qp_residual_bound

    generator = torch.Generator().manual_seed(0)
    for mu in (0.2, 0.6):
        points = torch.randn(64, 6, 3, generator=generator) * 0.05
        normals = torch.randn(64, 6, 3, generator=generator)
        normals = normals / normals.norm(dim=-1, keepdim=True)
        normals[:8] = normals[:8, :1]  # all contacts pushing one way: the largest errors
        mask = torch.rand(64, 6, generator=generator) > 0.3
        mask[:, 0] = True
        _, residual = solve_contact_forces(points, normals, mask, mu)
        assert float(residual.max()) <= qp_residual_bound(mu) + 1e-6


def test_the_rank_tiers_exceed_everything_their_lower_terms_can_reach():
    """Lexicographic tiers: a passing init candidate's key is bounded by its filters, so it
    ranks before any failing one; a QP-checked key is below every unchecked one."""
    from cotograsp_gym.planners.dexonomy_style import planner as p
    from cotograsp_gym.planners.dexonomy_style.rank_weights import passing_init_key_bound, qp_residual_bound

    config = DexonomyConfig()
    assert passing_init_key_bound(config) < p.INIT_FAILED_RANK
    assert p.INIT_FAILED_RANK + qp_residual_bound(p.INIT_MU) < p.NOT_QP_CHECKED_RANK


def test_the_hand_out_order_keeps_the_tiers_on_a_unit():
    """On a real unit: passing init keys below their bound, every QP-checked key of a topology
    below every unchecked one, refine energies far below the refine tier, no tier inversion."""
    from cotograsp_gym.planners.dexonomy_style import planner as p
    from cotograsp_gym.planners.dexonomy_style.rank_weights import measure_unit, passing_init_key_bound

    config = DexonomyConfig(n_init_points=6, n_inplane=4, init_steps=8, refine_steps=8)
    planner = planners.make("dexonomy-style", hand="allegro", config=config)
    env = CoToGraspEnv(hand="allegro", objects="primitives/box_5cm")
    requests = []
    for k, topology in enumerate(["m1", "m3", "m4", "m21"]):
        obs, _ = env.reset(seed=k, options={"topology": topology})
        requests.append(PlanRequest(obs, k, 2))
    measured = measure_unit(planner, requests)
    if measured["init_max_key_passed"] is not None:
        assert measured["init_max_key_passed"] <= passing_init_key_bound(config)
    assert measured["init_min_key_failed_checked"] >= p.INIT_FAILED_RANK
    assert measured["init_min_gap_unchecked_minus_checked"] > 0
    assert measured["refine_max_energy"] + p.INIT_FAILED_RANK < p.REFINE_FAILED_RANK
    assert measured["handout_tier_inversions"] == 0
