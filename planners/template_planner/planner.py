"""The ``template`` planner: per-topology joint templates placed by an approach heuristic.

A cheap topology-conditioned baseline that uses no learning and sees only the observation:

1. **Which fingers.** The requested template's zones name the digits that must touch (a zone
   lies on the bodies of one digit, or on the palm). Those digits close; the others are
   tucked away (fully closed) when that does not hit the object, else left open.
2. **Approach.** A random observed surface point p with outward normal n: the palm faces
   -n, its finger axis is turned to a random direction in the tangent plane, and the palm
   centre is placed ``palm_gap_m`` above p for palm templates (the palm must touch) or
   ``finger_gap_m`` above it otherwise (only the digits reach the object).
3. **Close until contact.** The closing digits sweep from the open pose to their closing
   limits in ``SWEEP_STEPS`` steps; each digit stops at the first step where one of its
   handprint points reaches the object surface, estimated from the observed points (signed
   distance to the nearest observed point along its normal).
4. Candidates whose handprint penetrates the estimated surface by more than
   ``max_penetration_m`` are rejected; after ``max_tries`` the least penetrating is kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands.handprint import load_handprint, mujoco_body_poses
from cotograsp_gym.planners.base import Planner
from cotograsp_gym.planners.pipeline.pose_sampling import rotation_facing

SWEEP_STEPS = 16  # ours: 1/16 of a joint range per step (~0.1 rad for a 1.57 rad flexion)
PALM_GAP_M = 0.004  # ours: the palm starts 4 mm off the surface; the squeeze closes the rest
FINGER_GAP_M = (0.03, 0.07)  # ours: palm-to-surface range for fingertip templates (digit ~ 0.1 m)
CONTACT_GAP_M = 0.002  # ours: a digit stops when a handprint point is within 2 mm
MAX_PENETRATION_M = 0.004  # ours: below the shake test's 1 cm rejection, with margin
MAX_TRIES = 12  # ours: bounded retries per grasp (never an endless loop)


class PointCloudSurface:
    """Signed distance to a surface known only by points and outward normals.

    d(x) = (x - p) . n_p for the nearest observed point p: exact on flat patches, an estimate
    elsewhere (good to about the point spacing, ~3 mm for 2048 points on a 10 cm object).
    """

    def __init__(self, points: NDArray[np.float64], normals: NDArray[np.float64]):
        self.points = np.asarray(points, dtype=np.float64)
        self.normals = np.asarray(normals, dtype=np.float64)
        self.tree = cKDTree(self.points)

    def signed_distance_m(self, query: NDArray[np.float64]) -> NDArray[np.float64]:
        shape = query.shape[:-1]
        flat = query.reshape(-1, 3)
        _, index = self.tree.query(flat)
        distance = np.sum((flat - self.points[index]) * self.normals[index], axis=1)
        return distance.reshape(shape)


class TemplatePlanner(Planner):
    """Topology-conditioned joint templates (see the module docstring).

    Args:
        hand: hand id or spec.
        max_tries: candidate poses tried per grasp.
    """

    name = "template"
    conditioned = True

    def __init__(self, hand, max_tries: int = MAX_TRIES):
        super().__init__(hand)
        self.max_tries = int(max_tries)
        self.handprint = load_handprint(self.hand, kind="learning")

    # ---------------------------------------------------------------- hand structure

    @cached_property
    def _digits(self) -> tuple[NDArray[np.int64], NDArray[np.int64], dict[int, int]]:
        """(joint -> digit, handprint point -> digit (-1 = palm), zone -> digit)."""
        model = self.hand.standalone_model
        palm = 1

        def digit_root(body: int) -> int:
            while model.body_parentid[body] != palm and body != palm:
                body = int(model.body_parentid[body])
            return body

        roots = sorted({digit_root(b) for b in range(2, model.nbody)})
        digit_of_body = {b: (-1 if b == palm else roots.index(digit_root(b))) for b in range(1, model.nbody)}
        joint_digit = np.array([digit_of_body[int(model.jnt_bodyid[j])] for j in range(model.njnt)])
        point_digit = np.array([digit_of_body[b + 1] for b in self.handprint.body_index])
        zone_digit: dict[int, int] = {}
        for zone in range(1, self.hand.n_zones + 1):
            on_zone = point_digit[self.handprint.zone == zone]
            if len(on_zone):
                zone_digit[zone] = int(np.bincount(on_zone + 1).argmax()) - 1
        return joint_digit, point_digit, zone_digit

    @cached_property
    def _palm_centre(self) -> NDArray[np.float64]:
        """Mean palm-frame position of the palm body's handprint points (open pose)."""
        rotations, positions = mujoco_body_poses(self.hand, self.hand.pose("open")[None])
        points, _ = self.handprint.pose(rotations, positions)
        on_palm = self.handprint.body_index == 0
        return points[0][on_palm].mean(axis=0)

    def _pose_points(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K, n_joints) -> (K, N, 3) palm-frame handprint points."""
        rotations, positions = mujoco_body_poses(self.hand, q)
        return self.handprint.pose(rotations, positions)[0]

    # ---------------------------------------------------------------- planning

    def _rotation(self, normal: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
        """Palm normal -> -normal, finger axis -> a random tangent direction."""
        return rotation_facing(self.hand, normal, rng)

    def _joints(
        self, rotation: NDArray[np.float64], translation: NDArray[np.float64],
        closing_digits: set[int], surface: PointCloudSurface,
    ) -> NDArray[np.float64]:
        joint_digit, point_digit, _ = self._digits
        open_q = self.hand.pose("open")
        direction = self.hand.closing_direction
        closed_q = np.where(direction > 0, self.hand.joint_upper_rad, np.where(direction < 0, self.hand.joint_lower_rad, open_q))
        alphas = np.linspace(0.0, 1.0, SWEEP_STEPS + 1)
        sweep = open_q + alphas[:, None] * (closed_q - open_q)  # every digit closing together
        points = self._pose_points(sweep) @ rotation.T + translation  # (K, N, 3) object frame
        distance = surface.signed_distance_m(points)  # (K, N)
        q = open_q.copy()
        for digit in np.unique(joint_digit):
            joints = joint_digit == digit
            on_digit = point_digit == digit
            touching = (distance[:, on_digit] <= CONTACT_GAP_M).any(axis=1)
            if digit in closing_digits:
                step = int(np.argmax(touching)) if touching.any() else SWEEP_STEPS
            else:  # tuck away if the fully closed digit stays clear of the object, else open
                step = SWEEP_STEPS if not touching[-1] else 0
            q[joints] = sweep[step, joints]
        return q

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        rng = np.random.default_rng(seed)
        topology = self.requested_topology(obs)
        zones = self.hand.library[topology]
        _, point_digit, zone_digit = self._digits
        closing = {zone_digit[z] for z in zones if zone_digit.get(z, -1) >= 0}
        palm_template = any(zone_digit.get(z, 0) == -1 for z in zones)
        surface = PointCloudSurface(obs["points"], obs["normals"])
        grasps = []
        for _ in range(n):
            best, best_depth = None, np.inf
            for _ in range(self.max_tries):
                index = int(rng.integers(len(surface.points)))
                point, normal = surface.points[index], surface.normals[index]
                normal = normal / np.linalg.norm(normal)
                rotation = self._rotation(normal, rng)
                gap = PALM_GAP_M if palm_template else rng.uniform(*FINGER_GAP_M)
                translation = point + gap * normal - rotation @ self._palm_centre
                q = self._joints(rotation, translation, closing, surface)
                points = self._pose_points(q[None])[0] @ rotation.T + translation
                depth = float(max(0.0, -surface.signed_distance_m(points).min()))
                if depth < best_depth:
                    best, best_depth = Grasp(rotation, translation, q), depth
                if depth <= MAX_PENETRATION_M:
                    break
            grasps.append(best)
        return grasps
