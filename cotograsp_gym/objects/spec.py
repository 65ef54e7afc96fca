"""The object types: the narrow interface the environment needs of an object.

An :class:`ObjectSpec` is what scoring and observation need of an object and nothing more:
its convex collision pieces, a pool of surface points with outward normals, its extent,
and a signed-distance query. Object frames are centred: the object sits at the world origin
with identity orientation at the start of every grasp, so object frame = world frame at t = 0.
Analytic objects have :class:`CollisionPiece` pieces; mesh objects (:class:`MeshObjectSpec`,
pieces :class:`MeshPiece`) read their arrays from a cache entry
(:mod:`cotograsp_gym.objects.cache`). :class:`ObjectSet` is an opened set with its skipped
objects (:class:`SkippedObject`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.geometry import (
    SAMPLED_GEOM_TYPES,
    primitive_signed_distance_m,
    primitive_surface_area_m2,
    quat_to_matrix,
    sample_primitive_surface,
)

SURFACE_POOL_POINTS = 8192  # pool the 2048 observed points are drawn from (docs/sources.md#ref-object-input: 2048 served)
OBJECT_RGBA = (0.85, 0.55, 0.2, 1.0)


@dataclass(frozen=True)
class CollisionPiece:
    """One convex collision piece of an object, in the object frame.

    Attributes:
        geom_type: MuJoCo geom type name ("box", "sphere", "cylinder", "capsule").
        size_m: MuJoCo geom size (half-sizes for boxes; radius[, half-length]).
        pos_m: (3,) piece centre.
        quat: (4,) piece orientation (w, x, y, z).
    """

    geom_type: str
    size_m: tuple[float, ...]
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def mj_type(self) -> int:
        return SAMPLED_GEOM_TYPES[self.geom_type]

    @property
    def mj_size(self) -> NDArray[np.float64]:
        size = np.zeros(3)
        size[: len(self.size_m)] = self.size_m
        return size

    def volume_m3(self) -> float:
        s = self.size_m
        if self.geom_type == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.geom_type == "sphere":
            return 4.0 / 3.0 * math.pi * s[0] ** 3
        if self.geom_type == "cylinder":
            return math.pi * s[0] ** 2 * 2.0 * s[1]
        if self.geom_type == "capsule":
            return math.pi * s[0] ** 2 * (2.0 * s[1] + 4.0 / 3.0 * s[0])
        raise CoToGraspError(f"no volume for piece type {self.geom_type!r}")

    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the piece's axis-aligned box in the object frame."""
        s = self.size_m
        if self.geom_type == "box":
            local = np.array(s[:3])
        elif self.geom_type == "sphere":
            local = np.full(3, s[0])
        elif self.geom_type == "cylinder":
            local = np.array([s[0], s[0], s[1]])
        else:  # capsule
            local = np.array([s[0], s[0], s[1] + s[0]])
        return np.abs(quat_to_matrix(np.array(self.quat))) @ local

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) exact signed distance of object-frame points (negative inside)."""
        local = np.asarray(points_m, dtype=np.float64)
        if any(self.pos_m):
            local = local - np.array(self.pos_m)
        if tuple(self.quat) != (1.0, 0.0, 0.0, 0.0):  # most pieces are axis-aligned: skip the product
            local = local @ quat_to_matrix(np.array(self.quat))
        return primitive_signed_distance_m(self.mj_type, self.mj_size, local)


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """An object as the environment sees it.

    Attributes:
        id: "<set>/<name>".
        description: what it is.
        pieces: convex collision pieces (object frame).
    """

    id: str
    description: str
    pieces: tuple[CollisionPiece, ...]

    @cached_property
    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the object's axis-aligned bounding box (centred objects)."""
        corners = [np.abs(np.array(p.pos_m)) + p.half_extent_m() for p in self.pieces]
        return np.max(corners, axis=0)

    @property
    def bounding_radius_m(self) -> float:
        """Radius of the sphere around the origin that holds the object (<= |half extent|)."""
        return float(np.linalg.norm(self.half_extent_m))

    @cached_property
    def volume_m3(self) -> float:
        return float(sum(p.volume_m3() for p in self.pieces))

    @cached_property
    def convexity(self) -> float:
        """V / V_hull: 1 for one convex piece; for several, estimated from the surface pool."""
        if len(self.pieces) == 1:
            return 1.0
        from scipy.spatial import ConvexHull

        return min(1.0, self.volume_m3 / float(ConvexHull(self.surface_pool[0]).volume))

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) signed distance of object-frame points to the object (min over pieces)."""
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        return np.min([p.signed_distance_m(points_m) for p in self.pieces], axis=0)

    def surface_normals_at(
        self, points_m: NDArray[np.float64], step_m: float = 1e-5
    ) -> NDArray[np.float64]:
        """(N, 3) outward unit normals: normalised central-difference SDF gradient."""
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        gradient = np.empty_like(points_m)
        for axis in range(3):
            offset = np.zeros(3)
            offset[axis] = step_m
            gradient[:, axis] = self.signed_distance_m(points_m + offset) - self.signed_distance_m(
                points_m - offset
            )
        norm = np.linalg.norm(gradient, axis=1, keepdims=True)
        return gradient / np.where(norm > 0.0, norm, 1.0)

    @cached_property
    def surface_pool(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (P, 3) uniform by area on the outer surface and their outward unit normals.

        Deterministic: seeded by the object id. Points of a piece that lie inside another
        piece are not on the outer surface and are dropped.
        """
        rng = np.random.default_rng(zlib.crc32(self.id.encode()))
        areas = np.array([primitive_surface_area_m2(p.mj_type, p.mj_size) for p in self.pieces])
        counts = np.maximum(1, np.round(2 * SURFACE_POOL_POINTS * areas / areas.sum())).astype(int)
        points, normals = [], []
        for i, (piece, n) in enumerate(zip(self.pieces, counts)):
            local_points, local_normals = sample_primitive_surface(
                piece.mj_type, piece.mj_size, n, rng
            )
            rotation = quat_to_matrix(np.array(piece.quat))
            p = local_points @ rotation.T + np.array(piece.pos_m)
            keep = np.ones(len(p), dtype=bool)
            for j, other in enumerate(self.pieces):
                if j != i:
                    keep &= other.signed_distance_m(p) > -1e-9
            points.append(p[keep])
            normals.append((local_normals @ rotation.T)[keep])
        all_points, all_normals = np.concatenate(points), np.concatenate(normals)
        chosen = rng.choice(
            len(all_points), size=min(SURFACE_POOL_POINTS, len(all_points)), replace=False
        )
        return all_points[chosen], all_normals[chosen]


