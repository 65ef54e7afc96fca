"""``ShortestExtentPlanner``: approach the object along its shortest extent, close the hand.

About forty lines of code that use only the public API of cotograsp-gym: the env's
observation, the hand's :class:`~cotograsp_gym.hands.HandSpec` and
:class:`~cotograsp_gym.grasp.Grasp`. For one observation it

1. finds the object's shortest axis ``d`` (the smallest of ``obs["extent"]``, the object's
   half-extents along the object-frame axes) and its longest axis ``f``;
2. turns the palm to face the object along ``-d`` (from a side of the object drawn from the
   seed), with the straight fingers along ``f`` (sign drawn from the seed);
3. puts the palm's anchor point over the centre of the observed points, just outside
   their farthest point along ``d``: close for a requested topology whose template has a
   palm zone (a power grasp: the palm touches), farther out for a fingertip topology;
4. closes every closing joint from the open pose a seeded fraction of the way to its
   closing limit (the protocol's squeeze closes the rest during scoring).

Every random choice comes from ``numpy.random.default_rng(seed)``, so a seed gives one grasp.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.planners.base import Planner

# Palm anchor point to the object's farthest surface point along the approach. Ours, by
# design: 5 mm leaves the palm just off the surface for palm (power) templates, as the
# squeeze closes the gap; 40 mm is about half a finger's length (Shadow and Allegro digits
# are ~0.1 m), so only the curled fingers reach for fingertip templates.
PALM_GAP_M = 0.005
FINGERTIP_GAP_M = 0.04
# Fraction of the way from the open pose to each closing joint's limit. Ours, measured on
# primitives/can and box_5cm (m3 and m18, both hands, 4 grasps each, 32 in all, paper
# protocol): (0, 0.2) held 0 of 32 (the fingers barely touch; the object slips out in the
# shake), (0.2, 0.4) held 4 and started 6 inside the object (scored as penetration);
# the protocol's squeeze rule closes the fingers the rest of the way during scoring.
CLOSURE_RANGE = (0.2, 0.4)


class ShortestExtentPlanner(Planner):
    """Approach along the shortest extent, fingers along the longest one; conditioned only
    through whether the requested topology's template has a palm zone."""

    name = "my-planner"
    conditioned = True  # plan() reads obs["topology_index"]

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        """``n`` grasps for one observation; the same seed gives the same grasps."""
        rng = np.random.default_rng(seed)
        hand = self.hand
        points = np.asarray(obs["points"], dtype=np.float64)  # (N, 3), object frame, m
        extent = np.asarray(obs["extent"], dtype=np.float64)  # (3,) half-extents, m
        order = np.argsort(extent, kind="stable")  # shortest, middle, longest axis
        zones = set(hand.template_zones(self.requested_topology(obs)))
        gap_m = PALM_GAP_M if zones & hand.planning.palm_zones else FINGERTIP_GAP_M
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))  # (3,)
        # the palm frame's own axes: out of the palm, along the fingers, and their cross
        palm_axes = np.stack([hand.palm_normal, hand.finger_axis,
                              np.cross(hand.palm_normal, hand.finger_axis)], axis=1)  # (3, 3)
        open_rad = hand.pose("open")  # (J,)
        closing = hand.closing_direction  # (J,) +1 / -1 / 0
        limit_rad = np.where(closing > 0, hand.joint_upper_rad, hand.joint_lower_rad)  # (J,)
        grasps = []
        for _ in range(n):
            side = rng.choice([-1.0, 1.0])
            d = side * np.eye(3)[order[0]]  # outward approach axis, object frame
            f = rng.choice([-1.0, 1.0]) * np.eye(3)[order[2]]  # the fingers' direction
            normal = -d  # the palm faces the object
            object_axes = np.stack([normal, f, np.cross(normal, f)], axis=1)  # (3, 3)
            rotation = object_axes @ palm_axes.T  # palm axes -> object-frame axes
            reach_m = float(np.max(points @ d) - centre @ d)  # centre to farthest point along d
            palm_point = centre + d * (reach_m + gap_m)  # (3,) where the palm point goes
            translation_m = palm_point - rotation @ hand.palm_contact_point_m
            closure = rng.uniform(*CLOSURE_RANGE)
            joints_rad = np.where(closing != 0, open_rad + closure * (limit_rad - open_rad), open_rad)
            grasps.append(Grasp(rotation, translation_m, joints_rad))
        return grasps
