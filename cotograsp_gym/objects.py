"""Objects: the narrow interface the environment needs, and the built-in ``primitives`` set.

An :class:`ObjectSpec` is what scoring and observation need of an object and nothing more:
its convex collision pieces (each a MuJoCo primitive here; meshes come with the object
pipeline), a pool of surface points with outward normals, its extent, and a signed-distance
query. Objects are named by id ``"<set>/<name>"`` (``"primitives/can"``), never by path.
Object frames are centred: the object sits at the world origin with identity orientation
at the start of every grasp, so object frame = world frame at t = 0.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from functools import cached_property, lru_cache

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym._toml import load_toml
from cotograsp_gym.errors import CoToGraspError, UnknownObjectError
from cotograsp_gym.geometry import (
    SAMPLED_GEOM_TYPES,
    primitive_signed_distance_m,
    primitive_surface_area_m2,
    quat_to_matrix,
    sample_primitive_surface,
)
from cotograsp_gym.paths import package_dir

SURFACE_POOL_POINTS = 8192  # pool the 2048 observed points are drawn from (issue 4: 2048 served)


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
        rotation = quat_to_matrix(np.array(self.quat))
        local = (np.asarray(points_m) - np.array(self.pos_m)) @ rotation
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
            local_points, local_normals = sample_primitive_surface(piece.mj_type, piece.mj_size, n, rng)
            rotation = quat_to_matrix(np.array(piece.quat))
            p = local_points @ rotation.T + np.array(piece.pos_m)
            keep = np.ones(len(p), dtype=bool)
            for j, other in enumerate(self.pieces):
                if j != i:
                    keep &= other.signed_distance_m(p) > -1e-9
            points.append(p[keep])
            normals.append((local_normals @ rotation.T)[keep])
        all_points, all_normals = np.concatenate(points), np.concatenate(normals)
        chosen = rng.choice(len(all_points), size=min(SURFACE_POOL_POINTS, len(all_points)), replace=False)
        return all_points[chosen], all_normals[chosen]


def _primitive_set(set_name: str) -> dict[str, ObjectSpec]:
    data = load_toml(package_dir("objects") / f"{set_name}.toml")
    objects = {}
    for entry in data["object"]:
        if entry["primitive"] not in SAMPLED_GEOM_TYPES:
            raise CoToGraspError(
                f"objects/{set_name}.toml: {entry['name']}: primitive {entry['primitive']!r} "
                f"not in {sorted(SAMPLED_GEOM_TYPES)}"
            )
        object_id = f"{set_name}/{entry['name']}"
        piece = CollisionPiece(entry["primitive"], tuple(float(v) for v in entry["size_m"]))
        objects[object_id] = ObjectSpec(object_id, entry.get("description", ""), (piece,))
    return objects


_SETS = {"primitives": _primitive_set}


def available_object_sets() -> tuple[str, ...]:
    return tuple(sorted(_SETS))


@lru_cache(maxsize=None)
def load_object_set(set_name: str) -> tuple[ObjectSpec, ...]:
    """All objects of a named set.

    Raises:
        UnknownObjectError: listing the valid set names.
    """
    if set_name not in _SETS:
        raise UnknownObjectError(set_name, available_object_sets())
    return tuple(_SETS[set_name](set_name).values())


def get_object(object_id: str) -> ObjectSpec:
    """An object by id ("primitives/can"); a bare name is looked up in ``primitives``.

    Raises:
        UnknownObjectError: listing the valid ids, with a close match.
    """
    set_name, _, name = object_id.rpartition("/")
    set_name = set_name or "primitives"
    if set_name not in _SETS:
        raise UnknownObjectError(object_id, [o.id for s in _SETS for o in load_object_set(s)])
    objects = {o.id: o for o in load_object_set(set_name)}
    key = f"{set_name}/{name}"
    if key not in objects:
        raise UnknownObjectError(object_id, objects)
    return objects[key]


def resolve_objects(objects: str | ObjectSpec | list | tuple) -> tuple[ObjectSpec, ...]:
    """The env's ``objects`` argument -> objects: a set name, an id, or a list of either."""
    if isinstance(objects, ObjectSpec):
        return (objects,)
    if isinstance(objects, str):
        if objects in _SETS:
            return load_object_set(objects)
        return (get_object(objects),)
    resolved: list[ObjectSpec] = []
    for item in objects:
        resolved.extend(resolve_objects(item))
    if not resolved:
        raise ValueError("objects is empty; give a set name, an object id or a list of them")
    return tuple(resolved)


def add_object_body(
    spec: mujoco.MjSpec, obj: ObjectSpec, name: str, mass_kg: float
) -> mujoco.MjsBody:
    """Add ``obj`` as a free body at the origin with one geom per piece and total ``mass_kg``.

    Piece masses are proportional to piece volume (uniform density).
    """
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    volume = obj.volume_m3
    for i, piece in enumerate(obj.pieces):
        body.add_geom(
            name=f"{name}_piece{i}",
            type=mujoco.mjtGeom(piece.mj_type),
            size=list(piece.mj_size),
            pos=list(piece.pos_m),
            quat=list(piece.quat),
            mass=mass_kg * piece.volume_m3() / volume,
            rgba=[0.85, 0.55, 0.2, 1.0],
        )
    return body
