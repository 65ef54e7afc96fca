"""The palm sampler's anchor: the hand's palm point (the paper) or the template's own palm zones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from cotograsp_gym import planners
from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.pipeline.pose_sampling import PoseSampler


@pytest.fixture(scope="module")
def sampler():
    return PoseSampler(load_hand("shadow"))


def _cube(n=600, half=0.03, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-half, half, size=(n, 3))
    axis = rng.integers(3, size=n)
    points[np.arange(n), axis] = np.sign(rng.normal(size=n)) * half
    return points


def _hull_distance(points, x):
    """Signed distance of x to the convex hull (positive outside)."""
    return float(np.max(ConvexHull(points).equations @ np.append(x, 1.0)))


def test_template_anchor_is_the_mean_of_its_palm_zone_centroids(sampler):
    hand = sampler.hand
    zones = hand.template_zones("m9")
    mine = sorted(sampler.palm_zones & set(zones))
    assert mine  # m9 touches the palm
    expected = np.mean([sampler.palm_zone_centroids_m[z] for z in mine], axis=0)
    np.testing.assert_allclose(sampler.template_anchor_m(zones), expected)
    assert sampler.template_anchor_m(hand.template_zones("m1")) is None  # a precision template: no palm zone


@pytest.mark.parametrize("anchor", ["hand", "template"])
def test_the_anchor_sits_the_palm_offset_outside_the_hull(sampler, anchor):
    hand = sampler.hand
    zones = hand.template_zones("m9")
    points = _cube()
    poses = sampler.sample(points, zones, 6, np.random.default_rng(1), palm_anchor=anchor)
    point = hand.palm_contact_point_m if anchor == "hand" else sampler.template_anchor_m(zones)
    for rotation, translation in zip(poses.rotations, poses.translations):
        world = rotation @ point + translation
        assert _hull_distance(points, world) == pytest.approx(hand.planning.palm_offset_m, abs=1e-9)


def test_distal_templates_ignore_the_anchor(sampler):
    points = _cube()
    zones = sampler.hand.template_zones("m1")
    a = sampler.sample(points, zones, 4, np.random.default_rng(2), palm_anchor="hand")
    b = sampler.sample(points, zones, 4, np.random.default_rng(2), palm_anchor="template")
    np.testing.assert_array_equal(a.translations, b.translations)


def test_an_unknown_anchor_names_the_choices(sampler):
    with pytest.raises(ValueError, match="hand, template"):
        sampler.sample(_cube(), sampler.hand.template_zones("m9"), 2, np.random.default_rng(0), palm_anchor="centre")
    with pytest.raises(ValueError, match="hand, template"):
        planners.make("cotograsp", hand="shadow", palm_anchor="centre")
