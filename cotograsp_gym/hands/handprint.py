"""Handprints: labelled points on the palmar side of a hand's collision surfaces.

A handprint is a fixed set of body-local points with unit outward normals and a zone label
each. Points are sampled uniformly by area on the collision geoms MuJoCo collides with (the
surface the simulator actually touches), filtered to the palmar side by the hand folder's
``[[palmar]]`` rules and labelled by its ``zones.toml`` rules. Posing it for a joint vector
is forward kinematics: points are rotated and translated, normals only rotated (the
authors' code translates normals too; we do not).

Two sizes (docs/sources.md#ref-handprint): ``"dense"`` (every sampled point, >= 10k per hand, for contact
classification) and ``"learning"`` (N_H = 2048 chosen by farthest point sampling at the open
pose, for the learned planners).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.geometry import (
    farthest_point_sampling,
    primitive_signed_distance_m,
    primitive_surface_area_m2,
    quat_to_matrix,
    sample_primitive_surface,
)
from cotograsp_gym.hands.spec import HandSpec, load_hand

DENSE_POINTS_PER_M2 = 1.0e6  # ~1 mm mean spacing; gives 31.7k (Shadow) / 56.6k (Allegro) points before burial removal
# A point deeper than this inside another body's collision geom at the open pose is buried
# (e.g. Allegro's thumb-base housing inside the palm box): no object can touch it.
BURIED_DEPTH_M = 0.001
LEARNING_POINTS = 2048  # N_H for data generation and training (paper; docs/sources.md#ref-handprint)
SAMPLING_SEED = 0  # fixed so that every install builds the same handprint

HandprintKind = Literal["dense", "learning"]


@dataclass(frozen=True, eq=False)
class Handprint:
    """Labelled palmar surface points of one hand, in body frames.

    Attributes:
        hand_id: the hand.
        body_names: (n_bodies,) hand body names (unprefixed), palm first, MJCF order; the
            frames that forward kinematics poses.
        body_index: (N,) index into ``body_names`` of each point's body.
        points_body_m: (N, 3) body-local positions.
        normals_body: (N, 3) body-local unit outward normals.
        zone: (N,) zone index (1..n_zones; 0 = none).
        geom_names: (N,) collision geom each point lies on (unprefixed).
    """

    hand_id: str
    body_names: tuple[str, ...]
    body_index: NDArray[np.int64]
    points_body_m: NDArray[np.float64]
    normals_body: NDArray[np.float64]
    zone: NDArray[np.int64]
    geom_names: NDArray[np.str_]

    def __len__(self) -> int:
        return len(self.zone)

    def subset(self, indices: NDArray[np.int64]) -> Handprint:
        """The handprint restricted to ``indices`` (in that order)."""
        return Handprint(
            hand_id=self.hand_id,
            body_names=self.body_names,
            body_index=self.body_index[indices],
            points_body_m=self.points_body_m[indices],
            normals_body=self.normals_body[indices],
            zone=self.zone[indices],
            geom_names=self.geom_names[indices],
        )

    def pose(
        self, body_rotations: NDArray[np.float64], body_positions_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points and normals in the palm frame for given body poses (numpy).

        Args:
            body_rotations: (B, n_bodies, 3, 3) body orientations in the palm frame.
            body_positions_m: (B, n_bodies, 3) body origins in the palm frame.

        Returns:
            points (B, N, 3) and normals (B, N, 3).
        """
        rotations = body_rotations[:, self.body_index]  # (B, N, 3, 3)
        points = np.einsum("bnij,nj->bni", rotations, self.points_body_m)
        points += body_positions_m[:, self.body_index]
        normals = np.einsum("bnij,nj->bni", rotations, self.normals_body)
        return points, normals


def hand_body_names(hand: HandSpec) -> tuple[str, ...]:
    """Hand bodies of the standalone model (palm first), unprefixed (:attr:`HandSpec.body_names`)."""
    return hand.body_names


