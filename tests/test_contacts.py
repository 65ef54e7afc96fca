"""Hand-object contacts -> zone sets: geometric (distance / aligned) and MuJoCo modes.

The test poses are built analytically from the dense handprint: the open hand is placed
so that a known part of the index distal phalanx (zones 10 = ulnar half, 11 = radial half
on both hands) lies at a chosen gap from a face of the 3 cm box (box_3cm), and nothing
else of the hand comes near it.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np
import pytest

from cotograsp_gym.grasp import Grasp, rotation_from_6d
from cotograsp_gym.hands import load_hand
from cotograsp_gym.hands.handprint import load_handprint, mujoco_body_poses
from cotograsp_gym.objects import get_object
from cotograsp_gym.sim.contacts import (
    ALIGNED_GAMMA,
    CONTACT_DISTANCE_M,
    ContactConfig,
    geometric_zones,
    hand_object_penetration_m,
    handprint_in_object_frame,
    held_zones,
    mujoco_contact_zones,
)
from cotograsp_gym.sim.shake import ShakeTest

BOX = "primitives/box_3cm"
BOX_HALF_M = 0.015
INDEX_PROXIMAL, INDEX_DISTAL_ULNAR, INDEX_DISTAL_RADIAL = 9, 10, 11  # same on both hands
# A 90-degree-multiple rotation (palm x -> object y, y -> z, z -> x): the cube's faces stay
# axis-aligned in the palm frame, so the analytic poses hold in any such orientation.
PERMUTATION = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@lru_cache(maxsize=None)
def _shake_test(hand_id: str, object_id: str = BOX) -> ShakeTest:
    return ShakeTest(load_hand(hand_id), get_object(object_id), "paper")


@lru_cache(maxsize=None)
def _index_tip_geometry(hand_id: str) -> dict[str, np.ndarray | float]:
    """Palm-frame geometry of the open hand's index distal phalanx, from the handprint."""
    hand = load_hand(hand_id)
    handprint = load_handprint(hand, "dense")
    rotations, positions = mujoco_body_poses(hand, hand.pose("open")[None])
    points = handprint.pose(rotations, positions)[0][0]
    ulnar = points[handprint.zone == INDEX_DISTAL_ULNAR]
    radial_points = points[handprint.zone == INDEX_DISTAL_RADIAL]
    finger, normal = hand.finger_axis, hand.palm_normal
    # the lateral axis pointing from the ulnar half to the radial half (towards the thumb)
    radial = np.cross(normal, finger)
    radial *= np.sign(radial @ (radial_points.mean(axis=0) - ulnar.mean(axis=0)))
    # the box starts 8 mm beyond the end of the middle phalanx (zone 9), so only the
    # distal phalanx can come within the 5 mm contact distance
    start = float((points[handprint.zone == INDEX_PROXIMAL] @ finger).max()) + 0.008
    tip = points[np.isin(handprint.zone, [INDEX_DISTAL_ULNAR, INDEX_DISTAL_RADIAL])]
    tip = tip[tip @ finger >= start]
    radial_tip = radial_points[radial_points @ finger >= start]
    return {
        "finger": finger,
        "normal": normal,
        "radial": radial,
        "start": start,
        "radial_face": float((radial_tip @ radial).max()),  # outermost radial-side point
        "radial_mid": radial_tip.mean(axis=0),
        "palmar_face": float((tip @ normal).max()),  # outermost palmar point of the tip
        "split": 0.5 * float((ulnar @ radial).max() + (radial_points @ radial).min()),
    }


def _side_box_centre(hand_id: str, gap_m: float) -> np.ndarray:
    """Palm-frame centre of a box whose face is ``gap_m`` beside the radial side of the tip."""
    g = _index_tip_geometry(hand_id)
    finger, normal, radial = g["finger"], g["normal"], g["radial"]
    return (
        radial * (g["radial_face"] + gap_m + BOX_HALF_M)
        + finger * (g["start"] + BOX_HALF_M)
        + normal * float(g["radial_mid"] @ normal)
    )


def _palmar_box_centre(hand_id: str, gap_m: float) -> np.ndarray:
    """Palm-frame centre of a box whose face is ``gap_m`` in front of the tip's palmar
    surface, covering both halves (its ulnar edge 3 mm past the zone 10 / 11 split)."""
    g = _index_tip_geometry(hand_id)
    finger, normal, radial = g["finger"], g["normal"], g["radial"]
    return (
        normal * (g["palmar_face"] + gap_m + BOX_HALF_M)
        + radial * (g["split"] - 0.003 + BOX_HALF_M)
        + finger * (g["start"] + BOX_HALF_M)
    )