@dataclass(frozen=True, eq=False)
class MeshPiece:
    """One convex collision piece given by its hull vertices (object frame).

    MuJoCo collides a mesh geom as the convex hull of its vertices, so the vertices are
    all it needs.

    Attributes:
        vertices_m: (n, 3) hull vertices.
    """

    vertices_m: NDArray[np.float64]
    geom_type: str = "mesh"
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def mj_type(self) -> int:
        return int(mujoco.mjtGeom.mjGEOM_MESH)

    @cached_property
    def _hull(self):
        from scipy.spatial import ConvexHull

        return ConvexHull(self.vertices_m)

    def volume_m3(self) -> float:
        return float(self._hull.volume)

    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the axis-aligned box about the origin that holds the piece."""
        return np.abs(self.vertices_m).max(axis=0)

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) largest face-plane distance: exact inside and in front of a face, a lower
        bound near edges and corners outside (use the object's SDF for exact values)."""
        equations = self._hull.equations  # (F, 4): unit normal, offset
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        return np.max(points @ equations[:, :3].T + equations[:, 3], axis=1)


@dataclass(frozen=True, eq=False)
class MeshObjectSpec(ObjectSpec):
    """A processed mesh object read from the object cache.

    The collision pieces and the scalar results are read at once; the surface pool, the
    signed-distance grid and the mesh are read on first use.

    Attributes:
        meta: the cache entry's metadata (source, repair notes, volume, convexity, mass
            properties, SDF accuracy; see :mod:`cotograsp_gym.objects.cache`).
    """

    meta: Mapping[str, Any] = field(default_factory=dict)
    entry: Any = field(default=None, repr=False)

    @cached_property
    def half_extent_m(self) -> NDArray[np.float64]:
        """(3,) half-size of the bounding box (objects are centred at its centre)."""
        return np.array(self.meta["half_extent_m"], dtype=np.float64)

    @property
    def bounding_radius_m(self) -> float:
        """Largest distance of the surface from the object's origin."""
        return float(self.meta["bounding_radius_m"])

    @cached_property
    def volume_m3(self) -> float:
        return float(self.meta["volume_m3"])

    @cached_property
    def convexity(self) -> float:
        """V / V_hull of the watertight mesh."""
        return float(self.meta["convexity"])

    @cached_property
    def com_m(self) -> NDArray[np.float64]:
        """(3,) centre of mass (uniform density)."""
        return np.array(self.meta["com_m"], dtype=np.float64)

    @cached_property
    def inertia_per_kg_m2(self) -> NDArray[np.float64]:
        """(3, 3) inertia about the centre of mass of the object at 1 kg."""
        return np.array(self.meta["inertia_per_kg_m2"], dtype=np.float64)

    @cached_property
    def sdf(self):
        """The :class:`cotograsp_gym.objects.sdf.SDFGrid` of the object."""
        return self.entry.sdf()

    @cached_property
    def mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The watertight mesh: vertices (V, 3), outward-wound faces (F, 3)."""
        return self.entry.mesh()

    def signed_distance_m(self, points_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N,) signed distance (negative inside) by trilinear lookup in the SDF grid."""
        return self.sdf.signed_distance_m(points_m)

    def surface_normals_at(
        self, points_m: NDArray[np.float64], step_m: float = 1e-5
    ) -> NDArray[np.float64]:
        """(N, 3) outward unit normals: the normalised gradient of the SDF grid."""
        return self.sdf.normals(points_m)

    @cached_property
    def surface_pool(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (P, 3) uniform by area on the watertight mesh and their outward normals."""
        return self.entry.surface_pool()


@dataclass(frozen=True)
class SkippedObject:
    """An object of a set that could not be used, and why (for the benchmark's records).

    Attributes:
        id: the object's id.
        file: the mesh file, relative to its set's folder ("" for generated objects).
        reason: what is wrong with it.
    """

    id: str
    file: str
    reason: str


@dataclass(frozen=True, eq=False)
class ObjectSet:
    """The usable objects of a set and the skipped ones.

    Attributes:
        name: set name ("default", "folder:scans", ...).
        objects: the objects, in the set's order.
        skipped: objects that failed validation, and files of a folder meant as meshes
            that are not loaded (another format, a dangling link, a colliding name), with
            reasons.
        ignored: folder sets: ``(file, reason)`` of the other files (textures, notes).
    """

    name: str
    objects: tuple[ObjectSpec, ...]
    skipped: tuple[SkippedObject, ...] = ()
    ignored: tuple[tuple[str, str], ...] = ()