def mujoco_body_poses(
    hand: HandSpec, joint_angles_rad: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Body poses in the palm frame from MuJoCo's own kinematics (the ground truth).

    Args:
        hand: the hand.
        joint_angles_rad: (B, n_joints) joint vectors.

    Returns:
        rotations (B, n_bodies, 3, 3) and positions (B, n_bodies, 3), bodies ordered as
        :func:`hand_body_names`.
    """
    model = hand.standalone_model
    data = mujoco.MjData(model)
    q = np.atleast_2d(np.asarray(joint_angles_rad, dtype=np.float64))
    rotations = np.empty((len(q), model.nbody - 1, 3, 3))
    positions = np.empty((len(q), model.nbody - 1, 3))
    for i, joint_vector in enumerate(q):
        data.qpos[:] = joint_vector
        mujoco.mj_kinematics(model, data)
        rotations[i] = data.xmat[1:].reshape(-1, 3, 3)
        positions[i] = data.xpos[1:]
    return rotations, positions


def _buried(
    hand: HandSpec, body_index: NDArray[np.int64], points_body_m: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """(N,) whether each point lies > BURIED_DEPTH_M inside another body's geom at the open pose."""
    model = hand.standalone_model
    rotations, positions = mujoco_body_poses(hand, hand.pose("open")[None])
    rotations, positions = rotations[0], positions[0]
    points_palm = np.einsum("nij,nj->ni", rotations[body_index], points_body_m) + positions[body_index]
    buried = np.zeros(len(points_body_m), dtype=bool)
    for g in hand.collision_geoms:
        body = int(model.geom_bodyid[g]) - 1
        geom_rotation = rotations[body] @ quat_to_matrix(model.geom_quat[g])
        geom_position = rotations[body] @ model.geom_pos[g] + positions[body]
        others = body_index != body
        local = (points_palm[others] - geom_position) @ geom_rotation
        depth = -primitive_signed_distance_m(model.geom_type[g], model.geom_size[g], local)
        buried[np.flatnonzero(others)[depth > BURIED_DEPTH_M]] = True
    return buried


def _sample_dense(hand: HandSpec) -> Handprint:
    model = hand.standalone_model
    rng = np.random.default_rng(SAMPLING_SEED)
    body_names = hand_body_names(hand)
    per_geom = []
    for g in hand.collision_geoms:
        area = primitive_surface_area_m2(model.geom_type[g], model.geom_size[g])
        n = max(1, math.ceil(area * DENSE_POINTS_PER_M2))
        local_points, local_normals = sample_primitive_surface(
            model.geom_type[g], model.geom_size[g], n, rng
        )
        rotation = quat_to_matrix(model.geom_quat[g])
        points = local_points @ rotation.T + model.geom_pos[g]
        normals = local_normals @ rotation.T
        body = int(model.geom_bodyid[g]) - 1
        names = np.full(n, body_names[body])
        keep = hand.palmar_mask(names, points)
        geom_name = model.geom(g).name.removeprefix(hand.prefix)
        per_geom.append((np.full(keep.sum(), body), points[keep], normals[keep], geom_name))
    body_index = np.concatenate([p[0] for p in per_geom]).astype(np.int64)
    points = np.concatenate([p[1] for p in per_geom])
    normals = np.concatenate([p[2] for p in per_geom])
    geom_names = np.concatenate([np.full(len(p[0]), p[3]) for p in per_geom])
    zone = hand.label_points(np.asarray(body_names)[body_index], points)
    exposed = ~_buried(hand, body_index, points)
    body_index, points, normals = body_index[exposed], points[exposed], normals[exposed]
    zone, geom_names = zone[exposed], geom_names[exposed]
    return Handprint(
        hand_id=hand.id,
        body_names=body_names,
        body_index=body_index,
        points_body_m=points,
        normals_body=normals / np.linalg.norm(normals, axis=1, keepdims=True),
        zone=zone,
        geom_names=geom_names,
    )


@lru_cache(maxsize=16)
def _handprint(hand_id: str, kind: HandprintKind, n_points: int) -> Handprint:
    hand = load_hand(hand_id)
    dense = _sample_dense(hand)
    if kind == "dense":
        return dense
    rotations, positions = mujoco_body_poses(hand, hand.pose("open")[None])
    points_palm, _ = dense.pose(rotations, positions)
    return dense.subset(farthest_point_sampling(points_palm[0], n_points, start=0))


def load_handprint(
    hand: str | HandSpec, kind: HandprintKind = "learning", n_points: int = LEARNING_POINTS
) -> Handprint:
    """The handprint of a hand (deterministic; cached per process).

    Args:
        hand: hand id or spec.
        kind: "dense" (all sampled palmar points) or "learning" (FPS subset at the open pose).
        n_points: size of the "learning" handprint (N_H); ignored for "dense".
    """
    hand_id = hand.id if isinstance(hand, HandSpec) else hand
    if kind not in ("dense", "learning"):
        raise ValueError(f"unknown handprint kind {kind!r}; valid kinds: dense, learning")
    return _handprint(hand_id, kind, int(n_points) if kind == "learning" else 0)