def _posed(hand_id: str, centre_palm_m: np.ndarray, rotation=np.eye(3)):
    """(test, data) with the open hand placed so the box (at the origin) sits at
    ``centre_palm_m`` in the palm frame; kinematics computed."""
    test = _shake_test(hand_id)
    data = mujoco.MjData(test.model)
    q = test.hand.pose("open")
    grasp = Grasp(rotation, -rotation @ centre_palm_m, q)
    test.set_grasp_state(data, grasp, q)
    mujoco.mj_kinematics(test.model, data)
    return test, data


def _zones(test: ShakeTest, data, config: ContactConfig = ContactConfig()) -> frozenset[int]:
    return geometric_zones(test.scene, data, test.obj, load_handprint(test.hand, "dense"), config)


# ------------------------------------------------------------------ config


def test_contact_config_defaults_and_validation():
    config = ContactConfig()
    assert config.contact_distance_m == CONTACT_DISTANCE_M == 0.005
    assert config.mode == "distance" and config.aligned_gamma == ALIGNED_GAMMA == 2.0
    for bad in (0.0, -0.001, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="contact_distance_m"):
            ContactConfig(contact_distance_m=bad)
    with pytest.raises(ValueError, match="'distance' or 'aligned'"):
        ContactConfig(mode="nearest")


# ------------------------------------------------------------------ geometric zones


@pytest.mark.parametrize("rotation", [np.eye(3), PERMUTATION], ids=["identity", "rotated"])
def test_one_fingertip_zone_at_2mm_gives_exactly_that_zone(hand_id, rotation):
    test, data = _posed(hand_id, _side_box_centre(hand_id, 0.002), rotation)
    assert _zones(test, data) == {INDEX_DISTAL_RADIAL}
    # the handprint in the object frame: the nearest point is the 2 mm gap
    handprint = load_handprint(test.hand, "dense")
    points, normals = handprint_in_object_frame(test.scene, data, handprint)
    distance = test.obj.signed_distance_m(points)
    nearest = int(np.argmin(distance))
    assert distance[nearest] == pytest.approx(0.002, abs=1e-9)
    assert handprint.zone[nearest] == INDEX_DISTAL_RADIAL
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    # no other zone comes within the contact distance
    others = handprint.zone != INDEX_DISTAL_RADIAL
    assert distance[others].min() > CONTACT_DISTANCE_M


def test_palmar_tip_at_2mm_gives_both_distal_halves(hand_id):
    test, data = _posed(hand_id, _palmar_box_centre(hand_id, 0.002))
    assert _zones(test, data) == {INDEX_DISTAL_ULNAR, INDEX_DISTAL_RADIAL}
    assert _zones(test, data, ContactConfig(mode="aligned")) == {
        INDEX_DISTAL_ULNAR,
        INDEX_DISTAL_RADIAL,
    }


def test_contact_distance_smaller_than_the_gap_gives_no_zones(hand_id):
    test, data = _posed(hand_id, _side_box_centre(hand_id, 0.002))
    assert _zones(test, data, ContactConfig(contact_distance_m=0.0019)) == frozenset()
    assert _zones(test, data, ContactConfig(contact_distance_m=0.0021)) == {INDEX_DISTAL_RADIAL}
    # farther than the default 5 mm: nothing
    test, data = _posed(hand_id, _side_box_centre(hand_id, 0.006))
    assert _zones(test, data) == frozenset()


def test_hand_far_from_the_object_touches_nothing(hand_id):
    test, data = _posed(hand_id, np.array([0.5, 0.5, 0.5]))
    assert _zones(test, data) == frozenset()
    assert _zones(test, data, ContactConfig(mode="aligned")) == frozenset()


def test_aligned_mode_never_gives_more_zones_than_distance(hand_id):
    test = _shake_test(hand_id, "primitives/box_5cm")
    hand = test.hand
    data = mujoco.MjData(test.model)
    rng = np.random.default_rng(0)
    touched = 0
    for i in range(12):
        rotation = rotation_from_6d(rng.normal(size=6))
        q = rng.uniform(hand.joint_lower_rad, hand.joint_upper_rad)
        translation = rng.uniform(-0.08, 0.08, size=3) if i else np.zeros(3)
        test.set_grasp_state(data, Grasp(rotation, translation, q), q)
        mujoco.mj_kinematics(test.model, data)
        plain = _zones(test, data)
        aligned = _zones(test, data, ContactConfig(mode="aligned"))
        assert aligned <= plain, (i, sorted(plain), sorted(aligned))
        touched += bool(plain)
    assert touched >= 3  # the sample exercised real contacts


