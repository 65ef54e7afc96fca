"""Initial grasps around an observed object, as DexGraspNet's ``initialize_convex_hull``.

DexGraspNet (docs/sources.md#dexgraspnet-annealing, "Initialisation"), with what we changed and why:

1. The object's convex hull is inflated radially (every vertex pushed ``inflate_m`` away
   from the centre) and points are sampled on it: 100 x n area-weighted samples, then n by
   farthest point sampling (DexGraspNet: same procedure, inflation 0.2 m). *Ours:* the hull
   is that of the observed points (the planner never sees the mesh).
2. The approach direction n at each point p is the unit vector from p to the nearest
   object surface point (DexGraspNet: nearest point of the mesh's hull; *ours*: nearest
   observed point).
3. The palm normal is turned to a direction within a cone of ``cone_rad`` (pi/6) around n,
   with a uniformly random roll about it (DexGraspNet: theta in [-pi/6, pi/6], roll in
   [0, 2 pi)).
4. The hand is backed off from p along that axis by d ~ U(distance_m) (DexGraspNet: the
   hand-root frame 0.2-0.3 m behind p). *Ours:* the distance is that of the palm's
   anchor point (``HandSpec.palm_contact_point_m``), and both distances are much shorter
   (:data:`INFLATE_M`, :data:`DISTANCE_M`): DexGraspNet's root sits behind a forearm and it
   has 6000 iterations to travel; we have a few hundred (measurement below).
5. Joints are drawn from a normal around the hand's ``canonical`` pose with
   sigma = ``jitter`` x (joint range), truncated to the limits (DexGraspNet: its
   hand-crafted canonical pose, jitter_strength 0.1).
6. Contact indices are uniform over the candidates (DexGraspNet: same).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.stats import truncnorm

from cotograsp_gym.geometry import farthest_point_sampling
from cotograsp_gym.grasp import rotation_to_6d
from cotograsp_gym.hands import HandSpec

# Ours, by SR on default-quick / Shadow, 40 grasps each (README, "Choosing the defaults"):
# the palm point 2-4 cm off the observed hull. Farther (2 cm + 2-5 cm) gave 53 % against
# 55 % with DexGraspNet's schedule; closer (1 cm + 0-1 cm) 60 % against 75 % with ours.
INFLATE_M = 0.02  # DexGraspNet 0.2 (of its hand-root frame; see the module docstring)
DISTANCE_M = (0.0, 0.02)  # DexGraspNet (0.2, 0.3)
CONE_RAD = np.pi / 6  # DexGraspNet theta_upper = pi/6
JITTER = 0.1  # DexGraspNet jitter_strength: sigma = 0.1 x joint range
DENSE_FACTOR = 100  # DexGraspNet: 100 x batch samples on the inflated hull before FPS


@dataclass(frozen=True)
class InitConfig:
    """Parameters of the initial grasps (see the module docstring for their sources)."""

    inflate_m: float = INFLATE_M
    distance_m: tuple[float, float] = DISTANCE_M
    cone_rad: float = CONE_RAD
    jitter: float = JITTER
    joint_pose: str = "canonical"  # the hand folder's canonical pose (DexGraspNet: its own)


def _hull(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices and triangles of the convex hull (jitter-free fallback to a box for flat sets)."""
    try:
        hull = ConvexHull(points)
        return points[hull.vertices], _reindex(hull.simplices, hull.vertices)
    except QhullError:  # degenerate (planar) point set: use its bounding box corners
        low, high = points.min(axis=0) - 1e-4, points.max(axis=0) + 1e-4
        corners = np.array(
            [
                [x, y, z]
                for x in (low[0], high[0])
                for y in (low[1], high[1])
                for z in (low[2], high[2])
            ]
        )
        hull = ConvexHull(corners)
        return corners[hull.vertices], _reindex(hull.simplices, hull.vertices)


def _reindex(simplices: NDArray[np.int64], vertices: NDArray[np.int64]) -> NDArray[np.int64]:
    lookup = np.full(simplices.max() + 1, -1)
    lookup[vertices] = np.arange(len(vertices))
    return lookup[simplices]


