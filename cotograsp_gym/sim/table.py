"""The table of the ``lift`` protocol: where an object rests on a horizontal plane.

Grasps stay in the object frame (the palm pose (R, t) is the palm in the object frame, as in
every protocol); the table is placed in that frame instead of moving the object. An object
rests in its most probable stable pose on the convex hull of its collision pieces (trimesh's
quasi-static stable poses: the pose a randomly dropped object most often lands in, with the
centre of mass the simulator uses), and the table is the plane that touches it from below:

    table plane (object frame) = { x : up . x = height_m },   gravity = -9.81 up

``up`` points from the table toward the object, and every point of the object satisfies
``up . x >= height_m`` with equality at the support. :attr:`TablePlacement.object_to_table_pose`
gives the object's pose in a table frame (z = up, the surface at z = 0, the centre of mass
above the origin), so a robot stack can place the object as it rests.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.geometry import quat_to_matrix
from cotograsp_gym.objects.spec import MeshPiece

GRAVITY_M_S2 = 9.81  # standard gravity
# ours: points per rim / cap used to put round pieces into the convex hull the stable poses
# are found on (a 64-gon's radius differs from the circle's by 0.1 %)
ROUND_PIECE_SAMPLES = 64

_PLACEMENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class TablePlacement:
    """An object resting on a table, in the object frame.

    Attributes:
        up: (3,) unit normal of the table, object frame, pointing toward the object.
        height_m: the table plane's offset: the plane is ``up . x = height_m`` (negative for
            objects whose origin is inside them).
        object_to_table_pose: (4, 4) the object frame's pose in the table frame (table z =
            ``up``, surface at z = 0, the object's centre of mass above the origin).
        probability: the stable pose's quasi-static probability (trimesh).
        com_m: (3,) the centre of mass the pose was found with, object frame.
    """

    up: NDArray[np.float64]
    height_m: float
    object_to_table_pose: NDArray[np.float64]
    probability: float
    com_m: NDArray[np.float64]

    def height_above_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(...,) height of object-frame points (..., 3) above the table surface."""
        return np.asarray(points_m, dtype=np.float64) @ self.up - self.height_m

    def observation(self) -> NDArray[np.float32]:
        """(4,) the plane as (up_x, up_y, up_z, height_m), object frame (the env's ``table``)."""
        return np.concatenate([self.up, [self.height_m]]).astype(np.float32)


def _piece_rotation(piece) -> NDArray[np.float64]:
    return quat_to_matrix(np.asarray(piece.quat, dtype=np.float64))


def lowest_along_m(piece, direction: NDArray[np.float64]) -> float:
    """min over the piece of ``direction . x`` (object frame), exact for every piece type.

    Args:
        piece: a :class:`~cotograsp_gym.objects.spec.CollisionPiece` or ``MeshPiece``.
        direction: (3,) unit vector.
    """
    u = np.asarray(direction, dtype=np.float64)
    if isinstance(piece, MeshPiece):
        return float(np.min(piece.vertices_m @ u))
    centre = float(np.asarray(piece.pos_m) @ u)
    local = _piece_rotation(piece).T @ u  # the direction in the piece's frame
    size = piece.size_m
    if piece.geom_type == "box":
        return centre - float(np.abs(local) @ np.asarray(size[:3]))
    if piece.geom_type == "sphere":
        return centre - float(size[0])
    along_axis = abs(float(local[2]))
    if piece.geom_type == "cylinder":
        return centre - float(size[1]) * along_axis - float(size[0]) * float(np.sqrt(max(0.0, 1.0 - along_axis**2)))
    if piece.geom_type == "capsule":
        return centre - float(size[1]) * along_axis - float(size[0])
    raise ValueError(f"no support function for piece type {piece.geom_type!r}")


def _hull_points(piece) -> NDArray[np.float64]:
    """(n, 3) points whose convex hull is (close to) the piece's, object frame."""
    if isinstance(piece, MeshPiece):
        return np.asarray(piece.vertices_m, dtype=np.float64)
    size = np.asarray(piece.size_m, dtype=np.float64)
    if piece.geom_type == "box":
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        local = signs * size[:3]
    else:
        angle = np.linspace(0.0, 2.0 * np.pi, ROUND_PIECE_SAMPLES, endpoint=False)
        ring = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
        if piece.geom_type == "cylinder":
            local = np.concatenate([ring * size[0] + [0, 0, size[1]], ring * size[0] - [0, 0, size[1]]])
        else:  # sphere or capsule: a Fibonacci sphere, split at the equator for a capsule
            k = np.arange(ROUND_PIECE_SAMPLES * 4) + 0.5
            z = 1.0 - 2.0 * k / len(k)
            r = np.sqrt(1.0 - z**2)
            golden = np.pi * (3.0 - np.sqrt(5.0)) * k
            sphere = np.stack([r * np.cos(golden), r * np.sin(golden), z], axis=1) * size[0]
            half = size[1] if piece.geom_type == "capsule" else 0.0
            local = sphere + np.where(sphere[:, 2:3] >= 0, 1.0, -1.0) * [0.0, 0.0, half]
    return local @ _piece_rotation(piece).T + np.asarray(piece.pos_m, dtype=np.float64)


def centre_of_mass_m(obj) -> NDArray[np.float64]:
    """(3,) the centre of mass the simulator gives the object (object frame): the mesh's for
    mesh objects, the volume-weighted piece centres otherwise (``objects/bodies.py``)."""
    com = getattr(obj, "com_m", None)
    if com is not None:
        return np.asarray(com, dtype=np.float64)
    volumes = np.array([piece.volume_m3() for piece in obj.pieces])
    centres = np.array([piece.pos_m for piece in obj.pieces], dtype=np.float64)
    return volumes @ centres / volumes.sum()


def resting_placement(obj) -> TablePlacement:
    """The object's most probable stable pose on a table (cached per object).

    Args:
        obj: an :class:`~cotograsp_gym.objects.spec.ObjectSpec`.

    Returns:
        Its :class:`TablePlacement`; the same for the same object on every call and machine
        (trimesh with ``sigma=0`` and a fixed seed is deterministic).
    """
    cached = _PLACEMENTS.get(obj)
    if cached is not None:
        return cached
    import trimesh
    from trimesh.poses import compute_stable_poses

    points = np.concatenate([_hull_points(piece) for piece in obj.pieces])
    hull = trimesh.Trimesh(vertices=points).convex_hull
    com = centre_of_mass_m(obj)
    transforms, probabilities = compute_stable_poses(hull, center_mass=com, sigma=0.0, n_samples=1, seed=0)
    rotation = np.asarray(transforms[0][:3, :3], dtype=np.float64)  # object -> table frame
    up = rotation.T @ np.array([0.0, 0.0, 1.0])
    up /= np.linalg.norm(up)
    height = min(lowest_along_m(piece, up) for piece in obj.pieces)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    com_in_table = rotation @ com
    pose[:3, 3] = [-com_in_table[0], -com_in_table[1], -height]
    placement = TablePlacement(
        up=up, height_m=float(height), object_to_table_pose=pose, probability=float(probabilities[0]), com_m=com
    )
    _PLACEMENTS[obj] = placement
    return placement