def test_aligned_mode_drops_a_zone_whose_surface_faces_away():
    # Shadow: the tip pushed 4 mm into the box's side face. The ulnar half (zone 10) is
    # then within 5 mm of the face, but its surface faces away from it: the plain distance
    # counts it, the aligned distance does not.
    test, data = _posed("shadow", _side_box_centre("shadow", -0.004))
    assert _zones(test, data) == {INDEX_DISTAL_ULNAR, INDEX_DISTAL_RADIAL}
    assert _zones(test, data, ContactConfig(mode="aligned")) == {INDEX_DISTAL_RADIAL}


# ------------------------------------------------------------------ MuJoCo contacts


@pytest.mark.parametrize("side", ["radial", "palmar"])
def test_mujoco_contacts_agree_with_geometric_zones_when_pressed(hand_id, side):
    centre = (_side_box_centre if side == "radial" else _palmar_box_centre)(hand_id, -0.001)
    test, data = _posed(hand_id, centre)
    mujoco.mj_forward(test.model, data)
    handprint = load_handprint(test.hand, "dense")
    geometric = _zones(test, data)
    from_mujoco = mujoco_contact_zones(test.scene, data, handprint)
    assert from_mujoco, "MuJoCo reports no hand-object contact at a 1 mm penetration"
    if side == "radial":
        assert from_mujoco == geometric == {INDEX_DISTAL_RADIAL}
    else:
        # the capsule's palmar contact line is the zone 10 / 11 split: MuJoCo's contact
        # points (one or two per geom pair) land on one half, the area reading has both
        assert geometric == {INDEX_DISTAL_ULNAR, INDEX_DISTAL_RADIAL}
        assert from_mujoco <= geometric
    # the sampled handprint sits on the collision surface: MuJoCo's depth is the 1 mm
    # (plus the sampling's shortfall of the true extreme point, well under 0.3 mm)
    assert hand_object_penetration_m(test.scene, data) == pytest.approx(0.001, abs=3e-4)


def test_mujoco_contacts_at_a_gap_are_empty(hand_id):
    test, data = _posed(hand_id, _side_box_centre(hand_id, 0.002))
    mujoco.mj_forward(test.model, data)
    handprint = load_handprint(test.hand, "dense")
    assert mujoco_contact_zones(test.scene, data, handprint) == frozenset()
    assert hand_object_penetration_m(test.scene, data) == 0.0


def test_mujoco_contacts_survive_pressing_physics_steps():
    # Shadow, the tip 1 mm into the box side; a few steps with the hand held in place:
    # the finger keeps touching with the same zone.
    test, data = _posed("shadow", _side_box_centre("shadow", -0.001))
    handprint = load_handprint(test.hand, "dense")
    for _ in range(5):
        mujoco.mj_step(test.model, data)
    assert mujoco_contact_zones(test.scene, data, handprint) == {INDEX_DISTAL_RADIAL}
    mujoco.mj_kinematics(test.model, data)
    assert _zones(test, data) == {INDEX_DISTAL_RADIAL}


# ------------------------------------------------------------------ held zones


def test_held_zones_majority_of_directions():
    a, b, c = 3, 11, 20
    per_direction = [
        frozenset({a, b, c}),
        frozenset({a, b}),
        frozenset({a, b}),
        frozenset({a}),
        frozenset({a, c}),
        frozenset(),
    ]
    # a: 5 of 6, b: 3 of 6 (exactly half counts), c: 2 of 6 (no)
    assert held_zones(per_direction) == {a, b}
    assert held_zones(per_direction, min_share=1.0) == frozenset()
    assert held_zones(per_direction, min_share=5 / 6) == {a}
    assert held_zones(per_direction, min_share=0.0) == {a, b, c}
    assert held_zones(per_direction, min_share=0.34) == {a, b}  # 2 / 6 < 0.34 * 6
    assert held_zones(per_direction, min_share=1 / 3) == {a, b, c}


def test_held_zones_edge_cases():
    assert held_zones([]) == frozenset()
    assert held_zones([frozenset()] * 6) == frozenset()
    assert held_zones([frozenset({7})] * 6) == {7}
    assert held_zones([frozenset({7})]) == {7}
    assert held_zones([frozenset({7}), frozenset()]) == {7}  # 1 of 2 is half
    assert held_zones([frozenset({7}), frozenset(), frozenset()]) == frozenset()
    result = held_zones([frozenset({1, 2})] * 3)
    assert isinstance(result, frozenset)
    assert all(isinstance(z, int) for z in result)