def sample_inflated_hull(
    points: NDArray[np.float64], n: int, inflate_m: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """n well-spread points on the convex hull of ``points`` inflated by ``inflate_m``."""
    centre = points.mean(axis=0)
    vertices, _ = _hull(points)
    offset = vertices - centre
    inflated = vertices + inflate_m * offset / np.linalg.norm(offset, axis=1, keepdims=True).clip(
        1e-9
    )
    vertices, triangles = _hull(inflated)
    corners = vertices[triangles]  # (T, 3, 3)
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    m = DENSE_FACTOR * n
    face = rng.choice(len(triangles), size=m, p=area / area.sum())
    u, v = rng.random(m), rng.random(m)
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    c = corners[face]
    dense = c[:, 0] + u[:, None] * (c[:, 1] - c[:, 0]) + v[:, None] * (c[:, 2] - c[:, 0])
    return dense[farthest_point_sampling(dense, n, start=0)]


def _perpendicular(axis: NDArray[np.float64]) -> NDArray[np.float64]:
    helper = np.eye(3)[np.argmin(np.abs(axis), axis=-1)]
    side = np.cross(axis, helper)
    return side / np.linalg.norm(side, axis=-1, keepdims=True)


def approach_rotations(
    directions: NDArray[np.float64], hand: HandSpec, cone_rad: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(n, 3) unit approach directions -> (n, 3, 3) palm rotations, palm normal within
    ``cone_rad`` of the direction and a uniformly random roll about it."""
    n = len(directions)
    tilt = rng.uniform(0.0, cone_rad, n)  # |theta|, theta ~ U[-cone, cone] as DexGraspNet
    azimuth = rng.uniform(0.0, 2.0 * np.pi, n)
    roll = rng.uniform(0.0, 2.0 * np.pi, n)
    side = _perpendicular(directions)
    other = np.cross(directions, side)
    tilt_dir = np.cos(azimuth)[:, None] * side + np.sin(azimuth)[:, None] * other
    axis = np.cos(tilt)[:, None] * directions + np.sin(tilt)[:, None] * tilt_dir
    side = _perpendicular(axis)
    other = np.cross(axis, side)
    finger = np.cos(roll)[:, None] * side + np.sin(roll)[:, None] * other
    a, b = hand.palm_normal, hand.finger_axis
    hand_axes = np.stack([a, b, np.cross(a, b)], axis=1)  # (3, 3) columns in the palm frame
    world_axes = np.stack([axis, finger, np.cross(axis, finger)], axis=2)  # (n, 3, 3)
    return world_axes @ hand_axes.T


def truncated_normal_joints(
    hand: HandSpec, n: int, mean: NDArray[np.float64], jitter: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(n, J) joints ~ N(mean, (jitter x range)^2) truncated to the limits."""
    lower, upper = hand.joint_lower_rad, hand.joint_upper_rad
    mean = np.clip(mean, lower, upper)
    sigma = np.maximum(jitter * (upper - lower), 1e-9)
    a, b = (lower - mean) / sigma, (upper - mean) / sigma
    draws = truncnorm.rvs(a, b, loc=mean, scale=sigma, size=(n, hand.n_joints), random_state=rng)
    return np.clip(draws, lower, upper)


def initial_poses(
    points: NDArray[np.float64],
    hand: HandSpec,
    n: int,
    rng: np.random.Generator,
    config: InitConfig | None = None,
) -> NDArray[np.float64]:
    """(n, 9 + J) initial pose vectors [t, r6, q] around an observed object.

    Args:
        points: (M, 3) observed object surface points (object frame).
        hand: the hand.
        n: number of poses.
        rng: the random generator (every draw comes from it).
        config: initialisation parameters.
    """
    config = config or InitConfig()
    points = np.asarray(points, dtype=np.float64)
    p = sample_inflated_hull(points, n, config.inflate_m, rng)
    _, nearest = cKDTree(points).query(p)
    direction = points[nearest] - p
    direction /= np.linalg.norm(direction, axis=1, keepdims=True).clip(1e-9)
    rotation = approach_rotations(direction, hand, config.cone_rad, rng)
    axis = rotation @ hand.palm_normal  # palm normals in the object frame (n, 3)
    distance = rng.uniform(*config.distance_m, n)
    palm_point = p - distance[:, None] * axis
    translation = palm_point - rotation @ hand.palm_contact_point_m
    joints = truncated_normal_joints(hand, n, hand.pose(config.joint_pose), config.jitter, rng)
    return np.concatenate([translation, rotation_to_6d(rotation), joints], axis=1)
